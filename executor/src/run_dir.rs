//! Which processes a live run has, so that nothing removes or mixes a run that still runs.
//!
//! The launcher records itself and every process it starts (agents, the bridge) in
//! `<runs root>/<run>/processes` (the caller's private `/tmp/phx-<euid>/`, see
//! [`channels::domain::runs_root`]; the file is 0600), one line
//! `role pid start_ticks uid exe_dev:exe_ino`, where `start_ticks` is field 22 of
//! `/proc/<pid>/stat` (the start time in clock ticks since boot), `uid` the process's
//! effective uid and `exe_dev:exe_ino` the device and inode of `/proc/<pid>/exe`, all read
//! once the process has started. A pid alone can be reused once its process is gone; pid
//! and start time together name one process. Stale-run cleanup (every `phalanx run`, and
//! `phalanx clean`) removes a run only when none of its processes is alive, and
//! `phalanx clean --kill` signals only a process whose start time, uid and executable still
//! match its line and whose uid is the caller's, through a pidfd so that the pid cannot
//! change in between. A line of an older phalanx (`role pid start_ticks`) still counts for
//! liveness, but its process is never signalled: nothing says it is the caller's.
//!
//! A run whose launcher died has nobody to remove its files but its own processes: each
//! agent and the bridge hold a share ([`DomainShare`], a shared `flock` on the run's
//! directory) from before they create anything of the run, and the last one out removes
//! the run. Its doc goes through every order of launcher death, process start, share,
//! node creation and that removal; the stale-run cleanup takes the same lock.

use std::io::Write;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use channels::{ChannelError, Domain};

/// The file in a run's root directory that lists its processes.
pub const PROCESSES_FILE: &str = "processes";

/// One process of a run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Process {
    /// `launcher`, `agent-<i>.<incarnation>` or `bridge`.
    pub role: String,
    pub pid: u32,
    pub start_ticks: u64,
    /// Whose it is and what it runs (None: a line of an older phalanx, or unreadable when
    /// it was recorded): what `clean --kill` checks besides the start time.
    pub owner: Option<Owner>,
}

/// The uid and executable of a process, as recorded when it started.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Owner {
    /// Effective uid.
    pub uid: u32,
    /// Device and inode of `/proc/<pid>/exe` (the same after a rebuild deletes the file).
    pub exe: (u64, u64),
}

impl Owner {
    /// Process `pid`'s uid and executable now.
    fn of(pid: u32) -> std::io::Result<Owner> {
        let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
        // `Uid:` real, effective, saved, filesystem.
        let uid = status
            .lines()
            .find_map(|l| l.strip_prefix("Uid:"))
            .and_then(|ids| ids.split_whitespace().nth(1)?.parse().ok())
            .ok_or_else(|| std::io::Error::other(format!("/proc/{pid}/status has no Uid")))?;
        let exe = std::fs::metadata(format!("/proc/{pid}/exe"))?;
        Ok(Owner {
            uid,
            exe: (exe.dev(), exe.ino()),
        })
    }
}

/// Why `clean --kill` left a listed process alone.
#[derive(Debug, thiserror::Error)]
pub enum NotSignalled {
    #[error("it has ended")]
    Gone,
    #[error(
        "its line names no uid and executable (an older phalanx wrote it), so nothing says it is yours; stop it by hand if it is"
    )]
    Unrecorded,
    #[error(
        "not yours (EPERM): it was recorded as uid {recorded}'s and you are uid {caller}; only uid {recorded} can stop it"
    )]
    NotYours { recorded: u32, caller: u32 },
    #[error("it runs as uid {now}, not as uid {recorded} that its line names")]
    OtherUid { recorded: u32, now: u32 },
    #[error(
        "its executable (device:inode {}:{}) is not the one its line names ({}:{})",
        now.0, now.1, recorded.0, recorded.1
    )]
    OtherExe {
        recorded: (u64, u64),
        now: (u64, u64),
    },
    #[error("{}", os_refusal(.0))]
    Os(#[source] std::io::Error),
}

/// The kernel's refusal, with EPERM named (its text alone, "Operation not permitted",
/// does not say which check failed).
fn os_refusal(e: &std::io::Error) -> String {
    match e.raw_os_error() {
        Some(libc::EPERM) => format!("EPERM: {e}"),
        _ => e.to_string(),
    }
}

