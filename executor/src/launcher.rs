//! The launcher: starts one process per agent, supervises and reaps them, handles faults,
//! stops them at the end or on SIGINT/SIGTERM/SIGHUP, and collects their records. It lists
//! every process it starts in the run's process list (`run_dir`), and each of them leaves
//! when the launcher dies (`launcher_watch`).
//!
//! Faults: an agent that dies, or is alive but publishes nothing for longer than its
//! packets reach (stuck, [`LaunchPlan::stuck_after_ns`]), is recorded and then, per
//! `executor.on_fault`, restarted on the sample grid (with a backoff, at most
//! `executor.max_restarts` times) or abandoned. A restarted agent resumes from the body it
//! last published (the model's [`agents::agent::Model::resume`]). The leader
//! ([`LaunchPlan::leader`]) is not restarted unless the plan says so
//! (`executor.restart_leader`): its followers coast on its last packets and then stop
//! safely, and the run ends with a message saying so.
//!
//! Injected faults: the launcher itself can SIGKILL an agent at a chosen time
//! (`phalanx run --kill AGENT@SECONDS`); it records `injected_kill` and then handles the
//! death like any other, so a run shows both that the fault was deliberate and what the
//! fault handling did.

use std::ffi::OsString;
use std::io::{BufRead, BufReader, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use agents::agent::Body;
use agents::plan::Plan;
use agents::runner::PlantClock;
use agents::scenario::FaultPolicy;
use anyhow::Context;
use channels::{Domain, packet_service};

pub use crate::fault_policy::InjectedKill;
use crate::fault_policy::{
    AbandonReason, Action, AgentSeen, Book, Fault, Observed, Policy, Process,
};
use crate::process::resume::{self, Saved};
use crate::request::OverrideArgs;
use crate::request::PlantClockArg;
use crate::rt;
use crate::run_logs::{AgentLogs, RunLogs};
use crate::schedule::Schedule;

/// How the launcher runs a scenario.
#[derive(Clone, Debug)]
pub struct LaunchOptions {
    pub plant_clock: PlantClock,
    /// SCHED_FIFO priority for agents (0: SCHED_OTHER).
    pub priority: u32,
    /// The agents' warm-up lead before each release, µs (`--warm-us`; 0: none).
    pub warm_us: u32,
    /// Print no live table.
    pub quiet: bool,
    pub on_fault: FaultPolicy,
    pub max_restarts: u32,
    pub restart_backoff_ns: i64,
    /// One host of a run on several hosts (None: every agent here, no bridge).
    pub host: Option<HostLaunch>,
    /// Agents the launcher kills on purpose during the run (fault injection).
    pub kills: Vec<InjectedKill>,
    /// The run's id ([`new_run_id`]), known before the launch so that the output
    /// directory can name its run.
    pub run_id: String,
}

/// What the launcher needs of a scenario, the same for every model.
#[derive(Clone, Debug, PartialEq)]
pub struct LaunchPlan {
    /// The scenario's name, for the live table.
    pub name: String,
    pub agents: usize,
    /// T, ns.
    pub period_ns: i64,
    pub duration_ns: i64,
    /// The agent whose loss ends the run unless `restart_leader` (index from 0).
    pub leader: usize,
    /// Restart the leader like any agent (`executor.restart_leader`).
    pub restart_leader: bool,
    /// Per agent, how long it may publish nothing before it counts as stuck, ns.
    pub stuck_after_ns: Vec<i64>,
    /// After the leader is lost, how long its followers may coast, ns.
    pub coast_ns: i64,
    /// Per agent, the samples its packets cover (seed 001: its horizon; for the fault
    /// messages).
    pub horizons: Vec<usize>,
}

/// This host's part of a run on several hosts.
#[derive(Clone, Debug, Default)]
pub struct HostLaunch {
    /// Per agent, whether it runs on this host.
    pub local: Vec<bool>,
    /// The run's t0 on this host, CLOCK_MONOTONIC ns (from the hosts' shared start time).
    pub t0_ns: Option<i64>,
    /// Arguments of `phalanx bridge` (the launcher adds `--run-id` and `--t0-ns`).
    pub bridge: Option<Vec<OsString>>,
}

/// One row of the live table, from an agent's status line.
#[derive(Clone, Copy, Debug, Default)]
struct LiveRow {
    seen: bool,
    k: u64,
    misses: u64,
    lateness_p99_ns: u64,
    age_max_ns: u64,
    cpu_p99_ns: u64,
}

/// A fault the launcher saw and what it did.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FaultEvent {
    /// Seconds since t0.
    pub t_s: f64,
    pub agent: usize,
    /// `injected_kill` (the launcher sent SIGKILL on purpose), `injected_kill_skipped` (it
    /// was due but the agent had no process), `died`, `stuck`, `restarted`, `abandoned`,
    /// `leader_lost`.
    pub kind: &'static str,
    pub detail: String,
}

