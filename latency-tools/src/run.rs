//! What the outputs of a run are made of: the recorders, statistics and summaries the one
//! stream of a run's files ([`crate::stream`]) fills as records pass, and
//! [`redraw_report`], which draws `report.html` again from those files alone.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::hlog::{HistogramSink, IntervalValues, Recording};
use agents::run_records::{AgentInfo, AgentRecords, PacketFate, PacketRecord, SampleRecord};

use crate::files::{self, EventRow, PacketRow, TrajectoryRow, secs, write_atomic};
use crate::hist::{self, HistogramSet, MetricStats};
use crate::meta::{Machine, RunMeta};
use crate::recorder::{AgentRecorder, LateClass, Metric, Tracked, tag};
use crate::report::{self, PlotSeries, Plotted, ReportInput};
use crate::summary::{
    AgentSummary, CONSENSUS_TOLERANCE_M, Condition26, ConsensusReached, CpuPerSample, CpuStat,
    HeadingLimit, RunSummary, SteadyCost, Totals,
};
use crate::{FileFailure, ReportError};

/// At most this many skipped releases are filled in per gap (a stalled agent would
/// otherwise make millions).
const MAX_FILLED_PER_GAP: u64 = 100_000;

/// The releases an agent skipped between its sample `prev` `(k, t_ns)` and its next
/// sample, of index `next_k` and woken at `wake_ns` (ns since t0), as `(release_ns,
/// lateness_ns)`: every release in between, late by the next wake-up; at most
/// [`MAX_FILLED_PER_GAP`] of one gap.
pub fn skipped_releases(
    (prev_k, prev_t_ns): (u64, i64),
    next_k: u64,
    wake_ns: i64,
    period_ns: i64,
) -> impl Iterator<Item = (i64, i64)> {
    let gap = next_k.saturating_sub(prev_k + 1).min(MAX_FILLED_PER_GAP);
    (1..=gap).map(move |j| {
        let release = prev_t_ns + j as i64 * period_ns;
        (release, wake_ns - release)
    })
}

/// How the stream of a run's files ([`crate::stream::write_run_streamed`]) thins what it
/// writes, and which of them it writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WriteOptions {
    /// `trajectories.csv` (and the report's trajectory plots) keep the samples whose
    /// index k is a multiple of this; the summary and every other file use every sample.
    pub decimate: u64,
    /// The caller writes `summary.json` itself, once, after adding what it knows besides
    /// (a launcher's faults, processes and completion): the summary is returned and not
    /// written here.
    pub summary_to_caller: bool,
    /// Only the files every model has (`metrics.csv`, `events.csv`, `packets.csv`,
    /// `histograms.hlog`, `hgrm/`): the model writes its own `trajectories.csv` and the
    /// caller `report.html`; seed 001's `reference.csv` is not written.
    pub timing_only: bool,
    /// Only what the summary needs: `summary.json` and `metrics.csv`; no streamed files
    /// (`trajectories.csv`, `packets.csv`, `events.csv`, `histograms.hlog`), no `.hgrm`
    /// files, no `report.html` (nor its timing figures) and no `reference.csv`
    /// (`phalanx sweep`'s runs that are not kept, of which only `summary.json` is read).
    pub outcomes_only: bool,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions {
            decimate: 1,
            summary_to_caller: false,
            timing_only: false,
            outcomes_only: false,
        }
    }
}

/// The list of files a run directory holds, with the `.hgrm` file of every non-empty
/// histogram of `totals` (name, text).
fn hgrm_files(totals: &[AgentRecorder]) -> Vec<(String, String)> {
    totals
        .iter()
        .flat_map(|rec| {
            rec.metrics()
                .into_iter()
                .map(move |(m, t)| (rec.agent(), m, t))
        })
        .filter(|(_, _, t)| !t.hist.is_empty())
        .map(|(a, m, t)| {
            (
                format!("{}/{}.hgrm", files::HGRM_DIR, tag(a, m)),
                hist::hgrm(&t.hist),
            )
        })
        .collect()
}

/// Every non-empty histogram of `totals` as a set (what the report reads), borrowed.
pub(crate) fn histogram_set(totals: &[AgentRecorder]) -> HistogramSet<'_> {
    HistogramSet::borrowing(totals.iter().flat_map(|rec| {
        rec.metrics()
            .into_iter()
            .filter(|(_, t)| !t.hist.is_empty())
            .map(move |(metric, t)| (rec.agent(), metric, &t.hist))
    }))
}

/// Draws `report.html` again in `dir` from `summary.json`, `trajectories.csv`,
/// `packets.csv`, `reference.csv` and `histograms.hlog` of an earlier run.
pub fn redraw_report(dir: &Path) -> Result<PathBuf, ReportError> {
    let summary_path = dir.join(files::SUMMARY_JSON);
    let text = std::fs::read_to_string(&summary_path).map_err(|source| ReportError::Read {
        path: summary_path.clone(),
        source,
    })?;
    let summary: RunSummary = serde_json::from_str(&text).map_err(|e| ReportError::Parse {
        path: summary_path.clone(),
        line: e.line(),
        message: e.to_string(),
    })?;
    let hlog_path = dir.join(files::HLOG);
    let hlog = std::fs::read(&hlog_path).map_err(|source| ReportError::Read {
        path: hlog_path.clone(),
        source,
    })?;
    let histograms = HistogramSet::from_hlog(&hlog).map_err(|e| match e {
        ReportError::Histogram { tag, message } => ReportError::Histogram {
            tag,
            message: format!("{}: {message}", hlog_path.display()),
        },
        other => other,
    })?;
    let reference = files::read_reference(&dir.join(files::REFERENCE_CSV))?;
    let trajectories = files::read_trajectories(&dir.join(files::TRAJECTORIES_CSV))?;
    let packets = files::read_packets(&dir.join(files::PACKETS_CSV))?;
    let page = report::html(&ReportInput {
        summary: &summary,
        reference: &reference,
        trajectories: &trajectories,
        packets: &packets,
        histograms: &histograms,
    })?;
    let path = dir.join(files::REPORT_HTML);
    write_atomic(&path, page.as_bytes())?;
    Ok(path)
}

