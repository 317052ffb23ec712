//! Output directories: refused early when they cannot hold a run's files, and owned by
//! one run at a time.
//!
//! `phalanx run` (and `phalanx simulate`, which writes the same files) claims its
//! directory with an exclusive `flock` on `DIR/.phalanx-run`, held until the launcher ends
//! (the kernel drops it when the launcher dies, however it dies) and holding the owning
//! run's id. A second run into the directory of a live run is
//! refused, naming it; so is a directory whose previous run left agents that still run
//! (their launcher was killed). Otherwise the previous run's files are removed first, so
//! that none of them is mixed into the new run's report.

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::exit::BadInput;

/// The lock file of the run that owns a directory.
pub const LOCK_FILE: &str = ".phalanx-run";

/// What a run writes into its directory (besides `hgrm/` and `agents/`), removed before
/// another run reuses the directory.
const RUN_FILES: [&str; 10] = [
    "summary.json",
    "report.html",
    "faults.json",
    "trajectories.csv",
    "packets.csv",
    "events.csv",
    "metrics.csv",
    "reference.csv",
    "histograms.hlog",
    "scenario.toml",
];
const RUN_DIRS: [&str; 2] = ["agents", "hgrm"];

fn bad(dir: &Path, why: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(BadInput(format!("--out {}: {why}", dir.display())))
}

/// Kernel file systems, where no output can go.
const KERNEL_DIRS: [&str; 3] = ["/proc", "/sys", "/dev"];

/// The nearest existing ancestor of `dir` (itself if it exists), resolved.
fn existing_ancestor(dir: &Path) -> Option<PathBuf> {
    let abs = std::path::absolute(dir).ok()?;
    abs.ancestors().find_map(|a| a.canonicalize().ok())
}

