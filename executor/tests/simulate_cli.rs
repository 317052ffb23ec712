//! `phalanx simulate`'s outputs as a user runs it: `--decimate` thins trajectories.csv
//! only, and every JSON file carries its schema version.

mod common;

use std::path::Path;

fn simulate(out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "simulate",
        "--duration",
        "2",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (output, _) = common::run_to_end(&args);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        output.status.code(),
        Some(0),
        "simulate {extra:?}: {stderr}"
    );
    common::summary(out)
}

fn trajectory_rows(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
    text.lines().skip(1).map(str::to_string).collect()
}

#[test]
fn decimate_keeps_every_nth_sample_in_trajectories_and_the_summary_whole() {
    let full_dir = common::tmp_dir("sim-full");
    let thin_dir = common::tmp_dir("sim-decimate");
    let full = simulate(&full_dir, &[]);
    let thin = simulate(&thin_dir, &["--decimate", "10"]);
    // The summary uses every sample (its CPU times are measured, so they differ).
    let pairs = full["agents"].as_array().unwrap().iter();
    for (a, b) in pairs.zip(thin["agents"].as_array().unwrap()) {
        for key in [
            "samples",
            "counters",
            "steady_error_max_m",
            "steady_error_rms_m",
        ] {
            assert_eq!(a[key], b[key], "{key}");
        }
    }
    assert_eq!(full["schema_version"], latency_tools::schema::RUN_SUMMARY);
    let all = trajectory_rows(&full_dir);
    let kept = trajectory_rows(&thin_dir);
    let agents = full["agents"].as_array().unwrap().len();
    let samples = full["agents"][0]["samples"].as_u64().unwrap() as usize;
    assert_eq!(all.len(), agents * samples);
    // Samples 0, 10, 20, ... and the last (k = samples - 1), as for seed 000.
    let last_extra = usize::from(!(samples - 1).is_multiple_of(10));
    assert_eq!(kept.len(), agents * (samples.div_ceil(10) + last_extra));
    // Row j of agent i in the thin file is its row 10 j in the full one, then its last.
    let of = |rows: &[String], agent: usize| -> Vec<String> {
        rows.iter()
            .filter(|r| r.split(',').nth(1) == Some(&agent.to_string()))
            .cloned()
            .collect()
    };
    for agent in 0..agents {
        let (a, k) = (of(&all, agent), of(&kept, agent));
        let mut want: Vec<String> = a.iter().step_by(10).cloned().collect();
        if last_extra == 1 {
            want.extend(a.last().cloned());
        }
        assert_eq!(k, want, "agent {agent}");
    }
    let _ = std::fs::remove_dir_all(&full_dir);
    let _ = std::fs::remove_dir_all(&thin_dir);
}

