//! One agent as a real-time OS process: `phalanx agent ...`, started by the launcher.
//!
//! Start-up (may allocate): parse the same scenario as the launcher, pick its model in
//! the registry, take its share in the run ([`crate::run_dir::DomainShare`]: before any
//! iceoryx2 node or file of the run; an agent whose launcher is already dead, or whose run
//! its last process already removed, creates nothing, writes its empty records and exits
//! 0), open the iceoryx2 publisher and inbox, reserve every record ring, pin to
//! the core, switch to SCHED_FIFO, lock and pre-fault memory. Then the loop, which
//! allocates nothing: sleep until `t0 + kT + eps_i` on CLOCK_MONOTONIC with
//! TIMER_ABSTIME and run one sample of [`agents::runner::Runner`], the same sample loop
//! the simulator runs (drain, step, publish in place, hold the input on the plant,
//! record, overrun policy), over [`process::transport::IpcTransport`] and the wall
//! clock. At the end (duration reached, SIGTERM, SIGINT, SIGHUP, or its launcher gone)
//! it writes its records and exits; with its launcher gone, however it ends, the last
//! process of the run to leave removes the run's files. A stop signal or the launcher's
//! death is seen within about a period from the first instant: during the set-up (which
//! the launcher watch interrupts, [`crate::launcher_watch`]; the agent then says why it
//! stopped and writes its empty records) and during the wait for the first release.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use agents::replay::Recording;
use agents::run_records::AgentInfo;
use agents::runner::{Next, Runner, RunnerConfig, RunnerStats};
use anyhow::Context;
use channels::{AgentPublisher, Clock, Domain, EdgeConfig, Inbox, InboxConfig};
use latency_tools::AgentRecorder;

use crate::agent_file::{AgentFile, EdgeTotals, LateUse};
use crate::agent_log::{LogFlusher, RecordLog};
use crate::launcher_watch::{LauncherGone, LauncherWatch};
use crate::process::resume::{self, Saved};
use crate::process::schedule_log::{self, ScheduleLog};
use crate::process::sink::{LiveTable, RingSink};
use crate::process::transport::{IpcTransport, WallClock};
use crate::registry::{Executable, ProcessScenario};
use crate::run_dir::{DomainShare, ShareError};
use crate::{rt, scenario_file};

/// Samples one record ring holds: 8 s at 1 kHz, far more than a host stall, while the
/// flusher empties it every [`FLUSH_EVERY`].
const RING_SAMPLES: usize = 8192;

/// How often the flusher thread appends the rings to the record files.
const FLUSH_EVERY: std::time::Duration = std::time::Duration::from_millis(100);

/// How far a packet's stamp may lie ahead of the receiver's clock before it is rejected
/// (by an agent's inbox, and by a bridge for the agents behind it).
pub(crate) const FUTURE_TOLERANCE_NS: i64 = 2_000_000;

/// Arguments the launcher passes to each agent process.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// The effective scenario file of the run (written by the launcher).
    #[arg(long)]
    pub scenario: PathBuf,
    #[command(flatten)]
    pub overrides: crate::request::OverrideArgs,
    /// This agent's index.
    #[arg(long)]
    pub id: usize,
    /// The run's iceoryx2 domain.
    #[arg(long)]
    pub run_id: String,
    /// Common start instant, CLOCK_MONOTONIC ns.
    #[arg(long)]
    pub t0_ns: i64,
    /// Sample offset eps_i, ns.
    #[arg(long)]
    pub offset_ns: i64,
    #[arg(long)]
    pub core: usize,
    /// SCHED_FIFO priority (0: stay SCHED_OTHER).
    #[arg(long)]
    pub priority: u32,
    #[arg(long, value_enum)]
    pub plant_clock: PlantClockArg,
    /// Where to write this agent's records: `<out>.samples`, `<out>.packets`, `<out>.ages`,
    /// `<out>.schedule` (logs that survive a crash) and `<out>.info` (written at a clean
    /// exit).
    #[arg(long)]
    pub out: PathBuf,
    /// Resume at this sample index (a restarted agent).
    #[arg(long, default_value_t = 0)]
    pub start_k: u64,
    /// Resume from the body this agent last published, saved by the launcher (a
    /// restarted agent: [`agents::agent::Model::resume`]).
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// The launcher's pid: the agent stops when the launcher dies.
    #[arg(long)]
    pub launcher_pid: u32,
    /// Wake this many µs before each release, bring what the sample touches into the
    /// caches, then wait on the clock for the release itself (0: sleep until the release).
    #[arg(long, default_value_t = 0)]
    pub warm_us: u32,
}

