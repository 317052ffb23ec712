//! `trace.json`: the run as a timeline in the Chrome trace event format, which Perfetto
//! UI (`ui.perfetto.dev`) and `chrome://tracing` open.
//!
//! Drawn after the run from what the agents recorded anyway (the timing fields of
//! [`SampleRecord`], packet and age records) and the launcher's fault events: nothing of
//! it runs in the sample loop, and any model's records give the same trace.
//!
//! - One process track per agent. Its `pid` is the agent id plus one (Perfetto treats
//!   pid 0 as the kernel's idle task), so a restarted agent stays on its track; the
//!   agent's OS pid, core and offset are `"M"` metadata.
//! - Per sample a complete slice `sample` (release to the end of recording) holding
//!   `late` (release to wake-up) and the loop's phases `wake`, `drain`, `step`,
//!   `publish`, `plant`, `records` ([`LoopPhases`]).
//! - A flow (`"s"` to `"f"`, `"bp": "e"`, one id per packet and receiver) from each
//!   packet's publish to the receiver's first sample that used it (its age record).
//! - A counter `packet age from J` (ms) per edge on the receiver's track, one value per
//!   use.
//! - Instants: the launcher's faults (`injected_kill`, `died`, `stuck`, `restarted`, ...),
//!   `coasting` and `stopped safely` where a stretch of them starts, and `host stall`
//!   where a release woke more than one period late.
//!
//! Bounded by [`TraceSpan`] and a byte budget; `otherData` says what was written and what
//! was left out.

use std::cell::{Cell, RefCell};
use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::io::{self, Write};
use std::path::Path;
use std::time::Instant;

use serde::Serialize;
use serde::ser::{Error as _, SerializeSeq as _, SerializeStruct as _};

use agents::run_records::{
    AgeRecord, AgentInfo, AgentRecords, LoopPhases, PacketFate, PacketRecord, SampleRecord,
};

use crate::ReportError;

/// At most this many bytes of events, whatever the run (the metadata comes on top).
pub const MAX_TRACE_BYTES: u64 = 50_000_000;

/// Which part of a run `trace.json` holds: `--trace-seconds FIRST[,LAST]`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum TraceSpan {
    /// No trace (`0`); benchmarks' default.
    #[default]
    Off,
    /// The whole run (`all`), within the byte budget.
    All,
    /// The first `first_s` and the last `last_s` seconds of the run.
    Ends { first_s: f64, last_s: f64 },
}

impl TraceSpan {
    /// `phalanx run`'s default: the first 10 s and the last 2 s.
    pub const DEFAULT: TraceSpan = TraceSpan::Ends {
        first_s: 10.0,
        last_s: 2.0,
    };

    /// The windows `[start, end)` of a run whose records span `[start_ns, end_ns]`, in
    /// time order, overlapping ones merged.
    pub fn windows(&self, start_ns: i64, end_ns: i64) -> Vec<(i64, i64)> {
        let (first_s, last_s) = match *self {
            TraceSpan::Off => return Vec::new(),
            TraceSpan::All => return vec![(start_ns, end_ns + 1)],
            TraceSpan::Ends { first_s, last_s } => (first_s, last_s),
        };
        let ns = |s: f64| (s * 1e9).round() as i64;
        let first = (start_ns, (start_ns + ns(first_s)).min(end_ns + 1));
        let last = ((end_ns + 1 - ns(last_s)).max(start_ns), end_ns + 1);
        let mut w: Vec<(i64, i64)> = [first, last].into_iter().filter(|w| w.1 > w.0).collect();
        if w.len() == 2 && w[1].0 <= w[0].1 {
            w = vec![(w[0].0, w[1].1)];
        }
        w
    }
}

impl std::fmt::Display for TraceSpan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TraceSpan::Off => write!(f, "0"),
            TraceSpan::All => write!(f, "all"),
            TraceSpan::Ends { first_s, last_s } => write!(f, "{first_s},{last_s}"),
        }
    }
}

impl std::str::FromStr for TraceSpan {
    type Err = String;

    /// Parses `FIRST[,LAST]` (seconds, `0,0` and `0` for none) or `all`.
    fn from_str(s: &str) -> Result<TraceSpan, String> {
        let usage = "give FIRST[,LAST] in seconds (e.g. 10,2: the first 10 s and the last 2 s), 0 for no trace, or all";
        if s.trim() == "all" {
            return Ok(TraceSpan::All);
        }
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        if parts.len() > 2 {
            return Err(format!("{s:?} has more than two values: {usage}"));
        }
        let mut secs = [0.0f64; 2];
        for (v, p) in secs.iter_mut().zip(&parts) {
            *v = p
                .parse()
                .ok()
                .filter(|x: &f64| x.is_finite() && *x >= 0.0)
                .ok_or_else(|| format!("{p:?} is not a number of seconds >= 0: {usage}"))?;
        }
        Ok(match secs {
            [0.0, 0.0] => TraceSpan::Off,
            [first_s, last_s] => TraceSpan::Ends { first_s, last_s },
        })
    }
}

