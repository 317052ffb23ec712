//! Live recorders for one agent process: fixed-bound histograms and counters.
//!
//! Everything is allocated in [`AgentRecorder::new`]; the `record_*` and `count_*` methods
//! never allocate, never resize and never panic, so the executor can call them inside its
//! real-time loop. Values above the histogram bound are clamped to it and counted, negative
//! ones are clamped to 0 and counted. The run's `histograms.hlog` is written from them by
//! [`crate::hlog`].

use hdrhistogram::Histogram;

/// Highest value a histogram tracks, ns (10 s); larger values are clamped and counted.
pub const HIGHEST_NS: u64 = 10_000_000_000;
/// Significant decimal digits kept by every histogram.
pub const SIGFIG: u8 = 3;

/// A fresh histogram with the recorders' fixed bounds (1 ns .. [`HIGHEST_NS`], 3 digits),
/// auto-resize off.
pub fn new_histogram() -> Histogram<u64> {
    let mut h = Histogram::new_with_bounds(1, HIGHEST_NS, SIGFIG)
        .expect("1 ns .. 10 s at 3 digits are valid histogram bounds");
    h.auto(false);
    h
}

/// Late classes as in iRobot's ros2-performance: a value is `late` above `late_ns` (up to
/// and including `too_late_ns`) and `too_late` above `too_late_ns`. The two are disjoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LateClasses {
    pub late_ns: u64,
    pub too_late_ns: u64,
}

/// A scenario's `[report]` classes (validated: neither is negative).
impl From<agents::scenario::LateClasses> for LateClasses {
    fn from(c: agents::scenario::LateClasses) -> Self {
        LateClasses {
            late_ns: c.late_ns as u64,
            too_late_ns: c.too_late_ns as u64,
        }
    }
}

/// Which late class a value falls in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LateClass {
    OnTime,
    Late,
    TooLate,
}

impl LateClasses {
    /// The defaults for sample period `period_ns`: late above min(0.2 T, 5 ms), too late
    /// above min(T, 50 ms).
    pub fn for_period(period_ns: u64) -> LateClasses {
        LateClasses {
            late_ns: (period_ns / 5).min(5_000_000),
            too_late_ns: period_ns.min(50_000_000),
        }
    }

    pub fn classify(&self, value_ns: i64) -> LateClass {
        if value_ns > self.too_late_ns as i64 {
            LateClass::TooLate
        } else if value_ns > self.late_ns as i64 {
            LateClass::Late
        } else {
            LateClass::OnTime
        }
    }
}

/// What one agent measures. Per-edge metrics carry the sending neighbour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Metric {
    /// Wake-up minus planned release.
    Lateness,
    /// Wall time from wake-up to publish.
    ComputeWall,
    /// Thread CPU time in the control law.
    CpuLaw,
    /// Thread CPU time in active prediction.
    CpuPrediction,
    /// Thread CPU time in observer reconstruction.
    CpuObserver,
    /// Thread CPU time of the three together.
    CpuTotal,
    /// Thread CPU time of a sample outside the control code: the executor's own work.
    CpuExecutor,
    /// Packet age at use: receiver sample time minus sender stamp.
    Age { from: u32 },
    /// One-way transport latency: reception minus publication.
    Transport { from: u32 },
}

impl Metric {
    /// Metrics every agent has, in report order.
    pub const PER_AGENT: [Metric; 7] = [
        Metric::Lateness,
        Metric::ComputeWall,
        Metric::CpuLaw,
        Metric::CpuPrediction,
        Metric::CpuObserver,
        Metric::CpuTotal,
        Metric::CpuExecutor,
    ];

    /// The name used in tags, CSV files and `summary.json`, e.g. `lateness`, `age_from_0`.
    pub fn name(&self) -> String {
        match self {
            Metric::Lateness => "lateness".into(),
            Metric::ComputeWall => "compute_wall".into(),
            Metric::CpuLaw => "cpu_law".into(),
            Metric::CpuPrediction => "cpu_prediction".into(),
            Metric::CpuObserver => "cpu_observer".into(),
            Metric::CpuTotal => "cpu_total".into(),
            Metric::CpuExecutor => "cpu_executor".into(),
            Metric::Age { from } => format!("age_from_{from}"),
            Metric::Transport { from } => format!("transport_from_{from}"),
        }
    }