pub use crate::agent_file::log_paths;
pub use crate::request::PlantClockArg;

/// Resident set size of this process, kB (0 if /proc is unreadable).
pub fn rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .nth(1)
                .and_then(|p| p.parse::<u64>().ok())
        })
        .map_or(0, |pages| pages * 4)
}

/// Peak resident set size of this process since it started or since
/// [`reset_peak_rss`], kB (`VmHWM`; 0 if /proc is unreadable).
pub fn peak_rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
            line.split_whitespace().nth(1)?.parse().ok()
        })
        .unwrap_or(0)
}

/// Starts [`peak_rss_kb`] again from the current resident set (`/proc/self/clear_refs`,
/// value 5); false if the kernel refused.
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", b"5").is_ok()
}

fn set_stdout_nonblocking() {
    // SAFETY: fcntl on our own stdout.
    unsafe {
        let flags = libc::fcntl(1, libc::F_GETFL);
        if flags >= 0 {
            libc::fcntl(1, libc::F_SETFL, flags | libc::O_NONBLOCK);
        }
    }
}

/// What the loop left for the agent file.
struct Looped {
    launcher_gone: Option<LauncherGone>,
    /// Time from the early wakes of `--warm-us` to their releases, summed, ns.
    warm_ns: u64,
    loop_cpu_ns: u64,
    process_cpu_ns: u64,
    rss_start_kb: u64,
    rss_end_kb: u64,
}

/// One agent process of model `M`: take its share in the run, set up, loop, hand the
/// records over, and, when its launcher is gone, remove the run's files if it is the last
/// process of the run to leave ([`DomainShare`] has the protocol).
pub fn run_model<M: Executable>(
    st: &scenario_file::ScenarioText,
    args: &Args,
) -> anyhow::Result<()> {
    let stop = crate::signals::stop_flag();
    let mut watch = LauncherWatch::start(args.launcher_pid).context("watching the launcher")?;
    let sc = M::process(st, &args.overrides.overrides())?;
    let id = args.id;
    let n = sc.model.agents();
    anyhow::ensure!(
        id < n,
        "agent {id} does not exist: the scenario has agents 0..{}",
        n - 1
    );
    // The share comes before any iceoryx2 node or file of the run.
    let share = match DomainShare::take(&args.run_id) {
        Ok(share) => Some(share),
        Err(e @ ShareError::Removed { .. }) => {
            let Some(gone) = watch.check_now(rt::monotonic_ns()) else {
                anyhow::bail!(
                    "agent {id}: {e}, but its launcher (pid {}) still runs: was the directory removed by hand? Start the run again",
                    args.launcher_pid
                );
            };
            errln!(
                "agent {id}: its launcher (pid {}) died and the last process of the run left: {e}; it ran no sample and created nothing of the run",
                args.launcher_pid
            );
            return unstarted::<M>(&sc, args, Some(gone));
        }
        Err(e) => {
            errln!("warning: agent {id}: no share in the run's domain: {e}");
            None
        }
    };
    if let Some(gone) = watch.check_now(rt::monotonic_ns()) {
        errln!(
            "agent {id}: its launcher (pid {}) died before it started: it ran no sample and created nothing of the run",
            args.launcher_pid
        );
        let written = unstarted::<M>(&sc, args, Some(gone));
        leave(share, args, &mut watch);
        return written;
    }
    let result = run_started::<M>(&sc, args, stop, &mut watch);
    // Every iceoryx2 object of the agent is dropped by now.
    leave(share, args, &mut watch);
    result
}

/// Gives the share up. A dead launcher cleans nothing up: the last process of the run to
/// leave does (asked of the kernel now, so that a death the loop did not see counts too).
fn leave(share: Option<DomainShare>, args: &Args, watch: &mut LauncherWatch) {
    if watch.check_now(rt::monotonic_ns()).is_some() && share.is_some_and(DomainShare::leave_last) {
        errln!(
            "agent {}: the last process of run {} removed its files",
            args.id,
            args.run_id
        );
    }
}