impl FaultEvent {
    /// Every `kind` an event can have (the launcher's, and the rebuild's `launcher_lost`).
    pub const KINDS: [&'static str; 8] = [
        "injected_kill",
        "injected_kill_skipped",
        "died",
        "stuck",
        "restarted",
        "abandoned",
        "leader_lost",
        "launcher_lost",
    ];
}

/// What a launch produced. The records stay in the agents' logs (`logs`): the run's
/// files stream them from there ([`crate::run_logs::RunLogs::merge`]).
pub struct Launched {
    /// Per agent, its incarnations' record logs and its last exit file.
    pub logs: RunLogs,
    /// Per agent, the pid of its last incarnation.
    pub pids: Vec<u32>,
    /// Per agent, how many times it was restarted.
    pub restarts: Vec<u32>,
    pub faults: Vec<FaultEvent>,
    /// SIGINT, SIGTERM or SIGHUP stopped the run.
    pub interrupted: bool,
    /// When the stop signal was seen, s since t0.
    pub stopped_at_s: Option<f64>,
    /// The leader was lost: the run ended early.
    pub leader_lost: bool,
    /// Problems that make the run incomplete (e.g. an agent left no records).
    pub failures: Vec<String>,
}

/// A run id unique on this machine: `r<pid>_<monotonic µs mod 1e9>`.
pub fn new_run_id() -> String {
    format!(
        "r{}_{}",
        std::process::id(),
        (rt::monotonic_ns() / 1000) % 1_000_000_000
    )
}

/// The newest packet the launcher saw from one agent: a restarted agent resumes from
/// its body.
type Seen<B> = Saved<B>;

/// State of one agent slot.
struct Slot<B: Body> {
    child: Option<Child>,
    incarnation: u32,
    outs: Vec<PathBuf>,
    restarts: u32,
    /// Monotonic ns when it (re)started.
    started_ns: i64,
    seen: Option<Seen<B>>,
    /// Why its newest packet failed the check, if it did (a diverged model's non-finite
    /// values): a stuck agent that did publish is told apart from a silent one.
    invalid: Option<String>,
    pid: u32,
}

impl<B: Body> Default for Slot<B> {
    fn default() -> Self {
        Slot {
            child: None,
            incarnation: 0,
            outs: Vec::new(),
            restarts: 0,
            started_ns: 0,
            seen: None,
            invalid: None,
            pid: 0,
        }
    }
}

impl<B: Body> Slot<B> {
    /// What its process did since the last look; reaps it if it ended.
    fn look(&mut self) -> AgentSeen {
        let process = match self.child.as_mut().map(Child::try_wait) {
            None => Process::Absent,
            Some(Ok(Some(status))) => {
                self.child = None;
                Process::Ended {
                    success: status.success(),
                    status: format!("pid {} ended with {status}", self.pid),
                }
            }
            Some(_) => Process::Running {
                started_ns: self.started_ns,
            },
        };
        AgentSeen {
            process,
            last_sample_ns: self.seen.as_ref().map(|s| s.sample_ns),
        }
    }
}

/// Everything a launch needs that does not change while it runs.
struct Ctx<'a> {
    plan: &'a LaunchPlan,
    scenario_path: &'a Path,
    overrides: &'a OverrideArgs,
    schedule: &'a Schedule,
    opts: &'a LaunchOptions,
    work: &'a Path,
    run_id: &'a str,
    exe: PathBuf,
    t0: i64,
}

