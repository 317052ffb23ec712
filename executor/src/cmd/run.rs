//! `phalanx run`: every agent as its own real-time process, packets over iceoryx2.

use std::path::PathBuf;

use agents::runner::PlantClock;
use anyhow::Context;
use latency_tools::trace::TraceSpan;

use crate::agent_process::PlantClockArg;
pub use crate::cmd::run_model::run_model;
use crate::cmd::simulate::OverrideArgs;
use crate::exit::{BadInput, Interrupted};
use crate::launcher;
use crate::registry::unicycle::table::print_table;
use crate::scenario_file;

/// Run a scenario on real processes: one SCHED_FIFO process per agent, pinned, memory
/// locked, released on absolute time; zero-copy packets over iceoryx2.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML); the embedded default if omitted.
    pub scenario: Option<PathBuf>,
    /// Output directory [default: out/<scenario name>]. A finished run's files there are
    /// replaced; a simulation's results, or a dead run's records not yet reported, are
    /// refused (exit 2) unless --overwrite.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace whatever results --out holds (a simulation's, a dead run's records), not
    /// only an earlier run's; a live run's directory is still refused.
    #[arg(long)]
    pub overwrite: bool,
    #[command(flatten)]
    pub overrides: OverrideArgs,
    /// How each process advances its plant [default: the scenario's `plant.clock`].
    #[arg(long, value_enum)]
    pub plant_clock: Option<PlantClockArg>,
    /// SCHED_FIFO priority of the agents [default: the scenario's `executor.priority`];
    /// 0 keeps them SCHED_OTHER.
    #[arg(long)]
    pub priority: Option<u32>,
    /// Cores to use, e.g. `0,1` [default: the scenario's `executor.cores`, else all].
    #[arg(long, value_delimiter = ',')]
    pub cores: Option<Vec<usize>>,
    /// Offset policy, overriding the scenario's `offsets.policy`.
    #[arg(long, value_enum)]
    pub policy: Option<crate::cmd::schedule::PolicyArg>,
    /// What to do when an agent dies or is stuck [default: the scenario's
    /// `executor.on_fault`, else restart].
    #[arg(long, value_enum)]
    pub on_fault: Option<FaultArg>,
    /// Fault injection: the launcher sends SIGKILL to agent AGENT's process SECONDS after
    /// t0, e.g. `--kill 1@5`; the run then handles it per `--on-fault`. Repeatable.
    #[arg(long, value_name = "AGENT@SECONDS")]
    pub kill: Vec<KillSpec>,
    /// What `trace.json` (Perfetto / chrome://tracing timeline) holds: the first FIRST
    /// and the last LAST seconds of the run, `all`, or `0` for no trace; at most about
    /// 50 MB whatever the run.
    #[arg(
        long,
        value_name = "FIRST[,LAST]",
        default_value_t = TraceSpan::DEFAULT,
        allow_hyphen_values = true
    )]
    pub trace_seconds: TraceSpan,
    /// No live table.
    #[arg(long)]
    pub quiet: bool,
    /// Print summary.json instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Run even when the pre-flight checks fail.
    #[arg(long)]
    pub force: bool,
    /// Start only the agents the scenario's `hosts.agents` puts on this host, and this
    /// host's bridge to the others (needs a build with `--features executor/zenoh`).
    #[arg(long)]
    pub host: Option<String>,
    /// The run's start as Unix time in ms (CLOCK_REALTIME); give every host the same
    /// value, e.g. `$(( $(date +%s%3N) + 5000 ))`. Required with `--host`.
    #[arg(long)]
    pub start_at_unix_ms: Option<i64>,
    /// The key the hosts of one run share [default: <scenario name>-<start-at-unix-ms>]:
    /// 1 to 64 of A-Z, a-z, 0-9, _ and -. Only with `--host`.
    #[arg(long)]
    pub run_key: Option<String>,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum FaultArg {
    Restart,
    Abandon,
}

impl From<FaultArg> for agents::scenario::FaultPolicy {
    fn from(f: FaultArg) -> Self {
        match f {
            FaultArg::Restart => agents::scenario::FaultPolicy::Restart,
            FaultArg::Abandon => agents::scenario::FaultPolicy::Abandon,
        }
    }
}

