//! Where an agent process's records go: the crash-proof rings of [`crate::agent_log`]
//! (emptied to their files by the flusher thread), and one small [`LiveRow`] per sample
//! in an in-memory ring, from which the flusher thread fills the live recorder behind
//! the launcher's table ([`LiveTable`]): the loop copies records into preallocated memory
//! and fills no histogram.

use std::io::Write;
use std::sync::Arc;

use agents::run_records::{AgeRecord, PacketRecord};
use agents::runner::{Logged, Sink};
use latency_tools::AgentRecorder;

use crate::agent_log::{RecordLog, Ring};
use crate::process::schedule_log::ScheduleLog;
use crate::registry::Executable;
use crate::rt;

/// What the launcher's live table needs of one sample.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LiveRow {
    pub k: u64,
    pub lateness_ns: i64,
    pub compute_wall_ns: u64,
    /// The model's own phases: law, prediction, observer.
    pub model_cpu_ns: [u64; 3],
    pub cpu_executor_ns: u64,
    /// The age of the oldest newest packet of a neighbour at this sample, and its sender
    /// (`age_ns` < 0: no packet yet).
    pub age_ns: i64,
    pub age_from: u32,
    pub deadline_miss: bool,
}

/// The three record rings of one agent incarnation, its schedule and its live rows.
pub struct RingSink<M: Executable> {
    pub samples: RecordLog<Logged<M::Record>>,
    pub packets: RecordLog<PacketRecord>,
    pub ages: RecordLog<AgeRecord>,
    /// Read by the flusher thread's [`LiveTable`]; a row that finds it full is left out
    /// of the live table only (the record files keep the sample).
    pub live: RecordLog<LiveRow>,
    /// What the loop consumed, for `phalanx replay`: each sample's timing comes with its
    /// record, its packets from the transport ([`ScheduleLog::row`]).
    pub schedule: ScheduleLog,
    /// The oldest age recorded since the last sample record, and its sender.
    oldest: Option<(u32, i64)>,
    /// Records that did not fit their rings (0 in a healthy run).
    pub lost: u64,
}

impl<M: Executable> RingSink<M> {
    pub fn new(
        samples: RecordLog<Logged<M::Record>>,
        packets: RecordLog<PacketRecord>,
        ages: RecordLog<AgeRecord>,
        live: RecordLog<LiveRow>,
        schedule: ScheduleLog,
    ) -> Self {
        RingSink {
            samples,
            packets,
            ages,
            live,
            schedule,
            oldest: None,
            lost: 0,
        }
    }
}

impl<M: Executable> Sink<M::Record> for RingSink<M> {
    fn sample(&mut self, r: &Logged<M::Record>) {
        let t = &r.timing;
        let logged = *r;
        let (age_from, age_ns) = self.oldest.take().unwrap_or((0, -1));
        self.live.push(LiveRow {
            k: r.k,
            lateness_ns: t.lateness_ns,
            compute_wall_ns: t.compute_wall_ns,
            model_cpu_ns: M::model_cpu_ns(&logged),
            cpu_executor_ns: t.cpu_executor_ns,
            age_ns,
            age_from,
            deadline_miss: t.deadline_miss,
        });
        self.schedule.sampled(r);
        self.lost += u64::from(!self.samples.push(logged));
    }

    fn packet(&mut self, r: &PacketRecord) {
        self.lost += u64::from(!self.packets.push(*r));
    }

    fn age(&mut self, r: &AgeRecord) {
        if self.oldest.is_none_or(|(_, age)| r.age_ns > age) {
            self.oldest = Some((r.from, r.age_ns));
        }
        self.lost += u64::from(!self.ages.push(*r));
    }
}

/// The live recorder of one agent, filled off the real-time path from the loop's
/// [`LiveRow`]s, and the status line it writes once a second for the launcher's table.
pub struct LiveTable {
    rows: Arc<Ring>,
    recorder: AgentRecorder,
    id: usize,
    /// The newest sample aggregated, and the deadline misses so far.
    k: Option<u64>,
    misses: u64,
    next_status_ns: i64,
    buf: [u8; 256],
}

impl LiveTable {
    /// Reads the rows of `rows` (a ring of [`LiveRow`]) into `recorder`.
    pub fn new(rows: Arc<Ring>, recorder: AgentRecorder, id: usize) -> Self {
        LiveTable {
            rows,
            recorder,
            id,
            k: None,
            misses: 0,
            next_status_ns: 0,
            buf: [0; 256],
        }
    }

    /// Aggregates the rows the loop wrote since the last call and, once a second and
    /// after the first sample, writes the status line.
    pub fn tick(&mut self) {
        let (rec, k, misses) = (&mut self.recorder, &mut self.k, &mut self.misses);
        self.rows.take(|r: &LiveRow| {
            rec.record_release(r.lateness_ns);
            let [law, prediction, observer] = r.model_cpu_ns;
            rec.record_compute(
                r.compute_wall_ns,
                law,
                prediction,
                observer,
                r.cpu_executor_ns,
            );
            if r.age_ns >= 0 {
                rec.record_age(r.age_from, r.age_ns);
            }
            *k = Some(r.k);
            *misses += u64::from(r.deadline_miss);
        });
        let now = rt::monotonic_ns();
        if let Some(k) = self.k
            && now >= self.next_status_ns
        {
            self.status_line(k);
            self.next_status_ns = now + 1_000_000_000;
        }
    }

    /// Writes a status line for the launcher's live table without allocating; drops it
    /// if the pipe is full (the agent never blocks on the launcher).
    fn status_line(&mut self, k: u64) {
        let snap = self.recorder.snapshot();
        let mut cursor = std::io::Cursor::new(&mut self.buf[..]);
        let _ = writeln!(
            cursor,
            "status {} {k} {} {} {} {} {}",
            self.id,
            self.misses,
            snap.lateness_p99_ns,
            snap.age_max_ns,
            snap.cpu_total_p99_ns,
            snap.compute_wall_p99_ns
        );
        let n = cursor.position() as usize;
        // SAFETY: fd 1 is our stdout (a pipe the launcher reads, set non-blocking at start).
        unsafe { libc::write(1, self.buf.as_ptr().cast(), n) };
    }
}
