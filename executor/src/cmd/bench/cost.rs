//! `phalanx bench cost`: CPU cost of active prediction against the iterated-observer
//! baseline, both on the same generated scenarios with real processes.
//!
//! Per case (topology, number of agents n, delay bound M) it runs the scenario once per
//! mode with [`run_scenario`] and reads, per agent, the control-law evaluations and exact
//! ZOH steps per sample (counted where they happen) and the thread CPU time per sample
//! (law + prediction + observer, measured), over the steady window (`steady_cost` in
//! summary.json). The window starts at `ts + (d_0 - 1) M T`, `ts = d_0 M T`: before ts no law
//! runs, and until `(d_0 - 1) M T` later the observer baseline re-runs some ancestor from a
//! sample taken before ts, where its law is not evaluated. The table
//! and the plot sum the agents' medians for CPU time (steal time of a VM counts as thread
//! CPU time, so one stall moves a mean by milliseconds) and, in the worst case, for the
//! counts too; cost.json holds means and medians.
//!
//! Over the same window each record gives the consensus tracking error (5), so that what a
//! scheme costs stands next to what it buys: with `--mismatch F` every plant applies
//! `(1 + F) v` and `(1 + F) w`, in both modes, and the laws predict with a wrong model.
//! (On the chains and stars generated here both schemes still give the same inputs: a
//! parent's prediction is what the observer reconstructs from the same samples, relayed.)
//! `cost_error.svg` puts each case's law evaluations against its error.
//!
//! The normal case samples at spread offsets with delay uniform up to M T and 10 % loss.
//! `--worst-case` makes the counts deterministic: every offset 0, every delay exactly M T,
//! no loss, ideal plant clock. Offsets 0 put every agent's window at the same instant,
//! which the scheduler refuses to share on a core; the worst case therefore lists each
//! core once per agent it hosts, so agents on one core run one after the other in the
//! same period.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use agents::packet::Mode;
use agents::topology::HorizonRule;
use anyhow::Context as _;
use latency_tools::plot::{self, Chart, Series, Style};

use crate::cmd::models::run_scenario;
use crate::cmd::simulate::HorizonArg;
use crate::exit::{BadInput, Interrupted};
use crate::request::RunRequest;
use crate::scenario_file::ScenarioText;

/// Sample period of every generated scenario, ms.
const PERIOD_MS: f64 = 20.0;
/// Loss of every link in the normal case.
const LOSS: f64 = 0.1;
/// Version of the records in cost.json: 2 added `schema_version`, `mismatch` and the
/// steady errors.
const SCHEMA_VERSION: u32 = 2;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Topologies to compare.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "chain,star")]
    pub topologies: Vec<TopologyKind>,
    /// Numbers of agents, leader included (each at least 2).
    #[arg(long, value_delimiter = ',', default_value = "3,5,10,20")]
    pub sizes: Vec<usize>,
    /// Delay bounds M, in samples.
    #[arg(long = "M", value_delimiter = ',', default_value = "1,5,10")]
    pub m: Vec<usize>,
    /// Offsets 0 and every delay exactly M T, no loss: deterministic counts.
    #[arg(long)]
    pub worst_case: bool,
    /// Seconds counted per run, from ts + (d_0 - 1) M T (the steady window) to the end.
    #[arg(long, default_value_t = 2.0)]
    pub duration: f64,
    /// Horizon rule of the active scheme.
    #[arg(long, value_enum, default_value = "paper")]
    pub horizon: HorizonArg,
    /// Model error F of every agent's plant, in both modes: the plant applies (1 + F) v
    /// and (1 + F) w (`[plant] mismatch = [1 + F, 1 + F]`), e.g. 0.02; F in (-1, 9].
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub mismatch: f64,
    /// Directory for the runs, cost.json, cost_ratio.svg and cost_error.svg.
    #[arg(long, default_value = "out/bench-cost")]
    pub out: PathBuf,
    /// Print the records as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub baselines: crate::cmd::compare::BaselineArgs,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum TopologyKind {
    Chain,
    Star,
}

impl TopologyKind {
    fn as_str(self) -> &'static str {
        match self {
            TopologyKind::Chain => "chain",
            TopologyKind::Star => "star",
        }
    }

    /// `d_0`: the leader's depth.
    fn leader_depth(self, n: usize) -> usize {
        match self {
            TopologyKind::Chain => n,
            TopologyKind::Star => 2,
        }
    }
}

