//! `phalanx bench ipc`: one-way latency and throughput of prediction packets between two
//! processes pinned to different cores, next to raw iceoryx2, UDP loopback and a Unix
//! datagram socket, all in the same run.
//!
//! The measuring process receives; it re-executes this binary as the sending peer
//! (`--role ...`, hidden flags) for each path. The sender stamps CLOCK_MONOTONIC (shared by
//! all processes) into the message just before sending, the receiver subtracts it right
//! after taking the message, so each number is one-way. Paths:
//!
//! * `packet_busy`: `AgentPublisher::publish` (written in place in shared memory) to an
//!   `Inbox` busy-polled with `drain` (validation, copy-out of the valid part, ideal link).
//! * `packet_event`: the same, with the receiver blocked on a WaitSet woken by the event
//!   the publisher notifies after each packet.
//! * `raw_iceoryx2`: `Publisher::send_copy` of the whole packet (seed 001's: 16088 B)
//!   to a busy-polled `Subscriber::receive`.
//! * `udp`, `uds`: the packet's valid bytes (the header and the body's content, what a
//!   serialising transport would carry: for seed 001 H + 1 states and inputs) over
//!   127.0.0.1 UDP and a Unix datagram socket, busy-polled with non-blocking `recv`
//!   (like `packet_busy`).
//! * `udp_blocking`, `uds_blocking`: the same with the receiver blocked in `recv` (like
//!   `packet_event`).
//!
//! * `iceoryx2_pingpong`, `packet_pingpong`: iceoryx2's own benchmark method (two
//!   processes on the two cores ping-pong one message, busy-polling, one way = round trip
//!   / 2), on raw iceoryx2 writing and reading the packet's valid bytes, and on the
//!   prediction packet (written, sent, received, checked, answered); see `pingpong`.
//! * `cache_line`: the hardware floor, for scale: half the round trip of one cache line
//!   bounced between two threads pinned to the same two cores (an atomic store answered by
//!   an atomic store). Every shared-memory path moves several lines one after another
//!   (queue entry, header, payload, release), so none can be faster than a few times this.
//!
//! Throughput: one publisher, 1, 4 and 16 subscribers (one receiving process polling all
//! of them). The receiver acknowledges what every subscriber has taken and the publisher
//! never runs more than its queue depth ahead, so the rate is sustained without loss;
//! sequence gaps are counted and reported.
//!
//! The packet is a registered model's (`--model`, the binary's first by default: seed
//! 001's): the bench is monomorphised once per model through the registry
//! ([`run_model`]), and the model fills the body ([`Executable::bench_body`]).
//!
//! Every loop is bounded in count and time; busy polling runs only in the measured
//! windows, at normal priority.

use std::io::Read;
use std::net::UdpSocket;
use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use agents::agent::{Body, Model};
use agents::network::LinkModel;
use anyhow::{Context, bail, ensure};
use channels::packet::HEADER_BYTES;
use channels::service::{Control, PACKET_BUFFER, control_service, packet_service};
use channels::{
    AgentPublisher, Clock, Domain, DomainGuard, EdgeConfig, Inbox, InboxConfig, Packet, Stamp,
    Wakeups,
};
use hdrhistogram::Histogram;

pub(super) use super::kept::Latencies;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use serde_json::{Value, json};

use super::pingpong;
use crate::exit::BadInput;
use crate::registry::Executable;

/// The packet measured: model `M`'s.
pub(super) type BenchPacket<M> = Packet<<M as Model>::Body>;

/// Its size in shared memory.
const fn packet_bytes<M: Model>() -> usize {
    std::mem::size_of::<BenchPacket<M>>()
}

/// `--horizon` when not given, for a model whose body has horizon entries.
const DEFAULT_HORIZON: usize = 20;

/// Agents of the bench services: enough subscriber slots for 16 throughput subscribers.
const N_AGENTS: u32 = 17;
const AGENT_PACKET: u32 = 0;
const AGENT_RAW: u32 = 1;
const AGENT_THROUGHPUT: u32 = 2;
const RECEIVER: u32 = 16;
const ACK_SERVICE: &str = "phalanx/bench/ack";
/// Gap between messages on the busy-polled paths, and on the event path.
const BUSY_GAP_NS: i64 = 50_000;
const EVENT_GAP_NS: i64 = 300_000;
/// Limits of one phase; reaching one is an error, not a result.
const PHASE_LIMIT: Duration = Duration::from_secs(120);
const READY_LIMIT: Duration = Duration::from_secs(30);
const SUBSCRIBER_COUNTS: [usize; 3] = [1, 4, 16];

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    PacketBusy,
    PacketEvent,
    Raw,
    Udp,
    Uds,
    Throughput,
    PingpongRaw,
    PingpongPacket,
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The registered model whose packet is measured [default: the binary's first model].
    #[arg(long)]
    pub model: Option<String>,
    /// Predicted steps H per packet (the packet carries H + 1 entries), for a model whose
    /// packet holds horizon entries (the unicycle) [default: 20].
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Measured messages per latency path (after a warm-up of 10 %).
    #[arg(long, default_value_t = 10_000)]
    pub samples: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Length of each throughput window, ms.
    #[arg(long, default_value_t = 1000)]
    pub throughput_ms: u64,
    /// Keep the report and every latency path's histograms (each in blocks of a tenth of
    /// its messages) in DIR, as `summary.json` and `histograms.hlog`, for `phalanx
    /// compare` (with --save-baseline or --baseline and no --out: out/bench-ipc).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub baselines: crate::cmd::compare::BaselineArgs,
    #[arg(long, hide = true, value_enum)]
    pub role: Option<Role>,
    #[arg(long, hide = true)]
    pub run_id: Option<String>,
    #[arg(long, hide = true)]
    pub core: Option<usize>,
    #[arg(long, hide = true, default_value_t = 0)]
    pub t0: i64,
    #[arg(long, hide = true, default_value_t = 0)]
    pub count: u64,
    #[arg(long, hide = true)]
    pub udp_port: Option<u16>,
    #[arg(long, hide = true)]
    pub uds_path: Option<PathBuf>,
    #[arg(long, hide = true, default_value_t = 1)]
    pub subscribers: usize,
    #[arg(long, hide = true, default_value_t = BUSY_GAP_NS)]
    pub gap_ns: i64,
}

