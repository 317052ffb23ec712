//! What a real run adds to `summary.json` beyond latency-tools' summary: faults
//! (`faults.json`, fault counts per agent), the timeline (`trace.json`) and per-process
//! facts (executor CPU, memory, lost records).

use std::path::Path;

use agents::run_records::{AgeRecord, AgentInfo, PacketRecord, SampleRecord};
use anyhow::Context;
use latency_tools::counts::ValueCounts;
use latency_tools::trace::{MAX_TRACE_BYTES, TraceFault, TraceInput, TraceRecords, TraceSpan};

use crate::agent_file::AgentFile;
use crate::launcher::FaultEvent;
use crate::run_logs::RunLogs;
use crate::summary_file::{SummaryFile, TraceEntry};

/// Per-agent fault counts from the records.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct AgentFaults {
    pub agent: usize,
    pub restarts: u32,
    /// Samples on predictions older than M T (a parent was dead or late), safe stops
    /// aside: a sample that stopped safely ran on no prediction at all.
    pub coasted_samples: u64,
    /// Samples with zero input because no prediction covered them.
    pub safe_stop_samples: u64,
    /// First sample instant of a safe stop, s since t0.
    pub first_safe_stop_s: Option<f64>,
    /// When the launcher abandoned it (no restart left, or `on_fault = "abandon"`), s
    /// since t0; None: it was not abandoned.
    pub abandoned_at_s: Option<f64>,
}

/// When each of `n` agents was abandoned, from the launcher's fault events.
pub fn abandoned_at_s(events: &[FaultEvent], n: usize) -> Vec<Option<f64>> {
    let mut at = vec![None; n];
    for e in events.iter().filter(|e| e.kind == "abandoned") {
        if let Some(a) = at.get_mut(e.agent) {
            a.get_or_insert(e.t_s);
        }
    }
    at
}

/// What the launcher's annotations ([`Tally`]) and the timeline ([`TraceRecords`]) take
/// of a run's records as they stream to its files.
pub struct Gathered {
    pub tally: Tally,
    pub trace: TraceRecords,
}

impl Gathered {
    /// For the run `logs` whose samples span `extent` (ns since t0), ages above
    /// `bound_ns` counted, the timeline for `span`.
    pub fn new(logs: &RunLogs, bound_ns: i64, extent: (i64, i64), span: TraceSpan) -> Gathered {
        Gathered {
            tally: Tally::new(&logs.last_incarnations(), bound_ns),
            trace: TraceRecords::new(span, extent, logs.agents.len(), MAX_TRACE_BYTES),
        }
    }

    /// A sample (seed 001's, or any model's timing shell) of incarnation `incarnation`.
    pub fn sample(&mut self, incarnation: usize, s: &SampleRecord) {
        self.tally.sample(incarnation, s);
        self.trace.sample(s);
    }

    pub fn packet(&mut self, p: &PacketRecord) {
        self.trace.packet(p);
    }

    pub fn age(&mut self, a: &AgeRecord) {
        self.tally.age(a);
        self.trace.age(a);
    }
}

/// What the launcher's annotations need of a run's records, gathered one record at a
/// time as they stream to the files: per agent its fault counts, its last sample, the
/// executor's CPU per sample of its last incarnation, and the packet ages it used.
#[derive(Clone, Debug, Default)]
pub struct Tally {
    agents: Vec<AgentTally>,
    /// Ages below zero, above the bound, and their extremes.
    pub ages_negative: u64,
    pub ages_over_bound: u64,
    pub age_min_ns: Option<i64>,
    pub age_max_ns: Option<i64>,
    bound_ns: i64,
}

#[derive(Clone, Debug, Default)]
struct AgentTally {
    coasted: u64,
    safe_stop: u64,
    first_safe_stop_ns: Option<i64>,
    last_t_ns: Option<i64>,
    /// Its last incarnation (from 0), whose samples `executor_cpu_ns` counts.
    last_incarnation: usize,
    /// The executor's CPU per sample of the last incarnation, counted by value.
    executor_cpu_ns: ValueCounts,
}

impl Tally {
    /// For agents whose last incarnations are `last_incarnations` (from 0), ages above
    /// `bound_ns` counted.
    pub fn new(last_incarnations: &[usize], bound_ns: i64) -> Tally {
        Tally {
            agents: last_incarnations
                .iter()
                .map(|&last_incarnation| AgentTally {
                    last_incarnation,
                    ..AgentTally::default()
                })
                .collect(),
            bound_ns,
            ..Tally::default()
        }
    }

