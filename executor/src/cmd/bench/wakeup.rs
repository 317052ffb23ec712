//! `phalanx bench wakeup`: release lateness of the executor's absolute-time sleep next to
//! cyclictest (rt-tests), on the same core, priority and interval, in the same run.
//!
//! The phalanx side is the agent loop without the work: a thread pinned to one core at
//! SCHED_FIFO sleeps with `rt::sleep_until` to absolute releases `t0 + k * interval` and
//! records wake-up minus release in an HdrHistogram. It never spins: between releases it
//! only sleeps. Like cyclictest, a wake-up that finds later releases already past skips
//! them; the coordinated-omission-corrected percentiles (what those releases would have
//! seen) are reported beside. cyclictest then runs as `cyclictest -m -q -p P -a CORE -t1 -i INTERVAL -l
//! LOOPS -h MAXUS`, and its histogram (1 µs buckets) gives the same percentiles.
//!
//! How the two sides meet the same machine (`--mode`):
//! * `concurrent` (default): both run at the same time on the same core at the same
//!   priority, half an interval apart: cyclictest with `--secaligned` wakes at full seconds
//!   plus k intervals, the phalanx side at full seconds plus half an interval plus k
//!   intervals. A host stall of the shared vCPU then hits both sides alike, which is what
//!   a fair comparison needs on a VM whose stalls come and go within seconds. Each side
//!   runs a few µs per wake-up, so half an interval apart they never wait for each other
//!   outside a stall. The interval must divide one second.
//! * `alternate`: the sides take turns in `--rounds` rounds on the idle core; a change of
//!   load between turns hits one side only.

use std::path::PathBuf;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context as _;
use hdrhistogram::Histogram;
use latency_tools::WakeupBaseline;

use crate::rt;

/// Longest run either side may take, so the bench stays short and bounded.
const MAX_DURATION_S: f64 = 60.0;
/// Lateness above this is clamped in the histogram (and cyclictest counts it as overflow).
const HIGHEST_US: u64 = 100_000;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Release interval, µs.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(50..=1_000_000))]
    pub interval_us: u64,
    /// SCHED_FIFO priority for both sides (1..=98; 99 is left to the kernel).
    #[arg(long, default_value_t = 80, value_parser = clap::value_parser!(u32).range(1..=98))]
    pub priority: u32,
    /// Core for both sides (default: the last allowed core).
    #[arg(long)]
    pub core: Option<usize>,
    /// Length of each side, s (at most 60).
    #[arg(long, default_value_t = 3.0)]
    pub duration_s: f64,
    /// How the two sides share the machine: at the same time on the same core, half an
    /// interval apart, or taking turns.
    #[arg(long, value_enum, default_value_t = Mode::Concurrent)]
    pub mode: Mode,
    /// With `--mode alternate`: alternate the two sides in this many rounds.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=200))]
    pub rounds: u64,
    /// Print JSON: `phalanx` and `cyclictest` objects with p50_us, p99_us, p999_us, max_us.
    #[arg(long)]
    pub json: bool,
    /// Measure only the short machine baseline every run report carries (1 s, phalanx side).
    #[arg(long)]
    pub baseline: bool,
    /// Keep the report and each round's lateness histograms (`lateness` of the phalanx
    /// side, `lateness_cyclictest`) in DIR, as `summary.json` and `histograms.hlog`, for
    /// `phalanx compare` (with --save-baseline and no --out: out/bench-wakeup).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Keep the results as baseline NAME in out/baselines/NAME/ (`--baseline` is this
    /// bench's machine baseline: compare with `phalanx compare out/baselines/NAME DIR`).
    #[arg(long, value_name = "NAME")]
    pub save_baseline: Option<String>,
}

impl Args {
    /// Where the bench keeps its figures, if anywhere ([`Args::out`]).
    pub fn kept_dir(&self) -> Option<PathBuf> {
        let wanted = self.save_baseline.is_some();
        (self.out.clone()).or_else(|| wanted.then(|| PathBuf::from("out/bench-wakeup")))
    }

