//! A deterministic simulator of a whole network of agents in virtual time.
//!
//! Time is integer nanoseconds. Agent i samples at `kT + eps_i`; samples at the same
//! instant run in agent order. Every agent is a [`Runner`], the same sample loop the
//! real-time agent processes run, over a simulated network: its packets travel every
//! outgoing edge through a seeded [`DelayLine`], and its plant is the ideal one (exact per
//! sample index). Same inputs and seed, same run. [`run`] simulates any [`Model`];
//! [`simulate`] is seed 001's run with today's records.

use crate::agent::{Body, Model, Stamped, boxed_zeroed};
use crate::instrument::CpuClock;
use crate::model::State;
use crate::network::{DelayLine, LineCounters, LinkModel, Release};
use crate::plan::Plan;
use crate::record::{
    AgeRecord, AgentInfo, AgentRecords, PacketFate, PacketRecord, RunRecords, SampleRecord,
};
use crate::runner::{
    Logged, Next, Runner, RunnerConfig, RunnerStats, Sink, Stamp, Transport, VirtualClock,
    with_newest,
};
use crate::runner::{OverrunPolicy, PlantClock};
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

/// The simulated network of a run: per-edge delay and loss, and the bound every
/// [`DelayLine`] keeps.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkSetup {
    /// The link model of each edge `from -> to`; edges not listed are ideal.
    pub links: Vec<(usize, usize, LinkModel)>,
    pub seed: u64,
    /// The newest visible packet is never older than this (Assumption (1): M T), ns.
    pub bound_ns: i64,
    /// Packets one edge holds in flight.
    pub in_flight: usize,
}

/// A run of any model in virtual time.
#[derive(Clone, Debug, PartialEq)]
pub struct Setup {
    /// `eps_i` per agent, ns, each in `[0, T)`.
    pub offsets_ns: Vec<i64>,
    /// Samples are taken while `kT + eps_i < duration_ns`.
    pub duration_ns: i64,
    pub network: NetworkSetup,
    /// Agents that stop and are restarted.
    pub outages: Vec<Outage>,
}

/// Agent `agent` takes no sample in `[from_ns, to_ns)`; at its first release from `to_ns`
/// on it resumes ([`Runner::resume`]) from the body it last published, as a restarted
/// process does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Outage {
    pub agent: usize,
    pub from_ns: i64,
    pub to_ns: i64,
}

/// What a run left besides its records (which went to the sink).
#[derive(Clone, Debug)]
pub struct Report<S> {
    /// Counters per edge `(from, to)`.
    pub edges: Vec<(usize, usize, LineCounters)>,
    /// Plant state of each agent one period after its last sample.
    pub final_states: Vec<S>,
    /// What each agent's loop counted (its last incarnation, after an outage).
    pub stats: Vec<RunnerStats>,
}

/// Runs every agent of `model` from t = 0 to `setup.duration_ns`, each through the one
/// sample loop, streaming records into `sink`. `cpu` times the model's own phases.
pub fn run<M, C, S>(model: &M, setup: &Setup, cpu: &C, sink: &mut S) -> Report<M::State>
where
    M: Model,
    C: CpuClock,
    S: Sink<M::Record>,
{
    let n = model.agents();
    let configs: Vec<RunnerConfig> = (0..n)
        .map(|id| RunnerConfig {
            id,
            offset_ns: setup.offsets_ns[id],
            deadline_ns: model.period_ns(),
            overrun: OverrunPolicy::Skip,
            plant_clock: PlantClock::Ideal,
        })
        .collect();
    let mut runners: Vec<Runner<'_, M>> = configs.iter().map(|&c| Runner::new(model, c)).collect();
    let mut network = Network::<M::Body>::new(model, &setup.network);
    let clock = VirtualClock(cpu);

    // Events in time order: (instant, agent). Samples at one instant run in agent order.
    let mut next_k: Vec<Option<u64>> = vec![Some(0); n];
    while let Some((t, i)) = (0..n)
        .filter_map(|i| next_k[i].map(|k| (runners[i].release_ns(k), i)))
        .filter(|&(t, _)| t < setup.duration_ns)
        .min()
    {
        let k = next_k[i].expect("only agents with a next sample are picked");
        if let Some(o) = setup
            .outages
            .iter()
            .find(|o| o.agent == i && (o.from_ns..o.to_ns).contains(&t))
        {
            let back = first_release_from(o.to_ns, &configs[i], model.period_ns());
            if let Some(last) = network.last_published(i) {
                runners[i] = Runner::resume(model, configs[i], back, &last);
            }
            next_k[i] = Some(back);
            continue;
        }
        let mut port = Port {
            net: &mut network,
            me: i,
        };
        next_k[i] = match runners[i].sample(k, t, &mut port, &clock, sink) {
            Next::Sample { k, .. } => Some(k),
            Next::Stop => None,
        };
    }

    let final_states = runners
        .iter_mut()
        .zip(&next_k)
        .map(|(r, k)| {
            let k = k.unwrap_or(0);
            r.plant_state(k)
        })
        .collect();
    Report {
        edges: network.counters(),
        final_states,
        stats: runners.iter().map(|r| *r.stats()).collect(),
    }
}

