//! `phalanx bench simulate`: how fast the virtual-time simulator is, in agent-samples per
//! second of the default scenario, for the clock-free core (what `cargo bench -p agents
//! -- 'simulation core'` measures: `simulate_into` into a sink that keeps nothing, no CPU
//! clock) and end to end (`phalanx simulate` with every file written), beside the core's
//! floor measured in the same run: the law evaluations and ZOH steps the core makes per
//! agent-sample, each timed alone (`rollout_floor_agent_samples_per_s`).

use std::time::Instant;

use crate::request::{OverrideArgs, SimulateArgs};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Simulated seconds of the default scenario per measurement.
    #[arg(long, default_value_t = 400.0)]
    pub duration: f64,
    /// Rounds of measurements, each the core then end to end: the fastest of each is
    /// reported, and their ratio as the median of the rounds' ratios (a pair measured
    /// together, so that a host whose speed drifts moves both).
    #[arg(long, default_value_t = 5,
          value_parser = clap::value_parser!(u32).range(1..=100))]
    pub repeat: u32,
    /// Print the figures as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `phalanx simulate` of the default scenario with every file, into a temporary folder:
/// agent-samples per second. It starts cold, as a process of its own would: the pre-flight
/// memo of an earlier call is forgotten (the process's own start, about 3 ms, is not
/// counted).
fn end_to_end(duration_s: f64) -> anyhow::Result<f64> {
    let dir = std::env::temp_dir().join(format!("phalanx-bench-simulate-{}", std::process::id()));
    let args = || SimulateArgs {
        out: Some(dir.clone()),
        overwrite: true,
        quiet: true,
        overrides: OverrideArgs {
            duration: Some(duration_s),
            ..OverrideArgs::default()
        },
        ..SimulateArgs::default()
    };
    crate::registry::unicycle::forget_checks();
    let t = Instant::now();
    let done = crate::cmd::models::simulate(args());
    let elapsed = t.elapsed().as_secs_f64();
    let summary = std::fs::read_to_string(dir.join("summary.json"));
    let _ = std::fs::remove_dir_all(&dir);
    done?;
    let summary: serde_json::Value = serde_json::from_str(&summary?)?;
    let samples = summary["totals"]["samples"].as_u64().unwrap_or(0);
    Ok(samples as f64 / elapsed)
}

/// The core and end to end in `repeat` rounds, one of each a round: the fastest of each,
/// and the median and range of the rounds' ratios.
fn rounds(duration_s: f64, repeat: u32) -> anyhow::Result<(f64, f64, [f64; 3])> {
    let (mut core, mut end_to_end_best) = (0.0f64, 0.0f64);
    let mut ratios = Vec::new();
    for _ in 0..repeat {
        let c = crate::registry::unicycle::bench::core_samples_per_s(duration_s, 1);
        let e = end_to_end(duration_s)?;
        (core, end_to_end_best) = (core.max(c), end_to_end_best.max(e));
        ratios.push(e / c);
    }
    ratios.sort_by(f64::total_cmp);
    let median = ratios[ratios.len() / 2];
    Ok((
        core,
        end_to_end_best,
        [median, ratios[0], ratios[ratios.len() - 1]],
    ))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    super::require_duration("--duration", args.duration)?;
    let (core, end_to_end, [ratio, ratio_min, ratio_max]) = rounds(args.duration, args.repeat)?;
    let (floor, law_evals) =
        crate::registry::unicycle::bench::rollout_floor_samples_per_s(args.duration, args.repeat);
    let figures = serde_json::json!({
        "scenario": "default",
        "duration_s": args.duration,
        "repeat": args.repeat,
        "build": if cfg!(debug_assertions) { "debug" } else { "release" },
        "core_agent_samples_per_s": core,
        "end_to_end_agent_samples_per_s": end_to_end,
        "end_to_end_over_core": ratio,
        "end_to_end_over_core_range": [ratio_min, ratio_max],
        "law_evals_per_agent_sample": law_evals,
        "rollout_floor_agent_samples_per_s": floor,
        "core_over_rollout_floor": core / floor,
    });
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&figures)?);
    } else {
        outln!(
            "default scenario, {} s simulated, fastest of {} rounds: core {:.0} agent-samples/s, end to end (every file) {:.0} agent-samples/s; end to end over the core, median of the rounds {:.2} ({:.2}-{:.2})",
            args.duration,
            args.repeat,
            core,
            end_to_end,
            ratio,
            ratio_min,
            ratio_max
        );
        outln!(
            "the core's floor: {law_evals:.2} law evaluations and ZOH steps per agent-sample, timed alone, allow {floor:.0} agent-samples/s (the core is {:.2} of it)",
            core / floor
        );
        if cfg!(debug_assertions) {
            errln!("warning: a debug build; measure with `cargo build --release`");
        }
    }
    Ok(())
}
