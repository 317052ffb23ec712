//! `phalanx run` and `phalanx simulate` of every registered model, the built-in ones
//! included: validate, schedule, launch (or simulate in virtual time), collect, write.
//!
//! A run goes through [`run_model`], a simulation through [`simulate_model`]. Their
//! records go through the one stream of a run's records
//! ([`latency_tools::stream`], [`Feed`]): `metrics.csv`, `events.csv`, `packets.csv`,
//! `histograms.hlog` and `hgrm/`, the same for every model, with the run part of
//! `summary.json` ([`latency_tools::model_run::RunSection`]) and the timing table of
//! `report.html`; the model's own files ([`Executable::own_files`], or the default
//! `trajectories.csv` and charts) beside; then the launcher's annotations
//! (`faults.json`, `trace.json`, per-process CPU and memory, completion).

use std::path::Path;

use agents::agent::Model;
use agents::run_records::{AgentInfo, AgentRecords};
use agents::runner::Logged;
use anyhow::Context;
use latency_tools::model_run;

use crate::cmd::run::{
    RunOutcome, RunRequest, check_priority, kill_in_run, prepare_dir, stopped_starting,
};
use crate::exit::BadInput;
use crate::launcher::{self, LaunchOptions, LaunchPlan, Launched};
use crate::registry::{Executable, ModelFiles, OwnFiles, ProcessScenario, RunSettings};
use crate::run_logs::{Merged, RunLogs};
use crate::scenario_file::ScenarioText;
use crate::{annotate, scenario_file, schedule};
use agents::scenario::Overrides;

/// How long an agent may publish nothing beyond the delay bound M T and one period
/// before it counts as stuck: host stalls of a loaded machine.
const STUCK_SLACK_NS: i64 = 300_000_000;

/// The scenario's pre-flight problems ([`Executable::preflight`]) as bad input (exit 2),
/// unless `force`.
fn refuse_preflight<M: Executable>(
    st: &ScenarioText,
    overrides: &Overrides,
    force: bool,
) -> anyhow::Result<()> {
    let problems = M::preflight(st, overrides)?;
    if problems.is_empty() || force {
        return Ok(());
    }
    Err(anyhow::Error::new(BadInput(format!(
        "{}: pre-flight checks failed:\n  - {}\n(--force runs anyway)",
        st.name,
        problems.join("\n  - ")
    ))))
}

