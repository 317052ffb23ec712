//! A deterministic simulator of a whole formation in virtual time.
//!
//! Time is integer nanoseconds. Agent i samples at `kT + eps_i`; samples at the same
//! instant run in agent order. Each agent integrates its own unicycle plant exactly, calls
//! the same [`Controller`] the real-time processes call, and its packet travels every
//! outgoing edge through a seeded [`DelayLine`]. Same inputs and seed, same run.

use crate::controller::{Controller, stamp_packet};
use crate::instrument::CpuClock;
use crate::model::{Input, State, zoh_step};
use crate::network::{DelayLine, LineCounters, LinkModel, Release};
use crate::packet::{OwnedPacket, PacketView};
use crate::plan::Plan;
use crate::record::{AgeRecord, AgentInfo, AgentRecords, PacketFate, PacketRecord, RunRecords};

/// Everything a simulation needs besides the plan.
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

/// The delay line and packet buffers of one edge.
struct EdgeState {
    from: usize,
    to: usize,
    line: DelayLine,
    pool: Vec<OwnedPacket>,
    /// Index into the receiver's inbox.
    slot_at_receiver: usize,
}

/// What a simulation produced.
#[derive(Clone, Debug)]
pub struct SimOutput {
    pub records: RunRecords,
    /// Counters per edge `(from, to)`.
    pub edges: Vec<(usize, usize, LineCounters)>,
    /// Plant state of each agent at the end.
    pub final_states: Vec<State>,
}

