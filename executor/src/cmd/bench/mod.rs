//! `phalanx bench ...`: benchmarks that print numbers (and `--json` for scripts).

pub mod bare;
pub mod cost;
pub mod fault;
pub mod floors;
#[cfg(feature = "zenoh")]
pub mod hosts;
pub mod ipc;
mod kept;
mod load;
pub mod loop_cost;
mod pingpong;
pub mod scale;
pub mod simulate;
pub mod soak;
mod syscalls;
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
    /// One-way packet latency between hosts through the bridges, next to one host.
    #[cfg(feature = "zenoh")]
    Hosts(hosts::Args),
    /// One-way packet latency between hosts (needs a build with `--features
    /// executor/zenoh`; this one has none).
    #[cfg(not(feature = "zenoh"))]
    Hosts(WithoutZenoh),
    /// The most agent processes that keep their deadlines at a rate, next to a bare baseline.
    Scale(scale::Args),
    /// Many agents at a high rate for a long time: misses, memory, lost records.
    Soak(soak::Args),
    /// The other agents' deadline misses with one follower killed and restarted, next to
    /// runs without the fault.
    Fault(fault::Args),
    /// Where the executor's own CPU per sample goes, phase by phase, next to the floors
    /// of its parts and the bare baseline, measured in the same run.
    Loop(loop_cost::Args),
    /// Agent-samples per second of the virtual-time simulator: its clock-free core and
    /// `phalanx simulate` end to end with every file.
    Simulate(simulate::Args),
    /// One bare baseline process (started by `scale` and `soak`).
    #[command(hide = true)]
    Bare(bare::Args),
    /// One floors probe process (started by `scale` and `loop`).
    #[command(hide = true)]
    Floors(floors::Args),
}

/// What the hidden probe processes (`bench bare`, `bench floors`) share: their core and
/// priority, and the file of their result.
#[derive(clap::Args, Debug, Clone)]
pub struct ProbeArgs {
    #[arg(long)]
    pub core: usize,
    #[arg(long)]
    pub priority: u32,
    /// Where to write the result (JSON).
    #[arg(long)]
    pub out: std::path::PathBuf,
}

impl ProbeArgs {
    /// Pins the probe to its core and, with a priority above 0, makes it SCHED_FIFO (best
    /// effort, as the processes it stands beside).
    fn enter(&self) {
        let _ = crate::rt::pin_to_core(self.core);
        if self.priority > 0 {
            let _ = crate::rt::set_fifo(self.priority);
        }
    }

    /// Writes the probe's result to `--out` as JSON.
    fn write(&self, result: &impl serde::Serialize) -> anyhow::Result<()> {
        use anyhow::Context as _;
        std::fs::write(&self.out, serde_json::to_vec(result)?)
            .with_context(|| format!("writing {}", self.out.display()))
    }
}

/// The command that starts hidden bench `bench` on `core` at `priority`, its standard
/// input and output closed, its result to go to `out` (removed here); the caller adds the
/// bench's own flags.
fn probe_command(
    bench: &str,
    core: usize,
    priority: u32,
    out: &std::path::Path,
) -> anyhow::Result<std::process::Command> {
    use std::process::Stdio;
    let _ = std::fs::remove_file(out);
    let mut c = std::process::Command::new(std::env::current_exe()?);
    c.args(["bench", bench])
        .args(["--core", &core.to_string()])
        .args(["--priority", &priority.to_string()])
        .arg("--out")
        .arg(out)
        .stdin(Stdio::null())
        .stdout(Stdio::null());
    Ok(c)
}

/// The result a probe of [`probe_command`] wrote to `out`.
fn probe_result<T: serde::de::DeserializeOwned>(out: &std::path::Path) -> anyhow::Result<T> {
    use anyhow::Context as _;
    let text = std::fs::read(out).with_context(|| format!("reading {}", out.display()))?;
    Ok(serde_json::from_slice(&text)?)
}

/// Whatever follows a bench this build lacks: it is refused naming the feature, not
/// taken for a typo of another bench.
#[cfg(not(feature = "zenoh"))]
#[derive(clap::Args, Debug)]
pub struct WithoutZenoh {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    args: Vec<String>,
}

