//! The receiving side of one agent: its neighbours' packets, validated, passed through the
//! per-edge software network model, and kept as "newest visible packet per neighbour".
//!
//! [`Inbox::drain`] takes the samples waiting in shared memory (up to the first after which
//! nothing more can become visible at the sample, [`EdgeConfig::period_ns`]), copies out
//! the content of each body it keeps ([`crate::packet::copy_content`]) and never holds a
//! sample.
//! [`Inbox::newest`] hands the model a neighbour's newest body with the header's stamps, a
//! [`Stamped`]. Each edge has an [`agents::network::DelayLine`], the same
//! model the simulator uses: seeded per edge, with the delay distributions and loss of the
//! scenario, bounded by M T, reordering allowed. A packet becomes visible to the control
//! law at the first sample at or after its logical instant, stamp + the sender's publish
//! allowance + its injected delay (the rule of [`agents::network`]), and is held back
//! until then if it came earlier: so a run uses the packets `simulate` uses. One that
//! came after that instant had passed one of the receiver's samples (a host stall) is
//! used late, counted in [`EdgeCounters::late`] and kept in [`Inbox::late_packets`].
//!
//! Packets that fail validation (unknown sender, sender not matching its service, another
//! header version or body layout, a body its model refuses or whose length the header
//! misstates, a stamp in the future beyond the tolerance, a replayed sequence number) are
//! counted per reason and never reach the control law.
//!
//! A receiver that blocks instead of polling waits on [`crate::Wakeups`].

use agents::agent::{Body, Stamped};
use agents::network::{DelayLine, LineCounters, LinkModel, Release};
use agents::run_records::{PacketFate, PacketRecord};
use iceoryx2::prelude::*;

use crate::error::ChannelError;
use crate::packet::{Invalid, Packet, RejectReason, copy_content};
use crate::service::packet_service;
use crate::service::{PACKET_BUFFER, PACKET_HISTORY, PacketService, PacketSubscriber};

/// Late packets an inbox keeps (the first ones; [`EdgeCounters::late`] counts them all).
pub const LATE_KEPT: usize = 4;

/// Most samples taken from one edge per drain: more than its queue can hold, so one drain
/// empties it, and a bound on the work of one call.
const MAX_SAMPLES_PER_DRAIN: usize = 4 * (PACKET_BUFFER + PACKET_HISTORY);

/// One incoming edge `from -> this agent`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeConfig {
    pub from: u32,
    pub link: LinkModel,
    /// The sender's publish allowance, ns ([`agents::network::publish_allowance_ns`]).
    pub publish_ns: i64,
    /// The sender's period T, ns, when it stamps its packets at its planned sample
    /// instants, T apart (every agent of a run, on this host or behind a bridge). A drain
    /// at sample instant `s` then stops at the packet stamped `t` with `t + T > s`: the
    /// sender's next packet is stamped after `s`, so it cannot become visible at this
    /// sample (a packet is visible from its stamp plus allowance plus delay), and is taken
    /// at the next drain with the same outcome. That saves the empty receive which would
    /// say the queue is empty, about as dear as a full one. None (stamps off any grid):
    /// the drain asks until the queue is empty.
    pub period_ns: Option<i64>,
}

/// What an [`Inbox`] needs to know.
#[derive(Clone, Debug, PartialEq)]
pub struct InboxConfig {
    /// The receiving agent.
    pub agent: u32,
    pub n_agents: u32,
    pub edges: Vec<EdgeConfig>,
    /// Seed of the network model (the scenario's, as in the simulator).
    pub seed: u64,
    /// M T: the newest visible packet of a neighbour is never older than this.
    pub bound_ns: i64,
    /// Packets in flight per edge (M + 4 is enough when delays stay within M T).
    pub in_flight: usize,
    /// How far a stamp may lie ahead of the receiver's clock before the packet is
    /// rejected (clock reading skew between processes, and publish-to-drain time).
    pub future_tolerance_ns: i64,
}

