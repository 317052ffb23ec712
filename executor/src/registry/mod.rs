//! The model API: what a model implements and hands the executor ([`Executable`], beside
//! [`agents::agent::Model`]) and what the executor reads of any model's scenario
//! ([`ProcessScenario`], [`RunSettings`], [`HostPlan`], [`ScenarioFacts`]), with the
//! defaults every model shares (the shared tables, measured budgets, `bench scale`'s
//! scenario). Below the commands: a binary registers its models with
//! [`crate::cmd::models`], and every command is the same for every model.

use std::path::{Path, PathBuf};

use agents::agent::{BodyError, Model};
use agents::network::LinkModel;
use agents::runner::{Logged, OverrunPolicy};
use agents::scenario::{ExecutorSpec, HostsSpec, OffsetPolicy, Overrides, SharedTables};
use latency_tools::LateClasses;

use crate::exit::BadInput;
use crate::request::RunRequest;
use crate::request::SimulateArgs;
use crate::scenario_file::ScenarioText;

mod double_integrator;
pub(crate) mod unicycle;

/// Seed 000's shipped scenarios, (name, text), in the paper's order: `experiments` runs them.
pub(crate) use agents::laplacian::scenario::SEED_000;

/// What the executor needs of a model beyond [`Model`]: how it reads its scenario file
/// ([`Executable::from_scenario`]) and, optionally, its embedded default scenario. Every
/// other item has a default that serves any model: the commands are the same for every
/// model, and a model overrides an item only to add what is its own.
pub trait Executable: Model {
    /// The scenario a command runs when it is given no file, if this model is the
    /// binary's first (e.g. `include_str!("default.toml")`); None: a command given no
    /// file refuses with exit 2 and asks for one.
    const DEFAULT_SCENARIO: Option<&'static str> = None;

    /// The name of [`Executable::DEFAULT_SCENARIO`] in messages and in the report.
    fn default_source() -> String {
        format!("<embedded default of model \"{}\">", Self::NAME)
    }

    /// The key of [`Executable::DEFAULT_SCENARIO`] that sets the number of agents, as a
    /// dotted path into the model's own table (e.g. `"platoon.vehicles"`): with it,
    /// `bench scale`, `bench soak` and `bench hosts` make their scenarios of N agents
    /// from the default ([`scaled_scenario`]); without it they refuse the model (exit 2).
    const AGENT_COUNT_KEY: Option<&'static str> = None;

