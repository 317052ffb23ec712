//! `phalanx clean`: remove what killed runs left behind.

use crate::launcher;

/// Remove the shared memory and iceoryx2 files of earlier runs whose launcher is gone
/// (a run killed with SIGKILL cannot clean up after itself). Live runs are left alone.
#[derive(clap::Args, Debug, Default)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    let removed = launcher::clean_stale_runs();
    if removed.is_empty() {
        println!(
            "nothing to clean: no run left files in {} without a live launcher",
            launcher::RUNS_ROOT
        );
    } else {
        println!(
            "removed the files of {} run(s): {}",
            removed.len(),
            removed.join(", ")
        );
    }
    Ok(())
}