impl Default for Args {
    fn default() -> Self {
        Args {
            model: None,
            horizon: None,
            samples: 10_000,
            json: false,
            throughput_ms: 1000,
            role: None,
            run_id: None,
            core: None,
            t0: 0,
            count: 0,
            udp_port: None,
            uds_path: None,
            subscribers: 1,
            gap_ns: BUSY_GAP_NS,
            out: None,
            baselines: Default::default(),
        }
    }
}

/// `--horizon` for model `M`: 20 by default and within the body's capacity for a model
/// with horizon entries, refused (exit 2) for one without.
fn horizon_of<M: Executable>(horizon: Option<usize>) -> anyhow::Result<Option<usize>> {
    match (M::BENCH_ENTRIES, horizon) {
        (Some(capacity), h) => {
            let h = h.unwrap_or(DEFAULT_HORIZON);
            if h + 1 > capacity {
                return Err(BadInput(format!(
                    "--horizon {h}: a packet of model \"{}\" holds at most {capacity} entries, so H <= {}",
                    M::NAME,
                    capacity - 1
                ))
                .into());
            }
            Ok(Some(h))
        }
        (None, Some(h)) => Err(BadInput(format!(
            "--horizon {h}: the packet of model \"{}\" has no horizon entries (it is sent as the model fills it): leave --horizon out",
            M::NAME
        ))
        .into()),
        (None, None) => Ok(None),
    }
}

/// The entries of a benchmark body: H + 1, or 0 for a model without horizon entries.
pub(super) fn entries(args: &Args) -> usize {
    args.horizon.map_or(0, |h| h + 1)
}

/// `bench ipc` with model `M`'s packet (a registry entry's `bench_ipc`): the measuring
/// process, or with `--role` one of its peers (started with the same `--model`).
pub fn run_model<M: Executable>(mut args: Args) -> anyhow::Result<()> {
    args.horizon = horizon_of::<M>(args.horizon)?;
    args.model = Some(M::NAME.to_string());
    if args.samples == 0 || args.samples > 10_000_000 {
        return Err(BadInput(format!(
            "--samples {}: must be in 1..=10000000",
            args.samples
        ))
        .into());
    }
    if args.throughput_ms == 0 || args.throughput_ms > 60_000 {
        return Err(BadInput(format!(
            "--throughput-ms {}: must be in 1..=60000",
            args.throughput_ms
        ))
        .into());
    }
    match args.role {
        Some(role) => peer::<M>(role, &args),
        None => measure::<M>(&args),
    }
}

// ---------------------------------------------------------------------------------------
// Shared pieces.

/// Pins the calling process to CPU `core` (an OS CPU number, not an index into the
/// current affinity mask, which a child inherits from its pinned parent).
fn pin(core: Option<usize>) -> Option<usize> {
    let core = core?;
    core_affinity::set_for_current(core_affinity::CoreId { id: core }).then_some(core)
}

/// The two CPUs to use: receiver, sender (None where only one is available).
fn cores() -> (Option<usize>, Option<usize>) {
    let ids = core_affinity::get_core_ids().unwrap_or_default();
    match ids.as_slice() {
        [.., a, b] => (Some(b.id), Some(a.id)),
        _ => (None, None),
    }
}

/// Half the round trip of one cache line between `rx_core` (this thread) and `tx_core` (an
/// echo thread), `total` times after a tenth as warm-up. Bounded: each wait gives up after
/// one second (the echo thread was not scheduled), which is an error, not a result.
fn cache_line_floor(
    rx_core: Option<usize>,
    tx_core: Option<usize>,
    samples: u64,
) -> anyhow::Result<Latency> {
    use std::sync::atomic::{AtomicU64, Ordering};
    #[repr(align(128))]
    struct Line(AtomicU64);
    let ping = Arc::new(Line(AtomicU64::new(0)));
    let pong = Arc::new(Line(AtomicU64::new(0)));
    let total = samples + samples / 10;
    let limit = Duration::from_secs(1);
    let echo = {
        let (ping, pong) = (ping.clone(), pong.clone());
        std::thread::spawn(move || -> bool {
            pin(tx_core);
            for i in 1..=total {
                let start = Instant::now();
                while ping.0.load(Ordering::Acquire) != i {
                    if start.elapsed() > limit {
                        return false;
                    }
                    std::hint::spin_loop();
                }
                pong.0.store(i, Ordering::Release);
            }
            true
        })
    };
    pin(rx_core);
    let mut hist = Latencies::new(samples)?;
    for i in 1..=total {
        let start = Instant::now();
        ping.0.store(i, Ordering::Release);
        while pong.0.load(Ordering::Acquire) != i {
            if start.elapsed() > limit {
                // Let the echo thread time out too, then report.
                let _ = echo.join();
                bail!("cache-line echo thread did not answer within {limit:?}");
            }
            std::hint::spin_loop();
        }
        let one_way = (start.elapsed().as_nanos() as u64 / 2).max(1);
        if i > samples / 10 {
            hist.record(one_way);
        }
    }
    ensure!(
        echo.join().unwrap_or(false),
        "the cache-line echo thread gave up"
    );
    Ok(Latency::lossless(hist, 8))
}

