//! `phalanx bench fault`: do the other agents miss more deadlines when a follower is killed
//! and restarted than in a run without the fault? (issue 7)
//!
//! The same scenario runs 2R times, a baseline run (no fault) and a fault run (the launcher
//! sends SIGKILL to the victim at `--kill-at`, `executor.on_fault` forced to `restart`)
//! alternating, so the host's noise hits both conditions alike. For every agent but the
//! victim it sums samples, deadline misses and skipped releases per condition, counts the
//! deadline misses in a window after the kill (the same window in both conditions: a
//! disturbance of a second is lost in a whole run's noise), and reports the restarts seen
//! and what the victim's followers coasted. `fault.json` in the
//! output directory is rewritten after every run, so a bench that fails half way still
//! leaves what it measured.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use agents::scenario::FaultPolicy;
use anyhow::Context;

use crate::cmd::models::run_scenario;
use crate::cmd::simulate::OverrideArgs;
use crate::exit::{BadInput, Interrupted};
use crate::registry::ScenarioFacts;
use crate::request::{KillSpec, RunRequest};
use crate::scenario_file;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML); the embedded default if omitted.
    pub scenario: Option<PathBuf>,
    /// Rounds; each is one baseline run and one fault run.
    #[arg(long, default_value_t = 3)]
    pub rounds: u32,
    /// Seconds each run lasts (overrides the scenario's duration).
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    pub duration: f64,
    /// The follower to kill [default: the first follower with followers of its own, else
    /// agent 1].
    #[arg(long)]
    pub victim: Option<usize>,
    /// When to kill it, seconds after t0 [default: the middle of the run].
    #[arg(long, allow_negative_numbers = true)]
    pub kill_at: Option<f64>,
    /// Where the runs write their files, and `fault.json`.
    #[arg(long, default_value = "out/bench-fault")]
    pub out: PathBuf,
    /// Print the result as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Run even when the scenario's pre-flight checks fail.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub baselines: crate::cmd::compare::BaselineArgs,
}

/// Length of the window after the kill in which deadline misses are counted separately,
/// s: it covers the death, the restart backoff and start lead (0.6 s by default), and the
/// restarted agent's first second.
const FAULT_WINDOW_S: f64 = 2.0;

/// The two conditions a round runs, in this order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Condition {
    Baseline,
    Fault,
}

impl Condition {
    fn as_str(self) -> &'static str {
        match self {
            Condition::Baseline => "baseline",
            Condition::Fault => "fault",
        }
    }
}

/// What the bench runs, checked before any process starts.
#[derive(Clone, Debug)]
struct Setup {
    scenario_name: String,
    agents: usize,
    victim: usize,
    /// The victim's children in the topology (they coast while it is dead).
    victim_followers: Vec<usize>,
    kill_at_s: f64,
    rounds: u32,
    duration_s: f64,
}

impl Setup {
    /// `[kill, kill + FAULT_WINDOW_S)` within the run, s after t0.
    fn window_s(&self) -> [f64; 2] {
        [
            self.kill_at_s,
            (self.kill_at_s + FAULT_WINDOW_S).min(self.duration_s),
        ]
    }
}

/// The follower the bench kills unless told: the first one (after the leader) with
/// followers of its own (its death disturbs them), else the first one. None when there is
/// no follower.
fn default_victim(facts: &ScenarioFacts) -> Option<usize> {
    let followers = (0..facts.agents).filter(|&i| i != facts.leader);
    followers
        .clone()
        .find(|&i| !facts.readers[i].is_empty())
        .or_else(|| followers.clone().next())
}

fn bad(message: String) -> anyhow::Error {
    anyhow::Error::new(BadInput(message))
}

