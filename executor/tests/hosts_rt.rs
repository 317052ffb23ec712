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

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use phalanx_tests::netns::{ADDR_A, TwoHosts, assert_bridged, host_args, unix_ms, wait_both};
use phalanx_tests::process::{Children, LockedDir, read_json};

/// A test's hold of the process lock, its output directory `name` (removed if it passes)
/// with the scenario in it, and the namespaces of its two hosts (it panics when this
/// machine cannot make them).
fn two_hosts(name: &str) -> (LockedDir, TwoHosts, PathBuf) {
    let dir = phalanx_tests::process::locked_tmp_dir("phalanx-hosts", name);
    let hosts = TwoHosts::create("phx")
        .unwrap_or_else(|e| panic!("{e} (the tests need root for network namespaces)"));
    let scen = scenario(&dir);
    (dir, hosts, scen)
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
    let phalanx = env!("CARGO_BIN_EXE_phalanx");
    let a = host_args(scen, "a", start, duration_s, &out_a);
    let b = host_args(scen, "b", start, duration_s, &out_b);
    let mut children = Children(vec![
        hosts.run(0, phalanx, &a, Stdio::piped()),
        hosts.run(1, phalanx, &b, Stdio::piped()),
    ]);
    during(start);
    wait_both(&mut children, Duration::from_secs(duration_s as u64 + 60));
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
    let (dir, hosts, scen) = two_hosts("converge");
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
    assert_bridged(&out_a, &out_b);
}

#[test]
fn followers_coast_while_the_link_is_down_and_recover_after() {
    let (dir, hosts, scen) = two_hosts("cut");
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
        hosts.link(false).unwrap();
        at(up_s);
        hosts.link(true).unwrap();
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
}
