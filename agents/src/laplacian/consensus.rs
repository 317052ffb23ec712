//! Consensus and centre-of-mass tracking of double integrators (section IV).
//!
//! - Velocity consensus (8): `xddot = -L xdot + b u`, leader law (29)
//!   `u = N k sat(xdot_cm_d - xdot_cm)`, `xdot_cm_d = r(t)`.
//! - Position consensus (30)-(31): each agent applies `xddot = -lambda xdot - L Ydot + b u`
//!   so that `Ydot = xdot + lambda x` obeys `Yddot = -L Ydot + b u`; the leader applies
//!   `u = N k sat(Ydot_cm_d - Ydot_cm)` with `Ydot_cm_d = r' + lambda r`, so that the
//!   centre of mass tracks the position reference r (for constant r, `X -> Ydot_cm_d / lambda`).
//!
//! The leader computes the centre of mass from the full state or from its observer's
//! estimate. The model is integrated by classical Runge-Kutta with a fixed step.

use nalgebra::{DMatrix, DVector};

use super::graph::Graph;
use super::observer::Observer;
use super::reference::Reference;

/// Which quantity the agents agree on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Consensus {
    /// Velocities, model (8).
    Velocity,
    /// Positions, model (30) with `Ydot = xdot + lambda x`.
    Position { lambda: f64 },
}

/// `sat(s)`: `s` clipped to `[-limit, limit]`.
pub fn sat(value: f64, limit: f64) -> f64 {
    value.clamp(-limit, limit)
}

/// The leader's tracking law (29)/(31): `u = N k sat(desired - centre)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeaderLaw {
    /// N, the number of agents.
    pub agents: usize,
    /// k > 0.
    pub gain: f64,
    /// The saturation limit of `sat`.
    pub saturation: f64,
}

impl LeaderLaw {
    pub fn input(&self, desired: f64, centre: f64) -> f64 {
        self.agents as f64 * self.gain * sat(desired - centre, self.saturation)
    }
}

/// The state of every agent, and the leader's estimate when it runs an observer.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    pub position: DVector<f64>,
    pub velocity: DVector<f64>,
    /// The observer's estimate of the consensus variable (`xdot` or `Ydot`).
    pub estimate: Option<DVector<f64>>,
}

/// One recorded instant.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub t: f64,
    pub state: State,
    /// `r(t)`.
    pub reference: f64,
    /// The leader's input u.
    pub input: f64,
}

/// A whole run.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    pub consensus: Consensus,
    pub samples: Vec<Sample>,
}

/// The closed loop of section IV: network, leader, law, reference and optional observer.
#[derive(Clone, Debug, PartialEq)]
pub struct ConsensusSystem {
    /// `A = -L`.
    a: DMatrix<f64>,
    /// The leader, counted from 0.
    leader: usize,
    consensus: Consensus,
    law: LeaderLaw,
    reference: Reference,
    observer: Option<Observer>,
}

impl ConsensusSystem {
    /// `leader` counts from 1; `graph.agent(leader)` must have accepted it.
    pub fn new(
        graph: &Graph,
        leader: usize,
        consensus: Consensus,
        law: LeaderLaw,
        reference: Reference,
        observer: Option<Observer>,
    ) -> Self {
        Self {
            a: graph.system_matrix().to_f64(),
            leader: leader - 1,
            consensus,
            law,
            reference,
            observer,
        }
    }

    /// The variable the network (8)/(30) couples: `xdot`, or `Ydot = xdot + lambda x`.
    pub fn coupled(&self, position: &DVector<f64>, velocity: &DVector<f64>) -> DVector<f64> {
        match self.consensus {
            Consensus::Velocity => velocity.clone(),
            Consensus::Position { lambda } => velocity + position * lambda,
        }
    }

    /// The desired centre of mass of the coupled variable: `r`, or `r' + lambda r`.
    pub fn desired(&self, t: f64) -> f64 {
        match self.consensus {
            Consensus::Velocity => self.reference.value(t),
            Consensus::Position { lambda } => {
                self.reference.rate(t) + lambda * self.reference.value(t)
            }
        }
    }

