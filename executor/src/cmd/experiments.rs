//! `phalanx experiments`: the papers' experiments in one command (issue 8).
//!
//! Seed 001: the eight scenarios of `scenarios/` (triangle and surround formations, star
//! and chain topologies, local and worldwide networks) on real processes, one after the
//! other, through [`run_scenario`]. Seed 000: the four ring-of-3 double-integrator
//! scenarios (Figs 2-5) in virtual time through `phalanx simulate --continuous` (the
//! continuous reference, in `<name>/`), then on real processes through [`run_scenario`]
//! (each agent sampled on its own, in `<name>-processes/`). Each writes
//! its usual directory under `--out`; `index.html` there links every report and tabulates
//! the key numbers. The scenario files are the ones built into this binary (the same
//! text as `scenarios/` in the repository it was built from).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use latency_tools::RunSummary;
use latency_tools::summary::AgentSummary;

use crate::cmd::models::run_scenario;
use crate::cmd::simulate::OverrideArgs;
use crate::exit::Interrupted;
use crate::registry::SEED_000;
use crate::request::RunRequest;
use crate::scenario_file::ScenarioText;

/// Seed 001 (unicycle formations, real processes), in the papers' order.
const SEED_001: [(&str, &str); 8] = [
    (
        "triangle-star-local",
        include_str!("../../../scenarios/triangle-star-local.toml"),
    ),
    (
        "triangle-star-worldwide",
        include_str!("../../../scenarios/triangle-star-worldwide.toml"),
    ),
    (
        "triangle-chain-local",
        include_str!("../../../scenarios/triangle-chain-local.toml"),
    ),
    (
        "triangle-chain-worldwide",
        include_str!("../../../scenarios/triangle-chain-worldwide.toml"),
    ),
    (
        "surround-star-local",
        include_str!("../../../scenarios/surround-star-local.toml"),
    ),
    (
        "surround-star-worldwide",
        include_str!("../../../scenarios/surround-star-worldwide.toml"),
    ),
    (
        "surround-chain-local",
        include_str!("../../../scenarios/surround-chain-local.toml"),
    ),
    (
        "surround-chain-worldwide",
        include_str!("../../../scenarios/surround-chain-worldwide.toml"),
    ),
];

/// Run the papers' experiments: seed 001 on real processes, seed 000 in virtual time and
/// on real processes, and an index page linking every report.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output directory: one directory per experiment and index.html.
    #[arg(long, default_value = "out/experiments")]
    pub out: PathBuf,
    /// Seconds each run on processes lasts, overriding the scenarios' (seed 001: three
    /// laps after ts); the seed-000 runs in virtual time keep their own length.
    #[arg(long)]
    pub duration: Option<f64>,
}

/// What became of one experiment.
enum Outcome {
    Real(Box<RunSummary>),
    Consensus(serde_json::Value),
    Failed(String),
}

struct Experiment {
    seed: &'static str,
    /// Its directory under `--out`.
    name: String,
    outcome: Outcome,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // Checked once here, not once per scenario after the others ran.
    if let Some(d) = args.duration {
        agents::scenario::check_duration_flag(d).map_err(crate::exit::BadInput)?;
    }
    let started = Instant::now();
    crate::out_dir::create(&args.out)?;
    let mut done = Vec::new();
    let mut interrupted = seed_001(&args, &mut done);
    if !interrupted {
        seed_000_virtual(&args, &mut done);
        interrupted = seed_000_processes(&args, &mut done);
    }
    let elapsed_s = started.elapsed().as_secs_f64();
    let index = args.out.join("index.html");
    std::fs::write(&index, index_html(&done, args.duration, elapsed_s))
        .with_context(|| format!("writing {}", index.display()))?;
    outln!(
        "{} experiment(s) in {elapsed_s:.0} s; index: {}",
        done.len(),
        index.display()
    );
    if interrupted {
        return Err(anyhow::Error::new(Interrupted));
    }
    let failed: Vec<&str> = done
        .iter()
        .filter(|e| matches!(e.outcome, Outcome::Failed(_)))
        .map(|e| e.name.as_str())
        .collect();
    if !failed.is_empty() {
        anyhow::bail!(
            "{} experiment(s) failed: {}; index.html says why",
            failed.len(),
            failed.join(", ")
        );
    }
    Ok(())
}