    /// `--save-baseline` as the other benches take it.
    pub fn baselines(&self) -> crate::cmd::compare::BaselineArgs {
        crate::cmd::compare::BaselineArgs {
            save_baseline: self.save_baseline.clone(),
            ..Default::default()
        }
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    Concurrent,
    Alternate,
}

/// What one side measured, µs.
#[derive(Clone, Debug, serde::Serialize)]
struct Side {
    p50_us: f64,
    p99_us: f64,
    p999_us: f64,
    max_us: f64,
    loops: u64,
    /// Shares of wake-ups later than 100 µs and than 1 ms. When the second is near 1 %,
    /// the p99 falls on the edge of the host's stalls (see [`sparse_p99`]).
    share_later_than_100us: f64,
    share_later_than_1ms: f64,
    /// p99.5 over p98.5: above [`SPARSE_SPREAD`], a shift of half a percent of the
    /// wake-ups moves the p99 by more than that factor.
    p99_spread: f64,
}

/// A p99 whose neighbours p98.5 and p99.5 differ by more than this factor lies in a
/// sparse part of the distribution (typically the edge of a VM's stalls): it jumps between
/// runs, and a ratio of two such p99s says nothing about either side.
const SPARSE_SPREAD: f64 = 2.0;

fn sparse_p99(s: &Side) -> bool {
    s.p99_spread > SPARSE_SPREAD
}

/// How the phalanx side ran, and what it got.
struct Measured {
    /// One value per wake-up, as cyclictest counts them.
    lateness_ns: Histogram<u64>,
    /// The same with coordinated-omission correction: a wake-up late by several intervals
    /// also records the releases it skipped.
    corrected_ns: Histogram<u64>,
    /// Releases skipped because they were already past at wake-up.
    skipped: u64,
    /// SCHED_FIFO priority in force (None: refused, ran at SCHED_OTHER).
    priority: Option<u32>,
    core: Option<usize>,
    /// Thread CPU time of the whole loop, ns: shows it slept rather than spun.
    cpu_ns: u64,
    /// Wall time of the whole loop, ns.
    wall_ns: u64,
    warnings: Vec<String>,
}

/// Lateness histogram in ns, 1 ns .. [`HIGHEST_US`], 3 digits, fixed size.
fn new_histogram() -> Histogram<u64> {
    let mut h = Histogram::<u64>::new_with_bounds(1, HIGHEST_US * 1000, 3).expect("valid bounds");
    h.auto(false);
    h
}

fn default_core() -> Option<usize> {
    rt::allowed_cores().into_iter().max()
}

/// Runs `loops` absolute-time wake-ups `interval_us` apart on `core` at SCHED_FIFO
/// `priority`, in a thread of its own, and returns their lateness.
/// `first_release`: the first release, CLOCK_MONOTONIC ns (None: one interval from now);
/// `stop`: ends the loop early at the first wake-up after it says yes.
fn measure(
    interval_us: u64,
    loops: u64,
    priority: u32,
    core: Option<usize>,
    first_release: Option<i64>,
    stop: impl Fn() -> bool + Send + 'static,
) -> anyhow::Result<Measured> {
    let handle = std::thread::Builder::new()
        .name("phalanx-wakeup".into())
        .spawn(move || {
            let mut warnings = Vec::new();
            let core = core.and_then(|c| match rt::pin_to_core(c) {
                Ok(()) => Some(c),
                Err(e) => {
                    warnings.push(format!("not pinned: {e}"));
                    None
                }
            });
            let granted = match rt::set_fifo(priority) {
                Ok(g) => Some(g.priority),
                Err(e) => {
                    warnings.push(format!("running at SCHED_OTHER: {e}"));
                    None
                }
            };
            // As cyclictest -m: no page fault on the measured path.
            if let Err(e) = rt::lock_memory() {
                warnings.push(format!("memory not locked: {e}"));
            }
            rt::prefault_stack(256 * 1024);
            let (mut h, mut corrected) = (new_histogram(), new_histogram());
            let interval_ns = interval_us as i64 * 1000;
            let mut skipped = 0;
            let cpu0 = rt::thread_cpu_ns();
            let wall0 = rt::monotonic_ns();
            let mut release = first_release.unwrap_or(wall0 + interval_ns);
            for _ in 0..loops {
                if stop() {
                    break;
                }
                rt::sleep_until(release);
                let now = rt::monotonic_ns();
                let lateness = (now - release).clamp(0, HIGHEST_US as i64 * 1000) as u64;
                h.saturating_record(lateness);
                // Cannot fail: lateness is within the bounds.
                let _ = corrected.record_correct(lateness, interval_ns as u64);
                // As cyclictest does: releases already past are skipped, not run in a burst.
                release += interval_ns;
                while release < now {
                    release += interval_ns;
                    skipped += 1;
                }
            }
            let cpu_ns = rt::thread_cpu_ns() - cpu0;
            let wall_ns = (rt::monotonic_ns() - wall0) as u64;
            if granted.is_some() {
                let _ = rt::set_normal();
            }
            Measured {
                lateness_ns: h,
                corrected_ns: corrected,
                skipped,
                priority: granted,
                core,
                cpu_ns,
                wall_ns,
                warnings,
            }
        })?;
    handle
        .join()
        .map_err(|_| anyhow::anyhow!("the wake-up thread panicked"))
}

/// One second of 1 ms wake-ups at SCHED_FIFO 80 on the last core: the short baseline of
/// the machine that a run report carries (`machine.baseline` in summary.json). A stop
/// signal ends it early (the run that asked for it then stops before it starts).
pub fn machine_baseline() -> anyhow::Result<WakeupBaseline> {
    let core = default_core();
    let m = measure(1000, 1000, 80, core, None, crate::signals::stop_requested)?;
    Ok(WakeupBaseline::from_histogram(
        &m.lateness_ns,
        1000,
        m.priority,
        m.core,
    ))
}

fn side_of(h: &Histogram<u64>) -> Side {
    let us = |ns: u64| ns as f64 / 1000.0;
    Side {
        p50_us: us(h.value_at_quantile(0.5)),
        p99_us: us(h.value_at_quantile(0.99)),
        p999_us: us(h.value_at_quantile(0.999)),
        max_us: us(h.max()),
        loops: h.len(),
        share_later_than_100us: share_later_than(h, 100.0),
        share_later_than_1ms: share_later_than(h, 1000.0),
        p99_spread: h.value_at_quantile(0.995) as f64 / h.value_at_quantile(0.985).max(1) as f64,
    }
}

/// Share of the wake-ups in `h` later than `us` (truncated to whole µs, as cyclictest
/// records them).
fn share_later_than(h: &Histogram<u64>, us: f64) -> f64 {
    let ns = (us.floor() as u64 + 1) * 1000;
    h.count_between(ns, u64::MAX) as f64 / h.len().max(1) as f64
}

/// cyclictest's histogram output (`NNNNNN CCCCCC` lines: µs, count) as a histogram in ns,
/// overflows at the bound, with the exact maximum from `# Max Latencies`, µs.
fn parse_cyclictest(stdout: &str) -> anyhow::Result<(Histogram<u64>, u64)> {
    let mut h = new_histogram();
    let mut max_us = None;
    for line in stdout.lines() {
        let field = |rest: &str| {
            rest.split_whitespace()
                .next()
                .and_then(|v| v.parse::<u64>().ok())
        };
        if let Some(rest) = line.strip_prefix("# Max Latencies:") {
            max_us = field(rest);
        } else if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
            h.saturating_record_n(HIGHEST_US * 1000, field(rest).unwrap_or(0));
        } else if !line.starts_with('#') {
            let mut f = line.split_whitespace();
            if let (Some(v), Some(c), None) = (f.next(), f.next(), f.next())
                && let (Ok(v), Ok(c)) = (v.parse::<u64>(), c.parse::<u64>())
            {
                h.saturating_record_n(v * 1000, c);
            }
        }
    }
    let max_us = max_us.context("cyclictest printed no `# Max Latencies` line")?;
    anyhow::ensure!(!h.is_empty(), "cyclictest printed an empty histogram");
    Ok((h, max_us))
}

