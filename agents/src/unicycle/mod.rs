//! Seed 001 as a [`Model`]: active predictive consensus tracking of unicycles.
//!
//! The first implementation of the agent interface. Each agent is today's [`Controller`]
//! (modes `active`, `observer`, `none`; paper and minimal horizons) publishing a
//! [`UnicycleBody`], eq. (24); its plant is the exact ZOH step (4) with the scenario's
//! mismatch; its record adds the wheel speeds of a differential drive, eq. (53).
//! [`sim`] runs the formation in virtual time with today's records.

pub mod sim;

use crate::agent::{Agent, Model, Record, Sample, Stamped, Start, Step, Value};
use crate::controller::{Controller, StepOutput};
use crate::instrument::CpuClock;
use crate::kinematics::{Input, State, zoh_step};
use crate::packet::{PacketView, UnicycleBody};
use crate::plan::Plan;
use crate::run_records::SampleRecord;
use crate::runner::{Logged, on_stack};

/// Everything the unicycle model needs: the plan every controller shares, where each
/// robot starts, and how the true plant differs from the model.
#[derive(Clone, Debug, PartialEq)]
pub struct UnicycleConfig {
    pub plan: Plan,
    /// Initial state per agent, leader first.
    pub initial: Vec<State>,
    /// The true plant applies `(v * mismatch[0], w * mismatch[1])`.
    pub mismatch: [f64; 2],
}

/// Seed 001's model.
#[derive(Clone, Debug)]
pub struct Unicycle {
    config: UnicycleConfig,
    /// Parents per agent, in inbox order.
    parents: Vec<Vec<usize>>,
}

/// One sample of one unicycle: today's [`SampleRecord`] without the loop's own fields
/// (agent, k, instant, timing), plus the wheel speeds.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UnicycleRecord {
    /// Measured state (px, py, phi).
    pub state: [f64; 3],
    /// Input (v, w) applied from this sample on.
    pub input: [f64; 2],
    /// Consensus tracking error e_i = y_i - r - rho_0i, eq. (5).
    pub error: [f64; 2],
    pub law_evals: u32,
    pub zoh_steps: u32,
    pub w_clips: u32,
    pub cpu_law_ns: u64,
    pub cpu_prediction_ns: u64,
    pub cpu_observer_ns: u64,
    pub horizon_miss: bool,
    /// ||Gamma_i||, condition (26).
    pub gamma_norm: f64,
    pub prediction_error_m: f64,
    /// A parent's newest packet was older than M T (after the start moment).
    pub coasted: bool,
    /// No data for the actual input: zero input applied.
    pub safe_stop: bool,
    /// Wheel speeds `[wl, wr]` of the input, eq. (53), rad/s.
    pub wheel_rad_s: [f64; 2],
}

impl Record for UnicycleRecord {
    const COLUMNS: &'static [&'static str] = &[
        "x",
        "y",
        "phi",
        "v",
        "w",
        "ex",
        "ey",
        "law_evals",
        "zoh_steps",
        "w_clips",
        "cpu_law_ns",
        "cpu_prediction_ns",
        "cpu_observer_ns",
        "horizon_miss",
        "gamma_norm",
        "prediction_error_m",
        "coasted",
        "safe_stop",
        "wheel_left_rad_s",
        "wheel_right_rad_s",
    ];

    fn values(&self, out: &mut impl FnMut(Value)) {
        floats(out, &self.state);
        floats(out, &self.input);
        floats(out, &self.error);
        for n in [self.law_evals, self.zoh_steps, self.w_clips] {
            out(Value::Int(i64::from(n)));
        }
        for ns in [
            self.cpu_law_ns,
            self.cpu_prediction_ns,
            self.cpu_observer_ns,
        ] {
            out(Value::Int(ns as i64));
        }
        out(Value::Bool(self.horizon_miss));
        floats(out, &[self.gamma_norm, self.prediction_error_m]);
        out(Value::Bool(self.coasted));
        out(Value::Bool(self.safe_stop));
        floats(out, &self.wheel_rad_s);
    }
}

fn floats(out: &mut impl FnMut(Value), values: &[f64]) {
    for &x in values {
        out(Value::Float(x));
    }
}

impl From<&Logged<UnicycleRecord>> for SampleRecord {
    /// Today's record of a sample, as the runs and reports read it.
    fn from(l: &Logged<UnicycleRecord>) -> SampleRecord {
        let r = &l.record;
        SampleRecord {
            agent: l.agent,
            k: l.k,
            t_ns: l.t_ns,
            state: r.state,
            input: r.input,
            error: r.error,
            law_evals: r.law_evals,
            zoh_steps: r.zoh_steps,
            w_clips: r.w_clips,
            cpu_law_ns: r.cpu_law_ns,
            cpu_prediction_ns: r.cpu_prediction_ns,
            cpu_observer_ns: r.cpu_observer_ns,
            cpu_executor_ns: l.timing.cpu_executor_ns,
            horizon_miss: r.horizon_miss,
            gamma_norm: r.gamma_norm,
            prediction_error_m: r.prediction_error_m,
            lateness_ns: l.timing.lateness_ns,
            compute_wall_ns: l.timing.compute_wall_ns,
            deadline_miss: l.timing.deadline_miss,
            coasted: r.coasted,
            safe_stop: r.safe_stop,
            phases: l.timing.phases,
        }
    }
}

/// One unicycle agent: its controller.
#[derive(Clone, Debug)]
pub struct UnicycleAgent {
    controller: Controller,
}

