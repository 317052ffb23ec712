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
//!
//! An agent process drives it like this (the simulator's event queue does the same with
//! [`VirtualClock`] and its simulated network):
//!
//! ```text
//! let mut runner = Runner::new(&model, RunnerConfig { id, offset_ns, deadline_ns, overrun, plant_clock, bound_ns });
//! // or Runner::resume(&model, cfg, start_k, &last_published) for a restarted agent
//! let mut k = start_k;
//! while runner.release_ns(k) < duration_ns && !stopped {
//!     sleep_until(t0 + runner.release_ns(k));              // absolute time, outside the loop
//!     let wake = monotonic() - t0;
//!     match runner.sample(k, wake, &mut inbox_and_publisher, &wall_clock, &mut log) {
//!         Next::Sample { k: next, publish_error } => { warn_if(publish_error); k = next }
//!         Next::Stop => break,                               // executor.overrun = "stop"
//!     }
//! }
//! ```

use std::fmt;

use crate::agent::{Agent, Body, Model, Record, Sample, Stamped, Start, Step, Value};
use crate::instrument::CpuClock;
use crate::run_records::{AgeRecord, LoopPhases, PacketRecord};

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

    /// Makes visible what is due by the sample instant `sample_ns` by the one visibility
    /// rule ([`crate::network`]: stamp + publish allowance + delay, whenever it arrived;
    /// the agent woke at `wake_ns`, both ns since t0), and reports every packet it
    /// handled. Which packet each neighbour's newest is, is decided here alone, by the
    /// edge's [`crate::network::DelayLine::release`].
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

    /// Brings into the caches what the next sample's drain and publish touch (the
    /// warm-up before a release, [`Runner::warm`]); changes nothing. Default: nothing.
    fn warm(&mut self) {}
}

