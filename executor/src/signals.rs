//! The signals that stop a run: SIGINT (Ctrl-C), SIGTERM and SIGHUP (a closed terminal,
//! `kill -HUP`). Each sets the caller's stop flag, so the loop that reads it stops the
//! agents and writes the report; the last one received gives the exit status (129 after
//! SIGHUP, 130 after SIGINT or SIGTERM).

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

use anyhow::Context;

/// Signals that stop a run, handled alike.
pub const STOP_SIGNALS: [i32; 3] = [libc::SIGINT, libc::SIGTERM, libc::SIGHUP];

/// The last stop signal received (0: none).
fn last() -> &'static Arc<AtomicUsize> {
    static LAST: OnceLock<Arc<AtomicUsize>> = OnceLock::new();
    LAST.get_or_init(|| Arc::new(AtomicUsize::new(0)))
}

/// Makes every stop signal set `stop` (instead of ending the process at once).
pub fn install(stop: &Arc<AtomicBool>) -> anyhow::Result<()> {
    for sig in STOP_SIGNALS {
        signal_hook::flag::register(sig, Arc::clone(stop))
            .and_then(|_| signal_hook::flag::register_usize(sig, Arc::clone(last()), sig as usize))
            .with_context(|| format!("installing the handler of signal {sig}"))?;
    }
    Ok(())
}

/// The last stop signal received, if any.
pub fn received() -> Option<i32> {
    match last().load(Ordering::Relaxed) {
        0 => None,
        sig => Some(sig as i32),
    }
}

/// Exit status of a run a stop signal ended: 129 after SIGHUP, as a shell reports a
/// process SIGHUP killed; 130 after SIGINT and SIGTERM, as the guide has always said.
pub fn interrupted_exit_code() -> i32 {
    match received() {
        Some(libc::SIGHUP) => 128 + libc::SIGHUP,
        _ => 130,
    }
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
    fn sighup_sets_the_stop_flag_and_gives_129() {
        let stop = Arc::new(AtomicBool::new(false));
        install(&stop).unwrap();
        // SAFETY: raising a signal whose handler was just installed.
        unsafe { libc::raise(libc::SIGHUP) };
        assert!(stop.load(Ordering::Relaxed));
        assert_eq!(received(), Some(libc::SIGHUP));
        assert_eq!(interrupted_exit_code(), 129);
        assert_eq!(received_name(), "SIGHUP");
    }
}