/// One `--kill` of a run of `n` agents with its `leader` (ids from 0), lasting
/// `duration_s` (scenario `name`): the agent exists and the time is within the run.
pub(crate) fn kill_in_run(
    k: &KillSpec,
    (n, leader): (usize, usize),
    duration_s: f64,
    name: &str,
) -> Result<launcher::InjectedKill, BadInput> {
    // Shown to the millisecond: a duration in laps comes out with many digits.
    let shown_s = (duration_s * 1e3).round() / 1e3;
    if k.agent >= n {
        return Err(BadInput(format!(
            "--kill {k}: {name} has agents 0 to {} ({leader} is the leader): give AGENT@SECONDS with one of them",
            n.saturating_sub(1)
        )));
    }
    if !(0.0..duration_s).contains(&k.at_s) {
        return Err(BadInput(format!(
            "--kill {k}: {} s is not within the run, which lasts {shown_s} s after t0: give a time in [0, {shown_s}) s, or a longer --duration",
            agents::number::number(k.at_s)
        )));
    }
    Ok(launcher::InjectedKill {
        agent: k.agent,
        at_ns: (k.at_s * 1e9).round() as i64,
    })
}

/// `--priority`: 0 (SCHED_OTHER) or a SCHED_FIFO priority the executor allows.
pub(crate) fn check_priority(priority: u32) -> Result<u32, BadInput> {
    if priority > crate::rt::MAX_PRIORITY {
        return Err(BadInput(format!(
            "--priority {priority}: use 0 (SCHED_OTHER) or 1..={}",
            crate::rt::MAX_PRIORITY
        )));
    }
    Ok(priority)
}

pub use crate::request::{AgentOutcome, KillSpec, RunOutcome, RunRequest};

pub fn run(args: Args) -> anyhow::Result<()> {
    let req = RunRequest {
        scenario: args.scenario,
        text: None,
        out: args.out,
        overrides: args.overrides,
        plant_clock: args.plant_clock.map(PlantClock::from),
        priority: args.priority,
        cores: args.cores,
        policy: args.policy.map(Into::into),
        on_fault: args.on_fault.map(Into::into),
        kills: args.kill,
        trace: args.trace_seconds,
        quiet: args.quiet,
        force: args.force,
        overwrite: args.overwrite,
        baseline: true,
        host: args.host,
        start_at_unix_ms: args.start_at_unix_ms,
        run_key: args.run_key,
    };
    let outcome = run_scenario(&req)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&outcome.json)?);
    } else {
        if let Some(summary) = &outcome.summary {
            print_table(summary);
        }
        print_agents(&outcome);
        let d = outcome.dir.display();
        let trace = if args.trace_seconds == TraceSpan::Off {
            String::new()
        } else {
            format!(", timeline for ui.perfetto.dev: {d}/trace.json")
        };
        outln!("files in {d}/ (report: {d}/report.html{trace})");
    }
    for f in &outcome.failures {
        errln!("error: {f}");
    }
    let abandoned: Vec<&AgentOutcome> = (outcome.agents.iter())
        .filter(|a| a.abandoned_at_s.is_some())
        .collect();
    for a in &abandoned {
        errln!(
            "error: agent {} was abandoned at t = {:.3} s (after {} restart(s)): it ran no more, and the run is incomplete (\"complete\": false)",
            a.id,
            a.abandoned_at_s.unwrap_or(f64::NAN),
            a.restarts
        );
    }
    if outcome.interrupted {
        return Err(anyhow::Error::new(Interrupted));
    }
    if !outcome.failures.is_empty() || !abandoned.is_empty() {
        anyhow::bail!(
            "{} agent(s) failed or abandoned; the report holds what they recorded",
            outcome.failures.len() + abandoned.len()
        );
    }
    Ok(())
}

/// One run of the scenario `req` names, by its model's entry in the registry. Stop signals
/// are the run's to handle from here on: one that comes while the run starts ends it
/// before any agent starts, with nothing written ([`stopped_starting`]); later, the
/// launcher stops the agents and the report is written.
pub fn run_scenario(req: &RunRequest) -> anyhow::Result<RunOutcome> {
    crate::signals::stop_flag();
    let st = match &req.text {
        Some(t) => t.clone(),
        None => scenario_file::read(req.scenario.as_deref())?,
    };
    crate::registry::for_scenario(&st)?.run(&st, req)
}

pub(crate) fn print_faults(faults: &[launcher::FaultEvent]) {
    for f in faults {
        errln!(
            "fault: t = {:.3} s, agent {}: {} ({})",
            f.t_s,
            f.agent,
            f.kind,
            f.detail
        );
    }
}

