//! The launcher: starts one process per agent, supervises and reaps them, handles faults,
//! stops them at the end or on SIGINT/SIGTERM, and collects their records.
//!
//! Faults: an agent that dies, or is alive but publishes nothing for longer than its
//! horizon (stuck), is recorded and then, per `executor.on_fault`, restarted on the sample
//! grid (with a backoff, at most `executor.max_restarts` times) or abandoned. A restarted
//! agent resumes from the pose its robot reached and the turn rate it held. The leader is
//! never restarted: its followers coast on its predictions and then stop safely, and the
//! run ends with a message saying so.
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

use agents::model::{Input, State, zoh_step};
use agents::packet::UnicycleBody;
use agents::plan::Plan;
use agents::record::AgentRecords;
use agents::scenario::{FaultPolicy, PlantClock, Scenario};
use anyhow::Context;
use channels::{Domain, packet_service};

use crate::agent_process::PlantClockArg;
use crate::cmd::simulate::OverrideArgs;
use crate::records_io::{AgentFile, read_agent_file, read_agent_records};
use crate::rt;
use crate::schedule::Schedule;

/// Where iceoryx2 roots of runs live; one directory per run id.
pub const RUNS_ROOT: &str = "/tmp/phx";

/// Time a restarted agent gets to start before its first release, ns.
const RESTART_LEAD_NS: i64 = 400_000_000;

/// How the launcher runs a scenario.
#[derive(Clone, Debug)]
pub struct LaunchOptions {
    pub plant_clock: PlantClock,
    /// SCHED_FIFO priority for agents (0: SCHED_OTHER).
    pub priority: u32,
    /// Print no live table.
    pub quiet: bool,
    pub on_fault: FaultPolicy,
    pub max_restarts: u32,
    pub restart_backoff_ns: i64,
    /// One host of a run on several hosts (None: every agent here, no bridge).
    pub host: Option<HostLaunch>,
    /// Agents the launcher kills on purpose during the run (fault injection).
    pub kills: Vec<InjectedKill>,
}

/// A SIGKILL the launcher sends to one agent's process at a time after t0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InjectedKill {
    pub agent: usize,
    /// When, ns after t0.
    pub at_ns: i64,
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

/// What a launch produced.
pub struct Launched {
    /// Per agent, the exit file of its last incarnation (None if it left none).
    pub files: Vec<Option<AgentFile>>,
    /// Per agent, every record of every incarnation, in time order.
    pub records: Vec<AgentRecords>,
    /// Per agent, the pid of its last incarnation.
    pub pids: Vec<u32>,
    /// Per agent, how many times it was restarted.
    pub restarts: Vec<u32>,
    pub faults: Vec<FaultEvent>,
    /// SIGINT or SIGTERM stopped the run.
    pub interrupted: bool,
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

fn pid_alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    unsafe { libc::kill(pid, 0) == 0 }
}

/// Removes the shared memory and files of earlier runs whose launcher is gone (a run
/// directory with a `launcher.pid` of a dead process). Returns the run ids removed.
pub fn clean_stale_runs() -> Vec<String> {
    let mut removed = Vec::new();
    let Ok(dirs) = std::fs::read_dir(RUNS_ROOT) else {
        return removed;
    };
    for d in dirs.flatten() {
        let run_id = d.file_name().to_string_lossy().into_owned();
        let pid = std::fs::read_to_string(d.path().join("launcher.pid"))
            .ok()
            .and_then(|s| s.trim().parse::<i32>().ok());
        // Only runs a launcher made (others, e.g. tests' domains, are not ours to remove),
        // and only when that launcher is gone.
        match pid {
            Some(pid) if !pid_alive(pid) => {}
            _ => continue,
        }
        if let Ok(domain) = Domain::new(&run_id)
            && domain.remove_all().is_ok()
        {
            let _ = std::fs::remove_dir_all(d.path());
            removed.push(run_id);
        }
    }
    removed
}

/// The newest packet the launcher saw from one agent.
#[derive(Clone, Copy, Debug)]
struct Seen {
    sample_index: u64,
    sample_ns: i64,
    state: [f64; 3],
    input: [f64; 2],
    /// The predicted state one period on, when the packet has it.
    next: Option<[f64; 3]>,
}

/// State of one agent slot.
struct Slot {
    child: Option<Child>,
    incarnation: u32,
    outs: Vec<PathBuf>,
    restarts: u32,
    /// Monotonic ns at which to restart it.
    restart_at: Option<i64>,
    abandoned: bool,
    finished: bool,
    /// Monotonic ns when it (re)started.
    started_ns: i64,
    seen: Option<Seen>,
    pid: u32,
}

