//! Bounded, crash-proof logs of fixed-size records.
//!
//! An agent process writes each record into a ring in a file mapped `MAP_SHARED` and
//! pre-faulted before the loop: one memory copy and a counter store per record, no system
//! call, no allocation. A flusher thread ([`LogFlusher`], off the real-time path) appends
//! what the ring holds to the log file every so often, so the memory of a log is its ring,
//! whatever the length of the run. Because the ring's pages belong to a file, records
//! survive the process: after a SIGKILL, [`read_log`] takes the flushed records from the
//! log file and the rest from the ring.
//!
//! Files, for a log at `path`: `path` holds a 64-byte header (magic, record size) and then
//! the flushed records; `path.ring` holds a 64-byte header (magic, record size, capacity,
//! records written, records flushed) and the ring. The writer never overwrites a record
//! that is not flushed yet (it counts the record as lost instead), so the ring always holds
//! every record from the flushed count on. Counts are stored with release ordering after
//! the record or the file write is complete, and read with acquire ordering.
//!
//! A ring may also live in anonymous memory only ([`RecordLog::in_memory`]): the flusher
//! thread then hands its records to an aggregator ([`Ring::take`]) instead of a file, so
//! that the loop records one small value and the histograms are filled off the hot path.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use anyhow::Context;

const MAGIC: u64 = 0x5048_584c_4f47_0002; // "PHXLOG" v2: a ring and a flushed file
const HEADER: usize = 64;

#[repr(C)]
struct RingHeader {
    magic: u64,
    record_size: u64,
    capacity: u64,
    /// Records written so far (the next one goes to slot `written % capacity`).
    written: AtomicU64,
    /// Records appended to the log file so far.
    flushed: AtomicU64,
}

/// The shared part of a log: the ring mapping and the file it is flushed to.
pub struct Ring {
    base: *mut u8,
    bytes: usize,
    capacity: usize,
    record_size: usize,
    /// The log file it is flushed to (None: an in-memory ring, read with [`Ring::take`]).
    file: Option<Mutex<File>>,
    path: PathBuf,
}

// The mapping lives as long as the `Ring`; the writer only writes slots at or after the
// written count, the flusher only reads slots before it, and both counts are atomics.
unsafe impl Send for Ring {}
unsafe impl Sync for Ring {}

impl Ring {
    fn header(&self) -> &RingHeader {
        // SAFETY: the mapping starts with a header written at creation, page-aligned.
        unsafe { &*self.base.cast::<RingHeader>() }
    }

    /// Appends every record written since the last flush to the log file. A failed write
    /// cuts the file back to its last whole flush, so it is retried from there.
    pub fn flush(&self) -> anyhow::Result<()> {
        let Some(file) = &self.file else {
            return Ok(());
        };
        let mut file = file
            .lock()
            .map_err(|_| anyhow::anyhow!("record log {}: a flush panicked", self.path.display()))?;
        let h = self.header();
        let written = h.written.load(Ordering::Acquire);
        let mut flushed = h.flushed.load(Ordering::Acquire);
        while flushed < written {
            // One contiguous run of slots: up to the end of the ring or the last record.
            let slot = (flushed % self.capacity as u64) as usize;
            let count = ((written - flushed) as usize).min(self.capacity - slot);
            // SAFETY: slots `slot..slot + count` lie inside the mapping; records before
            // `written` are complete and not overwritten before `flushed` passes them.
            let bytes = unsafe {
                std::slice::from_raw_parts(
                    self.base.add(HEADER + slot * self.record_size),
                    count * self.record_size,
                )
            };
            if let Err(e) = file.write_all(bytes) {
                let whole = (HEADER as u64) + flushed * self.record_size as u64;
                let _ = file.set_len(whole);
                return Err(e)
                    .with_context(|| format!("appending to record log {}", self.path.display()));
            }
            flushed += count as u64;
            h.flushed.store(flushed, Ordering::Release);
        }
        Ok(())
    }

