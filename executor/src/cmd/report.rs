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
    let path =
        crate::registry::named(&model_of(dir)?, "the model of summary.json,")?.report(dir)?;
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
        .map_or_else(|| crate::registry::first_name().to_string(), String::from))
}

/// `report.html` of a run or simulation of model `M` with the default model files
/// ([`crate::cmd::run::generic_model_files`]) drawn again: the charts of the columns
/// `summary.json` lists from `trajectories.csv`, then the run's timing table.
pub(crate) fn redraw_model<M: crate::registry::Executable>(
    dir: &std::path::Path,
) -> anyhow::Result<PathBuf> {
    use latency_tools::files::{REPORT_HTML, SUMMARY_JSON, TRAJECTORIES_CSV};
    let incomplete = |what: String| {
        anyhow::Error::new(BadInput(format!(
            "{} is not a complete run directory of model \"{}\": {what}; give the directory of a finished run or simulation",
            dir.display(),
            M::NAME
        )))
    };
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name)).map_err(|e| incomplete(format!("{name}: {e}")))
    };
    let summary: serde_json::Value = serde_json::from_str(&read(SUMMARY_JSON)?)
        .map_err(|e| incomplete(format!("{SUMMARY_JSON}: {e}")))?;
    let Some(columns) = summary[crate::cmd::run_model::CHARTED_COLUMNS].as_array() else {
        return Err(incomplete(format!(
            "{SUMMARY_JSON} lists no `{}` (a run of this model with its own files, or of a Phalanx before 2026-12-19)",
            crate::cmd::run_model::CHARTED_COLUMNS
        )));
    };
    let columns: Vec<String> = columns
        .iter()
        .filter_map(|c| c.as_str().map(String::from))
        .collect();
    let series = latency_tools::model_output::csv_series(&read(TRAJECTORIES_CSV)?, &columns)
        .map_err(|e| incomplete(e.to_string()))?;
    let charts = latency_tools::model_output::series_charts(M::NAME, series)?;
    // The page is named as the scenario text was: its file, or the embedded default.
    let name = summary["scenario_file"]
        .as_str()
        .map_or_else(M::default_source, String::from);
    let mut page = crate::cmd::run_model::fallback_files::<M>(&name, &charts).report;
    if let Some(run) = latency_tools::model_run::run_section_of(&summary) {
        page = latency_tools::model_run::append_report(&page, &run);
    }
    let path = dir.join(REPORT_HTML);
    latency_tools::files::write_atomic(&path, page.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}