/// The caller's effective uid: the only uid whose processes `clean --kill` signals.
fn caller_uid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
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
            owner: Owner::of(pid).ok(),
        })
    }

    /// Whether this very process still runs: the pid exists, has the same start time and
    /// is no zombie (a zombie has ended; it only waits for its parent to reap it).
    pub fn is_alive(&self) -> bool {
        proc_stat(self.pid)
            .is_some_and(|(state, start)| start == self.start_ticks && !matches!(state, 'Z' | 'X'))
    }

    /// Its line in the process list (see the module doc).
    fn line(&self) -> String {
        let mut line = format!("{} {} {}", self.role, self.pid, self.start_ticks);
        if let Some(o) = &self.owner {
            line += &format!(" {} {}:{}", o.uid, o.exe.0, o.exe.1);
        }
        line + "\n"
    }

    fn parse(line: &str) -> Option<Process> {
        let mut f = line.split_whitespace();
        let role = f.next()?.to_string();
        let pid = f.next()?.parse().ok()?;
        let start_ticks = f.next()?.parse().ok()?;
        let owner = (|| {
            let uid = f.next()?.parse().ok()?;
            let (dev, ino) = f.next()?.split_once(':')?;
            Some(Owner {
                uid,
                exe: (dev.parse().ok()?, ino.parse().ok()?),
            })
        })();
        Some(Process {
            role,
            pid,
            start_ticks,
            owner,
        })
    }

    /// Sends `signal` to this process if it is still the one its line names (start time,
    /// uid and executable) and it is the caller's; otherwise says why not.
    pub fn signal(&self, signal: i32) -> Result<(), NotSignalled> {
        let recorded = self.owner.ok_or(NotSignalled::Unrecorded)?;
        let caller = caller_uid();
        if recorded.uid != caller {
            return Err(NotSignalled::NotYours {
                recorded: recorded.uid,
                caller,
            });
        }
        // SAFETY: pidfd_open takes a pid and flags; the result is checked.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, self.pid as libc::pid_t, 0) };
        if fd < 0 {
            let e = std::io::Error::last_os_error();
            return Err(match e.raw_os_error() {
                Some(libc::ESRCH) => NotSignalled::Gone,
                _ => NotSignalled::Os(e),
            });
        }
        // Checked after opening the pidfd: if the pid was reused before the open, the
        // start time differs; after the open, the pidfd keeps naming the checked process.
        let sent = self.check_still(recorded).and_then(|()| {
            // SAFETY: a pidfd we just opened; no siginfo.
            let rc = unsafe {
                libc::syscall(
                    libc::SYS_pidfd_send_signal,
                    fd as libc::c_int,
                    signal,
                    std::ptr::null::<libc::siginfo_t>(),
                    0,
                )
            };
            match (rc, std::io::Error::last_os_error()) {
                (0, _) => Ok(()),
                (_, e) if e.raw_os_error() == Some(libc::ESRCH) => Err(NotSignalled::Gone),
                (_, e) => Err(NotSignalled::Os(e)),
            }
        });
        // SAFETY: closing the fd opened above, once.
        unsafe { libc::close(fd as libc::c_int) };
        sent
    }

    /// Whether the process with this pid is still the one recorded as `recorded`.
    fn check_still(&self, recorded: Owner) -> Result<(), NotSignalled> {
        if !self.is_alive() {
            return Err(NotSignalled::Gone);
        }
        let now = Owner::of(self.pid).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => NotSignalled::Gone,
            _ => NotSignalled::Os(e),
        })?;
        if now.uid != recorded.uid {
            return Err(NotSignalled::OtherUid {
                recorded: recorded.uid,
                now: now.uid,
            });
        }
        if now.exe != recorded.exe {
            return Err(NotSignalled::OtherExe {
                recorded: recorded.exe,
                now: now.exe,
            });
        }
        Ok(())
    }
}

/// Run `run_id`'s directory in the caller's runs root (checked: see
/// [`channels::domain::runs_root`]).
fn root_of(run_id: &str) -> Result<PathBuf, ChannelError> {
    Domain::new(run_id).map(|d| d.root_dir().to_path_buf())
}

/// Records process `pid` as `role` of run `run_id` (appends one line to the 0600 list).
pub fn record(run_id: &str, role: &str, pid: u32) -> anyhow::Result<()> {
    let Some(p) = Process::of(role, pid) else {
        anyhow::bail!("process {pid} ({role}) is already gone");
    };
    let path = root_of(run_id)?.join(PROCESSES_FILE);
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .mode(0o600)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    // One write of one short line: appends of concurrent writers do not interleave.
    f.write_all(p.line().as_bytes())
        .with_context(|| format!("appending to {}", path.display()))
}

/// Every process run `run_id` recorded (None: the run has no process list, so it is not a
/// launcher's, e.g. a test's domain, or `run_id` is no run's, e.g. from a damaged lock file).
pub fn processes(run_id: &str) -> Result<Option<Vec<Process>>, ChannelError> {
    let root = match root_of(run_id) {
        Err(ChannelError::BadRunId { .. }) => return Ok(None),
        root => root?,
    };
    let text = std::fs::read_to_string(root.join(PROCESSES_FILE)).ok();
    Ok(text.map(|t| t.lines().filter_map(Process::parse).collect()))
}