/// Counters of one edge.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct EdgeCounters {
    /// Samples taken from shared memory.
    pub received: u64,
    /// Of those, passed validation and entered the delay line.
    pub accepted: u64,
    /// Became visible to the control law.
    pub delivered: u64,
    /// Of the delivered, released early (or despite a loss draw) to keep the bound M T.
    pub forced: u64,
    /// Dropped by the injected loss and never needed for the bound.
    pub dropped: u64,
    /// Superseded by a newer visible packet before their release (reordering).
    pub stale: u64,
    /// Pushed out of a full delay line.
    pub overflow: u64,
    /// Missing sequence numbers within one publisher incarnation (lost in transport, or
    /// overwritten in a full queue).
    pub lost: u64,
    /// Rejected by validation, per [`RejectReason`] (index `reason as usize`).
    pub rejected: [u64; RejectReason::COUNT],
    /// iceoryx2 receive errors.
    pub receive_errors: u64,
    /// Reached the inbox after their logical instant had passed a sample of the receiver
    /// (a host stall): used later than `simulate` uses them.
    pub late: u64,
}

/// A packet that reached the inbox after its logical instant had passed a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LatePacket {
    pub from: u32,
    /// The sender's sample index (its stamp).
    pub sample_index: u64,
    /// Its logical instant (stamp + publish allowance + delay), ns since t0.
    pub visible_ns: i64,
    /// The receiver's sample whose drain took it, ns since t0: the first it could be
    /// used at, later than its logical instant.
    pub used_at_ns: i64,
}

impl EdgeCounters {
    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().sum()
    }

    pub fn rejected_for(&self, reason: RejectReason) -> u64 {
        self.rejected[reason as usize]
    }

    fn with_line(mut self, line: LineCounters) -> Self {
        self.delivered = line.delivered;
        self.forced = line.forced;
        self.dropped = line.dropped;
        self.stale = line.stale;
        self.overflow = line.overflow;
        self
    }
}

/// What the inbox knows about the packet in one pool slot.
#[derive(Clone, Copy, Debug, Default)]
struct SlotInfo {
    occupied: bool,
    lost: bool,
    sample_index: u64,
    sample_ns: i64,
    send_ns: i64,
    recv_ns: i64,
}

/// The bodies in flight and the newest visible one are boxed: a body is often many
/// kilobytes, and handing the newest over is then a pointer swap.
#[derive(Debug)]
struct Edge<B: Body> {
    from: u32,
    period_ns: Option<i64>,
    subscriber: PacketSubscriber<B>,
    line: DelayLine,
    pool: Vec<Box<B>>,
    slots: Vec<SlotInfo>,
    newest: Box<B>,
    newest_info: Option<SlotInfo>,
    last: Option<(u64, u64)>,
    last_rejection: Option<Invalid>,
    counters: EdgeCounters,
    _service: PacketService<B>,
}

/// The newest visible packet (with body `B`) from each neighbour of one agent.
#[derive(Debug)]
pub struct Inbox<B: Body> {
    agent: u32,
    n_agents: u32,
    bound_ns: i64,
    future_tolerance_ns: i64,
    edges: Vec<Edge<B>>,
    records_skipped: u64,
    /// The sample instant of the last drain: a packet due by then that comes now is late.
    last_sample_ns: Option<i64>,
    late_first: [Option<LatePacket>; LATE_KEPT],
}

fn record(out: &mut Option<&mut Vec<PacketRecord>>, skipped: &mut u64, r: PacketRecord) {
    if let Some(v) = out.as_deref_mut() {
        if v.len() < v.capacity() {
            v.push(r);
        } else {
            *skipped += 1;
        }
    }
}