/// One case of the matrix.
#[derive(Clone, Copy, Debug)]
struct Case {
    topology: TopologyKind,
    n: usize,
    m: usize,
}

impl Case {
    /// Start of the steady window, `ts + (d_0 - 1) M T = (2 d_0 - 1) M T`: from then on every
    /// ancestor sample an observer starts from lies after ts.
    fn steady_s(&self) -> f64 {
        ((2 * self.topology.leader_depth(self.n) - 1) * self.m) as f64 * PERIOD_MS * 1e-3
    }

    fn label(&self) -> String {
        format!("{}{}-M{}", self.topology.as_str(), self.n, self.m)
    }
}

/// What one run of one mode measured, per agent in agent order.
#[derive(Clone, Debug, serde::Serialize)]
struct Record {
    schema_version: u32,
    topology: &'static str,
    n: usize,
    #[serde(rename = "M")]
    m: usize,
    mode: &'static str,
    worst_case: bool,
    horizon_rule: &'static str,
    /// `[plant] mismatch` of every agent: the true plant applies (v, w) scaled by these.
    mismatch: [f64; 2],
    /// Means over the steady window.
    law_evals_per_sample: Vec<f64>,
    zoh_steps_per_sample: Vec<f64>,
    cpu_ns_per_sample: Vec<f64>,
    /// Medians: a typical sample's counts, which a minority of samples disturbed by a
    /// stall of the machine does not move.
    law_evals_per_sample_median: Vec<u32>,
    zoh_steps_per_sample_median: Vec<u32>,
    /// Median CPU time per sample: steal time of the VM counts as thread CPU time, so a
    /// stall inflates the mean of the sample it hits.
    cpu_ns_per_sample_median: Vec<u64>,
    /// Samples counted per agent (those in the steady window).
    samples: Vec<u64>,
    /// Of those, samples that coasted, stopped safely, missed a horizon entry or their
    /// deadline.
    disturbed_samples: Vec<u64>,
    horizon_misses: u64,
    deadline_misses: u64,
    /// Consensus tracking error |e_i| (5) over the counted samples of all agents: RMS and
    /// largest, m; and the RMS per agent.
    steady_error_rms_m: f64,
    steady_error_max_m: f64,
    steady_error_rms_m_per_agent: Vec<f64>,
    dir: String,
}

impl Record {
    /// The sum over agents of `means` per sample, or of `medians` in a worst-case run.
    fn total(&self, medians: &[u32], means: &[f64]) -> f64 {
        if self.worst_case {
            medians.iter().map(|&v| f64::from(v)).sum()
        } else {
            means.iter().sum()
        }
    }
    fn total_law_evals(&self) -> f64 {
        self.total(
            &self.law_evals_per_sample_median,
            &self.law_evals_per_sample,
        )
    }
    fn total_zoh_steps(&self) -> f64 {
        self.total(
            &self.zoh_steps_per_sample_median,
            &self.zoh_steps_per_sample,
        )
    }
    /// Sum of the agents' median CPU time per sample, µs.
    fn total_cpu_us(&self) -> f64 {
        self.cpu_ns_per_sample_median.iter().sum::<u64>() as f64 * 1e-3
    }

    /// The errors over all agents from each agent's RMS, largest and samples counted.
    fn set_errors(&mut self, per_agent: &[(f64, f64, u64)]) {
        let samples: u64 = per_agent.iter().map(|e| e.2).sum();
        let squares: f64 = per_agent.iter().map(|e| e.0 * e.0 * e.2 as f64).sum();
        self.steady_error_rms_m = (squares / samples.max(1) as f64).sqrt();
        self.steady_error_max_m = per_agent.iter().map(|e| e.1).fold(0.0, f64::max);
        self.steady_error_rms_m_per_agent = per_agent.iter().map(|e| e.0).collect();
    }
}

/// A case that did not run, and why.
struct Skipped {
    case: String,
    mode: &'static str,
    why: String,
}