impl Ctx<'_> {
    /// Seconds since t0 of a monotonic instant.
    fn rel_s(&self, mono_ns: i64) -> f64 {
        Plan::seconds(mono_ns - self.t0)
    }
}

/// Starts every agent of `scenario` as its own process per `schedule`, supervises it,
/// and collects the records. `scenario_path` is the effective scenario file the agents
/// read; `work` is where they leave their records. `B` is the body the agents publish
/// (chosen once by the registry): the launcher watches the model-independent headers
/// for stuck detection and keeps each agent's newest body for a restart to resume from.
pub fn launch<B: Body>(
    plan: &LaunchPlan,
    scenario_path: &Path,
    overrides: &OverrideArgs,
    schedule: &Schedule,
    opts: &LaunchOptions,
    work: &Path,
) -> anyhow::Result<Launched> {
    let n = plan.agents;
    if let Some(k) = opts.kills.iter().find(|k| k.agent >= n || k.at_ns < 0) {
        anyhow::bail!(
            "cannot kill agent {} at {} ns after t0: the run has agents 0..{n} and starts at t0",
            k.agent,
            k.at_ns
        );
    }
    let stop = crate::signals::stop_flag();
    let run_id = opts.run_id.clone();
    let domain = Domain::new(&run_id)?;
    domain.create_root_dir()?;
    crate::run_dir::record(&run_id, "launcher", std::process::id())
        .with_context(|| format!("recording the launcher in {}", domain.root_dir().display()))?;
    let ctx = Ctx {
        plan,
        scenario_path,
        overrides,
        schedule,
        opts,
        work,
        run_id: &run_id,
        exe: std::env::current_exe().context("finding the phalanx executable")?,
        t0: opts
            .host
            .as_ref()
            .and_then(|h| h.t0_ns)
            .unwrap_or_else(|| rt::monotonic_ns() + 500_000_000 + 100_000_000 * n as i64),
    };
    let result = supervise::<B>(&ctx, &domain, stop);
    let _ = domain.remove_all();
    let _ = std::fs::remove_dir_all(domain.root_dir());
    result
}

fn spawn(
    ctx: &Ctx<'_>,
    i: usize,
    slot: &mut Slot<impl Body>,
    rows: &Arc<Mutex<Vec<LiveRow>>>,
    start_k: u64,
    resume: Option<PathBuf>,
) -> anyhow::Result<()> {
    let out = ctx.work.join(format!("agent-{i}.{}", slot.incarnation));
    let s = ctx.schedule.slots[i];
    let mut cmd = Command::new(&ctx.exe);
    cmd.arg("agent")
        .arg("--scenario")
        .arg(ctx.scenario_path)
        .args(ctx.overrides.to_args())
        .args(["--id", &i.to_string(), "--run-id", ctx.run_id])
        .args([
            "--t0-ns",
            &ctx.t0.to_string(),
            "--offset-ns",
            &s.offset_ns.to_string(),
        ])
        .args([
            "--core",
            &s.core.to_string(),
            "--priority",
            &ctx.opts.priority.to_string(),
        ])
        .args(["--plant-clock", plant_arg(ctx.opts.plant_clock)])
        .args(["--warm-us", &ctx.opts.warm_us.to_string()])
        .args(["--start-k", &start_k.to_string()])
        .args(["--launcher-pid", &std::process::id().to_string()])
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::piped())
        .stdin(Stdio::null());
    if let Some(path) = resume {
        cmd.arg("--resume").arg(path);
    }
    let mut child = cmd.spawn().with_context(|| format!("starting agent {i}"))?;
    slot.pid = child.id();
    record_process(
        ctx.run_id,
        &format!("agent-{i}.{}", slot.incarnation),
        slot.pid,
    );
    let stdout = child.stdout.take().expect("stdout is piped");
    let rows = Arc::clone(rows);
    std::thread::spawn(move || read_status(stdout, &rows));
    slot.child = Some(child);
    slot.outs.push(out);
    slot.started_ns = rt::monotonic_ns();
    Ok(())
}

