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
#[derive(Debug, serde::Serialize)]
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
    /// The effective scenario by a content hash ([`latency_tools::compare::input::scenario_hash`]
    /// of the file's text and the command line's overrides): what `compare` lists when two
    /// runs' scenarios differ.
    pub scenario_hash: String,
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
#[derive(Debug, serde::Serialize)]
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
#[derive(Debug, serde::Serialize)]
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
        scenario_hash: String,
    ) -> SummaryFile {
        let mut model_part = object(model_part);
        // The run's list names the model's files too.
        model_part.remove("files");
        let mut own_agents = match model_part.remove("agents") {
            Some(Value::Array(a)) => a,
            _ => Vec::new(),
        }
        .into_iter()
        .map(object);
        SummaryFile {
            run: run.with_agents(|run| SummaryAgent {
                model_part: own_agents.next().unwrap_or_default(),
                run,
                faults: None,
                process: None,
            }),
            model_part,
            scenario: scenario.into(),
            model,
            scenario_file,
            scenario_hash,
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

#[cfg(test)]
mod tests {
    use super::*;
    use latency_tools::run_section::run_section_of;

    fn fixture(name: &str) -> Value {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures")
            .join(name)
            .join(latency_tools::files::SUMMARY_JSON);
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    /// `fixture` without the fields of `typed`, at the top and in each agent's entry.
    fn beside(fixture: &Value, typed: &Value) -> Value {
        let mut own = fixture.clone();
        let o = own.as_object_mut().unwrap();
        o.retain(|k, _| typed.get(k).is_none() || k == "agents");
        for (a, t) in o["agents"]
            .as_array_mut()
            .unwrap()
            .iter_mut()
            .zip(typed["agents"].as_array().unwrap())
        {
            a.as_object_mut().unwrap().retain(|k, _| t.get(k).is_none());
        }
        own
    }

    #[test]
    fn the_summary_of_a_simulation_has_every_field_of_the_fixtures_and_no_other() {
        for name in ["platoon-sim", "ring3-velocity-sim"] {
            let want = fixture(name);
            let run = run_section_of(&want).unwrap();
            let own = beside(&want, &serde_json::to_value(&run).unwrap());
            let scenario = want["scenario"].as_str().unwrap();
            let model = if name == "platoon-sim" {
                "platoon"
            } else {
                "double-integrator"
            };
            let file = want["scenario_file"].as_str().map(String::from);
            let hash = want["scenario_hash"].as_str().unwrap().to_string();
            let summary = SummaryFile::new(run, own, (scenario, model, file), hash);
            assert_eq!(summary.to_json().unwrap(), want, "{name}");
        }
    }

    #[test]
    fn the_models_part_wins_at_the_top_and_the_runs_per_agent() {
        let run = run_section_of(&fixture("platoon-sim")).unwrap();
        let model = serde_json::json!({
            "duration_s": 0.5,
            "scenario": "the model's name for it",
            "files": ["summary.json"],
            "agents": [{"samples": 1, "gap_m": 2.0}],
        });
        let listed = run.files.clone();
        let summary = SummaryFile::new(run, model, ("platoon", "platoon", None), String::new())
            .to_json()
            .unwrap();
        assert_eq!(summary["duration_s"], 0.5);
        assert_eq!(summary["scenario"], "platoon");
        assert_eq!(summary["files"], serde_json::json!(listed));
        assert_eq!(summary["agents"][0]["gap_m"], 2.0);
        assert_ne!(summary["agents"][0]["samples"], 1);
        assert!(summary["agents"][1].get("gap_m").is_none());
    }

    #[test]
    fn a_run_that_died_half_way_still_writes_what_it_has() {
        let run = run_section_of(&fixture("platoon-sim")).unwrap();
        let n = run.agents.len();
        let mut summary = SummaryFile::new(
            run,
            Value::Null,
            ("platoon", "platoon", None),
            String::new(),
        );
        // Agent 0 left its exit file; the others were killed with the launcher.
        summary.run.agents[0].process = Some(ProcessFacts {
            loop_cpu_ns_per_sample: 10,
            warm_ns_per_sample: 0,
            process_cpu_ns_per_sample: 12,
            executor_cpu_ns_per_sample: None,
            executor_cpu_ns_per_sample_mean: 3,
            rss_start_kb: 100,
            rss_end_kb: 120,
            records_lost: 0,
            skipped_releases: 0,
            late_packets: 0,
            late_packets_first: Vec::new(),
        });
        let tally = crate::annotate::Tally::new(&vec![0; n], 1);
        summary.completion = Some(Completion::launcher_lost(&tally));
        let dir = std::env::temp_dir().join(format!("phalanx-summary-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        summary.write(&dir).unwrap();
        let text = std::fs::read_to_string(dir.join(latency_tools::files::SUMMARY_JSON)).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        let written: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(written, summary.to_json().unwrap());
        assert_eq!(written["complete"], false);
        assert_eq!(written["launcher_lost"], true);
        assert_eq!(written["agents"][0]["rss_end_kb"], 120);
        assert!(written["agents"][0]["executor_cpu_ns_per_sample"].is_null());
        assert!(written["agents"][1].get("rss_end_kb").is_none());
        assert!(written["agents"][1]["samples"].as_u64().unwrap() > 0);
        assert!(written.get("faults").is_none() && written.get("trace").is_none());
        // Keys sorted, as summary.json always had them.
        assert!(text.find("\"M\"").unwrap() < text.find("\"T_s\"").unwrap());
        assert!(text.find("\"agents\"").unwrap() < text.find("\"complete\"").unwrap());
    }
}
