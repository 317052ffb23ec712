//! The command layer: the clap types, one module per subcommand.

pub mod analyze;
pub mod bench;
#[cfg(feature = "zenoh")]
pub mod bridge;
pub mod clean;
pub mod compare;
pub mod experiments;
pub mod models;
pub mod new;
pub mod replay;
pub mod report;
pub mod run;
pub mod run_model;
pub mod schedule;
pub mod simulate;
pub mod sweep;

use clap::{Parser, Subcommand};

/// Real-time executor for networked multi-agent control: each agent its own RT process,
/// zero-copy prediction packets over iceoryx2, and measured latency and CPU cost.
#[derive(Parser, Debug)]
#[command(name = "phalanx", version)]
pub(crate) struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Simulate a scenario in deterministic virtual time (no processes, no shared memory).
    Simulate(simulate::Args),
    /// A scenario over a grid of its keys times seeds, in virtual time on every core: each
    /// point's outcomes (mean, spread, worst) in sweep.csv, sweep.json and a heat map.
    Sweep(sweep::Args),
    /// Run a scenario on real processes: one real-time process per agent, iceoryx2 packets.
    Run(run::Args),
    /// Controllability and observability of a Laplacian network from one agent (seed 000).
    Analyze(analyze::Args),
    /// Rebuild report.html and the plots from the files of an earlier run or simulation.
    Report(report::Args),
    /// Re-execute a finished run bit for bit in virtual time on its recorded schedule, or
    /// another controller on its timing ("what if").
    Replay(replay::Args),
    /// The plan the scheduler makes: core, offset, budget per agent, packet age per edge.
    Schedule(schedule::Args),
    /// One agent process (started by `phalanx run`).
    #[command(hide = true)]
    Agent(crate::agent_process::Args),
    /// Remove shared memory and files that your dead runs left behind (runs live in your private
    /// /tmp/phx-<uid>/); with --kill, stop your live runs.
    Clean(clean::Args),
    /// One host's bridge to the other hosts of a run, over Zenoh (started by `phalanx run --host`).
    #[cfg(feature = "zenoh")]
    Bridge(bridge::Args),
    /// The papers' experiments in one command: seed 001 on real processes, seed 000 in
    /// virtual time, and an index page linking every report.
    Experiments(experiments::Args),
    /// Write a model crate of your own: a small model, its binary with every command, a
    /// default scenario and a test.
    New(new::Args),
    /// Did it get better or worse, and is the difference real? B (and C, ...) against A:
    /// percentiles and rates with confidence intervals and verdicts.
    Compare(compare::Args),
    /// Benchmarks that print numbers (their list is added by [`cli`]).
    #[command(subcommand)]
    Bench(bench::Command),
}

/// Commands that belong to one of the papers' models, offered only by a binary that
/// registers it: (command, bench or not, model).
const EXTENSIONS: [(&str, bool, &str); 4] = [
    ("analyze", false, "double-integrator"),
    ("experiments", false, "unicycle"),
    ("cost", true, "unicycle"),
    ("simulate", true, "unicycle"),
];

/// The command line's grammar, as this binary has it: its name, its first model's
/// default scenario in the help, the papers' commands only with their models, and
/// `bench`'s one-line help listing its visible benches, so the list cannot drift from
/// the benches there are.
fn cli() -> clap::Command {
    let program = crate::installed::program();
    let mut cli = <Cli as clap::CommandFactory>::command()
        .name(program)
        .bin_name(program);
    if let Some((_, text)) = crate::installed::default_scenario() {
        let default = default_description(text);
        let about = cli.get_about().map(|a| a.to_string()).unwrap_or_default();
        cli = cli.long_about(format!(
            "{about}\n\nWith no subcommand, runs the embedded default scenario ({default}) on real processes and writes its report to ./out/<its name>."
        ));
        let help = format!("Scenario file (TOML); the embedded default ({default}) if omitted");
        for command in ["simulate", "run", "schedule", "sweep"] {
            cli = cli.mut_subcommand(command, |c| c.mut_arg("scenario", |a| a.help(help.clone())));
        }
    }
    for (name, bench, model) in EXTENSIONS {
        if !crate::cmd::models::registered(model) {
            cli = if bench {
                cli.mut_subcommand("bench", |b| b.mut_subcommand(name, |c| c.hide(true)))
            } else {
                cli.mut_subcommand(name, |c| c.hide(true))
            };
        }
    }
    let benches: Vec<&str> = cli
        .find_subcommand("bench")
        .map(|b| {
            b.get_subcommands()
                .filter(|c| !c.is_hide_set())
                .map(|c| c.get_name())
                .collect()
        })
        .unwrap_or_default();
    let about = format!("Benchmarks that print numbers: {}.", benches.join(", "));
    cli.mut_subcommand("bench", |b| b.about(about))
}

