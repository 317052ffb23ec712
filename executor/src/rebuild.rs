//! The summary and report of a run whose launcher died (`phalanx report DIR`).
//!
//! A launcher killed with SIGKILL writes no `summary.json`, but everything its agents
//! recorded is on disk: the crash-proof record logs `agents/agent-<i>.<incarnation>.*`,
//! each agent's exit file (agents leave with their launcher and write it), the scenario
//! the agents ran (`scenario.toml`) and how the launcher ran it (`agents/launch.args`,
//! written before the agents start). From these, the same outputs are written as by the
//! launcher, marked `"complete": false, "launcher_lost": true`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use agents::record::{AgentInfo, AgentRecords};
use anyhow::Context;
use clap::Parser;

use crate::annotate::{self, Completion};
use crate::cmd::run::RunRequest;
use crate::cmd::simulate::OverrideArgs;
use crate::exit::BadInput;
use crate::launcher::FaultEvent;
use crate::records_io::{AgentFile, read_agent_file, read_agent_records};
use crate::registry::Executable;
use crate::scenario_file::ScenarioText;
use agents::agent::Model;
use agents::runner::Logged;

/// How the launcher ran the scenario, next to the agents' files.
const LAUNCH_ARGS: &str = "launch.args";

/// The overrides and the plant clock of a run, as `phalanx run` flags, read back by
/// [`rebuild`].
#[derive(Parser, Debug)]
#[command(no_binary_name = true)]
pub(crate) struct LaunchArgs {
    #[command(flatten)]
    pub(crate) overrides: OverrideArgs,
    #[arg(long, value_enum)]
    pub(crate) plant_clock: crate::agent_process::PlantClockArg,
}

/// Writes `work/launch.args`: the overrides and plant clock the agents run with.
pub fn write_launch_args(
    work: &Path,
    overrides: &OverrideArgs,
    plant_clock: agents::scenario::PlantClock,
) -> anyhow::Result<()> {
    let mut args = overrides.to_args();
    args.extend(["--plant-clock".into(), plant_clock.as_str().into()]);
    let path = work.join(LAUNCH_ARGS);
    std::fs::write(&path, args.join("\n")).with_context(|| format!("writing {}", path.display()))
}

/// Whether `dir` holds a run whose launcher died: agents' logs but no summary.
pub fn is_dead_run(dir: &Path) -> bool {
    !dir.join(latency_tools::files::SUMMARY_JSON).exists()
        && dir.join("agents").join(LAUNCH_ARGS).exists()
}

/// One agent's incarnations, in order: their record-log stems `agent-<i>.<n>`.
pub(crate) type Incarnations = BTreeMap<usize, BTreeMap<u32, PathBuf>>;

/// The record logs under `work`, by agent and incarnation.
pub(crate) fn incarnations(work: &Path) -> anyhow::Result<Incarnations> {
    let mut found = Incarnations::new();
    let entries = std::fs::read_dir(work).with_context(|| format!("reading {}", work.display()))?;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(stem) = name.strip_suffix(".samples") else {
            continue;
        };
        let Some((i, n)) = stem
            .strip_prefix("agent-")
            .and_then(|r| r.split_once('.'))
            .and_then(|(i, n)| Some((i.parse().ok()?, n.parse().ok()?)))
        else {
            continue;
        };
        found.entry(i).or_default().insert(n, work.join(stem));
    }
    Ok(found)
}