fn supervise<B: Body>(
    ctx: &Ctx<'_>,
    domain: &Domain,
    stop: &AtomicBool,
) -> anyhow::Result<Launched> {
    let n = ctx.plan.agents;
    let mut sup = Supervisor::<B>::start(ctx, domain)?;
    let policy = fault_policy(ctx);
    let mut book = Book::new(n);
    let mut next_table = ctx.t0;
    let tty = std::io::stdout().is_terminal();
    loop {
        std::thread::sleep(Duration::from_millis(10));
        let seen = sup.observe(stop.load(Ordering::Relaxed));
        for action in policy.decide(&mut book, &seen) {
            sup.act(action, seen.now_ns)?;
        }
        if !ctx.opts.quiet && seen.now_ns >= next_table && seen.now_ns >= ctx.t0 {
            sup.print_table(ctx.rel_s(seen.now_ns), tty);
            next_table = seen.now_ns + if tty { 1_000_000_000 } else { 5_000_000_000 };
        }
        sup.watch_bridge();
        let alive = sup.slots.iter().any(|s| s.child.is_some());
        if !alive && !book.restart_pending() {
            break;
        }
    }
    Ok(sup.finish(&book))
}

/// The policy of this launch, from the scenario and the options.
fn fault_policy(ctx: &Ctx<'_>) -> Policy {
    let plan = ctx.plan;
    let mut kills = ctx.opts.kills.clone();
    kills.sort_by_key(|k| k.at_ns);
    Policy {
        on_fault: ctx.opts.on_fault,
        max_restarts: ctx.opts.max_restarts,
        restart_backoff_ns: ctx.opts.restart_backoff_ns,
        restart_leader: plan.restart_leader,
        leader: plan.leader,
        t0_ns: ctx.t0,
        duration_ns: plan.duration_ns,
        period_ns: plan.period_ns,
        offsets_ns: ctx.schedule.slots.iter().map(|s| s.offset_ns).collect(),
        stuck_after_ns: plan.stuck_after_ns.clone(),
        coast_ns: plan.coast_ns,
        kills,
    }
}

/// The processes of one launch and what the launcher saw of them: the "observe" and
/// "act" around the fault policy's "decide".
struct Supervisor<'c, 'a, B: Body> {
    ctx: &'c Ctx<'a>,
    slots: Vec<Slot<B>>,
    rows: Arc<Mutex<Vec<LiveRow>>>,
    monitors: Vec<Monitor<B>>,
    bridge: Option<Child>,
    bridge_failure: Option<String>,
    faults: Vec<FaultEvent>,
    /// When it last looked at its agents, CLOCK_MONOTONIC ns.
    last_look_ns: Option<i64>,
}

/// The launcher's subscriber to one agent's packets (kept with its service).
type Monitor<B> = (
    channels::service::PacketSubscriber<B>,
    channels::PacketService<B>,
);

impl<'c, 'a, B: Body> Supervisor<'c, 'a, B> {
    /// Subscribes to every agent's packets (the launcher watches them to see who is stuck
    /// and where each robot is: a restarted agent resumes from there), then starts this
    /// host's bridge and agents. The launcher's node, services and subscribers come first:
    /// a launcher killed while it creates them (iceoryx2 leaves a half-made segment, e.g. an
    /// empty node counter that every later node of the run waits for) has no process of
    /// the run yet to leave waiting, and the next run's stale-run cleanup removes them.
    fn start(ctx: &'c Ctx<'a>, domain: &Domain) -> anyhow::Result<Self> {
        let n = ctx.plan.agents;
        let node = domain.node("launcher")?;
        let mut monitors = Vec::with_capacity(n);
        for i in 0..n {
            let service = packet_service::<B>(&node, i as u32, n as u32)?;
            monitors.push((service.subscriber()?, service));
        }
        let host = ctx.opts.host.as_ref();
        let bridge = match host.and_then(|h| h.bridge.as_ref()) {
            Some(args) => Some(spawn_bridge(ctx, args)?),
            None => None,
        };
        let mut sup = Supervisor {
            ctx,
            slots: (0..n).map(|_| Slot::default()).collect(),
            rows: Arc::new(Mutex::new(vec![LiveRow::default(); n])),
            monitors,
            bridge,
            bridge_failure: None,
            faults: Vec::new(),
            last_look_ns: None,
        };
        for i in 0..n {
            // Agents of other hosts are their launchers' to start and supervise.
            if host.is_none_or(|h| h.local[i]) {
                spawn(ctx, i, &mut sup.slots[i], &sup.rows, 0, None)?;
            }
        }
        Ok(sup)
    }

