//! An agent's watch on its launcher, so that no agent outlives it (a launcher killed
//! with SIGKILL cannot stop its agents, and they run at SCHED_FIFO).
//!
//! Two mechanisms, neither a system call on the sample path:
//! - `prctl(PR_SET_PDEATHSIG, SIGUSR2)`: the kernel signals the agent when the launcher
//!   dies; the handler stores the instant (CLOCK_MONOTONIC), and the loop reads that one
//!   atomic per sample. The signal fires when the *thread* that spawned the agent exits,
//!   which may be before the launcher process does, so a signal is only a reason to look:
//!   the launcher is gone only when `getppid()` no longer returns its pid.
//! - `getppid()` every [`CHECK_INTERVAL_NS`] of wall time by a thread of its own (started
//!   before the agent turns real-time, so it keeps the normal policy and every core),
//!   which also catches a launcher that died before the death signal was set up, and a
//!   death signal a thread's exit used up. It stores the instant it saw the launcher
//!   gone; the loop reads that second atomic per sample.
//!
//! Once the launcher is gone or a stop signal has come, the same thread also interrupts
//! the agent's main thread every [`CHECK_INTERVAL_NS`] (SIGUSR1, whose handler does
//! nothing), until the agent leaves: a signal may reach any thread of the process, and
//! the main thread may be waiting inside iceoryx2's set-up, whose waits end only with
//! EINTR (a node waits forever for the empty node counter a launcher killed in the middle
//! of creating it leaves behind), or sleeping towards its first release, up to 0.5 s +
//! 0.1 s per agent away. Interrupted, it sees the reason and leaves.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::time::Duration;

/// Longest time between two `getppid()` checks, ns.
pub const CHECK_INTERVAL_NS: i64 = 50_000_000;

/// The signal the kernel sends when the launcher (thread) dies.
const DEATH_SIGNAL: i32 = libc::SIGUSR2;

/// The signal the watch thread interrupts the main thread with (its handler does nothing).
const KICK_SIGNAL: i32 = libc::SIGUSR1;

/// CLOCK_MONOTONIC ns at which the death signal arrived (0: it has not).
static SIGNALLED_NS: AtomicI64 = AtomicI64::new(0);

/// How the agent learnt that its launcher is gone.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LauncherGone {
    /// The launcher's pid.
    pub launcher_pid: u32,
    /// When the kernel's death signal arrived, CLOCK_MONOTONIC ns (None: it never came;
    /// `getppid()` saw the launcher gone within [`CHECK_INTERVAL_NS`] of its death).
    pub signalled_ns: Option<i64>,
    /// When the sample loop noticed, CLOCK_MONOTONIC ns.
    pub noticed_ns: i64,
}

impl LauncherGone {
    /// From the launcher's death (its death signal) to the loop noticing, ns; None when
    /// only the periodic check saw it.
    pub fn delay_ns(&self) -> Option<i64> {
        self.signalled_ns.map(|s| self.noticed_ns - s)
    }

    /// One line for the agent's stderr and the run's fault events.
    pub fn describe(&self) -> String {
        match self.delay_ns() {
            Some(d) => format!(
                "the launcher (pid {}) died; noticed {:.1} ms after its death signal: stopped and wrote the records",
                self.launcher_pid,
                d as f64 / 1e6
            ),
            None => format!(
                "the launcher (pid {}) died; noticed by the periodic check (within {} ms): stopped and wrote the records",
                self.launcher_pid,
                CHECK_INTERVAL_NS / 1_000_000
            ),
        }
    }
}

/// Watches one launcher from one of its agents.
pub struct LauncherWatch {
    launcher_pid: u32,
    /// CLOCK_MONOTONIC ns at which the periodic check saw the launcher gone (0: not yet).
    orphaned_ns: Arc<AtomicI64>,
    /// Set when the watch is dropped: its thread ends.
    closed: Arc<AtomicBool>,
}

/// Whether `launcher_pid` is still this process's parent.
fn parent_is(launcher_pid: u32) -> bool {
    // SAFETY: getppid has no preconditions.
    (unsafe { libc::getppid() }) as u32 == launcher_pid
}

extern "C" fn on_death_signal(_: libc::c_int) {
    // Async-signal-safe: clock_gettime and an atomic store.
    SIGNALLED_NS.store(crate::rt::monotonic_ns(), Ordering::Relaxed);
}

