//! `histograms.hlog` written interval by interval from the values each interval recorded:
//! hdrhistogram's interval log format, each histogram in its V2 encoding (byte for byte
//! hdrhistogram's own) inside a zlib stream, as its V2 deflate serializer writes them. The
//! log's lines are those of hdrhistogram's writer but for the zlib stream, which here
//! holds the encoding in stored (uncompressed) deflate blocks; every zlib reader, hence
//! every HdrHistogram log reader, reads it (tested with hdrhistogram's).
//!
//! A long run's log holds one histogram per agent, metric and interval (a 4000 s run at
//! 1 s intervals about 100 k). Through [`hdrhistogram::Histogram`] each of them clears,
//! walks and encodes the whole counts array (about 25 k buckets) and starts a new zlib
//! compressor (about 300 kB zeroed, then Huffman tables built for a few dozen bytes); here
//! an interval keeps only its few values and encodes the buckets they fall in, and the
//! encoding is stored, not compressed: an encoding is a few dozen bytes, which deflate
//! shrinks by a quarter (the log is about a fifth larger) at about half of all the CPU that
//! `phalanx simulate` spends writing its files.

use std::io;
use std::time::Duration;

use base64::Engine as _;
use hdrhistogram::Histogram;
use hdrhistogram::serialization::interval_log::IntervalLogWriterBuilder;

use crate::ReportError;
use crate::recorder::{HIGHEST_NS, LateClass, LateClasses, Metric, SIGFIG, new_histogram, tag};

/// The log's comment where each interval is one of the run's.
pub(crate) const INTERVALS_COMMENT: &str = "phalanx: one tag per agent and metric (a<agent>.<metric>), values in ns; interval start times are seconds since the run's t0";

/// The cookie of a V2 histogram, and of a V2 deflate-compressed one.
const V2_COOKIE: u32 = 0x1c84_9303 | 0x10;
const V2_COMPRESSED_COOKIE: u32 = 0x1c84_9304 | 0x10;
/// Values below 2^11 have a bucket each (3 significant digits from a lowest value of 1);
/// above, each power of two has 1024 buckets.
const SUB_BUCKET_BITS: u32 = 11;
const SUB_BUCKET_HALF_BITS: u32 = SUB_BUCKET_BITS - 1;

/// The counts-array index of `value` in a histogram of [`new_histogram`]'s bounds.
fn index_for(value: u64) -> usize {
    let bucket = (64 - SUB_BUCKET_BITS) - (value | ((1 << SUB_BUCKET_BITS) - 1)).leading_zeros();
    let sub_bucket = (value >> bucket) as usize;
    ((bucket as usize + 1) << SUB_BUCKET_HALF_BITS) + sub_bucket - (1 << SUB_BUCKET_HALF_BITS)
}

/// LEB128-64b9B, as hdrhistogram's V2 encoding writes a number.
fn varint(out: &mut Vec<u8>, v: u64) {
    for n in 0..8 {
        if v >> (7 * (n + 1)) == 0 {
            out.push((v >> (7 * n)) as u8);
            return;
        }
        out.push(0x80 | ((v >> (7 * n)) & 0x7f) as u8);
    }
    out.push((v >> 56) as u8);
}

fn zig_zag(n: i64) -> u64 {
    ((n << 1) ^ (n >> 63)) as u64
}

/// The buckets of `sorted` (values within the bounds, in increasing order): each one's
/// counts-array index and how many of the values fall in it, in index order.
fn buckets_of(sorted: &[u64]) -> impl Iterator<Item = (usize, u64)> + '_ {
    let mut i = 0;
    std::iter::from_fn(move || {
        let index = index_for(*sorted.get(i)?);
        let start = i;
        while i < sorted.len() && index_for(sorted[i]) == index {
            i += 1;
        }
        Some((index, (i - start) as u64))
    })
}

