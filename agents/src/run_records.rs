//! What a run records, the same for the virtual-time simulator and for real processes.
//!
//! Records are plain fixed-size values, appended to buffers reserved before the run, so
//! that recording costs no allocation on the real-time path. `latency-tools` turns them
//! into histograms, CSV files, `summary.json` and the report.

use crate::packet::Mode;

/// One sample of one agent. `#[repr(C)]` so agent processes can log records straight
/// into a shared file mapping that survives a crash.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SampleRecord {
    pub agent: u32,
    /// Sample counter k.
    pub k: u64,
    /// Sample instant `t0 + kT + eps_i`, ns since t0 (the planned release).
    pub t_ns: i64,
    /// Measured state (px, py, phi) at the sample.
    pub state: [f64; 3],
    /// Input (v, w) applied from this sample on.
    pub input: [f64; 2],
    /// Consensus tracking error e_i = y_i - r - rho_0i, eq. (5).
    pub error: [f64; 2],
    /// Control-law evaluations in this sample (counted where they happen).
    pub law_evals: u32,
    /// Exact ZOH steps (full or partial) in this sample.
    pub zoh_steps: u32,
    /// Times F's argument was clipped to the w_max domain in this sample.
    pub w_clips: u32,
    /// Thread CPU time in the control law (the actual input), ns.
    pub cpu_law_ns: u64,
    /// Thread CPU time in active prediction (the horizon), ns.
    pub cpu_prediction_ns: u64,
    /// Thread CPU time in observer reconstruction, ns.
    pub cpu_observer_ns: u64,
    /// The executor's own time in the sample, ns: its awake time from the wake-up to the
    /// end of recording on the monotonic clock (draining and validating packets,
    /// publishing, bookkeeping, the clock reads), less the control code's. Sleeping is not
    /// in it; on an RT thread nothing preempts it is the thread's CPU time, which check
    /// samples confirm ([`LoopPhases::thread_check_ns`]). 0 in virtual time.
    pub cpu_executor_ns: u64,
    /// A needed neighbour entry was absent (outside every held prediction).
    pub horizon_miss: bool,
    /// ||Gamma_i|| at this sample, the measured left part of condition (26).
    pub gamma_norm: f64,
    /// Distance between the measured position now and what this agent predicted for now
    /// M samples ago (NaN when it made no such prediction).
    pub prediction_error_m: f64,
    /// Wake-up minus planned release, ns (0 in virtual time).
    pub lateness_ns: i64,
    /// Wall time from wake-up to publish, ns (0 in virtual time).
    pub compute_wall_ns: u64,
    /// The sample finished after its deadline.
    pub deadline_miss: bool,
    /// A parent's newest packet was older than M T: this sample ran on older predictions.
    pub coasted: bool,
    /// No data for the actual input: zero input applied (safe stop).
    pub safe_stop: bool,
    /// Where the loop's time went in this sample (all zero in virtual time).
    #[serde(default)]
    pub phases: LoopPhases,
}

/// The phase boundaries of one sample of the real-time loop, ns after its wake-up,
/// read on the monotonic clock: each phase runs from its field to the next one's
/// (`wake` from 0 to `drain_ns`, `records` from `records_ns` to `end_ns`). All zero when
/// not measured (virtual time). `u32`: a sample longer than 4.29 s saturates.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LoopPhases {
    /// Draining the inbox starts (before: bookkeeping of the wake-up).
    pub drain_ns: u32,
    /// The model's step starts (before: packets drained, ages recorded, plant measured).
    pub step_ns: u32,
    /// The model's step ends and the packet is stamped and sent, then the next sample
    /// loaned ahead.
    pub publish_ns: u32,
    /// The input is applied to the plant.
    pub plant_ns: u32,
    /// Recording starts: the executor's CPU read and the histograms.
    pub records_ns: u32,
    /// Recording ends, just before this record is appended (the live status follows).
    pub end_ns: u32,
    /// Measuring the plant starts: the packets are drained and their ages recorded
    /// (between `drain_ns` and `step_ns`; 0 in records older than it, where the drain
    /// holds the measure).
    pub measure_ns: u32,
    /// On a check sample (one in a few, see [`crate::runner::Clock::checks`]): the
    /// thread CPU time from just before `drain_ns` to just after `end_ns`, less what the
    /// two reads add, ns; compared with `end_ns - drain_ns` it shows whether the
    /// monotonic figures are the thread's CPU (they differ when the thread was
    /// preempted or its host stole the time). 0: not a check sample.
    pub thread_check_ns: u32,
    /// On a check sample: the thread's involuntary context switches since the previous
    /// check sample.
    pub switches: u32,
}

