//! `summary.json`: what a run did, per agent and metric, and on which machine.

use std::collections::BTreeMap;

use agents::packet::Mode;

use crate::breakdown::LoopBreakdown;
use crate::hist::MetricStats;
use crate::meta::Machine;
use crate::recorder::{Counters, LateClasses};

/// Condition (26): `||K_i|| + max ||Gamma_i|| * ||K_i - I|| < 1`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Condition26 {
    /// Left side with the a-priori bound `max ||Gamma|| <= 2 sin(T w_max / 2)`.
    pub a_priori: f64,
    pub a_priori_ok: bool,
    /// Left side with the largest ||Gamma_i|| measured, max over the agents whose gains
    /// were given (null when none were).
    pub measured_max: Option<f64>,
    pub measured_ok: Option<bool>,
    /// The largest ||Gamma_i|| measured over all agents and samples.
    pub gamma_norm_max: f64,
}

/// Whether and when consensus was reached: from `reached_s` to the end of the run the
/// leader's tracking error `|e_0|` and every follower's formation error `|e_i|`
/// (`e_i = y_i - r - rho_0i`, eq. (5)) stay below `tolerance_m`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ConsensusReached {
    /// [`CONSENSUS_TOLERANCE_M`].
    pub tolerance_m: f64,
    /// Every agent's error ended below the tolerance (a claim: a sweep marks a point
    /// where it is false for some seed).
    pub reached_ok: bool,
    /// The first instant from which every agent's error stays below the tolerance to the
    /// end, s (null when it is not below at the end).
    pub reached_s: Option<f64>,
}

/// The tolerance of [`ConsensusReached`], m: 1 cm, a fifth of the default scenario's
/// initial formation error (5 cm) and some 40 times its steady error.
pub const CONSENSUS_TOLERANCE_M: f64 = 0.01;

/// The heading limit: the peak speed demanded against V* = l (1 + ky) / (2T).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HeadingLimit {
    pub v_star_mps: f64,
    pub v_peak_mps: f64,
    pub ok: bool,
}

/// Mean, median and p99 of one kind of CPU work per sample, µs. On a VM whose stolen
/// time is charged to the running thread, one host stall moves the mean by milliseconds
/// but not the median.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CpuStat {
    pub mean_us: Option<f64>,
    /// Absent in summaries written before it was recorded.
    #[serde(default)]
    pub p50_us: Option<f64>,
    pub p99_us: Option<f64>,
}

/// Thread CPU time per sample by kind of work.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CpuPerSample {
    pub law: CpuStat,
    pub prediction: CpuStat,
    pub observer: CpuStat,
    /// law + prediction + observer: the control code.
    pub total: CpuStat,
    /// The executor's own work per sample outside the control code (draining, validating,
    /// publishing, recording); empty in virtual time and in summaries written before it
    /// was recorded.
    #[serde(default)]
    pub executor: CpuStat,
}

/// Work per sample over the steady window: the samples at or after
/// `max(ts, steady_after_s)`, `ts = d_0 M T`. Before ts every input is zero and no law runs,
/// and just after it the observer baseline re-runs its ancestors partly across ts, so means
/// over the whole run are diluted by the wait and the transient.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SteadyCost {
    /// Start of the window, s since t0.
    pub start_s: f64,
    pub samples: u64,
    pub law_evals_per_sample_mean: f64,
    pub zoh_steps_per_sample_mean: f64,
    /// Thread CPU time (law + prediction + observer) per sample, ns.
    pub cpu_ns_per_sample_mean: f64,
    /// Medians: the count of a typical sample, unmoved by a minority of disturbed ones.
    pub law_evals_per_sample_median: u32,
    pub zoh_steps_per_sample_median: u32,
    /// Median thread CPU time per sample, ns: on a VM whose steal time counts as thread
    /// CPU time, one stall moves the mean by milliseconds but not the median.
    pub cpu_ns_per_sample_median: u64,
    /// Samples that coasted on a packet older than M T, stopped safely, missed a horizon
    /// entry or their deadline: their work differs from an undisturbed sample's.
    pub disturbed_samples: u64,
    /// Consensus tracking error |e_i| (5) over the same samples: RMS and largest, m (absent
    /// in summaries written before it was recorded).
    #[serde(default)]
    pub error_rms_m: Option<f64>,
    #[serde(default)]
    pub error_max_m: Option<f64>,
}

