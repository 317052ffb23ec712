//! The one sample loop: what every agent does at each of its samples, for every model,
//! in virtual time and on real-time processes alike.
//!
//! A [`Runner`] holds one agent of a [`Model`], its plant and its bookkeeping. The clock
//! stays outside: the simulator's event queue calls [`Runner::sample`] at each virtual
//! instant, an agent process sleeps on absolute time and then calls the same method. One
//! sample drains the [`Transport`], records the age of every neighbour's newest packet,
//! measures the plant, steps the agent with the body written in place, publishes it,
//! holds the input on the plant, times the sample, hands its record to the [`Sink`] and
//! applies the overrun policy. Nothing in it allocates.

use std::fmt;

use crate::agent::{Agent, Body, Model, Record, Sample, Stamped, Step, Value};
use crate::instrument::CpuClock;
use crate::record::{AgeRecord, PacketRecord};
use crate::scenario::{OverrunPolicy, PlantClock};

/// Most neighbours one agent may read (the inbox views live on the stack).
pub const MAX_NEIGHBOURS: usize = 64;

/// The sample a body is published for; the transport adds the sender and the send instant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stamp {
    pub sample_index: u64,
    /// The sample instant, ns since t0.
    pub sample_ns: i64,
}

/// How packets reach an agent and leave it: the simulated network, or the iceoryx2 inbox
/// and publisher of an agent process.
pub trait Transport<B: Body> {
    /// Why a body could not be sent.
    type Error: fmt::Display;

    /// Makes visible what became visible by the sample instant `sample_ns` (the agent
    /// woke at `wake_ns`, both ns since t0), and reports every packet it handled.
    fn deliver(&mut self, sample_ns: i64, wake_ns: i64, record: &mut impl FnMut(&PacketRecord));

    /// The newest visible body of neighbour slot `slot` (the model's neighbour order).
    fn newest(&self, slot: usize) -> Option<Stamped<'_, B>>;

