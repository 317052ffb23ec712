//! `phalanx report DIR` of a seed-001 run whose launcher died: the scenario the agents
//! ran with the launcher's overrides, every agent's records over its incarnations, and
//! seed 001's outputs written from them, marked incomplete.

use std::path::{Path, PathBuf};

use agents::record::{AgentInfo, AgentRecords, RunRecords};
use agents::scenario::Scenario;
use anyhow::Context;

use super::meta;
use crate::annotate::{self, Completion};
use crate::rebuild::{
    Incarnations, LaunchArgs, incarnations, launcher_lost, nothing_to_report, read_launch_args,
};
use crate::records_io::{AgentFile, read_agent_file, read_agent_records};
use crate::scenario_file::ScenarioText;

/// Writes `summary.json`, the report and every other output of the dead seed-001 run in
/// `dir` (scenario `st`).
/// Returns the path of the report and the completion written into the summary.
pub(crate) fn rebuild(dir: &Path, st: &ScenarioText) -> anyhow::Result<(PathBuf, Completion)> {
    let work = dir.join("agents");
    let (scenario, launch) = read_scenario(st, &work)?;
    let found = incarnations(&work)?;
    if found.is_empty() {
        return Err(nothing_to_report(dir));
    }
    let (run, files, restarts) = collect(&scenario, &found)?;
    let pre = agents::preflight::check(&scenario.plan);
    let plant_clock: agents::scenario::PlantClock = launch.plant_clock.into();
    let meta = meta::run_meta(&scenario, &pre, plant_clock.as_str());
    latency_tools::write_run(dir, &meta, &run)
        .with_context(|| format!("writing the outputs into {}", dir.display()))?;
    let events = launcher_lost(&run.records, &files);
    annotate::faults(dir, &run.records, &events, &restarts)?;
    annotate::processes(dir, &run.records, &files)?;
    let completion = Completion::launcher_lost(&run.records);
    annotate::completion(dir, &completion)?;
    Ok((dir.join(latency_tools::files::REPORT_HTML), completion))
}

/// What the launcher knew of an agent that left no exit file.
fn fallback_info(scenario: &Scenario, i: usize, records: &AgentRecords) -> AgentInfo {
    let period = scenario.plan.period_ns;
    AgentInfo {
        id: i as u32,
        depth: scenario.plan.topology.depth(i) as u32,
        horizon: scenario.plan.horizons[i] as u32,
        // Every sample instant is k T + eps_i.
        offset_ns: records
            .samples
            .first()
            .map_or(0, |s| s.t_ns.rem_euclid(period)),
        core: None,
        pid: None,
        priority: None,
    }
}

/// Per agent: its records over every incarnation and its last exit file.
fn collect(
    scenario: &Scenario,
    found: &Incarnations,
) -> anyhow::Result<(RunRecords, Vec<Option<AgentFile>>, Vec<u32>)> {
    let n = scenario.plan.agents();
    let (mut infos, mut records, mut files, mut restarts) = (vec![], vec![], vec![], vec![]);
    for i in 0..n {
        let mut rec = AgentRecords::default();
        let stems = found
            .get(&i)
            .map(|m| m.values().collect::<Vec<_>>())
            .unwrap_or_default();
        for stem in &stems {
            let r = read_agent_records::<agents::record::SampleRecord>(stem)?;
            rec.samples.extend(r.samples);
            rec.packets.extend(r.packets);
            rec.ages.extend(r.ages);
        }
        let file = stems
            .last()
            .and_then(|s| read_agent_file(&crate::agent_process::log_paths(s)[3]).ok());
        infos.push(
            file.as_ref()
                .map_or_else(|| fallback_info(scenario, i, &rec), |f| f.info.clone()),
        );
        restarts.push(stems.len().saturating_sub(1) as u32);
        records.push(rec);
        files.push(file);
    }
    let run = RunRecords {
        mode: scenario.plan.mode,
        agents: infos,
        records,
    };
    Ok((run, files, restarts))
}

fn read_scenario(st: &ScenarioText, work: &Path) -> anyhow::Result<(Scenario, LaunchArgs)> {
    let launch = read_launch_args(work)?;
    let scenario = super::parse(st, &launch.overrides.overrides())?;
    Ok((scenario, launch))
}
