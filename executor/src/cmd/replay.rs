//! `phalanx replay`.

use std::path::PathBuf;

use crate::exit::BadInput;
use crate::replay::ReplayRequest;
use crate::request::{HorizonArg, ModeArg, OverrideArgs};

/// Re-execute a finished run in virtual time on its recorded schedule and check it bit for
/// bit; or, with --scenario, --mode or --horizon, run another controller on the run's
/// timing ("what if").
#[derive(clap::Args, Debug, Default)]
#[command(after_help = "\
What is held fixed: the run's agents, topology, period and offsets; each sample's release \
(its lateness) and publish instant; which packet (the sender's sample index) each agent \
held from each neighbour at each sample, or none; the restarts (an agent resumes at the \
recorded sample from the body it resumed from). What is recomputed: everything else - \
every body, plant state, input and record column. Lateness, compute time and deadline \
misses come from the schedule; a checked sample keeps the run's CPU columns (cpu_*), and a \
\"what if\" measures its controller's own phases on the replay's thread.

Exit codes: 0 identical (or a \"what if\" written), 1 diverged (the first divergence is \
printed: agent, sample, field), 2 bad input (no schedule, a schedule cut or of another \
format version or model, another topology, agent count or period).")]
pub struct Args {
    /// Directory of a finished `phalanx run` (its agents/ holds each agent's schedule).
    pub dir: PathBuf,
    /// The replay's run directory [default: out/<scenario name>-replay]
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace whatever results --out holds (a simulation's, a dead run's records)
    #[arg(long)]
    pub overwrite: bool,
    /// Check and write only this agent's records (every agent is still replayed)
    #[arg(long)]
    pub agent: Option<usize>,
    /// Check and write only the samples planned at or after this many seconds
    #[arg(long)]
    pub from: Option<f64>,
    /// Check and write only the samples planned at or before this many seconds
    #[arg(long)]
    pub to: Option<f64>,
    /// "What if": this scenario (the same model, agents, topology and period) instead of
    /// the run's, on the run's releases and packet pattern; nothing is checked
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// "What if" with delay compensation MODE instead of the run's (seed 001)
    #[arg(long, value_enum)]
    pub mode: Option<ModeArg>,
    /// "What if" with horizon rule HORIZON instead of the run's (seed 001)
    #[arg(long, value_enum)]
    pub horizon: Option<HorizonArg>,
}

/// Seconds as ns, refusing what is not a time of a run.
fn instant_ns(flag: &str, s: Option<f64>) -> anyhow::Result<Option<i64>> {
    match s {
        Some(s) if !(s.is_finite() && s >= 0.0) => Err(anyhow::Error::new(BadInput(format!(
            "{flag} {s}: give seconds since the run's start, 0 or more"
        )))),
        s => Ok(s.map(|s| (s * 1e9).round() as i64)),
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let dir = &args.dir;
    let scenario = dir.join("scenario.toml");
    if !dir.is_dir() || !scenario.exists() {
        return Err(anyhow::Error::new(BadInput(format!(
            "{} is not the directory of a run (no scenario.toml): give the directory `phalanx run` wrote",
            dir.display()
        ))));
    }
    let (from_ns, to_ns) = (
        instant_ns("--from", args.from)?,
        instant_ns("--to", args.to)?,
    );
    if let (Some(f), Some(t)) = (args.from, args.to)
        && f > t
    {
        return Err(anyhow::Error::new(BadInput(format!(
            "--from {f} is after --to {t}: give a window that holds samples"
        ))));
    }
    let req = ReplayRequest {
        dir: dir.clone(),
        out: args.out,
        overwrite: args.overwrite,
        agent: args.agent,
        from_ns,
        to_ns,
        scenario: args.scenario,
        overrides: OverrideArgs {
            mode: args.mode,
            horizon: args.horizon,
            ..OverrideArgs::default()
        },
    };
    let st = crate::scenario_file::read(Some(&scenario))?;
    let outcome = crate::cmd::models::for_scenario(&st)?.replay(&st, &req)?;
    let out = outcome.out.display();
    if req.what_if() {
        outln!(
            "what if: {} samples on the run's schedule, written to {out}",
            outcome.samples
        );
        return Ok(());
    }
    match outcome.divergence {
        None => {
            outln!(
                "identical: {} samples checked bit for bit (every non-CPU column, every published body); replay in {out}",
                outcome.samples
            );
            Ok(())
        }
        Some(d) => Err(anyhow::anyhow!(
            "diverged: agent {}, sample {} (t = {:.6} s), {}: {}; replay in {out}",
            d.agent,
            d.k,
            d.t_ns as f64 * 1e-9,
            d.field,
            d.detail
        )),
    }
}
