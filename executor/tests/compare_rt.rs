//! `phalanx compare` on real runs (issue 25): two short runs of the default scenario, one
//! with `--horizon` changed, compared as a user compares them. Real-time processes, so in
//! the serialized `realtime` nextest group; nothing is timed.

mod common;

#[test]
fn two_real_runs_with_another_horizon_rule_compare_like_for_like_and_list_the_rule() {
    let dir = common::locked_dir("compare-rt");
    let run = |name: &str, extra: &[&str]| {
        let args = [&["run", "--duration", "2", "--quiet"], extra].concat();
        common::write_into(dir.join(name), &args)
    };
    let paper = run("paper", &[]);
    let minimal = run("minimal", &["--horizon", "minimal"]);
    let (o, _) = common::run_to_end(&[
        "compare",
        "--json",
        paper.to_str().unwrap(),
        minimal.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let c = &json["comparisons"][0];
    let what: Vec<&str> = c["differences"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["what"].as_str().unwrap())
        .collect();
    assert!(what.contains(&"horizon rule"), "{what:?}");
    assert_eq!(c["forced"], serde_json::json!([]));
    let rows = c["rows"].as_array().unwrap();
    for metric in [
        "lateness",
        "compute_wall",
        "cpu_executor",
        "transport_from_*",
    ] {
        assert!(
            rows.iter()
                .any(|r| r["scope"] == "all" && r["metric"] == metric),
            "{metric} compared"
        );
    }
    for r in rows {
        let verdict = r["verdict"].as_str().unwrap();
        assert!(
            ["improved", "regressed", "within_noise"].contains(&verdict),
            "{r}"
        );
        assert!(
            r["q"].as_f64().unwrap() >= r["p"].as_f64().unwrap() - 1e-12,
            "{r}"
        );
    }
    assert_eq!(c["tested"].as_u64().unwrap() as usize, rows.len());
}
