//! The platoon in virtual time, through the same sample loop the processes run.

use agents::agent::Model;
use agents::instrument::NoClock;
use agents::network::{DelayDistribution, LinkModel};
use agents::runner::{AgentLog, Collect};
use agents::sim::{self, NetworkSetup, Setup};
use platoon::{DEFAULT_SCENARIO, Platoon, PlatoonConfig, PlatoonRecord, PlatoonTable, Vehicle};

const PERIOD_NS: i64 = 10_000_000;
const M: i64 = 5;

fn model(compensate_age: bool) -> Platoon {
    let text = DEFAULT_SCENARIO
        .replace("compensate_age = true", &format!("compensate_age = {compensate_age}"));
    let st = executor::api::ScenarioText { name: "default.toml".into(), text };
    let table: PlatoonTable = st.model_table("platoon").unwrap();
    Platoon::new(PlatoonConfig { table, period_ns: PERIOD_NS, reach_ns: M * PERIOD_NS })
}

/// Every vehicle's records over `duration_s`, each follower's packets delayed uniformly
/// by up to 3 T and lost with probability `loss`, offsets spread over the period.
fn run(model: &Platoon, duration_s: f64, loss: f64) -> Vec<AgentLog<PlatoonRecord>> {
    run_with(model, duration_s, loss, Vec::new())
}

fn run_with(
    model: &Platoon,
    duration_s: f64,
    loss: f64,
    outages: Vec<sim::Outage>,
) -> Vec<AgentLog<PlatoonRecord>> {
    let n = model.agents();
    let link = LinkModel { delay: DelayDistribution::Uniform { min_ms: 0.0, max_ms: 30.0 }, loss };
    let setup = Setup {
        offsets_ns: (0..n as i64).map(|i| i * PERIOD_NS / n as i64).collect(),
        duration_ns: (duration_s * 1e9) as i64,
        network: NetworkSetup {
            links: (1..n).map(|i| (i - 1, i, link)).collect(),
            seed: 7,
            bound_ns: M * PERIOD_NS,
            in_flight: M as usize + 4,
            publish_ns: agents::network::publish_allowances_ns(None, n, PERIOD_NS),
        },
        outages,
    };
    let samples = (setup.duration_ns / PERIOD_NS + 1) as usize;
    let mut sink = Collect::with_capacity(n, samples, 1);
    sim::run(model, &setup, &NoClock, &mut sink);
    sink.agents
}

/// The largest |e_i| of any follower over the samples in `[from_s, to_s)`.
fn worst_spacing_error(logs: &[AgentLog<PlatoonRecord>], from_s: f64, to_s: f64) -> f64 {
    let window = (from_s * 1e9) as i64..(to_s * 1e9) as i64;
    logs[1..]
        .iter()
        .flat_map(|l| &l.samples)
        .filter(|s| window.contains(&s.t_ns))
        .map(|s| s.record.spacing_error_m.abs())
        .fold(0.0, f64::max)
}

fn vehicle(r: &PlatoonRecord) -> Vehicle {
    Vehicle { position: r.position, speed: r.speed, acceleration: r.acceleration }
}

/// The true spacing error of every follower at its last sample, from the states alone
/// (the predecessor's last sample moved on to the follower's instant under its command).
fn final_true_spacing_errors(model: &Platoon, logs: &[AgentLog<PlatoonRecord>]) -> Vec<f64> {
    let t = &model.config().table;
    let last: Vec<_> = logs.iter().map(|l| *l.samples.last().unwrap()).collect();
    last.windows(2)
        .map(|w| {
            let gap_s = (w[1].t_ns - w[0].t_ns) as f64 * 1e-9;
            let ahead = vehicle(&w[0].record).held(w[0].record.input, t.lag_s, gap_s);
            let me = vehicle(&w[1].record);
            ahead.position - me.position - t.length_m - t.standstill_m - t.headway_s * me.speed
        })
        .collect()
}

#[test]
fn the_spacing_errors_settle_after_the_leader_changes_speed() {
    let model = model(true);
    let logs = run(&model, 15.0, 0.1);
    let transient = worst_spacing_error(&logs, 0.0, 4.0);
    let settled = worst_spacing_error(&logs, 14.0, 15.0);
    eprintln!("spacing error: transient {transient:.4} m, settled {settled:.6} m");
    assert!(transient > 0.05, "the speed changes should disturb the spacing: {transient}");
    assert!(settled < 0.05 * transient, "{settled} m after {transient} m");
    assert!(logs.iter().flat_map(|l| &l.samples).all(|s| !s.record.safe_stop));
    // The commands stay within the actuation limits.
    let t = &model.config().table;
    let within = |u: f64| (-t.brake_mps2..=t.accel_mps2).contains(&u);
    assert!(logs.iter().flat_map(|l| &l.samples).all(|s| within(s.record.input)));
}

#[test]
fn without_age_compensation_the_same_delays_give_larger_spacing_errors() {
    let with = run(&model(true), 20.0, 0.1);
    let without = run(&model(false), 20.0, 0.1);
    let judge = |logs: &[_], compensate| {
        let e = final_true_spacing_errors(&model(compensate), logs);
        e.iter().map(|v: &f64| v.abs()).fold(0.0, f64::max)
    };
    let (e_with, e_without) = (judge(&with, true), judge(&without, false));
    let (t_with, t_without) =
        (worst_spacing_error(&with, 0.0, 20.0), worst_spacing_error(&without, 0.0, 20.0));
    eprintln!(
        "final true |e|: compensated {e_with:.2e} m, not {e_without:.4} m; worst judged |e|: {t_with:.4} m vs {t_without:.4} m"
    );
    assert!(e_without > 10.0 * e_with && e_without > 0.05, "{e_with} vs {e_without}");
}

#[test]
fn a_follower_stopped_for_half_a_second_resumes_and_the_platoon_closes_up_again() {
    let model = model(true);
    let outage = sim::Outage { agent: 3, from_ns: 3_000_000_000, to_ns: 3_500_000_000 };
    let logs = run_with(&model, 20.0, 0.1, vec![outage]);
    let during = |l: &AgentLog<PlatoonRecord>| {
        l.samples.iter().filter(|s| (outage.from_ns..outage.to_ns).contains(&s.t_ns)).count()
    };
    assert_eq!(during(&logs[3]), 0, "it sampled while stopped");
    let braked = logs[4].samples.iter().filter(|s| s.record.safe_stop).count();
    assert!(braked > 0, "its follower never ran out of its packets");
    let gap = worst_spacing_error(&logs, 3.5, 6.0);
    let settled = worst_spacing_error(&logs, 19.0, 20.0);
    eprintln!(
        "after the outage: |e| up to {gap:.3} m, at 19-20 s {settled:.4} m; vehicle 4 braked {braked} samples"
    );
    assert!(gap > 1.0 && settled < 0.05, "{gap} m -> {settled} m");
    // Nobody ran into the vehicle ahead: the gap e_i + r + h v_i stayed positive.
    let t = &model.config().table;
    let judged = logs[1..].iter().flat_map(|l| &l.samples).filter(|s| !s.record.safe_stop);
    let tightest = judged
        .map(|s| s.record.spacing_error_m + t.standstill_m + t.headway_s * s.record.speed)
        .fold(f64::INFINITY, f64::min);
    assert!(tightest > 0.0, "a gap of {tightest} m");
}