/// The V2 encoding of a histogram of [`new_histogram`]'s bounds whose non-empty buckets
/// are `buckets` (counts-array index and count, in index order, at least one), into `out`.
fn encode_v2(buckets: impl Iterator<Item = (usize, u64)>, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&V2_COOKIE.to_be_bytes());
    out.extend_from_slice(&0u32.to_be_bytes()); // the payload length, below
    out.extend_from_slice(&0u32.to_be_bytes()); // normalizing index offset
    out.extend_from_slice(&u32::from(SIGFIG).to_be_bytes());
    out.extend_from_slice(&1u64.to_be_bytes());
    out.extend_from_slice(&HIGHEST_NS.to_be_bytes());
    out.extend_from_slice(&1.0f64.to_be_bytes());
    let header = out.len();
    // Counts of the buckets in index order; a run of more than one empty bucket is written
    // as minus its length, a single one as a count of 0.
    let mut next = 0;
    for (index, count) in buckets {
        match index - next {
            0 => {}
            1 => varint(out, zig_zag(0)),
            zeros => varint(out, zig_zag(-(zeros as i64))),
        }
        varint(out, zig_zag(count as i64));
        next = index + 1;
    }
    let payload = (out.len() - header) as u32;
    out[4..8].copy_from_slice(&payload.to_be_bytes());
}

/// Where an interval's histograms go: the log itself, or a batch for the thread writing it.
pub(crate) trait HistogramSink {
    /// One interval histogram of `values` (clamped to the bounds; reordered), tagged
    /// `tag`, starting `start` after the base time and lasting `length`.
    fn histogram(
        &mut self,
        tag: &str,
        start: Duration,
        length: Duration,
        values: &mut [u64],
    ) -> io::Result<()>;
}

impl<W: io::Write> HistogramSink for HlogWriter<W> {
    /// Writes the log's line of the histogram (values sorted here).
    fn histogram(
        &mut self,
        tag: &str,
        start: Duration,
        length: Duration,
        values: &mut [u64],
    ) -> io::Result<()> {
        let Some(&max) = values.iter().max() else {
            return Ok(());
        };
        values.sort_unstable();
        encode_v2(buckets_of(values), &mut self.raw);
        let shown_max = if max == 0 {
            0
        } else {
            self.template.highest_equivalent(max)
        };
        self.write_line(tag, start, length, shown_max)
    }
}

/// Histograms kept for the log's writer thread.
pub(crate) type HistogramBatch = Vec<(String, Duration, Duration, Vec<u64>)>;

impl HistogramSink for HistogramBatch {
    fn histogram(
        &mut self,
        tag: &str,
        start: Duration,
        length: Duration,
        values: &mut [u64],
    ) -> io::Result<()> {
        self.push((tag.to_string(), start, length, values.to_vec()));
        Ok(())
    }
}

/// The interval log of a run, written to `W` one histogram at a time.
pub(crate) struct HlogWriter<W> {
    out: W,
    /// Answers the bucket questions (highest equivalent value) the log's max column needs.
    template: Histogram<u64>,
    raw: Vec<u8>,
    packed: Vec<u8>,
    line: String,
}

impl<W: io::Write> HlogWriter<W> {
    /// Writes the log's header (`comment`, base time and value divisor) to `out`.
    pub(crate) fn begin(mut out: W, comment: &str) -> Result<Self, ReportError> {
        let fail = |e: io::Error| ReportError::Histogram {
            tag: String::new(),
            message: e.to_string(),
        };
        let mut header = Vec::new();
        let mut serializer = hdrhistogram::serialization::V2DeflateSerializer::new();
        IntervalLogWriterBuilder::new()
            .add_comment(comment)
            .with_base_time(std::time::UNIX_EPOCH)
            .with_max_value_divisor(1000.0)
            .begin_log_with(&mut header, &mut serializer)
            .map_err(fail)?;
        out.write_all(&header).map_err(fail)?;
        Ok(HlogWriter {
            out,
            template: new_histogram(),
            raw: Vec::new(),
            packed: Vec::new(),
            line: String::new(),
        })
    }

    /// The log's line of the histogram encoded in `raw`, whose highest equivalent value is
    /// `shown_max`.
    fn write_line(
        &mut self,
        tag: &str,
        start: Duration,
        length: Duration,
        shown_max: u64,
    ) -> io::Result<()> {
        pack_v2_deflate(&self.raw, &mut self.packed);
        self.line.clear();
        self.line.push_str("Tag=");
        self.line.push_str(tag);
        for thousandths in [
            milli_of_ns(start.as_nanos()),
            milli_of_ns(length.as_nanos()),
            thousandths(shown_max),
        ] {
            self.line.push(',');
            push_milli(&mut self.line, thousandths);
        }
        self.line.push(',');
        base64::engine::general_purpose::STANDARD.encode_string(&self.packed, &mut self.line);
        self.line.push('\n');
        self.out.write_all(self.line.as_bytes())
    }