/// Starts cyclictest for `loops` wake-ups; `secaligned`: its releases at full seconds of
/// CLOCK_MONOTONIC plus k intervals.
fn spawn_cyclictest(
    interval_us: u64,
    loops: u64,
    priority: u32,
    core: Option<usize>,
    secaligned: bool,
) -> anyhow::Result<std::process::Child> {
    let mut cmd = Command::new("cyclictest");
    cmd.args(["-m", "-q", "-t1"])
        .arg(format!("-p{priority}"))
        .arg(format!("-i{interval_us}"))
        .arg(format!("-l{loops}"))
        .arg(format!("-h{HIGHEST_US}"));
    if let Some(c) = core {
        cmd.arg(format!("-a{c}"));
    }
    if secaligned {
        cmd.arg("--secaligned");
    }
    cmd.stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    match cmd.spawn() {
        Ok(child) => Ok(child),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            anyhow::bail!("cyclictest is not installed; install it with `apt-get install rt-tests`")
        }
        Err(e) => Err(e).context("could not start cyclictest"),
    }
}

/// Waits for a cyclictest started by [`spawn_cyclictest`] and reads its histogram.
fn finish_cyclictest(child: std::process::Child) -> anyhow::Result<(Histogram<u64>, u64)> {
    let out = child.wait_with_output().context("waiting for cyclictest")?;
    anyhow::ensure!(
        out.status.success(),
        "cyclictest failed ({}): {}",
        out.status,
        String::from_utf8_lossy(&out.stderr).trim()
    );
    parse_cyclictest(&String::from_utf8_lossy(&out.stdout))
}

