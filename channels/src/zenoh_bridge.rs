//! The bridge between hosts: one per host, relaying a run's packet services between this
//! host's iceoryx2 domain and Zenoh (feature `zenoh`).
//!
//! * **Out**: for every local agent that has a child on another host, the bridge
//!   subscribes to its packet service like any receiver and puts each packet's valid bytes
//!   ([`crate::wire`]) on the key `phalanx/<run-key>/agent/<id>`.
//! * **In**: the bridge subscribes to `phalanx/<run-key>/agent/*` from remote sessions
//!   only, keeps the ids of remote agents that local agents listen to, decodes, validates
//!   with [`RelayCheck`] (the inbox's checks) and re-publishes with a [`RelayPublisher`]
//!   in this host's domain. Packets of other keys, other ids or failing validation are
//!   counted and dropped.
//!
//! A bridge carries one body type `B`, the model's, as opaque bytes. A packet of another
//! layout or body size (a host running another model or build) is refused, counted as
//! `wrong_layout`, and its error names both layouts ([`Bridge::last_error`]).
//!
//! Agents do not link Zenoh and do not know a bridge exists. The session is a Zenoh peer
//! on explicit endpoints (listen, connect), multicast and gossip scouting off, optionally
//! over TLS or mutual TLS. Zenoh reconnects configured `connect` endpoints by itself
//! after a link failure.
//!
//! Packets go out with congestion control `Drop` (a stalled link drops instead of
//! blocking the bridge), priority `RealTime` and `express` (no batching).

use std::path::PathBuf;
use std::time::Duration;

use agents::agent::Body;
use iceoryx2::prelude::*;
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Locality, Sample};

use crate::clock::Clock;
use crate::error::ChannelError;
use crate::packet::{Packet, RejectReason};
use crate::relay::{RelayCheck, RelayPublisher};
use crate::service::{PacketService, PacketSubscriber, packet_service};
use crate::wire;

/// Most samples moved per agent and direction in one [`Bridge::pump`].
const MAX_PER_PUMP: usize = 64;

