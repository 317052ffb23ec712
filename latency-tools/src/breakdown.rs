//! Where the executor's own CPU per sample goes: the loop's phases outside the model's
//! step, from the monotonic phase boundaries each real-time sample records
//! ([`agents::run_records::LoopPhases`]), against the thread CPU the sample cost outside the
//! control code (`SampleRecord::cpu_executor_ns`).
//!
//! Each part is a mean over the middle fifth of the samples by executor CPU (from its
//! 40th to its 60th percentile, told apart to 0.1 %: [`BreakdownStats`] gathers them in
//! bounded memory): means add up, so the parts sum to that band's mean executor CPU,
//! which sits next to the median; and the band leaves out the host stalls that a VM
//! charges to the running thread. `other` is what the thread clock saw that no
//! phase did: the clock reads at the phase edges, the rest of the model's step outside its
//! own timers, the tail of the sample after the last boundary.

use agents::run_records::SampleRecord;

/// The executor's own CPU per sample by phase, ns (see the module doc).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LoopBreakdown {
    /// From the wake-up to draining: the wake-up's clock reads.
    pub wake: f64,
    /// Draining the inbox (iceoryx2 receive, validation, copy-out, the network model),
    /// the packet and age records.
    pub drain: f64,
    /// After the model's step: stamping and sending the packet, loaning the next sample.
    pub publish: f64,
    /// Measuring the plant before the step and applying the input to it after.
    pub plant: f64,
    /// Building the sample record, the once-a-second live status, the last clock reads.
    pub records: f64,
    /// The executor CPU no phase accounts for (may be slightly negative: the phases are
    /// wall time).
    pub other: f64,
}

impl LoopBreakdown {
    /// The parts, in loop order, with their names.
    pub fn parts(&self) -> [(&'static str, f64); 6] {
        [
            ("wake", self.wake),
            ("drain", self.drain),
            ("publish", self.publish),
            ("plant", self.plant),
            ("records", self.records),
            ("other", self.other),
        ]
    }

    pub fn sum(&self) -> f64 {
        self.parts().iter().map(|(_, v)| v).sum()
    }

    /// The median of each part over several breakdowns (e.g. a trial's agents); None when
    /// there are none.
    pub fn median_of(all: &[LoopBreakdown]) -> Option<LoopBreakdown> {
        if all.is_empty() {
            return None;
        }
        let med = |f: fn(&LoopBreakdown) -> f64| {
            crate::compare::stats::median(&all.iter().map(f).collect::<Vec<_>>())
        };
        Some(LoopBreakdown {
            wake: med(|b| b.wake),
            drain: med(|b| b.drain),
            publish: med(|b| b.publish),
            plant: med(|b| b.plant),
            records: med(|b| b.records),
            other: med(|b| b.other),
        })
    }
}

/// One agent's samples as its breakdown needs them, gathered one at a time in bounded
/// memory: per bucket of executor CPU (values that agree in their 10 leading bits, so
/// within 0.1 % of each other) the samples' count and the sums of their executor CPU and
/// phases. The middle fifth by executor CPU is then a run of buckets; a bucket at its edge
/// counts by the share of its samples inside the band.
#[derive(Clone, Debug, Default)]
pub struct BreakdownStats {
    buckets: std::collections::BTreeMap<u64, Sums>,
    count: u64,
}

/// The sums of one bucket's samples: executor CPU, then the five phases.
#[derive(Clone, Copy, Debug, Default)]
struct Sums {
    count: u64,
    parts: [f64; 6],
}

impl BreakdownStats {
    /// Adds one sample (those that did not measure their phases count for nothing).
    pub fn add(&mut self, s: &SampleRecord) {
        if !(s.phases.measured() && s.cpu_executor_ns > 0) {
            return;
        }
        let p = &s.phases;
        let span = |from: u32, to: u32| f64::from(to.saturating_sub(from));
        // The plant is measured between the drain and the step (records without that
        // boundary count it in the drain).
        let measure = if p.measure_ns > 0 {
            p.measure_ns
        } else {
            p.step_ns
        };
        let parts = [
            s.cpu_executor_ns as f64,
            f64::from(p.drain_ns),
            span(p.drain_ns, measure),
            span(p.publish_ns, p.plant_ns),
            span(p.plant_ns, p.records_ns) + span(measure, p.step_ns),
            span(p.records_ns, p.end_ns),
        ];
        let b = self
            .buckets
            .entry(crate::counts::bucket(s.cpu_executor_ns))
            .or_default();
        b.count += 1;
        for (sum, v) in b.parts.iter_mut().zip(parts) {
            *sum += v;
        }
        self.count += 1;
    }