/// A default scenario as the help names it: its `description`, else its `name`.
fn default_description(text: &str) -> String {
    let doc: toml::Table = toml::from_str(text).unwrap_or_default();
    let key = |k: &str| doc.get(k).and_then(|v| v.as_str()).map(str::to_owned);
    key("description")
        .or_else(|| key("name"))
        .unwrap_or_else(|| "the first model's".into())
}

/// Refuses (exit 2) a command of a model's extension when the binary lacks that model.
fn offered(command: &str) -> anyhow::Result<()> {
    let Some((_, bench, model)) = EXTENSIONS.iter().find(|(c, ..)| *c == command) else {
        return Ok(());
    };
    if crate::cmd::models::registered(model) {
        return Ok(());
    }
    let shown = if *bench {
        format!("bench {command}")
    } else {
        command.to_string()
    };
    Err(anyhow::Error::new(crate::exit::BadInput(format!(
        "`{} {shown}` belongs to model \"{model}\" of the papers, which this binary does not register: run it with `phalanx {shown}`",
        crate::installed::program()
    ))))
}

/// Parses the command line and runs the command; the caller turns the result into an
/// exit code.
pub(crate) fn dispatch() -> anyhow::Result<()> {
    let matches = cli().get_matches();
    let cli =
        <Cli as clap::FromArgMatches>::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    match &cli.command {
        Some(Command::Analyze(_)) => offered("analyze")?,
        Some(Command::Experiments(_)) => offered("experiments")?,
        Some(Command::Bench(bench::Command::Cost(_))) => offered("cost")?,
        Some(Command::Bench(bench::Command::Simulate(_))) => offered("simulate")?,
        _ => {}
    }
    match cli.command {
        // `phalanx run` with every flag at its default (the trace's included).
        None => match Cli::parse_from(["phalanx", "run"]).command {
            Some(Command::Run(args)) => run::run(args),
            _ => unreachable!("`phalanx run` parses as the run command"),
        },
        Some(Command::Simulate(args)) => models::simulate(args),
        Some(Command::Run(args)) => run::run(args),
        Some(Command::Sweep(args)) => sweep::run(args),
        Some(Command::Agent(args)) => models::agent(args),
        Some(Command::Analyze(args)) => analyze::run(args),
        Some(Command::Report(args)) => report::run(args),
        Some(Command::Replay(args)) => replay::run(args),
        Some(Command::Schedule(args)) => models::schedule(args),
        Some(Command::Clean(args)) => clean::run(args),
        Some(Command::Compare(args)) => compare::run(args),
        Some(Command::Experiments(args)) => experiments::run(args),
        Some(Command::New(args)) => new::run(args),
        Some(Command::Bench(command)) => bench::run(command),
        #[cfg(feature = "zenoh")]
        Some(Command::Bridge(args)) => models::bridge(args),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_help_lists_every_visible_bench_and_no_hidden_one() {
        let cli = super::cli();
        let bench = cli.find_subcommand("bench").unwrap();
        let about = bench.get_about().unwrap().to_string();
        for name in [
            "ipc", "wakeup", "cost", "hosts", "scale", "soak", "fault", "loop", "simulate",
        ] {
            assert!(about.contains(name), "{about}");
        }
        assert!(
            !about.contains("bare") && !about.contains("floors"),
            "{about}"
        );
    }
}
