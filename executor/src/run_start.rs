//! Getting a run on processes started, the same for every model: its `--kill`s and
//! `--priority` checked, its output directory claimed and prepared (and left as it was on
//! a stop while it starts), the room it needs on disk, stale runs cleaned, a host's
//! launch of a run on several hosts; and the faults printed at its end.

use std::path::PathBuf;

use anyhow::Context;

use crate::exit::{BadInput, Interrupted};
use crate::launcher;
use crate::request::{KillSpec, RunRequest};

/// One `--kill` of a run of `n` agents with its `leader` (ids from 0), lasting
/// `duration_s` (scenario `name`): the agent exists and the time is within the run.
pub(crate) fn kill_in_run(
    k: &KillSpec,
    (n, leader): (usize, usize),
    duration_s: f64,
    name: &str,
) -> Result<launcher::InjectedKill, BadInput> {
    // Shown to the millisecond: a duration in laps comes out with many digits.
    let shown_s = (duration_s * 1e3).round() / 1e3;
    if k.agent >= n {
        return Err(BadInput(format!(
            "--kill {k}: {name} has agents 0 to {} ({leader} is the leader): give AGENT@SECONDS with one of them",
            n.saturating_sub(1)
        )));
    }
    if !(0.0..duration_s).contains(&k.at_s) {
        return Err(BadInput(format!(
            "--kill {k}: {} s is not within the run, which lasts {shown_s} s after t0: give a time in [0, {shown_s}) s, or a longer --duration",
            agents::number::number(k.at_s)
        )));
    }
    Ok(launcher::InjectedKill {
        agent: k.agent,
        at_ns: (k.at_s * 1e9).round() as i64,
    })
}

/// `--priority`: 0 (SCHED_OTHER) or a SCHED_FIFO priority the executor allows.
pub(crate) fn check_priority(priority: u32) -> Result<u32, BadInput> {
    if priority > crate::rt::MAX_PRIORITY {
        return Err(BadInput(format!(
            "--priority {priority}: use 0 (SCHED_OTHER) or 1..={}",
            crate::rt::MAX_PRIORITY
        )));
    }
    Ok(priority)
}

pub(crate) fn print_faults(faults: &[launcher::FaultEvent]) {
    for f in faults {
        errln!(
            "fault: t = {:.3} s, agent {}: {} ({})",
            f.t_s,
            f.agent,
            f.kind,
            f.detail
        );
    }
}

/// Where a run in `dir` keeps its agents' files and the scenario they read: `(work,
/// effective)`, created by [`prepare_dir`].
pub(crate) fn run_paths(dir: &std::path::Path) -> (PathBuf, PathBuf) {
    (dir.join("agents"), dir.join("scenario.toml"))
}

/// Err([`Interrupted`]) when a stop signal came while the run was starting, `dir` being
/// its output directory: the run ends before any agent starts, and nothing of it is left
/// there (see [`Prepared`]).
pub(crate) fn stopped_starting(dir: &std::path::Path) -> anyhow::Result<()> {
    if !crate::signals::stop_requested() {
        return Ok(());
    }
    Err(anyhow::Error::new(Interrupted).context(format!(
        "stopped while the run was starting, before any agent ran: nothing was written into {}",
        dir.display()
    )))
}

/// A run's output directory from its claim to its launch, held until the run's files are
/// written: the agents' directory `work` and the scenario file `effective`. Dropped before
/// [`Prepared::launching`] (the start-up was stopped or refused), it removes what the
/// start-up wrote and gives the directory up ([`crate::out_dir::Claim::abandon`]): no
/// half-made run is left behind.
pub(crate) struct Prepared {
    claim: crate::out_dir::Claim,
    launched: bool,
    pub work: PathBuf,
    pub effective: PathBuf,
}

impl Prepared {
    /// From the launch on, the directory holds the run, whatever happens to it.
    pub fn launching(&mut self) {
        self.launched = true;
    }
}

impl Drop for Prepared {
    fn drop(&mut self) {
        if !self.launched {
            self.claim.abandon();
        }
    }
}

