//! `phalanx bench hosts`: one-way latency of a prediction packet from an agent's publisher
//! on host a, through both bridges (iceoryx2 -> Zenoh -> iceoryx2), to a subscriber on
//! host b, next to the same-host iceoryx2 path read with the same polling.
//!
//! Two iceoryx2 domains stand in for the two hosts; the bridges are real `phalanx bridge`
//! processes. With `--netns` each bridge runs in its own network namespace joined by a
//! veth pair (10.99.0.1 and 10.99.0.2, made and deleted by the bench; needs root and
//! iproute2), otherwise over loopback TCP. Shared memory is common to the namespaces of one
//! machine, so the bench process publishes into domain a and reads domain b directly.
//!
//! The packet is a registered model's (`--model`, the binary's first by default: seed
//! 001's), filled by the model ([`Executable::bench_body`], one entry for a model with
//! horizon entries); the bridges read the model's scenario of 3 agents
//! ([`Executable::scale_scenario`]) with agent 0 on host a and agents 1 and 2 on host b.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use agents::agent::Model;
use anyhow::Context;
use channels::{AgentPublisher, Clock, Domain, DomainGuard, Stamp, packet_service};

use crate::exit::BadInput;
use crate::registry::Executable;
use crate::scenario_file::ScenarioText;

/// Cross-host one-way latency through the bridges, next to the same-host path.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The registered model whose packet is timed [default: the binary's first model].
    #[arg(long)]
    pub model: Option<String>,
    /// Packets to time (after the bridges are connected).
    #[arg(long, default_value_t = 2000)]
    pub packets: u32,
    /// Publish rate, Hz.
    #[arg(long, default_value_t = 200)]
    pub rate_hz: u32,
    /// The bridges' polling interval of local packets, µs.
    #[arg(long, default_value_t = 200)]
    pub poll_us: u64,
    /// Put each bridge in its own network namespace, joined by a veth pair.
    #[arg(long)]
    pub netns: bool,
    /// Print the numbers as JSON.
    #[arg(long)]
    pub json: bool,
    /// Keep the table's figures and both paths' latencies (each in blocks of a tenth of
    /// the packets) in DIR, as `summary.json` and `histograms.hlog`, for `phalanx compare`
    /// (with --save-baseline or --baseline and no --out: out/bench-hosts).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub baselines: crate::cmd::compare::BaselineArgs,
}

/// The namespaces of `--netns`; deleted on drop.
struct Netns(Vec<String>);