/// What can fail when a bridge starts.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    BadRunKey(#[from] crate::run_key::BadRunKey),
    #[error(
        "endpoint {endpoint:?} is not usable: {why} (write `tcp/<address>:<port>` or `tls/<address>:<port>`)"
    )]
    BadEndpoint { endpoint: String, why: &'static str },
    #[error("TLS {role} file {path}: {source}")]
    TlsFile {
        role: &'static str,
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    TlsSetup(String),
    #[error("Zenoh could not {what}: {detail}")]
    Zenoh { what: &'static str, detail: String },
    #[error(transparent)]
    Channel(#[from] ChannelError),
}

fn zenoh_err(what: &'static str) -> impl FnOnce(zenoh::Error) -> BridgeError {
    move |e| BridgeError::Zenoh {
        what,
        detail: e.to_string(),
    }
}

/// TLS of a host's links: `root_ca` verifies the other side; `cert` and `key` are this
/// side's identity (needed to listen on `tls/...`, and to connect when `mutual`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TlsFiles {
    pub root_ca: PathBuf,
    pub cert: Option<PathBuf>,
    pub key: Option<PathBuf>,
    /// Mutual TLS: listeners demand a client certificate signed by `root_ca`.
    pub mutual: bool,
}

/// Where a host's bridge listens and whom it connects to.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Endpoints {
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub tls: Option<TlsFiles>,
}

/// A JSON string literal of `s`, for Zenoh's JSON5 configuration.
fn json_str(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn json_list(items: &[String]) -> String {
    let inner: Vec<String> = items.iter().map(|s| json_str(s)).collect();
    format!("[{}]", inner.join(","))
}

fn check_endpoint(endpoint: &str, tls: bool) -> Result<(), BridgeError> {
    let bad = |why| {
        Err(BridgeError::BadEndpoint {
            endpoint: endpoint.to_string(),
            why,
        })
    };
    let Some((proto, addr)) = endpoint.split_once('/') else {
        return bad("it has no protocol");
    };
    match proto {
        "tcp" => {}
        "tls" if tls => {}
        "tls" => return bad("`tls/` needs a `tls` table for this host"),
        _ => return bad("only tcp and tls are built in"),
    }
    if !addr
        .rsplit_once(':')
        .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok())
    {
        return bad("it has no `address:port`");
    }
    Ok(())
}

fn readable(role: &'static str, path: &std::path::Path) -> Result<String, BridgeError> {
    std::fs::File::open(path).map_err(|source| BridgeError::TlsFile {
        role,
        path: path.display().to_string(),
        source,
    })?;
    Ok(path.display().to_string())
}

/// The Zenoh configuration of a bridge: a peer on exactly these endpoints, no scouting.
pub fn zenoh_config(endpoints: &Endpoints) -> Result<zenoh::Config, BridgeError> {
    let tls = endpoints.tls.as_ref();
    for e in endpoints.listen.iter().chain(&endpoints.connect) {
        check_endpoint(e, tls.is_some())?;
    }
    let mut c = zenoh::Config::default();
    let mut set = |key: &str, value: String| {
        c.insert_json5(key, &value).map_err(|e| BridgeError::Zenoh {
            what: "accept the configuration",
            detail: format!("{key} = {value}: {e}"),
        })
    };
    set("mode", json_str("peer"))?;
    set("listen/endpoints", json_list(&endpoints.listen))?;
    set("connect/endpoints", json_list(&endpoints.connect))?;
    set("scouting/multicast/enabled", "false".into())?;
    set("scouting/gossip/enabled", "false".into())?;
    // The bridge prints what matters; Zenoh's own admin space is not needed.
    set("adminspace/enabled", "false".into())?;
    if let Some(t) = tls {
        set(
            "transport/link/tls/root_ca_certificate",
            json_str(&readable("root_ca", &t.root_ca)?),
        )?;
        let listens_tls = endpoints.listen.iter().any(|e| e.starts_with("tls/"));
        let identity = match (&t.cert, &t.key) {
            (Some(cert), Some(key)) => Some((readable("cert", cert)?, readable("key", key)?)),
            (None, None) => None,
            _ => {
                return Err(BridgeError::TlsSetup(
                    "TLS needs both `cert` and `key`, or neither".into(),
                ));
            }
        };
        if (listens_tls || t.mutual) && identity.is_none() {
            return Err(BridgeError::TlsSetup(
                "listening on tls/ or mutual TLS needs this host's `cert` and `key`".into(),
            ));
        }
        if let Some((cert, key)) = identity {
            set("transport/link/tls/listen_certificate", json_str(&cert))?;
            set("transport/link/tls/listen_private_key", json_str(&key))?;
            if t.mutual {
                set("transport/link/tls/connect_certificate", json_str(&cert))?;
                set("transport/link/tls/connect_private_key", json_str(&key))?;
            }
        }
        set("transport/link/tls/enable_mtls", t.mutual.to_string())?;
    }
    Ok(c)
}

/// The key on which agent `agent`'s packets travel between hosts.
pub fn agent_key(run_key: &str, agent: u32) -> String {
    format!("phalanx/{run_key}/agent/{agent}")
}

/// The agent id in `key`, if it is one of this run's packet keys.
fn agent_of(key: &str, prefix: &str) -> Option<u32> {
    key.strip_prefix(prefix)?.parse().ok()
}

/// What one host's bridge relays.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BridgePlan {
    /// Shared by every host of the run (the launchers' iceoryx2 run ids differ).
    pub run_key: String,
    pub n_agents: u32,
    /// Local agents whose packets go out (they have a child on another host).
    pub export: Vec<u32>,
    /// Remote agents whose packets come in (a local agent listens to them).
    pub import: Vec<u32>,
    /// How far a stamp may lie ahead of this host's clock (clock sync error between hosts
    /// plus transit); as an agent's inbox uses.
    pub future_tolerance_ns: i64,
}

/// What a bridge moved and dropped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BridgeCounters {
    /// Local packets put on Zenoh.
    pub exported: u64,
    /// Remote packets relayed into this host's domain.
    pub imported: u64,
    /// Remote packets that failed validation, per [`RejectReason`] (a body of another
    /// layout or size counts as `wrong_layout`).
    pub rejected: [u64; RejectReason::COUNT],
    /// Bytes on a run key that are not a packet (framing).
    pub malformed: u64,
    /// Samples on a run key for an agent this host does not import.
    pub ignored: u64,
    /// Zenoh puts or iceoryx2 sends that failed.
    pub errors: u64,
}

impl BridgeCounters {
    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().sum()
    }
}

struct Export<B: Body> {
    agent: u32,
    subscriber: PacketSubscriber<B>,
    publisher: Publisher<'static>,
    _service: PacketService<B>,
}

struct Import<B: Body> {
    agent: u32,
    relay: RelayPublisher<B>,
    check: RelayCheck,
}

/// One host's bridge, for packets with body `B`.
pub struct Bridge<B: Body> {
    session: zenoh::Session,
    exports: Vec<Export<B>>,
    imports: Vec<Import<B>>,
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    prefix: String,
    clock: Clock,
    bytes: Vec<u8>,
    scratch: Box<Packet<B>>,
    counters: BridgeCounters,
    last_error: Option<String>,
}

