//! Seed 001's formation in virtual time: the unicycle model through the one simulator
//! ([`crate::sim::run`]), with today's records ([`SampleRecord`]) and the shape a writer of
//! them needs before the first one.

use crate::agent::Model;
use crate::instrument::CpuClock;
use crate::kinematics::State;
use crate::network::{LineCounters, LinkModel};
use crate::plan::Plan;
use crate::run_records::{
    AgeRecord, AgentInfo, AgentRecords, PacketRecord, RunRecords, SampleRecord,
};
use crate::runner::{Logged, Sink};
use crate::sim::{NetworkSetup, Setup, last_sample, run};
use crate::unicycle::{Unicycle, UnicycleConfig, UnicycleRecord};

/// Everything a seed-001 simulation needs besides the plan.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    pub plan: Plan,
    /// `eps_i` per agent, ns, each in `[0, T)`.
    pub offsets_ns: Vec<i64>,
    /// Initial state per agent.
    pub initial: Vec<State>,
    /// The link model of each edge `from -> to`; edges not listed are ideal.
    pub links: Vec<(usize, usize, LinkModel)>,
    pub seed: u64,
    /// Samples are taken while `kT + eps_i < duration_ns`.
    pub duration_ns: i64,
    /// The true plant applies `(v * mismatch[0], w * mismatch[1])`: 1, 1 is the ideal model.
    pub mismatch: [f64; 2],
}

/// What a seed-001 simulation produced.
#[derive(Clone, Debug)]
pub struct SimOutput {
    pub records: RunRecords,
    /// Counters per edge `(from, to)`.
    pub edges: Vec<(usize, usize, LineCounters)>,
    /// Plant state of each agent at the end.
    pub final_states: Vec<State>,
}

/// Seed 001's model and the setup of its run in virtual time (the simulator's, and the
/// benchmarks').
pub fn unicycle_run(cfg: &SimConfig) -> (Unicycle, Setup) {
    let plan = &cfg.plan;
    let model = Unicycle::new(UnicycleConfig {
        plan: plan.clone(),
        initial: cfg.initial.clone(),
        mismatch: cfg.mismatch,
    });
    let setup = Setup {
        offsets_ns: cfg.offsets_ns.clone(),
        duration_ns: cfg.duration_ns,
        network: NetworkSetup {
            links: cfg.links.clone(),
            seed: cfg.seed,
            bound_ns: plan.bound_ns(),
            in_flight: plan.m + 4,
            // No budgets are declared here: the allowance is the lateness margin.
            publish_ns: crate::network::publish_allowances_ns(
                None,
                cfg.offsets_ns.len(),
                plan.period_ns,
            ),
        },
        outages: Vec::new(),
    };
    (model, setup)
}

/// What a writer of a seed-001 run's records needs to know before the first one.
#[derive(Clone, Debug, PartialEq)]
pub struct SimShape {
    /// Every agent, in order.
    pub agents: Vec<AgentInfo>,
    /// Per agent, the neighbours whose packets it receives.
    pub neighbours: Vec<Vec<u32>>,
    /// Per agent, the index of its last sample (None: it takes none).
    pub last_k: Vec<Option<u64>>,
    /// No record comes later than this after a record with a newer instant, ns: a packet
    /// is recorded when it becomes visible, at most the delay line's slots plus the bound
    /// M T after it was sent.
    pub lag_ns: i64,
}

/// The shape of [`simulate_into`]'s records for `cfg`.
pub fn shape(cfg: &SimConfig) -> SimShape {
    let (model, setup) = unicycle_run(cfg);
    let period = cfg.plan.period_ns;
    SimShape {
        agents: agent_infos(cfg, &model),
        neighbours: (0..model.agents())
            .map(|i| model.neighbours(i).iter().map(|&n| n as u32).collect())
            .collect(),
        last_k: cfg
            .offsets_ns
            .iter()
            .map(|&eps| last_sample(eps, period, cfg.duration_ns))
            .collect(),
        lag_ns: (setup.network.in_flight as i64 + 2) * period + setup.network.bound_ns,
    }
}

fn agent_infos(cfg: &SimConfig, model: &Unicycle) -> Vec<AgentInfo> {
    (0..cfg.plan.agents())
        .map(|i| AgentInfo {
            id: i as u32,
            depth: cfg.plan.topology.depth(i) as u32,
            horizon: model.horizon(i) as u32,
            offset_ns: cfg.offsets_ns[i],
            core: None,
            pid: None,
            priority: None,
        })
        .collect()
}