/// The processes of run `run_id` still alive.
pub fn live_processes(run_id: &str) -> Result<Vec<Process>, ChannelError> {
    Ok(processes(run_id)?
        .unwrap_or_default()
        .into_iter()
        .filter(Process::is_alive)
        .collect())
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
/// Fails only when the caller's runs root is not safe to use.
pub fn clean_stale_runs() -> Result<Cleanup, ChannelError> {
    let mut cleanup = Cleanup::default();
    for run_id in channels::domain::run_ids()? {
        // Only runs a launcher made (others, e.g. tests' domains, are not ours to remove).
        let Some(all) = processes(&run_id)? else {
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
        let Ok(dir) = std::fs::File::open(root_of(&run_id)?) else {
            continue;
        };
        if flock(&dir, libc::LOCK_EX | libc::LOCK_NB).is_ok() && remove_locked(&run_id) {
            cleanup.removed.push(run_id);
        }
    }
    Ok(cleanup)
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
    #[error(transparent)]
    Root(#[from] ChannelError),
    #[error("cannot take a share in run {run_id} ({dir}): {source}")]
    Io {
        run_id: String,
        dir: String,
        source: std::io::Error,
    },
}

/// An agent's (or bridge's) share in its run's iceoryx2 domain: a shared `flock` on the
/// run's directory `<runs root>/<run>/` (the directory itself, which only the launcher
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
        let dir = root_of(run_id)?;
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
    let Ok(domain) = Domain::new(run_id) else {
        return false;
    };
    // A removal that fails half way leaves the marker: no process joins what is left.
    let _ = std::fs::write(domain.root_dir().join(REMOVING), b"");
    domain.remove_all().is_ok()
}

/// How long `phalanx clean --kill` waits after SIGTERM before it sends SIGKILL.
pub const KILL_GRACE: Duration = Duration::from_secs(5);

/// Stops every process of `run`: SIGTERM to all (a launcher then stops its agents and
/// writes its report), SIGKILL to those still alive after [`KILL_GRACE`]. Each signal goes
/// only to a process that [`Process::signal`] finds still the one recorded and the
/// caller's. Returns, per process, the signal sent (Ok) or why none was (Err); a process
/// that has ended meanwhile is not mentioned.
pub fn stop_run(run: &LiveRun) -> Vec<Result<String, String>> {
    let mut said = Vec::new();
    let mut said_one = |p: &Process, sent: Result<(), NotSignalled>, what: String| match sent {
        Ok(()) => said.push(Ok(what)),
        Err(NotSignalled::Gone) => {}
        Err(why) => said.push(Err(format!("{p} not signalled: {why}"))),
    };
    let mut termed = Vec::new();
    for p in &run.processes {
        let sent = p.signal(libc::SIGTERM);
        if sent.is_ok() {
            termed.push(p);
        }
        said_one(p, sent, format!("SIGTERM to {p}"));
    }
    let give_up = Instant::now() + KILL_GRACE;
    while termed.iter().any(|p| p.is_alive()) && Instant::now() < give_up {
        std::thread::sleep(Duration::from_millis(20));
    }
    for p in termed.into_iter().filter(|p| p.is_alive()) {
        let what = format!("SIGKILL to {p} (still alive after {KILL_GRACE:?})");
        said_one(p, p.signal(libc::SIGKILL), what);
    }
    said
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
        assert!(me.signal(0).is_ok());
        assert!(matches!(reused.signal(0), Err(NotSignalled::Gone)));
    }

    #[test]
    fn a_process_is_signalled_only_if_its_line_names_its_uid_and_executable() {
        let me = Process::of("test", std::process::id()).unwrap();
        let recorded = me.owner.expect("our own uid and executable are readable");
        let with = |owner| Process {
            owner,
            ..me.clone()
        };
        let said = |p: Process| p.signal(0).unwrap_err().to_string();
        assert!(said(with(None)).contains("older phalanx"));
        let other_exe = Owner {
            exe: (recorded.exe.0, recorded.exe.1 + 1),
            ..recorded
        };
        assert!(said(with(Some(other_exe))).contains("executable"));
        let other_uid = Owner {
            uid: recorded.uid + 1,
            ..recorded
        };
        let e = said(with(Some(other_uid)));
        assert!(
            e.contains("EPERM") && e.contains(&format!("uid {}", recorded.uid + 1)),
            "{e}"
        );
    }

    #[test]
    fn process_lines_round_trip_and_bad_lines_are_skipped() {
        let me = Process::of("agent-1.0", std::process::id()).unwrap();
        assert_eq!(Process::parse(&me.line()), Some(me));
        // An older phalanx's line: liveness only, no owner.
        let p = Process::parse("agent-1.0 1234 5678").unwrap();
        assert_eq!(
            (p.role.as_str(), p.pid, p.start_ticks, p.owner),
            ("agent-1.0", 1234, 5678, None)
        );
        assert_eq!(p.to_string(), "agent-1.0 (pid 1234)");
        assert_eq!(
            Process::parse("agent-1.0 1234 5678 0 x").unwrap().owner,
            None
        );
        assert!(Process::parse("agent-1.0 x 5").is_none());
        assert!(Process::parse("launcher 12").is_none());
    }

    #[test]
    fn a_run_id_no_run_can_have_has_no_process_list_and_reads_nothing_outside() {
        assert!(processes("../../etc").unwrap().is_none());
        assert!(live_processes("").unwrap().is_empty());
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
        let root = root_of(&run_id).unwrap();
        std::fs::create_dir(&root).unwrap();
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
        std::fs::create_dir(&root).unwrap();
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
