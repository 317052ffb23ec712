//! Which processes a live run has, so that nothing removes or mixes a run that still runs.
//!
//! The launcher records itself and every process it starts (agents, the bridge) in
//! `/tmp/phx/<run>/processes`, one line `role pid start_ticks`, where `start_ticks` is
//! field 22 of `/proc/<pid>/stat` (the start time in clock ticks since boot). A pid alone
//! can be reused once its process is gone; pid and start time together name one process.
//! Stale-run cleanup (every `phalanx run`, and `phalanx clean`) removes a run only when
//! none of its processes is alive, and `phalanx clean --kill` signals only processes whose
//! start time still matches, through a pidfd so that the pid cannot change in between.
//!
//! A run whose launcher died has nobody to remove its files but its own processes: each
//! agent and the bridge hold a share ([`DomainShare`], a shared `flock` on the run's
//! directory) from before they create anything of the run, and the last one out removes
//! the run. Its doc goes through every order of launcher death, process start, share,
//! node creation and that removal; the stale-run cleanup takes the same lock.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use channels::Domain;

use crate::launcher::RUNS_ROOT;

/// The file in a run's root directory that lists its processes.
pub const PROCESSES_FILE: &str = "processes";

/// One process of a run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Process {
    /// `launcher`, `agent-<i>.<incarnation>` or `bridge`.
    pub role: String,
    pub pid: u32,
    pub start_ticks: u64,
}

impl std::fmt::Display for Process {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} (pid {})", self.role, self.pid)
    }
}

/// State letter and start time (clock ticks since boot) of `pid`, from /proc.
fn proc_stat(pid: u32) -> Option<(char, u64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name is in parentheses and may hold spaces and parentheses itself.
    let rest = &text[text.rfind(')')? + 1..];
    let mut fields = rest.split_whitespace();
    let state = fields.next()?.chars().next()?;
    // `rest` starts at field 3 (state); the start time is field 22.
    let start = fields.nth(22 - 4)?.parse().ok()?;
    Some((state, start))
}

impl Process {
    /// Process `pid` as it is now (None when it does not exist).
    pub fn of(role: &str, pid: u32) -> Option<Process> {
        proc_stat(pid).map(|(_, start_ticks)| Process {
            role: role.to_string(),
            pid,
            start_ticks,
        })
    }

    /// Whether this very process still runs: the pid exists, has the same start time and
    /// is no zombie (a zombie has ended; it only waits for its parent to reap it).
    pub fn is_alive(&self) -> bool {
        proc_stat(self.pid)
            .is_some_and(|(state, start)| start == self.start_ticks && !matches!(state, 'Z' | 'X'))
    }

    fn parse(line: &str) -> Option<Process> {
        let mut f = line.split_whitespace();
        let role = f.next()?.to_string();
        let pid = f.next()?.parse().ok()?;
        let start_ticks = f.next()?.parse().ok()?;
        Some(Process {
            role,
            pid,
            start_ticks,
        })
    }

    /// Sends `signal` to this process if it is still the same one; false if it is not.
    pub fn signal(&self, signal: i32) -> bool {
        // SAFETY: pidfd_open takes a pid and flags; the result is checked.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, self.pid as libc::pid_t, 0) };
        if fd < 0 {
            return false;
        }
        // Checked after opening the pidfd: if the pid was reused before the open, the
        // start time differs; after the open, the pidfd keeps naming the checked process.
        let same = self.is_alive();
        // SAFETY: a pidfd we just opened; no siginfo; closed once.
        let sent = same
            && unsafe {
                libc::syscall(
                    libc::SYS_pidfd_send_signal,
                    fd as libc::c_int,
                    signal,
                    std::ptr::null::<libc::siginfo_t>(),
                    0,
                )
            } == 0;
        // SAFETY: closing the fd opened above.
        unsafe { libc::close(fd as libc::c_int) };
        sent
    }
}

fn root_of(run_id: &str) -> PathBuf {
    Path::new(RUNS_ROOT).join(run_id)
}