    /// The columns of the record that the default `trajectories.csv` ([`Executable::own_files`] None) plots
    /// against time in `report.html` (its float ones); None: every float column.
    const PLOTTED_COLUMNS: Option<&'static [&'static str]> = None;

    /// [`Executable::model_cpu_ns`] reports the phases of the control code (law,
    /// prediction, observer): they get their own metrics (`cpu_law`, ...), `.hgrm` files
    /// and `cpu_per_sample` entries, and `cpu_total` is their sum. False (the default):
    /// `cpu_total` is the model's whole step as it times itself
    /// ([`agents::agent::Step::cpu_ns`]).
    const CPU_PHASES: bool = false;

    /// The model of a scenario from its own table (`[<NAME>]`), given the shared T (ns)
    /// and M, the tables every model shares being read by the executor
    /// ([`shared_tables`]). An error is a [`BadInput`] (exit 2) naming the file, the
    /// field and the fix.
    fn from_scenario(st: &ScenarioText, period_ns: i64, m: usize) -> anyhow::Result<Self>;

    /// `phalanx simulate --continuous`: the model's own continuous reference of the
    /// scenario, if it has one (seed 000: the whole network integrated by RK4). None (the
    /// default): `--continuous` is refused with exit 2. Every command is otherwise the
    /// same for every model.
    fn continuous(_st: &ScenarioText, _args: &SimulateArgs) -> Option<anyhow::Result<()>> {
        None
    }

    /// The pre-flight problems of the scenario (with the overrides): `run` and
    /// `simulate` refuse a scenario that has any, with exit 2, unless `--force`. By
    /// default none.
    fn preflight(_st: &ScenarioText, _overrides: &Overrides) -> anyhow::Result<Vec<String>> {
        Ok(Vec::new())
    }

    /// What the model's theory claims of a simulation of the scenario, beside its
    /// summary's own fields, for `phalanx sweep`: bounds (name, value) and whether the
    /// summary keeps them (name ending in `ok`, false marks the point). By default none.
    fn claims(_st: &ScenarioText, _summary: &serde_json::Value) -> anyhow::Result<Claims> {
        Ok(Claims::default())
    }

    /// A sample as the one stream of a run's records reads it
    /// ([`latency_tools::stream`]): by default the loop's timing and the model's CPU
    /// ([`timing_record`]); seed 001's record is the whole
    /// sample.
    fn sample_record(l: &Logged<Self::Record>) -> agents::run_records::SampleRecord {
        timing_record::<Self>(l)
    }

    /// The stream's meta of a run of the scenario whose plant clock is `plant_clock`
    /// (`virtual`, `ideal` or `wall`), for a model whose samples are seed 001's
    /// ([`Executable::sample_record`]): with it, the stream also writes seed 001's
    /// `trajectories.csv`, `reference.csv`, its summary (condition 26, the heading
    /// limit, steady cost, ...) and its report, and [`Executable::own_files`] is not
    /// called. None (the default): the stream writes the files every model has.
    fn paper_meta(
        _st: &ScenarioText,
        _overrides: &Overrides,
        _plant_clock: &str,
    ) -> anyhow::Result<Option<latency_tools::RunMeta>> {
        Ok(None)
    }

    /// The model's own table of a simulation's `summary.json`, printed above the line
    /// that says where the files are: by default none.
    fn summary_table(_summary: &serde_json::Value) -> Option<String> {
        None
    }

    /// The thread CPU time of the model's own phases in a sample, ns, as the live table
    /// shows them: law, prediction, observer (zeros when the model does not say).
    fn model_cpu_ns(_r: &Logged<Self::Record>) -> [u64; 3] {
        [0; 3]
    }

    /// The agent whose loss ends a run unless `executor.restart_leader` (from 0).
    fn leader(&self) -> usize {
        0
    }

    /// The scenario as an agent process needs it (`phalanx agent`): by default the
    /// model of [`Executable::from_scenario`] and the shared tables.
    fn process(st: &ScenarioText, overrides: &Overrides) -> anyhow::Result<ProcessScenario<Self>> {
        let (model, shared) = model_and_tables::<Self>(st, overrides)?;
        Ok(ProcessScenario::from_shared(model, &shared))
    }

    /// The executor's settings of a run on processes of the scenario, the request's
    /// offset policy applied ([`crate::cmd::run::run_model`]): by default from the
    /// shared tables, with [`Executable::leader`].
    fn run_settings(st: &ScenarioText, req: &RunRequest) -> anyhow::Result<RunSettings> {
        let (model, shared) = model_and_tables::<Self>(st, &req.overrides.overrides())?;
        RunSettings::from_shared(st, &model, &shared, (model.leader(), req.policy))
    }

    /// What the benchmarks need of a scenario: by default from [`Executable::process`]
    /// and [`Executable::run_settings`] (the readers of an agent are the agents whose
    /// neighbours include it; one host).
    fn facts(st: &ScenarioText, overrides: &Overrides) -> anyhow::Result<ScenarioFacts> {
        let sc = Self::process(st, overrides)?;
        let settings = Self::run_settings(st, &RunRequest::default())?;
        let n = sc.model.agents();
        Ok(ScenarioFacts {
            name: settings.name,
            agents: n,
            leader: settings.leader,
            readers: (0..n)
                .map(|v| {
                    (0..n)
                        .filter(|&i| sc.model.neighbours(i).contains(&v))
                        .collect()
                })
                .collect(),
            max_restarts: settings.executor.max_restarts,
            multi_host: settings.hosts.is_multi_host(),
        })
    }

    /// `bench scale`'s scenario of `n` agents at `rate_hz` for `duration_s`, as a file's
    /// text: by default [`scaled_scenario`] of [`Executable::DEFAULT_SCENARIO`] by
    /// [`Executable::AGENT_COUNT_KEY`]; refused (exit 2 with the reason) without them.
    fn scale_scenario(n: usize, rate_hz: f64, duration_s: f64) -> anyhow::Result<String> {
        match (Self::DEFAULT_SCENARIO, Self::AGENT_COUNT_KEY) {
            (Some(text), Some(key)) => scaled_scenario(text, key, (n, rate_hz, duration_s)),
            _ => Err(no_scale_scenario(Self::NAME)),
        }
    }

    /// The most entries a benchmark body holds (`bench ipc --horizon H` sends H + 1 of
    /// them): None when the model's body has no horizon entries (`--horizon` is then
    /// refused with exit 2).
    const BENCH_ENTRIES: Option<usize> = None;

    /// The body `bench ipc` and `bench hosts` send as message `k`, with `entries` entries
    /// (`--horizon` + 1; 0 for a model without [`Executable::BENCH_ENTRIES`]), written in
    /// place: by default left as it is (zeroed; the packet's header carries the stamp),
    /// so that the body's whole [`agents::agent::Body::valid_bytes`] are sent.
    fn bench_body(_entries: usize, _k: u64, _body: &mut Self::Body) -> Result<(), BodyError> {
        Ok(())
    }

    /// The content of a benchmark body as a serialising transport would carry it, in at
    /// most two parts: what `bench ipc`'s socket paths send after the header and what its
    /// raw ping-pong reads. By default the body's valid bytes.
    fn bench_content(body: &Self::Body) -> [&[u8]; 2] {
        [valid_part(body), &[]]
    }

    /// Where the agents run and whom each reads ([`HostPlan`]): by default the
    /// `[hosts]` of [`Executable::run_settings`] and the model's
    /// [`Model::neighbours`].
    fn host_plan(st: &ScenarioText) -> anyhow::Result<HostPlan> {
        let sc = Self::process(st, &Overrides::default())?;
        let settings = Self::run_settings(st, &RunRequest::default())?;
        Ok(HostPlan {
            name: settings.name,
            hosts: settings.hosts,
            parents: (0..sc.model.agents())
                .map(|i| sc.model.neighbours(i).to_vec())
                .collect(),
        })
    }

    /// The model's own files of a run or simulation in `dir`, written while its samples
    /// stream past ([`OwnFiles`]; `trajectories.csv` keeps every `decimate`th sample and
    /// each agent's last): None (the default), `trajectories.csv` with every column of
    /// the record and its charts. Overridden, the model writes its own `trajectories.csv`
    /// and hands its part of `summary.json` and its report page (the executor adds the
    /// run's part and timing table to both).
    fn own_files(
        _dir: &Path,
        _st: &ScenarioText,
        _overrides: &Overrides,
        _decimate: u64,
    ) -> anyhow::Result<Option<Box<dyn OwnFiles<Self::Record>>>> {
        Ok(None)
    }

    /// `phalanx report DIR` of a finished run or simulation of a model with its own files
    /// ([`Executable::own_files`], [`Executable::paper_meta`]): its `report.html` drawn
    /// again from the files in `dir`; returns its path. None (the default): the page of
    /// the default files, the charts from `trajectories.csv` and the run's timing table
    /// from `summary.json`.
    fn report(_dir: &Path) -> Option<anyhow::Result<PathBuf>> {
        None
    }
}

