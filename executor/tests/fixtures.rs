//! `phalanx simulate` of the default scenario (with active prediction and with the iterated
//! observers), of `scenarios/ring3-velocity.toml` and of the lossy, delayed
//! `scenarios/triangle-chain-worldwide.toml` thinned by `--decimate` writes what the
//! fixtures in `tests/fixtures/` hold, in every column and field that does not measure the
//! host (see `phalanx_tests::fixtures`). The files stream as the simulation runs; the
//! fixtures were written when they still equalled, byte for byte, the files of the same
//! simulation with every record held in memory.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn simulate(name: &str, scenario: Option<&str>, extra: &[&str]) {
    simulate_for(name, scenario, extra, "1");
}

fn simulate_for(name: &str, scenario: Option<&str>, extra: &[&str], duration_s: &str) {
    let out = std::env::temp_dir().join(format!("phalanx-fixture-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_phalanx"));
    cmd.arg("simulate");
    if let Some(s) = scenario {
        cmd.arg(root().join(s));
    }
    let status = cmd
        .args(extra)
        .args(["--duration", duration_s, "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .expect("phalanx runs");
    assert!(status.success(), "phalanx simulate {scenario:?}: {status}");
    phalanx_tests::fixtures::check(&root().join("tests/fixtures").join(name), &out);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_default_scenarios_simulation_keeps_its_outputs() {
    simulate("default-sim", None, &[]);
}

#[test]
fn the_ring_of_double_integrators_keeps_its_outputs() {
    simulate(
        "ring3-velocity-sim",
        Some("scenarios/ring3-velocity.toml"),
        &[],
    );
}

#[test]
fn the_default_scenario_with_iterated_observers_keeps_its_outputs() {
    simulate("default-observer-sim", None, &["--mode", "observer"]);
}

#[test]
fn the_lossy_worldwide_chain_thinned_by_decimate_keeps_its_outputs() {
    simulate_for(
        "worldwide-decimate7-sim",
        Some("scenarios/triangle-chain-worldwide.toml"),
        &["--decimate", "7"],
        "10",
    );
}