impl<B: Body> Bridge<B> {
    /// Opens the Zenoh session and every port. `node` is a node of this host's domain;
    /// `clock` is the run's time base on this host (t0 from the shared clock).
    pub fn open(
        node: &Node<ipc::Service>,
        plan: &BridgePlan,
        endpoints: &Endpoints,
        clock: Clock,
    ) -> Result<Bridge<B>, BridgeError> {
        crate::run_key::check(&plan.run_key)?;
        let config = zenoh_config(endpoints)?;
        let session = zenoh::open(config)
            .wait()
            .map_err(zenoh_err("open a session"))?;
        let mut exports = Vec::with_capacity(plan.export.len());
        for &agent in &plan.export {
            let service = packet_service(node, agent, plan.n_agents)?;
            let subscriber = service.subscriber()?;
            let publisher = session
                .declare_publisher(agent_key(&plan.run_key, agent))
                .congestion_control(CongestionControl::Drop)
                .priority(Priority::RealTime)
                .express(true)
                .wait()
                .map_err(zenoh_err("declare a publisher"))?;
            exports.push(Export {
                agent,
                subscriber,
                publisher,
                _service: service,
            });
        }
        let mut imports = Vec::with_capacity(plan.import.len());
        for &agent in &plan.import {
            imports.push(Import {
                agent,
                relay: RelayPublisher::create(node, agent, plan.n_agents)?,
                check: RelayCheck::new(agent, plan.n_agents, plan.future_tolerance_ns),
            });
        }
        let prefix = format!("phalanx/{}/agent/", plan.run_key);
        let subscriber = session
            .declare_subscriber(format!("{prefix}*"))
            .allowed_origin(Locality::Remote)
            .wait()
            .map_err(zenoh_err("declare a subscriber"))?;
        Ok(Bridge {
            session,
            exports,
            imports,
            subscriber,
            prefix,
            clock,
            bytes: Vec::with_capacity(wire::wire_max_bytes::<B>()),
            scratch: Box::new(Packet::zeroed()),
            counters: BridgeCounters::default(),
            last_error: None,
        })
    }

    /// Local agents whose packets go out.
    pub fn exports(&self) -> impl Iterator<Item = u32> + '_ {
        self.exports.iter().map(|e| e.agent)
    }

    /// Remote agents whose packets come in.
    pub fn imports(&self) -> impl Iterator<Item = u32> + '_ {
        self.imports.iter().map(|i| i.agent)
    }

    /// Remote bridges this session is connected to now.
    pub fn peers(&self) -> usize {
        self.session.info().peers_zid().wait().count()
    }

    pub fn counters(&self) -> BridgeCounters {
        self.counters
    }

    /// The last failure to put or relay a packet, or the last remote packet refused for
    /// carrying another body, said in full.
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    fn fail(&mut self, e: impl std::fmt::Display) {
        self.counters.errors += 1;
        self.last_error = Some(e.to_string());
    }

    /// Moves what waits on both sides: local packets out, remote packets in. Returns how
    /// many packets moved.
    pub fn pump(&mut self) -> usize {
        let mut moved = 0;
        for i in 0..self.exports.len() {
            for _ in 0..MAX_PER_PUMP {
                let e = &self.exports[i];
                match e.subscriber.receive() {
                    Ok(Some(sample)) => {
                        wire::encode(sample.payload(), &mut self.bytes);
                        drop(sample);
                        match e.publisher.put(self.bytes.as_slice()).wait() {
                            Ok(()) => {
                                self.counters.exported += 1;
                                moved += 1;
                            }
                            Err(err) => self.fail(format!("put agent {}: {err}", e.agent)),
                        }
                    }
                    Ok(None) => break,
                    Err(err) => {
                        self.fail(format!("receive agent {}: {err:?}", e.agent));
                        break;
                    }
                }
            }
        }
        let imports_max = MAX_PER_PUMP * self.imports.len().max(1);
        for _ in 0..imports_max {
            match self.subscriber.try_recv() {
                Ok(Some(sample)) => moved += usize::from(self.import(&sample)),
                Ok(None) => break,
                Err(err) => {
                    self.fail(format!("receive from Zenoh: {err}"));
                    break;
                }
            }
        }
        moved
    }

    /// Waits up to `timeout` for a remote packet, then pumps both directions.
    pub fn pump_wait(&mut self, timeout: Duration) -> usize {
        match self.subscriber.recv_timeout(timeout) {
            Ok(Some(sample)) => usize::from(self.import(&sample)) + self.pump(),
            Ok(None) => self.pump(),
            Err(err) => {
                self.fail(format!("receive from Zenoh: {err}"));
                std::thread::sleep(timeout);
                self.pump()
            }
        }
    }

    /// Decodes, validates and relays one remote sample; true if it was relayed.
    fn import(&mut self, sample: &Sample) -> bool {
        let Some(agent) = agent_of(sample.key_expr().as_str(), &self.prefix) else {
            self.counters.ignored += 1;
            return false;
        };
        let Some(at) = self.imports.iter().position(|i| i.agent == agent) else {
            self.counters.ignored += 1;
            return false;
        };
        let payload = sample.payload().to_bytes();
        match wire::decode(&payload, &mut self.scratch) {
            Ok(()) => {}
            Err(
                e @ (wire::WireError::WrongLayout { .. } | wire::WireError::WrongBodySize { .. }),
            ) => {
                self.counters.rejected[RejectReason::WrongLayout as usize] += 1;
                self.last_error = Some(format!("agent {agent} from another host: {e}"));
                return false;
            }
            Err(_) => {
                self.counters.malformed += 1;
                return false;
            }
        }
        let now_ns = self.clock.now_ns();
        let imp = &mut self.imports[at];
        if let Err(why) = imp.check.check(&self.scratch, now_ns) {
            self.counters.rejected[why.reason() as usize] += 1;
            return false;
        }
        match imp.relay.relay(&self.scratch) {
            Ok(_) => {
                self.counters.imported += 1;
                true
            }
            Err(e) => {
                self.fail(e);
                false
            }
        }
    }
}

