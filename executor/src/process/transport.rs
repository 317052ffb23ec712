//! The agent process's side of [`agents::runner`]: packets over iceoryx2 and the wall
//! clock.

use agents::agent::{Body, Stamped};
use agents::instrument::MonotonicClock;
use agents::run_records::PacketRecord;
use agents::runner::{self, Transport, with_newest};
use channels::{AgentPublisher, ChannelError, Inbox};

use crate::rt;

/// The iceoryx2 inbox (with its delay and loss injection) and publisher of one agent.
pub struct IpcTransport<B: Body> {
    pub inbox: Inbox<B>,
    pub publisher: AgentPublisher<B>,
    /// The agents this one reads, in the model's neighbour order.
    neighbours: Vec<u32>,
    /// The inbox appends here; each sample hands them on (reserved, no allocation).
    packet_buf: Vec<PacketRecord>,
    /// The body a step writes when no sample could be loaned (it is then not sent).
    scratch: Box<B>,
    /// Why the sample after the last publish could not be loaned ahead (the next
    /// publish then loans it itself); the caller takes it to warn.
    pub loan_ahead_error: Option<ChannelError>,
}

impl<B: Body> IpcTransport<B> {
    pub fn new(inbox: Inbox<B>, publisher: AgentPublisher<B>, neighbours: Vec<u32>) -> Self {
        IpcTransport {
            inbox,
            publisher,
            neighbours,
            packet_buf: Vec::with_capacity(256),
            scratch: agents::agent::boxed_zeroed::<B>(),
            loan_ahead_error: None,
        }
    }
}

impl<B: Body> Transport<B> for IpcTransport<B> {
    type Error = ChannelError;

    fn deliver(&mut self, sample_ns: i64, wake_ns: i64, record: &mut impl FnMut(&PacketRecord)) {
        self.inbox
            .drain_at(sample_ns, wake_ns, Some(&mut self.packet_buf));
        for r in self.packet_buf.drain(..) {
            record(&r);
        }
    }

    fn newest(&self, slot: usize) -> Option<Stamped<'_, B>> {
        self.inbox.newest(*self.neighbours.get(slot)?)
    }

    fn warm(&mut self) {
        self.inbox.warm();
        self.publisher.warm();
        agents::instrument::prefetch(&*self.scratch);
    }

    fn publish<R>(
        &mut self,
        stamp: runner::Stamp,
        write: impl FnOnce(&[Option<Stamped<'_, B>>], &mut B) -> R,
    ) -> (R, Result<(), ChannelError>) {
        let stamp = channels::Stamp {
            sample_index: stamp.sample_index,
            sample_ns: stamp.sample_ns,
            send_ns: None,
        };
        let (inbox, neighbours, scratch) = (&self.inbox, &self.neighbours, &mut self.scratch);
        let mut write = Some(write);
        let mut result = None;
        let sent = with_newest(
            neighbours.len(),
            |slot| inbox.newest(neighbours[slot]),
            |views| {
                self.publisher.publish(&stamp, |body| {
                    let write = write.take().expect("publish fills the body once");
                    result = Some(write(views, body));
                    Ok(())
                })
            },
        );
        let result = match result {
            Some(r) => r,
            // No sample could be loaned: the step still runs, on a scratch body.
            None => with_newest(
                neighbours.len(),
                |slot| inbox.newest(neighbours[slot]),
                |views| {
                    let write = write.take().expect("the body was not filled");
                    write(views, scratch)
                },
            ),
        };
        // The next sample's loan, while iceoryx2's memory is warm from this send; inside
        // the publish phase, so that the executor's CPU counts it.
        if let Err(e) = self.publisher.loan_ahead() {
            self.loan_ahead_error = Some(e);
        }
        (result, sent.map(drop))
    }
}

/// Wall time since the run's t0 on CLOCK_MONOTONIC (vDSO, no system call), and the
/// thread's CPU clock on check samples.
pub struct WallClock {
    pub t0_ns: i64,
    /// [`rt::thread_read_bias_ns`], measured before the first release.
    pub read_bias_ns: u64,
}

impl runner::Clock for WallClock {
    /// The model times its phases on the monotonic clock, as the loop times its own.
    type Cpu = MonotonicClock;

    fn now_ns(&self, _planned_ns: i64) -> i64 {
        rt::monotonic_ns() - self.t0_ns
    }

    fn checks(&self, k: u64) -> bool {
        k % runner::CHECK_EVERY == 0
    }

    fn thread_cpu_ns(&self) -> u64 {
        rt::thread_cpu_ns()
    }

    fn read_bias_ns(&self) -> u64 {
        self.read_bias_ns
    }

    fn involuntary_switches(&self) -> u64 {
        rt::involuntary_switches()
    }

    fn cpu(&self) -> &MonotonicClock {
        &MonotonicClock
    }
}
