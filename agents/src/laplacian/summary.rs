//! The outcome of a double-integrator run, as written to `summary.json`: the final
//! consensus, tracking and observer errors of every agent.

use serde::{Deserialize, Serialize};

use super::consensus::{Consensus, Trajectory};
use super::scenario::{MODEL, Scenario};
use crate::number::fixed;

/// One agent at the end of the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentSummary {
    /// From 1.
    pub agent: usize,
    pub position: f64,
    pub velocity: f64,
    /// The tracked quantity (velocity or position) minus its mean over the agents.
    pub consensus_error: f64,
    /// The tracked quantity minus the reference.
    pub tracking_error: f64,
    /// The coupled variable (`xdot` or `Ydot`) minus the leader's estimate of it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub observer_error: Option<f64>,
}

impl AgentSummary {
    /// Its row of the text and HTML tables: agent, position, velocity, consensus, tracking
    /// and observer error; the observer error is `-` without an observer, or for a sampled
    /// follower that reads no packet of the leader.
    pub fn cells(&self) -> [String; 6] {
        let observer = self
            .observer_error
            .filter(|e| e.is_finite())
            .map_or_else(|| "-".into(), |e| format!("{e:.3e}"));
        [
            self.agent.to_string(),
            fixed(self.position, 6),
            fixed(self.velocity, 6),
            format!("{:.3e}", self.consensus_error),
            format!("{:.3e}", self.tracking_error),
            observer,
        ]
    }
}

/// `schema_version` of a seed-000 `summary.json`, raised when a field changes meaning.
pub const SCHEMA_VERSION: u32 = 1;

fn continuous() -> String {
    "continuous".into()
}

/// The whole run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConsensusSummary {
    /// [`SCHEMA_VERSION`]; 0 in files written before it existed.
    #[serde(default)]
    pub schema_version: u32,
    pub scenario: String,
    pub model: String,
    /// `"continuous"` (RK4 over the whole network, the reference) or `"sampled"` (each
    /// agent sampled through the one loop).
    #[serde(default = "continuous")]
    pub integration: String,
    /// `"velocity"` (8) or `"position"` (30).
    pub consensus: String,
    pub graph: String,
    pub n: usize,
    pub leader: usize,
    pub gain: f64,
    pub saturation: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lambda: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub observer_poles: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub observer_gain: Option<Vec<f64>>,
    pub duration_s: f64,
    pub dt_s: f64,
    /// `r` at the end.
    pub final_reference: f64,
    /// The agents' mean of the tracked quantity at the end.
    pub final_centre: f64,
    /// `final_centre - final_reference`.
    pub centre_tracking_error: f64,
    /// The largest |consensus_error| over the agents at the end.
    pub max_consensus_error: f64,
    /// The largest |tracking_error| over the agents at the end.
    pub max_tracking_error: f64,
    /// The largest |observer_error| over the agents at the end.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_observer_error: Option<f64>,
    /// The largest |u| over the run (at most N k times the saturation).
    pub peak_input: f64,
    pub agents: Vec<AgentSummary>,
}

impl ConsensusSummary {
    /// Summarises `run`, a simulation of `scenario`.
    pub fn new(scenario: &Scenario, run: &Trajectory) -> Self {
        let last = run
            .samples
            .last()
            .expect("a run records at least its start");
        let tracked = run.tracked(last);
        let centre = tracked.mean();
        let observer_error = run.observer_error(last);
        let agents: Vec<AgentSummary> = (0..tracked.len())
            .map(|i| AgentSummary {
                agent: i + 1,
                position: last.state.position[i],
                velocity: last.state.velocity[i],
                consensus_error: tracked[i] - centre,
                tracking_error: tracked[i] - last.reference,
                observer_error: observer_error.as_ref().map(|e| e[i]),
            })
            .collect();
        let max_abs =
            |f: fn(&AgentSummary) -> f64| agents.iter().map(|a| f(a).abs()).fold(0.0, f64::max);
        Self {
            schema_version: SCHEMA_VERSION,
            scenario: scenario.name.clone(),
            model: MODEL.into(),
            integration: continuous(),
            consensus: match run.consensus {
                Consensus::Velocity => "velocity",
                Consensus::Position { .. } => "position",
            }
            .into(),
            graph: scenario.graph_text.clone(),
            n: scenario.graph.agent_count(),
            leader: scenario.leader,
            gain: scenario.law.gain,
            saturation: scenario.law.saturation,
            lambda: match run.consensus {
                Consensus::Velocity => None,
                Consensus::Position { lambda } => Some(lambda),
            },
            observer_poles: scenario.observer.as_ref().map(|(p, _)| p.clone()),
            observer_gain: scenario
                .observer
                .as_ref()
                .map(|(_, o)| o.gain().as_slice().to_vec()),
            duration_s: last.t,
            dt_s: scenario.dt_s,
            final_reference: last.reference,
            final_centre: centre,
            centre_tracking_error: centre - last.reference,
            max_consensus_error: max_abs(|a| a.consensus_error),
            max_tracking_error: max_abs(|a| a.tracking_error),
            max_observer_error: observer_error.map(|e| e.amax()),
            peak_input: run
                .samples
                .iter()
                .map(|s| s.input.abs())
                .fold(0.0, f64::max),
            agents,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_reference_run_summarises_to_vanishing_errors() {
        let text = r#"
model = "double-integrator"
name = "ring3-constant"
graph = "ring:3"
consensus = "position"
lambda = 1.0
gain = 1.0
saturation = 1.0
duration_s = 40.0
dt_s = 0.01
initial_positions = [1.0, -2.0, 0.5]
initial_velocities = [0.0, 0.0, 0.0]
[reference]
kind = "constant"
value = 2.0
[observer]
poles = [-3.0, -4.0, -5.0]
"#;
        let scenario = Scenario::from_toml("c.toml", text).unwrap();
        let summary = ConsensusSummary::new(&scenario, &scenario.run());
        assert_eq!(summary.consensus, "position");
        assert_eq!(summary.agents.len(), 3);
        assert!((summary.duration_s - 40.0).abs() < 1e-9);
        assert!(summary.max_consensus_error < 1e-6, "{summary:?}");
        assert!(summary.max_tracking_error < 1e-6, "{summary:?}");
        assert!(summary.max_observer_error.unwrap() < 1e-9, "{summary:?}");
        assert!(summary.peak_input <= 3.0 + 1e-12);
        let json = serde_json::to_value(&summary).unwrap();
        assert_eq!(json["observer_gain"], serde_json::json!([9.0, 26.0, 25.0]));
        assert_eq!(json["model"], "double-integrator");
        assert_eq!(json["schema_version"], SCHEMA_VERSION);
    }
}