/// What a seed-001 run left besides its records.
#[derive(Clone, Debug)]
pub struct SimReport {
    /// Counters per edge `(from, to)`.
    pub edges: Vec<(usize, usize, LineCounters)>,
    /// Plant state of each agent at the end.
    pub final_states: Vec<State>,
}

/// Runs the seed-001 formation from t = 0 to `duration_ns`, streaming every record into
/// `sink` in time order (see [`shape`] for what comes when).
pub fn simulate_into<S: Sink<UnicycleRecord>>(
    cfg: &SimConfig,
    clock: &impl CpuClock,
    sink: &mut S,
) -> SimReport {
    let (model, setup) = unicycle_run(cfg);
    let report = run(&model, &setup, clock, sink);
    SimReport {
        edges: report.edges,
        final_states: report.final_states,
    }
}

/// Runs the seed-001 formation from t = 0 to `duration_ns` and keeps every record.
pub fn simulate(cfg: &SimConfig, clock: &impl CpuClock) -> SimOutput {
    let plan = &cfg.plan;
    let n = plan.agents();
    let samples_per_agent = (cfg.duration_ns / plan.period_ns + 1) as usize;
    let (model, _) = unicycle_run(cfg);
    let mut sink = Records(
        (0..n)
            .map(|i| {
                let parents = model.neighbours(i).len();
                AgentRecords {
                    samples: Vec::with_capacity(samples_per_agent),
                    packets: Vec::with_capacity(samples_per_agent * parents),
                    ages: Vec::with_capacity(samples_per_agent * parents),
                }
            })
            .collect(),
    );
    let report = simulate_into(cfg, clock, &mut sink);
    SimOutput {
        records: RunRecords {
            mode: plan.mode,
            agents: agent_infos(cfg, &model),
            records: sink.0,
        },
        edges: report.edges,
        final_states: report.final_states,
    }
}

/// Seed 001's records as the runs and reports read them, per agent.
struct Records(Vec<AgentRecords>);