    /// Publishes one body written in place: calls `write` exactly once with the newest
    /// body of every neighbour and the outgoing body (a loaned sample, or a scratch body
    /// when none could be loaned), then sends it stamped with `stamp`.
    fn publish<R>(
        &mut self,
        stamp: Stamp,
        write: impl FnOnce(&[Option<Stamped<'_, B>>], &mut B) -> R,
    ) -> (R, Result<(), Self::Error>);
}

/// Calls `f` with the newest body of each of `count` neighbour slots, gathered on the
/// stack (the inbox view a [`Transport::publish`] hands to the step).
pub fn with_newest<'a, B: 'a, R>(
    count: usize,
    newest: impl Fn(usize) -> Option<Stamped<'a, B>>,
    f: impl FnOnce(&[Option<Stamped<'a, B>>]) -> R,
) -> R {
    assert!(
        count <= MAX_NEIGHBOURS,
        "{count} neighbours, above the {MAX_NEIGHBOURS} an agent supports"
    );
    let views: [Option<Stamped<'a, B>>; MAX_NEIGHBOURS] =
        std::array::from_fn(|slot| if slot < count { newest(slot) } else { None });
    f(&views[..count])
}

/// Time as the loop sees it: wall time on processes, the sample instant itself in
/// virtual time (so lateness, compute time and the executor's CPU are 0).
pub trait Clock {
    /// The clock the model times its own phases with.
    type Cpu: CpuClock;
    /// Now, ns since t0; `planned_ns` is the instant virtual time stands at.
    fn now_ns(&self, planned_ns: i64) -> i64;
    /// The calling thread's CPU time, ns (0 in virtual time).
    fn thread_cpu_ns(&self) -> u64;
    fn cpu(&self) -> &Self::Cpu;
}

/// Virtual time: now is always the planned instant; `C` still times the model's phases.
#[derive(Clone, Copy, Debug, Default)]
pub struct VirtualClock<C>(pub C);

impl<C: CpuClock> Clock for VirtualClock<C> {
    type Cpu = C;
    fn now_ns(&self, planned_ns: i64) -> i64 {
        planned_ns
    }
    fn thread_cpu_ns(&self) -> u64 {
        0
    }
    fn cpu(&self) -> &C {
        &self.0
    }
}

/// Timing of one sample, the same for every model.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timing {
    /// Wake-up minus planned release, ns.
    pub lateness_ns: i64,
    /// Wall time from wake-up to publish, ns.
    pub compute_wall_ns: u64,
    /// Thread CPU time of the sample outside the model's own step, ns.
    pub cpu_executor_ns: u64,
    /// The sample published after its deadline.
    pub deadline_miss: bool,
}

/// What the loop records of one sample: who, when, its timing and the model's record.
/// `#[repr(C)]` so that agent processes can log it straight into a crash-proof mapping.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Logged<R> {
    pub agent: u32,
    pub k: u64,
    /// The planned sample instant, ns since t0.
    pub t_ns: i64,
    pub timing: Timing,
    pub record: R,
}

/// The columns the loop puts before a model's own.
pub const LOGGED_COLUMNS: [&str; 7] = [
    "agent",
    "k",
    "t_ns",
    "lateness_ns",
    "compute_wall_ns",
    "cpu_executor_ns",
    "deadline_miss",
];

impl<R: Record> Logged<R> {
    /// [`LOGGED_COLUMNS`], then the model's [`Record::COLUMNS`].
    pub fn columns() -> impl Iterator<Item = &'static str> {
        LOGGED_COLUMNS.into_iter().chain(R::COLUMNS.iter().copied())
    }

    /// Every value, in [`Logged::columns`] order.
    pub fn values(&self, out: &mut impl FnMut(Value)) {
        let t = &self.timing;
        out(Value::Int(i64::from(self.agent)));
        out(Value::Int(self.k as i64));
        out(Value::Int(self.t_ns));
        out(Value::Int(t.lateness_ns));
        out(Value::Int(t.compute_wall_ns as i64));
        out(Value::Int(t.cpu_executor_ns as i64));
        out(Value::Bool(t.deadline_miss));
        self.record.values(out);
    }
}

/// Where records go. Implementations stream them on (files, a crash-proof ring, the
/// live table) so that memory does not grow with the run; [`Collect`] keeps them.
pub trait Sink<R> {
    fn sample(&mut self, record: &Logged<R>);
    fn packet(&mut self, record: &PacketRecord);
    fn age(&mut self, record: &AgeRecord);
}

/// Everything one agent recorded, kept in memory.
#[derive(Clone, Debug, Default)]
pub struct AgentLog<R> {
    pub samples: Vec<Logged<R>>,
    pub packets: Vec<PacketRecord>,
    pub ages: Vec<AgeRecord>,
}

/// A sink that keeps every record, per agent (tests, and callers that want the whole run
/// in memory: it grows with the run).
#[derive(Clone, Debug)]
pub struct Collect<R> {
    pub agents: Vec<AgentLog<R>>,
}

impl<R> Collect<R> {
    /// Room for `n` agents with `samples` samples and `edges` incoming packets each.
    pub fn with_capacity(n: usize, samples: usize, edges: usize) -> Self {
        Collect {
            agents: (0..n)
                .map(|_| AgentLog {
                    samples: Vec::with_capacity(samples),
                    packets: Vec::with_capacity(samples * edges),
                    ages: Vec::with_capacity(samples * edges),
                })
                .collect(),
        }
    }
}

impl<R: Copy> Sink<R> for Collect<R> {
    fn sample(&mut self, r: &Logged<R>) {
        self.agents[r.agent as usize].samples.push(*r);
    }
    fn packet(&mut self, r: &PacketRecord) {
        self.agents[r.to as usize].packets.push(*r);
    }
    fn age(&mut self, r: &AgeRecord) {
        self.agents[r.to as usize].ages.push(*r);
    }
}

/// A bounded sink: records gather in fixed buffers, and `flush` takes each buffer when it
/// is full (and the rest at [`Chunked::finish`]). Its memory is the buffers, whatever
/// the length of the run.
pub struct Chunked<R, F> {
    samples: Vec<Logged<R>>,
    packets: Vec<PacketRecord>,
    ages: Vec<AgeRecord>,
    flush: F,
}

/// One batch of records handed to a [`Chunked`] sink's flush.
#[derive(Debug)]
pub struct Chunk<'a, R> {
    pub samples: &'a [Logged<R>],
    pub packets: &'a [PacketRecord],
    pub ages: &'a [AgeRecord],
}

impl<R: Copy, F: FnMut(Chunk<'_, R>)> Chunked<R, F> {
    /// Buffers of `capacity` records of each kind.
    pub fn new(capacity: usize, flush: F) -> Self {
        let capacity = capacity.max(1);
        Chunked {
            samples: Vec::with_capacity(capacity),
            packets: Vec::with_capacity(capacity),
            ages: Vec::with_capacity(capacity),
            flush,
        }
    }

    fn flush_if_full(&mut self) {
        let full = |len: usize, cap: usize| len == cap;
        if full(self.samples.len(), self.samples.capacity())
            || full(self.packets.len(), self.packets.capacity())
            || full(self.ages.len(), self.ages.capacity())
        {
            self.flush_all();
        }
    }

    fn flush_all(&mut self) {
        (self.flush)(Chunk {
            samples: &self.samples,
            packets: &self.packets,
            ages: &self.ages,
        });
        self.samples.clear();
        self.packets.clear();
        self.ages.clear();
    }

    /// Flushes what is left and gives the flush back.
    pub fn finish(mut self) -> F {
        if !(self.samples.is_empty() && self.packets.is_empty() && self.ages.is_empty()) {
            self.flush_all();
        }
        self.flush
    }
}

impl<R: Copy, F: FnMut(Chunk<'_, R>)> Sink<R> for Chunked<R, F> {
    fn sample(&mut self, r: &Logged<R>) {
        self.samples.push(*r);
        self.flush_if_full();
    }
    fn packet(&mut self, r: &PacketRecord) {
        self.packets.push(*r);
        self.flush_if_full();
    }
    fn age(&mut self, r: &AgeRecord) {
        self.ages.push(*r);
        self.flush_if_full();
    }
}

/// An agent's plant: exact per sample index (ideal clock: the run reproduces the
/// simulator) or with the input held from its real publish instant (wall clock: lateness
/// and compute time act on it as on a robot).
#[derive(Clone, Debug)]
pub struct Plant<M: Model> {
    clock: PlantClock,
    x: M::State,
    held: M::Input,
    /// Ideal clock: the sample index the state is at.
    k: u64,
    /// Wall clock: the instant the state is at, ns since t0.
    since_ns: i64,
}

impl<M: Model> Plant<M> {
    /// A plant at `x` at sample `k` (instant `at_ns`), holding no input yet.
    pub fn new(clock: PlantClock, x: M::State, k: u64, at_ns: i64) -> Self {
        Plant {
            clock,
            x,
            held: M::Input::default(),
            k,
            since_ns: at_ns,
        }
    }

