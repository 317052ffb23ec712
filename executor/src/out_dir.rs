//! Output directories: refused early when they cannot hold a run's files, and owned by
//! one run at a time.
//!
//! `phalanx run` (and `phalanx simulate`, which writes the same files) claims its
//! directory with an exclusive `flock` on `DIR/.phalanx-run`, held until the launcher ends
//! (the kernel drops it when the launcher dies, however it dies) and holding the owning
//! command and run id. A second run into the directory of a live run is
//! refused, naming it; so is a directory whose previous run left agents that still run
//! (their launcher was killed). No result is replaced without a word: a directory that
//! holds a dead run's records not yet reported (its launcher died before it wrote the
//! summary), or the results of the other command (a run's, for `simulate`, and the other
//! way round), is refused unless `--overwrite`. Otherwise (the same command's finished
//! results) the previous files are removed first, so that none of them is mixed into the
//! new report.

use std::fs::File;
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::exit::BadInput;

/// The lock file of the run that owns a directory.
pub const LOCK_FILE: &str = ".phalanx-run";

/// What a run writes into its directory (besides `hgrm/` and `agents/`), removed before
/// another run reuses the directory.
const RUN_FILES: [&str; 11] = [
    "summary.json",
    "trace.json",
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
/// Under them, the one made for files: a tmpfs (outputs in memory, `phalanx sweep`'s
/// runs that are read once and removed).
const SHARED_MEMORY_DIR: &str = "/dev/shm";

/// The nearest existing ancestor of `dir` (itself if it exists), resolved.
fn existing_ancestor(dir: &Path) -> Option<PathBuf> {
    let abs = std::path::absolute(dir).ok()?;
    abs.ancestors().find_map(|a| a.canonicalize().ok())
}

/// Creates `dir` for a command's outputs, or says why it cannot be one (bad input, exit 2):
/// a file, a kernel file system, a directory that cannot be created or written.
pub fn create(dir: &Path) -> anyhow::Result<()> {
    check_usable(dir)?;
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

/// Says why `dir` cannot be an output directory without creating anything: a file, or
/// under a kernel file system.
pub fn check_usable(dir: &Path) -> anyhow::Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(bad(dir, "is a file, not a directory: give a directory"));
    }
    if let Some(base) = existing_ancestor(dir)
        && !base.starts_with(SHARED_MEMORY_DIR)
        && let Some(k) = KERNEL_DIRS.iter().find(|k| base.starts_with(k))
    {
        return Err(bad(
            dir,
            format!("is under {k}, a kernel file system: give a directory on disk"),
        ));
    }
    Ok(())
}

/// The bytes free for an unprivileged writer on the file system `dir` is (or would be
/// created) on; None if it cannot be told.
pub fn free_bytes(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let base = existing_ancestor(dir)?;
    let path = std::ffi::CString::new(base.as_os_str().as_bytes()).ok()?;
    // SAFETY: statvfs fills the zeroed struct for a NUL-terminated path; checked.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    (unsafe { libc::statvfs(path.as_ptr(), &mut st) } == 0)
        .then(|| st.f_bavail as u64 * st.f_frsize as u64)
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

/// Who claims a directory: a run (its id) or a simulation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Owner<'a> {
    Run(&'a str),
    Simulation,
}

impl Owner<'_> {
    /// The command, as the lock file and the messages name it.
    fn command(&self) -> &'static str {
        match self {
            Owner::Run(_) => "run",
            Owner::Simulation => "simulate",
        }
    }
}

/// Whether an earlier command's results may be replaced without `--overwrite`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Replace {
    /// Only the same command's finished results (`run` after `run`).
    SameCommand,
    /// Anything but a live run (`--overwrite`).
    Anything,
}

impl Replace {
    pub fn from_overwrite(overwrite: bool) -> Replace {
        if overwrite {
            Replace::Anything
        } else {
            Replace::SameCommand
        }
    }
}

