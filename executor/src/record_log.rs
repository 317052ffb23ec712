//! Append-only logs of fixed-size records in a shared file mapping.
//!
//! An agent process writes each record straight into a file mapped `MAP_SHARED` and
//! pre-faulted before the loop: one memory copy and a counter store per record, no system
//! call, no allocation. Because the pages belong to the file, the records survive the
//! process: after a SIGKILL the launcher still reads every record counted as complete.
//!
//! Layout: a 64-byte header (magic, record size, capacity, count) and then the records.
//! The count is stored with release ordering after each record is complete, and read
//! with acquire ordering, so a reader never sees a half-written record.

use std::fs::OpenOptions;
use std::marker::PhantomData;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::Context;

const MAGIC: u64 = 0x5048_584c_4f47_0001; // "PHXLOG" v1
const HEADER: usize = 64;

#[repr(C)]
struct Header {
    magic: u64,
    record_size: u64,
    capacity: u64,
    count: AtomicU64,
}

/// The writing side: owned by one agent process.
pub struct RecordLog<T: Copy> {
    base: *mut u8,
    bytes: usize,
    capacity: usize,
    count: usize,
    _t: PhantomData<T>,
}

// The mapping is owned by this value alone; moving it to another thread is sound.
unsafe impl<T: Copy> Send for RecordLog<T> {}

impl<T: Copy> RecordLog<T> {
    /// Creates `path` with room for `capacity` records, maps it and touches every page.
    pub fn create(path: &Path, capacity: usize) -> anyhow::Result<RecordLog<T>> {
        let capacity = capacity.max(1);
        let bytes = HEADER + capacity * size_of::<T>();
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)
            .with_context(|| format!("creating record log {}", path.display()))?;
        file.set_len(bytes as u64)
            .with_context(|| format!("sizing record log {} to {bytes} bytes", path.display()))?;
        use std::os::fd::AsRawFd;
        // SAFETY: a fresh shared mapping of a file we just sized; checked for MAP_FAILED.
        let base = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                bytes,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED | libc::MAP_POPULATE,
                file.as_raw_fd(),
                0,
            )
        };
        anyhow::ensure!(
            base != libc::MAP_FAILED,
            "mapping record log {}: {}",
            path.display(),
            std::io::Error::last_os_error()
        );
        let base = base.cast::<u8>();
        // Touch every page now, so the loop never takes a page fault here.
        for off in (0..bytes).step_by(4096) {
            // SAFETY: off < bytes, inside the mapping.
            unsafe { base.add(off).write_volatile(0) };
        }
        // SAFETY: the header fits the mapping, which is page-aligned.
        unsafe {
            let h = base.cast::<Header>();
            (*h).magic = MAGIC;
            (*h).record_size = size_of::<T>() as u64;
            (*h).capacity = capacity as u64;
            (*h).count.store(0, Ordering::Release);
        }
        Ok(RecordLog {
            base,
            bytes,
            capacity,
            count: 0,
            _t: PhantomData,
        })
    }

    /// Appends a record; false (and nothing written) when the log is full.
    pub fn push(&mut self, record: T) -> bool {
        if self.count >= self.capacity {
            return false;
        }
        // SAFETY: count < capacity, so the slot lies inside the mapping; the records area
        // starts at a 64-byte offset, aligned for any record type used here.
        unsafe {
            let slot = self
                .base
                .add(HEADER + self.count * size_of::<T>())
                .cast::<T>();
            slot.write(record);
            self.count += 1;
            (*self.base.cast::<Header>())
                .count
                .store(self.count as u64, Ordering::Release);
        }
        true
    }
}

impl<T: Copy> Drop for RecordLog<T> {
    fn drop(&mut self) {
        // SAFETY: unmapping our own mapping once.
        unsafe { libc::munmap(self.base.cast(), self.bytes) };
    }
}

/// Reads every complete record of a log written by this same program.
pub fn read_log<T: Copy>(path: &Path) -> anyhow::Result<Vec<T>> {
    let bytes =
        std::fs::read(path).with_context(|| format!("reading record log {}", path.display()))?;
    anyhow::ensure!(
        bytes.len() >= HEADER,
        "record log {} is shorter than its header",
        path.display()
    );
    let word = |i: usize| u64::from_ne_bytes(bytes[i * 8..i * 8 + 8].try_into().expect("8 bytes"));
    anyhow::ensure!(
        word(0) == MAGIC,
        "{} is not a record log of this version",
        path.display()
    );
    anyhow::ensure!(
        word(1) == size_of::<T>() as u64,
        "record log {} holds {}-byte records, expected {}",
        path.display(),
        word(1),
        size_of::<T>()
    );
    let count = word(3).min(word(2)) as usize;
    let available = (bytes.len() - HEADER) / size_of::<T>();
    let count = count.min(available);
    let mut out = Vec::with_capacity(count);
    for i in 0..count {
        // SAFETY: the bytes were written as a `T` by `RecordLog::push` of this program, and
        // the offset lies inside the buffer; read_unaligned since Vec<u8> is byte-aligned.
        let v = unsafe {
            bytes
                .as_ptr()
                .add(HEADER + i * size_of::<T>())
                .cast::<T>()
                .read_unaligned()
        };
        out.push(v);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Clone, Copy, Debug, PartialEq)]
    #[repr(C)]
    struct Rec {
        a: u64,
        b: f64,
        c: bool,
    }

    #[test]
    fn records_survive_the_writer_and_a_full_log_refuses_more() {
        let path = std::env::temp_dir().join(format!("phalanx-log-test-{}", std::process::id()));
        {
            let mut log = RecordLog::<Rec>::create(&path, 3).unwrap();
            for i in 0..3 {
                assert!(log.push(Rec {
                    a: i,
                    b: i as f64 * 0.5,
                    c: i % 2 == 0
                }));
            }
            assert!(!log.push(Rec {
                a: 9,
                b: 9.0,
                c: false
            }));
        }
        let back: Vec<Rec> = read_log(&path).unwrap();
        assert_eq!(
            back,
            vec![
                Rec {
                    a: 0,
                    b: 0.0,
                    c: true
                },
                Rec {
                    a: 1,
                    b: 0.5,
                    c: false
                },
                Rec {
                    a: 2,
                    b: 1.0,
                    c: true
                }
            ]
        );
        assert!(
            read_log::<u8>(&path)
                .unwrap_err()
                .to_string()
                .contains("byte records")
        );
        let _ = std::fs::remove_file(&path);
    }
}
