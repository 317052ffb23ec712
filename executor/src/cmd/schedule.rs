//! `phalanx schedule`: the plan the scheduler makes for a scenario, without running it.

use std::path::PathBuf;

use agents::scenario::Overrides;
use anyhow::Context;
use latency_tools::schedule_plot::{AgentWindow, ScheduleDiagram};

use crate::exit::BadInput;
use crate::{scenario_file, schedule};

/// Print the schedule of a scenario: core, offset and budget per agent, utilisation per
/// core, and the expected packet age per edge (no added delay); `--svg` draws it.
#[derive(clap::Args, Debug, Default)]
pub struct Args {
    /// Scenario file (TOML); the embedded default if omitted.
    pub scenario: Option<PathBuf>,
    /// Offset policy, overriding the scenario's `offsets.policy`.
    #[arg(long, value_enum)]
    pub policy: Option<PolicyArg>,
    /// Cores to use, e.g. `0,1` [default: the scenario's `executor.cores`, else all].
    #[arg(long, value_delimiter = ',')]
    pub cores: Option<Vec<usize>>,
    /// Print JSON instead of tables.
    #[arg(long)]
    pub json: bool,
    /// Also draw the schedule into this SVG file: one period per core, each agent's
    /// budget at its offset, and the packets from parents to children.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum PolicyArg {
    Random,
    Spread,
    Pipeline,
    Explicit,
}

impl From<PolicyArg> for agents::scenario::OffsetPolicy {
    fn from(p: PolicyArg) -> Self {
        use agents::scenario::OffsetPolicy as P;
        match p {
            PolicyArg::Random => P::Random,
            PolicyArg::Spread => P::Spread,
            PolicyArg::Pipeline => P::Pipeline,
            PolicyArg::Explicit => P::Explicit,
        }
    }
}

/// The cores a run may use: the flag, the scenario's `executor.cores`, or every core.
pub fn cores_of(flag: Option<Vec<usize>>, scenario_cores: &[usize]) -> anyhow::Result<Vec<usize>> {
    let all = crate::rt::allowed_cores();
    let chosen = flag.unwrap_or_else(|| scenario_cores.to_vec());
    if chosen.is_empty() {
        return Ok(all);
    }
    if let Some(c) = chosen.iter().find(|c| !all.contains(c)) {
        return Err(anyhow::Error::new(BadInput(format!(
            "core {c} does not exist on this machine (cores {all:?}): list existing cores in `executor.cores` or --cores"
        ))));
    }
    Ok(chosen)
}

