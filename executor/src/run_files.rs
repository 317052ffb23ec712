//! The files of a run or simulation of any model, written while its records stream
//! by: [`Files::stream`] hands a [`Feed`] to the producer (the one sample loop in
//! virtual time, or the agents' logs merged in time order), which sends every record to
//! the one stream of the files every model has ([`latency_tools::stream`]: `metrics.csv`,
//! `events.csv`, `packets.csv`, `histograms.hlog`, `hgrm/`) and every sample to the
//! model's own files ([`Executable::own_files`]; by default `trajectories.csv` and
//! charts, [`latency_tools::record_stream::RecordStream`]; seed 001's from the stream,
//! [`Executable::paper_meta`]). At the end the run's part and the model's make the
//! typed summary ([`SummaryFile`]) the caller completes and writes once, and
//! `report.html` is the model's page with the run's timing table.
//! Used by `run`, `simulate` and the rebuild of a dead run.

use std::path::{Path, PathBuf};

use agents::agent::Model;
use agents::run_records::AgentInfo;
use agents::runner::Logged;
use anyhow::Context;
use latency_tools::run_section;

use crate::annotate;
use crate::exit::BadInput;
use crate::registry::{Executable, ModelFiles, OwnFiles, ProcessScenario};
use crate::request::RunRequest;
use crate::run_logs::{Merged, RunLogs};
use crate::scenario_file::ScenarioText;
use crate::summary_file::SummaryFile;
use agents::scenario::Overrides;

/// What streaming a model's run from its agents' logs gave, for the annotations.
pub(crate) struct LogsWritten {
    /// What failed of the files (and the logs that could not be read); the rest is written.
    pub failures: Vec<String>,
    pub gathered: annotate::Gathered,
    /// `summary.json` as the files made it, for the caller to annotate and write once.
    pub summary: SummaryFile,
}

/// Where and from what the files of a model's run or simulation are written.
pub(crate) struct Files<'a, M> {
    pub(crate) dir: &'a Path,
    pub(crate) st: &'a ScenarioText,
    pub(crate) overrides: agents::scenario::Overrides,
    pub(crate) name: &'a str,
    pub(crate) sc: &'a ProcessScenario<M>,
    pub(crate) plant_clock: &'a str,
    pub(crate) baseline: Option<latency_tools::WakeupBaseline>,
    pub(crate) scenario_file: Option<String>,
    /// The clock packet stamps are comparable on, when not one host's monotonic clock.
    pub(crate) clock_source: Option<String>,
    /// [`latency_tools::WriteOptions::outcomes_only`].
    pub(crate) outcomes_only: bool,
}