    /// Hands every record written since the last call to `each`, oldest first, and frees
    /// their slots: the reading side of an in-memory ring (`T` must be the type its
    /// [`RecordLog`] writes).
    pub fn take<T: Copy>(&self, mut each: impl FnMut(&T)) {
        assert_eq!(
            size_of::<T>(),
            self.record_size,
            "ring {} holds records of another type",
            self.path.display()
        );
        let h = self.header();
        let written = h.written.load(Ordering::Acquire);
        let mut taken = h.flushed.load(Ordering::Acquire);
        while taken < written {
            let slot = (taken % self.capacity as u64) as usize;
            // SAFETY: the slot lies inside the mapping, at a 64-byte offset plus a multiple
            // of the record size (aligned as `RecordLog::push` wrote it); records before
            // `written` are complete and not overwritten before `flushed` passes them.
            let record = unsafe {
                self.base
                    .add(HEADER + slot * self.record_size)
                    .cast::<T>()
                    .read()
            };
            each(&record);
            taken += 1;
            h.flushed.store(taken, Ordering::Release);
        }
    }
}

impl Drop for Ring {
    fn drop(&mut self) {
        // SAFETY: unmapping our own mapping once, when no log or flusher holds it.
        unsafe { libc::munmap(self.base.cast(), self.bytes) };
    }
}

/// The writing side: owned by one agent process.
pub struct RecordLog<T: Copy> {
    ring: Arc<Ring>,
    written: u64,
    _t: PhantomData<T>,
}

fn ring_path(path: &Path) -> PathBuf {
    let mut p = path.as_os_str().to_owned();
    p.push(".ring");
    PathBuf::from(p)
}

/// A 64-byte header: magic and record size, then zeros.
fn file_header(record_size: usize) -> [u8; HEADER] {
    let mut h = [0u8; HEADER];
    h[..8].copy_from_slice(&MAGIC.to_ne_bytes());
    h[8..16].copy_from_slice(&(record_size as u64).to_ne_bytes());
    h
}

/// Creates, sizes and maps the ring file, touching every page.
fn map_ring(path: &Path, bytes: usize) -> anyhow::Result<*mut u8> {
    use std::os::fd::AsRawFd;
    let file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(true)
        .open(path)
        .with_context(|| format!("creating record ring {}", path.display()))?;
    file.set_len(bytes as u64)
        .with_context(|| format!("sizing record ring {} to {bytes} bytes", path.display()))?;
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
        "mapping record ring {}: {}",
        path.display(),
        std::io::Error::last_os_error()
    );
    Ok(touched(base.cast::<u8>(), bytes))
}

/// Maps `bytes` of anonymous memory for an in-memory ring, touching every page.
fn map_anonymous(bytes: usize) -> anyhow::Result<*mut u8> {
    // SAFETY: a fresh private anonymous mapping; checked for MAP_FAILED.
    let base = unsafe {
        libc::mmap(
            std::ptr::null_mut(),
            bytes,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_PRIVATE | libc::MAP_ANONYMOUS | libc::MAP_POPULATE,
            -1,
            0,
        )
    };
    anyhow::ensure!(
        base != libc::MAP_FAILED,
        "mapping an in-memory record ring of {bytes} bytes: {}",
        std::io::Error::last_os_error()
    );
    Ok(touched(base.cast::<u8>(), bytes))
}

/// Touches every page of a fresh mapping now, so the loop never takes a page fault there.
fn touched(base: *mut u8, bytes: usize) -> *mut u8 {
    for off in (0..bytes).step_by(4096) {
        // SAFETY: off < bytes, inside the mapping.
        unsafe { base.add(off).write_volatile(0) };
    }
    base
}

impl<T: Copy> RecordLog<T> {
    /// Creates the log at `path` with a ring of `capacity` records (its memory, whatever
    /// the run's length; a flusher must empty it faster than it fills).
    pub fn create(path: &Path, capacity: usize) -> anyhow::Result<RecordLog<T>> {
        let capacity = capacity.max(1);
        std::fs::write(path, file_header(size_of::<T>()))
            .with_context(|| format!("creating record log {}", path.display()))?;
        // Appending: after a failed write is cut back, the next one lands at the new end.
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .with_context(|| format!("opening record log {}", path.display()))?;
        let bytes = HEADER + capacity * size_of::<T>();
        let base = map_ring(&ring_path(path), bytes)?;
        Ok(Self::over(base, bytes, capacity, Some(file), path))
    }

