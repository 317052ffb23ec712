//! A run's outputs written while the run goes on: [`write_run_streamed`] hands the
//! producer a [`RunStream`] that takes records one at a time (it is a
//! [`Sink`](agents::runner::Sink) of the one sample loop) and streams them to
//! `trajectories.csv`, `packets.csv`, `events.csv` and `histograms.hlog`, with bounded
//! memory whatever the length of the run. Two threads beside the producer do the work, each
//! fed through a bounded channel: one merges the records in time order into the recorders
//! and the rows, the other formats and writes the files. The producer only copies each
//! record into a batch. The files are the ones [`crate::write_run`] writes from
//! the same records held in memory, byte for byte.
//!
//! Records must come roughly in time order, as the virtual-time simulator makes them: no
//! record is older than the newest instant seen minus [`StreamSetup::lag_ns`], and the
//! samples come in (time, agent) order. An interval of the histogram log is replayed once
//! that lag has passed its end; packets wait the same lag to be written in send order.
//! A record that breaks the lag is named as a failure of the files it would have changed.
//! `report.html` is drawn at the end from the plot series gathered (bounded) as the rows
//! went to the files.

use std::collections::BTreeMap;
use std::io::{self, Write};
use std::path::Path;
use std::sync::mpsc::{Receiver, SyncSender};

use agents::run_records::{
    AgeRecord, AgentInfo, AgentRecords, PacketFate, PacketRecord, RunRecords, SampleRecord,
};
use agents::runner::{Logged, Sink};

use crate::files::{self, AtomicFile, TrajectoryRow};
use crate::hlog::{HistogramBatch, HistogramSink as _, HlogWriter, INTERVALS_COMMENT};
use crate::meta::RunMeta;
use crate::report::SeriesBuilder;
use crate::run::{
    IntervalReplay, Outputs, Recorders, ReplaySetup, SampleStats, WriteOptions, agent_summaries,
    histogram_set, neighbours, packet_row_fate, packet_time, summarise, timeline, trajectory_row,
};
use crate::summary::RunSummary;
use crate::{FileFailure, ReportError};

/// What the stream must know before the first record.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamSetup {
    /// Every agent of the run, in order.
    pub agents: Vec<AgentInfo>,
    /// Per agent, the senders it receives from (its recorder's edges); senders never
    /// heard from are left out of the summary, as [`crate::write_run`] does.
    pub neighbours: Vec<Vec<u32>>,
    /// Per agent, the index of its last sample: `trajectories.csv` keeps it whatever
    /// `decimate`.
    pub last_k: Vec<Option<u64>>,
    /// No record comes later than this after the newest instant the stream has seen, ns
    /// (a packet is recorded when it becomes visible, up to the delay line's reach after
    /// it was sent).
    pub lag_ns: i64,
}

/// Runs `produce` with a [`RunStream`] into `dir` (created if missing) and then writes the
/// rest of the run's files; returns the summary (or the files that failed, with the
/// summary) and what `produce` returned. The files are those of [`crate::write_run_with`].
pub fn write_run_streamed<T>(
    dir: &Path,
    meta: &RunMeta,
    setup: StreamSetup,
    options: &WriteOptions,
    produce: impl FnOnce(&mut RunStream) -> T,
) -> (Result<RunSummary, ReportError>, T) {
    let to_caller = (
        options.summary_to_caller,
        options.timing_only,
        options.outcomes_only,
    );
    if options.outcomes_only {
        // No streamed file, so no writer: the merge keeps its own emptied batches. A job
        // per core already fills the machine, and a thread per run would only add its
        // start and its cold memory (an 840-run sweep took 40 % longer with the merge on a
        // thread of its own).
        let channel = WriterChannel::none();
        let mut stream = RunStream(Feed::Inline(Box::new(Merge::new(
            meta, setup, options, channel,
        ))));
        let value = produce(&mut stream);
        let RunStream(Feed::Inline(merge)) = stream else {
            unreachable!("the stream was made inline")
        };
        // Its problems say why streamed files may differ from the whole run's; there are
        // none here, and the summary's counts do not depend on the records' order.
        let (ended, _streamed_file_problems) = merge.end();
        return (ended.write(dir, meta, Vec::new(), to_caller), value);
    }
    let (log, log_error) =
        match HlogWriter::begin(StreamFile::create(dir, files::HLOG), INTERVALS_COMMENT) {
            Ok(log) => (Some(log), None),
            Err(e) => (None, Some(e.to_string())),
        };
    let mut files = Files {
        trajectories: (!options.timing_only)
            .then(|| StreamFile::create(dir, files::TRAJECTORIES_CSV)),
        packets: StreamFile::create(dir, files::PACKETS_CSV),
        events: StreamFile::create(dir, files::EVENTS_CSV),
        log,
        log_error,
        text: Vec::with_capacity(BATCH * 128),
    };
    if let Some(t) = files.trajectories.as_mut() {
        let _ = writeln!(t, "{}", files::TRAJECTORIES_HEADER);
    }
    let _ = writeln!(files.packets, "{}", files::PACKETS_HEADER);
    let _ = writeln!(files.events, "{}", files::EVENTS_HEADER);
    // The files are formatted and written by a thread of their own, off the loop's path;
    // the bounded channel keeps what waits for it bounded.
    let (to_writer, batches) = std::sync::mpsc::sync_channel::<Batch>(BATCHES_IN_FLIGHT);
    // The writer hands each emptied batch buffer back: the loop reuses it instead of
    // allocating a new one (and freeing on another thread) every batch.
    let (give_back, spares) = std::sync::mpsc::channel::<Spare>();
    std::thread::scope(|scope| {
        let writer = scope.spawn(move || {
            for batch in batches {
                if let Some(spare) = files.write(batch) {
                    let _ = give_back.send(spare);
                }
            }
            files
        });
        let channel = WriterChannel {
            to_writer: Some(to_writer),
            spares: Some(spares),
            spare_rows: Vec::new(),
            spare_packets: Vec::new(),
        };
        // The records are merged into the files and recorders on a thread of their own
        // too, so the producer (the simulator's loop, or the merge of a run's logs) only
        // copies each record into a batch.
        let merge = move || Merge::new(meta, setup, options, channel);
        let (ended, problems, value) = merge_on_a_thread(scope, merge, produce);
        let failures = match writer.join() {
            Ok(files) => files.finish(dir, &problems),
            Err(_) => Files::lost(dir, options.timing_only),
        };
        (ended.write(dir, meta, failures, to_caller), value)
    })
}

