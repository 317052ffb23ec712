//! `phalanx simulate` of seed 001 (the unicycle) streams its files through the one path
//! every model takes; they are the files of the same simulation with every record held in
//! memory (`executor::simulate_model_held`), byte for byte, for the default scenario and
//! for one whose links delay and lose packets, with and without `--decimate`.

use std::path::{Path, PathBuf};

use agents::unicycle::Unicycle;
use executor::api::{ScenarioText, SimulateArgs};
use phalanx_tests::streamed::{Ticks, assert_same_files};

fn args(scenario: Option<&Path>, out: &Path, duration_s: f64, decimate: u64) -> SimulateArgs {
    let mut args = SimulateArgs {
        scenario: scenario.map(Path::to_path_buf),
        out: Some(out.to_path_buf()),
        decimate,
        ..Default::default()
    };
    args.overrides.duration = Some(duration_s);
    args
}

fn out_dir(name: &str) -> PathBuf {
    phalanx_tests::streamed::out_dir("unicycle-stream", name)
}

fn scenario(path: Option<&Path>) -> ScenarioText {
    match path {
        Some(p) => ScenarioText {
            name: p.display().to_string(),
            text: std::fs::read_to_string(p).unwrap(),
        },
        None => ScenarioText {
            name: "<embedded default>".into(),
            text: agents::scenario::DEFAULT_TOML.into(),
        },
    }
}

#[test]
fn the_streamed_files_are_those_of_the_records_held_whole() {
    let lossy =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/triangle-chain-worldwide.toml");
    for (path, decimate) in [
        (None, 1),
        (Some(lossy.as_path()), 1),
        (Some(lossy.as_path()), 7),
    ] {
        let tag = format!("{}-{decimate}", path.is_some());
        let (held, streamed) = (
            out_dir(&format!("held-{tag}")),
            out_dir(&format!("streamed-{tag}")),
        );
        let st = scenario(path);
        let (a, b) = (
            args(path, &held, 23.0, decimate),
            args(path, &streamed, 23.0, decimate),
        );
        executor::simulate_model_held::<Unicycle, _>(&st, &a, &Ticks::default()).unwrap();
        executor::simulate_model_with::<Unicycle, _>(&st, &b, &Ticks::default()).unwrap();
        let case = format!("{path:?}, decimate {decimate}");
        let a = assert_same_files(&held, &streamed, &["reference.csv"], &case);
        // Real spreads, events and packets were compared, not empty files.
        let summary: serde_json::Value = serde_json::from_slice(&a["summary.json"]).unwrap();
        assert!(
            summary["agents"][1]["metrics"]["cpu_law"]["count"]
                .as_u64()
                .unwrap()
                > 100
        );
        if path.is_some() {
            assert!(a["packets.csv"].len() > 10_000);
        }
        let _ = std::fs::remove_dir_all(&held);
        let _ = std::fs::remove_dir_all(&streamed);
    }
}