/// What a serialising transport carries of a packet: the header, then the body's
/// content ([`Executable::bench_content`]; seed 001: the valid states, then the inputs).
fn serialise<M: Executable>(p: &BenchPacket<M>, out: &mut Vec<u8>) {
    out.clear();
    // SAFETY: the header is plain old data of HEADER_BYTES bytes.
    let header =
        unsafe { std::slice::from_raw_parts((&p.header as *const _) as *const u8, HEADER_BYTES) };
    out.extend_from_slice(header);
    for part in M::bench_content(&p.body) {
        out.extend_from_slice(part);
    }
}

/// The bytes a serialising transport carries of model `M`'s benchmark packet with
/// `entries` entries: the header and the body's content (seed 001: 64 + 40 (H + 1)).
fn valid_bytes<M: Executable>(entries: usize) -> anyhow::Result<usize> {
    let mut p = Box::new(BenchPacket::<M>::zeroed());
    M::bench_body(entries, 0, &mut p.body)?;
    let mut bytes = Vec::with_capacity(packet_bytes::<M>());
    serialise::<M>(&p, &mut bytes);
    Ok(bytes.len())
}

const SEND_NS_OFFSET: usize = std::mem::offset_of!(channels::PacketHeader, send_ns);
const SEQ_OFFSET: usize = std::mem::offset_of!(channels::PacketHeader, seq);

fn read_i64(bytes: &[u8], at: usize) -> i64 {
    i64::from_ne_bytes(bytes[at..at + 8].try_into().expect("8 bytes"))
}

pub(super) fn wait_ready(what: &str, mut ready: impl FnMut() -> bool) -> anyhow::Result<()> {
    let start = Instant::now();
    while !ready() {
        ensure!(
            start.elapsed() < READY_LIMIT,
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_micros(200));
    }
    Ok(())
}