/// `--svg FILE` can be written, checked before any planning: its folder exists and takes
/// a file, and it is not itself a folder. Bad input (exit 2) naming the path otherwise.
pub(crate) fn check_svg(path: &std::path::Path) -> anyhow::Result<()> {
    let bad =
        |why: String| anyhow::Error::new(BadInput(format!("--svg {}: {why}", path.display())));
    if path.is_dir() {
        return Err(bad(
            "is a directory: give a file name, e.g. schedule.svg".into()
        ));
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => std::path::Path::new("."),
    };
    if !dir.is_dir() {
        return Err(bad(format!(
            "the folder {} does not exist: create it or give a file in an existing folder",
            dir.display()
        )));
    }
    let probe = dir.join(format!(".phalanx-probe-{}", std::process::id()));
    std::fs::File::create(&probe).map_err(|e| {
        bad(format!(
            "cannot write into {} ({e}): give a file in a folder you can write",
            dir.display()
        ))
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Any model but seed 001: the offsets of its run settings, cores for its budgets.
pub fn model<M: crate::registry::Executable>(
    st: &scenario_file::ScenarioText,
    args: &Args,
) -> anyhow::Result<()> {
    let req = crate::request::RunRequest {
        policy: args.policy.map(Into::into),
        ..crate::request::RunRequest::default()
    };
    let sc = M::process(st, &Overrides::default())?;
    let settings = M::run_settings(st, &req)?;
    let cores = cores_of(args.cores.clone(), &settings.executor.cores)?;
    let n = sc.model.agents();
    let sched = super::run_model::model_schedule(st, &sc, &settings, &cores)?;
    let edges: Vec<(usize, usize, i64)> = (0..n)
        .flat_map(|to| sc.model.neighbours(to).iter().map(move |&from| (from, to)))
        .map(|(from, to)| {
            let age = schedule::expected_age_ns(&sched, (from, to), sc.publish_ns[from]);
            (from, to, age)
        })
        .collect();
    show(&settings.name, &sched, &edges, args)
}

/// The planned schedule drawn into `args.svg` (if given) and printed: scenario `name`,
/// `edges` (from, to, expected packet age).
pub(crate) fn show(
    name: &str,
    sched: &schedule::Schedule,
    edges: &[(usize, usize, i64)],
    args: &Args,
) -> anyhow::Result<()> {
    if let Some(path) = &args.svg {
        let d = ScheduleDiagram {
            title: format!(
                "Planned schedule: {name}, policy {} (T = {} ms)",
                sched.policy,
                sched.period_ns as f64 / 1e6
            ),
            period_ns: sched.period_ns,
            windows: windows(sched),
            edges: edges
                .iter()
                .map(|&(f, t, _)| (f as u32, t as u32))
                .collect(),
        };
        std::fs::write(path, latency_tools::schedule_plot::svg(&d))
            .with_context(|| format!("--svg {}: writing the drawing", path.display()))?;
    }
    print_schedule(name, sched, edges, args.json)
}

/// The schedule as `phalanx schedule` prints it: JSON, or the tables.
fn print_schedule(
    name: &str,
    sched: &schedule::Schedule,
    edges: &[(usize, usize, i64)],
    json: bool,
) -> anyhow::Result<()> {
    if json {
        let v = serde_json::json!({
            "schema_version": latency_tools::schema::SCHEDULE,
            "scenario": name,
            "policy": sched.policy,
            "period_ns": sched.period_ns,
            "agents": sched.slots,
            "utilisation": sched.utilisation.iter().map(|(c, u)| serde_json::json!({"core": c, "utilisation": u})).collect::<Vec<_>>(),
            "edges": edges.iter().map(|(f, t, a)| serde_json::json!({"from": f, "to": t, "expected_age_ns": a})).collect::<Vec<_>>(),
        });
        outln!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    outln!(
        "{} | policy {} | T = {} us",
        name,
        sched.policy,
        sched.period_ns / 1000
    );
    outln!(
        "{:>5} {:>4} {:>10} {:>10}",
        "agent",
        "core",
        "offset us",
        "budget us"
    );
    for s in &sched.slots {
        outln!(
            "{:>5} {:>4} {:>10.1} {:>10.1}",
            s.agent,
            s.core,
            s.offset_ns as f64 / 1e3,
            s.budget_ns as f64 / 1e3
        );
    }
    for (c, u) in &sched.utilisation {
        outln!("core {c}: utilisation {:.1} %", u * 100.0);
    }
    for (f, t, a) in edges {
        outln!(
            "edge {f}->{t}: expected packet age {:.1} us",
            *a as f64 / 1e3
        );
    }
    let mean = edges.iter().map(|e| e.2).sum::<i64>() as f64 / edges.len().max(1) as f64;
    outln!("mean expected packet age {:.1} us", mean / 1e3);
    Ok(())
}

/// Each agent's budget at its offset, on its core.
fn windows(sched: &schedule::Schedule) -> Vec<AgentWindow> {
    sched
        .slots
        .iter()
        .map(|s| AgentWindow {
            agent: s.agent as u32,
            core: Some(s.core as u32),
            offset_ns: s.offset_ns,
            budget_ns: Some(s.budget_ns),
            measured: None,
        })
        .collect()
}
