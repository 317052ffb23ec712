//! Seed 000 as sampled agents: the second implementation of the agent interface.
//!
//! Each agent i samples at `kT + eps_i`, computes one acceleration and holds it for a
//! period (zero-order hold); its plant is exact for a constant acceleration,
//! `x+ = x + v T + a T^2 / 2`, `v+ = v + a T`. With the coupled variable `q = v`
//! (velocity consensus (8)) or `q = Ydot = v + lambda x` (position consensus (30)):
//!
//! `a_i = -sum_j a_ij (q_i - q_j) [- lambda v_i] + b_i u`,
//!
//! `u` the leader's law (29)/(31), `u = N k sat(q_cm_d - q_cm)`, with the centre of mass
//! from every agent's packet (full state: the leader reads every agent) or from its
//! Luenberger observer run in sampled time on its own output only. A packet carries the
//! sender's position, velocity and held acceleration with its sample instant; a receiver
//! extrapolates it to its own instant under the hold (exact within the sender's period).
//! Agent ids count from 0 here; the scenario file's `leader` counts from 1.

use std::sync::Arc;

use super::consensus::{Consensus, LeaderLaw};
use super::reference::Reference;
use super::scenario::{Scenario, ScenarioError};
use crate::agent::{Agent, Body, BodyError, Model, Sample, Stamped, Start, Step};
use crate::instrument::CpuClock;
use crate::runner::MAX_NEIGHBOURS;

/// Most agents whose estimates the leader's packet carries (and most agents a sampled
/// run may have: the full-state leader reads every other agent).
pub const ESTIMATE_CAPACITY: usize = MAX_NEIGHBOURS;

/// Position and velocity of one double integrator.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Motion {
    pub position: f64,
    pub velocity: f64,
}

impl Motion {
    /// The state `tau_s` on while holding acceleration `a`: exact for the hold.
    pub fn held(&self, a: f64, tau_s: f64) -> Motion {
        Motion {
            position: self.position + self.velocity * tau_s + 0.5 * a * tau_s * tau_s,
            velocity: self.velocity + a * tau_s,
        }
    }
}

/// The packet body: the sender's state at its sample, the acceleration it holds from
/// then on, and (the leader with an observer) its estimate of every agent's coupled
/// variable.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct DoubleIntegratorBody {
    /// The sample instant the state is at, ns since t0.
    pub sample_ns: i64,
    pub position: f64,
    pub velocity: f64,
    /// The acceleration held from `sample_ns` on.
    pub acceleration: f64,
    /// Valid entries of `estimate` (0 unless the leader runs an observer).
    pub estimate_len: u32,
    /// Explicit padding, so that no byte is uninitialised.
    pub _pad: u32,
    /// The leader's estimate of each agent's coupled variable at `sample_ns`.
    pub estimate: [f64; ESTIMATE_CAPACITY],
}

const BODY_FIXED_BYTES: usize = 40;

const _: () = {
    use std::mem::{offset_of, size_of};
    assert!(offset_of!(DoubleIntegratorBody, estimate) == BODY_FIXED_BYTES);
    assert!(size_of::<DoubleIntegratorBody>() == BODY_FIXED_BYTES + 8 * ESTIMATE_CAPACITY);
};

impl DoubleIntegratorBody {
    /// The sender's state extrapolated to `t_ns` under its hold.
    pub fn at(&self, t_ns: i64) -> Motion {
        Motion {
            position: self.position,
            velocity: self.velocity,
        }
        .held(self.acceleration, seconds(t_ns - self.sample_ns))
    }

    /// The valid part of the estimate.
    pub fn estimate(&self) -> &[f64] {
        &self.estimate[..(self.estimate_len as usize).min(ESTIMATE_CAPACITY)]
    }
}

// SAFETY: `#[repr(C)]`, numbers only with explicit padding (the asserts above leave no
// hole), so every byte is initialised and every bit pattern is a value; no pointers.
unsafe impl Body for DoubleIntegratorBody {
    const LAYOUT: &'static str = "phalanx.double-integrator.v1";

    fn zeroed() -> Self {
        DoubleIntegratorBody {
            sample_ns: 0,
            position: 0.0,
            velocity: 0.0,
            acceleration: 0.0,
            estimate_len: 0,
            _pad: 0,
            estimate: [0.0; ESTIMATE_CAPACITY],
        }
    }

    fn valid_bytes(&self) -> usize {
        BODY_FIXED_BYTES + 8 * self.estimate().len()
    }