fn run_cyclictest(
    interval_us: u64,
    loops: u64,
    priority: u32,
    core: Option<usize>,
) -> anyhow::Result<(Histogram<u64>, u64)> {
    finish_cyclictest(spawn_cyclictest(interval_us, loops, priority, core, false)?)
}

/// The first full second of CLOCK_MONOTONIC that cyclictest `--secaligned` would pick now
/// (the next one, or the one after when less than 0.1 s is left), ns.
fn next_full_second_ns(now_ns: i64) -> i64 {
    let s = now_ns.div_euclid(1_000_000_000);
    let extra = if now_ns.rem_euclid(1_000_000_000) > 900_000_000 {
        2
    } else {
        1
    };
    (s + extra) * 1_000_000_000
}

#[derive(serde::Serialize)]
struct Report {
    /// [`latency_tools::schema::BENCH_WAKEUP`].
    schema_version: u32,
    interval_us: u64,
    loops: u64,
    /// `concurrent` (same core, same time, half an interval apart) or `alternate`.
    mode: Mode,
    /// With `alternate`: the two sides took turns in this many rounds of loops / rounds each.
    rounds: u64,
    priority_requested: u32,
    priority_granted: Option<u32>,
    core: Option<usize>,
    phalanx: Side,
    /// The phalanx side with coordinated-omission correction (cyclictest has none).
    phalanx_corrected: Side,
    phalanx_skipped_releases: u64,
    /// Thread CPU time of the phalanx loop per wake-up, µs.
    phalanx_cpu_per_wakeup_us: f64,
    /// Thread CPU time of the phalanx loop over its wall time (near 0: it slept).
    phalanx_cpu_share: f64,
    cyclictest: Option<Side>,
    cyclictest_error: Option<String>,
    /// phalanx p99 over cyclictest p99, both truncated to whole µs as cyclictest records them.
    p99_ratio: Option<f64>,
    p99_target_ratio: f64,
    /// False when either p99 lies in a sparse tail (p99.5 / p98.5 above 2): the ratio then
    /// follows the host's stalls, not the sleep; compare `tail_share_ratio` instead.
    p99_judgeable: Option<bool>,
    /// Share of the phalanx wake-ups later than cyclictest's p99 (1 % when the tails are
    /// alike). The dual of the p99 ratio: a share is stable where the distribution is
    /// sparse, exactly where a percentile jumps.
    phalanx_share_later_than_cyclictest_p99: Option<f64>,
    /// That share over 1 %: above 1 the phalanx tail is heavier, below lighter.
    tail_share_ratio: Option<f64>,
    warnings: Vec<String>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if args.baseline {
        let mut b = serde_json::to_value(machine_baseline()?)?;
        b["schema_version"] = latency_tools::schema::BENCH_WAKEUP.into();
        outln!("{}", serde_json::to_string_pretty(&b)?);
        return Ok(());
    }
    check(&args)?;
    let rounds = match args.mode {
        Mode::Concurrent => 1,
        Mode::Alternate => args.rounds.max(1),
    };
    let loops_per_round =
        ((args.duration_s * 1e6 / args.interval_us as f64 / rounds as f64).round() as u64).max(1);
    let mut all = Rounds::new(args.core.or_else(default_core));
    if let Err(e) = rt::lock_memory() {
        all.warnings.push(format!("memory not locked: {e}"));
    }
    // cyclictest holds /dev/cpu_dma_latency at 0 µs; so does the phalanx side.
    let dma = rt::request_cpu_dma_latency(0);
    if let Err(e) = &dma {
        all.warnings
            .push(format!("/dev/cpu_dma_latency not held: {e}"));
    }
    for round in 0..rounds {
        let (m, result) = one_round(&args, loops_per_round, all.core)?;
        all.add(&args, round, loops_per_round, m, result);
    }
    drop(dma);
    let per_round = std::mem::take(&mut all.per_round);
    let report = all.report(&args, rounds, loops_per_round * rounds);
    for w in &report.warnings {
        errln!("warning: {w}");
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report);
    }
    match args.kept_dir() {
        Some(out) => keep(&out, &args, &report, &per_round),
        None => Ok(()),
    }
}

