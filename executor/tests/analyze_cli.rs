//! `phalanx analyze` as a user runs it: tables, JSON, matrices, and exit code 2 with a
//! clear message on bad graphs.

use std::process::{Command, Output};

use phalanx_tests::process::cli;

fn phalanx(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_phalanx"))
        .args(args)
        .output()
        .expect("the phalanx binary runs")
}

fn json(args: &[&str]) -> serde_json::Value {
    let out = phalanx(args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn ring_of_three_json_reports_the_determinants_of_section_iii_a() {
    let v = json(&["analyze", "ring:3", "--agent", "1", "--json"]);
    let r = &v[0];
    assert_eq!(r["n"], 3);
    assert_eq!(r["agent"], 1);
    assert_eq!(r["rank_c"], 3);
    assert_eq!(r["det_c"], -1);
    assert_eq!(r["det_o"], 1);
    assert_eq!(r["controllable"], true);
    assert_eq!(r["observable"], true);
    assert_eq!(r["eigenvalues"].as_array().map(Vec::len), Some(3));
}

#[test]
fn all_agents_of_the_3_chain_show_agent_2_only_stabilizable_and_detectable() {
    let v = json(&["analyze", "chain:3", "--all", "--json"]);
    let agents = v.as_array().expect("one object per agent");
    assert_eq!(agents.len(), 3);
    let middle = &agents[1];
    assert_eq!(middle["agent"], 2);
    assert_eq!(middle["controllable"], false);
    assert_eq!(middle["observable"], false);
    assert_eq!(middle["stabilizable"], true);
    assert_eq!(middle["detectable"], true);
    assert_eq!(middle["det_c"], 0);
    assert_eq!(middle["uncontrollable_modes"][0]["exact"], "-1");
    assert_eq!(middle["unobservable_modes"][0]["exact"], "-1");
    assert_eq!(agents[0]["det_c"], 1);
    assert_eq!(agents[2]["det_c"], -1);
    for end in [&agents[0], &agents[2]] {
        assert_eq!(end["controllable"], true);
        assert_eq!(end["observable"], true);
    }
}

#[test]
fn matrices_flag_prints_a_c_and_o() {
    let out = phalanx(&["analyze", "chain:3", "--agent", "2", "--matrices"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("A =") && text.contains("C =") && text.contains("O ="),
        "{text}"
    );
    assert!(
        text.contains("[-3  6 -3]"),
        "O of section III.C missing:\n{text}"
    );
    let v = json(&["analyze", "chain:3", "--agent", "2", "--json", "--matrices"]);
    assert_eq!(
        v[0]["observability_matrix"][2],
        serde_json::json!([-3, 6, -3])
    );
    assert_eq!(v[0]["a"][1], serde_json::json!([1, -2, 1]));
}

#[test]
fn edge_list_of_the_cascade_matches_the_preset() {
    let listed = json(&["analyze", "1<=>2<=>3, 3->6->5->4->3", "--json"]);
    let preset = json(&["analyze", "cascade:3:4", "--json"]);
    assert_eq!(listed, preset);
    assert_eq!(preset[0]["controllable"], true);
    assert_eq!(preset[0]["observable"], true);
}

#[test]
fn laplacian_file_is_read_row_by_row() {
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("chain3.laplacian");
    std::fs::write(&path, "# the 3-chain of (3)\n1 -1 0\n-1 2 -1\n0 -1 1\n").unwrap();
    let v = json(&["analyze", path.to_str().unwrap(), "--agent", "2", "--json"]);
    assert_eq!(v[0]["rank_c"], 2);
}

#[test]
fn bad_graphs_exit_2_with_the_reason() {
    let cases: &[(&[&str], &str)] = &[
        (&["analyze", "1->2, 2->2"], "self loop at agent 2"),
        (&["analyze", "0->1"], "unknown agent 0"),
        (&["analyze", "1<=>2, 3<=>4"], "disconnected"),
        (&["analyze", "1-2"], "malformed edge '1-2'"),
        (
            &["analyze", "ring:3", "--agent", "4"],
            "agent 4 is not in this graph",
        ),
        (&["analyze", "star:4"], "unknown preset"),
    ];
    for (args, message) in cases {
        let out = phalanx(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(message), "{args:?}: {}", stderr(&out));
    }
}

#[test]
fn bad_laplacian_file_names_the_file_and_the_row() {
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("bad.laplacian");
    std::fs::write(&path, "1 -1\n0 1\n").unwrap();
    let out = phalanx(&["analyze", path.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(
        err.contains("bad.laplacian") && err.contains("row 2 sums to 1"),
        "{err}"
    );
}

#[test]
fn simulate_runs_a_double_integrator_scenario_through_the_consensus_model() {
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/ring3-position-observer.toml"
    );
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("ring3-position-observer");
    let run = phalanx(&cli("simulate {} --out {} --json", &[&scenario, &out]));
    assert!(run.status.success(), "{}", stderr(&run));
    let summary: serde_json::Value = serde_json::from_slice(&run.stdout).expect("summary JSON");
    assert_eq!(summary["model"], "double-integrator");
    assert_eq!(summary["consensus"], "position");
    assert!(
        summary["max_tracking_error"].as_f64().unwrap() < 1e-6,
        "{summary}"
    );
    for file in ["summary.json", "trajectories.csv", "report.html"] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
}

#[test]
fn a_ring_of_128_is_analysed_from_every_agent_within_a_generous_bound() {
    // Each agent's eliminations took most of 40 s at 128 (5 minutes at 256, release):
    // every agent of a ring now sees agent 1's analysis carried over by a rotation.
    let mut child = Command::new(env!("CARGO_BIN_EXE_phalanx"))
        .args(["analyze", "ring:128", "--all", "--json"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || serde_json::from_reader(stdout));
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while child.try_wait().unwrap().is_none() {
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            panic!("analyze ring:128 --all still runs after 120 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let v: serde_json::Value = reader.join().unwrap().expect("stdout is JSON");
    let all = v.as_array().unwrap();
    assert_eq!(all.len(), 128);
    // A rotation by one of 128 agents is an odd permutation: the determinants alternate
    // in sign, and agent 2's analysis is the one made for it alone.
    let det = |k: usize| all[k]["det_c"].as_i64().unwrap();
    assert_eq!((det(1), det(2)), (-det(0), det(0)));
    assert_eq!(
        all[1],
        json(&["analyze", "ring:128", "--agent", "2", "--json"])[0]
    );
    for r in all {
        assert_eq!(
            (r["rank_c"].as_u64(), r["rank_o"].as_u64()),
            (Some(128), Some(128))
        );
    }
    // Not a terminal: no progress lines in the way of a script.
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(err.is_empty(), "{err}");
}