    /// One sample of incarnation `incarnation` of its agent (seed 001's record, or any
    /// model's timing shell, [`latency_tools::run_section::timing_shell`]).
    pub fn sample(&mut self, incarnation: usize, s: &SampleRecord) {
        let Some(a) = self.agents.get_mut(s.agent as usize) else {
            return;
        };
        a.coasted += u64::from(s.coasted && !s.safe_stop);
        if s.safe_stop {
            a.safe_stop += 1;
            a.first_safe_stop_ns.get_or_insert(s.t_ns);
        }
        a.last_t_ns = Some(a.last_t_ns.map_or(s.t_ns, |t| t.max(s.t_ns)));
        if incarnation == a.last_incarnation {
            a.executor_cpu_ns.add(s.cpu_executor_ns);
        }
    }

    /// The age of a packet a receiver used.
    pub fn age(&mut self, a: &AgeRecord) {
        self.ages_negative += u64::from(a.age_ns < 0);
        self.ages_over_bound += u64::from(a.age_ns > self.bound_ns);
        self.age_min_ns = Some(self.age_min_ns.map_or(a.age_ns, |m| m.min(a.age_ns)));
        self.age_max_ns = Some(self.age_max_ns.map_or(a.age_ns, |m| m.max(a.age_ns)));
    }

    /// Agent `i`'s last sample instant, ns since t0.
    pub fn last_sample_ns(&self, i: usize) -> Option<i64> {
        self.agents.get(i).and_then(|a| a.last_t_ns)
    }

    /// Per agent, its fault counts (`restarts` by agent index, the `events` say which
    /// were abandoned).
    fn counts(&self, restarts: &[u32], events: &[FaultEvent]) -> Vec<AgentFaults> {
        let abandoned = abandoned_at_s(events, self.agents.len());
        self.agents
            .iter()
            .enumerate()
            .map(|(i, a)| AgentFaults {
                agent: i,
                restarts: restarts.get(i).copied().unwrap_or(0),
                coasted_samples: a.coasted,
                safe_stop_samples: a.safe_stop,
                first_safe_stop_s: a.first_safe_stop_ns.map(|t| t as f64 * 1e-9),
                abandoned_at_s: abandoned[i],
            })
            .collect()
    }
}

/// An agent's fault counts as `summary.json` holds them.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SummaryFaults {
    pub restarts: u32,
    pub coasted_samples: u64,
    pub safe_stop_samples: u64,
    pub abandoned: bool,
    pub abandoned_at_s: Option<f64>,
}

/// Writes `faults.json` (the events and per-agent counts) and gives the summary the
/// `faults` and, per agent, its counts. Returns the events. `records` are seed 001's, or
/// any model's timing shells ([`latency_tools::run_section::timing_shell`]).
pub fn faults<'a>(
    (dir, summary): (&Path, &mut SummaryFile),
    tally: &Tally,
    events: &'a [FaultEvent],
    restarts: &[u32],
) -> anyhow::Result<&'a [FaultEvent]> {
    let per_agent = tally.counts(restarts, events);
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
    summary.faults = Some(events.to_vec());
    for (a, f) in summary.run.agents.iter_mut().zip(&per_agent) {
        a.faults = Some(SummaryFaults {
            restarts: f.restarts,
            coasted_samples: f.coasted_samples,
            safe_stop_samples: f.safe_stop_samples,
            abandoned: f.abandoned_at_s.is_some(),
            abandoned_at_s: f.abandoned_at_s,
        });
    }
    Ok(events)
}

/// Writes `trace.json` (the timeline, see [`latency_tools::trace`]) of the `records`
/// gathered for `span` and lists it, with what it holds, in the summary. Nothing for
/// [`TraceSpan::Off`]. `name` and `period_ns` are the scenario's.
pub fn trace(
    (dir, summary): (&Path, &mut SummaryFile),
    (name, period_ns): (&str, i64),
    (agents, records): (&[AgentInfo], &TraceRecords),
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
        faults: &faults,
    };
    let path = dir.join(latency_tools::files::TRACE_JSON);
    let Some(stats) = latency_tools::trace::write_trace(&path, &input, records, MAX_TRACE_BYTES)?
    else {
        return Ok(());
    };
    summary.trace = Some(TraceEntry {
        stats,
        span: span.to_string(),
    });
    summary
        .run
        .files
        .push(latency_tools::files::TRACE_JSON.into());
    Ok(())
}