/// A sample of model `M` as the one stream and the timeline read it by default
/// ([`Executable::sample_record`]): the loop's timing and safe stop, and the model's CPU
/// in the phases it reports ([`Executable::CPU_PHASES`]), else its whole step as the
/// law's share of the total.
pub fn timing_record<M: Executable>(l: &Logged<M::Record>) -> agents::run_records::SampleRecord {
    let mut r = latency_tools::run_section::timing_shell(l, l.timing.safe_stop);
    if M::CPU_PHASES {
        [r.cpu_law_ns, r.cpu_prediction_ns, r.cpu_observer_ns] = M::model_cpu_ns(l);
    } else {
        r.cpu_law_ns = l.timing.cpu_model_ns;
    }
    r
}

/// A model's bounds on a simulation's outcomes and whether they held
/// ([`Executable::claims`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Claims {
    pub bounds: Vec<(String, f64)>,
    pub held: Vec<(String, bool)>,
}

/// What a run on processes takes from a scenario besides [`ProcessScenario`], the same
/// for every model.
pub struct RunSettings {
    pub name: String,
    /// The agent whose loss ends the run unless `executor.restart_leader` (from 0).
    pub leader: usize,
    pub executor: ExecutorSpec,
    /// The offsets' policy and eps_i per agent, ns.
    pub policy: &'static str,
    pub offsets_ns: Vec<i64>,
    /// Which host runs which agent (`[hosts]`; default: all on this one).
    pub hosts: HostsSpec,
}