    pub(crate) fn into_inner(self) -> W {
        self.out
    }
}

/// A duration of `ns` in thousandths of a second, rounded as `{:.3}` rounds the seconds
/// `secs + nanos / 1e9` (the float's exact value to the nearest, ties to even); None near a
/// tie, where only the float formatter knows the side.
fn milli_of_ns(ns: u128) -> Result<u64, f64> {
    let (whole, rest) = ((ns / 1_000_000) as u64, ns % 1_000_000);
    if rest.abs_diff(500_000) <= 1_000 || whole >= 1 << 40 {
        let secs = (ns / 1_000_000_000) as f64 + (ns % 1_000_000_000) as f64 / 1e9;
        return Err(secs);
    }
    Ok(whole + u64::from(rest > 500_000))
}

/// `n / 1000.0` in thousandths (the log's maximum, ns shown in us): `{:.3}` of the
/// quotient gives `n` back unless its rounding moved it by a whole thousandth (2^50 and up).
fn thousandths(n: u64) -> Result<u64, f64> {
    if n < 1 << 50 {
        Ok(n)
    } else {
        Err(n as f64 / 1000.0)
    }
}

/// `{:.3}` of a number of thousandths (or of the float itself, `Err`), without the float
/// formatter for the first: the log has a line per agent, metric and interval.
fn push_milli(line: &mut String, thousandths: Result<u64, f64>) {
    use std::fmt::Write as _;
    match thousandths {
        Ok(m) => {
            let _ = write!(line, "{}.{:03}", m / 1000, m % 1000);
        }
        Err(x) => {
            let _ = write!(line, "{x:.3}");
        }
    }
}

/// One interval histogram of a log that [`write_interval_log`] writes.
#[derive(Clone, Copy, Debug)]
pub struct Interval<'h> {
    /// `a<agent>.<metric>`, as a run's log tags its histograms.
    pub tag: &'h str,
    /// After the log's base time.
    pub start: Duration,
    pub length: Duration,
    /// In ns, of [`new_histogram`]'s bounds or finer.
    pub histogram: &'h Histogram<u64>,
}

/// `histograms.hlog` at `path` (atomically) from histograms measured elsewhere, e.g. a
/// bench's rounds: what `phalanx compare` reads of a run, with `comment` saying what an
/// interval is. Each histogram's values are taken at their buckets' highest equivalent.
pub fn write_interval_log(
    path: &std::path::Path,
    comment: &str,
    intervals: &[Interval<'_>],
) -> Result<(), ReportError> {
    let mut log = HlogWriter::begin(Vec::new(), comment)?;
    let mut values = Vec::new();
    for i in intervals {
        values.clear();
        for v in i.histogram.iter_recorded() {
            let value = v.value_iterated_to().min(HIGHEST_NS);
            values.extend(std::iter::repeat_n(value, v.count_at_value() as usize));
        }
        log.histogram(i.tag, i.start, i.length, &mut values)
            .map_err(|e| ReportError::Histogram {
                tag: i.tag.to_string(),
                message: e.to_string(),
            })?;
    }
    crate::files::write_atomic(path, &log.into_inner())
}

/// `packed` := the V2 compressed form of the V2 encoding `raw`: its cookie, the length of
/// the zlib stream, and the stream, whose deflate blocks are stored ones.
fn pack_v2_deflate(raw: &[u8], packed: &mut Vec<u8>) {
    packed.clear();
    packed.extend_from_slice(&V2_COMPRESSED_COOKIE.to_be_bytes());
    packed.extend_from_slice(&0u32.to_be_bytes()); // the stream's length, below
    zlib_stored(raw, packed);
    let length = (packed.len() - 8) as u32;
    packed[4..8].copy_from_slice(&length.to_be_bytes());
}

/// Appends to `out` a zlib stream (RFC 1950) holding `data` in stored deflate blocks
/// (RFC 1951, section 3.2.4: each block its final flag, length and the length's
/// complement, then the bytes as they are), closed by the Adler-32 of `data`.
fn zlib_stored(data: &[u8], out: &mut Vec<u8>) {
    // Deflate with a 32 KiB window, the fastest level; 0x7801 is a multiple of 31.
    out.extend_from_slice(&[0x78, 0x01]);
    let mut blocks = data.chunks(usize::from(u16::MAX)).peekable();
    if data.is_empty() {
        out.extend_from_slice(&[1, 0, 0, 0xff, 0xff]);
    }
    while let Some(block) = blocks.next() {
        let last = blocks.peek().is_none();
        let len = block.len() as u16;
        out.push(u8::from(last));
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&(!len).to_le_bytes());
        out.extend_from_slice(block);
    }
    out.extend_from_slice(&adler2::adler32_slice(data).to_be_bytes());
}

