//! `schema_version` of every JSON file the tools write: one constant per file kind,
//! raised when a field of that kind changes meaning (adding a field does not raise it).
//! `docs/guide.md` lists them.

/// `summary.json` of a seed-001 run or simulation ([`crate::RunSummary`]), with what the
/// launcher adds to it (`faults`, `trace`, completion).
/// 2: `cpu_per_sample` and the executor's CPU are awake time on the monotonic clock,
/// checked against the thread CPU clock (`agents[].cpu_check`).
pub const RUN_SUMMARY: u32 = 2;
/// `summary.json` of a seed-000 simulation.
pub const CONSENSUS_SUMMARY: u32 = agents::laplacian::summary::SCHEMA_VERSION;
/// The run part of a `summary.json` of any model other than seed 001 on processes
/// (`run_schema_version`, [`crate::run_section::RunSection`]), beside the model's own part.
/// 2: as [`RUN_SUMMARY`] 2.
pub const MODEL_RUN: u32 = 2;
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
