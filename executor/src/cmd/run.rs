//! `phalanx run`: every agent as its own real-time process, packets over iceoryx2.

use std::path::PathBuf;

use agents::runner::PlantClock;
use latency_tools::trace::TraceSpan;

pub use crate::cmd::run_model::run_model;
use crate::cmd::simulate::OverrideArgs;
use crate::exit::Interrupted;
use crate::registry::unicycle::table::print_table;
use crate::request::PlantClockArg;

/// Run a scenario on real processes: one SCHED_FIFO process per agent, pinned, memory
/// locked, released on absolute time; zero-copy packets over iceoryx2.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML); the embedded default if omitted.
    pub scenario: Option<PathBuf>,
    /// Output directory [default: out/<scenario name>]. A finished run's files there are
    /// replaced; a simulation's results, or a dead run's records not yet reported, are
    /// refused (exit 2) unless --overwrite.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace whatever results --out holds (a simulation's, a dead run's records), not
    /// only an earlier run's; a live run's directory is still refused.
    #[arg(long)]
    pub overwrite: bool,
    #[command(flatten)]
    pub overrides: OverrideArgs,
    /// How each process advances its plant [default: the scenario's `plant.clock`].
    #[arg(long, value_enum)]
    pub plant_clock: Option<PlantClockArg>,
    /// SCHED_FIFO priority of the agents [default: the scenario's `executor.priority`];
    /// 0 keeps them SCHED_OTHER.
    #[arg(long)]
    pub priority: Option<u32>,
    /// Warm-up: each agent wakes this many µs before every release, brings its state,
    /// inbox and loaned sample into the caches, and waits on the clock for the release
    /// (a bounded spin). Pays where memory goes cold over the sleep, with a lead longer
    /// than the machine's wake-up lateness; costs the spin's CPU (`warm_ns_per_sample`).
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u32).range(0..=10_000))]
    pub warm_us: u32,
    /// Cores to use, e.g. `0,1` [default: the scenario's `executor.cores`, else all].
    #[arg(long, value_delimiter = ',')]
    pub cores: Option<Vec<usize>>,
    /// Offset policy, overriding the scenario's `offsets.policy`.
    #[arg(long, value_enum)]
    pub policy: Option<crate::cmd::schedule::PolicyArg>,
    /// What to do when an agent dies or is stuck [default: the scenario's
    /// `executor.on_fault`, else restart].
    #[arg(long, value_enum)]
    pub on_fault: Option<FaultArg>,
    /// Fault injection: the launcher sends SIGKILL to agent AGENT's process SECONDS after
    /// t0, e.g. `--kill 1@5`; the run then handles it per `--on-fault`. Repeatable.
    #[arg(long, value_name = "AGENT@SECONDS")]
    pub kill: Vec<KillSpec>,
    /// What `trace.json` (Perfetto / chrome://tracing timeline) holds: the first FIRST
    /// and the last LAST seconds of the run, `all`, or `0` for no trace; at most about
    /// 50 MB whatever the run.
    #[arg(
        long,
        value_name = "FIRST[,LAST]",
        default_value_t = TraceSpan::DEFAULT,
        allow_hyphen_values = true
    )]
    pub trace_seconds: TraceSpan,
    /// No live table.
    #[arg(long)]
    pub quiet: bool,
    /// Print summary.json instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Run even when the pre-flight checks fail.
    #[arg(long)]
    pub force: bool,
    /// Start only the agents the scenario's `hosts.agents` puts on this host, and this
    /// host's bridge to the others (needs a build with `--features executor/zenoh`).
    #[arg(long)]
    pub host: Option<String>,
    /// The run's start as Unix time in ms (CLOCK_REALTIME); give every host the same
    /// value, e.g. `$(( $(date +%s%3N) + 5000 ))`. Required with `--host`.
    #[arg(long)]
    pub start_at_unix_ms: Option<i64>,
    /// The key the hosts of one run share [default: <scenario name>-<start-at-unix-ms>]:
    /// 1 to 64 of A-Z, a-z, 0-9, _ and -. Only with `--host`.
    #[arg(long)]
    pub run_key: Option<String>,
    #[command(flatten)]
    pub baselines: crate::cmd::compare::BaselineArgs,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum FaultArg {
    Restart,
    Abandon,
}

impl From<FaultArg> for agents::scenario::FaultPolicy {
    fn from(f: FaultArg) -> Self {
        match f {
            FaultArg::Restart => agents::scenario::FaultPolicy::Restart,
            FaultArg::Abandon => agents::scenario::FaultPolicy::Abandon,
        }
    }
}

