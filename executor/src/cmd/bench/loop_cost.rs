//! `phalanx bench loop`: where the executor's own CPU per sample goes, phase by phase
//! (`executor_cpu_breakdown_ns`), next to the floors of its parts (`floors_ns`) and to the
//! bare baseline, all in the same run: `bench scale`'s star, then the baseline at the same
//! count, then the floors probe on the same core at the same rate. Then the system calls
//! per sample of each agent's loop thread, counted under strace ([`syscalls`]).

use std::path::PathBuf;

use serde_json::json;

use super::load::{LoadTrial, run_first_model};
use super::{bare, floors, syscalls};
use crate::exit::BadInput;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Sample rate of every agent, Hz.
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Agents in the star (a leader and followers).
    #[arg(long, default_value_t = 2)]
    pub agents: usize,
    /// Seconds each run lasts.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Paired runs, one after another.
    #[arg(long, default_value_t = 1)]
    pub runs: usize,
    /// SCHED_FIFO priority of agents, baseline and probe.
    #[arg(long, default_value_t = 80)]
    pub priority: u32,
    /// The agents' warm-up lead before each release, µs (`phalanx run --warm-us`).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=10_000))]
    pub warm_us: u32,
    /// Where the runs write their files.
    #[arg(long, default_value = "out/bench-loop")]
    pub out: PathBuf,
    #[arg(long)]
    pub json: bool,
    /// Leave out the count of system calls per sample (a short extra run under strace).
    #[arg(long)]
    pub no_syscalls: bool,
    /// Run the executor's star alone, once (what the strace count traces).
    #[arg(long, hide = true)]
    pub syscalls_child: bool,
    #[command(flatten)]
    pub baselines: crate::cmd::compare::BaselineArgs,
}

fn check(args: &Args) -> Result<(), BadInput> {
    let bad = |flag: &str, value: String, range: &str| {
        Err(BadInput(format!("{flag} {value}: use {range}")))
    };
    if !(args.rate > 0.0 && args.rate <= 10_000.0) {
        return bad("--rate", args.rate.to_string(), "0 < rate <= 10000 Hz");
    }
    if !(2..=64).contains(&args.agents) {
        return bad("--agents", args.agents.to_string(), "2..=64");
    }
    if !(args.duration > 0.0 && args.duration <= 3600.0) {
        return bad("--duration", args.duration.to_string(), "0 < s <= 3600");
    }
    if !(1..=20).contains(&args.runs) {
        return bad("--runs", args.runs.to_string(), "1..=20");
    }
    Ok(())
}

/// One paired run: the executor's trial (with its floors) and the baseline.
fn paired_run(args: &Args, run: usize) -> anyhow::Result<(LoadTrial, bare::BareTotals)> {
    let period_ns = (1e9 / args.rate).round() as i64;
    let cores = crate::rt::allowed_cores();
    let dir = args.out.join(format!("run-{run}"));
    let mut t = run_first_model(
        args.agents,
        args.rate,
        args.duration,
        (args.priority, args.warm_us),
        &dir.join("executor"),
    )?;
    let b = bare::run_group(
        args.agents,
        period_ns,
        t.control_cpu_ns_per_sample as u64,
        (args.duration * 1e9) as i64,
        &cores,
        args.priority,
        &dir.join("bare"),
    )?;
    t.floors_ns = Some(floors::measure(
        period_ns,
        floors::samples_for(args.rate, args.duration),
        cores[0],
        args.priority,
        &dir.join("floors"),
    )?);
    Ok((t, b))
}

