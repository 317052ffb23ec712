//! The scenario's `[platoon]` table: every key required (a missing one is named), each
//! value checked with its field named, and what the model reads off it: the leader's
//! reference speed and the actuation limits.

/// The embedded default scenario (`platoon run` without a file).
pub const DEFAULT_SCENARIO: &str = include_str!("default.toml");

/// `[platoon]`: the driveline and headway of Ploeg et al. (2011) in the default, with
/// gains for a settling time of a few seconds.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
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

impl PlatoonTable {
    /// Checks every value; the error names the field, the value and what is valid (the
    /// executor names the file, and the line of a key that is missing, unknown or of the
    /// wrong type).
    pub fn validate(&self) -> Result<(), agents::derive::ValueError> {
        let (t, p) = (self, &self.speed_profile);
        let points = p.iter().flatten().all(|v| v.is_finite() && *v >= 0.0);
        let valid = !p.is_empty() && points && !p.windows(2).any(|w| w[1][0] <= w[0][0]);
        agents::derive::Checks::new("platoon")
            .within("vehicles", t.vehicles, 2..=64, "a leader and 1 to 63 followers: 2..=64")
            .positive(&agents::fields!(t, length_m, headway_s, lag_s, kp, leader_gain, accel_mps2))
            .positive(&agents::fields!(t, brake_mps2))
            .non_negative(&agents::fields!(t, standstill_m, kd, kff))
            .that("speed_profile", p, valid, "[t_s, speed] points, >= 0, times strictly increasing")
            .done()
    }

    /// The leader's reference speed and its rate at `t_s`: the profile interpolated
    /// linearly, constant beyond its ends.
    pub fn reference(&self, t_s: f64) -> (f64, f64) {
        let p = &self.speed_profile;
        let next = p.iter().position(|&[t, _]| t > t_s).unwrap_or(p.len());
        let [t0, v0] = p[next.max(1) - 1];
        let rate = p.get(next).filter(|_| next > 0).map(|&[t1, v1]| (v1 - v0) / (t1 - t0));
        rate.map_or((v0, 0.0), |rate| (v0 + rate * (t_s - t0), rate))
    }

    /// `u` limited to `[-brake, accel]`.
    pub fn limit(&self, u: f64) -> f64 {
        u.clamp(-self.brake_mps2, self.accel_mps2)
    }
}