/// Calls `send(i)` for `i in 0..count`, message `i` no earlier than `start + i gap`.
fn paced(
    count: u64,
    gap_ns: i64,
    mut send: impl FnMut(u64) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let start = channels::monotonic_ns();
    let limit = Instant::now() + PHASE_LIMIT;
    for i in 0..count {
        let due = start + i as i64 * gap_ns;
        // Bounded spin: at most one gap, plus the phase limit.
        while channels::monotonic_ns() < due {
            std::hint::spin_loop();
        }
        send(i)?;
        ensure!(Instant::now() < limit, "sender hit the phase limit");
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// The sending peer.

fn peer<M: Executable>(role: Role, args: &Args) -> anyhow::Result<()> {
    pin(args.core);
    let run_id = args
        .run_id
        .as_deref()
        .context("--run-id is required with --role")?;
    let domain = Domain::new(run_id)?;
    let clock = Clock::from_t0(args.t0);
    let len = entries(args);
    match role {
        Role::PacketBusy | Role::PacketEvent => {
            let node = domain.node("bench_sender")?;
            let mut publisher =
                AgentPublisher::<M::Body>::create(&node, AGENT_PACKET, N_AGENTS, clock)?;
            let event = role == Role::PacketEvent;
            publisher.set_notify(event);
            wait_ready("the receiver", || {
                publisher.service().subscribers() > 0
                    && (!event || publisher.service().listeners() > 0)
            })?;
            publisher.update_connections();
            let gap = if event { EVENT_GAP_NS } else { BUSY_GAP_NS };
            paced(args.count, gap, |k| {
                let stamp = Stamp {
                    sample_index: k,
                    sample_ns: clock.now_ns(),
                    send_ns: None,
                };
                publisher.publish(&stamp, |s| M::bench_body(len, k, s))?;
                Ok(())
            })
        }
        Role::Raw => {
            let node = domain.node("bench_sender")?;
            let service = packet_service::<M::Body>(&node, AGENT_RAW, N_AGENTS)?;
            let publisher = service.publisher()?;
            wait_ready("the receiver", || service.subscribers() > 0)?;
            let _ = publisher.update_connections();
            let mut p = Box::new(BenchPacket::<M>::zeroed());
            M::bench_body(len, 0, &mut p.body)?;
            p.header.body_bytes = p.body.valid_bytes() as u32;
            p.header.agent = AGENT_RAW;
            paced(args.count, BUSY_GAP_NS, |k| {
                p.header.seq = k;
                p.header.send_ns = clock.now_ns();
                publisher
                    .send_copy(*p)
                    .map_err(|e| anyhow::anyhow!("send_copy: {e:?}"))?;
                Ok(())
            })
        }
        Role::Udp | Role::Uds => {
            let mut p = Box::new(BenchPacket::<M>::zeroed());
            M::bench_body(len, 0, &mut p.body)?;
            p.header.body_bytes = p.body.valid_bytes() as u32;
            let mut bytes = Vec::with_capacity(packet_bytes::<M>());
            serialise::<M>(&p, &mut bytes);
            let sock = if role == Role::Udp {
                let port = args.udp_port.context("--udp-port is required")?;
                let sock = UdpSocket::bind("127.0.0.1:0")?;
                sock.connect(("127.0.0.1", port))?;
                Socket::Udp(sock)
            } else {
                let path = args.uds_path.clone().context("--uds-path is required")?;
                let sock = UnixDatagram::unbound()?;
                sock.connect(&path)?;
                Socket::Uds(sock)
            };
            paced(args.count, args.gap_ns, |k| {
                bytes[SEQ_OFFSET..SEQ_OFFSET + 8].copy_from_slice(&k.to_ne_bytes());
                let now = clock.now_ns();
                bytes[SEND_NS_OFFSET..SEND_NS_OFFSET + 8].copy_from_slice(&now.to_ne_bytes());
                sock.send(&bytes)?;
                Ok(())
            })
        }
        Role::Throughput => throughput_publisher::<M>(&domain, args, clock),
        Role::PingpongRaw | Role::PingpongPacket => pingpong::pong::<M>(role, args, &domain, clock),
    }
}

fn throughput_publisher<M: Executable>(
    domain: &Domain,
    args: &Args,
    clock: Clock,
) -> anyhow::Result<()> {
    let node = domain.node("bench_sender")?;
    let acks = control_service(&node, ACK_SERVICE)?;
    let ack = acks.subscriber()?;
    let mut publisher =
        AgentPublisher::<M::Body>::create(&node, AGENT_THROUGHPUT, N_AGENTS, clock)?;
    publisher.set_notify(false);
    wait_ready("the subscribers", || {
        publisher.service().subscribers() >= args.subscribers
    })?;
    publisher.update_connections();
    let len = entries(args);
    let window = Duration::from_millis(args.throughput_ms);
    // Never more than the queue can hold beyond what every subscriber has taken.
    let ahead = PACKET_BUFFER as u64 - 1;
    let mut acked: Option<u64> = None;
    let start = Instant::now();
    let mut sent = 0u64;
    while start.elapsed() < window {
        let allowed = acked.map_or(ahead, |a| a + 1 + ahead);
        if sent < allowed {
            let stamp = Stamp {
                sample_index: sent,
                sample_ns: clock.now_ns(),
                send_ns: None,
            };
            publisher.publish(&stamp, |s| M::bench_body(len, sent, s))?;
            sent += 1;
        }
        while let Ok(Some(s)) = ack.receive() {
            acked = Some(acked.map_or(s.value, |a| a.max(s.value)));
        }
    }
    let elapsed_ns = start.elapsed().as_nanos() as u64;
    outln!("{}", json!({ "sent": sent, "elapsed_ns": elapsed_ns }));
    Ok(())
}

// ---------------------------------------------------------------------------------------
// The measuring side.

pub(super) struct Phase {
    child: Child,
}

impl Phase {
    /// Starts the sending peer of `role` on the bench's sender core, to send `count`
    /// messages.
    pub(super) fn spawn(
        b: &Bench,
        role: &str,
        count: u64,
        extra: &[String],
    ) -> anyhow::Result<Phase> {
        let (args, run_id) = (b.args, b.domain.run_id());
        let exe = std::env::current_exe().context("cannot find the phalanx binary to re-run")?;
        let mut cmd = Command::new(exe);
        cmd.args(["bench", "ipc", "--role", role, "--run-id", run_id])
            .arg("--throughput-ms")
            .arg(args.throughput_ms.to_string())
            .arg("--t0")
            .arg(b.t0.to_string())
            .arg("--count")
            .arg(count.to_string())
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        if let Some(c) = b.tx_core {
            cmd.arg("--core").arg(c.to_string());
        }
        // The peer measures the same model's packet with the same entries.
        if let Some(model) = &args.model {
            cmd.arg("--model").arg(model);
        }
        if let Some(h) = args.horizon {
            cmd.arg("--horizon").arg(h.to_string());
        }
        let child = cmd.spawn().context("cannot start the sending peer")?;
        Ok(Phase { child })
    }

    fn exited(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(Some(_)))
    }

    /// Waits for the peer to finish and returns its stdout.
    pub(super) fn finish(mut self) -> anyhow::Result<String> {
        let limit = Instant::now() + READY_LIMIT;
        let status = loop {
            if let Some(s) = self.child.try_wait()? {
                break s;
            }
            if Instant::now() > limit {
                let _ = self.child.kill();
                let _ = self.child.wait();
                bail!("the sending peer did not finish");
            }
            std::thread::sleep(Duration::from_millis(2));
        };
        let mut out = String::new();
        if let Some(mut s) = self.child.stdout.take() {
            s.read_to_string(&mut out)?;
        }
        ensure!(status.success(), "the sending peer failed: {status}");
        Ok(out)
    }
}

impl Drop for Phase {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

#[derive(Debug)]
pub(super) struct Latency {
    pub(super) hist: Histogram<u64>,
    /// The same latencies in blocks of consecutive messages ([`Latencies`]).
    pub(super) blocks: Vec<Histogram<u64>>,
    pub(super) received: u64,
    pub(super) expected: u64,
    pub(super) bytes: usize,
}

impl Latency {
    /// A path that loses nothing: every message measured is in `latencies`.
    pub(super) fn lossless(latencies: Latencies, bytes: usize) -> Latency {
        let received = latencies.recorded();
        Latency {
            received,
            expected: received,
            bytes,
            ..Latency::of(latencies)
        }
    }

    fn of(latencies: Latencies) -> Latency {
        Latency {
            hist: latencies.whole(),
            blocks: latencies.blocks,
            received: 0,
            expected: 0,
            bytes: 0,
        }
    }

    fn json(&self) -> Value {
        let h = &self.hist;
        json!({
            "p50_ns": h.value_at_quantile(0.50),
            "p90_ns": h.value_at_quantile(0.90),
            "p99_ns": h.value_at_quantile(0.99),
            "p999_ns": h.value_at_quantile(0.999),
            "max_ns": h.max(),
            "mean_ns": h.mean().round(),
            "count": h.len(),
            "missed": self.expected - self.received,
            "bytes": self.bytes,
        })
    }
}

/// Receives `expected` messages through `poll` (which returns the index and one-way
/// latency of a message it just took), skipping the warm-up. Messages never measured
/// (superseded before the receiver looked, as "newest per neighbour" does, or
/// overwritten in a full queue while the receiver was descheduled) count as `missed`.
fn collect(
    phase: &mut Phase,
    expected: u64,
    warmup: u64,
    bytes: usize,
    mut poll: impl FnMut() -> anyhow::Result<Option<(u64, i64)>>,
) -> anyhow::Result<Latency> {
    let mut hist = Latencies::new(expected - warmup)?;
    let mut received = 0;
    let limit = Instant::now() + PHASE_LIMIT;
    let mut idle_after_exit = 0u32;
    let mut spins = 0u64;
    loop {
        match poll()? {
            Some((index, latency_ns)) => {
                received += 1;
                if index >= warmup {
                    hist.record(latency_ns.max(1) as u64);
                }
                if index + 1 >= expected {
                    break;
                }
            }
            None => {
                spins += 1;
                if spins.is_multiple_of(4096) {
                    ensure!(Instant::now() < limit, "receiver hit the phase limit");
                    if phase.exited() {
                        // Drain what is still queued, then stop.
                        idle_after_exit += 1;
                        if idle_after_exit > 16 {
                            break;
                        }
                    }
                }
            }
        }
    }
    Ok(Latency {
        received,
        expected,
        bytes,
        ..Latency::of(hist)
    })
}

/// The inbox of `agent` (of `n_agents`) holding the packets of `from` over the ideal link;
/// `period_ns` as [`EdgeConfig::period_ns`].
pub(super) fn ideal_inbox<B: Body>(
    node: &Node<ipc::Service>,
    agent: u32,
    n_agents: u32,
    from: u32,
    period_ns: Option<i64>,
) -> anyhow::Result<Inbox<B>> {
    let config = InboxConfig {
        agent,
        n_agents,
        edges: vec![EdgeConfig {
            from,
            link: LinkModel::IDEAL,
            publish_ns: 0,
            period_ns,
        }],
        seed: 0,
        bound_ns: 1_000_000_000,
        in_flight: 4,
        future_tolerance_ns: 1_000_000_000,
    };
    Ok(Inbox::create(node, &config)?)
}

/// What every phase of the bench shares.
pub(super) struct Bench<'a> {
    pub(super) args: &'a Args,
    pub(super) domain: &'a Domain,
    node: &'a Node<ipc::Service>,
    clock: Clock,
    tx_core: Option<usize>,
    pub(super) t0: i64,
    /// Messages sent per phase, and the first ones not timed.
    pub(super) total: u64,
    pub(super) warmup: u64,
    /// What a serialising transport carries: the header and the entries' states and inputs.
    pub(super) valid_bytes: usize,
}

fn measure<M: Executable>(args: &Args) -> anyhow::Result<()> {
    let online = core_affinity::get_core_ids().map_or(0, |v| v.len());
    let (rx_core, tx_core) = cores();
    let rx_core = pin(rx_core);
    let domain = DomainGuard(Domain::unique("b")?);
    let clock = Clock::starting_now();
    let node = domain.node("bench_receiver")?;
    let bench = Bench {
        args,
        domain: &domain,
        node: &node,
        clock,
        tx_core,
        t0: clock.t0_monotonic_ns(),
        total: args.samples + args.samples / 10,
        warmup: args.samples / 10,
        valid_bytes: valid_bytes::<M>(entries(args))?,
    };
    let mut paths: Vec<(&'static str, Latency)> = vec![
        ("packet_busy", packet_busy::<M::Body>(&bench)?),
        ("packet_event", packet_event::<M::Body>(&bench)?),
        ("raw_iceoryx2", raw_iceoryx2::<M>(&bench)?),
    ];
    // Ping-pong, iceoryx2's own benchmark method: raw iceoryx2 and the prediction packet.
    for (name, role) in pingpong::PATHS {
        paths.push((name, pingpong::measure::<M>(role, &bench)?));
    }
    sockets(&bench, &mut paths)?;
    let mut results: serde_json::Map<String, Value> = (paths.iter())
        .map(|(name, lat)| (name.to_string(), lat.json()))
        .collect();
    // Only meaningful between two cores (on one, the echo waits for the scheduler).
    let floor = match (rx_core, tx_core) {
        (Some(_), Some(_)) => {
            let floor = cache_line_floor(rx_core, tx_core, args.samples)?;
            let json = floor.json();
            paths.push(("cache_line", floor));
            json
        }
        _ => Value::Null,
    };
    results.insert("cache_line".into(), floor);
    let mut throughput = Vec::new();
    for subs in SUBSCRIBER_COUNTS {
        throughput.push(measure_throughput::<M::Body>(&bench, subs)?);
    }
    let cores = json!({ "receiver": rx_core, "sender": tx_core, "online": online });
    let report = report_json::<M>(&bench, results, throughput, cores);
    drop(node);
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report);
    }
    let Some(out) = args.kept_dir() else {
        return Ok(());
    };
    let measured = super::kept::Measured {
        bench: "bench ipc",
        period_s: 0.0,
        interval: "block of a tenth of a path's messages",
        metrics: (paths.iter())
            .map(|(name, lat)| (*name, lat.blocks.iter().collect()))
            .collect(),
    };
    super::kept::keep(&out, &report, &measured)
}

