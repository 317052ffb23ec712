//! Faults with real processes (issue 7): a follower killed and restarted, the leader
//! killed, a stuck agent, a killed run's leftovers. Each test waits for its outcome (no
//! timing assertions) and checks what a user relies on: the fault is seen and handled,
//! the report is complete, nothing is left behind.

mod common;

use std::path::Path;
use std::process::{Child, Command};
use std::time::Duration;

use common::{agents_running, find_pid, locked_dir, runs_root, summary, tmp_dir, wait_for_agent};

fn start_run(dir: &Path, extra: &[&str]) -> Child {
    common::spawn_phalanx([&["run", "--quiet", "--out", dir.to_str().unwrap()], extra].concat())
}

fn signal(pid: i32, sig: i32) {
    // SAFETY: signalling an agent process this test's run started.
    unsafe { libc::kill(pid, sig) };
}

fn finish(child: Child) -> (Option<i32>, String) {
    let out = child.wait_with_output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// A run into `dir` (`extra`: its other arguments) in which agent `agent` gets `sig` once
/// 150 samples in: the run's exit code, its stderr and its summary.
fn hit_agent(
    dir: &Path,
    extra: &[&str],
    agent: usize,
    sig: i32,
) -> (Option<i32>, String, serde_json::Value) {
    let run = start_run(dir, extra);
    signal(wait_for_agent(dir, agent, 150), sig);
    let (code, stderr) = finish(run);
    (code, stderr, summary(dir))
}

/// The kinds of the faults of `agent` in the summary `s`.
fn fault_kinds(s: &serde_json::Value, agent: u64) -> Vec<&str> {
    common::event_kinds(&s["faults"], agent)
}

/// Asserts that agent `agent` of the summary `s` had a fault of kind `fault` and was then
/// restarted.
#[track_caller]
fn assert_restarted_after(s: &serde_json::Value, agent: u64, fault: &str) {
    let kinds = fault_kinds(s, agent);
    assert!(
        kinds.contains(&fault) && kinds.contains(&"restarted"),
        "{kinds:?}"
    );
}

fn no_agent_left(dir: &Path) {
    assert!(!agents_running(dir), "an agent process outlived its run");
}

/// Median formation error of `agent` over the last `span_s` seconds of trajectories.csv
/// (the median: a VM stall spikes a few samples without saying anything about the formation).
fn late_median_error(dir: &Path, agent: u32, span_s: f64) -> f64 {
    let text = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
    let rows: Vec<(f64, f64)> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[1].parse::<u32>().ok()? == agent).then_some(())?;
            let e = f[7].parse::<f64>().ok()?.hypot(f[8].parse::<f64>().ok()?);
            Some((f[0].parse().ok()?, e))
        })
        .collect();
    let end = rows.last().unwrap().0;
    let mut late: Vec<f64> = rows
        .iter()
        .filter(|r| r.0 > end - span_s)
        .map(|r| r.1)
        .collect();
    late.sort_by(f64::total_cmp);
    late[late.len() / 2]
}

#[test]
fn killed_follower_is_restarted_on_the_grid_and_regains_the_formation() {
    let dir = locked_dir("follower");
    let (code, stderr, s) = hit_agent(&dir, &["--duration", "12"], 1, libc::SIGKILL);
    assert_eq!(code, Some(0), "{stderr}");
    assert_restarted_after(&s, 1, "died");
    let a1 = &s["agents"][1];
    assert_eq!(a1["restarts"], 1);
    // Records of both incarnations are kept: the killed one's up to its death, then the
    // restarted one's from its first sample on the grid.
    assert!(a1["samples"].as_u64().unwrap() > 200, "{a1}");
    assert!(
        late_median_error(&dir, 1, 2.0) < 0.01,
        "agent 1 did not regain the formation"
    );
    assert!(dir.join("report.html").exists());
    no_agent_left(&dir);
}

#[test]
fn a_killed_leader_is_restarted_when_the_scenario_allows_it_and_the_run_goes_on() {
    let dir = locked_dir("leader-restart");
    // The embedded default ends with its `[executor]` table.
    let text = format!(
        "{}restart_leader = true\n",
        include_str!("../../agents/src/default_scenario.toml")
    );
    let file = dir.join("leader-restart.toml");
    std::fs::write(&file, text).unwrap();
    let out = dir.join("out");
    let (code, stderr, s) = hit_agent(
        &out,
        &[file.to_str().unwrap(), "--duration", "8"],
        0,
        libc::SIGKILL,
    );
    assert_eq!(code, Some(0), "{stderr}");
    let kinds = fault_kinds(&s, 0);
    assert!(
        kinds.contains(&"restarted") && !kinds.contains(&"leader_lost"),
        "{kinds:?}"
    );
    assert_eq!(s["agents"][0]["restarts"], 1);
    no_agent_left(&out);
}

