//! `phalanx compare` as a user runs it: on simulations of the default scenario, their
//! verdicts, `compare.json`, `compare.html`, baselines and exit codes (0, 2 for runs not
//! like for like or bad input, 3 for `--fail-on-regression` on a real regression).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// Simulations shared by the tests, made once: the default scenario twice, once in
/// observer mode (the iterated observers: a real CPU cost where active prediction has
/// none), and seed 000's ring (another model, period and topology).
struct Sims {
    a: PathBuf,
    a_again: PathBuf,
    observer: PathBuf,
    ring: PathBuf,
}

fn sims() -> &'static Sims {
    static SIMS: OnceLock<Sims> = OnceLock::new();
    SIMS.get_or_init(|| {
        let root = common::tmp_dir("compare-sims");
        let sim = |name: &str, extra: &[&str]| -> PathBuf {
            let args = [&["simulate", "--duration", "4"], extra].concat();
            common::write_into(root.join(name), &args)
        };
        let ring = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenarios/ring3-velocity.toml"
        );
        Sims {
            a: sim("a", &[]),
            a_again: sim("a-again", &[]),
            observer: sim("observer", &["--mode", "observer"]),
            ring: sim("ring", &[ring]),
        }
    })
}

fn compare(args: &[&Path], flags: &[&str]) -> (Output, serde_json::Value) {
    let mut all: Vec<&str> = vec!["compare", "--json"];
    all.extend(args.iter().map(|p| p.to_str().unwrap()));
    all.extend_from_slice(flags);
    let (o, _) = common::run_to_end(&all);
    let json = serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null);
    (o, json)
}

