//! Scenario files of the double-integrator model (`model = "double-integrator"`),
//! validated into a [`Scenario`] ready to simulate. Every error names the file, the
//! field, the value and what would be valid.
//!
//! ```toml
//! model = "double-integrator"
//! name = "ring3-velocity"
//! graph = "ring:3"            # preset or edge list, as for `phalanx analyze`
//! leader = 1                  # optional, default 1
//! consensus = "velocity"      # or "position" (then lambda is required)
//! gain = 1.0                  # k in (29)
//! saturation = 1.0            # limit of sat()
//! duration_s = 40.0
//! dt_s = 0.01
//! initial_positions = [0.0, 1.0, -1.0]
//! initial_velocities = [2.0, -1.5, 0.5]
//! [reference]
//! kind = "sine"               # or "constant" with `value`
//! offset = 0.5
//! amplitude = 1.0
//! omega_rad_s = 0.2
//! [observer]                  # optional: the leader estimates the state
//! poles = [-3.0, -4.0, -5.0]
//! ```
//!
//! The sampled agents ([`super::sampled`], each agent its own process) read four more
//! keys, all optional, with the conventions of seed-001 files: `period_ms` (T, default
//! `dt_s`), `M` (the delay bound in samples, default 5), `[offsets]` (`policy` =
//! "random" | "spread" | "explicit" with `ms`, `seed`) and `[network]` (`delay`, `loss`,
//! `seed`, applied to every edge). `pipeline` offsets need an order of the agents, which
//! these graphs (all of them have cycles) do not give: it is refused.

use nalgebra::DVector;
use serde::Deserialize;

use super::consensus::{Consensus, ConsensusSystem, LeaderLaw, State, Trajectory};
use super::graph::Graph;
use super::observer::Observer;
use super::reference::Reference;
use crate::network::{DelayDistribution, LinkModel};
use crate::number::number;
use crate::scenario::{MAX_DURATION_S, OffsetPolicy, OffsetSpec};

/// The value of the top-level `model` key that marks these scenarios.
pub const MODEL: &str = "double-integrator";

/// The most integration steps a scenario may ask for.
pub const MAX_STEPS: usize = 1_000_000;

/// Seed 000's four cases (Figs 2-5), by name: the files of `scenarios/` that the tests of
/// this model and of its simulation check.
pub const SEED_000: [(&str, &str); 4] = [
    (
        "ring3-velocity",
        include_str!("../../../scenarios/ring3-velocity.toml"),
    ),
    (
        "ring3-velocity-observer",
        include_str!("../../../scenarios/ring3-velocity-observer.toml"),
    ),
    (
        "ring3-position",
        include_str!("../../../scenarios/ring3-position.toml"),
    ),
    (
        "ring3-position-observer",
        include_str!("../../../scenarios/ring3-position-observer.toml"),
    ),
];

/// RK4 is accurate and stable here while `dt_s` times the fastest rate stays below this.
const MAX_STEP_RATE_PRODUCT: f64 = 0.5;

/// What is wrong with a scenario file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    #[error("scenario '{file}': {message}")]
    Toml { file: String, message: String },
    #[error("scenario '{file}': {field} = {value}: {expected}")]
    Invalid {
        file: String,
        field: String,
        value: String,
        expected: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    model: String,
    name: String,
    #[serde(default)]
    description: String,
    graph: String,
    #[serde(default = "default_leader")]
    leader: usize,
    consensus: RawConsensus,
    gain: f64,
    saturation: f64,
    lambda: Option<f64>,
    duration_s: f64,
    dt_s: f64,
    initial_positions: Vec<f64>,
    initial_velocities: Vec<f64>,
    reference: RawReference,
    observer: Option<RawObserver>,
    period_ms: Option<f64>,
    #[serde(rename = "M")]
    m: Option<i64>,
    #[serde(default)]
    offsets: RawOffsets,
    #[serde(default)]
    network: RawNetwork,
    #[serde(default)]
    executor: RawExecutor,
}

/// The keys only the sampled agents read.
struct RawSampled {
    period_ms: Option<f64>,
    m: Option<i64>,
    offsets: RawOffsets,
    network: RawNetwork,
    executor: RawExecutor,
}

