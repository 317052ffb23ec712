//! What the tests of a streamed simulation against the same simulation held whole share:
//! their output directories, every file of one, the comparison, and a reproducible CPU
//! clock.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `<temp>/<prefix>-<pid>-<name>`, removed if it is there: an output directory to be made.
pub fn out_dir(prefix: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("{prefix}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The files every model's simulation writes.
pub const SIMULATION_FILES: [&str; 7] = [
    "trajectories.csv",
    "packets.csv",
    "events.csv",
    "metrics.csv",
    "histograms.hlog",
    "summary.json",
    "report.html",
];

/// Asserts that `held` and `streamed` hold the same files, [`SIMULATION_FILES`] and
/// `also` among them, byte for byte (`case` says which case differed), and returns those
/// of `held`.
pub fn assert_same_files(
    held: &Path,
    streamed: &Path,
    also: &[&str],
    case: &str,
) -> BTreeMap<String, Vec<u8>> {
    let (a, b) = (files_of(held), files_of(streamed));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for name in SIMULATION_FILES.iter().chain(also) {
        assert!(a.contains_key(*name), "{name} is written");
    }
    for (name, bytes) in &a {
        assert!(*bytes == b[name], "{name} differs ({case})");
    }
    a
}

/// Every file below `dir` (`hgrm/` included) but the hidden ones (a run's claim), by its
/// path relative to `dir`, with its bytes.
pub fn files_of(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    for e in std::fs::read_dir(dir)
        .expect("an output directory")
        .map(|e| e.expect("an entry"))
    {
        let name = e.file_name().to_string_lossy().into_owned();
        if e.path().is_dir() {
            for (inner, bytes) in files_of(&e.path()) {
                files.insert(format!("{name}/{inner}"), bytes);
            }
        } else if !name.starts_with('.') {
            files.insert(name, std::fs::read(e.path()).expect("a readable file"));
        }
    }
    files
}

/// A CPU clock that advances by an uneven but reproducible step at each read, so that
/// two simulations record the same CPU times and the histograms hold real spreads.
#[derive(Default)]
pub struct Ticks(std::cell::Cell<u64>);

impl agents::instrument::CpuClock for Ticks {
    fn now_ns(&self) -> u64 {
        let t = self.0.get();
        self.0.set(t + 300 + (t.wrapping_mul(7919) >> 3) % 4000);
        t
    }
}