/// The seed-001 scenarios on real processes; whether a stop signal ended one.
fn seed_001(args: &Args, done: &mut Vec<Experiment>) -> bool {
    for (name, text) in SEED_001 {
        outln!("seed 001: {name} (real processes) ...");
        let req = RunRequest {
            baseline: true,
            ..request(args, name, text, args.out.join(name))
        };
        let (outcome, interrupted) = match run_scenario(&req) {
            Ok(o) if o.failures.is_empty() => match o.summary {
                Some(s) => (Outcome::Real(Box::new(s)), o.interrupted),
                None => (Outcome::Consensus(o.json), o.interrupted),
            },
            Ok(o) => (Outcome::Failed(o.failures.join("; ")), o.interrupted),
            Err(e) => failed_or_stopped(&e),
        };
        if let Outcome::Failed(why) = &outcome {
            errln!("error: {name}: {why}");
        }
        done.push(Experiment {
            seed: "001",
            name: name.to_string(),
            outcome,
        });
        if interrupted {
            return true;
        }
    }
    false
}

/// The seed-000 scenarios in virtual time (the continuous reference).
fn seed_000_virtual(args: &Args, done: &mut Vec<Experiment>) {
    for (name, text) in SEED_000 {
        outln!("seed 000: {name} (virtual time) ...");
        let dir = args.out.join(name);
        let outcome = match continuous(name, text, &dir)
            .and_then(|()| read_json(&dir.join("summary.json")))
        {
            Ok(v) => Outcome::Consensus(v),
            Err(e) => Outcome::Failed(format!("{e:#}")),
        };
        if let Outcome::Failed(why) = &outcome {
            errln!("error: {name}: {why}");
        }
        done.push(Experiment {
            seed: "000",
            name: name.to_string(),
            outcome,
        });
    }
}

/// `phalanx simulate --continuous` of the scenario `text`, its files in `dir`.
fn continuous(name: &str, text: &str, dir: &Path) -> anyhow::Result<()> {
    let st = ScenarioText {
        name: format!("scenarios/{name}.toml"),
        text: text.into(),
    };
    let args = crate::cmd::simulate::Args {
        out: Some(dir.to_path_buf()),
        continuous: true,
        ..Default::default()
    };
    crate::cmd::models::for_scenario(&st)?.simulate(&st, &args)
}

/// The seed-000 scenarios on real processes; whether a stop signal ended one.
fn seed_000_processes(args: &Args, done: &mut Vec<Experiment>) -> bool {
    for (name, text) in SEED_000 {
        outln!("seed 000: {name} (real processes) ...");
        let (outcome, stop) = on_processes(args, name, text);
        if let Outcome::Failed(why) = &outcome {
            errln!("error: {name}: {why}");
        }
        done.push(Experiment {
            seed: "000",
            name: format!("{name}-processes"),
            outcome,
        });
        if stop {
            return true;
        }
    }
    false
}

/// Seed-000 scenario `name` on real processes, in `<out>/<name>-processes`: its summary,
/// and whether a stop signal ended it.
fn on_processes(args: &Args, name: &str, text: &str) -> (Outcome, bool) {
    let req = request(args, name, text, args.out.join(format!("{name}-processes")));
    match run_scenario(&req) {
        Ok(o) if o.failures.is_empty() => (Outcome::Consensus(o.json), o.interrupted),
        Ok(o) => (Outcome::Failed(o.failures.join("; ")), o.interrupted),
        Err(e) => failed_or_stopped(&e),
    }
}

/// The quiet run on processes of the built-in scenario `name` (`text`) into `out`, for
/// `--duration` seconds if given.
fn request(args: &Args, name: &str, text: &str, out: PathBuf) -> RunRequest {
    RunRequest {
        text: Some(ScenarioText {
            name: format!("scenarios/{name}.toml"),
            text: text.to_string(),
        }),
        out: Some(out),
        overrides: OverrideArgs {
            duration: args.duration,
            ..OverrideArgs::default()
        },
        quiet: true,
        ..RunRequest::default()
    }
}

