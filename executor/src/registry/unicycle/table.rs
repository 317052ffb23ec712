//! Seed 001's tables of a run or simulation, from its summary: per agent its depth,
//! horizon, tracking and prediction errors and work per sample; condition (26) and the
//! heading limit.

/// The summary's table ([`table`]) printed.
pub fn print_table(s: &latency_tools::RunSummary) {
    out!("{}", table(s));
}

fn mm(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{:.4}", v * 1e3))
}

/// The per-agent table: depth, horizon, errors, evaluations per sample; condition (26)
/// and the heading limit.
pub fn table(s: &latency_tools::RunSummary) -> String {
    use std::fmt::Write as _;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "{} | mode {} | horizon rule {} | T = {} ms | M = {} | steady after {:.2} s",
        s.scenario,
        s.mode,
        s.horizon_rule,
        s.period_s * 1e3,
        s.m,
        s.steady_after_s
    );
    let _ = writeln!(
        t,
        "{:>5} {:>5} {:>7} {:>14} {:>14} {:>14} {:>9} {:>11} {:>10}",
        "agent",
        "depth",
        "horizon",
        "steady max mm",
        "steady rms mm",
        "pred. err mm",
        "h. misses",
        "laws/sample",
        "zoh/sample"
    );
    for a in &s.agents {
        let _ = writeln!(
            t,
            "{:>5} {:>5} {:>7} {:>14} {:>14} {:>14} {:>9} {:>11.2} {:>10.2}",
            a.id,
            a.depth,
            a.horizon,
            mm(a.steady_error_max_m),
            mm(a.steady_error_rms_m),
            mm(a.prediction_error_max_m),
            a.horizon_misses,
            a.law_evals_per_sample_mean,
            a.zoh_steps_per_sample_mean
        );
    }
    let c = &s.condition_26;
    let _ = writeln!(
        t,
        "condition (26): a priori {:.4}{}, measured max {}",
        c.a_priori,
        if c.a_priori_ok {
            " < 1"
        } else {
            " >= 1 (fails)"
        },
        c.measured_max.map_or("-".into(), |v| format!("{v:.4}"))
    );
    let _ = writeln!(
        t,
        "heading limit: peak speed {:.2} m/s, V* = {:.2} m/s",
        s.heading_limit.v_peak_mps, s.heading_limit.v_star_mps
    );
    t
}