/// Runs the formation from t = 0 to `duration_ns`.
pub fn simulate(cfg: &SimConfig, clock: &impl CpuClock) -> SimOutput {
    let plan = &cfg.plan;
    let n = plan.agents();
    let period = plan.period_ns;
    let mut controllers: Vec<Controller> = (0..n).map(|i| Controller::new(plan, i)).collect();
    let mut plants = cfg.initial.clone();
    let mut edges: Vec<EdgeState> = Vec::new();
    for (to, c) in controllers.iter().enumerate() {
        for (slot, &(from, _)) in c.parents().iter().enumerate() {
            let model = cfg
                .links
                .iter()
                .find(|&&(f, t, _)| f == from && t == to)
                .map_or(LinkModel::IDEAL, |&(_, _, m)| m);
            let line = DelayLine::new(
                model,
                cfg.seed,
                from as u32,
                to as u32,
                plan.bound_ns(),
                plan.m + 4,
            );
            let pool = (0..line.capacity()).map(|_| OwnedPacket::new()).collect();
            edges.push(EdgeState {
                from,
                to,
                line,
                pool,
                slot_at_receiver: slot,
            });
        }
    }
    let mut inboxes: Vec<Vec<Option<OwnedPacket>>> = controllers
        .iter()
        .map(|c| vec![None; c.parents().len()])
        .collect();
    let samples_per_agent = (cfg.duration_ns / period + 1) as usize;
    let mut records: Vec<AgentRecords> = (0..n)
        .map(|i| AgentRecords {
            samples: Vec::with_capacity(samples_per_agent),
            packets: Vec::with_capacity(samples_per_agent * plan.topology.parents(i).len()),
            ages: Vec::with_capacity(samples_per_agent * plan.topology.parents(i).len()),
        })
        .collect();
    let mut outgoing = OwnedPacket::new();

    // Events in time order: (instant, agent). Samples at one instant run in agent order.
    let mut next_k = vec![0u64; n];
    while let Some((t, i)) = (0..n)
        .map(|i| (next_k[i] as i64 * period + cfg.offsets_ns[i], i))
        .filter(|&(t, _)| t < cfg.duration_ns)
        .min()
    {
        let k = next_k[i];
        next_k[i] += 1;

        // Deliver what became visible on each incoming edge.
        for e in edges.iter_mut().filter(|e| e.to == i) {
            let (pool, inbox_slot) = (&e.pool, &mut inboxes[i][e.slot_at_receiver]);
            let mut delivered = None;
            e.line.release(t, |slot, how| delivered = Some((slot, how)));
            if let Some((slot, how)) = delivered {
                let p = &pool[slot];
                inbox_slot
                    .get_or_insert_with(OwnedPacket::new)
                    .copy_from(&p.view());
                records[i].packets.push(PacketRecord {
                    from: e.from as u32,
                    to: i as u32,
                    sample_ns: p.sample_ns,
                    send_ns: p.send_ns,
                    recv_ns: if how == Release::Forced { t } else { p.send_ns },
                    visible_ns: t,
                    fate: PacketFate::Delivered,
                });
            }
        }
        for (slot, held) in inboxes[i].iter().enumerate() {
            if let Some(p) = held {
                records[i].ages.push(AgeRecord {
                    to: i as u32,
                    from: controllers[i].parents()[slot].0 as u32,
                    t_ns: t,
                    age_ns: t - p.sample_ns,
                });
            }
        }

        // Sample, compute, publish.
        let x = plants[i];
        let views: Vec<Option<PacketView<'_>>> = inboxes[i]
            .iter()
            .map(|p| p.as_ref().map(OwnedPacket::view))
            .collect();
        let out = controllers[i].step(k, t, x, &views, outgoing.slots(), clock);
        stamp_packet(&mut outgoing, i, k, t, plan.mode, out.meta);
        for e in edges.iter_mut().filter(|e| e.from == i) {
            if let Some(slot) = e.line.push(k, t, t, t) {
                e.pool[slot].copy_from(&outgoing.view());
            }
        }
        records[i].samples.push(out.record(i, k, t, x));

        // The true plant holds the input for one period.
        let applied = Input::new(out.input.v * cfg.mismatch[0], out.input.w * cfg.mismatch[1]);
        plants[i] = zoh_step(x, applied, plan.law.period_s, plan.law.l);
    }

    let agents = (0..n)
        .map(|i| AgentInfo {
            id: i as u32,
            depth: plan.topology.depth(i) as u32,
            horizon: controllers[i].horizon() as u32,
            offset_ns: cfg.offsets_ns[i],
            core: None,
            pid: None,
            priority: None,
        })
        .collect();
    SimOutput {
        records: RunRecords {
            mode: plan.mode,
            agents,
            records,
        },
        edges: edges
            .iter()
            .map(|e| (e.from, e.to, e.line.counters()))
            .collect(),
        final_states: plants,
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
            LawParams {
                period_s: 0.02,
                l: 0.1,
                w_max: 10.0,
            },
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
            let out = simulate(
                &config(
                    topo,
                    Formation::triangle(),
                    Mode::Active,
                    HorizonRule::Paper,
                    true,
                ),
                &NoClock,
            );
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
                let ideal = simulate(
                    &config(
                        topo,
                        formation.clone(),
                        Mode::Active,
                        HorizonRule::Paper,
                        false,
                    ),
                    &NoClock,
                );
                let delayed = simulate(
                    &config(
                        topo,
                        formation.clone(),
                        Mode::Active,
                        HorizonRule::Paper,
                        true,
                    ),
                    &NoClock,
                );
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
            let active = simulate(
                &config(
                    topo,
                    Formation::triangle(),
                    Mode::Active,
                    HorizonRule::Paper,
                    true,
                ),
                &NoClock,
            );
            let observer = simulate(
                &config(
                    topo,
                    Formation::triangle(),
                    Mode::Observer,
                    HorizonRule::Paper,
                    true,
                ),
                &NoClock,
            );
            let d = max_input_diff(&active, &observer);
            assert!(d < 1e-9, "{topo}: observer inputs differ by {d}");
            assert_eq!(misses(&observer), 0);
        }
    }

    #[test]
    fn no_compensation_is_clearly_worse_under_delay() {
        let after = 6_500_000_000;
        let active = simulate(
            &config(
                "chain:3",
                Formation::triangle(),
                Mode::Active,
                HorizonRule::Paper,
                true,
            ),
            &NoClock,
        );
        let none = simulate(
            &config(
                "chain:3",
                Formation::triangle(),
                Mode::None,
                HorizonRule::Paper,
                true,
            ),
            &NoClock,
        );
        let (a, b) = (
            steady_error_max(&active, after),
            steady_error_max(&none, after),
        );
        assert!(a < 1e-3, "active steady error {a}");
        assert!(b > 10.0 * a && b > 1e-2, "none {b} vs active {a}");
    }
}
