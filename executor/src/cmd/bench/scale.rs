//! `phalanx bench scale`: the most agent processes that keep their deadlines at a rate,
//! next to a bare baseline measured in the same run.
//!
//! A count passes when the deadline-miss rate is at most 0.1 % and the worst agent's p99
//! release lateness is within 0.2 T. The bare baseline runs processes that only sleep on
//! absolute time and burn the control code's measured CPU per sample (no iceoryx2, no
//! recording): the executor's count against the baseline's is what counts on a VM that
//! stalls for milliseconds now and then. Each count the executor tries is followed at
//! once by the baseline at that count, so both meet the host in the same state.
//!
//! The executor's own CPU per sample is measured inside every agent: the thread CPU from
//! wake-up to recording minus the control code's, per sample, as a median (a host stall
//! charged to the thread moves a mean by milliseconds, not a median). Each trial also
//! carries where that CPU goes (`executor_cpu_breakdown_ns`, per part the median over its
//! agents), the floors of the loop's parts measured right after it on the same core at
//! the same rate (`floors_ns`), and the whole process's CPU per sample next to the
//! baseline's (`process_cpu_ns_per_sample`), so that no work hides from the thread clock.

use std::path::PathBuf;

use super::load::{LoadTrial, run_load};
use super::{bare, floors};
use crate::cmd::models::ModelEntry;

/// `--model`'s entry and name (the binary's first model when not given): exit 2 for a
/// model that is not registered, or that gives no scenario of N agents.
fn load_of(args: &Args) -> anyhow::Result<(ModelEntry, String)> {
    let name = args
        .model
        .clone()
        .unwrap_or_else(|| crate::installed::first_name().to_string());
    let entry = crate::cmd::models::named(&name, "--model")?;
    // Asked once before anything runs, so that a model without the hook is refused now.
    entry.scale_scenario(2, args.rate, args.duration)?;
    Ok((entry, name))
}

/// One trial of `n` agents of `load`, its files in `out`.
fn run_trial(
    load: ModelEntry,
    n: usize,
    args: &Args,
    out: &std::path::Path,
) -> anyhow::Result<LoadTrial> {
    run_load(load, n, (args.rate, args.duration), args.priority, out)
}

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The model the agents run: `unicycle` (on a star), `double-integrator` (on a ring),
    /// or another registered model in the scenario of its
    /// `Executable::scale_scenario` [default: the binary's first model].
    #[arg(long)]
    pub model: Option<String>,
    /// Sample rate of every agent, Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Largest count tried.
    #[arg(long, default_value_t = 64)]
    pub max_agents: usize,
    /// Measure exactly these counts (e.g. 2,4,8,16), each paired with the baseline, instead
    /// of searching: the executor next to the baseline where neither passes.
    #[arg(long, value_delimiter = ',')]
    pub counts: Option<Vec<usize>>,
    /// Seconds each count runs.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// SCHED_FIFO priority of agents and baseline processes.
    #[arg(long, default_value_t = 80)]
    pub priority: u32,
    /// Where the trial runs write their files.
    #[arg(long, default_value = "out/bench-scale")]
    pub out: PathBuf,
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub baselines: crate::cmd::compare::BaselineArgs,
}

/// Largest `n` in `2..=max` for which `pass(n)` holds, by doubling then bisection
/// (assumes passing is monotone in n). 0 when even 2 fails.
fn max_passing(
    max: usize,
    mut pass: impl FnMut(usize) -> anyhow::Result<bool>,
) -> anyhow::Result<usize> {
    let (mut lo, mut hi) = (0usize, max + 1);
    let mut n = 2usize;
    while n <= max {
        if pass(n)? {
            lo = n;
            n *= 2;
        } else {
            hi = n;
            break;
        }
    }
    if lo == 0 {
        return Ok(0);
    }
    if hi == max + 1 && lo < max {
        if pass(max)? {
            return Ok(max);
        }
        hi = max;
    }
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if pass(mid)? { lo = mid } else { hi = mid }
    }
    Ok(lo)
}

/// Whether a baseline trial passes: miss rate at most 0.1 %, p99 lateness within `limit_ns`.
fn bare_passes(t: &bare::BareTotals, limit_ns: i64) -> bool {
    t.miss_rate() <= 0.001 && t.lateness_p99_ns as i64 <= limit_ns
}

/// One baseline trial on stderr, as the search goes.
fn say_bare(n: usize, t: &bare::BareTotals, limit_ns: i64) {
    errln!(
        "baseline {n:>3} procs : miss rate {:.4} %, p99 lateness {:.1} us: {}",
        100.0 * t.miss_rate(),
        t.lateness_p99_ns as f64 / 1e3,
        if bare_passes(t, limit_ns) {
            "pass"
        } else {
            "fail"
        }
    );
}