/// One agent's results.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AgentSummary {
    pub id: u32,
    pub depth: u32,
    pub horizon: u32,
    pub offset_ns: i64,
    pub core: Option<u32>,
    pub pid: Option<u32>,
    pub priority: Option<u32>,
    pub samples: u64,
    /// Largest |e_i| after `steady_after_s` (null when no sample is that late).
    pub steady_error_max_m: Option<f64>,
    pub steady_error_rms_m: Option<f64>,
    /// Largest distance between a measured position and its prediction M samples earlier.
    pub prediction_error_max_m: Option<f64>,
    /// From this instant to the end |e_i| stays below [`CONSENSUS_TOLERANCE_M`], s
    /// (null when its last sample is not below it).
    #[serde(default)]
    pub settled_s: Option<f64>,
    pub horizon_misses: u64,
    pub law_evals_per_sample_mean: f64,
    pub law_evals_per_sample_max: u32,
    pub zoh_steps_per_sample_mean: f64,
    pub zoh_steps_per_sample_max: u32,
    pub w_clips: u64,
    pub gamma_norm_max: f64,
    /// This agent's left side of (26) with its measured max ||Gamma_i||.
    pub condition_26_measured: Option<f64>,
    pub deadline_misses: u64,
    /// Release lateness in the late classes (disjoint: `late` excludes `too_late`).
    pub late: u64,
    pub too_late: u64,
    pub counters: Counters,
    pub cpu_per_sample: CpuPerSample,
    /// The executor's own CPU per sample by phase of the loop, ns, parts summing to it
    /// (see [`crate::breakdown`]); null in virtual time.
    #[serde(default)]
    pub executor_cpu_breakdown_ns: Option<LoopBreakdown>,
    /// The per-sample figures checked against the thread CPU clock, and the intervals
    /// where they disagree (see [`crate::cpu_check`]); absent in virtual time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_check: Option<crate::cpu_check::CpuCheck>,
    /// Counts and CPU per sample over the steady window (null when no sample is that late).
    #[serde(default)]
    pub steady_cost: Option<SteadyCost>,
    /// Percentiles per metric, by metric name (`lateness`, `age_from_0`, ...).
    pub metrics: BTreeMap<String, MetricStats>,
}

/// Counts over all agents.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Totals {
    pub samples: u64,
    pub deadline_misses: u64,
    pub horizon_misses: u64,
    pub late: u64,
    pub too_late: u64,
    pub drops: u64,
    pub rejections: u64,
    pub ages_over_bound: u64,
    pub events: u64,
}

/// Everything `summary.json` holds; with the CSV files and the `.hlog` it is enough to
/// rebuild the report.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunSummary {
    /// [`crate::schema::RUN_SUMMARY`]; absent in files written before it existed.
    #[serde(default)]
    pub schema_version: u32,
    pub phalanx_version: String,
    pub scenario: String,
    pub scenario_file: Option<String>,
    pub model: String,
    pub mode: Mode,
    pub horizon_rule: String,
    pub plant_clock: String,
    #[serde(rename = "T_s")]
    pub period_s: f64,
    #[serde(rename = "M")]
    pub m: u32,
    pub seed: u64,
    pub duration_s: f64,
    pub steady_after_s: f64,
    pub late_classes: LateClasses,
    pub hlog_interval_s: f64,
    pub condition_26: Condition26,
    pub heading_limit: HeadingLimit,
    /// Seed 001's consensus outcome (absent in files written before it, and for models
    /// whose summary is their own).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub consensus: Option<ConsensusReached>,
    pub totals: Totals,
    pub agents: Vec<AgentSummary>,
    pub machine: Machine,
    /// The files of the run, relative to its directory.
    pub files: Vec<String>,
    /// With [`crate::WriteOptions::timing_only`]: the plots every model's run has
    /// ([`crate::report::timing_figures`]), for the caller's page; not in `summary.json`.
    #[serde(skip)]
    pub timing_figures: Option<String>,
}