/// Runs `produce` with a stream whose records the merge that `merge` makes takes on a
/// thread of its own. The merge is made on that thread, so the producer starts at once
/// while the recorders' memory is allocated and first touched (their histograms are 200 kB
/// each: 3.3 ms of page faults for the default scenario's 25).
fn merge_on_a_thread<'scope, T>(
    scope: &'scope std::thread::Scope<'scope, '_>,
    merge: impl FnOnce() -> Merge + Send + 'scope,
    produce: impl FnOnce(&mut RunStream) -> T,
) -> (Ended, String, T) {
    let (to_merge, records) = std::sync::mpsc::sync_channel::<Vec<Record>>(RECORD_BATCHES);
    let (give_back, spares) = std::sync::mpsc::channel::<Vec<Record>>();
    let merger = scope.spawn(move || {
        let mut merge = merge();
        for mut batch in records {
            for r in batch.drain(..) {
                merge.apply(r);
            }
            let _ = give_back.send(batch);
        }
        merge.end()
    });
    let mut stream = RunStream(Feed::Thread {
        batch: Vec::with_capacity(RECORD_BATCH),
        to_merge,
        spares,
    });
    let value = produce(&mut stream);
    if let Feed::Thread {
        batch, to_merge, ..
    } = &mut stream.0
        && !batch.is_empty()
    {
        let _ = to_merge.send(std::mem::take(batch));
    }
    drop(stream);
    let (ended, problems) = merger
        .join()
        .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
    (ended, problems, value)
}

/// Writes every output of a run held whole into `dir` (created if missing) and returns
/// its summary: `summary.json`, `metrics.csv`, `events.csv`, `trajectories.csv`,
/// `packets.csv`, `reference.csv`, `histograms.hlog`, `hgrm/<tag>.hgrm` and `report.html`,
/// through the one stream of a run's files ([`write_run_streamed`]), the records fed in
/// time order. Each file is written atomically; when some fail the others
/// are still written and the error names every failed file (and carries the summary).
pub fn write_run(
    dir: &Path,
    meta: &RunMeta,
    records: &RunRecords,
) -> Result<RunSummary, ReportError> {
    write_records(dir, meta, records, &WriteOptions::default())
}

/// [`write_run`] with `options`.
pub(crate) fn write_records(
    dir: &Path,
    meta: &RunMeta,
    records: &RunRecords,
    options: &WriteOptions,
) -> Result<RunSummary, ReportError> {
    let instants = || (records.records.iter()).flat_map(|r| r.samples.iter().map(|s| s.t_ns));
    let (first, last) = (instants().min().unwrap_or(0), instants().max().unwrap_or(0));
    let setup = StreamSetup {
        agents: agent_infos(records),
        neighbours: records.records.iter().map(neighbours).collect(),
        last_k: (records.records.iter())
            .map(|r| r.samples.iter().map(|s| s.k).max())
            .collect(),
        // Held whole: nothing comes later than the run is long.
        lag_ns: (last - first).max(0) + 1_000_000_000,
    };
    let fill = (meta.plant_clock != "virtual").then(|| meta.period_ns().max(1));
    let (summary, ()) = write_run_streamed(dir, meta, setup, options, |s| {
        feed_in_order(s, records, fill)
    });
    summary
}

/// The facts of every agent with records (agents the records do not name get their index
/// as id and zeros).
fn agent_infos(records: &RunRecords) -> Vec<AgentInfo> {
    (0..records.records.len())
        .map(|i| {
            records.agents.get(i).cloned().unwrap_or(AgentInfo {
                id: i as u32,
                depth: 0,
                horizon: 0,
                offset_ns: 0,
                core: None,
                pid: None,
                priority: None,
            })
        })
        .collect()
}

/// Batches waiting for the writer thread, at most; and records per batch.
const BATCHES_IN_FLIGHT: usize = 16;
const BATCH: usize = 2048;

/// What the writer thread writes next.
enum Batch {
    Trajectories(Vec<TrajectoryRow>),
    Packets(Vec<PacketRecord>),
    /// One interval of every agent: its events in order and its histograms.
    Interval(Vec<files::EventRow>, HistogramBatch),
    /// The histograms could not be replayed: the log and events.csv are wrong.
    Failed(String),
}