/// A fault the launcher saw, for the trace (a copy of its event, in ns since t0).
#[derive(Clone, Copy, Debug)]
pub struct TraceFault<'a> {
    pub t_ns: i64,
    pub agent: u32,
    pub kind: &'a str,
    pub detail: &'a str,
}

/// What the trace is drawn from besides the records ([`TraceRecords`]).
pub struct TraceInput<'a> {
    pub scenario: &'a str,
    pub period_ns: i64,
    pub agents: &'a [AgentInfo],
    pub faults: &'a [TraceFault<'a>],
}

/// The least a sample takes in the trace, bytes: its `sample` slice, its `late` slice
/// when it woke late, and one slice per loop phase when the loop measured them. The
/// gathering stops where these reach a window's share of the byte budget, so it keeps at
/// least every sample the writer can fit.
fn least_bytes(s: &SampleRecord) -> u64 {
    let late = if s.lateness_ns > 0 { 50 } else { 0 };
    let phases = if s.phases.measured() {
        50 * LoopPhases::NAMES.len() as u64
    } else {
        0
    };
    120 + late + phases
}

/// One window's records, gathered as the run's go by.
struct Gathered {
    from_ns: i64,
    to_ns: i64,
    /// Per agent: its sample just before the window (where a stretch of coasting
    /// starts), then the window's samples, and the packets and ages the trace needs.
    records: Vec<AgentRecords>,
    /// Per agent, its last sample before the window, until its first inside.
    before: Vec<Option<SampleRecord>>,
    /// Samples inside the window, gathered or not.
    samples: u64,
    least: u64,
    /// The window's share of the byte budget.
    share: u64,
    /// Gathering stopped before the sample at this instant: the budget is spent by then.
    full_at: Option<i64>,
}

/// The records `trace.json` is drawn from, gathered from a run's records as they go by
/// in time order (samples in (time, agent) order, packets and ages roughly so), with
/// bounded memory: per window, only what the byte budget can hold.
pub struct TraceRecords {
    windows: Vec<Gathered>,
    samples_in_run: u64,
}

impl TraceRecords {
    /// For a run of `agents` agents whose samples span `[start_ns, end_ns]` (planned
    /// releases), `span` of it within `max_bytes`.
    pub fn new(
        span: TraceSpan,
        (start_ns, end_ns): (i64, i64),
        agents: usize,
        max_bytes: u64,
    ) -> Self {
        let windows = span.windows(start_ns, end_ns);
        let total: i64 = windows.iter().map(|w| w.1 - w.0).sum();
        TraceRecords {
            windows: windows
                .iter()
                .map(|&(from_ns, to_ns)| Gathered {
                    from_ns,
                    to_ns,
                    records: vec![AgentRecords::default(); agents],
                    before: vec![None; agents],
                    samples: 0,
                    least: 0,
                    share: (max_bytes as f64 * (to_ns - from_ns) as f64 / total.max(1) as f64)
                        as u64,
                    full_at: None,
                })
                .collect(),
            samples_in_run: 0,
        }
    }

    /// The records of a run held whole, gathered.
    pub fn of_records(span: TraceSpan, records: &[AgentRecords], max_bytes: u64) -> Self {
        let mut gathered = TraceRecords::new(span, extent(records), records.len(), max_bytes);
        let mut samples: Vec<&SampleRecord> = records.iter().flat_map(|r| &r.samples).collect();
        samples.sort_by_key(|s| (s.t_ns, s.agent));
        samples.into_iter().for_each(|s| gathered.sample(s));
        for r in records {
            r.packets.iter().for_each(|p| gathered.packet(p));
            r.ages.iter().for_each(|a| gathered.age(a));
        }
        gathered
    }

    /// Whether there is nothing to write ([`TraceSpan::Off`]).
    pub fn is_off(&self) -> bool {
        self.windows.is_empty()
    }

    /// One sample, in (time, agent) order.
    pub fn sample(&mut self, s: &SampleRecord) {
        self.samples_in_run += 1;
        let a = s.agent as usize;
        for w in &mut self.windows {
            let Some(r) = w.records.get_mut(a) else {
                continue;
            };
            if s.t_ns < w.from_ns {
                w.before[a] = Some(*s);
                continue;
            }
            if s.t_ns >= w.to_ns {
                continue;
            }
            w.samples += 1;
            if w.full_at.is_some() {
                continue;
            }
            if w.least >= w.share {
                w.full_at = Some(s.t_ns);
                continue;
            }
            r.samples.extend(w.before[a].take());
            r.samples.push(*s);
            w.least += least_bytes(s);
        }
    }

    /// One packet of a receiver (kept where it was published inside a window, before the
    /// window's budget ran out).
    pub fn packet(&mut self, p: &PacketRecord) {
        if p.fate != PacketFate::Delivered {
            return;
        }
        for w in self.windows.iter_mut().filter(|w| w.holds(p.send_ns)) {
            if let Some(r) = w.records.get_mut(p.to as usize) {
                r.packets.push(*p);
            }
        }
    }