/// `--out`: the report and each round's histograms, for `phalanx compare`.
fn keep(
    out: &std::path::Path,
    args: &Args,
    report: &Report,
    per_round: &[(Histogram<u64>, Option<Histogram<u64>>)],
) -> anyhow::Result<()> {
    let cyclictest: Vec<&Histogram<u64>> = per_round.iter().filter_map(|r| r.1.as_ref()).collect();
    let mut metrics = vec![("lateness", per_round.iter().map(|r| &r.0).collect())];
    if !cyclictest.is_empty() {
        metrics.push(("lateness_cyclictest", cyclictest));
    }
    let measured = super::kept::Measured {
        bench: "bench wakeup",
        period_s: args.interval_us as f64 / 1e6,
        interval: "round",
        metrics,
    };
    super::kept::keep(out, &serde_json::to_value(report)?, &measured)
}

/// Refuses a duration, interval or core the bench cannot use.
fn check(args: &Args) -> anyhow::Result<()> {
    if !(args.duration_s > 0.0 && args.duration_s <= MAX_DURATION_S) {
        return Err(crate::exit::BadInput(format!(
            "--duration-s {} is out of range: use more than 0 and at most {MAX_DURATION_S}",
            args.duration_s
        ))
        .into());
    }
    if args.mode == Mode::Concurrent && 1_000_000 % args.interval_us != 0 {
        return Err(crate::exit::BadInput(format!(
            "--interval-us {}: with --mode concurrent the interval must divide one second (e.g. 100, 250, 500, 1000, 2000); or use --mode alternate",
            args.interval_us
        ))
        .into());
    }
    if let Some(core) = args.core {
        let allowed = crate::rt::allowed_cores();
        super::require(allowed.contains(&core), || {
            format!(
                "--core {core}: this machine lets phalanx use cores {allowed:?}; give one of them"
            )
        })?;
    }
    Ok(())
}

/// What cyclictest measured in a round: its histogram and its max, µs.
type CyclictestResult = anyhow::Result<(Histogram<u64>, u64)>;

