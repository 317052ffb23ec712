//! Seeded synthetic runs where the truth is known: the calibration of the verdicts.

use std::collections::BTreeMap;
use std::path::PathBuf;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::input::RunData;
use super::stats::Counts;
use super::{Settings, Side, Verdict, compare};

/// A standard normal draw (Box-Muller).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let (u1, u2): (f64, f64) = (rng.random_range(f64::EPSILON..1.0), rng.random());
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// One run of one agent: `intervals` 1 s intervals of `per_interval` lateness values
/// (median `median_us`), and `misses` deadline misses among them.
fn run(
    rng: &mut ChaCha8Rng,
    median_us: f64,
    (intervals, per_interval): (usize, usize),
    misses: u64,
) -> RunData {
    let mut lateness = Vec::new();
    for i in 0..intervals {
        // Lognormal values in ns (shape 0.5: a latency's long right tail), at the
        // resolution of the runs' histograms (3 significant digits: 1024 buckets a power
        // of two, each value as its bucket's highest).
        let counts: Counts = (0..per_interval)
            .map(|_| {
                let ns = (median_us * 1000.0 * (0.5 * normal(rng)).exp()) as u64;
                let shift = (63 - ns.max(1).leading_zeros()).saturating_sub(10);
                ((ns >> shift << shift) + (1 << shift) - 1, 1)
            })
            .collect();
        lateness.push((i as f64, super::metrics::merged(counts)));
    }
    let samples = (intervals * per_interval) as u64;
    let summary = serde_json::json!({
        "model": "synthetic", "T_s": 0.01,
        "agents": [{"id": 0, "counters": {
            "samples": samples, "deadline_misses": misses, "drops": 0, "packets_delivered": samples
        }}]
    });
    RunData {
        dir: PathBuf::from("synthetic"),
        summary,
        intervals: BTreeMap::from([("a0.lateness".to_string(), lateness)]),
        scenario_hash: None,
    }
}

fn side(runs: Vec<RunData>) -> Side {
    Side {
        label: "synthetic".into(),
        runs,
    }
}

fn quick() -> Settings {
    Settings {
        resamples: 100,
        ..Settings::default()
    }
}

#[test]
fn the_synthetic_values_are_those_a_histogram_records() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let r = run(&mut rng, 50.0, (3, 500), 0);
    let mut h = crate::recorder::new_histogram();
    for (_, counts) in &r.intervals["a0.lateness"] {
        for &(v, c) in counts {
            h.record_n(v, c).unwrap();
            assert_eq!(h.highest_equivalent(v), v);
        }
    }
    assert_eq!(h.len(), 1500);
}

#[test]
fn two_sides_from_one_distribution_are_within_noise_in_at_least_90_percent_of_trials() {
    let mut rng = ChaCha8Rng::seed_from_u64(25);
    let trials: u64 = 200;
    let mut clean = 0;
    for trial in 0..trials {
        let misses = rng.random_range(0..20);
        let a = run(&mut rng, 50.0, (20, 100), misses);
        let b = run(&mut rng, 50.0, (20, 100), misses);
        let settings = Settings {
            seed: trial,
            ..quick()
        };
        let report = compare(&[side(vec![a]), side(vec![b])], &settings).unwrap();
        let rows = &report.comparisons[0].rows;
        assert_eq!(
            rows.len(),
            5 + 2,
            "lateness and two rates, once for one agent"
        );
        clean += usize::from(rows.iter().all(|r| r.verdict == Verdict::WithinNoise));
    }
    assert!(clean * 100 >= trials as usize * 90, "{clean} of {trials}");
}

#[test]
fn a_20_percent_shift_with_5_runs_per_side_and_5_percent_spread_is_called_in_95_percent() {
    let mut rng = ChaCha8Rng::seed_from_u64(2025);
    let trials: usize = 100;
    let mut called = 0;
    for trial in 0..trials {
        // Run-to-run spread of the p99 a run measures: 5 % (coefficient of variation), of
        // which its 5000 values' own sampling error is 2.6 % (sqrt(0.99 0.01 / 5000) /
        // phi(2.326) times the shape 0.5), the rest each run's scale, drawn with 4.2 %.
        let runs = |shift: f64, rng: &mut ChaCha8Rng| -> Vec<RunData> {
            (0..5)
                .map(|_| {
                    let scale = 1.0 + 0.042 * normal(rng);
                    run(rng, 50.0 * shift * scale, (10, 500), 0)
                })
                .collect()
        };
        let a = runs(1.0, &mut rng);
        let b = runs(1.2, &mut rng);
        let settings = Settings {
            seed: trial as u64,
            ..quick()
        };
        let report = compare(&[side(a), side(b)], &settings).unwrap();
        let c = &report.comparisons[0];
        assert_eq!(c.method, "Mann-Whitney U across runs");
        let p99 = c
            .rows
            .iter()
            .find(|r| r.scope == "all" && r.metric == "lateness" && r.stat == "p99")
            .unwrap();
        called += usize::from(p99.verdict == Verdict::Regressed);
    }
    assert!(called * 100 >= trials * 95, "{called} of {trials}");
}

#[test]
fn a_miss_rate_from_half_a_percent_to_one_and_a_half_over_100000_samples_is_called() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    // 1000 intervals of 100 samples: 10^5 samples per side.
    let a = run(&mut rng, 50.0, (1000, 100), 500);
    let b = run(&mut rng, 50.0, (1000, 100), 1500);
    let report = compare(&[side(vec![a]), side(vec![b])], &quick()).unwrap();
    let rate = report.comparisons[0]
        .rows
        .iter()
        .find(|r| r.scope == "all" && r.metric == "deadline_miss_rate")
        .unwrap();
    assert_eq!(rate.verdict, Verdict::Regressed, "{rate:?}");
    assert!((rate.estimate.ratio.unwrap() - 3.0).abs() < 1e-9);
    let [lo, hi] = rate.estimate.ci.unwrap();
    assert!(lo > 2.5 && hi < 3.6, "{lo} {hi}");
}