    /// One of the phases of the control code (law, prediction, observer), which a
    /// model may not report.
    pub fn is_phase(&self) -> bool {
        matches!(
            self,
            Metric::CpuLaw | Metric::CpuPrediction | Metric::CpuObserver
        )
    }

    pub fn parse(name: &str) -> Option<Metric> {
        let per_agent = Metric::PER_AGENT.into_iter().find(|m| m.name() == name);
        if per_agent.is_some() {
            return per_agent;
        }
        if let Some(from) = name.strip_prefix("age_from_") {
            return from.parse().ok().map(|from| Metric::Age { from });
        }
        name.strip_prefix("transport_from_")
            .and_then(|from| from.parse().ok())
            .map(|from| Metric::Transport { from })
    }

    /// Whether the late classes apply (times that should stay well below the period).
    pub fn has_late_classes(&self) -> bool {
        matches!(
            self,
            Metric::Lateness | Metric::ComputeWall | Metric::Transport { .. }
        )
    }
}

/// The HdrHistogram log tag of one agent's metric: `a<agent>.<metric>`.
pub fn tag(agent: u32, metric: Metric) -> String {
    format!("a{agent}.{}", metric.name())
}

/// The inverse of [`tag`].
pub fn parse_tag(tag: &str) -> Option<(u32, Metric)> {
    let (agent, metric) = tag.strip_prefix('a')?.split_once('.')?;
    Some((agent.parse().ok()?, Metric::parse(metric)?))
}

/// One histogram with its out-of-range counts and late classes.
#[derive(Clone, Debug)]
pub struct Tracked {
    pub hist: Histogram<u64>,
    /// Values above [`HIGHEST_NS`], recorded as [`HIGHEST_NS`].
    pub clamped: u64,
    /// Negative values, recorded as 0.
    pub negative: u64,
    pub late: u64,
    pub too_late: u64,
}

impl Tracked {
    pub(crate) fn new() -> Tracked {
        Tracked {
            hist: new_histogram(),
            clamped: 0,
            negative: 0,
            late: 0,
            too_late: 0,
        }
    }

    fn clamp(&mut self, value_ns: i64) -> u64 {
        if value_ns < 0 {
            self.negative += 1;
            0
        } else if value_ns as u64 > HIGHEST_NS {
            self.clamped += 1;
            HIGHEST_NS
        } else {
            value_ns as u64
        }
    }

    pub(crate) fn record(&mut self, value_ns: i64) {
        let v = self.clamp(value_ns);
        self.hist.saturating_record(v);
    }

    /// A duration read off an unsigned clock (CPU or wall time), saturated at `i64::MAX`.
    fn record_duration(&mut self, ns: u64) {
        self.record(ns.min(i64::MAX as u64) as i64);
    }

    pub(crate) fn record_classified(&mut self, value_ns: i64, classes: &LateClasses) -> LateClass {
        self.record(value_ns);
        self.count_class(value_ns, classes)
    }

    fn count_class(&mut self, value_ns: i64, classes: &LateClasses) -> LateClass {
        let class = classes.classify(value_ns);
        match class {
            LateClass::OnTime => {}
            LateClass::Late => self.late += 1,
            LateClass::TooLate => self.too_late += 1,
        }
        class
    }

    fn add(&mut self, other: &Tracked) {
        if other.hist.is_empty() && other.clamped + other.negative == 0 {
            return;
        }
        self.hist
            .add(&other.hist)
            .expect("recorder histograms share their bounds");
        self.clamped += other.clamped;
        self.negative += other.negative;
        self.late += other.late;
        self.too_late += other.too_late;
    }
}

/// The histograms of one incoming edge.
#[derive(Clone, Debug)]
pub struct EdgeRecorder {
    pub from: u32,
    pub age: Tracked,
    pub transport: Tracked,
    pub drops: u64,
    pub rejections: u64,
}

/// Event counters of one agent (a count absent from a file read back is 0).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Counters {
    pub samples: u64,
    /// Releases the loop skipped, filled in by coordinated-omission correction.
    pub skipped_releases: u64,
    pub deadline_misses: u64,
    pub horizon_misses: u64,
    pub packets_delivered: u64,
    pub drops: u64,
    pub rejections: u64,
    /// Packets used at an age above the bound M T (assumption 1 broken).
    pub ages_over_bound: u64,
    /// Packets from a sender this recorder has no edge for (not recorded elsewhere).
    pub unknown_sender: u64,
}

