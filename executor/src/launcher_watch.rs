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

use std::sync::Arc;
use std::sync::atomic::{AtomicI64, Ordering};
use std::time::Duration;

/// Longest time between two `getppid()` checks, ns.
pub const CHECK_INTERVAL_NS: i64 = 50_000_000;

/// The signal the kernel sends when the launcher (thread) dies.
const DEATH_SIGNAL: i32 = libc::SIGUSR2;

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

impl LauncherWatch {
    /// Starts watching `launcher_pid`, which must be the parent of this process. Call it
    /// before the loop; a launcher already gone is seen at the first [`Self::check`].
    pub fn start(launcher_pid: u32) -> std::io::Result<LauncherWatch> {
        // SAFETY: installs a handler that only stores an atomic; sigaction with a zeroed
        // struct and SA_RESTART, checked.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_death_signal as extern "C" fn(libc::c_int) as usize;
            action.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut action.sa_mask);
            if libc::sigaction(DEATH_SIGNAL, &action, std::ptr::null_mut()) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::prctl(libc::PR_SET_PDEATHSIG, DEATH_SIGNAL as libc::c_ulong) != 0 {
                return Err(std::io::Error::last_os_error());
            }
        }
        let orphaned_ns = Arc::new(AtomicI64::new(0));
        // The first check runs at once: the launcher may have died before the prctl.
        if !parent_is(launcher_pid) {
            orphaned_ns.store(crate::rt::monotonic_ns().max(1), Ordering::Relaxed);
        } else {
            let seen = Arc::clone(&orphaned_ns);
            std::thread::Builder::new()
                .name("launcher-watch".into())
                .spawn(move || {
                    while parent_is(launcher_pid) {
                        std::thread::sleep(Duration::from_nanos(CHECK_INTERVAL_NS as u64));
                    }
                    seen.store(crate::rt::monotonic_ns().max(1), Ordering::Relaxed);
                })?;
        }
        Ok(LauncherWatch {
            launcher_pid,
            orphaned_ns,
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
        };
        let gone = other.check_now(7).unwrap();
        assert_eq!((gone.launcher_pid, gone.noticed_ns), (parent + 1, 7));
    }

    #[test]
    fn the_watch_thread_sees_a_pid_that_is_not_the_parent_within_its_interval() {
        // SAFETY: getppid has no preconditions.
        let parent = unsafe { libc::getppid() } as u32;
        // Started for a pid that is not our parent: seen at once, without a thread.
        let mut watch = LauncherWatch::start(parent + 1).unwrap();
        assert!(watch.check(crate::rt::monotonic_ns()).is_some());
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
