//! `phalanx`: the command line of the Phalanx real-time executor.
//!
//! This binary only parses arguments, wires the crates together and owns exit codes:
//! 0 success, 1 a run or benchmark that failed, 2 bad input (scenario, graph, flags),
//! 130 interrupted.

mod agent_process;
mod annotate;
mod cmd;
mod exit;
mod fault_policy;
mod launcher;
mod meta;
mod record_log;
mod records_io;
mod rt;
mod scenario_file;
mod schedule;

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
    /// Remove shared memory and files that killed runs left behind.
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
    std::process::exit(exit::code(result));
}