impl Netns {
    fn create() -> anyhow::Result<Netns> {
        let id = std::process::id() % 100_000;
        let guard = Netns(vec![format!("phx_ba{id}"), format!("phx_bb{id}")]);
        let (va, vb) = (format!("pba{id}"), format!("pbb{id}"));
        let ip = |args: &[&str]| -> anyhow::Result<()> {
            let o = Command::new("ip")
                .args(args)
                .output()
                .context("running `ip` (package iproute2) for --netns: apt-get install iproute2")?;
            anyhow::ensure!(
                o.status.success(),
                "`ip {}` failed: {} (--netns needs root)",
                args.join(" "),
                String::from_utf8_lossy(&o.stderr).trim()
            );
            Ok(())
        };
        let (a, b) = (&guard.0[0], &guard.0[1]);
        ip(&["netns", "add", a])?;
        ip(&["netns", "add", b])?;
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])?;
        ip(&["link", "set", &va, "netns", a])?;
        ip(&["link", "set", &vb, "netns", b])?;
        for (ns, dev, addr) in [(a, &va, "10.99.0.1/24"), (b, &vb, "10.99.0.2/24")] {
            ip(&["-n", ns, "addr", "add", addr, "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(guard)
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        for ns in &self.0 {
            let _ = Command::new("ip").args(["netns", "del", ns]).output();
        }
    }
}

/// Stops the bridges on drop.
struct Bridges(Vec<Child>);

impl Drop for Bridges {
    fn drop(&mut self) {
        for c in &mut self.0 {
            // SAFETY: our own child, not reaped yet.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        }
        for c in &mut self.0 {
            let _ = c.wait();
        }
    }
}

#[derive(Debug, serde::Serialize)]
struct PathStats {
    /// The model whose packet crossed.
    model: &'static str,
    path: &'static str,
    received: u64,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
}

fn stats(model: &'static str, path: &'static str, h: &hdrhistogram::Histogram<u64>) -> PathStats {
    let us = |ns: u64| ns as f64 / 1e3;
    PathStats {
        model,
        path,
        received: h.len(),
        p50_us: us(h.value_at_quantile(0.5)),
        p99_us: us(h.value_at_quantile(0.99)),
        max_us: us(h.max()),
    }
}

/// `bench hosts` with model `M`'s packet (a registry entry's `bench_hosts`).
pub fn run_model<M: Executable>(args: Args) -> anyhow::Result<()> {
    let netns = if args.netns {
        Some(Netns::create()?)
    } else {
        None
    };
    let (addr, port) = if netns.is_some() {
        ("10.99.0.1".to_string(), 7447)
    } else {
        let l = std::net::TcpListener::bind("127.0.0.1:0")?;
        ("127.0.0.1".to_string(), l.local_addr()?.port())
    };
    let dir = std::env::temp_dir().join(format!("phalanx-bench-hosts-{}", std::process::id()));
    let scenario = write_scenario::<M>(&dir, (&addr, port), args.rate_hz).inspect_err(|_| {
        let _ = std::fs::remove_dir_all(&dir);
    })?;
    let a = DomainGuard(Domain::unique("bha")?);
    let b = DomainGuard(Domain::unique("bhb")?);
    let clock = Clock::starting_now();
    let bridge = BridgeLaunch {
        exe: std::env::current_exe()?,
        scenario,
        key: format!("bench-{}", std::process::id()),
        clock,
        poll_us: args.poll_us,
    };
    let ns = |i: usize| netns.as_ref().map(|n| &n.0[i]);
    let bridges = Bridges(vec![
        bridge.spawn("a", &a, ns(0))?,
        bridge.spawn("b", &b, ns(1))?,
    ]);
    let timed = time_packets::<M>(&args, &a, &b, clock);
    drop(bridges);
    drop(netns);
    let _ = std::fs::remove_dir_all(&dir);
    report::<M>(&args, &timed?)
}

impl Args {
    /// Where the bench keeps its figures, if anywhere ([`Args::out`]).
    pub fn kept_dir(&self) -> Option<PathBuf> {
        let b = &self.baselines;
        let wanted = b.baseline.is_some() || b.save_baseline.is_some();
        (self.out.clone()).or_else(|| wanted.then(|| PathBuf::from("out/bench-hosts")))
    }
}

/// Refuses flags outside what the bench can time.
pub(crate) fn check(args: &Args) -> anyhow::Result<()> {
    super::require(args.packets > 0, || {
        format!("--packets {}: give at least 1 packet to time", args.packets)
    })?;
    super::require((1..=10_000).contains(&args.rate_hz), || {
        format!("--rate-hz {}: use 1 to 10000 Hz", args.rate_hz)
    })?;
    super::require(args.poll_us > 0, || {
        format!("--poll-us {}: use at least 1 us", args.poll_us)
    })
}

/// Writes the scenario the bridges read ([`hosts_scenario`]) into `dir`.
fn write_scenario<M: Executable>(
    dir: &std::path::Path,
    (addr, port): (&str, u16),
    rate_hz: u32,
) -> anyhow::Result<PathBuf> {
    let text = hosts_scenario::<M>(addr, port, rate_hz)?;
    std::fs::create_dir_all(dir)?;
    let scenario: PathBuf = dir.join("hosts.toml");
    std::fs::write(&scenario, text)?;
    Ok(scenario)
}

/// Model `M`'s scenario of 3 agents at `rate_hz` ([`Executable::scale_scenario`]; seed
/// 001: a star) on two hosts: agent 0 on host a (listening on `addr:port`), agents 1
/// and 2 on host b. Exit 2 when the model gives no such scenario, or when no agent on
/// host b reads agent 0 in it (no packet would cross the bridges).
fn hosts_scenario<M: Executable>(addr: &str, port: u16, rate_hz: u32) -> anyhow::Result<String> {
    let refuse = |why: String| {
        anyhow::Error::new(BadInput(format!("bench hosts --model {}: {why}", M::NAME)))
    };
    let base = M::scale_scenario(3, f64::from(rate_hz), 1.0).map_err(|e| {
        refuse(format!(
            "the bench runs the model's scenario of 3 agents, and it has none: {e}"
        ))
    })?;
    let mut doc: toml::Table = toml::from_str(&base)
        .map_err(|e| refuse(format!("the model's scenario of 3 agents: {e}")))?;
    let hosts: toml::Table = toml::from_str(&format!(
        "agents = [\"a\", \"b\", \"b\"]\n[a]\nlisten = [\"tcp/{addr}:{port}\"]\n[b]\nconnect = [\"tcp/{addr}:{port}\"]\n"
    ))?;
    doc.insert("name".into(), "bench-hosts".into());
    doc.insert("hosts".into(), toml::Value::Table(hosts));
    let text = toml::to_string(&doc)?;
    let st = ScenarioText {
        name: format!("<bench hosts: the {} scenario of 3 agents>", M::NAME),
        text: text.clone(),
    };
    let plan = M::host_plan(&st).map_err(|e| {
        refuse(format!(
            "the model refuses its scenario of 3 agents with `[hosts]` added, so the bench cannot place its agents on two hosts: {e}"
        ))
    })?;
    let on = |i: usize, host: &str| plan.hosts.host_of(i) == Some(host);
    let across =
        on(0, "a") && (1..plan.parents.len()).any(|i| on(i, "b") && plan.parents[i].contains(&0));
    if !across {
        return Err(refuse(
            "in the model's scenario of 3 agents with `[hosts]` (agents = [\"a\", \"b\", \"b\"]) no agent on host b reads agent 0 on host a, so no packet would cross the bridges: the model's `Executable::host_plan` must place its agents by `[hosts]`".into(),
        ));
    }
    Ok(text)
}

/// How a bridge process of the bench is started.
struct BridgeLaunch {
    exe: PathBuf,
    scenario: PathBuf,
    key: String,
    clock: Clock,
    poll_us: u64,
}

impl BridgeLaunch {
    /// The bridge of `host` for `domain`, inside network namespace `ns` if given.
    fn spawn(&self, host: &str, domain: &Domain, ns: Option<&String>) -> anyhow::Result<Child> {
        let mut cmd = match ns {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns]).arg(&self.exe);
                c
            }
            None => Command::new(&self.exe),
        };
        cmd.arg("bridge")
            .arg("--scenario")
            .arg(&self.scenario)
            .args([
                "--host",
                host,
                "--run-id",
                domain.run_id(),
                "--run-key",
                &self.key,
            ])
            .args(["--t0-ns", &self.clock.t0_monotonic_ns().to_string()])
            .args(["--poll-us", &self.poll_us.to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        cmd.spawn().context("starting a bridge")
    }
}

/// What the bench timed: one-way latencies on each path, and the packets sent while timing.
struct Timed {
    same: super::kept::Latencies,
    cross: super::kept::Latencies,
    sent: u32,
}

/// Publishes `args.packets` packets on host a at `args.rate_hz` once the first one has
/// crossed the bridges, and times each on the same host and across.
fn time_packets<M: Executable>(
    args: &Args,
    a: &DomainGuard,
    b: &DomainGuard,
    clock: Clock,
) -> anyhow::Result<Timed> {
    let node_a = a.node("bench_pub")?;
    let node_b = b.node("bench_sub")?;
    let mut publisher = AgentPublisher::<M::Body>::create(&node_a, 0, 3, clock)?;
    publisher.set_notify(false);
    let local = packet_service::<M::Body>(&node_a, 0, 3)?.subscriber()?;
    let remote = packet_service::<M::Body>(&node_b, 0, 3)?.subscriber()?;
    let measured = u64::from(args.packets);
    let mut same = super::kept::Latencies::new(measured)?;
    let mut cross = super::kept::Latencies::new(measured)?;
    let period = Duration::from_secs_f64(1.0 / args.rate_hz.max(1) as f64);
    let give_up = Instant::now() + Duration::from_secs(60);
    let mut timing = false;
    let mut k = 0u64;
    let mut sent = 0u32;
    let mut next = Instant::now();
    let age = |send_ns: i64| (clock.now_ns() - send_ns).max(0) as u64;
    while sent < args.packets {
        anyhow::ensure!(
            Instant::now() < give_up,
            "bench hosts: no packet crossed the bridges within 60 s"
        );
        publish_one::<M>(&mut publisher, k, clock)?;
        k += 1;
        if timing {
            sent += 1;
        }
        next += period;
        // Poll both paths until the next packet is due.
        while Instant::now() < next {
            while let Ok(Some(s)) = local.receive() {
                if timing {
                    same.record(age(s.payload().header.send_ns).max(1));
                }
            }
            while let Ok(Some(s)) = remote.receive() {
                if timing {
                    cross.record(age(s.payload().header.send_ns).max(1));
                }
                timing = true;
            }
            std::thread::sleep(Duration::from_micros(20));
        }
    }
    // The last packets in flight.
    let drain_until = Instant::now() + Duration::from_millis(200);
    while Instant::now() < drain_until {
        while let Ok(Some(s)) = remote.receive() {
            cross.record(age(s.payload().header.send_ns).max(1));
        }
        std::thread::sleep(Duration::from_micros(20));
    }
    Ok(Timed { same, cross, sent })
}

/// Publishes packet `k`: the model's benchmark body ([`Executable::bench_body`]) with
/// one entry (seed 001: the leader's state and input), or none for a model without
/// horizon entries.
fn publish_one<M: Executable>(
    publisher: &mut AgentPublisher<M::Body>,
    k: u64,
    clock: Clock,
) -> anyhow::Result<()> {
    let stamp = Stamp {
        sample_index: k,
        sample_ns: clock.now_ns(),
        send_ns: None,
    };
    let entries = M::BENCH_ENTRIES.map_or(0, |_| 1);
    publisher.publish(&stamp, |b| M::bench_body(entries, k, b))?;
    Ok(())
}

/// The table (or `--json`) of both paths.
fn report<M: Model>(args: &Args, timed: &Timed) -> anyhow::Result<()> {
    let rows = [
        stats(M::NAME, "same host, iceoryx2", &timed.same.whole()),
        stats(
            M::NAME,
            if args.netns {
                "cross host: bridge, Zenoh TCP over veth, bridge"
            } else {
                "cross host: bridge, Zenoh TCP over loopback, bridge"
            },
            &timed.cross.whole(),
        ),
    ];
    if let Some(out) = args.kept_dir() {
        let measured = super::kept::Measured {
            bench: "bench hosts",
            period_s: 1.0 / f64::from(args.rate_hz.max(1)),
            interval: "block of a tenth of the packets",
            metrics: vec![
                ("same_host", timed.same.blocks.iter().collect()),
                ("cross_host", timed.cross.blocks.iter().collect()),
            ],
        };
        super::kept::keep(&out, &serde_json::to_value(&rows)?, &measured)?;
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    outln!(
        "one-way packet latency ({} packets), {} packets at {} Hz, bridges poll every {} us, receiver polls every ~20 us:",
        M::NAME,
        timed.sent,
        args.rate_hz,
        args.poll_us
    );
    outln!(
        "{:<52} {:>8} {:>10} {:>10} {:>10}",
        "path",
        "received",
        "p50 us",
        "p99 us",
        "max us"
    );
    for r in &rows {
        outln!(
            "{:<52} {:>8} {:>10.1} {:>10.1} {:>10.1}",
            r.path,
            r.received,
            r.p50_us,
            r.p99_us,
            r.max_us
        );
    }
    Ok(())
}