/// Records process `pid` as `role` of run `run_id` (appends one line).
pub fn record(run_id: &str, role: &str, pid: u32) -> std::io::Result<()> {
    let Some(p) = Process::of(role, pid) else {
        return Err(std::io::Error::other(format!(
            "process {pid} ({role}) is already gone"
        )));
    };
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(root_of(run_id).join(PROCESSES_FILE))?;
    // One write of one short line: appends of concurrent writers do not interleave.
    f.write_all(format!("{} {} {}\n", p.role, p.pid, p.start_ticks).as_bytes())
}

/// Every process run `run_id` recorded (None: the run has no process list, so it is not a
/// launcher's, e.g. a test's domain).
pub fn processes(run_id: &str) -> Option<Vec<Process>> {
    let text = std::fs::read_to_string(root_of(run_id).join(PROCESSES_FILE)).ok()?;
    Some(text.lines().filter_map(Process::parse).collect())
}

/// The processes of run `run_id` still alive.
pub fn live_processes(run_id: &str) -> Vec<Process> {
    processes(run_id)
        .unwrap_or_default()
        .into_iter()
        .filter(Process::is_alive)
        .collect()
}

/// A run that still has live processes.
#[derive(Clone, Debug)]
pub struct LiveRun {
    pub run_id: String,
    pub processes: Vec<Process>,
}

impl LiveRun {
    /// Its launcher is gone but some of its processes are not.
    pub fn orphaned(&self) -> bool {
        !self.processes.iter().any(|p| p.role == "launcher")
    }

    pub fn describe(&self) -> String {
        let list: Vec<String> = self.processes.iter().map(ToString::to_string).collect();
        let whose = if self.orphaned() {
            "its launcher is gone, but these still run"
        } else {
            "still running"
        };
        format!("run {} ({whose}: {})", self.run_id, list.join(", "))
    }
}

/// What a stale-run cleanup did.
#[derive(Debug, Default)]
pub struct Cleanup {
    /// Runs whose files were removed.
    pub removed: Vec<String>,
    /// Runs left alone because some of their processes live.
    pub live: Vec<LiveRun>,
}

/// Removes the shared memory and files of every earlier run none of whose processes is
/// alive (a run killed with SIGKILL cannot clean up after itself), and lists the others.
pub fn clean_stale_runs() -> Cleanup {
    let mut cleanup = Cleanup::default();
    for run_id in channels::domain::run_ids() {
        // Only runs a launcher made (others, e.g. tests' domains, are not ours to remove).
        let Some(all) = processes(&run_id) else {
            continue;
        };
        let live: Vec<Process> = all.into_iter().filter(Process::is_alive).collect();
        if !live.is_empty() {
            cleanup.live.push(LiveRun {
                run_id,
                processes: live,
            });
            continue;
        }
        // Under the exclusive lock, so that no process takes a share meanwhile; a run
        // whose lock is held has a process that is not in its list: left alone.
        let Ok(dir) = std::fs::File::open(root_of(&run_id)) else {
            continue;
        };
        if flock(&dir, libc::LOCK_EX | libc::LOCK_NB).is_ok() && remove_locked(&run_id) {
            cleanup.removed.push(run_id);
        }
    }
    cleanup
}

/// The marker a last process writes into the run's directory before it removes the
/// run's files: a process that takes its share afterwards (the removal failed half way)
/// sees that the run is being removed.
const REMOVING: &str = "removing";

/// Why a process got no share in its run's domain.
#[derive(Debug, thiserror::Error)]
pub enum ShareError {
    /// The run's files are gone (or going): its launcher died and its last process removed
    /// them. A process that starts now must create nothing of the run.
    #[error("run {run_id} was removed ({dir} is {how}): nothing of it is left to join")]
    Removed {
        run_id: String,
        dir: String,
        how: &'static str,
    },
    #[error("cannot take a share in run {run_id} ({dir}): {source}")]
    Io {
        run_id: String,
        dir: String,
        source: std::io::Error,
    },
}