/// Checks the flags a scenario cannot check for itself.
fn check(args: &Args) -> anyhow::Result<()> {
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 3600.0) {
        return Err(anyhow::Error::new(BadInput(format!(
            "--duration {}: seconds counted per run, in (0, 3600]",
            args.duration
        ))));
    }
    if let Some(n) = args.sizes.iter().find(|&&n| n < 2) {
        return Err(anyhow::Error::new(BadInput(format!(
            "--sizes holds {n}: a formation needs a leader and at least one follower (n >= 2)"
        ))));
    }
    if let Some(m) = args.m.iter().find(|&&m| m == 0) {
        return Err(anyhow::Error::new(BadInput(format!(
            "--M holds {m}: M, the delay bound in samples, is at least 1"
        ))));
    }
    let f = args.mismatch;
    if !(f.is_finite() && f > -1.0 && f <= 9.0) {
        return Err(anyhow::Error::new(BadInput(format!(
            "--mismatch {f}: the plant applies (1 + F) v and (1 + F) w, so F must lie in (-1, 9] \
             (a factor 1 + F in (0, 10], as [plant] mismatch allows), e.g. 0.02"
        ))));
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    check(&args)?;
    let horizon = HorizonRule::from(args.horizon);
    check_cases(&args, horizon)?;
    let started = Instant::now();
    crate::out_dir::create(&args.out)?;
    let mut records = Vec::new();
    let mut skipped = Vec::new();
    let mut interrupted = false;
    'cases: for &topology in &args.topologies {
        for &n in &args.sizes {
            for &m in &args.m {
                let case = Case { topology, n, m };
                for mode in [Mode::Active, Mode::Observer] {
                    if !args.json {
                        errln!("running {} {} ...", case.label(), mode.as_str());
                    }
                    match run_case(&args, case, mode, horizon)? {
                        Ran::Record(r) => records.push(*r),
                        Ran::Skipped(why) => {
                            errln!("skipped {} {}: {why}", case.label(), mode.as_str());
                            skipped.push(Skipped {
                                case: case.label(),
                                mode: mode.as_str(),
                                why,
                            });
                        }
                        Ran::Interrupted => {
                            interrupted = true;
                            break 'cases;
                        }
                    }
                }
            }
        }
    }

    let json = serde_json::to_string_pretty(&records)?;
    let json_path = args.out.join("cost.json");
    std::fs::write(&json_path, &json)
        .with_context(|| format!("writing {}", json_path.display()))?;
    let svg_path = args.out.join("cost_ratio.svg");
    std::fs::write(&svg_path, ratio_plot(&records, args.worst_case)?)
        .with_context(|| format!("writing {}", svg_path.display()))?;
    let svg_path = args.out.join("cost_error.svg");
    std::fs::write(&svg_path, error_plot(&records, args.mismatch)?)
        .with_context(|| format!("writing {}", svg_path.display()))?;
    if args.json {
        outln!("{json}");
    } else {
        out!("{}", table(&records, args.worst_case, args.mismatch));
        for s in &skipped {
            outln!("skipped {} {}: {}", s.case, s.mode, s.why);
        }
        outln!(
            "files in {}/ (cost.json, cost_ratio.svg, cost_error.svg, one run directory per case and mode)",
            args.out.display()
        );
    }
    errln!(
        "bench cost: {} run(s), {} skipped, {:.0} s",
        records.len(),
        skipped.len(),
        started.elapsed().as_secs_f64()
    );
    if interrupted {
        return Err(anyhow::Error::new(Interrupted));
    }
    anyhow::ensure!(
        !records.is_empty(),
        "bench cost measured nothing: every case was skipped (see above)"
    );
    Ok(())
}

enum Ran {
    Record(Box<Record>),
    Skipped(String),
    Interrupted,
}

/// Runs one case in one mode. Bad input (a pre-flight check, the packet capacity, the
/// scheduler) skips the case; anything else is an error of the bench.
/// Refuses, before any run, flags that make some case's scenario invalid (e.g. `--sizes`
/// beyond what a topology or a packet holds): a bench that would skip cases measures less
/// than it says.
fn check_cases(args: &Args, horizon: HorizonRule) -> anyhow::Result<()> {
    for &topology in &args.topologies {
        for &n in &args.sizes {
            for &m in &args.m {
                let case = Case { topology, n, m };
                for mode in [Mode::Active, Mode::Observer] {
                    let name = format!("cost-{}-{}", case.label(), mode.as_str());
                    let text = ScenarioText {
                        name: format!("<bench cost {name}>"),
                        text: scenario_toml(&name, case, mode, horizon, args),
                    };
                    crate::cmd::models::for_scenario(&text)?.facts(&text, &Default::default()).map_err(|e| {
                        anyhow::Error::new(BadInput(format!(
                            "--topologies {} --sizes {n} --M {m}: no valid scenario ({e:#}); choose smaller sizes or M",
                            topology.as_str()
                        )))
                    })?;
                }
            }
        }
    }
    Ok(())
}