impl<B: Body> Inbox<B> {
    /// Subscribes to every neighbour's packet service. Everything the inbox will use is
    /// allocated here.
    pub fn create(
        node: &Node<ipc::Service>,
        config: &InboxConfig,
    ) -> Result<Inbox<B>, ChannelError> {
        if config.agent >= config.n_agents {
            return Err(ChannelError::AgentOutOfRange {
                agent: config.agent,
                n_agents: config.n_agents,
            });
        }
        let mut edges = Vec::with_capacity(config.edges.len());
        for (i, e) in config.edges.iter().enumerate() {
            if config.edges[..i].iter().any(|o| o.from == e.from) {
                continue;
            }
            let service = packet_service(node, e.from, config.n_agents)?;
            let subscriber = service.subscriber()?;
            let line = DelayLine::new(
                e.link,
                config.seed,
                (e.from, config.agent),
                config.bound_ns,
                e.publish_ns,
                config.in_flight,
            );
            let cap = line.capacity();
            edges.push(Edge {
                from: e.from,
                period_ns: e.period_ns.filter(|&t| t > 0),
                subscriber,
                line,
                pool: (0..cap).map(|_| Box::new(B::zeroed())).collect(),
                slots: vec![SlotInfo::default(); cap],
                newest: Box::new(B::zeroed()),
                newest_info: None,
                last: None,
                last_rejection: None,
                counters: EdgeCounters::default(),
                _service: service,
            });
        }
        Ok(Inbox {
            agent: config.agent,
            n_agents: config.n_agents,
            bound_ns: config.bound_ns,
            future_tolerance_ns: config.future_tolerance_ns,
            edges,
            records_skipped: 0,
            last_sample_ns: None,
            late_first: [None; LATE_KEPT],
        })
    }

    pub fn agent(&self) -> u32 {
        self.agent
    }