impl<B: Body> Drop for Bridge<B> {
    fn drop(&mut self) {
        let _ = self.session.close().wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::{Domain, DomainGuard};
    use crate::packet::testing::PairBody;
    use crate::{AgentPublisher, Stamp};
    use agents::packet::{Mode, PacketMeta, UnicycleBody};

    fn free_port() -> u16 {
        std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map(|a| a.port())
            .expect("a free loopback port")
    }

    #[test]
    fn endpoints_are_checked_before_zenoh_sees_them() {
        let e = |listen: &str| Endpoints {
            listen: vec![listen.into()],
            ..Endpoints::default()
        };
        assert!(zenoh_config(&e("tcp/10.99.0.1:7447")).is_ok());
        let msg = zenoh_config(&e("udp/10.99.0.1:7447"))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("udp/10.99.0.1:7447") && msg.contains("tcp/"),
            "{msg}"
        );
        assert!(zenoh_config(&e("tls/10.99.0.1:7447")).is_err());
        assert!(zenoh_config(&e("tcp/10.99.0.1")).is_err());
        let missing = Endpoints {
            tls: Some(TlsFiles {
                root_ca: "/nonexistent/ca.pem".into(),
                cert: None,
                key: None,
                mutual: false,
            }),
            ..e("tcp/127.0.0.1:7447")
        };
        let msg = zenoh_config(&missing).unwrap_err().to_string();
        assert!(msg.contains("/nonexistent/ca.pem"), "{msg}");
        assert_eq!(agent_of("phalanx/k/agent/3", "phalanx/k/agent/"), Some(3));
        assert_eq!(agent_of("phalanx/other/agent/3", "phalanx/k/agent/"), None);
    }

    /// Two domains `<tag>a` and `<tag>b` in one process for two hosts, a node in each, and
    /// the clock of both; the domains go last, after whatever the test made in them.
    fn two_hosts(
        tag: &str,
    ) -> (
        [DomainGuard; 2],
        Node<ipc::Service>,
        Node<ipc::Service>,
        Clock,
    ) {
        let a = DomainGuard(Domain::unique(&format!("{tag}a")).unwrap());
        let b = DomainGuard(Domain::unique(&format!("{tag}b")).unwrap());
        let node_a = a.node(&format!("bridge_a_{tag}")).unwrap();
        let node_b = b.node(&format!("bridge_b_{tag}")).unwrap();
        ([a, b], node_a, node_b, Clock::starting_now())
    }