    /// One look: the newest packet header of every agent, and the processes that ended.
    fn observe(&mut self, stop_requested: bool) -> Observed {
        for (slot, (sub, _)) in self.slots.iter_mut().zip(&self.monitors) {
            let mut newest = None;
            while let Ok(Some(sample)) = sub.receive() {
                newest = Some(sample);
            }
            // Only the newest sample is copied (it is what a restart resumes from).
            if let Some(sample) = newest {
                match sample.payload().checked() {
                    Ok(p) => {
                        slot.seen = Some(Saved::of(&p));
                        slot.invalid = None;
                    }
                    Err(e) => slot.invalid = Some(e.to_string()),
                }
            }
        }
        let agents = self.slots.iter_mut().map(Slot::look).collect();
        let now_ns = rt::monotonic_ns();
        let stalled = self
            .last_look_ns
            .is_some_and(|prev| now_ns - prev > crate::fault_policy::LAUNCHER_STALL_NS);
        self.last_look_ns = Some(now_ns);
        Observed {
            now_ns,
            stop_requested,
            agents,
            stalled,
        }
    }

    /// Carries out one action of the policy.
    fn act(&mut self, action: Action, now: i64) -> anyhow::Result<()> {
        let t_s = self.ctx.rel_s(now);
        match action {
            Action::Inject(k) => {
                if let Some(slot) = self.slots.get_mut(k.agent) {
                    self.faults.push(inject_kill(slot, k, t_s));
                }
            }
            Action::KillStuck { agent } => {
                if let Some(mut c) = self.slots[agent].child.take() {
                    let _ = c.kill();
                    let _ = c.wait();
                }
            }
            Action::Record { agent, fault } => {
                let detail = self.describe(agent, &fault);
                self.faults.push(FaultEvent {
                    t_s,
                    agent,
                    kind: fault.kind(),
                    detail,
                });
            }
            Action::Restart { agent, start_k } => {
                let slot = &mut self.slots[agent];
                slot.incarnation += 1;
                slot.restarts += 1;
                let resume = match &slot.seen {
                    Some(seen) => {
                        let path = self
                            .ctx
                            .work
                            .join(format!("agent-{agent}.{}.resume", slot.incarnation));
                        resume::write(&path, seen)?;
                        Some(path)
                    }
                    None => None,
                };
                spawn(self.ctx, agent, slot, &self.rows, start_k, resume)?;
            }
            Action::TerminateAll => {
                for c in self.slots.iter().filter_map(|s| s.child.as_ref()) {
                    // SAFETY: a child we started and have not reaped yet.
                    unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
                }
            }
            Action::KillAll => {
                for c in self.slots.iter_mut().filter_map(|s| s.child.as_mut()) {
                    let _ = c.kill();
                }
            }
        }
        Ok(())
    }