    /// The neighbours, in configuration order.
    pub fn neighbours(&self) -> impl Iterator<Item = u32> + '_ {
        self.edges.iter().map(|e| e.from)
    }

    /// Whether a sample waits in shared memory on any edge (without taking it).
    pub fn has_pending(&self) -> bool {
        self.edges
            .iter()
            .any(|e| e.subscriber.has_samples().unwrap_or(false))
    }

    /// Takes the waiting samples (all of them, or up to the first after which nothing more
    /// can become visible, [`EdgeConfig::period_ns`]), validates each, pushes it through its edge's delay line
    /// and makes visible what is due at `now_ns` (ns since t0, the receiver's time now).
    /// With `records`, appends a [`PacketRecord`] per delivered, dropped or rejected packet
    /// while the vector has spare capacity (never growing it). Returns how many
    /// neighbours got a new visible packet.
    pub fn drain(&mut self, now_ns: i64, records: Option<&mut Vec<PacketRecord>>) -> usize {
        self.drain_at(now_ns, now_ns, records)
    }

    /// [`Inbox::drain`] for a receiver that samples at the planned instant `sample_ns` but
    /// runs at `now_ns` (later, when it woke late): stamps are validated against `now_ns`,
    /// and what becomes visible is what the network model delivers by `sample_ns`: a late
    /// wake-up neither rejects the senders' newer packets (they stay in flight for the next
    /// sample) nor shows packets the model would not have delivered yet.
    pub fn drain_at(
        &mut self,
        sample_ns: i64,
        now_ns: i64,
        mut records: Option<&mut Vec<PacketRecord>>,
    ) -> usize {
        let now_ns = now_ns.max(sample_ns);
        let mut updated = 0;
        let limits = Limits {
            agent: self.agent,
            n_agents: self.n_agents,
            future_tolerance_ns: self.future_tolerance_ns,
            last_sample_ns: self.last_sample_ns,
        };
        let late_first = &mut self.late_first;
        for edge in &mut self.edges {
            for _ in 0..MAX_SAMPLES_PER_DRAIN {
                match edge.subscriber.receive() {
                    Ok(Some(sample)) => {
                        let accepted = edge.counters.accepted;
                        let late = edge.take(
                            sample.payload(),
                            now_ns,
                            &limits,
                            &mut records,
                            &mut self.records_skipped,
                        );
                        if let Some(visible_ns) = late
                            && let Some(free) = late_first.iter_mut().find(|l| l.is_none())
                        {
                            *free = Some(LatePacket {
                                from: edge.from,
                                sample_index: sample.payload().header.sample_index,
                                visible_ns,
                                used_at_ns: sample_ns,
                            });
                        }
                        let stamp_ns = sample.payload().header.sample_ns;
                        drop(sample);
                        if edge.counters.accepted > accepted
                            && edge
                                .period_ns
                                .is_some_and(|t| stamp_ns.saturating_add(t) > sample_ns)
                        {
                            break;
                        }
                    }
                    Ok(None) => break,
                    Err(_) => {
                        edge.counters.receive_errors += 1;
                        break;
                    }
                }
            }
            if edge.release(
                sample_ns,
                self.bound_ns,
                self.agent,
                &mut records,
                &mut self.records_skipped,
            ) {
                updated += 1;
            }
        }
        self.last_sample_ns = Some(sample_ns);
        updated
    }

    /// Brings into the caches what the next drain touches: each edge's subscriber (asked
    /// whether samples wait, which reads iceoryx2's queue without taking one), delay line
    /// and newest body. Changes nothing.
    pub fn warm(&self) {
        for e in &self.edges {
            let _ = e.subscriber.has_samples();
            agents::instrument::prefetch(&e.line);
            agents::instrument::prefetch(&e.slots[..]);
            agents::instrument::prefetch(&*e.newest);
        }
    }

    /// The newest visible packet from `neighbour`, if any arrived yet: its body (checked
    /// by its model on receipt) and the sender's stamps.
    pub fn newest(&self, neighbour: u32) -> Option<Stamped<'_, B>> {
        let e = self.edges.iter().find(|e| e.from == neighbour)?;
        e.newest_info.map(|info| Stamped {
            from: e.from as usize,
            sample_index: info.sample_index,
            sample_ns: info.sample_ns,
            send_ns: info.send_ns,
            body: &*e.newest,
        })
    }

    pub fn counters(&self, neighbour: u32) -> Option<EdgeCounters> {
        let e = self.edges.iter().find(|e| e.from == neighbour)?;
        Some(e.counters.with_line(e.line.counters()))
    }

    /// The last rejection on the edge from `neighbour`, with what was wrong.
    pub fn last_rejection(&self, neighbour: u32) -> Option<Invalid> {
        self.edges
            .iter()
            .find(|e| e.from == neighbour)
            .and_then(|e| e.last_rejection)
    }

    /// The first [`LATE_KEPT`] packets that came after their logical instant had passed a
    /// sample (a host stall), in the order they came.
    pub fn late_packets(&self) -> impl Iterator<Item = &LatePacket> + '_ {
        self.late_first.iter().flatten()
    }

    /// Records not written because the caller's vector was full.
    pub fn records_skipped(&self) -> u64 {
        self.records_skipped
    }
}

struct Limits {
    agent: u32,
    n_agents: u32,
    future_tolerance_ns: i64,
    /// The receiver's previous sample instant (None before its first drain).
    last_sample_ns: Option<i64>,
}