/// Claims `dir` for run `run_id` (a previous command's results replaced as `req` says)
/// and writes the scenario `text` there: the agents read exactly the text the launcher
/// validated, and `phalanx report` reads it to rebuild the report of a run whose launcher
/// died. Call it once every check has passed: a refused run leaves no folder behind.
pub(crate) fn prepare_dir(
    dir: &std::path::Path,
    run_id: &str,
    text: &str,
    req: &RunRequest,
) -> anyhow::Result<Prepared> {
    let claim = crate::out_dir::claim(
        dir,
        crate::out_dir::Owner::Run(run_id),
        crate::out_dir::Replace::from_overwrite(req.overwrite),
    )?;
    let (work, effective) = run_paths(dir);
    let prepared = Prepared {
        claim,
        launched: false,
        work,
        effective,
    };
    let work = &prepared.work;
    std::fs::create_dir_all(work).with_context(|| format!("creating {}", work.display()))?;
    let effective = &prepared.effective;
    std::fs::write(effective, text).with_context(|| format!("writing {}", effective.display()))?;
    Ok(prepared)
}

/// What a run's files take on disk, from its shape: the agents' record logs and the
/// files written from them.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Footprint {
    pub agents: usize,
    pub samples_per_agent: u64,
    /// Packets per sample of every sender together (one per edge `from -> to`).
    pub edges: usize,
    /// The size of one logged sample, bytes.
    pub sample_bytes: usize,
}

impl Footprint {
    /// Bytes, roughly and from above: per sample its log record and its row of
    /// `trajectories.csv`; per packet its log record, its age record and its row of
    /// `packets.csv`; the trace's budget and the rest of the files.
    pub fn bytes(&self) -> u64 {
        const TRAJECTORY_ROW: u64 = 160;
        const PACKET_ROW: u64 = 110;
        let samples = self.agents as u64 * self.samples_per_agent;
        let packets = self.edges as u64 * self.samples_per_agent;
        let packet = (size_of::<agents::run_records::PacketRecord>()
            + size_of::<agents::run_records::AgeRecord>()) as u64
            + PACKET_ROW;
        samples * (self.sample_bytes as u64 + TRAJECTORY_ROW)
            + packets * packet
            + latency_tools::trace::MAX_TRACE_BYTES
            + 20_000_000
    }
}

/// Refuses (exit 2) an output directory that cannot be one, and a run whose files would
/// not fit the free space of `dir`'s file system.
pub(crate) fn check_room(dir: &std::path::Path, footprint: &Footprint) -> anyhow::Result<()> {
    crate::out_dir::check_usable(dir)?;
    let need = footprint.bytes();
    let Some(free) = crate::out_dir::free_bytes(dir) else {
        return Ok(());
    };
    if need <= free {
        return Ok(());
    }
    let size = |b: u64| {
        if b >= 1_000_000_000 {
            format!("{:.1} GB", b as f64 / 1e9)
        } else {
            format!("{:.0} MB", b as f64 / 1e6)
        }
    };
    Err(anyhow::Error::new(BadInput(format!(
        "--out {}: the run's files would take about {} ({} agents x {} samples and {} packets per sample period: the agents' record logs and the CSV files), and its file system has {} free: free some space, give a shorter --duration, or another --out",
        dir.display(),
        size(need),
        footprint.agents,
        footprint.samples_per_agent,
        footprint.edges,
        size(free)
    ))))
}

/// Says what the stale-run cleanup did: the runs it removed (unless `quiet`) and, always,
/// the runs it left alone because their agents outlived their launcher.
pub(crate) fn say_cleanup(cleanup: &crate::run_dir::Cleanup, quiet: bool) {
    if !cleanup.removed.is_empty() && !quiet {
        errln!(
            "removed shared memory left by {} earlier run(s): {}",
            cleanup.removed.len(),
            cleanup.removed.join(", ")
        );
    }
    for live in cleanup.live.iter().filter(|l| l.orphaned()) {
        errln!(
            "warning: left {} alone; `{prog} clean --kill {}` stops them",
            live.describe(),
            live.run_id,
            prog = crate::installed::program()
        );
    }
}