impl UnicycleAgent {
    fn record(&self, x: &State, out: &StepOutput) -> UnicycleRecord {
        let s = &out.stats;
        UnicycleRecord {
            state: x.to_array(),
            input: out.input.to_array(),
            error: s.error,
            law_evals: s.law_evals,
            zoh_steps: s.zoh_steps,
            w_clips: s.w_clips,
            cpu_law_ns: s.cpu_law_ns,
            cpu_prediction_ns: s.cpu_prediction_ns,
            cpu_observer_ns: s.cpu_observer_ns,
            horizon_miss: s.horizon_miss,
            gamma_norm: s.gamma_norm,
            prediction_error_m: s.prediction_error_m,
            coasted: s.coasted,
            safe_stop: s.safe_stop,
            wheel_rad_s: self.controller.plan().wheels.speeds(out.input),
        }
    }
}

impl Agent<Unicycle> for UnicycleAgent {
    fn step<C: CpuClock>(
        &mut self,
        now: Sample,
        x: &State,
        inbox: &[Option<Stamped<'_, UnicycleBody>>],
        out: &mut UnicycleBody,
        cpu: &C,
    ) -> Step<Input, UnicycleRecord> {
        let mode = self.controller.plan().mode;
        let controller = &mut self.controller;
        let view = |slot: usize| inbox[slot].as_ref().map(|p| p.view());
        let o = on_stack(inbox.len(), view, |views: &[Option<PacketView<'_>>]| {
            let mut produced = None;
            out.fill(mode, |slots| {
                let o = controller.step(now.k, now.t_ns, *x, views, slots, cpu);
                produced = Some(o);
                o.meta
            })
            .expect("the controller keeps its horizon within the packet's capacity");
            produced.expect("the controller ran inside fill")
        });
        let s = &o.stats;
        Step {
            input: o.input,
            record: self.record(x, &o),
            safe_stop: s.safe_stop,
            cpu_ns: s.cpu_law_ns + s.cpu_prediction_ns + s.cpu_observer_ns,
        }
    }
}

impl Unicycle {
    /// The model of a validated configuration; every agent reads its parents in the
    /// topology.
    pub fn new(config: UnicycleConfig) -> Self {
        let parents = (0..config.plan.agents())
            .map(|i| {
                config
                    .plan
                    .topology
                    .parents(i)
                    .iter()
                    .map(|&(j, _)| j)
                    .collect()
            })
            .collect();
        Unicycle { config, parents }
    }

    pub fn config(&self) -> &UnicycleConfig {
        &self.config
    }

    /// Agent `id` at the start of a run.
    pub fn agent(&self, id: usize) -> UnicycleAgent {
        UnicycleAgent {
            controller: Controller::new(&self.config.plan, id),
        }
    }

    /// The robot received its last input and then stopped: one period on from its last
    /// packet (its own prediction when it published one); the law continues from the
    /// turn rate it last applied, for Psi~ (9).
    pub fn resume(&self, id: usize, last: &Stamped<'_, UnicycleBody>) -> (UnicycleAgent, State) {
        let plan = &self.config.plan;
        let v = last.view();
        let (x, w) = match (v.states.first(), v.inputs.first()) {
            (Some(&s), Some(&u)) => {
                let x = match v.states.get(1) {
                    Some(&next) => State::from_array(next),
                    None => zoh_step(
                        State::from_array(s),
                        Input::from_array(u),
                        plan.law.period_s,
                        plan.law.l,
                    ),
                };
                (x, u[1])
            }
            _ => (self.config.initial[id], 0.0),
        };
        let mut agent = self.agent(id);
        agent.controller.restore_turn_rate(w);
        (agent, x)
    }

    /// `H_i` of agent `id`, the predicted steps it publishes.
    pub fn horizon(&self, id: usize) -> usize {
        Controller::new(&self.config.plan, id).horizon()
    }
}

impl Model for Unicycle {
    const NAME: &'static str = "unicycle";
    type State = State;
    type Input = Input;
    type Body = UnicycleBody;
    type Record = UnicycleRecord;
    type Agent = UnicycleAgent;

    fn period_ns(&self) -> i64 {
        self.config.plan.period_ns
    }

    /// Each agent reads its parents in the topology.
    fn graph(&self) -> &[Vec<usize>] {
        &self.parents
    }

    /// The scenario's initial state, or, for a restarted robot, [`Unicycle::resume`].
    fn start(&self, id: usize, from: Start<'_, UnicycleBody>) -> (UnicycleAgent, State) {
        match from {
            Start::Initial => (self.agent(id), self.config.initial[id]),
            Start::Resume { last, .. } => self.resume(id, &last),
        }
    }

    /// The exact ZOH step (4) of the true plant (the input scaled by the mismatch).
    fn plant(&self, _id: usize, x: &State, u: &Input, tau_ns: i64) -> State {
        let plan = &self.config.plan;
        let m = self.config.mismatch;
        let applied = Input::new(u.v * m[0], u.w * m[1]);
        // A whole period uses T exactly as the law does, so the plant matches its model.
        let tau_s = if tau_ns == plan.period_ns {
            plan.law.period_s
        } else {
            Plan::seconds(tau_ns)
        };
        zoh_step(*x, applied, tau_s, plan.law.l)
    }

    // The safe input is the default, zero speed: a unicycle that stops stands still. A
    // packet reaches M T after its stamp, assumption (1), the default reach.
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::Timing;

    #[test]
    fn logged_columns_and_values_agree() {
        let record = UnicycleRecord::default();
        let logged = Logged {
            agent: 0,
            k: 0,
            t_ns: 0,
            timing: Timing::default(),
            record,
        };
        let mut values = 0;
        logged.values(&mut |_| values += 1);
        assert_eq!(Logged::<UnicycleRecord>::columns().count(), values);
    }
}
