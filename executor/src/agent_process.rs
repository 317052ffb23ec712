//! One agent as a real-time OS process: `phalanx agent ...`, started by the launcher.
//!
//! Start-up (may allocate): parse the same scenario as the launcher, open the iceoryx2
//! publisher and inbox, reserve every record buffer, pin to the core, switch to
//! SCHED_FIFO, lock and pre-fault memory. Then the loop, which allocates nothing: sleep
//! until `t0 + kT + eps_i` on CLOCK_MONOTONIC with TIMER_ABSTIME, drain packets, run the
//! controller, publish in place, advance the plant, record. At the end (duration reached,
//! SIGTERM, SIGINT, SIGHUP, or its launcher gone) it writes its records and exits.

use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use agents::controller::Controller;
use agents::instrument::ThreadCpuClock;
use agents::model::{Input, State, zoh_step};
use agents::packet::{PacketView, UnicycleBody};
use agents::plan::Plan;
use agents::record::{AgeRecord, AgentInfo, LoopPhases, PacketRecord, SampleRecord};
use agents::scenario::{OverrunPolicy, PlantClock};
use anyhow::Context;
use channels::{AgentPublisher, Clock, Domain, EdgeConfig, Inbox, InboxConfig, Stamp};
use latency_tools::AgentRecorder;

use crate::launcher_watch::LauncherWatch;
use crate::record_log::{LogFlusher, RecordLog};
use crate::records_io::{AgentFile, EdgeTotals};
use crate::{rt, scenario_file};

/// Most parents one agent may have (the inbox views live on the stack).
pub const MAX_PARENTS: usize = 16;

/// Samples one record ring holds: 8 s at 1 kHz, far more than a host stall, while the
/// flusher empties it every [`FLUSH_EVERY`].
const RING_SAMPLES: usize = 8192;

/// How often the flusher thread appends the rings to the record files.
const FLUSH_EVERY: std::time::Duration = std::time::Duration::from_millis(100);

/// How far a packet's stamp may lie ahead of the receiver's clock before it is rejected.
const FUTURE_TOLERANCE_NS: i64 = 2_000_000;

/// Arguments the launcher passes to each agent process.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// The effective scenario file of the run (written by the launcher).
    #[arg(long)]
    pub scenario: PathBuf,
    #[command(flatten)]
    pub overrides: crate::cmd::simulate::OverrideArgs,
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
    /// Where to write this agent's records: `<out>.samples`, `<out>.packets`, `<out>.ages`
    /// (logs that survive a crash) and `<out>.info` (written at a clean exit).
    #[arg(long)]
    pub out: PathBuf,
    /// Resume at this sample index (a restarted agent).
    #[arg(long, default_value_t = 0)]
    pub start_k: u64,
    /// Start from this state `x,y,phi` instead of the scenario's (a restarted agent takes
    /// the pose its robot reached).
    #[arg(long, allow_hyphen_values = true)]
    pub restore_state: Option<String>,
    /// The turn rate applied before the restart, for Psi~ (9).
    #[arg(long, allow_hyphen_values = true)]
    pub restore_w: Option<f64>,
    /// The launcher's pid: the agent stops when the launcher dies.
    #[arg(long)]
    pub launcher_pid: u32,
}