/// Checks the flags against the scenario and fills in the defaults.
fn setup(args: &Args, scenario: &ScenarioFacts) -> anyhow::Result<Setup> {
    let n = scenario.agents;
    let leader = scenario.leader;
    if scenario.multi_host {
        return Err(bad(format!(
            "{} puts its agents on several hosts; bench fault runs on one host: give a scenario without `[hosts]`",
            scenario.name
        )));
    }
    if scenario.max_restarts == 0 {
        return Err(bad(format!(
            "{} sets executor.max_restarts = 0, so the victim would never be restarted: bench fault measures a kill and its restart; allow at least 1",
            scenario.name
        )));
    }
    let followers = followers_text(n, leader);
    let victim = match args.victim {
        Some(v) if v == leader => {
            return Err(bad(format!(
                "--victim {v} is the leader: killing it ends the run (its followers stop safely), so there is nothing to compare; give a follower, {followers}"
            )));
        }
        Some(v) if v >= n => {
            return Err(bad(format!(
                "--victim {v}: {} has agents 0 to {} ({leader} is the leader); give a follower, {followers}",
                scenario.name,
                n - 1
            )));
        }
        Some(v) => v,
        None => default_victim(scenario).ok_or_else(|| {
            bad(format!(
                "{} has no follower to kill: bench fault needs at least 2 agents",
                scenario.name
            ))
        })?,
    };
    let duration_s = args.duration;
    let kill_at_s = args.kill_at.unwrap_or(duration_s / 2.0);
    if !(kill_at_s.is_finite() && (0.0..duration_s).contains(&kill_at_s)) {
        return Err(bad(format!(
            "--kill-at {}: the runs last {duration_s} s after t0 (--duration): give a time in [0, {duration_s}) s",
            agents::number::number(kill_at_s)
        )));
    }
    Ok(Setup {
        scenario_name: scenario.name.clone(),
        agents: n,
        victim,
        victim_followers: scenario.readers[victim].clone(),
        kill_at_s,
        rounds: args.rounds,
        duration_s,
    })
}

/// The followers of a run of `n` agents with its `leader`, as the messages name them.
fn followers_text(n: usize, leader: usize) -> String {
    match leader {
        0 => format!("1 to {}", n.saturating_sub(1)),
        l if l + 1 == n => format!("0 to {}", l.saturating_sub(1)),
        l => format!("0 to {} but {l}", n - 1),
    }
}

/// One agent's counts in one run, from `summary.json`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct AgentCounts {
    samples: u64,
    deadline_misses: u64,
    skipped_releases: u64,
    coasted_samples: u64,
    restarts: u64,
}

impl AgentCounts {
    fn add(&mut self, o: &AgentCounts) {
        self.samples += o.samples;
        self.deadline_misses += o.deadline_misses;
        self.skipped_releases += o.skipped_releases;
        self.coasted_samples += o.coasted_samples;
        self.restarts += o.restarts;
    }
}

/// One event of `summary.json`'s `faults`.
#[derive(Clone, Debug, PartialEq)]
struct Event {
    t_s: f64,
    agent: usize,
    kind: String,
}

/// What one real run measured.
#[derive(Clone, Debug, Default, PartialEq)]
struct Trial {
    agents: Vec<AgentCounts>,
    events: Vec<Event>,
    /// (agent, s after t0) of every deadline miss, from `events.csv`.
    misses: Vec<(usize, f64)>,
}

impl Trial {
    /// Reads the counts of every agent and the fault events from a run's `summary.json`.
    fn from_summary(summary: &serde_json::Value) -> anyhow::Result<Trial> {
        let agents = summary["agents"]
            .as_array()
            .context("summary.json has no `agents` list")?;
        let number = |a: &serde_json::Value, i: usize, path: &[&str]| {
            path.iter()
                .fold(a, |v, key| &v[*key])
                .as_u64()
                .with_context(|| format!("summary.json: agents[{i}].{} missing", path.join(".")))
        };
        let agents = agents
            .iter()
            .enumerate()
            .map(|(i, a)| {
                Ok(AgentCounts {
                    samples: number(a, i, &["samples"])?,
                    deadline_misses: number(a, i, &["deadline_misses"])?,
                    // Seed 001's recorder counts them; every model's agent file too.
                    skipped_releases: number(a, i, &["counters", "skipped_releases"])
                        .or_else(|_| number(a, i, &["skipped_releases"]))?,
                    coasted_samples: number(a, i, &["coasted_samples"])?,
                    restarts: number(a, i, &["restarts"])?,
                })
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let events = summary["faults"]
            .as_array()
            .map(|events| {
                events
                    .iter()
                    .filter_map(|e| {
                        Some(Event {
                            t_s: e["t_s"].as_f64()?,
                            agent: e["agent"].as_u64()? as usize,
                            kind: e["kind"].as_str()?.to_string(),
                        })
                    })
                    .collect()
            })
            .unwrap_or_default();
        Ok(Trial {
            agents,
            events,
            misses: Vec::new(),
        })
    }

    /// Reads a run's `summary.json` and the deadline misses of its `events.csv`.
    fn read(dir: &Path) -> anyhow::Result<Trial> {
        let read = |name: &str| {
            let path = dir.join(name);
            std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))
        };
        let summary =
            serde_json::from_str(&read("summary.json")?).context("parsing summary.json")?;
        let mut trial = Trial::from_summary(&summary)?;
        trial.misses = deadline_misses(&read("events.csv")?);
        Ok(trial)
    }
}

