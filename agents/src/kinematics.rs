//! The unicycle agent of seed 001, eq. (1), and its exact zero-order-hold step, eq. (4).
//!
//! The state is the point `P_i` at `(l, 0)` in the body frame and the heading `phi`; the
//! input `u = (v, w)` is held constant between samples. For a hold of length `tau`:
//! `P(s + tau) = P(s) + beta(w, tau) Psi(phi + w tau / 2) u`, `phi(s + tau) = phi(s) + w tau`,
//! with `beta(w, tau) = 2 sin(w tau / 2) / w` and `Psi(psi) = Rot(psi) diag(1, l)`.
//! The step is exact for any `tau`, which the offset shifts (14)-(15) need.

use nalgebra::{Matrix2, Vector2};

/// State of one agent: position of `P_i` (the output y = P, eq. (1)) and heading.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct State {
    pub p: Vector2<f64>,
    pub phi: f64,
}

impl State {
    pub fn new(x: f64, y: f64, phi: f64) -> Self {
        State {
            p: Vector2::new(x, y),
            phi,
        }
    }

    /// `[px, py, phi]`, the packet layout.
    pub fn to_array(self) -> [f64; 3] {
        [self.p.x, self.p.y, self.phi]
    }

    pub fn from_array(a: [f64; 3]) -> Self {
        State::new(a[0], a[1], a[2])
    }
}

/// Input of one agent: linear velocity `v` (m/s) and angular velocity `w` (rad/s).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Input {
    pub v: f64,
    pub w: f64,
}

impl Input {
    pub const ZERO: Input = Input { v: 0.0, w: 0.0 };

    pub fn new(v: f64, w: f64) -> Self {
        Input { v, w }
    }

    /// `[v, w]`, the packet layout.
    pub fn to_array(self) -> [f64; 2] {
        [self.v, self.w]
    }

    pub fn from_array(a: [f64; 2]) -> Self {
        Input::new(a[0], a[1])
    }
}

/// `sin(x) / x`, smooth through 0.
pub fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        // Taylor series to x^4: error below 1e-20 here.
        let x2 = x * x;
        1.0 - x2 / 6.0 + x2 * x2 / 120.0
    } else {
        x.sin() / x
    }
}

/// `beta(w, tau) = 2 sin(w tau / 2) / w = tau sinc(w tau / 2)` (= tau at w = 0).
pub fn beta(w: f64, tau: f64) -> f64 {
    tau * sinc(0.5 * w * tau)
}

/// `Rot(a)`, the planar rotation by `a`.
pub fn rot(a: f64) -> Matrix2<f64> {
    let (s, c) = a.sin_cos();
    Matrix2::new(c, -s, s, c)
}

/// `Psi(psi) = Rot(psi) diag(1, l)`, the input matrix of (1) evaluated at `psi`, eq. (2).
pub fn psi_matrix(psi: f64, l: f64) -> Matrix2<f64> {
    let (s, c) = psi.sin_cos();
    Matrix2::new(c, -l * s, s, l * c)
}

/// Exact ZOH step of (1) over `tau` seconds with input `u` held: eq. (4) for `tau = T`,
/// and the partial steps of the offset shifts (14)-(15) for `tau < T`.
pub fn zoh_step(x: State, u: Input, tau: f64, l: f64) -> State {
    zoh_step_with(x, u, tau, l, beta(u.w, tau))
}

/// [`zoh_step`] with `b = beta(u.w, tau)` already known (a rollout has it from
/// [`crate::mapping::f_map`]; the same product, so the step is the same to the bit).
pub fn zoh_step_with(x: State, u: Input, tau: f64, l: f64, b: f64) -> State {
    let half = 0.5 * u.w * tau;
    let (s, c) = (x.phi + half).sin_cos();
    let lw = l * u.w;
    State {
        p: Vector2::new(
            x.p.x + b * (c * u.v - s * lw),
            x.p.y + b * (s * u.v + c * lw),
        ),
        phi: x.phi + u.w * tau,
    }
}

/// A differential-drive robot under the unicycle: wheel radius `r`, half axle `b`, and
/// an optional limit on the wheel speeds, checked before a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wheels {
    /// r, metres.
    pub radius_m: f64,
    /// b, half the distance between the wheels, metres.
    pub half_axle_m: f64,
    /// The largest wheel speed the motors reach, rad/s (None: no limit).
    pub speed_max_rad_s: Option<f64>,
}