/// A run that did not start: failed, and whether a stop signal was why (it came while the
/// run was starting, or before it, between two experiments).
fn failed_or_stopped(e: &anyhow::Error) -> (Outcome, bool) {
    (
        Outcome::Failed(format!("{e:#}")),
        e.downcast_ref::<Interrupted>().is_some(),
    )
}

fn read_json(path: &Path) -> anyhow::Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// How a seed-000 summary was integrated: `continuous`, or `sampled` with the plant
/// clock of a run on processes.
fn integration(v: &serde_json::Value) -> String {
    let how = v["integration"].as_str().unwrap_or("continuous");
    match v["plant_clock"].as_str() {
        Some(clock) => format!("{how}, processes ({clock} plant clock)"),
        None => how.to_string(),
    }
}

/// A number with `digits` decimals after scaling, or a dash.
fn num(v: Option<f64>, scale: f64, digits: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{:.*}", digits, x * scale),
        _ => "–".into(),
    }
}

/// The largest p99 packet age at use over an agent's incoming edges, µs.
fn age_p99_us(a: &AgentSummary) -> Option<f64> {
    a.metrics
        .iter()
        .filter(|(name, _)| name.starts_with("age_from_"))
        .filter_map(|(_, m)| m.p99_us)
        .fold(None, |acc: Option<f64>, v| {
            Some(acc.map_or(v, |a| a.max(v)))
        })
}

const STYLE: &str = "body{font-family:system-ui,sans-serif;margin:2em;max-width:80em;color:#222}\
table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}\
th{background:#f3f3f3}td.l,th.l{text-align:left}.fail{color:#a00}.note{color:#555;font-size:.9em}";

fn index_html(done: &[Experiment], duration: Option<f64>, elapsed_s: f64) -> String {
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>Phalanx experiments</title><style>{STYLE}</style></head><body>\n<h1>Phalanx: the papers' experiments</h1>\n"
    );
    let machine = done.iter().find_map(|e| match &e.outcome {
        Outcome::Real(s) => Some(&s.machine),
        _ => None,
    });
    let _ = write!(
        h,
        "<p class=\"note\">phalanx {} · {} experiment(s) in {:.0} s",
        html_escape::encode_double_quoted_attribute(env!("CARGO_PKG_VERSION")),
        done.len(),
        elapsed_s
    );
    if let Some(m) = machine {
        let _ = write!(
            h,
            " · {} · {} cores · kernel {}{}",
            html_escape::encode_double_quoted_attribute(&m.cpu_model),
            m.cores,
            html_escape::encode_double_quoted_attribute(&m.kernel),
            if m.preempt_rt { " (PREEMPT_RT)" } else { "" }
        );
    }
    if let Some(d) = duration {
        let _ = write!(
            h,
            " · seed-001 runs shortened to {d} s by --duration (the papers run three laps after ts)"
        );
    }
    h.push_str("</p>\n");

    seed_001_table(&mut h, done);
    seed_000_table(&mut h, done);
    h.push_str("</body></html>\n");
    h
}

/// A link to experiment `name`'s own report page.
fn report_link(name: &str) -> String {
    format!(
        "<a href=\"{0}/report.html\">{0}</a>",
        html_escape::encode_double_quoted_attribute(name)
    )
}