/// One round of the phalanx side on `core`; in concurrent mode with cyclictest at the same
/// time (its result comes with it), in alternate mode alone.
fn one_round(
    args: &Args,
    loops_per_round: u64,
    core: Option<usize>,
) -> anyhow::Result<(Measured, Option<CyclictestResult>)> {
    match args.mode {
        // Concurrent: cyclictest first (it aligns itself to the next full second), then
        // the phalanx side half an interval after the same full second, until cyclictest
        // ends: both measure the same window.
        Mode::Concurrent => {
            let child =
                spawn_cyclictest(args.interval_us, loops_per_round, args.priority, core, true)?;
            let done = Arc::new(AtomicBool::new(false));
            let watcher = {
                let done = done.clone();
                std::thread::spawn(move || {
                    let r = finish_cyclictest(child);
                    done.store(true, Ordering::Relaxed);
                    r
                })
            };
            let first = next_full_second_ns(rt::monotonic_ns()) + args.interval_us as i64 * 500;
            // Bounded even if cyclictest never ends: twice its loops.
            let m = measure(
                args.interval_us,
                2 * loops_per_round,
                args.priority,
                core,
                Some(first),
                move || done.load(Ordering::Relaxed),
            )?;
            let r = watcher
                .join()
                .map_err(|_| anyhow::anyhow!("the cyclictest watcher panicked"))?;
            Ok((m, Some(r)))
        }
        Mode::Alternate => {
            let m = measure(
                args.interval_us,
                loops_per_round,
                args.priority,
                core,
                None,
                || false,
            )?;
            Ok((m, None))
        }
    }
}

/// Both sides over every round so far.
struct Rounds {
    lateness: Histogram<u64>,
    corrected: Histogram<u64>,
    skipped: u64,
    cpu_ns: u64,
    wall_ns: u64,
    granted: Option<u32>,
    core: Option<usize>,
    cyclic: Option<(Histogram<u64>, u64)>,
    cyclictest_error: Option<String>,
    warnings: Vec<String>,
    /// Each round's lateness, of the phalanx side and of cyclictest's: what `--out` keeps.
    per_round: Vec<(Histogram<u64>, Option<Histogram<u64>>)>,
}

impl Rounds {
    fn new(core: Option<usize>) -> Self {
        Rounds {
            lateness: new_histogram(),
            corrected: new_histogram(),
            skipped: 0,
            cpu_ns: 0,
            wall_ns: 0,
            granted: None,
            core,
            cyclic: None,
            cyclictest_error: None,
            warnings: Vec::new(),
            per_round: Vec::new(),
        }
    }

    /// Round `round`'s phalanx side `m`, and cyclictest's `result` (run now, after it, in
    /// alternate mode) unless cyclictest failed before.
    fn add(
        &mut self,
        args: &Args,
        round: u64,
        loops_per_round: u64,
        m: Measured,
        result: Option<CyclictestResult>,
    ) {
        self.lateness.add(&m.lateness_ns).expect("same bounds");
        self.per_round.push((m.lateness_ns.clone(), None));
        self.corrected.add(&m.corrected_ns).expect("same bounds");
        self.skipped += m.skipped;
        self.cpu_ns += m.cpu_ns;
        self.wall_ns += m.wall_ns;
        self.granted = m.priority;
        self.core = m.core;
        if round == 0 {
            self.warnings.extend(m.warnings);
        }
        if self.cyclictest_error.is_some() {
            return;
        }
        let result = match result {
            Some(r) => r,
            None => run_cyclictest(args.interval_us, loops_per_round, args.priority, self.core),
        };
        if let (Ok((h, _)), Some(last)) = (&result, self.per_round.last_mut()) {
            last.1 = Some(h.clone());
        }
        match result {
            Ok((h, max_us)) => match &mut self.cyclic {
                Some((all, max)) => {
                    all.add(&h).expect("same bounds");
                    *max = (*max).max(max_us);
                }
                None => self.cyclic = Some((h, max_us)),
            },
            Err(e) => self.cyclictest_error = Some(format!("{e:#}")),
        }
    }

