//! The cost floors of the loop's parts: what one raw iceoryx2 receive and one publish of
//! the packet, one monotonic clock read, one thread CPU clock read and one histogram record
//! cost in a process that sleeps like an agent (same core, same rate, pinned, SCHED_FIFO,
//! memory locked), each done once per wake-up, so its memory is as cold as the loop's.
//!
//! `bench scale` and `bench loop` run the probe (hidden `phalanx bench floors`) right after
//! each trial on the core of its agent 0. Each cost is timed with the monotonic clock and
//! is the median over the samples; the cost of the timing read itself (the `monotonic`
//! floor) is taken off the others.
//!
//! The packet is the binary's first registered model's (seed 001's in `phalanx`), filled
//! by the model ([`Executable::bench_body`]).
//!
//! The probe's own packets never leave its core: it receives what it sent itself one
//! wake-up before. An agent's packets come from another process, often on the other core,
//! and go to subscribers there, so iceoryx2's queues and the sample's bytes move between
//! the cores' caches. With `--partner-core`, a partner process on that core (hidden
//! `bench floors --partner-of`) then publishes half a period before each of as many more
//! wake-ups of the probe and takes what the probe sends back: the probe times the same raw
//! receive and publish across the cores (`receive_cross_core`, `publish_cross_core`).

use std::path::Path;

use anyhow::Context;
use channels::{Domain, DomainGuard};

use super::pingpong::RawSide;
use crate::registry::Executable;
use crate::rt;

/// The packet service the probe sends to itself on.
const PROBE_AGENT: u32 = 7;
/// The packet services of the cross-core pair: the partner publishes on one, the probe on
/// the other.
const PARTNER_AGENT: u32 = 5;
const CROSS_AGENT: u32 = 6;
/// How long before its first wake-up the probe starts its partner: room for the partner's
/// start and for both to connect.
const PARTNER_LEAD_NS: i64 = 300_000_000;
/// Entries of the probe's packet for a model with horizon entries: H = 20, 912 valid
/// bytes for seed 001, as `bench ipc`.
const PROBE_ENTRIES: usize = 21;

/// One floors probe process (hidden `phalanx bench floors`).
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    #[arg(long)]
    pub period_ns: i64,
    #[arg(long)]
    pub samples: u64,
    /// Also time the raw receive and publish across the cores, with a partner process
    /// on this core.
    #[arg(long)]
    pub partner_core: Option<usize>,
    /// Run as the partner of the probe whose iceoryx2 domain this is.
    #[arg(long, requires = "t0_ns")]
    pub partner_of: Option<String>,
    /// The probe's first cross-core wake-up, CLOCK_MONOTONIC ns (for the partner).
    #[arg(long)]
    pub t0_ns: Option<i64>,
    #[command(flatten)]
    pub probe: super::ProbeArgs,
}

/// Median cost of each part once per wake-up, ns.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Floors {
    /// One raw iceoryx2 `receive` of the packet, reading its 912 valid bytes.
    pub receive: f64,
    /// One raw iceoryx2 loan, write of the 912 valid bytes, and send.
    pub publish: f64,
    /// One CLOCK_MONOTONIC read (vDSO).
    pub monotonic: f64,
    /// One CLOCK_THREAD_CPUTIME_ID read (a system call).
    pub thread_cpu: f64,
    /// One HdrHistogram record.
    pub histogram: f64,
    /// [`Floors::receive`] of a packet another process published on the other core (None:
    /// not measured, one core).
    #[serde(default)]
    pub receive_cross_core: Option<f64>,
    /// [`Floors::publish`] to a subscriber in another process on the other core.
    #[serde(default)]
    pub publish_cross_core: Option<f64>,
    /// What one sample of the loop cannot do without: a receive, a publish, the two
    /// monotonic reads that time it, a histogram record (which stands for the records the
    /// loop copies into its rings: it fills no histogram itself), and its share of a check
    /// sample's two thread CPU reads (one sample in
    /// [`agents::runner::CHECK_EVERY`]).
    pub sum: f64,
    /// Wake-ups measured.
    pub samples: u64,
}