/// An agent's (or bridge's) share in its run's iceoryx2 domain: a shared `flock` on the
/// run's directory `/tmp/phx/<run>/` (the directory itself, which only the launcher
/// creates, before it starts any process), which the kernel drops when the process dies.
/// When the launcher is gone, nobody else removes the run's files, so the last process to
/// leave does: it gets the lock exclusively only once every other share is gone.
///
/// The protocol, which holds whatever the order of launcher death, process start, share,
/// node creation and the last holder's removal:
/// 1. A process takes its share before it creates any iceoryx2 node or run file, and the
///    share never creates the directory: no file of the run appears without a share.
/// 2. A process that has its share and sees its launcher dead creates nothing and leaves
///    (step 3): it may be the last one out of a run whose other processes already left.
/// 3. Leaving with the launcher dead: drop every iceoryx2 object, then convert the share
///    to an exclusive lock without waiting. It succeeds only for the last holder, which
///    writes [`REMOVING`] and removes the run's shared memory and directory while it
///    holds the exclusive lock; it releases the lock only after the removal. (A failed
///    conversion drops the share; the process is leaving anyway.)
/// 4. A share taken while the last holder removes the run: the directory is gone
///    (ENOENT), or the shared lock waits for the exclusive one and, once granted, finds
///    the directory unlinked (`st_nlink` 0) or marked [`REMOVING`]: [`ShareError::Removed`],
///    and the process creates nothing.
/// 5. A share taken before the last holder converts: the conversion fails, so the
///    newcomer is a holder and leaves by step 3 itself.
/// 6. The launcher holds no share: it creates its node, services and subscribers before
///    it starts any process. A launcher killed in the middle of an iceoryx2 creation
///    leaves a half-made file that a later creator may wait for (an empty node counter is
///    waited for forever); made first, no process of the run is there to wait. A process
///    that waits all the same (any other half-made file) is interrupted by its launcher
///    watch once the launcher is gone, and leaves by step 3.
///
/// So no process creates a file of a removed run, and the last process of a run whose
/// launcher died removes everything. Not covered: a launcher killed before it started its
/// first process, or after its last one left and before it removed the run (no process of
/// the run is left to see it); the stale-run cleanup of the next `phalanx run` or
/// `phalanx clean` removes those files.
pub struct DomainShare {
    lock: std::fs::File,
    run_id: String,
}

fn flock(file: &std::fs::File, op: libc::c_int) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    loop {
        // SAFETY: flock on an open file.
        if unsafe { libc::flock(file.as_raw_fd(), op) } == 0 {
            return Ok(());
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
}

impl DomainShare {
    /// Takes a share in run `run_id`'s domain (waits while a last holder removes the run).
    pub fn take(run_id: &str) -> Result<DomainShare, ShareError> {
        use std::os::unix::fs::MetadataExt;
        let dir = root_of(run_id);
        let removed = |how| ShareError::Removed {
            run_id: run_id.to_string(),
            dir: dir.display().to_string(),
            how,
        };
        let io = |source| ShareError::Io {
            run_id: run_id.to_string(),
            dir: dir.display().to_string(),
            source,
        };
        // Opening a directory read-only never creates it.
        let lock = match std::fs::File::open(&dir) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(removed("gone")),
            Err(e) => return Err(io(e)),
        };
        flock(&lock, libc::LOCK_SH).map_err(io)?;
        // Checked under the shared lock: a removal holds the exclusive one throughout.
        if lock.metadata().map_err(io)?.nlink() == 0 {
            return Err(removed("gone"));
        }
        if dir.join(REMOVING).exists() {
            return Err(removed("being removed"));
        }
        Ok(DomainShare {
            lock,
            run_id: run_id.to_string(),
        })
    }

    /// Gives the share up; if no other process holds one, removes the run's files (call it
    /// only after this process's iceoryx2 objects are dropped). Returns whether it removed
    /// them.
    pub fn leave_last(self) -> bool {
        // The same open file: converting the shared lock to an exclusive one fails while
        // another process holds a share.
        flock(&self.lock, libc::LOCK_EX | libc::LOCK_NB).is_ok() && remove_locked(&self.run_id)
    }
}

/// Removes run `run_id`'s files; the caller holds the exclusive lock on its directory.
fn remove_locked(run_id: &str) -> bool {
    // A removal that fails half way leaves the marker: no process joins what is left.
    let _ = std::fs::write(root_of(run_id).join(REMOVING), b"");
    Domain::new(run_id).is_ok_and(|d| d.remove_all().is_ok())
}

