//! A sampled seed-000 run in the shape of the continuous reference: [`TrajectorySink`]
//! gathers the records of sample index k of every agent into one [`Sample`] at t = k T,
//! so the summary, `trajectories.csv` and the report of the reference serve it too.
//!
//! Agent i samples at `kT + eps_i` with `eps_i` in `[0, T)`, so every record of index k
//! reaches the sink before any of index k + 1, and one open sample is enough.

use nalgebra::DVector;

use super::consensus::{Sample, State, Trajectory};
use super::sampled::DoubleIntegratorRecord;
use super::scenario::Scenario;
use crate::run_records::{AgeRecord, PacketRecord};
use crate::runner::{Logged, Sink};

/// Keeps the samples whose index is a multiple of `decimate` (and the last one, which the
/// summary reads), and the largest leader input over every sample.
#[derive(Clone, Debug)]
pub struct TrajectorySink {
    consensus: super::consensus::Consensus,
    agents: usize,
    leader: usize,
    period_s: f64,
    observer: bool,
    decimate: u64,
    open: Option<(u64, Sample)>,
    samples: Vec<Sample>,
    peak_input: f64,
}

impl TrajectorySink {
    /// For the sampled agents of `s`; `decimate` of at least 1.
    pub fn new(s: &Scenario, decimate: u64) -> Self {
        TrajectorySink {
            consensus: s.consensus,
            agents: s.graph.agent_count(),
            leader: s.leader - 1,
            period_s: s.sampled.period_ns as f64 * 1e-9,
            observer: s.observer.is_some(),
            decimate: decimate.max(1),
            open: None,
            samples: Vec::new(),
            peak_input: 0.0,
        }
    }

    /// The run kept, and the largest |leader acceleration| over all of it.
    /// The samples closed (every agent's record of their index seen) since the last
    /// call, in order, for a caller that streams them on instead of holding the run.
    pub fn drain_closed(&mut self) -> std::vec::Drain<'_, Sample> {
        self.samples.drain(..)
    }

    /// The peak |input| of the leader so far.
    pub fn peak_input(&self) -> f64 {
        self.peak_input
    }

    pub fn finish(mut self) -> (Trajectory, f64) {
        if let Some((k, sample)) = self.open.take() {
            self.close(k, sample, true);
        }
        let run = Trajectory {
            consensus: self.consensus,
            samples: self.samples,
        };
        (run, self.peak_input)
    }

    fn close(&mut self, k: u64, sample: Sample, last: bool) {
        if last || k.is_multiple_of(self.decimate) {
            self.samples.push(sample);
        }
    }

    fn blank(&self, k: u64, reference: f64) -> Sample {
        let n = self.agents;
        Sample {
            t: k as f64 * self.period_s,
            // NaN until the agent's record arrives: an agent without a record of this
            // index (its process was restarting) shows as a gap, not as zero.
            state: State {
                position: DVector::from_element(n, f64::NAN),
                velocity: DVector::from_element(n, f64::NAN),
                estimate: self.observer.then(|| DVector::from_element(n, f64::NAN)),
            },
            reference,
            input: 0.0,
        }
    }
}

impl Sink<DoubleIntegratorRecord> for TrajectorySink {
    fn sample(&mut self, r: &Logged<DoubleIntegratorRecord>) {
        if self.open.as_ref().is_some_and(|(k, _)| *k != r.k) {
            let (k, sample) = self.open.take().expect("checked above");
            debug_assert!(k < r.k, "records of index {k} after index {}", r.k);
            self.close(k, sample, false);
        }
        if self.open.is_none() {
            self.open = Some((r.k, self.blank(r.k, r.record.reference)));
        }
        let (_, sample) = self.open.as_mut().expect("opened above");
        let i = r.agent as usize;
        sample.state.position[i] = r.record.position;
        sample.state.velocity[i] = r.record.velocity;
        if let Some(w) = sample.state.estimate.as_mut() {
            w[i] = r.record.estimate;
        }
        if i == self.leader {
            sample.input = r.record.acceleration;
            self.peak_input = self.peak_input.max(r.record.acceleration.abs());
        }
    }
    fn packet(&mut self, _: &PacketRecord) {}
    fn age(&mut self, _: &AgeRecord) {}
}