    pub fn clock(&self) -> PlantClock {
        self.clock
    }

    /// The state at sample `k`, woken at `wake_ns`.
    pub fn measure(&mut self, model: &M, id: usize, k: u64, wake_ns: i64) -> M::State {
        match self.clock {
            PlantClock::Ideal => {
                let period = model.period_ns();
                while self.k < k {
                    self.x = model.plant(id, &self.x, &self.held, period);
                    self.k += 1;
                }
            }
            PlantClock::Wall => {
                if wake_ns > self.since_ns {
                    self.x = model.plant(id, &self.x, &self.held, wake_ns - self.since_ns);
                    self.since_ns = wake_ns;
                }
            }
        }
        self.x
    }

    /// Input `u` of sample `k`, published at `publish_ns`, takes effect.
    pub fn hold(&mut self, model: &M, id: usize, k: u64, u: M::Input, publish_ns: i64) {
        if self.clock == PlantClock::Wall {
            self.measure(model, id, k, publish_ns);
        }
        self.held = u;
    }
}

/// How a runner is set up: which agent, when it samples, its deadline and policies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunnerConfig {
    pub id: usize,
    /// eps_i, ns, in `[0, T)`.
    pub offset_ns: i64,
    /// Per-sample deadline from the release, ns.
    pub deadline_ns: i64,
    pub overrun: OverrunPolicy,
    pub plant_clock: PlantClock,
}