/// A batch buffer the writer thread emptied, on its way back to the loop.
enum Spare {
    Rows(Vec<TrajectoryRow>),
    Packets(Vec<PacketRecord>),
}

/// The loop's end of the writer thread: batches go out, emptied buffers come back.
/// Without a writer ([`WriterChannel::none`], a run that writes no streamed file) each
/// batch is dropped at once and its buffer kept for the next.
struct WriterChannel {
    to_writer: Option<SyncSender<Batch>>,
    spares: Option<Receiver<Spare>>,
    spare_rows: Vec<Vec<TrajectoryRow>>,
    spare_packets: Vec<Vec<PacketRecord>>,
}

impl WriterChannel {
    fn none() -> WriterChannel {
        WriterChannel {
            to_writer: None,
            spares: None,
            spare_rows: Vec::new(),
            spare_packets: Vec::new(),
        }
    }

    fn send(&mut self, batch: Batch) {
        match (&self.to_writer, batch) {
            // A writer that stopped is found when it is joined; the files then say so.
            (Some(to_writer), batch) => {
                let _ = to_writer.send(batch);
            }
            (None, Batch::Trajectories(mut rows)) => {
                rows.clear();
                self.spare_rows.push(rows);
            }
            (None, Batch::Packets(mut packets)) => {
                packets.clear();
                self.spare_packets.push(packets);
            }
            (None, Batch::Interval(..) | Batch::Failed(_)) => {}
        }
    }

    /// Sorts the buffers the writer gave back so far.
    fn collect_spares(&mut self) {
        let Some(spares) = &self.spares else {
            return;
        };
        for spare in spares.try_iter() {
            match spare {
                Spare::Rows(v) => self.spare_rows.push(v),
                Spare::Packets(v) => self.spare_packets.push(v),
            }
        }
    }

    /// An empty buffer for the next batch of rows: one given back, or a new one.
    fn rows(&mut self) -> Vec<TrajectoryRow> {
        self.collect_spares();
        self.spare_rows
            .pop()
            .unwrap_or_else(|| Vec::with_capacity(BATCH))
    }

    /// An empty buffer for the next batch of packets: one given back, or a new one.
    fn packets(&mut self) -> Vec<PacketRecord> {
        self.collect_spares();
        self.spare_packets
            .pop()
            .unwrap_or_else(|| Vec::with_capacity(BATCH))
    }
}

/// Record batches waiting for the stream's thread, at most; and records per batch.
const RECORD_BATCHES: usize = 4;
const RECORD_BATCH: usize = 2048;

/// One record on its way to the stream's thread.
enum Record {
    Sample(SampleRecord),
    Packet(PacketRecord),
    /// A skipped release: `(agent, release_ns, lateness_ns)`.
    Skipped(u32, i64, i64),
    Age(AgeRecord),
}

/// The records of a run on their way to the files (see the module doc): the producer's
/// end.
pub struct RunStream(Feed);

/// Where a [`RunStream`]'s records go.
enum Feed {
    /// Straight into the merge, on the producer's thread.
    Inline(Box<Merge>),
    /// Copied into a batch; the batches go to the stream's thread, which merges them, and
    /// come back emptied to be reused.
    Thread {
        batch: Vec<Record>,
        to_merge: SyncSender<Vec<Record>>,
        spares: Receiver<Vec<Record>>,
    },
}

impl RunStream {
    /// One sample of one agent, in (time, agent) order.
    pub fn sample(&mut self, s: &SampleRecord) {
        self.push(Record::Sample(*s));
    }

    /// One packet received by agent `p.to`.
    pub fn packet(&mut self, p: &PacketRecord) {
        self.push(Record::Packet(*p));
    }

    /// A release agent `agent` skipped (a real clock: it woke `lateness_ns` after
    /// `release_ns`, past the next release), in time order with its samples: the producer
    /// fills the gaps between an agent's samples
    /// ([`crate::run::skipped_releases`]).
    pub fn skipped(&mut self, agent: u32, release_ns: i64, lateness_ns: i64) {
        self.push(Record::Skipped(agent, release_ns, lateness_ns));
    }

    /// The age of the packet agent `r.to` used at one of its samples.
    pub fn age(&mut self, r: &AgeRecord) {
        self.push(Record::Age(*r));
    }

    fn push(&mut self, r: Record) {
        match &mut self.0 {
            Feed::Inline(merge) => merge.apply(r),
            Feed::Thread {
                batch,
                to_merge,
                spares,
            } => {
                batch.push(r);
                if batch.len() == RECORD_BATCH {
                    flush(batch, to_merge, spares);
                }
            }
        }
    }
}

/// Hands `batch` to the stream's thread (a thread that stopped is found when it is
/// joined) and takes an emptied one back from `spares`, or a new one.
fn flush(
    batch: &mut Vec<Record>,
    to_merge: &SyncSender<Vec<Record>>,
    spares: &Receiver<Vec<Record>>,
) {
    let next = spares
        .try_recv()
        .unwrap_or_else(|_| Vec::with_capacity(RECORD_BATCH));
    let _ = to_merge.send(std::mem::replace(batch, next));
}

/// The streamed files, owned by the writer thread.
struct Files {
    /// None: the model writes its own ([`WriteOptions::timing_only`]).
    trajectories: Option<StreamFile>,
    packets: StreamFile,
    events: StreamFile,
    log: Option<HlogWriter<StreamFile>>,
    /// Why the log could not be begun, if it could not.
    log_error: Option<String>,
    /// The text of one batch of rows, reused.
    text: Vec<u8>,
}