/// How long `phalanx clean --kill` waits after SIGTERM before it sends SIGKILL.
pub const KILL_GRACE: Duration = Duration::from_secs(5);

/// Stops every process of `run`: SIGTERM to all (a launcher then stops its agents and
/// writes its report), SIGKILL to those still alive after [`KILL_GRACE`]. Each signal goes
/// only to a process whose start time still matches. Returns what was done, per process.
pub fn stop_run(run: &LiveRun) -> Vec<String> {
    let mut done = Vec::new();
    for p in &run.processes {
        if p.signal(libc::SIGTERM) {
            done.push(format!("SIGTERM to {p}"));
        }
    }
    let give_up = Instant::now() + KILL_GRACE;
    while run.processes.iter().any(Process::is_alive) && Instant::now() < give_up {
        std::thread::sleep(Duration::from_millis(20));
    }
    for p in run.processes.iter().filter(|p| p.is_alive()) {
        if p.signal(libc::SIGKILL) {
            done.push(format!("SIGKILL to {p} (still alive after {KILL_GRACE:?})"));
        }
    }
    done
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_is_alive_and_a_changed_start_time_is_not() {
        let me = Process::of("test", std::process::id()).unwrap();
        assert!(me.is_alive());
        let reused = Process {
            start_ticks: me.start_ticks + 1,
            ..me.clone()
        };
        assert!(
            !reused.is_alive(),
            "a reused pid passed for the old process"
        );
        // Signal 0 only checks; a reused pid is never signalled.
        assert!(me.signal(0));
        assert!(!reused.signal(0));
    }

    #[test]
    fn process_lines_round_trip_and_bad_lines_are_skipped() {
        let p = Process::parse("agent-1.0 1234 5678").unwrap();
        assert_eq!(
            (p.role.as_str(), p.pid, p.start_ticks),
            ("agent-1.0", 1234, 5678)
        );
        assert_eq!(p.to_string(), "agent-1.0 (pid 1234)");
        assert!(Process::parse("agent-1.0 x 5").is_none());
        assert!(Process::parse("launcher 12").is_none());
    }

    #[test]
    fn a_reaped_child_is_dead_and_a_zombie_too() {
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let p = Process::of("child", child.id());
        // Not reaped yet: a zombie once it has exited, which counts as dead.
        std::thread::sleep(Duration::from_millis(100));
        if let Some(p) = &p {
            assert!(!p.is_alive(), "an exited child counted as alive");
        }
        child.wait().unwrap();
        assert!(p.is_none_or(|p| !p.is_alive()));
    }

    #[test]
    fn only_the_last_share_removes_the_run_and_no_share_is_taken_after() {
        let run_id = format!("u{}_share", std::process::id());
        let root = root_of(&run_id);
        std::fs::create_dir_all(&root).unwrap();
        std::fs::write(root.join(PROCESSES_FILE), "launcher 1 1\n").unwrap();
        // Two shares of two processes (two open files: flock tells them apart).
        let first = DomainShare::take(&run_id).unwrap();
        let second = DomainShare::take(&run_id).unwrap();
        assert!(
            !first.leave_last(),
            "removed a run another share still holds"
        );
        assert!(root.join(PROCESSES_FILE).exists());
        assert!(second.leave_last(), "the last share did not remove the run");
        assert!(!root.exists());
        let late = DomainShare::take(&run_id).err().unwrap();
        assert!(matches!(late, ShareError::Removed { .. }), "{late}");
        assert!(
            !root.exists(),
            "taking a share created the removed run's directory"
        );
        // A removal that stopped half way: its marker keeps newcomers out.
        std::fs::create_dir_all(&root).unwrap();
        std::fs::write(root.join(REMOVING), b"").unwrap();
        let late = DomainShare::take(&run_id).err().unwrap();
        assert!(late.to_string().contains("being removed"), "{late}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn a_run_without_launcher_is_orphaned() {
        let p = Process::parse("agent-2.0 10 20").unwrap();
        let run = LiveRun {
            run_id: "r1_2".into(),
            processes: vec![p],
        };
        assert!(run.orphaned());
        assert!(
            run.describe().contains("launcher is gone"),
            "{}",
            run.describe()
        );
    }
}
