//! Where an agent process's records go: the crash-proof rings of [`crate::record_log`]
//! (emptied to their files by the flusher thread) and the live recorder behind the
//! launcher's table.

use agents::record::{AgeRecord, PacketRecord};
use agents::runner::{Logged, Sink};
use latency_tools::AgentRecorder;

use crate::record_log::RecordLog;
use crate::registry::Executable;

/// The three record rings of one agent incarnation and its live recorder.
pub struct RingSink<M: Executable> {
    pub samples: RecordLog<M::Logged>,
    pub packets: RecordLog<PacketRecord>,
    pub ages: RecordLog<AgeRecord>,
    pub live: AgentRecorder,
    /// Records that did not fit their rings (0 in a healthy run).
    pub lost: u64,
}

impl<M: Executable> Sink<M::Record> for RingSink<M> {
    fn sample(&mut self, r: &Logged<M::Record>) {
        let t = &r.timing;
        self.live.record_release(t.lateness_ns);
        let logged = M::logged(r);
        let [law, prediction, observer] = M::model_cpu_ns(&logged);
        self.live.record_compute(
            t.compute_wall_ns,
            law,
            prediction,
            observer,
            t.cpu_executor_ns,
        );
        self.lost += u64::from(!self.samples.push(logged));
    }

    fn packet(&mut self, r: &PacketRecord) {
        self.lost += u64::from(!self.packets.push(*r));
    }

    fn age(&mut self, r: &AgeRecord) {
        self.live.record_age(r.from, r.age_ns);
        self.lost += u64::from(!self.ages.push(*r));
    }
}
