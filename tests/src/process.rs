//! One lock for the tests that start real-time processes, whatever runs them (nextest,
//! `cargo test`, two checkouts, several crates): they run one at a time; and what such a
//! test does with the processes it starts and the files they write.

use std::os::fd::AsRawFd;
use std::path::Path;
use std::time::{Duration, Instant};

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

/// A command line as a test writes it: the words of `line`, each `{}` the next of
/// `paths` (a path is one argument whatever it holds).
pub fn cli<'a>(line: &'a str, paths: &[&'a dyn AsRef<Path>]) -> Vec<&'a str> {
    let mut paths = paths.iter().copied();
    let words = line
        .split_whitespace()
        .map(|w| match w {
            "{}" => paths
                .next()
                .expect("a path for every {}")
                .as_ref()
                .to_str()
                .expect("a UTF-8 path"),
            w => w,
        })
        .collect();
    assert!(paths.next().is_none(), "a {{}} for every path");
    words
}

/// Children of a test, killed when the guard drops (when the test fails midway).
pub struct Children(pub Vec<std::process::Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Waits for `child` with a generous `limit`, killing it past the limit: whether it
/// succeeded, and its stderr (when piped).
pub fn wait_limited(child: &mut std::process::Child, limit: Duration) -> (bool, String) {
    let give_up = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            if let Some(mut e) = child.stderr.take() {
                let _ = std::io::Read::read_to_string(&mut e, &mut err);
            }
            return (status.success(), err);
        }
        if Instant::now() > give_up {
            let _ = child.kill();
            let _ = child.wait();
            return (false, "killed: still running past the limit".into());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The JSON file at `path`, which the code under test must have written.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{} not written: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// A real-time test's hold: [`process_lock`] and its fresh output directory (see it as a
/// `Path`), removed when the test passes and left for a look when it fails.
pub struct LockedDir {
    dir: std::path::PathBuf,
    _lock: ProcessLock,
}

/// Takes [`process_lock`], then makes `<prefix>-<name>-<pid>` as [`tmp_dir`] does.
pub fn locked_tmp_dir(prefix: &str, name: &str) -> LockedDir {
    let lock = process_lock();
    LockedDir {
        dir: tmp_dir(prefix, name),
        _lock: lock,
    }
}

impl std::ops::Deref for LockedDir {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.dir
    }
}

impl AsRef<Path> for LockedDir {
    fn as_ref(&self) -> &Path {
        &self.dir
    }
}

impl Drop for LockedDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}
