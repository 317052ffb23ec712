//! The bridge over TLS and mutual TLS, end to end: two or more domains in one process stand
//! in for hosts, as in `zenoh_bridge::tests::a_packet_crosses_two_bridges_intact_and_in_order`,
//! and the bridges talk over `tls/127.0.0.1:<port>`. The certificates are made at test time
//! with the `openssl` command line in a fresh temp dir, removed on drop.
#![cfg(feature = "zenoh")]

mod common;

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use agents::packet::UnicycleBody;
use channels::service::PacketSubscriber;
use channels::zenoh_bridge::{Bridge, BridgePlan, Endpoints, TlsFiles};
use channels::{AgentPublisher, Clock, Domain, Packet, packet_service};
use common::{GENEROUS, TestDomain, check_pattern, fill_pattern, received, stamp};
use iceoryx2::prelude::*;

/// Entries per test packet.
const LEN: usize = 7;
/// Packets that must arrive for a link to count as working.
const WANTED: usize = 20;
/// How long a refused client is given to get a packet through anyway. A good link on a
/// loaded box meets in well under a second, so this is generous.
const REFUSED_FOR: Duration = Duration::from_secs(8);

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

/// A directory of throwaway certificates: CA `ca`, and leaves signed by it or by another CA.
struct Certs {
    dir: PathBuf,
}

/// The `openssl req` configuration of a certificate for `cn` with the `[v3]` extensions
/// `v3`.
fn cnf(cn: &str, v3: &str) -> String {
    format!("[req]\ndistinguished_name = dn\nprompt = no\n[dn]\nCN = {cn}\n[v3]\n{v3}")
}

const CA_V3: &str = "\
basicConstraints = critical,CA:TRUE
keyUsage = critical,keyCertSign,cRLSign
subjectKeyIdentifier = hash
";

/// rustls checks the name in `subjectAltName` only (never the CN), so the leaves carry
/// the loopback address the tests connect to.
const LEAF_V3: &str = "\
basicConstraints = critical,CA:FALSE
keyUsage = critical,digitalSignature
extendedKeyUsage = serverAuth,clientAuth
subjectAltName = IP:127.0.0.1,DNS:localhost
authorityKeyIdentifier = keyid
";

