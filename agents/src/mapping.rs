//! The input transform F and its inverse, eqs. (11)-(12), and the matrices Psi~ (9)-(10)
//! and Gamma (26).
//!
//! Over one period the ZOH step moves `P` by `Psi(psi) F^-1(u)` with
//! `F^-1(v, w) = beta(w, T) (v, w)`; the laws choose that displacement `mu` and invert it.

use nalgebra::{Matrix2, Vector2};

use crate::kinematics::{Input, beta, rot, sinc};

/// `F^-1(v, w) = beta(w, T) (v, w)`, eq. (12).
pub fn f_inverse(u: Input, period_s: f64) -> Vector2<f64> {
    let b = beta(u.w, period_s);
    Vector2::new(b * u.v, b * u.w)
}

/// Result of [`f_map`]: the input, and whether `mu2` had to be clipped to `w_max`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mapped {
    pub input: Input,
    pub clipped: bool,
    /// `beta(w, T) = T sinc(T w / 2)`, eq. (12), which F divides by: the ZOH step (4)
    /// that applies this input over `T` needs the same factor, so a prediction rollout
    /// hands it on ([`crate::kinematics::zoh_step_with`]) instead of taking the sine again.
    pub beta_s: f64,
}

/// `F(mu)`, the exact inverse of (12) (the printed (11) is garbled; see the spec):
/// `w = (2/T) asin(mu2 / 2)`, `v = mu1 / (T sinc(T w / 2))`. `mu2` is first clipped to
/// `|mu2| <= limit`, `limit` = [`gamma_norm_bound`]`(T, w_max)` = `2 sin(T w_max / 2)`
/// (computed once per plan, [`crate::laws::LawParams::new`]), so `|w| <= w_max` and
/// `asin` stays in its domain.
pub fn f_map(mu: Vector2<f64>, period_s: f64, w_max: f64, limit: f64) -> Mapped {
    let clipped = mu.y.abs() > limit;
    let mu2 = mu.y.clamp(-limit, limit);
    let w = if clipped {
        w_max.copysign(mu2)
    } else {
        (2.0 / period_s) * (0.5 * mu2).asin()
    };
    let beta_s = period_s * sinc(0.5 * period_s * w);
    let v = mu.x / beta_s;
    Mapped {
        input: Input::new(v, w),
        clipped,
        beta_s,
    }
}

/// `psi~ = phi(k) + (T/2) w(k-1)`, eq. (9): the heading at mid-period if the previous turn
/// rate were kept.
pub fn psi_tilde(phi: f64, w_prev: f64, period_s: f64) -> f64 {
    phi + 0.5 * period_s * w_prev
}

/// `Psi~^-1 = diag(1, 1/l) Rot(-psi~)`, the inverse of eq. (10).
pub fn psi_tilde_inverse(psi_t: f64, l: f64) -> Matrix2<f64> {
    let (s, c) = psi_t.sin_cos();
    Matrix2::new(c, s, -s / l, c / l)
}

/// `||Gamma|| = ||I - Rot(delta)|| = 2 |sin(delta / 2)|` with `delta = (T/2)(w(k) - w(k-1))`,
/// eq. (26) (the printed diagonal misses a factor 2).
pub fn gamma_norm(w: f64, w_prev: f64, period_s: f64) -> f64 {
    let delta = 0.5 * period_s * (w - w_prev);
    2.0 * (0.5 * delta).sin().abs()
}

/// `Gamma = I - Rot(delta)` itself, for tests and reports.
pub fn gamma(w: f64, w_prev: f64, period_s: f64) -> Matrix2<f64> {
    Matrix2::identity() - rot(0.5 * period_s * (w - w_prev))
}

/// A priori bound on `||Gamma||` from `|w| <= w_max`: `2 sin(T w_max / 2)`, condition (26).
pub fn gamma_norm_bound(period_s: f64, w_max: f64) -> f64 {
    2.0 * (0.5 * period_s * w_max).sin()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::psi_matrix;

    #[test]
    fn f_inverts_f_inverse_over_the_domain() {
        let t = 0.02;
        for i in 0..=40 {
            for j in 0..=40 {
                let u = Input::new(-3.0 + 0.15 * i as f64, -9.9 + 0.495 * j as f64);
                let back = f_map(f_inverse(u, t), t, 10.0, gamma_norm_bound(t, 10.0));
                assert!(!back.clipped);
                assert!((back.input.v - u.v).abs() < 1e-12, "{u:?} -> {back:?}");
                assert!((back.input.w - u.w).abs() < 1e-12, "{u:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn f_clips_turn_rate_at_w_max_and_says_so() {
        let limit = gamma_norm_bound(0.02, 10.0);
        let m = f_map(Vector2::new(0.01, 0.5), 0.02, 10.0, limit);
        assert!(m.clipped);
        assert_eq!(m.input.w, 10.0);
        let m = f_map(Vector2::new(0.01, -0.5), 0.02, 10.0, limit);
        assert_eq!(m.input.w, -10.0);
    }

    #[test]
    fn gamma_norm_is_the_matrix_norm() {
        let g = gamma(3.0, -2.0, 0.02);
        let svd = g.svd(false, false);
        assert!((svd.singular_values.max() - gamma_norm(3.0, -2.0, 0.02)).abs() < 1e-15);
        let psi = psi_tilde(0.4, -2.0, 0.02);
        let psi_actual = 0.4 + 0.5 * 0.02 * 3.0;
        let expected =
            Matrix2::identity() - psi_matrix(psi_actual, 0.1) * psi_tilde_inverse(psi, 0.1);
        assert!((expected - g).norm() < 1e-15);
    }
}
