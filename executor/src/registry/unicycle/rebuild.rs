//! `phalanx report DIR` of a seed-001 run whose launcher died: the scenario the agents
//! ran with the launcher's overrides, every agent's records over its incarnations, and
//! seed 001's outputs written from them, marked incomplete.

use std::path::{Path, PathBuf};

use agents::run_records::AgentInfo;
use agents::scenario::Scenario;
use latency_tools::trace::TraceSpan;

use super::meta;
use crate::annotate::Completion;
use crate::rebuild::{
    LaunchArgs, annotate_dead_run, nothing_to_report, read_launch_args, run_logs,
};
use crate::scenario_file::ScenarioText;

/// Writes `summary.json`, the report and every other output of the dead seed-001 run in
/// `dir` (scenario `st`).
/// Returns the path of the report and the completion written into the summary.
pub(crate) fn rebuild(dir: &Path, st: &ScenarioText) -> anyhow::Result<(PathBuf, Completion)> {
    let work = dir.join("agents");
    let (scenario, launch) = read_scenario(st, &work)?;
    let logs = run_logs(&work, scenario.plan.agents())?.ok_or_else(|| nothing_to_report(dir))?;
    let pre = agents::preflight::check(&scenario.plan);
    let plant_clock: agents::runner::PlantClock = launch.plant_clock.into();
    let meta = meta::run_meta(&scenario, &pre, plant_clock.as_str());
    let (ends, _) = logs.sample_ends::<agents::runner::Logged<agents::unicycle::UnicycleRecord>>();
    let infos = (0..scenario.plan.agents())
        .map(|i| match &logs.agents[i].file {
            Some(f) => f.info.clone(),
            None => fallback_info(&scenario, i, ends[i].map(|e| e.first.t_ns)),
        })
        .collect();
    let streamed = super::files::write(dir, &meta, &scenario, (&logs, infos), TraceSpan::Off);
    let (mut summary, failed) = streamed.summary_json(dir)?;
    let tally = &streamed.gathered.tally;
    let rebuilt = annotate_dead_run((dir, &mut summary), &logs, tally, &streamed.failures)?;
    // The summary of what was written is there; what failed of the rest is the error.
    match failed {
        Some(failed) => Err(anyhow::anyhow!("{failed}")),
        None => Ok(rebuilt),
    }
}

/// What the launcher knew of an agent that left no exit file (`first_ns`: its first
/// sample instant, if it took one).
fn fallback_info(scenario: &Scenario, i: usize, first_ns: Option<i64>) -> AgentInfo {
    let period = scenario.plan.period_ns;
    AgentInfo {
        id: i as u32,
        depth: scenario.plan.topology.depth(i) as u32,
        horizon: scenario.plan.horizons[i] as u32,
        // Every sample instant is k T + eps_i.
        offset_ns: first_ns.map_or(0, |t| t.rem_euclid(period)),
        core: None,
        pid: None,
        priority: None,
    }
}

fn read_scenario(st: &ScenarioText, work: &Path) -> anyhow::Result<(Scenario, LaunchArgs)> {
    let launch = read_launch_args(work)?;
    let scenario = super::parse(st, &launch.overrides.overrides())?;
    Ok((scenario, launch))
}