/// Refuses a flag value as bad input (exit 2) unless `ok`, before the bench starts
/// anything; `message` names the flag, the value and the valid range.
pub fn require(ok: bool, message: impl FnOnce() -> String) -> anyhow::Result<()> {
    if ok {
        Ok(())
    } else {
        Err(crate::exit::BadInput(message()).into())
    }
}

/// `--duration` of a bench: finite, above 0.
pub fn require_duration(flag: &str, seconds: f64) -> anyhow::Result<()> {
    require(seconds.is_finite() && seconds > 0.0, || {
        format!(
            "{flag} {}: give a number of seconds above 0",
            agents::number::number(seconds)
        )
    })
}

/// `--rate` of a bench, Hz: above 0, at most 10 kHz.
pub fn require_rate(rate: f64) -> anyhow::Result<()> {
    require(rate > 0.0 && rate <= 10_000.0, || {
        format!(
            "--rate {}: use 0 < rate <= 10000 Hz",
            agents::number::number(rate)
        )
    })
}

/// A count of agents (`flag`): a leader and a follower at least, at most
/// [`agents::topology::MAX_AGENTS`].
pub fn require_agents(flag: &str, n: usize) -> anyhow::Result<()> {
    require((2..=agents::topology::MAX_AGENTS).contains(&n), || {
        format!(
            "{flag} {n}: use 2 (a leader and a follower) to {}",
            agents::topology::MAX_AGENTS
        )
    })
}

/// `--priority` of a bench's agents: 0 (SCHED_OTHER) or a SCHED_FIFO priority.
pub fn require_priority(priority: u32) -> anyhow::Result<()> {
    require(priority <= crate::rt::MAX_PRIORITY, || {
        format!(
            "--priority {priority}: use 0 (SCHED_OTHER) or 1..={}",
            crate::rt::MAX_PRIORITY
        )
    })
}

/// A bench's result, then its `--save-baseline` and `--baseline` over the runs it wrote
/// under `out`.
fn with_baselines(
    baselines: crate::cmd::compare::BaselineArgs,
    out: &std::path::Path,
    json: bool,
    bench: anyhow::Result<()>,
) -> anyhow::Result<()> {
    bench?;
    baselines.after_bench(out, json)
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Ipc(a) => match a.kept_dir() {
            Some(out) => {
                let bench = (a.baselines.clone(), a.json);
                with_baselines(bench.0, &out, bench.1, crate::cmd::models::bench_ipc(a))
            }
            None => crate::cmd::models::bench_ipc(a),
        },
        Command::Wakeup(a) => match a.kept_dir() {
            Some(out) => with_baselines(a.baselines(), &out, a.json, wakeup::run(a)),
            None => wakeup::run(a),
        },
        Command::Cost(a) => with_baselines(a.baselines.clone(), &a.out.clone(), a.json, cost::run(a)),
        #[cfg(feature = "zenoh")]
        Command::Hosts(a) => match a.kept_dir() {
            Some(out) => {
                let bench = (a.baselines.clone(), a.json);
                with_baselines(bench.0, &out, bench.1, crate::cmd::models::bench_hosts(a))
            }
            None => crate::cmd::models::bench_hosts(a),
        },
        #[cfg(not(feature = "zenoh"))]
        Command::Hosts(_) => Err(crate::exit::BadInput(
            "bench hosts: this binary was built without the `zenoh` feature, which carries packets between hosts: build it with `cargo build --release --features executor/zenoh`".into(),
        )
        .into()),
        Command::Scale(a) => with_baselines(a.baselines.clone(), &a.out.clone(), a.json, scale::run(a)),
        Command::Soak(a) => with_baselines(a.baselines.clone(), &a.out.clone(), a.json, soak::run(a)),
        Command::Fault(a) => with_baselines(a.baselines.clone(), &a.out.clone(), a.json, fault::run(a)),
        Command::Loop(a) => with_baselines(a.baselines.clone(), &a.out.clone(), a.json, loop_cost::run(a)),
        Command::Simulate(args) => simulate::run(args),
        Command::Bare(args) => bare::run(args),
        Command::Floors(args) => crate::cmd::models::bench_floors(args),
    }
}
