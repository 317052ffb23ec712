//! `phalanx simulate`: a scenario in deterministic virtual time, with the same files a real
//! run writes.

use std::path::PathBuf;

use agents::instrument::ThreadCpuClock;
use agents::packet::Mode;
use agents::preflight;
use agents::scenario::Overrides;
use agents::sim::simulate;
use agents::topology::HorizonRule;
use anyhow::Context;

use crate::exit::BadInput;
use crate::{meta, scenario_file, schedule};

/// Simulate a scenario in virtual time: no processes, no shared memory, same control code.
#[derive(clap::Args, Debug, Default)]
pub struct Args {
    /// Scenario file (TOML); the embedded default (triangle on the figure-eight) if omitted.
    pub scenario: Option<PathBuf>,
    /// Output directory [default: out/<scenario name>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub overrides: OverrideArgs,
    /// Print summary.json instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Run even when the pre-flight checks fail (condition (26), heading limit).
    #[arg(long)]
    pub force: bool,
}

/// Settings a command may override, the same for `simulate`, `run` and agent processes.
#[derive(clap::Args, Debug, Default, Clone)]
pub struct OverrideArgs {
    /// Delay compensation, overriding the scenario's `mode`.
    #[arg(long, value_enum)]
    pub mode: Option<ModeArg>,
    /// Horizon rule, overriding the scenario's `horizon_rule`.
    #[arg(long, value_enum)]
    pub horizon: Option<HorizonArg>,
    /// Seed of the network and of random offsets.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Duration in seconds, overriding the scenario's.
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum ModeArg {
    Active,
    Observer,
    None,
}

impl From<ModeArg> for Mode {
    fn from(m: ModeArg) -> Mode {
        match m {
            ModeArg::Active => Mode::Active,
            ModeArg::Observer => Mode::Observer,
            ModeArg::None => Mode::None,
        }
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum HorizonArg {
    Paper,
    Minimal,
}

impl From<HorizonArg> for HorizonRule {
    fn from(h: HorizonArg) -> HorizonRule {
        match h {
            HorizonArg::Paper => HorizonRule::Paper,
            HorizonArg::Minimal => HorizonRule::Minimal,
        }
    }
}

impl OverrideArgs {
    /// The same flags again, for a child process.
    pub fn to_args(&self) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(m) = self.mode {
            v.extend(["--mode".into(), Mode::from(m).as_str().into()]);
        }
        if let Some(h) = self.horizon {
            v.extend(["--horizon".into(), HorizonRule::from(h).as_str().into()]);
        }
        if let Some(s) = self.seed {
            v.extend(["--seed".into(), s.to_string()]);
        }
        if let Some(d) = self.duration {
            v.extend(["--duration".into(), format!("{d:?}")]);
        }
        v
    }

    pub fn overrides(&self) -> Overrides {
        Overrides {
            mode: self.mode.map(Mode::from),
            horizon_rule: self.horizon.map(HorizonRule::from),
            seed: self.seed,
            duration_s: self.duration,
        }
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let st = scenario_file::read(args.scenario.as_deref())?;
    crate::registry::for_scenario(&st)?.simulate(&st, &args)
}

/// Seed 000: the double-integrator network, its files in `out/<file stem>`.
pub fn double_integrator(st: &scenario_file::ScenarioText, args: &Args) -> anyhow::Result<()> {
    let dir = scenario_file::out_dir(args.out.clone(), &stem(&st.name));
    super::simulate_consensus::run(&st.name, &st.text, &dir, args.json)
}

/// Seed 001: the unicycle formation, with its pre-flight checks and schedule.
pub fn unicycle(st: &scenario_file::ScenarioText, args: &Args) -> anyhow::Result<()> {
    let scenario = scenario_file::parse(st, &args.overrides.overrides())?;
    let pre = preflight::check(&scenario.plan);
    if !pre.ok() && !args.force {
        return Err(anyhow::Error::new(BadInput(format!(
            "{}: pre-flight checks failed:\n  - {}\n(--force runs anyway)",
            st.name,
            pre.problems.join("\n  - ")
        ))));
    }
    let budgets = schedule::budgets(&scenario);
    let cores: Vec<usize> = (0..scenario.plan.agents()).collect();
    let sched = schedule::plan(&scenario, &cores, &budgets)
        .map_err(|e| anyhow::Error::new(BadInput(e.to_string())))?;
    let out = simulate(&scenario.sim_config(sched.offsets_ns()), &ThreadCpuClock);
    let dir = scenario_file::out_dir(args.out.clone(), &scenario.name);
    // A simulation writes the same files as a run: never into a live run's directory.
    let _claim = crate::out_dir::claim(&dir, None)?;
    let meta = meta::run_meta(&scenario, &pre, "virtual");
    let summary = latency_tools::write_run(&dir, &meta, &out.records)
        .with_context(|| format!("writing the outputs into {}", dir.display()))?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_table(&summary);
        outln!(
            "files in {}/ (report: {}/report.html)",
            dir.display(),
            dir.display()
        );
    }
    Ok(())
}

fn stem(name: &str) -> String {
    std::path::Path::new(name)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("scenario")
        .to_string()
}

fn mm(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{:.4}", v * 1e3))
}

/// The per-agent table: depth, horizon, errors, evaluations per sample.
pub fn print_table(s: &latency_tools::RunSummary) {
    outln!(
        "{} | mode {} | horizon rule {} | T = {} ms | M = {} | steady after {:.2} s",
        s.scenario,
        s.mode,
        s.horizon_rule,
        s.period_s * 1e3,
        s.m,
        s.steady_after_s
    );
    outln!(
        "{:>5} {:>5} {:>7} {:>14} {:>14} {:>14} {:>9} {:>11} {:>10}",
        "agent",
        "depth",
        "horizon",
        "steady max mm",
        "steady rms mm",
        "pred. err mm",
        "h. misses",
        "laws/sample",
        "zoh/sample"
    );
    for a in &s.agents {
        outln!(
            "{:>5} {:>5} {:>7} {:>14} {:>14} {:>14} {:>9} {:>11.2} {:>10.2}",
            a.id,
            a.depth,
            a.horizon,
            mm(a.steady_error_max_m),
            mm(a.steady_error_rms_m),
            mm(a.prediction_error_max_m),
            a.horizon_misses,
            a.law_evals_per_sample_mean,
            a.zoh_steps_per_sample_mean
        );
    }
    let c = &s.condition_26;
    outln!(
        "condition (26): a priori {:.4}{}, measured max {}",
        c.a_priori,
        if c.a_priori_ok {
            " < 1"
        } else {
            " >= 1 (fails)"
        },
        c.measured_max.map_or("-".into(), |v| format!("{v:.4}"))
    );
    outln!(
        "heading limit: peak speed {:.2} m/s, V* = {:.2} m/s",
        s.heading_limit.v_peak_mps,
        s.heading_limit.v_star_mps
    );
}