    /// One age record of a receiver's sample.
    pub fn age(&mut self, a: &AgeRecord) {
        for w in self.windows.iter_mut().filter(|w| w.holds(a.t_ns)) {
            if let Some(r) = w.records.get_mut(a.to as usize) {
                r.ages.push(*a);
            }
        }
    }
}

impl Gathered {
    /// Whether records at `t_ns` may be written: inside the window, before its budget ran out.
    fn holds(&self, t_ns: i64) -> bool {
        (self.from_ns..self.to_ns).contains(&t_ns) && self.full_at.is_none_or(|f| t_ns < f)
    }
}

/// One window of the trace: asked for, and written.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct WindowStats {
    /// `[start, end)` asked for, s since t0.
    pub requested_s: [f64; 2],
    /// The part written: shorter than asked when the byte budget ran out.
    pub written_s: [f64; 2],
    pub samples: u64,
    /// Samples inside the window left out because the byte budget ran out.
    pub samples_cut: u64,
}

/// What a written trace holds.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TraceStats {
    pub bytes: u64,
    pub events: u64,
    pub windows: Vec<WindowStats>,
    pub samples_in_run: u64,
    pub samples_written: u64,
    /// Samples outside the windows or cut by the byte budget.
    pub samples_left_out: u64,
    pub flows: u64,
    pub write_ms: f64,
}

/// Writes `trace.json` at `path` (atomically) and says what it holds; `None` for
/// [`TraceSpan::Off`]. The events stop at `max_bytes`, shared between the windows by
/// their length.
pub fn write_trace(
    path: &Path,
    input: &TraceInput,
    records: &TraceRecords,
    max_bytes: u64,
) -> Result<Option<TraceStats>, ReportError> {
    let started = Instant::now();
    if records.is_off() {
        return Ok(None);
    }
    let written = Cell::new(0);
    let trace = TraceFile {
        input,
        records,
        max_bytes,
        started,
        written: &written,
        stats: RefCell::new(None),
    };
    crate::files::write_atomic_with(path, |file| {
        let counted = Counted {
            w: io::BufWriter::with_capacity(1 << 20, file),
            n: &written,
        };
        let mut json = serde_json::Serializer::with_formatter(counted, EventPerLine::default());
        trace.serialize(&mut json)?;
        let mut counted = json.into_inner();
        counted.write_all(b"\n")?;
        counted.w.flush()
    })?;
    Ok(trace.stats.into_inner())
}

/// `trace.json` as serde_json writes it: `displayTimeUnit`, the `traceEvents` that
/// [`write_events`] streams into their sequence one at a time, then `otherData`, which
/// says what they hold.
struct TraceFile<'a> {
    input: &'a TraceInput<'a>,
    records: &'a TraceRecords,
    max_bytes: u64,
    started: Instant,
    /// The bytes written to the file so far.
    written: &'a Cell<u64>,
    /// What the events hold, once written.
    stats: RefCell<Option<TraceStats>>,
}

impl Serialize for TraceFile<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut file = s.serialize_struct("Trace", 3)?;
        file.serialize_field("displayTimeUnit", "ns")?;
        file.serialize_field("traceEvents", &TraceEvents(self))?;
        let stats = self.stats.borrow();
        let stats = stats
            .as_ref()
            .ok_or_else(|| S::Error::custom("the events were not written"))?;
        file.serialize_field("otherData", &other_data(self.input, self.max_bytes, stats))?;
        file.end()
    }
}

/// The `traceEvents` of a [`TraceFile`], written as they are serialized.
struct TraceEvents<'t, 'a>(&'t TraceFile<'a>);

impl Serialize for TraceEvents<'_, '_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let t = self.0;
        let mut seq = s.serialize_seq(None)?;
        let mut failed = None;
        let stats = {
            let mut put = |e: &Event| {
                seq.serialize_element(e).map_err(|error| {
                    let message = error.to_string();
                    failed = Some(error);
                    io::Error::other(message)
                })
            };
            let mut out = Events::new(&mut put, t.written);
            write_events(&mut out, t.input, t.records, t.started)
        };
        match stats {
            Ok(stats) => *t.stats.borrow_mut() = Some(stats),
            Err(e) => return Err(failed.unwrap_or_else(|| S::Error::custom(e))),
        }
        seq.end()
    }
}

/// serde_json's compact form but for a line per event: a newline before each element of
/// the top object's array (`traceEvents`) and before its close.
#[derive(Default)]
struct EventPerLine {
    /// Objects and arrays open around what is written next.
    depth: usize,
}

impl serde_json::ser::Formatter for EventPerLine {
    fn begin_object<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.depth += 1;
        w.write_all(b"{")
    }

    fn end_object<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.depth -= 1;
        w.write_all(b"}")
    }

    fn begin_array<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.depth += 1;
        w.write_all(b"[")
    }

    fn end_array<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.depth -= 1;
        w.write_all(if self.depth == 1 { b"\n]" } else { b"]" })
    }

    fn begin_array_value<W: ?Sized + Write>(&mut self, w: &mut W, first: bool) -> io::Result<()> {
        match (self.depth == 2, first) {
            (true, true) => w.write_all(b"\n"),
            (true, false) => w.write_all(b",\n"),
            (false, true) => Ok(()),
            (false, false) => w.write_all(b","),
        }
    }
}

