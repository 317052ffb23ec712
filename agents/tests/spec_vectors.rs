//! The values of `shared/spec/vectors.json`, computed by an independent implementation of
//! the control spec, reproduced to 1e-12.

use agents::kinematics::{Input, State, zoh_step};
use agents::laws::{Gain, LawParams, leader_law};
use agents::mapping::{f_inverse, f_map, gamma_norm_bound};
use agents::reference::Reference;
use nalgebra::Vector2;
use serde_json::Value;

fn vectors() -> Value {
    serde_json::from_str(include_str!("data/spec_vectors.json")).expect("valid JSON")
}

fn arr(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn zoh_steps_match_the_spec_vectors() {
    for case in vectors()["zoh_step"].as_array().unwrap() {
        let (x, u, next) = (arr(&case["x"]), arr(&case["u"]), arr(&case["x_next"]));
        let got = zoh_step(
            State::new(x[0], x[1], x[2]),
            Input::new(u[0], u[1]),
            case["tau_s"].as_f64().unwrap(),
            0.1,
        );
        for (g, e) in got.to_array().iter().zip(&next) {
            assert!((g - e).abs() < 1e-12, "{case}: got {got:?}");
        }
    }
}

#[test]
fn f_and_its_inverse_match_the_spec_vectors() {
    for case in vectors()["F_inverse"].as_array().unwrap() {
        let (u, mu) = (arr(&case["u"]), arr(&case["mu"]));
        let got = f_inverse(Input::new(u[0], u[1]), 0.02);
        assert!(
            (got.x - mu[0]).abs() < 1e-12 && (got.y - mu[1]).abs() < 1e-12,
            "{case}"
        );
    }
    for case in vectors()["F"].as_array().unwrap() {
        let (mu, u) = (arr(&case["mu"]), arr(&case["u"]));
        let got = f_map(
            Vector2::new(mu[0], mu[1]),
            0.02,
            10.0,
            gamma_norm_bound(0.02, 10.0),
        );
        assert!(
            (got.input.v - u[0]).abs() < 1e-12 && (got.input.w - u[1]).abs() < 1e-12,
            "{case}: {got:?}"
        );
        assert_eq!(got.clipped, case["clipped"].as_bool().unwrap());
    }
}

#[test]
fn leader_law_matches_the_spec_vectors() {
    let p = LawParams::new(0.02, 0.1, 10.0);
    let r = Reference::figure_eight();
    for case in vectors()["leader_law"].as_array().unwrap() {
        let (x, k, u) = (arr(&case["x"]), arr(&case["K"]), arr(&case["u"]));
        let (t, ts) = (
            case["t_s"].as_f64().unwrap(),
            case["ts_s"].as_f64().unwrap(),
        );
        let got = leader_law(
            &p,
            Gain { kx: k[0], ky: k[1] },
            State::new(x[0], x[1], x[2]),
            case["w_prev"].as_f64().unwrap(),
            t >= ts,
            r.at(t, ts),
            r.at(t + 0.02, ts),
        );
        assert!(
            (got.input.v - u[0]).abs() < 1e-12 && (got.input.w - u[1]).abs() < 1e-12,
            "{case}: {got:?}"
        );
    }
}
