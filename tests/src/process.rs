//! One lock for the tests that start real-time processes, whatever runs them (nextest,
//! `cargo test`, two checkouts, several crates): they run one at a time.

use std::os::fd::AsRawFd;

/// The file every such test locks.
pub const LOCK_FILE: &str = "/tmp/phalanx-test.lock";

/// Holds [`LOCK_FILE`]; the lock goes with the file when the guard drops.
pub struct ProcessLock(#[allow(dead_code)] std::fs::File);

/// Blocks until this test is the only one running real-time processes.
pub fn process_lock() -> ProcessLock {
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(LOCK_FILE)
        .unwrap_or_else(|e| panic!("open {LOCK_FILE}: {e}"));
    // SAFETY: a valid open fd; flock blocks until the lock is ours, and the lock goes
    // with the fd when the guard drops.
    let rc = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) };
    assert_eq!(rc, 0, "flock {LOCK_FILE}");
    ProcessLock(f)
}

/// A fresh, empty directory `<prefix>-<name>-<pid>` in the temporary directory for one
/// test's outputs.
pub fn tmp_dir(prefix: &str, name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("{prefix}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("a temporary directory");
    d
}
