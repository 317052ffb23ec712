//! Every unicycle scenario shipped in `scenarios/` converges: steady errors below 1 mm.

use agents::instrument::NoClock;
use agents::scenario;
use agents::unicycle::sim::simulate;

#[test]
fn every_shipped_scenario_reaches_a_steady_error_below_a_millimetre() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios");
    let mut checked = 0;
    let mut files: Vec<(std::path::PathBuf, String)> = vec![(
        scenario::DEFAULT_SOURCE.into(),
        scenario::DEFAULT_TOML.into(),
    )];
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) == Some("toml") {
            let text = std::fs::read_to_string(&path).unwrap();
            files.push((path, text));
        }
    }
    for (path, text) in files {
        if text.contains("double-integrator") {
            continue;
        }
        let s = scenario::parse(&path.display().to_string(), &text).unwrap();
        let n = s.plan.agents() as i64;
        let offsets = (0..n).map(|i| (i * 7_919_000) % s.plan.period_ns).collect();
        let out = simulate(&s.sim_config(offsets), &NoClock);
        let after = (s.steady_after_s * 1e9) as i64;
        for r in &out.records.records {
            let worst = r
                .samples
                .iter()
                .filter(|x| x.t_ns >= after)
                .map(|x| x.error[0].hypot(x.error[1]))
                .fold(0.0, f64::max);
            assert!(
                worst < 1e-3,
                "{}: agent {} steady error {worst} m",
                path.display(),
                r.samples[0].agent
            );
            assert!(
                r.samples.iter().all(|x| !x.horizon_miss),
                "{}: horizon miss",
                path.display()
            );
        }
        checked += 1;
    }
    assert!(checked >= 9, "only {checked} scenarios found in {dir}");
}