pub(crate) struct Outputs<'a> {
    pub(crate) dir: &'a Path,
    pub(crate) failures: Vec<FileFailure>,
    /// [`WriteOptions::summary_to_caller`].
    pub(crate) summary_to_caller: bool,
    /// [`WriteOptions::timing_only`].
    pub(crate) timing_only: bool,
    /// [`WriteOptions::outcomes_only`].
    pub(crate) outcomes_only: bool,
}

impl Outputs<'_> {
    pub(crate) fn put(&mut self, name: &str, bytes: &[u8]) {
        if let Err(e) = write_atomic(&self.dir.join(name), bytes) {
            self.fail(name, e.to_string());
        }
    }

    pub(crate) fn fail(&mut self, name: &str, message: String) {
        self.failures.push(FileFailure {
            path: self.dir.join(name),
            message,
        });
    }

    /// Writes what follows from the summary and the histograms (`summary.json` with the
    /// list of files, `metrics.csv`, `reference.csv`, the `.hgrm` files and
    /// `report.html`), after the streamed files; the error names every file that failed.
    pub(crate) fn finish(
        mut self,
        meta: &RunMeta,
        mut summary: RunSummary,
        totals: &[AgentRecorder],
        histograms: &HistogramSet<'_>,
        series: &PlotSeries,
    ) -> Result<RunSummary, ReportError> {
        // The `.hgrm` files' text is made on a thread of its own while the page is drawn.
        let (hgrm, page) = std::thread::scope(|scope| {
            let hgrm = (!self.outcomes_only).then(|| scope.spawn(|| hgrm_files(totals)));
            let plotted = Plotted {
                summary: &summary,
                reference: &meta.reference,
                series,
                histograms,
            };
            let page = match (self.outcomes_only, self.timing_only) {
                (true, _) => None,
                (false, true) => Some(report::timing_figures(&plotted).map(Page::Figures)),
                (false, false) => Some(report::html_of(&plotted).map(Page::Html)),
            };
            let hgrm = hgrm.map_or_else(Vec::new, |h| {
                h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))
            });
            (hgrm, page)
        });
        let model_file = |name: &&str| {
            [
                files::TRAJECTORIES_CSV,
                files::REFERENCE_CSV,
                files::REPORT_HTML,
            ]
            .contains(name)
        };
        let unneeded = |name: &&str| ![files::SUMMARY_JSON, files::METRICS_CSV].contains(name);
        summary.files = [
            files::SUMMARY_JSON,
            files::METRICS_CSV,
            files::EVENTS_CSV,
            files::TRAJECTORIES_CSV,
            files::PACKETS_CSV,
            files::REFERENCE_CSV,
            files::HLOG,
            files::REPORT_HTML,
        ]
        .iter()
        .filter(|name| !(self.timing_only && model_file(name)))
        .filter(|name| !(self.outcomes_only && unneeded(name)))
        .map(|s| s.to_string())
        .chain(hgrm.iter().map(|(name, _)| name.clone()))
        .collect();
        if let Some(Ok(Page::Figures(f))) = &page {
            summary.timing_figures = Some(f.clone());
        }
        if !self.summary_to_caller {
            match serde_json::to_vec_pretty(&summary) {
                Ok(json) => self.put(files::SUMMARY_JSON, &json),
                Err(e) => self.fail(files::SUMMARY_JSON, e.to_string()),
            }
        }
        self.put(files::METRICS_CSV, metrics_csv(&summary).as_bytes());
        for (name, text) in &hgrm {
            self.put(name, text.as_bytes());
        }
        if !self.outcomes_only && !self.timing_only {
            self.put(files::REFERENCE_CSV, &files::reference_csv(&meta.reference));
        }
        match page {
            None | Some(Ok(Page::Figures(_))) => {}
            Some(Ok(Page::Html(page))) => self.put(files::REPORT_HTML, page.as_bytes()),
            Some(Err(e)) => self.fail(files::REPORT_HTML, e.to_string()),
        }
        if self.failures.is_empty() {
            Ok(summary)
        } else {
            Err(ReportError::Outputs {
                failures: self.failures,
                summary: Box::new(summary),
            })
        }
    }
}

/// What [`Outputs::finish`] drew: a page of its own, or the figures a model's page takes.
enum Page {
    Html(String),
    Figures(String),
}

/// One thing an agent recorded, at its time.
#[derive(Clone, Copy)]
pub(crate) enum Item {
    Sample(usize),
    /// A release the loop skipped, with the lateness it would have had.
    Skipped {
        lateness_ns: i64,
    },
    Packet(usize),
    Age(usize),
}

pub(crate) fn neighbours(r: &AgentRecords) -> Vec<u32> {
    let mut n: Vec<u32> = r
        .packets
        .iter()
        .map(|p| p.from)
        .chain(r.ages.iter().map(|a| a.from))
        .collect();
    n.sort_unstable();
    n.dedup();
    n
}

/// Items of one agent in time order, its `skipped` releases `(release_ns, lateness_ns)`
/// among them.
pub(crate) fn timeline(r: &AgentRecords, skipped: &[(i64, i64)]) -> Vec<(i64, Item)> {
    let mut items: Vec<(i64, Item)> =
        Vec::with_capacity(skipped.len() + r.samples.len() + r.packets.len() + r.ages.len());
    let skip = |(release, lateness_ns): (i64, i64)| (release, Item::Skipped { lateness_ns });
    items.extend(skipped.iter().copied().map(skip));
    for (i, s) in r.samples.iter().enumerate() {
        items.push((s.t_ns, Item::Sample(i)));
    }
    for (i, p) in r.packets.iter().enumerate() {
        items.push((packet_time(p), Item::Packet(i)));
    }
    for (i, a) in r.ages.iter().enumerate() {
        items.push((a.t_ns, Item::Age(i)));
    }
    items.sort_by_key(|(t, _)| *t);
    items
}