/// A recorded value as [`crate::recorder::Tracked`] records it: negative ones as 0, those
/// above [`HIGHEST_NS`] as [`HIGHEST_NS`].
fn clamp(value_ns: i64) -> u64 {
    (value_ns.max(0) as u64).min(HIGHEST_NS)
}

/// The values one agent recorded in one interval, per metric in
/// [`crate::AgentRecorder::metrics`] order: what its interval histograms would hold.
#[derive(Clone, Debug)]
pub(crate) struct IntervalValues {
    agent: u32,
    classes: LateClasses,
    /// The senders of the per-edge metrics, in the recorder's order.
    edges: Vec<u32>,
    /// The 7 per-agent metrics, then age and transport of each edge.
    values: Vec<Vec<u64>>,
    /// As [`crate::AgentRecorder::without_phases`]: false leaves the phases out.
    phases: bool,
}

impl IntervalValues {
    pub(crate) fn new(agent: u32, edges: &[u32], classes: LateClasses) -> Self {
        IntervalValues {
            agent,
            classes,
            edges: edges.to_vec(),
            values: vec![Vec::new(); Metric::PER_AGENT.len() + 2 * edges.len()],
            phases: true,
        }
    }

    /// As [`crate::AgentRecorder::without_phases`].
    pub(crate) fn without_phases(mut self) -> Self {
        self.phases = false;
        self
    }

    fn edge_slot(&self, from: u32) -> Option<usize> {
        let e = self.edges.iter().position(|&f| f == from)?;
        Some(Metric::PER_AGENT.len() + 2 * e)
    }

    fn metric(&self, slot: usize) -> Metric {
        match slot.checked_sub(Metric::PER_AGENT.len()) {
            None => Metric::PER_AGENT[slot],
            Some(e) if e % 2 == 0 => Metric::Age {
                from: self.edges[e / 2],
            },
            Some(e) => Metric::Transport {
                from: self.edges[e / 2],
            },
        }
    }

    /// Writes the interval's non-empty histograms to `log` and clears them.
    pub(crate) fn write(
        &mut self,
        log: &mut impl HistogramSink,
        start: Duration,
        length: Duration,
    ) -> Result<(), ReportError> {
        for slot in 0..self.values.len() {
            if self.values[slot].is_empty() || (!self.phases && self.metric(slot).is_phase()) {
                self.values[slot].clear();
                continue;
            }
            let name = tag(self.agent, self.metric(slot));
            log.histogram(&name, start, length, &mut self.values[slot])
                .map_err(|e| ReportError::Histogram {
                    tag: name.clone(),
                    message: e.to_string(),
                })?;
            self.values[slot].clear();
        }
        Ok(())
    }
}

/// What the replay of a run's records calls: an agent's recorder over the whole run, or
/// the values of one interval for the log. The answers (late classes, over the bound)
/// are the recorder's; the interval's are not used.
pub(crate) trait Recording {
    fn agent(&self) -> u32;
    fn record_release(&mut self, lateness_ns: i64) -> LateClass;
    fn record_skipped_release(&mut self, lateness_ns: i64);
    fn record_compute(
        &mut self,
        wall: u64,
        law: u64,
        prediction: u64,
        observer: u64,
        executor: u64,
    );
    fn count_deadline_miss(&mut self);
    fn count_horizon_miss(&mut self);
    fn record_age(&mut self, from: u32, age_ns: i64) -> bool;
    fn record_transport(&mut self, from: u32, latency_ns: i64) -> LateClass;
    fn count_drop(&mut self, from: u32);
    fn count_rejection(&mut self, from: u32);
}