/// Where a scenario's agents run and whom each reads: what `phalanx run --host` and a
/// host's bridge need, the same for every model.
#[derive(Clone, Debug, PartialEq)]
pub struct HostPlan {
    pub name: String,
    pub hosts: HostsSpec,
    /// Per agent, the agents whose packets it reads.
    pub parents: Vec<Vec<usize>>,
}

/// What the benchmarks need of a scenario, the same for every model.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioFacts {
    pub name: String,
    pub agents: usize,
    /// The agent whose loss ends a run (from 0).
    pub leader: usize,
    /// Per agent, the agents that read its packets (its followers).
    pub readers: Vec<Vec<usize>>,
    /// `executor.max_restarts`.
    pub max_restarts: u32,
    /// The agents are on several hosts (`[hosts]`).
    pub multi_host: bool,
}

impl<M> ProcessScenario<M> {
    /// The simulated network of the agents, as their processes have it: the links, the
    /// seed, the delay bound M T and the packets an edge holds in flight.
    pub fn network(&self) -> agents::sim::NetworkSetup {
        agents::sim::NetworkSetup {
            links: self.links.clone(),
            seed: self.network_seed,
            bound_ns: self.bound_ns,
            in_flight: self.in_flight,
            publish_ns: self.publish_ns.clone(),
        }
    }
}

impl<M: Model> ProcessScenario<M> {
    /// From the tables every model shares ([`agents::scenario::shared_tables`]): the
    /// links, the delay bound M T, the late classes, the deadline and the overrun policy;
    /// depth and horizon 0 (seed-001 notions).
    pub fn from_shared(model: M, s: &SharedTables) -> Self {
        let n = model.agents();
        ProcessScenario {
            duration_ns: s.duration_ns,
            links: s.network.links.clone(),
            network_seed: s.network.seed,
            bound_ns: s.m as i64 * s.period_ns,
            in_flight: s.m + 4,
            publish_ns: declared_allowances(s, n),
            late: LateClasses {
                late_ns: s.late.late_ns as u64,
                too_late_ns: s.late.too_late_ns as u64,
            },
            deadline_ns: s.executor.deadline_ns,
            overrun: s.executor.overrun,
            depth: vec![0; n],
            horizon: vec![0; n],
            model,
        }
    }
}