    /// The report of both sides and their comparison.
    fn report(self, args: &Args, rounds: u64, loops: u64) -> Report {
        let phalanx = side_of(&self.lateness);
        let cyclictest = self.cyclic.map(|(h, max_us)| Side {
            max_us: max_us as f64,
            ..side_of(&h)
        });
        let p99_judgeable = cyclictest
            .as_ref()
            .map(|c| !sparse_p99(c) && !sparse_p99(&phalanx));
        let tail_share = cyclictest
            .as_ref()
            .map(|c| share_later_than(&self.lateness, c.p99_us));
        let p99_ratio = cyclictest
            .as_ref()
            .filter(|c| c.p99_us >= 1.0)
            .map(|c| phalanx.p99_us.floor() / c.p99_us.floor());
        Report {
            schema_version: latency_tools::schema::BENCH_WAKEUP,
            interval_us: args.interval_us,
            loops,
            mode: args.mode,
            priority_requested: args.priority,
            rounds,
            priority_granted: self.granted,
            core: self.core,
            phalanx_cpu_per_wakeup_us: self.cpu_ns as f64
                / 1000.0
                / self.lateness.len().max(1) as f64,
            phalanx_cpu_share: self.cpu_ns as f64 / self.wall_ns.max(1) as f64,
            phalanx,
            phalanx_corrected: side_of(&self.corrected),
            phalanx_skipped_releases: self.skipped,
            cyclictest,
            cyclictest_error: self.cyclictest_error,
            p99_ratio,
            p99_target_ratio: 1.1,
            p99_judgeable,
            phalanx_share_later_than_cyclictest_p99: tail_share,
            tail_share_ratio: tail_share.map(|s| s / 0.01),
            warnings: self.warnings,
        }
    }
}