/// The exit file and (empty) record logs of an agent that ran no sample (its launcher
/// died, or a stop signal came, before it started), so that `phalanx report` counts it.
fn unstarted<M: Executable>(
    sc: &ProcessScenario<M>,
    args: &Args,
    gone: Option<LauncherGone>,
) -> anyhow::Result<()> {
    let (sink, flusher) = open_logs::<M>(sc, args, None)?;
    drop(sink);
    flusher.finish()?;
    let rss = rss_kb();
    let looped = Looped {
        launcher_gone: gone,
        warm_ns: 0,
        loop_cpu_ns: 0,
        process_cpu_ns: 0,
        rss_start_kb: rss,
        rss_end_kb: rss,
    };
    let edges = sc
        .model
        .neighbours(args.id)
        .iter()
        .map(|&j| EdgeTotals {
            from: j as u32,
            ..EdgeTotals::default()
        })
        .collect();
    let file = agent_file(
        sc,
        args,
        &RunnerStats::default(),
        looped,
        edges,
        0,
        (vec![], None),
    );
    crate::agent_file::write_agent_file(&log_paths(&args.out)[3], &file)
}

/// What the agent file says of this incarnation; `(warnings, priority)` are what its
/// real-time setup reported.
fn agent_file<M: Executable>(
    sc: &ProcessScenario<M>,
    args: &Args,
    stats: &RunnerStats,
    looped: Looped,
    edges: Vec<EdgeTotals>,
    records_lost: u64,
    (warnings, priority): (Vec<String>, Option<u32>),
) -> AgentFile {
    let id = args.id;
    AgentFile {
        info: AgentInfo {
            id: id as u32,
            depth: sc.depth[id],
            horizon: sc.horizon[id],
            offset_ns: args.offset_ns,
            core: Some(args.core as u32),
            pid: Some(std::process::id()),
            priority,
        },
        edges,
        skipped_releases: stats.skipped_releases,
        stopped_by_overrun: stats.stopped_by_overrun,
        samples_taken: stats.samples_taken,
        loop_cpu_ns: looped.loop_cpu_ns,
        warm_ns: looped.warm_ns,
        process_cpu_ns: looped.process_cpu_ns,
        rss_start_kb: looped.rss_start_kb,
        rss_end_kb: looped.rss_end_kb,
        records_lost,
        late_packets: Vec::new(),
        warnings,
        launcher_gone: looped.launcher_gone,
    }
}

/// What the agent's set-up made; the ports come before the node, so that they are
/// dropped first.
struct SetUp<M: Executable> {
    transport: Recording<IpcTransport<M::Body>>,
    _node: iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
    sink: RingSink<M>,
    flusher: LogFlusher,
    saved: Option<Saved<M::Body>>,
}

/// The agent's iceoryx2 node and ports, its record rings and the body it resumes from.
fn set_up<M: Executable>(sc: &ProcessScenario<M>, args: &Args) -> anyhow::Result<SetUp<M>> {
    let domain = Domain::new(&args.run_id)?;
    let node = domain.node(&format!("agent{}", args.id))?;
    let transport = open_transport(sc, args, &node)?;
    let saved = args
        .resume
        .as_deref()
        .map(resume::read::<M::Body>)
        .transpose()?;
    let resumed_from = saved.as_ref().map(|s| s.sample_index);
    let (sink, flusher) = open_logs::<M>(sc, args, resumed_from)?;
    let neighbours = sc.model.neighbours(args.id).len();
    Ok(SetUp {
        transport: Recording::new(transport, neighbours),
        _node: node,
        sink,
        flusher,
        saved,
    })
}

/// A set-up that failed because the agent had to stop is no failure of the agent: its
/// launcher died, or a stop signal came, and either interrupts a set-up that waits
/// ([`crate::launcher_watch`]). It says so and writes its empty records, as an agent that
/// never started does. Any other failure stays one.
fn cut_short<M: Executable>(
    sc: &ProcessScenario<M>,
    args: &Args,
    watch: &mut LauncherWatch,
    error: anyhow::Error,
) -> anyhow::Result<()> {
    let gone = watch.check_now(rt::monotonic_ns());
    let why = if gone.is_some() {
        format!("its launcher (pid {}) died", args.launcher_pid)
    } else if crate::signals::stop_requested() {
        format!("stopped by {}", crate::signals::received_name())
    } else {
        return Err(error);
    };
    errln!(
        "agent {}: {why} while it was setting up, which ended with: {error:#}; it ran no sample",
        args.id
    );
    unstarted::<M>(sc, args, gone)
}

