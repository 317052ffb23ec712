//! Seed 001's files of a run on processes, streamed from what its agents left: the
//! agents' logs merged in time order ([`RunLogs::merge`]) go through the same stream
//! writer as `phalanx simulate`'s records ([`latency_tools::stream`]), while the
//! launcher's annotations ([`Tally`]) and the timeline's records ([`TraceRecords`]) are
//! gathered on the way. Memory stays bounded whatever the run's length.

use std::path::Path;

use agents::record::{AgentInfo, SampleRecord};
use agents::scenario::Scenario;
use latency_tools::stream::{StreamSetup, write_run_streamed};
use latency_tools::trace::{MAX_TRACE_BYTES, TraceRecords, TraceSpan};
use latency_tools::{ReportError, RunMeta, RunSummary, WriteOptions};

use crate::annotate::Tally;
use crate::run_logs::{Merged, RunLogs, extent};

/// What streaming a run's logs into its files gave.
pub(crate) struct Streamed {
    pub summary: Result<RunSummary, ReportError>,
    pub tally: Tally,
    pub trace: TraceRecords,
    /// Logs that could not be read (the rest was written all the same).
    pub failures: Vec<String>,
}

/// Writes seed 001's files of the run `logs` of `scenario` into `dir`: the agents `infos`,
/// the timeline's records gathered for `span`.
pub(crate) fn write(
    dir: &Path,
    meta: &RunMeta,
    scenario: &Scenario,
    (logs, infos): (&RunLogs, Vec<AgentInfo>),
    span: TraceSpan,
) -> Streamed {
    let plan = &scenario.plan;
    let n = plan.agents();
    let (ends, mut failures) = logs.sample_ends::<SampleRecord>();
    let period = plan.period_ns;
    let setup = StreamSetup {
        agents: infos,
        neighbours: (0..n)
            .map(|i| {
                (plan.topology.parents(i).iter())
                    .map(|&(j, _)| j as u32)
                    .collect()
            })
            .collect(),
        last_k: ends.iter().map(|e| e.map(|e| e.last.k)).collect(),
        lag_ns: logs.stream_lag_ns(period, plan.bound_ns()),
    };
    let mut tally = Tally::new(&logs.last_incarnations(), plan.bound_ns());
    let mut trace = TraceRecords::new(span, extent(&ends), n, MAX_TRACE_BYTES);
    let options = WriteOptions::default();
    let (summary, read) = write_run_streamed(dir, meta, setup, &options, |stream| {
        logs.merge::<SampleRecord>(period, true, |m| match m {
            Merged::Sample {
                incarnation,
                sample,
            } => {
                stream.sample(sample);
                tally.sample(incarnation, sample);
                trace.sample(sample);
            }
            Merged::Skipped {
                agent,
                release_ns,
                lateness_ns,
            } => stream.skipped(agent, release_ns, lateness_ns),
            Merged::Packet(p) => {
                stream.packet(p);
                trace.packet(p);
            }
            Merged::Age(a) => {
                stream.age(a);
                tally.age(a);
                trace.age(a);
            }
        })
    });
    failures.extend(read);
    Streamed {
        summary,
        tally,
        trace,
        failures,
    }
}
