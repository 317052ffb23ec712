//! Shared by the real-time test binaries: one lock so that tests starting SCHED_FIFO
//! processes run one at a time, whatever runs them (nextest, cargo test, two checkouts).

use std::os::fd::AsRawFd;

/// Holds `/tmp/phalanx-test.lock` (the lock the channels process tests take too).
pub struct ProcessLock(#[allow(dead_code)] std::fs::File);

/// Blocks until this test is the only one running real-time processes.
pub fn process_lock() -> ProcessLock {
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open("/tmp/phalanx-test.lock")
        .expect("open /tmp/phalanx-test.lock");
    // SAFETY: a valid open fd; flock blocks until the lock is ours, and the lock goes
    // with the fd when the guard drops.
    let rc = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) };
    assert_eq!(rc, 0, "flock /tmp/phalanx-test.lock");
    ProcessLock(f)
}
