//! `phalanx bench hosts`: one-way latency of a prediction packet from an agent's publisher
//! on host a, through both bridges (iceoryx2 -> Zenoh -> iceoryx2), to a subscriber on
//! host b, next to the same-host iceoryx2 path read with the same polling.
//!
//! Two iceoryx2 domains stand in for the two hosts; the bridges are real `phalanx bridge`
//! processes. With `--netns` each bridge runs in its own network namespace joined by a
//! veth pair (10.99.0.1 and 10.99.0.2, made and deleted by the bench; needs root and
//! iproute2), otherwise over loopback TCP. Shared memory is common to the namespaces of one
//! machine, so the bench process publishes into domain a and reads domain b directly.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use agents::packet::{Mode, PacketMeta, UnicycleBody};
use anyhow::Context;
use channels::{AgentPublisher, Clock, Domain, DomainGuard, Stamp, packet_service};

/// Cross-host one-way latency through the bridges, next to the same-host path.
#[derive(clap::Args, Debug)]
pub struct Args {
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
    path: &'static str,
    received: u64,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
}

fn stats(path: &'static str, h: &hdrhistogram::Histogram<u64>) -> PathStats {
    let us = |ns: u64| ns as f64 / 1e3;
    PathStats {
        path,
        received: h.len(),
        p50_us: us(h.value_at_quantile(0.5)),
        p99_us: us(h.value_at_quantile(0.99)),
        max_us: us(h.max()),
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    super::require(args.packets > 0, || {
        format!("--packets {}: give at least 1 packet to time", args.packets)
    })?;
    super::require((1..=10_000).contains(&args.rate_hz), || {
        format!("--rate-hz {}: use 1 to 10000 Hz", args.rate_hz)
    })?;
    super::require(args.poll_us > 0, || {
        format!("--poll-us {}: use at least 1 us", args.poll_us)
    })?;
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
    let a = DomainGuard(Domain::unique("bha")?);
    let b = DomainGuard(Domain::unique("bhb")?);
    let dir = std::env::temp_dir().join(format!("phalanx-bench-hosts-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let scenario: PathBuf = dir.join("hosts.toml");
    std::fs::write(
        &scenario,
        format!(
            "name = \"bench-hosts\"\n[topology]\npreset = \"star:3\"\n[hosts]\nagents = [\"a\", \"b\", \"b\"]\n\
             [hosts.a]\nlisten = [\"tcp/{addr}:{port}\"]\n[hosts.b]\nconnect = [\"tcp/{addr}:{port}\"]\n"
        ),
    )?;
    let clock = Clock::starting_now();
    let exe = std::env::current_exe()?;
    let key = format!("bench-{}", std::process::id());
    let spawn = |host: &str, domain: &Domain, ns: Option<&String>| -> anyhow::Result<Child> {
        let mut cmd = match ns {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns]).arg(&exe);
                c
            }
            None => Command::new(&exe),
        };
        cmd.arg("bridge")
            .arg("--scenario")
            .arg(&scenario)
            .args([
                "--host",
                host,
                "--run-id",
                domain.run_id(),
                "--run-key",
                &key,
            ])
            .args(["--t0-ns", &clock.t0_monotonic_ns().to_string()])
            .args(["--poll-us", &args.poll_us.to_string()])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        cmd.spawn().context("starting a bridge")
    };
    let ns = |i: usize| netns.as_ref().map(|n| &n.0[i]);
    let bridges = Bridges(vec![spawn("a", &a, ns(0))?, spawn("b", &b, ns(1))?]);

    let node_a = a.node("bench_pub")?;
    let node_b = b.node("bench_sub")?;
    let mut publisher = AgentPublisher::<UnicycleBody>::create(&node_a, 0, 3, clock)?;
    publisher.set_notify(false);
    let local = packet_service::<UnicycleBody>(&node_a, 0, 3)?.subscriber()?;
    let remote = packet_service::<UnicycleBody>(&node_b, 0, 3)?.subscriber()?;
    let mut same = hdrhistogram::Histogram::<u64>::new(3)?;
    let mut cross = hdrhistogram::Histogram::<u64>::new(3)?;
    let period = Duration::from_secs_f64(1.0 / args.rate_hz.max(1) as f64);
    let give_up = Instant::now() + Duration::from_secs(60);
    let mut timing = false;
    let mut k = 0u64;
    let mut sent = 0u32;
    let mut next = Instant::now();
    while sent < args.packets {
        anyhow::ensure!(
            Instant::now() < give_up,
            "bench hosts: no packet crossed the bridges within 60 s"
        );
        let stamp = Stamp {
            sample_index: k,
            sample_ns: clock.now_ns(),
            send_ns: None,
        };
        publisher.publish(&stamp, |b| {
            b.fill(Mode::Active, |s| {
                s.states[0] = [0.0; 3];
                s.inputs[0] = [0.0; 2];
                PacketMeta {
                    len: 1,
                    ..PacketMeta::default()
                }
            })
            .map(drop)
        })?;
        k += 1;
        if timing {
            sent += 1;
        }
        next += period;
        // Poll both paths until the next packet is due.
        while Instant::now() < next {
            while let Ok(Some(s)) = local.receive() {
                if timing {
                    let _ =
                        same.record((clock.now_ns() - s.payload().header.send_ns).max(0) as u64);
                }
            }
            while let Ok(Some(s)) = remote.receive() {
                if timing {
                    let _ =
                        cross.record((clock.now_ns() - s.payload().header.send_ns).max(0) as u64);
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
            let _ = cross.record((clock.now_ns() - s.payload().header.send_ns).max(0) as u64);
        }
        std::thread::sleep(Duration::from_micros(20));
    }
    drop(bridges);
    drop(netns);
    let _ = std::fs::remove_dir_all(&dir);

    let rows = [
        stats("same host, iceoryx2", &same),
        stats(
            if args.netns {
                "cross host: bridge, Zenoh TCP over veth, bridge"
            } else {
                "cross host: bridge, Zenoh TCP over loopback, bridge"
            },
            &cross,
        ),
    ];
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    outln!(
        "one-way packet latency, {} packets at {} Hz, bridges poll every {} us, receiver polls every ~20 us:",
        sent,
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