impl Wheels {
    /// `[unicycle]` defaults: r = 0.05 m, b = 0.15 m, no limit.
    pub const DEFAULT: Wheels = Wheels {
        radius_m: 0.05,
        half_axle_m: 0.15,
        speed_max_rad_s: None,
    };

    /// Wheel speeds `[wl, wr] = (1/r) [[1, b], [1, -b]] [v, w]`, eq. (53), rad/s.
    pub fn speeds(&self, u: Input) -> [f64; 2] {
        let bw = self.half_axle_m * u.w;
        [(u.v + bw) / self.radius_m, (u.v - bw) / self.radius_m]
    }
}

impl Default for Wheels {
    fn default() -> Self {
        Wheels::DEFAULT
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wheel_speeds_follow_eq_53() {
        let wheels = Wheels {
            radius_m: 0.05,
            half_axle_m: 0.2,
            speed_max_rad_s: None,
        };
        // Straight ahead: both wheels at v / r.
        assert_eq!(wheels.speeds(Input::new(1.0, 0.0)), [20.0, 20.0]);
        // Turning on the spot: opposite speeds b w / r.
        let [wl, wr] = wheels.speeds(Input::new(0.0, 2.0));
        assert!((wl - 8.0).abs() < 1e-12 && (wr + 8.0).abs() < 1e-12);
        let [wl, wr] = wheels.speeds(Input::new(0.5, -1.0));
        assert!((wl - 6.0).abs() < 1e-12 && (wr - 14.0).abs() < 1e-12);
    }

    /// Classical RK4 on (1) with `n` sub-steps: the reference the exact step must match.
    fn rk4(x: State, u: Input, tau: f64, l: f64, n: usize) -> State {
        let f = |s: [f64; 3]| {
            let (sn, cs) = s[2].sin_cos();
            [cs * u.v - l * sn * u.w, sn * u.v + l * cs * u.w, u.w]
        };
        let h = tau / n as f64;
        let mut s = x.to_array();
        for _ in 0..n {
            let k1 = f(s);
            let k2 = f([0, 1, 2].map(|i| s[i] + 0.5 * h * k1[i]));
            let k3 = f([0, 1, 2].map(|i| s[i] + 0.5 * h * k2[i]));
            let k4 = f([0, 1, 2].map(|i| s[i] + h * k3[i]));
            s = [0, 1, 2].map(|i| s[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        }
        State::from_array(s)
    }

    #[test]
    fn zoh_step_equals_a_fine_integration_of_the_unicycle() {
        let cases = [
            (State::new(0.0, 0.0, 0.0), Input::new(1.0, 0.0), 0.02),
            (State::new(0.3, -0.2, 1.0), Input::new(0.5, 2.0), 0.02),
            (State::new(1.0, 1.0, -2.5), Input::new(-0.7, -4.0), 0.013),
            (State::new(0.0, 0.0, 0.0), Input::new(0.0, 5.0), 0.02),
            (State::new(-1.0, 2.0, 3.0), Input::new(2.0, 9.5), 0.5),
            (State::new(0.1, 0.2, 0.3), Input::new(1.2, 1e-12), 0.007),
        ];
        for (x, u, tau) in cases {
            let exact = zoh_step(x, u, tau, 0.1);
            let numeric = rk4(x, u, tau, 0.1, 2000);
            assert!((exact.p - numeric.p).norm() < 1e-12, "{x:?} {u:?} {tau}");
            assert!((exact.phi - numeric.phi).abs() < 1e-12);
        }
    }

    #[test]
    fn two_partial_steps_make_one_full_step() {
        let x = State::new(0.4, -0.3, 0.7);
        let u = Input::new(0.9, -3.0);
        let whole = zoh_step(x, u, 0.02, 0.1);
        let split = zoh_step(zoh_step(x, u, 0.0071, 0.1), u, 0.0129, 0.1);
        assert!((whole.p - split.p).norm() < 1e-15);
        assert!((whole.phi - split.phi).abs() < 1e-15);
    }

    #[test]
    fn beta_is_smooth_through_zero_turn_rate() {
        assert_eq!(beta(0.0, 0.02), 0.02);
        assert!((beta(1e-9, 0.02) - 0.02).abs() < 1e-18);
        assert!((beta(3.0, 0.02) - 2.0 * (0.03f64).sin() / 3.0).abs() < 1e-16);
    }
}