/// The flags, checked before anything runs.
fn check(args: &Args) -> anyhow::Result<()> {
    super::require_rate(args.rate)?;
    super::require_agents("--max-agents", args.max_agents)?;
    super::require_duration("--duration", args.duration)?;
    super::require_priority(args.priority)?;
    if let Some(counts) = &args.counts
        && let Some(&bad) = counts.iter().find(|&&n| n < 2 || n > args.max_agents)
    {
        return Err(crate::exit::BadInput(format!(
                "--counts: {bad} is out of range: each count needs a leader and a follower (at least 2) and at most --max-agents {}",
                args.max_agents
        ))
        .into());
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    check(&args)?;
    let (load, name) = load_of(&args)?;
    let period_ns = (1e9 / args.rate).round() as i64;
    let limit_ns = period_ns / 5;
    let cores = crate::rt::allowed_cores();
    let duration_ns = (args.duration * 1e9) as i64;
    let bare_pass = |t: &bare::BareTotals| bare_passes(t, limit_ns);
    let report_bare = |n: usize, t: &bare::BareTotals| say_bare(n, t, limit_ns);
    let run_bare = |n: usize, burn_ns: u64| {
        bare::run_group(
            n,
            period_ns,
            burn_ns,
            duration_ns,
            &cores,
            args.priority,
            &args.out.join("bare"),
        )
    };
    let mut trials: Vec<LoadTrial> = Vec::new();
    let mut baseline_trials: Vec<bare::BareTotals> = Vec::new();
    // Every count the executor tries is followed at once by the bare baseline at the same
    // count, burning the control code's median CPU of that run: the host's stalls come and
    // go over minutes, so pairs measured back to back meet the same machine.
    let mut paired_trial = |n: usize| -> anyhow::Result<bool> {
        let mut t = run_trial(load, n, &args, &args.out.join(format!("executor-{n}")))?;
        let pass = t.miss_rate() <= 0.001 && t.lateness_p99_ns as i64 <= limit_ns;
        errln!(
            "executor {n:>3} agents: miss rate {:.4} %, p99 lateness {:.1} us, executor CPU {:.2} us/sample (median): {}",
            100.0 * t.miss_rate(),
            t.lateness_p99_ns as f64 / 1e3,
            t.executor_cpu_ns_per_sample / 1e3,
            if pass { "pass" } else { "fail" }
        );
        let b = run_bare(n, t.control_cpu_ns_per_sample as u64)?;
        report_bare(n, &b);
        t.floors_ns = Some(floors::measure(
            period_ns,
            floors::samples_for(args.rate, args.duration),
            cores[0],
            args.priority,
            &args.out.join("floors"),
        )?);
        trials.push(t);
        baseline_trials.push(b);
        Ok(pass)
    };
    let executor_max = match &args.counts {
        Some(counts) => {
            let mut best = 0;
            for &n in counts {
                if paired_trial(n)? {
                    best = best.max(n);
                }
            }
            best
        }
        None => max_passing(args.max_agents, &mut paired_trial)?,
    };
    // The baseline's own search reuses the paired runs and measures only new counts (none
    // with --counts: the listed counts are the measurement).
    let burn_ns = trials
        .iter()
        .map(|t| t.control_cpu_ns_per_sample)
        .fold(0.0, f64::max) as u64;
    let baseline_max = if args.counts.is_some() {
        baseline_trials
            .iter()
            .filter(|b| bare_pass(b))
            .map(|b| b.processes)
            .max()
            .unwrap_or(0)
    } else {
        max_passing(args.max_agents, |n| {
            if let Some(b) = baseline_trials.iter().find(|b| b.processes == n) {
                return Ok(bare_pass(b));
            }
            let b = run_bare(n, burn_ns)?;
            report_bare(n, &b);
            let pass = bare_pass(&b);
            baseline_trials.push(b);
            Ok(pass)
        })?
    };
    report(
        (&args, &name),
        (&trials, &baseline_trials),
        (executor_max, baseline_max),
        burn_ns,
    )
}

/// The result: JSON, or the tables, with the executor's own CPU (each agent's median
/// thread CPU per sample outside the control code, averaged over agents; the worst count
/// tried) and the whole loop and process against the bare ones at the same count.
fn report(
    (args, name): (&Args, &str),
    (trials, baselines): (&[LoadTrial], &[bare::BareTotals]),
    (executor_max, baseline_max): (usize, usize),
    burn_ns: u64,
) -> anyhow::Result<()> {
    // The executor's own CPU: each agent's median thread CPU per sample outside the control
    // code, averaged over agents; the worst count tried is reported.
    let overhead = trials
        .iter()
        .map(|t| t.executor_cpu_ns_per_sample)
        .fold(0.0, f64::max);
    // For reference, the whole loop against the bare loop at the same count (sleeping and
    // waking included; means, so host stalls weigh in).
    // The mean over the counts tried of a trial's `of` less the bare loop's `of_bare`.
    let mean_difference = |of: fn(&LoadTrial) -> f64, of_bare: fn(&bare::BareTotals) -> f64| {
        let paired: Vec<f64> = trials
            .iter()
            .filter_map(|t| {
                let b = baselines.iter().find(|b| b.processes == t.agents)?;
                Some(of(t) - of_bare(b))
            })
            .collect();
        paired.iter().sum::<f64>() / paired.len().max(1) as f64
    };
    let loop_difference =
        mean_difference(|t| t.loop_cpu_ns_per_sample, |b| b.loop_cpu_ns_per_sample);
    let process_difference = mean_difference(
        |t| t.process_cpu_ns_per_sample,
        |b| b.process_cpu_ns_per_sample,
    );
    let ratio = if baseline_max > 0 {
        executor_max as f64 / baseline_max as f64
    } else {
        f64::NAN
    };
    if args.json {
        let v = serde_json::json!({
            "schema_version": latency_tools::schema::BENCH_SCALE,
            "model": name,
            "rate_hz": args.rate,
            "max_agents": executor_max,
            "baseline_max_agents": baseline_max,
            "overhead_cpu_ns_per_sample": overhead,
            "loop_cpu_minus_baseline_ns_per_sample": loop_difference,
            "process_cpu_minus_baseline_ns_per_sample": process_difference,
            "ratio_to_baseline": if ratio.is_finite() { serde_json::json!(ratio) } else { serde_json::Value::Null },
            "baseline_burn_ns_per_sample": burn_ns,
            "duration_s": args.duration,
            "trials": trials,
            "baseline_trials": baselines,
        });
        outln!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print_text(
            (args, name),
            (trials, baselines),
            (executor_max, baseline_max),
            [overhead, loop_difference, process_difference, ratio],
        );
    }
    Ok(())
}

/// The tables of [`report`]: per count the executor's and the baseline's miss rate and
/// lateness, the counts reached and the CPU figures (`[overhead, loop, process, ratio]`).
fn print_text(
    (args, name): (&Args, &str),
    (trials, baselines): (&[LoadTrial], &[bare::BareTotals]),
    (executor_max, baseline_max): (usize, usize),
    [overhead, loop_difference, process_difference, ratio]: [f64; 4],
) {
    let limit_ns = (1e9 / args.rate).round() as i64 / 5;
    outln!(
        "{}, rate {} Hz, {} s per count, pass = miss rate <= 0.1 % and p99 lateness <= 0.2 T = {} us",
        name,
        args.rate,
        args.duration,
        limit_ns / 1000
    );
    outln!("agents  executor miss %  p99 late us   baseline miss %  p99 late us");
    for t in trials {
        if let Some(b) = baselines.iter().find(|b| b.processes == t.agents) {
            outln!(
                "{:>6}  {:>15.4}  {:>11.1}   {:>15.4}  {:>11.1}",
                t.agents,
                100.0 * t.miss_rate(),
                t.lateness_p99_ns as f64 / 1e3,
                100.0 * b.miss_rate(),
                b.lateness_p99_ns as f64 / 1e3
            );
        }
    }
    outln!(
        "executor: {executor_max} agents; bare baseline: {baseline_max} processes; ratio {ratio:.2}"
    );
    outln!(
        "executor's own CPU per agent per sample: {:.2} us (median outside the control code, worst count); whole loop minus bare loop: {:.2} us, whole process minus bare process: {:.2} us (means)",
        overhead / 1e3,
        loop_difference / 1e3,
        process_difference / 1e3
    );
}

#[cfg(test)]
mod tests {
    use super::max_passing;

    #[test]
    fn search_finds_the_largest_passing_count() {
        for limit in [0usize, 2, 3, 5, 8, 13, 64, 100] {
            let found = max_passing(64, |n| Ok(n <= limit)).unwrap();
            let expected = if limit < 2 { 0 } else { limit.min(64) };
            assert_eq!(found, expected, "limit {limit}");
        }
    }
}