    /// A ring of `capacity` records in anonymous memory, without a file: its reader
    /// empties it with [`Ring::take`] (a killed process leaves nothing of it). `name` says
    /// what it holds, in messages.
    pub fn in_memory(name: &str, capacity: usize) -> anyhow::Result<RecordLog<T>> {
        let capacity = capacity.max(1);
        let bytes = HEADER + capacity * size_of::<T>();
        let base = map_anonymous(bytes)?;
        Ok(Self::over(base, bytes, capacity, None, Path::new(name)))
    }

    /// The log over a fresh, page-aligned mapping of `bytes`: writes its header.
    fn over(
        base: *mut u8,
        bytes: usize,
        capacity: usize,
        file: Option<File>,
        path: &Path,
    ) -> RecordLog<T> {
        // SAFETY: the header fits the mapping, which is page-aligned.
        unsafe {
            let h = base.cast::<RingHeader>();
            (*h).magic = MAGIC;
            (*h).record_size = size_of::<T>() as u64;
            (*h).capacity = capacity as u64;
            (*h).written.store(0, Ordering::Release);
            (*h).flushed.store(0, Ordering::Release);
        }
        RecordLog {
            ring: Arc::new(Ring {
                base,
                bytes,
                capacity,
                record_size: size_of::<T>(),
                file: file.map(Mutex::new),
                path: path.to_path_buf(),
            }),
            written: 0,
            _t: PhantomData,
        }
    }

    /// The ring, for a [`LogFlusher`].
    pub fn ring(&self) -> Arc<Ring> {
        Arc::clone(&self.ring)
    }

    /// Appends a record; false (and nothing written) when the ring is full of records
    /// not flushed yet.
    pub fn push(&mut self, record: T) -> bool {
        self.push_all(std::slice::from_ref(&record))
    }

    /// Appends every record of `records` or none: false (and nothing written) when the
    /// ring has no room for all of them. The written count moves once, after the last,
    /// so a reader (or a killed writer's log) never sees part of them.
    pub fn push_all(&mut self, records: &[T]) -> bool {
        let h = self.ring.header();
        let capacity = self.ring.capacity as u64;
        let len = records.len() as u64;
        if self.written + len - h.flushed.load(Ordering::Acquire) > capacity {
            return false;
        }
        for (i, record) in records.iter().enumerate() {
            let slot = ((self.written + i as u64) % capacity) as usize;
            // SAFETY: slot < capacity lies inside the mapping; the records area starts at
            // a 64-byte offset, aligned for any record type used here; the slot is flushed
            // (the room was checked above).
            unsafe {
                self.ring
                    .base
                    .add(HEADER + slot * size_of::<T>())
                    .cast::<T>()
                    .write(*record);
            }
        }
        self.written += len;
        h.written.store(self.written, Ordering::Release);
        true
    }
}