/// When a packet enters its receiver's timeline: at its reception, or at its sending when
/// it was dropped.
pub fn packet_time(p: &PacketRecord) -> i64 {
    if p.fate == PacketFate::Dropped {
        p.send_ns
    } else {
        p.recv_ns
    }
}

fn event(t_ns: i64, agent: u32, kind: &'static str, peer: Option<u32>, value_ns: f64) -> EventRow {
    EventRow {
        t_s: secs(t_ns),
        agent,
        kind,
        peer,
        value_us: value_ns / 1000.0,
    }
}

fn class_event(
    class: LateClass,
    late: &'static str,
    too_late: &'static str,
) -> Option<&'static str> {
    match class {
        LateClass::OnTime => None,
        LateClass::Late => Some(late),
        LateClass::TooLate => Some(too_late),
    }
}

/// Feeds one item into `rec`, noting any event.
pub(crate) fn replay(
    rec: &mut impl Recording,
    r: &AgentRecords,
    t_ns: i64,
    item: Item,
    events: &mut Vec<EventRow>,
) {
    let me = rec.agent();
    match item {
        Item::Sample(i) => {
            let s = &r.samples[i];
            let class = rec.record_release(s.lateness_ns);
            if let Some(kind) = class_event(class, "late", "too_late") {
                events.push(event(t_ns, me, kind, None, s.lateness_ns as f64));
            }
            rec.record_compute(
                s.compute_wall_ns,
                s.cpu_law_ns,
                s.cpu_prediction_ns,
                s.cpu_observer_ns,
                s.cpu_executor_ns,
            );
            if s.deadline_miss {
                rec.count_deadline_miss();
                events.push(event(
                    t_ns,
                    me,
                    "deadline_miss",
                    None,
                    s.compute_wall_ns as f64,
                ));
            }
            if s.horizon_miss {
                rec.count_horizon_miss();
                events.push(event(t_ns, me, "horizon_miss", None, 0.0));
            }
        }
        Item::Skipped { lateness_ns } => {
            rec.record_skipped_release(lateness_ns);
            events.push(event(t_ns, me, "skipped_release", None, lateness_ns as f64));
        }
        Item::Packet(i) => {
            let p = &r.packets[i];
            match p.fate {
                PacketFate::Delivered => {
                    let latency = p.recv_ns - p.send_ns;
                    let class = rec.record_transport(p.from, latency);
                    if let Some(kind) = class_event(class, "packet_late", "packet_too_late") {
                        events.push(event(t_ns, me, kind, Some(p.from), latency as f64));
                    }
                }
                PacketFate::Dropped => {
                    rec.count_drop(p.from);
                    events.push(event(t_ns, me, "packet_dropped", Some(p.from), f64::NAN));
                }
                PacketFate::Rejected => {
                    rec.count_rejection(p.from);
                    events.push(event(t_ns, me, "packet_rejected", Some(p.from), f64::NAN));
                }
            }
        }
        Item::Age(i) => {
            let a = &r.ages[i];
            if rec.record_age(a.from, a.age_ns) {
                events.push(event(
                    t_ns,
                    me,
                    "age_over_bound",
                    Some(a.from),
                    a.age_ns as f64,
                ));
            }
            if a.age_ns < 0 {
                events.push(event(
                    t_ns,
                    me,
                    "negative_age",
                    Some(a.from),
                    a.age_ns as f64,
                ));
            }
        }
    }
}

/// How records are replayed into the recorders, from the run's meta.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ReplaySetup {
    /// M T: ages above it are counted.
    pub(crate) age_bound_ns: i64,
    /// The length of one interval of `histograms.hlog`.
    pub(crate) interval_ns: i64,
}

impl ReplaySetup {
    pub(crate) fn new(meta: &RunMeta) -> Self {
        let period_ns = meta.period_ns().max(1);
        ReplaySetup {
            age_bound_ns: meta.m as i64 * period_ns,
            interval_ns: ((meta.hlog_interval_s * 1e9) as i64).max(1),
        }
    }
}

/// The recorders of every agent: its values of the interval being replayed (for the log),
/// and its recorder over the whole run.
pub(crate) struct Recorders {
    pub(crate) interval: Vec<IntervalValues>,
    pub(crate) totals: Vec<AgentRecorder>,
}

/// Replays one agent's items of one interval into its recorder over the run (noting the
/// events) and into the interval's values.
pub(crate) struct IntervalReplay<'r> {
    total: &'r mut AgentRecorder,
    interval: &'r mut IntervalValues,
    events: &'r mut Vec<EventRow>,
    scratch: &'r mut Vec<EventRow>,
}

impl IntervalReplay<'_> {
    /// Item `item` of `r`, at `t_ns`.
    pub(crate) fn item(&mut self, r: &AgentRecords, t_ns: i64, item: Item) {
        replay(self.total, r, t_ns, item, self.events);
        replay(self.interval, r, t_ns, item, self.scratch);
        self.scratch.clear();
    }
}

impl Recorders {
    /// For the agents `infos`, each receiving from its `neighbours`.
    pub(crate) fn new(
        meta: &RunMeta,
        infos: &[AgentInfo],
        neighbours: &[Vec<u32>],
        age_bound_ns: i64,
    ) -> Self {
        let phases = meta.cpu_phases;
        Recorders {
            interval: infos
                .iter()
                .zip(neighbours)
                .map(|(info, n)| IntervalValues::new(info.id, n, meta.late_classes))
                .map(|v| if phases { v } else { v.without_phases() })
                .collect(),
            totals: infos
                .iter()
                .zip(neighbours)
                .map(|(info, n)| AgentRecorder::new(info.id, n, meta.late_classes, age_bound_ns))
                .map(|r| if phases { r } else { r.without_phases() })
                .collect(),
        }
    }

