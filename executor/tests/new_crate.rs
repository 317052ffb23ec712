//! `phalanx new` end to end: a crate written into a temporary folder builds outside the
//! workspace, simulates, and its own test passes.
//!
//! Slow: it runs `cargo build` and `cargo test` in the new crate (15-40 s on the 2-core box:
//! Phalanx's own crates are compiled again for a crate outside the workspace, the other
//! dependencies are reused from this workspace's target directory, which the copied
//! Cargo.lock and profiles make possible). It asserts no timing. Run by `.ci/run` (the
//! README's test command runs every test of the workspace).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// This workspace's target directory, where the new crate's build finds the dependencies
/// already compiled.
fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../target"))
}

/// The output of `cmd`, which must succeed.
fn succeeds(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{cmd:?}:\n{stderr}");
    out
}

/// Cargo in `dir` with the shared target directory, offline: the copied Cargo.lock names
/// only crates this workspace has downloaded.
fn cargo(dir: &Path, args: &[&str]) -> Output {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let target = target_dir();
    succeeds(
        Command::new(cargo)
            .args(args)
            .arg("--offline")
            .current_dir(dir)
            .env("CARGO_TARGET_DIR", target),
    )
}

#[test]
fn a_new_crate_builds_outside_the_workspace_simulates_and_passes_its_own_test() {
    let tmp = common::tmp_dir("new-crate");
    let dir = tmp.join("kuramoto");
    let phalanx = env!("CARGO_BIN_EXE_phalanx");
    succeeds(
        Command::new(phalanx)
            .args(["new", "kuramoto", "--path"])
            .arg(&dir),
    );
    let manifest = std::fs::read_to_string(dir.join("Cargo.toml")).unwrap();
    assert!(manifest.contains("[workspace]"), "{manifest}");
    assert!(
        dir.join("Cargo.lock").is_file(),
        "the checkout's lock file is copied"
    );

    cargo(&dir, &["build"]);
    let out = tmp.join("out");
    let kuramoto = target_dir().join("debug/kuramoto");
    succeeds(
        Command::new(kuramoto)
            .args(["simulate", "--duration", "1", "--out"])
            .arg(&out),
    );
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(
        summary.contains("\"kuramoto\""),
        "the model's name: {summary}"
    );
    let csv = std::fs::read_to_string(out.join("trajectories.csv")).unwrap();
    assert!(
        csv.starts_with("t_s,agent,state,input,disagreement,safe_stop\n"),
        "{csv}"
    );

    let test = cargo(&dir, &["test"]);
    let said = String::from_utf8_lossy(&test.stdout);
    assert!(
        said.contains("simulate_writes_its_files_and_the_agents_reach_consensus ... ok"),
        "{said}"
    );
    std::fs::remove_dir_all(&tmp).unwrap();
}

#[test]
fn a_bad_name_or_a_folder_in_use_exits_2_and_says_which() {
    let tmp = common::tmp_dir("new-refused");
    std::fs::write(tmp.join("taken"), "").unwrap();
    for (args, says) in [
        (vec!["new", "2fast"], "\"2fast\": NAME must be a crate name"),
        (vec!["new", "Ring"], "\"Ring\": NAME must be a crate name"),
        (
            vec!["new", "ring", "--path", tmp.to_str().unwrap()],
            "is not empty",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_phalanx"))
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
    std::fs::remove_dir_all(&tmp).unwrap();
}
