//! The check of an agent's per-sample figures against its thread CPU clock.
//!
//! The real-time loop times itself on the monotonic clock alone (vDSO, no system call),
//! so `cpu_executor_ns` and the model's own figure are awake time. On one sample in a few
//! (a check sample) it also reads the thread CPU clock around the same span
//! ([`LoopPhases::thread_check_ns`]) and the involuntary context switches since the last
//! check. Per interval of `histograms.hlog`, the check samples' monotonic and thread times
//! are summed: where they differ by more than [`AGREE_PCT`] %, or the thread was switched
//! out, the interval is *marked*: its figures hold time the thread did not run (another
//! thread, an interrupt, or time the host stole from the VM), and `summary.json` and
//! `metrics.csv` say so rather than count it silently as the agent's cost.

use agents::run_records::{LoopPhases, SampleRecord};
use hdrhistogram::Histogram;

use crate::hist::MetricStats;

/// The largest difference between the monotonic and thread CPU time of an interval's check
/// samples, %, for its figures to count as the thread's CPU.
pub const AGREE_PCT: f64 = 5.0;

/// What one check sample's comparison cannot resolve, ns: its two thread CPU reads'
/// jitter (the first after a sleep is the costly one), 0.2-0.5 µs at the 90th percentile on
/// the 2-vCPU KVM test box. An interval is marked only when its check samples' gap is
/// also above this much per sample, so that short samples (a few µs at 1 kHz) are not
/// marked for the reads' own noise.
pub const RESOLUTION_NS: u64 = 500;

/// The fewest check samples an interval of the check spans (where the run's rate allows):
/// one sample's thread time, read cold after a sleep, is off by up to a few µs.
pub const CHECKS_PER_INTERVAL: i64 = 8;

/// The first marked intervals `summary.json` lists.
const MARKED_LISTED: usize = 20;

/// The name of the check's row in `metrics.csv` and `metrics` of `summary.json`: per check
/// sample, its monotonic time less its thread CPU time (negative: the thread clock read
/// more).
pub const GAP_METRIC: &str = "cpu_check_gap";

/// What the check found for one agent (`agents[].cpu_check` of `summary.json`; absent in
/// virtual time, which has no check samples).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CpuCheck {
    /// Check samples.
    pub samples: u64,
    /// Their time from draining to the end of recording on the monotonic clock, summed, ns.
    pub wall_ns: u64,
    /// The same spans on the thread CPU clock, less the cost of its reads, ns.
    pub thread_ns: u64,
    /// (wall - thread) / thread over the unmarked intervals, %: the error of the figures
    /// against the thread clock (null: no unmarked interval).
    pub error_pct: Option<f64>,
    /// Intervals with at least one check sample: each `hlog_interval_s` long, or a
    /// whole number of those that holds [`CHECKS_PER_INTERVAL`] check samples.
    pub interval_s: f64,
    /// Intervals with at least one check sample.
    pub intervals: u64,
    /// Those whose check samples disagree by more than [`AGREE_PCT`] % (and by more than
    /// [`RESOLUTION_NS`] per check sample), or in which the thread was switched out
    /// involuntarily.
    pub marked_intervals: u64,
    /// Involuntary context switches of the loop thread seen by the check samples.
    pub involuntary_switches: u64,
    /// The starts of the first marked intervals, s since t0 (at most 20).
    pub marked_from_s: Vec<f64>,
}

/// One interval's sums.
#[derive(Clone, Copy, Debug, Default)]
struct Interval {
    index: i64,
    samples: u64,
    wall_ns: u64,
    thread_ns: u64,
    switches: u64,
}

impl Interval {
    fn marked(&self) -> bool {
        let gap = self.wall_ns.abs_diff(self.thread_ns);
        let beyond_pct = gap as f64 > AGREE_PCT / 100.0 * self.thread_ns.max(1) as f64;
        self.switches > 0 || (beyond_pct && gap > RESOLUTION_NS * self.samples)
    }
}

/// One agent's check samples, gathered one at a time in time order, by interval.
#[derive(Clone, Debug)]
pub(crate) struct CpuCheckStats {
    interval_ns: i64,
    current: Option<Interval>,
    check: CpuCheck,
    /// Sums over the unmarked intervals, for [`CpuCheck::error_pct`].
    agreed: (u64, u64),
    /// Per check sample, |wall - thread|, ns.
    gaps: Histogram<u64>,
    negative: u64,
}

impl CpuCheckStats {
    /// For a run of period `period_ns` whose `histograms.hlog` intervals last
    /// `hlog_interval_s`: an interval of the check is one of those, or as many as hold
    /// [`CHECKS_PER_INTERVAL`] check samples where one holds fewer (below 256 Hz).
    pub(crate) fn new(hlog_interval_s: f64, period_ns: i64) -> CpuCheckStats {
        let hlog_ns = ((hlog_interval_s * 1e9).round() as i64).max(1);
        let checks_ns = CHECKS_PER_INTERVAL * agents::runner::CHECK_EVERY as i64 * period_ns;
        CpuCheckStats {
            interval_ns: hlog_ns * (checks_ns.max(1) + hlog_ns - 1).div_euclid(hlog_ns).max(1),
            current: None,
            check: CpuCheck::default(),
            agreed: (0, 0),
            gaps: crate::recorder::new_histogram(),
            negative: 0,
        }
    }

