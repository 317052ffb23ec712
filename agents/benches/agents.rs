//! Criterion benchmarks of the control code: one law evaluation, one sample with a
//! prediction horizon of 50, one step of `bench scale`'s star leader and follower (the
//! control code whose CPU `bench scale` reports), the simulator's throughput in
//! agent-samples per second, and what recording the schedule adds to a sample.
//!
//! Run: `cargo bench -p agents` (short: `-- --warm-up-time 1 --measurement-time 3`).

use std::hint::black_box;
use std::io::Write as _;

use agents::agent::{Agent as _, Model as _, Sample, Stamped, boxed_zeroed};
use agents::controller::Controller;
use agents::formation::Formation;
use agents::instrument::{CpuClock, MonotonicClock, NoClock, ThreadCpuClock};
use agents::kinematics::State;
use agents::laws::{Gain, LawParams, NeighbourTerm, follower_law, leader_law};
use agents::packet::{Mode, OwnedPacket, UnicycleBody};
use agents::plan::Plan;
use agents::reference::Reference;
use agents::runner::{Chunk, Chunked, Discard};
use agents::scenario::default_scenario;
use agents::sim;
use agents::topology::{HorizonRule, Topology};
use agents::unicycle::sim::{SimConfig, simulate, simulate_into, unicycle_run};
use agents::unicycle::{Unicycle, UnicycleConfig, UnicycleRecord};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector2;

/// The paper's constants: T = 20 ms, l = 0.1 m, w_max = 10 rad/s.
fn law() -> LawParams {
    LawParams::new(0.02, 0.1, 10.0)
}

fn neighbour(weight: f64, y: f64) -> NeighbourTerm {
    NeighbourTerm {
        weight,
        y_now: Vector2::new(0.0, y),
        y_next: Vector2::new(0.01, y),
        rho_now: Vector2::new(-0.5, -0.5),
        rho_next: Vector2::new(-0.5, -0.49),
    }
}

fn laws(c: &mut Criterion) {
    let mut g = c.benchmark_group("law");
    let x = State::new(0.05, 1.46, 0.1);
    g.bench_function("leader", |b| {
        b.iter(|| {
            leader_law(
                black_box(&law()),
                black_box(Gain::PAPER),
                black_box(x),
                black_box(0.3),
                true,
                black_box(Vector2::new(0.0, 1.5)),
                black_box(Vector2::new(0.02, 1.5)),
            )
        })
    });
    let one = [neighbour(1.0, 1.5)];
    let two = [neighbour(0.5, 1.5), neighbour(0.5, 1.0)];
    let follower = State::new(-0.49, 0.97, 0.1);
    for (name, terms) in [
        ("follower/1 neighbour", &one[..]),
        ("follower/2 neighbours", &two[..]),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                follower_law(
                    black_box(&law()),
                    black_box(Gain::PAPER),
                    black_box(follower),
                    black_box(0.3),
                    true,
                    black_box(terms),
                )
            })
        });
    }
    g.finish();
}

/// The leader of `chain:4` with M = 10 under the paper's rule: H_0 = (4 + 1) 10 = 50.
fn horizon_50_plan() -> Plan {
    let topology = Topology::preset("chain:4").unwrap();
    Plan::new(
        20_000_000,
        law(),
        10,
        Mode::Active,
        HorizonRule::Paper,
        topology,
        vec![Gain::PAPER; 4],
        Formation::Fixed {
            offsets: vec![[0.0, -0.5], [0.0, -1.0], [0.0, -1.5]],
        },
        Reference::figure_eight(),
    )
}

fn prediction(c: &mut Criterion) {
    let plan = horizon_50_plan();
    let mut leader = Controller::new(&plan, 0);
    assert_eq!(leader.horizon(), 50);
    let mut packet = OwnedPacket::new();
    // A sample after the start moment ts = d_0 M T = 0.8 s, so the law is active.
    let k = 100u64;
    let t_ns = k as i64 * plan.period_ns;
    let x = State::new(0.02, 1.48, -0.05);
    let out = leader.step(k, t_ns, x, &[], packet.slots(), &NoClock);
    assert_eq!(out.meta.len, 51, "the whole horizon is predicted");
    c.bench_function("controller step, leader, horizon 50", |b| {
        b.iter(|| {
            leader.step(
                black_box(k),
                black_box(t_ns),
                black_box(x),
                &[],
                packet.slots(),
                &NoClock,
            )
        })
    });
}

