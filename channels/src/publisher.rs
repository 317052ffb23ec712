//! The sending side: the model writes its body straight into a loaned shared-memory
//! sample, then the header is stamped and the sample sent.
//!
//! Initialisation: iceoryx2 loans samples as `MaybeUninit`, and handing out `&mut [f64]`
//! into uninitialised memory is undefined behaviour even if only written. So each chunk of
//! the publisher's data segment is zeroed the first time it is loaned, and remembered by
//! address; the segment is fixed-size and only this publisher writes it, so a chunk stays
//! initialised from then on and later loans hand out slices at no cost. The set of chunk
//! addresses is reserved up front (the segment holds a bounded number of chunks), so
//! publishing never allocates.

use agents::agent::{Body, BodyError};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use crate::clock::{Clock, monotonic_ns};
use crate::error::ChannelError;
use crate::packet::{Packet, Stamp, header_for};
use crate::service::{PacketPorts, PacketService};

/// Most chunk addresses remembered; far above what one packet segment holds
/// (subscribers x (buffer + borrowed) + history + loaned). Beyond it, chunks are zeroed on
/// every loan: still correct, only slower.
const MAX_TRACKED_CHUNKS: usize = 4096;

/// Addresses of the chunks already zeroed, sorted.
#[derive(Debug)]
struct ZeroedChunks {
    addrs: Vec<usize>,
}

impl ZeroedChunks {
    fn new() -> Self {
        ZeroedChunks {
            addrs: Vec::with_capacity(MAX_TRACKED_CHUNKS),
        }
    }

    /// Makes sure the packet at `p` is initialised, zeroing it on its first loan.
    ///
    /// # Safety
    /// `p` points to a writable, exclusively loaned packet-sized chunk.
    unsafe fn ensure<B: Body>(&mut self, p: *mut Packet<B>) {
        let addr = p as usize;
        match self.addrs.binary_search(&addr) {
            Ok(_) => {}
            Err(at) => {
                // SAFETY: the caller owns the loan of this chunk.
                unsafe { std::ptr::write_bytes(p, 0, 1) };
                if self.addrs.len() < self.addrs.capacity() {
                    self.addrs.insert(at, addr);
                }
            }
        }
    }
}

/// A loaned, not yet written packet sample.
type LoanedPacket<B> = iceoryx2::sample_mut_uninit::SampleMutUninit<
    ipc::Service,
    std::mem::MaybeUninit<Packet<B>>,
    (),
>;

/// A sample loaned ahead (iceoryx2's sample has no `Debug`).
struct Ahead<B: Body>(LoanedPacket<B>);

impl<B: Body> std::fmt::Debug for Ahead<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Ahead(loaned sample)")
    }
}

/// One agent's publisher of packets with body `B` (and the notifier that wakes blocked
/// receivers).
#[derive(Debug)]
pub struct AgentPublisher<B: Body> {
    agent: u32,
    seq: u64,
    epoch: u64,
    clock: Clock,
    notify: bool,
    zeroed: ZeroedChunks,
    /// The sample the next publish fills, loaned ahead by [`AgentPublisher::loan_ahead`].
    /// Declared before `publisher`, so it is returned before the publisher goes.
    ahead: Option<Ahead<B>>,
    ports: PacketPorts<B>,
}

impl<B: Body> AgentPublisher<B> {
    /// Opens agent `agent`'s packet service in a run of `n_agents` and creates its
    /// publisher and notifier. `clock` stamps `send_ns`.
    pub fn create(
        node: &Node<ipc::Service>,
        agent: u32,
        n_agents: u32,
        clock: Clock,
    ) -> Result<AgentPublisher<B>, ChannelError> {
        let ports = PacketPorts::open(node, agent, n_agents)?;
        Ok(AgentPublisher {
            agent,
            seq: 0,
            epoch: monotonic_ns() as u64,
            clock,
            notify: true,
            zeroed: ZeroedChunks::new(),
            ahead: None,
            ports,
        })
    }

    /// Whether to notify the event service after each packet (on by default; receivers
    /// that poll at their sample instants do not need it).
    pub fn set_notify(&mut self, notify: bool) {
        self.notify = notify;
    }

    pub fn agent(&self) -> u32 {
        self.agent
    }

    /// This incarnation's epoch (CLOCK_MONOTONIC ns at creation).
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    pub fn service(&self) -> &PacketService<B> {
        &self.ports.service
    }

    /// Connects to subscribers that appeared since the last send; call after start-up,
    /// before the real-time loop.
    pub fn update_connections(&self) {
        let _ = self.ports.publisher.update_connections();
    }

    fn loan(&self) -> Result<LoanedPacket<B>, ChannelError> {
        self.ports
            .publisher
            .loan_uninit()
            .map_err(|e| self.ports.error("loan a sample on", e))
    }

    /// Loans the sample the next [`AgentPublisher::publish`] fills, now. An agent calls it
    /// right after publishing: iceoryx2's loan (returned chunks, pool allocation) costs
    /// several times more after a long sleep, when its memory has gone cold, than right
    /// after a send, and this way it is never between wake-up and publish. Holding one
    /// loaned sample is within the publisher's loan limit. Does nothing when one is held.
    pub fn loan_ahead(&mut self) -> Result<(), ChannelError> {
        if self.ahead.is_none() {
            self.ahead = Some(Ahead(self.loan()?));
        }
        Ok(())
    }

    /// Brings the sample loaned ahead into the caches (the next publish writes it in
    /// place). Changes nothing.
    pub fn warm(&mut self) {
        if let Some(Ahead(sample)) = self.ahead.as_mut() {
            agents::instrument::prefetch(sample.payload_mut());
        }
    }

    /// Loans a sample (or takes the one loaned ahead), lets `fill` write the body in
    /// place, stamps the header (with the body's valid length and layout) and sends it.
    /// A body that `fill` refuses is not sent. Returns the number of subscribers reached
    /// (0: nobody listens yet). Nothing is copied and nothing is allocated.
    pub fn publish(
        &mut self,
        stamp: &Stamp,
        fill: impl FnOnce(&mut B) -> Result<(), BodyError>,
    ) -> Result<usize, ChannelError> {
        let mut sample = match self.ahead.take() {
            Some(Ahead(sample)) => sample,
            None => self.loan()?,
        };
        let p = sample.payload_mut().as_mut_ptr();
        // SAFETY: the loan gives exclusive access to a packet-sized chunk; after `ensure`
        // every byte of it is initialised, and every bit pattern is a packet (the header is
        // numbers, the body a `Body`), so it may be borrowed as one until the send.
        let packet = unsafe {
            self.zeroed.ensure(p);
            &mut *p
        };
        fill(&mut packet.body)?;
        let send_ns = stamp.send_ns.unwrap_or_else(|| self.clock.now_ns());
        packet.header = header_for(
            self.agent,
            self.seq,
            self.epoch,
            stamp,
            send_ns,
            &packet.body,
        );
        // SAFETY: every byte was initialised by `ensure`, `fill` and the header write.
        let sample = unsafe { sample.assume_init() };
        let reached = sample
            .send()
            .map_err(|e| self.ports.error("send a packet on", e))?;
        self.seq += 1;
        if self.notify {
            self.ports.notify()?;
        }
        Ok(reached)
    }
}