/// What the loop counted over a run of one agent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunnerStats {
    pub samples_taken: u64,
    pub deadline_misses: u64,
    /// Releases skipped after overruns (never burst).
    pub skipped_releases: u64,
    /// The overrun policy `stop` ended the run.
    pub stopped_by_overrun: bool,
    /// Samples in which some neighbour's newest packet was beyond its reach.
    pub coasted_samples: u64,
    /// Since when (ns since t0) it coasts without interruption, if it does now.
    pub coasting_since_ns: Option<i64>,
    /// Samples run on the safe input.
    pub safe_stop_samples: u64,
    /// The first instant the safe input was applied.
    pub safe_stop_since_ns: Option<i64>,
    /// Bodies the transport failed to send.
    pub publish_failures: u64,
}

/// What the caller does after a sample.
#[derive(Debug)]
pub enum Next<E> {
    /// Take sample `k` next; `publish_error` tells why this sample's body was not sent.
    Sample { k: u64, publish_error: Option<E> },
    /// The overrun policy stopped the run.
    Stop,
}

/// What a model's agent returns from one step.
type ModelStep<M> = Step<<M as Model>::Input, <M as Model>::Record>;

/// One agent in the loop: its law, its plant, its bookkeeping.
pub struct Runner<'m, M: Model> {
    model: &'m M,
    cfg: RunnerConfig,
    agent: M::Agent,
    plant: Plant<M>,
    neighbours: usize,
    stats: RunnerStats,
}

impl<'m, M: Model> Runner<'m, M> {
    /// Agent `cfg.id` from the start of the run (sample 0).
    pub fn new(model: &'m M, cfg: RunnerConfig) -> Self {
        let x0 = model.initial_state(cfg.id);
        let plant = Plant::new(cfg.plant_clock, x0, 0, 0);
        Self::with(model, cfg, model.agent(cfg.id), plant)
    }

    /// A restarted agent that resumes at sample `start_k` from the body it last published.
    pub fn resume(
        model: &'m M,
        cfg: RunnerConfig,
        start_k: u64,
        last: &Stamped<'_, M::Body>,
    ) -> Self {
        let (agent, x) = model.resume(cfg.id, last);
        let at = start_k as i64 * model.period_ns() + cfg.offset_ns;
        let plant = Plant::new(cfg.plant_clock, x, start_k, at);
        Self::with(model, cfg, agent, plant)
    }

    fn with(model: &'m M, cfg: RunnerConfig, agent: M::Agent, plant: Plant<M>) -> Self {
        let neighbours = model.neighbours(cfg.id).len();
        assert!(
            neighbours <= MAX_NEIGHBOURS,
            "agent {} reads {neighbours} neighbours, above the {MAX_NEIGHBOURS} supported",
            cfg.id
        );
        Runner {
            model,
            cfg,
            agent,
            plant,
            neighbours,
            stats: RunnerStats::default(),
        }
    }

    pub fn id(&self) -> usize {
        self.cfg.id
    }

    /// The planned instant of sample `k`, `kT + eps_i`, ns since t0.
    pub fn release_ns(&self, k: u64) -> i64 {
        k as i64 * self.model.period_ns() + self.cfg.offset_ns
    }

    pub fn stats(&self) -> &RunnerStats {
        &self.stats
    }

    pub fn agent(&self) -> &M::Agent {
        &self.agent
    }

    /// The plant's state at sample `k` (an ideal plant advances to it).
    pub fn plant_state(&mut self, k: u64) -> M::State {
        let wake = self.release_ns(k);
        self.plant.measure(self.model, self.cfg.id, k, wake)
    }

    /// Sample `k`, woken at `wake_ns` (ns since t0; the release itself in virtual time).
    pub fn sample<T, C, S>(
        &mut self,
        k: u64,
        wake_ns: i64,
        transport: &mut T,
        clock: &C,
        sink: &mut S,
    ) -> Next<T::Error>
    where
        T: Transport<M::Body>,
        C: Clock,
        S: Sink<M::Record>,
    {
        let cpu_wake = clock.thread_cpu_ns();
        let now = Sample {
            k,
            t_ns: self.release_ns(k),
        };
        self.drain(now, wake_ns, transport, sink);
        let x = self.plant.measure(self.model, self.cfg.id, k, wake_ns);
        let (step, published) = self.step(now, &x, transport, clock);
        let publish_ns = clock.now_ns(now.t_ns);
        let u = if step.safe_stop {
            self.model.safe_input(self.cfg.id, &x)
        } else {
            step.input
        };
        self.plant.hold(self.model, self.cfg.id, k, u, publish_ns);
        let timing = Timing {
            lateness_ns: wake_ns - now.t_ns,
            compute_wall_ns: (publish_ns - wake_ns).max(0) as u64,
            cpu_executor_ns: clock
                .thread_cpu_ns()
                .saturating_sub(cpu_wake)
                .saturating_sub(step.cpu_ns),
            deadline_miss: publish_ns - now.t_ns > self.cfg.deadline_ns,
        };
        sink.sample(&Logged {
            agent: self.cfg.id as u32,
            k,
            t_ns: now.t_ns,
            timing,
            record: step.record,
        });
        self.count(now, &step, &timing, published.is_err());
        let publish_error = published.err();
        match self.next_k(k, timing.deadline_miss, clock) {
            Some(k) => Next::Sample { k, publish_error },
            None => Next::Stop,
        }
    }

