//! `platoon report DIR` draws a finished simulation's page again from its files: the
//! charts from `trajectories.csv`, the same page as the simulation wrote.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn platoon(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_platoon")).args(args).output().expect("platoon starts")
}

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("platoon-report-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn simulate(dir: &Path, duration: &str, decimate: &str) {
    let d = dir.to_str().unwrap();
    let out = platoon(&["simulate", "--duration", duration, "--decimate", decimate, "--out", d]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn report_draws_the_page_the_simulation_wrote_again() {
    // 25 s: 2500 samples per vehicle, more than a chart draws (thinned).
    for (duration, decimate) in [("25", "1"), ("3", "7")] {
        let dir = out_dir(&format!("same-{decimate}"));
        simulate(&dir, duration, decimate);
        let page = dir.join("report.html");
        let written = std::fs::read(&page).unwrap();
        // The plots every model's run has, as seed 001's page draws them.
        let html = String::from_utf8_lossy(&written);
        for id in ["schedule", "packet_delay", "lateness_percentiles", "cpu_by_kind"] {
            assert!(html.contains(&format!("id=\"plot-{id}\"")), "plot {id}");
        }
        std::fs::remove_file(&page).unwrap();
        let out = platoon(&["report", dir.to_str().unwrap()]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(String::from_utf8_lossy(&out.stdout).contains("report.html"));
        assert!(std::fs::read(&page).unwrap() == written, "the page differs (decimate {decimate})");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn report_of_a_damaged_trajectory_file_is_bad_input_naming_the_line() {
    let dir = out_dir("damaged");
    simulate(&dir, "2", "1");
    let csv = dir.join("trajectories.csv");
    let mut text = std::fs::read_to_string(&csv).unwrap();
    text.push_str("1.0,3\n");
    std::fs::write(&csv, text).unwrap();
    let out = platoon(&["report", dir.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("trajectories.csv line") && stderr.contains("2 fields"), "{stderr}");
    // A summary without the charted columns: said, not guessed.
    let summary = dir.join("summary.json");
    let mut v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&summary).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("charted_columns");
    std::fs::write(&summary, v.to_string()).unwrap();
    let out = platoon(&["report", dir.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("charted_columns"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
