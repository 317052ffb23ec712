//! `platoon simulate` streams its files while the loop runs: `--decimate` thins what it
//! charts and keeps every vehicle's last sample; the summary counts every sample.

use std::path::{Path, PathBuf};

use executor::api::{ScenarioText, SimulateArgs};
use platoon::{DEFAULT_SCENARIO, Platoon};

fn args(out: &Path, duration_s: f64, decimate: u64) -> SimulateArgs {
    let mut args = SimulateArgs { out: Some(out.to_path_buf()), decimate, ..Default::default() };
    args.overrides.duration = Some(duration_s);
    args
}

fn out_dir(name: &str) -> PathBuf {
    phalanx_tests::process::tmp_dir("platoon-stream", name)
}

fn scenario() -> ScenarioText {
    ScenarioText { name: "default.toml".into(), text: DEFAULT_SCENARIO.into() }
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
