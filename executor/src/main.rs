//! `phalanx`: the command line of the Phalanx real-time executor.
//!
//! This binary only parses arguments, wires the crates together and owns exit codes:
//! 0 success, 1 a run or benchmark that failed (or a stdout that could not be written),
//! 2 bad input (scenario, graph, flags), 129 stopped by SIGHUP, 130 by SIGINT or SIGTERM,
//! 141 stdout closed (broken pipe).

#[macro_use]
mod stdio;
mod agent_process;
mod annotate;
mod cmd;
mod exit;
mod fault_policy;
mod launcher;
mod launcher_watch;
mod meta;
mod out_dir;
mod rebuild;
mod record_log;
mod records_io;
mod rt;
mod run_dir;
mod scenario_file;
mod schedule;
mod signals;

use clap::{Parser, Subcommand};

/// Real-time executor for networked multi-agent control: each agent its own RT process,
/// zero-copy prediction packets over iceoryx2, and measured latency and CPU cost.
///
/// With no subcommand, runs the embedded default scenario (the paper's triangle formation
/// on the figure-eight) on real processes and writes its report to
/// ./out/default-triangle-star.
#[derive(Parser, Debug)]
#[command(name = "phalanx", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Simulate a scenario in deterministic virtual time (no processes, no shared memory).
    Simulate(cmd::simulate::Args),
    /// Run a scenario on real processes: one real-time process per agent, iceoryx2 packets.
    Run(cmd::run::Args),
    /// Controllability and observability of a Laplacian network from one agent (seed 000).
    Analyze(cmd::analyze::Args),
    /// Rebuild report.html and the plots from the files of an earlier run or simulation.
    Report(cmd::report::Args),
    /// The plan the scheduler makes: core, offset, budget per agent, packet age per edge.
    Schedule(cmd::schedule::Args),
    /// One agent process (started by `phalanx run`).
    #[command(hide = true)]
    Agent(crate::agent_process::Args),
    /// Remove shared memory and files that dead runs left behind; with --kill, stop live runs.
    Clean(cmd::clean::Args),
    /// One host's bridge to the other hosts of a run, over Zenoh (started by `phalanx run --host`).
    #[cfg(feature = "zenoh")]
    Bridge(cmd::bridge::Args),
    /// The papers' experiments in one command: seed 001 on real processes, seed 000 in
    /// virtual time, and an index page linking every report.
    Experiments(cmd::experiments::Args),
    /// Benchmarks that print numbers: ipc, wakeup, cost, scale, soak, fault.
    #[command(subcommand)]
    Bench(cmd::bench::Command),
}

fn main() {
    // iceoryx2 warns, e.g., that no config file was loaded (Phalanx configures it in code);
    // users should see its messages only when something is wrong. IOX2_LOG_LEVEL still
    // chooses another level.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let cli = Cli::parse();
    let result = match cli.command {
        None => cmd::run::run(cmd::run::Args::default()),
        Some(Command::Simulate(args)) => cmd::simulate::run(args),
        Some(Command::Run(args)) => cmd::run::run(args),
        Some(Command::Agent(args)) => agent_process::run(args),
        Some(Command::Analyze(args)) => cmd::analyze::run(args),
        Some(Command::Report(args)) => cmd::report::run(args),
        Some(Command::Schedule(args)) => cmd::schedule::run(args),
        Some(Command::Clean(args)) => cmd::clean::run(args),
        Some(Command::Experiments(args)) => cmd::experiments::run(args),
        Some(Command::Bench(command)) => cmd::bench::run(command),
        #[cfg(feature = "zenoh")]
        Some(Command::Bridge(args)) => cmd::bridge::run(args),
    };
    std::process::exit(stdio::exit_code(exit::code(result)));
}