impl<M> Files<'_, M>
where
    M: Executable,
{
    /// What the one stream of a run's records ([`latency_tools::stream`]) is told of
    /// the run: its scenario, clocks, delay bound and late classes.
    pub(crate) fn meta(&self) -> anyhow::Result<(latency_tools::RunMeta, bool)> {
        let paper = M::paper_meta(self.st, &self.overrides, self.plant_clock)?;
        let is_paper = paper.is_some();
        let period = self.sc.model.period_ns();
        let mut meta = paper.unwrap_or_else(|| {
            let m = (self.sc.bound_ns / period.max(1)) as u32;
            let mut meta = latency_tools::RunMeta::new(
                self.name,
                agents::packet::Mode::Active,
                period as f64 * 1e-9,
                m,
            );
            meta.model = M::NAME.into();
            meta.seed = self.sc.network_seed;
            meta.duration_s = agents::plan::Plan::seconds(self.sc.duration_ns);
            meta.plant_clock = self.plant_clock.into();
            meta.late_classes = self.sc.late;
            meta
        });
        meta.scenario_file = self.scenario_file.clone();
        meta.baseline = self.baseline.clone();
        meta.cpu_phases = M::CPU_PHASES;
        meta.clock_source = self.clock_source.clone();
        Ok((meta, is_paper))
    }

    /// The stream's setup: every agent, the senders it reads, the index of its last
    /// sample and how late a record may come.
    pub(crate) fn stream_setup(
        &self,
        infos: &[AgentInfo],
        last_k: Vec<Option<u64>>,
        lag_ns: i64,
    ) -> latency_tools::stream::StreamSetup {
        latency_tools::stream::StreamSetup {
            agents: infos.to_vec(),
            neighbours: (0..infos.len())
                .map(|i| {
                    let from = self.sc.model.neighbours(i);
                    from.iter().map(|&j| j as u32).collect()
                })
                .collect(),
            last_k,
            lag_ns,
        }
    }

    /// Runs `produce` with a [`Feed`] into the run's files: those every model has
    /// through the one stream, the model's own (or the default `trajectories.csv` and
    /// charts) beside; returns the summary to write, what failed, and what `produce`
    /// returned.
    pub(crate) fn stream<T>(
        &self,
        infos: &[AgentInfo],
        (last_k, lag_ns, decimate): (Vec<Option<u64>>, i64, u64),
        produce: impl FnOnce(&mut Feed<'_, M>) -> T,
    ) -> anyhow::Result<(SummaryFile, Vec<String>, T)> {
        let dir = self.dir;
        let (meta, paper) = self.meta()?;
        // Seed 001's files come from the stream; every other model writes its own.
        let own = if paper {
            Own(Ok(None))
        } else {
            Own::<M>::new(dir, (self.st, &self.overrides), decimate)
        };
        let records = (own.is_default() && !paper)
            .then(|| {
                let charted = plotted_columns::<M>();
                latency_tools::record_stream::RecordStream::new(
                    dir,
                    decimate,
                    last_k.clone(),
                    charted,
                )
            })
            .transpose()
            .with_context(|| format!("writing the outputs into {}", dir.display()))?;
        let options = latency_tools::WriteOptions {
            decimate,
            summary_to_caller: true,
            timing_only: !paper,
            outcomes_only: self.outcomes_only,
        };
        let setup = self.stream_setup(infos, last_k, lag_ns);
        let (summary, (value, own, records)) =
            latency_tools::stream::write_run_streamed(dir, &meta, setup, &options, |stream| {
                let mut feed = Feed {
                    stream,
                    records,
                    own,
                };
                let value = produce(&mut feed);
                (value, feed.own, feed.records)
            });
        let mut failures = Vec::new();
        let summary = match summary {
            Ok(s) => s,
            Err(latency_tools::ReportError::Outputs {
                failures: f,
                summary,
            }) => {
                failures.extend(
                    f.iter()
                        .map(|f| format!("{}: {}", f.path.display(), f.message)),
                );
                *summary
            }
            Err(e) => {
                return Err(anyhow::anyhow!(
                    "writing the outputs into {}: {e}",
                    dir.display()
                ));
            }
        };
        let mut summary = summary;
        let figures = summary.timing_figures.take().unwrap_or_default();
        if paper {
            return Ok((self.paper_file(summary)?, failures, value));
        }
        let section = run_section::RunSection::of(&summary, M::CPU_PHASES);
        let own = match records {
            Some(records) => {
                let (series, failed) = records.finish(dir);
                failures.extend(failed.map(|f| format!("{}: {}", f.path.display(), f.message)));
                // As the default files are named: as the scenario text is.
                default_files::<M>(&self.st.name, series, &mut failures)
            }
            None => own.finish(self.st, &mut failures),
        };
        Ok((self.write_summary(own, section, &figures)?, failures, value))
    }

    /// Every file of a run from the agents' `logs`, streamed in time order
    /// ([`RunLogs::merge`], with the releases an agent skipped) into the run's files
    /// while the launcher's annotations and the timeline's records for `span` are
    /// gathered: memory does not grow with the run's length.
    pub(crate) fn stream_logs(
        &self,
        logs: &RunLogs,
        infos: &[AgentInfo],
        span: latency_tools::trace::TraceSpan,
    ) -> anyhow::Result<LogsWritten> {
        let (ends, mut failures) = logs.sample_ends::<Logged<M::Record>>();
        let period = self.sc.model.period_ns();
        let extent = crate::run_logs::extent(&ends);
        let mut gathered = annotate::Gathered::new(logs, self.sc.bound_ns, extent, span);
        let last_k = ends.iter().map(|e| e.map(|e| e.last.k)).collect();
        let lag_ns = logs.stream_lag_ns(period, self.sc.bound_ns);
        let (summary, written, read) = self.stream(infos, (last_k, lag_ns, 1), |feed| {
            logs.merge::<Logged<M::Record>>(period, true, |m| match m {
                Merged::Sample {
                    incarnation,
                    sample,
                } => {
                    let record = feed.sample(sample);
                    gathered.sample(incarnation, &record);
                }
                Merged::Skipped {
                    agent,
                    release_ns,
                    lateness_ns,
                } => feed.stream.skipped(agent, release_ns, lateness_ns),
                Merged::Packet(p) => {
                    feed.stream.packet(p);
                    gathered.packet(p);
                }
                Merged::Age(a) => {
                    feed.stream.age(a);
                    gathered.age(a);
                }
            })
        })?;
        failures.extend(read);
        failures.extend(written);
        Ok(LogsWritten {
            failures,
            gathered,
            summary,
        })
    }

    /// Seed 001's summary: its whole summary is the model's part, and kept typed.
    fn paper_file(&self, summary: latency_tools::RunSummary) -> anyhow::Result<SummaryFile> {
        let own = ModelFiles {
            summary: serde_json::to_value(&summary)?,
            report: String::new(),
            files: Vec::new(),
        };
        let mut file = self.summary_file(own, run_section::RunSection::of(&summary, M::CPU_PHASES));
        file.paper = Some(summary);
        Ok(file)
    }

    /// The summary to write: the run's part and the model's; the files listed are the
    /// model's, then the run's.
    fn summary_file(
        &self,
        mut own: ModelFiles,
        mut section: run_section::RunSection,
    ) -> SummaryFile {
        let listed: Vec<String> = (own.files.drain(..).map(String::from))
            .chain(std::mem::take(&mut section.files))
            .collect();
        for f in listed {
            if !section.files.contains(&f) {
                section.files.push(f);
            }
        }
        let scenario = (self.name, M::NAME, self.scenario_file.clone());
        let hash = latency_tools::compare::input::scenario_hash(
            self.st.text.as_bytes(),
            &overrides_text(&self.overrides),
        );
        SummaryFile::new(section, own.summary, scenario, hash)
    }

    /// `report.html` (the model's page with the plots every model's run has, `figures`,
    /// and the run's timing table), and the summary to write ([`Files::summary_file`]).
    fn write_summary(
        &self,
        own: ModelFiles,
        section: run_section::RunSection,
        figures: &str,
    ) -> anyhow::Result<SummaryFile> {
        let page = run_section::append_report(&own.report, &section, figures);
        let summary = self.summary_file(own, section);
        latency_tools::files::write_atomic(
            &self.dir.join(latency_tools::files::REPORT_HTML),
            page.as_bytes(),
        )
        .with_context(|| format!("writing {}", latency_tools::files::REPORT_HTML))?;
        Ok(summary)
    }
}

/// The command line's overrides of a scenario as they enter its content hash: the ones
/// given, `name=value` each, in a fixed order; empty when none.
fn overrides_text(o: &Overrides) -> String {
    let given = [
        o.mode.map(|m| format!("mode={m:?}")),
        o.horizon_rule.map(|h| format!("horizon={h:?}")),
        o.seed.map(|s| format!("seed={s}")),
        o.duration_s.map(|d| format!("duration_s={d}")),
    ];
    given.into_iter().flatten().collect::<Vec<_>>().join(";")
}

/// Every record of a run or simulation on its way to the files: to the one stream of
/// the files every model has, and each sample to the model's own files (or the default
/// `trajectories.csv`) too.
pub(crate) struct Feed<'s, M: Executable> {
    pub(crate) stream: &'s mut latency_tools::stream::RunStream,
    records: Option<latency_tools::record_stream::RecordStream<M::Record>>,
    own: Own<M>,
}