/// `[executor]`: what the scheduler of a run on processes takes from the file.
#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawExecutor {
    budgets_us: Option<Vec<f64>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawOffsets {
    policy: Option<OffsetPolicy>,
    ms: Option<Vec<f64>>,
    seed: Option<u64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawNetwork {
    delay: Option<DelayDistribution>,
    loss: Option<f64>,
    seed: Option<u64>,
}

fn default_leader() -> usize {
    1
}

#[derive(Deserialize, Clone, Copy)]
#[serde(rename_all = "lowercase")]
enum RawConsensus {
    Velocity,
    Position,
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
enum RawReference {
    Constant {
        value: f64,
    },
    Sine {
        #[serde(default)]
        offset: f64,
        amplitude: f64,
        omega_rad_s: f64,
        #[serde(default)]
        phase_rad: f64,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObserver {
    poles: Vec<f64>,
    initial_estimate: Option<Vec<f64>>,
}

/// A validated double-integrator scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    /// The `graph` field as written.
    pub graph_text: String,
    pub graph: Graph,
    /// From 1.
    pub leader: usize,
    pub consensus: Consensus,
    pub law: LeaderLaw,
    pub reference: Reference,
    /// The observer's poles and the observer, when there is one.
    pub observer: Option<(Vec<f64>, Observer)>,
    pub duration_s: f64,
    pub dt_s: f64,
    pub steps: usize,
    pub initial: State,
    /// The file it came from (used in messages).
    pub source: String,
    /// How the agents run when each samples on its own.
    pub sampled: SampledSpec,
}

/// The sampled agents' timing and network.
#[derive(Clone, Debug, PartialEq)]
pub struct SampledSpec {
    /// T, ns.
    pub period_ns: i64,
    /// The delay bound in samples: the newest packet is at most M T old.
    pub m: usize,
    pub offsets: OffsetSpec,
    /// Delay and loss of every edge.
    pub link: LinkModel,
    pub network_seed: u64,
    /// Per agent, the scheduler's compute budget (`executor.budgets_us`), ns; None:
    /// measured.
    pub budgets_ns: Option<Vec<i64>>,
}

impl SampledSpec {
    /// `eps_i` per agent, ns: explicit, spread `i T / n`, or seeded uniform in whole
    /// microseconds (as the seed-001 scheduler draws them). `pipeline` never gets here:
    /// the parser refuses it.
    pub fn offsets_ns(&self, n: usize) -> Vec<i64> {
        use rand::{Rng, SeedableRng};
        let period = self.period_ns;
        match self.offsets.policy {
            OffsetPolicy::Explicit | OffsetPolicy::Pipeline => self
                .offsets
                .explicit_ns
                .clone()
                .unwrap_or_else(|| vec![0; n]),
            OffsetPolicy::Spread => (0..n as i64).map(|i| i * period / n as i64).collect(),
            OffsetPolicy::Random => {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.offsets.seed);
                (0..n)
                    .map(|_| rng.random_range(0..(period / 1000).max(1)) * 1000)
                    .collect()
            }
        }
    }
}

impl Scenario {
    /// Parses and validates `text`, read from `file` (used only in messages).
    pub fn from_toml(file: &str, text: &str) -> Result<Self, ScenarioError> {
        let raw: RawScenario = toml::from_str(text).map_err(|e| ScenarioError::Toml {
            file: file.to_string(),
            message: e.to_string().trim_end().to_string(),
        })?;
        Validator { file }.scenario(raw)
    }

    /// The closed loop this scenario describes.
    pub fn system(&self) -> ConsensusSystem {
        ConsensusSystem::new(
            &self.graph,
            self.leader,
            self.consensus,
            self.law,
            self.reference.clone(),
            self.observer.as_ref().map(|(_, o)| o.clone()),
        )
    }

    /// The scenario run for `duration_s` instead (`--duration`): held to the limits of the
    /// file's key, the RK4 steps counted again.
    pub fn with_duration(mut self, duration_s: f64) -> Result<Self, ScenarioError> {
        let check = Validator { file: &self.source };
        self.duration_s = check.duration(duration_s)?;
        self.steps = check.steps(self.duration_s, self.dt_s)?;
        Ok(self)
    }

    /// Simulates the whole scenario.
    pub fn run(&self) -> Trajectory {
        self.system()
            .simulate(self.initial.clone(), self.dt_s, self.steps)
    }
}

struct Validator<'a> {
    file: &'a str,
}

impl Validator<'_> {
    fn invalid(&self, field: &str, value: impl ToString, expected: impl ToString) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_string(),
            field: field.to_string(),
            value: value.to_string(),
            expected: expected.to_string(),
        }
    }

    fn positive(&self, field: &str, value: f64) -> Result<f64, ScenarioError> {
        if value > 0.0 && !value.is_nan() {
            Ok(value)
        } else {
            Err(self.invalid(field, number(value), "must be a number > 0"))
        }
    }

    fn finite(&self, field: &str, value: f64) -> Result<f64, ScenarioError> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(self.invalid(field, number(value), "must be a finite number"))
        }
    }

    fn per_agent(
        &self,
        field: &str,
        values: &[f64],
        n: usize,
    ) -> Result<DVector<f64>, ScenarioError> {
        if values.len() != n {
            return Err(self.invalid(
                field,
                format!("{values:?}"),
                format!("needs one value per agent: {n} values for this graph"),
            ));
        }
        for &v in values {
            self.finite(field, v)?;
        }
        Ok(DVector::from_column_slice(values))
    }

    fn scenario(&self, raw: RawScenario) -> Result<Scenario, ScenarioError> {
        if raw.model != MODEL {
            return Err(self.invalid(
                "model",
                &raw.model,
                format!("this parser reads model = \"{MODEL}\""),
            ));
        }
        if raw.name.trim().is_empty() {
            return Err(self.invalid("name", "\"\"", "give the scenario a name"));
        }
        let graph = Graph::parse(&raw.graph).map_err(|e| self.invalid("graph", &raw.graph, e))?;
        if !graph.is_balanced() {
            return Err(self.invalid(
                "graph",
                &raw.graph,
                "the leader law (29) steers the centre of mass only on a balanced graph (1^T L = 0, \
                 property 3); use one whose agents send as many edges as they receive, e.g. ring:N, \
                 chain:N or cascade:P:Q",
            ));
        }
        let n = graph.agent_count();
        let leader = graph
            .agent(raw.leader)
            .map_err(|e| self.invalid("leader", raw.leader, e))?;
        let consensus = self.consensus(raw.consensus, raw.lambda)?;
        let law = LeaderLaw {
            agents: n,
            gain: self.finite("gain", self.positive("gain", raw.gain)?)?,
            saturation: self.positive("saturation", raw.saturation)?,
        };
        let reference = self.reference(raw.reference)?;
        let duration_s = self.duration(raw.duration_s)?;
        let dt_s = self.finite("dt_s", self.positive("dt_s", raw.dt_s)?)?;
        let steps = self.steps(duration_s, dt_s)?;
        let observer = match raw.observer {
            None => None,
            Some(o) => {
                let observer = Observer::by_pole_placement(&graph, leader, &o.poles)
                    .map_err(|e| self.invalid("observer.poles", format!("{:?}", o.poles), e))?;
                Some((o.poles, observer, o.initial_estimate))
            }
        };
        let fastest = fastest_rate(
            &graph,
            consensus,
            law.gain,
            observer.as_ref().map(|o| o.0.as_slice()),
        );
        if dt_s * fastest > MAX_STEP_RATE_PRODUCT {
            return Err(self.invalid(
                "dt_s",
                number(dt_s),
                format!(
                    "too coarse for this network, whose fastest rate is about {fastest:.3} 1/s; use dt_s <= {:.4}",
                    MAX_STEP_RATE_PRODUCT / fastest
                ),
            ));
        }
        let estimate = match &observer {
            Some((_, _, Some(w))) => Some(self.per_agent("observer.initial_estimate", w, n)?),
            Some((_, _, None)) => Some(DVector::zeros(n)),
            None => None,
        };
        let initial = State {
            position: self.per_agent("initial_positions", &raw.initial_positions, n)?,
            velocity: self.per_agent("initial_velocities", &raw.initial_velocities, n)?,
            estimate,
        };
        let sampled = RawSampled {
            period_ms: raw.period_ms,
            m: raw.m,
            offsets: raw.offsets,
            network: raw.network,
            executor: raw.executor,
        };
        let sampled = self.sampled(&sampled, dt_s, n, fastest)?;
        Ok(Scenario {
            name: raw.name,
            description: raw.description,
            graph_text: raw.graph,
            graph,
            leader,
            consensus,
            law,
            reference,
            observer: observer.map(|(poles, o, _)| (poles, o)),
            duration_s,
            dt_s,
            steps,
            initial,
            source: self.file.to_string(),
            sampled,
        })
    }

    /// `duration_s`, in (0, [`MAX_DURATION_S`]] as in seed-001 files.
    fn duration(&self, duration_s: f64) -> Result<f64, ScenarioError> {
        if duration_s > 0.0 && duration_s <= MAX_DURATION_S {
            Ok(duration_s)
        } else {
            Err(self.invalid(
                "duration_s",
                number(duration_s),
                format!("the duration must be in (0, {MAX_DURATION_S}] s"),
            ))
        }
    }

    /// The RK4 steps of `dt_s` in `duration_s`, at most [`MAX_STEPS`].
    fn steps(&self, duration_s: f64, dt_s: f64) -> Result<usize, ScenarioError> {
        let steps = (duration_s / dt_s).round();
        if steps > MAX_STEPS as f64 {
            return Err(self.invalid(
                "dt_s",
                number(dt_s),
                format!(
                    "duration_s / dt_s = {} steps, more than {MAX_STEPS}; use a larger dt_s",
                    number(steps)
                ),
            ));
        }
        Ok((steps as usize).max(1))
    }

    /// `consensus` and `lambda`: velocity (8) without lambda, position (30) with it.
    fn consensus(
        &self,
        consensus: RawConsensus,
        lambda: Option<f64>,
    ) -> Result<Consensus, ScenarioError> {
        Ok(match (consensus, lambda) {
            (RawConsensus::Velocity, None) => Consensus::Velocity,
            (RawConsensus::Velocity, Some(l)) => {
                return Err(self.invalid(
                    "lambda",
                    number(l),
                    "is used only with consensus = \"position\"; remove it",
                ));
            }
            (RawConsensus::Position, Some(l)) => Consensus::Position {
                lambda: self.finite("lambda", self.positive("lambda", l)?)?,
            },
            (RawConsensus::Position, None) => {
                return Err(self.invalid(
                    "lambda",
                    "(missing)",
                    "consensus = \"position\" needs lambda > 0 (Ydot = xdot + lambda x, eq. (30))",
                ));
            }
        })
    }

    /// `period_ms`, `M`, `[offsets]` and `[network]` of the sampled agents.
    fn sampled(
        &self,
        raw: &RawSampled,
        dt_s: f64,
        n: usize,
        fastest: f64,
    ) -> Result<SampledSpec, ScenarioError> {
        let period_ms = raw.period_ms.unwrap_or(dt_s * 1e3);
        if !(period_ms.is_finite() && (0.1..=10_000.0).contains(&period_ms)) {
            return Err(self.invalid(
                "period_ms",
                number(period_ms),
                "the sample period T must be in [0.1, 10000] ms",
            ));
        }
        if period_ms * 1e-3 * fastest > MAX_STEP_RATE_PRODUCT {
            return Err(self.invalid(
                "period_ms",
                number(period_ms),
                format!(
                    "too coarse for this network, whose fastest rate is about {fastest:.3} 1/s; use period_ms <= {:.4}",
                    1e3 * MAX_STEP_RATE_PRODUCT / fastest
                ),
            ));
        }
        let period_ns = (period_ms * 1e6).round() as i64;
        let m = match raw.m {
            None => 5,
            Some(m) if (1..=64).contains(&m) => m as usize,
            Some(m) => {
                return Err(self.invalid(
                    "M",
                    m,
                    "the delay bound M must be a whole number of samples in 1..=64",
                ));
            }
        };
        let offsets = self.offsets(&raw.offsets, period_ms, n)?;
        let link = LinkModel {
            delay: raw.network.delay.unwrap_or(DelayDistribution::NONE),
            loss: raw.network.loss.unwrap_or(0.0),
        };
        link.delay
            .validate()
            .map_err(|e| self.invalid("network.delay", format!("{:?}", link.delay), e))?;
        let bound_ms = m as f64 * period_ms;
        if link.delay.max_ms() > bound_ms + 1e-9 {
            return Err(self.invalid(
                "network.delay",
                format!("{} ms at most", link.delay.max_ms()),
                format!(
                    "must stay within the bound M T = {bound_ms} ms: raise M or lower the delay"
                ),
            ));
        }
        if !(link.loss.is_finite() && (0.0..1.0).contains(&link.loss)) {
            return Err(self.invalid("network.loss", number(link.loss), "a probability in [0, 1)"));
        }
        let budgets_ns = self.budgets(raw.executor.budgets_us.as_deref(), period_ms, n)?;
        Ok(SampledSpec {
            period_ns,
            m,
            offsets,
            link,
            network_seed: raw.network.seed.unwrap_or(1),
            budgets_ns,
        })
    }

    /// Checks that `field` lists one finite `what` per agent (`n`), each `within` `range`.
    fn one_per_agent(
        &self,
        (field, what): (&'static str, &str),
        list: &[f64],
        n: usize,
        (within, range): (impl Fn(f64) -> bool, &str),
    ) -> Result<(), ScenarioError> {
        if list.len() != n {
            return Err(self.invalid(
                field,
                format!("{list:?}"),
                format!("needs one {what} per agent: {n} values for this graph"),
            ));
        }
        match list.iter().find(|v| !(v.is_finite() && within(**v))) {
            Some(v) => Err(self.invalid(
                field,
                number(*v),
                format!("each {what} must lie in {range}"),
            )),
            None => Ok(()),
        }
    }

    /// `executor.budgets_us`: one per agent, each in (0, T).
    fn budgets(
        &self,
        raw: Option<&[f64]>,
        period_ms: f64,
        n: usize,
    ) -> Result<Option<Vec<i64>>, ScenarioError> {
        let Some(list) = raw else {
            return Ok(None);
        };
        let within = |v: f64| v > 0.0 && v < period_ms * 1e3;
        let range = format!("(0, T) = (0, {}) us", number(period_ms * 1e3));
        self.one_per_agent(("executor.budgets_us", "budget"), list, n, (within, &range))?;
        Ok(Some(
            list.iter().map(|v| (v * 1e3).round() as i64).collect(),
        ))
    }

    fn offsets(
        &self,
        raw: &RawOffsets,
        period_ms: f64,
        n: usize,
    ) -> Result<OffsetSpec, ScenarioError> {
        let policy = raw.policy.unwrap_or(if raw.ms.is_some() {
            OffsetPolicy::Explicit
        } else {
            OffsetPolicy::Random
        });
        if policy == OffsetPolicy::Pipeline {
            return Err(self.invalid(
                "offsets.policy",
                "\"pipeline\"",
                "needs an order of the agents (parents before children), and this model's graphs have cycles; use \"random\", \"spread\" or \"explicit\"",
            ));
        }
        let explicit_ns = match (&raw.ms, policy) {
            (Some(ms), OffsetPolicy::Explicit) => {
                let within = |v: f64| v >= 0.0 && v < period_ms;
                let range = format!("[0, T) = [0, {period_ms}) ms");
                self.one_per_agent(("offsets.ms", "offset"), ms, n, (within, &range))?;
                Some(ms.iter().map(|v| (v * 1e6).round() as i64).collect())
            }
            (Some(ms), other) => {
                return Err(self.invalid(
                    "offsets.ms",
                    format!("{ms:?}"),
                    format!(
                        "is given with policy \"{}\": explicit offsets need policy = \"explicit\"",
                        other.as_str()
                    ),
                ));
            }
            (None, OffsetPolicy::Explicit) => {
                return Err(self.invalid(
                    "offsets.ms",
                    "(missing)",
                    "policy = \"explicit\" needs one offset per agent",
                ));
            }
            (None, _) => None,
        };
        Ok(OffsetSpec {
            policy,
            explicit_ns,
            seed: raw.seed.unwrap_or(1),
        })
    }

    fn reference(&self, raw: RawReference) -> Result<Reference, ScenarioError> {
        Ok(match raw {
            RawReference::Constant { value } => Reference::Constant {
                value: self.finite("reference.value", value)?,
            },
            RawReference::Sine {
                offset,
                amplitude,
                omega_rad_s,
                phase_rad,
            } => {
                if !(omega_rad_s >= 0.0 && omega_rad_s.is_finite()) {
                    return Err(self.invalid(
                        "reference.omega_rad_s",
                        number(omega_rad_s),
                        "must be a finite number >= 0",
                    ));
                }
                Reference::Sine {
                    offset: self.finite("reference.offset", offset)?,
                    amplitude: self.finite("reference.amplitude", amplitude)?,
                    omega_rad_s,
                    phase_rad: self.finite("reference.phase_rad", phase_rad)?,
                }
            }
        })
    }
}

