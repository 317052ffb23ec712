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

use std::path::Path;

use anyhow::Context;
use channels::{Domain, DomainGuard};

use super::pingpong::RawSide;
use crate::registry::Executable;
use crate::rt;

/// The packet service the probe sends to itself on.
const PROBE_AGENT: u32 = 7;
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

/// The raw costs of each part, one row per wake-up: monotonic, thread CPU, receive,
/// histogram, publish (timing read included).
fn probe<M: Executable>(args: &Args, side: &mut RawSide<M>) -> anyhow::Result<Vec<[u64; 5]>> {
    let entries = M::BENCH_ENTRIES.map_or(0, |capacity| PROBE_ENTRIES.min(capacity));
    let mut hist = latency_tools::recorder::new_histogram();
    let mut rows: Vec<[u64; 5]> = Vec::with_capacity(args.samples as usize);
    let t0 = rt::monotonic_ns() + 20_000_000;
    for k in 0..args.samples {
        rt::sleep_until(t0 + k as i64 * args.period_ns);
        let a = rt::monotonic_ns();
        let b = rt::monotonic_ns();
        let thread_cpu = timed(|| {
            std::hint::black_box(rt::thread_cpu_ns());
        });
        let mut got = None;
        let receive = timed(|| got = side.receive().ok().flatten());
        let histogram = timed(|| hist.saturating_record(std::hint::black_box(1_000 + k)));
        let mut sent = Ok(());
        let publish = timed(|| sent = side.send(k, entries));
        sent?;
        // The first wake-up has nothing to receive yet.
        if got.is_some() {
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

fn floors_of(rows: &[[u64; 5]]) -> Floors {
    let col = |i: usize| {
        let mut v: Vec<u64> = rows.iter().map(|r| r[i]).collect();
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
        sum: receive
            + publish
            + 2.0 * monotonic
            + histogram
            + 2.0 * thread_cpu / agents::runner::CHECK_EVERY as f64,
        samples: rows.len() as u64,
    }
}

/// The probe process with model `M`'s packet (a registry entry's `bench_floors`).
pub fn run_model<M: Executable>(args: Args) -> anyhow::Result<()> {
    args.probe.enter();
    let domain = DomainGuard(Domain::unique("f")?);
    let node = domain.node("floors")?;
    let mut side = RawSide::<M>::open(&node, PROBE_AGENT, PROBE_AGENT)?;
    let _ = rt::lock_memory();
    rt::prefault_stack(64 * 1024);
    let rows = probe(&args, &mut side)?;
    let floors = floors_of(&rows);
    drop((side, node));
    args.probe.write(&floors)
}

/// Wake-ups the probe measures after a trial of `duration_s` at `rate_hz`: as many as
/// the trial had, at most 5 s and at least 50 of them.
pub fn samples_for(rate_hz: f64, duration_s: f64) -> u64 {
    ((rate_hz * duration_s.min(5.0)) as u64).max(50)
}

/// Runs the probe for `samples` wake-ups at `period_ns` on `core` and returns its floors.
pub fn measure(
    period_ns: i64,
    samples: u64,
    core: usize,
    priority: u32,
    work: &Path,
) -> anyhow::Result<Floors> {
    std::fs::create_dir_all(work)?;
    let out = work.join("floors.json");
    let status = super::probe_command("floors", core, priority, &out)?
        .args(["--period-ns", &period_ns.to_string()])
        .args(["--samples", &samples.to_string()])
        .status()
        .context("starting the floors probe")?;
    anyhow::ensure!(status.success(), "the floors probe failed: {status}");
    super::probe_result(&out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floors_take_the_timing_read_off_and_sum_the_loops_parts() {
        let rows: Vec<[u64; 5]> = (0..5).map(|i| [20, 270, 520 + i, 120, 1_020]).collect();
        let f = floors_of(&rows);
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