/// The agent with its iceoryx2 node: set up, loop, write the records. Its node and ports
/// are dropped when it returns.
fn run_started<M: Executable>(
    sc: &ProcessScenario<M>,
    args: &Args,
    stop: &AtomicBool,
    watch: &mut LauncherWatch,
) -> anyhow::Result<()> {
    let id = args.id;
    let mut made = match set_up::<M>(sc, args) {
        Ok(made) => made,
        Err(e) => return cut_short::<M>(sc, args, watch, e),
    };
    let mut runner = start_runner(sc, args, made.saved.as_ref());
    let setup = realtime_setup(args);
    set_stdout_nonblocking();
    made.transport.inner.publisher.update_connections();
    if let Err(e) = made.transport.inner.publisher.loan_ahead() {
        errln!("warning: agent {id}: no sample loaned ahead of the first release: {e}");
    }
    let looped = drive(
        &mut runner,
        &mut made.transport,
        &mut made.sink,
        (sc.duration_ns, sc.model.period_ns()),
        args,
        stop,
        watch,
    );
    let stats = *runner.stats();
    let edges = edge_totals(&made.transport.inner.inbox, sc.model.neighbours(id));
    let lost =
        made.sink.lost + made.sink.schedule.lost + made.transport.inner.inbox.records_skipped();
    let late: u64 = edges.iter().map(|e| e.late).sum();
    let mut file = agent_file(sc, args, &stats, looped, edges, lost, setup);
    file.late_packets = late_uses(
        &made.transport.inner.inbox,
        args.offset_ns,
        sc.model.period_ns(),
    );
    if let Some(first) = file.late_packets.first() {
        let w = format!(
            "agent {id}: {late} packet(s) came after the sample they were due at (a host stall: the sender published later than its allowance; across hosts also the network's own latency); the first, agent {}'s sample {}, was due at sample {} and used at {}: from there this run differs from `simulate`",
            first.from, first.sender_sample, first.due_sample, first.used_sample
        );
        file.warnings.push(w);
    }
    if let Some(gone) = &file.launcher_gone {
        errln!("agent {id}: {}", gone.describe());
    }
    if let Some(t) = stats.safe_stop_since_ns {
        errln!(
            "agent {id}: stopped safely (its safe input) from t = {:.3} s: the data of its neighbours ran out",
            t as f64 * 1e-9
        );
    }
    drop(made.sink);
    made.flusher.finish()?;
    crate::agent_file::write_agent_file(&log_paths(&args.out)[3], &file)?;
    if stats.stopped_by_overrun {
        anyhow::bail!("agent {id}: stopped after a deadline miss (executor.overrun = \"stop\")");
    }
    Ok(())
}

/// The publisher and the inbox (with each edge's delay and loss model) of this agent.
fn open_transport<M: Executable>(
    sc: &ProcessScenario<M>,
    args: &Args,
    node: &iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>,
) -> anyhow::Result<IpcTransport<M::Body>> {
    let (id, n) = (args.id, sc.model.agents());
    let clock = Clock::from_t0(args.t0_ns);
    let mut publisher = AgentPublisher::<M::Body>::create(node, id as u32, n as u32, clock)?;
    publisher.set_notify(false);
    let neighbours: Vec<u32> = sc.model.neighbours(id).iter().map(|&j| j as u32).collect();
    let edges = neighbours
        .iter()
        .map(|&j| EdgeConfig {
            from: j,
            link: sc
                .links
                .iter()
                .find(|l| l.0 == j as usize && l.1 == id)
                .map(|l| l.2)
                .unwrap_or(agents::network::LinkModel::IDEAL),
            publish_ns: sc.publish_ns[j as usize],
            period_ns: Some(sc.model.period_ns()),
        })
        .collect();
    let inbox = Inbox::<M::Body>::create(
        node,
        &InboxConfig {
            agent: id as u32,
            n_agents: n as u32,
            edges,
            seed: sc.network_seed,
            bound_ns: sc.bound_ns,
            in_flight: sc.in_flight,
            future_tolerance_ns: FUTURE_TOLERANCE_NS,
        },
    )?;
    Ok(IpcTransport::new(inbox, publisher, neighbours))
}

