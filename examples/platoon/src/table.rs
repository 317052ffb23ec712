//! The scenario's `[platoon]` table: every key required (a missing one is named), each
//! value checked with its field named.

use serde::Deserialize;

/// The embedded default scenario (`platoon run` without a file).
pub const DEFAULT_SCENARIO: &str = include_str!("default.toml");

/// `[platoon]`: the driveline and headway of Ploeg et al. (2011) in the default, with
/// gains for a settling time of a few seconds.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlatoonTable {
    pub vehicles: usize,
    /// L: vehicle length, m.
    pub length_m: f64,
    /// r: standstill distance, m.
    pub standstill_m: f64,
    /// h: time headway, s.
    pub headway_s: f64,
    /// tau: driveline lag, s.
    pub lag_s: f64,
    pub kp: f64,
    pub kd: f64,
    pub kff: f64,
    /// k_v of the leader's speed tracking, 1/s.
    pub leader_gain: f64,
    pub accel_mps2: f64,
    pub brake_mps2: f64,
    /// The leader's reference speed: `[t_s, speed]` points, times increasing.
    pub speed_profile: Vec<[f64; 2]>,
    /// Extrapolate each packet to the receiver's instant (off: use it as it is).
    pub compensate_age: bool,
}

/// A value of `[platoon]` out of its range (the executor names the file, and the line
/// of a key that is missing, unknown or of the wrong type).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("platoon.{field} = {value}: {expected}")]
pub struct TableError {
    pub field: &'static str,
    pub value: String,
    pub expected: &'static str,
}

impl PlatoonTable {
    /// Checks every value; the error names the field, the value and what is valid.
    pub fn validate(&self) -> Result<(), TableError> {
        let bad = |field, value: &dyn std::fmt::Debug, expected| {
            let value = format!("{value:?}");
            Err(TableError { field, value, expected })
        };
        if !(2..=64).contains(&self.vehicles) {
            return bad("vehicles", &self.vehicles, "a leader and 1 to 63 followers: 2..=64");
        }
        let t = self;
        let gt0 =
            [t.length_m, t.headway_s, t.lag_s, t.kp, t.leader_gain, t.accel_mps2, t.brake_mps2];
        let names =
            ["length_m", "headway_s", "lag_s", "kp", "leader_gain", "accel_mps2", "brake_mps2"];
        if let Some((f, v)) = names.iter().zip(gt0).find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return bad(f, &v, "a finite number > 0");
        }
        let ge0 = [("standstill_m", t.standstill_m), ("kd", t.kd), ("kff", t.kff)];
        if let Some((f, v)) = ge0.into_iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return bad(f, &v, "a finite number >= 0");
        }
        let p = &self.speed_profile;
        let valid = p.iter().flatten().all(|v| v.is_finite() && *v >= 0.0);
        if p.is_empty() || !valid || p.windows(2).any(|w| w[1][0] <= w[0][0]) {
            return bad("speed_profile", p, "[t_s, speed] points, >= 0, times strictly increasing");
        }
        Ok(())
    }
}
