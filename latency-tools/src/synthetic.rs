//! A synthetic run for tests and demonstrations of the report: a leader on the
//! figure-eight (54) and two followers in the triangle formation (55)-(56), with packets,
//! delays, drops, a rejection, late releases, deadline misses and a skipped release.
//! Deterministic: the same arguments give the same records.

use agents::packet::Mode;
use agents::run_records::{
    AgeRecord, AgentInfo, AgentRecords, LoopPhases, PacketFate, PacketRecord, RunRecords,
    SampleRecord,
};

use crate::meta::{GainNorms, RunMeta};

/// Figure-eight (54).
fn figure_eight(t: f64) -> (f64, f64) {
    let s = t.sin();
    let d = 1.0 + s * s;
    (1.5 * s * t.cos() / d, 1.5 * t.cos() / d)
}

/// A small deterministic generator (xorshift64*), so the records need no RNG crate.
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Phase boundaries of a sample whose model step takes `step_ns`, as the loop records
/// them (wake-up bookkeeping, drain, step, publish and loan, plant, records).
fn loop_phases(step_ns: u64) -> LoopPhases {
    let step = step_ns as u32;
    LoopPhases {
        drain_ns: 300,
        step_ns: 1_000,
        publish_ns: 1_000 + step,
        plant_ns: 2_000 + step,
        records_ns: 2_200 + step,
        end_ns: 4_000 + step,
        ..LoopPhases::default()
    }
}

/// Three agents (star 0 -> 1, 0 -> 2), T = 20 ms, M = 3, over `duration_s` seconds.
pub fn synthetic_run(duration_s: f64) -> (RunMeta, RunRecords) {
    let n_samples = (duration_s * 1e9 / PERIOD_NS as f64) as u64;
    let mut noise = Noise(0x9E37_79B9_7F4A_7C15);
    let mut records: Vec<AgentRecords> = (0..3).map(|_| AgentRecords::default()).collect();
    for (i, rec) in records.iter_mut().enumerate() {
        let agent = i as u32;
        for k in 0..n_samples {
            // Agent 2 skips two releases once, as a stalled loop would.
            if agent == 2 && (k == 201 || k == 202) {
                continue;
            }
            rec.samples.push(sample(agent, k, &mut noise));
        }
    }
    leader_packets(&mut records, n_samples, &mut noise);
    ages_at_use(&mut records);
    let agents = (0..3u32)
        .map(|id| AgentInfo {
            id,
            depth: if id == 0 { 2 } else { 1 },
            horizon: if id == 0 { 3 * M } else { 0 },
            offset_ns: OFFSETS[id as usize],
            core: Some(id % 2),
            pid: Some(1000 + id),
            priority: Some(80),
        })
        .collect();
    (
        meta(duration_s),
        RunRecords {
            mode: Mode::Active,
            agents,
            records,
        },
    )
}

const PERIOD_NS: i64 = 20_000_000;
const M: u32 = 3;
const OFFSETS: [i64; 3] = [0, -5_000_000, -10_000_000];

/// Sample `k` of `agent`: on the formation around the figure-eight with a decaying error,
/// a late release now and then (and a stall of agent 2), CPU times with some noise.
fn sample(agent: u32, k: u64, noise: &mut Noise) -> SampleRecord {
    let formation = [(0.0, 0.0), (-0.5, -0.5), (-0.5, 0.5)];
    let period_ns = PERIOD_NS;
    let t_ns = k as i64 * period_ns + OFFSETS[agent as usize] + if k == 0 { 0 } else { period_ns };
    let t = t_ns as f64 * 1e-9;
    let (rx, ry) = figure_eight(t);
    let (rx2, ry2) = figure_eight(t + 1e-3);
    let heading = (ry2 - ry).atan2(rx2 - rx);
    let (ox, oy) = formation[agent as usize];
    let (fx, fy) = (
        heading.cos() * ox - heading.sin() * oy,
        heading.sin() * ox + heading.cos() * oy,
    );
    let decay = (-t / 1.5).exp();
    let e = [
        0.2 * decay * (3.0 * t).cos() + 1e-4 * (noise.next() - 0.5),
        0.15 * decay * (2.0 * t).sin(),
    ];
    let spike = k % 173 == 50;
    let lateness_ns = if spike {
        6_000_000 + 20_000_000 * (agent as i64)
    } else {
        (20_000.0 + 60_000.0 * noise.next().powi(4)) as i64
    };
    let lateness_ns = if agent == 2 && k == 203 {
        3 * period_ns + 1_000_000
    } else {
        lateness_ns
    };
    let cpu_law_ns = (3_000.0 + 1_000.0 * noise.next()) as u64;
    let cpu_prediction_ns = if agent == 2 {
        0
    } else {
        (12_000.0 + 5_000.0 * noise.next()) as u64
    };
    SampleRecord {
        agent,
        k,
        t_ns,
        state: [rx + fx + e[0], ry + fy + e[1], heading],
        input: [1.0 + 0.2 * (t).sin(), 0.5 * (0.7 * t).cos()],
        error: e,
        law_evals: 1 + if agent == 2 { 0 } else { 3 * M },
        zoh_steps: 1 + 2 * M,
        w_clips: u32::from(k == 77 && agent == 1),
        cpu_law_ns,
        cpu_prediction_ns,
        cpu_observer_ns: 0,
        cpu_executor_ns: 1_500 + (k % 7) * 100,
        horizon_miss: agent == 1 && k == 150,
        gamma_norm: 0.01 * (t).sin().abs(),
        prediction_error_m: if k < M as u64 {
            f64::NAN
        } else {
            1e-12 * noise.next()
        },
        lateness_ns,
        compute_wall_ns: cpu_law_ns + cpu_prediction_ns + 2_000,
        deadline_miss: spike && agent == 1,
        coasted: false,
        safe_stop: false,
        phases: loop_phases(cpu_law_ns + cpu_prediction_ns),
    }
}