/// The record rings and the schedule (emptied by the flusher thread every
/// [`FLUSH_EVERY`], so the memory an agent locks does not grow with the run) and the live
/// rows, which the same thread aggregates into the live table's status line.
/// `resumed_from`: the sample of the body a restarted agent resumes from.
fn open_logs<M: Executable>(
    sc: &ProcessScenario<M>,
    args: &Args,
    resumed_from: Option<u64>,
) -> anyhow::Result<(RingSink<M>, LogFlusher)> {
    let id = args.id;
    let parents = sc.model.neighbours(id);
    let total = (sc.duration_ns / sc.model.period_ns() + 2) as usize;
    let [samples_path, packets_path, ages_path, _] = log_paths(&args.out);
    let ring = total.min(RING_SAMPLES);
    let samples = RecordLog::<agents::runner::Logged<M::Record>>::create(&samples_path, ring)?;
    let packets = RecordLog::create(&packets_path, ring * parents.len() * 3 + 16)?;
    let ages = RecordLog::create(&ages_path, ring * parents.len() + 16)?;
    let live = RecordLog::in_memory(&format!("agent {id}'s live table"), ring)?;
    let head = schedule_log::header(&sc.model, id, args.offset_ns, (args.start_k, resumed_from));
    let schedule = ScheduleLog::create(&args.out, &head, ring)?;
    let neighbours: Vec<u32> = parents.iter().map(|&j| j as u32).collect();
    let recorder = AgentRecorder::new(id as u32, &neighbours, sc.late, sc.bound_ns);
    let mut table = LiveTable::new(live.ring(), recorder, id);
    let flusher = LogFlusher::start(
        vec![samples.ring(), packets.ring(), ages.ring(), schedule.ring()],
        FLUSH_EVERY,
        move || table.tick(),
    )?;
    Ok((
        RingSink::new(samples, packets, ages, live, schedule),
        flusher,
    ))
}

/// The runner of this agent: from the start, or resumed from its saved body.
fn start_runner<'m, M: Executable>(
    sc: &'m ProcessScenario<M>,
    args: &Args,
    saved: Option<&Saved<M::Body>>,
) -> Runner<'m, M> {
    let cfg = RunnerConfig {
        id: args.id,
        offset_ns: args.offset_ns,
        deadline_ns: sc.deadline_ns,
        overrun: sc.overrun,
        plant_clock: args.plant_clock.into(),
        bound_ns: sc.bound_ns,
    };
    match saved {
        None => Runner::new(&sc.model, cfg),
        Some(s) => Runner::resume(&sc.model, cfg, args.start_k, &s.stamped()),
    }
}

/// Pin, FIFO, lock, pre-fault; returns what did not work and the priority obtained.
fn realtime_setup(args: &Args) -> (Vec<String>, Option<u32>) {
    let id = args.id;
    let mut warnings = Vec::new();
    if let Err(e) = rt::pin_to_core(args.core) {
        warnings.push(format!("agent {id}: not pinned to core {}: {e}", args.core));
    }
    let priority = if args.priority == 0 {
        None
    } else {
        match rt::set_fifo(args.priority) {
            Ok(g) => Some(g.priority),
            Err(e) => {
                warnings.push(format!("agent {id}: running SCHED_OTHER: {e}"));
                None
            }
        }
    };
    if let Err(e) = rt::lock_memory() {
        warnings.push(format!("agent {id}: memory not locked: {e}"));
    }
    rt::prefault_stack(256 * 1024);
    for w in &warnings {
        errln!("warning: {w}");
    }
    (warnings, priority)
}