/// The first sample index whose release `kT + eps_i` is at or after `t_ns`.
fn first_release_from(t_ns: i64, cfg: &RunnerConfig, period_ns: i64) -> u64 {
    let since = (t_ns - cfg.offset_ns).max(0);
    (since as u64).div_ceil(period_ns as u64)
}

/// Seed 001's model and the setup of its run in virtual time.
fn unicycle_run(cfg: &SimConfig) -> (Unicycle, Setup) {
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

/// The index of the last sample `k` with `kT + eps < duration` (samples are taken while
/// the release is before the end), if there is one.
pub fn last_sample(offset_ns: i64, period_ns: i64, duration_ns: i64) -> Option<u64> {
    (duration_ns > offset_ns && period_ns > 0)
        .then(|| ((duration_ns - offset_ns - 1) / period_ns) as u64)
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

/// The sender's stamps of a body in the network.
#[derive(Clone, Copy, Debug, Default)]
struct Header {
    from: usize,
    sample_index: u64,
    sample_ns: i64,
    send_ns: i64,
}

/// Published bodies, each stored once however many edges carry it, with a count of the
/// edges that hold it (in flight or visible). Sized at the start; nothing allocates after.
struct Pool<B> {
    bodies: Vec<Box<B>>,
    headers: Vec<Header>,
    refs: Vec<u32>,
    free: Vec<usize>,
    /// The body being written: swapped into its entry once written.
    spare: Box<B>,
}

impl<B: Body> Pool<B> {
    fn new(capacity: usize) -> Self {
        Pool {
            bodies: (0..capacity).map(|_| boxed_zeroed()).collect(),
            headers: vec![Header::default(); capacity],
            refs: vec![0; capacity],
            free: (0..capacity).rev().collect(),
            spare: boxed_zeroed(),
        }
    }

    fn retain(&mut self, idx: usize) {
        self.refs[idx] += 1;
    }

    fn release(&mut self, idx: usize) {
        self.refs[idx] -= 1;
        if self.refs[idx] == 0 {
            self.free.push(idx);
        }
    }

    fn stamped(&self, idx: usize) -> Stamped<'_, B> {
        let h = self.headers[idx];
        Stamped {
            from: h.from,
            sample_index: h.sample_index,
            sample_ns: h.sample_ns,
            send_ns: h.send_ns,
            body: &self.bodies[idx],
        }
    }
}

/// One edge `from -> to`: its delay line and the bodies its slots hold.
struct Edge {
    from: usize,
    to: usize,
    line: DelayLine,
    /// Pool entry per line slot (kept until the slot is reused).
    held: Vec<Option<usize>>,
    /// The newest visible body.
    visible: Option<usize>,
}

/// Every edge of a run and the bodies on them.
struct Network<B> {
    pool: Pool<B>,
    edges: Vec<Edge>,
    /// Edges into each agent, in its neighbour order.
    incoming: Vec<Vec<usize>>,
    /// Edges out of each agent.
    outgoing: Vec<Vec<usize>>,
    /// The body each agent published last (held, so a restarted agent can resume).
    last: Vec<Option<usize>>,
}

impl<B: Body> Network<B> {
    fn new<M: Model<Body = B>>(model: &M, setup: &NetworkSetup) -> Self {
        let n = model.agents();
        let mut edges = Vec::new();
        let mut incoming = vec![Vec::new(); n];
        let mut outgoing = vec![Vec::new(); n];
        for (to, into) in incoming.iter_mut().enumerate() {
            for &from in model.neighbours(to) {
                let link = setup
                    .links
                    .iter()
                    .find(|&&(f, t, _)| f == from && t == to)
                    .map_or(LinkModel::IDEAL, |&(_, _, m)| m);
                let line = DelayLine::new(
                    link,
                    setup.seed,
                    from as u32,
                    to as u32,
                    setup.bound_ns,
                    setup.in_flight,
                );
                into.push(edges.len());
                outgoing[from].push(edges.len());
                edges.push(Edge {
                    from,
                    to,
                    held: vec![None; line.capacity()],
                    line,
                    visible: None,
                });
            }
        }
        // Every live body is held by a line slot, is an edge's visible one or an agent's
        // last; one more is being written.
        let capacity = edges.iter().map(|e| e.held.len() + 1).sum::<usize>() + n + 1;
        Network {
            pool: Pool::new(capacity),
            edges,
            incoming,
            outgoing,
            last: vec![None; n],
        }
    }

    /// The body agent `agent` published last, if any.
    fn last_published(&self, agent: usize) -> Option<Stamped<'_, B>> {
        self.last[agent].map(|idx| self.pool.stamped(idx))
    }

    fn counters(&self) -> Vec<(usize, usize, LineCounters)> {
        self.edges
            .iter()
            .map(|e| (e.from, e.to, e.line.counters()))
            .collect()
    }
}

