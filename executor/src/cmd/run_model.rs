//! `phalanx run` and `phalanx simulate` of every registered model, the built-in ones
//! included: validate, schedule, launch (or simulate in virtual time), collect, write.
//!
//! A run goes through [`run_model`], a simulation through [`simulate_model`]. Their
//! records go through the one stream of a run's records
//! ([`latency_tools::stream`], [`Feed`]): `metrics.csv`, `events.csv`, `packets.csv`,
//! `histograms.hlog` and `hgrm/`, the same for every model, with the run part of
//! `summary.json` ([`latency_tools::run_section::RunSection`]) and the timing table of
//! `report.html`; the model's own files ([`Executable::own_files`], or the default
//! `trajectories.csv` and charts) beside; then the launcher's annotations
//! (`faults.json`, `trace.json`, per-process CPU and memory, completion).

use agents::agent::Model;
use agents::run_records::AgentInfo;
use agents::runner::Logged;

use crate::exit::BadInput;
use crate::launcher::{self, LaunchOptions, LaunchPlan, Launched};
use crate::registry::{Executable, ProcessScenario, RunSettings};
use crate::request::{RunOutcome, RunRequest};
use crate::run_files::Files;
use crate::run_start::{check_priority, kill_in_run, prepare_dir, stopped_starting};
use crate::scenario_file::ScenarioText;
use crate::{annotate, scenario_file, schedule};
use agents::scenario::Overrides;

/// How long an agent may publish nothing beyond the delay bound M T and one period
/// before it counts as stuck: host stalls of a loaded machine.
const STUCK_SLACK_NS: i64 = 300_000_000;

/// The scenario's pre-flight problems ([`Executable::preflight`]) as bad input (exit 2),
/// unless `force` (then not checked: a sweep checks each point once and runs its seeds
/// forced; the summary says what the checks found).
fn refuse_preflight<M: Executable>(
    st: &ScenarioText,
    overrides: &Overrides,
    force: bool,
) -> anyhow::Result<()> {
    if force {
        return Ok(());
    }
    let problems = M::preflight(st, overrides)?;
    if problems.is_empty() {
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
    let (work, effective) = crate::run_start::run_paths(&dir);
    let host = crate::run_start::host_launch(
        req,
        (&settings.name, n, &settings.hosts),
        &effective,
        &work,
    )?;
    crate::run_start::check_room(
        &dir,
        &crate::run_start::Footprint {
            agents: n,
            samples_per_agent: (sc.duration_ns / sc.model.period_ns().max(1) + 1) as u64,
            edges: (0..n).map(|i| sc.model.neighbours(i).len()).sum(),
            sample_bytes: size_of::<Logged<M::Record>>(),
        },
    )?;
    // A stop during the planning ends the run here, before anything is written.
    stopped_starting(&dir)?;
    // First, so that a runs root that is not private is refused before anything is written.
    crate::run_start::say_cleanup(&crate::run_dir::clean_stale_runs()?, req.quiet);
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
        warm_us: req.warm_us,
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

/// The schedule of a model's run (and of `phalanx schedule`): the settings' offsets,
/// cores for the budgets (the file's, or measured from the model's step).
pub(crate) fn model_schedule<M: Executable>(
    st: &ScenarioText,
    sc: &ProcessScenario<M>,
    settings: &RunSettings,
    cores: &[usize],
) -> anyhow::Result<schedule::Schedule> {
    let budgets = settings.executor.budgets_ns.clone().unwrap_or_else(|| {
        crate::registry::measured_budgets(&sc.model, sc.network(), sc.duration_ns)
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
            outcomes_only: false,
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
        summary.completion = Some(annotate::Completion::collected(
            tally,
            launched.stopped_at_s,
            &launched.faults,
        ));
        summary.write(dir)?;
        if launched.leader_lost {
            failures.push(annotate::leader_message(
                tally,
                self.settings.leader,
                &launched.faults,
            ));
        }
        crate::run_start::print_faults(faults);
        let json = streamed.summary.to_json()?;
        let typed = streamed.summary.paper;
        let mut outcome = RunOutcome::of(self.dir, M::NAME, typed, json, &launched.restarts);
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

/// `phalanx simulate` of any model: every agent through the one sample loop
/// in virtual time, with the offsets and links a run on processes has, and the files a
/// run writes (its timing all zero), streamed while the loop runs through the one stream
/// of a run's records ([`crate::run_files::Feed`]): memory does not grow with the run's length. The
/// model's part is its [`Executable::own_files`], or by default `trajectories.csv` with
/// every column of its record and the charts of [`Executable::PLOTTED_COLUMNS`]
/// ([`latency_tools::record_stream::RecordStream`]).
pub fn simulate_model<M>(st: &ScenarioText, args: &crate::cmd::simulate::Args) -> anyhow::Result<()>
where
    M: Executable,
{
    simulate_model_with::<M, _>(st, args, &agents::instrument::PhaseClock::fastest())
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
    if args.continuous {
        let b = &args.baselines;
        if let Some(flag) = (b.save_baseline.as_ref().map(|_| "--save-baseline"))
            .or(b.baseline.as_ref().map(|_| "--baseline"))
        {
            return Err(BadInput(format!(
                "{flag} with --continuous: the continuous reference has no timing to compare; \
                 leave out --continuous (the sampled simulation) or {flag}"
            ))
            .into());
        }
        if let Some(done) = M::continuous(st, args) {
            return done;
        }
    }
    let sim = Simulation::<M>::new(st, args)?;
    let files = sim.files(args);
    let shape = (sim.last_k(), sim.lag_ns(), sim.decimate);
    let (summary, failures, ()) = files.stream(&sim.infos, shape, |feed| {
        agents::sim::run(&sim.sc.model, &sim.setup, cpu, feed);
    })?;
    summary.write(&sim.dir)?;
    sim.say(args, &summary, summary.run.totals.samples)?;
    if !failures.is_empty() {
        anyhow::bail!("{}", failures.join("; "));
    }
    args.baselines
        .after(&sim.dir, std::slice::from_ref(&sim.dir), args.json)
}

/// A virtual-time simulation of model `M`'s scenario: what both [`simulate_model`] and
/// [`simulate_model`] runs and writes from.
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
            network: sc.network(),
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
            outcomes_only: args.outcomes_only,
        }
    }

    /// The summary (`--json`) or a line on what was written.
    fn say(
        &self,
        args: &crate::cmd::simulate::Args,
        summary: &crate::summary_file::SummaryFile,
        samples: u64,
    ) -> anyhow::Result<()> {
        let dir = &self.dir;
        if args.quiet {
            return Ok(());
        }
        let summary = summary.to_json()?;
        if args.json {
            outln!("{}", serde_json::to_string_pretty(&summary)?);
        } else {
            if let Some(table) = M::summary_table(&summary) {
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