fn print_run(args: &Args, run: usize, t: &LoadTrial, b: &bare::BareTotals) {
    outln!(
        "run {run} of {}: star of {} agents at {} Hz for {} s",
        args.runs,
        args.agents,
        args.rate,
        args.duration
    );
    let parts = t.executor_cpu_breakdown_ns.unwrap_or_default();
    let f = t.floors_ns.unwrap_or_default();
    // Each phase beside the floor of what it does most: a clock read at the wake-up, a
    // receive, a publish; the plant has none; records hold histogram records.
    let floor_rows = [
        ("monotonic read", f.monotonic),
        ("iceoryx2 receive", f.receive),
        ("iceoryx2 publish", f.publish),
        ("", f64::NAN),
        ("histogram record", f.histogram),
    ];
    outln!(
        "{:<9} {:>9}   {:<18} {:>9}",
        "phase",
        "CPU ns",
        "floor",
        "ns"
    );
    for (i, (name, ns)) in parts.parts().iter().enumerate() {
        let (floor, fns) = floor_rows
            .get(i)
            .filter(|(_, v)| v.is_finite())
            .map_or(("", String::new()), |(n, v)| (*n, format!("{v:.0}")));
        outln!("{name:<9} {ns:>9.0}   {floor:<18} {fns:>9}");
    }
    outln!(
        "{:<9} {:>9.0}   {:<18} {:>9.0}",
        "sum",
        parts.sum(),
        "sum of floors",
        f.sum
    );
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    if let Some(per_packet) = t.drain_ns_per_packet {
        outln!(
            "drain per packet read {per_packet:.0} ns: {:.2}x one raw receive; publish {:.2}x one raw publish",
            ratio(per_packet, f.receive),
            ratio(parts.publish, f.publish)
        );
    }
    if let (Some(receive), Some(publish)) = (f.receive_cross_core, f.publish_cross_core) {
        outln!(
            "across the cores: raw receive {receive:.0} ns, raw publish {publish:.0} ns; drain per packet {:.2}x, publish {:.2}x",
            t.drain_ns_per_packet
                .map_or(f64::NAN, |d| ratio(d, receive)),
            ratio(parts.publish, publish)
        );
    }
    outln!(
        "executor's own CPU {:.0} ns (median), control code {:.0} ns (median): {:.2}x; {:.2}x the sum of floors",
        t.executor_cpu_ns_per_sample,
        t.control_cpu_ns_per_sample,
        ratio(t.executor_cpu_ns_per_sample, t.control_cpu_ns_per_sample),
        ratio(t.executor_cpu_ns_per_sample, f.sum)
    );
    outln!(
        "whole process CPU per sample: executor {:.0} ns, bare baseline {:.0} ns; miss rate executor {:.3} %, baseline {:.3} %",
        t.process_cpu_ns_per_sample,
        b.process_cpu_ns_per_sample,
        100.0 * t.miss_rate(),
        100.0 * b.miss_rate()
    );
}

/// The system calls per sample of the loop threads, or why they were not counted.
fn syscalls(args: &Args) -> Result<Vec<syscalls::ThreadCalls>, String> {
    if args.no_syscalls {
        return Err("--no-syscalls".into());
    }
    syscalls::traced_star(
        (args.rate, args.agents),
        (args.priority, args.warm_us),
        &args.out.join("strace"),
    )
}

fn print_syscalls(counted: &Result<Vec<syscalls::ThreadCalls>, String>) {
    match counted {
        Ok(threads) => {
            outln!("system calls per sample of each agent's loop thread (strace, 2 s):");
            for t in threads {
                let calls: Vec<String> = (t.per_sample.iter())
                    .map(|(name, n)| format!("{name} {n:.3}"))
                    .collect();
                outln!(
                    "  thread {}: {} ({:.3} besides its sleep)",
                    t.tid,
                    calls.join(", "),
                    t.others_per_sample
                );
            }
        }
        Err(why) => outln!("system calls per sample: not counted: {why}"),
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    check(&args)?;
    if args.syscalls_child {
        let t = run_first_model(
            args.agents,
            args.rate,
            args.duration,
            (args.priority, args.warm_us),
            &args.out,
        )?;
        outln!("{}", serde_json::to_string(&t)?);
        return Ok(());
    }
    let mut runs = Vec::with_capacity(args.runs);
    for run in 1..=args.runs {
        let (t, b) = paired_run(&args, run)?;
        if !args.json {
            print_run(&args, run, &t, &b);
        }
        runs.push(json!({ "executor": t, "baseline": b }));
    }
    let counted = syscalls(&args);
    if args.json {
        let (threads, why) = match &counted {
            Ok(t) => (Some(t), None),
            Err(why) => (None, Some(why)),
        };
        let v = json!({
            "rate_hz": args.rate,
            "agents": args.agents,
            "duration_s": args.duration,
            "runs": runs,
            "syscalls_per_sample": threads,
            "syscalls_not_counted": why,
        });
        outln!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print_syscalls(&counted);
    }
    Ok(())
}