/// Earliest and latest planned release of any sample, ns since t0.
pub fn extent(records: &[AgentRecords]) -> (i64, i64) {
    let samples = records.iter().flat_map(|r| r.samples.iter());
    let (lo, hi) = samples.fold((i64::MAX, i64::MIN), |(lo, hi), s| {
        (lo.min(s.t_ns), hi.max(s.t_ns))
    });
    if lo > hi { (0, 0) } else { (lo, hi) }
}

fn write_events(
    out: &mut Events<'_>,
    input: &TraceInput,
    records: &TraceRecords,
    started: Instant,
) -> io::Result<TraceStats> {
    for (i, a) in input.agents.iter().enumerate() {
        metadata(out, i as u32, a)?;
    }
    for f in input.faults {
        out.instant(f.agent, f.t_ns, f.kind, Args::Detail { detail: f.detail })?;
    }
    let mut stats = Vec::with_capacity(records.windows.len());
    for w in &records.windows {
        let budget = out.bytes() + w.share;
        stats.push(window(out, input, w, budget)?);
    }
    let samples_in_run = records.samples_in_run;
    let samples_written: u64 = stats.iter().map(|w| w.samples).sum();
    Ok(TraceStats {
        bytes: out.bytes(),
        events: out.events,
        windows: stats,
        samples_in_run,
        samples_written,
        samples_left_out: samples_in_run - samples_written,
        flows: out.flows,
        write_ms: started.elapsed().as_secs_f64() * 1e3,
    })
}

/// The trace's `otherData`: what it holds (`stats`) and how to read it.
fn other_data(input: &TraceInput, max_bytes: u64, stats: &TraceStats) -> serde_json::Value {
    serde_json::json!({
        "phalanx_trace": {
            "schema_version": crate::schema::TRACE,
            "scenario": input.scenario,
            "time": "ts in µs since the run's t0 (the release of sample 0 at offset 0)",
            "pid": "agent id + 1 (Perfetto reserves pid 0); the agent's OS pid is in its process_name metadata",
            "period_ns": input.period_ns,
            "max_bytes": max_bytes,
            "holds": stats,
            "left_out": "samples outside the windows, and inside them past the byte budget; faults are all in",
        }
    })
}

fn metadata(out: &mut Events<'_>, i: u32, a: &AgentInfo) -> io::Result<()> {
    let core = a
        .core
        .map_or("no core".to_string(), |c| format!("core {c}"));
    let os_pid = a.pid.map_or(String::new(), |p| format!(", OS pid {p}"));
    let name = format!(
        "agent {i} ({core}, offset {:.3} ms{os_pid})",
        a.offset_ns as f64 / 1e6
    );
    let pid = i + 1;
    out.event(&Event {
        args: Args::Process {
            name: &name,
            agent: i,
            os_pid: a.pid,
            core: a.core,
            offset_ns: a.offset_ns,
            depth: a.depth,
        },
        ..Event::new("process_name", "M", 0, pid)
    })?;
    let labels = format!("{core}, offset {} ns{os_pid}", a.offset_ns);
    out.event(&Event {
        args: Args::Labels { labels: &labels },
        ..Event::new("process_labels", "M", 0, pid)
    })?;
    out.event(&Event {
        args: Args::SortIndex { sort_index: i },
        ..Event::new("process_sort_index", "M", 0, pid)
    })?;
    out.event(&Event {
        args: Args::Name {
            name: "sample loop",
        },
        ..Event::new("thread_name", "M", 0, pid)
    })
}

/// Lookups over one window's records that the trace needs per sample.
struct Index {
    /// Per agent, sample instant -> its age records (a range in `ages`).
    ages_at: Vec<HashMap<i64, (usize, usize)>>,
    /// Per agent and age record: the first use of that packet by this receiver in the
    /// window (a packet published inside the window cannot have been used before it).
    first_use: Vec<Vec<bool>>,
    /// Per receiver, (sender, stamp) -> when the sender published it, for the packets
    /// published inside the window (the others have no slice to start a flow from).
    sent_at: Vec<HashMap<(u32, i64), i64>>,
}

impl Index {
    fn new(records: &[AgentRecords], (from_ns, to_ns): (i64, i64)) -> Index {
        let inside = |t: i64| (from_ns..to_ns).contains(&t);
        let mut index = Index {
            ages_at: Vec::with_capacity(records.len()),
            first_use: Vec::with_capacity(records.len()),
            sent_at: Vec::with_capacity(records.len()),
        };
        for r in records {
            let mut at: HashMap<i64, (usize, usize)> = HashMap::new();
            let mut last_stamp: HashMap<u32, i64> = HashMap::new();
            let mut first = vec![false; r.ages.len()];
            for (j, a) in r.ages.iter().enumerate().filter(|(_, a)| inside(a.t_ns)) {
                at.entry(a.t_ns).or_insert((j, j)).1 = j + 1;
                let stamp = a.t_ns - a.age_ns;
                first[j] = last_stamp.insert(a.from, stamp) != Some(stamp);
            }
            let sent = r
                .packets
                .iter()
                .filter(|p| p.fate == PacketFate::Delivered && inside(p.send_ns))
                .map(|p| ((p.from, p.sample_ns), p.send_ns))
                .collect();
            index.ages_at.push(at);
            index.first_use.push(first);
            index.sent_at.push(sent);
        }
        index
    }
}

