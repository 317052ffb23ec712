//! The platoon on two hosts through the bridges (issue 16): two network namespaces joined
//! by a veth pair stand in for two machines, each with its own `platoon run --host`, its
//! iceoryx2 domain and its bridge; vehicles 0 and 1 run on host `a`, 2 and 3 on host `b`,
//! and vehicle 1's packets reach vehicle 2 over Zenoh, the platoon's body as opaque bytes.
//!
//! Needs root (`ip netns`) and the `ip` tool (`iproute2`), and a build with Zenoh
//! (`cargo nextest run --workspace --features executor/zenoh`, the README's test command);
//! it says so and passes without checking anything when either is missing. It starts
//! SCHED_FIFO processes, so it holds `/tmp/phalanx-test.lock` and its binary's name ends
//! in `_rt`. Not timed: it waits for the runs with generous limits. The namespaces are
//! deleted on drop, also when the test fails.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const PLATOON: &str = env!("CARGO_BIN_EXE_platoon");

use phalanx_tests::netns::{ADDR_A, TwoHosts, assert_bridged, host_args, unix_ms, wait_both};
use phalanx_tests::process::{Children, process_lock, read_json};

/// The embedded default with 4 vehicles, two on each host, host a listening.
fn scenario(dir: &Path) -> PathBuf {
    let text = include_str!("../src/default.toml").replace("vehicles = 8", "vehicles = 4");
    assert!(text.contains("vehicles = 4"), "the default names its vehicles");
    let hosts = format!(
        "\n[hosts]\nagents = [\"a\", \"a\", \"b\", \"b\"]\n\n[hosts.a]\nlisten = [\"tcp/{ADDR_A}:7447\"]\n\n[hosts.b]\nconnect = [\"tcp/{ADDR_A}:7447\"]\n"
    );
    let p = dir.join("platoon-two-hosts.toml");
    std::fs::write(&p, text + &hosts).unwrap();
    p
}

/// The median |spacing error| of vehicles 2 and 3 in `[from_s, to_s)` (host b's run).
fn median_spacing_error(out: &Path, from_s: f64, to_s: f64) -> f64 {
    let text = std::fs::read_to_string(out.join("trajectories.csv")).expect("trajectories.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap_or_else(|| panic!("no {n}"));
    let (t, agent, e) = (col("t_s"), col("agent"), col("spacing_error_m"));
    let mut v: Vec<f64> = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|r| r[agent] == "2" || r[agent] == "3")
        .filter_map(|r| {
            let ts: f64 = r[t].parse().ok()?;
            (from_s..to_s).contains(&ts).then(|| r[e].parse::<f64>().ok()).flatten()
        })
        .map(f64::abs)
        .collect();
    assert!(!v.is_empty(), "no samples of vehicles 2, 3 in {from_s}-{to_s} s");
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn the_platoon_closes_up_across_two_hosts_through_the_bridges() {
    let has_bridge = Command::new(PLATOON).args(["bridge", "--help"]).output();
    if !has_bridge.is_ok_and(|o| o.status.success()) {
        eprintln!("skipped: platoon was built without Zenoh; run with --features executor/zenoh");
        return;
    }
    let _lock = process_lock();
    let hosts = match TwoHosts::create("plt") {
        Ok(h) => h,
        Err(why) => {
            eprintln!("skipped: no network namespaces on this machine (needs root): {why}");
            return;
        }
    };
    let dir = std::env::temp_dir().join(format!("platoon-hosts-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let scen = scenario(&dir);
    let (out_a, out_b) = (dir.join("a"), dir.join("b"));
    let start = unix_ms() + 4000;
    let mut children = Children(vec![
        hosts.run(0, PLATOON, &host_args(&scen, "a", start, 10, &out_a), Stdio::null()),
        hosts.run(1, PLATOON, &host_args(&scen, "b", start, 10, &out_b), Stdio::null()),
    ]);
    wait_both(&mut children, Duration::from_secs(70));

    // Each host ran its own two vehicles, one process each, and none of the other's.
    for (out, mine) in [(&out_a, [0, 1]), (&out_b, [2, 3])] {
        let s = read_json(&out.join("summary.json"));
        let agents = s["agents"].as_array().unwrap();
        assert_eq!(agents.len(), 4, "{s}");
        for (i, a) in agents.iter().enumerate() {
            let samples = a["samples"].as_u64().unwrap();
            if mine.contains(&i) {
                assert!(samples > 500 && a["pid"].as_u64().unwrap() > 0, "vehicle {i}: {a}");
            } else {
                assert_eq!(samples, 0, "vehicle {i} ran on the other host: {a}");
            }
        }
    }
    // Vehicle 1's packets crossed: a exported them, b imported them, none refused.
    assert_bridged(&out_a, &out_b);
    // And vehicle 2 followed on them: host b's spacing errors settle (median).
    let (transient, settled) =
        (median_spacing_error(&out_b, 1.0, 3.0), median_spacing_error(&out_b, 9.0, 10.0));
    eprintln!("host b median |e|: 1-3 s {transient:.4} m, 9-10 s {settled:.4} m");
    assert!(settled < 0.3 * transient, "{transient} m -> {settled} m");
    let _ = std::fs::remove_dir_all(&dir);
}