/// Claims `dir` for `owner`: creates it, refuses it while another run or simulation is
/// live in it, refuses (unless `replace` is [`Replace::Anything`]) a dead run's records not
/// yet reported and another command's results, and removes the files a finished one left
/// there.
pub fn claim(dir: &Path, owner: Owner<'_>, replace: Replace) -> anyhow::Result<Claim> {
    let created = !dir.exists();
    create(dir)?;
    let path = dir.join(LOCK_FILE);
    let mut lock = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        // Others must not read it: a reader can hold a shared lock and block every run here.
        .mode(0o600)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    // One an older phalanx made 0644 is narrowed too.
    lock.set_permissions(std::fs::Permissions::from_mode(0o600))
        .with_context(|| format!("making {} private (0600)", path.display()))?;
    let mut text = String::new();
    // SAFETY: flock on a file we just opened; non-blocking.
    if unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let _ = lock.read_to_string(&mut text);
        let previous = Previous::parse(&text);
        return Err(bad(
            dir,
            format!(
                "{} is still writing into this directory: wait for it to end, {}or give another --out",
                previous.describe(),
                previous.stop_hint()
            ),
        ));
    }
    lock.read_to_string(&mut text)
        .with_context(|| format!("reading {}", path.display()))?;
    let previous = Previous::parse(&text);
    refuse_orphans(dir, &previous)?;
    if replace == Replace::SameCommand
        && let Some(what) = kept_results(dir, &previous, owner)
    {
        return Err(bad(
            dir,
            format!("holds {what}; give another --out, or --overwrite to replace them",),
        ));
    }
    remove_previous_run(dir)?;
    let id = match owner {
        Owner::Run(id) => id,
        Owner::Simulation => NO_RUN,
    };
    lock.set_len(0)
        .and_then(|()| lock.rewind())
        .and_then(|()| writeln!(lock, "{} {id} {}", owner.command(), std::process::id()))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(Claim {
        lock,
        dir: dir.to_path_buf(),
        created,
    })
}

/// What a lock file names instead of a run id for a simulation.
const NO_RUN: &str = "-";

/// The previous owner of a directory, from its lock file: `<command> <run id or -> <pid>`
/// (an older phalanx wrote `<run id or -> <pid>`).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
struct Previous {
    /// `run` or `simulate` (None: no lock file, or an empty one).
    command: Option<String>,
    run_id: Option<String>,
    pid: Option<String>,
}

impl Previous {
    fn parse(text: &str) -> Previous {
        let f: Vec<&str> = text.split_whitespace().collect();
        let (command, id, pid) = match f[..] {
            [command, id, pid, ..] => (command.to_string(), id, pid),
            [id, pid] if id == NO_RUN => ("simulate".to_string(), id, pid),
            [id, pid] => ("run".to_string(), id, pid),
            _ => return Previous::default(),
        };
        Previous {
            command: Some(command),
            run_id: (id != NO_RUN).then(|| id.to_string()),
            pid: Some(pid.to_string()),
        }
    }

    /// "run r12_34 (launcher pid 12)", "a simulation (pid 12)".
    fn describe(&self) -> String {
        match (&self.run_id, &self.pid) {
            (Some(run), Some(pid)) => format!("run {run} (launcher pid {pid})"),
            (None, Some(pid)) => format!("a simulation (pid {pid})"),
            _ => "another run (just starting)".to_string(),
        }
    }

    /// How to stop it, naming it: a bare `phalanx clean --kill` would stop every live run
    /// of the user.
    fn stop_hint(&self) -> String {
        match (&self.run_id, &self.pid) {
            (Some(run), Some(_)) => format!(
                "stop it (`{} clean --kill {run}`), ",
                crate::installed::program()
            ),
            (None, Some(pid)) => format!("stop it (`kill {pid}`), "),
            _ => String::new(),
        }
    }
}