    /// Replays interval `n`: `feed(agent, replay)` hands that agent's items of the interval
    /// to `replay` in time order; each agent's interval then goes to `log` (if it could be
    /// opened). Returns the interval's events in time and agent order.
    pub(crate) fn close_interval<L: HistogramSink>(
        &mut self,
        mut log: Option<&mut L>,
        n: i64,
        interval_ns: i64,
        mut feed: impl FnMut(usize, &mut IntervalReplay<'_>),
    ) -> Result<Vec<EventRow>, ReportError> {
        let start = Duration::from_nanos((n * interval_ns) as u64);
        let length = Duration::from_nanos(interval_ns as u64);
        let mut events = Vec::new();
        let mut scratch = Vec::new();
        for (a, values) in self.interval.iter_mut().enumerate() {
            feed(
                a,
                &mut IntervalReplay {
                    total: &mut self.totals[a],
                    interval: values,
                    events: &mut events,
                    scratch: &mut scratch,
                },
            );
            if let Some(log) = log.as_deref_mut() {
                values.write(log, start, length)?;
            }
        }
        events.sort_by(|a, b| a.t_s.total_cmp(&b.t_s).then(a.agent.cmp(&b.agent)));
        Ok(events)
    }
}

/// Every agent's summary from its sample statistics and its recorder over the run.
pub(crate) fn agent_summaries(
    meta: &RunMeta,
    infos: &[AgentInfo],
    stats: &[SampleStats],
    totals: &[AgentRecorder],
) -> Vec<AgentSummary> {
    infos
        .iter()
        .enumerate()
        .map(|(i, info)| {
            let mut a = agent_summary(info, &stats[i], &totals[i], meta.gains.get(i));
            if !meta.cpu_phases {
                // The model's whole step is recorded as the law's share of the total.
                let c = &mut a.cpu_per_sample;
                (c.law, c.prediction, c.observer) = Default::default();
            }
            a
        })
        .collect()
}

fn cpu_stat(t: &Tracked) -> CpuStat {
    let m = MetricStats::from_histogram(&t.hist);
    CpuStat {
        mean_us: m.mean_us,
        p50_us: m.p50_us,
        p99_us: m.p99_us,
    }
}

/// The neutral element of a sum of reals as `Iterator::sum` starts it, so that a sum
/// gathered one value at a time equals the one the iterator gives.
fn zero() -> f64 {
    std::iter::empty::<f64>().sum()
}

/// The largest finite value seen.
fn finite_max(max: &mut Option<f64>, v: f64) {
    if v.is_finite() {
        *max = Some(max.map_or(v, |m| m.max(v)));
    }
}

/// What the summary reads of one agent's samples, gathered one sample at a time in the
/// order the agent took them, so that a streamed run keeps no sample.
#[derive(Clone, Debug)]
pub(crate) struct SampleStats {
    /// Samples at or after this instant are in the steady window (steady_after_s).
    steady_ns: i64,
    samples: u64,
    steady_count: u64,
    steady_square_sum: f64,
    steady_max: Option<f64>,
    prediction_max: Option<f64>,
    /// The first sample of the run of samples, up to the last one seen, whose |e_i| is
    /// below [`CONSENSUS_TOLERANCE_M`] (None when the last one's is not).
    settled_ns: Option<i64>,
    gamma_norm_max: f64,
    law_evals_sum: f64,
    law_evals_max: u32,
    zoh_steps_sum: f64,
    zoh_steps_max: u32,
    w_clips: u64,
    /// The samples that measured the loop's phases (none in virtual time), for the
    /// executor's breakdown.
    measured: crate::breakdown::BreakdownStats,
    /// The check samples, against the thread CPU clock.
    check: crate::cpu_check::CpuCheckStats,
    /// None when the run names no agent (no leader depth, no ts).
    cost: Option<CostStats>,
}

/// The sums and counts of [`SteadyCost`] over the samples from its window's start.
#[derive(Clone, Debug)]
struct CostStats {
    start_ns: i64,
    count: u64,
    law_evals_sum: f64,
    zoh_steps_sum: f64,
    cpu_sum: f64,
    error_square_sum: f64,
    error_max: f64,
    disturbed: u64,
    /// How often each value occurred, for exact medians.
    law_evals: BTreeMap<u32, u64>,
    zoh_steps: BTreeMap<u32, u64>,
    cpu_ns: crate::counts::ValueCounts,
}

impl SampleStats {
    /// For one agent of a run whose leader (the first agent) is `leader`.
    pub(crate) fn new(meta: &RunMeta, leader: Option<&AgentInfo>) -> Self {
        let cost = leader.map(|l| {
            // ts = d_0 M T.
            let ts_ns = i64::from(l.depth) * i64::from(meta.m) * meta.period_ns();
            CostStats {
                start_ns: ts_ns.max((meta.steady_after_s * 1e9).round() as i64),
                count: 0,
                law_evals_sum: zero(),
                zoh_steps_sum: zero(),
                cpu_sum: zero(),
                error_square_sum: zero(),
                error_max: f64::NEG_INFINITY,
                disturbed: 0,
                law_evals: BTreeMap::new(),
                zoh_steps: BTreeMap::new(),
                cpu_ns: crate::counts::ValueCounts::default(),
            }
        });
        SampleStats {
            steady_ns: (meta.steady_after_s * 1e9) as i64,
            samples: 0,
            steady_count: 0,
            steady_square_sum: zero(),
            steady_max: None,
            prediction_max: None,
            settled_ns: None,
            gamma_norm_max: 0.0,
            law_evals_sum: zero(),
            law_evals_max: 0,
            zoh_steps_sum: zero(),
            zoh_steps_max: 0,
            w_clips: 0,
            measured: crate::breakdown::BreakdownStats::default(),
            check: crate::cpu_check::CpuCheckStats::new(meta.hlog_interval_s, meta.period_ns()),
            cost,
        }
    }

