//! What a real run adds to `summary.json` beyond latency-tools' summary: faults
//! (`faults.json`, fault counts per agent), the timeline (`trace.json`) and per-process
//! facts (executor CPU, memory, lost records).

use std::path::Path;

use agents::record::{AgentInfo, AgentRecords};
use anyhow::Context;
use latency_tools::trace::{MAX_TRACE_BYTES, TraceFault, TraceInput, TraceSpan};

use crate::launcher::FaultEvent;
use crate::records_io::AgentFile;

/// Per-agent fault counts from the records.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct AgentFaults {
    pub agent: usize,
    pub restarts: u32,
    /// Samples on predictions older than M T (a parent was dead or late).
    pub coasted_samples: u64,
    /// Samples with zero input because no prediction covered them.
    pub safe_stop_samples: u64,
    /// First sample instant of a safe stop, s since t0.
    pub first_safe_stop_s: Option<f64>,
}

fn counts(records: &[AgentRecords], restarts: &[u32]) -> Vec<AgentFaults> {
    records
        .iter()
        .enumerate()
        .map(|(i, r)| AgentFaults {
            agent: i,
            restarts: restarts.get(i).copied().unwrap_or(0),
            coasted_samples: r.samples.iter().filter(|s| s.coasted).count() as u64,
            safe_stop_samples: r.samples.iter().filter(|s| s.safe_stop).count() as u64,
            first_safe_stop_s: r
                .samples
                .iter()
                .find(|s| s.safe_stop)
                .map(|s| s.t_ns as f64 * 1e-9),
        })
        .collect()
}

/// Writes `faults.json` (the events and per-agent counts) and adds `faults` and, per
/// agent, `restarts`, `coasted_samples` and `safe_stop_samples` to `summary.json`.
/// Returns the events. `records` are seed 001's, or any model's timing shells
/// ([`latency_tools::model_run::timing_shell`]).
pub fn faults<'a>(
    dir: &Path,
    records: &[AgentRecords],
    events: &'a [FaultEvent],
    restarts: &[u32],
) -> anyhow::Result<&'a [FaultEvent]> {
    let per_agent = counts(records, restarts);
    let doc = serde_json::json!({
        "schema_version": latency_tools::schema::FAULTS,
        "events": events,
        "agents": per_agent,
    });
    latency_tools::files::write_atomic(
        &dir.join("faults.json"),
        serde_json::to_string_pretty(&doc)?.as_bytes(),
    )
    .context("writing faults.json")?;
    edit_summary(dir, |summary| {
        summary["faults"] = serde_json::to_value(events).unwrap_or_default();
        if let Some(agents) = summary["agents"].as_array_mut() {
            for (a, f) in agents.iter_mut().zip(&per_agent) {
                a["restarts"] = f.restarts.into();
                a["coasted_samples"] = f.coasted_samples.into();
                a["safe_stop_samples"] = f.safe_stop_samples.into();
            }
        }
    })?;
    Ok(events)
}

/// Writes `trace.json` (the timeline, see [`latency_tools::trace`]) for `span` and lists
/// it, with what it holds, under `trace` in `summary.json`. Nothing for
/// [`TraceSpan::Off`]. `name` and `period_ns` are the scenario's.
pub fn trace(
    dir: &Path,
    (name, period_ns): (&str, i64),
    (agents, records): (&[AgentInfo], &[AgentRecords]),
    events: &[FaultEvent],
    span: TraceSpan,
) -> anyhow::Result<()> {
    let faults: Vec<TraceFault> = events
        .iter()
        .map(|e| TraceFault {
            t_ns: (e.t_s * 1e9).round() as i64,
            agent: e.agent as u32,
            kind: e.kind,
            detail: &e.detail,
        })
        .collect();
    let input = TraceInput {
        scenario: name,
        period_ns,
        agents,
        records,
        faults: &faults,
    };
    let path = dir.join(latency_tools::files::TRACE_JSON);
    let Some(stats) = latency_tools::trace::write_trace(&path, &input, span, MAX_TRACE_BYTES)?
    else {
        return Ok(());
    };
    edit_summary(dir, |summary| {
        summary["trace"] = serde_json::to_value(&stats).unwrap_or_default();
        summary["trace"]["span"] = span.to_string().into();
        if let Some(files) = summary["files"].as_array_mut() {
            files.push(latency_tools::files::TRACE_JSON.into());
        }
    })
}

/// The message a run ends with when the leader (agent `leader`) was lost.
pub fn leader_message(records: &[AgentRecords], leader: usize, events: &[FaultEvent]) -> String {
    let t = events
        .iter()
        .find(|e| e.kind == "leader_lost")
        .map_or(f64::NAN, |e| e.t_s);
    let stopped: Vec<String> = counts(records, &[])
        .iter()
        .filter(|f| f.agent != leader)
        .map(|f| match f.first_safe_stop_s {
            Some(s) => format!(
                "agent {} coasted {} samples and stopped safely at t = {s:.3} s",
                f.agent, f.coasted_samples
            ),
            None => format!("agent {} coasted {} samples", f.agent, f.coasted_samples),
        })
        .collect();
    format!(
        "the leader (agent {leader}) was lost at t = {t:.3} s and the run ended: {}",
        stopped.join("; ")
    )
}

