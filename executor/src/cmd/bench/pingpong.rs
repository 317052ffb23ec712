//! The ping-pong paths of `bench ipc`, iceoryx2's own benchmark method in a like-for-like
//! form: two processes pinned to the two cores bounce one message, both busy-polling, and
//! one way is half the round trip (no clock is compared across processes).
//!
//! * `iceoryx2_pingpong`: raw iceoryx2 on the packet's service type. Each side loans a
//!   sample, writes the packet's content (the header's index and the model's benchmark
//!   body: for seed 001 H + 1 states and inputs), sends it, and reads the body's content
//!   ([`Executable::bench_content`]) of what it receives. Upstream's benchmark
//!   (`benchmarks/publish-subscribe`) neither writes nor reads the payload.
//! * `packet_pingpong`: the prediction packet. Each side writes it in place
//!   (`AgentPublisher::publish`), the other drains it through an `Inbox` (validation,
//!   copy-out of the valid part, the ideal network model) and answers with its own.
//!
//! Both are generic over the model `M` whose packet `bench ipc --model` measures.
//!
//! The measuring process pings; the peer (`bench ipc --role pingpong-...`) answers each
//! message with the same index. Every wait is bounded in time.

use std::time::{Duration, Instant};

use anyhow::{Context, bail, ensure};
use channels::service::{PacketPublisher, PacketService, PacketSubscriber, packet_service};
use channels::{AgentPublisher, Clock, Domain, Inbox, Stamp};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use super::ipc::{
    Args, Bench, BenchPacket, Latencies, Latency, Phase, Role, entries, ideal_inbox, wait_ready,
};
use crate::registry::Executable;

/// Agents of the ping-pong services (ids apart from the other paths' services).
const N_AGENTS: u32 = 8;
/// Raw path: ping -> pong and pong -> ping services.
const RAW_PING: u32 = 3;
const RAW_PONG: u32 = 4;
/// Packet path: the two agents.
const PACKET_PING: u32 = 5;
const PACKET_PONG: u32 = 6;
/// Longest wait for one answer; reaching it is an error, not a result.
const ANSWER_LIMIT: Duration = Duration::from_secs(2);

/// The packet path's inbox takes its peer's packets as an agent's takes a neighbour's
/// ([`channels::EdgeConfig::period_ns`]), with a "period" longer than any answer: the peer
/// sends message k + 1 only after our answer to k, so nothing can wait behind the packet a
/// drain takes, as nothing newer can wait behind an agent's neighbour's packet of its
/// sample.
const ONE_IN_FLIGHT_NS: i64 = 2 * ANSWER_LIMIT.as_nanos() as i64;

/// The ping-pong paths: result name, peer role.
pub const PATHS: [(&str, Role); 2] = [
    ("iceoryx2_pingpong", Role::PingpongRaw),
    ("packet_pingpong", Role::PingpongPacket),
];

/// Raw iceoryx2 ports of one side: it sends on one service and receives on the other.
pub(super) struct RawSide<M: Executable> {
    publisher: PacketPublisher<M::Body>,
    subscriber: PacketSubscriber<M::Body>,
    /// Chunks already zeroed once (the segment holds a handful): a loaned chunk is
    /// initialised in full before any byte of it is written as a packet.
    zeroed: Vec<usize>,
    _services: [PacketService<M::Body>; 2],
}

impl<M: Executable> RawSide<M> {
    pub(super) fn open(
        node: &Node<ipc::Service>,
        send: u32,
        receive: u32,
    ) -> anyhow::Result<RawSide<M>> {
        let out = packet_service::<M::Body>(node, send, N_AGENTS)?;
        let inp = packet_service::<M::Body>(node, receive, N_AGENTS)?;
        Ok(RawSide {
            publisher: out.publisher()?,
            subscriber: inp.subscriber()?,
            zeroed: Vec::with_capacity(64),
            _services: [out, inp],
        })
    }

    /// The other side subscribed to what this side sends.
    pub(super) fn connected(&self) -> bool {
        self._services[0].subscribers() > 0
    }