    /// The breakdown over the middle fifth of the samples by executor CPU (ranks
    /// `2n/5 .. 3n/5`, at least one sample); None without a measured sample.
    pub fn breakdown(&self) -> Option<LoopBreakdown> {
        let n = self.count;
        if n == 0 {
            return None;
        }
        let (from, to) = (2 * n / 5, (3 * n / 5).max(2 * n / 5 + 1));
        let mut band = [0.0f64; 6];
        let mut below = 0u64;
        for b in self.buckets.values() {
            let (lo, hi) = (below, below + b.count);
            below = hi;
            let inside = hi.min(to).saturating_sub(lo.max(from));
            if inside == 0 {
                continue;
            }
            let share = inside as f64 / b.count as f64;
            for (sum, v) in band.iter_mut().zip(b.parts) {
                *sum += v * share;
            }
        }
        let k = (to - from) as f64;
        let mut out = LoopBreakdown {
            wake: band[1] / k,
            drain: band[2] / k,
            publish: band[3] / k,
            plant: band[4] / k,
            records: band[5] / k,
            other: 0.0,
        };
        out.other = band[0] / k - out.sum();
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::run_records::LoopPhases;

    /// The breakdown of one agent's samples.
    fn of_samples(samples: &[SampleRecord]) -> Option<LoopBreakdown> {
        let mut stats = BreakdownStats::default();
        samples.iter().for_each(|s| stats.add(s));
        stats.breakdown()
    }

    /// Any sample record, to fill in.
    fn template() -> SampleRecord {
        crate::synthetic::synthetic_run(0.1).1.records[0].samples[0]
    }

    fn sample(executor_ns: u64, phases: [u32; 6]) -> SampleRecord {
        let [drain_ns, step_ns, publish_ns, plant_ns, records_ns, end_ns] = phases;
        SampleRecord {
            cpu_executor_ns: executor_ns,
            phases: LoopPhases {
                drain_ns,
                step_ns,
                publish_ns,
                plant_ns,
                records_ns,
                end_ns,
                ..LoopPhases::default()
            },
            ..template()
        }
    }

    #[test]
    fn parts_sum_to_the_middle_band_of_executor_cpu_and_leave_stalls_out() {
        // 1 us of executor work in phases of 100/300/200/100/200 ns around a 3 us step, and
        // 100 ns no phase saw; one sample in eight stalled for 5 ms.
        let mut samples: Vec<SampleRecord> = (0..400)
            .map(|_| sample(1_000, [100, 400, 3_400, 3_600, 3_700, 3_900]))
            .collect();
        for s in samples.iter_mut().step_by(8) {
            s.cpu_executor_ns = 5_000_000;
            s.phases.end_ns = 5_003_900;
        }
        let b = of_samples(&samples).unwrap();
        assert_eq!(
            (b.wake, b.drain, b.publish, b.plant, b.records),
            (100.0, 300.0, 200.0, 100.0, 200.0)
        );
        assert!((b.other - 100.0).abs() < 1e-9, "{b:?}");
        assert!((b.sum() - 1_000.0).abs() < 1e-9);
        // With the plant measured from 250 ns to the step: 150 ns of the drain's 300 are
        // the plant's.
        for s in samples.iter_mut() {
            s.phases.measure_ns = 250;
        }
        let b = of_samples(&samples).unwrap();
        assert_eq!((b.drain, b.plant), (150.0, 250.0));
        assert!((b.sum() - 1_000.0).abs() < 1e-9);
    }

    #[test]
    fn the_band_of_buckets_is_the_band_of_the_samples_sorted_to_a_tenth_of_a_percent() {
        // 1000 samples of executor CPU 1..=1000 us in no order, each with all of it in
        // its drain phase: the band (ranks 400..600) holds 401..=600 us, mean 500.5 us.
        let samples: Vec<SampleRecord> = (0..1000u64)
            .map(|i| {
                let us = (i * 7919) % 1000 + 1;
                let ns = (us * 1000) as u32;
                sample(us * 1000, [0, ns, ns, ns, ns, ns])
            })
            .collect();
        let b = of_samples(&samples).unwrap();
        assert!((b.drain - 500_500.0).abs() < 500.0, "{b:?}");
        assert!((b.sum() - 500_500.0).abs() < 500.0, "{b:?}");
        assert!(b.other.abs() < 1e-6, "{b:?}");
    }

    #[test]
    fn no_breakdown_without_measured_phases_and_medians_per_part() {
        let unmeasured = SampleRecord {
            phases: LoopPhases::default(),
            ..template()
        };
        assert!(of_samples(&[unmeasured]).is_none());
        let a = LoopBreakdown {
            wake: 1.0,
            other: 4.0,
            ..LoopBreakdown::default()
        };
        let b = LoopBreakdown {
            wake: 3.0,
            ..LoopBreakdown::default()
        };
        let m = LoopBreakdown::median_of(&[a, b]).unwrap();
        assert_eq!((m.wake, m.other), (2.0, 2.0));
        assert!(LoopBreakdown::median_of(&[]).is_none());
    }
}