/// How a run ended, added to `summary.json`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Completion {
    /// The launcher saw the run to its end (its duration, or the leader lost) and
    /// collected every record.
    pub complete: bool,
    /// A stop signal (SIGINT, SIGTERM, SIGHUP) ended the run early.
    pub interrupted: bool,
    /// The launcher died; the summary was rebuilt from the agents' logs by `phalanx report`.
    pub launcher_lost: bool,
    /// When the stop signal was seen, s since t0 (interrupted runs).
    pub stopped_at_s: Option<f64>,
    /// The latest sample any agent recorded, s since t0.
    pub last_sample_s: Option<f64>,
}

fn last_sample_s(records: &[AgentRecords]) -> Option<f64> {
    records
        .iter()
        .filter_map(|r| r.samples.iter().map(|s| s.t_ns).max())
        .max()
        .map(|t| t as f64 * 1e-9)
}

impl Completion {
    /// A run its launcher collected, stopped by a signal at `stopped_at_s` if any.
    pub fn collected(records: &[AgentRecords], stopped_at_s: Option<f64>) -> Completion {
        Completion {
            complete: stopped_at_s.is_none(),
            interrupted: stopped_at_s.is_some(),
            launcher_lost: false,
            stopped_at_s,
            last_sample_s: last_sample_s(records),
        }
    }

    /// A run whose launcher died, rebuilt from what its agents logged.
    pub fn launcher_lost(records: &[AgentRecords]) -> Completion {
        Completion {
            complete: false,
            interrupted: false,
            launcher_lost: true,
            stopped_at_s: None,
            last_sample_s: last_sample_s(records),
        }
    }
}

/// Adds `complete`, `interrupted`, `launcher_lost`, `stopped_at_s` and `last_sample_s`
/// to `summary.json`.
pub fn completion(dir: &Path, c: &Completion) -> anyhow::Result<()> {
    let fields = serde_json::to_value(c)?;
    edit_summary(dir, |summary| {
        if let (Some(s), Some(f)) = (summary.as_object_mut(), fields.as_object()) {
            s.extend(f.clone());
        }
    })
}

/// Rewrites `summary.json` with `edit` applied, atomically.
pub(crate) fn edit_summary(
    dir: &Path,
    edit: impl FnOnce(&mut serde_json::Value),
) -> anyhow::Result<()> {
    let path = dir.join("summary.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut summary: serde_json::Value =
        serde_json::from_str(&text).context("parsing summary.json")?;
    edit(&mut summary);
    latency_tools::files::write_atomic(&path, serde_json::to_string_pretty(&summary)?.as_bytes())
        .context("writing summary.json")
}

/// Per agent, from the last incarnation's exit file (absent when the agent was killed and
/// left none):
/// - `executor_cpu_ns_per_sample`: the median over its samples of the thread CPU a sample
///   cost outside the control code (wake-up to recording; sleeping excluded), the
///   executor's own work; `executor_cpu_ns_per_sample_mean` is the mean, which on a VM
///   also carries the stolen time of host stalls;
/// - `loop_cpu_ns_per_sample`: the loop's whole thread CPU per sample, sleeping and waking
///   included (compare with the bare baseline of `bench scale`);
/// - `process_cpu_ns_per_sample`: the whole process's CPU per sample over the loop, every
///   thread (iceoryx2's included): what the thread clock cannot see shows here;
/// - `rss_start_kb`, `rss_end_kb`, `records_lost`, `skipped_releases`.
pub fn processes(
    dir: &Path,
    records: &[AgentRecords],
    files: &[Option<AgentFile>],
) -> anyhow::Result<()> {
    edit_summary(dir, |summary| {
        let Some(agents) = summary["agents"].as_array_mut() else {
            return;
        };
        for (i, a) in agents.iter_mut().enumerate() {
            let Some(f) = files.get(i).and_then(|f| f.as_ref()) else {
                continue;
            };
            let samples = &records[i].samples;
            let n = f.samples_taken.max(1);
            let tail = &samples[samples.len().saturating_sub(f.samples_taken as usize)..];
            let mut executor: Vec<u64> = tail.iter().map(|s| s.cpu_executor_ns).collect();
            executor.sort_unstable();
            let mean = executor.iter().sum::<u64>() / executor.len().max(1) as u64;
            a["loop_cpu_ns_per_sample"] = (f.loop_cpu_ns / n).into();
            a["process_cpu_ns_per_sample"] = (f.process_cpu_ns / n).into();
            a["executor_cpu_ns_per_sample"] = executor
                .get(executor.len() / 2)
                .map_or(serde_json::Value::Null, |&m| m.into());
            a["executor_cpu_ns_per_sample_mean"] = mean.into();
            a["rss_start_kb"] = f.rss_start_kb.into();
            a["rss_end_kb"] = f.rss_end_kb.into();
            a["records_lost"] = f.records_lost.into();
            a["skipped_releases"] = f.skipped_releases.into();
        }
    })
}
