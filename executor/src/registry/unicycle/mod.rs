//! Seed 001, the unicycle of the time-variant consensus paper, as the executor runs it:
//! its scenario read from the file by seed 001's parser, its pre-flight checks, its
//! schedule (budgets measured by a short simulation, `pipeline` along the topology) and
//! what the one path of `run`, `simulate` and `schedule` asks of it: its
//! whole sample for the stream ([`Executable::sample_record`]), its meta for seed 001's
//! files ([`Executable::paper_meta`]: trajectories, reference, condition 26, the report
//! with the active-prediction and observer CPU phases) and its table.

use std::cell::{OnceCell, RefCell};
use std::path::{Path, PathBuf};
use std::rc::Rc;

use agents::plan::Plan;
use agents::preflight;
use agents::run_records::SampleRecord;
use agents::runner::Logged;
use agents::scenario::{self, Overrides, Scenario};
use agents::unicycle::{Unicycle, UnicycleConfig, UnicycleRecord};

use super::{Claims, Executable, HostPlan, ProcessScenario, RunSettings, ScenarioFacts};
use crate::exit::BadInput;
use crate::request::RunRequest;
use crate::scenario_file::ScenarioText;

pub(crate) mod bench;
pub(crate) mod meta;
pub(crate) mod schedule;
pub(crate) mod table;

/// Seed 001's pre-flight of one plan ([`preflight::check`]: condition (26), the heading
/// limit, the wheels, capacities) and, once asked for, `c2` of (30) for the bound (32).
struct Checked {
    plan: Plan,
    preflight: preflight::Preflight,
    reference_step_max: OnceCell<f64>,
}

impl Checked {
    /// `c2` of (30), [`preflight::reference_step_max`], computed on the first call.
    fn reference_step_max(&self) -> f64 {
        *self
            .reference_step_max
            .get_or_init(|| preflight::reference_step_max(&self.plan))
    }
}

thread_local! {
    /// The plan checked last on this thread, with its checks.
    static CHECKED: RefCell<Option<Rc<Checked>>> = const { RefCell::new(None) };
}

/// The checks of `plan`, computed once per plan on each thread: a simulation asks for
/// them three times (refusing a failing scenario, the summary's condition (26) and
/// heading limit, and in a sweep the claims (32), which need `c2` for two bounds), and
/// the seeds of a sweep's point share one plan. Each check walks 20 000 instants of a
/// lap; done three times, that was about 40 % of a short sweep run's CPU (measured
/// again without it on 2026-12-25: the worldwide sweep's user CPU 15.8 s, against 8.1 s).
/// A memo of pure functions of the plan, compared whole: what a caller gets never
/// depends on what was asked before, only how soon.
fn checked(plan: &Plan) -> Rc<Checked> {
    CHECKED.with_borrow_mut(|last| match last {
        Some(c) if c.plan == *plan => Rc::clone(c),
        _ => {
            let c = Rc::new(Checked {
                plan: plan.clone(),
                preflight: preflight::check(plan),
                reference_step_max: OnceCell::new(),
            });
            *last = Some(Rc::clone(&c));
            c
        }
    })
}

/// Forgets this thread's memo of [`checked`]: `bench simulate` times each `phalanx
/// simulate` as a process of its own would run it, its checks computed.
pub(crate) fn forget_checks() {
    CHECKED.with_borrow_mut(|last| *last = None);
}

impl Executable for Unicycle {
    /// The triangle on the figure-eight (`agents/src/default_scenario.toml`).
    const DEFAULT_SCENARIO: Option<&'static str> = Some(agents::scenario::DEFAULT_TOML);

    fn default_source() -> String {
        agents::scenario::DEFAULT_SOURCE.into()
    }

    /// The whole file, as seed 001's parser reads it (T and M are its own).
    fn from_scenario(st: &ScenarioText, _period_ns: i64, _m: usize) -> anyhow::Result<Self> {
        Ok(model_of(&parse(st, &Overrides::default())?))
    }