/// One run of model `M` on real processes, its files in the run's directory.
pub fn run_model<M>(st: &ScenarioText, req: &RunRequest) -> anyhow::Result<RunOutcome>
where
    M: Executable,
{
    let overrides = req.overrides.overrides();
    refuse_preflight::<M>(st, &overrides, req.force)?;
    let sc = M::process(st, &overrides)?;
    let settings = M::run_settings(st, req)?;
    let n = sc.model.agents();
    let duration_s = agents::plan::Plan::seconds(sc.duration_ns);
    let kills = req
        .kills
        .iter()
        .map(|k| {
            if let Some(h) = req.host.as_deref()
                && let Some(on) = settings.hosts.host_of(k.agent).filter(|on| *on != h)
            {
                return Err(BadInput(format!(
                    "--kill {k}: agent {} runs on host {on:?}, not on {h:?}: give this --kill to the launcher of host {on:?}",
                    k.agent
                )));
            }
            kill_in_run(k, (n, settings.leader), duration_s, &settings.name)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let ex = &settings.executor;
    let priority = check_priority(req.priority.unwrap_or(u32::from(ex.priority)))?;
    let cores = crate::cmd::schedule::cores_of(req.cores.clone(), &ex.cores)?;
    let sched = model_schedule::<M>(st, &sc, &settings, &cores)?;

    let dir = scenario_file::out_dir(req.out.clone(), &settings.name);
    let (work, effective) = crate::cmd::run::run_paths(&dir);
    let host =
        crate::cmd::run::host_launch(req, (&settings.name, n, &settings.hosts), &effective, &work)?;
    crate::cmd::run::check_room(
        &dir,
        &crate::cmd::run::Footprint {
            agents: n,
            samples_per_agent: (sc.duration_ns / sc.model.period_ns().max(1) + 1) as u64,
            edges: (0..n).map(|i| sc.model.neighbours(i).len()).sum(),
            sample_bytes: size_of::<Logged<M::Record>>(),
        },
    )?;
    // A stop during the planning ends the run here, before anything is written.
    stopped_starting(&dir)?;
    // First, so that a runs root that is not private is refused before anything is written.
    crate::cmd::run::say_cleanup(&crate::run_dir::clean_stale_runs()?, req.quiet);
    let run_id = launcher::new_run_id();
    // Held until the run's files are written: no other run writes here meanwhile.
    let mut prepared = prepare_dir(&dir, &run_id, &st.text, req)?;
    let baseline = if req.baseline {
        crate::cmd::bench::wakeup::machine_baseline().ok()
    } else {
        None
    };
    let plant_clock = req.plant_clock.unwrap_or(ex.plant_clock);
    crate::rebuild::write_launch_args(&work, &req.overrides, plant_clock)?;
    let opts = LaunchOptions {
        plant_clock,
        priority,
        quiet: req.quiet,
        on_fault: req.on_fault.unwrap_or(ex.on_fault),
        max_restarts: ex.max_restarts,
        restart_backoff_ns: ex.restart_backoff_ns,
        host,
        kills,
        run_id,
    };
    // The baseline ends early on a stop, which ends the run before any agent starts.
    stopped_starting(&dir)?;
    prepared.launching();
    let launched = launcher::launch::<M::Body>(
        &launch_plan(&settings, &sc),
        &effective,
        &req.overrides,
        &sched,
        &opts,
        &work,
    )?;
    let written = Written {
        dir,
        st,
        req,
        settings: &settings,
        sc: &sc,
        sched: &sched,
        plant_clock: plant_clock.as_str(),
        baseline,
    };
    // Whatever happened, write what the agents left.
    written.write(&launched)
}

/// The simulated network of a model's agents, as their processes have it.
pub(crate) fn sim_network<M>(sc: &ProcessScenario<M>) -> agents::sim::NetworkSetup {
    agents::sim::NetworkSetup {
        links: sc.links.clone(),
        seed: sc.network_seed,
        bound_ns: sc.bound_ns,
        in_flight: sc.in_flight,
    }
}

/// The schedule of a model's run: the settings' offsets, cores for the budgets.
fn model_schedule<M: Executable>(
    st: &ScenarioText,
    sc: &ProcessScenario<M>,
    settings: &RunSettings,
    cores: &[usize],
) -> anyhow::Result<schedule::Schedule> {
    let budgets = settings.executor.budgets_ns.clone().unwrap_or_else(|| {
        crate::registry::measured_budgets(&sc.model, sim_network(sc), sc.duration_ns)
    });
    schedule::place(
        &st.name,
        settings.policy,
        sc.model.period_ns(),
        &settings.offsets_ns,
        cores,
        &budgets,
    )
    .map_err(|e| anyhow::Error::new(BadInput(e.to_string())))
}

/// What the launcher needs of a model's scenario: its leader; an agent is stuck once it
/// has published nothing for the delay bound M T (how far a packet reaches, within which
/// a receiver still uses it) plus one period and [`STUCK_SLACK_NS`]; after the leader is
/// lost its followers may coast for M T plus two periods.
pub fn launch_plan<M: Model>(settings: &RunSettings, sc: &ProcessScenario<M>) -> LaunchPlan {
    let period = sc.model.period_ns();
    let m = (sc.bound_ns / period.max(1)).max(1) as usize;
    // An agent's packet holds its horizon's entries (seed 001: (d_i + 1) M; 0 for a model
    // without), and reaches at least M samples.
    let longest = sc.horizon.iter().max().copied().unwrap_or(0) as i64;
    LaunchPlan {
        name: settings.name.clone(),
        agents: sc.horizon.len(),
        period_ns: period,
        duration_ns: sc.duration_ns,
        leader: settings.leader,
        restart_leader: settings.executor.restart_leader,
        stuck_after_ns: (sc.horizon.iter())
            .map(|&h| (h.max(m as u32) as i64 + 1) * period + STUCK_SLACK_NS)
            .collect(),
        coast_ns: (longest + m as i64 + 2) * period,
        horizons: (sc.horizon.iter())
            .map(|&h| if h == 0 { m } else { h as usize })
            .collect(),
    }
}

/// Everything the files of a model's run are written from, besides the records.
struct Written<'a, M> {
    dir: std::path::PathBuf,
    st: &'a ScenarioText,
    req: &'a RunRequest,
    settings: &'a RunSettings,
    sc: &'a ProcessScenario<M>,
    sched: &'a schedule::Schedule,
    plant_clock: &'a str,
    baseline: Option<latency_tools::WakeupBaseline>,
}

impl<M> Written<'_, M>
where
    M: Executable,
{
    /// The model's files, the run's files, the launcher's annotations; the outcome.
    fn write(self, launched: &Launched) -> anyhow::Result<RunOutcome> {
        let infos = agent_infos(launched, (self.sc, self.sched), self.req.quiet);
        let mut failures = launched.failures.clone();
        let files = Files {
            dir: &self.dir,
            st: self.st,
            overrides: self.req.overrides.overrides(),
            name: &self.settings.name,
            sc: self.sc,
            plant_clock: self.plant_clock,
            baseline: self.baseline.clone(),
            scenario_file: self.req.scenario.as_ref().map(|p| p.display().to_string()),
            // Packet stamps of a run started on several hosts at once are on a shared clock.
            clock_source: (self.req.start_at_unix_ms.is_some())
                .then(|| channels::shared_clock::RealtimeSync::detect().describe()),
        };
        let mut streamed = files.stream_logs(&launched.logs, &infos, self.req.trace)?;
        failures.extend(streamed.failures);
        let (tally, trace) = (&streamed.gathered.tally, &streamed.gathered.trace);
        warn_ages(tally, self.sc.bound_ns);
        let (dir, summary) = (&self.dir, &mut streamed.summary);
        let faults = annotate::faults((dir, summary), tally, &launched.faults, &launched.restarts)?;
        annotate::trace(
            (dir, summary),
            (&self.settings.name, self.sc.model.period_ns()),
            (&infos, trace),
            faults,
            self.req.trace,
        )?;
        annotate::processes(summary, tally, &launched.logs.files());
        annotate::completion(
            summary,
            &annotate::Completion::collected(tally, launched.stopped_at_s, &launched.faults),
        )?;
        annotate::write_summary(dir, summary)?;
        if launched.leader_lost {
            failures.push(annotate::leader_message(
                tally,
                self.settings.leader,
                &launched.faults,
            ));
        }
        crate::cmd::run::print_faults(faults);
        // Seed 001's summary reads back whole (it has every field of `RunSummary`).
        let typed = serde_json::from_value(streamed.summary.clone()).ok();
        let mut outcome = RunOutcome::of(
            self.dir,
            M::NAME,
            typed,
            streamed.summary,
            &launched.restarts,
        );
        outcome.interrupted = launched.interrupted;
        outcome.failures = failures;
        Ok(outcome)
    }
}

/// Warns of packet ages below zero (the hosts' clocks disagree) and above the bound M T.
fn warn_ages(tally: &annotate::Tally, bound_ns: i64) {
    let ms = |ns: Option<i64>| ns.unwrap_or(0) as f64 / 1e6;
    if tally.ages_negative > 0 {
        errln!(
            "warning: {} packet age(s) below zero (min {:.3} ms): the hosts' clocks disagree; check their synchronisation (chrony or PTP)",
            tally.ages_negative,
            ms(tally.age_min_ns)
        );
    }
    if tally.ages_over_bound > 0 {
        errln!(
            "warning: {} packet age(s) above the bound M T = {:.1} ms (max {:.3} ms): followers coasted on old predictions",
            tally.ages_over_bound,
            bound_ns as f64 / 1e6,
            ms(tally.age_max_ns)
        );
    }
}

/// What streaming a model's run from its agents' logs gave, for the annotations.
pub(crate) struct LogsWritten {
    /// What failed of the files (and the logs that could not be read); the rest is written.
    pub failures: Vec<String>,
    pub gathered: annotate::Gathered,
    /// `summary.json` as the files made it, for the caller to annotate and write once.
    pub summary: serde_json::Value,
}

/// Where and from what the files of a model's run or simulation are written.
struct Files<'a, M> {
    dir: &'a Path,
    st: &'a ScenarioText,
    overrides: agents::scenario::Overrides,
    name: &'a str,
    sc: &'a ProcessScenario<M>,
    plant_clock: &'a str,
    baseline: Option<latency_tools::WakeupBaseline>,
    scenario_file: Option<String>,
    /// The clock packet stamps are comparable on, when not one host's monotonic clock.
    clock_source: Option<String>,
}