impl Recording for crate::AgentRecorder {
    fn agent(&self) -> u32 {
        crate::AgentRecorder::agent(self)
    }
    fn record_release(&mut self, lateness_ns: i64) -> LateClass {
        crate::AgentRecorder::record_release(self, lateness_ns)
    }
    fn record_skipped_release(&mut self, lateness_ns: i64) {
        crate::AgentRecorder::record_skipped_release(self, lateness_ns)
    }
    fn record_compute(
        &mut self,
        wall: u64,
        law: u64,
        prediction: u64,
        observer: u64,
        executor: u64,
    ) {
        crate::AgentRecorder::record_compute(self, wall, law, prediction, observer, executor)
    }
    fn count_deadline_miss(&mut self) {
        crate::AgentRecorder::count_deadline_miss(self)
    }
    fn count_horizon_miss(&mut self) {
        crate::AgentRecorder::count_horizon_miss(self)
    }
    fn record_age(&mut self, from: u32, age_ns: i64) -> bool {
        crate::AgentRecorder::record_age(self, from, age_ns)
    }
    fn record_transport(&mut self, from: u32, latency_ns: i64) -> LateClass {
        crate::AgentRecorder::record_transport(self, from, latency_ns)
    }
    fn count_drop(&mut self, from: u32) {
        crate::AgentRecorder::count_drop(self, from)
    }
    fn count_rejection(&mut self, from: u32) {
        crate::AgentRecorder::count_rejection(self, from)
    }
}

impl Recording for IntervalValues {
    fn agent(&self) -> u32 {
        self.agent
    }
    fn record_release(&mut self, lateness_ns: i64) -> LateClass {
        self.values[0].push(clamp(lateness_ns));
        self.classes.classify(lateness_ns)
    }
    fn record_skipped_release(&mut self, lateness_ns: i64) {
        self.values[0].push(clamp(lateness_ns));
    }
    /// As [`crate::AgentRecorder::record_compute`]: the executor's CPU only when measured.
    fn record_compute(
        &mut self,
        wall: u64,
        law: u64,
        prediction: u64,
        observer: u64,
        executor: u64,
    ) {
        let int = |v: u64| clamp(v.min(i64::MAX as u64) as i64);
        let total = law.saturating_add(prediction).saturating_add(observer);
        for (slot, v) in [
            (1, wall),
            (2, law),
            (3, prediction),
            (4, observer),
            (5, total),
        ] {
            self.values[slot].push(int(v));
        }
        if executor > 0 {
            self.values[6].push(int(executor));
        }
    }
    fn count_deadline_miss(&mut self) {}
    fn count_horizon_miss(&mut self) {}
    fn record_age(&mut self, from: u32, age_ns: i64) -> bool {
        if let Some(slot) = self.edge_slot(from) {
            self.values[slot].push(clamp(age_ns));
        }
        false
    }
    fn record_transport(&mut self, from: u32, latency_ns: i64) -> LateClass {
        if let Some(slot) = self.edge_slot(from) {
            self.values[slot + 1].push(clamp(latency_ns));
        }
        self.classes.classify(latency_ns)
    }
    fn count_drop(&mut self, _from: u32) {}
    fn count_rejection(&mut self, _from: u32) {}
}

#[cfg(test)]
mod tests {
    use hdrhistogram::serialization::interval_log::Tag;
    use hdrhistogram::serialization::{Serializer as _, V2DeflateSerializer, V2Serializer};

    use super::*;