    fn check(&self) -> Result<(), BodyError> {
        if self.estimate_len as usize > ESTIMATE_CAPACITY {
            return Err(BodyError::AboveCapacity {
                field: "estimate_len",
                len: self.estimate_len,
                capacity: ESTIMATE_CAPACITY,
            });
        }
        let state = [self.position, self.velocity, self.acceleration];
        if !state.iter().all(|v| v.is_finite()) {
            return Err(BodyError::NotFinite { field: "state" });
        }
        if !self.estimate().iter().all(|v| v.is_finite()) {
            return Err(BodyError::NotFinite { field: "estimate" });
        }
        Ok(())
    }
}

crate::record! {
    /// One sample of one agent: what `phalanx simulate` writes for seed 000 (position,
    /// velocity, reference, estimate) and the acceleration it holds.
    #[repr(C)]
    pub struct DoubleIntegratorRecord {
        pub position: f64,
        pub velocity: f64,
        /// r(t): the centre of mass's reference velocity (8) or position (30).
        pub reference: f64,
        /// The leader's estimate of this agent's coupled variable (the leader's own, or the
        /// newest a follower got from the leader's packet; NaN without one).
        pub estimate: f64,
        /// The acceleration held from this sample on.
        pub acceleration: f64,
        /// The data ran out: it brakes.
        pub safe_stop: bool,
    }
}

/// The leader's Luenberger observer `w^' = A w^ + b u + G (y - w^_leader)` in sampled
/// time, integrated by RK4 within each period on the leader's own output under its hold.
#[derive(Clone, Debug, PartialEq)]
pub struct ObserverSpec {
    /// `A = -L`, row-major, n x n.
    pub a: Vec<f64>,
    /// G.
    pub gain: Vec<f64>,
    /// w^(0).
    pub initial: Vec<f64>,
}

/// Everything the sampled double integrators need.
#[derive(Clone, Debug, PartialEq)]
pub struct DoubleIntegratorConfig {
    /// T, ns.
    pub period_ns: i64,
    /// The leader, from 0.
    pub leader: usize,
    pub consensus: Consensus,
    pub law: LeaderLaw,
    pub reference: Reference,
    /// `(j, a_ij)` for every j that agent i receives from (row i of L).
    pub inputs: Vec<Vec<(usize, f64)>>,
    /// State at t = 0 per agent.
    pub initial: Vec<Motion>,
    /// The leader estimates the centre of mass (else it reads every agent).
    pub observer: Option<ObserverSpec>,
    /// How long a packet stays good after its stamp (the network's bound M T), ns.
    pub reach_ns: i64,
}

impl DoubleIntegratorConfig {
    /// The sampled agents of a seed-000 scenario.
    pub fn from_scenario(s: &Scenario) -> Result<Self, ScenarioError> {
        let n = s.graph.agent_count();
        if n > ESTIMATE_CAPACITY {
            return Err(ScenarioError::Invalid {
                file: s.source.clone(),
                field: "graph".into(),
                value: s.graph_text.clone(),
                expected: format!(
                    "has {n} agents; sampled agents support at most {ESTIMATE_CAPACITY}"
                ),
            });
        }
        let l = s.graph.laplacian().to_f64();
        let inputs = (0..n)
            .map(|i| {
                (0..n)
                    .filter(|&j| j != i && l[(i, j)] != 0.0)
                    .map(|j| (j, -l[(i, j)]))
                    .collect()
            })
            .collect();
        let observer = s.observer.as_ref().map(|(_, o)| ObserverSpec {
            a: (0..n * n).map(|ij| -l[(ij / n, ij % n)]).collect(),
            gain: o.gain().iter().copied().collect(),
            initial: s
                .initial
                .estimate
                .as_ref()
                .map_or_else(|| vec![0.0; n], |w| w.iter().copied().collect()),
        });
        Ok(DoubleIntegratorConfig {
            period_ns: s.sampled.period_ns,
            leader: s.leader - 1,
            consensus: s.consensus,
            law: s.law,
            reference: s.reference.clone(),
            inputs,
            initial: (0..n)
                .map(|i| Motion {
                    position: s.initial.position[i],
                    velocity: s.initial.velocity[i],
                })
                .collect(),
            observer,
            reach_ns: s.sampled.m as i64 * s.sampled.period_ns,
        })
    }

    fn agents(&self) -> usize {
        self.initial.len()
    }

