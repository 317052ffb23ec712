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

use agents::run_records::AgentInfo;
use anyhow::Context;
use clap::Parser;

use crate::agent_file::AgentFile;
use crate::annotate::{self, Completion};
use crate::exit::BadInput;
use crate::launcher::FaultEvent;
use crate::registry::Executable;
use crate::request::OverrideArgs;
use crate::request::RunRequest;
use crate::run_logs::{AgentLogs, RunLogs};
use crate::scenario_file::ScenarioText;

/// How the launcher ran the scenario, next to the agents' files.
use crate::out_dir::LAUNCH_ARGS;

/// The overrides and the plant clock of a run, as `phalanx run` flags, read back by
/// [`rebuild`].
#[derive(Parser, Debug)]
#[command(no_binary_name = true)]
pub(crate) struct LaunchArgs {
    #[command(flatten)]
    pub(crate) overrides: OverrideArgs,
    #[arg(long, value_enum)]
    pub(crate) plant_clock: crate::request::PlantClockArg,
}

/// Writes `work/launch.args`: the overrides and plant clock the agents run with.
pub fn write_launch_args(
    work: &Path,
    overrides: &OverrideArgs,
    plant_clock: agents::runner::PlantClock,
) -> anyhow::Result<()> {
    let mut args = overrides.to_args();
    args.extend(["--plant-clock".into(), plant_clock.as_str().into()]);
    let path = work.join(LAUNCH_ARGS);
    std::fs::write(&path, args.join("\n")).with_context(|| format!("writing {}", path.display()))
}

/// The record logs under `work` of a run of `n` agents, each agent's incarnations in
/// order (None: no agent left any).
pub(crate) fn run_logs(work: &Path, n: usize) -> anyhow::Result<Option<RunLogs>> {
    let mut found: BTreeMap<usize, BTreeMap<u32, PathBuf>> = BTreeMap::new();
    let entries = std::fs::read_dir(work).with_context(|| format!("reading {}", work.display()))?;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(stem) = name.strip_suffix(".samples") else {
            continue;
        };
        let Some((i, k)) = stem
            .strip_prefix("agent-")
            .and_then(|r| r.split_once('.'))
            .and_then(|(i, k)| Some((i.parse().ok()?, k.parse().ok()?)))
        else {
            continue;
        };
        found.entry(i).or_default().insert(k, work.join(stem));
    }
    if found.is_empty() {
        return Ok(None);
    }
    let agents = (0..n)
        .map(|i| {
            let stems = found.remove(&i).unwrap_or_default().into_values().collect();
            AgentLogs::of(stems)
        })
        .collect();
    Ok(Some(RunLogs { agents }))
}

/// How the launcher ran the agents (`agents/launch.args`).
pub(crate) fn read_launch_args(work: &Path) -> anyhow::Result<LaunchArgs> {
    let path = work.join(LAUNCH_ARGS);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    LaunchArgs::try_parse_from(text.lines()).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Per agent, the facts of its last incarnation's exit file, or (an agent that left
/// none) its id and planned offset `offsets_ns[i]`.
pub(crate) fn logged_infos(logs: &RunLogs, offsets_ns: &[i64]) -> Vec<AgentInfo> {
    (logs.agents.iter().enumerate())
        .map(|(i, a)| {
            a.file.as_ref().map_or_else(
                || AgentInfo {
                    id: i as u32,
                    depth: 0,
                    horizon: 0,
                    offset_ns: offsets_ns.get(i).copied().unwrap_or(0),
                    core: None,
                    pid: None,
                    priority: None,
                },
                |f| f.info.clone(),
            )
        })
        .collect()
}

/// The outputs of a dead run of model `M` (any model whose processes log the loop's
/// record; seed 001 has [`rebuild`]'s own path), as its launcher would have written them.
pub fn rebuild_model<M>(dir: &Path, st: &ScenarioText) -> anyhow::Result<(PathBuf, Completion)>
where
    M: Executable,
{
    let work = dir.join("agents");
    let launch = read_launch_args(&work)?;
    let req = RunRequest {
        overrides: launch.overrides.clone(),
        ..RunRequest::default()
    };
    let sc = M::process(st, &req.overrides.overrides())?;
    let settings = M::run_settings(st, &req)?;
    let n = sc.model.agents();
    let logs = run_logs(&work, n)?.ok_or_else(|| nothing_to_report(dir))?;
    let infos = logged_infos(&logs, &settings.offsets_ns);
    let plant_clock: agents::runner::PlantClock = launch.plant_clock.into();
    let written = crate::run_files::stream_files::<M>(
        (dir, st, &req),
        (&settings.name, &sc, plant_clock.as_str()),
        &logs,
        &infos,
    )?;
    let mut summary = written.summary;
    annotate_dead_run(
        (dir, &mut summary),
        &logs,
        &written.gathered.tally,
        &written.failures,
    )
}

/// The launcher's annotations of a dead run whose files were rebuilt from its agents'
/// `logs` (what could not be written, `failures`, said as warnings): one `launcher_lost`
/// event per agent that saw it die, the fault counts, the processes' facts and the
/// completion, marked incomplete. Returns the report's path and the completion.
pub(crate) fn annotate_dead_run(
    (dir, summary): (&Path, &mut crate::summary_file::SummaryFile),
    logs: &RunLogs,
    tally: &annotate::Tally,
    failures: &[String],
) -> anyhow::Result<(PathBuf, Completion)> {
    for f in failures {
        errln!("warning: {f}");
    }
    let files = logs.files();
    let events = launcher_lost(tally, &files);
    annotate::faults((dir, summary), tally, &events, &logs.restarts())?;
    annotate::processes(summary, tally, &files);
    let completion = Completion::launcher_lost(tally);
    summary.completion = Some(completion.clone());
    summary.write(dir)?;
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
    tally: &annotate::Tally,
    files: &[Option<AgentFile>],
) -> Vec<FaultEvent> {
    files
        .iter()
        .enumerate()
        .filter_map(|(i, f)| {
            let gone = f.as_ref()?.launcher_gone?;
            let t_ns = tally.last_sample_ns(i).unwrap_or(0);
            Some(FaultEvent {
                t_s: t_ns as f64 * 1e-9,
                agent: i,
                kind: "launcher_lost",
                detail: gone.describe(),
            })
        })
        .collect()
}
