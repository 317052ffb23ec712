//! `phalanx experiments` (issue 8): the eight seed-001 scenarios on real processes and the
//! four seed-000 scenarios in virtual time and on real processes, with an index page. It
//! starts SCHED_FIFO processes, so it is in the serialized `realtime` nextest group
//! (binary name ending in `_rt`). The real runs are shortened with `--duration`; nothing here is timed.

mod common;

const SEED_001: [&str; 8] = [
    "triangle-star-local",
    "triangle-star-worldwide",
    "triangle-chain-local",
    "triangle-chain-worldwide",
    "surround-star-local",
    "surround-star-worldwide",
    "surround-chain-local",
    "surround-chain-worldwide",
];

const SEED_000: [&str; 4] = [
    "ring3-velocity",
    "ring3-velocity-observer",
    "ring3-position",
    "ring3-position-observer",
];

use common::{assert_no_leftovers, run_to_end, summary, tmp_dir};
use phalanx_tests::process::cli;

#[test]
fn experiments_run_every_scenario_and_index_links_each_report() {
    let _lock = common::process_lock();
    let out = tmp_dir("experiments");
    let (output, pid) = run_to_end(&cli("experiments --duration 1 --out {}", &[&out]));
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "phalanx experiments failed\nstdout: {stdout}\nstderr: {stderr}"
    );
    assert_no_leftovers(pid, "");

    let index = std::fs::read_to_string(out.join("index.html")).expect("index.html written");
    assert!(!index.contains("failed:"), "{index}");
    // Self-contained: no scripts, style sheets or images fetched from elsewhere.
    assert!(!index.contains("<script") && !index.contains("<link") && !index.contains("src="));
    for name in SEED_001.iter().chain(&SEED_000) {
        let dir = out.join(name);
        assert!(
            dir.join("report.html").is_file(),
            "{name}: report.html written"
        );
        assert!(
            index.contains(&format!("href=\"{name}/report.html\"")),
            "index links {name}"
        );
    }
    for name in SEED_001 {
        let s = summary(&out.join(name));
        assert_eq!(s["scenario"], name);
        assert_eq!(s["duration_s"], 1.0, "{name}: --duration applies");
        assert!(
            s["plant_clock"] != "virtual",
            "{name} ran on real processes"
        );
        assert_eq!(s["agents"].as_array().unwrap().len(), 3);
    }
    for name in SEED_000 {
        let s = summary(&out.join(name));
        assert_eq!(s["model"], "double-integrator");
        assert!(s["max_consensus_error"].is_number(), "{name}");
        // The virtual-time runs keep their own length.
        assert!(s["duration_s"].as_f64().unwrap() > 1.0, "{name}");
        // And each also ran on processes, shortened by --duration.
        let dir = out.join(format!("{name}-processes"));
        assert!(index.contains(&format!("href=\"{name}-processes/report.html\"")));
        let s = summary(&dir);
        assert_eq!(s["model"], "double-integrator");
        assert_eq!(s["integration"], "sampled");
        // duration_s is the last sample's instant, as simulate reports it.
        assert_eq!(s["run_duration_s"], 1.0, "{name}: --duration applies");
        assert_eq!(s["agents"].as_array().unwrap().len(), 3);
        assert!(s["agents"][0]["pid"].is_number(), "{name}");
    }
    std::fs::remove_dir_all(&out).unwrap();
}
