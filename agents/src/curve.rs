//! User-defined smooth curves: a planar Fourier series, smooth by construction
//! (assumption 3 of seed 001 asks for smooth references and formations).

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// `c(tau) = (x(tau), y(tau))` with `x(tau) = x[0] + sum_k (x[2k-1] cos(k W tau) + x[2k] sin(k W tau))`,
/// `W = omega_rad_s`, and `y` alike. A constant needs one coefficient: `x = [x0]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fourier {
    pub omega_rad_s: f64,
    /// `[a0, a1, b1, a2, b2, ...]` for x.
    pub x: Vec<f64>,
    /// `[a0, a1, b1, a2, b2, ...]` for y.
    pub y: Vec<f64>,
}

fn series(c: &[f64], w_tau: f64) -> f64 {
    let mut sum = c.first().copied().unwrap_or(0.0);
    for (k, pair) in c[1.min(c.len())..].chunks(2).enumerate() {
        let a = (k as f64 + 1.0) * w_tau;
        sum += pair[0] * a.cos() + pair.get(1).copied().unwrap_or(0.0) * a.sin();
    }
    sum
}

impl Fourier {
    pub fn at(&self, tau: f64) -> Vector2<f64> {
        let w_tau = self.omega_rad_s * tau;
        Vector2::new(series(&self.x, w_tau), series(&self.y, w_tau))
    }

    pub fn validate(&self) -> Result<(), String> {
        if !self.omega_rad_s.is_finite() || self.omega_rad_s <= 0.0 {
            return Err(format!(
                "`omega_rad_s` = {} must be a finite number > 0",
                crate::number::number(self.omega_rad_s)
            ));
        }
        for (name, c) in [("x", &self.x), ("y", &self.y)] {
            if c.is_empty() {
                return Err(format!(
                    "`{name}` is empty: give at least the constant term, e.g. {name} = [0.0]"
                ));
            }
            if let Some(v) = c.iter().find(|v| !v.is_finite()) {
                return Err(format!(
                    "`{name}` holds {}: every coefficient must be finite",
                    crate::number::number(*v)
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fourier_series_evaluates_its_terms() {
        let f = Fourier {
            omega_rad_s: 2.0,
            x: vec![1.0, 0.5, 0.25],
            y: vec![-1.0],
        };
        let tau: f64 = 0.3;
        let x = 1.0 + 0.5 * (2.0 * tau).cos() + 0.25 * (2.0 * tau).sin();
        assert!((f.at(tau) - Vector2::new(x, -1.0)).norm() < 1e-15);
    }
}