/// Everything a launch needs that does not change while it runs.
struct Ctx<'a> {
    scenario: &'a Scenario,
    scenario_path: &'a Path,
    overrides: &'a OverrideArgs,
    schedule: &'a Schedule,
    opts: &'a LaunchOptions,
    work: &'a Path,
    run_id: &'a str,
    exe: PathBuf,
    t0: i64,
}

/// Starts every agent of `scenario` as its own process per `schedule`, supervises it,
/// and collects the records. `scenario_path` is the effective scenario file the agents
/// read; `work` is where they leave their records.
pub fn launch(
    scenario: &Scenario,
    scenario_path: &Path,
    overrides: &OverrideArgs,
    schedule: &Schedule,
    opts: &LaunchOptions,
    work: &Path,
) -> anyhow::Result<Launched> {
    let n = scenario.plan.agents();
    if let Some(k) = opts.kills.iter().find(|k| k.agent >= n || k.at_ns < 0) {
        anyhow::bail!(
            "cannot kill agent {} at {} ns after t0: the run has agents 0..{n} and starts at t0",
            k.agent,
            k.at_ns
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    let run_id = new_run_id();
    let domain = Domain::new(&run_id)?;
    std::fs::create_dir_all(domain.root_dir())
        .with_context(|| format!("creating {}", domain.root_dir().display()))?;
    std::fs::write(
        domain.root_dir().join("launcher.pid"),
        std::process::id().to_string(),
    )?;
    let ctx = Ctx {
        scenario,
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
    let result = supervise(&ctx, &domain, &stop);
    let _ = domain.remove_all();
    let _ = std::fs::remove_dir_all(domain.root_dir());
    result
}

fn spawn(
    ctx: &Ctx<'_>,
    i: usize,
    slot: &mut Slot,
    rows: &Arc<Mutex<Vec<LiveRow>>>,
    start_k: u64,
    restore: Option<(State, f64)>,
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
        .args(["--start-k", &start_k.to_string()])
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::piped())
        .stdin(Stdio::null());
    if let Some((x, w)) = restore {
        cmd.arg(format!(
            "--restore-state={:?},{:?},{:?}",
            x.p.x, x.p.y, x.phi
        ));
        cmd.arg(format!("--restore-w={w:?}"));
    }
    let mut child = cmd.spawn().with_context(|| format!("starting agent {i}"))?;
    slot.pid = child.id();
    let stdout = child.stdout.take().expect("stdout is piped");
    let rows = Arc::clone(rows);
    std::thread::spawn(move || read_status(stdout, &rows));
    slot.child = Some(child);
    slot.outs.push(out);
    slot.started_ns = rt::monotonic_ns();
    Ok(())
}

fn supervise(ctx: &Ctx<'_>, domain: &Domain, stop: &Arc<AtomicBool>) -> anyhow::Result<Launched> {
    let scenario = ctx.scenario;
    let plan = &scenario.plan;
    let n = plan.agents();
    let period = plan.period_ns;
    let rows = Arc::new(Mutex::new(vec![LiveRow::default(); n]));
    let mut slots: Vec<Slot> = (0..n)
        .map(|_| Slot {
            child: None,
            incarnation: 0,
            outs: Vec::new(),
            restarts: 0,
            restart_at: None,
            abandoned: false,
            finished: false,
            started_ns: 0,
            seen: None,
            pid: 0,
        })
        .collect();
    let host = ctx.opts.host.as_ref();
    let mut bridge = match host.and_then(|h| h.bridge.as_ref()) {
        Some(args) => Some(spawn_bridge(ctx, args)?),
        None => None,
    };
    let mut bridge_failure = None;
    for (i, slot) in slots.iter_mut().enumerate() {
        // Agents of other hosts are their launchers' to start and supervise.
        if host.is_none_or(|h| h.local[i]) {
            spawn(ctx, i, slot, &rows, 0, None)?;
        }
    }
    // The launcher watches every agent's packets to see who is stuck and where each
    // robot is (a restarted agent resumes from there).
    let node = domain.node("launcher")?;
    let mut monitors = Vec::with_capacity(n);
    for i in 0..n {
        let service = packet_service::<UnicycleBody>(&node, i as u32, n as u32)?;
        monitors.push((service.subscriber()?, service));
    }

    let t0 = ctx.t0;
    let end = t0 + scenario.duration_ns;
    let mut faults = Vec::new();
    let mut interrupted = false;
    let mut leader_lost_at: Option<i64> = None;
    let mut next_table = t0;
    let tty = std::io::stdout().is_terminal();
    let mut term_sent = false;
    let mut kill_at = i64::MAX;
    // Injected kills not yet due, latest first so the next one is at the end.
    let mut injections = ctx.opts.kills.clone();
    injections.sort_by_key(|k| std::cmp::Reverse(k.at_ns));
    let rel_s = |mono: i64| Plan::seconds(mono - t0);
    // After the leader is lost, followers coast for at most their parents' horizons.
    let coast_ns = (plan.horizons.iter().max().copied().unwrap_or(0) + plan.m + 2) as i64 * period;
    loop {
        std::thread::sleep(Duration::from_millis(10));
        let now = rt::monotonic_ns();
        for (i, (sub, _)) in monitors.iter().enumerate() {
            while let Ok(Some(sample)) = sub.receive() {
                if let Ok(v) = sample.payload().checked().map(|s| s.view()) {
                    slots[i].seen = Some(Seen {
                        sample_index: v.sample_index,
                        sample_ns: v.sample_ns,
                        state: v.states[0],
                        input: v.inputs[0],
                        next: v.states.get(1).copied(),
                    });
                }
            }
        }
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
        }
        let leader_done = leader_lost_at.is_some_and(|t| now > t + coast_ns + 500_000_000);
        if (interrupted || leader_done || now > end + 5_000_000_000) && !term_sent {
            for c in slots.iter().filter_map(|s| s.child.as_ref()) {
                // SAFETY: a child we started and have not reaped yet.
                unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            }
            term_sent = true;
            kill_at = now + 3_000_000_000;
        }
        if now > kill_at {
            for c in slots.iter_mut().filter_map(|s| s.child.as_mut()) {
                let _ = c.kill();
            }
        }

        // Injected kills go before reaping, so `injected_kill` precedes the `died` it causes.
        while !term_sent && injections.last().is_some_and(|k| now >= t0 + k.at_ns) {
            let Some(k) = injections.pop() else { break };
            if let Some(slot) = slots.get_mut(k.agent) {
                faults.push(inject_kill(slot, k, rel_s(now)));
            }
        }

        for i in 0..n {
            // Reap, and see who died.
            let mut died = None;
            if let Some(c) = slots[i].child.as_mut()
                && let Ok(Some(status)) = c.try_wait()
            {
                slots[i].child = None;
                if status.success() || term_sent {
                    slots[i].finished = true;
                } else {
                    died = Some(format!("pid {} ended with {status}", slots[i].pid));
                }
            }
            // Stuck: alive, started long enough ago, but no packet for longer than its horizon.
            let window = (plan.horizons[i].max(plan.m) as i64 + 1) * period + 300_000_000;
            let running = now >= t0 && now < end && !term_sent;
            if died.is_none()
                && running
                && slots[i].child.is_some()
                && now - slots[i].started_ns > RESTART_LEAD_NS + 1_000_000_000
            {
                let last = slots[i]
                    .seen
                    .map_or(slots[i].started_ns.max(t0) - t0, |s| s.sample_ns);
                if now - t0 - last > window {
                    if let Some(c) = slots[i].child.as_mut() {
                        let _ = c.kill();
                        let _ = c.wait();
                    }
                    slots[i].child = None;
                    faults.push(FaultEvent {
                        t_s: rel_s(now),
                        agent: i,
                        kind: "stuck",
                        detail: format!(
                            "pid {} alive but published nothing for {:.0} ms (horizon {} samples): killed",
                            slots[i].pid,
                            (now - t0 - last) as f64 / 1e6,
                            plan.horizons[i]
                        ),
                    });
                    died = Some("stuck".into());
                }
            }
            let Some(how) = died else { continue };
            if how != "stuck" {
                faults.push(FaultEvent {
                    t_s: rel_s(now),
                    agent: i,
                    kind: "died",
                    detail: how,
                });
            }
            if i == 0 {
                leader_lost_at.get_or_insert(now);
                slots[i].abandoned = true;
                faults.push(FaultEvent {
                    t_s: rel_s(now),
                    agent: 0,
                    kind: "leader_lost",
                    detail: format!(
                        "the leader is not restarted: followers coast on its predictions (up to {} samples) and then stop safely; the run ends",
                        plan.horizons[0]
                    ),
                });
            } else if ctx.opts.on_fault == FaultPolicy::Restart
                && slots[i].restarts < ctx.opts.max_restarts
                && !term_sent
            {
                slots[i].restart_at = Some(now + ctx.opts.restart_backoff_ns);
            } else {
                slots[i].abandoned = true;
                let why = if ctx.opts.on_fault == FaultPolicy::Abandon {
                    "executor.on_fault = \"abandon\"".to_string()
                } else {
                    format!(
                        "{} restarts used of {}",
                        slots[i].restarts, ctx.opts.max_restarts
                    )
                };
                faults.push(FaultEvent {
                    t_s: rel_s(now),
                    agent: i,
                    kind: "abandoned",
                    detail: format!(
                        "{why}: its followers coast on its last predictions, then stop safely"
                    ),
                });
            }
        }

        // Restarts on the sample grid, from the pose the robot reached.
        for i in 1..n {
            let Some(at) = slots[i].restart_at else {
                continue;
            };
            if now < at || term_sent {
                continue;
            }
            slots[i].restart_at = None;
            let offset = ctx.schedule.slots[i].offset_ns;
            let first = (now + RESTART_LEAD_NS - t0 - offset).max(0);
            let start_k = ((first + period - 1) / period) as u64;
            if start_k as i64 * period + offset >= scenario.duration_ns {
                continue;
            }
            let restore = slots[i].seen.map(|s| restore_pose(&s, plan));
            slots[i].incarnation += 1;
            slots[i].restarts += 1;
            spawn(ctx, i, &mut slots[i], &rows, start_k, restore)?;
            faults.push(FaultEvent {
                t_s: rel_s(now),
                agent: i,
                kind: "restarted",
                detail: format!(
                    "restart {} of {}: pid {} resumes at sample {start_k} (t = {:.3} s){}",
                    slots[i].restarts,
                    ctx.opts.max_restarts,
                    slots[i].pid,
                    Plan::seconds(start_k as i64 * period + offset),
                    slots[i].seen.map_or(String::new(), |s| format!(
                        ", from its pose at sample {}",
                        s.sample_index
                    ))
                ),
            });
        }

        if !ctx.opts.quiet && now >= next_table && now >= t0 {
            let snapshot = rows.lock().map(|r| r.clone()).unwrap_or_default();
            let alive: Vec<bool> = slots.iter().map(|s| s.child.is_some()).collect();
            print_live(&snapshot, &alive, rel_s(now), scenario, tty);
            next_table = now + if tty { 1_000_000_000 } else { 5_000_000_000 };
        }
        if let Some(b) = bridge.as_mut()
            && let Ok(Some(status)) = b.try_wait()
        {
            bridge_failure = Some(format!(
                "the bridge (pid {}) ended with {status} during the run",
                b.id()
            ));
            bridge = None;
        }
        let pending = slots
            .iter()
            .any(|s| s.child.is_some() || s.restart_at.is_some());
        if !pending {
            break;
        }
    }
    drop(monitors);

    let mut failures = Vec::new();
    failures.extend(bridge_failure);
    failures.extend(bridge.and_then(stop_bridge));
    let mut files = Vec::with_capacity(n);
    let mut records = Vec::with_capacity(n);
    for (i, slot) in slots.iter().enumerate() {
        let mut rec = AgentRecords::default();
        for out in &slot.outs {
            match read_agent_records(out) {
                Ok(r) => {
                    rec.samples.extend(r.samples);
                    rec.packets.extend(r.packets);
                    rec.ages.extend(r.ages);
                }
                Err(e) => failures.push(format!(
                    "agent {i}: records of {} unreadable: {e:#}",
                    out.display()
                )),
            }
        }
        records.push(rec);
        let info = slot
            .outs
            .last()
            .map(|o| crate::agent_process::log_paths(o)[3].clone());
        files.push(info.and_then(|p| read_agent_file(&p).ok()));
    }
    Ok(Launched {
        files,
        records,
        pids: slots.iter().map(|s| s.pid).collect(),
        restarts: slots.iter().map(|s| s.restarts).collect(),
        faults,
        interrupted,
        leader_lost: leader_lost_at.is_some(),
        failures,
    })
}

/// Sends SIGKILL to the agent of `slot` as `kill` asks, and says what it did. The death
/// itself is left to the supervisor's reaping, as for any other fault.
fn inject_kill(slot: &mut Slot, kill: InjectedKill, t_s: f64) -> FaultEvent {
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

/// Where the robot of a dead agent is when it restarts: it received its last input and
/// then stopped, so one period on from its last packet.
fn restore_pose(s: &Seen, plan: &Plan) -> (State, f64) {
    let x = match s.next {
        Some(next) => State::from_array(next),
        None => zoh_step(
            State::from_array(s.state),
            Input::from_array(s.input),
            plan.law.period_s,
            plan.law.l,
        ),
    };
    (x, s.input[1])
}

/// Starts this host's `phalanx bridge`, before its agents.
fn spawn_bridge(ctx: &Ctx<'_>, args: &[OsString]) -> anyhow::Result<Child> {
    Command::new(&ctx.exe)
        .arg("bridge")
        .args(args)
        .args(["--run-id", ctx.run_id, "--t0-ns", &ctx.t0.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .spawn()
        .context("starting the bridge")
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

fn print_live(rows: &[LiveRow], alive: &[bool], t_s: f64, scenario: &Scenario, tty: bool) {
    let mut out = std::io::stdout().lock();
    let total = Plan::seconds(scenario.duration_ns);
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
        scenario.name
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
