//! `phalanx run`: every agent as its own real-time process, packets over iceoryx2.

use std::path::PathBuf;

use agents::preflight;
use agents::record::{AgentRecords, RunRecords};
use agents::scenario::PlantClock;
use anyhow::Context;

use crate::agent_process::PlantClockArg;
use crate::cmd::simulate::{OverrideArgs, print_table};
use crate::exit::{BadInput, Interrupted};
use crate::launcher::{self, LaunchOptions};
use crate::{meta, scenario_file, schedule};

/// Run a scenario on real processes: one SCHED_FIFO process per agent, pinned, memory
/// locked, released on absolute time; zero-copy packets over iceoryx2.
#[derive(clap::Args, Debug, Default)]
pub struct Args {
    /// Scenario file (TOML); the embedded default (triangle on the figure-eight) if omitted.
    pub scenario: Option<PathBuf>,
    /// Output directory [default: out/<scenario name>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub overrides: OverrideArgs,
    /// How each process advances its plant [default: the scenario's `plant.clock`].
    #[arg(long, value_enum)]
    pub plant_clock: Option<PlantClockArg>,
    /// SCHED_FIFO priority of the agents [default: the scenario's `executor.priority`];
    /// 0 keeps them SCHED_OTHER.
    #[arg(long)]
    pub priority: Option<u32>,
    /// Cores to use, e.g. `0,1` [default: the scenario's `executor.cores`, else all].
    #[arg(long, value_delimiter = ',')]
    pub cores: Option<Vec<usize>>,
    /// No live table.
    #[arg(long)]
    pub quiet: bool,
    /// Print summary.json instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Run even when the pre-flight checks fail.
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let st = scenario_file::read(args.scenario.as_deref())?;
    if scenario_file::is_double_integrator(&st.text) {
        return Err(anyhow::Error::new(BadInput(format!(
            "{}: seed-000 (double-integrator) scenarios run in virtual time only: use `phalanx simulate {}`",
            st.name, st.name
        ))));
    }
    let scenario = scenario_file::parse(&st, &args.overrides.overrides())?;
    let pre = preflight::check(&scenario.plan);
    if !pre.ok() && !args.force {
        return Err(anyhow::Error::new(BadInput(format!(
            "{}: pre-flight checks failed:\n  - {}\n(--force runs anyway)",
            st.name,
            pre.problems.join("\n  - ")
        ))));
    }
    let priority = args
        .priority
        .unwrap_or(u32::from(scenario.executor.priority));
    if priority > crate::rt::MAX_PRIORITY {
        return Err(anyhow::Error::new(BadInput(format!(
            "--priority {priority}: use 0 (SCHED_OTHER) or 1..={}",
            crate::rt::MAX_PRIORITY
        ))));
    }
    let cores = crate::cmd::schedule::cores(args.cores.clone(), &scenario)?;
    let budgets = schedule::budgets(&scenario);
    let sched = schedule::plan(&scenario, &cores, &budgets)
        .map_err(|e| anyhow::Error::new(BadInput(e.to_string())))?;

    let dir = scenario_file::out_dir(args.out.clone(), &scenario.name);
    scenario_file::create_out_dir(&dir)?;
    let work = dir.join("agents");
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    // The agents read exactly the file the launcher validated.
    let effective = dir.join("scenario.toml");
    std::fs::write(&effective, &st.text)
        .with_context(|| format!("writing {}", effective.display()))?;

    let removed = launcher::clean_stale_runs();
    if !removed.is_empty() && !args.quiet {
        eprintln!(
            "removed shared memory left by {} earlier run(s): {}",
            removed.len(),
            removed.join(", ")
        );
    }
    let plant_clock = args
        .plant_clock
        .map(PlantClock::from)
        .unwrap_or(scenario.executor.plant_clock);
    let opts = LaunchOptions {
        plant_clock,
        priority,
        quiet: args.quiet,
    };
    let launched = launcher::launch(&scenario, &effective, &args.overrides, &sched, &opts, &work)?;

    // Whatever happened, write what the agents left.
    let n = scenario.plan.agents();
    let mut agents = Vec::with_capacity(n);
    let mut records = Vec::with_capacity(n);
    for (i, f) in launched.files.into_iter().enumerate() {
        match f {
            Some(f) => {
                for w in &f.warnings {
                    eprintln!("warning: {w}");
                }
                agents.push(f.info);
                records.push(f.records);
            }
            None => {
                agents.push(agents::record::AgentInfo {
                    id: i as u32,
                    depth: scenario.plan.topology.depth(i) as u32,
                    horizon: scenario.plan.horizons[i] as u32,
                    offset_ns: sched.slots[i].offset_ns,
                    core: Some(sched.slots[i].core as u32),
                    pid: launched.pids.get(i).copied(),
                    priority: None,
                });
                records.push(AgentRecords::default());
            }
        }
    }
    let run = RunRecords {
        mode: scenario.plan.mode,
        agents,
        records,
    };
    let mut meta = meta::run_meta(&scenario, &pre, plant_clock.as_str());
    meta.scenario_file = args.scenario.as_ref().map(|p| p.display().to_string());
    let summary = latency_tools::write_run(&dir, &meta, &run)
        .with_context(|| format!("writing the outputs into {}", dir.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_table(&summary);
        println!(
            "files in {}/ (report: {}/report.html)",
            dir.display(),
            dir.display()
        );
    }
    for f in &launched.failures {
        eprintln!("error: {f}");
    }
    if launched.interrupted {
        return Err(anyhow::Error::new(Interrupted));
    }
    if !launched.failures.is_empty() {
        anyhow::bail!(
            "{} agent(s) failed; the report holds what they recorded",
            launched.failures.len()
        );
    }
    Ok(())
}