/// A cheap copy of the headline numbers, for a once-a-second live table.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LiveSnapshot {
    pub agent: u32,
    pub counters: Counters,
    pub lateness_p99_ns: u64,
    pub lateness_max_ns: u64,
    pub late: u64,
    pub too_late: u64,
    pub compute_wall_p99_ns: u64,
    pub cpu_total_p99_ns: u64,
    /// The largest age at use over all edges.
    pub age_max_ns: u64,
}

/// All live histograms and counters of one agent.
#[derive(Clone, Debug)]
pub struct AgentRecorder {
    agent: u32,
    classes: LateClasses,
    age_bound_ns: i64,
    pub lateness: Tracked,
    pub compute_wall: Tracked,
    pub cpu_law: Tracked,
    pub cpu_prediction: Tracked,
    pub cpu_observer: Tracked,
    pub cpu_total: Tracked,
    pub cpu_executor: Tracked,
    pub edges: Vec<EdgeRecorder>,
    pub counters: Counters,
    /// The model reports the phases of its control code (law, prediction, observer):
    /// without, only their total is among [`AgentRecorder::metrics`].
    phases: bool,
}

impl AgentRecorder {
    /// A recorder for `agent` receiving from `neighbours`; `age_bound_ns` is M T.
    pub fn new(agent: u32, neighbours: &[u32], classes: LateClasses, age_bound_ns: i64) -> Self {
        let edges = neighbours
            .iter()
            .map(|&from| EdgeRecorder {
                from,
                age: Tracked::new(),
                transport: Tracked::new(),
                drops: 0,
                rejections: 0,
            })
            .collect();
        AgentRecorder {
            agent,
            classes,
            age_bound_ns,
            lateness: Tracked::new(),
            compute_wall: Tracked::new(),
            cpu_law: Tracked::new(),
            cpu_prediction: Tracked::new(),
            cpu_observer: Tracked::new(),
            cpu_total: Tracked::new(),
            cpu_executor: Tracked::new(),
            edges,
            counters: Counters::default(),
            phases: true,
        }
    }

    /// The recorder of a model that reports no phases of its control code: `cpu_law`,
    /// `cpu_prediction` and `cpu_observer` are left out of [`AgentRecorder::metrics`].
    pub fn without_phases(mut self) -> Self {
        self.phases = false;
        self
    }

    pub fn agent(&self) -> u32 {
        self.agent
    }

    pub fn classes(&self) -> LateClasses {
        self.classes
    }

    fn edge(&mut self, from: u32) -> Option<&mut EdgeRecorder> {
        let found = self.edges.iter_mut().find(|e| e.from == from);
        if found.is_none() {
            self.counters.unknown_sender += 1;
        }
        found
    }

    /// Release lateness of one sample (wake-up minus planned release); returns its class.
    pub fn record_release(&mut self, lateness_ns: i64) -> LateClass {
        self.counters.samples += 1;
        self.lateness.record_classified(lateness_ns, &self.classes)
    }

    /// A release the loop skipped, with the lateness it would have had when served.
    pub fn record_skipped_release(&mut self, lateness_ns: i64) {
        self.counters.skipped_releases += 1;
        self.lateness.record_classified(lateness_ns, &self.classes);
    }

    /// Compute time of one sample: wall time, thread CPU by kind of work, and the
    /// executor's own thread CPU outside the control code (0 in virtual time: not recorded).
    pub fn record_compute(
        &mut self,
        wall_ns: u64,
        law_ns: u64,
        prediction_ns: u64,
        observer_ns: u64,
        executor_ns: u64,
    ) {
        let c = &self.classes;
        self.compute_wall
            .record_classified(wall_ns.min(i64::MAX as u64) as i64, c);
        self.cpu_law.record_duration(law_ns);
        self.cpu_prediction.record_duration(prediction_ns);
        self.cpu_observer.record_duration(observer_ns);
        let total = law_ns
            .saturating_add(prediction_ns)
            .saturating_add(observer_ns);
        self.cpu_total.record_duration(total);
        if executor_ns > 0 {
            self.cpu_executor.record_duration(executor_ns);
        }
    }

    pub fn count_deadline_miss(&mut self) {
        self.counters.deadline_misses += 1;
    }