/// (agent, t) of the `deadline_miss` rows of an `events.csv` (`t,agent,kind,peer,value_us`).
fn deadline_misses(events_csv: &str) -> Vec<(usize, f64)> {
    events_csv
        .lines()
        .skip(1)
        .filter_map(|line| {
            let mut f = line.split(',');
            let (t, agent, kind) = (f.next()?, f.next()?, f.next()?);
            (kind == "deadline_miss").then_some(())?;
            Some((agent.parse().ok()?, t.parse().ok()?))
        })
        .collect()
}

/// When the launcher killed the victim in one fault run, saw it dead and restarted it,
/// seconds after t0 (None: not in that run's events).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
struct KillTimes {
    round: u32,
    injected_s: Option<f64>,
    died_s: Option<f64>,
    restarted_s: Option<f64>,
}

impl KillTimes {
    fn of(trial: &Trial, victim: usize, round: u32) -> KillTimes {
        let first = |kind: &str, after: f64| {
            trial
                .events
                .iter()
                .find(|e| e.agent == victim && e.kind == kind && e.t_s >= after)
                .map(|e| e.t_s)
        };
        let injected_s = first("injected_kill", f64::NEG_INFINITY);
        let from = injected_s.unwrap_or(f64::NEG_INFINITY);
        KillTimes {
            round,
            injected_s,
            died_s: first("died", from),
            restarted_s: first("restarted", from),
        }
    }
}

/// Sums of one condition over its runs.
#[derive(Clone, Debug, Default)]
struct Sums {
    runs: u32,
    per_agent: Vec<AgentCounts>,
    /// The others' deadline misses and samples of each run, in run order.
    others_misses_per_run: Vec<u64>,
    others_samples_per_run: Vec<u64>,
    /// The others' deadline misses within `Setup::window_s` of each run.
    others_window_misses_per_run: Vec<u64>,
}

/// Everything measured so far.
#[derive(Clone, Debug)]
struct Tally {
    setup: Setup,
    baseline: Sums,
    fault: Sums,
    kills: Vec<KillTimes>,
}

impl Tally {
    fn new(setup: Setup) -> Tally {
        let zero = Sums {
            per_agent: vec![AgentCounts::default(); setup.agents],
            ..Sums::default()
        };
        Tally {
            setup,
            baseline: zero.clone(),
            fault: zero,
            kills: Vec::new(),
        }
    }

    fn sums(&self, condition: Condition) -> &Sums {
        match condition {
            Condition::Baseline => &self.baseline,
            Condition::Fault => &self.fault,
        }
    }

    fn add(&mut self, round: u32, condition: Condition, trial: &Trial) {
        let victim = self.setup.victim;
        let sums = match condition {
            Condition::Baseline => &mut self.baseline,
            Condition::Fault => &mut self.fault,
        };
        sums.runs += 1;
        let (mut misses, mut samples) = (0, 0);
        for (i, a) in trial.agents.iter().enumerate() {
            if let Some(s) = sums.per_agent.get_mut(i) {
                s.add(a);
            }
            if i != victim {
                misses += a.deadline_misses;
                samples += a.samples;
            }
        }
        sums.others_misses_per_run.push(misses);
        sums.others_samples_per_run.push(samples);
        let [from, to] = self.setup.window_s();
        let in_window = trial
            .misses
            .iter()
            .filter(|&&(i, t)| i != victim && t >= from && t < to)
            .count();
        sums.others_window_misses_per_run.push(in_window as u64);
        if condition == Condition::Fault {
            self.kills.push(KillTimes::of(trial, victim, round));
        }
    }