impl LoopPhases {
    /// The phase names, in loop order, as the loop-cost breakdown names them.
    pub const NAMES: [&'static str; 6] = ["wake", "drain", "step", "publish", "plant", "records"];

    /// From monotonic instants: the wake-up, the starts of drain, step, publish, plant
    /// and records, and the end.
    pub fn since(wake_ns: i64, starts_ns: [i64; 5], end_ns: i64) -> LoopPhases {
        let d = |t: i64| (t - wake_ns).clamp(0, i64::from(u32::MAX)) as u32;
        LoopPhases {
            drain_ns: d(starts_ns[0]),
            step_ns: d(starts_ns[1]),
            publish_ns: d(starts_ns[2]),
            plant_ns: d(starts_ns[3]),
            records_ns: d(starts_ns[4]),
            end_ns: d(end_ns),
            measure_ns: 0,
            thread_check_ns: 0,
            switches: 0,
        }
    }

    /// Whether the loop measured them.
    pub fn measured(&self) -> bool {
        self.end_ns > 0
    }

    /// Each phase as `(name, start, end)`, ns after the wake-up, in loop order.
    pub fn spans(&self) -> [(&'static str, u32, u32); 6] {
        let b = [
            0,
            self.drain_ns,
            self.step_ns,
            self.publish_ns,
            self.plant_ns,
            self.records_ns,
            self.end_ns,
        ];
        std::array::from_fn(|i| (Self::NAMES[i], b[i], b[i + 1].max(b[i])))
    }
}

/// What happened to one packet on one edge.
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum PacketFate {
    /// Made visible to the receiver at `visible_ns`.
    Delivered,
    /// Dropped by the injected loss and never needed to keep the bound MT.
    Dropped,
    /// Failed validation at the receiver.
    Rejected,
}

/// One packet on one edge `from -> to`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PacketRecord {
    pub from: u32,
    pub to: u32,
    /// Sender's sample instant (the packet's stamp), ns since t0.
    pub sample_ns: i64,
    /// When it was published, ns since t0.
    pub send_ns: i64,
    /// When it reached the receiver's process (before injected delay), ns since t0.
    pub recv_ns: i64,
    /// When it became visible to the receiver's control law, ns since t0.
    pub visible_ns: i64,
    pub fate: PacketFate,
}

/// Age of the packet a receiver used from one neighbour at one of its samples.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AgeRecord {
    pub to: u32,
    pub from: u32,
    /// Receiver's sample instant, ns since t0.
    pub t_ns: i64,
    /// Receiver's sample instant minus the sender's stamp, ns; negative never happens in
    /// one host, and is flagged across hosts.
    pub age_ns: i64,
}

/// Fixed facts about one agent of a run.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AgentInfo {
    pub id: u32,
    /// d_i, section 3.
    pub depth: u32,
    /// H_i, the number of predicted steps it publishes.
    pub horizon: u32,
    /// Sample offset eps_i, ns.
    pub offset_ns: i64,
    /// Core it was pinned to (None in virtual time).
    pub core: Option<u32>,
    /// OS process id (None in virtual time).
    pub pid: Option<u32>,
    /// SCHED_FIFO priority granted (None: SCHED_OTHER or virtual time).
    pub priority: Option<u32>,
}

/// Everything one agent recorded: its samples `S` (seed 001's [`SampleRecord`] by
/// default; any model's logged form of a sample on processes), the packets it received
/// and the ages it used, the same for every model.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct AgentRecords<S = SampleRecord> {
    pub samples: Vec<S>,
    /// Packets received by this agent.
    pub packets: Vec<PacketRecord>,
    pub ages: Vec<AgeRecord>,
}

impl<S> Default for AgentRecords<S> {
    fn default() -> Self {
        AgentRecords {
            samples: Vec::new(),
            packets: Vec::new(),
            ages: Vec::new(),
        }
    }
}

/// What every logged sample says of its timing, whatever the model: the executor reads
/// records of any model back in time order by these.
pub trait Timed: Copy {
    /// Sample counter k.
    fn k(&self) -> u64;
    /// The planned sample instant, ns since t0.
    fn t_ns(&self) -> i64;
    /// Wake-up minus planned release, ns.
    fn lateness_ns(&self) -> i64;
}

impl Timed for SampleRecord {
    fn k(&self) -> u64 {
        self.k
    }
    fn t_ns(&self) -> i64 {
        self.t_ns
    }
    fn lateness_ns(&self) -> i64 {
        self.lateness_ns
    }
}

/// Everything a run recorded, in agent order.
#[derive(Clone, Debug)]
pub struct RunRecords {
    pub mode: Mode,
    pub agents: Vec<AgentInfo>,
    pub records: Vec<AgentRecords>,
}
