//! `summary.json` of a run or simulation of any model: one typed value, filled as the run
//! goes (the run's part and the model's when the records are written, then the
//! launcher's faults, timeline, processes and completion) and written once, atomically,
//! at the end. Nothing reads it back but `report` redrawing an earlier run.

use std::path::Path;

use anyhow::Context;
use latency_tools::run_section::{AgentRun, RunSection};
use serde_json::{Map, Value};

use crate::annotate::{Completion, ProcessFacts, SummaryFaults};
use crate::launcher::FaultEvent;

/// Everything `summary.json` holds. Fields of the same name overwrite earlier ones as
/// [`SummaryFile::to_json`] serializes: the model's part wins over the run's at the top
/// level (seed 000's `duration_s`, seed 001's `totals`), what comes after over both.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SummaryFile {
    /// The part every model's run has; each agent's entry holds the model's and the
    /// launcher's fields beside the run's.
    #[serde(flatten)]
    pub run: RunSection<SummaryAgent>,
    /// The model's own part, as the model defines it (seed 001's whole summary, seed
    /// 000's consensus figures, the default files' charted columns); its `agents` are in
    /// [`SummaryAgent::model_part`], its files in the run's list.
    #[serde(flatten)]
    pub model_part: Map<String, Value>,
    pub scenario: String,
    pub model: &'static str,
    pub scenario_file: Option<String>,
    /// How a run on processes ended (absent in a simulation).
    #[serde(flatten)]
    pub completion: Option<Completion>,
    /// The launcher's fault events (absent in a simulation).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub faults: Option<Vec<FaultEvent>>,
    /// What `trace.json` holds, when the run wrote one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trace: Option<TraceEntry>,
    /// Seed 001's summary, typed, for the commands that read it (its fields are in
    /// `model_part`).
    #[serde(skip)]
    pub paper: Option<latency_tools::RunSummary>,
}

/// One agent's entry of `summary.json`.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SummaryAgent {
    /// The model's entry of this index; the run's fields win over it.
    #[serde(flatten)]
    pub model_part: Map<String, Value>,
    #[serde(flatten)]
    pub run: AgentRun,
    #[serde(flatten)]
    pub faults: Option<SummaryFaults>,
    /// From the agent's exit file, when it left one.
    #[serde(flatten)]
    pub process: Option<ProcessFacts>,
}

/// `trace` of `summary.json`: what `trace.json` holds, and the span asked for.
#[derive(Clone, Debug, serde::Serialize)]
pub struct TraceEntry {
    #[serde(flatten)]
    pub stats: latency_tools::trace::TraceStats,
    pub span: String,
}

impl SummaryFile {
    /// The summary of the run whose part every model has is `run`, the model's part
    /// `model_part` (an object, `agents` by index; anything else counts as empty), of
    /// scenario `scenario` (from the file `scenario_file`) and model `model`.
    pub fn new(
        run: RunSection,
        model_part: Value,
        (scenario, model, scenario_file): (&str, &'static str, Option<String>),
    ) -> SummaryFile {
        let mut model_part = object(model_part);
        // The run's list names the model's files too.
        model_part.remove("files");
        let mut own_agents = match model_part.remove("agents") {
            Some(Value::Array(a)) => a.into_iter().map(object).collect(),
            _ => Vec::new(),
        }
        .into_iter();
        SummaryFile {
            run: run.with_agents(|(_, run)| SummaryAgent {
                model_part: own_agents.next().unwrap_or_default(),
                run,
                faults: None,
                process: None,
            }),
            model_part,
            scenario: scenario.into(),
            model,
            scenario_file,
            completion: None,
            faults: None,
            trace: None,
            paper: None,
        }
    }

    /// As `summary.json` holds it: through a [`Value`], whose keys come out sorted as the
    /// file has always had them and whose later fields overwrite earlier ones.
    pub fn to_json(&self) -> anyhow::Result<Value> {
        serde_json::to_value(self).context("the summary as JSON")
    }

    /// Writes `summary.json` into `dir`, once and atomically.
    pub fn write(&self, dir: &Path) -> anyhow::Result<()> {
        let path = dir.join(latency_tools::files::SUMMARY_JSON);
        let text = serde_json::to_string_pretty(&self.to_json()?)?;
        latency_tools::files::write_atomic(&path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))
    }
}

fn object(v: Value) -> Map<String, Value> {
    match v {
        Value::Object(m) => m,
        _ => Map::new(),
    }
}
