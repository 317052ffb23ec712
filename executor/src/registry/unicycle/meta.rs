//! What the report needs to know about a scenario besides the records.

use agents::plan::Plan;
use agents::preflight::Preflight;
use agents::scenario::Scenario;
use latency_tools::{GainNorms, RunMeta};

/// The report's description of a run of `scenario` with plant clock `plant_clock`
/// (`"virtual"`, `"ideal"` or `"wall"`).
pub fn run_meta(scenario: &Scenario, preflight: &Preflight, plant_clock: &str) -> RunMeta {
    let p = &scenario.plan;
    let mut meta = RunMeta::new(&scenario.name, p.mode, p.law.period_s, p.m as u32);
    meta.scenario_file =
        (scenario.source != agents::scenario::DEFAULT_SOURCE).then(|| scenario.source.clone());
    meta.horizon_rule = p.horizon_rule.as_str().into();
    meta.seed = scenario.network.seed;
    meta.duration_s = Plan::seconds(scenario.duration_ns);
    meta.steady_after_s = scenario.steady_after_s;
    meta.condition_26_a_priori = preflight.condition_26_a_priori;
    meta.condition_26_a_priori_ok = preflight.condition_26_a_priori < 1.0;
    meta.gains = p
        .gains
        .iter()
        .map(|g| GainNorms::diag(g.kx, g.ky))
        .collect();
    meta.v_star_mps = preflight.v_star_mps;
    meta.v_peak_mps = preflight.v_peak_mps;
    meta.plant_clock = plant_clock.into();
    meta.late_classes = scenario.late.into();
    let ts = p.ts_s();
    let end = Plan::seconds(scenario.duration_ns);
    let steps = 2000;
    meta.reference = (0..=steps)
        .map(|k| {
            let t = end * k as f64 / steps as f64;
            let r = p.reference.at(t, ts);
            (t, r.x, r.y)
        })
        .collect();
    meta
}
