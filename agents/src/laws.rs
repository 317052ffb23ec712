//! The control laws of seed 001: leader tracking (13) and follower consensus (18)-(19).
//!
//! Both choose the displacement `mu` of `P` over the next period and invert it with
//! [`f_map`]: the closed loop then gives `e(s + T) = K e(s)` for the leader's tracking
//! error and for each follower's formation error (up to Gamma, condition (26)).
//! Before the start moment `ts = d_0 M T` every agent holds `u = 0`.

use nalgebra::{Matrix2, Vector2};

use crate::kinematics::{Input, State, beta};
use crate::mapping::{Mapped, f_map, gamma_norm_bound, psi_tilde, psi_tilde_inverse};

/// Gain `K_i = diag(kx, ky)` with `kx, ky` in (0, 1).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Gain {
    pub kx: f64,
    pub ky: f64,
}

impl Gain {
    /// The paper's `K = diag(0.8, 0.7)`.
    pub const PAPER: Gain = Gain { kx: 0.8, ky: 0.7 };

    pub fn matrix(self) -> Matrix2<f64> {
        Matrix2::new(self.kx, 0.0, 0.0, self.ky)
    }

    /// `K - I`.
    pub fn minus_identity(self) -> Matrix2<f64> {
        Matrix2::new(self.kx - 1.0, 0.0, 0.0, self.ky - 1.0)
    }

    /// `||K||` (spectral norm of a diagonal matrix).
    pub fn norm(self) -> f64 {
        self.kx.abs().max(self.ky.abs())
    }

    /// `||K - I||`.
    pub fn minus_identity_norm(self) -> f64 {
        (1.0 - self.kx).abs().max((1.0 - self.ky).abs())
    }
}

/// Constants every law evaluation needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LawParams {
    /// T, seconds.
    pub period_s: f64,
    /// l, the offset of `P` from the rotation centre, metres.
    pub l: f64,
    /// Largest turn rate F may return, rad/s.
    pub w_max: f64,
    /// `2 sin(T w_max / 2)`, the bound F clips `|mu2|` to (and `||Gamma||`'s, condition
    /// (26)): a constant of the plan, taken once here instead of at every law evaluation.
    pub mu2_max: f64,
}

impl LawParams {
    pub fn new(period_s: f64, l: f64, w_max: f64) -> LawParams {
        LawParams {
            period_s,
            l,
            w_max,
            mu2_max: gamma_norm_bound(period_s, w_max),
        }
    }
}

/// One neighbour's term of the follower law (19), everything at the follower's instants
/// `s` and `s + T`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeighbourTerm {
    /// `a_ij`.
    pub weight: f64,
    /// `y^_j(s)`, the neighbour's (predicted) position.
    pub y_now: Vector2<f64>,
    /// `y^_j(s + T)`.
    pub y_next: Vector2<f64>,
    /// `rho_ji(s)`.
    pub rho_now: Vector2<f64>,
    /// `rho_ji(s + T)`.
    pub rho_next: Vector2<f64>,
}

fn zero(p: &LawParams) -> Mapped {
    Mapped {
        input: Input::ZERO,
        clipped: false,
        beta_s: beta(0.0, p.period_s),
    }
}

/// Leader tracking law, eq. (13), for `s >= ts` (`started`); zero before:
/// `u0 = F(Psi~0^-1 ((K0 - I) y0(s) + r(s + T) - K0 r(s)))`.
pub fn leader_law(
    p: &LawParams,
    k: Gain,
    x: State,
    w_prev: f64,
    started: bool,
    r_now: Vector2<f64>,
    r_next: Vector2<f64>,
) -> Mapped {
    if !started {
        return zero(p);
    }
    let target = k.minus_identity() * x.p + r_next - k.matrix() * r_now;
    let mu = psi_tilde_inverse(psi_tilde(x.phi, w_prev, p.period_s), p.l) * target;
    f_map(mu, p.period_s, p.w_max, p.mu2_max)
}

