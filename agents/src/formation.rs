//! Formations rho(t): where each follower should be relative to the leader, eq. (5)-(7).
//!
//! `rho_0i(t)` is follower i's desired offset from the leader's point `P_0`; between two
//! agents `rho_ji = rho_0i - rho_0j` (7), with `rho_00 = 0`.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::curve::Fourier;
use crate::kinematics::rot;

/// A time-varying formation. Offsets and radii are listed for followers 1..n in order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Formation {
    /// Fixed offsets in the leader's body frame, eqs. (55)-(56):
    /// `rho_0i = Rot(phi_0(t)) offset_i`. The paper's triangle: `[[-0.5, -0.5], [-0.5, 0.5]]`.
    #[serde(alias = "triangle")]
    LeaderFrame { offsets: Vec<[f64; 2]> },
    /// Followers circling the leader, eqs. (57)-(58):
    /// `rho_0i = R_i (sin(omega t*), cos(omega t*))`, `t* = max(0, t - ts)`.
    /// The paper: `radii = [-0.75, 0.75]`, `omega_rad_s = 0.3`.
    Surround {
        radii: Vec<f64>,
        #[serde(default = "paper_surround_omega")]
        omega_rad_s: f64,
    },
    /// Fixed offsets in the world frame.
    Fixed { offsets: Vec<[f64; 2]> },
    /// User-defined smooth offsets `rho_0i(t) = curve_i(t*)`, one Fourier curve per follower.
    Curves { curves: Vec<Fourier> },
}

fn paper_surround_omega() -> f64 {
    0.3
}

/// A formation at one instant ([`Formation::at`]), with what its followers' offsets
/// share computed once.
#[derive(Clone, Copy, Debug)]
pub enum FormationAt<'f> {
    /// [`Formation::LeaderFrame`]'s offsets and `Rot(phi_0(t))`.
    Rotated {
        offsets: &'f [[f64; 2]],
        rotation: Matrix2<f64>,
    },
    /// [`Formation::Surround`]'s radii and `(sin(omega t*), cos(omega t*))`.
    Turning {
        radii: &'f [f64],
        turn: Vector2<f64>,
    },
    Fixed {
        offsets: &'f [[f64; 2]],
    },
    Curves {
        curves: &'f [Fourier],
        t_star: f64,
    },
}

impl FormationAt<'_> {
    /// `rho_0i(t)` of agent `i` (0 for the leader).
    pub fn rho0(&self, i: usize) -> Vector2<f64> {
        if i == 0 {
            return Vector2::zeros();
        }
        match *self {
            FormationAt::Rotated { offsets, rotation } => {
                let o = offsets[i - 1];
                rotation * Vector2::new(o[0], o[1])
            }
            FormationAt::Turning { radii, turn } => radii[i - 1] * turn,
            FormationAt::Fixed { offsets } => Vector2::new(offsets[i - 1][0], offsets[i - 1][1]),
            FormationAt::Curves { curves, t_star } => curves[i - 1].at(t_star),
        }
    }

    /// `rho_ji(t) = rho_0i(t) - rho_0j(t)`, eq. (7).
    pub fn rho(&self, j: usize, i: usize) -> Vector2<f64> {
        self.rho0(i) - self.rho0(j)
    }
}

impl Formation {
    /// The paper's triangle (55)-(56).
    pub fn triangle() -> Self {
        Formation::LeaderFrame {
            offsets: vec![[-0.5, -0.5], [-0.5, 0.5]],
        }
    }

    /// The paper's surrounding formation (57)-(58).
    pub fn surround() -> Self {
        Formation::Surround {
            radii: vec![-0.75, 0.75],
            omega_rad_s: 0.3,
        }
    }

    /// True if rho depends on the leader's heading, which followers then take from the
    /// leader's packet (relayed through intermediate agents).
    pub fn needs_leader_heading(&self) -> bool {
        matches!(self, Formation::LeaderFrame { .. })
    }

    /// Number of followers this formation describes.
    pub fn followers(&self) -> usize {
        match self {
            Formation::LeaderFrame { offsets } | Formation::Fixed { offsets } => offsets.len(),
            Formation::Surround { radii, .. } => radii.len(),
            Formation::Curves { curves } => curves.len(),
        }
    }