    fn report(&self, out: &Path, failed: Option<Failure>) -> Report {
        let s = &self.setup;
        let others: Vec<usize> = (0..s.agents).filter(|&i| i != s.victim).collect();
        let total = |sums: &Sums, ids: &[usize]| {
            let mut t = AgentCounts::default();
            for &i in ids {
                t.add(&sums.per_agent[i]);
            }
            t
        };
        let (ob, of) = (total(&self.baseline, &others), total(&self.fault, &others));
        let followers = &s.victim_followers;
        Report {
            schema_version: latency_tools::schema::BENCH_FAULT,
            scenario: s.scenario_name.clone(),
            victim: s.victim,
            victim_followers: followers.clone(),
            kill_at_s: s.kill_at_s,
            rounds: s.rounds,
            duration_s: s.duration_s,
            on_fault: FaultPolicy::Restart.as_str(),
            baseline_runs: self.baseline.runs,
            fault_runs: self.fault.runs,
            others_miss_rate_baseline: miss_rate(&ob),
            others_miss_rate_fault: miss_rate(&of),
            others_deadline_misses_baseline: ob.deadline_misses,
            others_deadline_misses_fault: of.deadline_misses,
            others_samples_baseline: ob.samples,
            others_samples_fault: of.samples,
            others_skipped_releases_baseline: ob.skipped_releases,
            others_skipped_releases_fault: of.skipped_releases,
            others_deadline_misses_per_run_baseline: self.baseline.others_misses_per_run.clone(),
            others_deadline_misses_per_run_fault: self.fault.others_misses_per_run.clone(),
            others_samples_per_run_baseline: self.baseline.others_samples_per_run.clone(),
            others_samples_per_run_fault: self.fault.others_samples_per_run.clone(),
            window_s: s.window_s(),
            others_deadline_misses_in_window_baseline: self
                .baseline
                .others_window_misses_per_run
                .iter()
                .sum(),
            others_deadline_misses_in_window_fault: self
                .fault
                .others_window_misses_per_run
                .iter()
                .sum(),
            others_deadline_misses_in_window_per_run_baseline: self
                .baseline
                .others_window_misses_per_run
                .clone(),
            others_deadline_misses_in_window_per_run_fault: self
                .fault
                .others_window_misses_per_run
                .clone(),
            restarts_seen: total(&self.fault, &(0..s.agents).collect::<Vec<_>>()).restarts,
            restarts_seen_baseline: total(&self.baseline, &(0..s.agents).collect::<Vec<_>>())
                .restarts,
            victim_samples_baseline: self.baseline.per_agent[s.victim].samples,
            victim_samples_fault: self.fault.per_agent[s.victim].samples,
            victim_followers_coasted_baseline: total(&self.baseline, followers).coasted_samples,
            victim_followers_coasted_fault: total(&self.fault, followers).coasted_samples,
            kills: self.kills.clone(),
            agents: others
                .iter()
                .map(|&i| {
                    let (b, f) = (&self.baseline.per_agent[i], &self.fault.per_agent[i]);
                    AgentRow {
                        id: i,
                        samples_baseline: b.samples,
                        samples_fault: f.samples,
                        deadline_misses_baseline: b.deadline_misses,
                        deadline_misses_fault: f.deadline_misses,
                        miss_rate_baseline: miss_rate(b),
                        miss_rate_fault: miss_rate(f),
                        skipped_releases_baseline: b.skipped_releases,
                        skipped_releases_fault: f.skipped_releases,
                        coasted_samples_baseline: b.coasted_samples,
                        coasted_samples_fault: f.coasted_samples,
                    }
                })
                .collect(),
            failed,
            out: out.display().to_string(),
        }
    }
}

/// Deadline misses per sample; None without samples.
fn miss_rate(c: &AgentCounts) -> Option<f64> {
    (c.samples > 0).then(|| c.deadline_misses as f64 / c.samples as f64)
}

/// The run that stopped the bench.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
struct Failure {
    round: u32,
    condition: &'static str,
    error: String,
}

