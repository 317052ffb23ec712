//! What the tests of a streamed simulation against the same simulation held whole share:
//! every file of an output directory, and a reproducible CPU clock.

use std::collections::BTreeMap;
use std::path::Path;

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