    /// Makes the arrived packets visible and records the age of each neighbour's newest;
    /// notes whether any of them is beyond its reach (coasting).
    fn drain<T: Transport<M::Body>, S: Sink<M::Record>>(
        &mut self,
        now: Sample,
        wake_ns: i64,
        transport: &mut T,
        sink: &mut S,
    ) {
        transport.deliver(now.t_ns, wake_ns, &mut |r| sink.packet(r));
        let neighbours = self.model.neighbours(self.cfg.id);
        let mut coasting = false;
        for (slot, &from) in neighbours.iter().enumerate() {
            if let Some(p) = transport.newest(slot) {
                sink.age(&AgeRecord {
                    to: self.cfg.id as u32,
                    from: from as u32,
                    t_ns: now.t_ns,
                    age_ns: now.t_ns - p.sample_ns,
                });
                coasting |= now.t_ns > self.model.reach_ns(&p);
            }
        }
        if coasting {
            self.stats.coasted_samples += 1;
            self.stats.coasting_since_ns.get_or_insert(now.t_ns);
        } else {
            self.stats.coasting_since_ns = None;
        }
    }

    /// The agent's step, inside the transport's publish (the body is written in place).
    fn step<T: Transport<M::Body>, C: Clock>(
        &mut self,
        now: Sample,
        x: &M::State,
        transport: &mut T,
        clock: &C,
    ) -> (ModelStep<M>, Result<(), T::Error>) {
        let stamp = Stamp {
            sample_index: now.k,
            sample_ns: now.t_ns,
        };
        let agent = &mut self.agent;
        let neighbours = self.neighbours;
        transport.publish(stamp, |inbox, out| {
            debug_assert_eq!(inbox.len(), neighbours);
            agent.step(now, x, inbox, out, clock.cpu())
        })
    }

    fn count(&mut self, now: Sample, step: &ModelStep<M>, timing: &Timing, failed: bool) {
        let s = &mut self.stats;
        s.samples_taken += 1;
        s.deadline_misses += u64::from(timing.deadline_miss);
        s.publish_failures += u64::from(failed);
        if step.safe_stop {
            s.safe_stop_samples += 1;
            s.safe_stop_since_ns.get_or_insert(now.t_ns);
        }
    }

    /// The overrun policy: the next sample index, or None to stop.
    fn next_k<C: Clock>(&mut self, k: u64, deadline_miss: bool, clock: &C) -> Option<u64> {
        let next = k + 1;
        if !deadline_miss {
            return Some(next);
        }
        match self.cfg.overrun {
            OverrunPolicy::Stop => {
                self.stats.stopped_by_overrun = true;
                None
            }
            OverrunPolicy::Warn => Some(next),
            // The ideal plant is virtual: a late sample changes only its timing, so every
            // sample runs and the run still reproduces the simulator.
            OverrunPolicy::Skip if self.plant.clock() == PlantClock::Ideal => Some(next),
            OverrunPolicy::Skip => {
                // Never burst: resume at the first release still ahead.
                let since_offset = clock.now_ns(self.release_ns(k)) - self.cfg.offset_ns;
                let ahead = since_offset.div_euclid(self.model.period_ns()) as u64 + 1;
                if ahead > next {
                    self.stats.skipped_releases += ahead - next;
                    Some(ahead)
                } else {
                    Some(next)
                }
            }
        }
    }
}
