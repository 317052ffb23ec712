//! Fault injection with real processes (issue 7): `phalanx run --kill`, and `phalanx bench
//! fault`, which compares the other agents' deadline misses with and without a killed
//! follower. Each test waits for its outcome and never asserts timing: the host of this VM
//! stalls for hundreds of milliseconds now and then.

mod common;

use common::{assert_no_leftovers, locked_dir, spawn_phalanx as phalanx};
use phalanx_tests::process::cli;

use std::path::Path;
use std::process::Output;
use std::time::{Duration, Instant};

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

/// Samples agent `id`'s first incarnation of the run in `dir` has taken (the ring of its
/// sample log counts them), 0 before it has a log.
fn samples_taken(dir: &Path, id: usize) -> u64 {
    std::fs::read(dir.join(format!("agents/agent-{id}.0.samples.ring")))
        .ok()
        .filter(|b| b.len() >= 32)
        .map_or(0, |b| u64::from_ne_bytes(b[24..32].try_into().unwrap()))
}

#[test]
fn a_follower_killed_with_kill_is_recorded_as_injected_then_restarted() {
    let dir = locked_dir("kill-follower");
    let run = phalanx(cli("run --quiet --duration 5 --kill 1@2 --out {}", &[&dir]));
    let pid = run.id();
    let out = run.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let faults = json(&std::fs::read_to_string(dir.join("faults.json")).unwrap());
    let kinds = common::event_kinds(&faults["events"], 1);
    assert_eq!(
        kinds.first().copied(),
        Some("injected_kill"),
        "the deliberate kill comes first: {kinds:?}"
    );
    let at = |k: &str| kinds.iter().position(|x| *x == k);
    assert!(
        at("died").is_some() && at("died") < at("restarted"),
        "{kinds:?}"
    );
    let injected = &faults["events"][0];
    assert!(
        injected["detail"].as_str().unwrap().contains("--kill 1@2"),
        "{injected}"
    );
    assert_eq!(faults["agents"][1]["restarts"], 1);
    // Nobody else was touched.
    for i in [0, 2] {
        assert_eq!(faults["agents"][i]["restarts"], 0, "{faults}");
    }
    let summary = json(&std::fs::read_to_string(dir.join("summary.json")).unwrap());
    assert_eq!(summary["faults"], faults["events"]);
    assert!(stderr(&out).contains("injected_kill"), "{}", stderr(&out));
    // The timeline shows the kill, the death and the restart on agent 1's own track,
    // and the samples of both its incarnations there.
    let (trace, shape) = common::trace(&dir);
    for kind in ["injected_kill", "died", "restarted"] {
        assert!(
            shape.instants.contains(&(1, kind.to_string())),
            "no {kind} on agent 1's track: {:?}",
            shape.instants
        );
    }
    assert_eq!(
        shape.samples[&1] as u64,
        summary["agents"][1]["samples"].as_u64().unwrap(),
        "a 5 s run is in the default trace window whole"
    );
    let died_ts = trace["traceEvents"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["ph"] == "i" && e["name"] == "died")
        .and_then(|e| e["ts"].as_f64())
        .unwrap();
    let agent1_samples = trace["traceEvents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["pid"] == 2 && e["name"] == "sample")
        .filter_map(|e| e["ts"].as_f64());
    let (before, after) =
        agent1_samples.fold(
            (0, 0),
            |(b, a), ts| {
                if ts < died_ts { (b + 1, a) } else { (b, a + 1) }
            },
        );
    assert!(
        before > 0 && after > 0,
        "samples before {before}, after {after} the death"
    );
    assert_no_leftovers(pid, "");
}

#[test]
fn bench_fault_prints_both_conditions_as_json_and_sees_the_restart() {
    let dir = locked_dir("bench-fault");
    // The kill at 1 s (not the default 1.5 s) leaves the restart well inside a 3 s run
    // even when the host stalls the launcher for a while.
    let bench = phalanx(cli(
        "bench fault --rounds 1 --duration 3 --kill-at 1 --json --out {}",
        &[&dir],
    ));
    let pid = bench.id();
    let out = bench.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let r = json(&String::from_utf8_lossy(&out.stdout));
    assert_eq!(r["victim"], 1, "{r}");
    assert_eq!(r["kill_at_s"], 1.0);
    assert_eq!(r["rounds"], 1);
    assert_eq!(r["duration_s"], 3.0);
    assert_eq!(
        (&r["baseline_runs"], &r["fault_runs"]),
        (&1.into(), &1.into())
    );
    assert!(r["restarts_seen"].as_u64().unwrap() >= 1, "{r}");
    assert!(r["failed"].is_null(), "{r}");
    for key in ["others_samples_baseline", "others_samples_fault"] {
        assert!(r[key].as_u64().unwrap() > 0, "{key}: {r}");
    }
    for key in [
        "others_deadline_misses_baseline",
        "others_deadline_misses_fault",
    ] {
        assert!(r[key].is_u64(), "{key}: {r}");
    }
    for key in ["others_miss_rate_baseline", "others_miss_rate_fault"] {
        let rate = r[key].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&rate), "{key}: {r}");
    }
    // The others are agents 0 and 2, with every field.
    let agents = r["agents"].as_array().unwrap();
    let ids: Vec<u64> = agents.iter().map(|a| a["id"].as_u64().unwrap()).collect();
    assert_eq!(ids, vec![0, 2]);
    for a in agents {
        for key in [
            "samples_baseline",
            "samples_fault",
            "deadline_misses_baseline",
            "deadline_misses_fault",
        ] {
            assert!(a[key].is_u64(), "{key}: {a}");
        }
    }
    let sum: u64 = agents
        .iter()
        .map(|a| a["deadline_misses_fault"].as_u64().unwrap())
        .sum();
    assert_eq!(sum, r["others_deadline_misses_fault"].as_u64().unwrap());
    assert!(r["kills"][0]["injected_s"].is_f64(), "{r}");
    // fault.json holds the same object.
    assert_eq!(
        json(&std::fs::read_to_string(dir.join("fault.json")).unwrap()),
        r
    );
    assert_no_leftovers(pid, "");
}