    /// The leader's input at `state`, from the estimate when there is an observer.
    pub fn input(&self, t: f64, state: &State) -> f64 {
        let centre = match &state.estimate {
            Some(estimate) => estimate.mean(),
            None => self.coupled(&state.position, &state.velocity).mean(),
        };
        self.law.input(self.desired(t), centre)
    }

    /// The time derivative of the closed loop.
    fn derivative(&self, t: f64, state: &State) -> State {
        let u = self.input(t, state);
        let coupled = self.coupled(&state.position, &state.velocity);
        let mut acceleration = &self.a * &coupled;
        if let Consensus::Position { lambda } = self.consensus {
            acceleration -= &state.velocity * lambda;
        }
        acceleration[self.leader] += u;
        let estimate = match (&self.observer, &state.estimate) {
            (Some(observer), Some(w)) => {
                Some(observer.derivative(&self.a, w, u, coupled[self.leader]))
            }
            _ => None,
        };
        State {
            position: state.velocity.clone(),
            velocity: acceleration,
            estimate,
        }
    }

    /// Integrates from `initial` at t = 0 for `steps` steps of `dt_s`, recording every step.
    pub fn simulate(&self, initial: State, dt_s: f64, steps: usize) -> Trajectory {
        let mut samples = Vec::with_capacity(steps + 1);
        let mut state = initial;
        for k in 0..=steps {
            let t = k as f64 * dt_s;
            samples.push(Sample {
                t,
                reference: self.reference.value(t),
                input: self.input(t, &state),
                state: state.clone(),
            });
            if k < steps {
                state = self.runge_kutta_step(t, &state, dt_s);
            }
        }
        Trajectory {
            consensus: self.consensus,
            samples,
        }
    }

    fn runge_kutta_step(&self, t: f64, s: &State, h: f64) -> State {
        let k1 = self.derivative(t, s);
        let k2 = self.derivative(t + h / 2.0, &s.plus(&k1, h / 2.0));
        let k3 = self.derivative(t + h / 2.0, &s.plus(&k2, h / 2.0));
        let k4 = self.derivative(t + h, &s.plus(&k3, h));
        let mut next = s.plus(&k1, h / 6.0);
        next = next.plus(&k2, h / 3.0);
        next = next.plus(&k3, h / 3.0);
        next.plus(&k4, h / 6.0)
    }
}

impl State {
    /// `self + h * rate`.
    fn plus(&self, rate: &State, h: f64) -> State {
        State {
            position: &self.position + &rate.position * h,
            velocity: &self.velocity + &rate.velocity * h,
            estimate: match (&self.estimate, &rate.estimate) {
                (Some(w), Some(dw)) => Some(w + dw * h),
                _ => None,
            },
        }
    }
}

impl Trajectory {
    /// The tracked quantity of every agent: velocities (8) or positions (30).
    pub fn tracked(&self, sample: &Sample) -> DVector<f64> {
        match self.consensus {
            Consensus::Velocity => sample.state.velocity.clone(),
            Consensus::Position { .. } => sample.state.position.clone(),
        }
    }

    /// The coupled variable `xdot` or `Ydot` of every agent.
    pub fn coupled(&self, sample: &Sample) -> DVector<f64> {
        match self.consensus {
            Consensus::Velocity => sample.state.velocity.clone(),
            Consensus::Position { lambda } => {
                &sample.state.velocity + &sample.state.position * lambda
            }
        }
    }