fn rows(json: &serde_json::Value) -> &Vec<serde_json::Value> {
    json["comparisons"][0]["rows"].as_array().expect("rows")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn identical_inputs_are_within_noise_everywhere_and_exit_0() {
    let s = sims();
    let (o, json) = compare(&[&s.a, &s.a], &["--fail-on-regression"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let c = &json["comparisons"][0];
    assert_eq!(c["method"], "bootstrap over intervals");
    assert!(rows(&json).len() > 100, "{}", rows(&json).len());
    assert_eq!(c["tested"].as_u64().unwrap() as usize, rows(&json).len());
    for r in rows(&json) {
        assert_eq!(r["verdict"], "within_noise", "{r}");
        assert_eq!(r["ratio"], 1.0, "{r}");
    }
    // Every metric of the issue, overall and per agent, at every statistic, and the rates.
    let has = |scope: &str, metric: &str, stat: &str| {
        rows(&json)
            .iter()
            .any(|r| r["scope"] == scope && r["metric"] == metric && r["stat"] == stat)
    };
    for metric in [
        "lateness",
        "transport_from_*",
        "age_from_*",
        "compute_wall",
        "cpu_total",
        "cpu_law",
    ] {
        for stat in ["p50", "p90", "p99", "p99.9", "max"] {
            assert!(has("all", metric, stat), "{metric} {stat}");
        }
    }
    assert!(has("a1", "transport_from_0", "p99"));
    assert!(has("a2", "age_from_0", "max"));
    assert!(has("all", "deadline_miss_rate", "rate") && has("a0", "drop_rate", "rate"));
    let notes = c["notes"].to_string();
    assert!(
        notes.contains("Benjamini-Hochberg") && notes.contains("too few"),
        "{notes}"
    );
}

#[test]
fn two_identical_simulations_agree_on_every_virtual_time_metric() {
    // CPU times are measured on the box and differ from one simulation to the next; the
    // rest is virtual time and the same seed.
    let s = sims();
    let (o, json) = compare(&[&s.a, &s.a_again], &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let virtual_time = rows(&json)
        .iter()
        .filter(|r| !r["metric"].as_str().unwrap().starts_with("cpu_"));
    let mut n = 0;
    for r in virtual_time {
        assert_eq!(r["verdict"], "within_noise", "{r}");
        assert_eq!(r["a"], r["b"], "{r}");
        n += 1;
    }
    assert!(n > 50, "{n}");
    assert_eq!(json["comparisons"][0]["differences"], serde_json::json!([]));
}

#[test]
fn a_real_regression_fails_with_exit_3_and_the_difference_is_listed() {
    let s = sims();
    let (o, json) = compare(
        &[&s.a, &s.observer],
        &["--fail-on-regression", "--watch", "cpu_observer"],
    );
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(stderr(&o).contains("cpu_observer"), "{}", stderr(&o));
    let c = &json["comparisons"][0];
    let mode = c["differences"]
        .as_array()
        .unwrap()
        .iter()
        .find(|d| d["what"] == "mode")
        .expect("mode listed");
    assert_eq!(
        (mode["a"].as_str(), mode["b"].as_str()),
        (Some("active"), Some("observer"))
    );
    // --mode changes the effective scenario: its content hash (summary.json's
    // scenario_hash) differs too.
    let hashed = |c: &serde_json::Value| {
        let d = c["differences"].as_array().unwrap();
        d.iter().any(|d| d["what"] == "scenario (content hash)")
    };
    assert!(hashed(c), "{c}");
    let (_, same) = compare(&[&s.a, &s.a_again], &[]);
    assert!(!hashed(&same["comparisons"][0]), "{same}");
    let observer: Vec<_> = rows(&json)
        .iter()
        .filter(|r| r["scope"] == "all" && r["metric"] == "cpu_observer")
        .collect();
    assert_eq!(observer.len(), 5);
    for r in observer {
        assert_eq!(r["verdict"], "regressed", "{r}");
        assert!(
            r["ratio"].is_null() && r["b"].as_f64().unwrap() > 0.0,
            "{r}"
        );
    }
    // Without the gate the same comparison succeeds.
    let (o, _) = compare(&[&s.a, &s.observer], &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

#[test]
fn runs_not_like_for_like_are_refused_with_exit_2_unless_forced() {
    let s = sims();
    let (o, _) = compare(&[&s.a, &s.ring], &[]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    for says in [
        "model",
        "double-integrator",
        "unicycle",
        "period",
        "topology",
        "--force",
    ] {
        assert!(e.contains(says), "{says}: {e}");
    }
    let (o, json) = compare(&[&s.a, &s.ring], &["--force"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let forced = json["comparisons"][0]["forced"].to_string();
    assert!(forced.contains("model"), "{forced}");
}

#[test]
fn bad_input_is_exit_2_naming_the_file_and_the_fix() {
    let s = sims();
    let dir = common::tmp_dir("compare-bad");
    let missing = dir.join("nothing-here");
    let (o, _) = compare(&[&s.a, &missing], &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("nothing-here"), "{}", stderr(&o));
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let (o, _) = compare(&[&s.a, &empty], &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no summary.json"), "{}", stderr(&o));
    let broken = dir.join("broken");
    std::fs::create_dir_all(&broken).unwrap();
    std::fs::copy(s.a.join("summary.json"), broken.join("summary.json")).unwrap();
    std::fs::write(broken.join("histograms.hlog"), "not a log\n").unwrap();
    let (o, _) = compare(&[&s.a, &broken], &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("histograms.hlog"), "{}", stderr(&o));
    let (o, _) = compare(&[&s.a], &[]);
    assert_eq!(o.status.code(), Some(2));
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let (o, _) = compare(&[&s.a, &s.a], &["--out", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not a directory"), "{}", stderr(&o));
    let (o, _) = compare(&[&s.a, &s.a], &["--alpha", "2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--alpha"), "{}", stderr(&o));
}

#[test]
fn several_runs_per_side_compare_across_runs_and_say_when_too_few() {
    let s = sims();
    let (o, _) = common::run_to_end(&[
        "compare",
        "--json",
        "--a",
        s.a.to_str().unwrap(),
        s.a_again.to_str().unwrap(),
        "--b",
        s.observer.to_str().unwrap(),
        s.observer.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let c = &json["comparisons"][0];
    assert_eq!(c["method"], "Mann-Whitney U across runs");
    assert!(c["notes"].to_string().contains("too few"), "{}", c["notes"]);
    // Two runs against two can never reach the level: no verdict but noise.
    for r in rows(&json) {
        assert_eq!(r["verdict"], "within_noise", "{r}");
    }
}

#[test]
fn out_writes_compare_json_and_an_html_page_with_one_plot_per_metric() {
    let s = sims();
    let out = common::tmp_dir("compare-out");
    let (o, _) = common::run_to_end(&[
        "compare",
        s.a.to_str().unwrap(),
        s.observer.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("regressed") && table.contains("mode"),
        "{table}"
    );
    assert!(!table.contains('\x1b'), "no colour off a terminal");
    let json = phalanx_tests::process::read_json(&out.join("compare.json"));
    let curves = json["curves"].as_object().unwrap();
    assert!(curves.contains_key("cpu_total") && curves.contains_key("age_from_*"));
    let html = std::fs::read_to_string(out.join("compare.html")).unwrap();
    assert_eq!(html.matches("<svg").count(), curves.len());
    assert!(html.contains("99.99 %") && html.contains("class=\"regressed\""));
}

#[test]
fn a_saved_baseline_is_compared_and_gates_the_next_simulation() {
    let cwd = common::tmp_dir("compare-baseline");
    let sim = |extra: &[&str]| -> Output {
        Command::new(env!("CARGO_BIN_EXE_phalanx"))
            .args(["simulate", "--duration", "3"])
            .args(extra)
            .current_dir(&cwd)
            .output()
            .unwrap()
    };
    let o = sim(&["--out", "out/first", "--save-baseline", "main"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for kept in ["summary.json", "histograms.hlog"] {
        assert!(
            cwd.join("out/baselines/main").join(kept).is_file(),
            "{kept}"
        );
    }
    let o = sim(&[
        "--out",
        "out/second",
        "--baseline",
        "main",
        "--fail-on-regression",
        "--watch",
        "lateness,age,transport",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("within noise"));
    let o = sim(&[
        "--out",
        "out/third",
        "--mode",
        "observer",
        "--baseline",
        "main",
        "--fail-on-regression",
        "--watch",
        "cpu_observer",
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let o = sim(&["--out", "out/fourth", "--baseline", "nope"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("--save-baseline nope"),
        "{}",
        stderr(&o)
    );
    // The RK4 reference of seed 000 has no timing to keep or compare.
    let ring = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/ring3-velocity.toml");
    let o = sim(&[
        ring.to_str().unwrap(),
        "--continuous",
        "--out",
        "out/rk4",
        "--save-baseline",
        "rk4",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--save-baseline with --continuous"),
        "{}",
        stderr(&o)
    );
    assert!(!cwd.join("out/baselines/rk4").exists());
}