/// The message a run ends with when the leader (agent `leader`) was lost.
pub fn leader_message(tally: &Tally, leader: usize, events: &[FaultEvent]) -> String {
    let t = events
        .iter()
        .find(|e| e.kind == "leader_lost")
        .map_or(f64::NAN, |e| e.t_s);
    let stopped: Vec<String> = tally
        .counts(&[], events)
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

/// How a run ended, in `summary.json`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Completion {
    /// The launcher saw the run to its end (its duration, or the leader lost) with every
    /// agent (none abandoned) and collected every record.
    pub complete: bool,
    /// The agents the launcher abandoned (ids; `agents[i].abandoned_at_s` says when).
    pub abandoned_agents: Vec<usize>,
    /// A stop signal (SIGINT, SIGTERM, SIGHUP) ended the run early.
    pub interrupted: bool,
    /// The launcher died; the summary was rebuilt from the agents' logs by `phalanx report`.
    pub launcher_lost: bool,
    /// When the stop signal was seen, s since t0 (interrupted runs).
    pub stopped_at_s: Option<f64>,
    /// The latest sample any agent recorded, s since t0.
    pub last_sample_s: Option<f64>,
}

fn last_sample_s(tally: &Tally) -> Option<f64> {
    tally
        .agents
        .iter()
        .filter_map(|a| a.last_t_ns)
        .max()
        .map(|t| t as f64 * 1e-9)
}

impl Completion {
    /// A run its launcher collected, stopped by a signal at `stopped_at_s` if any, with
    /// the launcher's fault `events` (which say who was abandoned).
    pub fn collected(
        tally: &Tally,
        stopped_at_s: Option<f64>,
        events: &[FaultEvent],
    ) -> Completion {
        let abandoned_agents: Vec<usize> = abandoned_at_s(events, tally.agents.len())
            .iter()
            .enumerate()
            .filter_map(|(i, at)| at.map(|_| i))
            .collect();
        Completion {
            complete: stopped_at_s.is_none() && abandoned_agents.is_empty(),
            abandoned_agents,
            interrupted: stopped_at_s.is_some(),
            launcher_lost: false,
            stopped_at_s,
            last_sample_s: last_sample_s(tally),
        }
    }

    /// A run whose launcher died, rebuilt from what its agents logged.
    pub fn launcher_lost(tally: &Tally) -> Completion {
        Completion {
            complete: false,
            abandoned_agents: Vec::new(),
            interrupted: false,
            launcher_lost: true,
            stopped_at_s: None,
            last_sample_s: last_sample_s(tally),
        }
    }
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
/// - `rss_start_kb`, `rss_end_kb`, `records_lost`, `skipped_releases`;
/// - `late_packets`: packets that came after the sample they were due at by the
///   visibility rule (a host stall), which `simulate` used earlier; `late_packets_first`
///   the first few, each `{from, sender_sample, due_sample, used_sample}`.
pub fn processes(summary: &mut SummaryFile, tally: &Tally, files: &[Option<AgentFile>]) {
    for (i, a) in summary.run.agents.iter_mut().enumerate() {
        let Some(f) = files.get(i).and_then(|f| f.as_ref()) else {
            continue;
        };
        let n = f.samples_taken.max(1);
        let executor = tally.agents.get(i).map(|t| &t.executor_cpu_ns);
        a.process = Some(ProcessFacts {
            loop_cpu_ns_per_sample: f.loop_cpu_ns / n,
            warm_ns_per_sample: f.warm_ns / n,
            process_cpu_ns_per_sample: f.process_cpu_ns / n,
            // The median: the value at rank n / 2 of the sorted values.
            executor_cpu_ns_per_sample: executor.and_then(|c| c.at_rank(c.count() / 2)),
            executor_cpu_ns_per_sample_mean: executor.map_or(0, ValueCounts::mean_floor),
            rss_start_kb: f.rss_start_kb,
            rss_end_kb: f.rss_end_kb,
            records_lost: f.records_lost,
            skipped_releases: f.skipped_releases,
            late_packets: f.edges.iter().map(|e| e.late).sum(),
            late_packets_first: f.late_packets.clone(),
        });
    }
}

/// What an agent's exit file says of its process, per sample ([`processes`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ProcessFacts {
    pub loop_cpu_ns_per_sample: u64,
    pub warm_ns_per_sample: u64,
    pub process_cpu_ns_per_sample: u64,
    pub executor_cpu_ns_per_sample: Option<u64>,
    pub executor_cpu_ns_per_sample_mean: u64,
    pub rss_start_kb: u64,
    pub rss_end_kb: u64,
    pub records_lost: u64,
    pub skipped_releases: u64,
    pub late_packets: u64,
    pub late_packets_first: Vec<crate::agent_file::LateUse>,
}