    fn model_cpu_ns(r: &Logged<UnicycleRecord>) -> [u64; 3] {
        let r = &r.record;
        [r.cpu_law_ns, r.cpu_prediction_ns, r.cpu_observer_ns]
    }

    fn process(st: &ScenarioText, overrides: &Overrides) -> anyhow::Result<ProcessScenario<Self>> {
        let s = parse(st, overrides)?;
        let plan = &s.plan;
        let n = plan.agents();
        let model = model_of(&s);
        Ok(ProcessScenario {
            duration_ns: s.duration_ns,
            links: s.network.links.clone(),
            network_seed: s.network.seed,
            bound_ns: plan.bound_ns(),
            in_flight: plan.m + 4,
            publish_ns: agents::network::publish_allowances_ns(
                s.executor.budgets_ns.as_deref(),
                n,
                plan.period_ns,
            ),
            late: s.late.into(),
            deadline_ns: s.executor.deadline_ns,
            overrun: s.executor.overrun,
            depth: (0..n).map(|i| plan.topology.depth(i) as u32).collect(),
            horizon: (0..n).map(|i| model.horizon(i) as u32).collect(),
            model,
        })
    }

    /// The leader is agent 0; an agent's readers are its children in the topology.
    fn facts(st: &ScenarioText, overrides: &Overrides) -> anyhow::Result<ScenarioFacts> {
        let s = parse(st, overrides)?;
        let topology = &s.plan.topology;
        Ok(ScenarioFacts {
            name: s.name.clone(),
            agents: s.plan.agents(),
            leader: 0,
            readers: (0..s.plan.agents())
                .map(|i| topology.children(i).to_vec())
                .collect(),
            max_restarts: s.executor.max_restarts,
            multi_host: s.hosts.is_multi_host(),
        })
    }

    /// The `[hosts]` of seed 001's file; an agent reads its parents in the topology.
    fn host_plan(st: &ScenarioText) -> anyhow::Result<HostPlan> {
        let s = parse(st, &Overrides::default())?;
        let topology = &s.plan.topology;
        Ok(HostPlan {
            name: s.name.clone(),
            parents: (0..s.plan.agents())
                .map(|i| topology.parents(i).iter().map(|p| p.0).collect())
                .collect(),
            hosts: s.hosts,
        })
    }

    const CPU_PHASES: bool = true;

    /// The schedule's offsets by the file's policy (`pipeline` along the topology's
    /// parents) with the budgets measured by simulating the scenario for a moment.
    fn run_settings(st: &ScenarioText, req: &RunRequest) -> anyhow::Result<RunSettings> {
        let mut s = parse(st, &req.overrides.overrides())?;
        if let Some(p) = req.policy {
            if p == scenario::OffsetPolicy::Explicit && s.offsets.explicit_ns.is_none() {
                return Err(anyhow::Error::new(BadInput(
                    "--policy explicit needs `offsets.ms` in the scenario".into(),
                )));
            }
            s.offsets.policy = p;
        }
        let budgets = schedule::budgets(&s);
        let cores: Vec<usize> = (0..s.plan.agents()).collect();
        let offsets_ns = schedule::plan(&s, &cores, &budgets)
            .map_err(|e| anyhow::Error::new(BadInput(e.to_string())))?
            .offsets_ns();
        let mut executor = s.executor.clone();
        executor.budgets_ns = Some(budgets);
        Ok(RunSettings {
            name: s.name.clone(),
            leader: 0,
            executor,
            policy: s.offsets.policy.as_str(),
            offsets_ns,
            hosts: s.hosts.clone(),
        })
    }

    fn preflight(st: &ScenarioText, overrides: &Overrides) -> anyhow::Result<Vec<String>> {
        Ok(checked(&parse(st, overrides)?.plan)
            .preflight
            .problems
            .clone())
    }

