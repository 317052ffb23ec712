//! `phalanx bridge`: one host's bridge between its iceoryx2 domain and the other hosts,
//! over Zenoh (feature `zenoh`). `phalanx run --host NAME` starts it next to the host's
//! agents; it can also be started by hand for a run whose launcher is already up.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::Duration;

use agents::agent::Body;
use agents::scenario::HostsSpec;
use anyhow::Context;
use channels::zenoh_bridge::{Bridge, BridgeCounters, BridgePlan, Endpoints, TlsFiles};
use channels::{Clock, Domain, RejectReason};

use crate::exit::BadInput;
use crate::registry::{Executable, HostPlan};
use crate::run_dir::{DomainShare, ShareError};
use crate::scenario_file::ScenarioText;

/// Relay a run's packets between this host's agents and the other hosts' bridges.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// The run's scenario file (its `[hosts]` section names the endpoints).
    #[arg(long)]
    pub scenario: PathBuf,
    /// This host's name in the scenario's `hosts.agents`.
    #[arg(long)]
    pub host: String,
    /// This host's iceoryx2 run id (the launcher's).
    #[arg(long)]
    pub run_id: String,
    /// The key every host of the run shares: packets travel on `phalanx/<key>/agent/<id>`.
    #[arg(long)]
    pub run_key: String,
    /// The run's t0 on this host, CLOCK_MONOTONIC ns (for the future-stamp check).
    #[arg(long)]
    pub t0_ns: i64,
    /// How often local packets are picked up, µs (agents do not notify).
    #[arg(long, default_value_t = 200)]
    pub poll_us: u64,
    /// Write the bridge's counters here as JSON when it stops.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// The launcher that started this bridge: the bridge stops when it dies (none when
    /// started by hand).
    #[arg(long)]
    pub launcher_pid: Option<u32>,
}

/// What one host's bridge relays: `export` are local agents with a reader elsewhere,
/// `import` remote agents with a reader here (any model: `plan.parents` are whom each
/// agent reads).
pub fn host_plan(plan: &HostPlan, host: &str) -> anyhow::Result<(Vec<u32>, Vec<u32>)> {
    let hosts = &plan.hosts;
    if hosts.host(host).is_none() {
        let names: Vec<&str> = hosts.hosts.iter().map(|h| h.name.as_str()).collect();
        return Err(anyhow::Error::new(BadInput(format!(
            "--host {host:?} is not a host of {}: its `hosts.agents` name {names:?}",
            plan.name
        ))));
    }
    let local = |i: usize| hosts.host_of(i) == Some(host);
    let n = plan.parents.len();
    let reads = |i: usize, j: usize| plan.parents[i].contains(&j);
    let export = (0..n)
        .filter(|&j| local(j))
        .filter(|&j| (0..n).any(|i| !local(i) && reads(i, j)))
        .map(|j| j as u32)
        .collect();
    let import = (0..n)
        .filter(|&j| !local(j))
        .filter(|&j| (0..n).any(|i| local(i) && reads(i, j)))
        .map(|j| j as u32)
        .collect();
    Ok((export, import))
}

fn endpoints(hosts: &HostsSpec, host: &str) -> Endpoints {
    let h = hosts.host(host).expect("host_plan checked the host");
    Endpoints {
        listen: h.listen.clone(),
        connect: h.connect.clone(),
        tls: h.tls.as_ref().map(|t| TlsFiles {
            root_ca: t.root_ca.clone().into(),
            cert: t.cert.clone().map(Into::into),
            key: t.key.clone().map(Into::into),
            mutual: t.mutual,
        }),
    }
}

fn counters_json(c: &BridgeCounters, peers: usize) -> serde_json::Value {
    let rejected: serde_json::Map<String, serde_json::Value> = RejectReason::ALL
        .iter()
        .filter(|r| c.rejected[**r as usize] > 0)
        .map(|r| (r.as_str().to_string(), c.rejected[*r as usize].into()))
        .collect();
    serde_json::json!({
        "schema_version": latency_tools::schema::BRIDGE_STATS,
        "exported": c.exported,
        "imported": c.imported,
        "rejected": rejected,
        "malformed": c.malformed,
        "ignored": c.ignored,
        "errors": c.errors,
        "peers": peers,
    })
}