    #[test]
    fn the_lines_numbers_are_what_the_float_formatter_writes() {
        let seconds = |ns: u128| (ns / 1_000_000_000) as f64 + (ns % 1_000_000_000) as f64 / 1e9;
        let mut ns: Vec<u128> = vec![0, 1, 499_999, 500_000, 500_001, 999_999, 1_000_000];
        ns.extend([1_000_500_000, 3_999_499_000, 86_400_000_000_000, 1 << 62]);
        // Seconds near and at ties, and a spread of everything else.
        let mut x: u128 = 12_345;
        for _ in 0..20_000 {
            x = (x * 6_364_136_223_846_793_005 + 1_442_695_040_888_963_407) % (1 << 64);
            ns.push(x % 10_000_000_000_000);
            ns.push((x % 100_000) * 1_000_000 + 500_000 + (x % 3_001) - 1_500);
        }
        for n in ns {
            let mut line = String::new();
            push_milli(&mut line, milli_of_ns(n));
            assert_eq!(line, format!("{:.3}", seconds(n)), "{n} ns");
        }
        for n in [
            0u64,
            1,
            999,
            1_000,
            1_234_567,
            (1 << 50) - 1,
            1 << 50,
            u64::MAX >> 8,
        ] {
            let mut line = String::new();
            push_milli(&mut line, thousandths(n));
            assert_eq!(line, format!("{:.3}", n as f64 / 1000.0), "{n}");
        }
    }

    /// Value sets of every shape: single values, zeros, the top of the range, runs.
    fn value_sets() -> Vec<Vec<u64>> {
        let mut sets = vec![
            vec![0],
            vec![1],
            vec![HIGHEST_NS],
            vec![0, 0, 2047, 2048, 4095, 4096],
        ];
        let mut x: u64 = 12_345;
        for round in 0..60u64 {
            let mut v = Vec::new();
            for i in 0..(round * 17 + 1) {
                x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                v.push(((x >> 20) % (1 + 10u64.pow(1 + (i % 10) as u32))).min(HIGHEST_NS));
            }
            sets.push(v);
        }
        sets
    }

    #[test]
    fn a_log_of_histograms_measured_elsewhere_reads_back_bucket_for_bucket() {
        let mut a = new_histogram();
        let mut b = new_histogram();
        for (i, v) in value_sets().concat().into_iter().enumerate() {
            if i % 2 == 0 {
                a.record(v).unwrap()
            } else {
                b.record(v).unwrap()
            }
        }
        let path = std::env::temp_dir().join(format!("hlog-elsewhere-{}.hlog", std::process::id()));
        let second = Duration::from_secs(1);
        let intervals = [
            Interval {
                tag: "a0.lateness",
                start: Duration::ZERO,
                length: second,
                histogram: &a,
            },
            Interval {
                tag: "a0.lateness",
                start: second,
                length: second,
                histogram: &b,
            },
        ];
        write_interval_log(&path, "test", &intervals).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let mut read = Vec::new();
        for entry in hdrhistogram::serialization::interval_log::IntervalLogIterator::new(&bytes) {
            if let Ok(hdrhistogram::serialization::interval_log::LogEntry::Interval(i)) = entry {
                let raw = base64::engine::general_purpose::STANDARD
                    .decode(i.encoded_histogram())
                    .unwrap();
                let h: Histogram<u64> = hdrhistogram::serialization::Deserializer::new()
                    .deserialize(&mut raw.as_slice())
                    .unwrap();
                assert_eq!(i.tag(), Tag::new("a0.lateness"));
                read.push((i.start_timestamp(), h));
            }
        }
        assert_eq!(read.len(), 2);
        for ((start, h), want) in read.iter().zip([&a, &b]) {
            assert_eq!(h.len(), want.len(), "at {start:?}");
            assert_eq!(h.max(), want.max());
            let got: Vec<_> = h
                .iter_recorded()
                .map(|v| (v.value_iterated_to(), v.count_at_value()))
                .collect();
            let want: Vec<_> = want
                .iter_recorded()
                .map(|v| (v.value_iterated_to(), v.count_at_value()))
                .collect();
            assert_eq!(got, want);
        }
    }

    #[test]
    fn the_v2_encoding_is_hdrhistograms() {
        let mut theirs = V2Serializer::new();
        for values in value_sets() {
            let mut h = new_histogram();
            values.iter().for_each(|&v| h.saturating_record(v));
            for &v in &values {
                assert_eq!(index_for(v), index_for(h.lowest_equivalent(v)));
            }
            let mut sorted = values.clone();
            sorted.sort_unstable();
            let (mut a, mut b) = (Vec::new(), Vec::new());
            encode_v2(buckets_of(&sorted), &mut a);
            theirs.serialize(&h, &mut b).unwrap();
            assert!(a == b, "{} values: the V2 bytes differ", values.len());
        }
    }

