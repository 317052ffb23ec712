//! `phalanx bench ...`: benchmarks that print numbers (and `--json` for scripts).

pub mod cost;
pub mod ipc;
pub mod wakeup;

#[derive(clap::Subcommand, Debug)]
pub enum Command {
    /// One-way latency and throughput of prediction packets between two processes,
    /// next to raw iceoryx2, UDP loopback and a Unix datagram socket.
    Ipc(ipc::Args),
    /// Release lateness of the executor's sleep next to cyclictest on the same core.
    Wakeup(wakeup::Args),
    /// CPU cost of active prediction against the iterated-observer baseline.
    Cost(cost::Args),
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Ipc(args) => ipc::run(args),
        Command::Wakeup(args) => wakeup::run(args),
        Command::Cost(args) => cost::run(args),
    }
}