    /// Two domains in one process stand in for two hosts: A's bridge (body `A`) exports
    /// agent 0 over loopback TCP, B's bridge (body `Bb`) imports it; returns once they met.
    fn bridge_pair<A: Body, Bb: Body>(
        node_a: &Node<ipc::Service>,
        node_b: &Node<ipc::Service>,
        clock: Clock,
    ) -> (Bridge<A>, Bridge<Bb>) {
        let port = free_port();
        let key = format!("test-{}-{port}", std::process::id());
        let plan = |export: Vec<u32>, import: Vec<u32>| BridgePlan {
            run_key: key.clone(),
            n_agents: 2,
            export,
            import,
            future_tolerance_ns: 2_000_000,
        };
        let listen = Endpoints {
            listen: vec![format!("tcp/127.0.0.1:{port}")],
            ..Endpoints::default()
        };
        let connect = Endpoints {
            connect: vec![format!("tcp/127.0.0.1:{port}")],
            ..Endpoints::default()
        };
        let a = Bridge::<A>::open(node_a, &plan(vec![0], vec![]), &listen, clock).unwrap();
        let b = Bridge::<Bb>::open(node_b, &plan(vec![], vec![0]), &connect, clock).unwrap();
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while b.peers() == 0 || a.peers() == 0 {
            assert!(
                std::time::Instant::now() < deadline,
                "the bridges never met"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        (a, b)
    }

    /// Publishes seed-001 packet `k` of agent 0: two entries, the first naming `k`.
    fn publish(publisher: &mut AgentPublisher<UnicycleBody>, clock: Clock, k: u64) {
        let stamp = Stamp {
            sample_index: k,
            sample_ns: clock.now_ns(),
            send_ns: None,
        };
        publisher
            .publish(&stamp, |b| {
                let fill = |s: agents::packet::PacketSlots<'_>| {
                    s.states[0] = [k as f64, 2.0, 3.0];
                    s.states[1] = [0.5, 0.25, -1.0];
                    PacketMeta {
                        len: 2,
                        ..PacketMeta::default()
                    }
                };
                b.fill(Mode::Active, fill).map(drop)
            })
            .unwrap();
    }

    /// Agent 0 publishes in A, the bridges carry its packets, and B's subscriber sees them
    /// intact.
    #[test]
    fn a_packet_crosses_two_bridges_intact_and_in_order() {
        let (_hosts, node_a, node_b, clock) = two_hosts("zb");
        let (mut bridge_a, mut bridge_b) =
            bridge_pair::<UnicycleBody, UnicycleBody>(&node_a, &node_b, clock);
        let receiver = packet_service::<UnicycleBody>(&node_b, 0, 2)
            .unwrap()
            .subscriber()
            .unwrap();
        let mut publisher = AgentPublisher::<UnicycleBody>::create(&node_a, 0, 2, clock).unwrap();
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        let mut got = Vec::new();
        let mut k = 0u64;
        while got.len() < 20 {
            assert!(
                std::time::Instant::now() < deadline,
                "only {} arrived",
                got.len()
            );
            publish(&mut publisher, clock, k);
            k += 1;
            for _ in 0..10 {
                bridge_a.pump();
                bridge_b.pump_wait(Duration::from_millis(1));
                while let Ok(Some(s)) = receiver.receive() {
                    got.push(*s.payload());
                }
            }
        }
        let seqs: Vec<u64> = got.iter().map(|p| p.header.seq).collect();
        assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
        for p in &got {
            let v = p.checked().unwrap().view();
            assert_eq!(v.agent, 0);
            assert_eq!(v.states.len(), 2);
            assert_eq!(v.states[0][0], p.header.sample_index as f64);
            assert_eq!(v.states[1], [0.5, 0.25, -1.0]);
        }
        let (ca, cb) = (bridge_a.counters(), bridge_b.counters());
        assert!(ca.exported >= 20 && cb.imported >= 20, "{ca:?} {cb:?}");
        assert_eq!(cb.rejected_total() + cb.malformed + cb.errors, 0, "{cb:?}");
    }

    /// A host running another model: its bridge refuses every packet, counts them as
    /// `wrong_layout`, relays none and names both layouts.
    #[test]
    fn a_bridge_of_another_body_refuses_the_packets_and_names_both_layouts() {
        let (_hosts, node_a, node_b, clock) = two_hosts("zl");
        let (mut bridge_a, mut bridge_b) =
            bridge_pair::<UnicycleBody, PairBody>(&node_a, &node_b, clock);
        let mut publisher = AgentPublisher::<UnicycleBody>::create(&node_a, 0, 2, clock).unwrap();
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        let mut k = 0;
        while bridge_b.counters().rejected[RejectReason::WrongLayout as usize] < 5 {
            assert!(std::time::Instant::now() < deadline, "nothing was refused");
            publish(&mut publisher, clock, k);
            k += 1;
            bridge_a.pump();
            bridge_b.pump_wait(Duration::from_millis(1));
        }
        let c = bridge_b.counters();
        assert_eq!(c.imported + c.malformed + c.errors, 0, "{c:?}");
        let e = bridge_b.last_error().unwrap();
        assert!(
            e.contains("`phalanx.unicycle.v1`") && e.contains("`test.pair.v1`"),
            "{e}"
        );
    }
}