impl<M: Executable> Feed<'_, M> {
    /// One sample, in (time, agent) order; returns it as the stream read it.
    fn sample(&mut self, s: &Logged<M::Record>) -> agents::run_records::SampleRecord {
        let record = M::sample_record(s);
        self.stream.sample(&record);
        if let Some(r) = self.records.as_mut() {
            r.sample(s);
        }
        self.own.sample(s);
        record
    }
}

impl<M: Executable> agents::runner::Sink<M::Record> for Feed<'_, M> {
    fn sample(&mut self, s: &Logged<M::Record>) {
        Feed::sample(self, s);
    }

    fn packet(&mut self, p: &agents::run_records::PacketRecord) {
        self.stream.packet(p);
    }

    fn age(&mut self, r: &agents::run_records::AgeRecord) {
        self.stream.age(r);
    }
}

/// The files of the run of model `M` whose agents left `logs` ([`Files::stream_logs`]):
/// `(dir, scenario, request)`, `(name, process scenario, plant clock)`, the agents
/// `infos`.
pub(crate) fn stream_files<M>(
    (dir, st, req): (&Path, &ScenarioText, &RunRequest),
    (name, sc, plant_clock): (&str, &ProcessScenario<M>, &str),
    logs: &RunLogs,
    infos: &[AgentInfo],
) -> anyhow::Result<LogsWritten>
where
    M: Executable,
{
    let files = Files {
        dir,
        st,
        overrides: req.overrides.overrides(),
        name,
        sc,
        plant_clock,
        baseline: None,
        scenario_file: req.scenario.as_ref().map(|p| p.display().to_string()),
        clock_source: None,
        outcomes_only: false,
    };
    files.stream_logs(logs, infos, latency_tools::trace::TraceSpan::Off)
}