impl RunSettings {
    /// From the tables every model shares: the executor's settings, the offsets by the
    /// request's policy or the file's (`pipeline` orders the agents by whom they read,
    /// and is refused on a graph with a cycle), `leader` the agent whose loss ends a run.
    pub fn from_shared<M: Model>(
        st: &ScenarioText,
        model: &M,
        s: &SharedTables,
        (leader, policy): (usize, Option<OffsetPolicy>),
    ) -> anyhow::Result<RunSettings> {
        let n = model.agents();
        let mut offsets = s.offsets.clone();
        if let Some(p) = policy {
            offsets.policy = p;
        }
        let budgets = s
            .executor
            .budgets_ns
            .clone()
            .unwrap_or_else(|| measured_budgets(model, network_setup(s, n), s.duration_ns));
        let parents: Vec<Vec<usize>> = (0..n).map(|i| model.neighbours(i).to_vec()).collect();
        let offsets_ns = crate::schedule::offsets(&offsets, s.period_ns, &budgets, &parents)
            .map_err(|why| {
                anyhow::Error::new(BadInput(format!(
                    "{}: offsets policy \"{}\": {why}",
                    st.name,
                    offsets.policy.as_str()
                )))
            })?;
        let mut executor = s.executor.clone();
        executor.budgets_ns = Some(budgets);
        Ok(RunSettings {
            name: s.name.clone(),
            leader,
            executor,
            policy: offsets.policy.as_str(),
            offsets_ns,
            hosts: s.hosts.clone(),
        })
    }
}

/// A model's scenario `template` (e.g. its [`Executable::DEFAULT_SCENARIO`]) made into
/// `bench scale`'s scenario of `n` agents at `rate_hz` for `duration_s`: `count_key` (a
/// dotted path into the model's own table such as `"mymodel.agents"`, present in the
/// template) set to `n`, `period_ms` to 1000 / rate, every time in ms of `[network]`,
/// `[offsets]`, `[executor]` and `[report]` scaled with T (a delay of up to 3 T stays
/// 3 T), `duration_s` set and the name given the count and the rate.
pub fn scaled_scenario(
    template: &str,
    count_key: &str,
    (n, rate_hz, duration_s): (usize, f64, f64),
) -> anyhow::Result<String> {
    let bad = |why: String| {
        anyhow::Error::new(BadInput(format!(
            "bench scale: the template scenario {why}"
        )))
    };
    let mut doc: toml::Table = toml::from_str(template).map_err(|e| bad(e.to_string()))?;
    let old_ms = doc
        .get("period_ms")
        .and_then(|v| v.as_float().or(v.as_integer().map(|i| i as f64)))
        .filter(|t| *t > 0.0)
        .ok_or_else(|| bad("has no `period_ms` > 0 to scale its times by".into()))?;
    let period_ms = 1000.0 / rate_hz;
    for table in ["network", "offsets", "executor", "report"] {
        if let Some(v) = doc.get_mut(table) {
            scale_ms(v, period_ms / old_ms);
        }
    }
    let (path, key) = count_key.rsplit_once('.').unwrap_or(("", count_key));
    let mut at = &mut doc;
    for part in path.split('.').filter(|p| !p.is_empty()) {
        at = at
            .get_mut(part)
            .and_then(toml::Value::as_table_mut)
            .ok_or_else(|| bad(format!("has no table `{part}` of `{count_key}`")))?;
    }
    if !at.contains_key(key) {
        return Err(bad(format!("has no `{count_key}` to set the count in")));
    }
    at.insert(key.into(), toml::Value::Integer(n as i64));
    let name = doc.get("name").and_then(|v| v.as_str()).unwrap_or("scale");
    let name = format!("{name}-{n}x{rate_hz}hz");
    doc.insert("name".into(), name.into());
    doc.insert("period_ms".into(), period_ms.into());
    doc.insert("duration_s".into(), duration_s.into());
    toml::to_string(&doc).map_err(|e| bad(e.to_string()))
}

/// Multiplies every `ms` and `*_ms` number (or array of numbers) in `v` by `ratio`.
fn scale_ms(v: &mut toml::Value, ratio: f64) {
    fn times(v: &mut toml::Value, ratio: f64) {
        match v {
            toml::Value::Float(f) => *f *= ratio,
            toml::Value::Integer(i) => *v = toml::Value::Float(*i as f64 * ratio),
            toml::Value::Array(a) => a.iter_mut().for_each(|x| times(x, ratio)),
            _ => {}
        }
    }
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t.iter_mut() {
                if k == "ms" || k.ends_with("_ms") {
                    times(x, ratio);
                } else {
                    scale_ms(x, ratio);
                }
            }
        }
        toml::Value::Array(a) => a.iter_mut().for_each(|x| scale_ms(x, ratio)),
        _ => {}
    }
}

