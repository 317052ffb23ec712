//! Checks before a run: will the laws work for this scenario at all?
//!
//! - Condition (26) a priori: `||K_i|| + 2 sin(T w_max / 2) ||K_i - I|| < 1` for every agent.
//! - The heading-speed limit: linearised about straight motion at speed V the internal
//!   heading dynamics are stable only for `V < V* = l (1 + ky) / (2T)`; the peak speed the
//!   reference and formation demand must stay below it.
//! - The wheel speeds (53): with a limit in the scenario, the peak speed the scenario
//!   demands must not ask more of a wheel than it gives, whatever the heading.
//! - Capacity: every horizon fits a packet, every ancestor list fits the relay.

use crate::laws::Gain;
use crate::mapping::gamma_norm_bound;
use crate::packet::{ANCESTOR_CAPACITY, HORIZON_CAPACITY, Mode};
use crate::plan::Plan;

/// The outcome of the checks.
#[derive(Clone, Debug, PartialEq)]
pub struct Preflight {
    /// Largest left side of condition (26) over agents, a priori.
    pub condition_26_a_priori: f64,
    /// Smallest V* over agents, m/s.
    pub v_star_mps: f64,
    /// Largest speed of `P_i` the scenario demands, m/s.
    pub v_peak_mps: f64,
    /// Largest wheel speed that peak may demand, eq. (53), rad/s.
    pub wheel_peak_rad_s: f64,
    /// Problems that make the run meaningless; `--force` runs anyway.
    pub problems: Vec<String>,
}

impl Preflight {
    pub fn ok(&self) -> bool {
        self.problems.is_empty()
    }
}

/// Runs every check on a plan.
pub fn check(plan: &Plan) -> Preflight {
    let mut problems = Vec::new();
    let g = gamma_norm_bound(plan.law.period_s, plan.law.w_max);
    let mut c26: f64 = 0.0;
    for (i, k) in plan.gains.iter().enumerate() {
        let lhs = k.norm() + g * k.minus_identity_norm();
        c26 = c26.max(lhs);
        if lhs >= 1.0 {
            problems.push(format!(
                "agent {i}: condition (26) fails a priori: ||K|| + 2 sin(T w_max / 2) ||K - I|| = {lhs:.4} >= 1; lower w_max, T, or bring K closer to I"
            ));
        }
    }
    let v_star = plan
        .gains
        .iter()
        .map(|k| plan.law.l.abs() * (1.0 + k.ky) / (2.0 * plan.law.period_s))
        .fold(f64::INFINITY, f64::min);
    let v_peak = peak_speed(plan);
    if v_peak >= v_star {
        problems.push(format!(
            "the scenario demands {v_peak:.2} m/s but the heading stays stable only below V* = l (1 + ky) / (2T) = {v_star:.2} m/s; shorten T, lengthen l, or slow the reference"
        ));
    }
    let wheel_peak = wheel_peak(plan, v_peak);
    if let Some(limit) = plan.wheels.speed_max_rad_s
        && wheel_peak >= limit
    {
        problems.push(format!(
            "the scenario demands {v_peak:.2} m/s, which asks up to {wheel_peak:.1} rad/s of a wheel (eq. (53), r = {} m, b = {} m) but the wheels reach only {limit} rad/s; slow the reference, or give larger wheels",
            plan.wheels.radius_m, plan.wheels.half_axle_m
        ));
    }
    for i in 0..plan.agents() {
        if plan.horizons[i] + 1 > HORIZON_CAPACITY {
            problems.push(format!(
                "agent {i}: horizon {} does not fit a packet of {HORIZON_CAPACITY} entries",
                plan.horizons[i]
            ));
        }
        if plan.mode == Mode::Observer && plan.topology.ancestors(i).len() > ANCESTOR_CAPACITY {
            problems.push(format!(
                "agent {i}: {} ancestors exceed the relay capacity of {ANCESTOR_CAPACITY}",
                plan.topology.ancestors(i).len()
            ));
        }
    }
    Preflight {
        condition_26_a_priori: c26,
        v_star_mps: v_star,
        v_peak_mps: v_peak,
        wheel_peak_rad_s: wheel_peak,
        problems,
    }
}