impl Sink<UnicycleRecord> for Records {
    fn sample(&mut self, r: &Logged<UnicycleRecord>) {
        self.0[r.agent as usize].samples.push(SampleRecord::from(r));
    }
    fn packet(&mut self, r: &PacketRecord) {
        self.0[r.to as usize].packets.push(*r);
    }
    fn age(&mut self, r: &AgeRecord) {
        self.0[r.to as usize].ages.push(*r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formation::Formation;
    use crate::instrument::NoClock;
    use crate::laws::{Gain, LawParams};
    use crate::network::DelayDistribution;
    use crate::packet::Mode;
    use crate::reference::Reference;
    use crate::topology::{HorizonRule, Topology};

    const T: i64 = 20_000_000;

    fn config(
        topology: &str,
        formation: Formation,
        mode: Mode,
        rule: HorizonRule,
        delayed: bool,
    ) -> SimConfig {
        let topology = Topology::preset(topology).unwrap();
        let n = topology.len();
        let plan = Plan::new(
            T,
            LawParams::new(0.02, 0.1, 10.0),
            5,
            mode,
            rule,
            topology.clone(),
            vec![Gain::PAPER; n],
            formation,
            Reference::figure_eight(),
        );
        let links = if delayed {
            topology
                .edges()
                .iter()
                .map(|e| {
                    (
                        e.from,
                        e.to,
                        LinkModel {
                            delay: DelayDistribution::Uniform {
                                min_ms: 0.0,
                                max_ms: 100.0,
                            },
                            loss: 0.1,
                        },
                    )
                })
                .collect()
        } else {
            Vec::new()
        };
        let mut initial = vec![State::new(0.0, 1.5, 0.0)];
        for i in 1..n {
            let rho = plan.formation.rho0(i, 0.0, plan.ts_s(), 0.0);
            initial.push(State::new(rho.x + 0.05, 1.5 + rho.y - 0.04, 0.1));
        }
        SimConfig {
            plan,
            offsets_ns: (0..n as i64).map(|i| (i * 7_300_000) % T).collect(),
            initial,
            links,
            seed: 42,
            duration_ns: 8_000_000_000,
            mismatch: [1.0, 1.0],
        }
    }

    fn inputs(out: &SimOutput) -> Vec<Vec<[f64; 2]>> {
        out.records
            .records
            .iter()
            .map(|r| r.samples.iter().map(|s| s.input).collect())
            .collect()
    }

    fn max_input_diff(a: &SimOutput, b: &SimOutput) -> f64 {
        let (a, b) = (inputs(a), inputs(b));
        let mut worst: f64 = 0.0;
        for (ra, rb) in a.iter().zip(&b) {
            assert_eq!(ra.len(), rb.len());
            for (x, y) in ra.iter().zip(rb) {
                worst = worst.max((x[0] - y[0]).abs()).max((x[1] - y[1]).abs());
            }
        }
        worst
    }

    fn misses(out: &SimOutput) -> usize {
        out.records
            .records
            .iter()
            .flat_map(|r| &r.samples)
            .filter(|s| s.horizon_miss)
            .count()
    }

    /// The simulation of `config` with the paper's horizons.
    fn run(topology: &str, formation: Formation, mode: Mode, delayed: bool) -> SimOutput {
        let cfg = config(topology, formation, mode, HorizonRule::Paper, delayed);
        simulate(&cfg, &NoClock)
    }

    fn steady_error_max(out: &SimOutput, after_ns: i64) -> f64 {
        out.records
            .records
            .iter()
            .flat_map(|r| &r.samples)
            .filter(|s| s.t_ns >= after_ns)
            .map(|s| s.error[0].hypot(s.error[1]))
            .fold(0.0, f64::max)
    }

    #[test]
    fn predicted_states_equal_the_states_later_reached() {
        for topo in ["star:3", "chain:3"] {
            let out = run(topo, Formation::triangle(), Mode::Active, true);
            let errs: Vec<f64> = out
                .records
                .records
                .iter()
                .flat_map(|r| &r.samples)
                .map(|s| s.prediction_error_m)
                .filter(|e| !e.is_nan())
                .collect();
            assert!(errs.len() > 300, "{topo}: too few predictions checked");
            let worst = errs.iter().cloned().fold(0.0, f64::max);
            assert!(worst < 1e-9, "{topo}: prediction error {worst} m");
        }
    }

    #[test]
    fn inputs_do_not_depend_on_the_delay_realisation() {
        for topo in ["star:3", "chain:3"] {
            for formation in [Formation::triangle(), Formation::surround()] {
                let ideal = run(topo, formation.clone(), Mode::Active, false);
                let delayed = run(topo, formation.clone(), Mode::Active, true);
                let forced: u64 = delayed.edges.iter().map(|e| e.2.forced + e.2.dropped).sum();
                assert!(forced > 0, "the delayed network dropped or held nothing");
                let d = max_input_diff(&ideal, &delayed);
                assert!(d < 1e-9, "{topo} {formation:?}: inputs differ by {d}");
                assert_eq!(misses(&delayed), 0);
            }
        }
    }

    #[test]
    fn minimal_horizon_gives_the_paper_inputs_and_one_less_misses() {
        let paper = simulate(
            &config(
                "chain:4",
                Formation::Fixed {
                    offsets: vec![[-0.5, 0.0], [-1.0, 0.0], [-1.5, 0.0]],
                },
                Mode::Active,
                HorizonRule::Paper,
                true,
            ),
            &NoClock,
        );
        let minimal_cfg = config(
            "chain:4",
            Formation::Fixed {
                offsets: vec![[-0.5, 0.0], [-1.0, 0.0], [-1.5, 0.0]],
            },
            Mode::Active,
            HorizonRule::Minimal,
            true,
        );
        let minimal = simulate(&minimal_cfg, &NoClock);
        assert!(max_input_diff(&paper, &minimal) < 1e-9);
        assert_eq!(misses(&minimal), 0);
        let mut short = minimal_cfg.clone();
        for h in short.plan.horizons.iter_mut().filter(|h| **h > 0) {
            *h -= 1;
        }
        let short = simulate(&short, &NoClock);
        assert!(misses(&short) > 0, "a horizon one sample short must miss");
    }

    #[test]
    fn observer_baseline_reproduces_the_active_inputs() {
        for topo in ["star:3", "chain:3"] {
            let active = run(topo, Formation::triangle(), Mode::Active, true);
            let observer = run(topo, Formation::triangle(), Mode::Observer, true);
            let d = max_input_diff(&active, &observer);
            assert!(d < 1e-9, "{topo}: observer inputs differ by {d}");
            assert_eq!(misses(&observer), 0);
        }
    }

    #[test]
    fn no_compensation_is_clearly_worse_under_delay() {
        let after = 6_500_000_000;
        let active = run("chain:3", Formation::triangle(), Mode::Active, true);
        let none = run("chain:3", Formation::triangle(), Mode::None, true);
        let (a, b) = (
            steady_error_max(&active, after),
            steady_error_max(&none, after),
        );
        assert!(a < 1e-3, "active steady error {a}");
        assert!(b > 10.0 * a && b > 1e-2, "none {b} vs active {a}");
    }
}
