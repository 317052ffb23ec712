//! The scenario's `[platoon]` table: every key optional, each checked with its field named.

use serde::Deserialize;

/// `[platoon]` as written (defaults: 8 vehicles, the driveline and headway of Ploeg et
/// al. 2011, gains for a settling time of a few seconds).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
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

impl Default for PlatoonTable {
    fn default() -> Self {
        PlatoonTable {
            vehicles: 8,
            length_m: 4.5,
            standstill_m: 2.0,
            headway_s: 0.5,
            lag_s: 0.1,
            kp: 4.0,
            kd: 4.0,
            kff: 1.0,
            leader_gain: 1.0,
            accel_mps2: 2.5,
            brake_mps2: 6.0,
            speed_profile: vec![[0.0, 20.0], [0.5, 20.0], [2.0, 15.0]],
            compensate_age: true,
        }
    }
}

/// The embedded default scenario (`platoon run` without a file).
pub const DEFAULT_SCENARIO: &str = include_str!("default.toml");

/// What is wrong with `[platoon]`.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TableError {
    /// Not a table of known keys with values of the right type (the TOML message says).
    #[error("[platoon]: {0}")]
    Form(String),
    #[error("platoon.{field} = {value}: {expected}")]
    Value {
        field: &'static str,
        value: String,
        expected: &'static str,
    },
}

impl PlatoonTable {
    /// The `[platoon]` table of a scenario (the defaults without one), checked.
    pub fn from_scenario(text: &str) -> Result<Self, TableError> {
        let doc: toml::Table =
            toml::from_str(text).map_err(|e| TableError::Form(e.message().into()))?;
        let table = match doc.get("platoon") {
            Some(v) => v
                .clone()
                .try_into()
                .map_err(|e: toml::de::Error| TableError::Form(e.message().into()))?,
            None => PlatoonTable::default(),
        };
        table.validate().map(|()| table)
    }

    /// Checks every value; the error names the field, the value and what is valid.
    pub fn validate(&self) -> Result<(), TableError> {
        let bad = |field, value: &dyn std::fmt::Debug, expected| {
            Err(TableError::Value {
                field,
                value: format!("{value:?}"),
                expected,
            })
        };
        if !(2..=64).contains(&self.vehicles) {
            return bad(
                "vehicles",
                &self.vehicles,
                "a leader and 1 to 63 followers: 2..=64",
            );
        }
        let positive = [
            ("length_m", self.length_m),
            ("headway_s", self.headway_s),
            ("lag_s", self.lag_s),
            ("kp", self.kp),
            ("leader_gain", self.leader_gain),
            ("accel_mps2", self.accel_mps2),
            ("brake_mps2", self.brake_mps2),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, &v, "a finite number > 0");
            }
        }
        for (field, v) in [
            ("standstill_m", self.standstill_m),
            ("kd", self.kd),
            ("kff", self.kff),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, &v, "a finite number >= 0");
            }
        }
        let p = &self.speed_profile;
        let finite = p.iter().flatten().all(|v| v.is_finite() && *v >= 0.0);
        if p.is_empty() || !finite || p.windows(2).any(|w| w[1][0] <= w[0][0]) {
            return bad(
                "speed_profile",
                p,
                "[t_s, speed] points, >= 0, times strictly increasing",
            );
        }
        Ok(())
    }
}