/// A thread that flushes rings to their log files every `every`, at normal priority and
/// off the real-time path, then runs its `after_flush` work (the live table's
/// aggregation); [`LogFlusher::finish`] flushes what is left.
pub struct LogFlusher {
    rings: Vec<Arc<Ring>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl LogFlusher {
    /// Starts the thread. Call it before the caller switches to SCHED_FIFO or pins itself,
    /// so that the thread keeps the normal policy and every core.
    pub fn start(
        rings: Vec<Arc<Ring>>,
        every: Duration,
        mut after_flush: impl FnMut() + Send + 'static,
    ) -> anyhow::Result<LogFlusher> {
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (rings, stop) = (rings.clone(), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("log-flusher".into())
                .spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        // Parked rather than asleep: `finish` wakes it at once, so an
                        // agent's exit does not wait for the rest of a period of `every`.
                        std::thread::park_timeout(every);
                        for r in &rings {
                            // A failed flush is retried next time; `finish` reports it.
                            let _ = r.flush();
                        }
                        after_flush();
                    }
                })
                .context("starting the record flusher")?
        };
        Ok(LogFlusher {
            rings,
            stop,
            thread: Some(thread),
        })
    }

    /// Stops the thread and flushes every ring once more.
    pub fn finish(mut self) -> anyhow::Result<()> {
        self.stop_thread();
        self.rings.iter().try_for_each(|r| r.flush())
    }

    fn stop_thread(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

impl Drop for LogFlusher {
    fn drop(&mut self) {
        self.stop_thread();
    }
}

/// Checks a header's magic and record size.
fn check_header(path: &Path, bytes: &[u8], record_size: usize) -> anyhow::Result<()> {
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
        word(1) == record_size as u64,
        "record log {} holds {}-byte records, expected {}",
        path.display(),
        word(1),
        record_size
    );
    Ok(())
}

/// Reads record `i` of `bytes` laid out after a header.
fn record_at<T: Copy>(bytes: &[u8], i: usize) -> T {
    let at = HEADER + i * size_of::<T>();
    record_from(&bytes[at..at + size_of::<T>()])
}

/// The record whose bytes `bytes` holds.
fn record_from<T: Copy>(bytes: &[u8]) -> T {
    assert_eq!(bytes.len(), size_of::<T>(), "a record's bytes");
    // SAFETY: the bytes were written as a `T` by `RecordLog::push` of this program and are
    // exactly one `T` long (checked); read_unaligned since Vec<u8> is byte-aligned.
    unsafe { bytes.as_ptr().cast::<T>().read_unaligned() }
}

/// The complete records of a log written by this same program, one at a time and in the
/// order they were written: the flushed ones from the log file (read in chunks, so the
/// reader's memory is its chunk and the ring, whatever the length of the run), then the
/// rest from its ring (a killed writer's last records).
pub struct LogReader<T> {
    path: PathBuf,
    file: std::io::BufReader<File>,
    /// Records in the log file, and read from it so far.
    in_file: u64,
    read: u64,
    /// The ring's records, and the count written into it.
    ring: Vec<u8>,
    capacity: u64,
    written: u64,
    /// One record's bytes, read from the file.
    one: Vec<u8>,
    _t: PhantomData<T>,
}

impl<T: Copy> LogReader<T> {
    /// Opens the log at `path` and its ring, checking both headers and their counts.
    pub fn open(path: &Path) -> anyhow::Result<LogReader<T>> {
        use std::io::Read;
        let size = size_of::<T>();
        let mut file =
            File::open(path).with_context(|| format!("reading record log {}", path.display()))?;
        let mut header = [0u8; HEADER];
        let got = file
            .read(&mut header)
            .with_context(|| format!("reading record log {}", path.display()))?;
        check_header(path, &header[..got], size)?;
        let len = file
            .metadata()
            .with_context(|| format!("reading record log {}", path.display()))?
            .len();
        // A write cut short by a kill leaves part of a record: that record is still in the ring.
        let in_file = (len.saturating_sub(HEADER as u64)) / size as u64;
        let ring_file = ring_path(path);
        let reading = |e| {
            anyhow::Error::new(e).context(format!("reading record ring {}", ring_file.display()))
        };
        let mut ring_in = File::open(&ring_file).map_err(reading)?;
        let mut ring = vec![0u8; HEADER];
        let got = ring_in.read(&mut ring).map_err(reading)?;
        check_header(&ring_file, &ring[..got], size)?;
        let word =
            |i: usize| u64::from_ne_bytes(ring[i * 8..i * 8 + 8].try_into().expect("8 bytes"));
        let (capacity, written) = (word(2).max(1), word(3));
        let ring_len = ring_in.metadata().map_err(reading)?.len();
        let available = (ring_len.saturating_sub(HEADER as u64)) / size as u64;
        anyhow::ensure!(
            capacity <= available,
            "record ring {} is shorter than its capacity",
            ring_file.display()
        );
        anyhow::ensure!(
            written >= in_file && written - in_file <= capacity,
            "record log {} holds {in_file} records but its ring says {written} were written",
            path.display()
        );
        // Only a killed writer leaves records in the ring that the file lacks: then (and
        // only then) the ring is read, so a reader's memory is its buffer otherwise.
        if written > in_file {
            ring.resize(HEADER + capacity as usize * size, 0);
            ring_in.read_exact(&mut ring[HEADER..]).map_err(reading)?;
        }
        Ok(LogReader {
            path: path.to_path_buf(),
            file: std::io::BufReader::with_capacity(1 << 16, file),
            in_file,
            read: 0,
            ring,
            capacity,
            written,
            one: vec![0; size],
            _t: PhantomData,
        })
    }