    pub fn count_horizon_miss(&mut self) {
        self.counters.horizon_misses += 1;
    }

    /// Age at use of the packet from `from`; returns whether it exceeded M T.
    pub fn record_age(&mut self, from: u32, age_ns: i64) -> bool {
        let over = age_ns > self.age_bound_ns;
        if over {
            self.counters.ages_over_bound += 1;
        }
        if let Some(edge) = self.edge(from) {
            edge.age.record(age_ns);
        }
        over
    }

    /// One-way transport latency of a delivered packet from `from`; returns its class.
    pub fn record_transport(&mut self, from: u32, latency_ns: i64) -> LateClass {
        self.counters.packets_delivered += 1;
        let classes = self.classes;
        match self.edge(from) {
            Some(edge) => edge.transport.record_classified(latency_ns, &classes),
            None => classes.classify(latency_ns),
        }
    }

    pub fn count_drop(&mut self, from: u32) {
        self.counters.drops += 1;
        if let Some(edge) = self.edge(from) {
            edge.drops += 1;
        }
    }

    pub fn count_rejection(&mut self, from: u32) {
        self.counters.rejections += 1;
        if let Some(edge) = self.edge(from) {
            edge.rejections += 1;
        }
    }

    /// Headline numbers now; walks a few histograms, so call it about once a second.
    pub fn snapshot(&self) -> LiveSnapshot {
        LiveSnapshot {
            agent: self.agent,
            counters: self.counters,
            lateness_p99_ns: self.lateness.hist.value_at_quantile(0.99),
            lateness_max_ns: self.lateness.hist.max(),
            late: self.lateness.late,
            too_late: self.lateness.too_late,
            compute_wall_p99_ns: self.compute_wall.hist.value_at_quantile(0.99),
            cpu_total_p99_ns: self.cpu_total.hist.value_at_quantile(0.99),
            age_max_ns: self
                .edges
                .iter()
                .map(|e| e.age.hist.max())
                .max()
                .unwrap_or(0),
        }
    }

    /// Every metric with its histogram, per-agent ones first, then per edge.
    pub fn metrics(&self) -> Vec<(Metric, &Tracked)> {
        let mut out = vec![
            (Metric::Lateness, &self.lateness),
            (Metric::ComputeWall, &self.compute_wall),
            (Metric::CpuLaw, &self.cpu_law),
            (Metric::CpuPrediction, &self.cpu_prediction),
            (Metric::CpuObserver, &self.cpu_observer),
            (Metric::CpuTotal, &self.cpu_total),
            (Metric::CpuExecutor, &self.cpu_executor),
        ];
        if !self.phases {
            out.retain(|(m, _)| !m.is_phase());
        }
        for e in &self.edges {
            out.push((Metric::Age { from: e.from }, &e.age));
            out.push((Metric::Transport { from: e.from }, &e.transport));
        }
        out
    }

    /// Adds another recorder of the same agent and edges (e.g. one interval into the total).
    pub fn add(&mut self, other: &AgentRecorder) {
        self.lateness.add(&other.lateness);
        self.compute_wall.add(&other.compute_wall);
        self.cpu_law.add(&other.cpu_law);
        self.cpu_prediction.add(&other.cpu_prediction);
        self.cpu_observer.add(&other.cpu_observer);
        self.cpu_total.add(&other.cpu_total);
        self.cpu_executor.add(&other.cpu_executor);
        for theirs in &other.edges {
            if let Some(mine) = self.edges.iter_mut().find(|e| e.from == theirs.from) {
                mine.age.add(&theirs.age);
                mine.transport.add(&theirs.transport);
                mine.drops += theirs.drops;
                mine.rejections += theirs.rejections;
            }
        }
        let (a, b) = (&mut self.counters, &other.counters);
        a.samples += b.samples;
        a.skipped_releases += b.skipped_releases;
        a.deadline_misses += b.deadline_misses;
        a.horizon_misses += b.horizon_misses;
        a.packets_delivered += b.packets_delivered;
        a.drops += b.drops;
        a.rejections += b.rejections;
        a.ages_over_bound += b.ages_over_bound;
        a.unknown_sender += b.unknown_sender;
    }