/// One agent other than the victim, summed over the runs of each condition.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
struct AgentRow {
    id: usize,
    samples_baseline: u64,
    samples_fault: u64,
    deadline_misses_baseline: u64,
    deadline_misses_fault: u64,
    miss_rate_baseline: Option<f64>,
    miss_rate_fault: Option<f64>,
    skipped_releases_baseline: u64,
    skipped_releases_fault: u64,
    coasted_samples_baseline: u64,
    coasted_samples_fault: u64,
}

/// The bench's result: `--json` prints it, `fault.json` holds it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
struct Report {
    /// [`latency_tools::schema::BENCH_FAULT`].
    schema_version: u32,
    scenario: String,
    victim: usize,
    victim_followers: Vec<usize>,
    kill_at_s: f64,
    /// Rounds asked for; `baseline_runs` and `fault_runs` say how many ran to the end.
    rounds: u32,
    duration_s: f64,
    on_fault: &'static str,
    baseline_runs: u32,
    fault_runs: u32,
    others_miss_rate_baseline: Option<f64>,
    others_miss_rate_fault: Option<f64>,
    others_deadline_misses_baseline: u64,
    others_deadline_misses_fault: u64,
    others_samples_baseline: u64,
    others_samples_fault: u64,
    others_skipped_releases_baseline: u64,
    others_skipped_releases_fault: u64,
    others_deadline_misses_per_run_baseline: Vec<u64>,
    others_deadline_misses_per_run_fault: Vec<u64>,
    others_samples_per_run_baseline: Vec<u64>,
    others_samples_per_run_fault: Vec<u64>,
    /// `[kill, kill + 2 s)` (within the run), s after t0, in both conditions.
    window_s: [f64; 2],
    others_deadline_misses_in_window_baseline: u64,
    others_deadline_misses_in_window_fault: u64,
    others_deadline_misses_in_window_per_run_baseline: Vec<u64>,
    others_deadline_misses_in_window_per_run_fault: Vec<u64>,
    /// Restarts of any agent in the fault runs (in the baseline runs: next field; those
    /// come from the host stalling an agent long enough to look stuck).
    restarts_seen: u64,
    restarts_seen_baseline: u64,
    victim_samples_baseline: u64,
    victim_samples_fault: u64,
    victim_followers_coasted_baseline: u64,
    victim_followers_coasted_fault: u64,
    kills: Vec<KillTimes>,
    agents: Vec<AgentRow>,
    failed: Option<Failure>,
    out: String,
}