fn write_stats(path: &Path, value: &serde_json::Value) -> anyhow::Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(value)?)
        .with_context(|| format!("writing the bridge counters to {}", path.display()))
}

/// The bridge of model `M`: its packets' body crosses as opaque bytes, with its layout
/// and size checked on the other end.
pub fn run_model<M: Executable>(st: &ScenarioText, args: Args) -> anyhow::Result<()> {
    let plan = M::host_plan(st)?;
    relay::<M::Body>(&plan, args)
}

/// Relays `B` packets of `plan` until stopped (SIGTERM) or the launcher dies.
fn relay<B: Body>(scenario: &HostPlan, args: Args) -> anyhow::Result<()> {
    let stop = crate::signals::stop_flag();
    let (export, import) = host_plan(scenario, &args.host)?;
    let domain = Domain::new(&args.run_id)?;
    // A launcher's bridge takes its share before its node, as an agent does
    // ([`DomainShare`]): the bridge of a run its last process removed creates nothing.
    let take = || {
        DomainShare::take(&args.run_id)
            .inspect_err(|e| {
                errln!(
                    "warning: bridge {}: no share in the run's domain: {e}",
                    args.host
                )
            })
            .ok()
    };
    let early = match args.launcher_pid.map(|_| DomainShare::take(&args.run_id)) {
        Some(Err(e @ ShareError::Removed { .. })) => {
            errln!("bridge {}: {e}: it created nothing of the run", args.host);
            return Ok(());
        }
        Some(Ok(share)) => Some(share),
        Some(Err(_)) | None => None,
    };
    let node = domain.node(&format!("bridge_{}", args.host))?;
    let share = early.or_else(take);
    let plan = BridgePlan {
        run_key: args.run_key.clone(),
        n_agents: scenario.parents.len() as u32,
        export,
        import,
        // How far a remote stamp may lie ahead of this host's clock: the agents' tolerance.
        future_tolerance_ns: crate::agent_process::FUTURE_TOLERANCE_NS,
    };
    let mut bridge = Bridge::<B>::open(
        &node,
        &plan,
        &endpoints(&scenario.hosts, &args.host),
        Clock::from_t0(args.t0_ns),
    )
    .map_err(|e| anyhow::Error::new(BadInput(format!("bridge of host {}: {e}", args.host))))?;
    errln!(
        "bridge {}: agents {:?} out, {:?} in, on phalanx/{}/agent/*",
        args.host,
        plan.export,
        plan.import,
        plan.run_key
    );
    let poll = Duration::from_micros(args.poll_us.max(10));
    let mut peers = 0;
    let mut next_check = std::time::Instant::now();
    let mut watch = args
        .launcher_pid
        .map(crate::launcher_watch::LauncherWatch::start)
        .transpose()
        .context("watching the launcher")?;
    let mut launcher_gone = false;
    while !stop.load(Ordering::Relaxed) {
        if let Some(gone) = watch
            .as_mut()
            .and_then(|w| w.check(crate::rt::monotonic_ns()))
        {
            errln!("bridge {}: {}", args.host, gone.describe());
            launcher_gone = true;
            break;
        }
        bridge.pump_wait(poll);
        if std::time::Instant::now() >= next_check {
            let now_peers = bridge.peers();
            if now_peers != peers {
                errln!("bridge {}: {now_peers} peer(s) connected", args.host);
                peers = now_peers;
            }
            next_check += Duration::from_millis(500);
        }
    }
    let c = bridge.counters();
    let json = counters_json(&c, bridge.peers());
    errln!("bridge {}: stopped: {json}", args.host);
    if let Some(e) = bridge.last_error() {
        errln!("bridge {}: last error: {e}", args.host);
    }
    if let Some(path) = &args.stats {
        write_stats(path, &json)?;
    }
    if launcher_gone {
        // A dead launcher cleans nothing up: the last process of the run to leave does.
        drop((bridge, node));
        if share.is_some_and(|s| s.leave_last()) {
            errln!(
                "bridge {}: the last process of run {} removed its files",
                args.host,
                args.run_id
            );
        }
    }
    Ok(())
}