    /// The coupled variable: `v` (8) or `Ydot = v + lambda x` (30).
    pub fn coupled(&self, m: &Motion) -> f64 {
        match self.consensus {
            Consensus::Velocity => m.velocity,
            Consensus::Position { lambda } => m.velocity + lambda * m.position,
        }
    }

    /// The desired centre of mass of the coupled variable: `r`, or `r' + lambda r`.
    fn desired(&self, t_s: f64) -> f64 {
        match self.consensus {
            Consensus::Velocity => self.reference.value(t_s),
            Consensus::Position { lambda } => {
                self.reference.rate(t_s) + lambda * self.reference.value(t_s)
            }
        }
    }

    /// Braking to rest within one period: `a = -v / T`.
    fn brake(&self, m: &Motion) -> f64 {
        -m.velocity / seconds(self.period_ns)
    }
}

fn seconds(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

/// Seed 000's model, sampled.
#[derive(Clone, Debug)]
pub struct DoubleIntegrator {
    config: Arc<DoubleIntegratorConfig>,
    /// The agents each agent reads, in inbox order.
    neighbours: Vec<Vec<usize>>,
    /// `a_ij` per inbox slot (0 for the agents only the full-state leader reads).
    weights: Vec<Vec<f64>>,
}

/// The leader's observer as it runs: its estimate, the instant it stands at, what it
/// held since, and scratch for RK4 (allocated once).
#[derive(Clone, Debug)]
struct ObserverState {
    spec: ObserverSpec,
    w: Vec<f64>,
    since_ns: Option<i64>,
    /// The leader's state at `since_ns`, its held acceleration and its input u.
    held: (Motion, f64, f64),
    k: [Vec<f64>; 4],
    tmp: Vec<f64>,
}

impl ObserverState {
    fn new(spec: &ObserverSpec) -> Self {
        let n = spec.initial.len();
        ObserverState {
            w: spec.initial.clone(),
            spec: spec.clone(),
            since_ns: None,
            held: (Motion::default(), 0.0, 0.0),
            k: std::array::from_fn(|_| vec![0.0; n]),
            tmp: vec![0.0; n],
        }
    }

    /// `dw = A w + G (y - w_leader) + e_leader u`.
    fn derivative(spec: &ObserverSpec, leader: usize, w: &[f64], y: f64, u: f64, dw: &mut [f64]) {
        let n = w.len();
        let innovation = y - w[leader];
        for (i, d) in dw.iter_mut().enumerate() {
            let row = &spec.a[i * n..(i + 1) * n];
            let aw: f64 = row.iter().zip(w).map(|(a, w)| a * w).sum();
            *d = aw + spec.gain[i] * innovation;
        }
        dw[leader] += u;
    }

    /// Advances the estimate to `t_ns` under what the leader held since the last sample.
    fn advance(&mut self, cfg: &DoubleIntegratorConfig, t_ns: i64) {
        let Some(since) = self.since_ns else {
            return;
        };
        let span_ns = t_ns - since;
        if span_ns <= 0 {
            return;
        }
        // Steps of at most 1 ms: the estimate's own error stays far below the hold's.
        let steps = (span_ns as u64).div_ceil(1_000_000).max(1) as usize;
        let h = seconds(span_ns) / steps as f64;
        let (m0, a, u) = self.held;
        let leader = cfg.leader;
        let y = |tau: f64| cfg.coupled(&m0.held(a, tau));
        for s in 0..steps {
            let tau = s as f64 * h;
            self.rk4_step(leader, h, [y(tau), y(tau + 0.5 * h), y(tau + h)], u);
        }
    }

    fn rk4_step(&mut self, leader: usize, h: f64, y: [f64; 3], u: f64) {
        let ObserverState {
            spec, w, k, tmp, ..
        } = self;
        let stages = [(0.0, y[0]), (0.5, y[1]), (0.5, y[1]), (1.0, y[2])];
        for (stage, &(frac, ys)) in stages.iter().enumerate() {
            for i in 0..w.len() {
                tmp[i] = if stage == 0 {
                    w[i]
                } else {
                    w[i] + frac * h * k[stage - 1][i]
                };
            }
            Self::derivative(spec, leader, tmp, ys, u, &mut k[stage]);
        }
        for i in 0..w.len() {
            w[i] += h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
        }
    }

    fn centre(&self) -> f64 {
        self.w.iter().sum::<f64>() / self.w.len() as f64
    }
}

/// The leader's law (29)/(31) at `t_ns` with the centre of mass of the coupled variable:
/// its observer's estimate, or the mean of its own `q_i` and every agent it sees.
fn leader_input(
    cfg: &DoubleIntegratorConfig,
    observer: Option<&mut ObserverState>,
    t_ns: i64,
    q_i: f64,
    seen: &Seen,
) -> f64 {
    let centre = match observer {
        Some(obs) => {
            obs.advance(cfg, t_ns);
            obs.centre()
        }
        None => (seen.sum + q_i) / cfg.agents() as f64,
    };
    cfg.law.input(cfg.desired(seconds(t_ns)), centre)
}

/// One sampled double integrator.
#[derive(Clone, Debug)]
pub struct DoubleIntegratorAgent {
    id: usize,
    config: Arc<DoubleIntegratorConfig>,
    neighbours: Vec<usize>,
    weights: Vec<f64>,
    observer: Option<ObserverState>,
}

/// What one agent sees of its neighbours at its sample.
struct Seen {
    /// `sum_j a_ij (q_j - q_i)`.
    coupling: f64,
    /// Sum of the neighbours' coupled variables (the full-state centre of mass).
    sum: f64,
    /// Some neighbour's newest packet is beyond its reach.
    ran_out: bool,
}

impl DoubleIntegratorAgent {
    /// The neighbours' states at `t_ns`, each extrapolated from its newest packet (or,
    /// before its first packet, from its initial state at t = 0 holding no acceleration).
    fn see(
        &self,
        t_ns: i64,
        q_i: f64,
        inbox: &[Option<Stamped<'_, DoubleIntegratorBody>>],
    ) -> Seen {
        let cfg = &*self.config;
        let mut seen = Seen {
            coupling: 0.0,
            sum: 0.0,
            ran_out: false,
        };
        for (slot, &j) in self.neighbours.iter().enumerate() {
            let (m, stamp_ns) = match inbox.get(slot).copied().flatten() {
                Some(p) => (p.body.at(t_ns), p.body.sample_ns),
                None => (cfg.initial[j].held(0.0, seconds(t_ns)), 0),
            };
            seen.ran_out |= t_ns > stamp_ns + cfg.reach_ns;
            let q_j = cfg.coupled(&m);
            seen.coupling += self.weights[slot] * (q_j - q_i);
            seen.sum += q_j;
        }
        seen
    }

    /// The leader's estimate of this agent's coupled variable, if it has one.
    fn estimate(&self, inbox: &[Option<Stamped<'_, DoubleIntegratorBody>>]) -> f64 {
        if let Some(obs) = &self.observer {
            return obs.w[self.id];
        }
        let leader = self.config.leader;
        self.neighbours
            .iter()
            .position(|&j| j == leader)
            .and_then(|slot| inbox.get(slot).copied().flatten())
            .and_then(|p| p.body.estimate().get(self.id).copied())
            .unwrap_or(f64::NAN)
    }

    fn publish(&self, t_ns: i64, x: &Motion, a: f64, out: &mut DoubleIntegratorBody) {
        out.sample_ns = t_ns;
        out.position = x.position;
        out.velocity = x.velocity;
        out.acceleration = a;
        out.estimate_len = 0;
        if let Some(obs) = &self.observer {
            out.estimate[..obs.w.len()].copy_from_slice(&obs.w);
            out.estimate_len = obs.w.len() as u32;
        }
    }
}

impl Agent<DoubleIntegrator> for DoubleIntegratorAgent {
    /// Consensus (8) or (30)-(31) at agent i: `a_i = sum_j a_ij (q_j - q_i) [- lambda
    /// v_i] + b_i u`.
    fn step<C: CpuClock>(
        &mut self,
        now: Sample,
        x: &Motion,
        inbox: &[Option<Stamped<'_, DoubleIntegratorBody>>],
        out: &mut DoubleIntegratorBody,
        cpu: &C,
    ) -> Step<f64, DoubleIntegratorRecord> {
        let c0 = cpu.now_ns();
        let cfg = &*self.config;
        let q_i = cfg.coupled(x);
        let seen = self.see(now.t_ns, q_i, inbox);
        let mut a = seen.coupling;
        if let Consensus::Position { lambda } = cfg.consensus {
            a -= lambda * x.velocity;
        }
        let u = if self.id == cfg.leader {
            leader_input(cfg, self.observer.as_mut(), now.t_ns, q_i, &seen)
        } else {
            0.0
        };
        a += u;
        if seen.ran_out {
            a = cfg.brake(x);
        }
        if let Some(obs) = &mut self.observer {
            obs.held = (*x, a, u);
            obs.since_ns = Some(now.t_ns);
        }
        self.publish(now.t_ns, x, a, out);
        let record = DoubleIntegratorRecord {
            position: x.position,
            velocity: x.velocity,
            reference: cfg.reference.value(seconds(now.t_ns)),
            estimate: self.estimate(inbox),
            acceleration: a,
            safe_stop: seen.ran_out,
        };
        Step {
            input: a,
            record,
            safe_stop: seen.ran_out,
            cpu_ns: cpu.now_ns().saturating_sub(c0),
        }
    }
}

impl DoubleIntegrator {
    /// The sampled agents of scenario `s` in virtual time: its offsets, its duration, and
    /// its `[network]` on every edge the agents read along.
    pub fn sim_setup(&self, s: &Scenario) -> crate::sim::Setup {
        let n = self.config.agents();
        let links = (0..n)
            .flat_map(|to| self.neighbours[to].iter().map(move |&from| (from, to)))
            .map(|(from, to)| (from, to, s.sampled.link))
            .collect();
        crate::sim::Setup {
            offsets_ns: s.sampled.offsets_ns(n),
            duration_ns: (s.duration_s * 1e9).round() as i64,
            network: crate::sim::NetworkSetup {
                links,
                seed: s.sampled.network_seed,
                bound_ns: s.sampled.m as i64 * s.sampled.period_ns,
                in_flight: s.sampled.m + 4,
                publish_ns: crate::network::publish_allowances_ns(
                    s.sampled.budgets_ns.as_deref(),
                    n,
                    s.sampled.period_ns,
                ),
            },
            outages: Vec::new(),
        }
    }
}

impl DoubleIntegrator {
    /// The leader with full state reads every agent; everyone else reads its row of L.
    pub fn new(config: DoubleIntegratorConfig) -> Self {
        let n = config.agents();
        let (neighbours, weights) = (0..n)
            .map(|i| {
                let row = &config.inputs[i];
                if i == config.leader && config.observer.is_none() {
                    let all: Vec<usize> = (0..n).filter(|&j| j != i).collect();
                    let w = all
                        .iter()
                        .map(|j| row.iter().find(|(k, _)| k == j).map_or(0.0, |&(_, a)| a))
                        .collect();
                    (all, w)
                } else {
                    row.iter().copied().unzip()
                }
            })
            .unzip();
        DoubleIntegrator {
            config: Arc::new(config),
            neighbours,
            weights,
        }
    }

    pub fn config(&self) -> &DoubleIntegratorConfig {
        &self.config
    }

    /// Agent `id` at the start of a run.
    pub fn agent(&self, id: usize) -> DoubleIntegratorAgent {
        let observer = (id == self.config.leader)
            .then(|| self.config.observer.as_ref().map(ObserverState::new))
            .flatten();
        DoubleIntegratorAgent {
            id,
            config: Arc::clone(&self.config),
            neighbours: self.neighbours[id].clone(),
            weights: self.weights[id].clone(),
            observer,
        }
    }

    /// The state its last packet extrapolates to at the restart instant `at_ns`; a
    /// leader's observer resumes from the estimate it published.
    fn resume(
        &self,
        id: usize,
        last: &Stamped<'_, DoubleIntegratorBody>,
        at_ns: i64,
    ) -> (DoubleIntegratorAgent, Motion) {
        let b = last.body;
        let x = b.at(at_ns);
        let mut agent = self.agent(id);
        if let Some(obs) = &mut agent.observer
            && b.estimate().len() == obs.w.len()
        {
            obs.w.copy_from_slice(b.estimate());
            obs.held = (
                Motion {
                    position: b.position,
                    velocity: b.velocity,
                },
                b.acceleration,
                0.0,
            );
            obs.since_ns = Some(b.sample_ns);
        }
        (agent, x)
    }
}

impl Model for DoubleIntegrator {
    const NAME: &'static str = super::scenario::MODEL;
    type State = Motion;
    type Input = f64;
    type Body = DoubleIntegratorBody;
    type Record = DoubleIntegratorRecord;
    type Agent = DoubleIntegratorAgent;

    fn period_ns(&self) -> i64 {
        self.config.period_ns
    }

    fn graph(&self) -> &[Vec<usize>] {
        &self.neighbours
    }

    fn start(
        &self,
        id: usize,
        from: Start<'_, DoubleIntegratorBody>,
    ) -> (DoubleIntegratorAgent, Motion) {
        match from {
            Start::Initial => (self.agent(id), self.config.initial[id]),
            Start::Resume { last, at_ns } => self.resume(id, &last, at_ns),
        }
    }

    /// Exact for a held acceleration.
    fn plant(&self, _id: usize, x: &Motion, a: &f64, tau_ns: i64) -> Motion {
        x.held(*a, seconds(tau_ns))
    }

    /// Braking to rest within one period (zero acceleration would let it drift on).
    fn safe_input(&self, _id: usize, x: &Motion) -> f64 {
        self.config.brake(x)
    }

    /// `reach_ns` after the sample instant the body holds.
    fn reach_ns(&self, packet: &Stamped<'_, DoubleIntegratorBody>) -> Option<i64> {
        Some(packet.body.sample_ns + self.config.reach_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::instrument::NoClock;
    use crate::laplacian::consensus::State;
    use crate::runner::{AgentLog, Collect, Logged};
    use crate::sim;

    use crate::laplacian::scenario::SEED_000 as RING3;

    #[test]
    fn logged_columns_and_values_agree() {
        let (name, text) = RING3[2];
        let logs = run(&scenario(name, text));
        let mut values = 0;
        logs[1].samples[0].values(&mut |_| values += 1);
        assert_eq!(Logged::<DoubleIntegratorRecord>::columns().count(), values);
    }

    fn scenario(name: &str, text: &str) -> Scenario {
        Scenario::from_toml(name, text).unwrap_or_else(|e| panic!("{name}: {e}"))
    }

    /// Every record of the sampled run of `s`.
    fn run(s: &Scenario) -> Vec<AgentLog<DoubleIntegratorRecord>> {
        run_with(s, Vec::new())
    }

    fn run_with(s: &Scenario, outages: Vec<sim::Outage>) -> Vec<AgentLog<DoubleIntegratorRecord>> {
        let model = DoubleIntegrator::new(DoubleIntegratorConfig::from_scenario(s).unwrap());
        let setup = sim::Setup {
            outages,
            ..model.sim_setup(s)
        };
        let n = model.agents();
        let samples = (setup.duration_ns / model.period_ns() + 1) as usize;
        let mut sink = Collect::with_capacity(n, samples, n);
        sim::run(&model, &setup, &NoClock, &mut sink);
        sink.agents
    }

    fn tracked(s: &Scenario, r: &DoubleIntegratorRecord) -> f64 {
        match s.consensus {
            Consensus::Velocity => r.velocity,
            Consensus::Position { .. } => r.position,
        }
    }

    /// Largest |q_i - mean q| and |mean q - r| over each agent's last sample.
    fn final_errors(s: &Scenario, logs: &[AgentLog<DoubleIntegratorRecord>]) -> (f64, f64) {
        let last: Vec<&DoubleIntegratorRecord> = logs
            .iter()
            .map(|l| &l.samples.last().unwrap().record)
            .collect();
        let q: Vec<f64> = last.iter().map(|r| tracked(s, r)).collect();
        let mean = q.iter().sum::<f64>() / q.len() as f64;
        let consensus = q.iter().map(|v| (v - mean).abs()).fold(0.0, f64::max);
        (consensus, (mean - last[0].reference).abs())
    }

    fn continuous_final_errors(s: &Scenario) -> (f64, f64) {
        let run = s.run();
        let last = run.samples.last().unwrap();
        let q = run.tracked(last);
        let mean = q.mean();
        let consensus = q.iter().map(|v| (v - mean).abs()).fold(0.0, f64::max);
        (consensus, (mean - last.reference).abs())
    }

    #[test]
    fn the_four_ring3_cases_reach_consensus_and_track_the_reference() {
        for (name, text) in RING3 {
            let s = scenario(name, text);
            let logs = run(&s);
            let (consensus, tracking) = final_errors(&s, &logs);
            let (c_cont, t_cont) = continuous_final_errors(&s);
            // Constant references (position) are reached exactly; the sine of the velocity
            // cases leaves the small lag of section V (about r' / k), as in the paper.
            if name.contains("position") {
                assert!(
                    consensus < 1e-6 && tracking < 1e-6,
                    "{name}: consensus {consensus}, tracking {tracking}"
                );
            } else {
                assert!(
                    (consensus - c_cont).abs() < 1e-2 && (tracking - t_cont).abs() < 1e-2,
                    "{name}: consensus {consensus} (continuous {c_cont}), tracking {tracking} (continuous {t_cont})"
                );
            }
            assert!(
                logs.iter()
                    .flat_map(|l| &l.samples)
                    .all(|r| !r.record.safe_stop)
            );
        }
    }

    const NETWORK: &str =
        "[network]\nloss = 0.1\ndelay = { kind = \"uniform\", min_ms = 0.0, max_ms = 20.0 }\n";

    #[test]
    fn chain_cascade_and_user_graphs_reach_position_consensus_with_offsets_and_delay() {
        for (graph, n, poles) in [
            ("chain:4", 4, None),
            ("cascade:2:3", 4, Some("[-1.0, -2.0, -2.5, -3.0]")),
            ("1<=>2, 2->3, 3->4, 4->2", 4, None),
        ] {
            let list = |v: f64| vec![format!("{v}"); n].join(", ");
            let mut text = format!(
                "model = \"double-integrator\"\nname = \"g\"\ngraph = \"{graph}\"\n\
                 consensus = \"position\"\nlambda = 1.0\ngain = 1.0\nsaturation = 1.0\n\
                 duration_s = 60.0\ndt_s = 0.01\n\
                 initial_positions = [{}]\ninitial_velocities = [{}]\n\
                 [reference]\nkind = \"constant\"\nvalue = 2.0\n",
                list(-1.0),
                list(0.5)
            );
            text += NETWORK;
            if let Some(p) = poles {
                text += &format!("[observer]\npoles = {p}\n");
            }
            let s = scenario(graph, &text);
            let (consensus, tracking) = final_errors(&s, &run(&s));
            assert!(
                consensus < 1e-4 && tracking < 1e-4,
                "{graph}: consensus {consensus}, tracking {tracking}"
            );
        }
    }

    #[test]
    fn a_follower_stopped_for_a_second_resumes_from_its_last_packet_and_the_ring_converges_again() {
        for (name, text) in [RING3[2], RING3[3]] {
            let s = scenario(name, text);
            let outage = sim::Outage {
                agent: 1,
                from_ns: 5_000_000_000,
                to_ns: 6_000_000_000,
            };
            let logs = run_with(&s, vec![outage]);
            let taken = |l: &AgentLog<DoubleIntegratorRecord>| {
                l.samples
                    .iter()
                    .filter(|r| (outage.from_ns..outage.to_ns).contains(&r.t_ns))
                    .count()
            };
            assert_eq!(taken(&logs[1]), 0, "{name}: it sampled while stopped");
            assert!(taken(&logs[2]) > 90);
            // Its neighbours ran out of its packets and braked meanwhile.
            let braked = logs
                .iter()
                .flat_map(|l| &l.samples)
                .filter(|r| r.record.safe_stop);
            assert!(braked.count() > 0, "{name}: nobody noticed");
            let (consensus, tracking) = final_errors(&s, &logs);
            assert!(
                consensus < 1e-6 && tracking < 1e-6,
                "{name}: consensus {consensus}, tracking {tracking}"
            );
        }
    }

    #[test]
    fn the_observer_estimate_converges_to_the_leaders_coupled_variable() {
        let (name, text) = RING3[3];
        let s = scenario(name, text);
        let logs = run(&s);
        let leader = &logs[0].samples;
        let error = |r: &DoubleIntegratorRecord| {
            let lambda = 1.0;
            (r.velocity + lambda * r.position - r.estimate).abs()
        };
        let start = error(&leader[0].record);
        let end = error(&leader.last().unwrap().record);
        assert!(start > 1.0 && end < 1e-6, "{start} -> {end}");
    }

    /// The continuous RK4 run of `s` in steps of 0.2 ms: the reference.
    fn continuous(s: &Scenario) -> (f64, Vec<State>) {
        let dt = 2e-4;
        let steps = (s.duration_s / dt).round() as usize;
        let run = s.system().simulate(s.initial.clone(), dt, steps);
        (dt, run.samples.into_iter().map(|x| x.state).collect())
    }

    /// Largest |x - x_c| + |v - v_c| over every sample of the sampled run of `s` against
    /// the continuous run (interpolated linearly).
    fn distance_to_continuous(s: &Scenario, (dt, reference): &(f64, Vec<State>)) -> f64 {
        let at = |t: f64, i: usize| {
            let k = ((t / dt).floor() as usize).min(reference.len() - 2);
            let frac = t / dt - k as f64;
            let (a, b) = (&reference[k], &reference[k + 1]);
            let mix = |p: f64, q: f64| p + (q - p) * frac;
            (
                mix(a.position[i], b.position[i]),
                mix(a.velocity[i], b.velocity[i]),
            )
        };
        let mut worst: f64 = 0.0;
        for (i, log) in run(s).iter().enumerate() {
            for r in &log.samples {
                let (x, v) = at(seconds(r.t_ns), i);
                worst = worst.max((r.record.position - x).abs() + (r.record.velocity - v).abs());
            }
        }
        worst
    }

    #[test]
    fn the_sampled_law_approaches_the_continuous_one_at_least_linearly_in_t() {
        let periods_ms = [10.0, 5.0, 2.0, 1.0];
        for (name, text) in RING3 {
            let with_period = |t: f64| {
                let text = text
                    .replacen("duration_s = 40.0", "duration_s = 10.0", 1)
                    .replacen("dt_s = 0.01", &format!("dt_s = 0.01\nperiod_ms = {t}"), 1)
                    + "\n[offsets]\npolicy = \"spread\"\n";
                scenario(name, &text)
            };
            let reference = continuous(&with_period(periods_ms[0]));
            let errors: Vec<f64> = periods_ms
                .iter()
                .map(|&t| distance_to_continuous(&with_period(t), &reference))
                .collect();
            let per_ms: Vec<f64> = errors.iter().zip(periods_ms).map(|(e, t)| e / t).collect();
            eprintln!("{name}: T = {periods_ms:?} ms -> error {errors:?}, per ms {per_ms:?}");
            // Linear: the error per ms of T stays put (within 10 %) or falls.
            for w in 0..3 {
                assert!(
                    per_ms[w + 1] <= per_ms[w] * 1.1,
                    "{name}: errors {errors:?} for T = {periods_ms:?} ms fall slower than T"
                );
            }
            assert!(errors[3] < 5e-3, "{name}: {errors:?}");
        }
    }

    #[test]
    fn delay_and_loss_through_the_simulated_network_still_converge() {
        for (name, text) in RING3 {
            let text = format!(
                "{text}\n[network]\nloss = 0.2\nseed = 7\ndelay = {{ kind = \"uniform\", min_ms = 0.0, max_ms = 30.0 }}\n"
            );
            let s = scenario(name, &text);
            let logs = run(&s);
            let (consensus, tracking) = final_errors(&s, &logs);
            let (c_cont, t_cont) = continuous_final_errors(&s);
            let bound = if name.contains("position") {
                1e-4
            } else {
                2e-2
            };
            assert!(
                (consensus - c_cont).abs() < bound && (tracking - t_cont).abs() < bound,
                "{name}: consensus {consensus} (continuous {c_cont}), tracking {tracking} (continuous {t_cont})"
            );
            let delayed = logs
                .iter()
                .flat_map(|l| &l.packets)
                .filter(|p| p.visible_ns - p.send_ns > s.sampled.period_ns)
                .count();
            assert!(delayed > 0, "{name}: no packet was delayed beyond a period");
        }
    }

    #[test]
    fn a_packet_extrapolates_exactly_within_the_senders_hold() {
        let mut b = DoubleIntegratorBody::zeroed();
        b.sample_ns = 1_000_000;
        b.position = 1.0;
        b.velocity = -2.0;
        b.acceleration = 4.0;
        let m = b.at(1_000_000 + 5_000_000);
        let tau = 0.005;
        assert!((m.position - (1.0 - 2.0 * tau + 2.0 * tau * tau)).abs() < 1e-15);
        assert!((m.velocity - (-2.0 + 4.0 * tau)).abs() < 1e-15);
        assert_eq!(b.check(), Ok(()));
        b.acceleration = f64::NAN;
        assert_eq!(b.check(), Err(BodyError::NotFinite { field: "state" }));
        b.acceleration = 0.0;
        b.estimate_len = ESTIMATE_CAPACITY as u32 + 1;
        assert!(matches!(b.check(), Err(BodyError::AboveCapacity { .. })));
    }

    #[test]
    fn the_full_state_leader_reads_every_agent_and_the_observer_leader_its_graph_row() {
        let full = scenario(RING3[0].0, RING3[0].1);
        let model = DoubleIntegrator::new(DoubleIntegratorConfig::from_scenario(&full).unwrap());
        // Ring (10), from 0: agent i receives from i + 1.
        assert_eq!(model.neighbours(0), &[1, 2]);
        assert_eq!(model.neighbours(1), &[2]);
        assert_eq!(model.neighbours(2), &[0]);
        let observed = scenario(RING3[1].0, RING3[1].1);
        let model =
            DoubleIntegrator::new(DoubleIntegratorConfig::from_scenario(&observed).unwrap());
        assert_eq!(model.neighbours(0), &[1]);
    }
}