/// How the launcher ran the agents (`agents/launch.args`).
pub(crate) fn read_launch_args(work: &Path) -> anyhow::Result<LaunchArgs> {
    let path = work.join(LAUNCH_ARGS);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    LaunchArgs::try_parse_from(text.lines()).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// The outputs of a dead run of model `M` (any model whose processes log the loop's
/// record; seed 001 has [`rebuild`]'s own path), as its launcher would have written them.
pub fn rebuild_model<M>(dir: &Path, st: &ScenarioText) -> anyhow::Result<(PathBuf, Completion)>
where
    M: Executable<Logged = Logged<<M as Model>::Record>>,
{
    let work = dir.join("agents");
    let launch = read_launch_args(&work)?;
    let req = RunRequest {
        overrides: launch.overrides.clone(),
        ..RunRequest::default()
    };
    let sc = M::process(st, &req.overrides.overrides())?;
    let settings = M::run_settings(st, &req)?;
    let found = incarnations(&work)?;
    if found.is_empty() {
        return Err(nothing_to_report(dir));
    }
    let n = sc.model.agents();
    let (mut infos, mut records, mut files, mut restarts) = (vec![], vec![], vec![], vec![]);
    for i in 0..n {
        let stems: Vec<&PathBuf> = found
            .get(&i)
            .map(|m| m.values().collect())
            .unwrap_or_default();
        let mut rec = AgentRecords::<M::Logged>::default();
        for stem in &stems {
            let r = read_agent_records::<M::Logged>(stem)?;
            rec.samples.extend(r.samples);
            rec.packets.extend(r.packets);
            rec.ages.extend(r.ages);
        }
        let file = stems
            .last()
            .and_then(|s| read_agent_file(&crate::agent_process::log_paths(s)[3]).ok());
        infos.push(file.as_ref().map_or_else(
            || AgentInfo {
                id: i as u32,
                depth: 0,
                horizon: 0,
                offset_ns: settings.offsets_ns.get(i).copied().unwrap_or(0),
                core: None,
                pid: None,
                priority: None,
            },
            |f| f.info.clone(),
        ));
        restarts.push(stems.len().saturating_sub(1) as u32);
        records.push(rec);
        files.push(file);
    }
    let plant_clock: agents::scenario::PlantClock = launch.plant_clock.into();
    let failures = crate::cmd::run_model::write_files::<M>(
        (dir, st, &req),
        (&settings.name, &sc, plant_clock.as_str()),
        &records,
        &infos,
    )?;
    for f in failures {
        errln!("warning: {f}");
    }
    let shells: Vec<AgentRecords> = records
        .iter()
        .map(|r| {
            r.map_samples(|l| {
                latency_tools::model_run::timing_shell(l, M::stopped_safely(&l.record))
            })
        })
        .collect();
    let events = launcher_lost(&shells, &files);
    annotate::faults(dir, &shells, &events, &restarts)?;
    annotate::processes(dir, &shells, &files)?;
    let completion = Completion::launcher_lost(&shells);
    annotate::completion(dir, &completion)?;
    Ok((dir.join(latency_tools::files::REPORT_HTML), completion))
}

pub(crate) fn nothing_to_report(dir: &Path) -> anyhow::Error {
    anyhow::Error::new(BadInput(format!(
        "{}: no agent left records (no agents/agent-*.samples): the run stopped before its agents started, so there is nothing to report",
        dir.display()
    )))
}

/// One `launcher_lost` event per agent that saw its launcher die, at its last sample.
pub(crate) fn launcher_lost(
    records: &[AgentRecords],
    files: &[Option<AgentFile>],
) -> Vec<FaultEvent> {
    files
        .iter()
        .enumerate()
        .filter_map(|(i, f)| {
            let gone = f.as_ref()?.launcher_gone?;
            let t_ns = records[i].samples.last().map_or(0, |s| s.t_ns);
            Some(FaultEvent {
                t_s: t_ns as f64 * 1e-9,
                agent: i,
                kind: "launcher_lost",
                detail: gone.describe(),
            })
        })
        .collect()
}

/// Writes `summary.json`, the report and every other output of the dead run in `dir`, by
/// the model of the scenario its agents ran. Returns the path of the report and the
/// completion written into the summary.
pub fn rebuild(dir: &Path) -> anyhow::Result<(PathBuf, Completion)> {
    let st = crate::scenario_file::read(Some(&dir.join("scenario.toml")))?;
    crate::registry::for_scenario(&st)?.rebuild(dir, &st)
}