    #[test]
    fn the_log_is_hdrhistograms_line_for_line_and_its_reader_reads_every_histogram_back() {
        let mut mine = HlogWriter::begin(Vec::new(), INTERVALS_COMMENT).unwrap();
        let mut theirs = Vec::new();
        let mut serializer = V2DeflateSerializer::new();
        let mut recorded = Vec::new();
        {
            let mut log = IntervalLogWriterBuilder::new()
                .add_comment(INTERVALS_COMMENT)
                .with_base_time(std::time::UNIX_EPOCH)
                .with_max_value_divisor(1000.0)
                .begin_log_with(&mut theirs, &mut serializer)
                .unwrap();
            for (n, values) in value_sets().into_iter().enumerate() {
                let (start, length) = (
                    Duration::from_millis(n as u64 * 1500),
                    Duration::from_secs(1),
                );
                let mut h = new_histogram();
                values.iter().for_each(|&v| h.saturating_record(v));
                log.write_histogram(&h, start, length, Tag::new("a1.age_from_0"))
                    .unwrap();
                let mut v = values.clone();
                mine.histogram("a1.age_from_0", start, length, &mut v)
                    .unwrap();
                recorded.push(h);
            }
        }
        let mine = String::from_utf8(mine.into_inner()).unwrap();
        let theirs = String::from_utf8(theirs).unwrap();
        let (mine, theirs): (Vec<&str>, Vec<&str>) =
            (mine.lines().collect(), theirs.lines().collect());
        assert_eq!(mine.len(), theirs.len());
        let header = mine.len() - recorded.len();
        assert_eq!(mine[..header], theirs[..header], "the header");
        let mut reader = hdrhistogram::serialization::Deserializer::new();
        let payload = |line: &str| line.rsplit_once(',').unwrap().1.to_string();
        for ((m, t), h) in mine[header..].iter().zip(&theirs[header..]).zip(&recorded) {
            let fields = |line: &str| line.rsplit_once(',').unwrap().0.to_string();
            assert_eq!(fields(m), fields(t), "tag, start, length and max");
            let bytes = base64::engine::general_purpose::STANDARD
                .decode(payload(m))
                .unwrap();
            let back: Histogram<u64> = reader.deserialize(&mut bytes.as_slice()).unwrap();
            assert_eq!(&back, h, "{m}");
            assert_eq!(back.len(), h.len());
        }
    }

    #[test]
    fn a_recorders_histograms_over_the_whole_run_read_back_through_the_reader() {
        let mut r =
            crate::AgentRecorder::new(2, &[0, 1], LateClasses::for_period(20_000_000), 60_000_000);
        for i in 0..100 {
            r.record_release(i * 10_000);
            r.record_age(1, 30_000_000 + i);
        }
        let mut log = HlogWriter::begin(Vec::new(), INTERVALS_COMMENT).unwrap();
        for (metric, tracked) in r.metrics() {
            let mut values: Vec<u64> = tracked
                .hist
                .iter_recorded()
                .flat_map(|v| {
                    std::iter::repeat_n(v.value_iterated_to(), v.count_at_value() as usize)
                })
                .collect();
            log.histogram(
                &tag(2, metric),
                Duration::ZERO,
                Duration::from_secs(1),
                &mut values,
            )
            .unwrap();
        }
        let set = crate::hist::HistogramSet::from_hlog(&log.into_inner()).unwrap();
        let lateness = set.get(2, Metric::Lateness).unwrap();
        assert_eq!(lateness.len(), 100);
        assert_eq!(lateness, &r.metrics()[0].1.hist);
        assert_eq!(set.get(2, Metric::Age { from: 1 }).unwrap().len(), 100);
        assert!(set.get(2, Metric::Age { from: 0 }).is_none());
    }

    #[test]
    fn a_stored_zlib_stream_reads_back_whatever_its_length() {
        use std::io::Read as _;
        for len in [0usize, 1, 60, 65_535, 65_536, 200_000] {
            let data: Vec<u8> = (0..len).map(|i| (i * 7 % 251) as u8).collect();
            let mut stream = Vec::new();
            zlib_stored(&data, &mut stream);
            let mut back = Vec::new();
            flate2::read::ZlibDecoder::new(stream.as_slice())
                .read_to_end(&mut back)
                .unwrap();
            assert!(back == data, "{len} bytes");
        }
    }
}