/// The largest wheel speed (53) a speed `v_peak` of `P` may take: with `v = s cos(t)`
/// and `l w = s sin(t)` for the speed `s` of `P` at an angle `t` to the heading,
/// `|v| + b |w| <= s sqrt(1 + (b / l)^2)`, and `|w|` never exceeds `w_max`.
fn wheel_peak(plan: &Plan, v_peak: f64) -> f64 {
    let wheels = &plan.wheels;
    let ratio = wheels.half_axle_m / plan.law.l.abs();
    let by_heading = v_peak * (1.0 + ratio * ratio).sqrt();
    let by_turn_limit = v_peak + wheels.half_axle_m * plan.law.w_max;
    by_heading.min(by_turn_limit) / wheels.radius_m
}

/// Peak speed of `r(t) + rho_0i(t)` over one lap (or 60 s) after `ts`, for every agent,
/// with the leader's heading taken along the reference's direction of travel. The 20,001
/// instants are split between two threads (a maximum does not depend on the order): the
/// check runs before every simulation and run, and is about a tenth of a 400-s simulation.
pub fn peak_speed(plan: &Plan) -> f64 {
    const STEPS: usize = 20_000;
    let half = STEPS / 2;
    std::thread::scope(|scope| {
        let upper = scope.spawn(|| peak_speed_over(plan, half + 1..=STEPS, STEPS));
        let lower = peak_speed_over(plan, 0..=half, STEPS);
        lower.max(
            upper
                .join()
                .unwrap_or_else(|p| std::panic::resume_unwind(p)),
        )
    })
}

/// [`peak_speed`] over the instants `steps` of `0..=of`.
fn peak_speed_over(plan: &Plan, steps: std::ops::RangeInclusive<usize>, of: usize) -> f64 {
    let ts = plan.ts_s();
    let span = plan.reference.lap_s().unwrap_or(60.0).min(600.0);
    let h = 1e-4;
    let heading = |t: f64| {
        let d = plan.reference.at(t + h, ts) - plan.reference.at(t - h, ts);
        d.y.atan2(d.x)
    };
    let mut peak: f64 = 0.0;
    for s in steps {
        let t = ts + 2.0 * h + span * s as f64 / of as f64;
        // The reference and the heading at t - h and t + h, once for every agent.
        let (t0, t1) = (t - h, t + h);
        let (r0, r1) = (plan.reference.at(t0, ts), plan.reference.at(t1, ts));
        let (phi0, phi1) = (heading(t0), heading(t1));
        let (f0, f1) = (
            plan.formation.at(t0, ts, phi0),
            plan.formation.at(t1, ts, phi1),
        );
        for i in 0..plan.agents() {
            let p0 = r0 + f0.rho0(i);
            let p1 = r1 + f1.rho0(i);
            let v = (p1 - p0).norm() / (2.0 * h);
            if v.is_finite() {
                peak = peak.max(v);
            }
        }
    }
    peak
}

/// The bound (32) on the leader's steady tracking error,
/// `lim ||e_0|| <= c1 c2 / (1 - (||K_0|| + c1 ||K_0 - I||))`, eq. (32) of seed 001, from
/// (31): `c1` bounds `||Gamma_0||` (29), `c2` bounds the reference's step `||r(s+T) - r(s)||`
/// (30). None when condition (26) fails for these `c1` and `K_0`: the bound is then no bound.
pub fn leader_steady_bound(k0: Gain, c1: f64, c2: f64) -> Option<f64> {
    let rate = k0.norm() + c1 * k0.minus_identity_norm();
    (rate < 1.0).then(|| c1 * c2 / (1.0 - rate))
}

/// `c2` of (30): the largest step `||r(s+T) - r(s)||` of the reference over one lap (or
/// 60 s) after `ts`, sampled every T/20.
pub fn reference_step_max(plan: &Plan) -> f64 {
    let (ts, period) = (plan.ts_s(), plan.law.period_s);
    let span = plan.reference.lap_s().unwrap_or(60.0).min(600.0);
    let steps = ((span / period) * 20.0).ceil().min(2e6) as usize;
    (0..=steps)
        .map(|s| ts + span * s as f64 / steps as f64)
        .map(|t| (plan.reference.at(t + period, ts) - plan.reference.at(t, ts)).norm())
        .filter(|d| d.is_finite())
        .fold(0.0, f64::max)
}

