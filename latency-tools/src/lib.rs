//! Latency and cost recording for Phalanx: recorders, summary.json, CSV files, HDR logs,
//! SVG plots and the HTML report.

pub mod consensus;
