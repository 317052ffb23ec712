//! `phalanx report`.

use std::path::PathBuf;

use anyhow::Context as _;

use crate::exit::BadInput;

#[derive(clap::Args, Debug, Default)]
pub struct Args {
    /// Directory of an earlier run or simulation (holding summary.json, trajectories.csv,
    /// packets.csv, reference.csv and histograms.hlog). For a run whose launcher died
    /// (no summary.json), every output is rebuilt from the agents' logs in DIR/agents/.
    pub dir: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let dir = &args.dir;
    if !dir.is_dir() {
        return Err(BadInput(format!("{} is not a directory", dir.display())).into());
    }
    if crate::rebuild::is_dead_run(dir) {
        let (path, done) = crate::rebuild::rebuild(dir)
            .with_context(|| format!("rebuilding the run in {}", dir.display()))?;
        let last = done
            .last_sample_s
            .map_or("no agent took a sample".to_string(), |t| {
                format!("last sample at t = {t:.3} s")
            });
        errln!(
            "the launcher of this run died: summary.json and the report were rebuilt from the agents' logs (\"complete\": false, {last})"
        );
        outln!("{}", path.display());
        return Ok(());
    }
    if !dir.join(latency_tools::files::SUMMARY_JSON).exists() {
        return Err(BadInput(format!(
            "{} holds no run: no summary.json, and no agents/ of a run whose launcher died; give the directory of a run or a simulation",
            dir.display()
        ))
        .into());
    }
    if is_seed_000(dir) {
        let path = latency_tools::consensus::rebuild_report(dir).map_err(|e| match e {
            latency_tools::consensus::ConsensusOutputError::Read { .. }
            | latency_tools::consensus::ConsensusOutputError::Parse { .. } => {
                anyhow::Error::new(BadInput(format!(
                    "{} is not a complete seed-000 simulation: {e}",
                    dir.display()
                )))
            }
            other => anyhow::Error::new(other)
                .context(format!("rebuilding the report of {}", dir.display())),
        })?;
        append_run_section(dir, &path)?;
        outln!("{}", path.display());
        return Ok(());
    }
    let path = latency_tools::rebuild_report(dir).map_err(|e| match e {
        // A file of the directory that is missing or does not parse: the directory given
        // is not a complete run.
        latency_tools::ReportError::Read { .. } | latency_tools::ReportError::Parse { .. } => {
            anyhow::Error::new(BadInput(format!(
                "{} is not a complete run directory: {e}; give the directory of a finished run or simulation",
                dir.display()
            )))
        }
        other => anyhow::Error::new(other)
            .context(format!("rebuilding the report of {}", dir.display())),
    })?;
    outln!("{}", path.display());
    Ok(())
}

/// The directory holds a seed-000 simulation (its summary names the model).
fn is_seed_000(dir: &std::path::Path) -> bool {
    std::fs::read_to_string(dir.join(latency_tools::files::SUMMARY_JSON))
        .ok()
        .and_then(|text| serde_json::from_str::<serde_json::Value>(&text).ok())
        .is_some_and(|v| v["model"] == agents::laplacian::scenario::MODEL)
}

/// A seed-000 run on processes: the report's timing table again, from `summary.json`.
fn append_run_section(dir: &std::path::Path, report: &std::path::Path) -> anyhow::Result<()> {
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join(latency_tools::files::SUMMARY_JSON))
            .context("reading summary.json")?,
    )
    .context("parsing summary.json")?;
    let Some(run) = latency_tools::model_run::run_section_of(&summary) else {
        return Ok(());
    };
    let page =
        std::fs::read_to_string(report).with_context(|| format!("reading {}", report.display()))?;
    latency_tools::files::write_atomic(
        report,
        latency_tools::model_run::append_report(&page, &run).as_bytes(),
    )
    .with_context(|| format!("writing {}", report.display()))
}
