//! Seed 001, the unicycle of the time-variant consensus paper, as the executor runs it:
//! its scenario read from the file with its `[unicycle]` table, its processes, its own
//! `simulate`, `schedule` and `run` (the report of seed 001 is the executor's oldest, with
//! the active-prediction and observer CPU phases).

use std::path::{Path, PathBuf};

use agents::runner::Logged;
use agents::scenario::{self, Overrides, Scenario};
use agents::unicycle::{Unicycle, UnicycleConfig, UnicycleRecord};
use latency_tools::LateClasses;

use super::{Executable, HostPlan, ProcessScenario, ScenarioFacts};
use crate::annotate::Completion;
use crate::exit::BadInput;
use crate::request::{RunOutcome, RunRequest};
use crate::scenario_file::ScenarioText;

mod bench;
mod files;
pub(crate) mod meta;
mod rebuild;
mod run;
pub(crate) mod schedule;
pub(crate) mod simulate;

impl Executable for Unicycle {
    /// The triangle on the figure-eight (`agents/src/default_scenario.toml`).
    const DEFAULT_SCENARIO: Option<&'static str> = Some(agents::scenario::DEFAULT_TOML);

    fn default_source() -> String {
        agents::scenario::DEFAULT_SOURCE.into()
    }

    /// The whole file, as seed 001's parser reads it (T and M are its own).
    fn from_scenario(st: &ScenarioText, _period_ns: i64, _m: usize) -> anyhow::Result<Self> {
        Ok(model_of(&parse(st, &Overrides::default())?))
    }

    fn model_cpu_ns(r: &Logged<UnicycleRecord>) -> [u64; 3] {
        let r = &r.record;
        [r.cpu_law_ns, r.cpu_prediction_ns, r.cpu_observer_ns]
    }

    fn process(st: &ScenarioText, overrides: &Overrides) -> anyhow::Result<ProcessScenario<Self>> {
        let s = parse(st, overrides)?;
        let plan = &s.plan;
        let n = plan.agents();
        let model = model_of(&s);
        Ok(ProcessScenario {
            duration_ns: s.duration_ns,
            links: s.network.links.clone(),
            network_seed: s.network.seed,
            bound_ns: plan.bound_ns(),
            in_flight: plan.m + 4,
            late: LateClasses {
                late_ns: s.late.late_ns as u64,
                too_late_ns: s.late.too_late_ns as u64,
            },
            deadline_ns: s.executor.deadline_ns,
            overrun: s.executor.overrun,
            depth: (0..n).map(|i| plan.topology.depth(i) as u32).collect(),
            horizon: (0..n).map(|i| model.horizon(i) as u32).collect(),
            model,
        })
    }

    /// The leader is agent 0; an agent's readers are its children in the topology.
    fn facts(st: &ScenarioText, overrides: &Overrides) -> anyhow::Result<ScenarioFacts> {
        let s = parse(st, overrides)?;
        let topology = &s.plan.topology;
        Ok(ScenarioFacts {
            name: s.name.clone(),
            agents: s.plan.agents(),
            leader: 0,
            readers: (0..s.plan.agents())
                .map(|i| topology.children(i).to_vec())
                .collect(),
            max_restarts: s.executor.max_restarts,
            multi_host: s.hosts.is_multi_host(),
        })
    }

    /// The `[hosts]` of seed 001's file; an agent reads its parents in the topology.
    fn host_plan(st: &ScenarioText) -> anyhow::Result<HostPlan> {
        let s = parse(st, &Overrides::default())?;
        let topology = &s.plan.topology;
        Ok(HostPlan {
            name: s.name.clone(),
            parents: (0..s.plan.agents())
                .map(|i| topology.parents(i).iter().map(|p| p.0).collect())
                .collect(),
            hosts: s.hosts,
        })
    }

    fn simulate(st: &ScenarioText, args: &crate::cmd::simulate::Args) -> anyhow::Result<()> {
        simulate::unicycle(st, args)
    }

    fn schedule(st: &ScenarioText, args: &crate::cmd::schedule::Args) -> anyhow::Result<()> {
        schedule::unicycle(st, args)
    }

    fn run(st: &ScenarioText, req: &RunRequest) -> anyhow::Result<RunOutcome> {
        run::unicycle::<Self::Body>(st, req)
    }

    /// Seed 001's report drawn again from `summary.json` and the CSV and HDR files.
    fn report(dir: &Path) -> anyhow::Result<PathBuf> {
        latency_tools::rebuild_report(dir).map_err(|e| match e {
            // A file of the directory that is missing or does not parse: the directory
            // given is not a complete run.
            latency_tools::ReportError::Read { .. } | latency_tools::ReportError::Parse { .. } => {
                anyhow::Error::new(BadInput(format!(
                    "{} is not a complete run directory: {e}; give the directory of a finished run or simulation",
                    dir.display()
                )))
            }
            other => anyhow::Error::new(other)
                .context(format!("rebuilding the report of {}", dir.display())),
        })
    }

    fn rebuild(dir: &Path, st: &ScenarioText) -> anyhow::Result<(PathBuf, Completion)> {
        rebuild::rebuild(dir, st)
    }

    const BENCH_ENTRIES: Option<usize> = Some(agents::packet::HORIZON_CAPACITY);

    fn bench_body(n: usize, k: u64, b: &mut Self::Body) -> Result<(), agents::agent::BodyError> {
        bench::fill(n, k, b)
    }

    fn bench_content(body: &Self::Body) -> [&[u8]; 2] {
        bench::content(body)
    }

    fn scale_scenario(n: usize, rate_hz: f64, duration_s: f64) -> anyhow::Result<String> {
        Ok(bench::star_scenario(n, rate_hz, duration_s))
    }
}

/// The model of a parsed scenario.
fn model_of(s: &Scenario) -> Unicycle {
    Unicycle::new(UnicycleConfig {
        plan: s.plan.clone(),
        initial: s.initial.clone(),
        mismatch: s.mismatch,
    })
}

/// Parses a unicycle scenario and applies overrides; errors are bad input (exit 2).
pub fn parse(st: &ScenarioText, overrides: &Overrides) -> anyhow::Result<Scenario> {
    let s = scenario::parse(&st.name, &st.text)
        .map_err(|e| anyhow::Error::new(BadInput(e.to_string())))?;
    s.with_overrides(overrides)
        .map_err(|e| anyhow::Error::new(BadInput(e)))
}