/// Model `M` of scenario `st` ([`Executable::from_scenario`]) and the shared tables for
/// its agents and the edges they read along, overrides applied.
pub fn model_and_tables<M: Executable>(
    st: &ScenarioText,
    overrides: &Overrides,
) -> anyhow::Result<(M, SharedTables)> {
    let (period_ns, m) = agents::scenario::shared_timing(&st.name, &st.text, M::NAME)
        .map_err(|e| anyhow::Error::new(BadInput(e.to_string())))?;
    let model = M::from_scenario(st, period_ns, m)?;
    let n = model.agents();
    let edges: Vec<(usize, usize)> = (0..n)
        .flat_map(|to| model.neighbours(to).iter().map(move |&from| (from, to)))
        .collect();
    let shared = shared_tables::<M>(st, overrides, (n, &edges))?;
    Ok((model, shared))
}

/// The shared tables of model `M`'s scenario `st` for its `n` agents reading along
/// `edges` (`from -> to`), overrides applied; exit 2 naming the file and field.
pub fn shared_tables<M: Model>(
    st: &ScenarioText,
    overrides: &Overrides,
    (n, edges): (usize, &[(usize, usize)]),
) -> anyhow::Result<SharedTables> {
    agents::scenario::shared_tables(&st.name, &st.text, M::NAME, (n, edges))
        .map_err(|e| anyhow::Error::new(BadInput(e.to_string())))?
        .with_overrides(overrides)
        .map_err(|e| anyhow::Error::new(BadInput(format!("{}: {e}", st.name))))
}

/// A model's own files ([`Executable::own_files`]), fed the samples as they stream.
pub trait OwnFiles<R> {
    /// One sample, in (time, agent) order: every sample of the run.
    fn sample(&mut self, s: &Logged<R>);
    /// The files written, the model's part of `summary.json` and its report page.
    fn finish(self: Box<Self>) -> anyhow::Result<ModelFiles>;
}

/// The valid part of a body: its first [`agents::agent::Body::valid_bytes`] bytes (the
/// default [`Executable::bench_content`]).
pub fn valid_part<B: agents::agent::Body>(body: &B) -> &[u8] {
    let n = body.valid_bytes().min(std::mem::size_of::<B>());
    // SAFETY: `Body` promises a plain `#[repr(C)]` value whose valid bytes hold no
    // uninitialised padding; the slice is within the value and lives as long as it.
    unsafe { std::slice::from_raw_parts((body as *const B).cast::<u8>(), n) }
}

/// What a model wrote of its own for a run on processes.
pub struct ModelFiles {
    /// Its part of `summary.json` (an object; `agents` by agent index, if any). Its field
    /// wins over the run's of the same name at the top level (but `files`: see
    /// [`Self::files`]), the run's over its own in an agent's entry.
    pub summary: serde_json::Value,
    /// Its page of `report.html`.
    pub report: String,
    /// The files it wrote, relative to the run's directory.
    pub files: Vec<&'static str>,
}

/// What an agent process needs of its scenario, the same for every model.
pub struct ProcessScenario<M> {
    pub model: M,
    /// The run's length, ns.
    pub duration_ns: i64,
    /// Link model of every edge `from -> to` (delay and loss injection).
    pub links: Vec<(usize, usize, LinkModel)>,
    pub network_seed: u64,
    /// The age beyond which a packet counts as late, ns (seed 001: `M T`).
    pub bound_ns: i64,
    /// Packets one edge may hold in flight.
    pub in_flight: usize,
    /// Per agent, the publish allowance of its packets, ns: from when they are visible
    /// ([`agents::network::publish_allowance_ns`], the declared budgets only).
    pub publish_ns: Vec<i64>,
    pub late: LateClasses,
    /// Per-sample deadline from the release, ns.
    pub deadline_ns: i64,
    pub overrun: OverrunPolicy,
    /// Per agent, its depth and horizon as `summary.json` reports them.
    pub depth: Vec<u32>,
    pub horizon: Vec<u32>,
}