/// A bound on the fastest rate in the closed loop: the Laplacian's eigenvalues are at most
/// twice the largest in-degree (Gershgorin), plus lambda, the gain k and the observer poles.
fn fastest_rate(graph: &Graph, consensus: Consensus, gain: f64, poles: Option<&[f64]>) -> f64 {
    let l = graph.laplacian().to_f64();
    let degree = (0..l.nrows()).map(|i| l[(i, i)]).fold(0.0, f64::max);
    let lambda = match consensus {
        Consensus::Velocity => 0.0,
        Consensus::Position { lambda } => lambda,
    };
    let pole = poles.map_or(0.0, |p| p.iter().map(|v| v.abs()).fold(0.0, f64::max));
    (2.0 * degree).max(gain).max(pole) + lambda
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ring of three with a constant reference, shared with latency-tools' tests.
    const RING3: &str = include_str!("../../tests/data/ring3-constant.toml");

    fn error_for(from: &str, to: &str) -> ScenarioError {
        let text = RING3.replacen(from, to, 1);
        assert_ne!(text, RING3, "the replacement did not apply");
        Scenario::from_toml("s.toml", &text).unwrap_err()
    }

    /// The error of the ring of three with `extra` appended.
    fn error_with(extra: &str) -> ScenarioError {
        Scenario::from_toml("s.toml", &format!("{RING3}{extra}")).unwrap_err()
    }

    fn field_of(e: &ScenarioError) -> &str {
        match e {
            ScenarioError::Invalid { field, .. } => field,
            ScenarioError::Toml { .. } => "(toml)",
        }
    }

    #[test]
    fn valid_scenario_builds_the_observer_gain_and_the_step_count() {
        let s = Scenario::from_toml("s.toml", RING3).unwrap();
        assert_eq!(s.steps, 1000);
        assert_eq!(s.leader, 1);
        let (poles, observer) = s.observer.as_ref().unwrap();
        assert_eq!(poles, &vec![-3.0, -4.0, -5.0]);
        assert_eq!(observer.gain().as_slice(), &[9.0, 26.0, 25.0]);
        assert_eq!(s.initial.estimate, Some(DVector::zeros(3)));
    }

    #[test]
    fn a_duration_beyond_a_day_is_refused_in_the_file_and_as_an_override() {
        let e = error_for("duration_s = 10.0", "duration_s = 1e300");
        assert_eq!(field_of(&e), "duration_s");
        assert!(
            e.to_string()
                .contains("= 1e300: the duration must be in (0, 86400] s"),
            "{e}"
        );
        let s = Scenario::from_toml("s.toml", RING3).unwrap();
        assert!(s.clone().with_duration(86_401.0).is_err());
        let s = s.with_duration(2.0).unwrap();
        assert_eq!((s.duration_s, s.steps), (2.0, 200));
    }

    #[test]
    fn invalid_fields_are_named_with_their_value_and_the_fix() {
        let cases = [
            (("gain = 1.0", "gain = -1.0"), "gain"),
            (("saturation = 1.0", "saturation = 0.0"), "saturation"),
            (("dt_s = 0.01", "dt_s = 0.5"), "dt_s"),
            (("graph = \"ring:3\"", "graph = \"1->2, 1->3\""), "graph"),
            (("graph = \"ring:3\"", "graph = \"1->1\""), "graph"),
            (("[0.0, 1.0, -1.0]", "[0.0, 1.0]"), "initial_positions"),
            (
                ("poles = [-3.0, -4.0, -5.0]", "poles = [-3.0, 4.0, -5.0]"),
                "observer.poles",
            ),
            (
                ("consensus = \"velocity\"", "consensus = \"position\""),
                "lambda",
            ),
            (
                (
                    "consensus = \"velocity\"",
                    "consensus = \"velocity\"\nlambda = 1.0",
                ),
                "lambda",
            ),
            (
                (
                    "consensus = \"velocity\"",
                    "consensus = \"velocity\"\nleader = 4",
                ),
                "leader",
            ),
            (
                ("model = \"double-integrator\"", "model = \"unicycle\""),
                "model",
            ),
        ];
        for ((from, to), field) in cases {
            let e = error_for(from, to);
            assert_eq!(field_of(&e), field, "{e}");
            assert!(e.to_string().starts_with("scenario 's.toml': "), "{e}");
        }
        let e = error_for("dt_s = 0.01", "dt_s = 0.5");
        assert!(e.to_string().contains("use dt_s <="), "{e}");
    }

    #[test]
    fn the_sampled_agents_default_to_t_equal_to_dt_and_read_offsets_and_network() {
        let s = Scenario::from_toml("s.toml", RING3).unwrap();
        assert_eq!(s.sampled.period_ns, 10_000_000);
        assert_eq!(s.sampled.m, 5);
        assert_eq!(s.sampled.offsets.policy, OffsetPolicy::Random);
        assert_eq!(s.sampled.link, LinkModel::IDEAL);
        let offsets = s.sampled.offsets_ns(3);
        assert!(
            offsets
                .iter()
                .all(|&o| (0..10_000_000).contains(&o) && o % 1000 == 0)
        );
        let text = format!(
            "period_ms = 5.0\nM = 4\n{RING3}[offsets]\npolicy = \"spread\"\n[network]\nloss = 0.1\ndelay = {{ kind = \"fixed\", ms = 20.0 }}\n"
        );
        let s = Scenario::from_toml("s.toml", &text).unwrap();
        assert_eq!(s.sampled.offsets_ns(3), [0, 5_000_000 / 3, 10_000_000 / 3]);
        assert_eq!(s.sampled.link.loss, 0.1);
    }

    #[test]
    fn pipeline_offsets_and_delays_beyond_m_t_are_refused_for_sampled_agents() {
        let e = error_with("[offsets]\npolicy = \"pipeline\"\n");
        assert_eq!(field_of(&e), "offsets.policy");
        assert!(e.to_string().contains("cycles"), "{e}");
        let e = error_with("[network]\ndelay = { kind = \"fixed\", ms = 60.0 }\n");
        assert_eq!(field_of(&e), "network.delay");
        assert!(e.to_string().contains("M T = 50 ms"), "{e}");
    }

    #[test]
    fn the_schedulers_budgets_may_be_given_one_per_agent_within_the_period() {
        let ok = Scenario::from_toml(
            "s.toml",
            &format!("{RING3}[executor]\nbudgets_us = [40.0, 50.0, 60.5]\n"),
        )
        .unwrap();
        assert_eq!(ok.sampled.budgets_ns, Some(vec![40_000, 50_000, 60_500]));
        assert_eq!(
            Scenario::from_toml("s.toml", RING3)
                .unwrap()
                .sampled
                .budgets_ns,
            None
        );
        for (list, says) in [
            ("[40.0, 50.0]", "one budget per agent"),
            ("[40.0, 0.0, 1.0]", "(0, T)"),
        ] {
            let e = error_with(&format!("[executor]\nbudgets_us = {list}\n"));
            assert_eq!(field_of(&e), "executor.budgets_us");
            assert!(e.to_string().contains(says), "{e}");
        }
        let e = error_with("[executor]\npriority = 80\n");
        assert!(e.to_string().contains("budgets_us"), "{e}");
    }

    #[test]
    fn unknown_fields_and_kinds_are_refused_by_the_toml_reader() {
        for (from, to, says) in [
            ("gain = 1.0", "gain = 1.0\ngian = 2.0", "gian"),
            ("kind = \"constant\"", "kind = \"ramp\"", "ramp"),
            ("consensus = \"velocity\"", "consensus = \"speed\"", "speed"),
        ] {
            let e = error_for(from, to);
            assert_eq!(field_of(&e), "(toml)");
            assert!(e.to_string().contains(says), "{e}");
        }
    }
}