impl Files {
    /// Writes `batch`; gives back its buffer, emptied, where it had one to reuse.
    fn write(&mut self, batch: Batch) -> Option<Spare> {
        match batch {
            Batch::Trajectories(mut rows) => {
                self.text.clear();
                for r in &rows {
                    files::push_trajectory_row(&mut self.text, r);
                }
                if let Some(t) = self.trajectories.as_mut() {
                    let _ = t.write_all(&self.text);
                }
                rows.clear();
                Some(Spare::Rows(rows))
            }
            Batch::Packets(mut packets) => {
                self.text.clear();
                for p in &packets {
                    let (row, fate) = packet_row_fate(p);
                    files::push_packet_fields(&mut self.text, &row, fate);
                }
                let _ = self.packets.write_all(&self.text);
                packets.clear();
                Some(Spare::Packets(packets))
            }
            Batch::Interval(events, histograms) => {
                let mut line = String::new();
                for e in &events {
                    line.clear();
                    let _ = files::write_event_row(&mut line, e);
                    let _ = self.events.write_all(line.as_bytes());
                }
                if let Some(log) = self.log.as_mut() {
                    for (tag, start, length, mut values) in histograms {
                        if let Err(e) = log.histogram(&tag, start, length, &mut values) {
                            self.log_error
                                .get_or_insert(format!("histogram {tag}: {e}"));
                        }
                    }
                }
                None
            }
            Batch::Failed(message) => {
                self.events.fail(message.clone());
                self.log_error.get_or_insert(message);
                None
            }
        }
    }

    /// Closes every file; names those that failed (or, with `problems`, may not be what
    /// [`crate::write_run`] writes).
    fn finish(mut self, dir: &Path, problems: &str) -> Vec<FileFailure> {
        let hlog = match (self.log.take(), self.log_error.take()) {
            (Some(log), None) => log.into_inner().finish(),
            (log, error) => {
                // What could be written stays; the failure names the file.
                if let Some(log) = log {
                    let _ = log.into_inner().finish();
                }
                Err(error.unwrap_or_else(|| "not begun".to_string()))
            }
        };
        let mut failures = Vec::new();
        let trajectories = self
            .trajectories
            .map(|t| (t.finish(), files::TRAJECTORIES_CSV));
        for (result, name) in trajectories.into_iter().chain([
            (self.packets.finish(), files::PACKETS_CSV),
            (self.events.finish(), files::EVENTS_CSV),
            (hlog, files::HLOG),
        ]) {
            let result = match result {
                Ok(()) if !problems.is_empty() && name != files::TRAJECTORIES_CSV => {
                    Err(problems.to_string())
                }
                other => other,
            };
            if let Err(message) = result {
                failures.push(FileFailure {
                    path: dir.join(name),
                    message,
                });
            }
        }
        failures
    }

    /// The writer thread died: none of its files is whole.
    fn lost(dir: &Path, timing_only: bool) -> Vec<FileFailure> {
        [
            files::TRAJECTORIES_CSV,
            files::PACKETS_CSV,
            files::EVENTS_CSV,
            files::HLOG,
        ]
        .iter()
        .filter(|name| !(timing_only && **name == files::TRAJECTORIES_CSV))
        .map(|name| FileFailure {
            path: dir.join(name),
            message: "the thread writing it stopped".to_string(),
        })
        .collect()
    }
}

/// The records of a run merged in time order into the files and the summary's recorders
/// (see the module doc): the stream's thread owns it.
struct Merge {
    setup: ReplaySetup,
    lag_ns: i64,
    decimate: u64,
    /// [`WriteOptions::timing_only`]: no trajectory rows.
    timing_only: bool,
    agents: Vec<AgentInfo>,
    neighbours: Vec<Vec<u32>>,
    last_k: Vec<Option<u64>>,
    to_writer: WriterChannel,
    /// Rows and packets not yet handed to the writer thread.
    rows: Vec<TrajectoryRow>,
    sent_packets: Vec<PacketRecord>,
    /// The report's plot series, gathered from the rows as they go to the files.
    series: SeriesBuilder,
    recorders: Recorders,
    stats: Vec<SampleStats>,
    /// Per agent, the records of the intervals not yet replayed.
    pending: Vec<AgentRecords>,
    /// Per agent, the releases it skipped `(release_ns, lateness_ns)` not yet replayed.
    pending_skipped: Vec<Vec<(i64, i64)>>,
    /// The records of the interval being replayed, one agent at a time (reused).
    replayed: AgentRecords,
    replayed_skipped: Vec<(i64, i64)>,
    /// Packets not yet written, by (send instant, from, to, arrival).
    unsent: BTreeMap<(i64, u32, u32, u64), PacketRecord>,
    arrivals: u64,
    /// The newest instant seen, ns.
    now_ns: i64,
    /// The latest instant any record had (where the last interval is).
    last_item_ns: Option<i64>,
    /// The first interval of the log not yet replayed.
    next_interval: i64,
    /// Everything before this was written: packets sent before it, intervals ending by it.
    closed_ns: i64,
    last_row: Option<(i64, u32)>,
    event_rows: u64,
    /// Senders each agent heard from.
    heard: Vec<Vec<u32>>,
    /// Records that came after their time had been written (the lag was too short).
    too_late: u64,
    /// Samples out of (time, agent) order.
    out_of_order: u64,
    /// Records of agents the setup does not name.
    unknown: u64,
}

