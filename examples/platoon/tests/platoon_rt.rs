//! The platoon on real processes, through its own `platoon` binary: one process per
//! vehicle, the spacing errors settling (judged on the median, so that host stalls do not
//! decide it), the ideal plant clock reproducing the simulation, a killed follower
//! restarted. Takes `/tmp/phalanx-test.lock` like the executor's real-time tests.
//!
//! Ignored until the executor runs a model registered from outside it: today
//! `platoon run` and `platoon simulate` refuse the platoon with exit 2 ("does not support
//! model \"platoon\" yet"). `cargo nextest run -p platoon --run-ignored all` runs them.

use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

const PLATOON: &str = env!("CARGO_BIN_EXE_platoon");

/// Holds `/tmp/phalanx-test.lock`: one test with real-time processes at a time.
struct ProcessLock(#[allow(dead_code)] std::fs::File);

fn process_lock() -> ProcessLock {
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open("/tmp/phalanx-test.lock")
        .expect("open /tmp/phalanx-test.lock");
    // SAFETY: a valid open fd; the lock goes with the fd when the guard drops.
    assert_eq!(unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) }, 0);
    ProcessLock(f)
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("platoon-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn platoon(args: &[&str]) -> Output {
    let out =
        Command::new(PLATOON).args(args).stdin(Stdio::null()).output().expect("platoon starts");
    assert!(out.status.success(), "platoon {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

/// `trajectories.csv` of `dir`: per row, the named columns.
fn columns(dir: &Path, names: &[&str]) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(dir.join("trajectories.csv")).expect("trajectories.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at: Vec<usize> = names
        .iter()
        .map(|n| {
            header.iter().position(|h| h == n).unwrap_or_else(|| panic!("no {n} in {header:?}"))
        })
        .collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            at.iter().map(|&i| cells[i].parse().unwrap_or(f64::NAN)).collect()
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The median |e_i| over the followers' samples in `[from_s, to_s)`.
fn median_spacing_error(rows: &[Vec<f64>], from_s: f64, to_s: f64) -> f64 {
    let e =
        rows.iter().filter(|r| r[1] > 0.0 && (from_s..to_s).contains(&r[0]) && r[2].is_finite());
    median(e.map(|r| r[2].abs()).collect())
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
#[ignore = "needs the executor's generic run and simulate for a model registered from outside it"]
fn eight_vehicles_on_eight_processes_settle_and_write_the_full_report() {
    let _lock = process_lock();
    let dir = tmp_dir("run");
    platoon(&["run", "--duration", "6", "--quiet", "--out", dir.to_str().unwrap()]);
    for f in [
        "summary.json",
        "report.html",
        "trajectories.csv",
        "metrics.csv",
        "events.csv",
        "packets.csv",
    ] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    let agents = summary(&dir)["agents"].as_array().unwrap().clone();
    let mut pids: Vec<u64> = agents.iter().map(|a| a["pid"].as_u64().unwrap()).collect();
    pids.sort();
    pids.dedup();
    assert_eq!(pids.len(), 8, "one process per vehicle");
    let rows = columns(&dir, &["t_s", "agent", "spacing_error_m"]);
    let (transient, settled) =
        (median_spacing_error(&rows, 1.0, 3.0), median_spacing_error(&rows, 5.0, 6.0));
    eprintln!("median |e|: 1-3 s {transient:.4} m, 5-6 s {settled:.4} m");
    assert!(settled < 0.3 * transient, "{transient} m -> {settled} m");
}

#[test]
#[ignore = "needs the executor's generic run and simulate for a model registered from outside it"]
fn the_ideal_plant_clock_reproduces_the_simulation() {
    let _lock = process_lock();
    let (real, sim) = (tmp_dir("ideal-run"), tmp_dir("ideal-sim"));
    platoon(&[
        "run",
        "--duration",
        "2",
        "--quiet",
        "--plant-clock",
        "ideal",
        "--out",
        real.to_str().unwrap(),
    ]);
    platoon(&["simulate", "--duration", "2", "--out", sim.to_str().unwrap()]);
    let names = ["t_s", "agent", "input", "position"];
    let (a, b) = (columns(&real, &names), columns(&sim, &names));
    let key = |r: &Vec<f64>| ((r[1] as u64), (r[0] * 1e6).round() as i64);
    let sim_rows: std::collections::HashMap<_, _> = b.iter().map(|r| (key(r), r)).collect();
    let mut worst: f64 = 0.0;
    for r in &a {
        let s = sim_rows.get(&key(r)).expect("the same samples");
        worst = worst.max((r[2] - s[2]).abs()).max((r[3] - s[3]).abs());
    }
    assert!(a.len() == b.len() && worst < 1e-9, "{} vs {} rows, worst {worst}", a.len(), b.len());
}

#[test]
#[ignore = "needs the executor's generic run and simulate for a model registered from outside it"]
fn a_killed_follower_is_restarted_and_the_platoon_closes_up_again() {
    let _lock = process_lock();
    let dir = tmp_dir("kill");
    platoon(&[
        "run",
        "--duration",
        "8",
        "--quiet",
        "--kill",
        "3@2",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let faults = std::fs::read_to_string(dir.join("faults.json")).unwrap();
    assert!(faults.contains("restart"), "{faults}");
    let rows = columns(&dir, &["t_s", "agent", "spacing_error_m"]);
    let (after, end) =
        (median_spacing_error(&rows, 2.0, 4.0), median_spacing_error(&rows, 7.0, 8.0));
    eprintln!("median |e|: 2-4 s {after:.4} m, 7-8 s {end:.4} m");
    assert!(end < 0.05, "{after} m -> {end} m");
}