/// Creates `dir` for a command's outputs, or says why it cannot be one (bad input, exit 2):
/// a file, a kernel file system, a directory that cannot be created or written.
pub fn create(dir: &Path) -> anyhow::Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(bad(dir, "is a file, not a directory: give a directory"));
    }
    if let Some(base) = existing_ancestor(dir)
        && let Some(k) = KERNEL_DIRS.iter().find(|k| base.starts_with(k))
    {
        return Err(bad(
            dir,
            format!("is under {k}, a kernel file system: give a directory on disk"),
        ));
    }
    std::fs::create_dir_all(dir).map_err(|e| {
        bad(
            dir,
            format!("cannot create the output directory ({e}): give a directory you can write"),
        )
    })?;
    let probe = dir.join(format!(".phalanx-probe-{}", std::process::id()));
    File::create(&probe).map_err(|e| {
        bad(
            dir,
            format!("cannot write into the output directory ({e}): give a directory you can write"),
        )
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// A run's hold on its output directory: released when dropped or when the process dies.
#[derive(Debug)]
pub struct Claim {
    lock: File,
    dir: PathBuf,
    /// The claim created the directory.
    created: bool,
}

impl Claim {
    /// Gives the directory up before the run wrote anything of its own (its start-up was
    /// stopped or refused): removes what the start-up wrote there (the run's files, as
    /// for a reused directory), leaves the lock naming no run, and removes a directory the
    /// claim created once it holds nothing else. Best effort: a file that cannot be
    /// removed stays, and names no live run.
    pub fn abandon(&mut self) {
        let _ = remove_previous_run(&self.dir);
        let _ = self.lock.set_len(0);
        if self.created {
            let _ = std::fs::remove_file(self.dir.join(LOCK_FILE));
            let _ = std::fs::remove_dir(&self.dir);
        }
    }
}

/// Claims `dir` for run `run_id` (None: a simulation): creates it, refuses it while
/// another run or simulation is live in it, and removes the files a finished one left there.
pub fn claim(dir: &Path, run_id: Option<&str>) -> anyhow::Result<Claim> {
    let created = !dir.exists();
    create(dir)?;
    let path = dir.join(LOCK_FILE);
    let mut lock = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    let mut previous = String::new();
    // SAFETY: flock on a file we just opened; non-blocking.
    if unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let _ = lock.read_to_string(&mut previous);
        return Err(bad(
            dir,
            format!(
                "{} is still writing into this directory: wait for it to end, stop it (`phalanx clean --kill`), or give another --out",
                owner(&previous)
            ),
        ));
    }
    lock.read_to_string(&mut previous)
        .with_context(|| format!("reading {}", path.display()))?;
    refuse_orphans(dir, &previous)?;
    remove_previous_run(dir)?;
    lock.set_len(0)
        .and_then(|()| lock.rewind())
        .and_then(|()| {
            writeln!(
                lock,
                "{} {}",
                run_id.unwrap_or(SIMULATION),
                std::process::id()
            )
        })
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(Claim {
        lock,
        dir: dir.to_path_buf(),
        created,
    })
}

/// What a lock file names instead of a run id while a simulation holds the directory.
const SIMULATION: &str = "-";

/// "run r12_34 (launcher pid 12)" from a lock file's text.
fn owner(text: &str) -> String {
    let mut f = text.split_whitespace();
    match (f.next(), f.next()) {
        (Some(SIMULATION), Some(pid)) => format!("a simulation (pid {pid})"),
        (Some(run), Some(pid)) => format!("run {run} (launcher pid {pid})"),
        _ => "another run (just starting)".to_string(),
    }
}

/// Refuses `dir` while processes of its previous run still live (agents whose launcher
/// was killed stop within a horizon, but until then they still write here).
fn refuse_orphans(dir: &Path, previous: &str) -> anyhow::Result<()> {
    let Some(run_id) = previous
        .split_whitespace()
        .next()
        .filter(|id| *id != SIMULATION)
    else {
        return Ok(());
    };
    let live = crate::run_dir::live_processes(run_id);
    if live.is_empty() {
        return Ok(());
    }
    let list: Vec<String> = live.iter().map(ToString::to_string).collect();
    Err(bad(
        dir,
        format!(
            "{} still has processes writing here: {}; wait for them to stop, stop them (`phalanx clean --kill`), or give another --out",
            owner(previous),
            list.join(", ")
        ),
    ))
}

/// Removes what an earlier run wrote into `dir` (and nothing else of the user's).
fn remove_previous_run(dir: &Path) -> anyhow::Result<()> {
    let gone = |r: std::io::Result<()>| match r {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    };
    for f in RUN_FILES {
        let p = dir.join(f);
        gone(std::fs::remove_file(&p)).with_context(|| format!("removing {}", p.display()))?;
    }
    for d in RUN_DIRS {
        let p = dir.join(d);
        gone(std::fs::remove_dir_all(&p)).with_context(|| format!("removing {}", p.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("phalanx-out-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_file_and_kernel_file_systems_are_refused_as_bad_input() {
        let d = scratch("file");
        std::fs::write(&d, "x").unwrap();
        for (dir, says) in [
            (d.clone(), "is a file"),
            (PathBuf::from("/proc/phalanx-out"), "under /proc"),
            (PathBuf::from("/sys/kernel/x"), "under /sys"),
        ] {
            let e = create(&dir).unwrap_err();
            assert!(e.downcast_ref::<BadInput>().is_some(), "{e}");
            assert!(e.to_string().contains(says), "{e}");
            assert!(e.to_string().starts_with("--out "), "{e}");
        }
        let _ = std::fs::remove_file(&d);
    }

    #[test]
    fn a_claimed_directory_is_refused_to_a_second_run_and_freed_after() {
        let d = scratch("claim");
        let first = claim(&d, Some("r1_1")).unwrap();
        let e = claim(&d, Some("r2_2")).unwrap_err().to_string();
        assert!(e.contains("run r1_1 (launcher pid"), "{e}");
        drop(first);
        let simulation = claim(&d, None).unwrap();
        let e = claim(&d, Some("r2_2")).unwrap_err().to_string();
        assert!(e.contains("a simulation (pid"), "{e}");
        drop(simulation);
        std::fs::create_dir_all(d.join("agents")).unwrap();
        std::fs::write(d.join("agents/agent-0.0.info"), "old").unwrap();
        std::fs::write(d.join("summary.json"), "{}").unwrap();
        std::fs::write(d.join("notes.txt"), "mine").unwrap();
        let _second = claim(&d, Some("r2_2")).unwrap();
        assert!(
            !d.join("agents").exists(),
            "a finished run's agent files stayed"
        );
        assert!(!d.join("summary.json").exists());
        assert!(d.join("notes.txt").exists(), "a user's file was removed");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_abandoned_claim_leaves_no_run_and_removes_a_directory_it_made() {
        let d = scratch("abandon");
        let mut made = claim(&d, Some("r3_3")).unwrap();
        std::fs::create_dir_all(d.join("agents")).unwrap();
        std::fs::write(d.join("scenario.toml"), "x").unwrap();
        made.abandon();
        drop(made);
        assert!(!d.exists(), "the directory the claim made stayed");
        // A directory of the user's stays, with the user's files, its lock naming no run.
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("notes.txt"), "mine").unwrap();
        let mut theirs = claim(&d, Some("r4_4")).unwrap();
        std::fs::write(d.join("scenario.toml"), "x").unwrap();
        theirs.abandon();
        assert!(d.join("notes.txt").exists() && !d.join("scenario.toml").exists());
        assert_eq!(std::fs::read_to_string(d.join(LOCK_FILE)).unwrap(), "");
        let _ = std::fs::remove_dir_all(&d);
    }
}