impl Merge {
    fn new(
        meta: &RunMeta,
        setup: StreamSetup,
        options: &WriteOptions,
        to_writer: WriterChannel,
    ) -> Self {
        let replay = ReplaySetup::new(meta);
        let n = setup.agents.len();
        let mut neighbours = setup.neighbours;
        neighbours.resize(n, Vec::new());
        for list in &mut neighbours {
            list.sort_unstable();
            list.dedup();
        }
        Merge {
            recorders: Recorders::new(meta, &setup.agents, &neighbours, replay.age_bound_ns),
            stats: (0..n)
                .map(|_| SampleStats::new(meta, setup.agents.first()))
                .collect(),
            setup: replay,
            lag_ns: setup.lag_ns.max(0),
            decimate: options.decimate.max(1),
            timing_only: options.timing_only,
            last_k: setup.last_k,
            neighbours,
            agents: setup.agents,
            to_writer,
            rows: Vec::with_capacity(BATCH),
            sent_packets: Vec::with_capacity(BATCH),
            series: SeriesBuilder::new(),
            pending: vec![AgentRecords::default(); n],
            pending_skipped: vec![Vec::new(); n],
            replayed: AgentRecords::default(),
            replayed_skipped: Vec::new(),
            unsent: BTreeMap::new(),
            arrivals: 0,
            now_ns: i64::MIN,
            last_item_ns: None,
            next_interval: 0,
            closed_ns: i64::MIN,
            last_row: None,
            event_rows: 0,
            heard: vec![Vec::new(); n],
            too_late: 0,
            out_of_order: 0,
            unknown: 0,
        }
    }

    fn apply(&mut self, r: Record) {
        match r {
            Record::Sample(s) => self.sample(&s),
            Record::Packet(p) => self.packet(&p),
            Record::Skipped(agent, release, lateness) => self.skipped(agent, release, lateness),
            Record::Age(a) => self.age(&a),
        }
    }

    /// The position of agent `id` in the setup.
    fn index(&mut self, id: u32) -> Option<usize> {
        let found = self.agents.iter().position(|a| a.id == id);
        if found.is_none() {
            self.unknown += 1;
        }
        found
    }

    /// One sample of one agent, in (time, agent) order.
    fn sample(&mut self, s: &SampleRecord) {
        let Some(a) = self.index(s.agent) else {
            return;
        };
        self.arrive(s.t_ns, s.t_ns, s.t_ns);
        self.stats[a].add(s);
        let last = self.last_k.get(a).copied().flatten();
        if !self.timing_only && (s.k.is_multiple_of(self.decimate) || Some(s.k) == last) {
            let key = (s.t_ns, s.agent);
            if self.last_row.is_some_and(|r| key < r) {
                self.out_of_order += 1;
            }
            self.last_row = Some(key);
            let row = trajectory_row(s);
            self.series.trajectory(&row);
            self.rows.push(row);
            if self.rows.len() == BATCH {
                self.send_rows();
            }
        }
        self.pending[a].samples.push(*s);
        self.advance();
    }

    /// One packet received by agent `p.to`.
    fn packet(&mut self, p: &PacketRecord) {
        let Some(a) = self.index(p.to) else {
            return;
        };
        let item = packet_time(p);
        self.arrive(p.visible_ns.max(item), item.min(p.send_ns), item);
        self.hear(a, p.from);
        self.unsent
            .insert((p.send_ns, p.from, p.to, self.arrivals), *p);
        self.arrivals += 1;
        self.pending[a].packets.push(*p);
        self.advance();
    }

    /// A release agent `agent` skipped (a real clock: it woke `lateness_ns` after
    /// `release_ns`, past the next release), in time order with its samples: the producer
    /// fills the gaps between an agent's samples
    /// ([`crate::run::skipped_releases`]).
    fn skipped(&mut self, agent: u32, release_ns: i64, lateness_ns: i64) {
        let Some(a) = self.index(agent) else {
            return;
        };
        self.arrive(release_ns, release_ns, release_ns);
        self.pending_skipped[a].push((release_ns, lateness_ns));
        self.advance();
    }

    /// The age of the packet agent `r.to` used at one of its samples.
    fn age(&mut self, r: &AgeRecord) {
        let Some(a) = self.index(r.to) else {
            return;
        };
        self.arrive(r.t_ns, r.t_ns, r.t_ns);
        self.hear(a, r.from);
        self.pending[a].ages.push(*r);
        self.advance();
    }

    fn hear(&mut self, a: usize, from: u32) {
        if let Err(at) = self.heard[a].binary_search(&from) {
            self.heard[a].insert(at, from);
        }
    }

    /// A record made at `now_ns`, whose earliest instant in the files is `earliest_ns` and
    /// whose instant in its agent's timeline is `item_ns`.
    fn arrive(&mut self, now_ns: i64, earliest_ns: i64, item_ns: i64) {
        self.now_ns = self.now_ns.max(now_ns);
        if earliest_ns < self.closed_ns {
            self.too_late += 1;
        }
        self.last_item_ns = Some(self.last_item_ns.map_or(item_ns, |l| l.max(item_ns)));
    }

    /// Writes what can no longer change: packets sent, and intervals ended, before the
    /// newest instant minus the lag.
    fn advance(&mut self) {
        let until = self.now_ns.saturating_sub(self.lag_ns);
        if until <= self.closed_ns {
            return;
        }
        self.write_until(until);
    }

