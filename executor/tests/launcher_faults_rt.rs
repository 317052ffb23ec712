//! Faults of the launcher and of the shell (issue 14): a launcher killed with SIGKILL, a
//! hang-up, two runs into one directory, `phalanx clean` next to a live run, a closed
//! stdout. Each checks what a user relies on: no real-time process is left, no record is
//! lost, no two runs are mixed.

mod common;

use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{
    agents_running, assert_no_leftovers, find_pid, leftovers_of, locked_dir, runs_root, summary,
    tmp_dir, wait_for_agent,
};
use phalanx_tests::process::cli;

const PHALANX: &str = env!("CARGO_BIN_EXE_phalanx");

fn start_run(dir: &Path, duration_s: &str) -> Child {
    let out = dir.to_str().unwrap();
    common::spawn_phalanx(["run", "--quiet", "--duration", duration_s, "--out", out])
}

fn phalanx(args: &[&str]) -> Output {
    Command::new(PHALANX)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

fn signal(pid: u32, sig: i32) {
    // SAFETY: signalling a process this test started.
    unsafe { libc::kill(pid as i32, sig) };
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Pids of the agent processes (first incarnations) of the run in `dir`, once each has
/// taken some samples.
fn agent_pids(dir: &Path) -> Vec<i32> {
    (0..3).map(|i| wait_for_agent(dir, i, 20)).collect()
}

/// A run of `duration_s` into `dir` once its agents are up: it, its launcher's pid and its
/// run id.
fn live_run(dir: &Path, duration_s: &str) -> (Child, u32, String) {
    let run = start_run(dir, duration_s);
    let launcher = run.id();
    agent_pids(dir);
    (run, launcher, run_id_of(launcher))
}

/// The id of the run whose launcher has pid `launcher`, from the runs root.
fn run_id_of(launcher: u32) -> String {
    listed_processes(launcher)
        .map(|(run_id, _)| run_id)
        .expect("the run's directory in the runs root")
}

/// The run of launcher `launcher` and how many processes its process list names, once its
/// directory in the runs root exists (which the runs root itself may not yet).
fn listed_processes(launcher: u32) -> Option<(String, usize)> {
    let prefix = format!("r{launcher}_");
    std::fs::read_dir(runs_root())
        .ok()?
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .find(|r| r.starts_with(&prefix))
        .map(|run_id| {
            let list = std::fs::read_to_string(runs_root().join(&run_id).join("processes"));
            let listed = list.map_or(0, |t| t.lines().count());
            (run_id, listed)
        })
}

/// Reads a child's stderr to its end in a thread of its own: the orphans of a killed
/// launcher inherited it, so it ends only when the last of them exits.
fn stderr_of(child: &mut Child) -> std::thread::JoinHandle<String> {
    let mut stderr = child.stderr.take().expect("stderr is piped");
    std::thread::spawn(move || {
        let mut text = String::new();
        let _ = std::io::Read::read_to_string(&mut stderr, &mut text);
        text
    })
}

/// Waits for `child` to end, at most `bound` after `since`; past it, kills `child` and the
/// agents of the run in `dir` (so that a failing test does not hang) and fails.
fn wait_bounded(
    child: &mut Child,
    dir: &Path,
    since: Instant,
    bound: Duration,
) -> std::process::ExitStatus {
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if since.elapsed() > bound {
            let _ = child.kill();
            while let Some(pid) = find_pid(&format!("{}/agents/", dir.display())) {
                signal(pid as u32, libc::SIGKILL);
                std::thread::sleep(Duration::from_millis(20));
            }
            panic!("{} did not end within {bound:?}", child.id());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Waits until no agent of the run in `dir` runs, at most `bound` after `since`.
fn wait_until_agents_gone(dir: &Path, since: Instant, bound: Duration) {
    while agents_running(dir) {
        assert!(
            since.elapsed() < bound,
            "agents of {} still run after {bound:?}",
            dir.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Per agent that saw its launcher's death signal, how long it took to notice (ms), from
/// the `launcher_lost` events of the rebuilt `summary.json` (the agents' own measure).
fn notice_delays_ms(s: &serde_json::Value) -> Vec<f64> {
    s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["kind"] == "launcher_lost")
        .filter_map(|f| {
            let detail = f["detail"].as_str().unwrap();
            let after = detail.split("noticed ").nth(1)?;
            after
                .split(" ms after its death signal")
                .next()?
                .parse()
                .ok()
        })
        .collect()
}

/// Far below the 410-780 ms agents took before they watched their launcher while they
/// waited for their first release, and generous for a loaded 2-core box: the default
/// scenario's period is 20 ms, the watch's own check every 50 ms.
const NOTICE_BOUND_MS: f64 = 200.0;

#[test]
fn a_killed_launchers_agents_stop_write_their_records_and_report_rebuilds_the_run() {
    let dir = locked_dir("launcher-killed");
    let (run, launcher, run_id) = live_run(&dir, "30");
    signal(launcher, libc::SIGKILL);
    let killed = Instant::now();
    // The orphans inherited the launcher's stderr: it ends when the last of them exits.
    let stderr = text(&run.wait_with_output().unwrap().stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    // iceoryx2 says nothing unless something is wrong (no "No config file was loaded").
    assert!(
        !stderr.contains("iceoryx2") && !stderr.contains("config file"),
        "{stderr}"
    );
    assert_eq!(stderr.matches("the launcher (pid").count(), 3, "{stderr}");
    while agents_running(&dir) {
        assert!(
            killed.elapsed() < Duration::from_secs(5),
            "agents still run 5 s after their launcher was killed"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    eprintln!(
        "launcher killed: every agent gone after {:.0} ms",
        killed.elapsed().as_secs_f64() * 1e3
    );
    assert!(!dir.join("summary.json").exists());
    // The last agent out removed the run's shared memory and iceoryx2 files.
    assert_no_leftovers(launcher, "");

    // Nothing replaces the dead run's records without a word: a run (or a simulation)
    // into its directory is refused, naming them and how to report them; they stay.
    for command in ["run", "simulate"] {
        let out = phalanx(&[command, "--duration", "1", "--out", dir.to_str().unwrap()]);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{command}: {err}");
        assert!(
            err.contains(&format!("the records of run {run_id}"))
                && err.contains("phalanx report")
                && err.contains("--overwrite"),
            "{command}: {err}"
        );
    }
    assert!(dir.join("agents").join("agent-0.0.samples").exists());
    assert!(!dir.join("summary.json").exists());

    // The report is rebuilt from the agents' logs, marked incomplete.
    let out = phalanx(&["report", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("launcher of this run died"));
    let s = summary(&dir);
    assert_eq!(s["complete"], false);
    assert_eq!(s["interrupted"], false);
    assert_eq!(s["launcher_lost"], true);
    assert!(
        s["last_sample_s"].as_f64().unwrap() > 0.0,
        "{}",
        s["last_sample_s"]
    );
    let lost: Vec<&serde_json::Value> = s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["kind"] == "launcher_lost")
        .collect();
    assert_eq!(
        lost.len(),
        3,
        "every agent says it saw its launcher die: {lost:?}"
    );
    for f in lost {
        let detail = f["detail"].as_str().unwrap();
        assert!(detail.contains(&format!("pid {launcher}")), "{detail}");
    }
    for a in s["agents"].as_array().unwrap() {
        assert!(a["samples"].as_u64().unwrap() >= 20, "records lost: {a}");
    }
    assert!(dir.join("report.html").exists());

    // The next run starts cleanly, into the same directory too.
    let (out, _) = common::run_to_end(&["run", "--duration", "2", "--out", dir.to_str().unwrap()]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains(&run_id), "{stderr}");
    assert_eq!(summary(&dir)["complete"], true);
}

/// Starts a 30 s run into a fresh directory `tag`, kills its launcher with SIGKILL as soon
/// as `ready(dir, launcher pid)`, and checks that its agents are gone within 5 s, that no
/// file of the run is left and that `phalanx report` rebuilds it. Returns what the
/// agents said on stderr and the rebuilt `summary.json`.
fn kill_the_launcher_when(
    tag: &str,
    ready: impl Fn(&Path, u32) -> bool,
) -> (String, serde_json::Value) {
    let dir = tmp_dir(tag);
    let mut run = start_run(&dir, "30");
    let launcher = run.id();
    let stderr = stderr_of(&mut run);
    let started = Instant::now();
    while !ready(&dir, launcher) {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the agents never got there"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    signal(launcher, libc::SIGKILL);
    let killed = Instant::now();
    let _ = run.wait();
    wait_until_agents_gone(&dir, killed, Duration::from_secs(5));
    let stderr = stderr.join().unwrap();
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!stderr.contains("different builds"), "{stderr}");
    assert_no_leftovers(launcher, &stderr);
    // Whatever they recorded (perhaps nothing) is reported, never a panic.
    let out = phalanx(&["report", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let s = summary(&dir);
    assert_eq!(s["launcher_lost"], true);
    for ms in notice_delays_ms(&s) {
        assert!(
            ms < NOTICE_BOUND_MS,
            "an agent noticed after {ms} ms: {stderr}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    (stderr, s)
}

#[test]
fn a_launcher_killed_while_its_agents_start_takes_them_along() {
    let _lock = common::process_lock();
    // As soon as it has started every agent, before their first sample.
    kill_the_launcher_when("launcher-killed-early", |_, launcher| {
        listed_processes(launcher).is_some_and(|(_, listed)| listed == 4)
    });
}

#[test]
fn a_launcher_killed_while_its_agents_wait_for_their_first_release_takes_them_along_at_once() {
    let _lock = common::process_lock();
    // Every agent has set up (its sample log exists); t0 is 0.8 s after the launch.
    let (stderr, s) = kill_the_launcher_when("launcher-killed-before-t0", |dir, _| {
        (0..3).all(|i| {
            dir.join(format!("agents/agent-{i}.0.samples.ring"))
                .exists()
        })
    });
    assert_eq!(stderr.matches("the launcher (pid").count(), 3, "{stderr}");
    let delays = notice_delays_ms(&s);
    eprintln!("agents noticed their launcher's death after {delays:?} ms");
    assert!(
        !delays.is_empty(),
        "no agent saw the death signal: {stderr}"
    );
}

/// Whether process `pid` handles signal `sig` (its bit in `SigCgt` of /proc/PID/status).
fn catches(pid: u32, sig: i32) -> bool {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("SigCgt:"))
        .and_then(|mask| u64::from_str_radix(mask.trim(), 16).ok())
        .is_some_and(|mask| mask & (1 << (sig - 1)) != 0)
}

#[test]
fn a_stop_signal_from_the_first_instant_of_a_run_ends_it_with_130_and_one_line_leaving_nothing() {
    let _lock = common::process_lock();
    let mut before_launch = 0;
    // From the instant its handlers are installed through planning, the baseline and the
    // agents' start-up; each signal alike.
    let stops = [
        (0, libc::SIGTERM),
        (50, libc::SIGINT),
        (200, libc::SIGTERM),
        (400, libc::SIGHUP),
        (700, libc::SIGTERM),
        (1000, libc::SIGINT),
        (1400, libc::SIGTERM),
        (2000, libc::SIGTERM),
    ];
    for (delay_ms, sig) in stops {
        let dir = tmp_dir(&format!("stopped-starting-{delay_ms}"));
        let _ = std::fs::remove_dir(&dir);
        let mut run = start_run(&dir, "30");
        let launcher = run.id();
        let stderr = stderr_of(&mut run);
        let started = Instant::now();
        while !catches(launcher, sig) {
            assert!(started.elapsed() < Duration::from_secs(30), "no handler");
            std::thread::sleep(Duration::from_micros(200));
        }
        std::thread::sleep(Duration::from_millis(delay_ms));
        signal(launcher, sig);
        let stopped = Instant::now();
        let status = wait_bounded(&mut run, &dir, stopped, Duration::from_secs(30));
        wait_until_agents_gone(&dir, stopped, Duration::from_secs(10));
        let stderr = stderr.join().unwrap();
        let case = format!("signal {sig} {delay_ms} ms after the handlers: {stderr}");
        eprintln!("{case}");
        let want = if sig == libc::SIGHUP { 129 } else { 130 };
        assert_eq!(status.code(), Some(want), "{case}");
        assert!(!stderr.contains("panicked"), "{case}");
        assert_eq!(stderr.matches("interrupted by SIG").count(), 1, "{case}");
        assert_no_leftovers(launcher, &case);
        if dir.join("summary.json").exists() {
            // Stopped once its agents started: they stopped, and the report says so.
            assert_eq!(summary(&dir)["interrupted"], true, "{case}");
        } else {
            // Stopped before: nothing of the run is left in its directory.
            before_launch += 1;
            assert!(
                !dir.exists(),
                "{:?}: {case}",
                std::fs::read_dir(&dir).map(|d| d.count())
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
    assert!(before_launch > 0, "no stop came before the launch");
}

#[test]
fn sighup_stops_the_agents_writes_the_report_removes_the_files_and_exits_129() {
    let dir = locked_dir("sighup");
    let run = start_run(&dir, "60");
    let launcher = run.id();
    let pids = agent_pids(&dir);
    signal(launcher, libc::SIGHUP);
    let out = run.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(129), "{}", text(&out.stderr));
    let s = summary(&dir);
    assert_eq!(s["interrupted"], true);
    assert_eq!(s["complete"], false);
    assert!(s["stopped_at_s"].as_f64().unwrap() > 0.0);
    for pid in pids {
        // SAFETY: signal 0 only asks whether the process exists.
        assert!(
            unsafe { libc::kill(pid, 0) } != 0,
            "agent {pid} outlived SIGHUP"
        );
    }
    assert!(dir.join("report.html").exists());
    assert_no_leftovers(launcher, "");
}

#[test]
fn a_live_runs_directory_and_files_are_left_alone_until_clean_kill_stops_it() {
    let dir = locked_dir("shared-out");
    let (first, launcher, run_id) = live_run(&dir, "60");

    // Private to its user: the runs root, the run's directory, its process list and the
    // directory's lock (which anyone who can read could hold and block every run here).
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&runs_root()), 0o700);
    assert_eq!(mode(&runs_root().join(&run_id)), 0o700);
    assert_eq!(mode(&runs_root().join(&run_id).join("processes")), 0o600);
    assert_eq!(mode(&dir.join(".phalanx-run")), 0o600);

    // A second run into the same directory is refused, naming the first and how to stop
    // that run alone.
    let again = [
        "run",
        "--quiet",
        "--duration",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ];
    let out = phalanx(&again);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains(&format!("run {run_id}"))
            && text(&out.stderr).contains(&format!("`phalanx clean --kill {run_id}`")),
        "{}",
        text(&out.stderr)
    );

    // So is a simulation, which writes the same files.
    let out = phalanx(&cli("simulate --duration 2 --out {}", &[&dir]));
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains(&format!("run {run_id}")));

    // `clean` leaves the live run alone and says which processes it found.
    let out = phalanx(&["clean"]);
    let said = text(&out.stdout);
    assert!(out.status.success());
    assert!(
        said.contains(&run_id) && said.contains(&format!("launcher (pid {launcher})")),
        "{said}"
    );
    assert!(said.contains("agent-1.0 (pid"), "{said}");
    assert!(
        said.contains(&format!("`phalanx clean --kill {run_id}` stops it")),
        "{said}"
    );
    assert!(runs_root().join(&run_id).exists());

    // `clean --kill RUN` stops it: the launcher still writes its report.
    let out = phalanx(&["clean", "--kill", &run_id]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains(&format!("SIGTERM to launcher (pid {launcher})")));
    let done = first.wait_with_output().unwrap();
    assert_eq!(done.status.code(), Some(130), "{}", text(&done.stderr));
    assert!(!agents_running(&dir));
    assert_eq!(summary(&dir)["interrupted"], true);
    let out = phalanx(&["clean"]);
    assert!(out.status.success());
    assert_no_leftovers(launcher, "");

    // The directory of a finished run is reused: its files go first.
    std::fs::write(dir.join("agents/agent-5.2.info"), "stale").unwrap();
    let (out, _) = common::run_to_end(&again);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(
        !dir.join("agents/agent-5.2.info").exists(),
        "a stale agent file stayed"
    );
    let s = summary(&dir);
    assert_eq!(
        (s["complete"].clone(), s["interrupted"].clone()),
        (true.into(), false.into())
    );
}

#[test]
fn a_run_into_a_closed_pipe_writes_its_files_and_exits_141() {
    use std::os::fd::FromRawFd;
    let dir = locked_dir("closed-pipe");
    let mut fds = [0; 2];
    // SAFETY: pipe fills two fds; the read end is closed, the write end becomes stdout.
    let stdout = unsafe {
        assert_eq!(libc::pipe(fds.as_mut_ptr()), 0);
        libc::close(fds[0]);
        Stdio::from(std::os::fd::OwnedFd::from_raw_fd(fds[1]))
    };
    let child = Command::new(PHALANX)
        .args(["run", "--duration", "2", "--out", dir.to_str().unwrap()])
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let launcher = child.id();
    let out = child.wait_with_output().unwrap();
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(141), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(summary(&dir)["complete"], true);
    assert!(dir.join("report.html").exists());
    assert_no_leftovers(launcher, "");
}

/// A pid no process has any more (a child that ran and was reaped): the "launcher" of the
/// late agents below, which is never their parent, so they see it dead from the start.
fn dead_pid() -> u32 {
    let mut child = Command::new("true").spawn().unwrap();
    child.wait().unwrap();
    child.id()
}

/// The arguments of `phalanx agent` for agent `id` of run `run_id`, as the launcher starts
/// it (SCHED_OTHER: priority 0), writing into `dir/agents`; without `--launcher-pid`.
fn agent_args(dir: &Path, run_id: &str, id: usize) -> Vec<String> {
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/triangle-chain-local.toml"
    );
    std::fs::create_dir_all(dir.join("agents")).unwrap();
    let out = dir.join(format!("agents/agent-{id}.0"));
    [
        "agent",
        "--scenario",
        scenario,
        "--id",
        &id.to_string(),
        "--run-id",
        run_id,
        "--t0-ns",
        "0",
        "--offset-ns",
        "0",
        "--core",
        "0",
        "--priority",
        "0",
        "--plant-clock",
        "ideal",
        "--out",
        out.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec()
}

/// `phalanx agent` for agent `id` of run `run_id` whose launcher was `launcher`.
fn late_agent(dir: &Path, run_id: &str, id: usize, launcher: u32) -> Child {
    Command::new(PHALANX)
        .args(agent_args(dir, run_id, id))
        .args(["--launcher-pid", &launcher.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The directory of run `r<pid>_<tag>` of a dead launcher ([`dead_pid`]), as the launcher
/// made it: the launcher's pid, the run id and the directory.
fn dead_run(tag: &str) -> (u32, String, std::path::PathBuf) {
    let launcher = dead_pid();
    let run_id = format!("r{launcher}_{tag}");
    let root = made_run_dir(&run_id, launcher);
    (launcher, run_id, root)
}

/// The directory of run `run_id` as its launcher makes it, before it starts an agent.
fn made_run_dir(run_id: &str, launcher: u32) -> std::path::PathBuf {
    let root = runs_root().join(run_id);
    std::fs::create_dir_all(&root).unwrap();
    std::fs::write(root.join("processes"), format!("launcher {launcher} 1\n")).unwrap();
    root
}

fn flock(f: &std::fs::File, op: i32) {
    use std::os::fd::AsRawFd;
    // SAFETY: flock on a file this test opened.
    assert_eq!(unsafe { libc::flock(f.as_raw_fd(), op) }, 0);
}

/// Waits until process `pid` waits for a lock (a `->` line of /proc/locks).
fn wait_until_blocked_on_a_lock(pid: u32) {
    let started = Instant::now();
    loop {
        let locks = std::fs::read_to_string("/proc/locks").unwrap();
        let waits = locks.lines().any(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            f.get(1) == Some(&"->") && f.get(5) == Some(&pid.to_string().as_str())
        });
        if waits {
            return;
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the agent never waited for the run's lock: {locks}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Checks an unstarted agent's exit: code 0, what it says, and the (empty) records it left
/// for `phalanx report`.
fn left_without_starting(agent: Child, dir: &Path, id: usize, says: &str) {
    let out = agent.wait_with_output().unwrap();
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(
        stderr.contains(says) && !stderr.contains("panicked"),
        "{stderr}"
    );
    for ext in ["samples", "info"] {
        let f = dir.join(format!("agents/agent-{id}.0.{ext}"));
        assert!(f.exists(), "{} missing: {stderr}", f.display());
    }
}

#[test]
fn an_agent_that_starts_while_the_last_one_out_removes_the_run_creates_nothing() {
    let dir = locked_dir("late-agent-removed");
    let (launcher, run_id, root) = dead_run("late");
    // The last process of the run holds the run exclusively while it removes it; the
    // agent starting meanwhile waits for its share.
    let last = std::fs::File::open(&root).unwrap();
    flock(&last, libc::LOCK_EX);
    let agent = late_agent(&dir, &run_id, 2, launcher);
    wait_until_blocked_on_a_lock(agent.id());
    std::fs::remove_dir_all(&root).unwrap();
    drop(last);
    left_without_starting(agent, &dir, 2, "the last process of the run left");
    assert_no_leftovers(launcher, "the late agent created files of a removed run");

    // Started after the removal: the same.
    let agent = late_agent(&dir, &run_id, 1, launcher);
    left_without_starting(agent, &dir, 1, "the last process of the run left");
    assert_no_leftovers(launcher, "");
}

#[test]
fn an_agent_that_starts_after_its_launcher_died_leaves_and_the_last_one_removes_the_run() {
    let dir = locked_dir("late-agent-last");
    let (launcher, run_id, root) = dead_run("last");
    // What a launcher killed in the middle of creating its node leaves.
    let shm = format!("/dev/shm/phx_{run_id}_iox2_stale_node");
    std::fs::write(&shm, b"").unwrap();
    std::fs::write(root.join("stale_node"), b"").unwrap();
    // Another process of the run still holds its share: the agent leaves it all alone.
    let other = std::fs::File::open(&root).unwrap();
    flock(&other, libc::LOCK_SH);
    let agent = late_agent(&dir, &run_id, 0, launcher);
    left_without_starting(agent, &dir, 0, "died before it started");
    // It created no node: what is left is what was there.
    let mut left = leftovers_of(launcher);
    left.sort();
    assert_eq!(
        left,
        [format!("phx_{run_id}_iox2_stale_node"), run_id.clone()]
    );
    assert!(root.join("processes").exists());
    // Once that process has left, the next one out removes everything.
    drop(other);
    let agent = late_agent(&dir, &run_id, 1, launcher);
    left_without_starting(agent, &dir, 1, "removed its files");
    assert_no_leftovers(launcher, "");
    let _ = std::fs::remove_file(&shm);
    let _ = std::fs::remove_dir_all(&root);
}

/// A shell standing in for the launcher of agent `id` of run `run_id`: it starts the agent
/// (whose parent it is) and waits; killing it is killing the launcher.
fn agent_under_a_shell_launcher(dir: &Path, run_id: &str, id: usize) -> Child {
    Command::new("sh")
        .args(["-c", r#""$@" --launcher-pid $$ & wait"#, "sh", PHALANX])
        .args(agent_args(dir, run_id, id))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Makes the node counter of run `run_id` what a process killed between creating it and
/// sizing it leaves: empty and write-only. iceoryx2 (as root) waits for it to be
/// initialised forever: every node of the run hangs in its creation.
fn half_made_node_counter(run_id: &str) {
    use std::os::unix::fs::PermissionsExt;
    let domain = channels::Domain::new(run_id).unwrap();
    drop(domain.node("probe").unwrap());
    let counter = domain
        .shm_files()
        .into_iter()
        .find(|p| p.to_string_lossy().ends_with("global_mgmt"))
        .expect("the node counter a node leaves");
    std::fs::File::create(&counter).unwrap();
    std::fs::set_permissions(&counter, std::fs::Permissions::from_mode(0o200)).unwrap();
}

/// Waits until the agent the shell `launcher` started holds its share in the run (a
/// shared flock in /proc/locks) and has had time to hang in its node's creation; returns
/// its pid.
fn wait_until_setting_up(launcher: u32) -> u32 {
    let started = Instant::now();
    loop {
        let children = format!("/proc/{launcher}/task/{launcher}/children");
        let agent = std::fs::read_to_string(children).unwrap_or_default();
        if let Ok(pid) = agent.trim().parse::<u32>() {
            let locks = std::fs::read_to_string("/proc/locks").unwrap();
            let shares = locks.lines().any(|l| {
                let f: Vec<&str> = l.split_whitespace().collect();
                f.get(3) == Some(&"READ") && f.get(4) == Some(&pid.to_string().as_str())
            });
            if shares {
                std::thread::sleep(Duration::from_millis(300));
                return pid;
            }
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the agent of {launcher} never took its share"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn an_agent_stuck_in_its_set_up_leaves_on_a_stop_signal_or_its_launchers_death() {
    let dir = locked_dir("stuck-set-up");
    // Run ids `r<this test's pid>_...`: leftovers_of(this pid) sees their files.
    let me = std::process::id();

    // SIGTERM to an agent stuck in its set-up, its launcher alive: it stops, says why and
    // leaves the run (whose launcher cleans up) as it was.
    let run_id = format!("r{me}_stuck_term");
    made_run_dir(&run_id, me);
    half_made_node_counter(&run_id);
    let mut launcher = agent_under_a_shell_launcher(&dir, &run_id, 0);
    let stderr = stderr_of(&mut launcher);
    let agent = wait_until_setting_up(launcher.id());
    signal(agent, libc::SIGTERM);
    let stopped = Instant::now();
    wait_bounded(&mut launcher, &dir, stopped, Duration::from_secs(5));
    let said = stderr.join().unwrap();
    assert!(
        said.contains("agent 0: stopped by SIGTERM while it was setting up"),
        "{said}"
    );
    assert!(dir.join("agents/agent-0.0.info").exists(), "{said}");
    channels::domain::remove_run_files(
        &channels::domain::prefix_for(&run_id),
        &runs_root().join(&run_id),
    )
    .unwrap();

    // Its launcher killed: it leaves, says so, and as the last process of the run removes
    // everything, the half-made counter too.
    let run_id = format!("r{me}_stuck_kill");
    made_run_dir(&run_id, me);
    half_made_node_counter(&run_id);
    let mut launcher = agent_under_a_shell_launcher(&dir, &run_id, 1);
    let stderr = stderr_of(&mut launcher);
    wait_until_setting_up(launcher.id());
    signal(launcher.id(), libc::SIGKILL);
    let killed = Instant::now();
    let _ = launcher.wait();
    while agents_running(&dir) && killed.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(5));
    }
    if let Some(pid) = find_pid(&format!("{}/agents/", dir.display())) {
        signal(pid as u32, libc::SIGKILL);
        panic!("agent 1 still sets up 5 s after its launcher died");
    }
    let said = stderr.join().unwrap();
    assert!(
        said.contains(&format!(
            "agent 1: its launcher (pid {}) died while it was setting up",
            launcher.id()
        )),
        "{said}"
    );
    assert!(
        said.contains("removed its files") && !said.contains("panicked"),
        "{said}"
    );
    assert!(dir.join("agents/agent-1.0.info").exists(), "{said}");
    assert_no_leftovers(me, "");
}