/// Follower consensus law, eqs. (18)-(19), for `s >= ts` (`started`); zero before:
/// `u_i = F(Psi~_i^-1 sum_j a_ij Lambda_ij)` with
/// `Lambda_ij = (K_i - I)(y_i(s) - y^_j(s) - rho_ji(s)) + Q^_ij + drho_ji`,
/// `Q^_ij = y^_j(s + T) - y^_j(s)` and `drho_ji = rho_ji(s + T) - rho_ji(s)`.
pub fn follower_law(
    p: &LawParams,
    k: Gain,
    x: State,
    w_prev: f64,
    started: bool,
    terms: &[NeighbourTerm],
) -> Mapped {
    if !started {
        return zero(p);
    }
    let kmi = k.minus_identity();
    let mut sum = Vector2::zeros();
    for t in terms {
        let lambda =
            kmi * (x.p - t.y_now - t.rho_now) + (t.y_next - t.y_now) + (t.rho_next - t.rho_now);
        sum += t.weight * lambda;
    }
    let mu = psi_tilde_inverse(psi_tilde(x.phi, w_prev, p.period_s), p.l) * sum;
    f_map(mu, p.period_s, p.w_max, p.mu2_max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::zoh_step;
    use crate::reference::Reference;

    fn p() -> LawParams {
        LawParams::new(0.02, 0.1, 10.0)
    }

    #[test]
    fn leader_holds_still_before_the_start_moment() {
        let u = leader_law(
            &p(),
            Gain::PAPER,
            State::new(1.0, 2.0, 0.3),
            0.0,
            false,
            Vector2::zeros(),
            Vector2::new(1.0, 1.0),
        );
        assert_eq!(u.input, Input::ZERO);
    }

    #[test]
    fn leader_tracking_error_contracts_by_k_when_unclipped() {
        // With w = w_prev the mid-period heading is exact (Gamma = 0), so e(s+T) = K e(s).
        let r = Reference::Line {
            start: [0.0, 0.0],
            velocity: [0.5, 0.0],
        };
        let x = State::new(0.05, 0.04, 0.0);
        let (r0, r1) = (r.at(1.0, 0.0), r.at(1.02, 0.0));
        let u = leader_law(&p(), Gain::PAPER, x, 0.0, true, r0, r1).input;
        let next = zoh_step(x, u, 0.02, 0.1);
        let (e0, e1) = (x.p - r0, next.p - r1);
        // Gamma is small here (|w - w_prev| T / 2 tiny), so the contraction is close to K.
        assert!((e1.x - 0.8 * e0.x).abs() < 2e-3 * e0.norm());
        assert!((e1.y - 0.7 * e0.y).abs() < 2e-2 * e0.norm());
    }

    #[test]
    fn follower_with_an_exact_neighbour_closes_its_formation_error_by_k() {
        let x = State::new(-0.49, -0.503, 0.2);
        let t = NeighbourTerm {
            weight: 1.0,
            y_now: Vector2::new(0.0, 0.0),
            y_next: Vector2::new(0.01, 0.0),
            rho_now: Vector2::new(-0.5, -0.5),
            rho_next: Vector2::new(-0.5, -0.5),
        };
        // Choose w_prev equal to the resulting w so Gamma = 0: iterate to the fixed point.
        let mut w_prev = 0.0;
        for _ in 0..50 {
            w_prev = follower_law(&p(), Gain::PAPER, x, w_prev, true, &[t])
                .input
                .w;
        }
        let u = follower_law(&p(), Gain::PAPER, x, w_prev, true, &[t]).input;
        let next = zoh_step(x, u, 0.02, 0.1);
        let e0 = x.p - t.y_now - t.rho_now;
        let e1 = next.p - t.y_next - t.rho_next;
        let u_again = follower_law(&p(), Gain::PAPER, x, w_prev, true, &[t]);
        assert!(!u_again.clipped, "{u_again:?}");
        assert!(
            (e1 - Gain::PAPER.matrix() * e0).norm() < 1e-9,
            "{e1} vs {}",
            Gain::PAPER.matrix() * e0
        );
    }
}