/// What of an earlier command `dir` holds that `owner` must not replace without a word:
/// a dead run's records not yet reported, or another command's results.
fn kept_results(dir: &Path, previous: &Previous, owner: Owner<'_>) -> Option<String> {
    let run = previous.run_id.as_deref().unwrap_or("of unknown id");
    if is_dead_run(dir) {
        return Some(format!(
            "the records of run {run}, whose launcher died before it wrote the summary (in {}): `{prog} report {}` rebuilds its files from them",
            dir.join("agents").display(),
            dir.display(),
            prog = crate::installed::program()
        ));
    }
    let present: Vec<&str> = RUN_FILES
        .iter()
        .chain(&RUN_DIRS)
        .copied()
        .filter(|f| dir.join(f).exists())
        .collect();
    if present.is_empty() {
        return None;
    }
    // A directory with results and no lock file: a run's if it has the agents' records.
    let command = previous.command.clone().unwrap_or_else(|| {
        if dir.join("agents").exists() {
            "run"
        } else {
            "simulate"
        }
        .to_string()
    });
    (command != owner.command()).then(|| {
        format!(
            "the results of `{prog} {command}` ({}), and this is `{prog} {}`",
            present.join(", "),
            owner.command(),
            prog = crate::installed::program()
        )
    })
}

