//! Faults of the launcher and of the shell (issue 14): a launcher killed with SIGKILL, a
//! hang-up, two runs into one directory, `phalanx clean` next to a live run, a closed
//! stdout. Each checks what a user relies on: no real-time process is left, no record is
//! lost, no two runs are mixed.

mod common;

use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{find_pid, leftovers_of, runs_root, summary, tmp_dir, wait_for_agent};

const PHALANX: &str = env!("CARGO_BIN_EXE_phalanx");

fn start_run(dir: &Path, duration_s: &str) -> Child {
    Command::new(PHALANX)
        .args(["run", "--quiet", "--duration", duration_s, "--out"])
        .arg(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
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

/// Whether any process of the run in `dir` (by its command line) still runs.
fn agents_running(dir: &Path) -> bool {
    find_pid(&format!("{}/agents/", dir.display())).is_some()
}

/// The id of the run whose launcher has pid `launcher`, from the runs root.
fn run_id_of(launcher: u32) -> String {
    let prefix = format!("r{launcher}_");
    std::fs::read_dir(runs_root())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .find(|r| r.starts_with(&prefix))
        .expect("the run's directory in the runs root")
}

#[test]
fn a_killed_launchers_agents_stop_write_their_records_and_report_rebuilds_the_run() {
    let _lock = common::process_lock();
    let dir = tmp_dir("launcher-killed");
    let run = start_run(&dir, "30");
    let launcher = run.id();
    agent_pids(&dir);
    let run_id = run_id_of(launcher);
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
    assert!(
        leftovers_of(launcher).is_empty(),
        "{:?}",
        leftovers_of(launcher)
    );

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
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_launcher_killed_while_its_agents_start_takes_them_along() {
    let _lock = common::process_lock();
    let dir = tmp_dir("launcher-killed-early");
    let run = start_run(&dir, "30");
    let launcher = run.id();
    // Kill it as soon as it has started every agent, before their first sample.
    let started = Instant::now();
    loop {
        let listed = std::fs::read_dir(runs_root())
            .unwrap()
            .flatten()
            .filter(|e| {
                e.file_name()
                    .to_string_lossy()
                    .starts_with(&format!("r{launcher}_"))
            })
            .filter_map(|e| std::fs::read_to_string(e.path().join("processes")).ok())
            .map(|t| t.lines().count())
            .next();
        if listed == Some(4) {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the agents never started"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    signal(launcher, libc::SIGKILL);
    let killed = Instant::now();
    let _ = run.wait_with_output();
    while agents_running(&dir) {
        assert!(
            killed.elapsed() < Duration::from_secs(5),
            "orphans still run after 5 s"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(
        leftovers_of(launcher).is_empty(),
        "{:?}",
        leftovers_of(launcher)
    );
    // Whatever they recorded (perhaps nothing) is reported, never a panic.
    let out = phalanx(&["report", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert_eq!(summary(&dir)["launcher_lost"], true);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sighup_stops_the_agents_writes_the_report_removes_the_files_and_exits_129() {
    let _lock = common::process_lock();
    let dir = tmp_dir("sighup");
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
    assert!(
        leftovers_of(launcher).is_empty(),
        "{:?}",
        leftovers_of(launcher)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_live_runs_directory_and_files_are_left_alone_until_clean_kill_stops_it() {
    let _lock = common::process_lock();
    let dir = tmp_dir("shared-out");
    let first = start_run(&dir, "60");
    let launcher = first.id();
    agent_pids(&dir);
    let run_id = run_id_of(launcher);

    // Private to its user: the runs root, the run's directory, its process list and the
    // directory's lock (which anyone who can read could hold and block every run here).
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&runs_root()), 0o700);
    assert_eq!(mode(&runs_root().join(&run_id)), 0o700);
    assert_eq!(mode(&runs_root().join(&run_id).join("processes")), 0o600);
    assert_eq!(mode(&dir.join(".phalanx-run")), 0o600);

    // A second run into the same directory is refused, naming the first and how to stop
    // that run alone.
    let out = phalanx(&[
        "run",
        "--quiet",
        "--duration",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains(&format!("run {run_id}"))
            && text(&out.stderr).contains(&format!("`phalanx clean --kill {run_id}`")),
        "{}",
        text(&out.stderr)
    );

    // So is a simulation, which writes the same files.
    let out = phalanx(&[
        "simulate",
        "--duration",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ]);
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
    assert!(
        leftovers_of(launcher).is_empty(),
        "{:?}",
        leftovers_of(launcher)
    );

    // The directory of a finished run is reused: its files go first.
    std::fs::write(dir.join("agents/agent-5.2.info"), "stale").unwrap();
    let (out, _) = common::run_to_end(&[
        "run",
        "--quiet",
        "--duration",
        "2",
        "--out",
        dir.to_str().unwrap(),
    ]);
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
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_into_a_closed_pipe_writes_its_files_and_exits_141() {
    use std::os::fd::FromRawFd;
    let _lock = common::process_lock();
    let dir = tmp_dir("closed-pipe");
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
    assert!(leftovers_of(launcher).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A pid no process has any more (a child that ran and was reaped): the "launcher" of the
/// late agents below, which is never their parent, so they see it dead from the start.
fn dead_pid() -> u32 {
    let mut child = Command::new("true").spawn().unwrap();
    child.wait().unwrap();
    child.id()
}

/// `phalanx agent` for agent `id` of run `run_id` whose launcher was `launcher`, as the
/// launcher starts it (SCHED_OTHER: priority 0), writing into `dir/agents`.
fn late_agent(dir: &Path, run_id: &str, id: usize, launcher: u32) -> Child {
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/triangle-chain-local.toml"
    );
    std::fs::create_dir_all(dir.join("agents")).unwrap();
    Command::new(PHALANX)
        .args(["agent", "--scenario", scenario, "--id", &id.to_string()])
        .args(["--run-id", run_id, "--t0-ns", "0", "--offset-ns", "0"])
        .args(["--core", "0", "--priority", "0", "--plant-clock", "ideal"])
        .args(["--launcher-pid", &launcher.to_string(), "--out"])
        .arg(dir.join(format!("agents/agent-{id}.0")))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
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
    let _lock = common::process_lock();
    let dir = tmp_dir("late-agent-removed");
    let launcher = dead_pid();
    let run_id = format!("r{launcher}_late");
    let root = made_run_dir(&run_id, launcher);
    // The last process of the run holds the run exclusively while it removes it; the
    // agent starting meanwhile waits for its share.
    let last = std::fs::File::open(&root).unwrap();
    flock(&last, libc::LOCK_EX);
    let agent = late_agent(&dir, &run_id, 2, launcher);
    wait_until_blocked_on_a_lock(agent.id());
    std::fs::remove_dir_all(&root).unwrap();
    drop(last);
    left_without_starting(agent, &dir, 2, "the last process of the run left");
    assert!(
        leftovers_of(launcher).is_empty(),
        "the late agent created files of a removed run: {:?}",
        leftovers_of(launcher)
    );

    // Started after the removal: the same.
    let agent = late_agent(&dir, &run_id, 1, launcher);
    left_without_starting(agent, &dir, 1, "the last process of the run left");
    assert!(
        leftovers_of(launcher).is_empty(),
        "{:?}",
        leftovers_of(launcher)
    );

    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_agent_that_starts_after_its_launcher_died_leaves_and_the_last_one_removes_the_run() {
    let _lock = common::process_lock();
    let dir = tmp_dir("late-agent-last");
    let launcher = dead_pid();
    let run_id = format!("r{launcher}_last");
    let root = made_run_dir(&run_id, launcher);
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
    assert!(
        leftovers_of(launcher).is_empty(),
        "{:?}",
        leftovers_of(launcher)
    );
    let _ = std::fs::remove_file(&shm);
    let _ = std::fs::remove_dir_all(&root);
    let _ = std::fs::remove_dir_all(&dir);
}