    /// Adds a sample; only check samples count.
    pub(crate) fn add(&mut self, s: &SampleRecord) {
        let p: &LoopPhases = &s.phases;
        if p.thread_check_ns == 0 {
            return;
        }
        let index = s.t_ns.div_euclid(self.interval_ns);
        if self.current.is_some_and(|c| c.index != index) {
            self.close();
        }
        let wall = u64::from(p.end_ns.saturating_sub(p.drain_ns));
        let thread = u64::from(p.thread_check_ns);
        let c = self.current.get_or_insert(Interval {
            index,
            ..Interval::default()
        });
        c.samples += 1;
        c.wall_ns += wall;
        c.thread_ns += thread;
        c.switches += u64::from(p.switches);
        let gap = wall.abs_diff(thread).clamp(1, self.gaps.high());
        self.negative += u64::from(thread > wall);
        let _ = self.gaps.record(gap);
    }

    fn close(&mut self) {
        let Some(c) = self.current.take() else {
            return;
        };
        let check = &mut self.check;
        check.samples += c.samples;
        check.wall_ns += c.wall_ns;
        check.thread_ns += c.thread_ns;
        check.involuntary_switches += c.switches;
        check.intervals += 1;
        if c.marked() {
            check.marked_intervals += 1;
            if check.marked_from_s.len() < MARKED_LISTED {
                check
                    .marked_from_s
                    .push((c.index * self.interval_ns) as f64 / 1e9);
            }
        } else {
            self.agreed.0 += c.wall_ns;
            self.agreed.1 += c.thread_ns;
        }
    }

    /// What the check found up to now (the interval under way closed), and its row of
    /// `metrics`; None without check samples.
    pub(crate) fn finish(&self) -> Option<(CpuCheck, MetricStats)> {
        let mut all = self.clone();
        all.close();
        if all.check.samples == 0 {
            return None;
        }
        let (wall, thread) = all.agreed;
        let mut check = all.check;
        check.interval_s = self.interval_ns as f64 / 1e9;
        check.error_pct =
            (thread > 0).then(|| 100.0 * (wall as f64 - thread as f64) / thread as f64);
        let gaps = MetricStats {
            negative: all.negative,
            ..MetricStats::from_histogram(&self.gaps)
        };
        Some((check, gaps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checked(t_ns: i64, wall_ns: u32, thread_ns: u32, switches: u32) -> SampleRecord {
        let mut s = crate::synthetic::synthetic_run(0.1).1.records[0].samples[0];
        s.t_ns = t_ns;
        s.phases = LoopPhases {
            drain_ns: 100,
            end_ns: 100 + wall_ns,
            thread_check_ns: thread_ns,
            switches,
            ..LoopPhases::default()
        };
        s
    }

    #[test]
    fn an_interval_whose_check_samples_disagree_or_were_switched_out_is_marked() {
        let mut c = CpuCheckStats::new(1.0, 1_000_000);
        // Interval 0: agree within 5 % (4,000 vs 3,900 ns, 2.6 %).
        c.add(&checked(100_000_000, 4_000, 3_900, 0));
        // An ordinary sample does not count.
        c.add(&checked(200_000_000, 9_000, 0, 0));
        // Interval 1: 10 % apart, 2 µs. Interval 2: agree, but switched out once.
        c.add(&checked(1_100_000_000, 22_000, 20_000, 0));
        c.add(&checked(2_100_000_000, 4_000, 4_000, 1));
        // Interval 3: agree.
        c.add(&checked(3_500_000_000, 5_000, 5_000, 0));
        let (check, gaps) = c.finish().unwrap();
        assert_eq!(
            (check.samples, check.intervals, check.marked_intervals),
            (4, 4, 2)
        );
        assert_eq!(check.marked_from_s, vec![1.0, 2.0]);
        assert_eq!(check.involuntary_switches, 1);
        assert_eq!((check.wall_ns, check.thread_ns), (35_000, 32_900));
        // Over the unmarked intervals only: (9,000 - 8,900) / 8,900.
        let e = check.error_pct.unwrap();
        assert!((e - 100.0 * 100.0 / 8_900.0).abs() < 1e-9, "{e}");
        assert_eq!((gaps.count, gaps.negative), (4, 0));
        // 10 % apart but by 0.4 µs on one short sample: within what the reads resolve.
        let mut c = CpuCheckStats::new(1.0, 1_000_000);
        c.add(&checked(0, 4_400, 4_000, 0));
        assert_eq!(c.finish().unwrap().0.marked_intervals, 0);
    }

    #[test]
    fn an_interval_holds_eight_check_samples_at_low_rates() {
        // 1 kHz: 31 check samples a second, one `.hlog` interval.
        assert_eq!(
            CpuCheckStats::new(1.0, 1_000_000).interval_ns,
            1_000_000_000
        );
        // 50 Hz: 8 check samples take 5.12 s: six intervals of the `.hlog`.
        assert_eq!(
            CpuCheckStats::new(1.0, 20_000_000).interval_ns,
            6_000_000_000
        );
    }

    #[test]
    fn a_run_without_check_samples_has_no_check() {
        let mut c = CpuCheckStats::new(1.0, 1_000_000);
        c.add(&checked(0, 4_000, 0, 0));
        assert!(c.finish().is_none());
    }
}
