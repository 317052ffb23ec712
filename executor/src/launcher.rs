//! The launcher: starts one process per agent, supervises and reaps them, stops them at
//! the end or on SIGINT/SIGTERM, and collects their records.

use std::io::{BufRead, BufReader, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use agents::plan::Plan;
use agents::scenario::{PlantClock, Scenario};
use anyhow::Context;
use channels::Domain;

use crate::agent_process::PlantClockArg;
use crate::cmd::simulate::OverrideArgs;
use crate::records_io::{AgentFile, read_agent_file};
use crate::rt;
use crate::schedule::Schedule;

/// Where iceoryx2 roots of runs live; one directory per run id.
pub const RUNS_ROOT: &str = "/tmp/phx";

/// How the launcher runs a scenario.
#[derive(Clone, Debug)]
pub struct LaunchOptions {
    pub plant_clock: PlantClock,
    /// SCHED_FIFO priority for agents (0: SCHED_OTHER).
    pub priority: u32,
    /// Print no live table.
    pub quiet: bool,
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

/// What a launch produced.
pub struct Launched {
    /// Per agent, its records (None if it left none).
    pub files: Vec<Option<AgentFile>>,
    pub pids: Vec<u32>,
    /// SIGINT or SIGTERM stopped the run.
    pub interrupted: bool,
    /// Agents that ended abnormally, with how.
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

/// Removes the shared memory and files of earlier runs whose launcher is gone. Returns
/// the run ids removed.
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
        if pid.is_some_and(pid_alive) {
            continue;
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

/// Starts every agent of `scenario` as its own process per `schedule`, waits for the run
/// to end, and collects the records. `scenario_path` is the effective scenario file the
/// agents read; `work` is where they leave their records.
pub fn launch(
    scenario: &Scenario,
    scenario_path: &Path,
    overrides: &OverrideArgs,
    schedule: &Schedule,
    opts: &LaunchOptions,
    work: &Path,
) -> anyhow::Result<Launched> {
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
    let result = launch_in(
        scenario,
        scenario_path,
        overrides,
        schedule,
        opts,
        work,
        &run_id,
        &stop,
    );
    let _ = domain.remove_all();
    let _ = std::fs::remove_dir_all(domain.root_dir());
    result
}

#[allow(clippy::too_many_arguments)]
fn launch_in(
    scenario: &Scenario,
    scenario_path: &Path,
    overrides: &OverrideArgs,
    schedule: &Schedule,
    opts: &LaunchOptions,
    work: &Path,
    run_id: &str,
    stop: &Arc<AtomicBool>,
) -> anyhow::Result<Launched> {
    let n = scenario.plan.agents();
    let exe = std::env::current_exe().context("finding the phalanx executable")?;
    let t0 = rt::monotonic_ns() + 500_000_000 + 100_000_000 * n as i64;
    let rows = Arc::new(Mutex::new(vec![LiveRow::default(); n]));
    let mut children: Vec<Option<Child>> = Vec::with_capacity(n);
    let mut pids = Vec::with_capacity(n);
    let outs: Vec<PathBuf> = (0..n)
        .map(|i| work.join(format!("agent-{i}.bin")))
        .collect();
    for (i, slot) in schedule.slots.iter().enumerate() {
        let _ = std::fs::remove_file(&outs[i]);
        let mut cmd = Command::new(&exe);
        cmd.arg("agent")
            .arg("--scenario")
            .arg(scenario_path)
            .args(overrides.to_args())
            .args(["--id", &i.to_string(), "--run-id", run_id])
            .args([
                "--t0-ns",
                &t0.to_string(),
                "--offset-ns",
                &slot.offset_ns.to_string(),
            ])
            .args([
                "--core",
                &slot.core.to_string(),
                "--priority",
                &opts.priority.to_string(),
            ])
            .args(["--plant-clock", plant_arg(opts.plant_clock)])
            .arg("--out")
            .arg(&outs[i])
            .stdout(Stdio::piped())
            .stdin(Stdio::null());
        let mut child = cmd.spawn().with_context(|| format!("starting agent {i}"))?;
        pids.push(child.id());
        let stdout = child.stdout.take().expect("stdout is piped");
        let rows = Arc::clone(&rows);
        std::thread::spawn(move || read_status(stdout, &rows));
        children.push(Some(child));
    }

    let end = t0 + scenario.duration_ns;
    let mut interrupted = false;
    let mut failures = Vec::new();
    let mut exited = vec![false; n];
    let mut next_table = t0;
    let tty = std::io::stdout().is_terminal();
    let mut term_sent = false;
    let mut kill_at = i64::MAX;
    while exited.iter().any(|e| !e) {
        std::thread::sleep(Duration::from_millis(20));
        let now = rt::monotonic_ns();
        if stop.load(Ordering::Relaxed) && !interrupted {
            interrupted = true;
        }
        if (interrupted || now > end + 5_000_000_000) && !term_sent {
            for c in children.iter().flatten() {
                // SAFETY: a child we started and have not reaped yet.
                unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            }
            term_sent = true;
            kill_at = now + 3_000_000_000;
        }
        if now > kill_at {
            for c in children.iter_mut().flatten() {
                let _ = c.kill();
            }
        }
        for i in 0..n {
            if exited[i] {
                continue;
            }
            let Some(c) = children[i].as_mut() else {
                continue;
            };
            if let Ok(Some(status)) = c.try_wait() {
                exited[i] = true;
                if !status.success() && !(term_sent && status.code().is_none()) {
                    failures.push(format!("agent {i} (pid {}) ended with {status}", c.id()));
                }
                children[i] = None;
            }
        }
        if !opts.quiet && now >= next_table && now >= t0 {
            let snapshot = rows.lock().map(|r| r.clone()).unwrap_or_default();
            print_live(&snapshot, &exited, Plan::seconds(now - t0), scenario, tty);
            next_table = now + if tty { 1_000_000_000 } else { 5_000_000_000 };
        }
    }
    let files = outs
        .iter()
        .enumerate()
        .map(|(i, p)| match read_agent_file(p) {
            Ok(f) => Some(f),
            Err(e) => {
                failures.push(format!("agent {i} left no records: {e:#}"));
                None
            }
        })
        .collect();
    Ok(Launched {
        files,
        pids,
        interrupted,
        failures,
    })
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

fn print_live(rows: &[LiveRow], exited: &[bool], t_s: f64, scenario: &Scenario, tty: bool) {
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
        let alive = if exited[i] {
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
            alive,
            r.k,
            r.misses,
            us(r.lateness_p99_ns),
            us(r.age_max_ns),
            us(r.cpu_p99_ns)
        );
    }
    let _ = out.flush();
}
