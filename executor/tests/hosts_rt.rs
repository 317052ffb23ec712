//! One formation on two hosts (issue 9): two network namespaces joined by a veth pair
//! stand in for two machines, each with its own launcher, iceoryx2 domain and bridge; the
//! leader runs on host `a`, the followers on host `b`, packets cross over Zenoh.
//!
//! The tests need root (`ip netns`) and the `ip` tool (Debian package `iproute2`), start
//! SCHED_FIFO processes (serialized `_rt` group) and are not timed: they wait for each
//! outcome with generous timeouts. Namespaces and veths are deleted on drop, also when a
//! test fails. Only the test's own addresses 10.99.0.1 and 10.99.0.2 are used, on the
//! veths inside the namespaces the test made.
#![cfg(feature = "zenoh")]

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use phalanx_tests::process::{Children, read_json, wait_limited};

const ADDR_A: &str = "10.99.0.1";
const ADDR_B: &str = "10.99.0.2";

fn ip(args: &[&str]) -> Output {
    let out = Command::new("ip")
        .args(args)
        .stderr(Stdio::piped())
        .output();
    match out {
        Ok(o) => o,
        Err(e) => panic!(
            "cannot run `ip {}`: {e}; these tests need the `ip` tool: apt-get install iproute2",
            args.join(" ")
        ),
    }
}