    /// Connects the publisher to subscribers that appeared since its last send.
    pub(super) fn update_connections(&self) {
        let _ = self.publisher.update_connections();
    }

    /// Loans a sample, writes the content of a packet with `len` entries and index `k`
    /// ([`Executable::bench_body`]), and sends it.
    pub(super) fn send(&mut self, k: u64, len: usize) -> anyhow::Result<()> {
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| anyhow::anyhow!("loan: {e:?}"))?;
        let p = sample.payload_mut().as_mut_ptr();
        if !self.zeroed.contains(&(p as usize)) {
            // SAFETY: the loan gives exclusive access to a packet-sized chunk.
            unsafe { std::ptr::write_bytes(p, 0, 1) };
            if self.zeroed.len() < self.zeroed.capacity() {
                self.zeroed.push(p as usize);
            }
        }
        // SAFETY: exclusive and, after the zeroing above, initialised; plain data.
        unsafe {
            let h = &mut (*p).header;
            h.seq = k;
            h.sample_index = k;
            M::bench_body(len, k, &mut (*p).body)?;
        }
        // SAFETY: every byte is initialised (zeroed once, then written).
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(|e| anyhow::anyhow!("send: {e:?}"))?;
        Ok(())
    }

    /// The index of a message waiting, after reading its valid bytes; None when none is.
    pub(super) fn receive(&self) -> anyhow::Result<Option<u64>> {
        match self.subscriber.receive() {
            Ok(Some(s)) => Ok(Some(read_valid::<M>(s.payload()))),
            Ok(None) => Ok(None),
            Err(e) => bail!("receive: {e:?}"),
        }
    }
}

/// Reads the body's content of `p` (so it crosses to this core), summed as the f64
/// words it holds (seed 001: its states and inputs), and returns its index.
fn read_valid<M: Executable>(p: &BenchPacket<M>) -> u64 {
    let mut sum = 0.0;
    for part in M::bench_content(&p.body) {
        let words = part.chunks_exact(8);
        sum += words.remainder().iter().map(|&b| f64::from(b)).sum::<f64>();
        for w in words {
            sum += f64::from_ne_bytes(w.try_into().expect("8 bytes"));
        }
    }
    std::hint::black_box(sum);
    p.header.seq
}

/// The packet path of one side: its publisher and an inbox holding the other's packets.
struct PacketSide<M: Executable> {
    publisher: AgentPublisher<M::Body>,
    inbox: Inbox<M::Body>,
    peer: u32,
    clock: Clock,
}

impl<M: Executable> PacketSide<M> {
    fn open(node: &Node<ipc::Service>, me: u32, peer: u32, clock: Clock) -> anyhow::Result<Self> {
        let mut publisher = AgentPublisher::create(node, me, N_AGENTS, clock)?;
        publisher.set_notify(false);
        Ok(PacketSide {
            publisher,
            inbox: ideal_inbox(node, me, N_AGENTS, peer, Some(ONE_IN_FLIGHT_NS))?,
            peer,
            clock,
        })
    }

    /// The other side subscribed to what this side sends.
    fn connected(&self) -> bool {
        self.publisher.service().subscribers() > 0
    }

    fn send(&mut self, k: u64, len: usize) -> anyhow::Result<()> {
        let stamp = Stamp {
            sample_index: k,
            sample_ns: self.clock.now_ns(),
            send_ns: None,
        };
        self.publisher
            .publish(&stamp, |s| M::bench_body(len, k, s))?;
        Ok(())
    }

    /// The index of a newly visible packet from the peer; None when none arrived.
    fn receive(&mut self) -> anyhow::Result<Option<u64>> {
        if self.inbox.drain(self.clock.now_ns(), None) == 0 {
            return Ok(None);
        }
        let v = self
            .inbox
            .newest(self.peer)
            .context("a drained packet is visible")?;
        Ok(Some(v.sample_index))
    }
}

