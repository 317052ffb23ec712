//! Latency and cost recording for Phalanx: recorders, summary.json, CSV files, HDR logs,
//! SVG plots and the HTML report.
//!
//! Inside an agent process, [`AgentRecorder`] records release lateness, compute time,
//! packet ages, transport latency and counters without allocating. After a run or a
//! simulation, [`write_run`] turns its [`agents::run_records::RunRecords`] and a [`RunMeta`]
//! into the files of the run directory, and [`redraw_report`] redraws `report.html`
//! from those files alone (`phalanx report DIR`).
//!
//! Files of a run directory:
//! - `summary.json` ([`RunSummary`]): the run, condition (26), the heading limit, per
//!   agent the error statistics, counts, CPU per sample by kind, and p50/p90/p99/p99.9/max
//!   per metric (µs), and the machine.
//! - `metrics.csv`: `agent,metric,count,p50_us,p90_us,p99_us,p999_us,max_us,mean_us,late,too_late,clamped,negative`.
//! - `events.csv`: `t,agent,kind,peer,value_us`, kinds `late`, `too_late`, `deadline_miss`,
//!   `horizon_miss`, `skipped_release`, `packet_late`, `packet_too_late`, `packet_dropped`,
//!   `packet_rejected`, `age_over_bound`, `negative_age`.
//! - `trajectories.csv`: `t,agent,x,y,phi,v,w,e_x,e_y`.
//! - `packets.csv`: `t_send,t_recv,from,to,age,t_sample,t_visible,fate`.
//! - `reference.csv`: `t,x,y`, the reference path.
//! - `histograms.hlog`: HdrHistogram interval log, tags `a<agent>.<metric>`, values in ns.
//! - `hgrm/a<agent>.<metric>.hgrm`: percentile distributions, values in µs.
//! - `report.html`: one self-contained page with inline SVG plots.
//!
//! Every model's run goes through the one stream of a run's records ([`stream`], with
//! [`WriteOptions::timing_only`] for the files every model has); [`record_stream`] and
//! [`record_files`] write a model's default `trajectories.csv` and charts (columns named
//! by the model), [`run_section`] the run part of its summary.

pub mod breakdown;
pub mod compare;
pub mod consensus;
pub mod counts;
pub mod cpu_check;
pub mod files;
pub mod hist;
pub mod hlog;
pub mod meta;
pub mod plot;
pub mod record_files;
pub mod record_stream;
pub mod recorder;
pub mod report;
pub mod run;
pub mod run_section;
pub mod schedule_plot;
pub mod schema;
pub mod stream;
pub mod summary;
pub mod sweep;
pub mod synthetic;
pub mod trace;

use std::path::PathBuf;

pub use hist::{HistogramSet, MetricStats};
pub use meta::{GainNorms, Machine, RunMeta, WakeupBaseline};
pub use recorder::{AgentRecorder, LateClass, LateClasses, LiveSnapshot, Metric};
pub use run::{WriteOptions, redraw_report};
pub use stream::write_run;
pub use summary::RunSummary;

/// One output file that could not be written.
#[derive(Debug)]
pub struct FileFailure {
    pub path: PathBuf,
    pub message: String,
}

/// What went wrong while recording, writing or reading a run's outputs.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("could not write {}: {source}", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("could not read {}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("histogram {tag}: {message}")]
    Histogram { tag: String, message: String },
    #[error("plot {plot}: {message}")]
    Plot { plot: String, message: String },
    /// Some outputs failed; the others were written. Carries the summary all the same.
    #[error("{} output file(s) not written: {}", failures.len(), list(failures))]
    Outputs {
        failures: Vec<FileFailure>,
        summary: Box<RunSummary>,
    },
}

fn list(failures: &[FileFailure]) -> String {
    failures
        .iter()
        .map(|f| format!("{} ({})", f.path.display(), f.message))
        .collect::<Vec<_>>()
        .join("; ")
}