/// Writes the samples of one window, merged across agents in time order, until `budget`
/// bytes are reached.
fn window(
    out: &mut Events<'_>,
    input: &TraceInput,
    w: &Gathered,
    budget: u64,
) -> io::Result<WindowStats> {
    let (from_ns, to_ns, records) = (w.from_ns, w.to_ns, &w.records[..]);
    let index = Index::new(records, (from_ns, to_ns));
    // Each agent's samples are in time order (a restarted agent resumes later).
    let ranges: Vec<(usize, usize)> = records
        .iter()
        .map(|r| {
            debug_assert!(r.samples.windows(2).all(|w| w[0].t_ns <= w[1].t_ns));
            let at = |t: i64| r.samples.partition_point(|s| s.t_ns < t);
            (at(from_ns), at(to_ns))
        })
        .collect();
    // Every sample of the window, whether gathered or past the budget.
    let total = w.samples as usize;
    let mut next: BinaryHeap<Reverse<(i64, u32, usize)>> = ranges
        .iter()
        .enumerate()
        .filter(|(_, (a, b))| a < b)
        .map(|(i, &(a, _))| Reverse((records[i].samples[a].t_ns, i as u32, a)))
        .collect();
    let (mut written, mut written_to) = (0usize, from_ns);
    while let Some(Reverse((t_ns, agent, j))) = next.pop() {
        if out.bytes() >= budget {
            break;
        }
        sample(out, (input, records), &index, agent, j)?;
        (written, written_to) = (written + 1, t_ns);
        if j + 1 < ranges[agent as usize].1 {
            let t = records[agent as usize].samples[j + 1].t_ns;
            next.push(Reverse((t, agent, j + 1)));
        }
    }
    let end = if written == total { to_ns } else { written_to };
    let s = |ns: i64| ns as f64 * 1e-9;
    Ok(WindowStats {
        requested_s: [s(from_ns), s(to_ns)],
        written_s: [s(from_ns), s(end)],
        samples: written as u64,
        samples_cut: (total - written) as u64,
    })
}

/// One sample: its slices, the flows and ages of the packets it used, its instants.
fn sample(
    out: &mut Events<'_>,
    (input, records): (&TraceInput, &[AgentRecords]),
    index: &Index,
    agent: u32,
    j: usize,
) -> io::Result<()> {
    let r = &records[agent as usize];
    let s = &r.samples[j];
    slices(out, agent, s)?;
    let use_ns = use_instant(s);
    if let Some(&(a, b)) = index.ages_at[agent as usize].get(&s.t_ns) {
        for (age, &first) in r.ages[a..b]
            .iter()
            .zip(&index.first_use[agent as usize][a..b])
        {
            out.counter(agent, s.t_ns, age)?;
            let sent = index.sent_at[agent as usize].get(&(age.from, age.t_ns - age.age_ns));
            if let Some(&sent_ns) = sent.filter(|_| first) {
                out.flow(age.from, sent_ns, agent, use_ns)?;
            }
        }
    }
    let prev = j.checked_sub(1).map(|p| &r.samples[p]);
    if s.coasted && !prev.is_some_and(|p| p.coasted) {
        out.instant(agent, s.t_ns, "coasting", Args::None)?;
    }
    if s.safe_stop && !prev.is_some_and(|p| p.safe_stop) {
        out.instant(agent, s.t_ns, "stopped safely", Args::None)?;
    }
    if s.lateness_ns > input.period_ns {
        let detail = format!(
            "release woke {:.3} ms late, more than the period",
            s.lateness_ns as f64 / 1e6
        );
        let wake = s.t_ns + s.lateness_ns;
        out.instant(agent, wake, "host stall", Args::Detail { detail: &detail })?;
    }
    Ok(())
}

/// Where a sample used its packets: inside its drain phase, or inside the sample when
/// the loop measured no phases.
fn use_instant(s: &SampleRecord) -> i64 {
    let wake = s.t_ns + s.lateness_ns.max(0);
    let p = &s.phases;
    if p.measured() {
        wake + i64::from(p.drain_ns + p.step_ns) / 2
    } else {
        wake + s.compute_wall_ns as i64 / 2
    }
}

/// The sample slice and, inside it, lateness and the loop's phases.
fn slices(out: &mut Events<'_>, agent: u32, s: &SampleRecord) -> io::Result<()> {
    let lateness = s.lateness_ns.max(0);
    let wake = s.t_ns + lateness;
    let p: &LoopPhases = &s.phases;
    let busy = if p.measured() {
        i64::from(p.end_ns)
    } else {
        s.compute_wall_ns as i64
    };
    out.slice(
        agent,
        "sample",
        s.t_ns,
        lateness + busy,
        Args::Sample {
            k: s.k,
            lateness_us: lateness as f64 / 1e3,
            compute_wall_us: s.compute_wall_ns as f64 / 1e3,
            deadline_miss: s.deadline_miss,
        },
    )?;
    if lateness > 0 {
        out.slice(agent, "late", s.t_ns, lateness, Args::None)?;
    }
    if p.measured() {
        for (name, from, to) in p.spans() {
            let from = wake + i64::from(from);
            out.slice(agent, name, from, wake + i64::from(to) - from, Args::None)?;
        }
    }
    Ok(())
}