    /// `rho_0i(t)` for agent `i` (0 for the leader), with `phi0` the leader's heading at `t`
    /// (used by [`Formation::LeaderFrame`] only).
    pub fn rho0(&self, i: usize, t_s: f64, ts_s: f64, phi0: f64) -> Vector2<f64> {
        self.at(t_s, ts_s, phi0).rho0(i)
    }

    /// `rho_ji(t) = rho_0i(t) - rho_0j(t)`, eq. (7).
    pub fn rho(&self, j: usize, i: usize, t_s: f64, ts_s: f64, phi0: f64) -> Vector2<f64> {
        self.at(t_s, ts_s, phi0).rho(j, i)
    }

    /// The formation at one instant `t_s`, with `phi0` the leader's heading then: what
    /// every follower's `rho_0i(t)` shares (the rotation `Rot(phi_0)` of (55)-(56), the
    /// turn of (57)-(58)) is computed once, so the offsets of several agents at one
    /// instant cost one `sin_cos`, not one each.
    pub fn at(&self, t_s: f64, ts_s: f64, phi0: f64) -> FormationAt<'_> {
        let t_star = (t_s - ts_s).max(0.0);
        match self {
            Formation::LeaderFrame { offsets } => FormationAt::Rotated {
                offsets,
                rotation: rot(phi0),
            },
            Formation::Surround { radii, omega_rad_s } => {
                let (s, c) = (omega_rad_s * t_star).sin_cos();
                FormationAt::Turning {
                    radii,
                    turn: Vector2::new(s, c),
                }
            }
            Formation::Fixed { offsets } => FormationAt::Fixed { offsets },
            Formation::Curves { curves } => FormationAt::Curves { curves, t_star },
        }
    }

    /// Checks the parameters against the number of followers.
    pub fn validate(&self, followers: usize) -> Result<(), String> {
        if self.followers() != followers {
            let what = match self {
                Formation::LeaderFrame { .. } | Formation::Fixed { .. } => "offsets",
                Formation::Surround { .. } => "radii",
                Formation::Curves { .. } => "curves",
            };
            return Err(format!(
                "`{what}` lists {} followers but the topology has {followers}: give one entry per follower (agents 1..{followers})",
                self.followers()
            ));
        }
        match self {
            Formation::LeaderFrame { offsets } | Formation::Fixed { offsets } => {
                if let Some(o) = offsets
                    .iter()
                    .find(|o| !(o[0].is_finite() && o[1].is_finite()))
                {
                    return Err(format!(
                        "`offsets` holds {o:?}: every offset must be finite (m)"
                    ));
                }
            }
            Formation::Surround { radii, omega_rad_s } => {
                if let Some(r) = radii.iter().find(|r| !r.is_finite()) {
                    return Err(format!(
                        "`radii` holds {r}: every radius must be finite (m)"
                    ));
                }
                if !omega_rad_s.is_finite() {
                    return Err(format!("`omega_rad_s` = {omega_rad_s} must be finite"));
                }
            }
            Formation::Curves { curves } => {
                for (k, c) in curves.iter().enumerate() {
                    c.validate()
                        .map_err(|e| format!("curve of follower {}: {e}", k + 1))?;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangle_rotates_with_the_leader_heading() {
        let f = Formation::triangle();
        let a = f.rho0(1, 5.0, 0.2, 0.0);
        assert_eq!(a, Vector2::new(-0.5, -0.5));
        let b = f.rho0(1, 5.0, 0.2, std::f64::consts::FRAC_PI_2);
        assert!((b - Vector2::new(0.5, -0.5)).norm() < 1e-15);
        // rho_12 = Rot(phi0) (o2 - o1), eq. (56).
        let r12 = f.rho(1, 2, 5.0, 0.2, 0.3);
        assert!((r12 - rot(0.3) * Vector2::new(0.0, 1.0)).norm() < 1e-15);
    }

    #[test]
    fn surround_followers_are_symmetric_about_the_leader() {
        let f = Formation::surround();
        let r1 = f.rho0(1, 3.0, 0.2, 0.0);
        let r2 = f.rho0(2, 3.0, 0.2, 0.0);
        assert!((r1 + r2).norm() < 1e-15);
        // Eq. (58) read as rho_12 = rho_02 - rho_01.
        assert!((f.rho(1, 2, 3.0, 0.2, 0.0) - 2.0 * r2).norm() < 1e-15);
        // Held before ts.
        assert_eq!(f.rho0(2, 0.1, 0.2, 0.0), Vector2::new(0.0, 0.75));
    }
}
