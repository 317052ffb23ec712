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
    if crate::out_dir::is_dead_run(dir) {
        let (path, done) = crate::cmd::models::rebuild(dir)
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
    let path =
        crate::cmd::models::named(&model_of(dir)?, "the model of summary.json,")?.report(dir)?;
    outln!("{}", path.display());
    Ok(())
}

/// The `model` of the run's `summary.json` (seed 001's summaries before it had one name
/// none: theirs is the first model).
fn model_of(dir: &std::path::Path) -> anyhow::Result<String> {
    let path = dir.join(latency_tools::files::SUMMARY_JSON);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let summary: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        anyhow::Error::new(BadInput(format!(
            "{} is not a complete run directory: {}: {e}; give the directory of a finished run or simulation",
            dir.display(),
            path.display()
        )))
    })?;
    Ok(summary["model"]
        .as_str()
        .map_or_else(|| crate::installed::first_name().to_string(), String::from))
}