/// The table of a run on processes, the same for every model: per agent its process, its
/// timing (deadline misses, skipped releases, the lateness p99) and its faults, whatever
/// the run's length.
fn print_agents(o: &RunOutcome) {
    outln!(
        "{} ({}): {} agents on processes",
        o.json["scenario"].as_str().unwrap_or("run"),
        o.model,
        o.agents.len()
    );
    outln!(
        "{:>5} {:>8} {:>4} {:>10} {:>8} {:>7} {:>7} {:>12} {:>8} {:>10}",
        "agent",
        "pid",
        "core",
        "offset ms",
        "samples",
        "misses",
        "skipped",
        "late p99 us",
        "restarts",
        "state"
    );
    for a in &o.agents {
        let state = match a.abandoned_at_s {
            Some(t) => format!("abandoned {t:.1} s"),
            None => "ran".to_string(),
        };
        outln!(
            "{:>5} {:>8} {:>4} {:>10.3} {:>8} {:>7} {:>7} {:>12} {:>8} {:>10}",
            a.id,
            a.pid.map_or_else(|| "-".into(), |p| p.to_string()),
            a.core.map_or_else(|| "-".into(), |c| c.to_string()),
            a.offset_ns as f64 / 1e6,
            a.samples,
            a.deadline_misses,
            a.skipped_releases,
            a.lateness_p99_us
                .map_or_else(|| "-".into(), |v| format!("{v:.1}")),
            a.restarts,
            state
        );
    }
    let misses: u64 = o.agents.iter().map(|a| a.deadline_misses).sum();
    let samples: u64 = o.agents.iter().map(|a| a.samples).sum();
    outln!("total: {samples} samples, {misses} deadline misses");
}

/// Where a run in `dir` keeps its agents' files and the scenario they read: `(work,
/// effective)`, created by [`prepare_dir`].
pub(crate) fn run_paths(dir: &std::path::Path) -> (PathBuf, PathBuf) {
    (dir.join("agents"), dir.join("scenario.toml"))
}

/// Err([`Interrupted`]) when a stop signal came while the run was starting, `dir` being
/// its output directory: the run ends before any agent starts, and nothing of it is left
/// there (see [`Prepared`]).
pub(crate) fn stopped_starting(dir: &std::path::Path) -> anyhow::Result<()> {
    if !crate::signals::stop_requested() {
        return Ok(());
    }
    Err(anyhow::Error::new(Interrupted).context(format!(
        "stopped while the run was starting, before any agent ran: nothing was written into {}",
        dir.display()
    )))
}

/// A run's output directory from its claim to its launch, held until the run's files are
/// written: the agents' directory `work` and the scenario file `effective`. Dropped before
/// [`Prepared::launching`] (the start-up was stopped or refused), it removes what the
/// start-up wrote and gives the directory up ([`crate::out_dir::Claim::abandon`]): no
/// half-made run is left behind.
pub(crate) struct Prepared {
    claim: crate::out_dir::Claim,
    launched: bool,
    pub work: PathBuf,
    pub effective: PathBuf,
}

impl Prepared {
    /// From the launch on, the directory holds the run, whatever happens to it.
    pub fn launching(&mut self) {
        self.launched = true;
    }
}

impl Drop for Prepared {
    fn drop(&mut self) {
        if !self.launched {
            self.claim.abandon();
        }
    }
}

/// Claims `dir` for run `run_id` (a previous command's results replaced as `req` says)
/// and writes the scenario `text` there: the agents read exactly the text the launcher
/// validated, and `phalanx report` reads it to rebuild the report of a run whose launcher
/// died. Call it once every check has passed: a refused run leaves no folder behind.
pub(crate) fn prepare_dir(
    dir: &std::path::Path,
    run_id: &str,
    text: &str,
    req: &RunRequest,
) -> anyhow::Result<Prepared> {
    let claim = crate::out_dir::claim(
        dir,
        crate::out_dir::Owner::Run(run_id),
        crate::out_dir::Replace::from_overwrite(req.overwrite),
    )?;
    let (work, effective) = run_paths(dir);
    let prepared = Prepared {
        claim,
        launched: false,
        work,
        effective,
    };
    let work = &prepared.work;
    std::fs::create_dir_all(work).with_context(|| format!("creating {}", work.display()))?;
    let effective = &prepared.effective;
    std::fs::write(effective, text).with_context(|| format!("writing {}", effective.display()))?;
    Ok(prepared)
}