/// Why a model without [`Executable::scale_scenario`] has no `bench scale` (exit 2).
fn no_scale_scenario(model: &str) -> anyhow::Error {
    anyhow::Error::new(BadInput(format!(
        "`bench scale --model {model}`: the model gives no scenario of N agents at a rate: give it `Executable::DEFAULT_SCENARIO` and `Executable::AGENT_COUNT_KEY` (the key that sets the number of agents), or implement `Executable::scale_scenario`"
    )))
}

/// The simulated network of a scenario's shared tables: its links, seed, the delay bound
/// M T and M + 4 packets in flight per edge, as its agent processes have them.
pub fn network_setup(s: &SharedTables, n: usize) -> agents::sim::NetworkSetup {
    agents::sim::NetworkSetup {
        links: s.network.links.clone(),
        seed: s.network.seed,
        bound_ns: s.m as i64 * s.period_ns,
        in_flight: s.m + 4,
        publish_ns: declared_allowances(s, n),
    }
}

/// Each of `n` agents' publish allowance from the budgets the file declares.
fn declared_allowances(s: &SharedTables, n: usize) -> Vec<i64> {
    let declared = s.executor.budgets_ns.as_deref();
    agents::network::publish_allowances_ns(declared, n, s.period_ns)
}

/// Per-agent compute budgets of `model`'s agents for the scheduler, ns, for a scenario
/// whose file gives none (`executor.budgets_us`): measured by simulating the agents for a
/// moment (at most 2 s, or 400 periods, of the run's `duration_ns`) in virtual time, timed on
/// the monotonic clock as the real-time loop times the model, over `network`. Per agent three times the 90th percentile of its CPU
/// per sample after the first fifth (the model's step as it times itself, or the whole
/// sample where it times nothing), plus the executor's overhead
/// ([`crate::schedule::EXECUTOR_OVERHEAD_NS`]), below T; as seed 001's, the 90th
/// percentile and not the maximum, since on a VM a host stall lands in the running sample.
pub fn measured_budgets<M: Model>(
    model: &M,
    network: agents::sim::NetworkSetup,
    duration_ns: i64,
) -> Vec<i64> {
    struct Cpu(Vec<Vec<u64>>);
    impl<R> agents::runner::Sink<R> for Cpu {
        fn sample(&mut self, r: &Logged<R>) {
            let t = &r.timing;
            let cpu = if t.cpu_model_ns > 0 {
                t.cpu_model_ns
            } else {
                t.cpu_executor_ns
            };
            if let Some(v) = self.0.get_mut(r.agent as usize) {
                v.push(cpu);
            }
        }
        fn packet(&mut self, _: &agents::run_records::PacketRecord) {}
        fn age(&mut self, _: &agents::run_records::AgeRecord) {}
    }
    let (n, period) = (model.agents(), model.period_ns().max(1));
    let setup = agents::sim::Setup {
        offsets_ns: (0..n as i64)
            .map(|i| i * period / n.max(1) as i64)
            .collect(),
        duration_ns: duration_ns.min(2_000_000_000).min(400 * period),
        network,
        outages: Vec::new(),
    };
    let mut cpu = Cpu(vec![Vec::new(); n]);
    agents::sim::run(model, &setup, &agents::instrument::MonotonicClock, &mut cpu);
    cpu.0
        .into_iter()
        .map(|mut v| {
            let after_start = v.split_off(v.len() / 5);
            let mut v = after_start;
            v.sort_unstable();
            let p90 = v.get(v.len() * 9 / 10).copied().unwrap_or(0) as i64;
            (3 * p90 + crate::schedule::EXECUTOR_OVERHEAD_NS).min(period - 1)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::laplacian::sampled::DoubleIntegrator;

    /// `scenarios/ring3-velocity.toml` and its agent processes.
    fn ring3_velocity() -> (ScenarioText, ProcessScenario<DoubleIntegrator>) {
        let ring = ScenarioText {
            name: "ring3-velocity.toml".into(),
            text: include_str!("../../../scenarios/ring3-velocity.toml").into(),
        };
        let p = DoubleIntegrator::process(&ring, &Overrides::default()).unwrap();
        (ring, p)
    }

    #[test]
    fn a_seed_000_file_gives_its_agent_processes_timing_and_links() {
        let (_, p) = ring3_velocity();
        assert_eq!(p.model.agents(), 3);
        let period = p.model.period_ns();
        assert_eq!((p.deadline_ns, p.bound_ns % period), (period, 0));
        // One link per edge an agent reads, with the file's delay and loss.
        let edges: usize = (0..3).map(|i| p.model.neighbours(i).len()).sum();
        assert_eq!(p.links.len(), edges);
        assert!(edges >= 3);
        assert!(p.duration_ns > 0);
        let bad = ScenarioText {
            name: "x.toml".into(),
            text: "model = \"double-integrator\"\n".into(),
        };
        let e = DoubleIntegrator::process(&bad, &Overrides::default())
            .err()
            .unwrap();
        assert!(e.downcast_ref::<BadInput>().is_some(), "{e}");
    }

    #[test]
    fn a_scale_scenario_sets_the_count_and_t_and_scales_the_delays_with_t() {
        let template = "name = \"p\"\nperiod_ms = 10\nduration_s = 8.0\n\n[network]\ndelay = { kind = \"uniform\", min_ms = 0.0, max_ms = 30.0 }\n\n[m]\nvehicles = 8\n";
        let out = scaled_scenario(template, "m.vehicles", (4, 1000.0, 2.0)).unwrap();
        let doc: toml::Table = toml::from_str(&out).unwrap();
        assert_eq!(doc["m"]["vehicles"].as_integer(), Some(4), "{out}");
        assert_eq!(doc["period_ms"].as_float(), Some(1.0), "{out}");
        assert_eq!(doc["duration_s"].as_float(), Some(2.0), "{out}");
        assert_eq!(
            doc["network"]["delay"]["max_ms"].as_float(),
            Some(3.0),
            "{out}"
        );
        assert_eq!(doc["name"].as_str(), Some("p-4x1000hz"), "{out}");
        let e = scaled_scenario(template, "m.agents", (4, 1000.0, 2.0)).unwrap_err();
        assert!(e.to_string().contains("has no `m.agents`"), "{e}");
    }

    #[test]
    fn budgets_of_a_model_without_them_in_its_file_are_measured_from_its_step() {
        let (ring, p) = ring3_velocity();
        let period = p.model.period_ns();
        let network = p.network();
        let budgets = measured_budgets(&p.model, network, p.duration_ns);
        assert_eq!(budgets.len(), 3);
        for b in &budgets {
            // The executor's allowance and three times what the law cost, below T.
            assert!(
                *b > crate::schedule::EXECUTOR_OVERHEAD_NS && *b < period,
                "{budgets:?}"
            );
        }
        // The run's settings (and so `schedule` and `run`) take them.
        let settings = DoubleIntegrator::run_settings(&ring, &RunRequest::default()).unwrap();
        let planned = settings.executor.budgets_ns.unwrap();
        assert!(
            planned
                .iter()
                .all(|b| *b > crate::schedule::EXECUTOR_OVERHEAD_NS && *b < period)
        );
    }

    #[test]
    fn a_model_without_a_scale_scenario_is_refused_with_the_reason() {
        let e = no_scale_scenario("m");
        assert!(e.downcast_ref::<BadInput>().is_some());
        assert!(
            e.to_string()
                .contains("implement `Executable::scale_scenario`"),
            "{e}"
        );
    }
}
