//! `platoon simulate` streams its files while the loop runs; they are the files of the
//! same simulation with every record held in memory, byte for byte.

use std::path::{Path, PathBuf};

use executor::api::{ScenarioText, SimulateArgs};
use phalanx_tests::streamed::{Ticks, assert_same_files};
use platoon::{DEFAULT_SCENARIO, Platoon};

fn args(out: &Path, duration_s: f64, decimate: u64) -> SimulateArgs {
    let mut args = SimulateArgs { out: Some(out.to_path_buf()), decimate, ..Default::default() };
    args.overrides.duration = Some(duration_s);
    args
}

fn out_dir(name: &str) -> PathBuf {
    phalanx_tests::streamed::out_dir("platoon-stream", name)
}

fn scenario() -> ScenarioText {
    ScenarioText { name: "default.toml".into(), text: DEFAULT_SCENARIO.into() }
}

#[test]
fn the_streamed_files_are_those_of_the_records_held_whole() {
    // 25 s: 2500 samples per vehicle, more than a chart draws (thinned while streaming).
    for (duration_s, decimate) in [(25.0, 1), (3.0, 7)] {
        let (held, streamed) =
            (out_dir(&format!("held-{decimate}")), out_dir(&format!("streamed-{decimate}")));
        // The same reproducible CPU clock on both sides: the CPU figures agree too.
        let (a, b) = (args(&held, duration_s, decimate), args(&streamed, duration_s, decimate));
        executor::simulate_model_held::<Platoon, _>(&scenario(), &a, &Ticks::default()).unwrap();
        executor::simulate_model_with::<Platoon, _>(&scenario(), &b, &Ticks::default()).unwrap();
        assert_same_files(&held, &streamed, &[], &format!("decimate {decimate}"));
        let _ = std::fs::remove_dir_all(&held);
        let _ = std::fs::remove_dir_all(&streamed);
    }
}

#[test]
fn decimate_keeps_every_nth_sample_and_each_vehicles_last_and_the_summary_counts_all() {
    let dir = out_dir("decimated");
    executor::simulate_model::<Platoon>(&scenario(), &args(&dir, 3.0, 7)).unwrap();
    let text = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
    let rows: Vec<(&str, &str)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let mut f = l.split(',');
            (f.next().unwrap(), f.next().unwrap())
        })
        .collect();
    // 8 vehicles, offsets spread by T / 8; k = 0, 7, ..., 294 and the last, k = 299.
    assert_eq!(rows.len(), 8 * (43 + 1));
    let last: Vec<(&str, &str)> = rows[rows.len() - 8..].to_vec();
    let want: Vec<(String, String)> =
        (0..8).map(|i| (format!("{:.9}", 2.99 + i as f64 * 0.00125), i.to_string())).collect();
    let got: Vec<(String, String)> =
        last.iter().map(|(t, a)| (t.to_string(), a.to_string())).collect();
    assert_eq!(got, want);
    assert_eq!(rows[8].0, "0.070000000", "the second kept sample is k = 7");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["totals"]["samples"], 8 * 300, "the summary counts every sample");
    let _ = std::fs::remove_dir_all(&dir);
}