impl Args {
    /// Where the bench keeps its figures, if anywhere ([`Args::out`]).
    pub fn kept_dir(&self) -> Option<PathBuf> {
        let b = &self.baselines;
        let wanted = b.baseline.is_some() || b.save_baseline.is_some();
        (self.out.clone()).or_else(|| wanted.then(|| PathBuf::from("out/bench-ipc")))
    }
}

/// Drains the packet inbox; for a packet that arrived, its sample index and its latency
/// from the sender's stamp to now, ns.
fn newest_latency<B: Body>(
    inbox: &mut Inbox<B>,
    clock: Clock,
) -> anyhow::Result<Option<(u64, i64)>> {
    if inbox.drain(clock.now_ns(), None) == 0 {
        return Ok(None);
    }
    let now = clock.now_ns();
    let v = inbox
        .newest(AGENT_PACKET)
        .context("a drained packet is visible")?;
    Ok(Some((v.sample_index, now - v.send_ns)))
}

/// The prediction packet, busy-polled inbox.
fn packet_busy<B: Body>(b: &Bench) -> anyhow::Result<Latency> {
    let mut inbox = ideal_inbox::<B>(b.node, RECEIVER, N_AGENTS, AGENT_PACKET, None)?;
    let clock = b.clock;
    let mut phase = Phase::spawn(b, "packet-busy", b.total, &[])?;
    let lat = collect(&mut phase, b.total, b.warmup, b.valid_bytes, || {
        newest_latency(&mut inbox, clock)
    })?;
    phase.finish()?;
    Ok(lat)
}