/// `bench scale`'s star of two at 1 kHz, as `star_scenario` in
/// `executor/src/cmd/bench/load.rs` writes it (the leader and one follower, M = 1).
const STAR2_1KHZ: &str = r#"name = "star2-1000hz"
period_ms = 1
M = 1
duration_s = 30
seed = 3
[topology]
preset = "star:2"
[formation]
kind = "fixed"
offsets = [[0.6000, -0.0000]]
[initial]
error_m = [0.01, -0.01]
[offsets]
policy = "spread"
"#;

/// The star's model, built from the scenario as an agent process builds it.
fn star2_model() -> Unicycle {
    let s = agents::scenario::parse("bench star:2", STAR2_1KHZ).expect("the bench's star parses");
    let cfg = s.sim_config(vec![0, 500_000]);
    Unicycle::new(UnicycleConfig {
        plan: cfg.plan,
        initial: cfg.initial,
        mismatch: cfg.mismatch,
    })
}

/// What `iters` consecutive steps of agent `id` of the star cost: the wall time of the
/// whole `Agent::step` (`whole: true`), or the sum of the phases the step records with
/// the monotonic clock as an agent process does (law + prediction + observer, the
/// `cpu_per_sample.total` of `bench scale` and `summary.json`). The plant advances and
/// the follower's leader packet is written between steps, outside the timing.
fn star_steps(model: &Unicycle, id: usize, iters: u64, whole: bool) -> std::time::Duration {
    let period_ns = model.period_ns();
    let mut leader = model.agent(0);
    let mut agent = model.agent(id);
    let (mut x_leader, mut x) = (model.config().initial[0], model.config().initial[id]);
    let mut leader_body = boxed_zeroed::<UnicycleBody>();
    let mut out = boxed_zeroed::<UnicycleBody>();
    let mut total_ns = 0u64;
    for k in 0..iters {
        let now = Sample {
            k,
            t_ns: k as i64 * period_ns,
        };
        if id != 0 {
            let s = leader.step(now, &x_leader, &[], &mut leader_body, &NoClock);
            x_leader = model.plant(0, &x_leader, &s.input, period_ns);
        }
        let packet = Stamped {
            from: 0,
            sample_index: k,
            sample_ns: now.t_ns,
            send_ns: now.t_ns,
            body: &*leader_body,
        };
        let inbox = [Some(packet)];
        let inbox = if id == 0 { &inbox[..0] } else { &inbox[..] };
        let start = std::time::Instant::now();
        let step = agent.step(now, &x, black_box(inbox), &mut out, &MonotonicClock);
        let wall_ns = start.elapsed().as_nanos() as u64;
        total_ns += if whole { wall_ns } else { step.cpu_ns };
        black_box(&out);
        x = model.plant(id, &x, &step.input, period_ns);
    }
    std::time::Duration::from_nanos(total_ns)
}

fn star_step(c: &mut Criterion) {
    let model = star2_model();
    let mut g = c.benchmark_group("star:2 at 1 kHz, one step");
    for (name, id) in [("leader", 0), ("follower", 1)] {
        g.bench_function(format!("{name}, whole step"), |b| {
            b.iter_custom(|iters| star_steps(&model, id, iters, true))
        });
        g.bench_function(
            format!("{name}, as recorded (law + prediction + observer)"),
            |b| b.iter_custom(|iters| star_steps(&model, id, iters, false)),
        );
    }
    g.finish();
}