    fn write_until(&mut self, until_ns: i64) {
        self.closed_ns = until_ns;
        while let Some(entry) = self.unsent.first_entry() {
            if entry.key().0 >= until_ns {
                break;
            }
            let p = entry.remove();
            self.send_packet(p);
        }
        let interval = self.setup.interval_ns;
        while self
            .next_interval
            .saturating_add(1)
            .saturating_mul(interval)
            <= until_ns
        {
            self.close_next_interval();
        }
    }

    /// Replays the next interval of every agent into the recorders, the log and
    /// `events.csv`.
    fn close_next_interval(&mut self) {
        let n = self.next_interval;
        let end = (n + 1) * self.setup.interval_ns;
        self.next_interval += 1;
        let (pending, chunk) = (&mut self.pending, &mut self.replayed);
        let (pending_skipped, skipped) = (&mut self.pending_skipped, &mut self.replayed_skipped);
        let feed = |a: usize, replay: &mut IntervalReplay<'_>| {
            take_before(&mut pending[a], end, chunk);
            skipped.clear();
            pending_skipped[a].retain(|&(release, lateness)| {
                let take = release < end;
                if take {
                    skipped.push((release, lateness));
                }
                !take
            });
            // The producer hands over the skipped releases: none is inferred here.
            for (t, item) in timeline(chunk, skipped) {
                replay.item(chunk, t, item);
            }
        };
        let mut histograms = HistogramBatch::new();
        let interval = self.setup.interval_ns;
        let batch = match self
            .recorders
            .close_interval(Some(&mut histograms), n, interval, feed)
        {
            Ok(events) => {
                self.event_rows += events.len() as u64;
                Batch::Interval(events, histograms)
            }
            Err(e) => Batch::Failed(e.to_string()),
        };
        // Rows before the interval's events: the writer thread keeps each file's order.
        self.send_rows();
        self.to_writer.send(batch);
    }

    fn send_rows(&mut self) {
        if !self.rows.is_empty() {
            let rows = std::mem::replace(&mut self.rows, self.to_writer.rows());
            self.to_writer.send(Batch::Trajectories(rows));
        }
    }

    /// Hands packet `p` (in send order) on to `packets.csv`.
    fn send_packet(&mut self, p: PacketRecord) {
        if p.fate == PacketFate::Delivered {
            self.series.delivered(&packet_row_fate(&p).0);
        }
        self.sent_packets.push(p);
        if self.sent_packets.len() == BATCH {
            self.send_packets();
        }
    }

    fn send_packets(&mut self) {
        if !self.sent_packets.is_empty() {
            let packets = std::mem::replace(&mut self.sent_packets, self.to_writer.packets());
            self.to_writer.send(Batch::Packets(packets));
        }
    }

    /// Writes everything left and closes the streamed files.
    fn end(mut self) -> (Ended, String) {
        let last = self.last_item_ns.unwrap_or(0).max(0);
        let interval = self.setup.interval_ns;
        let until = (last / interval + 1) * interval;
        self.write_until(until);
        while let Some((_, p)) = self.unsent.pop_first() {
            self.send_packet(p);
        }
        self.send_rows();
        self.send_packets();
        let problems = self.problems();
        let ended = Ended {
            agents: self.agents,
            recorders: self.recorders,
            stats: self.stats,
            heard: self.heard,
            declared: self.neighbours,
            series: self.series,
            event_rows: self.event_rows,
        };
        (ended, problems)
    }

    /// Why the streamed files may not be what [`crate::write_run`] writes, if they may not.
    fn problems(&self) -> String {
        let mut p = Vec::new();
        if self.too_late > 0 {
            p.push(format!(
                "{} record(s) came more than {} ns after newer ones, after their interval was written",
                self.too_late, self.lag_ns
            ));
        }
        if self.out_of_order > 0 {
            p.push(format!("{} sample(s) out of time order", self.out_of_order));
        }
        let unheard = self
            .heard
            .iter()
            .zip(&self.neighbours)
            .any(|(heard, declared)| heard.iter().any(|f| !declared.contains(f)));
        if unheard {
            p.push("a packet or age from a sender the setup does not list".to_string());
        }
        if self.unknown > 0 {
            p.push(format!(
                "{} record(s) of agents the run does not name",
                self.unknown
            ));
        }
        p.join("; ")
    }
}

/// `taken` := the records of `r` before `end_ns` (in the order they came), taken out of
/// it; both keep their buffers, so that a long run does not allocate every interval.
fn take_before(r: &mut AgentRecords, end_ns: i64, taken: &mut AgentRecords) {
    fn split<T: Copy>(v: &mut Vec<T>, taken: &mut Vec<T>, before: impl Fn(&T) -> bool) {
        taken.clear();
        v.retain(|x| {
            let take = before(x);
            if take {
                taken.push(*x);
            }
            !take
        });
    }
    split(&mut r.samples, &mut taken.samples, |s| s.t_ns < end_ns);
    split(&mut r.packets, &mut taken.packets, |p| {
        packet_time(p) < end_ns
    });
    split(&mut r.ages, &mut taken.ages, |a| a.t_ns < end_ns);
}

impl<R> Sink<R> for RunStream
where
    for<'r> SampleRecord: From<&'r Logged<R>>,
{
    fn sample(&mut self, record: &Logged<R>) {
        RunStream::sample(self, &SampleRecord::from(record));
    }
    fn packet(&mut self, record: &PacketRecord) {
        RunStream::packet(self, record);
    }
    fn age(&mut self, record: &AgeRecord) {
        RunStream::age(self, record);
    }
}