pub use crate::request::{AgentOutcome, KillSpec, RunOutcome, RunRequest};

pub fn run(args: Args) -> anyhow::Result<()> {
    let req = RunRequest {
        scenario: args.scenario,
        text: None,
        out: args.out,
        overrides: args.overrides,
        plant_clock: args.plant_clock.map(PlantClock::from),
        priority: args.priority,
        warm_us: args.warm_us,
        cores: args.cores,
        policy: args.policy.map(Into::into),
        on_fault: args.on_fault.map(Into::into),
        kills: args.kill,
        trace: args.trace_seconds,
        quiet: args.quiet,
        force: args.force,
        overwrite: args.overwrite,
        baseline: true,
        host: args.host,
        start_at_unix_ms: args.start_at_unix_ms,
        run_key: args.run_key,
    };
    let outcome = crate::cmd::models::run_scenario(&req)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&outcome.json)?);
    } else {
        if let Some(summary) = &outcome.summary {
            print_table(summary);
        }
        print_agents(&outcome);
        let d = outcome.dir.display();
        let trace = if args.trace_seconds == TraceSpan::Off {
            String::new()
        } else {
            format!(", timeline for ui.perfetto.dev: {d}/trace.json")
        };
        outln!("files in {d}/ (report: {d}/report.html{trace})");
    }
    for f in &outcome.failures {
        errln!("error: {f}");
    }
    let abandoned: Vec<&AgentOutcome> = (outcome.agents.iter())
        .filter(|a| a.abandoned_at_s.is_some())
        .collect();
    for a in &abandoned {
        errln!(
            "error: agent {} was abandoned at t = {:.3} s (after {} restart(s)): it ran no more, and the run is incomplete (\"complete\": false)",
            a.id,
            a.abandoned_at_s.unwrap_or(f64::NAN),
            a.restarts
        );
    }
    if outcome.interrupted {
        return Err(anyhow::Error::new(Interrupted));
    }
    if !outcome.failures.is_empty() || !abandoned.is_empty() {
        anyhow::bail!(
            "{} agent(s) failed or abandoned; the report holds what they recorded",
            outcome.failures.len() + abandoned.len()
        );
    }
    args.baselines
        .after(&outcome.dir, std::slice::from_ref(&outcome.dir), args.json)
}

/// The table of a run on processes, the same for every model: per agent its process, its
/// timing (deadline misses, skipped releases, the lateness p99) and its faults, whatever
/// the run's length.
fn print_agents(o: &RunOutcome) {
    outln!(
        "{} ({}): {} agents on processes",
        o.json["scenario"].as_str().unwrap_or("run"),
        o.model,
        o.agents.len()
    );
    outln!(
        "{:>5} {:>8} {:>4} {:>10} {:>8} {:>7} {:>7} {:>12} {:>8} {:>10}",
        "agent",
        "pid",
        "core",
        "offset ms",
        "samples",
        "misses",
        "skipped",
        "late p99 us",
        "restarts",
        "state"
    );
    for a in &o.agents {
        let state = match a.abandoned_at_s {
            Some(t) => format!("abandoned {t:.1} s"),
            None => "ran".to_string(),
        };
        let [id, pid, core, offset] =
            latency_tools::run_section::process_cells(a.id, a.pid, a.core, a.offset_ns);
        outln!(
            "{id:>5} {pid:>8} {core:>4} {offset:>10} {:>8} {:>7} {:>7} {:>12} {:>8} {:>10}",
            a.samples,
            a.deadline_misses,
            a.skipped_releases,
            a.lateness_p99_us
                .map_or_else(|| "-".into(), |v| format!("{v:.1}")),
            a.restarts,
            state
        );
    }
    let misses: u64 = o.agents.iter().map(|a| a.deadline_misses).sum();
    let samples: u64 = o.agents.iter().map(|a| a.samples).sum();
    outln!("total: {samples} samples, {misses} deadline misses");
}

#[cfg(test)]
mod tests {
    use super::KillSpec;

    #[test]
    fn kill_spec_is_agent_at_seconds() {
        let k: KillSpec = "2@1.5".parse().unwrap();
        assert_eq!(
            k,
            KillSpec {
                agent: 2,
                at_s: 1.5
            }
        );
        assert_eq!(k.to_string(), "2@1.5");
        for bad in ["2", "@1", "2@", "-1@1", "2@inf", "2@1s"] {
            let e = bad.parse::<KillSpec>().unwrap_err();
            assert!(e.contains("AGENT@SECONDS"), "{bad}: {e}");
        }
    }
}