/// What a run's files take on disk, from its shape: the agents' record logs and the
/// files written from them.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Footprint {
    pub agents: usize,
    pub samples_per_agent: u64,
    /// Packets per sample of every sender together (one per edge `from -> to`).
    pub edges: usize,
    /// The size of one logged sample, bytes.
    pub sample_bytes: usize,
}

impl Footprint {
    /// Bytes, roughly and from above: per sample its log record and its row of
    /// `trajectories.csv`; per packet its log record, its age record and its row of
    /// `packets.csv`; the trace's budget and the rest of the files.
    pub fn bytes(&self) -> u64 {
        const TRAJECTORY_ROW: u64 = 160;
        const PACKET_ROW: u64 = 110;
        let samples = self.agents as u64 * self.samples_per_agent;
        let packets = self.edges as u64 * self.samples_per_agent;
        let packet = (size_of::<agents::run_records::PacketRecord>()
            + size_of::<agents::run_records::AgeRecord>()) as u64
            + PACKET_ROW;
        samples * (self.sample_bytes as u64 + TRAJECTORY_ROW)
            + packets * packet
            + latency_tools::trace::MAX_TRACE_BYTES
            + 20_000_000
    }
}

/// Refuses (exit 2) an output directory that cannot be one, and a run whose files would
/// not fit the free space of `dir`'s file system.
pub(crate) fn check_room(dir: &std::path::Path, footprint: &Footprint) -> anyhow::Result<()> {
    crate::out_dir::check_usable(dir)?;
    let need = footprint.bytes();
    let Some(free) = crate::out_dir::free_bytes(dir) else {
        return Ok(());
    };
    if need <= free {
        return Ok(());
    }
    let size = |b: u64| {
        if b >= 1_000_000_000 {
            format!("{:.1} GB", b as f64 / 1e9)
        } else {
            format!("{:.0} MB", b as f64 / 1e6)
        }
    };
    Err(anyhow::Error::new(BadInput(format!(
        "--out {}: the run's files would take about {} ({} agents x {} samples and {} packets per sample period: the agents' record logs and the CSV files), and its file system has {} free: free some space, give a shorter --duration, or another --out",
        dir.display(),
        size(need),
        footprint.agents,
        footprint.samples_per_agent,
        footprint.edges,
        size(free)
    ))))
}

/// Says what the stale-run cleanup did: the runs it removed (unless `quiet`) and, always,
/// the runs it left alone because their agents outlived their launcher.
pub(crate) fn say_cleanup(cleanup: &crate::run_dir::Cleanup, quiet: bool) {
    if !cleanup.removed.is_empty() && !quiet {
        errln!(
            "removed shared memory left by {} earlier run(s): {}",
            cleanup.removed.len(),
            cleanup.removed.join(", ")
        );
    }
    for live in cleanup.live.iter().filter(|l| l.orphaned()) {
        errln!(
            "warning: left {} alone; `{prog} clean --kill {}` stops them",
            live.describe(),
            live.run_id,
            prog = crate::registry::program()
        );
    }
}