impl<M> Files<'_, M>
where
    M: Executable,
{
    /// What the one stream of a run's records ([`latency_tools::stream`]) is told of
    /// the run: its scenario, clocks, delay bound and late classes.
    fn meta(&self) -> anyhow::Result<(latency_tools::RunMeta, bool)> {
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
    fn stream_setup(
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
    fn stream<T>(
        &self,
        infos: &[AgentInfo],
        (last_k, lag_ns, decimate): (Vec<Option<u64>>, i64, u64),
        produce: impl FnOnce(&mut Feed<'_, M>) -> T,
    ) -> anyhow::Result<(serde_json::Value, Vec<String>, T)> {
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
                latency_tools::model_stream::RecordStream::new(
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
        let section = model_run::RunSection::of(&summary, M::CPU_PHASES);
        if paper {
            let own = ModelFiles {
                summary: serde_json::to_value(&summary)?,
                report: String::new(),
                files: Vec::new(),
            };
            return Ok((self.merged(own, &section), failures, value));
        }
        let mut own = own.finish(self.st, &mut failures);
        if let Some(records) = records {
            let (series, failed) = records.finish(dir);
            failures.extend(failed.map(|f| format!("{}: {}", f.path.display(), f.message)));
            charts::<M>(&mut own, self.st, series, &mut failures);
        }
        Ok((self.write_summary(own, &section)?, failures, value))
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

    /// The files of a run held whole ([`simulate_model_held`], the reference the streamed
    /// files are tested against): the model's own from `decimated`, the samples
    /// `--decimate` keeps, the rest from every record; returns what failed of the model's
    /// own (the rest is written anyway).
    fn write_held(
        &self,
        records: &[AgentRecords<Logged<M::Record>>],
        (decimated, decimate): (&[AgentRecords<Logged<M::Record>>], u64),
        infos: &[AgentInfo],
    ) -> anyhow::Result<(Vec<String>, serde_json::Value)> {
        let dir = self.dir;
        let (meta, paper) = self.meta()?;
        let mut failures = Vec::new();
        let own = if paper {
            None
        } else {
            Some(match M::own_files(dir, self.st, &self.overrides, 1) {
                Ok(Some(mut own)) => {
                    samples_in_order(decimated)
                        .into_iter()
                        .for_each(|s| own.sample(s));
                    own.finish().unwrap_or_else(|e| {
                        failures.push(format!("the model's files: {e:#}"));
                        fallback_files::<M>(self.name, "")
                    })
                }
                Ok(None) => generic_model_files::<M>(dir, self.st, decimated)?,
                Err(e) => {
                    failures.push(format!("the model's files: {e:#}"));
                    fallback_files::<M>(self.name, "")
                }
            })
        };
        let held = agents::run_records::RunRecords {
            mode: meta.mode,
            agents: infos.to_vec(),
            records: records
                .iter()
                .map(|r| AgentRecords {
                    samples: r.samples.iter().map(M::sample_record).collect(),
                    packets: r.packets.clone(),
                    ages: r.ages.clone(),
                })
                .collect(),
        };
        let options = latency_tools::WriteOptions {
            decimate: if paper { decimate } else { 1 },
            summary_to_caller: true,
            timing_only: !paper,
        };
        let summary = latency_tools::write_run_with(dir, &meta, &held, &options)
            .with_context(|| format!("writing the outputs into {}", dir.display()))?;
        let section = model_run::RunSection::of(&summary, M::CPU_PHASES);
        let summary = match own {
            Some(own) => self.write_summary(own, &section)?,
            None => {
                let own = ModelFiles {
                    summary: serde_json::to_value(&summary)?,
                    report: String::new(),
                    files: Vec::new(),
                };
                self.merged(own, &section)
            }
        };
        annotate::write_summary(dir, &summary)?;
        Ok((failures, summary))
    }

    /// The summary to write: the model's part with the run's merged in; the files
    /// listed are the model's, then the run's.
    fn merged(&self, mut own: ModelFiles, section: &model_run::RunSection) -> serde_json::Value {
        let mut section = section.clone();
        let listed: Vec<String> = (own.files.drain(..).map(String::from))
            .chain(std::mem::take(&mut section.files))
            .collect();
        for f in listed {
            if !section.files.contains(&f) {
                section.files.push(f);
            }
        }
        let mut summary = model_run::merge_summary(own.summary, &section);
        summary["scenario"] = self.name.into();
        summary["model"] = M::NAME.into();
        summary["scenario_file"] = self.scenario_file.clone().into();
        summary
    }

    /// `report.html` (the model's page with the run's timing table), and the summary to
    /// write ([`Files::merged`]).
    fn write_summary(
        &self,
        own: ModelFiles,
        section: &model_run::RunSection,
    ) -> anyhow::Result<serde_json::Value> {
        let page = model_run::append_report(&own.report, section);
        let summary = self.merged(own, section);
        latency_tools::files::write_atomic(
            &self.dir.join(latency_tools::files::REPORT_HTML),
            page.as_bytes(),
        )
        .with_context(|| format!("writing {}", latency_tools::files::REPORT_HTML))?;
        Ok(summary)
    }
}

/// A sample of model `M` as the one stream and the timeline read it by default
/// ([`Executable::sample_record`]): the loop's timing and safe stop, and the model's CPU
/// in the phases it reports ([`Executable::CPU_PHASES`]), else its whole step as the
/// law's share of the total.
pub fn timing_record<M: Executable>(l: &Logged<M::Record>) -> agents::run_records::SampleRecord {
    let mut r = model_run::timing_shell(l, l.timing.safe_stop);
    if M::CPU_PHASES {
        [r.cpu_law_ns, r.cpu_prediction_ns, r.cpu_observer_ns] = M::model_cpu_ns(l);
    } else {
        r.cpu_law_ns = l.timing.cpu_model_ns;
    }
    r
}

/// Every record of a run or simulation on its way to the files: to the one stream of
/// the files every model has, and each sample to the model's own files (or the default
/// `trajectories.csv`) too.
pub(crate) struct Feed<'s, M: Executable> {
    stream: &'s mut latency_tools::stream::RunStream,
    records: Option<latency_tools::model_stream::RecordStream<M::Record>>,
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
        scenario_file: None,
        clock_source: None,
    };
    files.stream_logs(logs, infos, latency_tools::trace::TraceSpan::Off)
}

/// `phalanx simulate` of any model: every agent through the one sample loop
/// in virtual time, with the offsets and links a run on processes has, and the files a
/// run writes (its timing all zero), streamed while the loop runs through the one stream
/// of a run's records ([`Feed`]): memory does not grow with the run's length. The
/// model's part is its [`Executable::own_files`], or by default `trajectories.csv` with
/// every column of its record and the charts of [`Executable::PLOTTED_COLUMNS`]
/// ([`latency_tools::model_stream::RecordStream`]). The files equal those of
/// [`simulate_model_held`].
pub fn simulate_model<M>(st: &ScenarioText, args: &crate::cmd::simulate::Args) -> anyhow::Result<()>
where
    M: Executable,
{
    simulate_model_with::<M, _>(st, args, &agents::instrument::MonotonicClock)
}

/// [`simulate_model`] with the model's own phases timed by `cpu` (e.g. a reproducible
/// clock in a test that compares two simulations byte for byte).
pub fn simulate_model_with<M, C>(
    st: &ScenarioText,
    args: &crate::cmd::simulate::Args,
    cpu: &C,
) -> anyhow::Result<()>
where
    M: Executable,
    C: agents::instrument::CpuClock,
{
    let sim = Simulation::<M>::new(st, args)?;
    let files = sim.files(args);
    let shape = (sim.last_k(), sim.lag_ns(), sim.decimate);
    let (summary, failures, ()) = files.stream(&sim.infos, shape, |feed| {
        agents::sim::run(&sim.sc.model, &sim.setup, cpu, feed);
    })?;
    annotate::write_summary(&sim.dir, &summary)?;
    let samples = summary["totals"]["samples"].as_u64().unwrap_or(0);
    sim.say(args, &summary, samples)?;
    if !failures.is_empty() {
        anyhow::bail!("{}", failures.join("; "));
    }
    Ok(())
}

/// [`simulate_model`] with every record held in memory ([`agents::runner::Collect`]) and
/// the files written from them at the end, as a run on processes writes its own: the
/// reference the streamed files are tested against; its memory grows with the run.
/// `--decimate N` keeps k = 0, N, 2N, ... and each agent's last sample in
/// `trajectories.csv` and the charts; the summary and the other files use every sample.
pub fn simulate_model_held<M, C>(
    st: &ScenarioText,
    args: &crate::cmd::simulate::Args,
    cpu: &C,
) -> anyhow::Result<()>
where
    M: Executable,
    C: agents::instrument::CpuClock,
{
    let sim = Simulation::<M>::new(st, args)?;
    let n = sim.infos.len();
    let samples = (sim.sc.duration_ns / sim.sc.model.period_ns().max(1) + 1) as usize;
    let mut sink = agents::runner::Collect::with_capacity(n, samples, 1);
    agents::sim::run(&sim.sc.model, &sim.setup, cpu, &mut sink);
    let last_k = sim.last_k();
    let records: Vec<AgentRecords<Logged<M::Record>>> = sink
        .agents
        .into_iter()
        .map(|a| AgentRecords {
            samples: a.samples,
            packets: a.packets,
            ages: a.ages,
        })
        .collect();
    let decimated: Vec<AgentRecords<Logged<M::Record>>> = records
        .iter()
        .enumerate()
        .map(|(i, r)| AgentRecords {
            samples: (r.samples.iter())
                .filter(|s| s.k.is_multiple_of(sim.decimate) || last_k[i] == Some(s.k))
                .copied()
                .collect(),
            ..AgentRecords::default()
        })
        .collect();
    let (failures, summary) =
        (sim.files(args)).write_held(&records, (&decimated, sim.decimate), &sim.infos)?;
    let samples: usize = records.iter().map(|r| r.samples.len()).sum();
    sim.say(args, &summary, samples as u64)?;
    if !failures.is_empty() {
        anyhow::bail!("{}", failures.join("; "));
    }
    Ok(())
}

/// A model's own files as a run or simulation streams ([`Executable::own_files`]): the
/// default files (None), the model's, or the error that kept them from starting.
struct Own<M: Executable>(anyhow::Result<Option<Box<dyn OwnFiles<M::Record>>>>);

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

    /// The model's part of the files; what failed of it goes to `failures`.
    fn finish(self, st: &ScenarioText, failures: &mut Vec<String>) -> ModelFiles {
        let failed = |e: anyhow::Error, failures: &mut Vec<String>| {
            failures.push(format!("the model's files: {e:#}"));
            fallback_files::<M>(&st.name, "")
        };
        match self.0 {
            Ok(Some(own)) => own.finish().unwrap_or_else(|e| failed(e, failures)),
            Ok(None) => {
                // As the default files are named: as the scenario text is.
                let mut own = fallback_files::<M>(&st.name, "");
                own.files.push(latency_tools::files::TRAJECTORIES_CSV);
                own
            }
            Err(e) => failed(e, failures),
        }
    }
}

/// The default files' charts of the record's columns, and their names for `report`.
fn charts<M: Executable>(
    own: &mut ModelFiles,
    st: &ScenarioText,
    series: Vec<(&'static str, Vec<latency_tools::plot::Series>)>,
    failures: &mut Vec<String>,
) {
    own.summary[CHARTED_COLUMNS] = charted_columns(&series);
    match latency_tools::model_output::series_charts(M::NAME, series) {
        Ok(charts) => own.report = fallback_files::<M>(&st.name, &charts).report,
        Err(e) => failures.push(format!("the model's files: {e:#}")),
    }
}

/// A virtual-time simulation of model `M`'s scenario: what both [`simulate_model`] and
/// [`simulate_model_held`] run and write from.
struct Simulation<'a, M: Model> {
    st: &'a ScenarioText,
    sc: ProcessScenario<M>,
    settings: RunSettings,
    setup: agents::sim::Setup,
    infos: Vec<AgentInfo>,
    decimate: u64,
    dir: std::path::PathBuf,
    /// Held while the files are written.
    _claim: crate::out_dir::Claim,
}

impl<'a, M> Simulation<'a, M>
where
    M: Executable,
{
    /// The scenario with the command's overrides; its output directory claimed.
    fn new(st: &'a ScenarioText, args: &crate::cmd::simulate::Args) -> anyhow::Result<Self> {
        if args.continuous {
            return Err(anyhow::Error::new(BadInput(format!(
                "{}: --continuous integrates a double-integrator network whole; model \"{}\" is simulated sampled only: leave it out",
                st.name,
                M::NAME
            ))));
        }
        let overrides = args.overrides.overrides();
        refuse_preflight::<M>(st, &overrides, args.force)?;
        let sc = M::process(st, &overrides)?;
        let req = RunRequest {
            overrides: args.overrides.clone(),
            ..RunRequest::default()
        };
        let settings = M::run_settings(st, &req)?;
        let setup = agents::sim::Setup {
            offsets_ns: settings.offsets_ns.clone(),
            duration_ns: sc.duration_ns,
            network: sim_network(&sc),
            outages: Vec::new(),
        };
        let infos = (0..sc.model.agents())
            .map(|i| AgentInfo {
                id: i as u32,
                depth: sc.depth[i],
                horizon: sc.horizon[i],
                offset_ns: settings.offsets_ns[i],
                core: None,
                pid: None,
                priority: None,
            })
            .collect();
        let dir = scenario_file::sim_out_dir(args.out.clone(), &settings.name);
        let claim = args.claim(&dir)?;
        Ok(Simulation {
            st,
            sc,
            settings,
            setup,
            infos,
            decimate: args.decimate.max(1),
            dir,
            _claim: claim,
        })
    }

    /// Per agent, the index of its last sample: its release the last before the end.
    fn last_k(&self) -> Vec<Option<u64>> {
        let period = self.sc.model.period_ns();
        self.settings
            .offsets_ns
            .iter()
            .map(|&eps| agents::sim::last_sample(eps, period, self.sc.duration_ns))
            .collect()
    }

    /// How late after it was sent a packet may be recorded: the delay line's slots and
    /// the delay bound M T, as for seed 001 (the unicycle's `SimShape::lag_ns`).
    fn lag_ns(&self) -> i64 {
        (self.sc.in_flight as i64 + 2) * self.sc.model.period_ns() + self.sc.bound_ns
    }

    fn files(&self, args: &crate::cmd::simulate::Args) -> Files<'_, M> {
        Files {
            dir: &self.dir,
            st: self.st,
            overrides: args.overrides.overrides(),
            name: &self.settings.name,
            sc: &self.sc,
            plant_clock: "virtual",
            baseline: None,
            scenario_file: args.scenario.as_ref().map(|p| p.display().to_string()),
            clock_source: None,
        }
    }

    /// The summary (`--json`) or a line on what was written.
    fn say(
        &self,
        args: &crate::cmd::simulate::Args,
        summary: &serde_json::Value,
        samples: u64,
    ) -> anyhow::Result<()> {
        let dir = &self.dir;
        if args.json {
            outln!("{}", serde_json::to_string_pretty(summary)?);
        } else {
            if let Some(table) = M::summary_table(summary) {
                out!("{table}");
            }
            outln!(
                "{} ({}): {} agents, {samples} samples in virtual time; files in {}/ (report: {}/report.html)",
                self.settings.name,
                M::NAME,
                self.infos.len(),
                dir.display(),
                dir.display()
            );
        }
        Ok(())
    }
}

/// The record columns the default model files chart.
/// The key of `summary.json` that lists the columns `report.html` charts, in order:
/// what `phalanx report` draws again from `trajectories.csv`.
pub(crate) const CHARTED_COLUMNS: &str = "charted_columns";

/// The names of the charted columns of `series`, as JSON.
fn charted_columns<C: AsRef<str>>(
    series: &[(C, Vec<latency_tools::plot::Series>)],
) -> serde_json::Value {
    series
        .iter()
        .map(|(c, _)| c.as_ref())
        .collect::<Vec<_>>()
        .into()
}

fn plotted_columns<M: Executable>() -> &'static [&'static str] {
    use agents::agent::Record as _;
    M::PLOTTED_COLUMNS.unwrap_or(<M::Record>::COLUMNS)
}