/// One run of a round (`--kill` in the fault run) and what it measured; a stop signal
/// seen before it starts ends the bench instead.
fn measure(
    args: &Args,
    overrides: &OverrideArgs,
    (round, condition): (u32, Condition),
    kill: KillSpec,
    stop: &AtomicBool,
) -> anyhow::Result<Trial> {
    let req = RunRequest {
        scenario: args.scenario.clone(),
        out: Some(
            args.out
                .join(format!("round-{round}-{}", condition.as_str())),
        ),
        overrides: overrides.clone(),
        on_fault: Some(FaultPolicy::Restart),
        kills: match condition {
            Condition::Baseline => Vec::new(),
            Condition::Fault => vec![kill],
        },
        quiet: true,
        force: args.force,
        ..RunRequest::default()
    };
    if stop.load(Ordering::Relaxed) {
        return Err(anyhow::Error::new(Interrupted));
    }
    let o = run_scenario(&req)?;
    if o.interrupted {
        return Err(anyhow::Error::new(Interrupted));
    }
    if !o.failures.is_empty() {
        anyhow::bail!("{}", o.failures.join("; "));
    }
    Trial::read(&o.dir)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if args.rounds == 0 || args.rounds > 100 {
        return Err(bad(format!(
            "--rounds {}: give 1 to 100 rounds (each is one baseline and one fault run)",
            args.rounds
        )));
    }
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 86_400.0) {
        return Err(bad(format!(
            "--duration {}: give the seconds each run lasts, in (0, 86400]",
            args.duration
        )));
    }
    let st = scenario_file::read(args.scenario.as_deref())?;
    let entry = crate::cmd::models::for_scenario(&st)?;
    let overrides = OverrideArgs {
        duration: Some(args.duration),
        ..OverrideArgs::default()
    };
    let facts = entry.facts(&st, &overrides.overrides())?;
    let setup = setup(&args, &facts).map_err(|e| e.context(st.name.clone()))?;
    crate::out_dir::create(&args.out)?;
    let result_path = args.out.join("fault.json");
    let kill = KillSpec {
        agent: setup.victim,
        at_s: setup.kill_at_s,
    };
    errln!(
        "bench fault: {}, {} round(s) of a baseline and a fault run, {} s each; agent {} killed at {} s, on_fault = restart",
        setup.scenario_name,
        setup.rounds,
        setup.duration_s,
        setup.victim,
        setup.kill_at_s
    );
    // A signal between two runs reaches no launcher: stop before the next run.
    let stop = crate::signals::stop_flag();
    let mut tally = Tally::new(setup.clone());
    let mut stopped: Option<(Failure, anyhow::Error)> = None;
    'rounds: for round in 1..=setup.rounds {
        for condition in [Condition::Baseline, Condition::Fault] {
            let measured = measure(&args, &overrides, (round, condition), kill, stop);
            match measured {
                Ok(trial) => {
                    tally.add(round, condition, &trial);
                    let sums = tally.sums(condition);
                    errln!(
                        "round {round}/{} {:<8}: the others missed {} deadlines in {} samples",
                        setup.rounds,
                        condition.as_str(),
                        sums.others_misses_per_run.last().copied().unwrap_or(0),
                        sums.others_samples_per_run.last().copied().unwrap_or(0)
                    );
                }
                // Bad input before anything ran (a pre-flight check, the scheduler): no table.
                Err(e)
                    if tally.baseline.runs == 0
                        && e.chain().any(|c| c.downcast_ref::<BadInput>().is_some()) =>
                {
                    return Err(e);
                }
                Err(e) => {
                    let failure = Failure {
                        round,
                        condition: condition.as_str(),
                        error: format!("{e:#}"),
                    };
                    stopped = Some((failure, e));
                    break 'rounds;
                }
            }
            write_result(&result_path, &tally.report(&args.out, None))?;
        }
    }
    let failed = stopped.as_ref().map(|(f, _)| f.clone());
    let report = tally.report(&args.out, failed);
    write_result(&result_path, &report)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_table(&report);
    }
    match stopped {
        None => Ok(()),
        Some((f, e)) => {
            if e.downcast_ref::<Interrupted>().is_some() {
                return Err(e);
            }
            Err(e.context(format!(
                "bench fault: round {} ({} run) failed; {} holds what the earlier runs measured",
                f.round,
                f.condition,
                result_path.display()
            )))
        }
    }
}