/// Refuses `dir` while processes of its previous run still live (agents whose launcher
/// was killed stop within a horizon, but until then they still write here).
fn refuse_orphans(dir: &Path, previous: &Previous) -> anyhow::Result<()> {
    let Some(run_id) = &previous.run_id else {
        return Ok(());
    };
    let live = crate::run_dir::live_processes(run_id)?;
    if live.is_empty() {
        return Ok(());
    }
    let list: Vec<String> = live.iter().map(ToString::to_string).collect();
    Err(bad(
        dir,
        format!(
            "{} still has processes writing here: {}; wait for them to stop, stop them (`{prog} clean --kill {run_id}`), or give another --out",
            previous.describe(),
            list.join(", "),
            prog = crate::installed::program()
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
            (PathBuf::from("/dev/phalanx-out"), "under /dev"),
        ] {
            let e = create(&dir).unwrap_err();
            assert!(e.downcast_ref::<BadInput>().is_some(), "{e}");
            assert!(e.to_string().contains(says), "{e}");
            assert!(e.to_string().starts_with("--out "), "{e}");
        }
        let _ = std::fs::remove_file(&d);
        // /dev/shm is a tmpfs for files: outputs in memory.
        if Path::new(SHARED_MEMORY_DIR).is_dir() {
            let shm =
                Path::new(SHARED_MEMORY_DIR).join(format!("phalanx-out-{}", std::process::id()));
            create(&shm).unwrap();
            std::fs::remove_dir(&shm).unwrap();
        }
    }

    const SAME: Replace = Replace::SameCommand;

    #[test]
    fn a_claimed_directory_is_refused_to_a_second_run_and_freed_after() {
        let d = scratch("claim");
        let first = claim(&d, Owner::Run("r1_1"), SAME).unwrap();
        let e = claim(&d, Owner::Run("r2_2"), SAME).unwrap_err().to_string();
        assert!(e.contains("run r1_1 (launcher pid"), "{e}");
        drop(first);
        let simulation = claim(&d, Owner::Simulation, Replace::Anything).unwrap();
        let e = claim(&d, Owner::Run("r2_2"), SAME).unwrap_err().to_string();
        assert!(e.contains("a simulation (pid"), "{e}");
        drop(simulation);
        let _run = claim(&d, Owner::Run("r1_1"), Replace::Anything).unwrap();
        drop(_run);
        std::fs::create_dir_all(d.join("agents")).unwrap();
        std::fs::write(d.join("agents/agent-0.0.info"), "old").unwrap();
        std::fs::write(d.join("summary.json"), "{}").unwrap();
        std::fs::write(d.join("notes.txt"), "mine").unwrap();
        let _second = claim(&d, Owner::Run("r2_2"), SAME).unwrap();
        assert!(
            !d.join("agents").exists(),
            "a finished run's agent files stayed"
        );
        assert!(!d.join("summary.json").exists());
        assert!(d.join("notes.txt").exists(), "a user's file was removed");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_dead_runs_records_and_another_commands_results_are_kept_unless_overwrite() {
        let d = scratch("kept");
        // A run whose launcher died: its agents' records, no summary.
        drop(claim(&d, Owner::Run("r1_1"), SAME).unwrap());
        std::fs::create_dir_all(d.join("agents")).unwrap();
        std::fs::write(d.join("agents/launch.args"), "--plant-clock\nwall").unwrap();
        for owner in [Owner::Run("r2_2"), Owner::Simulation] {
            let e = claim(&d, owner, SAME).unwrap_err();
            assert!(e.downcast_ref::<BadInput>().is_some(), "{e}");
            let e = e.to_string();
            assert!(
                e.contains("the records of run r1_1") && e.contains("phalanx report"),
                "{e}"
            );
            assert!(e.contains("--overwrite"), "{e}");
        }
        assert!(
            d.join("agents/launch.args").exists(),
            "a refusal removed the records"
        );
        // Reported (its summary rebuilt): the same command replaces it.
        std::fs::write(d.join("summary.json"), "{}").unwrap();
        let e = claim(&d, Owner::Simulation, SAME).unwrap_err().to_string();
        assert!(e.contains("the results of `phalanx run`"), "{e}");
        assert!(e.contains("this is `phalanx simulate`"), "{e}");
        drop(claim(&d, Owner::Run("r2_2"), SAME).unwrap());
        assert!(!d.join("summary.json").exists());
        // A simulation's results, and the other way round; --overwrite replaces them.
        drop(claim(&d, Owner::Simulation, Replace::Anything).unwrap());
        std::fs::write(d.join("summary.json"), "{}").unwrap();
        let e = claim(&d, Owner::Run("r3_3"), SAME).unwrap_err().to_string();
        assert!(
            e.contains("the results of `phalanx simulate` (summary.json)"),
            "{e}"
        );
        drop(claim(&d, Owner::Simulation, SAME).unwrap());
        std::fs::write(d.join("summary.json"), "{}").unwrap();
        drop(claim(&d, Owner::Run("r3_3"), Replace::Anything).unwrap());
        assert!(!d.join("summary.json").exists());
        // A lock file of an older phalanx (`<run id> <pid>`) still names its command.
        std::fs::write(d.join(LOCK_FILE), "r9_9 12\n").unwrap();
        std::fs::write(d.join("summary.json"), "{}").unwrap();
        let e = claim(&d, Owner::Simulation, SAME).unwrap_err().to_string();
        assert!(e.contains("the results of `phalanx run`"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_abandoned_claim_leaves_no_run_and_removes_a_directory_it_made() {
        let d = scratch("abandon");
        let mut made = claim(&d, Owner::Run("r3_3"), SAME).unwrap();
        std::fs::create_dir_all(d.join("agents")).unwrap();
        std::fs::write(d.join("scenario.toml"), "x").unwrap();
        made.abandon();
        drop(made);
        assert!(!d.exists(), "the directory the claim made stayed");
        // A directory of the user's stays, with the user's files, its lock naming no run.
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("notes.txt"), "mine").unwrap();
        let mut theirs = claim(&d, Owner::Run("r4_4"), SAME).unwrap();
        std::fs::write(d.join("scenario.toml"), "x").unwrap();
        theirs.abandon();
        assert!(d.join("notes.txt").exists() && !d.join("scenario.toml").exists());
        assert_eq!(std::fs::read_to_string(d.join(LOCK_FILE)).unwrap(), "");
        let _ = std::fs::remove_dir_all(&d);
    }
}

/// The file under a run's `agents/` that says how its agents were launched (what a
/// rebuild of a dead run reads).
pub(crate) const LAUNCH_ARGS: &str = "launch.args";

/// Whether `dir` holds a run whose launcher died: agents' logs but no summary.
pub fn is_dead_run(dir: &Path) -> bool {
    !dir.join(latency_tools::files::SUMMARY_JSON).exists()
        && dir.join("agents").join(LAUNCH_ARGS).exists()
}