/// Its only work is to end the system call the main thread is in (EINTR).
extern "C" fn on_kick(_: libc::c_int) {}

/// Installs `handler` for `sig`, with SA_RESTART: only waits that are never restarted
/// (sleeps, epoll) end with EINTR.
fn handle(sig: i32, handler: extern "C" fn(libc::c_int)) -> std::io::Result<()> {
    // SAFETY: installs a handler that is async-signal-safe; sigaction with a zeroed struct,
    // checked.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = handler as usize;
        action.sa_flags = libc::SA_RESTART;
        libc::sigemptyset(&mut action.sa_mask);
        if libc::sigaction(sig, &action, std::ptr::null_mut()) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// The watch thread of an agent whose main thread is `main_tid`: checks `getppid()` every
/// [`CHECK_INTERVAL_NS`] and stores when it saw the launcher gone; while the launcher is
/// gone or a stop signal has come, interrupts the main thread at each check. Ends when the
/// watch is closed.
fn watch(launcher_pid: u32, orphaned_ns: &AtomicI64, closed: &AtomicBool, main_tid: libc::pid_t) {
    while !closed.load(Ordering::Relaxed) {
        let gone = !parent_is(launcher_pid);
        if gone && orphaned_ns.load(Ordering::Relaxed) == 0 {
            orphaned_ns.store(crate::rt::monotonic_ns().max(1), Ordering::Relaxed);
        }
        if gone || crate::signals::stop_requested() {
            // SAFETY: tgkill to a thread of this process; a thread that has ended (ESRCH)
            // is not signalled.
            unsafe {
                libc::syscall(libc::SYS_tgkill, libc::getpid(), main_tid, KICK_SIGNAL);
            }
        }
        std::thread::sleep(Duration::from_nanos(CHECK_INTERVAL_NS as u64));
    }
}

impl LauncherWatch {
    /// Starts watching `launcher_pid`, which must be the parent of this process, from the
    /// thread that runs the agent (the one the watch interrupts). Call it before the
    /// set-up; a launcher already gone is seen at the first [`Self::check`].
    pub fn start(launcher_pid: u32) -> std::io::Result<LauncherWatch> {
        handle(DEATH_SIGNAL, on_death_signal)?;
        handle(KICK_SIGNAL, on_kick)?;
        // SAFETY: prctl with an option and a signal number, checked.
        if unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, DEATH_SIGNAL as libc::c_ulong) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        let orphaned_ns = Arc::new(AtomicI64::new(0));
        // The first check runs at once: the launcher may have died before the prctl.
        if !parent_is(launcher_pid) {
            orphaned_ns.store(crate::rt::monotonic_ns().max(1), Ordering::Relaxed);
        }
        let closed = Arc::new(AtomicBool::new(false));
        // SAFETY: gettid has no preconditions.
        let main_tid = unsafe { libc::gettid() };
        let (seen, done) = (Arc::clone(&orphaned_ns), Arc::clone(&closed));
        std::thread::Builder::new()
            .name("launcher-watch".into())
            .spawn(move || watch(launcher_pid, &seen, &done, main_tid))?;
        Ok(LauncherWatch {
            launcher_pid,
            orphaned_ns,
            closed,
        })
    }

    /// Whether the launcher is gone, at `now_ns` (CLOCK_MONOTONIC). Two atomic loads per
    /// call; a `getppid()` only after a death signal.
    pub fn check(&mut self, now_ns: i64) -> Option<LauncherGone> {
        let signalled = SIGNALLED_NS.load(Ordering::Relaxed);
        let orphaned = self.orphaned_ns.load(Ordering::Relaxed);
        if signalled == 0 && orphaned == 0 {
            return None;
        }
        if orphaned == 0 && parent_is(self.launcher_pid) {
            // A thread of the launcher ended, not the launcher: keep watching.
            SIGNALLED_NS.store(0, Ordering::Relaxed);
            return None;
        }
        Some(LauncherGone {
            launcher_pid: self.launcher_pid,
            signalled_ns: (signalled != 0).then_some(signalled),
            noticed_ns: now_ns,
        })
    }
}

