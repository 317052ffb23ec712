//! `phalanx simulate`: a scenario in deterministic virtual time, with the same files a real
//! run writes.

use std::path::PathBuf;

use crate::scenario_file;

/// Simulate a scenario in virtual time: no processes, no shared memory, same control code.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML); the embedded default if omitted.
    pub scenario: Option<PathBuf>,
    /// Output directory [default: out/<scenario name>-sim]. A finished simulation's files
    /// there are replaced; a run's results, or a dead run's records, are refused (exit 2)
    /// unless --overwrite.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace whatever results --out holds (a run's, a dead run's records), not only an
    /// earlier simulation's; a live run's directory is still refused.
    #[arg(long)]
    pub overwrite: bool,
    #[command(flatten)]
    pub overrides: OverrideArgs,
    /// Print summary.json instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Run even when the pre-flight checks fail (condition (26), heading limit).
    #[arg(long)]
    pub force: bool,
    /// Write every Nth sample of each agent to trajectories.csv (samples k = 0, N, 2N, ...);
    /// the summary and the other files still use every sample.
    #[arg(long, value_name = "N", default_value_t = 1,
          value_parser = clap::value_parser!(u64).range(1..=MAX_DECIMATE))]
    pub decimate: u64,
    /// Double-integrator only: integrate the whole network continuously (RK4, the reference)
    /// instead of sampling each agent through the one loop.
    #[arg(long)]
    pub continuous: bool,
}

/// The largest `--decimate`.
const MAX_DECIMATE: u64 = 1_000_000;

pub use crate::request::{HorizonArg, OverrideArgs};

pub fn run(args: Args) -> anyhow::Result<()> {
    let st = scenario_file::read(args.scenario.as_deref())?;
    crate::registry::for_scenario(&st)?.simulate(&st, &args)
}

impl Args {
    /// Claims `dir` for this simulation ([`crate::out_dir::claim`]), held until the claim
    /// is dropped.
    pub(crate) fn claim(&self, dir: &std::path::Path) -> anyhow::Result<crate::out_dir::Claim> {
        crate::out_dir::claim(
            dir,
            crate::out_dir::Owner::Simulation,
            crate::out_dir::Replace::from_overwrite(self.overwrite),
        )
    }
}

/// The file stem of a scenario path, the name of its output directory.
pub(crate) fn stem(name: &str) -> String {
    std::path::Path::new(name)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("scenario")
        .to_string()
}