#[test]
fn bench_fault_stopped_half_way_still_reports_what_it_measured() {
    let dir = locked_dir("bench-fault-stop");
    let bench = phalanx(cli(
        "bench fault --rounds 2 --duration 6 --json --out {}",
        &[&dir],
    ));
    let pid = bench.id();
    // Stop it while the first fault run's agents are sampling.
    let fault_run = dir.join("round-1-fault");
    let start = Instant::now();
    while samples_taken(&fault_run, 0) < 25 {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the first fault run never got going"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // SAFETY: signalling the bench process this test started.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let out = bench.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130), "{}", stderr(&out));
    let r = json(&String::from_utf8_lossy(&out.stdout));
    // Whichever run the signal reached, the report says which and counts only the runs
    // before it.
    let failed = &r["failed"];
    let round = failed["round"].as_u64().expect("the failed round is named");
    let condition = failed["condition"].as_str().unwrap();
    let done = 2 * (round - 1) + u64::from(condition == "fault");
    let runs = r["baseline_runs"].as_u64().unwrap() + r["fault_runs"].as_u64().unwrap();
    assert_eq!(runs, done, "{r}");
    assert!(runs >= 1, "the first baseline run was measured: {r}");
    assert!(r["others_samples_baseline"].as_u64().unwrap() > 0, "{r}");
    assert!(
        failed["error"].as_str().unwrap().contains("interrupted"),
        "{r}"
    );
    assert_eq!(
        json(&std::fs::read_to_string(dir.join("fault.json")).unwrap()),
        r
    );
    assert_no_leftovers(pid, "");
}
