//! Where the executor's own CPU per sample goes: the loop's phases outside the model's
//! step, from the monotonic phase boundaries each real-time sample records
//! ([`agents::record::LoopPhases`]), against the thread CPU the sample cost outside the
//! control code (`SampleRecord::cpu_executor_ns`).
//!
//! Each part is a mean over the middle fifth of the samples by executor CPU (from its
//! 40th to its 60th percentile): means add up, so the parts sum to that band's mean
//! executor CPU, which sits next to the median; and the band leaves out the host stalls
//! that a VM charges to the running thread. `other` is what the thread clock saw that no
//! phase did: the clock reads at the phase edges, the rest of the model's step outside its
//! own timers, the tail of the sample after the last boundary.

use agents::record::SampleRecord;

/// The executor's own CPU per sample by phase, ns (see the module doc).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LoopBreakdown {
    /// From the wake-up to draining: the wake-up's clock reads.
    pub wake: f64,
    /// Draining the inbox (iceoryx2 receive, validation, copy-out, the network model),
    /// the packet and age records, measuring the plant.
    pub drain: f64,
    /// After the model's step: stamping and sending the packet, loaning the next sample.
    pub publish: f64,
    /// Applying the input to the plant.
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
            let mut v: Vec<f64> = all.iter().map(f).collect();
            v.sort_by(f64::total_cmp);
            let n = v.len();
            if n % 2 == 1 {
                v[n / 2]
            } else {
                (v[n / 2 - 1] + v[n / 2]) / 2.0
            }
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

/// The breakdown of one agent's real-time samples; None when none measured its phases
/// (virtual time, or records from before phases were recorded).
pub fn of_samples(samples: &[SampleRecord]) -> Option<LoopBreakdown> {
    let mut measured: Vec<&SampleRecord> = samples
        .iter()
        .filter(|s| s.phases.measured() && s.cpu_executor_ns > 0)
        .collect();
    if measured.is_empty() {
        return None;
    }
    measured.sort_by_key(|s| s.cpu_executor_ns);
    let n = measured.len();
    let band = &measured[2 * n / 5..(3 * n / 5).max(2 * n / 5 + 1)];
    let mut b = LoopBreakdown::default();
    let mut executor = 0.0;
    for s in band {
        let p = &s.phases;
        let span = |from: u32, to: u32| f64::from(to.saturating_sub(from));
        b.wake += f64::from(p.drain_ns);
        b.drain += span(p.drain_ns, p.step_ns);
        b.publish += span(p.publish_ns, p.plant_ns);
        b.plant += span(p.plant_ns, p.records_ns);
        b.records += span(p.records_ns, p.end_ns);
        executor += s.cpu_executor_ns as f64;
    }
    let k = band.len() as f64;
    let mut b = LoopBreakdown {
        wake: b.wake / k,
        drain: b.drain / k,
        publish: b.publish / k,
        plant: b.plant / k,
        records: b.records / k,
        other: 0.0,
    };
    b.other = executor / k - b.sum();
    Some(b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::record::LoopPhases;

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