/// The arguments of one event (a few fixed shapes, so no map per event).
#[derive(serde::Serialize)]
#[serde(untagged)]
enum Args<'a> {
    None,
    Sample {
        k: u64,
        lateness_us: f64,
        compute_wall_us: f64,
        deadline_miss: bool,
    },
    Age {
        ms: f64,
    },
    Detail {
        detail: &'a str,
    },
    Name {
        name: &'a str,
    },
    Process {
        name: &'a str,
        agent: u32,
        os_pid: Option<u32>,
        core: Option<u32>,
        offset_ns: i64,
        depth: u32,
    },
    Labels {
        labels: &'a str,
    },
    SortIndex {
        sort_index: u32,
    },
}

impl Args<'_> {
    fn is_none(&self) -> bool {
        matches!(self, Args::None)
    }
}

/// One trace event.
#[derive(serde::Serialize)]
struct Event<'a> {
    name: &'a str,
    #[serde(skip_serializing_if = "str::is_empty")]
    cat: &'a str,
    ph: &'static str,
    /// µs since t0.
    ts: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    dur: Option<f64>,
    pid: u32,
    tid: u32,
    #[serde(skip_serializing_if = "Option::is_none")]
    id: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    bp: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    s: Option<&'static str>,
    #[serde(skip_serializing_if = "Args::is_none")]
    args: Args<'a>,
}

impl<'a> Event<'a> {
    fn new(name: &'a str, ph: &'static str, t_ns: i64, pid: u32) -> Event<'a> {
        Event {
            name,
            cat: "",
            ph,
            ts: us(t_ns),
            dur: None,
            pid,
            tid: pid,
            id: None,
            bp: None,
            s: None,
            args: Args::None,
        }
    }
}

/// ns since t0 to the trace's µs (never before t0: Perfetto rejects negative times).
fn us(t_ns: i64) -> f64 {
    t_ns.max(0) as f64 / 1e3
}

/// The event stream: each event handed to `put` (an element of the trace's sequence).
struct Events<'a> {
    put: &'a mut dyn FnMut(&Event) -> io::Result<()>,
    /// The bytes written to the file, and of them those before the first event.
    written: &'a Cell<u64>,
    before: u64,
    events: u64,
    flows: u64,
}

impl<'a> Events<'a> {
    fn new(put: &'a mut dyn FnMut(&Event) -> io::Result<()>, written: &'a Cell<u64>) -> Self {
        Events {
            put,
            written,
            before: written.get(),
            events: 0,
            flows: 0,
        }
    }

    /// The bytes of the events so far (and their separators).
    fn bytes(&self) -> u64 {
        self.written.get() - self.before
    }

    fn event(&mut self, e: &Event) -> io::Result<()> {
        (self.put)(e)?;
        self.events += 1;
        Ok(())
    }

    fn slice(
        &mut self,
        agent: u32,
        name: &str,
        t_ns: i64,
        dur_ns: i64,
        args: Args,
    ) -> io::Result<()> {
        self.event(&Event {
            dur: Some(dur_ns.max(0) as f64 / 1e3),
            args,
            ..Event::new(name, "X", t_ns, agent + 1)
        })
    }

    fn instant(&mut self, agent: u32, t_ns: i64, name: &str, args: Args) -> io::Result<()> {
        self.event(&Event {
            cat: "fault",
            s: Some("t"),
            args,
            ..Event::new(name, "i", t_ns, agent + 1)
        })
    }

    fn counter(&mut self, agent: u32, t_ns: i64, age: &AgeRecord) -> io::Result<()> {
        // Perfetto draws a counter track per argument, named after the event and the
        // argument: "packet age from 0 ms".
        let name = format!("packet age from {}", age.from);
        self.event(&Event {
            args: Args::Age {
                ms: age.age_ns as f64 / 1e6,
            },
            ..Event::new(&name, "C", t_ns, agent + 1)
        })
    }

    /// A packet of `from` published at `sent_ns`, used by `to` at `used_ns`.
    fn flow(&mut self, from: u32, sent_ns: i64, to: u32, used_ns: i64) -> io::Result<()> {
        let id = Some(self.flows);
        let name = "packet";
        self.event(&Event {
            cat: "packet",
            id,
            ..Event::new(name, "s", sent_ns, from + 1)
        })?;
        self.event(&Event {
            cat: "packet",
            id,
            bp: Some("e"),
            ..Event::new(name, "f", used_ns, to + 1)
        })?;
        self.flows += 1;
        Ok(())
    }
}