/// Leader packets to both followers, delay up to M T; a drop every 97, one rejection.
fn leader_packets(records: &mut [AgentRecords], n_samples: u64, noise: &mut Noise) {
    let period_ns = PERIOD_NS;
    for k in 0..n_samples {
        let sample_ns = k as i64 * period_ns + if k == 0 { 0 } else { period_ns };
        for to in [1u32, 2] {
            let send_ns = sample_ns + 40_000;
            let recv_ns = send_ns + 15_000 + (10_000.0 * noise.next()) as i64;
            let delay_ns = (M as f64 * period_ns as f64 * 0.9 * noise.next()) as i64;
            let fate = if (k + to as u64).is_multiple_of(97) {
                PacketFate::Dropped
            } else if k == 123 && to == 2 {
                PacketFate::Rejected
            } else {
                PacketFate::Delivered
            };
            records[to as usize].packets.push(PacketRecord {
                from: 0,
                to,
                sample_ns,
                send_ns,
                recv_ns,
                visible_ns: recv_ns + delay_ns,
                fate,
            });
        }
    }
}

/// Age at use: each follower sample uses the newest visible leader packet.
fn ages_at_use(records: &mut [AgentRecords]) {
    for to in [1usize, 2] {
        let visible: Vec<(i64, i64)> = records[to]
            .packets
            .iter()
            .filter(|p| p.fate == PacketFate::Delivered)
            .map(|p| (p.visible_ns, p.sample_ns))
            .collect();
        let times: Vec<i64> = records[to].samples.iter().map(|s| s.t_ns).collect();
        for t_ns in times {
            let newest = visible
                .iter()
                .filter(|(v, _)| *v <= t_ns)
                .map(|(_, s)| *s)
                .max();
            if let Some(stamp) = newest {
                records[to].ages.push(AgeRecord {
                    to: to as u32,
                    from: 0,
                    t_ns,
                    age_ns: t_ns - stamp,
                });
            }
        }
    }
}

/// The run's meta: a wall plant clock, condition (26) and the heading limit, the reference.
fn meta(duration_s: f64) -> RunMeta {
    let mut meta = RunMeta::new(
        "synthetic-figure-eight",
        Mode::Active,
        PERIOD_NS as f64 * 1e-9,
        M,
    );
    meta.seed = 7;
    meta.duration_s = duration_s;
    meta.steady_after_s = duration_s / 2.0;
    meta.plant_clock = "wall".into();
    meta.condition_26_a_priori = 0.8 + 2.0 * (0.02f64 * 10.0 / 2.0).sin() * 0.3;
    meta.condition_26_a_priori_ok = meta.condition_26_a_priori < 1.0;
    meta.gains = vec![GainNorms::diag(0.8, 0.7); 3];
    meta.v_star_mps = 0.1 * 1.7 / (2.0 * 0.02);
    meta.v_peak_mps = 2.1;
    meta.reference = (0..=(duration_s * 20.0) as usize)
        .map(|i| {
            let t = i as f64 / 20.0;
            let (x, y) = figure_eight(t);
            (t, x, y)
        })
        .collect();
    meta
}