/// The prediction packet, receiver woken by the iceoryx2 event.
fn packet_event<B: Body>(b: &Bench) -> anyhow::Result<Latency> {
    let mut inbox = ideal_inbox::<B>(b.node, RECEIVER, N_AGENTS, AGENT_PACKET, None)?;
    let clock = b.clock;
    let wakeups = Wakeups::<B>::create(b.node, [AGENT_PACKET], N_AGENTS)?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("cannot create a WaitSet: {e:?}"))?;
    let listener = wakeups.listeners().next().context("one listener")?;
    let _guard = waitset
        .attach_notification(listener)
        .map_err(|e| anyhow::anyhow!("cannot attach the listener: {e:?}"))?;
    let mut phase = Phase::spawn(b, "packet-event", b.total, &[])?;
    let lat = collect(&mut phase, b.total, b.warmup, b.valid_bytes, || {
        waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                Duration::from_millis(10),
            )
            .map_err(|e| anyhow::anyhow!("WaitSet: {e:?}"))?;
        wakeups.consume();
        newest_latency(&mut inbox, clock)
    })?;
    phase.finish()?;
    Ok(lat)
}

/// Raw iceoryx2 send_copy of the whole packet.
fn raw_iceoryx2<M: Model>(b: &Bench) -> anyhow::Result<Latency> {
    let clock = b.clock;
    let service = packet_service::<M::Body>(b.node, AGENT_RAW, N_AGENTS)?;
    let sub = service.subscriber()?;
    let mut phase = Phase::spawn(b, "raw", b.total, &[])?;
    let lat = collect(
        &mut phase,
        b.total,
        b.warmup,
        packet_bytes::<M>(),
        || match sub.receive() {
            Ok(Some(s)) => {
                let now = clock.now_ns();
                let h = &s.payload().header;
                Ok(Some((h.seq, now - h.send_ns)))
            }
            Ok(None) => Ok(None),
            Err(e) => bail!("receive: {e:?}"),
        },
    )?;
    phase.finish()?;
    Ok(lat)
}