/// The real-time loop: sleep until each release on absolute time and run the sample
/// (which loans the next one ahead); until the run's end (`duration_ns`), a stop signal,
/// the overrun policy or the launcher's death. A wait longer than a period (`period_ns`:
/// the first release) looks at the stop flag and the launcher at least once a period and
/// whenever a signal interrupts it. The status line of the live table is the flusher
/// thread's work.
fn drive<M: Executable>(
    runner: &mut Runner<'_, M>,
    transport: &mut Recording<IpcTransport<M::Body>>,
    sink: &mut RingSink<M>,
    (duration_ns, period_ns): (i64, i64),
    args: &Args,
    stop: &AtomicBool,
    watch: &mut LauncherWatch,
) -> Looped {
    let id = args.id;
    // The reads' cost as a check sample pays it: cold, after sleeps of a period (the
    // longer the sleep, the colder; at most 20 ms), as many (up to 16) as the wait for the
    // first release leaves room for with 10 ms to spare; none (hot reads) for an agent
    // that restarts at once. The launcher and the stop flag are looked at after each.
    let sleep_ns = period_ns.clamp(1, 20_000_000);
    let room_ns = args.t0_ns + runner.release_ns(args.start_k) - rt::monotonic_ns() - 10_000_000;
    let rounds = (room_ns.max(0) / sleep_ns).min(16) as usize;
    let mut launcher_gone = None;
    let read_bias_ns = rt::thread_read_bias_ns(rounds, sleep_ns, || {
        launcher_gone = watch.check(rt::monotonic_ns());
        launcher_gone.is_some() || stop.load(Ordering::Relaxed)
    });
    let clock = WallClock {
        t0_ns: args.t0_ns,
        read_bias_ns,
    };
    let mut k = args.start_k;
    // The warm-ups' time from the early wake to the release, summed, ns.
    let mut warm_ns = 0u64;
    let rss_start_kb = rss_kb();
    let loop_cpu_start = rt::thread_cpu_ns();
    let process_cpu_start = rt::process_cpu_ns();
    if launcher_gone.is_none() {
        launcher_gone = watch.check(rt::monotonic_ns());
    }
    while launcher_gone.is_none() {
        let t_rel = runner.release_ns(k);
        if t_rel >= duration_ns || stop.load(Ordering::Relaxed) {
            break;
        }
        let release = args.t0_ns + t_rel;
        let lead_ns = i64::from(args.warm_us) * 1_000;
        let woke = rt::sleep_until_checking(release - lead_ns, period_ns, || {
            launcher_gone = watch.check(rt::monotonic_ns());
            launcher_gone.is_some() || stop.load(Ordering::Relaxed)
        });
        let Some(mut wake) = woke else { break };
        if lead_ns > 0 {
            runner.warm(transport);
            // Bounded: the wait ends at the release, at most `lead_ns` after waking.
            while wake < release {
                std::hint::spin_loop();
                wake = rt::monotonic_ns();
            }
            warm_ns += (wake - woke.unwrap_or(wake)).max(0) as u64;
        }
        // An orphan stops before its sample: nobody collects it, and it runs at FIFO.
        launcher_gone = watch.check(wake);
        if launcher_gone.is_some() {
            break;
        }
        let sampled = k;
        let next = runner.sample(k, wake - args.t0_ns, transport, &clock, sink);
        sink.schedule.row(&transport.used, transport.body_hash);
        match next {
            Next::Sample {
                k: next,
                publish_error,
            } => {
                if let Some(e) = publish_error {
                    errln!("warning: agent {id}: sample {sampled} not published: {e}");
                }
                k = next;
            }
            Next::Stop => break,
        }
        if let Some(e) = transport.inner.loan_ahead_error.take() {
            errln!("warning: agent {id}: sample {k}: no sample loaned ahead: {e}");
        }
    }
    Looped {
        launcher_gone,
        warm_ns,
        loop_cpu_ns: rt::thread_cpu_ns() - loop_cpu_start,
        process_cpu_ns: rt::process_cpu_ns() - process_cpu_start,
        rss_start_kb,
        rss_end_kb: rss_kb(),
    }
}

/// The inbox's first late packets in this agent's sample indices (`offset_ns` eps_i,
/// period T): due at its first sample at or after the packet's logical instant.
fn late_uses<B: agents::agent::Body>(
    inbox: &Inbox<B>,
    offset_ns: i64,
    period: i64,
) -> Vec<LateUse> {
    let sample_at_or_after = |t_ns| agents::sim::first_sample_from(t_ns, offset_ns, period);
    inbox
        .late_packets()
        .map(|l| LateUse {
            from: l.from,
            sender_sample: l.sample_index,
            due_sample: sample_at_or_after(l.visible_ns),
            used_sample: sample_at_or_after(l.used_at_ns),
        })
        .collect()
}

/// The totals of every incoming edge, from the inbox.
fn edge_totals<B: agents::agent::Body>(inbox: &Inbox<B>, neighbours: &[usize]) -> Vec<EdgeTotals> {
    neighbours
        .iter()
        .map(|&j| {
            let c = inbox.counters(j as u32).unwrap_or_default();
            EdgeTotals {
                from: j as u32,
                received: c.received,
                delivered: c.delivered,
                dropped: c.dropped,
                forced: c.forced,
                lost: c.lost,
                rejected: c.rejected_total(),
                late: c.late,
            }
        })
        .collect()
}