impl LauncherWatch {
    /// Whether the launcher is gone at `now_ns`, asked of the kernel (`getppid()`) rather
    /// than of the atomics: for the decisions off the sample path (whether to start at
    /// all, whether to remove the run's files at the exit), which must not miss a death
    /// the watch thread has not seen yet.
    pub fn check_now(&mut self, now_ns: i64) -> Option<LauncherGone> {
        if parent_is(self.launcher_pid) {
            return None;
        }
        let signalled = SIGNALLED_NS.load(Ordering::Relaxed);
        Some(LauncherGone {
            launcher_pid: self.launcher_pid,
            signalled_ns: (signalled != 0).then_some(signalled),
            noticed_ns: now_ns,
        })
    }
}

impl Drop for LauncherWatch {
    fn drop(&mut self) {
        self.closed.store(true, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_parent_is_not_gone_and_another_pid_is() {
        // SAFETY: getppid has no preconditions.
        let parent = unsafe { libc::getppid() } as u32;
        let mut watch = LauncherWatch::start(parent).unwrap();
        assert_eq!(watch.check(crate::rt::monotonic_ns()), None);
        // Not the parent: gone at the first check, without a death signal.
        let mut other = LauncherWatch {
            launcher_pid: parent + 1,
            orphaned_ns: Arc::new(AtomicI64::new(0)),
            closed: Arc::new(AtomicBool::new(true)),
        };
        assert_eq!(other.check(1_000), None, "nothing seen yet, nothing asked");
        other.orphaned_ns.store(500, Ordering::Relaxed);
        let gone = other.check(1_000).unwrap();
        assert_eq!((gone.signalled_ns, gone.noticed_ns), (None, 1_000));
        assert!(
            gone.describe().contains("periodic check"),
            "{}",
            gone.describe()
        );
    }

    #[test]
    fn check_now_asks_the_kernel_without_waiting_for_the_watch() {
        // SAFETY: getppid has no preconditions.
        let parent = unsafe { libc::getppid() } as u32;
        let mut watch = LauncherWatch::start(parent).unwrap();
        assert_eq!(watch.check_now(5), None);
        // Nothing stored yet in the atomics, but the pid is not the parent: gone.
        let mut other = LauncherWatch {
            launcher_pid: parent + 1,
            orphaned_ns: Arc::new(AtomicI64::new(0)),
            closed: Arc::new(AtomicBool::new(true)),
        };
        let gone = other.check_now(7).unwrap();
        assert_eq!((gone.launcher_pid, gone.noticed_ns), (parent + 1, 7));
    }

    #[test]
    fn the_watch_thread_sees_a_pid_that_is_not_the_parent_within_its_interval() {
        // SAFETY: getppid has no preconditions.
        let parent = unsafe { libc::getppid() } as u32;
        // Started for a pid that is not our parent: seen at once.
        let mut watch = LauncherWatch::start(parent + 1).unwrap();
        assert!(watch.check(crate::rt::monotonic_ns()).is_some());
    }

    #[test]
    fn with_the_launcher_gone_the_watch_interrupts_a_long_sleep_of_the_main_thread() {
        // SAFETY: getppid has no preconditions.
        let parent = unsafe { libc::getppid() } as u32;
        let started = crate::rt::monotonic_ns();
        let mut watch = LauncherWatch::start(parent + 1).unwrap();
        // A step longer than the sleep: only the watch's interruption ends it early.
        let woke = crate::rt::sleep_until_checking(started + 20_000_000_000, i64::MAX, || {
            watch.check(crate::rt::monotonic_ns()).is_some()
        });
        let slept_ns = crate::rt::monotonic_ns() - started;
        assert_eq!(woke, None, "the sleep ran to its end");
        assert!(
            slept_ns < 10_000_000_000,
            "interrupted only after {slept_ns} ns"
        );
    }

    #[test]
    fn a_death_signal_from_a_live_parent_is_a_thread_exit_and_is_cleared() {
        // SAFETY: getppid has no preconditions.
        let parent = unsafe { libc::getppid() } as u32;
        let mut watch = LauncherWatch::start(parent).unwrap();
        let now = crate::rt::monotonic_ns();
        assert_eq!(watch.check(now), None);
        SIGNALLED_NS.store(now, Ordering::Relaxed);
        assert_eq!(watch.check(now + 1), None);
        assert_eq!(SIGNALLED_NS.load(Ordering::Relaxed), 0);
    }
}
