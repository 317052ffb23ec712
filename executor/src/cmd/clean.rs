//! `phalanx clean`: remove what killed runs left behind, and with `--kill` stop runs that
//! are still alive.

use crate::launcher;
use crate::run_dir::{self, Cleanup};

/// Remove the shared memory and iceoryx2 files of earlier runs none of whose processes is
/// alive (a run killed with SIGKILL cannot clean up after itself). A run with a live
/// process (launcher, agent or bridge) is left alone and listed.
#[derive(clap::Args, Debug, Default)]
pub struct Args {
    /// Also stop the runs still alive: SIGTERM to each of their processes (a launcher then
    /// stops its agents and writes its report), SIGKILL after 5 s; each pid's start time is
    /// checked first, so a reused pid is never signalled. Then remove their files.
    #[arg(long)]
    pub kill: bool,
    /// Only these runs (ids as in /tmp/phx, e.g. r1234_567890) [default: every run].
    pub runs: Vec<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cleanup = run_dir::clean_stale_runs();
    if args.kill {
        let chosen = cleanup
            .live
            .iter()
            .filter(|l| args.runs.is_empty() || args.runs.contains(&l.run_id));
        for live in chosen {
            for done in run_dir::stop_run(live) {
                outln!("run {}: {done}", live.run_id);
            }
        }
        for id in args
            .runs
            .iter()
            .filter(|id| !cleanup.live.iter().any(|l| &l.run_id == *id))
        {
            outln!("run {id}: no live process of it found, nothing to stop");
        }
        let after = run_dir::clean_stale_runs();
        cleanup.removed.extend(after.removed);
        cleanup.live = after.live;
    }
    say(&cleanup);
    Ok(())
}

fn say(cleanup: &Cleanup) {
    if cleanup.removed.is_empty() {
        outln!(
            "nothing to clean: no run left files in {} without a live process",
            launcher::RUNS_ROOT
        );
    } else {
        outln!(
            "removed the files of {} run(s): {}",
            cleanup.removed.len(),
            cleanup.removed.join(", ")
        );
    }
    for live in &cleanup.live {
        outln!(
            "left {} alone (`phalanx clean --kill` stops it)",
            live.describe()
        );
    }
}