/// Calls `f` with the newest body of each of `count` neighbour slots, gathered on the
/// stack (the inbox view a [`Transport::publish`] hands to the step).
pub fn with_newest<'a, B: 'a, R>(
    count: usize,
    newest: impl Fn(usize) -> Option<Stamped<'a, B>>,
    f: impl FnOnce(&[Option<Stamped<'a, B>>]) -> R,
) -> R {
    on_stack(count, newest, f)
}

/// Calls `f` with `item(0..count)` gathered in an array on the stack, of the smallest of
/// a few sizes that holds them (most agents have a neighbour or two; filling room for
/// [`MAX_NEIGHBOURS`] at every sample would cost more than the step itself).
pub fn on_stack<T, R>(
    count: usize,
    item: impl Fn(usize) -> Option<T>,
    f: impl FnOnce(&[Option<T>]) -> R,
) -> R {
    assert!(
        count <= MAX_NEIGHBOURS,
        "{count} neighbours, above the {MAX_NEIGHBOURS} an agent supports"
    );
    fn gather<const N: usize, T, R>(
        count: usize,
        item: impl Fn(usize) -> Option<T>,
        f: impl FnOnce(&[Option<T>]) -> R,
    ) -> R {
        let items: [Option<T>; N] =
            std::array::from_fn(|slot| if slot < count { item(slot) } else { None });
        f(&items[..count])
    }
    match count {
        0..=2 => gather::<2, T, R>(count, item, f),
        3..=8 => gather::<8, T, R>(count, item, f),
        _ => gather::<MAX_NEIGHBOURS, T, R>(count, item, f),
    }
}

/// On processes, one sample in this many is a check sample ([`Clock::checks`]): its
/// thread CPU clock (two system calls) and involuntary context switches (one) are read,
/// which every other sample leaves alone. At 1 kHz, 31 checks a second.
pub const CHECK_EVERY: u64 = 32;

/// Time as the loop sees it: wall time on processes, the sample instant itself in
/// virtual time (so lateness, compute time and the executor's CPU are 0).
///
/// The loop times every phase with [`Clock::now_ns`] alone (on processes the vDSO
/// monotonic clock: no system call). The thread CPU clock, a system call on Linux, is
/// read only on the few samples [`Clock::checks`] picks, to check those figures.
pub trait Clock {
    /// The clock the model times its own phases with.
    type Cpu: CpuClock;
    /// Now, ns since t0; `planned_ns` is the instant virtual time stands at.
    fn now_ns(&self, planned_ns: i64) -> i64;
    /// Whether sample `k` is a check sample: its awake time is read on the thread CPU
    /// clock too ([`LoopPhases::thread_check_ns`]). Never in virtual time.
    fn checks(&self, _k: u64) -> bool {
        false
    }
    /// The calling thread's CPU time, ns, on check samples (0 in virtual time).
    fn thread_cpu_ns(&self) -> u64 {
        0
    }
    /// What one pair of thread CPU reads adds to the span between them, ns: taken off a
    /// check sample's thread time, so that it compares with the monotonic span.
    fn read_bias_ns(&self) -> u64 {
        0
    }
    /// The thread's involuntary context switches so far, read on check samples.
    fn involuntary_switches(&self) -> u64 {
        0
    }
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
    /// The executor's own time in the sample, ns: its awake time from the wake-up to
    /// the end of recording, on the monotonic clock, less the model's own step
    /// ([`Timing::cpu_model_ns`]). On an RT thread that nothing preempts this is its CPU
    /// time; check samples ([`LoopPhases::thread_check_ns`]) show where it is not.
    pub cpu_executor_ns: u64,
    /// The time the model measured on itself in its step ([`crate::agent::Step::cpu_ns`]),
    /// ns: its control code's cost (0 when it measures none).
    pub cpu_model_ns: u64,
    /// The sample published after its deadline.
    pub deadline_miss: bool,
    /// The model's data ran out ([`crate::agent::Step::safe_stop`]): the safe input was
    /// applied.
    pub safe_stop: bool,
    /// Where the loop's time went (all zero in virtual time).
    pub phases: LoopPhases,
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

impl<R: Copy> crate::run_records::Timed for Logged<R> {
    fn k(&self) -> u64 {
        self.k
    }
    fn t_ns(&self) -> i64 {
        self.t_ns
    }
    fn lateness_ns(&self) -> i64 {
        self.timing.lateness_ns
    }
}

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

/// Counts the records of a run and keeps nothing (each seen through `black_box`): what
/// the simulation core costs without any output, for `cargo bench -p agents -- 'simulation
/// core'` and `phalanx bench simulate`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Discard {
    pub samples: u64,
    pub records: u64,
}

impl<R> Sink<R> for Discard {
    fn sample(&mut self, record: &Logged<R>) {
        std::hint::black_box(record);
        self.samples += 1;
        self.records += 1;
    }
    fn packet(&mut self, record: &PacketRecord) {
        std::hint::black_box(record);
        self.records += 1;
    }
    fn age(&mut self, record: &AgeRecord) {
        std::hint::black_box(record);
        self.records += 1;
    }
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

    /// Flushes what is left.
    pub fn finish(mut self) {
        if !(self.samples.is_empty() && self.packets.is_empty() && self.ages.is_empty()) {
            self.flush_all();
        }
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

/// How an agent process advances its own plant (real runs only).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlantClock {
    /// One exact ZOH step of T per sample: a real run reproduces the simulator.
    Ideal,
    /// The input is held from its actual publish instant to the next one.
    Wall,
}

impl PlantClock {
    pub fn as_str(self) -> &'static str {
        match self {
            PlantClock::Ideal => "ideal",
            PlantClock::Wall => "wall",
        }
    }
}

/// What to do when a sample overruns its deadline (real runs only).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OverrunPolicy {
    /// Skip missed releases; never burst to catch up.
    Skip,
    /// Count and warn, run the late sample anyway.
    Warn,
    /// Stop the run.
    Stop,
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
    /// The delay bound M T, ns: how long a packet reaches after its sample unless the
    /// model says otherwise ([`Model::reach_ns`]).
    pub bound_ns: i64,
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
    /// The thread's involuntary context switches at the last check sample.
    pub switches_seen: Option<u64>,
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
        let (agent, x0) = model.start(cfg.id, Start::Initial);
        let plant = Plant::new(cfg.plant_clock, x0, 0, 0);
        Self::with(model, cfg, agent, plant)
    }

    /// A restarted agent that resumes at sample `start_k` from the body it last published.
    pub fn resume(
        model: &'m M,
        cfg: RunnerConfig,
        start_k: u64,
        last: &Stamped<'_, M::Body>,
    ) -> Self {
        let at = start_k as i64 * model.period_ns() + cfg.offset_ns;
        let (agent, x) = model.start(
            cfg.id,
            Start::Resume {
                last: *last,
                at_ns: at,
            },
        );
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

    /// The warm-up before a release (on processes, `phalanx run --warm-us`): brings the
    /// agent's state, its plant and what `transport` will touch into the caches, so that
    /// the sample does not pay for memory gone cold over the sleep. Changes nothing.
    pub fn warm<T: Transport<M::Body>>(&self, transport: &mut T) {
        crate::instrument::prefetch(&self.agent);
        crate::instrument::prefetch(&self.plant);
        crate::instrument::prefetch(&self.stats);
        transport.warm();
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
        let check = clock.checks(k);
        let thread_start_ns = if check { clock.thread_cpu_ns() } else { 0 };
        let now = Sample {
            k,
            t_ns: self.release_ns(k),
        };
        let drain_ns = clock.now_ns(now.t_ns);
        self.drain(now, wake_ns, transport, sink);
        let measure_ns = clock.now_ns(now.t_ns);
        let x = self.plant.measure(self.model, self.cfg.id, k, wake_ns);
        let step_ns = clock.now_ns(now.t_ns);
        let ((step, stepped_ns), published) = self.step(now, &x, transport, clock);
        let publish_ns = clock.now_ns(now.t_ns);
        let u = if step.safe_stop {
            self.model.safe_input(self.cfg.id, &x)
        } else {
            step.input
        };
        self.plant.hold(self.model, self.cfg.id, k, u, publish_ns);
        let records_ns = clock.now_ns(now.t_ns);
        let starts = [drain_ns, step_ns, stepped_ns, publish_ns, records_ns];
        let end_ns = clock.now_ns(now.t_ns);
        let mut phases = LoopPhases::since(wake_ns, starts, end_ns);
        phases.measure_ns = (measure_ns - wake_ns).clamp(0, i64::from(u32::MAX)) as u32;
        if check {
            self.check(&mut phases, thread_start_ns, clock);
        }
        let timing = Timing {
            lateness_ns: wake_ns - now.t_ns,
            compute_wall_ns: (publish_ns - wake_ns).max(0) as u64,
            cpu_executor_ns: ((end_ns - wake_ns).max(0) as u64).saturating_sub(step.cpu_ns),
            cpu_model_ns: step.cpu_ns,
            deadline_miss: publish_ns - now.t_ns > self.cfg.deadline_ns,
            safe_stop: step.safe_stop,
            phases,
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

    /// A check sample's thread CPU time from before draining to after the end of
    /// recording, less the reads' own cost, and the involuntary context switches since
    /// the last check sample (0 on the first).
    fn check<C: Clock>(&mut self, phases: &mut LoopPhases, thread_start_ns: u64, clock: &C) {
        let thread_ns = clock
            .thread_cpu_ns()
            .saturating_sub(thread_start_ns)
            .saturating_sub(clock.read_bias_ns());
        phases.thread_check_ns = thread_ns.clamp(1, u64::from(u32::MAX)) as u32;
        let switches = clock.involuntary_switches();
        let since = self
            .stats
            .switches_seen
            .map_or(0, |seen| switches.saturating_sub(seen));
        phases.switches = since.min(u64::from(u32::MAX)) as u32;
        self.stats.switches_seen = Some(switches);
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
                let reach_ns = self.model.reach_ns(&p);
                coasting |= now.t_ns > reach_ns.unwrap_or(p.sample_ns + self.cfg.bound_ns);
            }
        }
        if coasting {
            self.stats.coasted_samples += 1;
            self.stats.coasting_since_ns.get_or_insert(now.t_ns);
        } else {
            self.stats.coasting_since_ns = None;
        }
    }

    /// The agent's step, inside the transport's publish (the body is written in place),
    /// and the instant it ended.
    fn step<T: Transport<M::Body>, C: Clock>(
        &mut self,
        now: Sample,
        x: &M::State,
        transport: &mut T,
        clock: &C,
    ) -> ((ModelStep<M>, i64), Result<(), T::Error>) {
        let stamp = Stamp {
            sample_index: now.k,
            sample_ns: now.t_ns,
        };
        let agent = &mut self.agent;
        let neighbours = self.neighbours;
        transport.publish(stamp, |inbox, out| {
            debug_assert_eq!(inbox.len(), neighbours);
            let step = agent.step(now, x, inbox, out, clock.cpu());
            (step, clock.now_ns(now.t_ns))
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

#[cfg(test)]
mod tests {
    use std::cell::Cell;

    use super::*;
    use crate::agent::BodyError;
    use crate::instrument::NoClock;

    /// A tiny model for the loop's tests: three carts on a line, each reading the one
    /// ahead of it in a ring and accelerating towards it, braking to rest when its
    /// neighbour's packet is beyond its reach.
    struct Carts;

    /// Period of the carts, ns.
    const PERIOD_NS: i64 = 10_000_000;
    /// A packet is good for five periods after its stamp.
    const REACH_NS: i64 = 5 * PERIOD_NS;

    #[derive(Clone, Copy, Debug, PartialEq)]
    struct Cart {
        position: f64,
        velocity: f64,
    }

    impl Cart {
        /// The exact motion under acceleration `a` held for `tau_s`.
        fn held(&self, a: f64, tau_s: f64) -> Cart {
            Cart {
                position: self.position + self.velocity * tau_s + 0.5 * a * tau_s * tau_s,
                velocity: self.velocity + a * tau_s,
            }
        }

        /// The acceleration that brings the cart to rest in one period.
        fn brake(&self) -> f64 {
            -self.velocity / seconds(PERIOD_NS)
        }
    }

    fn seconds(ns: i64) -> f64 {
        ns as f64 / 1e9
    }

    #[repr(C)]
    #[derive(Clone, Copy, Debug, PartialEq)]
    struct CartBody {
        sample_ns: i64,
        position: f64,
        velocity: f64,
        acceleration: f64,
    }

    // SAFETY: plain numbers without padding; all zero bytes are a value.
    unsafe impl Body for CartBody {
        const LAYOUT: &'static str =
            "cart: sample_ns i64, position f64, velocity f64, acceleration f64";
        fn zeroed() -> Self {
            CartBody {
                sample_ns: 0,
                position: 0.0,
                velocity: 0.0,
                acceleration: 0.0,
            }
        }
        fn check(&self) -> Result<(), BodyError> {
            [self.position, self.velocity, self.acceleration]
                .iter()
                .all(|x| x.is_finite())
                .then_some(())
                .ok_or(BodyError::NotFinite { field: "cart" })
        }
    }

    #[derive(Clone, Copy, Debug, PartialEq)]
    struct CartRecord {
        position: f64,
        velocity: f64,
        acceleration: f64,
        safe_stop: bool,
    }

    impl Record for CartRecord {
        const COLUMNS: &'static [&'static str] =
            &["position", "velocity", "acceleration", "safe_stop"];
        fn values(&self, out: &mut impl FnMut(Value)) {
            out(Value::Float(self.position));
            out(Value::Float(self.velocity));
            out(Value::Float(self.acceleration));
            out(Value::Bool(self.safe_stop));
        }
    }

    struct CartAgent;

    impl Agent<Carts> for CartAgent {
        fn step<C: CpuClock>(
            &mut self,
            now: Sample,
            x: &Cart,
            inbox: &[Option<Stamped<'_, CartBody>>],
            out: &mut CartBody,
            _cpu: &C,
        ) -> Step<f64, CartRecord> {
            let ahead = inbox[0].filter(|p| now.t_ns <= p.body.sample_ns + REACH_NS);
            let safe_stop = ahead.is_none();
            let a = match ahead {
                Some(p) => (p.body.position - x.position) - x.velocity,
                None => x.brake(),
            };
            *out = CartBody {
                sample_ns: now.t_ns,
                position: x.position,
                velocity: x.velocity,
                acceleration: a,
            };
            let record = CartRecord {
                position: x.position,
                velocity: x.velocity,
                acceleration: a,
                safe_stop,
            };
            Step {
                input: a,
                record,
                safe_stop,
                cpu_ns: 0,
            }
        }
    }

    /// Cart i reads cart i + 1 (mod 3).
    static GRAPH: std::sync::LazyLock<Vec<Vec<usize>>> =
        std::sync::LazyLock::new(|| vec![vec![1], vec![2], vec![0]]);

    impl Model for Carts {
        const NAME: &'static str = "carts";
        type State = Cart;
        type Input = f64;
        type Body = CartBody;
        type Record = CartRecord;
        type Agent = CartAgent;

        fn period_ns(&self) -> i64 {
            PERIOD_NS
        }
        fn graph(&self) -> &[Vec<usize>] {
            &GRAPH
        }
        /// At its place; a restarted cart where its last packet puts it at the restart.
        fn start(&self, id: usize, from: Start<'_, CartBody>) -> (CartAgent, Cart) {
            let x = match from {
                Start::Initial => Cart {
                    position: -(id as f64),
                    velocity: 0.5,
                },
                Start::Resume { last, at_ns } => {
                    let b = last.body;
                    let x = Cart {
                        position: b.position,
                        velocity: b.velocity,
                    };
                    x.held(b.acceleration, seconds(at_ns - b.sample_ns))
                }
            };
            (CartAgent, x)
        }
        fn plant(&self, _id: usize, x: &Cart, a: &f64, tau_ns: i64) -> Cart {
            x.held(*a, seconds(tau_ns))
        }
        fn safe_input(&self, _id: usize, x: &Cart) -> f64 {
            x.brake()
        }
        fn reach_ns(&self, packet: &Stamped<'_, CartBody>) -> Option<i64> {
            Some(packet.body.sample_ns + REACH_NS)
        }
    }

    /// A transport with one fixed packet per neighbour slot (or none), that keeps what
    /// was published last.
    struct Fixed {
        inbox: Vec<Option<(usize, CartBody)>>,
        sent: Option<(Stamp, CartBody)>,
        fail: bool,
    }

    impl Fixed {
        fn new(inbox: Vec<Option<(usize, CartBody)>>) -> Self {
            Fixed {
                inbox,
                sent: None,
                fail: false,
            }
        }
    }

    impl Transport<CartBody> for Fixed {
        type Error = &'static str;
        fn deliver(&mut self, _: i64, _: i64, _: &mut impl FnMut(&PacketRecord)) {}
        fn newest(&self, slot: usize) -> Option<Stamped<'_, CartBody>> {
            self.inbox[slot].as_ref().map(|(from, b)| Stamped {
                from: *from,
                sample_index: 0,
                sample_ns: b.sample_ns,
                send_ns: b.sample_ns,
                body: b,
            })
        }
        fn publish<R>(
            &mut self,
            stamp: Stamp,
            write: impl FnOnce(&[Option<Stamped<'_, CartBody>>], &mut CartBody) -> R,
        ) -> (R, Result<(), &'static str>) {
            let mut out = CartBody::zeroed();
            let n = self.inbox.len();
            let r = with_newest(n, |s| self.newest(s), |inbox| write(inbox, &mut out));
            self.sent = Some((stamp, out));
            (r, if self.fail { Err("no loan") } else { Ok(()) })
        }
    }

    /// Wall time that stands `late_ns` after every planned instant.
    struct Late {
        late_ns: i64,
        cpu: Cell<u64>,
    }

    impl Clock for Late {
        type Cpu = NoClock;
        fn now_ns(&self, planned_ns: i64) -> i64 {
            planned_ns + self.late_ns
        }
        fn checks(&self, k: u64) -> bool {
            k == 0
        }
        fn thread_cpu_ns(&self) -> u64 {
            self.cpu.set(self.cpu.get() + 1_000);
            self.cpu.get()
        }
        fn read_bias_ns(&self) -> u64 {
            100
        }
        fn cpu(&self) -> &NoClock {
            &NoClock
        }
    }

    fn body(sample_ns: i64, position: f64, velocity: f64) -> CartBody {
        CartBody {
            sample_ns,
            position,
            velocity,
            ..CartBody::zeroed()
        }
    }

    fn config(overrun: OverrunPolicy, plant_clock: PlantClock) -> RunnerConfig {
        RunnerConfig {
            id: 1,
            offset_ns: 2_000_000,
            deadline_ns: 10_000_000,
            overrun,
            plant_clock,
            bound_ns: 5 * T,
        }
    }

    const T: i64 = 10_000_000;

    /// Cart 1's runner (overruns skipped, ideal plant), a virtual clock and a sink.
    fn ideal_cart() -> (
        Runner<'static, Carts>,
        VirtualClock<NoClock>,
        Collect<CartRecord>,
    ) {
        let r = Runner::new(&Carts, config(OverrunPolicy::Skip, PlantClock::Ideal));
        (r, VirtualClock(NoClock), Collect::with_capacity(3, 4, 1))
    }

    #[test]
    fn an_overrun_on_the_wall_plant_skips_to_the_next_release_ahead_and_never_bursts() {
        let model = Carts;
        let mut r = Runner::new(&model, config(OverrunPolicy::Skip, PlantClock::Wall));
        let mut net = Fixed::new(vec![Some((2, body(0, 1.0, 0.0)))]);
        let mut sink = Collect::with_capacity(3, 4, 1);
        // Published 3.5 periods after its release: releases 1, 2 and 3 have passed.
        let clock = Late {
            late_ns: 35 * T / 10,
            cpu: Cell::new(0),
        };
        let wake = r.release_ns(0);
        let next = r.sample(0, wake, &mut net, &clock, &mut sink);
        assert!(matches!(next, Next::Sample { k: 4, .. }), "{next:?}");
        let s = r.stats();
        assert_eq!((s.deadline_misses, s.skipped_releases), (1, 3));
        let logged = sink.agents[1].samples[0];
        assert!(logged.timing.deadline_miss);
        assert_eq!(logged.timing.compute_wall_ns, 35 * T as u64 / 10);
        // The executor's time is its awake time on the monotonic clock (the model's
        // step timed nothing); sample 0 is a check sample: the thread clock advanced
        // 1 us between its two reads, less their 0.1 us.
        assert_eq!(logged.timing.cpu_executor_ns, 35 * T as u64 / 10);
        assert!(logged.timing.phases.measured());
        assert_eq!(logged.timing.phases.thread_check_ns, 900);
        assert_eq!(logged.timing.phases.switches, 0);
    }

    #[test]
    fn the_ideal_plant_runs_every_sample_and_warn_and_stop_do_what_they_say() {
        let model = Carts;
        let late = Late {
            late_ns: 2 * T,
            cpu: Cell::new(0),
        };
        let mut sink = Collect::with_capacity(3, 4, 1);
        for (policy, clock, want) in [
            (OverrunPolicy::Skip, PlantClock::Ideal, Some(1)),
            (OverrunPolicy::Warn, PlantClock::Wall, Some(1)),
            (OverrunPolicy::Stop, PlantClock::Wall, None),
        ] {
            let mut r = Runner::new(&model, config(policy, clock));
            let mut net = Fixed::new(vec![Some((2, body(0, 1.0, 0.0)))]);
            let next = r.sample(0, r.release_ns(0), &mut net, &late, &mut sink);
            let got = match next {
                Next::Sample { k, .. } => Some(k),
                Next::Stop => None,
            };
            assert_eq!(got, want, "{policy:?} {clock:?}");
            assert_eq!(r.stats().stopped_by_overrun, want.is_none());
            assert_eq!(r.stats().skipped_releases, 0);
        }
    }

    #[test]
    fn a_packet_beyond_its_reach_coasts_then_brakes_to_rest_on_the_safe_input() {
        let (mut r, clock, mut sink) = ideal_cart();
        let k = 100;
        let t = r.release_ns(k);
        // Stamped more than M T = 50 ms before the sample.
        let mut net = Fixed::new(vec![Some((2, body(t - 60_000_000, 1.0, 0.0)))]);
        r.sample(k, t, &mut net, &clock, &mut sink);
        let s = *r.stats();
        assert_eq!((s.coasted_samples, s.coasting_since_ns), (1, Some(t)));
        assert_eq!((s.safe_stop_samples, s.safe_stop_since_ns), (1, Some(t)));
        let x = Carts.start(1, Start::Initial).1;
        let sent = net.sent.unwrap().1;
        assert_eq!(sent.acceleration, -x.velocity / 0.01);
        assert!(sink.agents[1].samples[0].record.safe_stop);
        // One period of braking: at rest.
        assert!(r.plant_state(k + 1).velocity.abs() < 1e-12);
        // A fresh packet ends the coasting.
        net.inbox[0] = Some((2, body(r.release_ns(k + 1), 1.0, 0.0)));
        r.sample(k + 1, r.release_ns(k + 1), &mut net, &clock, &mut sink);
        assert_eq!(r.stats().coasting_since_ns, None);
        assert_eq!(r.stats().coasted_samples, 1);
    }

    #[test]
    fn every_sample_is_recorded_with_the_ages_and_a_failed_send_is_reported() {
        let (mut r, clock, mut sink) = ideal_cart();
        let mut net = Fixed::new(vec![None]);
        r.sample(0, r.release_ns(0), &mut net, &clock, &mut sink);
        assert!(sink.agents[1].ages.is_empty(), "no packet, no age");
        net.inbox[0] = Some((2, body(1_000_000, 1.0, 0.0)));
        net.fail = true;
        let next = r.sample(1, r.release_ns(1), &mut net, &clock, &mut sink);
        assert!(matches!(
            next,
            Next::Sample {
                k: 2,
                publish_error: Some("no loan")
            }
        ));
        let age = sink.agents[1].ages[0];
        assert_eq!(
            (age.from, age.to, age.age_ns),
            (2, 1, r.release_ns(1) - 1_000_000)
        );
        assert_eq!(r.stats().publish_failures, 1);
        let (stamp, _) = net.sent.unwrap();
        assert_eq!(
            stamp,
            Stamp {
                sample_index: 1,
                sample_ns: r.release_ns(1)
            }
        );
        let samples = &sink.agents[1].samples;
        assert_eq!(samples.iter().map(|s| s.k).collect::<Vec<_>>(), [0, 1]);
        assert_eq!(samples[1].timing, Timing::default());
    }

    #[test]
    fn a_restarted_agent_resumes_at_its_restart_instant_from_its_last_packet() {
        let model = Carts;
        let cfg = config(OverrunPolicy::Skip, PlantClock::Ideal);
        let last = CartBody {
            acceleration: 2.0,
            ..body(40_000_000, 1.0, -1.0)
        };
        let stamped = Stamped {
            from: 1,
            sample_index: 4,
            sample_ns: last.sample_ns,
            send_ns: last.sample_ns,
            body: &last,
        };
        let mut r = Runner::resume(&model, cfg, 7, &stamped);
        let x = r.plant_state(7);
        // Sample 7 is released at 72 ms, 32 ms after the packet's sample: the held
        // acceleration carries the state on to then, not one period on.
        let tau = 0.032;
        assert!(
            (x.position - (1.0 - tau + 0.5 * 2.0 * tau * tau)).abs() < 1e-15,
            "{x:?}"
        );
        assert!((x.velocity - (-1.0 + 2.0 * tau)).abs() < 1e-15, "{x:?}");
        assert_eq!(r.release_ns(7), 7 * T + 2_000_000);
    }

    impl Record for u8 {
        const COLUMNS: &'static [&'static str] = &["byte"];
        fn values(&self, out: &mut impl FnMut(Value)) {
            out(Value::Int(i64::from(*self)));
        }
    }

    #[test]
    fn a_chunked_sink_hands_every_record_on_in_batches_of_its_capacity() {
        let mut batches = Vec::new();
        let mut sink: Chunked<u8, _> = Chunked::new(4, |c: Chunk<'_, u8>| {
            batches.push((c.samples.len(), c.packets.len(), c.ages.len()))
        });
        let logged = Logged {
            agent: 0,
            k: 0,
            t_ns: 0,
            timing: Timing::default(),
            record: 7u8,
        };
        for _ in 0..10 {
            sink.sample(&logged);
        }
        sink.finish();
        assert_eq!(batches, [(4, 0, 0), (4, 0, 0), (2, 0, 0)]);
    }

    #[test]
    fn logged_columns_and_values_agree() {
        let (mut r, clock, mut sink) = ideal_cart();
        let mut net = Fixed::new(vec![None]);
        r.sample(0, r.release_ns(0), &mut net, &clock, &mut sink);
        let logged = &sink.agents[1].samples[0];
        let mut values = 0;
        logged.values(&mut |_| values += 1);
        assert_eq!(Logged::<CartRecord>::columns().count(), values);
    }
}
