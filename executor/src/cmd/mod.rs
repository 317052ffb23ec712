//! One module per subcommand.

pub mod analyze;
pub mod bench;
#[cfg(feature = "zenoh")]
pub mod bridge;
pub mod clean;
pub mod experiments;
pub mod report;
pub mod run;
pub mod schedule;
pub mod simulate;
pub mod simulate_consensus;
