//! The bare baseline of `bench scale` and `bench soak`: processes that only sleep on
//! absolute time and burn a given CPU time per sample, with the same RT setup as agents
//! (pinned, SCHED_FIFO, memory locked) but no iceoryx2, no control code and no recording
//! beyond one histogram. What the executor adds on top of this is its overhead.

use std::path::{Path, PathBuf};
use std::process::Child;

use anyhow::Context;

use crate::rt;

/// One bare process (hidden `phalanx bench bare`).
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    #[arg(long)]
    pub t0_ns: i64,
    #[arg(long)]
    pub offset_ns: i64,
    #[arg(long)]
    pub period_ns: i64,
    /// Thread CPU time to burn per sample, ns.
    #[arg(long)]
    pub burn_ns: u64,
    #[arg(long)]
    pub duration_ns: i64,
    #[command(flatten)]
    pub probe: super::ProbeArgs,
}

/// What one bare process measured.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct BareResult {
    pub samples: u64,
    pub deadline_misses: u64,
    pub skipped_releases: u64,
    pub lateness_p99_ns: u64,
    pub lateness_max_ns: u64,
    pub rss_start_kb: u64,
    pub rss_end_kb: u64,
    /// Thread CPU of the whole loop per sample, ns: sleeping and waking cost CPU too (on
    /// a VM tens of us per wake-up), which an agent process pays the same way.
    pub loop_cpu_ns_per_sample: u64,
    /// CPU of the whole process per sample over the loop (every thread), ns.
    #[serde(default)]
    pub process_cpu_ns_per_sample: u64,
}

/// Burns `ns` of wall time on the monotonic clock (vDSO, no system call), as the agents'
/// loop times the control code it stands for. Bounded by construction: a preempted burn
/// at RT priority never spins on.
fn burn(ns: u64) {
    let limit = rt::monotonic_ns() + ns as i64;
    while rt::monotonic_ns() < limit {
        std::hint::spin_loop();
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    args.probe.enter();
    let _ = rt::lock_memory();
    rt::prefault_stack(64 * 1024);
    let mut hist = latency_tools::recorder::new_histogram();
    let rss_start_kb = crate::agent_process::rss_kb();
    let mut r = BareResult {
        rss_start_kb,
        ..BareResult::default()
    };
    let mut k: i64 = 0;
    let cpu0 = rt::thread_cpu_ns();
    let process_cpu0 = rt::process_cpu_ns();
    loop {
        let t_rel = k * args.period_ns + args.offset_ns;
        if t_rel >= args.duration_ns {
            break;
        }
        let release = args.t0_ns + t_rel;
        rt::sleep_until(release);
        let late = (rt::monotonic_ns() - release).max(1) as u64;
        // With coordinated-omission correction, as agents record their lateness: a
        // wake-up several periods late also stands for the releases it hid.
        let _ = hist.record_correct(late.min(hist.high()), args.period_ns as u64);
        burn(args.burn_ns);
        r.samples += 1;
        k += 1;
        let done = rt::monotonic_ns();
        if done - release > args.period_ns {
            r.deadline_misses += 1;
            let next = (done - args.t0_ns - args.offset_ns).div_euclid(args.period_ns) + 1;
            if next > k {
                r.skipped_releases += (next - k) as u64;
                k = next;
            }
        }
    }
    r.loop_cpu_ns_per_sample = (rt::thread_cpu_ns() - cpu0) / r.samples.max(1);
    r.process_cpu_ns_per_sample = (rt::process_cpu_ns() - process_cpu0) / r.samples.max(1);
    r.lateness_p99_ns = hist.value_at_quantile(0.99);
    r.lateness_max_ns = hist.max();
    r.rss_end_kb = crate::agent_process::rss_kb();
    args.probe.write(&r)
}

/// Totals of a group of bare processes.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct BareTotals {
    pub processes: usize,
    pub samples: u64,
    pub deadline_misses: u64,
    pub lateness_p99_ns: u64,
    pub rss_growth_kb: u64,
    /// Mean over processes of the loop's thread CPU per sample, ns.
    pub loop_cpu_ns_per_sample: f64,
    /// Mean over processes of the whole process's CPU per sample, ns.
    pub process_cpu_ns_per_sample: f64,
}

impl BareTotals {
    /// Deadline misses per sample.
    pub fn miss_rate(&self) -> f64 {
        self.deadline_misses as f64 / self.samples.max(1) as f64
    }
}

/// Runs `n` bare processes at `period_ns`, spread evenly over the period and over `cores`,
/// for `duration_ns`, and sums what they measured.
pub fn run_group(
    n: usize,
    period_ns: i64,
    burn_ns: u64,
    duration_ns: i64,
    cores: &[usize],
    priority: u32,
    work: &Path,
) -> anyhow::Result<BareTotals> {
    std::fs::create_dir_all(work)?;
    let t0 = rt::monotonic_ns() + 300_000_000 + 20_000_000 * n as i64;
    let mut children: Vec<(Child, PathBuf)> = Vec::with_capacity(n);
    for i in 0..n {
        let out = work.join(format!("bare-{i}.json"));
        let offset = i as i64 * period_ns / n as i64;
        let child = super::probe_command("bare", cores[i % cores.len()], priority, &out)?
            .args(["--t0-ns", &t0.to_string()])
            .args(["--offset-ns", &offset.to_string()])
            .args(["--period-ns", &period_ns.to_string()])
            .args(["--burn-ns", &burn_ns.to_string()])
            .args(["--duration-ns", &duration_ns.to_string()])
            .spawn()
            .context("starting a bare baseline process")?;
        children.push((child, out));
    }
    let mut t = BareTotals {
        processes: n,
        ..BareTotals::default()
    };
    for (mut c, out) in children {
        c.wait()?;
        let r: BareResult = super::probe_result(&out)?;
        t.samples += r.samples;
        t.deadline_misses += r.deadline_misses;
        t.lateness_p99_ns = t.lateness_p99_ns.max(r.lateness_p99_ns);
        t.rss_growth_kb = t
            .rss_growth_kb
            .max(r.rss_end_kb.saturating_sub(r.rss_start_kb));
        t.loop_cpu_ns_per_sample += r.loop_cpu_ns_per_sample as f64 / n as f64;
        t.process_cpu_ns_per_sample += r.process_cpu_ns_per_sample as f64 / n as f64;
        let _ = std::fs::remove_file(&out);
    }
    Ok(t)
}