/// A model's own files as a run or simulation streams ([`Executable::own_files`]): the
/// default files (None), the model's, or the error that kept them from starting.
pub(crate) struct Own<M: Executable>(anyhow::Result<Option<Box<dyn OwnFiles<M::Record>>>>);

impl<M: Executable> Own<M> {
    fn new(dir: &Path, (st, overrides): (&ScenarioText, &Overrides), decimate: u64) -> Self {
        Own(M::own_files(dir, st, overrides, decimate))
    }

    /// The model writes no files of its own: the default `trajectories.csv` and charts.
    fn is_default(&self) -> bool {
        matches!(self.0, Ok(None))
    }

    fn sample(&mut self, s: &Logged<M::Record>) {
        if let Ok(Some(own)) = &mut self.0 {
            own.sample(s);
        }
    }

    /// The model's own part of the files (the default files' are [`default_files`]);
    /// what failed of it goes to `failures`.
    fn finish(self, st: &ScenarioText, failures: &mut Vec<String>) -> ModelFiles {
        match self.0.and_then(|own| own.map(|o| o.finish()).transpose()) {
            Ok(Some(own)) => own,
            Ok(None) => fallback_files::<M>(&st.name, "", None),
            Err(e) => {
                failures.push(format!("the model's files: {e:#}"));
                fallback_files::<M>(&st.name, "", None)
            }
        }
    }
}

/// The default files' part, `trajectories.csv` and the charts of the record's columns
/// `series` (a chart that failed goes to `failures`), for a scenario named `name`.
fn default_files<M: Executable>(
    name: &str,
    series: Vec<(&'static str, Vec<latency_tools::plot::Series>)>,
    failures: &mut Vec<String>,
) -> ModelFiles {
    let charted = series.iter().map(|(c, _)| c.to_string()).collect();
    let charts = latency_tools::record_files::series_charts(M::NAME, series).unwrap_or_else(|e| {
        failures.push(format!("the model's files: {e:#}"));
        String::new()
    });
    let mut own = fallback_files::<M>(name, &charts, Some(charted));
    own.files.push(latency_tools::files::TRAJECTORIES_CSV);
    own
}

/// The key of `summary.json` that lists the columns `report.html` charts, in order:
/// what `phalanx report` draws again from `trajectories.csv`.
pub(crate) const CHARTED_COLUMNS: &str = "charted_columns";

/// The part of `summary.json` of a model that writes no files of its own.
#[derive(serde::Serialize)]
struct FallbackPart<'a> {
    schema_version: u32,
    scenario: &'a str,
    model: &'static str,
    /// [`CHARTED_COLUMNS`], with the default files.
    #[serde(skip_serializing_if = "Option::is_none")]
    charted_columns: Option<Vec<String>>,
}

