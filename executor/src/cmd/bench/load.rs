//! Scenarios for the load benchmarks: a star of `n` agents at a given rate, and how a real
//! run of it went.

use std::path::{Path, PathBuf};

use latency_tools::breakdown::LoopBreakdown;

use super::floors::Floors;
use crate::cmd::run::{RunRequest, run_scenario};
use crate::scenario_file::ScenarioText;

/// A star of `n` agents (leader plus n - 1 followers on a circle) at `rate_hz`, no added
/// delay, for `duration_s`.
pub fn star_scenario(n: usize, rate_hz: f64, duration_s: f64, priority: u32) -> ScenarioText {
    let offsets: Vec<String> = (1..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / (n - 1).max(1) as f64;
            format!("[{:.4}, {:.4}]", 0.6 * a.cos(), 0.6 * a.sin())
        })
        .collect();
    let text = format!(
        r#"name = "star{n}-{rate_hz}hz"
period_ms = {period_ms}
M = 1
duration_s = {duration_s}
seed = 3
[topology]
preset = "star:{n}"
[formation]
kind = "fixed"
offsets = [{offsets}]
[initial]
error_m = [0.01, -0.01]
[offsets]
policy = "spread"
[executor]
priority = {priority}
overrun = "skip"
on_fault = "abandon"
"#,
        period_ms = 1000.0 / rate_hz,
        offsets = offsets.join(", "),
    );
    ScenarioText {
        name: format!("<bench star:{n} at {rate_hz} Hz>"),
        text,
    }
}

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
    /// Mean over agents of the whole process's CPU per sample (every thread), ns.
    pub process_cpu_ns_per_sample: f64,
    /// The cost floors of the loop's parts, measured right after the trial on the same
    /// core at the same rate (None when not measured).
    pub floors_ns: Option<Floors>,
    /// Largest resident-memory growth of one agent over its loop, kB.
    pub rss_growth_kb: u64,
    pub records_lost: u64,
}

impl LoadTrial {
    pub fn miss_rate(&self) -> f64 {
        self.deadline_misses as f64 / self.samples.max(1) as f64
    }
}

/// Runs the star of `n` agents on real processes and sums its summary.
pub fn run_star(
    n: usize,
    rate_hz: f64,
    duration_s: f64,
    priority: u32,
    out: &Path,
) -> anyhow::Result<LoadTrial> {
    let req = RunRequest {
        text: Some(star_scenario(n, rate_hz, duration_s, priority)),
        out: Some(PathBuf::from(out)),
        quiet: true,
        ..RunRequest::default()
    };
    let o = run_scenario(&req)?;
    let summary = o.unicycle_summary()?;
    let agents = summary.agents.len();
    let json = serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(
        o.dir.join("summary.json"),
    )?)?;
    let mut t = LoadTrial {
        agents,
        ..LoadTrial::default()
    };
    for (i, a) in summary.agents.iter().enumerate() {
        t.samples += a.samples;
        t.deadline_misses += a.deadline_misses;
        let p99_ns = a
            .metrics
            .get("lateness")
            .and_then(|m| m.p99_us)
            .map_or(0, |us| (us * 1e3) as u64);
        t.lateness_p99_ns = t.lateness_p99_ns.max(p99_ns);
        let control = &a.cpu_per_sample.total;
        t.control_cpu_ns_per_sample +=
            control.p50_us.or(control.mean_us).unwrap_or(0.0) * 1e3 / agents as f64;
        let j = &json["agents"][i];
        t.executor_cpu_ns_per_sample +=
            j["executor_cpu_ns_per_sample"].as_f64().unwrap_or(0.0) / agents as f64;
        t.loop_cpu_ns_per_sample +=
            j["loop_cpu_ns_per_sample"].as_f64().unwrap_or(0.0) / agents as f64;
        t.process_cpu_ns_per_sample +=
            j["process_cpu_ns_per_sample"].as_f64().unwrap_or(0.0) / agents as f64;
        let growth = j["rss_end_kb"]
            .as_u64()
            .unwrap_or(0)
            .saturating_sub(j["rss_start_kb"].as_u64().unwrap_or(0));
        t.rss_growth_kb = t.rss_growth_kb.max(growth);
        t.records_lost += j["records_lost"].as_u64().unwrap_or(0);
    }
    let parts: Vec<LoopBreakdown> = summary
        .agents
        .iter()
        .filter_map(|a| a.executor_cpu_breakdown_ns)
        .collect();
    t.executor_cpu_breakdown_ns = LoopBreakdown::median_of(&parts);
    Ok(t)
}