impl<B: Body> Edge<B> {
    /// Who sent it, when, in which order and with which layout; what the body says about
    /// itself is checked by its model ([`Body::check`]).
    fn validate<'a>(
        &self,
        p: &'a Packet<B>,
        now_ns: i64,
        limits: &Limits,
    ) -> Result<Stamped<'a, B>, Invalid> {
        crate::packet::check_received(
            p,
            self.from,
            limits.n_agents,
            now_ns,
            limits.future_tolerance_ns,
            self.last,
        )
    }

    /// Validates a packet taken at `now_ns` (the receiver's clock) and puts it on the
    /// delay line, due at its logical instant. Returns that instant when it is late: not
    /// drawn lost, newer than what is visible, and due by the receiver's previous sample.
    fn take(
        &mut self,
        p: &Packet<B>,
        now_ns: i64,
        limits: &Limits,
        records: &mut Option<&mut Vec<PacketRecord>>,
        skipped: &mut u64,
    ) -> Option<i64> {
        self.counters.received += 1;
        let h = p.header;
        let stamped = match self.validate(p, now_ns, limits) {
            Ok(v) => v,
            Err(why) => {
                self.counters.rejected[why.reason() as usize] += 1;
                self.last_rejection = Some(why);
                record(
                    records,
                    skipped,
                    PacketRecord {
                        from: self.from,
                        to: limits.agent,
                        sample_ns: h.sample_ns,
                        send_ns: h.send_ns,
                        recv_ns: now_ns,
                        visible_ns: now_ns,
                        fate: PacketFate::Rejected,
                    },
                );
                return None;
            }
        };
        if let Some((last_epoch, last_seq)) = self.last
            && h.epoch == last_epoch
        {
            self.counters.lost += h.seq - last_seq - 1;
        }
        self.last = Some((h.epoch, h.seq));
        self.counters.accepted += 1;
        let due = self.line.push(h.sample_index, h.sample_ns)?; // else stale: counted
        let slot = due.slot;
        let evicted = self.slots[slot];
        if evicted.occupied {
            // The line was full and pushed out its oldest packet, whose slot this is.
            record(
                records,
                skipped,
                self.retired(evicted, limits.agent, now_ns, PacketFate::Dropped),
            );
        }
        copy_content(&mut *self.pool[slot], stamped.body);
        self.slots[slot] = SlotInfo {
            occupied: true,
            lost: due.lost,
            sample_index: h.sample_index,
            sample_ns: h.sample_ns,
            send_ns: h.send_ns,
            recv_ns: now_ns,
        };
        let late = !due.lost && limits.last_sample_ns.is_some_and(|t| due.visible_ns <= t);
        self.counters.late += u64::from(late);
        late.then_some(due.visible_ns)
    }

    fn retired(&self, info: SlotInfo, to: u32, now_ns: i64, fate: PacketFate) -> PacketRecord {
        PacketRecord {
            from: self.from,
            to,
            sample_ns: info.sample_ns,
            send_ns: info.send_ns,
            recv_ns: info.recv_ns,
            visible_ns: now_ns,
            fate,
        }
    }

    /// Releases what is due; mirrors the line's retirement rule to free slots and record
    /// dropped packets. Returns whether a new packet became visible.
    fn release(
        &mut self,
        now_ns: i64,
        bound_ns: i64,
        to: u32,
        records: &mut Option<&mut Vec<PacketRecord>>,
        skipped: &mut u64,
    ) -> bool {
        let mut delivered = None;
        let (pool, newest) = (&mut self.pool, &mut self.newest);
        self.line.release(now_ns, |slot, _how: Release| {
            // The slot is free again after this call: swap instead of copying.
            std::mem::swap(&mut pool[slot], newest);
            delivered = Some(slot);
        });
        if let Some(slot) = delivered {
            let info = self.slots[slot];
            self.newest_info = Some(info);
            record(
                records,
                skipped,
                self.retired(info, to, now_ns, PacketFate::Delivered),
            );
        }
        let newest_ns = self.line.newest_visible_ns();
        let limit = now_ns - bound_ns;
        for slot in 0..self.slots.len() {
            let info = self.slots[slot];
            if !info.occupied {
                continue;
            }
            let superseded = newest_ns.is_some_and(|v| info.sample_ns <= v);
            let expired_loss = info.lost && info.sample_ns < limit;
            if Some(slot) == delivered || superseded || expired_loss {
                self.slots[slot].occupied = false;
                if Some(slot) != delivered && info.lost {
                    record(
                        records,
                        skipped,
                        self.retired(info, to, now_ns, PacketFate::Dropped),
                    );
                }
            }
        }
        delivered.is_some()
    }
}