/// What a model's run has when the model's own files failed: its name and an empty page.
/// The model's files when it writes none of its own: its page holds `body` (HTML).
pub(crate) fn fallback_files<M: Model>(name: &str, body: &str) -> ModelFiles {
    ModelFiles {
        summary: serde_json::json!({
            "schema_version": latency_tools::schema::MODEL_RUN,
            "scenario": name,
            "model": M::NAME,
        }),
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

/// Per agent, what its last exit file says (its warnings printed unless `quiet`), or for
/// an agent killed or abandoned, what the launcher knows.
fn agent_infos<M>(
    launched: &Launched,
    (sc, sched): (&ProcessScenario<M>, &schedule::Schedule),
    quiet: bool,
) -> Vec<AgentInfo> {
    launched
        .logs
        .agents
        .iter()
        .enumerate()
        .map(|(i, a)| match &a.file {
            Some(f) => {
                if !quiet {
                    for w in &f.warnings {
                        errln!("warning: {w}");
                    }
                }
                f.info.clone()
            }
            None => AgentInfo {
                id: i as u32,
                depth: sc.depth[i],
                horizon: sc.horizon[i],
                offset_ns: sched.slots[i].offset_ns,
                core: Some(sched.slots[i].core as u32),
                pid: launched.pids.get(i).copied(),
                priority: None,
            },
        })
        .collect()
}

/// Every agent's samples merged in time order (index, then instant `kT + eps_i`, then
/// agent), as the simulator hands them over, up to the last index every agent that
/// recorded reached: a summary of the end then sees every agent.
pub fn samples_in_order<R>(records: &[AgentRecords<Logged<R>>]) -> Vec<&Logged<R>> {
    let end = records
        .iter()
        .filter_map(|r| r.samples.iter().map(|s| s.k).max())
        .min()
        .unwrap_or(0);
    let mut all: Vec<&Logged<R>> = records
        .iter()
        .flat_map(|r| r.samples.iter())
        .filter(|s| s.k <= end)
        .collect();
    all.sort_by_key(|s| (s.k, s.t_ns, s.agent));
    all
}

/// The default of [`Executable::write_model_files`]: `trajectories.csv` with every
/// column of the model's record (agents from 0, each sample at its own instant), a
/// summary naming the scenario and the model, and a page for the run's table.
pub fn generic_model_files<M: Executable>(
    dir: &std::path::Path,
    st: &ScenarioText,
    records: &[AgentRecords<Logged<M::Record>>],
) -> anyhow::Result<ModelFiles> {
    use agents::agent::Record as _;
    let path = dir.join(latency_tools::files::TRAJECTORIES_CSV);
    let file =
        std::fs::File::create(&path).with_context(|| format!("writing {}", path.display()))?;
    let mut w = latency_tools::model_output::TrajectoryWriter::<_, M::Record>::new(
        std::io::BufWriter::new(file),
        <M::Record>::COLUMNS,
        0,
    )?;
    let samples = samples_in_order(records);
    for s in &samples {
        w.push(s)?;
    }
    w.finish()?;
    let series = latency_tools::model_output::record_series(plotted_columns::<M>(), &samples)?;
    let charted = charted_columns(&series);
    let charts = latency_tools::model_output::series_charts(M::NAME, series)?;
    let mut own = fallback_files::<M>(&st.name, &charts);
    own.summary[CHARTED_COLUMNS] = charted;
    own.files.push(latency_tools::files::TRAJECTORIES_CSV);
    Ok(own)
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::runner::Timing;

    fn logged(agent: u32, k: u64) -> Logged<()> {
        Logged {
            agent,
            k,
            // Agent 1 samples before agent 0 in each period.
            t_ns: k as i64 * 10 + 5 - agent as i64,
            timing: Timing::default(),
            record: (),
        }
    }

    #[test]
    fn samples_merge_by_index_up_to_the_last_index_every_agent_reached() {
        let a = AgentRecords {
            samples: vec![logged(0, 0), logged(0, 1), logged(0, 2), logged(0, 3)],
            ..AgentRecords::default()
        };
        // Agent 1 was restarting at index 1 and stopped after index 2.
        let b = AgentRecords {
            samples: vec![logged(1, 0), logged(1, 2)],
            ..AgentRecords::default()
        };
        let order: Vec<(u64, u32)> = samples_in_order(&[a, b])
            .iter()
            .map(|s| (s.k, s.agent))
            .collect();
        assert_eq!(order, [(0, 1), (0, 0), (1, 0), (2, 1), (2, 0)]);
        assert!(samples_in_order::<()>(&[]).is_empty());
    }
}
