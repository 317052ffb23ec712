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

use nalgebra::DVector;
use serde::Deserialize;

use super::consensus::{Consensus, ConsensusSystem, LeaderLaw, State, Trajectory};
use super::graph::Graph;
use super::observer::Observer;
use super::reference::Reference;

/// The value of the top-level `model` key that marks these scenarios.
pub const MODEL: &str = "double-integrator";

/// The most integration steps a scenario may ask for.
pub const MAX_STEPS: usize = 1_000_000;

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
            Err(self.invalid(field, value, "must be a number > 0"))
        }
    }

    fn finite(&self, field: &str, value: f64) -> Result<f64, ScenarioError> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(self.invalid(field, value, "must be a finite number"))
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
        let consensus = match (raw.consensus, raw.lambda) {
            (RawConsensus::Velocity, None) => Consensus::Velocity,
            (RawConsensus::Velocity, Some(l)) => {
                return Err(self.invalid(
                    "lambda",
                    l,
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
        };
        let law = LeaderLaw {
            agents: n,
            gain: self.finite("gain", self.positive("gain", raw.gain)?)?,
            saturation: self.positive("saturation", raw.saturation)?,
        };
        let reference = self.reference(raw.reference)?;
        let duration_s = self.finite("duration_s", self.positive("duration_s", raw.duration_s)?)?;
        let dt_s = self.finite("dt_s", self.positive("dt_s", raw.dt_s)?)?;
        let steps = (duration_s / dt_s).round();
        if steps > MAX_STEPS as f64 {
            return Err(self.invalid(
                "dt_s",
                dt_s,
                format!(
                    "duration_s / dt_s = {steps} steps, more than {MAX_STEPS}; use a larger dt_s"
                ),
            ));
        }
        let steps = (steps as usize).max(1);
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
                dt_s,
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
                        omega_rad_s,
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

    const RING3: &str = r#"
model = "double-integrator"
name = "t"
graph = "ring:3"
consensus = "velocity"
gain = 1.0
saturation = 1.0
duration_s = 10.0
dt_s = 0.01
initial_positions = [0.0, 1.0, -1.0]
initial_velocities = [2.0, -1.5, 0.5]
[reference]
kind = "constant"
value = 1.0
[observer]
poles = [-3.0, -4.0, -5.0]
"#;

    fn error_for(from: &str, to: &str) -> ScenarioError {
        let text = RING3.replacen(from, to, 1);
        assert_ne!(text, RING3, "the replacement did not apply");
        Scenario::from_toml("s.toml", &text).unwrap_err()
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
