//! The platoon on real processes, through its own `platoon` binary: one process per
//! vehicle, the spacing errors settling (judged on the median, so that host stalls do not
//! decide it), the ideal plant clock reproducing the simulation, a killed follower
//! restarted. Takes `/tmp/phalanx-test.lock` like the executor's real-time tests; the
//! binary's name ends in `_rt`, so nextest runs it in the `realtime` group.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

const PLATOON: &str = env!("CARGO_BIN_EXE_platoon");

use phalanx_tests::process::cli;
use phalanx_tests::process::process_lock;

fn tmp_dir(name: &str) -> PathBuf {
    phalanx_tests::process::tmp_dir("platoon-test", name)
}

/// The process lock and a fresh directory as [`tmp_dir`]'s, removed if the test passes.
fn locked_dir(name: &str) -> phalanx_tests::process::LockedDir {
    phalanx_tests::process::locked_tmp_dir("platoon-test", name)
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
fn eight_vehicles_on_eight_processes_settle_and_write_the_full_report() {
    let dir = locked_dir("run");
    platoon(&["run", "--duration", "12", "--quiet", "--out", dir.to_str().unwrap()]);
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
        (median_spacing_error(&rows, 1.0, 3.0), median_spacing_error(&rows, 11.0, 12.0));
    eprintln!("median |e|: 1-3 s {transient:.4} m, 11-12 s {settled:.4} m");
    assert!(settled < 0.3 * transient, "{transient} m -> {settled} m");
    // One time chart per float column of the record, the plots every model's run has
    // (schedule as run, packet delay, lateness percentiles, CPU per sample), then the
    // run's timing table.
    let page = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let floats =
        ["position", "speed", "acceleration", "input", "spacing_error_m", "reference_speed"];
    assert_eq!(page.matches("<svg").count(), floats.len() + 4);
    for id in ["schedule", "packet_delay", "lateness_percentiles", "cpu_by_kind"] {
        assert!(page.contains(&format!("id=\"plot-{id}\"")), "plot {id}");
    }
    for c in floats {
        assert!(page.contains(&format!("{c} (platoon)")), "no chart of {c}");
    }
    assert!(page.contains("<h2>On real processes</h2>"));
    // `platoon report` draws the same page again from the run's files.
    std::fs::remove_file(dir.join("report.html")).unwrap();
    platoon(&["report", dir.to_str().unwrap()]);
    assert!(std::fs::read_to_string(dir.join("report.html")).unwrap() == page);
}

#[test]
fn the_ideal_plant_clock_reproduces_the_simulation() {
    let _lock = process_lock();
    let (real, sim) = (tmp_dir("ideal-run"), tmp_dir("ideal-sim"));
    // The default, its injected delay and loss included: a packet is visible from its
    // stamp + its sender's publish allowance + its drawn delay, in the simulation and on
    // processes alike (agents::network's test `a_packet_is_due_at_its_stamp_...`), so
    // only a packet that came after the sample it was due at (a host stall, which the run
    // reports as `late_packets`) separates the two.
    let (real_s, sim_s) = (real.to_str().unwrap(), sim.to_str().unwrap());
    platoon(&["simulate", "--duration", "2", "--out", sim_s]);
    let names = ["t_s", "agent", "input", "position"];
    let b = columns(&sim, &names);
    // A host stall in the run's first half second leaves too short a window to compare
    // (and a start-up transient to amplify the older packet): run again, at most twice.
    let mut late_s = 0.0;
    for attempt in 1..=3 {
        let _ = std::fs::remove_dir_all(&real);
        platoon(&["run", "--duration", "2", "--plant-clock", "ideal", "--quiet", "--out", real_s]);
        late_s = first_late_s(&real);
        if late_s >= 0.5 {
            break;
        }
        eprintln!("attempt {attempt}: a packet came late, due at {late_s:.3} s");
    }
    let a = columns(&real, &names);
    let key = |r: &Vec<f64>| ((r[1] as u64), (r[0] * 1e6).round() as i64);
    let sim_rows: std::collections::HashMap<_, _> = b.iter().map(|r| (key(r), r)).collect();
    // From a late packet on, the vehicle that used it extrapolated under an older plan
    // for a sample: the runs then agree to that plan's change, not to rounding.
    let (mut exact, mut after): (f64, f64) = (0.0, 0.0);
    for r in &a {
        let s = sim_rows.get(&key(r)).expect("the same samples");
        let d = (r[2] - s[2]).abs().max((r[3] - s[3]).abs());
        if r[0] < late_s - 1e-6 { exact = exact.max(d) } else { after = after.max(d) }
    }
    assert_eq!(a.len(), b.len(), "the run and the simulation took different samples");
    assert_eq!(exact, 0.0, "differs by {exact} before the first late packet, at {late_s} s");
    if late_s >= 0.5 {
        assert!(after < 0.1, "differs by {after} after a late packet at {late_s} s");
    }
    let _ = std::fs::remove_dir_all(&real);
    let _ = std::fs::remove_dir_all(&sim);
}

/// The earliest instant (s) at which a vehicle's simulation used a packet the run reports
/// late (`late_packets_first` in `summary.json`), or infinity when none came late.
fn first_late_s(dir: &Path) -> f64 {
    let s = summary(dir);
    let period_s = s["T_s"].as_f64().expect("T_s");
    let mut first = f64::INFINITY;
    for a in s["agents"].as_array().unwrap() {
        let offset_s = a["offset_ns"].as_f64().unwrap() * 1e-9;
        for l in a["late_packets_first"].as_array().expect("late_packets_first") {
            first = first.min(l["due_sample"].as_f64().unwrap() * period_s + offset_s);
        }
    }
    first
}

#[test]
fn a_killed_follower_is_restarted_and_the_platoon_closes_up_again() {
    let dir = locked_dir("kill");
    platoon(&cli("run --duration 8 --quiet --kill 3@2 --out {}", &[&dir]));
    let faults = std::fs::read_to_string(dir.join("faults.json")).unwrap();
    assert!(faults.contains("restart"), "{faults}");
    let rows = columns(&dir, &["t_s", "agent", "spacing_error_m"]);
    let (after, end) =
        (median_spacing_error(&rows, 2.0, 4.0), median_spacing_error(&rows, 7.0, 8.0));
    eprintln!("median |e|: 2-4 s {after:.4} m, 7-8 s {end:.4} m");
    assert!(end < 0.05, "{after} m -> {end} m");
}

#[test]
fn bench_scale_runs_platoons_of_the_counts_asked_with_the_usual_fields() {
    let dir = locked_dir("bench-scale");
    let args = ["bench", "scale", "--counts", "2,4", "--duration", "2", "--json", "--out"];
    let out = platoon(&[&args[..], &[dir.to_str().unwrap()]].concat());
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON on stdout");
    assert_eq!(r["model"], "platoon", "{r}");
    for field in ["rate_hz", "max_agents", "baseline_max_agents", "overhead_cpu_ns_per_sample"] {
        assert!(r[field].is_number(), "no {field}: {r}");
    }
    let counts: Vec<u64> =
        r["trials"].as_array().unwrap().iter().map(|t| t["agents"].as_u64().unwrap()).collect();
    assert_eq!(counts, [2, 4], "{r}");
    assert_eq!(r["baseline_trials"].as_array().unwrap().len(), 2, "{r}");
    for t in r["trials"].as_array().unwrap() {
        assert!(t["samples"].as_u64().unwrap() > 0, "{t}");
    }
    // Each count ran the platoon's own scenario: n vehicles at T = 1 / rate (1 kHz).
    let s = summary(&dir.join("executor-4"));
    assert_eq!((&s["model"], s["agents"].as_array().unwrap().len()), (&"platoon".into(), 4));
    assert_eq!(s["T_s"].as_f64(), Some(0.001), "{}", s["T_s"]);
}
