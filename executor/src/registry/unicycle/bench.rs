//! Seed 001 in the benchmarks: the packet `bench ipc` and `bench hosts` send (H + 1
//! entries of `--horizon`), and the star `bench scale`, `bench soak` and `bench loop` run.

use agents::agent::BodyError;
use agents::packet::{HORIZON_CAPACITY, Mode, PacketMeta, UnicycleBody};

/// `bench simulate`'s clock-free core: the default scenario for `duration_s` simulated
/// seconds through `simulate_into` into a sink that keeps nothing and no CPU clock, as
/// `cargo bench -p agents -- 'simulation core'` runs it; agent-samples per second, the
/// fastest of `repeat`.
pub(crate) fn core_samples_per_s(duration_s: f64, repeat: u32) -> f64 {
    let mut s = agents::scenario::default_scenario();
    s.duration_ns = (duration_s * 1e9) as i64;
    let n = s.plan.agents() as i64;
    let offsets: Vec<i64> = (0..n).map(|i| i * s.plan.period_ns / n).collect();
    let cfg = s.sim_config(offsets);
    (0..repeat)
        .map(|_| {
            let mut sink = agents::runner::Discard::default();
            let t = std::time::Instant::now();
            std::hint::black_box(agents::unicycle::sim::simulate_into(
                &cfg,
                &agents::instrument::NoClock,
                &mut sink,
            ));
            sink.samples as f64 / t.elapsed().as_secs_f64()
        })
        .fold(0.0, f64::max)
}

/// The floor of `bench simulate`'s core: the law evaluations and ZOH steps it makes per
/// agent-sample (counted over the same simulation), each costing what one rollout step of
/// the leader costs alone: a ZOH step (4), the reference at the next instant and the
/// tracking law (13) through F, timed in a loop of `steps`. Returns agent-samples per
/// second at that floor, and the law evaluations per agent-sample. The core's outputs need
/// these evaluations bit for bit, so the core cannot run faster than this here.
pub(crate) fn rollout_floor_samples_per_s(duration_s: f64, repeat: u32) -> (f64, f64) {
    use agents::kinematics::{Input, State, zoh_step};
    let mut s = agents::scenario::default_scenario();
    s.duration_ns = (duration_s.min(100.0) * 1e9) as i64;
    let n = s.plan.agents() as i64;
    let offsets: Vec<i64> = (0..n).map(|i| i * s.plan.period_ns / n).collect();
    let mut count = CountLaws::default();
    agents::unicycle::sim::simulate_into(
        &s.sim_config(offsets),
        &agents::instrument::NoClock,
        &mut count,
    );
    let evals = count.law_evals as f64 / count.samples.max(1) as f64;
    let plan = &s.plan;
    let (p, gain, ts) = (&plan.law, plan.gains[0], plan.ts_s());
    const STEPS: u32 = 200_000;
    let step_s = (0..repeat)
        .map(|_| {
            let (mut x, mut u) = (State::new(0.1, -0.2, 0.3), Input::new(1.0, 0.2));
            let mut r_now = plan.reference.at(ts, ts);
            let t = std::time::Instant::now();
            for m in 1..=STEPS {
                x = zoh_step(x, u, p.period_s, p.l);
                let r_next = plan.reference.at(ts + f64::from(m) * p.period_s, ts);
                u = agents::laws::leader_law(p, gain, x, u.w, true, r_now, r_next).input;
                r_now = r_next;
            }
            std::hint::black_box((x, u));
            t.elapsed().as_secs_f64() / f64::from(STEPS)
        })
        .fold(f64::INFINITY, f64::min);
    (1.0 / (evals * step_s), evals)
}

/// Counts the samples and the law evaluations of a simulation.
#[derive(Default)]
struct CountLaws {
    samples: u64,
    law_evals: u64,
}

impl agents::runner::Sink<agents::unicycle::UnicycleRecord> for CountLaws {
    fn sample(&mut self, r: &agents::runner::Logged<agents::unicycle::UnicycleRecord>) {
        self.samples += 1;
        self.law_evals += u64::from(agents::run_records::SampleRecord::from(r).law_evals);
    }
    fn packet(&mut self, _: &agents::run_records::PacketRecord) {}
    fn age(&mut self, _: &agents::run_records::AgeRecord) {}
}

/// The benchmark packet's content: `entries` states and inputs (message `k`'s), active
/// mode; more entries than the body holds are refused.
pub(super) fn fill(entries: usize, k: u64, b: &mut UnicycleBody) -> Result<(), BodyError> {
    b.fill(Mode::Active, |s| {
        for m in 0..entries.min(HORIZON_CAPACITY) {
            let x = k as f64 + m as f64;
            s.states[m] = [x, -x, 0.5];
            s.inputs[m] = [1.0, 0.1];
        }
        PacketMeta {
            len: entries,
            ..PacketMeta::default()
        }
    })
    .map(drop)
}

/// What a serialising transport carries of the body: its valid states, then its valid
/// inputs (the lengths cut to capacity, so any body read from shared memory is safe).
pub(super) fn content(b: &UnicycleBody) -> [&[u8]; 2] {
    let len = (b.len as usize).min(HORIZON_CAPACITY);
    [f64_bytes(&b.states[..len]), f64_bytes(&b.inputs[..len])]
}

/// Arrays of f64 as their bytes.
fn f64_bytes<const N: usize>(v: &[[f64; N]]) -> &[u8] {
    // SAFETY: f64 arrays are plain data without padding; the slice covers exactly them
    // and lives as long as `v`.
    unsafe { std::slice::from_raw_parts(v.as_ptr().cast::<u8>(), std::mem::size_of_val(v)) }
}

/// A star of `n` agents (leader plus n - 1 followers on a circle) at `rate_hz`, no added
/// delay, spread offsets, for `duration_s` (priority 80; a bench's `--priority`
/// overrides it).
pub(super) fn star_scenario(n: usize, rate_hz: f64, duration_s: f64) -> String {
    let offsets: Vec<String> = (1..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / (n - 1).max(1) as f64;
            format!("[{:.4}, {:.4}]", 0.6 * a.cos(), 0.6 * a.sin())
        })
        .collect();
    format!(
        r#"name = "star{n}-{rate_hz}hz"
period_ms = {period_ms}
M = 1
duration_s = {duration_s}
seed = 3
[topology]
preset = "star:{n}"
[formation]
kind = "fixed"
offsets = [{offsets}]
[initial]
error_m = [0.01, -0.01]
[offsets]
policy = "spread"
[executor]
priority = 80
overrun = "skip"
on_fault = "abandon"
"#,
        period_ms = 1000.0 / rate_hz,
        offsets = offsets.join(", "),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::agent::Body as _;

    #[test]
    fn the_bench_packet_carries_h_plus_1_states_and_inputs() {
        let mut b = UnicycleBody::zeroed();
        fill(21, 7, &mut b).unwrap();
        b.check().unwrap();
        let [states, inputs] = content(&b);
        assert_eq!((states.len(), inputs.len()), (21 * 3 * 8, 21 * 2 * 8));
        assert!(fill(HORIZON_CAPACITY + 1, 0, &mut b).is_err());
    }

    #[test]
    fn the_star_is_a_seed_001_scenario_of_n_agents() {
        let text = star_scenario(5, 500.0, 2.0);
        let doc: toml::Table = toml::from_str(&text).unwrap();
        assert_eq!(doc["topology"]["preset"].as_str(), Some("star:5"));
        assert!(doc.get("model").is_none(), "{text}");
    }
}
