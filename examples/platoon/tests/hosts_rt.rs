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
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const PLATOON: &str = env!("CARGO_BIN_EXE_platoon");
const ADDR_A: &str = "10.99.0.1";
const ADDR_B: &str = "10.99.0.2";

use phalanx_tests::process::{Children, process_lock, read_json, wait_limited};

/// `ip ARGS`: Err with its stderr when it fails or cannot start.
fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip").args(args).stderr(Stdio::piped()).output();
    match out {
        Ok(o) if o.status.success() => Ok(()),
        Ok(o) => Err(format!("`ip {}`: {}", args.join(" "), String::from_utf8_lossy(&o.stderr))),
        Err(e) => Err(format!("cannot run `ip` ({e}): apt-get install iproute2")),
    }
}

/// Two namespaces joined by a veth pair; deleted on drop.
struct TwoHosts {
    ns: [String; 2],
    veth_a: String,
}

impl TwoHosts {
    /// None (and why) when this machine cannot make network namespaces.
    fn create() -> Result<TwoHosts, String> {
        let id = std::process::id() % 100_000;
        let hosts = TwoHosts {
            ns: [format!("plt_a{id}"), format!("plt_b{id}")],
            veth_a: format!("pla{id}"),
        };
        let veth_b = format!("plb{id}");
        // The guard exists before the first change, so a failure below still cleans up.
        ip(&["netns", "add", &hosts.ns[0]])?;
        ip(&["netns", "add", &hosts.ns[1]])?;
        ip(&["link", "add", &hosts.veth_a, "type", "veth", "peer", "name", &veth_b])?;
        ip(&["link", "set", &hosts.veth_a, "netns", &hosts.ns[0]])?;
        ip(&["link", "set", &veth_b, "netns", &hosts.ns[1]])?;
        for (ns, dev, addr) in
            [(&hosts.ns[0], &hosts.veth_a, ADDR_A), (&hosts.ns[1], &veth_b, ADDR_B)]
        {
            ip(&["-n", ns, "addr", "add", &format!("{addr}/24"), "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }

    /// `platoon run ARGS` inside namespace `ns`.
    fn run(&self, ns: &str, args: &[String]) -> Child {
        Command::new("ip")
            .args(["netns", "exec", ns, PLATOON, "run"])
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("ip netns exec starts")
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        // Deleting a namespace deletes the veth end inside it, and so its peer.
        for ns in &self.ns {
            let _ = ip(&["netns", "del", ns]);
        }
        let _ = ip(&["link", "del", &self.veth_a]);
    }
}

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

fn unix_ms() -> i64 {
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap();
    now.as_millis() as i64
}

#[test]
fn the_platoon_closes_up_across_two_hosts_through_the_bridges() {
    let has_bridge = Command::new(PLATOON).args(["bridge", "--help"]).output();
    if !has_bridge.is_ok_and(|o| o.status.success()) {
        eprintln!("skipped: platoon was built without Zenoh; run with --features executor/zenoh");
        return;
    }
    let _lock = process_lock();
    let hosts = match TwoHosts::create() {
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
    let start = (unix_ms() + 4000).to_string();
    let args = |out: &Path, host: &str| -> Vec<String> {
        let s = scen.display().to_string();
        let o = out.display().to_string();
        [
            &s,
            "--host",
            host,
            "--start-at-unix-ms",
            &start,
            "--duration",
            "10",
            "--out",
            &o,
            "--quiet",
        ]
        .map(String::from)
        .to_vec()
    };
    let mut children = Children(vec![
        hosts.run(&hosts.ns[0], &args(&out_a, "a")),
        hosts.run(&hosts.ns[1], &args(&out_b, "b")),
    ]);
    let limit = Duration::from_secs(70);
    let (ok_a, err_a) = wait_limited(&mut children.0[0], limit);
    let (ok_b, err_b) = wait_limited(&mut children.0[1], limit);
    assert!(ok_a, "host a failed:\n{err_a}");
    assert!(ok_b, "host b failed:\n{err_b}");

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
    let ba = read_json(&out_a.join("agents").join("bridge-a.json"));
    let bb = read_json(&out_b.join("agents").join("bridge-b.json"));
    assert!(ba["exported"].as_u64().unwrap() > 500, "{ba}");
    assert!(bb["imported"].as_u64().unwrap() > 500, "{bb}");
    assert_eq!(bb["rejected"], serde_json::json!({}), "{bb}");
    assert_eq!(bb["malformed"].as_u64(), Some(0), "{bb}");
    // And vehicle 2 followed on them: host b's spacing errors settle (median).
    let (transient, settled) =
        (median_spacing_error(&out_b, 1.0, 3.0), median_spacing_error(&out_b, 9.0, 10.0));
    eprintln!("host b median |e|: 1-3 s {transient:.4} m, 9-10 s {settled:.4} m");
    assert!(settled < 0.3 * transient, "{transient} m -> {settled} m");
    let _ = std::fs::remove_dir_all(&dir);
}
