//! `phalanx sweep` as a user runs it: a 2 x 2 grid times 2 seeds of a short default
//! scenario, its files, a point the model refuses listed and skipped, an occupied folder
//! refused without --resume, and --resume running only the runs that are missing.

mod common;

use std::path::{Path, PathBuf};

/// A fresh directory `name`, the default scenario in it cut to 3 s, and the sweep's
/// `--out` there.
fn scenario(name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = common::tmp_dir(name);
    let text = agents::scenario::DEFAULT_TOML.replace("laps = 3", "duration_s = 3.0");
    let path = dir.join("short.toml");
    std::fs::write(&path, text).unwrap();
    let out = dir.join("sweep");
    (dir, path, out)
}

/// `phalanx sweep ARGS --out OUT`.
fn sweep(args: &[&str], out: &Path) -> std::process::Output {
    let mut all = vec!["sweep"];
    all.extend_from_slice(args);
    all.extend(["--out", out.to_str().unwrap()]);
    common::run_to_end(&all).0
}

/// [`sweep`], asserted to succeed; its stdout.
fn sweep_ok(args: &[&str], out: &Path) -> String {
    let o = sweep(args, out);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "sweep {args:?}: {stderr}");
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The 2 x 2 grid of loss and M, 2 seeds, on 2 threads.
fn grid(scenario: &Path, extra: &[&'static str]) -> Vec<String> {
    let mut args: Vec<String> = [
        scenario.to_str().unwrap(),
        "--vary",
        "network.loss=0,0.1",
        "--vary",
        "M=3,5",
        "--seeds",
        "2",
        "--jobs",
        "2",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

fn sweep_json(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap()
}

fn rows(out: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    text.lines()
        .map(|l| {
            // The reason column is quoted and holds commas; the rest do not.
            let mut cells = Vec::new();
            let (mut cell, mut quoted) = (String::new(), false);
            for c in l.chars() {
                match c {
                    '"' => quoted = !quoted,
                    ',' if !quoted => cells.push(std::mem::take(&mut cell)),
                    c => cell.push(c),
                }
            }
            cells.push(cell);
            cells
        })
        .collect()
}

#[test]
fn a_small_sweep_writes_its_grid_skips_the_invalid_points_and_resumes_what_is_missing() {
    let (_, scenario, out) = scenario("sweep");
    let args = grid(&scenario, &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let stdout = sweep_ok(&args, &out);
    // M = 3 bounds the delay at 60 ms, below the scenario's 100 ms: refused by the model.
    assert!(
        stdout.contains("skipped point 0 (network.loss=0, M=3)"),
        "{stdout}"
    );
    assert!(stdout.contains("above the bound M T"), "{stdout}");

    let table = rows(&out);
    let header = &table[0];
    for column in [
        "point",
        "network.loss",
        "M",
        "seed",
        "status",
        "reason",
        "leader.steady_error_max_m",
        "bound_32.a_priori_m",
        "bound_32.a_priori_ok",
        "condition_26.a_priori",
        "condition_26.measured_max",
        "totals.drops",
    ] {
        assert!(header.iter().any(|h| h == column), "{column} in {header:?}");
    }
    assert_eq!(table.len(), 1 + 4 * 2, "a row per point and seed");
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (m, status, bound) = (col("M"), col("status"), col("bound_32.a_priori_ok"));
    for row in &table[1..] {
        assert_eq!(row.len(), header.len(), "{row:?}");
        let expected = if row[m] == "3" { "invalid" } else { "ok" };
        assert_eq!(row[status], expected, "{row:?}");
        if expected == "ok" {
            assert_eq!(
                row[bound], "true",
                "bound (32) holds without model error: {row:?}"
            );
        }
    }
    // The same seeds at every point, derived from the scenario's seed.
    let seeds: std::collections::BTreeSet<&String> =
        table[1..].iter().map(|r| &r[col("seed")]).collect();
    assert_eq!(seeds.len(), 2);

    let json = sweep_json(&out);
    assert_eq!(json["points"].as_array().unwrap().len(), 4);
    assert_eq!(json["seeds"].as_array().unwrap().len(), 2);
    assert_eq!(json["grid"][1][0], "M");
    assert_eq!(json["points"][0]["status"], "invalid");
    let p1 = &json["points"][1];
    assert_eq!(
        (p1["status"].as_str(), p1["seeds_done"].as_u64()),
        (Some("ok"), Some(2))
    );
    let e = &p1["outcomes"]["leader.steady_error_max_m"];
    assert!(e["worst"].as_f64().unwrap() >= e["mean"].as_f64().unwrap());
    let html = std::fs::read_to_string(out.join("sweep.html")).unwrap();
    assert!(
        html.contains("<svg") && html.contains("network.loss"),
        "a heat map"
    );
    assert!(
        !out.join("runs").exists(),
        "no run's files without --keep-runs"
    );

    // Occupied: refused without --resume, naming the folder and the flag.
    let o = sweep(&args, &out);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(out.to_str().unwrap()) && stderr.contains("--resume"),
        "{stderr}"
    );

    // Half of the runs lost: --resume runs those 4 only and the rows are whole again.
    let jsonl = out.join("runs.jsonl");
    let lines: Vec<String> = std::fs::read_to_string(&jsonl)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    assert_eq!(lines.len(), 8);
    std::fs::write(&jsonl, format!("{}\n", lines[..4].join("\n"))).unwrap();
    let resume = grid(&scenario, &["--resume"]);
    let resume: Vec<&str> = resume.iter().map(String::as_str).collect();
    let stdout = sweep_ok(&resume, &out);
    assert!(stdout.contains("4 runs now (4 from before)"), "{stdout}");
    assert_eq!(rows(&out).len(), 1 + 8);
    assert_eq!(std::fs::read_to_string(&jsonl).unwrap().lines().count(), 8);
}

#[test]
fn a_bad_vary_is_refused_naming_the_flag_the_value_and_the_fix() {
    let dir = common::tmp_dir("sweep-bad");
    let out = dir.join("sweep");
    for (vary, says) in [
        ("network.loss", "no `=`"),
        ("network.loss=0..0.3", "no :STEP"),
        ("seed=1,2", "--seeds N"),
    ] {
        let o = sweep(&["--vary", vary], &out);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{vary}: {stderr}");
        assert!(
            stderr.contains(&format!("--vary {}", vary.split('=').next().unwrap())),
            "{stderr}"
        );
        assert!(stderr.contains(says), "{vary}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

#[test]
fn a_point_past_a_preflight_check_runs_forced_and_is_marked() {
    let (_, scenario, out) = scenario("sweep-forced");
    let vary = [
        "--vary",
        "gains.k=[0.95,0.9]",
        "--vary",
        "unicycle.w_max_rad_s=10,30",
    ];
    sweep_ok(&[&[scenario.to_str().unwrap()][..], &vary].concat(), &out);
    let json = sweep_json(&out);
    let (ok, forced) = (&json["points"][0], &json["points"][1]);
    assert_eq!(ok["status"], "ok");
    // 0.95 + 2 sin(0.3) 0.1 >= 1: condition (26) fails a priori at w_max = 30 rad/s.
    assert_eq!(forced["status"], "forced");
    assert!(
        forced["reason"]
            .as_str()
            .unwrap()
            .contains("condition (26)"),
        "{forced}"
    );
    assert_eq!(forced["claims_failed"]["condition_26.a_priori_ok"], 1);
    assert_eq!(forced["seeds_done"], 1);
    let html = std::fs::read_to_string(out.join("sweep.html")).unwrap();
    assert!(
        html.contains("class=\"marked\""),
        "the forced point is marked"
    );
}

#[test]
fn consensus_is_reached_in_a_long_enough_run_and_not_in_a_run_cut_before_it() {
    let (dir, scenario, out) = scenario("sweep-consensus");
    // ts = d_0 M T = 0.2 s: cut at 0.25 s the followers are still 5 cm off their places.
    let vary = ["--vary", "duration_s=0.25,3"];
    sweep_ok(&[&[scenario.to_str().unwrap()][..], &vary].concat(), &out);
    let json = sweep_json(&out);
    let (cut, long) = (&json["points"][0], &json["points"][1]);
    assert_eq!(cut["claims_failed"]["consensus.reached_ok"], 1, "{cut}");
    assert!(
        cut["outcomes"].get("consensus.reached_s").is_none(),
        "{cut}"
    );
    assert_eq!(long["claims_failed"]["consensus.reached_ok"], 0, "{long}");
    let reached = long["outcomes"]["consensus.reached_s"]["mean"]
        .as_f64()
        .unwrap();
    assert!(reached > 0.2 && reached < 3.0, "{long}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn kept_runs_hold_every_file_of_their_simulation() {
    let (dir, scenario, out) = scenario("sweep-kept");
    let args = [
        scenario.to_str().unwrap(),
        "--vary",
        "network.loss=0.1",
        "--keep-runs",
    ];
    sweep_ok(&args, &out);
    let run = out.join("runs").join("p00000-s000");
    for file in [
        "summary.json",
        "report.html",
        "reference.csv",
        "trajectories.csv",
    ] {
        assert!(run.join(file).is_file(), "{file} in {}", run.display());
    }
    assert!(std::fs::read_dir(run.join("hgrm")).unwrap().count() > 0);
    // 3 s of 3 agents at 50 Hz: every sample's row.
    let rows = std::fs::read_to_string(run.join("trajectories.csv"))
        .unwrap()
        .lines()
        .count();
    assert!(rows > 3 * 140, "{rows} rows");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_seed_000_sweep_takes_its_own_keys_and_seeds_by_the_seed_override() {
    let dir = common::tmp_dir("sweep-000");
    let out = dir.join("sweep");
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/ring3-position.toml"
    );
    let vary = [
        "--vary",
        "gain=0.5,2",
        "--vary",
        "duration_s=4",
        "--seeds",
        "2",
    ];
    sweep_ok(&[&[scenario][..], &vary].concat(), &out);
    let table = rows(&out);
    assert_eq!(table.len(), 1 + 2 * 2);
    let header = &table[0];
    assert!(
        header.iter().any(|h| h == "max_consensus_error"),
        "{header:?}"
    );
    let status = header.iter().position(|h| h == "status").unwrap();
    assert!(table[1..].iter().all(|r| r[status] == "ok"), "{table:?}");
}
