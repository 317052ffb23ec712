//! `phalanx report`.

use std::path::PathBuf;

use anyhow::Context as _;

#[derive(clap::Args, Debug, Default)]
pub struct Args {
    /// Directory of an earlier run or simulation (holding summary.json, trajectories.csv,
    /// packets.csv, reference.csv and histograms.hlog).
    pub dir: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !args.dir.is_dir() {
        return Err(
            crate::exit::BadInput(format!("{} is not a directory", args.dir.display())).into(),
        );
    }
    let path = latency_tools::rebuild_report(&args.dir)
        .with_context(|| format!("rebuilding the report of {}", args.dir.display()))?;
    println!("{}", path.display());
    Ok(())
}