#[test]
fn decimate_out_of_range_is_refused_naming_the_flag_and_the_range() {
    let dir = common::tmp_dir("sim-decimate-bad");
    for bad in ["0", "1000001", "-3", "x"] {
        let (output, _) = common::run_to_end(&[
            "simulate",
            "--out",
            dir.to_str().unwrap(),
            &format!("--decimate={bad}"),
        ]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "--decimate {bad}: {stderr}");
        assert!(stderr.contains("--decimate"), "{stderr}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn seed_000_simulates_sampled_and_its_report_is_rebuilt() {
    let dir = common::tmp_dir("sim-seed000");
    let out = dir.to_str().unwrap();
    let (output, _) = common::run_to_end(&[
        "simulate",
        "../scenarios/ring3-velocity-observer.toml",
        "--out",
        out,
    ]);
    assert_eq!(
        output.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = common::summary(&dir);
    assert_eq!(summary["integration"], "sampled");
    assert_eq!(summary["schema_version"], 1);
    std::fs::remove_file(dir.join("report.html")).unwrap();
    let (output, _) = common::run_to_end(&["report", out]);
    assert_eq!(
        output.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert_eq!(
        html.matches("<svg").count(),
        8,
        "tracking, spread, centre error, observer; the schedule, packet delay, lateness and CPU every model's run has"
    );
    for id in [
        "schedule",
        "packet_delay",
        "lateness_percentiles",
        "cpu_by_kind",
    ] {
        assert!(html.contains(&format!("id=\"plot-{id}\"")), "plot {id}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn seed_000_simulate_takes_duration_and_refuses_the_seed_001_flags() {
    let dir = common::tmp_dir("sim-seed000-duration");
    let out = dir.to_str().unwrap();
    let file = "../scenarios/ring3-position.toml";
    let (output, _) = common::run_to_end(&["simulate", file, "--duration", "2", "--out", out]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    let summary = common::summary(&dir);
    let duration = summary["duration_s"].as_f64().unwrap();
    assert!(
        (duration - 2.0).abs() < 0.05,
        "--duration 2 ran {duration} s: {summary}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    let (output, _) = common::run_to_end(&["simulate", file, "--mode", "active", "--out", out]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--mode"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `scenarios/ring3-velocity.toml` with its initial velocities replaced, in `dir`.
fn ring3_with_velocities(dir: &Path, velocities: &str) -> String {
    let text = std::fs::read_to_string("../scenarios/ring3-velocity.toml").unwrap();
    let text: String = text
        .lines()
        .map(|l| match l.starts_with("initial_velocities") {
            true => format!("initial_velocities = {velocities}\n"),
            false => format!("{l}\n"),
        })
        .collect();
    let file = dir.join("huge.toml");
    std::fs::write(&file, text).unwrap();
    file.to_str().unwrap().to_string()
}

#[test]
fn seed_000_with_huge_initial_velocities_ends_with_its_summary_and_notes_the_plots_it_skips() {
    // Plotters looked for the key points of a 2e308 span forever.
    let dir = common::tmp_dir("sim-seed000-huge");
    let file = ring3_with_velocities(&dir, "[1e308, -1e308, 1e308]");
    let out = dir.join("out");
    for extra in [&[][..], &["--continuous", "--duration", "2"][..]] {
        let mut args = vec!["simulate", &file, "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        let (output, _) = common::run_to_end(&args);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(0), "{extra:?}: {stderr}");
        let summary = common::summary(&out);
        assert_eq!(summary["agents"].as_array().unwrap().len(), 3);
        let html = std::fs::read_to_string(out.join("report.html")).unwrap();
        assert!(
            html.contains("Not drawn: the y values span [-1e308, 1e308]"),
            "{extra:?}: {html}"
        );
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(stdout.lines().all(|l| l.len() < 200), "{stdout}");
    }
    // --duration reaches the RK4 reference too.
    let summary = common::summary(&out);
    assert_eq!(summary["integration"], "continuous");
    assert!(
        (summary["duration_s"].as_f64().unwrap() - 2.0).abs() < 0.05,
        "{summary}"
    );
    // Finite all along: the table shows 1e301, not 302 digits.
    let file = ring3_with_velocities(&dir, "[1e300, -1e300, 1e300]");
    let (output, _) = common::run_to_end(&["simulate", &file, "--out", out.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert_eq!(output.status.code(), Some(0), "{stdout}");
    assert!(stdout.contains("e301 "), "{stdout}");
    assert!(stdout.lines().all(|l| l.len() < 200), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_simulate_prints_the_core_the_end_to_end_rate_and_the_cores_floor() {
    let (output, _) = common::run_to_end(&[
        "bench",
        "simulate",
        "--duration",
        "5",
        "--repeat",
        "1",
        "--json",
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    let j: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let rate = |key: &str| {
        let v = j[key].as_f64().unwrap_or_else(|| panic!("{key}: {j}"));
        assert!(v.is_finite() && v > 0.0, "{key} = {v}");
        v
    };
    let (core, end, floor) = (
        rate("core_agent_samples_per_s"),
        rate("end_to_end_agent_samples_per_s"),
        rate("rollout_floor_agent_samples_per_s"),
    );
    // One round: the median of the rounds' ratios is that round's, the fastest of each.
    assert!((rate("end_to_end_over_core") - end / core).abs() < 1e-9);
    let range = j["end_to_end_over_core_range"].as_array().expect("a range");
    assert_eq!(range.len(), 2, "{j}");
    for bound in range {
        let bound = bound.as_f64().expect("a number");
        assert!((bound - end / core).abs() < 1e-9, "{j}");
    }
    assert!((rate("core_over_rollout_floor") - core / floor).abs() < 1e-9);
    // The default scenario: the leader evaluates its law H + 1 = 16 times a sample, each
    // follower once, so about 6 evaluations per agent-sample.
    let evals = rate("law_evals_per_agent_sample");
    assert!((5.0..7.0).contains(&evals), "{evals}");
}
