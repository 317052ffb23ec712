//! Seed 000 in the benchmarks: the ring `bench scale --model double-integrator` runs.
//! Its packet is sent as it is (the default [`super::Executable::bench_body`]).

/// A ring of `n` double integrators (`model = "double-integrator"`) at `rate_hz`, no
/// added delay, spread offsets, for `duration_s`: velocity consensus (8) tracking a
/// constant reference with the saturated law (29).
pub(super) fn ring_scenario(n: usize, rate_hz: f64, duration_s: f64) -> String {
    let positions: Vec<String> = (0..n).map(|i| format!("{:.3}", i as f64 * 0.5)).collect();
    let velocities: Vec<String> = (0..n)
        .map(|i| format!("{:.3}", (i as f64 * 0.7).sin()))
        .collect();
    format!(
        r#"model = "double-integrator"
name = "ring{n}-{rate_hz}hz"
graph = "ring:{n}"
consensus = "velocity"
gain = 1.0
saturation = 1.0
duration_s = {duration_s:?}
dt_s = {period_s:?}
initial_positions = [{positions}]
initial_velocities = [{velocities}]
[reference]
kind = "constant"
value = 0.5
[offsets]
policy = "spread"
"#,
        period_s = 1.0 / rate_hz,
        positions = positions.join(", "),
        velocities = velocities.join(", "),
    )
}

#[cfg(test)]
mod tests {
    use agents::agent::Model as _;
    use agents::laplacian::sampled::DoubleIntegrator;
    use agents::scenario::Overrides;

    use super::super::Executable;
    use crate::scenario_file::ScenarioText;

    #[test]
    fn the_ring_is_a_seed_000_scenario_of_n_agents_at_the_rate() {
        let text = DoubleIntegrator::scale_scenario(4, 200.0, 1.5).unwrap();
        let st = ScenarioText {
            name: "ring.toml".into(),
            text,
        };
        let p = DoubleIntegrator::process(&st, &Overrides::default()).unwrap();
        assert_eq!(p.model.agents(), 4);
        assert_eq!(p.model.period_ns(), 5_000_000);
        assert_eq!(p.duration_ns, 1_500_000_000);
    }
}
