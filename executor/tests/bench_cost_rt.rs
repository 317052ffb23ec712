//! `phalanx bench cost --worst-case` on real processes (issue 6). It starts SCHED_FIFO
//! processes, so it is in the serialized `realtime` nextest group (binary name ending in
//! `_rt`). Nothing here is timed.
//!
//! Worst case on chain:3 (0 -> 1 -> 2, depths d = (3, 2, 1)), offsets 0, every delay
//! exactly M T, paper horizons H = ((d+1) M for agents with followers, 0 for the leaf):
//! - active: agent i evaluates its law once for its input and once per horizon step, and
//!   takes one ZOH step per horizon step; shifting a parent's entries costs nothing when
//!   instants align, except the last step, which reads past the parent's last entry by
//!   one full period. Laws (1 + 4M, 1 + 3M, 1), ZOH steps (4M, 3M + 1, 0).
//! - observer: agent 1 knows the leader M T late and re-runs its law to t (M laws, M ZOH
//!   steps), then reads it at t + T (one more step); agent 2 knows agent 1 M T late and the
//!   leader, relayed, 2 M T late. Its own law needs agent 1 at t and t + T, agent 1's law at
//!   t needs the leader up to t + T, so both are re-run to t: the leader 2M laws and steps,
//!   agent 1 M laws and steps, one more step each to read t + T. Laws `1 + M * sum of the
//!   ancestors' hops`, (1, M + 1, 3M + 1), ZOH steps (0, M + 1, 3M + 2).
//!
//! So the leaf of chain:3 evaluates more laws per sample under the observer (3M + 1)
//! than under active prediction (1): it reconstructs both ancestors, where active
//! prediction hands it their predictions ready-made. The medians are compared, not the
//! means: a stall of the machine (tens of ms on a loaded VM) disturbs a few samples.

mod common;

const M: u32 = 1;

use common::{assert_no_leftovers, locked_dir, run_to_end};
use phalanx_tests::process::cli;

/// Runs the bench once; returns its records and checks it left nothing behind.
fn bench(out: &std::path::Path) -> Vec<serde_json::Value> {
    let line = format!(
        "bench cost --topologies chain --sizes 3 --M {M} --worst-case --json --duration 1 --out {{}}"
    );
    let (output, pid) = run_to_end(&cli(&line, &[&out]));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "bench cost failed: {stderr}");
    assert_no_leftovers(pid, "");
    let records: Vec<serde_json::Value> = serde_json::from_slice(&output.stdout)
        .unwrap_or_else(|e| panic!("--json is a list of records: {e}; stderr: {stderr}"));
    let on_disk: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(out.join("cost.json")).unwrap()).unwrap();
    assert_eq!(on_disk, records, "cost.json holds what --json printed");
    assert!(out.join("cost_ratio.svg").is_file());
    assert!(out.join("cost_error.svg").is_file());
    records
}

fn list(r: &serde_json::Value, key: &str) -> Vec<u64> {
    r[key]
        .as_array()
        .unwrap_or_else(|| panic!("{key} is a list"))
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect()
}

fn record<'a>(records: &'a [serde_json::Value], mode: &str) -> &'a serde_json::Value {
    records
        .iter()
        .find(|r| r["mode"] == mode)
        .unwrap_or_else(|| panic!("a record for mode {mode}"))
}

#[test]
fn worst_case_counts_are_identical_across_runs_and_the_leaf_pays_more_under_the_observer() {
    let dir = locked_dir("bench-cost");
    let first = bench(&dir.join("first"));
    let second = bench(&dir.join("second"));
    for records in [&first, &second] {
        assert_eq!(records.len(), 2, "one record per mode");
        for r in records {
            assert_eq!(r["topology"], "chain");
            assert_eq!(r["n"], 3);
            assert_eq!(r["M"], M);
            for key in [
                "law_evals_per_sample",
                "zoh_steps_per_sample",
                "cpu_ns_per_sample",
            ] {
                let v = r[key].as_array().unwrap();
                assert_eq!(v.len(), 3, "{key}: one entry per agent");
                assert!(v.iter().all(|x| x.as_f64().unwrap() >= 0.0), "{key}");
            }
            assert!(r["cpu_ns_per_sample"][0].as_f64().unwrap() > 0.0);
            assert_eq!(r["schema_version"], 2);
            assert_eq!(r["mismatch"], serde_json::json!([1.0, 1.0]));
            let per_agent = r["steady_error_rms_m_per_agent"].as_array().unwrap();
            assert_eq!(per_agent.len(), 3);
            let (rms, max) = (
                r["steady_error_rms_m"].as_f64().unwrap(),
                r["steady_error_max_m"].as_f64().unwrap(),
            );
            assert!(rms.is_finite() && rms <= max && max < 0.05, "{rms} {max}");
        }
        // The observer reproduces the active inputs, so the errors too.
        let rms = |mode| {
            record(records, mode)["steady_error_rms_m"]
                .as_f64()
                .unwrap()
        };
        assert!((rms("active") - rms("observer")).abs() <= 1e-9);
    }
    // Issue 6: worst-case counts are identical across runs.
    for mode in ["active", "observer"] {
        for key in ["law_evals_per_sample_median", "zoh_steps_per_sample_median"] {
            assert_eq!(
                list(record(&first, mode), key),
                list(record(&second, mode), key),
                "{mode} {key}"
            );
        }
    }
    // And they are what the maths says (see the top of this file).
    let m = u64::from(M);
    let (a, o) = (record(&first, "active"), record(&first, "observer"));
    assert_eq!(
        list(a, "law_evals_per_sample_median"),
        [1 + 4 * m, 1 + 3 * m, 1]
    );
    assert_eq!(
        list(a, "zoh_steps_per_sample_median"),
        [4 * m, 3 * m + 1, 0]
    );
    assert_eq!(
        list(o, "law_evals_per_sample_median"),
        [1, m + 1, 3 * m + 1]
    );
    assert_eq!(
        list(o, "zoh_steps_per_sample_median"),
        [0, m + 1, 3 * m + 2]
    );
    let last = |r: &serde_json::Value| list(r, "law_evals_per_sample_median")[2];
    assert!(last(o) > last(a));
    std::fs::remove_dir_all(&dir).unwrap();
}
