//! `phalanx clean`: remove what killed runs left behind, and with `--kill` stop runs that
//! are still alive.

use std::os::unix::fs::MetadataExt;

use crate::exit::BadInput;
use crate::run_dir::{self, Cleanup, LiveRun};

/// Remove the shared memory and iceoryx2 files of your earlier runs none of whose
/// processes is alive (a run killed with SIGKILL cannot clean up after itself). A run with
/// a live process (launcher, agent or bridge) is left alone and listed. Runs live in your
/// private runs root, /tmp/phx-<uid>/ (0700, refused if anyone else could change it).
#[derive(clap::Args, Debug, Default)]
pub struct Args {
    /// Also stop the runs still alive: SIGTERM to each of their processes (a launcher then
    /// stops its agents and writes its report), SIGKILL after 5 s; a process is signalled
    /// only if its start time, uid and executable still match what was recorded when it
    /// started and it is yours, so a reused pid or another user's process never is. Then
    /// remove their files. Exits 1 if a process or named run could not be stopped.
    #[arg(long)]
    pub kill: bool,
    /// Only these runs (ids as in /tmp/phx-<uid>/, e.g. r1234_567890) [default: every run].
    pub runs: Vec<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    for id in &args.runs {
        channels::Domain::new(id)
            .map_err(|e| BadInput(format!("{} clean {id}: {e}", crate::installed::program())))?;
    }
    let mut cleanup = run_dir::clean_stale_runs()?;
    let mut not_stopped = 0;
    if args.kill {
        let chosen = cleanup
            .live
            .iter()
            .filter(|l| args.runs.is_empty() || args.runs.contains(&l.run_id));
        for live in chosen {
            not_stopped += stop(live);
        }
        for id in args
            .runs
            .iter()
            .filter(|id| !cleanup.live.iter().any(|l| &l.run_id == *id))
        {
            match others_run(id) {
                Some(why) => {
                    not_stopped += 1;
                    outln!("run {id}: not signalled: {why}");
                }
                None => outln!("run {id}: no live process of it found, nothing to stop"),
            }
        }
        let after = run_dir::clean_stale_runs()?;
        cleanup.removed.extend(after.removed);
        cleanup.live = after.live;
    }
    say(&cleanup)?;
    if not_stopped > 0 {
        anyhow::bail!(
            "{not_stopped} process(es) or run(s) were not stopped (the `not signalled` lines above say why)"
        );
    }
    Ok(())
}

/// Stops one live run and says what it did; returns how many processes it left alone.
fn stop(live: &LiveRun) -> usize {
    let mut left = 0;
    for said in run_dir::stop_run(live) {
        match said {
            Ok(done) => outln!("run {}: {done}", live.run_id),
            Err(why) => {
                left += 1;
                outln!("run {}: {why}", live.run_id);
            }
        }
    }
    left
}

/// Why a run that is not in the caller's runs root is not the caller's to stop: its
/// shared memory belongs to another uid (another user's run directory is in their own
/// private runs root, out of sight). None: no trace of another user's run of that id.
fn others_run(run_id: &str) -> Option<String> {
    // SAFETY: geteuid has no preconditions and cannot fail.
    let me = unsafe { libc::geteuid() };
    let prefix = channels::domain::prefix_for(run_id);
    let (path, uid) = channels::domain::shm_files_with_prefix(&prefix)
        .into_iter()
        .filter_map(|p| Some((p.clone(), std::fs::metadata(&p).ok()?.uid())))
        .find(|(_, uid)| *uid != me)?;
    Some(format!(
        "not yours (EPERM): it is uid {uid}'s run ({} is theirs) and you are uid {me}; only uid {uid} can stop it, with `{prog} clean --kill {run_id}`",
        path.display(),
        prog = crate::installed::program()
    ))
}

fn say(cleanup: &Cleanup) -> anyhow::Result<()> {
    if cleanup.removed.is_empty() {
        outln!(
            "nothing to clean: no run left files in {} without a live process",
            channels::domain::runs_root()?.display()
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
            "left {} alone (`{prog} clean --kill {}` stops it)",
            live.describe(),
            live.run_id,
            prog = crate::installed::program()
        );
    }
    Ok(())
}