fn print_table(r: &Report) {
    let prio = r
        .priority_granted
        .map(|p| format!("SCHED_FIFO {p}"))
        .unwrap_or_else(|| "SCHED_OTHER".into());
    let core = r
        .core
        .map(|c| format!("core {c}"))
        .unwrap_or_else(|| "unpinned".into());
    let how = match r.mode {
        Mode::Concurrent => {
            "both sides at the same time, half an interval apart on the same core".to_string()
        }
        Mode::Alternate => format!("the sides taking turns in {} rounds", r.rounds),
    };
    outln!(
        "wake-up lateness: {} loops every {} µs, {prio}, {core}, {how}",
        r.loops,
        r.interval_us
    );
    outln!(
        "{:<12} {:>10} {:>10} {:>10} {:>10}   (µs)",
        "",
        "p50",
        "p99",
        "p99.9",
        "max"
    );
    let row = |name: &str, s: &Side| {
        outln!(
            "{name:<12} {:>10.1} {:>10.1} {:>10.1} {:>10.1}",
            s.p50_us,
            s.p99_us,
            s.p999_us,
            s.max_us
        )
    };
    row("phalanx", &r.phalanx);
    row("  corrected", &r.phalanx_corrected);
    match (&r.cyclictest, &r.cyclictest_error) {
        (Some(c), _) => row("cyclictest", c),
        (None, Some(e)) => outln!("{:<12} {e}", "cyclictest"),
        (None, None) => {}
    }
    outln!(
        "phalanx: {} releases skipped (counted in `corrected`), loop CPU {:.2} µs per wake-up ({:.1}% of its time)",
        r.phalanx_skipped_releases,
        r.phalanx_cpu_per_wakeup_us,
        100.0 * r.phalanx_cpu_share
    );
    if let Some(ratio) = r.p99_ratio {
        let verdict = match (r.p99_judgeable, ratio <= r.p99_target_ratio) {
            (Some(false), _) => "not judgeable against",
            (_, true) => "within",
            (_, false) => "OVER",
        };
        outln!(
            "p99 ratio phalanx / cyclictest: {ratio:.2} ({verdict} the {:.1}x target)",
            r.p99_target_ratio
        );
        if r.p99_judgeable == Some(false) {
            let side = |name: &str, s: &Side| {
                format!(
                    "{name} p99.5 / p98.5 = {:.1}, {:.2} % of wake-ups later than 1 ms",
                    s.p99_spread,
                    100.0 * s.share_later_than_1ms
                )
            };
            if let Some(c) = &r.cyclictest {
                outln!(
                    "  a p99 in a sparse tail (the edge of the host's stalls) jumps between runs: {}; {}",
                    side("phalanx", &r.phalanx),
                    side("cyclictest", c)
                );
            }
        }
    }
    if let (Some(share), Some(c)) = (r.phalanx_share_later_than_cyclictest_p99, &r.cyclictest) {
        outln!(
            "tails: {:.2} % of phalanx wake-ups were later than cyclictest's p99 of {:.0} µs (1 % if alike: ratio {:.2}); later than 1 ms: phalanx {:.2} %, cyclictest {:.2} %",
            100.0 * share,
            c.p99_us.floor(),
            share / 0.01,
            100.0 * r.phalanx.share_later_than_1ms,
            100.0 * c.share_later_than_1ms
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CYCLICTEST_OUT: &str = "# /dev/cpu_dma_latency set to 0us\n# Histogram\n000000 000000\n000010 000090\n000011 000009\n000050 000001\n# Total: 000000100\n# Min Latencies: 00010\n# Avg Latencies: 00011\n# Max Latencies: 00050\n# Histogram Overflows: 00000\n# Histogram Overflow at cycle number:\n# Thread 0:\n";

    #[test]
    fn cyclictest_histogram_gives_its_percentiles() {
        let (h, max_us) = parse_cyclictest(CYCLICTEST_OUT).unwrap();
        let s = side_of(&h);
        assert_eq!((max_us, s.loops), (50, 100));
        // HdrHistogram's highest equivalent value of each 1 µs bucket, at 3 digits.
        assert_eq!(
            (s.p50_us.floor(), s.p99_us.floor(), s.p999_us.floor()),
            (10.0, 11.0, 50.0)
        );
    }

    #[test]
    fn the_phalanx_side_aligns_to_the_full_second_cyclictest_picks() {
        // As cyclictest --secaligned: the next full second, or the one after when less
        // than 0.1 s is left.
        assert_eq!(next_full_second_ns(5_000_000_000), 6_000_000_000);
        assert_eq!(next_full_second_ns(5_400_000_000), 6_000_000_000);
        assert_eq!(next_full_second_ns(5_950_000_000), 7_000_000_000);
    }

    #[test]
    fn shares_count_the_wake_ups_later_than_a_whole_us() {
        let mut h = new_histogram();
        for us in 1..=100u64 {
            h.record(us * 1000 + 300).unwrap();
        }
        // Of 1.3 .. 100.3 µs, the ten of 91.3 µs and more are later than 90 µs.
        assert!((share_later_than(&h, 90.4) - 0.10).abs() < 1e-9);
        assert_eq!(share_later_than(&h, 100.0), 0.0);
    }

    #[test]
    fn a_p99_on_the_edge_of_stalls_is_sparse_and_one_in_the_bulk_is_not() {
        let (mut edge, mut bulk) = (new_histogram(), new_histogram());
        // 1 % of 10 000 wake-ups hit a stall of several ms: the p99 sits on its edge.
        edge.record_n(20_000, 9_900).unwrap();
        edge.record_n(3_000_000, 100).unwrap();
        bulk.record_n(20_000, 9_000).unwrap();
        bulk.record_n(40_000, 1_000).unwrap();
        assert!(sparse_p99(&side_of(&edge)));
        assert!(!sparse_p99(&side_of(&bulk)));
    }

    #[test]
    fn cyclictest_output_without_a_summary_is_an_error() {
        assert!(parse_cyclictest("000010 000090\n").is_err());
    }

    #[test]
    fn a_short_wakeup_run_sleeps_instead_of_spinning() {
        let m = measure(1000, 100, 10, default_core(), None, || false).unwrap();
        assert_eq!(m.lateness_ns.len(), 100);
        // A spinning loop would burn about all of its wall time. The bound is loose because
        // in a VM without steal accounting, time the host takes counts as the thread's CPU.
        assert!(
            m.cpu_ns < m.wall_ns / 2,
            "the loop used {} of {} ns",
            m.cpu_ns,
            m.wall_ns
        );
    }
}