    /// Adds the agent's next sample.
    pub(crate) fn add(&mut self, s: &SampleRecord) {
        self.samples += 1;
        let e = s.error[0].hypot(s.error[1]);
        // NaN (rho unknown) is not below.
        if e < CONSENSUS_TOLERANCE_M {
            self.settled_ns.get_or_insert(s.t_ns);
        } else {
            self.settled_ns = None;
        }
        if s.t_ns >= self.steady_ns {
            self.steady_count += 1;
            self.steady_square_sum += e * e;
            finite_max(&mut self.steady_max, e);
        }
        finite_max(&mut self.prediction_max, s.prediction_error_m);
        if s.gamma_norm.is_finite() {
            self.gamma_norm_max = f64::max(self.gamma_norm_max, s.gamma_norm);
        }
        self.law_evals_sum += s.law_evals as f64;
        self.law_evals_max = self.law_evals_max.max(s.law_evals);
        self.zoh_steps_sum += s.zoh_steps as f64;
        self.zoh_steps_max = self.zoh_steps_max.max(s.zoh_steps);
        self.w_clips += s.w_clips as u64;
        self.measured.add(s);
        self.check.add(s);
        if let Some(c) = self.cost.as_mut().filter(|c| s.t_ns >= c.start_ns) {
            c.add(s);
        }
    }

