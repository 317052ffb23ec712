//! Seed 000 (double integrators, Laplacian consensus) on real processes: one process per
//! agent through the same launcher, loop and files as seed 001.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use common::{Rows, locked_dir, phalanx, run_to_end, seed_000_rows as rows, summary};
use phalanx_tests::process::cli;

const SCENARIOS: [&str; 4] = [
    "ring3-velocity",
    "ring3-velocity-observer",
    "ring3-position",
    "ring3-position-observer",
];

/// Scenario `name` of `scenarios/` lasting `duration_s`, with `extra` appended, written
/// into `dir`.
fn scenario(dir: &Path, name: &str, duration_s: f64, extra: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../scenarios/{name}.toml"));
    let text = std::fs::read_to_string(path).unwrap();
    let mut out = String::new();
    for line in text.lines() {
        if line.starts_with("duration_s") {
            out.push_str(&format!("duration_s = {duration_s:?}\n"));
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    out.push_str(extra);
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, out).unwrap();
    file
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Over the last quarter of the run, the medians of the spread of the consensus variable
/// between the agents and of the centre of mass's distance to the reference.
fn settled(rows: &Rows, column: usize) -> (f64, f64) {
    let mut by_t: BTreeMap<i64, Vec<[f64; 4]>> = BTreeMap::new();
    for ((t, _), r) in rows {
        let t_us = (t.parse::<f64>().unwrap() * 1e6).round() as i64;
        by_t.entry(t_us).or_default().push(*r);
    }
    let samples: Vec<&Vec<[f64; 4]>> = by_t.values().collect();
    let last = &samples[samples.len() * 3 / 4..];
    let spread = last.iter().map(|s| {
        let x = s.iter().map(|r| r[column]);
        x.clone().fold(f64::MIN, f64::max) - x.fold(f64::MAX, f64::min)
    });
    let tracking = last.iter().map(|s| {
        let mean = s.iter().map(|r| r[column]).sum::<f64>() / s.len() as f64;
        (mean - s[0][2]).abs()
    });
    (median(spread.collect()), median(tracking.collect()))
}

/// The consensus variable's column and the bounds its spread and tracking error settle
/// under in 20 s: the position cases reach a constant reference exactly (Lemma 2), the
/// velocity cases keep the small bias of a sine reference (section V; the spread starts
/// at 4.3 m/s).
fn bounds(name: &str) -> (usize, f64, f64) {
    if name.contains("position") {
        (0, 1e-3, 1e-3)
    } else {
        (1, 0.4, 0.25)
    }
}

#[test]
fn the_four_ring3_cases_converge_on_processes() {
    let dir = locked_dir("consensus-four");
    for name in SCENARIOS {
        let file = scenario(&dir, name, 20.0, "");
        let out = dir.join(name);
        phalanx(&cli("run {} --quiet --out {}", &[&file, &out]));
        let s = summary(&out);
        assert_eq!(s["model"], "double-integrator");
        assert_eq!(s["integration"], "sampled");
        assert!(s["schema_version"].as_u64().is_some());
        assert!(s["run_schema_version"].as_u64().is_some());
        let agents = s["agents"].as_array().unwrap();
        assert_eq!(agents.len(), 3);
        for (i, a) in agents.iter().enumerate() {
            assert_eq!(a["id"], i as u64, "{name}: ids count from 0");
            assert_eq!(a["agent"], i as u64 + 1, "{name}: simulate counts from 1");
            assert!(a["pid"].as_u64().is_some(), "{name}: {a}");
            assert!(a["core"].as_u64().is_some(), "{name}: {a}");
            assert!(a["offset_ns"].as_i64().is_some(), "{name}: {a}");
            assert!(a["deadline_misses"].as_u64().is_some(), "{name}: {a}");
            assert!(a["cpu_per_sample"]["executor"]["p50_us"].as_f64().is_some());
            assert!(
                a["loop_cpu_ns_per_sample"].as_u64().is_some(),
                "{name}: {a}"
            );
            assert!(a["consensus_error"].as_f64().is_some(), "{name}: {a}");
        }
        let pids: std::collections::BTreeSet<u64> =
            agents.iter().map(|a| a["pid"].as_u64().unwrap()).collect();
        assert_eq!(pids.len(), 3, "{name}: one process per agent");
        if name.contains("observer") {
            assert!(s["max_observer_error"].as_f64().is_some(), "{name}");
        }
        for f in [
            "summary.json",
            "trajectories.csv",
            "metrics.csv",
            "events.csv",
            "histograms.hlog",
            "trace.json",
            "faults.json",
            "report.html",
        ] {
            assert!(out.join(f).is_file(), "{name}: {f} missing");
        }
        let page = std::fs::read_to_string(out.join("report.html")).unwrap();
        for plot in ["plot-tracking", "plot-spread", "plot-centre-error"] {
            assert!(page.contains(plot), "{name}: the report lacks {plot}");
        }
        assert!(page.contains("On real processes"), "{name}");
        let (column, spread_bound, tracking_bound) = bounds(name);
        let (spread, tracking) = settled(&rows(&out), column);
        assert!(
            spread < spread_bound,
            "{name}: the agents did not agree: median spread {spread}"
        );
        assert!(
            tracking < tracking_bound,
            "{name}: the centre did not track the reference: median error {tracking}"
        );
        // `phalanx report` rebuilds the page, timing table included.
        std::fs::remove_file(out.join("report.html")).unwrap();
        phalanx(&["report", out.to_str().unwrap()]);
        let page = std::fs::read_to_string(out.join("report.html")).unwrap();
        assert!(page.contains("plot-spread") && page.contains("On real processes"));
    }
}

/// The first planned instant, µs since t0, at which some agent published later than
/// `margin_us` after its planned instant (a host stall): from there a receiver may have
/// used an older packet than the simulation's.
fn first_disturbance_us(dir: &Path, margin_us: f64) -> f64 {
    let (trace, _) = common::trace(dir);
    trace["traceEvents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["name"] == "sample")
        .filter(|e| {
            let a = &e["args"];
            a["lateness_us"].as_f64().unwrap() + a["compute_wall_us"].as_f64().unwrap() > margin_us
        })
        .map(|e| e["ts"].as_f64().unwrap())
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn with_the_ideal_plant_clock_a_run_reproduces_its_simulation() {
    let dir = locked_dir("consensus-ideal");
    for name in ["ring3-velocity", "ring3-position-observer"] {
        // Spread offsets: a third of T between an agent and the next one.
        let file = scenario(&dir, name, 5.0, "\n[offsets]\npolicy = \"spread\"\n");
        let (real, sim) = (
            dir.join(format!("{name}-real")),
            dir.join(format!("{name}-sim")),
        );
        phalanx(&cli(
            "run {} --plant-clock ideal --trace-seconds all --quiet --out {}",
            &[&file, &real],
        ));
        phalanx(&cli("simulate {} --out {}", &[&file, &sim]));
        let (a, b) = (rows(&real), rows(&sim));
        assert_eq!(
            a.keys().collect::<Vec<_>>(),
            b.keys().collect::<Vec<_>>(),
            "{name}: the run and the simulation took different samples"
        );
        // A packet its sender published later than the next agent's sample (a host
        // stall) reaches that receiver one period later than in the simulation: from
        // there on the states agree to the size of one held acceleration's change over
        // a period (0.5 da T^2), not to rounding.
        let disturbed_s = first_disturbance_us(&real, 10_000.0 / 3.0) * 1e-6;
        let mut exact: f64 = 0.0;
        let mut after: f64 = 0.0;
        for (key, x) in &a {
            let y = &b[key];
            let d = x
                .iter()
                .zip(y)
                .filter(|(u, v)| !(u.is_nan() && v.is_nan()))
                .map(|(u, v)| (u - v).abs())
                .fold(0.0, f64::max);
            if key.0.parse::<f64>().unwrap() < disturbed_s - 0.01 {
                exact = exact.max(d);
            } else {
                after = after.max(d);
            }
        }
        assert!(
            exact < 1e-9,
            "{name}: differs by {exact} before t = {disturbed_s} s"
        );
        assert!(
            after < 1e-5,
            "{name}: differs by {after} after a host stall at {disturbed_s} s"
        );
    }
}

#[test]
fn a_killed_follower_is_restarted_and_the_ring_converges_again() {
    let dir = locked_dir("consensus-kill");
    let file = scenario(&dir, "ring3-position", 20.0, "");
    let out = dir.join("run");
    phalanx(&cli("run {} --kill 1@4 --quiet --out {}", &[&file, &out]));
    let faults: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("faults.json")).unwrap()).unwrap();
    let kinds = common::event_kinds(&faults["events"], 1);
    for kind in ["injected_kill", "died", "restarted"] {
        assert!(kinds.contains(&kind), "no {kind} for agent 1: {kinds:?}");
    }
    let s = summary(&out);
    assert_eq!(s["agents"][1]["restarts"], 1, "{}", s["agents"][1]);
    assert_eq!(s["complete"], true);
    let rows = rows(&out);
    // Its restart resumed where it had been, and the ring settles again.
    assert!(
        rows.keys()
            .any(|(t, a)| *a == 2 && t.parse::<f64>().unwrap() > 19.0)
    );
    let (column, spread_bound, tracking_bound) = bounds("ring3-position");
    let (spread, tracking) = settled(&rows, column);
    assert!(
        spread < spread_bound,
        "median spread {spread} after the restart"
    );
    assert!(
        tracking < tracking_bound,
        "median tracking error {tracking}"
    );
}

#[test]
fn bench_fault_measures_a_killed_follower_of_the_ring() {
    let dir = locked_dir("consensus-bench-fault");
    let file = scenario(&dir, "ring3-position", 4.0, "");
    let out = dir.join("bench");
    let output = phalanx(&cli(
        "bench fault {} --rounds 1 --duration 4 --json --out {}",
        &[&file, &out],
    ));
    let r: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    // Agent 0 leads (the file's leader 1): the first follower is the victim.
    assert_eq!(r["victim"], 1, "{r}");
    assert!(out.join("round-1-fault/summary.json").is_file());
    let s = summary(&out.join("round-1-fault"));
    assert_eq!(s["agents"][1]["restarts"], 1, "{}", s["agents"][1]);
}

#[test]
fn bench_scale_runs_rings_of_double_integrators() {
    let dir = locked_dir("consensus-bench-scale");
    let output = phalanx(&cli(
        "bench scale --model double-integrator --counts 3 --duration 1 --rate 100 --json --out {}",
        &[&dir],
    ));
    let r: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(r["model"], "double-integrator");
    let trial = &r["trials"][0];
    assert_eq!(trial["agents"], 3, "{r}");
    assert!(trial["samples"].as_u64().unwrap() > 0, "{r}");
    let s = summary(&dir.join("executor-3"));
    assert_eq!(s["model"], "double-integrator");
}

#[test]
fn a_dead_launchers_ring_is_rebuilt_from_its_agents_logs() {
    let dir = locked_dir("consensus-dead-launcher");
    let file = scenario(&dir, "ring3-position", 30.0, "");
    let out = dir.join("run");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_phalanx"))
        .args([
            "run",
            file.to_str().unwrap(),
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    common::wait_for_agent(&out, 2, 100);
    // SAFETY: the launcher is our child and has not been reaped.
    unsafe { libc::kill(run.id() as i32, libc::SIGKILL) };
    // Its agents inherited its stderr: the pipe ends when the last of them exits.
    let stderr = String::from_utf8_lossy(&run.wait_with_output().unwrap().stderr).into_owned();
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out.join("summary.json").exists());
    let report = phalanx(&["report", out.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&report.stderr).contains("launcher of this run died"));
    let s = summary(&out);
    assert_eq!(s["model"], "double-integrator");
    assert_eq!(
        (s["complete"].clone(), s["launcher_lost"].clone()),
        (false.into(), true.into())
    );
    assert!(s["last_sample_s"].as_f64().unwrap() > 0.0);
    assert!(s["max_consensus_error"].is_number(), "{s}");
    let lost = s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["kind"] == "launcher_lost");
    assert_eq!(lost.count(), 3, "every agent saw its launcher die");
    let files = [
        "trajectories.csv",
        "metrics.csv",
        "report.html",
        "faults.json",
    ];
    common::assert_files(&out, &files, "");
}

#[test]
fn a_ring_whose_initial_velocities_are_huge_ends_on_processes_with_its_summary() {
    // Its plots' ranges span 2e308: plotters looked for their key points forever, after
    // the agents had finished, and no summary was written.
    let dir = locked_dir("consensus-huge");
    let file = scenario(&dir, "ring3-velocity", 1.0, "");
    let text: String = std::fs::read_to_string(&file)
        .unwrap()
        .lines()
        .map(|l| match l.starts_with("initial_velocities") {
            true => "initial_velocities = [1e308, -1e308, 1e308]\n".to_string(),
            false => format!("{l}\n"),
        })
        .collect();
    std::fs::write(&file, text).unwrap();
    let out = dir.join("out");
    let args = [
        "run",
        file.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    let (output, pid) = run_to_end(&args);
    // The states overflow to inf within a few samples, and packets that are not finite
    // are dropped by their readers and the launcher (which then calls the agents stuck):
    // the run may fail, but it ends, with its summary and its report.
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(matches!(output.status.code(), Some(0 | 1)), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    common::assert_no_leftovers(pid, "the run left shared memory behind");
    assert_eq!(summary(&out)["complete"], true, "{stderr}");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("Not drawn: the y values span"), "{html}");
}