/// One side of either path (one per process: its size does not matter).
#[allow(clippy::large_enum_variant)]
enum Side<M: Executable> {
    Raw(RawSide<M>),
    Packet(PacketSide<M>),
}

impl<M: Executable> Side<M> {
    /// The ping side (`ping` true) or the pong side of `role`'s path.
    fn open(
        node: &Node<ipc::Service>,
        role: Role,
        ping: bool,
        clock: Clock,
    ) -> anyhow::Result<Side<M>> {
        let swap = |a: u32, b: u32| if ping { (a, b) } else { (b, a) };
        match role {
            Role::PingpongRaw => {
                let (me, peer) = swap(RAW_PING, RAW_PONG);
                Ok(Side::Raw(RawSide::open(node, me, peer)?))
            }
            Role::PingpongPacket => {
                let (me, peer) = swap(PACKET_PING, PACKET_PONG);
                Ok(Side::Packet(PacketSide::open(node, me, peer, clock)?))
            }
            other => bail!("{other:?} is not a ping-pong path"),
        }
    }

    fn connected(&self) -> bool {
        match self {
            Side::Raw(s) => s.connected(),
            Side::Packet(s) => s.connected(),
        }
    }

    fn update_connections(&self) {
        match self {
            Side::Raw(s) => s.update_connections(),
            Side::Packet(s) => s.publisher.update_connections(),
        }
    }

    fn send(&mut self, k: u64, len: usize) -> anyhow::Result<()> {
        match self {
            Side::Raw(s) => s.send(k, len),
            Side::Packet(s) => s.send(k, len),
        }
    }

    fn receive(&mut self) -> anyhow::Result<Option<u64>> {
        match self {
            Side::Raw(s) => s.receive(),
            Side::Packet(s) => s.receive(),
        }
    }

    /// Spins until message `k` arrives (older ones are skipped), at most [`ANSWER_LIMIT`].
    fn wait_for(&mut self, k: u64) -> anyhow::Result<()> {
        let start = Instant::now();
        let mut spins = 0u32;
        loop {
            if let Some(got) = self.receive()?
                && got >= k
            {
                return Ok(());
            }
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(4096) {
                ensure!(
                    start.elapsed() < ANSWER_LIMIT,
                    "no answer to message {k} within {ANSWER_LIMIT:?}"
                );
            }
        }
    }
}

/// The peer: answers messages `0..args.count` of `role`'s path, each with its own index.
pub fn pong<M: Executable>(
    role: Role,
    args: &Args,
    domain: &Domain,
    clock: Clock,
) -> anyhow::Result<()> {
    let node = domain.node("bench_pong")?;
    let mut side = Side::<M>::open(&node, role, false, clock)?;
    wait_ready("the pinging side", || side.connected())?;
    side.update_connections();
    let len = entries(args);
    for k in 0..args.count {
        side.wait_for(k)?;
        side.send(k, len)?;
    }
    Ok(())
}

/// The ping side of `role`'s path in this (the measuring) process: the bench's `total`
/// round trips, the first `warmup` not recorded; one way is half of each round trip.
pub fn measure<M: Executable>(role: Role, b: &Bench) -> anyhow::Result<Latency> {
    let node = b.domain.node("bench_ping")?;
    let mut side = Side::<M>::open(&node, role, true, Clock::from_t0(b.t0))?;
    let name = match role {
        Role::PingpongRaw => "pingpong-raw",
        _ => "pingpong-packet",
    };
    let phase = Phase::spawn(b, name, b.total, &[])?;
    wait_ready("the answering peer", || side.connected())?;
    side.update_connections();
    let len = entries(b.args);
    let mut hist = Latencies::new(b.total - b.warmup)?;
    for k in 0..b.total {
        let start = channels::monotonic_ns();
        side.send(k, len)?;
        side.wait_for(k)?;
        let one_way = (channels::monotonic_ns() - start) / 2;
        if k >= b.warmup {
            hist.record(one_way.max(1) as u64);
        }
    }
    phase.finish()?;
    Ok(Latency::lossless(hist, b.valid_bytes))
}