/// The seed-001 table of the index: per agent the steady errors, ages and costs.
fn seed_001_table(h: &mut String, done: &[Experiment]) {
    h.push_str(
        "<h2>Seed 001: active predictive formation tracking (real processes)</h2>\n\
<p class=\"note\">One SCHED_FIFO process per agent, packets over iceoryx2 shared memory. \
Steady error: |e_i| = |y_i − r − ρ_0i| after the steady window starts; prediction error: \
distance between a measured position and its prediction M samples earlier; packet age: \
receiver sample time minus sender stamp, largest p99 over the agent's incoming edges; \
lateness: wake-up minus planned release; CPU: thread CPU time per sample (law, prediction, \
observer), mean.</p>\n<table><tr><th class=\"l\">scenario</th><th>mode</th><th>M</th>\
<th>agent</th><th>steady max mm</th><th>steady rms mm</th><th>pred. err mm</th>\
<th>horizon misses</th><th>age p99 ms</th><th>lateness p99 µs</th><th>deadline misses</th>\
<th>CPU µs/sample</th></tr>\n",
    );
    for e in done.iter().filter(|e| e.seed == "001") {
        let link = report_link(&e.name);
        match &e.outcome {
            Outcome::Real(s) => {
                let rows = s.agents.len().max(1);
                for (i, a) in s.agents.iter().enumerate() {
                    h.push_str("<tr>");
                    if i == 0 {
                        let _ = write!(
                            h,
                            "<td class=\"l\" rowspan=\"{rows}\">{link}</td><td rowspan=\"{rows}\">{}</td><td rowspan=\"{rows}\">{}</td>",
                            html_escape::encode_double_quoted_attribute(s.mode.as_str()),
                            s.m
                        );
                    }
                    let _ = writeln!(
                        h,
                        "<td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                        a.id,
                        num(a.steady_error_max_m, 1e3, 2),
                        num(a.steady_error_rms_m, 1e3, 2),
                        num(a.prediction_error_max_m, 1e3, 3),
                        a.horizon_misses,
                        num(age_p99_us(a), 1e-3, 1),
                        num(a.metrics.get("lateness").and_then(|m| m.p99_us), 1.0, 0),
                        a.deadline_misses,
                        num(a.cpu_per_sample.total.mean_us, 1.0, 1),
                    );
                }
            }
            Outcome::Consensus(_) => {}
            Outcome::Failed(why) => failed_row(h, &link, why, 11),
        }
    }
    h.push_str("</table>\n");
}

/// The row of a failed experiment: its link, then why across the other `columns`.
fn failed_row(h: &mut String, link: &str, why: &str, columns: usize) {
    let _ = writeln!(
        h,
        "<tr><td class=\"l\">{link}</td><td class=\"l fail\" colspan=\"{columns}\">failed: {}</td></tr>",
        html_escape::encode_double_quoted_attribute(why)
    );
}

/// The seed-000 table of the index: the final consensus, tracking and observer errors.
fn seed_000_table(h: &mut String, done: &[Experiment]) {
    h.push_str(
        "<h2>Seed 000: Laplacian consensus of double integrators</h2>\n\
<p class=\"note\">Values at the end of the run. Continuous: the whole network integrated \
by RK4 in virtual time (the reference); processes: each agent its own SCHED_FIFO process, \
sampled at T, packets over iceoryx2 (<code>-processes</code>). Consensus error: the tracked \
quantity (velocity, or Ydot = xdot + λx for position consensus) minus its mean over the \
agents; tracking error: minus the reference; observer error: the coupled variable minus \
the leader's Luenberger estimate.</p>\n<table><tr><th class=\"l\">scenario</th>\
<th class=\"l\">integration</th><th class=\"l\">consensus</th><th class=\"l\">graph</th><th>leader</th><th>t s</th>\
<th>reference</th><th>centre</th><th>centre error</th><th>max |consensus err|</th>\
<th>max |tracking err|</th><th>max |observer err|</th><th>peak |u|</th></tr>\n",
    );
    for e in done.iter().filter(|e| e.seed == "000") {
        let link = report_link(&e.name);
        match &e.outcome {
            Outcome::Consensus(v) => {
                let f = |key: &str| v[key].as_f64();
                let sci = |key: &str| match f(key) {
                    Some(x) => format!("{x:.3e}"),
                    None => "–".into(),
                };
                let _ = writeln!(
                    h,
                    "<tr><td class=\"l\">{link}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                    html_escape::encode_double_quoted_attribute(&integration(v)),
                    html_escape::encode_double_quoted_attribute(
                        v["consensus"].as_str().unwrap_or("")
                    ),
                    html_escape::encode_double_quoted_attribute(v["graph"].as_str().unwrap_or("")),
                    v["leader"],
                    num(f("duration_s"), 1.0, 1),
                    num(f("final_reference"), 1.0, 4),
                    num(f("final_centre"), 1.0, 4),
                    sci("centre_tracking_error"),
                    sci("max_consensus_error"),
                    sci("max_tracking_error"),
                    sci("max_observer_error"),
                    num(f("peak_input"), 1.0, 4),
                );
            }
            Outcome::Real(_) => {}
            Outcome::Failed(why) => failed_row(h, &link, why, 12),
        }
    }
    h.push_str("</table>\n");
}