fn run_case(args: &Args, case: Case, mode: Mode, horizon: HorizonRule) -> anyhow::Result<Ran> {
    let name = format!("cost-{}-{}", case.label(), mode.as_str());
    let text = scenario_toml(&name, case, mode, horizon, args);
    let cores = args.worst_case.then(|| shared_cores(case.n));
    let req = RunRequest {
        text: Some(ScenarioText {
            name: format!("<bench cost {}>", name),
            text,
        }),
        out: Some(args.out.join(&name)),
        cores,
        quiet: true,
        baseline: false,
        ..RunRequest::default()
    };
    let outcome = match run_scenario(&req) {
        Ok(o) => o,
        // Stopped while it started: the cases measured so far are still written.
        Err(e) if e.downcast_ref::<Interrupted>().is_some() => return Ok(Ran::Interrupted),
        Err(e) if e.chain().any(|c| c.downcast_ref::<BadInput>().is_some()) => {
            return Ok(Ran::Skipped(format!("{e:#}")));
        }
        Err(e) => return Err(e.context(format!("bench cost: {name}"))),
    };
    if outcome.interrupted {
        return Ok(Ran::Interrupted);
    }
    if !outcome.failures.is_empty() {
        return Ok(Ran::Skipped(format!(
            "agent(s) failed: {}",
            outcome.failures.join("; ")
        )));
    }
    let Some(s) = &outcome.summary else {
        return Ok(Ran::Skipped(format!(
            "model \"{}\" counts no law evaluations or ZOH steps (the unicycle does)",
            outcome.model
        )));
    };
    let mut r = Record {
        schema_version: SCHEMA_VERSION,
        topology: case.topology.as_str(),
        n: case.n,
        m: case.m,
        mode: mode.as_str(),
        worst_case: args.worst_case,
        horizon_rule: horizon.as_str(),
        mismatch: plant_mismatch(args.mismatch),
        law_evals_per_sample: Vec::with_capacity(case.n),
        zoh_steps_per_sample: Vec::with_capacity(case.n),
        cpu_ns_per_sample: Vec::with_capacity(case.n),
        law_evals_per_sample_median: Vec::with_capacity(case.n),
        zoh_steps_per_sample_median: Vec::with_capacity(case.n),
        cpu_ns_per_sample_median: Vec::with_capacity(case.n),
        samples: Vec::with_capacity(case.n),
        disturbed_samples: Vec::with_capacity(case.n),
        horizon_misses: s.totals.horizon_misses,
        deadline_misses: s.totals.deadline_misses,
        steady_error_rms_m: f64::NAN,
        steady_error_max_m: f64::NAN,
        steady_error_rms_m_per_agent: Vec::with_capacity(case.n),
        dir: outcome.dir.display().to_string(),
    };
    let mut errors = Vec::with_capacity(case.n);
    for a in &s.agents {
        let Some(after) = &a.steady_cost else {
            return Ok(Ran::Skipped(format!(
                "agent {} recorded no sample in the steady window from {:.2} s",
                a.id,
                case.steady_s()
            )));
        };
        r.law_evals_per_sample.push(after.law_evals_per_sample_mean);
        r.zoh_steps_per_sample.push(after.zoh_steps_per_sample_mean);
        r.cpu_ns_per_sample.push(after.cpu_ns_per_sample_mean);
        r.law_evals_per_sample_median
            .push(after.law_evals_per_sample_median);
        r.zoh_steps_per_sample_median
            .push(after.zoh_steps_per_sample_median);
        r.cpu_ns_per_sample_median
            .push(after.cpu_ns_per_sample_median);
        r.samples.push(after.samples);
        r.disturbed_samples.push(after.disturbed_samples);
        let nan = f64::NAN;
        errors.push((
            after.error_rms_m.unwrap_or(nan),
            after.error_max_m.unwrap_or(nan),
            after.samples,
        ));
    }
    r.set_errors(&errors);
    Ok(Ran::Record(Box::new(r)))
}

