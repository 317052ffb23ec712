//! The file each agent process leaves for the launcher: its records and counters.

use std::path::Path;

use agents::run_records::AgentInfo;
use anyhow::Context;

/// Totals of one incoming edge, from the agent's inbox.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EdgeTotals {
    pub from: u32,
    pub received: u64,
    pub delivered: u64,
    pub dropped: u64,
    pub forced: u64,
    pub lost: u64,
    pub rejected: u64,
    /// Came after their logical instant had passed a sample of this agent (a host stall).
    pub late: u64,
}

/// A packet that came after the sample it was due at (a host stall), as `summary.json`
/// lists the first ones ([`channels::inbox::LatePacket`] in this agent's sample indices).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LateUse {
    /// The sender.
    pub from: u32,
    /// The sender's sample index (its stamp).
    pub sender_sample: u64,
    /// This agent's first sample at or after the packet's logical instant: where
    /// `simulate` uses it.
    pub due_sample: u64,
    /// The sample the run used it at instead.
    pub used_sample: u64,
}

/// What one agent process leaves at a clean exit besides its record logs.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct AgentFile {
    pub info: AgentInfo,
    pub edges: Vec<EdgeTotals>,
    pub skipped_releases: u64,
    pub stopped_by_overrun: bool,
    /// Samples this incarnation ran.
    pub samples_taken: u64,
    /// Thread CPU time of the whole loop (executor work plus control code), ns.
    pub loop_cpu_ns: u64,
    /// Time of the warm-ups before releases (`--warm-us`): from each early wake to its
    /// release, summed, ns (0 without).
    pub warm_ns: u64,
    /// CPU time of the whole process over the loop (every thread), ns.
    pub process_cpu_ns: u64,
    /// Resident memory when the loop started and when it ended, kB.
    pub rss_start_kb: u64,
    pub rss_end_kb: u64,
    /// Records that did not fit their logs (0 in a healthy run).
    pub records_lost: u64,
    /// The first packets that came late ([`EdgeTotals::late`] counts them all).
    pub late_packets: Vec<LateUse>,
    pub warnings: Vec<String>,
    /// The agent stopped because its launcher died (None: it did not).
    pub launcher_gone: Option<crate::launcher_watch::LauncherGone>,
}

/// Writes atomically (temp file, then rename), so a crash never leaves half a file, and a
/// failed write no temporary file.
pub fn write_agent_file(path: &Path, file: &AgentFile) -> anyhow::Result<()> {
    let bytes = postcard::to_stdvec(file).context("encoding the agent records")?;
    Ok(latency_tools::files::write_atomic(path, &bytes)?)
}

pub fn read_agent_file(path: &Path) -> anyhow::Result<AgentFile> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    postcard::from_bytes(&bytes).with_context(|| format!("decoding {}", path.display()))
}

/// The paths of an agent incarnation's files.
pub fn log_paths(out: &std::path::Path) -> [std::path::PathBuf; 4] {
    ["samples", "packets", "ages", "info"].map(|ext| {
        let mut p = out.as_os_str().to_owned();
        p.push(".");
        p.push(ext);
        std::path::PathBuf::from(p)
    })
}
