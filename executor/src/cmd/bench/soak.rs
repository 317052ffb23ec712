//! `phalanx bench soak`: many agents at a high rate for a long time, next to the bare
//! baseline under the same load: miss rate, memory at start and end, lost records.

use std::path::PathBuf;

use super::bare;
use super::load::run_first_model;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long, default_value_t = 32)]
    pub agents: usize,
    /// Sample rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Seconds.
    #[arg(long, default_value_t = 600.0)]
    pub duration: f64,
    #[arg(long, default_value_t = 80)]
    pub priority: u32,
    #[arg(long, default_value = "out/bench-soak")]
    pub out: PathBuf,
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub baselines: crate::cmd::compare::BaselineArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    super::require_agents("--agents", args.agents)?;
    super::require_rate(args.rate)?;
    super::require_duration("--duration", args.duration)?;
    super::require_priority(args.priority)?;
    let t = run_first_model(
        args.agents,
        args.rate,
        args.duration,
        (args.priority, 0),
        &args.out.join("executor"),
    )?;
    let period_ns = (1e9 / args.rate).round() as i64;
    let b = bare::run_group(
        args.agents,
        period_ns,
        t.control_cpu_ns_per_sample as u64,
        (args.duration * 1e9) as i64,
        &crate::rt::allowed_cores(),
        args.priority,
        &args.out.join("bare"),
    )?;
    let expected = (args.duration * args.rate) as u64 * args.agents as u64;
    if args.json {
        let v = serde_json::json!({
            "schema_version": latency_tools::schema::BENCH_SOAK,
            "agents": args.agents,
            "rate_hz": args.rate,
            "duration_s": args.duration,
            "executor": t,
            "executor_miss_rate": t.miss_rate(),
            "baseline": b,
            "baseline_miss_rate": b.miss_rate(),
            "expected_samples": expected,
            "overhead_cpu_ns_per_sample": t.executor_cpu_ns_per_sample,
            "loop_cpu_minus_baseline_ns_per_sample": t.loop_cpu_ns_per_sample - b.loop_cpu_ns_per_sample,
        });
        outln!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        outln!(
            "{} agents at {} Hz for {} s",
            args.agents,
            args.rate,
            args.duration
        );
        outln!(
            "executor: miss rate {:.4} %, p99 lateness {:.1} us, {} samples of ~{expected}, {} records lost, RSS growth {} kB",
            100.0 * t.miss_rate(),
            t.lateness_p99_ns as f64 / 1e3,
            t.samples,
            t.records_lost,
            t.rss_growth_kb
        );
        outln!(
            "launcher: peak resident memory {:.1} MB (the run and the writing of its files)",
            t.launcher_peak_rss_kb as f64 / 1024.0
        );
        outln!(
            "baseline: miss rate {:.4} %, p99 lateness {:.1} us, RSS growth {} kB",
            100.0 * b.miss_rate(),
            b.lateness_p99_ns as f64 / 1e3,
            b.rss_growth_kb
        );
        outln!(
            "executor's own CPU per agent per sample: {:.2} us (median), control code {:.2} us (median)",
            t.executor_cpu_ns_per_sample / 1e3,
            t.control_cpu_ns_per_sample / 1e3
        );
    }
    Ok(())
}
