//! An agent's watch on its launcher, so that no agent outlives it (a launcher killed
//! with SIGKILL cannot stop its agents, and they run at SCHED_FIFO).
//!
//! Two mechanisms, both cheap on the sample path:
//! - `prctl(PR_SET_PDEATHSIG, SIGUSR2)`: the kernel signals the agent when the launcher
//!   dies; the handler stores the instant (CLOCK_MONOTONIC), and the loop reads that one
//!   atomic per sample. The signal fires when the *thread* that spawned the agent exits,
//!   which may be before the launcher process does, so a signal is only a reason to look:
//!   the launcher is gone only when `getppid()` no longer returns its pid.
//! - `getppid()` every [`CHECK_INTERVAL_NS`] of wall time, one system call per 50 ms,
//!   which also catches a launcher that died before the death signal was set up, and a
//!   death signal a thread's exit used up.

use std::sync::atomic::{AtomicI64, Ordering};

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
    next_check_ns: i64,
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
        // The first check runs at once: the launcher may have died before the prctl.
        Ok(LauncherWatch {
            launcher_pid,
            next_check_ns: 0,
        })
    }

    /// Whether the launcher is gone, at `now_ns` (CLOCK_MONOTONIC). One atomic load per
    /// call, plus a `getppid()` after a death signal or every [`CHECK_INTERVAL_NS`].
    pub fn check(&mut self, now_ns: i64) -> Option<LauncherGone> {
        let signalled = SIGNALLED_NS.load(Ordering::Relaxed);
        if signalled == 0 && now_ns < self.next_check_ns {
            return None;
        }
        self.next_check_ns = now_ns + CHECK_INTERVAL_NS;
        // SAFETY: getppid has no preconditions.
        if unsafe { libc::getppid() } as u32 == self.launcher_pid {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_parent_is_not_gone_and_another_pid_is() {
        // SAFETY: getppid has no preconditions.
        let parent = unsafe { libc::getppid() } as u32;
        let mut watch = LauncherWatch::start(parent).unwrap();
        assert_eq!(watch.check(crate::rt::monotonic_ns()), None);
        // Not the parent: gone at the next periodic check, without a death signal.
        let mut other = LauncherWatch {
            launcher_pid: parent + 1,
            next_check_ns: 0,
        };
        let gone = other.check(1_000).unwrap();
        assert_eq!(gone.signalled_ns, None);
        assert!(
            gone.describe().contains("periodic check"),
            "{}",
            gone.describe()
        );
        // Before the next check is due, nothing is asked.
        assert_eq!(other.check(2_000), None);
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