pub(crate) fn plotted_columns<M: Executable>() -> &'static [&'static str] {
    use agents::agent::Record as _;
    M::PLOTTED_COLUMNS.unwrap_or(<M::Record>::COLUMNS)
}

/// What a model's run has when the model's own files failed: its name and an empty page.
/// The model's files when it writes none of its own: its page holds `body` (HTML), its
/// summary the `charted` columns.
pub(crate) fn fallback_files<M: Model>(
    name: &str,
    body: &str,
    charted: Option<Vec<String>>,
) -> ModelFiles {
    let part = FallbackPart {
        schema_version: latency_tools::schema::MODEL_RUN,
        scenario: name,
        model: M::NAME,
        charted_columns: charted,
    };
    ModelFiles {
        summary: serde_json::to_value(part).unwrap_or_default(),
        report: format!(
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{name}</title></head><body>\n<h1>{name}</h1>\n<p>Model {}.</p>\n{body}</body></html>\n",
            M::NAME
        ),
        files: vec![
            latency_tools::files::SUMMARY_JSON,
            latency_tools::files::REPORT_HTML,
        ],
    }
}

/// `report.html` of a run or simulation of model `M` with the default model files
/// ([`generic_model_files`]) drawn again: the charts of the columns
/// `summary.json` lists from `trajectories.csv`, then the run's timing table.
pub(crate) fn redraw_model<M: crate::registry::Executable>(
    dir: &std::path::Path,
) -> anyhow::Result<PathBuf> {
    use latency_tools::files::{REPORT_HTML, SUMMARY_JSON, TRAJECTORIES_CSV};
    let incomplete = |what: String| {
        anyhow::Error::new(BadInput(format!(
            "{} is not a complete run directory of model \"{}\": {what}; give the directory of a finished run or simulation",
            dir.display(),
            M::NAME
        )))
    };
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name)).map_err(|e| incomplete(format!("{name}: {e}")))
    };
    let summary: serde_json::Value = serde_json::from_str(&read(SUMMARY_JSON)?)
        .map_err(|e| incomplete(format!("{SUMMARY_JSON}: {e}")))?;
    let Some(columns) = summary[crate::run_files::CHARTED_COLUMNS].as_array() else {
        return Err(incomplete(format!(
            "{SUMMARY_JSON} lists no `{}` (a run of this model with its own files, or of a Phalanx before 2026-12-19)",
            crate::run_files::CHARTED_COLUMNS
        )));
    };
    let columns: Vec<String> = columns
        .iter()
        .filter_map(|c| c.as_str().map(String::from))
        .collect();
    let series = latency_tools::record_files::csv_series(&read(TRAJECTORIES_CSV)?, &columns)
        .map_err(|e| incomplete(e.to_string()))?;
    let charts = latency_tools::record_files::series_charts(M::NAME, series)?;
    // The page is named as the scenario text was: its file, or the embedded default.
    let name = summary["scenario_file"]
        .as_str()
        .map_or_else(M::default_source, String::from);
    let mut page = crate::run_files::fallback_files::<M>(&name, &charts, None).report;
    if let Some(run) = latency_tools::run_section::run_section_of(&summary) {
        let figures = latency_tools::run_section::timing_figures_of(
            dir,
            summary["scenario"].as_str().unwrap_or(""),
            &run,
        )
        .map_err(|e| incomplete(e.to_string()))?;
        page = latency_tools::run_section::append_report(&page, &run, &figures);
    }
    let path = dir.join(REPORT_HTML);
    latency_tools::files::write_atomic(&path, page.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}