/// The paths of an agent incarnation's files.
pub fn log_paths(out: &std::path::Path) -> [PathBuf; 4] {
    ["samples", "packets", "ages", "info"].map(|ext| {
        let mut p = out.as_os_str().to_owned();
        p.push(".");
        p.push(ext);
        PathBuf::from(p)
    })
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlantClockArg {
    Ideal,
    Wall,
}

impl From<PlantClockArg> for PlantClock {
    fn from(c: PlantClockArg) -> PlantClock {
        match c {
            PlantClockArg::Ideal => PlantClock::Ideal,
            PlantClockArg::Wall => PlantClock::Wall,
        }
    }
}

impl From<PlantClock> for PlantClockArg {
    fn from(c: PlantClock) -> PlantClockArg {
        match c {
            PlantClock::Ideal => PlantClockArg::Ideal,
            PlantClock::Wall => PlantClockArg::Wall,
        }
    }
}

/// The plant this process integrates: no robot, an exact unicycle.
///
/// With the ideal clock it advances one exact ZOH step of T per sample index (also over
/// skipped releases, with the input it holds); with the wall clock the input is held from
/// its actual publish instant, so lateness and compute time act on it as on a robot.
struct Plant {
    clock: PlantClock,
    x: State,
    held: Input,
    /// Ideal clock: the sample index the state is at. Wall clock: unused.
    k: u64,
    /// Wall clock: the monotonic instant the state is at.
    since_ns: i64,
    l: f64,
    period_s: f64,
    mismatch: [f64; 2],
}

impl Plant {
    fn advance(&mut self, tau_s: f64) {
        let u = Input::new(
            self.held.v * self.mismatch[0],
            self.held.w * self.mismatch[1],
        );
        self.x = zoh_step(self.x, u, tau_s, self.l);
    }

    /// The state at sample `k`, woken at `wake_ns`.
    fn measure(&mut self, k: u64, wake_ns: i64) -> State {
        match self.clock {
            PlantClock::Ideal => {
                while self.k < k {
                    self.advance(self.period_s);
                    self.k += 1;
                }
            }
            PlantClock::Wall => {
                if wake_ns > self.since_ns {
                    self.advance((wake_ns - self.since_ns) as f64 * 1e-9);
                    self.since_ns = wake_ns;
                }
            }
        }
        self.x
    }

    /// Input `u` of sample `k`, published at `publish_ns`, takes effect.
    fn apply(&mut self, k: u64, u: Input, publish_ns: i64) {
        if self.clock == PlantClock::Wall {
            self.measure(k, publish_ns);
        }
        self.held = u;
    }
}

/// Writes a status line for the launcher's live table without allocating; drops it if
/// the pipe is full (the loop never blocks on the launcher).
fn status_line(buf: &mut [u8; 256], id: usize, k: u64, misses: u64, rec: &AgentRecorder) {
    let snap = rec.snapshot();
    let mut cursor = std::io::Cursor::new(&mut buf[..]);
    let _ = writeln!(
        cursor,
        "status {id} {k} {misses} {} {} {} {}",
        snap.lateness_p99_ns, snap.age_max_ns, snap.cpu_total_p99_ns, snap.compute_wall_p99_ns
    );
    let n = cursor.position() as usize;
    // SAFETY: fd 1 is our stdout (a pipe the launcher reads, set non-blocking at start).
    unsafe { libc::write(1, buf.as_ptr().cast(), n) };
}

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

fn set_stdout_nonblocking() {
    // SAFETY: fcntl on our own stdout.
    unsafe {
        let flags = libc::fcntl(1, libc::F_GETFL);
        if flags >= 0 {
            libc::fcntl(1, libc::F_SETFL, flags | libc::O_NONBLOCK);
        }
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    crate::signals::install(&stop)?;
    let mut watch = LauncherWatch::start(args.launcher_pid).context("watching the launcher")?;
    let st = scenario_file::read(Some(&args.scenario))?;
    let scenario = scenario_file::parse(&st, &args.overrides.overrides())?;
    let plan: &Plan = &scenario.plan;
    let (id, n) = (args.id, plan.agents());
    anyhow::ensure!(
        id < n,
        "agent {id} does not exist: the scenario has agents 0..{}",
        n - 1
    );
    let parents = plan.topology.parents(id).to_vec();
    anyhow::ensure!(
        parents.len() <= MAX_PARENTS,
        "agent {id} has {} parents, above the {MAX_PARENTS} an agent process supports",
        parents.len()
    );

    // Transport.
    let domain = Domain::new(&args.run_id)?;
    let node = domain.node(&format!("agent{id}"))?;
    let share = crate::run_dir::DomainShare::take(&args.run_id)
        .inspect_err(|e| errln!("warning: agent {id}: no share in the run's domain: {e}"))
        .ok();
    let clock = Clock::from_t0(args.t0_ns);
    let mut publisher = AgentPublisher::<UnicycleBody>::create(&node, id as u32, n as u32, clock)?;
    publisher.set_notify(false);
    let edges = parents
        .iter()
        .map(|&(j, _)| EdgeConfig {
            from: j as u32,
            link: scenario
                .network
                .links
                .iter()
                .find(|l| l.0 == j && l.1 == id)
                .map(|l| l.2)
                .unwrap_or(agents::network::LinkModel::IDEAL),
        })
        .collect();
    let mut inbox = Inbox::<UnicycleBody>::create(
        &node,
        &InboxConfig {
            agent: id as u32,
            n_agents: n as u32,
            edges,
            seed: scenario.network.seed,
            bound_ns: plan.bound_ns(),
            in_flight: plan.m + 4,
            future_tolerance_ns: FUTURE_TOLERANCE_NS,
        },
    )?;

    // Control and recording, all reserved now.
    let mut controller = Controller::new(plan, id);
    let period = plan.period_ns;
    let total = (scenario.duration_ns / period + 2) as usize;
    let [samples_path, packets_path, ages_path, info_path] = log_paths(&args.out);
    // Rings, not whole-run buffers: the flusher empties them to the files every
    // FLUSH_EVERY, so the memory an agent locks does not grow with the run.
    let ring = total.min(RING_SAMPLES);
    let mut samples_log = RecordLog::<SampleRecord>::create(&samples_path, ring)?;
    let mut packets_log =
        RecordLog::<PacketRecord>::create(&packets_path, ring * parents.len() * 3 + 16)?;
    let mut ages_log = RecordLog::<AgeRecord>::create(&ages_path, ring * parents.len() + 16)?;
    let flusher = LogFlusher::start(
        vec![samples_log.ring(), packets_log.ring(), ages_log.ring()],
        FLUSH_EVERY,
    )?;
    // The inbox appends here; each sample moves them into the log (no allocation).
    let mut packet_buf: Vec<PacketRecord> = Vec::with_capacity(256);
    let mut safe_stop_since: Option<i64> = None;
    let neighbours: Vec<u32> = parents.iter().map(|&(j, _)| j as u32).collect();
    let classes = latency_tools::LateClasses {
        late_ns: scenario.late.late_ns as u64,
        too_late_ns: scenario.late.too_late_ns as u64,
    };
    let mut live = AgentRecorder::new(id as u32, &neighbours, classes, plan.bound_ns());
    let initial = match &args.restore_state {
        None => scenario.initial[id],
        Some(text) => {
            let v: Vec<f64> = text
                .split(',')
                .filter_map(|x| x.trim().parse().ok())
                .collect();
            anyhow::ensure!(
                v.len() == 3 && v.iter().all(|x| x.is_finite()),
                "--restore-state {text}: give three finite numbers x,y,phi"
            );
            State::new(v[0], v[1], v[2])
        }
    };
    if let Some(w) = args.restore_w {
        controller.restore_turn_rate(w);
    }
    let mut plant = Plant {
        clock: args.plant_clock.into(),
        x: initial,
        held: Input::ZERO,
        k: args.start_k,
        since_ns: args.t0_ns,
        l: plan.law.l,
        period_s: plan.law.period_s,
        mismatch: scenario.mismatch,
    };

    // Real-time setup: pin, FIFO, lock, pre-fault.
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
    set_stdout_nonblocking();
    publisher.update_connections();
    if let Err(e) = publisher.loan_ahead() {
        errln!("warning: agent {id}: no sample loaned ahead of the first release: {e}");
    }

    let deadline_ns = scenario.executor.deadline_ns;
    let policy = scenario.executor.overrun;
    let mut status_buf = [0u8; 256];
    let mut next_status_ns = args.t0_ns;
    let mut k = args.start_k;
    let rss_start_kb = rss_kb();
    let loop_cpu_start = rt::thread_cpu_ns();
    let mut samples_taken = 0u64;
    let mut records_lost = 0u64;
    let mut misses = 0u64;
    let mut skipped = 0u64;
    let mut stopped_by_overrun = false;
    let cpu = ThreadCpuClock;
    let mut last: Option<agents::controller::StepOutput> = None;
    let mut launcher_gone = watch.check(rt::monotonic_ns());
    loop {
        let t_rel = k as i64 * period + args.offset_ns;
        if t_rel >= scenario.duration_ns || stop.load(Ordering::Relaxed) || launcher_gone.is_some()
        {
            break;
        }
        let release = args.t0_ns + t_rel;
        rt::sleep_until(release);
        let wake = rt::monotonic_ns();
        // An orphan stops before its sample: nobody collects it, and it runs at FIFO.
        launcher_gone = watch.check(wake);
        if launcher_gone.is_some() {
            break;
        }
        let cpu_wake = rt::thread_cpu_ns();
        let lateness = wake - release;
        live.record_release(lateness);
        let drain_at = rt::monotonic_ns();

        inbox.drain_at(t_rel, wake - args.t0_ns, Some(&mut packet_buf));
        for r in packet_buf.drain(..) {
            records_lost += u64::from(!packets_log.push(r));
        }
        let views: [Option<PacketView<'_>>; MAX_PARENTS] = std::array::from_fn(|slot| {
            parents
                .get(slot)
                .and_then(|&(j, _)| inbox.newest(j as u32))
                .map(|s| s.view())
        });
        for (slot, &(j, _)) in parents.iter().enumerate() {
            if let Some(v) = &views[slot] {
                let age_ns = t_rel - v.sample_ns;
                records_lost += u64::from(!ages_log.push(AgeRecord {
                    to: id as u32,
                    from: j as u32,
                    t_ns: t_rel,
                    age_ns,
                }));
                live.record_age(j as u32, age_ns);
            }
        }
        let x = plant.measure(k, wake);
        let stamp = Stamp {
            sample_index: k,
            sample_ns: t_rel,
            send_ns: None,
        };
        let (mut step_at, mut step_end) = (0, 0);
        let published = publisher.publish(&stamp, |body| {
            body.fill(plan.mode, |slots| {
                step_at = rt::monotonic_ns();
                let out = controller.step(k, t_rel, x, &views[..parents.len()], slots, &cpu);
                step_end = rt::monotonic_ns();
                last = Some(out);
                out.meta
            })
            .map(drop)
        });
        let publish = rt::monotonic_ns();
        let out = last.take().expect("the controller ran inside publish");
        if let Err(e) = published {
            errln!("warning: agent {id}: sample {k} not published: {e}");
        }
        // The next sample's loan, while iceoryx2's memory is warm from this send.
        if let Err(e) = publisher.loan_ahead() {
            errln!(
                "warning: agent {id}: sample {}: no sample loaned ahead: {e}",
                k + 1
            );
        }
        let plant_at = rt::monotonic_ns();
        plant.apply(k, out.input, publish);
        let records_at = rt::monotonic_ns();

        let compute_wall = (publish - wake).max(0) as u64;
        let deadline_miss = publish - release > deadline_ns;
        misses += u64::from(deadline_miss);
        samples_taken += 1;
        let s = out.stats;
        let control_cpu = s.cpu_law_ns + s.cpu_prediction_ns + s.cpu_observer_ns;
        // Everything this sample cost the thread so far that the control code did not.
        let executor_cpu = rt::thread_cpu_ns()
            .saturating_sub(cpu_wake)
            .saturating_sub(control_cpu);
        live.record_compute(
            compute_wall,
            s.cpu_law_ns,
            s.cpu_prediction_ns,
            s.cpu_observer_ns,
            executor_cpu,
        );
        if s.safe_stop && safe_stop_since.is_none() {
            safe_stop_since = Some(t_rel);
        }
        {
            let at = [drain_at, step_at, step_end, plant_at, records_at];
            let phases = LoopPhases::since(wake, at, rt::monotonic_ns());
            records_lost += u64::from(!samples_log.push(SampleRecord {
                lateness_ns: lateness,
                compute_wall_ns: compute_wall,
                cpu_executor_ns: executor_cpu,
                deadline_miss,
                phases,
                ..out.record(id, k, t_rel, x)
            }));
        }
        if publish >= next_status_ns {
            status_line(&mut status_buf, id, k, misses, &live);
            next_status_ns = publish + 1_000_000_000;
        }

        k += 1;
        if deadline_miss {
            match policy {
                OverrunPolicy::Stop => {
                    stopped_by_overrun = true;
                    break;
                }
                // The ideal plant is virtual: a late sample changes only its timing, so
                // every sample runs and the run still reproduces the simulator.
                OverrunPolicy::Warn => {}
                OverrunPolicy::Skip if plant.clock == PlantClock::Ideal => {}
                OverrunPolicy::Skip => {
                    // Never burst: resume at the first release still ahead.
                    let now = rt::monotonic_ns() - args.t0_ns - args.offset_ns;
                    let next = now.div_euclid(period) as u64 + 1;
                    if next > k {
                        skipped += next - k;
                        k = next;
                    }
                }
            }
        }
    }

    let loop_cpu_ns = rt::thread_cpu_ns() - loop_cpu_start;
    let rss_end_kb = rss_kb();
    // Off the real-time path: hand the records to the launcher.
    let file = AgentFile {
        info: AgentInfo {
            id: id as u32,
            depth: plan.topology.depth(id) as u32,
            horizon: controller.horizon() as u32,
            offset_ns: args.offset_ns,
            core: Some(args.core as u32),
            pid: Some(std::process::id()),
            priority,
        },
        edges: parents
            .iter()
            .map(|&(j, _)| {
                let c = inbox.counters(j as u32).unwrap_or_default();
                EdgeTotals {
                    from: j as u32,
                    received: c.received,
                    delivered: c.delivered,
                    dropped: c.dropped,
                    forced: c.forced,
                    lost: c.lost,
                    rejected: c.rejected_total(),
                }
            })
            .collect(),
        skipped_releases: skipped,
        stopped_by_overrun,
        samples_taken,
        loop_cpu_ns,
        rss_start_kb,
        rss_end_kb,
        records_lost: records_lost + inbox.records_skipped(),
        warnings,
        launcher_gone,
    };
    if let Some(gone) = &launcher_gone {
        errln!("agent {id}: {}", gone.describe());
    }
    if let Some(t) = safe_stop_since {
        errln!(
            "agent {id}: stopped safely (zero input) from t = {:.3} s: the predictions of its parents ran out",
            Plan::seconds(t)
        );
    }
    drop((samples_log, packets_log, ages_log));
    flusher.finish()?;
    crate::records_io::write_agent_file(&info_path, &file)?;
    if launcher_gone.is_some() {
        // A dead launcher cleans nothing up: the last process of the run to leave does.
        drop((inbox, publisher, node));
        if share.is_some_and(|s| s.leave_last()) {
            errln!(
                "agent {id}: the last process of run {} removed its files",
                args.run_id
            );
        }
    }
    if stopped_by_overrun {
        anyhow::bail!("agent {id}: stopped after a deadline miss (executor.overrun = \"stop\")");
    }
    Ok(())
}