    /// The event text of a fault, with what only the launcher knows (pids, horizons).
    fn describe(&self, agent: usize, fault: &Fault) -> String {
        let plan = self.ctx.plan;
        let slot = &self.slots[agent];
        match fault {
            Fault::Died { status } => status.clone(),
            Fault::Stuck { silent_ns } => match &slot.invalid {
                Some(why) => format!(
                    "pid {} alive but published no valid packet for {:.0} ms (its packets reach {} samples; the newest failed the check: {why}): killed",
                    slot.pid,
                    *silent_ns as f64 / 1e6,
                    plan.horizons[agent]
                ),
                None => format!(
                    "pid {} alive but published nothing for {:.0} ms (its packets reach {} samples): killed",
                    slot.pid,
                    *silent_ns as f64 / 1e6,
                    plan.horizons[agent]
                ),
            },
            Fault::LeaderLost => format!(
                "the leader is not restarted: followers coast on its last packets (up to {} samples) and then stop safely; the run ends",
                plan.horizons[agent]
            ),
            Fault::Abandoned { why } => {
                let why = match why {
                    AbandonReason::Policy => "executor.on_fault = \"abandon\"".to_string(),
                    AbandonReason::RestartsUsed { used, max } => {
                        format!("{used} restarts used of {max}")
                    }
                };
                format!("{why}: its followers coast on its last packets, then stop safely")
            }
            Fault::Restarted {
                restart,
                max,
                start_k,
            } => format!(
                "restart {restart} of {max}: pid {} resumes at sample {start_k} (t = {:.3} s){}",
                slot.pid,
                Plan::seconds(
                    *start_k as i64 * plan.period_ns + self.ctx.schedule.slots[agent].offset_ns
                ),
                slot.seen.as_ref().map_or(String::new(), |s| format!(
                    ", from its body of sample {}",
                    s.sample_index
                ))
            ),
        }
    }

    fn print_table(&self, t_s: f64, tty: bool) {
        let snapshot = self.rows.lock().map(|r| r.clone()).unwrap_or_default();
        let alive: Vec<bool> = self.slots.iter().map(|s| s.child.is_some()).collect();
        print_live(&snapshot, &alive, t_s, self.ctx.plan, tty);
    }

    /// Notes a bridge that ended during the run.
    fn watch_bridge(&mut self) {
        if let Some(b) = self.bridge.as_mut()
            && let Ok(Some(status)) = b.try_wait()
        {
            self.bridge_failure = Some(format!(
                "the bridge (pid {}) ended with {status} during the run",
                b.id()
            ));
            self.bridge = None;
        }
    }

    /// Stops the bridge and says where every incarnation's records are.
    fn finish(self, book: &Book) -> Launched {
        drop(self.monitors);
        let mut failures = Vec::new();
        failures.extend(self.bridge_failure);
        failures.extend(self.bridge.and_then(stop_bridge));
        let logs = RunLogs {
            agents: self
                .slots
                .iter()
                .map(|slot| AgentLogs::of(slot.outs.clone()))
                .collect(),
        };
        Launched {
            logs,
            pids: self.slots.iter().map(|s| s.pid).collect(),
            restarts: self.slots.iter().map(|s| s.restarts).collect(),
            faults: self.faults,
            interrupted: book.interrupted,
            stopped_at_s: book.stopped_at_ns.map(|t| self.ctx.rel_s(t)),
            leader_lost: book.leader_lost_at.is_some(),
            failures,
        }
    }
}

/// Sends SIGKILL to the agent of `slot` as `kill` asks, and says what it did. The death
/// itself is left to the supervisor's reaping, as for any other fault.
fn inject_kill(slot: &mut Slot<impl Body>, kill: InjectedKill, t_s: f64) -> FaultEvent {
    let planned = Plan::seconds(kill.at_ns);
    let (kind, detail) = match slot.child.as_mut().map(|c| c.kill()) {
        Some(Ok(())) => (
            "injected_kill",
            format!(
                "SIGKILL sent to pid {} on purpose (--kill {}@{planned}, due at t = {planned:.3} s)",
                slot.pid, kill.agent
            ),
        ),
        Some(Err(e)) => (
            "injected_kill_skipped",
            format!("SIGKILL to pid {} failed: {e}", slot.pid),
        ),
        None => (
            "injected_kill_skipped",
            format!(
                "due at t = {planned:.3} s, but the agent had no process to kill (it was restarting, abandoned or finished)"
            ),
        ),
    };
    FaultEvent {
        t_s,
        agent: kill.agent,
        kind,
        detail,
    }
}