/// What a stream left for the summary and the report.
struct Ended {
    agents: Vec<AgentInfo>,
    recorders: Recorders,
    stats: Vec<SampleStats>,
    heard: Vec<Vec<u32>>,
    declared: Vec<Vec<u32>>,
    series: SeriesBuilder,
    event_rows: u64,
}

impl Ended {
    /// The summary, `summary.json`, `metrics.csv`, `reference.csv`, the `.hgrm` files and
    /// `report.html`.
    fn write(
        mut self,
        dir: &Path,
        meta: &RunMeta,
        mut failures: Vec<FileFailure>,
        (summary_to_caller, timing_only, outcomes_only): (bool, bool, bool),
    ) -> Result<RunSummary, ReportError> {
        self.forget_unheard();
        let mut out = Outputs {
            dir,
            failures: Vec::new(),
            summary_to_caller,
            timing_only,
            outcomes_only,
        };
        out.failures.append(&mut failures);
        let histograms = histogram_set(&self.recorders.totals);
        let agents = agent_summaries(meta, &self.agents, &self.stats, &self.recorders.totals);
        let summary = summarise(meta, &self.agents, agents, self.event_rows);
        let series = self.series.finish();
        out.finish(meta, summary, &self.recorders.totals, &histograms, &series)
    }

    /// Drops the edges of senders an agent never heard from: [`crate::write_run`] knows
    /// an agent's senders only from its records.
    fn forget_unheard(&mut self) {
        for (a, declared) in self.declared.iter().enumerate() {
            if *declared == self.heard[a] {
                continue;
            }
            let heard = &self.heard[a];
            self.recorders.totals[a]
                .edges
                .retain(|e| heard.contains(&e.from));
        }
    }
}

/// A file written through a temporary name and renamed into place at [`StreamFile::finish`];
/// the first error is kept and later writes are dropped, so a failing file never stops
/// the run or the other files.
pub(crate) struct StreamFile {
    out: Option<AtomicFile>,
    error: Option<String>,
}

impl StreamFile {
    pub(crate) fn create(dir: &Path, name: &str) -> StreamFile {
        let (out, error) = match AtomicFile::create(&dir.join(name)) {
            Ok(f) => (Some(f), None),
            Err(e) => (None, Some(e.to_string())),
        };
        StreamFile { out, error }
    }

    fn fail(&mut self, message: String) {
        if self.error.is_none() {
            self.error = Some(message);
        }
        self.out = None;
    }

    /// Flushes, syncs and renames the file into place; or removes it and says why not.
    pub(crate) fn finish(mut self) -> Result<(), String> {
        match (self.out.take(), self.error.take()) {
            (_, Some(e)) => Err(e),
            (None, None) => Err("not opened".to_string()),
            (Some(f), None) => f.commit().map_err(|e| e.to_string()),
        }
    }
}

impl Write for StreamFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if let Some(w) = self.out.as_mut()
            && let Err(e) = w.write_all(buf)
        {
            self.fail(e.to_string());
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        if let Some(w) = self.out.as_mut()
            && let Err(e) = w.flush()
        {
            self.fail(e.to_string());
        }
        Ok(())
    }
}