/// A writer that counts the bytes it passes on.
struct Counted<'a, W: Write> {
    w: W,
    n: &'a Cell<u64>,
}

impl<W: Write> Write for Counted<'_, W> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.w.write(buf)?;
        self.n.set(self.n.get() + n as u64);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.w.flush()
    }
}

/// What a trace holds, as [`validate`] reads it back.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TraceShape {
    /// Per agent id, its `sample` slices.
    pub samples: std::collections::BTreeMap<u32, usize>,
    /// Agents with a `process_name`.
    pub named: Vec<u32>,
    /// Flows paired start to finish.
    pub flows: usize,
    /// Instants as (agent id, name).
    pub instants: Vec<(u32, String)>,
}

/// Checks a parsed `trace.json` against the trace event format as this module writes it:
/// every event has `ph`, `ts` (>= 0) and `pid` (>= 1); durations are non-negative;
/// every flow id has exactly one `s` and one `f` (with `"bp": "e"`), the start not after
/// the finish. Returns what it holds, or the first problem.
pub fn validate(trace: &serde_json::Value) -> Result<TraceShape, String> {
    let events = trace["traceEvents"]
        .as_array()
        .ok_or("no traceEvents array")?;
    let mut shape = TraceShape::default();
    let mut flows: HashMap<u64, [Option<f64>; 2]> = HashMap::new();
    for e in events {
        let (Some(ph), Some(ts), Some(pid)) =
            (e["ph"].as_str(), e["ts"].as_f64(), e["pid"].as_u64())
        else {
            return Err(format!("an event without ph, ts or pid: {e}"));
        };
        if ts < 0.0 || pid == 0 {
            return Err(format!("negative ts or pid 0: {e}"));
        }
        let agent = pid as u32 - 1;
        let name = e["name"].as_str().unwrap_or_default();
        match ph {
            "X" => {
                if !e["dur"].as_f64().is_some_and(|d| d >= 0.0) {
                    return Err(format!("a slice without a duration >= 0: {e}"));
                }
                if name == "sample" {
                    *shape.samples.entry(agent).or_default() += 1;
                }
            }
            "M" if name == "process_name" => shape.named.push(agent),
            "i" => shape.instants.push((agent, name.to_string())),
            "s" | "f" => {
                let id = e["id"]
                    .as_u64()
                    .ok_or_else(|| format!("a flow without id: {e}"))?;
                if ph == "f" && e["bp"] != "e" {
                    return Err(format!("a flow end not bound to its slice: {e}"));
                }
                let slot = &mut flows.entry(id).or_default()[usize::from(ph == "f")];
                if slot.replace(ts).is_some() {
                    return Err(format!("flow {id} has two {ph} events"));
                }
            }
            _ => {}
        }
    }
    for (id, ends) in &flows {
        match ends {
            [Some(s), Some(f)] if s <= f => shape.flows += 1,
            _ => return Err(format!("flow {id} does not pair up forwards: {ends:?}")),
        }
    }
    Ok(shape)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::synthetic_run;

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("phalanx-trace-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d.join("trace.json")
    }

    fn written(
        name: &str,
        span: TraceSpan,
        max_bytes: u64,
        faults: &[TraceFault],
    ) -> (serde_json::Value, TraceStats) {
        let (_, run) = synthetic_run(6.0);
        let input = TraceInput {
            scenario: "synthetic",
            period_ns: 20_000_000,
            agents: &run.agents,
            faults,
        };
        let path = tmp(name);
        let records = TraceRecords::of_records(span, &run.records, max_bytes);
        let stats = write_trace(&path, &input, &records, max_bytes)
            .unwrap()
            .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let _ = std::fs::remove_dir_all(path.parent().unwrap());
        // An event a line, between the file's head and its otherData.
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], r#"{"displayTimeUnit":"ns","traceEvents":["#);
        assert_eq!(lines.len() as u64, stats.events + 2);
        for line in &lines[1..lines.len() - 1] {
            let event = line.strip_suffix(',').unwrap_or(line);
            assert!(
                serde_json::from_str::<serde_json::Value>(event).is_ok(),
                "{line}"
            );
        }
        assert!(lines[lines.len() - 1].starts_with(r#"],"otherData":{"#));
        (serde_json::from_str(&text).unwrap(), stats)
    }

    fn in_window(span: TraceSpan) -> [usize; 3] {
        let (_, run) = synthetic_run(6.0);
        let (lo, hi) = extent(&run.records);
        let w = span.windows(lo, hi);
        std::array::from_fn(|i| {
            let t = run.records[i].samples.iter().map(|s| s.t_ns);
            t.filter(|t| w.iter().any(|w| (w.0..w.1).contains(t)))
                .count()
        })
    }

    #[test]
    fn trace_follows_the_format_with_a_track_and_a_slice_per_sample_in_its_windows() {
        let span = TraceSpan::Ends {
            first_s: 2.0,
            last_s: 1.0,
        };
        let fault = TraceFault {
            t_ns: 3_000_000_000,
            agent: 2,
            kind: "died",
            detail: "pid 1002 ended with signal 9",
        };
        let (trace, stats) = written("format", span, MAX_TRACE_BYTES, &[fault]);
        let shape = validate(&trace).unwrap();
        assert_eq!(shape.named, vec![0, 1, 2]);
        let want = in_window(span);
        for (agent, n) in want.iter().enumerate() {
            assert_eq!(shape.samples[&(agent as u32)], *n, "agent {agent}");
        }
        assert_eq!(stats.samples_written as usize, want.iter().sum::<usize>());
        assert_eq!(stats.windows.len(), 2);
        assert!(stats.samples_left_out > 0);
        // The leader's packets reach both followers; each used packet gets one flow.
        assert!(shape.flows > 100, "{}", shape.flows);
        assert_eq!(shape.flows as u64, stats.flows);
        assert!(shape.instants.contains(&(2, "died".into())));
        // Agent 2 wakes three periods late once (synthetic k = 203): a host stall.
        assert!(
            shape.instants.contains(&(2, "host stall".into())),
            "{:?}",
            shape.instants
        );
        let meta = &trace["otherData"]["phalanx_trace"]["holds"];
        assert_eq!(meta["samples_written"], stats.samples_written);
        let kinds: Vec<&str> = trace["traceEvents"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["pid"] == 2 && e["ph"] == "X")
            .filter_map(|e| e["name"].as_str())
            .collect();
        for phase in LoopPhases::NAMES.iter().chain(&["late", "sample"]) {
            assert!(kinds.contains(phase), "no {phase} slice");
        }
    }

    #[test]
    fn flows_go_from_the_senders_publish_to_the_receivers_first_use_as_the_ages_say() {
        let (trace, _) = written("flows", TraceSpan::All, MAX_TRACE_BYTES, &[]);
        let (_, run) = synthetic_run(6.0);
        let events = trace["traceEvents"].as_array().unwrap();
        let ends: Vec<&serde_json::Value> = events.iter().filter(|e| e["ph"] == "f").collect();
        // One flow per distinct (receiver, stamp) in the age records.
        let mut used = std::collections::BTreeSet::new();
        for r in &run.records {
            used.extend(r.ages.iter().map(|a| (a.to, a.from, a.t_ns - a.age_ns)));
        }
        assert_eq!(ends.len(), used.len());
        for f in ends {
            let s = events
                .iter()
                .find(|e| e["ph"] == "s" && e["id"] == f["id"])
                .unwrap();
            assert_eq!(s["pid"], 1, "from the leader: {s}");
            assert_ne!(f["pid"], 1, "to a follower: {f}");
        }
    }

    #[test]
    fn the_byte_budget_cuts_each_window_and_the_metadata_says_so() {
        let span = TraceSpan::Ends {
            first_s: 3.0,
            last_s: 1.0,
        };
        let (trace, stats) = written("budget", span, 200_000, &[]);
        validate(&trace).unwrap();
        assert!(stats.bytes < 200_000 + 4_000, "{}", stats.bytes);
        for w in &stats.windows {
            assert!(w.samples > 0 && w.samples_cut > 0, "{w:?}");
            assert!(w.written_s[1] < w.requested_s[1], "{w:?}");
        }
        let holds = &trace["otherData"]["phalanx_trace"]["holds"]["windows"];
        assert_eq!(holds.as_array().unwrap().len(), 2);
    }

    #[test]
    fn trace_seconds_parse_first_last_zero_and_all() {
        let p = |s: &str| s.parse::<TraceSpan>();
        assert_eq!(p("10,2").unwrap(), TraceSpan::DEFAULT);
        assert_eq!(
            p("5").unwrap(),
            TraceSpan::Ends {
                first_s: 5.0,
                last_s: 0.0
            }
        );
        assert_eq!(p("0").unwrap(), TraceSpan::Off);
        assert_eq!(p("0,0").unwrap(), TraceSpan::Off);
        assert_eq!(p("all").unwrap(), TraceSpan::All);
        for bad in ["", "-1", "1,2,3", "ten", "1,nan", "inf"] {
            let e = p(bad).unwrap_err();
            assert!(e.contains("FIRST[,LAST]"), "{bad}: {e}");
        }
        assert_eq!(TraceSpan::DEFAULT.to_string(), "10,2");
    }

    #[test]
    fn windows_merge_when_they_overlap_and_stay_inside_the_run() {
        let s = 1_000_000_000;
        assert_eq!(TraceSpan::DEFAULT.windows(0, 5 * s), vec![(0, 5 * s + 1)]);
        assert_eq!(
            TraceSpan::DEFAULT.windows(0, 20 * s),
            vec![(0, 10 * s), (18 * s + 1, 20 * s + 1)]
        );
        assert!(TraceSpan::Off.windows(0, s).is_empty());
        let path = tmp("off");
        let input = TraceInput {
            scenario: "x",
            period_ns: 1,
            agents: &[],
            faults: &[],
        };
        let off = TraceRecords::of_records(TraceSpan::Off, &[], 1);
        assert!(write_trace(&path, &input, &off, 1).unwrap().is_none());
        assert!(!path.exists());
        let _ = std::fs::remove_dir_all(path.parent().unwrap());
    }
}