    /// `coupled - estimate`, per agent, when there is an observer.
    pub fn observer_error(&self, sample: &Sample) -> Option<DVector<f64>> {
        let estimate = sample.state.estimate.as_ref()?;
        Some(self.coupled(sample) - estimate)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring3(consensus: Consensus, reference: Reference, observed: bool) -> ConsensusSystem {
        let g = Graph::parse("ring:3").unwrap();
        let observer =
            observed.then(|| Observer::by_pole_placement(&g, 1, &[-3.0, -4.0, -5.0]).unwrap());
        let law = LeaderLaw {
            agents: 3,
            gain: 1.0,
            saturation: 1.0,
        };
        ConsensusSystem::new(&g, 1, consensus, law, reference, observer)
    }

    fn initial(observed: bool) -> State {
        State {
            position: DVector::from_vec(vec![1.0, -2.0, 0.5]),
            velocity: DVector::from_vec(vec![2.0, -1.5, 0.5]),
            estimate: observed.then(|| DVector::zeros(3)),
        }
    }

    /// Largest |q_i - mean q| and largest |q_i - r| at the end of the run.
    fn final_errors(run: &Trajectory) -> (f64, f64) {
        let last = run.samples.last().unwrap();
        let q = run.tracked(last);
        let mean = q.mean();
        let consensus = q.iter().map(|v| (v - mean).abs()).fold(0.0, f64::max);
        let tracking = q
            .iter()
            .map(|v| (v - last.reference).abs())
            .fold(0.0, f64::max);
        (consensus, tracking)
    }

    #[test]
    fn sat_clips_to_the_limit() {
        assert_eq!(sat(3.0, 1.0), 1.0);
        assert_eq!(sat(-3.0, 1.0), -1.0);
        assert_eq!(sat(0.25, 1.0), 0.25);
    }

    #[test]
    fn velocity_consensus_reaches_a_constant_reference_with_and_without_observer() {
        for observed in [false, true] {
            let system = ring3(
                Consensus::Velocity,
                Reference::Constant { value: 1.5 },
                observed,
            );
            let run = system.simulate(initial(observed), 0.01, 4000);
            let (consensus, tracking) = final_errors(&run);
            assert!(
                consensus < 1e-6 && tracking < 1e-6,
                "observer {observed}: {consensus} {tracking}"
            );
        }
    }

    #[test]
    fn position_consensus_reaches_a_constant_reference_with_and_without_observer() {
        for observed in [false, true] {
            let consensus = Consensus::Position { lambda: 1.0 };
            let system = ring3(consensus, Reference::Constant { value: 2.0 }, observed);
            let run = system.simulate(initial(observed), 0.01, 4000);
            let (consensus, tracking) = final_errors(&run);
            assert!(
                consensus < 1e-6 && tracking < 1e-6,
                "observer {observed}: {consensus} {tracking}"
            );
            let v = &run.samples.last().unwrap().state.velocity;
            assert!(v.amax() < 1e-6, "agents still move: {v}");
        }
    }

    #[test]
    fn observer_error_decays_at_the_placed_rate() {
        let system = ring3(
            Consensus::Velocity,
            Reference::Constant { value: 1.0 },
            true,
        );
        let run = system.simulate(initial(true), 0.01, 1000);
        let norm = |k: usize| run.observer_error(&run.samples[k]).unwrap().norm();
        let start = norm(0);
        assert!(start > 1.0);
        // Slowest placed pole -3: after 5 s the error is below e^-15 times a modest constant.
        assert!(norm(500) < 1e-4 * start, "{} -> {}", start, norm(500));
        assert!(norm(1000) < norm(500) * 1e-4);
    }

    /// Velocity consensus of the ring tracking the sine `(offset, amplitude, omega_rad_s)`
    /// for `steps` of 10 ms, with or without the observer.
    fn sine_run(
        (offset, amplitude, omega_rad_s): (f64, f64, f64),
        observer: bool,
        steps: usize,
    ) -> Trajectory {
        let reference = Reference::Sine {
            offset,
            amplitude,
            omega_rad_s,
            phase_rad: 0.0,
        };
        ring3(Consensus::Velocity, reference, observer).simulate(initial(observer), 0.01, steps)
    }

    #[test]
    fn leader_input_never_exceeds_n_k_times_the_saturation() {
        let run = sine_run((0.0, 3.0, 0.5), true, 2000);
        let peak = run
            .samples
            .iter()
            .map(|s| s.input.abs())
            .fold(0.0, f64::max);
        assert!(peak <= 3.0 + 1e-12 && peak > 2.9, "{peak}");
    }

    #[test]
    fn centre_of_mass_follows_a_slow_time_varying_reference_with_a_small_bias() {
        let run = sine_run((1.0, 1.0, 0.1), false, 4000);
        for s in &run.samples[2000..] {
            let centre = s.state.velocity.mean();
            // With k = 1 the centre lags r by about r'/k <= 0.1.
            assert!(
                (centre - s.reference).abs() < 0.15,
                "t = {}: {centre} vs {}",
                s.t,
                s.reference
            );
        }
    }
}