fn ip_ok(args: &[&str]) {
    let o = ip(args);
    assert!(
        o.status.success(),
        "`ip {}` failed: {} (the tests need root for network namespaces)",
        args.join(" "),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Two namespaces `a` and `b` joined by a veth pair; deleted on drop.
struct TwoHosts {
    ns_a: String,
    ns_b: String,
    veth_a: String,
}

impl TwoHosts {
    fn create() -> TwoHosts {
        let id = std::process::id() % 100_000;
        let hosts = TwoHosts {
            ns_a: format!("phx_a{id}"),
            ns_b: format!("phx_b{id}"),
            veth_a: format!("pxa{id}"),
        };
        let veth_b = format!("pxb{id}");
        // The guard exists before the first change, so a failure below still cleans up.
        ip_ok(&["netns", "add", &hosts.ns_a]);
        ip_ok(&["netns", "add", &hosts.ns_b]);
        ip_ok(&[
            "link",
            "add",
            &hosts.veth_a,
            "type",
            "veth",
            "peer",
            "name",
            &veth_b,
        ]);
        ip_ok(&["link", "set", &hosts.veth_a, "netns", &hosts.ns_a]);
        ip_ok(&["link", "set", &veth_b, "netns", &hosts.ns_b]);
        for (ns, dev, addr) in [
            (&hosts.ns_a, &hosts.veth_a, ADDR_A),
            (&hosts.ns_b, &veth_b, ADDR_B),
        ] {
            ip_ok(&["-n", ns, "addr", "add", &format!("{addr}/24"), "dev", dev]);
            ip_ok(&["-n", ns, "link", "set", dev, "up"]);
            ip_ok(&["-n", ns, "link", "set", "lo", "up"]);
        }
        hosts
    }

    /// Takes host a's end of the link down or up.
    fn link(&self, up: bool) {
        ip_ok(&[
            "-n",
            &self.ns_a,
            "link",
            "set",
            &self.veth_a,
            if up { "up" } else { "down" },
        ]);
    }

    /// `phalanx run` of one host inside its namespace.
    fn run(&self, ns: &str, args: &[String]) -> Child {
        Command::new("ip")
            .args(["netns", "exec", ns, env!("CARGO_BIN_EXE_phalanx"), "run"])
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("ip netns exec starts")
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        // Deleting a namespace deletes the veth end inside it, and so its peer.
        let _ = ip(&["netns", "del", &self.ns_a]);
        let _ = ip(&["netns", "del", &self.ns_b]);
        let _ = ip(&["link", "del", &self.veth_a]);
    }
}

fn tmp_dir(name: &str) -> PathBuf {
    phalanx_tests::process::tmp_dir("phalanx-hosts", name)
}

/// The paper's triangle on the figure-eight, leader on host a, followers on host b, no
/// injected delay or loss (the network between the hosts is real).
fn scenario(dir: &Path) -> PathBuf {
    let text = format!(
        r#"name = "triangle-two-hosts"
period_ms = 20.0
M = 5
mode = "active"
seed = 7
duration_s = 12

[reference]
kind = "figure-eight"

[topology]
preset = "star:3"

[formation]
kind = "leader-frame"
offsets = [[-0.5, -0.5], [-0.5, 0.5]]

[initial]
error_m = [0.05, -0.04]

[offsets]
policy = "spread"

[network]
delay = {{ kind = "fixed", ms = 0.0 }}
loss = 0.0

[hosts]
agents = ["a", "b", "b"]

[hosts.a]
listen = ["tcp/{ADDR_A}:7447"]

[hosts.b]
connect = ["tcp/{ADDR_A}:7447"]
"#
    );
    let p = dir.join("two-hosts.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn unix_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_millis() as i64
}

/// Runs host a and host b of `scen` at once; returns their output directories.
fn two_host_run(
    hosts: &TwoHosts,
    scen: &Path,
    dir: &Path,
    duration_s: u32,
    during: impl FnOnce(i64),
) -> (PathBuf, PathBuf) {
    let (out_a, out_b) = (dir.join("a"), dir.join("b"));
    let start = unix_ms() + 4000;
    let common = |out: &Path, host: &'static str| -> Vec<String> {
        vec![
            scen.display().to_string(),
            "--host".into(),
            host.into(),
            "--start-at-unix-ms".into(),
            start.to_string(),
            "--duration".into(),
            duration_s.to_string(),
            "--out".into(),
            out.display().to_string(),
            "--quiet".into(),
        ]
    };
    let args_a = common(&out_a, "a");
    let args_b = common(&out_b, "b");
    let a = hosts.run(&hosts.ns_a, &args_a);
    let b = hosts.run(&hosts.ns_b, &args_b);
    let mut children = Children(vec![a, b]);
    during(start);
    let limit = Duration::from_secs(duration_s as u64 + 60);
    let (ok_a, err_a) = wait_limited(&mut children.0[0], limit);
    let (ok_b, err_b) = wait_limited(&mut children.0[1], limit);
    assert!(ok_a, "host a failed:\n{err_a}");
    assert!(ok_b, "host b failed:\n{err_b}");
    (out_a, out_b)
}

/// Per follower, the tracking error |e| of its samples with t in [from_s, to_s).
fn follower_errors(out: &Path, from_s: f64, to_s: f64) -> Vec<f64> {
    let text = std::fs::read_to_string(out.join("trajectories.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("trajectories.csv has no `{name}`: {header:?}"))
    };
    let (t, agent, ex, ey) = (col("t"), col("agent"), col("e_x"), col("e_y"));
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[agent] != "0")
        .filter_map(|f| {
            let ts: f64 = f[t].parse().ok()?;
            let (x, y): (f64, f64) = (f[ex].parse().ok()?, f[ey].parse().ok()?);
            (ts >= from_s && ts < to_s).then_some(x.hypot(y))
        })
        .collect()
}

/// The longest stretch, in seconds since t0, in which no packet from `from` reached
/// `to` (`packets.csv` of the receiving host's run): where a cut link really was down.
fn longest_silence(out: &Path, from: u32, to: u32) -> (f64, f64) {
    let text = std::fs::read_to_string(out.join("packets.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (recv, f, t, fate) = (col("t_recv"), col("from"), col("to"), col("fate"));
    let mut times: Vec<f64> = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|r| r[f] == from.to_string() && r[t] == to.to_string() && r[fate] == "delivered")
        .filter_map(|r| r[recv].parse().ok())
        .collect();
    times.sort_by(f64::total_cmp);
    times
        .windows(2)
        .map(|w| (w[0], w[1]))
        .max_by(|a, b| (a.1 - a.0).total_cmp(&(b.1 - b.0)))
        .unwrap_or((0.0, 0.0))
}

#[test]
fn formation_converges_across_two_hosts_and_reports_the_cross_host_packet_age() {
    let _lock = common::process_lock();
    let hosts = TwoHosts::create();
    let dir = tmp_dir("converge");
    let scen = scenario(&dir);
    let (out_a, out_b) = two_host_run(&hosts, &scen, &dir, 12, |_| {});

    let sa = read_json(&out_a.join("summary.json"));
    let sb = read_json(&out_b.join("summary.json"));
    assert!(
        sa["agents"][0]["samples"].as_u64().unwrap() > 500,
        "leader ran on a"
    );
    for s in [&sa, &sb] {
        let clock = s["machine"]["clock_source"].as_str().unwrap_or_default();
        assert!(
            clock.starts_with("CLOCK_REALTIME"),
            "clock source {clock:?}"
        );
    }
    for i in [1, 2] {
        let f = &sb["agents"][i];
        assert!(f["samples"].as_u64().unwrap() > 500, "{f}");
        let rms = f["steady_error_rms_m"].as_f64().unwrap();
        assert!(
            rms < 0.05,
            "follower {i} steady RMS error {rms} m on host b"
        );
        // The age of the leader's packets at the follower: it crossed both bridges.
        let age = &f["metrics"]["age_from_0"];
        assert!(age["count"].as_u64().unwrap() > 500, "{age}");
        let p50 = age["p50_us"].as_f64().unwrap();
        assert!(p50 > 0.0 && p50 < 5.0 * 20_000.0, "age p50 {p50} us");
        assert_eq!(age["negative"].as_u64().unwrap_or(0), 0, "{age}");
    }
    let ba = read_json(&out_a.join("agents").join("bridge-a.json"));
    let bb = read_json(&out_b.join("agents").join("bridge-b.json"));
    assert!(ba["exported"].as_u64().unwrap() > 500, "{ba}");
    assert!(bb["imported"].as_u64().unwrap() > 500, "{bb}");
    assert_eq!(bb["rejected"], serde_json::json!({}), "{bb}");
    assert_eq!(bb["malformed"].as_u64(), Some(0), "{bb}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn followers_coast_while_the_link_is_down_and_recover_after() {
    let _lock = common::process_lock();
    let hosts = TwoHosts::create();
    let dir = tmp_dir("cut");
    let scen = scenario(&dir);
    // Link down from t = 5 s to t = 7 s.
    let (down_s, up_s, end_s) = (5.0, 7.0, 20u32);
    let (_out_a, out_b) = two_host_run(&hosts, &scen, &dir, end_s, |start_ms| {
        let at = |t_s: f64| {
            let wait_ms = start_ms + (t_s * 1000.0) as i64 - unix_ms();
            if wait_ms > 0 {
                std::thread::sleep(Duration::from_millis(wait_ms as u64));
            }
        };
        at(down_s);
        hosts.link(false);
        at(up_s);
        hosts.link(true);
    });

    // Coasting (on the leader's last predictions) and then the safe stop, per follower:
    // the two counts split the samples the cut degraded.
    let faults = read_json(&out_b.join("faults.json"));
    for i in [1, 2] {
        let f = &faults["agents"][i];
        let coasted = f["coasted_samples"].as_u64().unwrap_or(0);
        let stopped = f["safe_stop_samples"].as_u64().unwrap_or(0);
        assert!(
            coasted > 0 && coasted + stopped >= 25,
            "follower {i} coasted {coasted} samples and stopped safely {stopped} while the link was down 2 s: {f}"
        );
    }
    // Where the link really was down, in the run's own time: the leader's packets stop
    // reaching a follower for about the 2 s of the cut (the cut is timed from the shared
    // start, the samples from t0, and a loaded host may shift one against the other).
    let (silent_from, silent_to) = longest_silence(&out_b, 0, 1);
    assert!(
        silent_to - silent_from > 0.75 * (up_s - down_s),
        "the leader's packets never stopped for the cut: longest silence {silent_from:.2}-{silent_to:.2} s"
    );
    // Judged by RMS: a VM stall of tens of ms under load moves a robot for a sample or two.
    let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len().max(1) as f64).sqrt();
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let before = follower_errors(&out_b, 2.0, silent_from.min(down_s));
    let cut = follower_errors(&out_b, silent_from, silent_to + 1.0);
    let after = follower_errors(&out_b, end_s as f64 - 5.0, end_s as f64);
    assert!(!before.is_empty() && !cut.is_empty() && !after.is_empty());
    eprintln!(
        "leader silent at the followers {silent_from:.2}-{silent_to:.2} s; |e| max {:.3} m then, RMS {:.4} m before, {:.4} m after",
        max(&cut),
        rms(&before),
        rms(&after)
    );
    assert!(
        rms(&before) < 0.05,
        "not converged before the cut: RMS {} m",
        rms(&before)
    );
    assert!(
        max(&cut) > 2.0 * rms(&after),
        "the cut left no mark: |e| max {} m during it",
        max(&cut)
    );
    assert!(
        rms(&after) < 0.05,
        "followers did not recover after the link came back: RMS {} m (max {} m during the cut)",
        rms(&after),
        max(&cut)
    );
    let bb = read_json(&out_b.join("agents").join("bridge-b.json"));
    assert_eq!(bb["rejected"], serde_json::json!({}), "{bb}");
    let _ = std::fs::remove_dir_all(&dir);
}