/// This host's part of a run on several hosts: its agents, the shared t0 and the bridge.
/// Any model's: `(scenario name, agents, [hosts])`.
pub(crate) fn host_launch(
    req: &RunRequest,
    (scenario_name, n, hosts): (&str, usize, &agents::scenario::HostsSpec),
    effective: &std::path::Path,
    work: &std::path::Path,
) -> anyhow::Result<Option<launcher::HostLaunch>> {
    let bad = |m: String| Err(anyhow::Error::new(BadInput(m)));
    if let Some(key) = &req.run_key {
        if req.host.is_none() {
            return bad(format!(
                "--run-key {key:?} is the key the hosts of a run on several hosts share, and this run has no --host: leave it out, or add --host NAME"
            ));
        }
        channels::run_key::check(key).map_err(|e| BadInput(format!("--run-key: {e}")))?;
    }
    let Some(name) = &req.host else {
        if hosts.is_multi_host() {
            let names: Vec<&str> = hosts.hosts.iter().map(|h| h.name.as_str()).collect();
            return bad(format!(
                "{} puts its agents on hosts {names:?}: start each host with `{prog} run --host NAME --start-at-unix-ms N` (the same N everywhere)",
                scenario_name,
                prog = crate::registry::program()
            ));
        }
        return Ok(req.start_at_unix_ms.map(|ms| launcher::HostLaunch {
            local: vec![true; n],
            t0_ns: Some(channels::shared_clock::monotonic_of_realtime(
                ms * 1_000_000,
            )),
            bridge: None,
        }));
    };
    if hosts.host(name).is_none() {
        let names: Vec<&str> = hosts.hosts.iter().map(|h| h.name.as_str()).collect();
        return bad(format!(
            "--host {name:?}: {} names the hosts {names:?} in `hosts.agents` (add a `[hosts]` section to run on several hosts)",
            scenario_name
        ));
    }
    let local: Vec<bool> = (0..n).map(|i| hosts.host_of(i) == Some(name)).collect();
    if !cfg!(feature = "zenoh") && local.iter().any(|l| !l) {
        return bad(format!(
            "this {prog} was built without Zenoh, so host {name:?} cannot reach the agents on other hosts: build it with `cargo build --release --features executor/zenoh`",
            prog = crate::registry::program()
        ));
    }
    let Some(start_ms) = req.start_at_unix_ms else {
        return bad(format!(
            "--host {name:?} needs --start-at-unix-ms: every host must start the run at the same instant, e.g. `--start-at-unix-ms $(( $(date +%s%3N) + 5000 ))` on all of them"
        ));
    };
    let t0_ns = channels::shared_clock::monotonic_of_realtime(start_ms * 1_000_000);
    let local_n = local.iter().filter(|l| **l).count() as i64;
    let lead_ns = 300_000_000 + 100_000_000 * local_n;
    let ahead_ns = t0_ns - crate::rt::monotonic_ns();
    if ahead_ns < lead_ns {
        return bad(format!(
            "--start-at-unix-ms {start_ms} is {:.0} ms ahead, but this host needs at least {} ms to start its agents: choose a later start",
            ahead_ns as f64 / 1e6,
            lead_ns / 1_000_000
        ));
    }
    let run_key = match &req.run_key {
        Some(k) => k.clone(),
        None => {
            let stem: String = scenario_name
                .chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' {
                        c
                    } else {
                        '_'
                    }
                })
                .take(40)
                .collect();
            format!("{stem}-{start_ms}")
        }
    };
    let bridge = (local.iter().any(|l| !l)).then(|| {
        let stats = work.join(format!("bridge-{name}.json"));
        vec![
            "--scenario".into(),
            effective.as_os_str().to_owned(),
            "--host".into(),
            name.into(),
            "--run-key".into(),
            run_key.into(),
            "--stats".into(),
            stats.into_os_string(),
        ]
    });
    Ok(Some(launcher::HostLaunch {
        local,
        t0_ns: Some(t0_ns),
        bridge,
    }))
}

#[cfg(test)]
mod tests {
    use super::{KillSpec, kill_in_run};

    #[test]
    fn kill_spec_is_agent_at_seconds() {
        let k: KillSpec = "2@1.5".parse().unwrap();
        assert_eq!(
            k,
            KillSpec {
                agent: 2,
                at_s: 1.5
            }
        );
        assert_eq!(k.to_string(), "2@1.5");
        for bad in ["2", "@1", "2@", "-1@1", "2@inf", "2@1s"] {
            let e = bad.parse::<KillSpec>().unwrap_err();
            assert!(e.contains("AGENT@SECONDS"), "{bad}: {e}");
        }
    }

    #[test]
    fn kills_are_checked_against_the_agents_and_the_duration() {
        let kill = |agent, at_s| KillSpec { agent, at_s };
        let ok = kill_in_run(&kill(0, 0.0), (3, 0), 10.0, "s").unwrap();
        assert_eq!((ok.agent, ok.at_ns), (0, 0));
        assert_eq!(
            kill_in_run(&kill(2, 1.25), (3, 0), 10.0, "s")
                .unwrap()
                .at_ns,
            1_250_000_000
        );
        for (agent, at_s) in [(3, 1.0), (1, 10.0), (1, -0.001)] {
            let e = kill_in_run(&kill(agent, at_s), (3, 0), 10.0, "s").unwrap_err();
            assert!(e.0.starts_with(&format!("--kill {agent}@{at_s}:")), "{e}");
        }
    }
}