/// This host's part of a run on several hosts: its agents, the shared t0 and the bridge.
/// Any model's: `(scenario name, agents, [hosts])`.
pub(crate) fn host_launch(
    req: &RunRequest,
    (scenario_name, n, hosts): (&str, usize, &agents::scenario::HostsSpec),
    effective: &std::path::Path,
    work: &std::path::Path,
) -> anyhow::Result<Option<launcher::HostLaunch>> {
    let bad = |m: String| Err(anyhow::Error::new(BadInput(m)));
    if let Some(key) = &req.run_key {
        if req.host.is_none() {
            return bad(format!(
                "--run-key {key:?} is the key the hosts of a run on several hosts share, and this run has no --host: leave it out, or add --host NAME"
            ));
        }
        channels::run_key::check(key).map_err(|e| BadInput(format!("--run-key: {e}")))?;
    }
    let Some(name) = &req.host else {
        if hosts.is_multi_host() {
            let names: Vec<&str> = hosts.hosts.iter().map(|h| h.name.as_str()).collect();
            return bad(format!(
                "{} puts its agents on hosts {names:?}: start each host with `{prog} run --host NAME --start-at-unix-ms N` (the same N everywhere)",
                scenario_name,
                prog = crate::installed::program()
            ));
        }
        return Ok(req.start_at_unix_ms.map(|ms| launcher::HostLaunch {
            local: vec![true; n],
            t0_ns: Some(channels::shared_clock::monotonic_of_realtime(
                ms * 1_000_000,
            )),
            bridge: None,
        }));
    };
    if hosts.host(name).is_none() {
        let names: Vec<&str> = hosts.hosts.iter().map(|h| h.name.as_str()).collect();
        return bad(format!(
            "--host {name:?}: {} names the hosts {names:?} in `hosts.agents` (add a `[hosts]` section to run on several hosts)",
            scenario_name
        ));
    }
    let local: Vec<bool> = (0..n).map(|i| hosts.host_of(i) == Some(name)).collect();
    if !cfg!(feature = "zenoh") && local.iter().any(|l| !l) {
        return bad(format!(
            "this {prog} was built without Zenoh, so host {name:?} cannot reach the agents on other hosts: build it with `cargo build --release --features executor/zenoh`",
            prog = crate::installed::program()
        ));
    }
    let Some(start_ms) = req.start_at_unix_ms else {
        return bad(format!(
            "--host {name:?} needs --start-at-unix-ms: every host must start the run at the same instant, e.g. `--start-at-unix-ms $(( $(date +%s%3N) + 5000 ))` on all of them"
        ));
    };
    let t0_ns = channels::shared_clock::monotonic_of_realtime(start_ms * 1_000_000);
    let local_n = local.iter().filter(|l| **l).count() as i64;
    let lead_ns = 300_000_000 + 100_000_000 * local_n;
    let ahead_ns = t0_ns - crate::rt::monotonic_ns();
    if ahead_ns < lead_ns {
        return bad(format!(
            "--start-at-unix-ms {start_ms} is {:.0} ms ahead, but this host needs at least {} ms to start its agents: choose a later start",
            ahead_ns as f64 / 1e6,
            lead_ns / 1_000_000
        ));
    }
    let run_key = match &req.run_key {
        Some(k) => k.clone(),
        None => {
            let stem: String = scenario_name
                .chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' {
                        c
                    } else {
                        '_'
                    }
                })
                .take(40)
                .collect();
            format!("{stem}-{start_ms}")
        }
    };
    let bridge = (local.iter().any(|l| !l)).then(|| {
        let stats = work.join(format!("bridge-{name}.json"));
        vec![
            "--scenario".into(),
            effective.as_os_str().to_owned(),
            "--host".into(),
            name.into(),
            "--run-key".into(),
            run_key.into(),
            "--stats".into(),
            stats.into_os_string(),
        ]
    });
    Ok(Some(launcher::HostLaunch {
        local,
        t0_ns: Some(t0_ns),
        bridge,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kills_are_checked_against_the_agents_and_the_duration() {
        let kill = |agent, at_s| KillSpec { agent, at_s };
        let ok = kill_in_run(&kill(0, 0.0), (3, 0), 10.0, "s").unwrap();
        assert_eq!((ok.agent, ok.at_ns), (0, 0));
        assert_eq!(
            kill_in_run(&kill(2, 1.25), (3, 0), 10.0, "s")
                .unwrap()
                .at_ns,
            1_250_000_000
        );
        for (agent, at_s) in [(3, 1.0), (1, 10.0), (1, -0.001)] {
            let e = kill_in_run(&kill(agent, at_s), (3, 0), 10.0, "s").unwrap_err();
            assert!(e.0.starts_with(&format!("--kill {agent}@{at_s}:")), "{e}");
        }
    }
}