/// Agent `me`'s end of the simulated network.
struct Port<'a, B> {
    net: &'a mut Network<B>,
    me: usize,
}

impl<B: Body> Transport<B> for Port<'_, B> {
    type Error = std::convert::Infallible;

    fn deliver(&mut self, sample_ns: i64, _wake_ns: i64, record: &mut impl FnMut(&PacketRecord)) {
        let Network {
            pool,
            edges,
            incoming,
            ..
        } = &mut *self.net;
        for &e in &incoming[self.me] {
            let edge = &mut edges[e];
            let mut released = None;
            edge.line
                .release(sample_ns, |slot, how| released = Some((slot, how)));
            let Some((slot, how)) = released else {
                continue;
            };
            let idx = edge.held[slot].expect("a released slot holds a body");
            pool.retain(idx);
            if let Some(old) = edge.visible.replace(idx) {
                pool.release(old);
            }
            let h = pool.headers[idx];
            record(&PacketRecord {
                from: edge.from as u32,
                to: edge.to as u32,
                sample_ns: h.sample_ns,
                send_ns: h.send_ns,
                recv_ns: if how == Release::Forced {
                    sample_ns
                } else {
                    h.send_ns
                },
                visible_ns: sample_ns,
                fate: PacketFate::Delivered,
            });
        }
    }

    fn newest(&self, slot: usize) -> Option<Stamped<'_, B>> {
        let net = &*self.net;
        let edge = &net.edges[net.incoming[self.me][slot]];
        edge.visible.map(|idx| net.pool.stamped(idx))
    }

    fn publish<R>(
        &mut self,
        stamp: Stamp,
        write: impl FnOnce(&[Option<Stamped<'_, B>>], &mut B) -> R,
    ) -> (R, Result<(), Self::Error>) {
        let me = self.me;
        let net = &mut *self.net;
        let idx = net
            .pool
            .free
            .pop()
            .expect("the pool holds every body the edges can hold, and one more");
        let result = {
            let (pool, edges, into) = (&mut net.pool, &net.edges, &net.incoming[me]);
            let Pool {
                bodies,
                headers,
                spare,
                ..
            } = pool;
            let newest = |slot: usize| {
                edges[into[slot]].visible.map(|i| {
                    let h: Header = headers[i];
                    Stamped {
                        from: h.from,
                        sample_index: h.sample_index,
                        sample_ns: h.sample_ns,
                        send_ns: h.send_ns,
                        body: &*bodies[i],
                    }
                })
            };
            with_newest(into.len(), newest, |inbox| write(inbox, spare))
        };
        let pool = &mut net.pool;
        std::mem::swap(&mut pool.spare, &mut pool.bodies[idx]);
        pool.headers[idx] = Header {
            from: me,
            sample_index: stamp.sample_index,
            sample_ns: stamp.sample_ns,
            send_ns: stamp.sample_ns,
        };
        let t = stamp.sample_ns;
        for &e in &net.outgoing[me] {
            let edge = &mut net.edges[e];
            if let Some(slot) = edge.line.push(stamp.sample_index, t, t, t) {
                if let Some(old) = edge.held[slot].replace(idx) {
                    pool.release(old);
                }
                pool.retain(idx);
            }
        }
        pool.retain(idx);
        if let Some(old) = net.last[me].replace(idx) {
            pool.release(old);
        }
        (result, Ok(()))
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