/// Every record of `r`, held whole, fed to `stream` in the order a simulator makes them:
/// by the instant it is recorded at (a packet when it becomes visible), then agent; with
/// `period_ns` (a real clock), each agent's skipped releases too, filled in from the gaps
/// between its samples as a real clock's producer hands them over.
pub(crate) fn feed_in_order(stream: &mut RunStream, r: &RunRecords, period_ns: Option<i64>) {
    enum Rec<'a> {
        Sample(&'a SampleRecord),
        Packet(&'a PacketRecord),
        Age(&'a AgeRecord),
        Skipped(u32, i64, i64),
    }
    let mut all: Vec<(i64, u32, u8, usize, Rec)> = Vec::new();
    for a in &r.records {
        for (w, period) in a.samples.windows(2).zip(std::iter::repeat(period_ns)) {
            let (Some(period), [prev, next]) = (period, w) else {
                continue;
            };
            let wake = next.t_ns + next.lateness_ns;
            for (i, (release, lateness)) in
                crate::run::skipped_releases((prev.k, prev.t_ns), next.k, wake, period).enumerate()
            {
                all.push((
                    release,
                    next.agent,
                    2,
                    i,
                    Rec::Skipped(next.agent, release, lateness),
                ));
            }
        }
        for (i, p) in a.packets.iter().enumerate() {
            all.push((p.visible_ns, p.to, 0, i, Rec::Packet(p)));
        }
        for (i, g) in a.ages.iter().enumerate() {
            all.push((g.t_ns, g.to, 1, i, Rec::Age(g)));
        }
        for (i, s) in a.samples.iter().enumerate() {
            all.push((s.t_ns, s.agent, 2, i, Rec::Sample(s)));
        }
    }
    all.sort_by_key(|&(t, agent, kind, i, _)| (t, agent, kind, i));
    for (_, _, _, _, rec) in all {
        match rec {
            Rec::Sample(s) => stream.sample(s),
            Rec::Packet(p) => stream.packet(p),
            Rec::Age(g) => stream.age(g),
            Rec::Skipped(agent, release, lateness) => stream.skipped(agent, release, lateness),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::fs;
    use std::path::PathBuf;

    use agents::run_records::RunRecords;

    use super::*;
    use crate::synthetic::synthetic_run;

    fn tmp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "latency-tools-stream-{name}-{}",
            std::process::id()
        ));
        let _ = fs::remove_dir_all(&d);
        d
    }

    fn setup(r: &RunRecords, lag_ns: i64) -> StreamSetup {
        StreamSetup {
            agents: r.agents.clone(),
            neighbours: vec![vec![], vec![0], vec![0]],
            last_k: r
                .records
                .iter()
                .map(|a| a.samples.iter().map(|s| s.k).max())
                .collect(),
            lag_ns,
        }
    }

    #[test]
    fn decimate_thins_trajectories_to_every_nth_sample_and_each_agents_last() {
        let (mut meta, records) = synthetic_run(4.0);
        meta.plant_clock = "virtual".into();
        let dir = tmp_dir("decimate");
        let options = WriteOptions {
            decimate: 3,
            ..WriteOptions::default()
        };
        let (summary, ()) =
            write_run_streamed(&dir, &meta, setup(&records, 1_000_000_000), &options, |s| {
                feed_in_order(s, &records, None)
            });
        let text = fs::read_to_string(dir.join(files::TRAJECTORIES_CSV)).unwrap();
        for (a, r) in records.records.iter().enumerate() {
            let last = r.samples.iter().map(|s| s.k).max().unwrap();
            let kept = (r.samples.iter())
                .filter(|s| s.k % 3 == 0 || s.k == last)
                .count();
            let rows = (text.lines().skip(1))
                .filter(|l| l.split(',').nth(1) == Some(&a.to_string()))
                .count();
            assert_eq!(rows, kept, "agent {a}");
        }
        // The summary counts every sample.
        let total: usize = records.records.iter().map(|r| r.samples.len()).sum();
        assert_eq!(summary.unwrap().totals.samples, total as u64);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_run_of_outcomes_only_writes_its_summary_and_metrics_and_counts_what_the_full_one_does() {
        let (meta, records) = synthetic_run(6.0);
        let run = |name: &str, outcomes_only: bool| {
            let dir = tmp_dir(name);
            let options = WriteOptions {
                outcomes_only,
                ..WriteOptions::default()
            };
            let (summary, ()) =
                write_run_streamed(&dir, &meta, setup(&records, 1_000_000_000), &options, |s| {
                    feed_in_order(s, &records, Some(meta.period_ns()))
                });
            let mut names: Vec<String> = fs::read_dir(&dir)
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            names.sort();
            fs::remove_dir_all(&dir).unwrap();
            (summary.unwrap(), names)
        };
        let (full, _) = run("outcomes-full", false);
        let (outcomes, names) = run("outcomes-only", true);
        assert_eq!(names, [files::METRICS_CSV, files::SUMMARY_JSON]);
        assert_eq!(outcomes.files, [files::SUMMARY_JSON, files::METRICS_CSV]);
        // The same counts and events as the run that writes every file.
        assert_eq!(outcomes.totals, full.totals);
        assert_eq!(outcomes.agents.len(), full.agents.len());
        for (o, f) in outcomes.agents.iter().zip(&full.agents) {
            assert_eq!(o.counters, f.counters);
        }
    }

    #[test]
    fn a_real_clocks_skipped_releases_handed_over_are_events_and_counted() {
        // The synthetic run's agent 2 skips two releases once; the producer fills them in
        // from the gap in its samples.
        let (meta, records) = synthetic_run(6.0);
        assert_ne!(meta.plant_clock, "virtual");
        let dir = tmp_dir("skipped");
        let (summary, ()) = write_run_streamed(
            &dir,
            &meta,
            setup(&records, 1_000_000_000),
            &WriteOptions::default(),
            |s| feed_in_order(s, &records, Some(meta.period_ns())),
        );
        let events = fs::read_to_string(dir.join(files::EVENTS_CSV)).unwrap();
        assert_eq!(events.matches("skipped_release").count(), 2, "{events}");
        assert!(summary.is_ok());
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_packet_later_than_the_lag_names_the_files_it_would_have_changed() {
        let (mut meta, records) = synthetic_run(4.0);
        meta.plant_clock = "virtual".into();
        let dir = tmp_dir("late");
        // Packets become visible up to 0.9 M T = 54 ms after they are sent: 1 ms is too short.
        let (result, ()) = write_run_streamed(
            &dir,
            &meta,
            setup(&records, 1_000_000),
            &WriteOptions::default(),
            |s| feed_in_order(s, &records, None),
        );
        let Err(ReportError::Outputs { failures, summary }) = result else {
            panic!("a lag too short went unnoticed");
        };
        let named: Vec<String> = failures
            .iter()
            .map(|f| f.path.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        for f in [files::PACKETS_CSV, files::EVENTS_CSV, files::HLOG] {
            assert!(named.iter().any(|n| n == f), "{f} not named: {named:?}");
        }
        assert!(
            failures[0]
                .message
                .contains("came more than 1000000 ns after"),
            "{}",
            failures[0].message
        );
        // What could be written still was, and the summary comes with the error.
        assert_eq!(summary.agents.len(), 3);
        assert!(dir.join(files::TRAJECTORIES_CSV).is_file());
        assert!(dir.join(files::SUMMARY_JSON).is_file());
        fs::remove_dir_all(&dir).unwrap();
    }
}