/// Lists a process the launcher started in the run's process list, so that no cleanup
/// removes the run while it lives; a failure only costs that protection, so it warns.
fn record_process(run_id: &str, role: &str, pid: u32) {
    if let Err(e) = crate::run_dir::record(run_id, role, pid) {
        errln!("warning: {role} (pid {pid}) is not in the run's process list: {e:#}");
    }
}

/// Starts this host's `phalanx bridge`, before its agents.
fn spawn_bridge(ctx: &Ctx<'_>, args: &[OsString]) -> anyhow::Result<Child> {
    let child = Command::new(&ctx.exe)
        .arg("bridge")
        .args(args)
        .args(["--run-id", ctx.run_id, "--t0-ns", &ctx.t0.to_string()])
        .args(["--launcher-pid", &std::process::id().to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .context("starting the bridge")?;
    record_process(ctx.run_id, "bridge", child.id());
    Ok(child)
}

/// Stops the bridge once the agents are done: SIGTERM, then SIGKILL after 3 s. Returns
/// what went wrong, if anything.
fn stop_bridge(mut child: Child) -> Option<String> {
    // SAFETY: a child we started and have not reaped yet.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let give_up = rt::monotonic_ns() + 3_000_000_000;
    loop {
        match child.try_wait() {
            Ok(Some(status)) if status.success() => return None,
            Ok(Some(status)) => return Some(format!("the bridge ended with {status}")),
            Ok(None) if rt::monotonic_ns() < give_up => {
                std::thread::sleep(Duration::from_millis(10))
            }
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                return Some("the bridge did not stop on SIGTERM and was killed".into());
            }
        }
    }
}

fn plant_arg(c: PlantClock) -> &'static str {
    match PlantClockArg::from(c) {
        PlantClockArg::Ideal => "ideal",
        PlantClockArg::Wall => "wall",
    }
}

fn read_status(stdout: impl std::io::Read, rows: &Mutex<Vec<LiveRow>>) {
    for line in BufReader::new(stdout).lines() {
        let Ok(line) = line else { break };
        let f: Vec<u64> = line
            .strip_prefix("status ")
            .map(|r| {
                r.split_whitespace()
                    .filter_map(|v| v.parse().ok())
                    .collect()
            })
            .unwrap_or_default();
        if f.len() >= 6
            && let Ok(mut rows) = rows.lock()
            && let Some(row) = rows.get_mut(f[0] as usize)
        {
            *row = LiveRow {
                seen: true,
                k: f[1],
                misses: f[2],
                lateness_p99_ns: f[3],
                age_max_ns: f[4],
                cpu_p99_ns: f[5],
            };
        }
    }
}

fn print_live(rows: &[LiveRow], alive: &[bool], t_s: f64, plan: &LaunchPlan, tty: bool) {
    let mut out = std::io::stdout().lock();
    let total = Plan::seconds(plan.duration_ns);
    if !tty {
        let samples: u64 = rows.iter().map(|r| r.k).sum();
        let misses: u64 = rows.iter().map(|r| r.misses).sum();
        let _ = writeln!(
            out,
            "t = {t_s:.1} / {total:.1} s: {samples} samples, {misses} deadline misses"
        );
        return;
    }
    let _ = write!(out, "\x1b[2J\x1b[H");
    let _ = writeln!(
        out,
        "{} | t = {t_s:.1} / {total:.1} s | Ctrl-C stops",
        plan.name
    );
    let _ = writeln!(
        out,
        "{:>5} {:>6} {:>8} {:>7} {:>14} {:>14} {:>14}",
        "agent", "alive", "samples", "misses", "lateness p99", "packet age max", "cpu/sample p99"
    );
    for (i, r) in rows.iter().enumerate() {
        let us = |ns: u64| format!("{:.1} us", ns as f64 / 1e3);
        let state = if !alive[i] {
            "no"
        } else if r.seen {
            "yes"
        } else {
            "start"
        };
        let _ = writeln!(
            out,
            "{:>5} {:>6} {:>8} {:>7} {:>14} {:>14} {:>14}",
            i,
            state,
            r.k,
            r.misses,
            us(r.lateness_p99_ns),
            us(r.age_max_ns),
            us(r.cpu_p99_ns)
        );
    }
    let _ = out.flush();
}
