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

/// The model a load benchmark runs: seed 001's star, or seed 000's ring.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LoadModel {
    /// A star of unicycles: the leader and n - 1 followers on a circle.
    #[default]
    Unicycle,
    /// A ring of double integrators in velocity consensus, the leader with full state
    /// (it reads every agent).
    DoubleIntegrator,
}

/// A ring of `n` double integrators (`model = "double-integrator"`) at `rate_hz`, no
/// added delay, spread offsets, for `duration_s`: velocity consensus (8) tracking a
/// constant reference with the saturated law (29).
pub fn ring_scenario(n: usize, rate_hz: f64, duration_s: f64) -> ScenarioText {
    let positions: Vec<String> = (0..n).map(|i| format!("{:.3}", i as f64 * 0.5)).collect();
    let velocities: Vec<String> = (0..n)
        .map(|i| format!("{:.3}", (i as f64 * 0.7).sin()))
        .collect();
    let text = format!(
        r#"model = "double-integrator"
name = "ring{n}-{rate_hz}hz"
graph = "ring:{n}"
consensus = "velocity"
gain = 1.0
saturation = 1.0
duration_s = {duration_s:?}
dt_s = {period_s:?}
initial_positions = [{positions}]
initial_velocities = [{velocities}]
[reference]
kind = "constant"
value = 0.5
[offsets]
policy = "spread"
"#,
        period_s = 1.0 / rate_hz,
        positions = positions.join(", "),
        velocities = velocities.join(", "),
    );
    ScenarioText {
        name: format!("<bench ring:{n} at {rate_hz} Hz>"),
        text,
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
    run_load(LoadModel::Unicycle, n, (rate_hz, duration_s), priority, out)
}

/// Runs `n` agents of `model` at `rate_hz` for `duration_s` on real processes (an agent
/// that fails is abandoned) and sums its `summary.json`, the same fields for every model.
pub fn run_load(
    model: LoadModel,
    n: usize,
    (rate_hz, duration_s): (f64, f64),
    priority: u32,
    out: &Path,
) -> anyhow::Result<LoadTrial> {
    let text = match model {
        LoadModel::Unicycle => star_scenario(n, rate_hz, duration_s, priority),
        LoadModel::DoubleIntegrator => ring_scenario(n, rate_hz, duration_s),
    };
    run_load_text(text, priority, out)
}

/// Runs scenario `text` on real processes (an agent that fails is abandoned) and sums its
/// `summary.json`.
pub fn run_load_text(text: ScenarioText, priority: u32, out: &Path) -> anyhow::Result<LoadTrial> {
    let req = RunRequest {
        text: Some(text),
        out: Some(PathBuf::from(out)),
        quiet: true,
        priority: Some(priority),
        on_fault: Some(agents::scenario::FaultPolicy::Abandon),
        ..RunRequest::default()
    };
    let o = run_scenario(&req)?;
    Ok(trial(&o.json))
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
        if let Ok(b) = serde_json::from_value(j["executor_cpu_breakdown_ns"].clone()) {
            parts.push(b);
        }
    }
    t.executor_cpu_breakdown_ns = LoopBreakdown::median_of(&parts);
    t
}