    /// Bound (32) on the leader's steady error, with `c1` the a priori bound of (26) and
    /// with the leader's measured `max ||Gamma_0||`, beside its measured steady error.
    fn claims(st: &ScenarioText, summary: &serde_json::Value) -> anyhow::Result<Claims> {
        let s = parse(st, &Overrides::default())?;
        let leader = &summary["agents"][0];
        let measured = leader["steady_error_max_m"].as_f64();
        let mut claims = Claims::default();
        for (name, gamma) in [
            ("bound_32.a_priori_m", None),
            (
                "bound_32.measured_gamma_m",
                leader["gamma_norm_max"].as_f64(),
            ),
        ] {
            let c2 = checked(&s.plan).reference_step_max();
            if let Some(b) = preflight::leader_steady_bound_of(&s.plan, gamma, c2) {
                claims.bounds.push((name.to_string(), b));
                if let Some(e) = measured {
                    let ok = name.replace("_m", "_ok");
                    claims.held.push((ok, e <= b));
                }
            }
        }
        Ok(claims)
    }

    fn sample_record(l: &Logged<UnicycleRecord>) -> SampleRecord {
        SampleRecord::from(l)
    }

    /// Seed 001's meta: condition (26) a priori, the heading limit, gains, the reference.
    fn paper_meta(
        st: &ScenarioText,
        overrides: &Overrides,
        plant_clock: &str,
    ) -> anyhow::Result<Option<latency_tools::RunMeta>> {
        let s = parse(st, overrides)?;
        let pre = checked(&s.plan);
        Ok(Some(meta::run_meta(&s, &pre.preflight, plant_clock)))
    }

    /// Seed 001's per-agent table, condition (26) and the heading limit.
    fn summary_table(summary: &serde_json::Value) -> Option<String> {
        let s: latency_tools::RunSummary = serde_json::from_value(summary.clone()).ok()?;
        Some(table::table(&s))
    }

    /// Seed 001's report drawn again from `summary.json` and the CSV and HDR files.
    fn report(dir: &Path) -> Option<anyhow::Result<PathBuf>> {
        Some(latency_tools::redraw_report(dir).map_err(|e| match e {
            // A file of the directory that is missing or does not parse: the directory
            // given is not a complete run.
            latency_tools::ReportError::Read { .. } | latency_tools::ReportError::Parse { .. } => {
                anyhow::Error::new(BadInput(format!(
                    "{} is not a complete run directory: {e}; give the directory of a finished run or simulation",
                    dir.display()
                )))
            }
            other => anyhow::Error::new(other)
                .context(format!("rebuilding the report of {}", dir.display())),
        }))
    }

    const BENCH_ENTRIES: Option<usize> = Some(agents::packet::HORIZON_CAPACITY);

    fn bench_body(n: usize, k: u64, b: &mut Self::Body) -> Result<(), agents::agent::BodyError> {
        bench::fill(n, k, b)
    }

    fn bench_content(body: &Self::Body) -> [&[u8]; 2] {
        bench::content(body)
    }

    fn scale_scenario(n: usize, rate_hz: f64, duration_s: f64) -> anyhow::Result<String> {
        Ok(bench::star_scenario(n, rate_hz, duration_s))
    }
}

/// The model of a parsed scenario.
fn model_of(s: &Scenario) -> Unicycle {
    Unicycle::new(UnicycleConfig {
        plan: s.plan.clone(),
        initial: s.initial.clone(),
        mismatch: s.mismatch,
    })
}

/// Parses a unicycle scenario and applies overrides; errors are bad input (exit 2).
pub fn parse(st: &ScenarioText, overrides: &Overrides) -> anyhow::Result<Scenario> {
    let s = scenario::parse(&st.name, &st.text)
        .map_err(|e| anyhow::Error::new(BadInput(e.to_string())))?;
    s.with_overrides(overrides)
        .map_err(|e| anyhow::Error::new(BadInput(e)))
}