fn write_result(path: &Path, report: &Report) -> anyhow::Result<()> {
    latency_tools::files::write_atomic(path, serde_json::to_string_pretty(report)?.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

fn print_table(r: &Report) {
    let pct = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.2} %", 100.0 * v));
    outln!(
        "{}: agent {} killed at {} s of {} s runs (on_fault = restart); {} baseline and {} fault run(s), alternating",
        r.scenario,
        r.victim,
        r.kill_at_s,
        r.duration_s,
        r.baseline_runs,
        r.fault_runs
    );
    outln!("{:<34} {:>12} {:>12}", "", "baseline", "fault");
    let row = |name: &str, b: String, f: String| outln!("{name:<34} {b:>12} {f:>12}");
    let n = |b: u64, f: u64| (b.to_string(), f.to_string());
    let window = format!(
        "others' misses in [{:.1}, {:.1}) s",
        r.window_s[0], r.window_s[1]
    );
    let rows = [
        (
            "others' samples",
            n(r.others_samples_baseline, r.others_samples_fault),
        ),
        (
            "others' deadline misses",
            n(
                r.others_deadline_misses_baseline,
                r.others_deadline_misses_fault,
            ),
        ),
        (
            "others' miss rate",
            (
                pct(r.others_miss_rate_baseline),
                pct(r.others_miss_rate_fault),
            ),
        ),
        (
            &window,
            n(
                r.others_deadline_misses_in_window_baseline,
                r.others_deadline_misses_in_window_fault,
            ),
        ),
        (
            "others' skipped releases",
            n(
                r.others_skipped_releases_baseline,
                r.others_skipped_releases_fault,
            ),
        ),
        (
            "restarts (any agent)",
            n(r.restarts_seen_baseline, r.restarts_seen),
        ),
        (
            "victim's samples",
            n(r.victim_samples_baseline, r.victim_samples_fault),
        ),
    ];
    for (name, (b, f)) in rows {
        row(name, b, f);
    }
    if r.victim_followers.is_empty() {
        outln!("agent {} has no followers of its own", r.victim);
    } else {
        row(
            &format!("coasted by its followers {:?}", r.victim_followers),
            r.victim_followers_coasted_baseline.to_string(),
            r.victim_followers_coasted_fault.to_string(),
        );
    }
    let list = |v: &[u64]| v.iter().map(u64::to_string).collect::<Vec<_>>().join(", ");
    outln!(
        "others' deadline misses per run: baseline [{}], fault [{}]",
        list(&r.others_deadline_misses_per_run_baseline),
        list(&r.others_deadline_misses_per_run_fault)
    );
    outln!();
    print_agents_and_kills(r);
    outln!("files in {}/ (fault.json, one directory per run)", r.out);
}

/// The per-agent part of the table, each kill's times and the failure, if any.
fn print_agents_and_kills(r: &Report) {
    let pct = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.2} %", 100.0 * v));
    outln!(
        "{:>5} {:>19} {:>19} {:>21} {:>15}",
        "agent",
        "samples b / f",
        "misses b / f",
        "miss rate b / f",
        "skipped b / f"
    );
    for a in &r.agents {
        outln!(
            "{:>5} {:>19} {:>19} {:>21} {:>15}",
            a.id,
            format!("{} / {}", a.samples_baseline, a.samples_fault),
            format!(
                "{} / {}",
                a.deadline_misses_baseline, a.deadline_misses_fault
            ),
            format!("{} / {}", pct(a.miss_rate_baseline), pct(a.miss_rate_fault)),
            format!(
                "{} / {}",
                a.skipped_releases_baseline, a.skipped_releases_fault
            ),
        );
    }
    let secs = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3} s"));
    for k in &r.kills {
        outln!(
            "round {}: SIGKILL sent at {}, seen dead at {}, restarted at {}",
            k.round,
            secs(k.injected_s),
            secs(k.died_s),
            secs(k.restarted_s)
        );
    }
    if let Some(f) = &r.failed {
        outln!(
            "round {} ({} run) failed: {}; the numbers above are the runs before it",
            f.round,
            f.condition,
            f.error
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup(agents: usize, victim: usize, followers: Vec<usize>) -> Setup {
        Setup {
            scenario_name: "t".into(),
            agents,
            victim,
            victim_followers: followers,
            kill_at_s: 1.0,
            rounds: 2,
            duration_s: 2.0,
        }
    }

    fn counts(samples: u64, deadline_misses: u64, coasted_samples: u64) -> AgentCounts {
        AgentCounts {
            samples,
            deadline_misses,
            skipped_releases: deadline_misses / 2,
            coasted_samples,
            restarts: 0,
        }
    }

    fn facts(leader: usize, readers: Vec<Vec<usize>>) -> ScenarioFacts {
        ScenarioFacts {
            name: "t".into(),
            agents: readers.len(),
            leader,
            readers,
            max_restarts: 3,
            multi_host: false,
        }
    }

    #[test]
    fn default_victim_is_a_follower_with_followers_of_its_own() {
        let t = |spec| {
            let t = agents::topology::Topology::preset(spec).unwrap();
            facts(0, (0..t.len()).map(|i| t.children(i).to_vec()).collect())
        };
        assert_eq!(default_victim(&t("chain:3")), Some(1));
        assert_eq!(default_victim(&t("star:3")), Some(1));
        assert_eq!(default_victim(&t("chain:2")), Some(1));
        // A ring led by agent 2: every follower is read by another one.
        let ring = facts(2, vec![vec![1, 2], vec![2, 0], vec![0, 1]]);
        assert_eq!(default_victim(&ring), Some(0));
        assert_eq!(default_victim(&facts(1, vec![vec![], vec![0]])), Some(0));
        assert_eq!(default_victim(&facts(0, vec![vec![]])), None);
        assert_eq!(followers_text(3, 0), "1 to 2");
        assert_eq!(followers_text(3, 2), "0 to 1");
        assert_eq!(followers_text(4, 1), "0 to 3 but 1");
    }

    #[test]
    fn the_victim_is_left_out_of_the_others_and_rates_are_per_sample() {
        let mut tally = Tally::new(setup(3, 1, vec![2]));
        let baseline = Trial {
            agents: vec![counts(100, 1, 0), counts(100, 50, 0), counts(100, 3, 0)],
            events: Vec::new(),
            misses: vec![(0, 0.5), (2, 1.5)],
        };
        let mut fault = Trial {
            agents: vec![counts(100, 2, 0), counts(60, 40, 0), counts(100, 4, 7)],
            events: vec![
                Event {
                    t_s: 1.0,
                    agent: 1,
                    kind: "injected_kill".into(),
                },
                Event {
                    t_s: 1.01,
                    agent: 1,
                    kind: "died".into(),
                },
                Event {
                    t_s: 1.2,
                    agent: 1,
                    kind: "restarted".into(),
                },
            ],
            // Agent 1's misses are the victim's; 2.0 s is past the window [1, 2).
            misses: vec![(1, 1.1), (0, 1.0), (2, 1.9), (2, 2.0)],
        };
        fault.agents[1].restarts = 1;
        tally.add(1, Condition::Baseline, &baseline);
        tally.add(1, Condition::Fault, &fault);
        tally.add(2, Condition::Baseline, &baseline);
        let r = tally.report(Path::new("out"), None);
        assert_eq!((r.baseline_runs, r.fault_runs), (2, 1));
        assert_eq!(r.others_samples_baseline, 400);
        assert_eq!(r.others_deadline_misses_baseline, 8);
        assert_eq!(r.others_deadline_misses_fault, 6);
        assert_eq!(r.others_miss_rate_baseline, Some(0.02));
        assert_eq!(r.others_miss_rate_fault, Some(0.03));
        assert_eq!(r.others_deadline_misses_per_run_baseline, vec![4, 4]);
        assert_eq!(r.window_s, [1.0, 2.0]);
        assert_eq!(
            r.others_deadline_misses_in_window_per_run_baseline,
            vec![1, 1]
        );
        assert_eq!(r.others_deadline_misses_in_window_fault, 2);
        assert_eq!(r.restarts_seen, 1);
        assert_eq!(r.victim_followers_coasted_fault, 7);
        assert_eq!(r.victim_samples_fault, 60);
        let ids: Vec<usize> = r.agents.iter().map(|a| a.id).collect();
        assert_eq!(ids, vec![0, 2]);
        assert_eq!(
            r.kills,
            vec![KillTimes {
                round: 1,
                injected_s: Some(1.0),
                died_s: Some(1.01),
                restarted_s: Some(1.2),
            }]
        );
    }

    #[test]
    fn nothing_measured_gives_no_rate_rather_than_zero() {
        let r = Tally::new(setup(2, 1, Vec::new())).report(Path::new("out"), None);
        assert_eq!(r.others_miss_rate_baseline, None);
        assert_eq!(r.others_samples_fault, 0);
    }

    #[test]
    fn counts_come_from_summary_json_and_a_missing_field_is_an_error() {
        let summary = serde_json::json!({
            "agents": [
                {"samples": 10, "deadline_misses": 1, "counters": {"skipped_releases": 2},
                 "coasted_samples": 0, "restarts": 0},
                {"samples": 8, "deadline_misses": 0, "counters": {"skipped_releases": 0},
                 "coasted_samples": 3, "restarts": 1},
            ],
            "faults": [{"t_s": 0.5, "agent": 1, "kind": "injected_kill", "detail": ""}],
        });
        let t = Trial::from_summary(&summary).unwrap();
        assert_eq!(t.agents[0].skipped_releases, 2);
        assert_eq!(t.agents[1].restarts, 1);
        assert_eq!(t.events[0].kind, "injected_kill");
        let csv = "t,agent,kind,peer,value_us\n0.5,2,deadline_miss,,10.0\n0.6,0,late,,1.0\n";
        assert_eq!(deadline_misses(csv), vec![(2, 0.5)]);
        let broken = serde_json::json!({"agents": [{"samples": 1}]});
        let e = Trial::from_summary(&broken).unwrap_err().to_string();
        assert!(e.contains("agents[0].deadline_misses"), "{e}");
    }
}
