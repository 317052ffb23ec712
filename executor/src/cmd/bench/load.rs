//! The load benchmarks' runs: `n` agents of a registered model in its own scenario at a
//! given rate ([`crate::registry::Executable::scale_scenario`]), and how a real run of it
//! went.

use std::path::{Path, PathBuf};

use latency_tools::breakdown::LoopBreakdown;

use super::floors::Floors;
use crate::cmd::models::ModelEntry;
use crate::cmd::models::run_scenario;
use crate::request::RunRequest;
use crate::scenario_file::ScenarioText;

/// What one real run of a load scenario measured.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct LoadTrial {
    pub agents: usize,
    pub samples: u64,
    pub deadline_misses: u64,
    /// Worst agent's p99 release lateness, ns.
    pub lateness_p99_ns: u64,
    /// Mean over agents of the loop's thread CPU per sample (control code, executor work,
    /// and the kernel's cost of sleeping and waking), ns.
    pub loop_cpu_ns_per_sample: f64,
    /// Mean over agents of each agent's median thread CPU per sample outside the control
    /// code (wake-up to recording, sleeping excluded), ns: the executor's own work.
    pub executor_cpu_ns_per_sample: f64,
    /// Mean over agents of each agent's median control-code CPU per sample, ns.
    pub control_cpu_ns_per_sample: f64,
    /// The executor's own CPU per sample by phase of the loop, ns: per part the median
    /// over the trial's agents of each agent's breakdown (`summary.json`).
    pub executor_cpu_breakdown_ns: Option<LoopBreakdown>,
    /// The drain per packet it reads, ns: over the agents that read packets, the median
    /// of each one's drain divided by the packets delivered to it per sample (None when no
    /// agent reads any). Beside the floor of one raw receive ([`Floors::receive`]).
    pub drain_ns_per_packet: Option<f64>,
    /// Mean over agents of the whole process's CPU per sample (every thread), ns.
    pub process_cpu_ns_per_sample: f64,
    /// The cost floors of the loop's parts, measured right after the trial on the same
    /// core at the same rate (None when not measured).
    pub floors_ns: Option<Floors>,
    /// Largest resident-memory growth of one agent over its loop, kB.
    pub rss_growth_kb: u64,
    /// Peak resident memory of the launcher over the trial (the whole process: the run,
    /// then the merging and writing of the files), kB.
    pub launcher_peak_rss_kb: u64,
    pub records_lost: u64,
}

impl LoadTrial {
    pub fn miss_rate(&self) -> f64 {
        self.deadline_misses as f64 / self.samples.max(1) as f64
    }
}

/// Runs `n` agents of the binary's first registered model (seed 001's star in
/// `phalanx`) at `rate_hz` for `duration_s` on real processes: [`run_load`].
pub fn run_first_model(
    n: usize,
    rate_hz: f64,
    duration_s: f64,
    (priority, warm_us): (u32, u32),
    out: &Path,
) -> anyhow::Result<LoadTrial> {
    let entry = crate::cmd::models::named(crate::installed::first_name(), "the first model")?;
    let text = entry.scale_scenario(n, rate_hz, duration_s)?;
    let name = format!("<bench {}: {n} agents at {rate_hz} Hz>", entry.name());
    run_load_text(ScenarioText { name, text }, (priority, warm_us), out)
}

/// Runs `n` agents of `model` in its `bench scale` scenario
/// ([`crate::registry::Executable::scale_scenario`]: seed 001 a star, seed 000 a ring)
/// at `rate_hz` for `duration_s` on real processes (an agent that fails is abandoned)
/// and sums its `summary.json`, the same fields for every model.
pub fn run_load(
    model: ModelEntry,
    n: usize,
    (rate_hz, duration_s): (f64, f64),
    priority: u32,
    out: &Path,
) -> anyhow::Result<LoadTrial> {
    let text = model.scale_scenario(n, rate_hz, duration_s)?;
    let name = format!("<bench {}: {n} agents at {rate_hz} Hz>", model.name());
    run_load_text(ScenarioText { name, text }, (priority, 0), out)
}

/// Runs scenario `text` on real processes (an agent that fails is abandoned) and sums its
/// `summary.json`.
/// `--warm-us` `warm_us` (0: none).
pub fn run_load_text(
    text: ScenarioText,
    (priority, warm_us): (u32, u32),
    out: &Path,
) -> anyhow::Result<LoadTrial> {
    let req = RunRequest {
        text: Some(text),
        out: Some(PathBuf::from(out)),
        quiet: true,
        priority: Some(priority),
        warm_us,
        on_fault: Some(agents::scenario::FaultPolicy::Abandon),
        ..RunRequest::default()
    };
    crate::agent_process::reset_peak_rss();
    let o = run_scenario(&req)?;
    let mut t = trial(&o.json);
    t.launcher_peak_rss_kb = crate::agent_process::peak_rss_kb();
    Ok(t)
}

/// A trial's sums from its `summary.json`. The control code's CPU per sample is seed
/// 001's `cpu_per_sample.total` (0 for a model whose records do not time it).
fn trial(json: &serde_json::Value) -> LoadTrial {
    let list = json["agents"].as_array().cloned().unwrap_or_default();
    let agents = list.len();
    let mut t = LoadTrial {
        agents,
        ..LoadTrial::default()
    };
    let share = |v: &serde_json::Value| v.as_f64().unwrap_or(0.0) / agents.max(1) as f64;
    let mut parts: Vec<LoopBreakdown> = Vec::new();
    let mut per_packet: Vec<f64> = Vec::new();
    for j in &list {
        t.samples += j["samples"].as_u64().unwrap_or(0);
        t.deadline_misses += j["deadline_misses"].as_u64().unwrap_or(0);
        let p99_ns = j["metrics"]["lateness"]["p99_us"]
            .as_f64()
            .map_or(0, |us| (us * 1e3) as u64);
        t.lateness_p99_ns = t.lateness_p99_ns.max(p99_ns);
        let control = &j["cpu_per_sample"]["total"];
        let control_us = control["p50_us"].as_f64().or(control["mean_us"].as_f64());
        t.control_cpu_ns_per_sample += control_us.unwrap_or(0.0) * 1e3 / agents as f64;
        t.executor_cpu_ns_per_sample += share(&j["executor_cpu_ns_per_sample"]);
        t.loop_cpu_ns_per_sample += share(&j["loop_cpu_ns_per_sample"]);
        t.process_cpu_ns_per_sample += share(&j["process_cpu_ns_per_sample"]);
        let growth = j["rss_end_kb"]
            .as_u64()
            .unwrap_or(0)
            .saturating_sub(j["rss_start_kb"].as_u64().unwrap_or(0));
        t.rss_growth_kb = t.rss_growth_kb.max(growth);
        t.records_lost += j["records_lost"].as_u64().unwrap_or(0);
        if let Ok(b) =
            serde_json::from_value::<LoopBreakdown>(j["executor_cpu_breakdown_ns"].clone())
        {
            let delivered = j["counters"]["packets_delivered"].as_u64().unwrap_or(0);
            let samples = j["samples"].as_u64().unwrap_or(0);
            if delivered > 0 && samples > 0 {
                per_packet.push(b.drain / (delivered as f64 / samples as f64));
            }
            parts.push(b);
        }
    }
    t.executor_cpu_breakdown_ns = LoopBreakdown::median_of(&parts);
    t.drain_ns_per_packet =
        (!per_packet.is_empty()).then(|| latency_tools::compare::stats::median(&per_packet));
    t
}