    /// Means and medians over the samples at or after max(ts, steady_after_s), with
    /// ts = d_0 M T from the leader's depth, M and T, and the tracking error over the same
    /// samples, so that cost and accuracy are compared on one window.
    fn steady_cost(&self) -> Option<SteadyCost> {
        let c = self.cost.as_ref()?;
        if c.count == 0 {
            return None;
        }
        let n = c.count as f64;
        Some(SteadyCost {
            start_s: secs(c.start_ns),
            samples: c.count,
            law_evals_per_sample_mean: c.law_evals_sum / n,
            zoh_steps_per_sample_mean: c.zoh_steps_sum / n,
            cpu_ns_per_sample_mean: c.cpu_sum / n,
            law_evals_per_sample_median: lower_median(&c.law_evals, c.count)?,
            zoh_steps_per_sample_median: lower_median(&c.zoh_steps, c.count)?,
            cpu_ns_per_sample_median: c.cpu_ns.at_rank(c.count.checked_sub(1)? / 2)?,
            disturbed_samples: c.disturbed,
            error_rms_m: Some((c.error_square_sum / n).sqrt()),
            error_max_m: Some(c.error_max),
        })
    }
}

impl CostStats {
    fn add(&mut self, s: &SampleRecord) {
        let cpu = s.cpu_law_ns + s.cpu_prediction_ns + s.cpu_observer_ns;
        self.count += 1;
        self.law_evals_sum += f64::from(s.law_evals);
        self.zoh_steps_sum += f64::from(s.zoh_steps);
        self.cpu_sum += cpu as f64;
        self.error_square_sum += s.error[0].powi(2) + s.error[1].powi(2);
        self.error_max = f64::max(self.error_max, s.error[0].hypot(s.error[1]));
        self.disturbed += u64::from(s.coasted || s.safe_stop || s.horizon_miss || s.deadline_miss);
        *self.law_evals.entry(s.law_evals).or_default() += 1;
        *self.zoh_steps.entry(s.zoh_steps).or_default() += 1;
        self.cpu_ns.add(cpu);
    }
}

/// The lower median of `len` values counted in `counts` (None when there are none).
fn lower_median<T: Copy>(counts: &BTreeMap<T, u64>, len: u64) -> Option<T> {
    let want = len.checked_sub(1)? / 2;
    let mut seen = 0;
    for (&v, &c) in counts {
        seen += c;
        if seen > want {
            return Some(v);
        }
    }
    None
}

/// [`SampleStats::steady_cost`] of `samples`.
#[cfg(test)]
fn steady_cost(
    meta: &RunMeta,
    records: &agents::run_records::RunRecords,
    samples: &[SampleRecord],
) -> Option<SteadyCost> {
    let mut s = SampleStats::new(meta, records.agents.first());
    samples.iter().for_each(|x| s.add(x));
    s.steady_cost()
}

fn agent_summary(
    info: &AgentInfo,
    s: &SampleStats,
    rec: &AgentRecorder,
    gains: Option<&crate::meta::GainNorms>,
) -> AgentSummary {
    let n = s.samples.max(1) as f64;
    let mut metrics: BTreeMap<String, MetricStats> = rec
        .metrics()
        .into_iter()
        .map(|(m, t)| (m.name(), MetricStats::from_tracked(m, t)))
        .collect();
    let cpu_check = s.check.finish().map(|(check, gaps)| {
        metrics.insert(crate::cpu_check::GAP_METRIC.into(), gaps);
        check
    });
    AgentSummary {
        id: info.id,
        depth: info.depth,
        horizon: info.horizon,
        offset_ns: info.offset_ns,
        core: info.core,
        pid: info.pid,
        priority: info.priority,
        samples: s.samples,
        steady_error_max_m: s.steady_max,
        steady_error_rms_m: (s.steady_count > 0)
            .then(|| (s.steady_square_sum / s.steady_count as f64).sqrt()),
        prediction_error_max_m: s.prediction_max,
        settled_s: s.settled_ns.map(secs),
        horizon_misses: rec.counters.horizon_misses,
        law_evals_per_sample_mean: s.law_evals_sum / n,
        law_evals_per_sample_max: s.law_evals_max,
        zoh_steps_per_sample_mean: s.zoh_steps_sum / n,
        zoh_steps_per_sample_max: s.zoh_steps_max,
        w_clips: s.w_clips,
        gamma_norm_max: s.gamma_norm_max,
        condition_26_measured: gains.map(|g| g.k_norm + s.gamma_norm_max * g.k_minus_i_norm),
        deadline_misses: rec.counters.deadline_misses,
        late: rec.lateness.late,
        too_late: rec.lateness.too_late,
        counters: rec.counters,
        cpu_per_sample: CpuPerSample {
            law: cpu_stat(&rec.cpu_law),
            prediction: cpu_stat(&rec.cpu_prediction),
            observer: cpu_stat(&rec.cpu_observer),
            total: cpu_stat(&rec.cpu_total),
            executor: cpu_stat(&rec.cpu_executor),
        },
        executor_cpu_breakdown_ns: s.measured.breakdown(),
        cpu_check,
        steady_cost: s.steady_cost(),
        metrics,
    }
}

/// The run's summary from its agents' summaries; `named` are the agents the records name.
pub(crate) fn summarise(
    meta: &RunMeta,
    named: &[AgentInfo],
    agents: Vec<AgentSummary>,
    events: u64,
) -> RunSummary {
    let measured_max = agents
        .iter()
        .filter_map(|a| a.condition_26_measured)
        .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
    let totals = Totals {
        samples: agents.iter().map(|a| a.samples).sum(),
        deadline_misses: agents.iter().map(|a| a.deadline_misses).sum(),
        horizon_misses: agents.iter().map(|a| a.horizon_misses).sum(),
        late: agents.iter().map(|a| a.late).sum(),
        too_late: agents.iter().map(|a| a.too_late).sum(),
        drops: agents.iter().map(|a| a.counters.drops).sum(),
        rejections: agents.iter().map(|a| a.counters.rejections).sum(),
        ages_over_bound: agents.iter().map(|a| a.counters.ages_over_bound).sum(),
        events,
    };
    RunSummary {
        schema_version: crate::schema::RUN_SUMMARY,
        phalanx_version: env!("CARGO_PKG_VERSION").to_string(),
        scenario: meta.scenario.clone(),
        scenario_file: meta.scenario_file.clone(),
        model: meta.model.clone(),
        mode: meta.mode,
        horizon_rule: meta.horizon_rule.clone(),
        plant_clock: meta.plant_clock.clone(),
        period_s: meta.period_s,
        m: meta.m,
        seed: meta.seed,
        duration_s: meta.duration_s,
        steady_after_s: meta.steady_after_s,
        late_classes: meta.late_classes,
        hlog_interval_s: meta.hlog_interval_s,
        condition_26: Condition26 {
            a_priori: meta.condition_26_a_priori,
            a_priori_ok: meta.condition_26_a_priori_ok,
            measured_max,
            measured_ok: measured_max.map(|v| v < 1.0),
            gamma_norm_max: agents.iter().map(|a| a.gamma_norm_max).fold(0.0, f64::max),
        },
        heading_limit: HeadingLimit {
            v_star_mps: meta.v_star_mps,
            v_peak_mps: meta.v_peak_mps,
            ok: meta.v_peak_mps < meta.v_star_mps,
        },
        consensus: Some(consensus_reached(&agents)),
        totals,
        machine: Machine {
            clock_source: meta.clock_source.clone(),
            ..Machine::detect(
                named.iter().map(|a| a.priority).collect(),
                meta.baseline.clone(),
            )
        },
        agents,
        files: Vec::new(),
        timing_figures: None,
    }
}

/// Consensus is reached when every agent (that took a sample) ended settled, at the
/// latest of their instants.
fn consensus_reached(agents: &[AgentSummary]) -> ConsensusReached {
    let sampled = || agents.iter().filter(|a| a.samples > 0);
    let reached_ok = sampled().next().is_some() && sampled().all(|a| a.settled_s.is_some());
    ConsensusReached {
        tolerance_m: CONSENSUS_TOLERANCE_M,
        reached_ok,
        reached_s: reached_ok.then(|| {
            sampled()
                .filter_map(|a| a.settled_s)
                .fold(f64::MIN, f64::max)
        }),
    }
}

/// One sample as a row of `trajectories.csv`.
pub(crate) fn trajectory_row(s: &SampleRecord) -> TrajectoryRow {
    TrajectoryRow {
        t_s: secs(s.t_ns),
        agent: s.agent,
        x: s.state[0],
        y: s.state[1],
        phi: s.state[2],
        v: s.input[0],
        w: s.input[1],
        e_x: s.error[0],
        e_y: s.error[1],
    }
}

/// One packet as a row of `packets.csv` with an empty `fate`, and its fate's text (no
/// allocation: the writer thread formats many).
pub(crate) fn packet_row_fate(p: &PacketRecord) -> (PacketRow, &'static str) {
    let delivered = p.fate == PacketFate::Delivered;
    let some = |ns: i64, ok: bool| if ok { secs(ns) } else { f64::NAN };
    let fate = match p.fate {
        PacketFate::Delivered => "delivered",
        PacketFate::Dropped => "dropped",
        PacketFate::Rejected => "rejected",
    };
    let row = PacketRow {
        t_send_s: secs(p.send_ns),
        t_recv_s: some(p.recv_ns, p.fate != PacketFate::Dropped),
        from: p.from,
        to: p.to,
        age_s: some(p.visible_ns - p.sample_ns, delivered),
        t_sample_s: secs(p.sample_ns),
        t_visible_s: some(p.visible_ns, delivered),
        fate: String::new(),
    };
    (row, fate)
}

/// `metrics.csv`: one row per agent and metric.
pub const METRICS_HEADER: &str =
    "agent,metric,count,p50_us,p90_us,p99_us,p999_us,max_us,mean_us,late,too_late,clamped,negative";

fn metrics_csv(summary: &RunSummary) -> String {
    let mut s = String::from(METRICS_HEADER);
    s.push('\n');
    for a in &summary.agents {
        let mut names: Vec<(&String, &MetricStats)> = a.metrics.iter().collect();
        // Report order: per-agent metrics first, then edges, as the recorder lists them.
        names.sort_by_key(|(n, _)| Metric::parse(n));
        for (name, m) in names {
            s.push_str(&metrics_row(a.id, name, m));
        }
    }
    s
}

/// One `metrics.csv` row, in [`METRICS_HEADER`] order.
pub(crate) fn metrics_row(agent: u32, name: &str, m: &MetricStats) -> String {
    let f = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
    let u = |x: Option<u64>| x.map(|v| v.to_string()).unwrap_or_default();
    format!(
        "{agent},{name},{},{},{},{},{},{},{},{},{},{},{}\n",
        m.count,
        f(m.p50_us),
        f(m.p90_us),
        f(m.p99_us),
        f(m.p999_us),
        f(m.max_us),
        f(m.mean_us),
        u(m.late),
        u(m.too_late),
        m.clamped,
        m.negative
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::synthetic_run;

    fn tmp_dir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("latency-tools-run-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn json(dir: &Path) -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join(files::SUMMARY_JSON)).unwrap())
            .unwrap()
    }

    #[test]
    fn write_run_writes_every_file_and_the_required_summary_fields() {
        let dir = tmp_dir("all");
        let (meta, records) = synthetic_run(6.0);
        let summary = crate::write_run(&dir, &meta, &records).unwrap();
        for f in &summary.files {
            assert!(dir.join(f).is_file(), "{f} missing");
        }
        let v = json(&dir);
        for key in [
            "scenario",
            "mode",
            "horizon_rule",
            "T_s",
            "M",
            "agents",
            "condition_26",
            "heading_limit",
            "steady_after_s",
            "machine",
        ] {
            assert!(v.get(key).is_some(), "summary.json lacks {key}");
        }
        assert_eq!(v["mode"], "active");
        assert_eq!(v["M"], 3);
        assert_eq!(v["schema_version"], crate::schema::RUN_SUMMARY);
        for key in ["a_priori", "measured_max"] {
            assert!(v["condition_26"][key].is_number(), "condition_26.{key}");
        }
        for key in ["v_star_mps", "v_peak_mps"] {
            assert!(v["heading_limit"][key].is_number());
        }
        for key in ["kernel", "cpu_model", "cores", "priorities_granted"] {
            assert!(v["machine"].get(key).is_some(), "machine.{key}");
        }
        let agents = v["agents"].as_array().unwrap();
        assert_eq!(agents.len(), 3);
        for a in agents {
            for key in [
                "id",
                "depth",
                "horizon",
                "steady_error_max_m",
                "steady_error_rms_m",
                "prediction_error_max_m",
                "horizon_misses",
                "law_evals_per_sample_mean",
                "law_evals_per_sample_max",
                "zoh_steps_per_sample_mean",
                "w_clips",
                "pid",
                "core",
                "offset_ns",
                "priority",
                "deadline_misses",
                "cpu_per_sample",
                "metrics",
            ] {
                assert!(a.get(key).is_some(), "agent lacks {key}");
            }
            assert!(a["cpu_per_sample"]["law"]["mean_us"].is_number());
            assert!(a["cpu_per_sample"]["prediction"]["p99_us"].is_number());
            assert!(a["cpu_per_sample"]["law"]["p50_us"].is_number());
            // The synthetic records carry the executor's own CPU, as real runs do.
            let executor_p50 = a["cpu_per_sample"]["executor"]["p50_us"].as_f64().unwrap();
            assert!((1.4..2.3).contains(&executor_p50), "{executor_p50}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn counts_follow_the_records() {
        let dir = tmp_dir("counts");
        let (meta, records) = synthetic_run(6.0);
        let s = crate::write_run(&dir, &meta, &records).unwrap();
        let misses: u64 = records
            .records
            .iter()
            .flat_map(|r| &r.samples)
            .filter(|s| s.deadline_miss)
            .count() as u64;
        let drops = records
            .records
            .iter()
            .flat_map(|r| &r.packets)
            .filter(|p| p.fate == PacketFate::Dropped)
            .count() as u64;
        assert!(misses > 0 && drops > 0);
        assert_eq!(s.totals.deadline_misses, misses);
        assert_eq!(s.totals.drops, drops);
        assert_eq!(s.totals.rejections, 1);
        assert_eq!(s.agents[1].horizon_misses, 1);
        // Agent 2 skipped two releases, filled in by coordinated-omission correction.
        assert_eq!(s.agents[2].counters.skipped_releases, 2);
        assert_eq!(
            s.agents[2].metrics["lateness"].count,
            s.agents[2].samples + 2
        );
        let events = std::fs::read_to_string(dir.join(files::EVENTS_CSV)).unwrap();
        assert_eq!(
            events
                .lines()
                .filter(|l| l.contains(",deadline_miss,"))
                .count() as u64,
            misses
        );
        assert_eq!(
            events
                .lines()
                .filter(|l| l.contains(",packet_dropped,"))
                .count() as u64,
            drops
        );
        assert!(events.lines().any(|l| l.contains(",too_late,")));
        assert!(events.lines().any(|l| l.contains(",skipped_release,")));
        // Steady error: max over the window after steady_after_s.
        let steady_ns = (meta.steady_after_s * 1e9) as i64;
        let max = records.records[1]
            .samples
            .iter()
            .filter(|s| s.t_ns >= steady_ns)
            .map(|s| s.error[0].hypot(s.error[1]))
            .fold(0.0, f64::max);
        assert_eq!(s.agents[1].steady_error_max_m, Some(max));
        let c26 = s.condition_26.measured_max.unwrap();
        assert!((c26 - (0.8 + s.condition_26.gamma_norm_max * 0.3)).abs() < 1e-12);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_model_without_phases_gets_only_the_files_every_model_has_and_its_total() {
        let dir = tmp_dir("timing-only");
        let (mut meta, records) = synthetic_run(6.0);
        meta.cpu_phases = false;
        let options = WriteOptions {
            timing_only: true,
            ..WriteOptions::default()
        };
        let s = crate::stream::write_records(&dir, &meta, &records, &options).unwrap();
        for f in [
            files::TRAJECTORIES_CSV,
            files::REFERENCE_CSV,
            files::REPORT_HTML,
        ] {
            assert!(!dir.join(f).exists(), "{f} is the model's");
            assert!(!s.files.iter().any(|x| x == f), "{f} listed");
        }
        let metrics = std::fs::read_to_string(dir.join(files::METRICS_CSV)).unwrap();
        assert!(metrics.contains(",cpu_total,"), "{metrics}");
        assert!(metrics.contains(",transport_from_0,"), "{metrics}");
        for phase in ["cpu_law", "cpu_prediction", "cpu_observer"] {
            assert!(!metrics.contains(phase), "{phase} in {metrics}");
            assert!(!s.agents[0].metrics.contains_key(phase));
        }
        let section = crate::run_section::RunSection::of(&s, false);
        assert!(section.agents[0].cpu_per_sample.law.is_none());
        assert_eq!(section.totals.samples, s.totals.samples);
        assert_eq!(section.agents[2].counters.skipped_releases, 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn steady_cost_counts_only_samples_from_ts_and_the_steady_window() {
        let (mut meta, mut records) = synthetic_run(2.0);
        meta.steady_after_s = 0.0;
        // ts = d_0 M T = 2 * 3 * 20 ms; before it no law runs.
        let ts_ns = 120_000_000;
        for s in &mut records.records[0].samples {
            if s.t_ns < ts_ns {
                s.law_evals = 0;
            }
        }
        let samples = &records.records[0].samples;
        let a = steady_cost(&meta, &records, samples).unwrap();
        assert!((a.start_s - 0.12).abs() < 1e-12);
        let late = samples.iter().filter(|s| s.t_ns >= ts_ns).count() as u64;
        assert!(late > 0 && late < samples.len() as u64);
        assert_eq!(a.samples, late);
        assert_eq!(a.law_evals_per_sample_mean, 10.0);
        assert_eq!(a.zoh_steps_per_sample_mean, 7.0);
        assert_eq!(a.law_evals_per_sample_median, 10);
        assert_eq!(a.zoh_steps_per_sample_median, 7);
        assert_eq!(a.disturbed_samples, 0);
        let s1 = &records.records[1].samples;
        let disturbed = s1
            .iter()
            .filter(|s| s.t_ns >= ts_ns && (s.horizon_miss || s.deadline_miss))
            .count() as u64;
        assert!(disturbed > 0);
        assert_eq!(
            steady_cost(&meta, &records, s1).unwrap().disturbed_samples,
            disturbed
        );
        assert!(a.cpu_ns_per_sample_mean > 0.0);
        assert!(a.cpu_ns_per_sample_median > 0);
        let errors: Vec<f64> = samples
            .iter()
            .filter(|s| s.t_ns >= ts_ns)
            .map(|s| s.error[0].hypot(s.error[1]))
            .collect();
        let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
        assert!((a.error_rms_m.unwrap() - rms).abs() <= 1e-12 * rms);
        assert_eq!(a.error_max_m, errors.iter().copied().reduce(f64::max));
        // A steady window after ts starts the count there.
        meta.steady_after_s = 1.0;
        let w = steady_cost(&meta, &records, samples).unwrap();
        assert_eq!(w.start_s, 1.0);
        assert_eq!(
            w.samples,
            samples.iter().filter(|s| s.t_ns >= 1_000_000_000).count() as u64
        );
    }

    #[test]
    fn summary_percentiles_agree_with_the_histogram_files() {
        let dir = tmp_dir("pct");
        let (meta, records) = synthetic_run(6.0);
        let s = crate::write_run(&dir, &meta, &records).unwrap();
        let set = HistogramSet::from_hlog(&std::fs::read(dir.join(files::HLOG)).unwrap()).unwrap();
        let mut checked = 0;
        for a in &s.agents {
            for (name, m) in &a.metrics {
                let metric = Metric::parse(name).unwrap();
                let Some(h) = set.get(a.id, metric) else {
                    assert_eq!(
                        m.count, 0,
                        "{name} of {} has values but no log intervals",
                        a.id
                    );
                    continue;
                };
                let from_log = MetricStats::from_histogram(h);
                assert_eq!(from_log.count, m.count);
                assert_eq!(from_log.p50_us, m.p50_us, "{} {name}", a.id);
                assert_eq!(from_log.p90_us, m.p90_us);
                assert_eq!(from_log.p99_us, m.p99_us);
                assert_eq!(from_log.p999_us, m.p999_us);
                assert_eq!(from_log.max_us, m.max_us);
                let hgrm =
                    std::fs::read_to_string(dir.join(format!("hgrm/{}.hgrm", tag(a.id, metric))))
                        .unwrap();
                let (max, count) = hist::parse_hgrm_footer(&hgrm).unwrap();
                assert_eq!(count, m.count);
                assert!((max - m.max_us.unwrap()).abs() < 1e-3);
                checked += 1;
            }
        }
        assert!(checked >= 3 * 6 + 2 * 2);
        // metrics.csv carries the same numbers.
        let csv = std::fs::read_to_string(dir.join(files::METRICS_CSV)).unwrap();
        let p99 = s.agents[0].metrics["lateness"].p99_us.unwrap();
        assert!(csv.lines().any(|l| l.starts_with("0,lateness,")
            && l.split(',').nth(5) == Some(p99.to_string().as_str())));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn redraw_report_gives_the_same_page_from_the_files() {
        let dir = tmp_dir("rebuild");
        let (meta, records) = synthetic_run(4.0);
        crate::write_run(&dir, &meta, &records).unwrap();
        let first = std::fs::read_to_string(dir.join(files::REPORT_HTML)).unwrap();
        std::fs::remove_file(dir.join(files::REPORT_HTML)).unwrap();
        redraw_report(&dir).unwrap();
        let second = std::fs::read_to_string(dir.join(files::REPORT_HTML)).unwrap();
        for (id, _) in report::PLOTS {
            assert!(second.contains(&format!("id=\"plot-{id}\"")), "{id}");
        }
        assert_eq!(first.len(), second.len());
        assert_eq!(first, second);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn one_failing_file_does_not_stop_the_others_and_is_named() {
        let dir = tmp_dir("fail");
        std::fs::create_dir_all(dir.join(files::EVENTS_CSV)).unwrap();
        std::fs::write(dir.join(files::EVENTS_CSV).join("keep"), b"x").unwrap();
        let (meta, records) = synthetic_run(2.0);
        let err = crate::write_run(&dir, &meta, &records).unwrap_err();
        let ReportError::Outputs { failures, summary } = &err else {
            panic!("{err}")
        };
        assert_eq!(failures.len(), 1);
        assert!(err.to_string().contains("events.csv"), "{err}");
        assert_eq!(summary.agents.len(), 3);
        assert!(dir.join(files::REPORT_HTML).is_file());
        assert!(dir.join(files::SUMMARY_JSON).is_file());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn redraw_names_a_missing_file() {
        let dir = tmp_dir("missing");
        std::fs::create_dir_all(&dir).unwrap();
        let e = redraw_report(&dir).unwrap_err().to_string();
        assert!(e.contains("summary.json"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