/// Each core of the machine once per agent it hosts, round robin: with offsets 0 every
/// agent's window starts at the same instant, and the scheduler gives each entry of the
/// core list one window.
fn shared_cores(n: usize) -> Vec<usize> {
    let all = crate::rt::allowed_cores();
    if all.is_empty() {
        return Vec::new();
    }
    (0..n).map(|i| all[i % all.len()]).collect()
}

/// `[plant] mismatch` for a model error F: both factors 1 + F.
fn plant_mismatch(f: f64) -> [f64; 2] {
    [1.0 + f, 1.0 + f]
}

/// The scenario of one case as TOML: `preset` topology, a fixed formation (one world-frame
/// offset per follower, so any n works), the figure-eight, T = 20 ms, the plant's mismatch
/// from `--mismatch`.
fn scenario_toml(name: &str, case: Case, mode: Mode, horizon: HorizonRule, args: &Args) -> String {
    let (worst_case, counted_s) = (args.worst_case, args.duration);
    let n = case.n;
    let bound_ms = case.m as f64 * PERIOD_MS;
    let offsets: Vec<String> = (1..n)
        .map(|i| {
            let row = i.div_ceil(2) as f64;
            let side = if i % 2 == 1 { -1.0 } else { 1.0 };
            format!("[{:?}, {:?}]", -0.5 * row, 0.5 * row * side)
        })
        .collect();
    let mut t = String::new();
    let _ = writeln!(t, "name = \"{name}\"");
    let _ = writeln!(
        t,
        "description = \"bench cost: {} agents, M = {}, {}{}\"",
        case.n,
        case.m,
        mode.as_str(),
        if worst_case { ", worst case" } else { "" }
    );
    let _ = writeln!(t, "period_ms = {PERIOD_MS:?}");
    let _ = writeln!(t, "M = {}", case.m);
    let _ = writeln!(t, "horizon_rule = \"{}\"", horizon.as_str());
    let _ = writeln!(t, "mode = \"{}\"", mode.as_str());
    let _ = writeln!(t, "duration_s = {:?}", case.steady_s() + counted_s);
    let _ = writeln!(t, "steady_after_s = {:?}", case.steady_s());
    let _ = writeln!(t, "seed = 1\n");
    let _ = writeln!(t, "[reference]\nkind = \"figure-eight\"\n");
    let _ = writeln!(
        t,
        "[topology]\npreset = \"{}:{n}\"\n",
        case.topology.as_str()
    );
    let _ = writeln!(
        t,
        "[formation]\nkind = \"fixed\"\noffsets = [{}]\n",
        offsets.join(", ")
    );
    if worst_case {
        let zeros = vec!["0.0"; n].join(", ");
        let _ = writeln!(t, "[offsets]\npolicy = \"explicit\"\nms = [{zeros}]\n");
        let _ = writeln!(
            t,
            "[network]\ndelay = {{ kind = \"fixed\", ms = {bound_ms:?} }}\nloss = 0.0\n"
        );
        let _ = writeln!(t, "[plant]\nclock = \"ideal\"");
    } else {
        let _ = writeln!(t, "[offsets]\npolicy = \"spread\"\n");
        let _ = writeln!(
            t,
            "[network]\ndelay = {{ kind = \"uniform\", min_ms = 0.0, max_ms = {bound_ms:?} }}\nloss = {LOSS:?}\n"
        );
        let _ = writeln!(t, "[plant]\nclock = \"wall\"");
    }
    let [fv, fw] = plant_mismatch(args.mismatch);
    let _ = writeln!(t, "mismatch = [{fv:?}, {fw:?}]");
    t
}

/// The two modes of one case, when both ran.
fn pairs(records: &[Record]) -> Vec<(&Record, &Record)> {
    records
        .iter()
        .filter(|r| r.mode == Mode::Active.as_str())
        .filter_map(|a| {
            records
                .iter()
                .find(|o| {
                    o.mode == Mode::Observer.as_str()
                        && o.topology == a.topology
                        && o.n == a.n
                        && o.m == a.m
                })
                .map(|o| (a, o))
        })
        .collect()
}

fn ratio(observer: f64, active: f64) -> f64 {
    if active > 0.0 {
        observer / active
    } else {
        f64::NAN
    }
}