fn median(v: &mut [u64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mid = v.len() / 2;
    *v.select_nth_unstable(mid).1 as f64
}

/// Times `f` on the monotonic clock, ns (the read's own cost included).
fn timed(f: impl FnOnce()) -> u64 {
    let a = rt::monotonic_ns();
    f();
    (rt::monotonic_ns() - a).max(0) as u64
}

/// One raw receive, timed, and whether it took a packet.
fn timed_receive<M: Executable>(side: &RawSide<M>) -> (u64, bool) {
    let mut got = false;
    let ns = timed(|| got = side.receive().ok().flatten().is_some());
    (ns, got)
}

/// One raw publish of packet `k` with `entries` entries, timed.
fn timed_send<M: Executable>(side: &mut RawSide<M>, k: u64, entries: usize) -> anyhow::Result<u64> {
    let mut sent = Ok(());
    let ns = timed(|| sent = side.send(k, entries));
    sent.map(|()| ns)
}

/// The raw costs of each part, one row per wake-up from `t0`: monotonic, thread CPU,
/// receive, histogram, publish (timing read included).
fn probe<M: Executable>(
    args: &Args,
    t0: i64,
    side: &mut RawSide<M>,
) -> anyhow::Result<Vec<[u64; 5]>> {
    let entries = M::BENCH_ENTRIES.map_or(0, |capacity| PROBE_ENTRIES.min(capacity));
    let mut hist = latency_tools::recorder::new_histogram();
    let mut rows: Vec<[u64; 5]> = Vec::with_capacity(args.samples as usize);
    for k in 0..args.samples {
        rt::sleep_until(t0 + k as i64 * args.period_ns);
        let a = rt::monotonic_ns();
        let b = rt::monotonic_ns();
        let thread_cpu = timed(|| {
            std::hint::black_box(rt::thread_cpu_ns());
        });
        let (receive, got) = timed_receive(side);
        let histogram = timed(|| hist.saturating_record(std::hint::black_box(1_000 + k)));
        let publish = timed_send(side, k, entries)?;
        // The first wake-up has nothing to receive yet.
        if got {
            rows.push([
                (b - a).max(0) as u64,
                thread_cpu,
                receive,
                histogram,
                publish,
            ]);
        }
    }
    Ok(rows)
}

/// The raw receive of the partner's packet and the raw publish to it, one row per
/// wake-up from `t1` (timing read included).
fn probe_cross<M: Executable>(
    args: &Args,
    t1: i64,
    side: &mut RawSide<M>,
) -> anyhow::Result<Vec<[u64; 2]>> {
    let entries = M::BENCH_ENTRIES.map_or(0, |capacity| PROBE_ENTRIES.min(capacity));
    let mut rows: Vec<[u64; 2]> = Vec::with_capacity(args.samples as usize);
    for k in 0..args.samples {
        rt::sleep_until(t1 + k as i64 * args.period_ns);
        let (receive, got) = timed_receive(side);
        let publish = timed_send(side, k, entries)?;
        if got {
            rows.push([receive, publish]);
        }
    }
    Ok(rows)
}

/// The partner on the other core: half a period before each of the probe's cross-core
/// wake-ups (from `t1`), takes what the probe sent and publishes a packet.
fn partner<M: Executable>(args: &Args, t1: i64, side: &mut RawSide<M>) -> anyhow::Result<()> {
    let entries = M::BENCH_ENTRIES.map_or(0, |capacity| PROBE_ENTRIES.min(capacity));
    for k in 0..args.samples {
        rt::sleep_until(t1 + k as i64 * args.period_ns - args.period_ns / 2);
        while side.receive()?.is_some() {}
        side.send(k, entries)?;
    }
    Ok(())
}

fn floors_of(rows: &[[u64; 5]], cross_rows: &[[u64; 2]]) -> Floors {
    let col = |i: usize| {
        let mut v: Vec<u64> = rows.iter().map(|r| r[i]).collect();
        median(&mut v)
    };
    let cross_col = |i: usize| {
        let mut v: Vec<u64> = cross_rows.iter().map(|r| r[i]).collect();
        median(&mut v)
    };
    let monotonic = col(0);
    let less = |x: f64| (x - monotonic).max(0.0);
    let (thread_cpu, receive, histogram, publish) =
        (less(col(1)), less(col(2)), less(col(3)), less(col(4)));
    Floors {
        receive,
        publish,
        monotonic,
        thread_cpu,
        histogram,
        receive_cross_core: (!cross_rows.is_empty()).then(|| less(cross_col(0))),
        publish_cross_core: (!cross_rows.is_empty()).then(|| less(cross_col(1))),
        sum: receive
            + publish
            + 2.0 * monotonic
            + histogram
            + 2.0 * thread_cpu / agents::runner::CHECK_EVERY as f64,
        samples: rows.len() as u64,
    }
}

/// The probe process with model `M`'s packet (a registry entry's `bench_floors`), or its
/// partner (`--partner-of`).
pub fn run_model<M: Executable>(args: Args) -> anyhow::Result<()> {
    args.probe.enter();
    if let (Some(run_id), Some(t1)) = (&args.partner_of, args.t0_ns) {
        let domain = Domain::new(run_id)?;
        let node = domain.node("floors-partner")?;
        let mut side = RawSide::<M>::open(&node, PARTNER_AGENT, CROSS_AGENT)?;
        super::ipc::wait_ready("the floors probe", || side.connected())?;
        side.update_connections();
        let _ = rt::lock_memory();
        return partner(&args, t1, &mut side);
    }
    let domain = DomainGuard(Domain::unique("f")?);
    let node = domain.node("floors")?;
    let mut side = RawSide::<M>::open(&node, PROBE_AGENT, PROBE_AGENT)?;
    // Its own packets first, as before; then, from t1, the partner's.
    let t0 = rt::monotonic_ns()
        + if args.partner_core.is_some() {
            PARTNER_LEAD_NS
        } else {
            20_000_000
        };
    let t1 = t0 + args.samples as i64 * args.period_ns;
    let mut pair = None;
    if let Some(core) = args.partner_core {
        let cross = RawSide::<M>::open(&node, CROSS_AGENT, PARTNER_AGENT)?;
        let child = Partner(Some(partner_command(&args, core, domain.0.run_id(), t1)?));
        super::ipc::wait_ready("the floors partner", || cross.connected())?;
        cross.update_connections();
        pair = Some((cross, child));
    }
    let _ = rt::lock_memory();
    rt::prefault_stack(64 * 1024);
    let rows = probe(&args, t0, &mut side)?;
    let mut cross_rows = Vec::new();
    if let Some((mut cross, child)) = pair {
        cross_rows = probe_cross(&args, t1, &mut cross)?;
        child.finish()?;
    }
    let floors = floors_of(&rows, &cross_rows);
    drop((side, node));
    args.probe.write(&floors)
}

/// The partner process, killed if the probe fails before it ends.
struct Partner(Option<std::process::Child>);

impl Partner {
    /// Waits for the partner's end: it ends after its last wake-up.
    fn finish(mut self) -> anyhow::Result<()> {
        let mut child = self.0.take().expect("a partner is finished once");
        let status = child.wait().context("waiting for the floors partner")?;
        anyhow::ensure!(status.success(), "the floors partner failed: {status}");
        Ok(())
    }
}

impl Drop for Partner {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// The partner process of a probe of `args` in domain `run_id`, on `core`.
fn partner_command(
    args: &Args,
    core: usize,
    run_id: &str,
    t0: i64,
) -> anyhow::Result<std::process::Child> {
    let out = args.probe.out.with_extension("partner.json");
    super::probe_command("floors", core, args.probe.priority, &out)?
        .args(["--period-ns", &args.period_ns.to_string()])
        .args(["--samples", &args.samples.to_string()])
        .args(["--partner-of", run_id, "--t0-ns", &t0.to_string()])
        .spawn()
        .context("starting the floors partner")
}

/// Wake-ups the probe measures after a trial of `duration_s` at `rate_hz`: as many as
/// the trial had, at most 5 s and at least 50 of them.
pub fn samples_for(rate_hz: f64, duration_s: f64) -> u64 {
    ((rate_hz * duration_s.min(5.0)) as u64).max(50)
}

/// Runs the probe for `samples` wake-ups at `period_ns` on `core` (with its partner on
/// another allowed core, if there is one) and returns its floors.
pub fn measure(
    period_ns: i64,
    samples: u64,
    core: usize,
    priority: u32,
    work: &Path,
) -> anyhow::Result<Floors> {
    std::fs::create_dir_all(work)?;
    let out = work.join("floors.json");
    let mut command = super::probe_command("floors", core, priority, &out)?;
    command
        .args(["--period-ns", &period_ns.to_string()])
        .args(["--samples", &samples.to_string()]);
    if let Some(other) = rt::allowed_cores().into_iter().find(|&c| c != core) {
        command.args(["--partner-core", &other.to_string()]);
    }
    let status = command.status().context("starting the floors probe")?;
    anyhow::ensure!(status.success(), "the floors probe failed: {status}");
    super::probe_result(&out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floors_take_the_timing_read_off_and_sum_the_loops_parts() {
        let rows: Vec<[u64; 5]> = (0..5).map(|i| [20, 270, 520 + i, 120, 1_020]).collect();
        let cross: Vec<[u64; 2]> = (0..3).map(|i| [720 + i, 1_520]).collect();
        let f = floors_of(&rows, &cross);
        assert_eq!(
            (f.receive_cross_core, f.publish_cross_core),
            (Some(701.0), Some(1_500.0))
        );
        assert_eq!(floors_of(&rows, &[]).receive_cross_core, None);
        assert_eq!(f.monotonic, 20.0);
        assert_eq!(f.thread_cpu, 250.0);
        assert_eq!(f.receive, 502.0);
        assert_eq!(f.histogram, 100.0);
        assert_eq!(f.publish, 1_000.0);
        let check = 2.0 * 250.0 / agents::runner::CHECK_EVERY as f64;
        assert_eq!(f.sum, 502.0 + 1_000.0 + 2.0 * 20.0 + 100.0 + check);
        assert_eq!(f.samples, 5);
    }
}
