//! `phalanx report DIR` of a seed-000 simulation or run on processes: the consensus
//! report drawn again from `summary.json` and `trajectories.csv`, and for a run on
//! processes its timing table again.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use latency_tools::ReportError;
use latency_tools::consensus::ConsensusOutputError;

use crate::exit::BadInput;

/// Draws `report.html` of the seed-000 directory `dir` again; returns its path.
pub(crate) fn redraw(dir: &Path) -> anyhow::Result<PathBuf> {
    let path = latency_tools::consensus::redraw_report(dir).map_err(|e| match e {
        ConsensusOutputError::File(ReportError::Read { .. } | ReportError::Parse { .. }) => {
            anyhow::Error::new(BadInput(format!(
                "{} is not a complete double-integrator simulation: {e}",
                dir.display()
            )))
        }
        other => {
            anyhow::Error::new(other).context(format!("rebuilding the report of {}", dir.display()))
        }
    })?;
    append_run_section(dir, &path)?;
    Ok(path)
}

/// The plots every model's run has and the run's timing table again, from `summary.json`,
/// `packets.csv` and `histograms.hlog`.
fn append_run_section(dir: &std::path::Path, report: &std::path::Path) -> anyhow::Result<()> {
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join(latency_tools::files::SUMMARY_JSON))
            .context("reading summary.json")?,
    )
    .context("parsing summary.json")?;
    let Some(run) = latency_tools::run_section::run_section_of(&summary) else {
        return Ok(());
    };
    let page =
        std::fs::read_to_string(report).with_context(|| format!("reading {}", report.display()))?;
    let scenario = summary["scenario"].as_str().unwrap_or("");
    let figures = latency_tools::run_section::timing_figures_of(dir, scenario, &run)
        .with_context(|| format!("drawing the timing plots of {}", dir.display()))?;
    latency_tools::files::write_atomic(
        report,
        latency_tools::run_section::append_report(&page, &run, &figures).as_bytes(),
    )
    .with_context(|| format!("writing {}", report.display()))
}
