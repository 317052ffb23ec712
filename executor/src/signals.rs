//! The signals that stop a command: SIGINT (Ctrl-C), SIGTERM and SIGHUP (a closed terminal,
//! `kill -HUP`), handled from the first instant of every `phalanx` process.
//!
//! [`install`] runs before anything else (before the command line is parsed), so a stop
//! signal never takes the default action, which would end the process without a word and
//! leave whatever it had begun. Each stop signal sets one process-wide flag, never
//! cleared, and the last one received gives the exit status (129 after SIGHUP, 130 after
//! SIGINT or SIGTERM). A command that reads the flag ([`stop_flag`]: `run` from its start,
//! the launcher, the agents, the bridge, the benchmarks that run scenarios) stops its work
//! and says what it wrote; a signal that arrives before the command asked for the flag,
//! or in a command that never reads it (`simulate`, `report`, ...), ends the process at
//! once with that status and one line on stderr. A stop that arrives between two runs of a
//! benchmark is not lost: the next launch sees the flag and stops at once.
//!
//! SIGXFSZ is ignored: a write beyond the file size limit (`ulimit -f`) then fails with
//! EFBIG, which is reported like any other failed write (ENOSPC included), with the
//! temporary file removed, instead of killing the process without a message.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Signals that stop a command, handled alike.
pub const STOP_SIGNALS: [i32; 3] = [libc::SIGINT, libc::SIGTERM, libc::SIGHUP];

/// Set by the first stop signal; never cleared.
static STOP: AtomicBool = AtomicBool::new(false);

/// The last stop signal received (0: none).
static LAST: AtomicUsize = AtomicUsize::new(0);

/// Whether the running command reads [`STOP`]; until it does, a stop signal ends the
/// process at once.
static HANDLED: AtomicBool = AtomicBool::new(false);

/// The line a stop signal leaves when it ends a command that does not read the flag.
fn unhandled_message(sig: i32) -> &'static [u8] {
    match sig {
        libc::SIGHUP => {
            b"phalanx: interrupted by SIGHUP before the command finished: what it had not written yet is missing\n"
        }
        libc::SIGTERM => {
            b"phalanx: interrupted by SIGTERM before the command finished: what it had not written yet is missing\n"
        }
        _ => {
            b"phalanx: interrupted by SIGINT before the command finished: what it had not written yet is missing\n"
        }
    }
}

/// The exit status after stop signal `sig`.
fn exit_code_of(sig: i32) -> i32 {
    if sig == libc::SIGHUP {
        128 + libc::SIGHUP
    } else {
        130
    }
}

/// Runs in signal context: atomics, `write` and `_exit` only (all async-signal-safe).
fn on_stop_signal(sig: i32) {
    LAST.store(sig as usize, Ordering::Relaxed);
    STOP.store(true, Ordering::SeqCst);
    if !HANDLED.load(Ordering::SeqCst) {
        let line = unhandled_message(sig);
        // SAFETY: write(2) of a static buffer to stderr; its result is irrelevant.
        unsafe { libc::write(2, line.as_ptr().cast(), line.len()) };
        signal_hook::low_level::exit(exit_code_of(sig));
    }
}

/// Handles every stop signal and ignores SIGXFSZ; call it once, first thing in `main`.
pub fn install() -> std::io::Result<()> {
    for sig in STOP_SIGNALS {
        // SAFETY: the action only touches atomics and calls write and _exit, which are
        // async-signal-safe.
        unsafe { signal_hook::low_level::register(sig, move || on_stop_signal(sig)) }?;
    }
    // SAFETY: setting a signal's disposition to SIG_IGN; checked.
    if unsafe { libc::signal(libc::SIGXFSZ, libc::SIG_IGN) } == libc::SIG_ERR {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// The process-wide stop flag, set by the first stop signal. Asking for it says that the
/// caller reads it: from now on a stop signal sets the flag instead of ending the process.
pub fn stop_flag() -> &'static AtomicBool {
    HANDLED.store(true, Ordering::SeqCst);
    &STOP
}

/// Whether a stop signal has arrived.
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// The last stop signal received, if any.
pub fn received() -> Option<i32> {
    match LAST.load(Ordering::Relaxed) {
        0 => None,
        sig => Some(sig as i32),
    }
}

/// Exit status of a command a stop signal ended: 129 after SIGHUP, as a shell reports a
/// process SIGHUP killed; 130 after SIGINT and SIGTERM, as the guide has always said.
pub fn interrupted_exit_code() -> i32 {
    received().map_or(130, exit_code_of)
}

/// The name of the signal received, for messages.
pub fn received_name() -> &'static str {
    match received() {
        Some(libc::SIGHUP) => "SIGHUP",
        Some(libc::SIGTERM) => "SIGTERM",
        Some(libc::SIGINT) => "SIGINT",
        _ => "a stop signal",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_read_flag_catches_sighup_and_gives_129_and_sigxfsz_is_ignored() {
        install().unwrap();
        let stop = stop_flag();
        // SAFETY: raising a signal whose handler was just installed.
        unsafe { libc::raise(libc::SIGHUP) };
        assert!(stop.load(Ordering::Relaxed) && stop_requested());
        assert_eq!(received(), Some(libc::SIGHUP));
        assert_eq!(interrupted_exit_code(), 129);
        assert_eq!(received_name(), "SIGHUP");
        // Ignored: raising it does not end the test process.
        // SAFETY: raising a signal whose disposition is SIG_IGN.
        unsafe { libc::raise(libc::SIGXFSZ) };
    }

    #[test]
    fn every_stop_signal_has_its_status_and_line() {
        assert_eq!(exit_code_of(libc::SIGINT), 130);
        assert_eq!(exit_code_of(libc::SIGTERM), 130);
        assert_eq!(exit_code_of(libc::SIGHUP), 129);
        for (sig, name) in [(libc::SIGINT, "SIGINT"), (libc::SIGTERM, "SIGTERM")] {
            let line = String::from_utf8_lossy(unhandled_message(sig)).into_owned();
            assert!(line.contains(name) && line.ends_with('\n'), "{line}");
        }
    }
}