    /// Clears every histogram and counter, keeping the allocation (for interval recording).
    pub fn reset(&mut self) {
        for t in [
            &mut self.lateness,
            &mut self.compute_wall,
            &mut self.cpu_law,
            &mut self.cpu_prediction,
            &mut self.cpu_observer,
            &mut self.cpu_total,
            &mut self.cpu_executor,
        ] {
            reset_tracked(t);
        }
        for e in &mut self.edges {
            reset_tracked(&mut e.age);
            reset_tracked(&mut e.transport);
            e.drops = 0;
            e.rejections = 0;
        }
        self.counters = Counters::default();
    }
}

fn reset_tracked(t: &mut Tracked) {
    // Resetting walks every count; an empty histogram has nothing to clear.
    if !t.hist.is_empty() {
        t.hist.reset();
    }
    t.clamped = 0;
    t.negative = 0;
    t.late = 0;
    t.too_late = 0;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn recorder() -> AgentRecorder {
        AgentRecorder::new(2, &[0, 1], LateClasses::for_period(20_000_000), 60_000_000)
    }

    #[test]
    fn default_late_classes_follow_ros2_performance() {
        // T = 20 ms: late above 4 ms, too late above 20 ms.
        assert_eq!(
            LateClasses::for_period(20_000_000),
            LateClasses {
                late_ns: 4_000_000,
                too_late_ns: 20_000_000
            }
        );
        // T = 1 s: capped at 5 ms and 50 ms.
        assert_eq!(
            LateClasses::for_period(1_000_000_000),
            LateClasses {
                late_ns: 5_000_000,
                too_late_ns: 50_000_000
            }
        );
        let c = LateClasses::for_period(20_000_000);
        assert_eq!(c.classify(4_000_000), LateClass::OnTime);
        assert_eq!(c.classify(4_000_001), LateClass::Late);
        assert_eq!(c.classify(20_000_000), LateClass::Late);
        assert_eq!(c.classify(20_000_001), LateClass::TooLate);
    }

    #[test]
    fn out_of_range_values_are_clamped_and_counted_not_panicking() {
        let mut r = recorder();
        r.record_release(-5);
        r.record_release(i64::MAX);
        r.record_compute(u64::MAX, u64::MAX, 1, 1, 1);
        r.record_age(0, 20 * HIGHEST_NS as i64);
        assert_eq!(r.lateness.negative, 1);
        assert_eq!(r.lateness.clamped, 1);
        assert_eq!(r.lateness.hist.len(), 2);
        assert!(r.lateness.hist.max() >= HIGHEST_NS);
        assert_eq!(r.compute_wall.clamped, 1);
        assert_eq!(r.cpu_total.clamped, 1);
        assert_eq!(r.edges[0].age.clamped, 1);
        assert_eq!(r.counters.ages_over_bound, 1);
    }

    #[test]
    fn recording_does_not_allocate_or_resize() {
        let mut r = recorder();
        let before = r.lateness.hist.distinct_values();
        for v in [
            0,
            1,
            999,
            1_000_000,
            HIGHEST_NS as i64,
            HIGHEST_NS as i64 * 3,
        ] {
            r.record_release(v);
        }
        assert_eq!(r.lateness.hist.distinct_values(), before);
        assert!(!r.lateness.hist.is_auto_resize());
    }

    #[test]
    fn packets_from_unknown_senders_are_counted_not_lost() {
        let mut r = recorder();
        r.record_transport(7, 10);
        r.count_drop(7);
        r.count_drop(0);
        assert_eq!(r.counters.unknown_sender, 2);
        assert_eq!(r.counters.drops, 2);
        assert_eq!(r.edges[0].drops, 1);
    }

    #[test]
    fn snapshot_reports_the_p99_and_counts() {
        let mut r = recorder();
        for i in 0..1000 {
            r.record_release(i * 1000);
        }
        r.count_deadline_miss();
        let s = r.snapshot();
        assert_eq!(s.counters.samples, 1000);
        assert_eq!(s.counters.deadline_misses, 1);
        let p99 = s.lateness_p99_ns as f64;
        assert!((p99 - 989_000.0).abs() / 989_000.0 < 0.002, "{p99}");
    }

    #[test]
    fn tags_round_trip() {
        for m in [
            Metric::Lateness,
            Metric::CpuTotal,
            Metric::Age { from: 12 },
            Metric::Transport { from: 0 },
        ] {
            assert_eq!(parse_tag(&tag(3, m)), Some((3, m)));
        }
        assert_eq!(parse_tag("a1.bogus"), None);
    }
}