    /// The last record of the log, if it holds any (read from the ring or the file's end).
    pub fn last_record(&mut self) -> anyhow::Result<Option<T>> {
        use std::io::{Read, Seek, SeekFrom};
        if self.written == 0 {
            return Ok(None);
        }
        let last = self.written - 1;
        if last >= self.in_file {
            return Ok(Some(record_at(&self.ring, (last % self.capacity) as usize)));
        }
        let size = size_of::<T>() as u64;
        let mut bytes = vec![0u8; size_of::<T>()];
        let file = self.file.get_mut();
        file.seek(SeekFrom::Start(HEADER as u64 + last * size))
            .and_then(|_| file.read_exact(&mut bytes))
            .and_then(|()| file.seek(SeekFrom::Start(HEADER as u64 + self.read * size)))
            .with_context(|| format!("reading record log {}", self.path.display()))?;
        Ok(Some(record_from(&bytes)))
    }
}

impl<T: Copy> Iterator for LogReader<T> {
    type Item = anyhow::Result<T>;

    fn next(&mut self) -> Option<anyhow::Result<T>> {
        use std::io::Read;
        if self.read >= self.written {
            return None;
        }
        let k = self.read;
        self.read += 1;
        if k >= self.in_file {
            return Some(Ok(record_at(&self.ring, (k % self.capacity) as usize)));
        }
        let record = self
            .file
            .read_exact(&mut self.one)
            .map(|()| record_from(&self.one));
        Some(record.with_context(|| format!("reading record log {}", self.path.display())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every complete record of the log at `path`.
    fn read_log<T: Copy>(path: &Path) -> anyhow::Result<Vec<T>> {
        LogReader::open(path)?.collect()
    }

    #[derive(Clone, Copy, Debug, PartialEq)]
    #[repr(C)]
    struct Rec {
        a: u64,
        b: f64,
        c: bool,
    }

    fn rec(i: u64) -> Rec {
        Rec {
            a: i,
            b: i as f64 * 0.5,
            c: i % 2 == 0,
        }
    }

    /// A record log of `capacity` records in a file of the temporary directory.
    fn temp_log(name: &str, capacity: usize) -> (PathBuf, RecordLog<Rec>) {
        let path = std::env::temp_dir().join(format!("phalanx-log-{name}-{}", std::process::id()));
        let log = RecordLog::<Rec>::create(&path, capacity).unwrap();
        (path, log)
    }

    fn remove(path: &Path) {
        let _ = std::fs::remove_file(path);
        let _ = std::fs::remove_file(ring_path(path));
    }

    #[test]
    fn a_ring_smaller_than_the_run_keeps_every_record_when_flushed() {
        let (path, mut log) = temp_log("flushed", 4);
        let ring = log.ring();
        for i in 0..10 {
            assert!(log.push(rec(i)), "record {i} refused");
            if i % 3 == 2 {
                ring.flush().unwrap();
            }
        }
        drop(log);
        let back: Vec<Rec> = read_log(&path).unwrap();
        assert_eq!(back, (0..10).map(rec).collect::<Vec<_>>());
        // The memory is the ring: 4 records, not 10.
        let ring_len = std::fs::metadata(ring_path(&path)).unwrap().len();
        assert_eq!(ring_len as usize, HEADER + 4 * size_of::<Rec>());
        remove(&path);
    }

    #[test]
    fn a_full_ring_refuses_records_until_flushed_and_never_overwrites() {
        let (path, mut log) = temp_log("full", 3);
        for i in 0..3 {
            assert!(log.push(rec(i)));
        }
        assert!(!log.push(rec(99)), "a full ring must refuse");
        log.ring().flush().unwrap();
        assert!(log.push(rec(3)));
        let back: Vec<Rec> = read_log(&path).unwrap();
        assert_eq!(back, (0..4).map(rec).collect::<Vec<_>>());
        assert!(
            read_log::<u8>(&path)
                .unwrap_err()
                .to_string()
                .contains("byte records")
        );
        remove(&path);
    }

    #[test]
    fn records_a_killed_writer_never_flushed_are_read_from_the_ring() {
        let (path, mut log) = temp_log("killed", 8);
        for i in 0..5 {
            log.push(rec(i));
        }
        log.ring().flush().unwrap();
        for i in 5..9 {
            log.push(rec(i));
        }
        // No final flush, as after a SIGKILL; and a flush cut short in the middle of a
        // record leaves a partial record in the file, which the ring still holds.
        std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap()
            .write_all(&[7u8; 5])
            .unwrap();
        std::mem::forget(log);
        let back: Vec<Rec> = read_log(&path).unwrap();
        assert_eq!(back, (0..9).map(rec).collect::<Vec<_>>());
        remove(&path);
    }

    #[test]
    fn an_in_memory_ring_hands_each_record_once_to_its_reader_and_then_has_room() {
        let mut log = RecordLog::<Rec>::in_memory("test ring", 4).unwrap();
        let ring = log.ring();
        let mut seen = Vec::new();
        for i in 0..10 {
            assert!(log.push(rec(i)), "record {i} refused");
            if i % 4 == 3 {
                ring.take(|r: &Rec| seen.push(*r));
            }
        }
        // 8 and 9 wait in the ring: two more fill it, and the next is refused.
        assert!(log.push(rec(10)) && log.push(rec(11)));
        assert!(!log.push(rec(12)), "a full ring must refuse");
        ring.take(|r: &Rec| seen.push(*r));
        ring.take(|r: &Rec| seen.push(*r));
        assert_eq!(seen, (0..12).map(rec).collect::<Vec<_>>());
        // A file flush of an in-memory ring has nothing to do.
        ring.flush().unwrap();
    }

    #[test]
    fn the_flusher_empties_rings_while_the_writer_runs_and_at_the_end() {
        let (path, mut log) = temp_log("flusher", 16);
        let flusher = LogFlusher::start(vec![log.ring()], Duration::from_millis(1), || {}).unwrap();
        let mut refused = 0;
        for i in 0..200 {
            while !log.push(rec(i)) {
                refused += 1;
                std::thread::sleep(Duration::from_millis(1));
                assert!(refused < 10_000, "the flusher never emptied the ring");
            }
        }
        flusher.finish().unwrap();
        let back: Vec<Rec> = read_log(&path).unwrap();
        assert_eq!(back, (0..200).map(rec).collect::<Vec<_>>());
        let in_file = std::fs::metadata(&path).unwrap().len() as usize;
        assert_eq!(in_file, HEADER + 200 * size_of::<Rec>());
        remove(&path);
    }

    #[test]
    fn finishing_the_flusher_does_not_wait_out_its_period() {
        let (path, mut log) = temp_log("flusher-finish", 16);
        let flusher = LogFlusher::start(vec![log.ring()], Duration::from_secs(60), || {}).unwrap();
        assert!(log.push(rec(1)));
        let started = std::time::Instant::now();
        flusher.finish().unwrap();
        // A thread asleep for its period would take the full minute.
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "{:?}",
            started.elapsed()
        );
        assert_eq!(read_log::<Rec>(&path).unwrap(), vec![rec(1)]);
        remove(&path);
    }
}