#[test]
fn killed_leader_lets_followers_coast_then_stop_safely_and_ends_the_run() {
    let dir = locked_dir("leader");
    let (code, stderr, s) = hit_agent(&dir, &["--duration", "30"], 0, libc::SIGKILL);
    assert_eq!(code, Some(1), "the run says it failed: {stderr}");
    assert!(stderr.contains("leader (agent 0) was lost"), "{stderr}");
    assert!(fault_kinds(&s, 0).contains(&"leader_lost"));
    // A follower coasts at most the leader's horizon, as the fault line says ("up to H
    // samples"); the samples that stopped safely are counted apart.
    let horizon = s["agents"][0]["horizon"].as_u64().unwrap();
    assert!(
        stderr.contains(&format!("up to {horizon} samples")),
        "{stderr}"
    );
    for i in 1..3 {
        let a = &s["agents"][i];
        assert!(
            a["coasted_samples"].as_u64().unwrap() > 0,
            "agent {i} never coasted: {a}"
        );
        assert!(
            a["coasted_samples"].as_u64().unwrap() <= horizon,
            "agent {i} coasted more than the leader's horizon {horizon}: {a}"
        );
        assert!(
            a["safe_stop_samples"].as_u64().unwrap() > 0,
            "agent {i} never stopped safely: {a}"
        );
        // The run ended early, well before its 30 s.
        assert!(a["samples"].as_u64().unwrap() < 1000, "{a}");
    }
    // The timeline shows the leader's death on its track and, on each follower's, where
    // it started coasting and where it stopped safely.
    let (_, shape) = common::trace(&dir);
    for (agent, kind) in [
        (0, "died"),
        (0, "leader_lost"),
        (1, "coasting"),
        (2, "stopped safely"),
    ] {
        assert!(
            shape.instants.contains(&(agent, kind.to_string())),
            "no {kind} on agent {agent}'s track: {:?}",
            shape.instants
        );
    }
    let csv = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
    assert!(
        !csv.to_lowercase().contains("nan"),
        "NaN in trajectories.csv"
    );
    assert!(
        !std::fs::read_to_string(dir.join("summary.json"))
            .unwrap()
            .to_lowercase()
            .contains("nan")
    );
    // After a follower stops safely its input is zero.
    let lines: Vec<&str> = csv.lines().skip(1).collect();
    for line in lines.iter().rev().take(20) {
        let f: Vec<&str> = line.split(',').collect();
        if f[1] != "0" {
            assert_eq!(
                (f[5].parse::<f64>().unwrap(), f[6].parse::<f64>().unwrap()),
                (0.0, 0.0),
                "{line}"
            );
        }
    }
    assert!(dir.join("report.html").exists());
    no_agent_left(&dir);
}

#[test]
fn stuck_agent_is_detected_killed_and_restarted() {
    let dir = locked_dir("stuck");
    let (code, stderr, s) = hit_agent(&dir, &["--duration", "12"], 2, libc::SIGSTOP);
    assert_eq!(code, Some(0), "{stderr}");
    assert_restarted_after(&s, 2, "stuck");
    no_agent_left(&dir);
}

#[test]
fn a_killed_runs_leftovers_never_break_the_next_run_and_clean_removes_them() {
    let dir = locked_dir("stale");
    let run = start_run(&dir, &["--duration", "30"]);
    wait_for_agent(&dir, 1, 50);
    // Kill the launcher and every agent at once, as a crash would.
    let launcher = run.id() as i32;
    let agents: Vec<i32> = (0..3)
        .filter_map(|i| find_pid(&format!("{}/agents/agent-{i}.0", dir.display())))
        .collect();
    signal(launcher, libc::SIGKILL);
    for a in &agents {
        signal(*a, libc::SIGKILL);
    }
    let _ = finish(run);
    std::thread::sleep(Duration::from_millis(200));
    let stale: Vec<String> = std::fs::read_dir(runs_root())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|r| r.starts_with(&format!("r{launcher}_")))
        .collect();
    assert_eq!(stale.len(), 1, "the killed run left its directory");
    // The next run works.
    let next = tmp_dir("stale-next");
    let (code, stderr) = finish(start_run(&next, &["--duration", "2"]));
    assert_eq!(code, Some(0), "{stderr}");
    // And `phalanx clean` leaves nothing of the killed run (the next run cleaned it already,
    // so clean finds nothing more; either way the directory and its shm are gone).
    let out = Command::new(env!("CARGO_BIN_EXE_phalanx"))
        .arg("clean")
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(
        !runs_root().join(&stale[0]).exists(),
        "stale run directory still there"
    );
    let shm_left = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .any(|e| e.file_name().to_string_lossy().contains(&stale[0]));
    assert!(
        !shm_left,
        "shared memory of the killed run is still in /dev/shm"
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&next);
}

#[test]
fn an_abandoned_follower_is_named_marks_the_run_incomplete_and_fails_it() {
    let dir = locked_dir("abandoned");
    let run = start_run(
        &dir,
        &["--duration", "3", "--on-fault", "abandon", "--kill", "1@1"],
    );
    let out = run.wait_with_output().unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("agent 1 was abandoned at t = "), "{stderr}");
    let s = summary(&dir);
    assert_eq!(s["complete"], false, "{}", s["complete"]);
    assert_eq!(s["abandoned_agents"], serde_json::json!([1]));
    assert_eq!(s["agents"][1]["abandoned"], true);
    assert!(s["agents"][1]["abandoned_at_s"].as_f64().unwrap() >= 1.0);
    assert_eq!(s["agents"][2]["abandoned"], false);
    // The final table, on a run far shorter than the 5 s between status lines, shows
    // per agent its deadline misses, skipped releases, lateness p99 and its state.
    for column in ["misses", "skipped", "late p99 us", "state"] {
        assert!(stdout.contains(column), "no {column} column: {stdout}");
    }
    assert!(stdout.contains("abandoned 1."), "{stdout}");
    assert!(stdout.contains("deadline misses"), "{stdout}");
    no_agent_left(&dir);
}
