//! A deterministic simulator of a whole network of agents in virtual time.
//!
//! Time is integer nanoseconds. Agent i samples at `kT + eps_i`; samples at the same
//! instant run in agent order. Every agent is a [`Runner`], the same sample loop the
//! real-time agent processes run, over a simulated network: its packets travel every
//! outgoing edge through a seeded [`DelayLine`], visible by the rule processes keep too
//! (stamp + publish allowance + delay, [`crate::network`]), and its plant is the ideal one
//! (exact per sample index). Same inputs and seed, same run. [`run`] simulates any [`Model`]; it
//! knows none.

use crate::agent::{Body, Model, Stamped, boxed_zeroed};
use crate::instrument::CpuClock;
use crate::network::{DelayLine, LineCounters, LinkModel, Release};
use crate::run_records::{PacketFate, PacketRecord};
use crate::runner::{
    Next, OverrunPolicy, PlantClock, Runner, RunnerConfig, RunnerStats, Sink, Stamp, Transport,
    VirtualClock, with_newest,
};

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
    /// Per agent, its publish allowance P_j, ns ([`crate::network::publish_allowance_ns`]).
    pub publish_ns: Vec<i64>,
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
            bound_ns: setup.network.bound_ns,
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
            let back = first_sample_from(o.to_ns, configs[i].offset_ns, model.period_ns());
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

/// The first sample index whose release `kT + eps` is at or after `t_ns`.
pub fn first_sample_from(t_ns: i64, offset_ns: i64, period_ns: i64) -> u64 {
    let since = (t_ns - offset_ns).max(0);
    (since as u64).div_ceil(period_ns.max(1) as u64)
}

/// The index of the last sample `k` with `kT + eps < duration` (samples are taken while
/// the release is before the end), if there is one.
pub fn last_sample(offset_ns: i64, period_ns: i64, duration_ns: i64) -> Option<u64> {
    (duration_ns > offset_ns && period_ns > 0)
        .then(|| ((duration_ns - offset_ns - 1) / period_ns) as u64)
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
                    (from as u32, to as u32),
                    setup.bound_ns,
                    setup.publish_ns[from],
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
            if let Some(slot) = edge.line.push(stamp.sample_index, t).map(|a| a.slot) {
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