/// UDP over loopback and a Unix datagram socket: busy-polled (like `packet_busy`), and
/// blocking in recv (like `packet_event`).
fn sockets(b: &Bench, paths: &mut Vec<(&'static str, Latency)>) -> anyhow::Result<()> {
    for (name, udp, blocking) in [
        ("udp", true, false),
        ("uds", false, false),
        ("udp_blocking", true, true),
        ("uds_blocking", false, true),
    ] {
        paths.push((name, socket_latency(b, udp, blocking)?));
    }
    Ok(())
}

/// The bench's JSON report: every path, the throughput and the targets' ratios.
fn report_json<M: Model>(
    b: &Bench,
    results: serde_json::Map<String, Value>,
    throughput: Vec<Value>,
    cores: Value,
) -> Value {
    let p = |name: &str, q: &str| results[name][q].as_f64().unwrap_or(0.0);
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    let targets = json!({
        "packet_over_raw_p50": ratio(p("packet_busy", "p50_ns"), p("raw_iceoryx2", "p50_ns")),
        "packet_pingpong_over_iceoryx2_pingpong_p50":
            ratio(p("packet_pingpong", "p50_ns"), p("iceoryx2_pingpong", "p50_ns")),
        "packet_pingpong_over_iceoryx2_pingpong_mean":
            ratio(p("packet_pingpong", "mean_ns"), p("iceoryx2_pingpong", "mean_ns")),
        "udp_over_packet_p50": ratio(p("udp", "p50_ns"), p("packet_busy", "p50_ns")),
        "udp_over_packet_p99": ratio(p("udp", "p99_ns"), p("packet_busy", "p99_ns")),
        "udp_blocking_over_packet_event_p50":
            ratio(p("udp_blocking", "p50_ns"), p("packet_event", "p50_ns")),
        "udp_blocking_over_packet_busy_p50":
            ratio(p("udp_blocking", "p50_ns"), p("packet_busy", "p50_ns")),
    });
    let mut report = json!({
        "schema_version": latency_tools::schema::BENCH_IPC,
        "model": M::NAME,
        "horizon": b.args.horizon,
        "entries": b.args.horizon.map(|h| h + 1),
        "samples": b.args.samples,
        "packet_bytes": packet_bytes::<M>(),
        "valid_bytes": b.valid_bytes,
        "cores": cores,
        "throughput": throughput,
        "targets": targets,
    });
    // Every path's result under its name.
    report.as_object_mut().expect("an object").extend(results);
    report
}

enum Socket {
    Udp(UdpSocket),
    Uds(UnixDatagram),
}

impl Socket {
    fn send(&self, buf: &[u8]) -> std::io::Result<usize> {
        match self {
            Socket::Udp(s) => s.send(buf),
            Socket::Uds(s) => s.send(buf),
        }
    }

    fn recv(&self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Socket::Udp(s) => s.recv(buf),
            Socket::Uds(s) => s.recv(buf),
        }
    }

    /// A receiver that blocks in `recv` (or polls), giving up a `recv` after 10 ms.
    fn set_blocking(&self, blocking: bool) -> std::io::Result<()> {
        let timeout = Some(Duration::from_millis(10));
        match self {
            Socket::Udp(s) => {
                s.set_nonblocking(!blocking)?;
                s.set_read_timeout(timeout)
            }
            Socket::Uds(s) => {
                s.set_nonblocking(!blocking)?;
                s.set_read_timeout(timeout)
            }
        }
    }
}