fn simulator(c: &mut Criterion) {
    let s = default_scenario();
    let n = s.plan.agents() as i64;
    let offsets: Vec<i64> = (0..n).map(|i| i * s.plan.period_ns / n).collect();
    let cfg: SimConfig = s.sim_config(offsets);
    let samples: usize = simulate(&cfg, &NoClock)
        .records
        .records
        .iter()
        .map(|r| r.samples.len())
        .sum();
    let mut g = c.benchmark_group("simulate default scenario");
    g.throughput(Throughput::Elements(samples as u64));
    g.sample_size(10);
    g.bench_function("no cpu clock", |b| {
        b.iter(|| simulate(black_box(&cfg), &NoClock))
    });
    // Thread CPU time per run: what a loaded, shared host cannot inflate.
    g.bench_function("cpu time, no cpu clock", |b| {
        b.iter_custom(|iters| {
            let c0 = ThreadCpuClock.now_ns();
            for _ in 0..iters {
                black_box(simulate(black_box(&cfg), &NoClock));
            }
            std::time::Duration::from_nanos(ThreadCpuClock.now_ns() - c0)
        })
    });
    // The generic simulator streaming into a bounded sink that formats every sample row
    // (what `phalanx simulate` pays for `trajectories.csv`, without the disk).
    let (model, setup) = unicycle_run(&cfg);
    g.bench_function("cpu time, streamed as csv rows", |b| {
        b.iter_custom(|iters| {
            let c0 = ThreadCpuClock.now_ns();
            for _ in 0..iters {
                let mut out = std::io::sink();
                let mut sink = Chunked::new(4096, |c: Chunk<'_, UnicycleRecord>| {
                    for s in c.samples {
                        s.values(&mut |v| {
                            let _ = write!(out, "{v},");
                        });
                        let _ = writeln!(out);
                    }
                });
                black_box(sim::run(&model, &setup, &NoClock, &mut sink));
                sink.finish();
            }
            std::time::Duration::from_nanos(ThreadCpuClock.now_ns() - c0)
        })
    });
    // What `phalanx simulate` pays: the thread CPU clock read around each kind of work.
    g.bench_function("thread cpu clock", |b| {
        b.iter(|| simulate(black_box(&cfg), &ThreadCpuClock))
    });
    g.finish();
}

/// The simulation core at `phalanx simulate --duration 4000`'s size (default scenario,
/// 600 k agent-samples): `simulate_into` into a sink that keeps nothing, without a
/// clock and with the monotonic clock `phalanx simulate` times the control code with.
/// Run: `cargo bench -p agents --bench agents -- 'simulation core'`.
fn simulation_core(c: &mut Criterion) {
    let mut s = default_scenario();
    s.duration_ns = 4_000_000_000_000;
    let n = s.plan.agents() as i64;
    let offsets: Vec<i64> = (0..n).map(|i| i * s.plan.period_ns / n).collect();
    let cfg: SimConfig = s.sim_config(offsets);
    let mut once = Discard::default();
    simulate_into(&cfg, &NoClock, &mut once);
    let samples = once.samples;
    let mut g = c.benchmark_group("simulation core, D = 4000 s");
    g.throughput(Throughput::Elements(samples));
    g.sample_size(10);
    g.bench_function("no clock", |b| {
        b.iter(|| {
            let mut sink = Discard::default();
            black_box(simulate_into(black_box(&cfg), &NoClock, &mut sink));
            sink.records
        })
    });
    g.bench_function("monotonic clock", |b| {
        b.iter(|| {
            let mut sink = Discard::default();
            black_box(simulate_into(black_box(&cfg), &MonotonicClock, &mut sink));
            sink.records
        })
    });
    g.finish();
}

/// What recording the schedule adds to a sample of an agent process: the hash of the
/// published body (the default scenario's leader, horizon 15: 16 entries, of which the
/// hash reads the used parts) and the row's words.
fn schedule_row(c: &mut Criterion) {
    use agents::agent::Body as _;
    use agents::replay::{ROW_WORDS, Row, body_hash, row_words};
    let mut body = UnicycleBody::zeroed();
    body.len = 16;
    body.mode = Mode::Active as u8;
    for (m, s) in body.states.iter_mut().take(16).enumerate() {
        *s = [m as f64, 0.5, 0.25];
    }
    let mut g = c.benchmark_group("schedule row");
    g.throughput(Throughput::Bytes(body.valid_bytes() as u64));
    g.bench_function("body hash, unicycle body of 16 entries", |b| {
        b.iter(|| body_hash(black_box(&body)))
    });
    let row = Row {
        k: 1234,
        lateness_ns: 56_000,
        compute_wall_ns: 310_000,
        body_hash: 7,
    };
    let mut words = [0u32; ROW_WORDS + 2];
    g.bench_function("row words, 2 neighbours", |b| {
        b.iter(|| row_words(black_box(&row), black_box(&[Some(1233), None]), &mut words))
    });
    g.finish();
}

criterion_group!(
    benches,
    laws,
    prediction,
    star_step,
    simulator,
    simulation_core,
    schedule_row
);
criterion_main!(benches);