impl Certs {
    fn new() -> Certs {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let dir = std::env::temp_dir().join(format!(
            "phalanx-bridge-tls-{}-{}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir(&dir).expect("create the certificates' temp dir");
        let certs = Certs { dir };
        let (ca, leaf) = (
            cnf("phalanx test CA", CA_V3),
            cnf("phalanx test host", LEAF_V3),
        );
        std::fs::write(certs.dir.join("ca.cnf"), ca).unwrap();
        std::fs::write(certs.dir.join("leaf.cnf"), leaf).unwrap();
        certs
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// `openssl` with the arguments of `line` (names without spaces), in the directory.
    fn openssl(&self, line: &str) {
        let out = Command::new("openssl")
            .args(line.split_whitespace())
            .current_dir(&self.dir)
            .stdin(Stdio::null())
            .output()
            .unwrap_or_else(|e| {
                panic!("cannot run `openssl` ({e}): install the Debian package `openssl`")
            });
        assert!(
            out.status.success(),
            "openssl {line} failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }

    /// `openssl req` of a new P-256 key `key` (unencrypted) and `out`, a request or, with
    /// `-x509` among `extra`, a self-signed certificate.
    fn new_key(&self, key: &str, out: &str, extra: &str) {
        self.openssl(&format!(
            "req -new -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -keyout {key} -out {out} {extra}"
        ));
    }

    /// A self-signed CA `<name>.pem` with key `<name>.key`.
    fn ca(&self, name: &str) {
        let self_signed = "-x509 -days 2 -config ca.cnf -extensions v3";
        self.new_key(&format!("{name}.key"), &format!("{name}.pem"), self_signed);
    }

    /// A leaf `<name>.pem` with key `<name>.key`, signed by CA `ca`.
    fn leaf(&self, name: &str, ca: &str, serial: u32) {
        self.new_key(
            &format!("{name}.key"),
            &format!("{name}.csr"),
            "-config leaf.cnf",
        );
        self.openssl(&format!(
            "x509 -req -in {name}.csr -CA {ca}.pem -CAkey {ca}.key -set_serial {serial} -days 2 \
             -out {name}.pem -extfile leaf.cnf -extensions v3"
        ));
    }

    /// TLS files that trust CA `ca`, with identity `leaf` if given.
    fn tls(&self, ca: &str, leaf: Option<&str>, mutual: bool) -> TlsFiles {
        TlsFiles {
            root_ca: self.path(&format!("{ca}.pem")),
            cert: leaf.map(|l| self.path(&format!("{l}.pem"))),
            key: leaf.map(|l| self.path(&format!("{l}.key"))),
            mutual,
        }
    }
}

impl Drop for Certs {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn plan(key: &str, export: Vec<u32>, import: Vec<u32>) -> BridgePlan {
    BridgePlan {
        run_key: key.to_string(),
        n_agents: 2,
        export,
        import,
        future_tolerance_ns: 2_000_000,
    }
}

/// One host of a test: a fresh domain, its node and its bridge.
struct Host {
    bridge: Bridge<UnicycleBody>,
    node: Node<ipc::Service>,
    domain: TestDomain,
}

impl Host {
    /// The bridge of `plan` on node `bridge_tls_<name>` of a domain prefixed `prefix`.
    fn open(
        prefix: &str,
        name: &str,
        plan: BridgePlan,
        endpoints: Endpoints,
        clock: Clock,
    ) -> Host {
        let domain = TestDomain(Domain::unique(prefix).unwrap());
        let node = domain.node(&format!("bridge_tls_{name}")).unwrap();
        let bridge = Bridge::open(&node, &plan, &endpoints, clock)
            .unwrap_or_else(|e| panic!("the {name}'s bridge opens: {e:?}"));
        Host {
            bridge,
            node,
            domain,
        }
    }

    /// Closes `ports`, the bridge and the node, then checks that the domain leaves nothing
    /// behind.
    fn finish<P>(self, ports: P) {
        drop((ports, self.bridge, self.node));
        self.domain.finish();
    }
}

/// The host of agent 0: its publisher and a bridge that exports its packets.
struct Source {
    host: Host,
    publisher: AgentPublisher<UnicycleBody>,
    clock: Clock,
    k: u64,
}

impl Source {
    fn open(key: &str, endpoints: Endpoints, clock: Clock) -> Source {
        let host = Host::open(
            "zts",
            "source",
            plan(key, vec![0], vec![]),
            endpoints,
            clock,
        );
        let publisher = AgentPublisher::<UnicycleBody>::create(&host.node, 0, 2, clock).unwrap();
        Source {
            host,
            publisher,
            clock,
            k: 0,
        }
    }

    /// Publishes the next packet of agent 0 and pumps it out.
    fn publish(&mut self) {
        let k = self.k;
        self.publisher
            .publish(&stamp(k, self.clock.now_ns()), |s| {
                fill_pattern(0, k, LEN, s)
            })
            .unwrap();
        self.k += 1;
        self.host.bridge.pump();
    }

    /// Closes the bridge and the ports, then checks that the domain leaves nothing behind.
    fn finish(self) {
        self.host.finish(self.publisher);
    }
}

/// A host with a listener of agent 0 and a bridge that imports its packets.
struct Sink {
    host: Host,
    receiver: PacketSubscriber<UnicycleBody>,
    got: Vec<Packet<UnicycleBody>>,
}

impl Sink {
    fn open(key: &str, endpoints: Endpoints, clock: Clock) -> Sink {
        let host = Host::open("ztk", "sink", plan(key, vec![], vec![0]), endpoints, clock);
        let receiver = packet_service::<UnicycleBody>(&host.node, 0, 2)
            .unwrap()
            .subscriber()
            .unwrap();
        Sink {
            host,
            receiver,
            got: Vec::new(),
        }
    }

    fn pump(&mut self) {
        self.host.bridge.pump_wait(Duration::from_millis(1));
        while let Ok(Some(s)) = self.receiver.receive() {
            self.got.push(*s.payload());
        }
    }

    /// What arrived is agent 0's test pattern, in order, and the bridge dropped nothing.
    fn assert_intact(&self) {
        let seqs: Vec<u64> = self.got.iter().map(|p| p.header.seq).collect();
        assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
        for p in &self.got {
            check_pattern(0, LEN, &received(p));
        }
        let c = self.host.bridge.counters();
        assert!(c.imported as usize >= self.got.len(), "{c:?}");
        assert_eq!(c.rejected_total() + c.malformed + c.errors, 0, "{c:?}");
    }

    /// Closes the bridge and the ports, then checks that the domain leaves nothing behind.
    fn finish(self) {
        self.host.finish(self.receiver);
    }
}

fn listen(port: u16, tls: TlsFiles) -> Endpoints {
    Endpoints {
        listen: vec![format!("tls/127.0.0.1:{port}")],
        connect: vec![],
        tls: Some(tls),
    }
}

fn connect(port: u16, tls: TlsFiles) -> Endpoints {
    Endpoints {
        listen: vec![],
        connect: vec![format!("tls/127.0.0.1:{port}")],
        tls: Some(tls),
    }
}

/// Publishes and pumps until every sink in `good` has `WANTED` packets; `also` are pumped
/// alongside. Panics after `GENEROUS`.
fn flow_until_received(source: &mut Source, good: &mut [&mut Sink], also: &mut [&mut Sink]) {
    let deadline = Instant::now() + GENEROUS;
    while good.iter().any(|s| s.got.len() < WANTED) {
        let got: Vec<usize> = good.iter().map(|s| s.got.len()).collect();
        assert!(
            Instant::now() < deadline,
            "only {got:?} of {WANTED} packets arrived; source {:?}, peers {}",
            source.host.bridge.counters(),
            source.host.bridge.peers()
        );
        source.publish();
        for _ in 0..10 {
            source.host.bridge.pump();
            good.iter_mut().for_each(|s| s.pump());
            also.iter_mut().for_each(|s| s.pump());
        }
    }
}

fn run_key(port: u16) -> String {
    format!("tls-{}-{port}", std::process::id())
}

/// Agent 0's packets cross from a listening bridge to a connecting one over TLS;
/// `mutual`: both show a certificate of the CA, otherwise only the listener does.
fn packets_cross_two_bridges(mutual: bool) {
    let certs = Certs::new();
    certs.ca("ca");
    certs.leaf("a", "ca", 1);
    certs.leaf("b", "ca", 2);
    let clock = Clock::starting_now();
    let port = free_port();
    let key = run_key(port);
    let mut a = Source::open(
        &key,
        listen(port, certs.tls("ca", Some("a"), mutual)),
        clock,
    );
    let b_tls = certs.tls("ca", mutual.then_some("b"), mutual);
    let mut b = Sink::open(&key, connect(port, b_tls), clock);
    flow_until_received(&mut a, &mut [&mut b], &mut []);
    b.assert_intact();
    assert!(a.host.bridge.counters().exported >= WANTED as u64);
    b.finish();
    a.finish();
}

#[test]
fn packets_cross_two_bridges_over_tls_intact_and_in_order() {
    packets_cross_two_bridges(false);
}

#[test]
fn packets_cross_two_bridges_over_mutual_tls_intact_and_in_order() {
    packets_cross_two_bridges(true);
}

/// A mutual-TLS listener refuses a client whose certificate another CA signed, and a
/// client without a certificate, while a client with a good certificate gets packets.
#[test]
fn a_mutual_tls_listener_refuses_clients_without_a_certificate_of_its_ca() {
    let certs = Certs::new();
    certs.ca("ca");
    certs.ca("rogue_ca");
    certs.leaf("a", "ca", 1);
    certs.leaf("good", "ca", 2);
    certs.leaf("rogue", "rogue_ca", 3);
    let clock = Clock::starting_now();
    let port = free_port();
    let key = run_key(port);
    let mut a = Source::open(&key, listen(port, certs.tls("ca", Some("a"), true)), clock);
    // Trusts the listener, but shows a certificate of another CA.
    let mut rogue = Sink::open(
        &key,
        connect(port, certs.tls("ca", Some("rogue"), true)),
        clock,
    );
    // Trusts the listener, but shows no certificate.
    let mut anonymous = Sink::open(&key, connect(port, certs.tls("ca", None, false)), clock);
    let until = Instant::now() + REFUSED_FOR;
    while Instant::now() < until {
        a.publish();
        for _ in 0..10 {
            a.host.bridge.pump();
            rogue.pump();
            anonymous.pump();
        }
    }
    for (name, s) in [("rogue", &rogue), ("anonymous", &anonymous)] {
        assert_eq!(s.host.bridge.peers(), 0, "the {name} client was let in");
        assert!(
            s.got.is_empty(),
            "the {name} client got {} packets",
            s.got.len()
        );
    }
    assert_eq!(a.host.bridge.peers(), 0, "the listener let a client in");
    // The listener works: a client with a certificate of its CA gets packets, the
    // refused ones still none.
    let mut good = Sink::open(
        &key,
        connect(port, certs.tls("ca", Some("good"), true)),
        clock,
    );
    flow_until_received(&mut a, &mut [&mut good], &mut [&mut rogue, &mut anonymous]);
    good.assert_intact();
    assert!(rogue.got.is_empty() && anonymous.got.is_empty());
    assert_eq!(
        a.host.bridge.peers(),
        1,
        "only the good client is connected"
    );
    for s in [good, rogue, anonymous] {
        s.finish();
    }
    a.finish();
}