/// Totals over the agents per mode, and observer / active, with each mode's steady error.
fn table(records: &[Record], worst_case: bool, mismatch: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "per sample in the steady window, summed over the agents: law evaluations and ZOH steps ({}), thread CPU time (median)",
        if worst_case {
            "median; worst case: offsets 0, every delay M T"
        } else {
            "mean; spread offsets, delay uniform up to M T, 10 % loss"
        }
    );
    let _ = writeln!(
        s,
        "ratio = observer / active (> 1: active prediction is cheaper); disturbed = samples that coasted, stopped safely or missed a horizon entry or deadline (active/observer)"
    );
    let _ = writeln!(
        s,
        "error = |y_i - r - rho_0i| over the same samples and all agents, RMS and max, mm; model error F = {mismatch} (plant mismatch [1 + F, 1 + F])"
    );
    let _ = writeln!(
        s,
        "{:<8} {:>3} {:>3} | {:>9} {:>9} {:>6} | {:>9} {:>9} {:>6} | {:>9} {:>9} {:>6} | {:>9} {:>9} {:>9} {:>9} | {:>9}",
        "topology",
        "n",
        "M",
        "laws act",
        "laws obs",
        "ratio",
        "zoh act",
        "zoh obs",
        "ratio",
        "cpu us a",
        "cpu us o",
        "ratio",
        "rms mm a",
        "rms mm o",
        "max mm a",
        "max mm o",
        "disturbed"
    );
    for (a, o) in pairs(records) {
        let disturbed = |r: &Record| r.disturbed_samples.iter().sum::<u64>();
        let _ = writeln!(
            s,
            "{:<8} {:>3} {:>3} | {:>9.1} {:>9.1} {:>6.2} | {:>9.1} {:>9.1} {:>6.2} | {:>9.1} {:>9.1} {:>6.2} | {:>9.3} {:>9.3} {:>9.3} {:>9.3} | {:>9}",
            a.topology,
            a.n,
            a.m,
            a.total_law_evals(),
            o.total_law_evals(),
            ratio(o.total_law_evals(), a.total_law_evals()),
            a.total_zoh_steps(),
            o.total_zoh_steps(),
            ratio(o.total_zoh_steps(), a.total_zoh_steps()),
            a.total_cpu_us(),
            o.total_cpu_us(),
            ratio(o.total_cpu_us(), a.total_cpu_us()),
            a.steady_error_rms_m * 1e3,
            o.steady_error_rms_m * 1e3,
            a.steady_error_max_m * 1e3,
            o.steady_error_max_m * 1e3,
            format!("{}/{}", disturbed(a), disturbed(o))
        );
    }
    s
}

/// Law evaluations per sample (summed over the agents, as in the table) against the
/// steady RMS error, one point per topology, n, M and mode, on log-log axes.
fn error_plot(records: &[Record], mismatch: f64) -> anyhow::Result<String> {
    let mut keys: Vec<(&str, &str)> = records.iter().map(|r| (r.topology, r.mode)).collect();
    keys.sort();
    keys.dedup();
    let series = keys
        .iter()
        .enumerate()
        .map(|(c, &(topology, mode))| Series {
            name: format!("{topology}, {mode}"),
            style: Style::Points,
            colour: c,
            points: records
                .iter()
                .filter(|r| r.topology == topology && r.mode == mode)
                .map(|r| (r.total_law_evals(), r.steady_error_rms_m * 1e3))
                .collect(),
        })
        .collect();
    let title = format!("Cost against accuracy per case, model error F = {mismatch}");
    plot::log_log_chart(&Chart {
        title: &title,
        x_label: "law evaluations per sample, all agents",
        y_label: "steady RMS error (mm)",
        series,
        equal_aspect: false,
        y_from_zero: false,
        log_y: true,
    })
    .context("drawing cost_error.svg")
}

