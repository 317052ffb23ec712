//! Two hosts on one machine for the multi-host tests: two network namespaces joined by a
//! veth pair, host `a` at [`ADDR_A`] and host `b` at [`ADDR_B`], each running its own
//! part of a scenario. Needs root (`ip netns`) and the `ip` tool (`iproute2`).

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use crate::process::{Children, read_json, wait_limited};

/// Host a's address on the veth pair.
pub const ADDR_A: &str = "10.99.0.1";
/// Host b's address on the veth pair.
pub const ADDR_B: &str = "10.99.0.2";

/// `ip ARGS`: Err with its stderr when it fails or cannot start.
pub fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .stderr(Stdio::piped())
        .output();
    match out {
        Ok(o) if o.status.success() => Ok(()),
        Ok(o) => Err(format!(
            "`ip {}`: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr)
        )),
        Err(e) => Err(format!("cannot run `ip` ({e}): apt-get install iproute2")),
    }
}

/// Two namespaces `<tag>_a<id>` and `<tag>_b<id>` joined by a veth pair; deleted on drop,
/// also when a test fails.
pub struct TwoHosts {
    /// The namespaces of host a and host b.
    pub ns: [String; 2],
    veth_a: String,
}

impl TwoHosts {
    /// Err (and why) when this machine cannot make network namespaces.
    pub fn create(tag: &str) -> Result<TwoHosts, String> {
        let id = std::process::id() % 100_000;
        let hosts = TwoHosts {
            ns: [format!("{tag}_a{id}"), format!("{tag}_b{id}")],
            veth_a: format!("{tag}a{id}"),
        };
        let veth_b = format!("{tag}b{id}");
        // The guard exists before the first change, so a failure below still cleans up.
        ip(&["netns", "add", &hosts.ns[0]])?;
        ip(&["netns", "add", &hosts.ns[1]])?;
        ip(&[
            "link",
            "add",
            &hosts.veth_a,
            "type",
            "veth",
            "peer",
            "name",
            &veth_b,
        ])?;
        ip(&["link", "set", &hosts.veth_a, "netns", &hosts.ns[0]])?;
        ip(&["link", "set", &veth_b, "netns", &hosts.ns[1]])?;
        let ends = [
            (&hosts.ns[0], &hosts.veth_a, ADDR_A),
            (&hosts.ns[1], &veth_b, ADDR_B),
        ];
        for (ns, dev, addr) in ends {
            ip(&["-n", ns, "addr", "add", &format!("{addr}/24"), "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(hosts)
    }

    /// Takes host a's end of the link down or up.
    pub fn link(&self, up: bool) -> Result<(), String> {
        let state = if up { "up" } else { "down" };
        ip(&["-n", &self.ns[0], "link", "set", &self.veth_a, state])
    }

    /// `PROGRAM run ARGS` on host `host` (0 is a), stdin closed, stderr piped.
    pub fn run(&self, host: usize, program: &str, args: &[String], stdout: Stdio) -> Child {
        Command::new("ip")
            .args(["netns", "exec", &self.ns[host], program, "run"])
            .args(args)
            .stdin(Stdio::null())
            .stdout(stdout)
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

/// Now, Unix ms (CLOCK_REALTIME), for a shared `--start-at-unix-ms`.
pub fn unix_ms() -> i64 {
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH);
    now.unwrap().as_millis() as i64
}

/// The arguments of host `host`'s `run` of `scenario`: its part, started at `start_ms`,
/// `duration_s` long, quiet, into `out`.
pub fn host_args(
    scenario: &Path,
    host: &str,
    start_ms: i64,
    duration_s: u32,
    out: &Path,
) -> Vec<String> {
    let (start, duration) = (start_ms.to_string(), duration_s.to_string());
    let (scenario, out) = (scenario.display().to_string(), out.display().to_string());
    [
        &scenario,
        "--host",
        host,
        "--start-at-unix-ms",
        &start,
        "--duration",
        &duration,
        "--out",
        &out,
        "--quiet",
    ]
    .map(String::from)
    .to_vec()
}

/// Waits for both hosts' runs with a generous `limit` and asserts that both succeeded.
pub fn wait_both(children: &mut Children, limit: Duration) {
    let (ok_a, err_a) = wait_limited(&mut children.0[0], limit);
    let (ok_b, err_b) = wait_limited(&mut children.0[1], limit);
    assert!(ok_a, "host a failed:\n{err_a}");
    assert!(ok_b, "host b failed:\n{err_b}");
}

/// Asserts that over 500 packets crossed from host a's bridge (`bridge-a.json` in `out_a`)
/// to host b's (in `out_b`), none of them refused or malformed.
pub fn assert_bridged(out_a: &Path, out_b: &Path) {
    let ba = read_json(&out_a.join("agents").join("bridge-a.json"));
    let bb = read_json(&out_b.join("agents").join("bridge-b.json"));
    assert!(ba["exported"].as_u64().unwrap() > 500, "{ba}");
    assert!(bb["imported"].as_u64().unwrap() > 500, "{bb}");
    assert_eq!(bb["rejected"], serde_json::json!({}), "{bb}");
    assert_eq!(bb["malformed"].as_u64(), Some(0), "{bb}");
}
