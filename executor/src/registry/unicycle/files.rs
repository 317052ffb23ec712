//! Seed 001's files of a run on processes, streamed from what its agents left: the
//! agents' logs merged in time order ([`RunLogs::merge`]) go through the same stream
//! writer as `phalanx simulate`'s records ([`latency_tools::stream`]), while the
//! launcher's annotations and the timeline's records are gathered on the way
//! ([`Gathered`]). Memory stays bounded whatever the run's length.

use std::path::Path;

use agents::run_records::{AgentInfo, SampleRecord};
use agents::runner::Logged;
use agents::scenario::Scenario;
use agents::unicycle::UnicycleRecord;
use latency_tools::stream::{StreamSetup, write_run_streamed};
use latency_tools::trace::TraceSpan;
use latency_tools::{ReportError, RunMeta, RunSummary, WriteOptions};

use crate::annotate::Gathered;
use crate::run_logs::{Merged, RunLogs, extent};

/// What streaming a run's logs into its files gave.
pub(crate) struct Streamed {
    /// The summary (not yet written: [`Streamed::summary_json`]), or the files that failed
    /// with the summary of the rest.
    pub summary: Result<RunSummary, ReportError>,
    pub gathered: Gathered,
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
    let (ends, mut failures) = logs.sample_ends::<Logged<UnicycleRecord>>();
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
    let mut gathered = Gathered::new(logs, plan.bound_ns(), extent(&ends), span);
    // The caller adds the launcher's annotations and writes summary.json once.
    let options = WriteOptions {
        summary_to_caller: true,
        ..WriteOptions::default()
    };
    let (summary, read) = write_run_streamed(dir, meta, setup, &options, |stream| {
        logs.merge::<Logged<UnicycleRecord>>(period, true, |m| match m {
            Merged::Sample {
                incarnation,
                sample,
            } => {
                let sample = SampleRecord::from(sample);
                stream.sample(&sample);
                gathered.sample(incarnation, &sample);
            }
            Merged::Skipped {
                agent,
                release_ns,
                lateness_ns,
            } => stream.skipped(agent, release_ns, lateness_ns),
            Merged::Packet(p) => {
                stream.packet(p);
                gathered.packet(p);
            }
            Merged::Age(a) => {
                stream.age(a);
                gathered.age(a);
            }
        })
    });
    failures.extend(read);
    Streamed {
        summary,
        gathered,
        failures,
    }
}

impl Streamed {
    /// The summary to annotate and write, as JSON, and what failed of the other files;
    /// an error when the files gave no summary at all.
    pub(crate) fn summary_json(
        &self,
        dir: &Path,
    ) -> anyhow::Result<(serde_json::Value, Option<String>)> {
        let (summary, failed) = match &self.summary {
            Ok(s) => (s, None),
            Err(ReportError::Outputs { summary, .. }) => (&**summary, self.summary.as_ref().err()),
            Err(e) => {
                return Err(anyhow::anyhow!(
                    "writing the outputs into {}: {e}",
                    dir.display()
                ));
            }
        };
        let failed = failed.map(|e| format!("writing the outputs into {}: {e}", dir.display()));
        Ok((serde_json::to_value(summary)?, failed))
    }
}
