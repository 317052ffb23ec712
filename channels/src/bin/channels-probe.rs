//! Helper process for the channels tests: publishes packets into a run's domain,
//! well-formed or deliberately broken. Every loop is bounded in count and time. Its packets
//! carry seed 001's body, a real model's, as the tests do.

use std::time::{Duration, Instant};

use agents::agent::Body;
use agents::packet::{HORIZON_CAPACITY, UnicycleBody};
use channels::service::{Control, Services, control_service, packet_service};
use channels::{AgentPublisher, Clock, Domain, Packet, Stamp};
use clap::{Parser, ValueEnum};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

#[path = "../../tests/common/pattern.rs"]
mod pattern;
use pattern::fill_pattern;

/// Control service on which the test acknowledges packets in lock-step modes.
const ACK_SERVICE: &str = "phalanx/test/ack";
const WAIT_LIMIT: Duration = Duration::from_secs(60);
const RUN_LIMIT: Duration = Duration::from_secs(120);

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Role {
    /// Well-formed packets with real stamps, every `--period-us`.
    Publish,
    /// Well-formed packets with virtual stamps k T, one per acknowledgement.
    Lockstep,
    /// A fixed mix of good and bad packets, one per acknowledgement.
    Bad,
}

#[derive(Parser, Debug)]
struct Args {
    #[arg(long, value_enum)]
    role: Role,
    #[arg(long)]
    run_id: String,
    #[arg(long)]
    root: std::path::PathBuf,
    #[arg(long, default_value_t = 0)]
    agent: u32,
    #[arg(long, default_value_t = 2)]
    n_agents: u32,
    /// Packets to send (`publish` with 0: until killed or the run limit).
    #[arg(long, default_value_t = 100)]
    count: u64,
    /// Valid entries per packet.
    #[arg(long, default_value_t = 5)]
    len: usize,
    #[arg(long, default_value_t = 1000)]
    period_us: u64,
    /// Virtual sample period of `lockstep` and `bad`, ns.
    #[arg(long, default_value_t = 10_000_000)]
    t_ns: i64,
    /// The run's t0 (CLOCK_MONOTONIC ns).
    #[arg(long, default_value_t = 0)]
    t0: i64,
}

fn wait_for<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> anyhow::Result<T> {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return Ok(v);
        }
        anyhow::ensure!(start.elapsed() < WAIT_LIMIT, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_micros(100));
    }
}

struct Acks {
    sub: Subscriber<ipc::Service, Control, ()>,
    newest: Option<u64>,
    _service: Services<Control>,
}

impl Acks {
    fn new(node: &Node<ipc::Service>) -> anyhow::Result<Acks> {
        let service = control_service(node, ACK_SERVICE)?;
        let sub = service.subscriber()?;
        Ok(Acks {
            sub,
            newest: None,
            _service: service,
        })
    }

    /// Waits until the test acknowledged packet `k`.
    fn wait(&mut self, k: u64) -> anyhow::Result<()> {
        wait_for(&format!("the acknowledgement of packet {k}"), || {
            while let Ok(Some(s)) = self.sub.receive() {
                self.newest = Some(self.newest.map_or(s.value, |n| n.max(s.value)));
            }
            self.newest.filter(|&n| n >= k)
        })?;
        Ok(())
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let domain = Domain::with_root(&args.run_id, &args.root)?;
    let node = domain.node(&format!("probe{}", args.agent))?;
    let clock = Clock::from_t0(args.t0);
    match args.role {
        Role::Publish => publish(&node, &args, clock),
        Role::Lockstep => lockstep(&node, &args, clock),
        Role::Bad => bad(&node, &args),
    }
}

fn publish(node: &Node<ipc::Service>, args: &Args, clock: Clock) -> anyhow::Result<()> {
    let mut publisher =
        AgentPublisher::<UnicycleBody>::create(node, args.agent, args.n_agents, clock)?;
    wait_for("a subscriber", || {
        (publisher.service().subscribers() > 0).then_some(())
    })?;
    publisher.update_connections();
    let start = Instant::now();
    let mut k = 0;
    while (args.count == 0 || k < args.count) && start.elapsed() < RUN_LIMIT {
        let stamp = Stamp {
            sample_index: k,
            sample_ns: clock.now_ns(),
            send_ns: None,
        };
        publisher.publish(&stamp, |s| fill_pattern(args.agent, k, args.len, s))?;
        k += 1;
        std::thread::sleep(Duration::from_micros(args.period_us));
    }
    Ok(())
}

fn lockstep(node: &Node<ipc::Service>, args: &Args, clock: Clock) -> anyhow::Result<()> {
    let mut acks = Acks::new(node)?;
    let mut publisher =
        AgentPublisher::<UnicycleBody>::create(node, args.agent, args.n_agents, clock)?;
    publisher.set_notify(false);
    wait_for("a subscriber", || {
        (publisher.service().subscribers() > 0).then_some(())
    })?;
    publisher.update_connections();
    for k in 0..args.count {
        let t = k as i64 * args.t_ns;
        let stamp = Stamp {
            sample_index: k,
            sample_ns: t,
            send_ns: Some(t),
        };
        publisher.publish(&stamp, |s| fill_pattern(args.agent, k, args.len, s))?;
        acks.wait(k)?;
    }
    Ok(())
}

/// The packets of `bad`, in order; the test knows this list.
#[derive(Clone, Copy, Debug)]
enum Kind {
    Good,
    NaN,
    UnknownSender,
    WrongSender,
    AboveCapacity,
    Future,
    Replay,
    Infinite,
}

const BAD_SEQUENCE: [Kind; 10] = [
    Kind::Good,
    Kind::NaN,
    Kind::Good,
    Kind::UnknownSender,
    Kind::WrongSender,
    Kind::AboveCapacity,
    Kind::Future,
    Kind::Replay,
    Kind::Infinite,
    Kind::Good,
];

fn bad(node: &Node<ipc::Service>, args: &Args) -> anyhow::Result<()> {
    let mut acks = Acks::new(node)?;
    let service = packet_service::<UnicycleBody>(node, args.agent, args.n_agents)?;
    let publisher = service.publisher()?;
    wait_for("a subscriber", || (service.subscribers() > 0).then_some(()))?;
    let mut p = Packet::<UnicycleBody>::zeroed();
    let epoch = channels::monotonic_ns() as u64;
    let mut last_good_seq = 0;
    for (i, kind) in BAD_SEQUENCE.iter().enumerate() {
        let k = i as u64;
        let t = k as i64 * args.t_ns;
        fill_pattern(args.agent, k, args.len, &mut p.body)?;
        let h = &mut p.header;
        h.agent = args.agent;
        h.body_bytes = p.body.valid_bytes() as u32;
        h.seq = k;
        h.epoch = epoch;
        h.sample_index = k;
        h.sample_ns = t;
        h.send_ns = t;
        match kind {
            Kind::Good => last_good_seq = k,
            Kind::NaN => p.body.states[1][2] = f64::NAN,
            Kind::Infinite => p.body.inputs[0][0] = f64::NEG_INFINITY,
            Kind::UnknownSender => p.header.agent = args.n_agents + 7,
            Kind::WrongSender => p.header.agent = (args.agent + 1) % args.n_agents,
            Kind::AboveCapacity => p.body.len = HORIZON_CAPACITY as u32 + 1,
            Kind::Future => p.header.sample_ns = t + 100 * args.t_ns,
            Kind::Replay => p.header.seq = last_good_seq,
        }
        publisher.send_copy(p)?;
        acks.wait(k)?;
    }
    Ok(())
}
