//! The `[platoon]` table: the embedded default parses, bad values name their field, and
//! the packet and the driveline behave as the model's docs say.

use agents::agent::{Body, BodyError};
use platoon::{DEFAULT_SCENARIO, PlatoonBody, PlatoonTable, Vehicle};

/// The `[platoon]` table of a scenario's text, checked, as the model reads it.
fn table(text: &str) -> anyhow::Result<PlatoonTable> {
    let st = executor::api::ScenarioText { name: "t.toml".into(), text: text.into() };
    let t: PlatoonTable = st.model_table("platoon")?;
    t.validate()?;
    Ok(t)
}

#[test]
fn the_embedded_default_is_eight_vehicles_with_age_compensation() {
    let t = table(DEFAULT_SCENARIO).unwrap();
    assert_eq!(t.vehicles, 8);
    assert!(t.compensate_age);
}

#[test]
fn bad_values_name_their_field() {
    for (line, field) in [
        ("vehicles = 1", "platoon.vehicles = 1"),
        ("headway_s = -0.5", "platoon.headway_s = -0.5"),
        ("lag_s = nan", "platoon.lag_s = NaN"),
        ("kd = -1.0", "platoon.kd = -1.0"),
        ("speed_profile = [[1.0, 20.0], [1.0, 15.0]]", "platoon.speed_profile"),
        ("speed_profile = []", "platoon.speed_profile"),
    ] {
        let key = line.split(' ').next().unwrap();
        let text = DEFAULT_SCENARIO
            .lines()
            .map(|l| if l.starts_with(&format!("{key} =")) { line } else { l });
        let e = table(&text.collect::<Vec<_>>().join("\n")).unwrap_err();
        assert!(e.to_string().starts_with(field), "{line}: {e}");
    }
    let e = table("[platoon]\nheadway = 0.5\n").unwrap_err().to_string();
    assert!(e.starts_with("t.toml: line 2: `headway = 0.5`: unknown field `headway`"), "{e}");
}

#[test]
fn a_packet_with_a_number_that_is_not_finite_is_refused() {
    let vehicle = Vehicle { position: 1.0, speed: 20.0, acceleration: 0.0 };
    let mut b = PlatoonBody { vehicle, planned: -1.0 };
    assert_eq!(b.check(), Ok(()));
    b.vehicle.speed = f64::INFINITY;
    assert_eq!(b.check(), Err(BodyError::NotFinite { field: "vehicle" }));
    assert_eq!(std::mem::size_of::<PlatoonBody>(), 32);
}

#[test]
fn the_driveline_step_is_exact_for_a_held_command() {
    let v = Vehicle { position: 0.0, speed: 20.0, acceleration: 1.0 };
    let (lag, u, t) = (0.1, -3.0, 0.05);
    // Fine explicit integration of tau a' = u - a, v' = a, x' = v.
    let mut x = v;
    let steps = 100_000;
    let h = t / steps as f64;
    for _ in 0..steps {
        x = Vehicle {
            position: x.position + h * x.speed + 0.5 * h * h * x.acceleration,
            speed: x.speed + h * x.acceleration,
            acceleration: x.acceleration + h * (u - x.acceleration) / lag,
        };
    }
    let exact = v.held(u, lag, t);
    assert!((exact.position - x.position).abs() < 1e-6, "{exact:?} vs {x:?}");
    assert!(
        (exact.speed - x.speed).abs() < 1e-5 && (exact.acceleration - x.acceleration).abs() < 1e-4
    );
    // Two holds of the same command are one hold.
    let twice = v.held(u, lag, t / 2.0).held(u, lag, t / 2.0);
    assert!((twice.position - exact.position).abs() < 1e-12);
}

/// Every file in `invalid-scenarios/` with its `# expect:` line.
fn invalid_scenarios() -> Vec<(String, String, String)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("invalid-scenarios");
    let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    files
        .iter()
        .map(|p| {
            let text = std::fs::read_to_string(p).unwrap();
            let expect = text.lines().next().and_then(|l| l.strip_prefix("# expect: ")).unwrap();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                expect.to_string(),
                text.clone(),
            )
        })
        .collect()
}

#[test]
fn every_invalid_platoon_scenario_is_refused_naming_its_field() {
    let files = invalid_scenarios();
    assert!(files.len() >= 8);
    for (name, expect, text) in files {
        // The model's table and the shared ones, as every command reads them.
        let st = executor::api::ScenarioText { name: name.clone(), text };
        let read = executor::model_and_tables::<platoon::Platoon>(&st, &Default::default());
        let e = format!("{:#}", read.err().unwrap_or_else(|| panic!("{name} was accepted")));
        assert!(e.contains(&expect), "{name}: `{e}` lacks `{expect}`");
    }
}