/// One-way latency of the packet's valid bytes over UDP loopback or a Unix datagram
/// socket, the receiver either polling a non-blocking socket or blocking in `recv`.
fn socket_latency(b: &Bench, udp: bool, blocking: bool) -> anyhow::Result<Latency> {
    let (domain, clock, valid_bytes) = (b.domain, b.clock, b.valid_bytes);
    let (sock, mut extra) = if udp {
        let sock = UdpSocket::bind("127.0.0.1:0")?;
        let port = sock.local_addr()?.port();
        (
            Socket::Udp(sock),
            vec!["--udp-port".to_string(), port.to_string()],
        )
    } else {
        std::fs::create_dir_all(domain.root_dir())?;
        let path = domain.root_dir().join("bench.sock");
        let _ = std::fs::remove_file(&path);
        let sock = UnixDatagram::bind(&path)?;
        (
            Socket::Uds(sock),
            vec!["--uds-path".to_string(), path.display().to_string()],
        )
    };
    sock.set_blocking(blocking)?;
    let gap = if blocking { EVENT_GAP_NS } else { BUSY_GAP_NS };
    extra.extend(["--gap-ns".to_string(), gap.to_string()]);
    let role = if udp { "udp" } else { "uds" };
    let mut buf = vec![0u8; 65_536];
    let mut phase = Phase::spawn(b, role, b.total, &extra)?;
    let lat = collect(&mut phase, b.total, b.warmup, valid_bytes, || {
        match sock.recv(&mut buf) {
            Ok(n) => {
                let now = clock.now_ns();
                ensure!(
                    n == valid_bytes,
                    "datagram of {n} bytes, expected {valid_bytes}"
                );
                Ok(Some((
                    read_i64(&buf, SEQ_OFFSET) as u64,
                    now - read_i64(&buf, SEND_NS_OFFSET),
                )))
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(e.into()),
        }
    })?;
    phase.finish()?;
    if !udp {
        let _ = std::fs::remove_file(domain.root_dir().join("bench.sock"));
    }
    Ok(lat)
}

fn measure_throughput<B: Body>(b: &Bench, subs: usize) -> anyhow::Result<Value> {
    let clock = b.clock;
    let mut inboxes = (0..subs)
        .map(|_| ideal_inbox::<B>(b.node, RECEIVER, N_AGENTS, AGENT_THROUGHPUT, None))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let acks = control_service(b.node, ACK_SERVICE)?;
    let ack = acks.publisher()?;
    let extra = ["--subscribers".to_string(), subs.to_string()];
    let mut phase = Phase::spawn(b, "throughput", 0, &extra)?;
    let mut acked = None;
    let limit = Instant::now() + PHASE_LIMIT;
    let mut rounds = 0u64;
    let accepted = |i: &Inbox<B>| {
        i.counters(AGENT_THROUGHPUT)
            .map_or(0, |c| c.accepted + c.lost)
    };
    // Poll until the publisher has stopped and everything queued is taken.
    let mut exited_rounds = 0;
    loop {
        let now = clock.now_ns();
        for inbox in &mut inboxes {
            inbox.drain(now, None);
        }
        let min = inboxes.iter().map(accepted).min().unwrap_or(0);
        if min > 0 && acked != Some(min - 1) {
            let _ = ack.update_connections();
            ack.send_copy(Control {
                kind: 0,
                agent: RECEIVER,
                value: min - 1,
            })
            .map_err(|e| anyhow::anyhow!("ack: {e:?}"))?;
            acked = Some(min - 1);
        }
        rounds += 1;
        if rounds.is_multiple_of(1024) {
            ensure!(Instant::now() < limit, "throughput phase hit its limit");
            if phase.exited() {
                exited_rounds += 1;
                if exited_rounds > 4 {
                    break;
                }
            }
        }
    }
    let out = phase.finish()?;
    let v: Value = serde_json::from_str(out.trim()).context("throughput peer output")?;
    let sent = v["sent"].as_u64().unwrap_or(0);
    let elapsed_ns = v["elapsed_ns"].as_u64().unwrap_or(1).max(1);
    let mut lost = 0;
    let mut received = 0;
    for inbox in &inboxes {
        let c = inbox.counters(AGENT_THROUGHPUT).unwrap_or_default();
        lost += c.lost + c.rejected_total();
        received += c.accepted;
    }
    let rate = sent as f64 * 1e9 / elapsed_ns as f64;
    Ok(json!({
        "subscribers": subs,
        "packets_per_s": rate.round(),
        "deliveries_per_s": (rate * subs as f64).round(),
        "mb_per_s": rate * subs as f64 * b.valid_bytes as f64 / 1e6,
        "sent": sent,
        "received": received,
        "lost": lost,
        "unreceived": (sent * subs as u64).saturating_sub(received + lost),
    }))
}

fn print_table(r: &Value) {
    let packet = if r["horizon"].is_null() {
        format!("model {} (", r["model"])
    } else {
        format!("H = {} ({} entries, ", r["horizon"], r["entries"])
    };
    outln!(
        "phalanx bench ipc: {packet}{} valid bytes of a {}-byte packet), {} samples per path, receiver core {}, sender core {}",
        r["valid_bytes"],
        r["packet_bytes"],
        r["samples"],
        r["cores"]["receiver"],
        r["cores"]["sender"]
    );
    outln!(
        "{:<17} {:>9} {:>9} {:>9} {:>9} {:>10} {:>10} {:>6}",
        "one-way",
        "p50 ns",
        "mean ns",
        "p90 ns",
        "p99 ns",
        "p99.9 ns",
        "max ns",
        "missed"
    );
    for name in [
        "packet_busy",
        "packet_event",
        "raw_iceoryx2",
        "iceoryx2_pingpong",
        "packet_pingpong",
        "udp",
        "uds",
        "udp_blocking",
        "uds_blocking",
        "cache_line",
    ] {
        let x = &r[name];
        // `Value` ignores width and alignment: format each cell as text first.
        let c = |field: &str| x[field].to_string();
        outln!(
            "{:<17} {:>9} {:>9} {:>9} {:>9} {:>10} {:>10} {:>6}",
            name,
            c("p50_ns"),
            c("mean_ns"),
            c("p90_ns"),
            c("p99_ns"),
            c("p999_ns"),
            c("max_ns"),
            c("missed")
        );
    }
    outln!(
        "cache_line: one cache line between the same two cores, half a round trip: the hardware floor of any shared-memory path"
    );
    outln!(
        "missed: messages the receiver never saw (on the iceoryx2 paths, overwritten in a full subscriber queue while it was descheduled); they are not in the percentiles"
    );
    let t = &r["targets"];
    outln!(
        "packet/raw p50 = {:.2} (target <= 1.2); udp/packet p50 = {:.1}, p99 = {:.1} (target >= 5)",
        t["packet_over_raw_p50"].as_f64().unwrap_or(f64::NAN),
        t["udp_over_packet_p50"].as_f64().unwrap_or(f64::NAN),
        t["udp_over_packet_p99"].as_f64().unwrap_or(f64::NAN)
    );
    outln!(
        "{:<12} {:>12} {:>14} {:>10} {:>6}",
        "throughput",
        "packets/s",
        "deliveries/s",
        "MB/s",
        "lost"
    );
    if let Some(rows) = r["throughput"].as_array() {
        for x in rows {
            outln!(
                "{:<12} {:>12.0} {:>14.0} {:>10.1} {:>6}",
                format!("{} subs", x["subscribers"]),
                x["packets_per_s"].as_f64().unwrap_or(f64::NAN),
                x["deliveries_per_s"].as_f64().unwrap_or(f64::NAN),
                x["mb_per_s"].as_f64().unwrap_or(f64::NAN),
                x["lost"].to_string()
            );
        }
    }
}
