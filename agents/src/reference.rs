//! References r(t) the leader tracks. All are started at the start moment `ts`:
//! `r(t) = curve(max(0, t - ts))`, so the leader sees a reference at rest before `ts`.

use std::f64::consts::TAU;

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::curve::Fourier;
use crate::number::number;

/// A smooth planar curve for the leader (assumption 3 of seed 001).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Reference {
    /// The paper's figure-eight, eq. (54):
    /// `x = a sin t cos t / (1 + sin^2 t)`, `y = a cos t / (1 + sin^2 t)` with `a = scale`
    /// (1.5 in the paper) and `t` scaled by `time_scale` (1 in the paper).
    FigureEight {
        #[serde(default = "one_and_a_half")]
        scale: f64,
        #[serde(default = "one")]
        time_scale: f64,
    },
    /// A circle of `radius` about `center` at angular rate `omega_rad_s`, from angle `phase_rad`.
    Circle {
        center: [f64; 2],
        radius: f64,
        omega_rad_s: f64,
        #[serde(default)]
        phase_rad: f64,
    },
    /// A straight line from `start` at constant `velocity` (m/s).
    Line { start: [f64; 2], velocity: [f64; 2] },
    /// A user-defined periodic curve as a Fourier series in `omega_rad_s t`.
    Fourier(Fourier),
}

fn one() -> f64 {
    1.0
}

fn one_and_a_half() -> f64 {
    1.5
}

impl Reference {
    /// The paper's figure-eight (54).
    pub fn figure_eight() -> Self {
        Reference::FigureEight {
            scale: 1.5,
            time_scale: 1.0,
        }
    }

    /// The curve at its own time `tau >= 0` (time since `ts`).
    pub fn curve(&self, tau: f64) -> Vector2<f64> {
        match self {
            Reference::FigureEight { scale, time_scale } => {
                let t = tau * time_scale;
                let (s, c) = t.sin_cos();
                let den = 1.0 + s * s;
                Vector2::new(scale * s * c / den, scale * c / den)
            }
            Reference::Circle {
                center,
                radius,
                omega_rad_s,
                phase_rad,
            } => {
                let a = phase_rad + omega_rad_s * tau;
                Vector2::new(center[0] + radius * a.cos(), center[1] + radius * a.sin())
            }
            Reference::Line { start, velocity } => {
                Vector2::new(start[0] + velocity[0] * tau, start[1] + velocity[1] * tau)
            }
            Reference::Fourier(f) => f.at(tau),
        }
    }

    /// `r(t) = curve(max(0, t - ts))`.
    pub fn at(&self, t_s: f64, ts_s: f64) -> Vector2<f64> {
        self.curve((t_s - ts_s).max(0.0))
    }

    /// Time of one lap (None for a line).
    pub fn lap_s(&self) -> Option<f64> {
        match self {
            Reference::FigureEight { time_scale, .. } => Some(TAU / time_scale.abs()),
            Reference::Circle { omega_rad_s, .. } => Some(TAU / omega_rad_s.abs()),
            Reference::Line { .. } => None,
            Reference::Fourier(f) => Some(TAU / f.omega_rad_s.abs()),
        }
    }

    /// The key a lap is derived from and its value: `TAU / |value|` is [`Self::lap_s`].
    pub fn lap_key(&self) -> Option<(&'static str, f64)> {
        match self {
            Reference::FigureEight { time_scale, .. } => {
                Some(("reference.time_scale", *time_scale))
            }
            Reference::Circle { omega_rad_s, .. } => Some(("reference.omega_rad_s", *omega_rad_s)),
            Reference::Line { .. } => None,
            Reference::Fourier(f) => Some(("reference.omega_rad_s", f.omega_rad_s)),
        }
    }

    /// Checks parameters; the message names the field and what is allowed.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!("`{name}` = {} must be a finite number", number(v)))
            }
        };
        match self {
            Reference::FigureEight { scale, time_scale } => {
                finite("scale", *scale)?;
                finite("time_scale", *time_scale)?;
                if *time_scale <= 0.0 {
                    return Err(format!(
                        "`time_scale` = {} must be > 0",
                        number(*time_scale)
                    ));
                }
                Ok(())
            }
            Reference::Circle {
                center,
                radius,
                omega_rad_s,
                phase_rad,
            } => {
                finite("center", center[0] + center[1])?;
                finite("phase_rad", *phase_rad)?;
                finite("radius", *radius)?;
                if *radius <= 0.0 {
                    return Err(format!("`radius` = {} must be > 0 (m)", number(*radius)));
                }
                if !omega_rad_s.is_finite() || *omega_rad_s == 0.0 {
                    return Err(format!(
                        "`omega_rad_s` = {} must be finite and not 0",
                        number(*omega_rad_s)
                    ));
                }
                Ok(())
            }
            Reference::Line { start, velocity } => {
                finite("start", start[0] + start[1])?;
                finite("velocity", velocity[0] + velocity[1])
            }
            Reference::Fourier(f) => f.validate(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figure_eight_starts_at_its_top_and_holds_before_ts() {
        let r = Reference::figure_eight();
        assert_eq!(r.at(0.0, 0.2), Vector2::new(0.0, 1.5));
        assert_eq!(r.at(0.2, 0.2), Vector2::new(0.0, 1.5));
        let q = r.at(0.2 + std::f64::consts::FRAC_PI_2, 0.2);
        assert!(q.norm() < 1e-12, "crosses the origin at t = pi/2");
    }

    #[test]
    fn figure_eight_lap_is_two_pi() {
        let r = Reference::figure_eight();
        let a = r.curve(0.3);
        let b = r.curve(0.3 + r.lap_s().unwrap());
        assert!((a - b).norm() < 1e-12);
    }
}