/// The bound (32) of a plan's leader with `c1` the a priori bound `2 sin(T w_max / 2)` of
/// (26), or a measured `max ||Gamma_0||` when given, and `c2` =
/// [`reference_step_max`]`(plan)` (taken once by the caller: it walks a lap).
pub fn leader_steady_bound_of(plan: &Plan, gamma_max: Option<f64>, c2: f64) -> Option<f64> {
    let c1 = gamma_max.unwrap_or_else(|| gamma_norm_bound(plan.law.period_s, plan.law.w_max));
    leader_steady_bound(*plan.gains.first()?, c1, c2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::default_scenario;

    #[test]
    fn default_scenario_passes_with_the_spec_numbers() {
        let s = default_scenario();
        let p = check(&s.plan);
        assert!(p.ok(), "{:?}", p.problems);
        assert!((p.v_star_mps - 4.25).abs() < 1e-9);
        assert!((p.condition_26_a_priori - (0.8 + 2.0 * 0.1f64.sin() * 0.3)).abs() < 1e-12);
        assert!(
            p.v_peak_mps > 1.5 && p.v_peak_mps < 4.25,
            "peak {}",
            p.v_peak_mps
        );
    }

    #[test]
    fn a_wheel_speed_limit_below_the_demand_is_a_problem() {
        let mut s = default_scenario();
        let p = check(&s.plan);
        let peak = p.wheel_peak_rad_s;
        assert!(peak > p.v_peak_mps / s.plan.wheels.radius_m, "{peak}");
        s.plan.wheels.speed_max_rad_s = Some(peak * 1.01);
        assert!(check(&s.plan).ok());
        s.plan.wheels.speed_max_rad_s = Some(peak * 0.99);
        let p = check(&s.plan);
        assert!(p.problems[0].contains("eq. (53)"), "{:?}", p.problems);
    }

    #[test]
    fn slow_sampling_breaks_the_heading_limit_for_the_triangle() {
        // The spec's example: T = 0.05 s gives V* = 1.7 m/s, too slow for the outer robot.
        let mut s = default_scenario();
        s.plan.period_ns = 50_000_000;
        s.plan.law = crate::laws::LawParams::new(0.05, s.plan.law.l, s.plan.law.w_max);
        let p = check(&s.plan);
        assert!((p.v_star_mps - 1.7).abs() < 1e-9);
        assert!(!p.ok());
        assert!(p.problems[0].contains("V*"), "{:?}", p.problems);
    }

    #[test]
    fn bound_32_by_hand() {
        // K0 = diag(0.8, 0.7): ||K0|| = 0.8, ||K0 - I|| = 0.3; c1 = 0.2, c2 = 0.03:
        // 0.2 * 0.03 / (1 - (0.8 + 0.2 * 0.3)) = 0.006 / 0.14.
        let k = Gain { kx: 0.8, ky: 0.7 };
        let b = leader_steady_bound(k, 0.2, 0.03).unwrap();
        assert!((b - 0.006 / 0.14).abs() < 1e-15, "{b}");
        // (26) fails: 0.8 + 0.7 * 0.3 >= 1, no bound.
        assert_eq!(leader_steady_bound(k, 0.7, 0.03), None);
    }

    #[test]
    fn the_default_scenario_has_a_bound_32_above_its_reference_step() {
        let s = default_scenario();
        let c2 = reference_step_max(&s.plan);
        // The figure-eight's peak speed is below 2 m/s: a step of T = 20 ms under 4 cm.
        assert!(c2 > 0.005 && c2 < 0.04, "{c2}");
        let b = leader_steady_bound_of(&s.plan, None, c2).unwrap();
        let c1 = 2.0 * 0.1f64.sin();
        assert!(
            (b - c1 * c2 / (1.0 - (0.8 + c1 * 0.3))).abs() < 1e-12,
            "{b}"
        );
    }
}
