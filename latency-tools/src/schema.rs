//! `schema_version` of every JSON file the tools write: one constant per file kind,
//! raised when a field of that kind changes meaning (adding a field does not raise it).
//! `docs/guide.md` lists them.

/// `summary.json` of a seed-001 run or simulation ([`crate::RunSummary`]), with what the
/// launcher adds to it (`faults`, `trace`, completion).
pub const RUN_SUMMARY: u32 = 1;
/// `summary.json` of a seed-000 simulation.
pub const CONSENSUS_SUMMARY: u32 = agents::laplacian::summary::SCHEMA_VERSION;
/// The run part of a `summary.json` of any model other than seed 001 on processes
/// (`run_schema_version`, [`crate::run_section::RunSection`]), beside the model's own part.
pub const MODEL_RUN: u32 = 1;
/// `faults.json` of a run.
pub const FAULTS: u32 = 1;
/// The `otherData.phalanx_trace` metadata of `trace.json`.
pub const TRACE: u32 = 1;
/// `bench fault`'s `fault.json` and `--json`.
pub const BENCH_FAULT: u32 = 1;
/// `bench scale --json`.
pub const BENCH_SCALE: u32 = 1;
/// `bench soak --json`.
pub const BENCH_SOAK: u32 = 1;
/// `bench ipc --json`.
pub const BENCH_IPC: u32 = 1;
/// `bench wakeup --json` (and `--baseline`).
pub const BENCH_WAKEUP: u32 = 1;
/// `schedule --json`.
pub const SCHEDULE: u32 = 1;
/// The counters a bridge writes with `--stats`.
pub const BRIDGE_STATS: u32 = 1;