/// Observer / active against n, one line per topology and M: counted law evaluations
/// (solid) and measured median CPU time (dashed), on a log axis around the line ratio = 1.
fn ratio_plot(records: &[Record], worst_case: bool) -> anyhow::Result<String> {
    let pairs = pairs(records);
    let mut keys: Vec<(&str, usize)> = pairs.iter().map(|(a, _)| (a.topology, a.m)).collect();
    keys.sort();
    keys.dedup();
    let mut series = Vec::new();
    for (c, &(topology, m)) in keys.iter().enumerate() {
        let of = |f: fn(&Record) -> f64| -> Vec<(f64, f64)> {
            let mut p: Vec<(f64, f64)> = pairs
                .iter()
                .filter(|(a, _)| a.topology == topology && a.m == m)
                .map(|(a, o)| (a.n as f64, ratio(f(o), f(a))))
                .collect();
            p.sort_by(|x, y| x.0.total_cmp(&y.0));
            p
        };
        series.push(Series {
            name: format!("{topology}, M = {m}: law evaluations"),
            style: Style::Line,
            colour: c,
            points: of(Record::total_law_evals),
        });
        series.push(Series {
            name: format!("{topology}, M = {m}: CPU time"),
            style: Style::Dashed,
            colour: c,
            points: of(Record::total_cpu_us),
        });
    }
    if let (Some(lo), Some(hi)) = (
        pairs.iter().map(|(a, _)| a.n).min(),
        pairs.iter().map(|(a, _)| a.n).max(),
    ) {
        series.push(Series {
            name: "equal cost".into(),
            style: Style::Reference,
            colour: 0,
            points: vec![(lo as f64, 1.0), (hi as f64, 1.0)],
        });
    }
    let title = if worst_case {
        "Cost ratio observer / active per sample (worst case)"
    } else {
        "Cost ratio observer / active per sample"
    };
    plot::chart(&Chart {
        title,
        x_label: "agents n",
        y_label: "observer / active",
        series,
        equal_aspect: false,
        y_from_zero: false,
        log_y: true,
    })
    .context("drawing cost_ratio.svg")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(mismatch: f64, worst_case: bool) -> Args {
        Args {
            topologies: vec![TopologyKind::Chain],
            sizes: vec![3],
            m: vec![2],
            worst_case,
            duration: 1.0,
            horizon: HorizonArg::Paper,
            mismatch,
            out: PathBuf::from("unused"),
            json: false,
            baselines: Default::default(),
        }
    }

    #[test]
    fn mismatch_sets_the_same_plant_for_both_modes_in_every_case() {
        for worst_case in [false, true] {
            for topology in [TopologyKind::Chain, TopologyKind::Star] {
                let case = Case {
                    topology,
                    n: 4,
                    m: 2,
                };
                for mode in [Mode::Active, Mode::Observer] {
                    let a = args(0.02, worst_case);
                    let text = scenario_toml("t", case, mode, HorizonRule::Paper, &a);
                    let scenario = agents::scenario::parse("t.toml", &text).unwrap();
                    assert_eq!(scenario.mismatch, [1.02, 1.02], "{text}");
                }
            }
        }
        let text = scenario_toml(
            "t",
            Case {
                topology: TopologyKind::Chain,
                n: 3,
                m: 1,
            },
            Mode::Active,
            HorizonRule::Paper,
            &args(0.0, false),
        );
        assert_eq!(
            agents::scenario::parse("t.toml", &text).unwrap().mismatch,
            [1.0, 1.0]
        );
    }

    #[test]
    fn the_errors_over_all_agents_weigh_each_agent_by_its_samples() {
        let mut r = Record {
            schema_version: SCHEMA_VERSION,
            topology: "chain",
            n: 2,
            m: 1,
            mode: "active",
            worst_case: false,
            horizon_rule: "paper",
            mismatch: [1.0, 1.0],
            law_evals_per_sample: Vec::new(),
            zoh_steps_per_sample: Vec::new(),
            cpu_ns_per_sample: Vec::new(),
            law_evals_per_sample_median: Vec::new(),
            zoh_steps_per_sample_median: Vec::new(),
            cpu_ns_per_sample_median: Vec::new(),
            samples: Vec::new(),
            disturbed_samples: Vec::new(),
            horizon_misses: 0,
            deadline_misses: 0,
            steady_error_rms_m: f64::NAN,
            steady_error_max_m: f64::NAN,
            steady_error_rms_m_per_agent: Vec::new(),
            dir: String::new(),
        };
        // 1 sample of error 3, and 3 samples of RMS 1: sqrt((9 + 3) / 4).
        r.set_errors(&[(3.0, 3.0, 1), (1.0, 1.5, 3)]);
        assert!((r.steady_error_rms_m - 3f64.sqrt()).abs() < 1e-15);
        assert_eq!(r.steady_error_max_m, 3.0);
        assert_eq!(r.steady_error_rms_m_per_agent, [3.0, 1.0]);
    }
}
