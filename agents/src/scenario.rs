//! The scenario file: one TOML file describes a run for both `simulate` and `run`.
//!
//! Parsing is strict: unknown keys, wrong types and out-of-range values are errors that
//! name the file, the line, the field, the value and what is allowed. No I/O here: the
//! caller reads the file and passes its text and name.
//!
//! See `docs/scenario-reference.md` for every key. The embedded [`DEFAULT_TOML`] is the
//! paper's triangle formation on the figure-eight over a lossy, delayed network.

use std::ops::Range;

use serde::Deserialize;
use toml::Spanned;

use crate::formation::Formation;
use crate::kinematics::{State, Wheels};
use crate::laws::{Gain, LawParams};
use crate::network::{DelayDistribution, LinkModel};
use crate::number::number;
use crate::packet::{HORIZON_CAPACITY, Mode};
use crate::plan::Plan;
use crate::reference::Reference;
use crate::runner::{OverrunPolicy, PlantClock};
use crate::topology::{Edge, HorizonRule, Topology};

/// The embedded default scenario.
pub const DEFAULT_TOML: &str = include_str!("default_scenario.toml");

/// What `name` the default scenario reports as its source.
pub const DEFAULT_SOURCE: &str = "<embedded default>";

/// A scenario that failed to parse or validate.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{file}{}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct ScenarioError {
    /// The file, as the user named it.
    pub file: String,
    /// 1-based line of the offending value, when known.
    pub line: Option<usize>,
    /// Dotted path of the field, e.g. `network.loss` (empty for syntax errors).
    pub field: String,
    /// What is wrong and what would be valid.
    pub message: String,
}

/// How agent offsets eps_i are chosen (by the executor's scheduler).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OffsetPolicy {
    /// `offsets.ms`, one per agent.
    Explicit,
    /// Seeded uniform in [0, T): unsynchronised agents as in the paper.
    Random,
    /// Even spacing `i T / n`.
    Spread,
    /// Breadth-first, each agent after its parents by their compute budget.
    Pipeline,
}

impl OffsetPolicy {
    pub fn as_str(self) -> &'static str {
        match self {
            OffsetPolicy::Explicit => "explicit",
            OffsetPolicy::Random => "random",
            OffsetPolicy::Spread => "spread",
            OffsetPolicy::Pipeline => "pipeline",
        }
    }
}

/// The chosen offsets.
#[derive(Clone, Debug, PartialEq)]
pub struct OffsetSpec {
    pub policy: OffsetPolicy,
    /// Per agent, ns (policy `explicit`).
    pub explicit_ns: Option<Vec<i64>>,
    pub seed: u64,
}

/// Network model of the run.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkSpec {
    /// Link model of every edge, `from -> to`, in topology edge order.
    pub links: Vec<(usize, usize, LinkModel)>,
    pub seed: u64,
}

/// Settings of the real-time executor.
#[derive(Clone, Debug, PartialEq)]
pub struct ExecutorSpec {
    /// SCHED_FIFO priority of agent processes, 1..=98.
    pub priority: u8,
    /// Cores agents may be pinned to (empty: all cores of the machine).
    pub cores: Vec<usize>,
    /// Per-sample deadline, ns (default T).
    pub deadline_ns: i64,
    pub overrun: OverrunPolicy,
    /// Compute budget per agent for the scheduler, ns (None: measured).
    pub budgets_ns: Option<Vec<i64>>,
    pub plant_clock: PlantClock,
    /// What the launcher does when an agent dies or is stuck.
    pub on_fault: FaultPolicy,
    /// Restarts allowed per agent (policy `restart`).
    pub max_restarts: u32,
    /// Wait before a restart, ns.
    pub restart_backoff_ns: i64,
    /// Restart the leader too (policy `restart`; it resumes from its last packet like any
    /// agent). Off by default: its followers coast and stop safely, and the run ends.
    pub restart_leader: bool,
}

/// What the launcher does with an agent that died or is stuck.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FaultPolicy {
    /// Start it again (up to `max_restarts`, after `restart_backoff_ms`) on the sample grid.
    Restart,
    /// Leave it out; its followers coast on its last predictions, then stop safely.
    Abandon,
}

impl FaultPolicy {
    pub fn as_str(self) -> &'static str {
        match self {
            FaultPolicy::Restart => "restart",
            FaultPolicy::Abandon => "abandon",
        }
    }
}

/// Thresholds of the late classes (ros2-performance style).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LateClasses {
    pub late_ns: i64,
    pub too_late_ns: i64,
}

/// A validated scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    /// The file it came from, or [`DEFAULT_SOURCE`].
    pub source: String,
    pub plan: Plan,
    pub initial: Vec<State>,
    pub offsets: OffsetSpec,
    pub network: NetworkSpec,
    pub duration_ns: i64,
    pub steady_after_s: f64,
    /// The true plant applies `(v * mismatch[0], w * mismatch[1])`.
    pub mismatch: [f64; 2],
    pub executor: ExecutorSpec,
    pub late: LateClasses,
    /// Which host runs which agent (default: all on one host).
    pub hosts: HostsSpec,
}

/// Where the agents run: all on one host (the default, no `[hosts]` section), or on
/// several hosts whose bridges relay packets between them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HostsSpec {
    /// Host name per agent, leader first; empty: every agent on this one host.
    pub agents: Vec<String>,
    /// Every host named in `agents`, in name order.
    pub hosts: Vec<HostSpec>,
}

/// One host and its bridge's Zenoh endpoints.
#[derive(Clone, Debug, PartialEq)]
pub struct HostSpec {
    pub name: String,
    /// Endpoints this host's bridge listens on, e.g. `tcp/10.99.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints of other hosts' bridges this one connects to.
    pub connect: Vec<String>,
    pub tls: Option<TlsSpec>,
}

/// TLS of a host's links (file paths as written).
#[derive(Clone, Debug, PartialEq)]
pub struct TlsSpec {
    pub root_ca: String,
    pub cert: Option<String>,
    pub key: Option<String>,
    /// Mutual TLS: both sides show a certificate signed by `root_ca`.
    pub mutual: bool,
}

impl HostsSpec {
    /// More than one host: the run needs bridges.
    pub fn is_multi_host(&self) -> bool {
        self.hosts.len() > 1
    }

    /// The host of `agent` (None: single-host scenario).
    pub fn host_of(&self, agent: usize) -> Option<&str> {
        self.agents.get(agent).map(String::as_str)
    }

    pub fn host(&self, name: &str) -> Option<&HostSpec> {
        self.hosts.iter().find(|h| h.name == name)
    }
}

// ---- the file as written -------------------------------------------------------------

/// `N` numbers, refusing a list of any other length (the TOML reader would silently drop
/// the extra entries of a plain `[f64; N]`).
#[derive(Clone, Copy, Debug)]
struct Numbers<const N: usize>([f64; N]);

impl<'de, const N: usize> Deserialize<'de> for Numbers<N> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Exact<const N: usize>;
        impl<'de, const N: usize> serde::de::Visitor<'de> for Exact<N> {
            type Value = Numbers<N>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "an array of exactly {N} numbers")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Numbers<N>, A::Error> {
                let mut out = [0.0; N];
                let mut len = 0;
                while let Some(v) = seq.next_element::<f64>()? {
                    if let Some(slot) = out.get_mut(len) {
                        *slot = v;
                    }
                    len += 1;
                }
                if len != N {
                    return Err(serde::de::Error::invalid_length(len, &self));
                }
                Ok(Numbers(out))
            }
        }
        d.deserialize_seq(Exact::<N>)
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    name: Option<Spanned<String>>,
    description: Option<String>,
    model: Option<Spanned<String>>,
    period_ms: Option<Spanned<f64>>,
    #[serde(rename = "M")]
    m: Option<Spanned<i64>>,
    horizon_rule: Option<HorizonRule>,
    mode: Option<Mode>,
    duration_s: Option<Spanned<f64>>,
    laps: Option<Spanned<f64>>,
    steady_after_s: Option<Spanned<f64>>,
    seed: Option<u64>,
    #[serde(default)]
    unicycle: RawUnicycle,
    reference: Option<Reference>,
    topology: Spanned<RawTopology>,
    formation: Option<Spanned<Formation>>,
    #[serde(default)]
    gains: RawGains,
    #[serde(default)]
    initial: RawInitial,
    #[serde(default)]
    offsets: RawOffsets,
    #[serde(default)]
    network: RawNetwork,
    #[serde(default)]
    plant: RawPlant,
    #[serde(default)]
    executor: RawExecutor,
    #[serde(default)]
    report: RawReport,
    hosts: Option<RawHosts>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawUnicycle {
    l_m: Option<Spanned<f64>>,
    w_max_rad_s: Option<Spanned<f64>>,
    wheel_radius_m: Option<Spanned<f64>>,
    half_axle_m: Option<Spanned<f64>>,
    wheel_speed_max_rad_s: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTopology {
    preset: Option<String>,
    edges: Option<Vec<Edge>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawGains {
    k: Option<Spanned<Numbers<2>>>,
    per_agent: Option<Spanned<Vec<Numbers<2>>>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawInitial {
    states: Option<Spanned<Vec<Numbers<3>>>>,
    error_m: Option<Spanned<Numbers<2>>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawOffsets {
    policy: Option<OffsetPolicy>,
    ms: Option<Spanned<Vec<f64>>>,
    seed: Option<u64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawNetwork {
    delay: Option<Spanned<DelayDistribution>>,
    loss: Option<Spanned<f64>>,
    seed: Option<u64>,
    #[serde(default)]
    edge: Vec<Spanned<RawEdgeLink>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEdgeLink {
    from: usize,
    to: usize,
    delay: Option<DelayDistribution>,
    loss: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawPlant {
    mismatch: Option<Spanned<Numbers<2>>>,
    clock: Option<PlantClock>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawExecutor {
    priority: Option<Spanned<i64>>,
    cores: Option<Vec<usize>>,
    deadline_ms: Option<Spanned<f64>>,
    overrun: Option<OverrunPolicy>,
    budgets_us: Option<Spanned<Vec<f64>>>,
    on_fault: Option<FaultPolicy>,
    max_restarts: Option<Spanned<i64>>,
    restart_backoff_ms: Option<Spanned<f64>>,
    restart_leader: Option<bool>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawReport {
    late_ms: Option<Spanned<f64>>,
    too_late_ms: Option<Spanned<f64>>,
}

#[derive(Deserialize, Default)]
struct RawHosts {
    agents: Option<Spanned<Vec<String>>>,
    /// `[hosts.NAME]` tables.
    #[serde(flatten)]
    hosts: std::collections::BTreeMap<String, RawHost>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHost {
    #[serde(default)]
    listen: Vec<String>,
    #[serde(default)]
    connect: Vec<String>,
    tls: Option<RawTls>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTls {
    root_ca: String,
    cert: Option<String>,
    key: Option<String>,
    #[serde(default)]
    mutual: bool,
}

// ---- parsing and validation ----------------------------------------------------------

struct Ctx<'a> {
    file: &'a str,
    text: &'a str,
}

impl Ctx<'_> {
    fn line_of(&self, span: &Range<usize>) -> usize {
        self.text[..span.start.min(self.text.len())]
            .matches('\n')
            .count()
            + 1
    }

    fn err(&self, span: Option<&Range<usize>>, field: &str, message: String) -> ScenarioError {
        ScenarioError {
            file: self.file.to_string(),
            line: span.map(|s| self.line_of(s)),
            field: field.to_string(),
            message: if field.is_empty() {
                message
            } else {
                format!("`{field}` {message}")
            },
        }
    }

    /// An error at a known line (a table found by its header) rather than a span.
    fn err_at(&self, line: Option<usize>, field: &str, message: String) -> ScenarioError {
        let mut e = self.err(None, field, message);
        e.line = line;
        e
    }

    /// The line of the `[hosts.NAME]` header, if the file has one.
    fn section_line(&self, name: &str) -> Option<usize> {
        let header = format!("[hosts.{name}]");
        self.text
            .lines()
            .position(|l| l.trim_start().starts_with(&header))
            .map(|i| i + 1)
    }

    /// A number field with a default, checked against `ok`.
    fn number(
        &self,
        v: &Option<Spanned<f64>>,
        field: &str,
        default: f64,
        ok: impl Fn(f64) -> bool,
        allowed: &str,
    ) -> Result<f64, ScenarioError> {
        match v {
            None => Ok(default),
            Some(s) if s.get_ref().is_finite() && ok(*s.get_ref()) => Ok(*s.get_ref()),
            Some(s) => Err(self.err(
                Some(&s.span()),
                field,
                format!("= {} is out of range: {allowed}", number(*s.get_ref())),
            )),
        }
    }
}

/// Parses and validates a scenario. `file` names it in messages.
pub fn parse(file: &str, text: &str) -> Result<Scenario, ScenarioError> {
    let ctx = Ctx { file, text };
    let raw: Raw = toml::from_str(text).map_err(|e| {
        // An empty span at 0 means the whole document (e.g. a missing table): no line.
        let span = e.span().filter(|s| !(s.start == 0 && s.end == 0));
        let line_text = span
            .as_ref()
            .and_then(|s| text.lines().nth(ctx.line_of(s) - 1))
            .unwrap_or("");
        let key = line_text.split('=').next().unwrap_or("").trim();
        let message = e.message().trim().to_string();
        let hint = if key.is_empty() || key.starts_with('[') || key.starts_with('#') {
            String::new()
        } else {
            format!(" (at `{key}`)")
        };
        ScenarioError {
            file: file.to_string(),
            line: span.as_ref().map(|s| ctx.line_of(s)),
            field: key.to_string(),
            message: format!("{message}{hint}; see docs/scenario-reference.md for the keys"),
        }
    })?;
    build(&ctx, raw)
}

/// The embedded default scenario.
pub fn default_scenario() -> Scenario {
    parse(DEFAULT_SOURCE, DEFAULT_TOML).expect("the embedded default scenario is valid")
}

fn build(ctx: &Ctx<'_>, raw: Raw) -> Result<Scenario, ScenarioError> {
    check_model(ctx, raw.model.as_ref())?;
    let (period_ms, m) = period_and_m(ctx, &raw.period_ms, &raw.m)?;
    let period_ns = (period_ms * 1e6).round() as i64;
    let law = law_params(ctx, &raw.unicycle, Plan::seconds(period_ns))?;
    let topology = topology(ctx, raw.topology)?;
    let n = topology.len();
    let reference = raw.reference.unwrap_or_else(Reference::figure_eight);
    reference
        .validate()
        .map_err(|e| ctx.err(None, "reference", format!("is invalid: {e}")))?;
    let formation = formation(ctx, raw.formation, n)?;
    let gains = gains(ctx, &raw.gains, n)?;
    let mut plan = Plan::new(
        period_ns,
        law,
        m,
        raw.mode.unwrap_or(Mode::Active),
        raw.horizon_rule.unwrap_or(HorizonRule::Paper),
        topology,
        gains,
        formation,
        reference,
    );
    plan.wheels = wheels(ctx, &raw.unicycle)?;
    check_horizons(ctx, &plan, raw.m.as_ref())?;
    let window = [&raw.laps, &raw.duration_s, &raw.steady_after_s];
    let (duration_s, steady_after_s) = duration(ctx, window, &plan)?;
    let initial = initial(ctx, &raw.initial, &plan)?;
    let seed = raw.seed.unwrap_or(1);
    let offsets = offsets(ctx, &raw.offsets, period_ms, n, seed)?;
    let network = network(ctx, &raw.network, &plan, period_ms, seed)?;
    let mismatch = mismatch(ctx, &raw.plant)?;
    let executor = executor(ctx, &raw.executor, &raw.plant, period_ms, n)?;
    let late = late_classes(ctx, &raw.report, period_ms)?;
    let hosts = hosts(ctx, raw.hosts, n)?;
    let name = name(ctx, raw.name)?;
    Ok(Scenario {
        name,
        description: raw.description.unwrap_or_default(),
        source: ctx.file.to_string(),
        plan,
        initial,
        offsets,
        network,
        duration_ns: (duration_s * 1e9).round() as i64,
        steady_after_s,
        mismatch,
        executor,
        late,
        hosts,
    })
}

/// `name`, an identifier (see [`check_name`]), or the file's stem.
fn name(ctx: &Ctx<'_>, raw: Option<Spanned<String>>) -> Result<String, ScenarioError> {
    let Some(name) = raw else {
        return Ok(stem_name(ctx.file));
    };
    check_name(name.as_ref()).map_err(|why| {
        ctx.err(
            Some(&name.span()),
            "name",
            format!("= {:?} {why}", name.as_ref()),
        )
    })?;
    Ok(name.into_inner())
}

/// `model`: this parser reads unicycle files only.
fn check_model(ctx: &Ctx<'_>, model: Option<&Spanned<String>>) -> Result<(), ScenarioError> {
    match model {
        Some(model) if model.get_ref() != "unicycle" => Err(ctx.err(
            Some(&model.span()),
            "model",
            format!(
                "= \"{}\" is not a unicycle model: use \"unicycle\" here (files with \"double-integrator\" are read by their own parser)",
                model.get_ref()
            ),
        )),
        _ => Ok(()),
    }
}

/// `period_ms` (T, ms; 20 if absent) and `M` (5 if absent), checked: the same rule for
/// seed 001 and every model's shared tables.
fn period_and_m(
    ctx: &Ctx<'_>,
    period_ms: &Option<Spanned<f64>>,
    m: &Option<Spanned<i64>>,
) -> Result<(f64, usize), ScenarioError> {
    let period_ms = ctx.number(
        period_ms,
        "period_ms",
        20.0,
        |v| (0.1..=10_000.0).contains(&v),
        "the sample period T must be in [0.1, 10000] ms",
    )?;
    let m = match m {
        None => 5,
        Some(s) if (1..=64).contains(s.get_ref()) => *s.get_ref() as usize,
        Some(s) => {
            return Err(ctx.err(Some(&s.span()), "M", format!("= {} is out of range: the delay bound M must be a whole number of samples in 1..=64", s.get_ref())));
        }
    };
    Ok((period_ms, m))
}

/// `[unicycle]`'s `l_m` and `w_max_rad_s`, with T.
fn law_params(ctx: &Ctx<'_>, raw: &RawUnicycle, period_s: f64) -> Result<LawParams, ScenarioError> {
    let l = ctx.number(
        &raw.l_m,
        "unicycle.l_m",
        0.1,
        |v| v != 0.0 && v.abs() <= 10.0,
        "l must be non-zero and |l| <= 10 m",
    )?;
    let w_max = ctx.number(
        &raw.w_max_rad_s,
        "unicycle.w_max_rad_s",
        10.0,
        |v| v > 0.0 && period_s * v < std::f64::consts::PI,
        "w_max must be > 0 with T w_max < pi",
    )?;
    Ok(LawParams::new(period_s, l, w_max))
}

/// `[topology]`: a preset or an edge list.
fn topology(ctx: &Ctx<'_>, raw: Spanned<RawTopology>) -> Result<Topology, ScenarioError> {
    let topo_span = raw.span();
    let rt = raw.into_inner();
    match (rt.preset, rt.edges) {
        (Some(p), None) => Topology::preset(&p),
        (None, Some(e)) => Topology::from_edges(&e),
        (Some(_), Some(_)) => {
            return Err(ctx.err(Some(&topo_span), "topology", "has both `preset` and `edges`: give one of them".into()));
        }
        (None, None) => {
            return Err(ctx.err(Some(&topo_span), "topology", "needs `preset` (\"star:N\" or \"chain:N\") or `edges` (a list of { from, to, weight })".into()));
        }
    }
    .map_err(|e| ctx.err(Some(&topo_span), "topology", format!("is invalid: {e}")))
}

/// `[formation]`, the paper's triangle by default (3 agents only).
fn formation(
    ctx: &Ctx<'_>,
    raw: Option<Spanned<Formation>>,
    n: usize,
) -> Result<Formation, ScenarioError> {
    match raw {
        None if n != 3 => Err(ctx.err(None, "formation", format!("is missing: the default (the paper's triangle) has 2 followers but the topology has {}; add a [formation] table", n - 1))),
        None => Ok(Formation::triangle()),
        Some(f) => {
            let span = f.span();
            let f = f.into_inner();
            f.validate(n - 1)
                .map_err(|e| ctx.err(Some(&span), "formation", format!("is invalid: {e}")))?;
            Ok(f)
        }
    }
}

/// `[gains]`: one `k` for every agent, or `per_agent`.
fn gains(ctx: &Ctx<'_>, raw: &RawGains, n: usize) -> Result<Vec<Gain>, ScenarioError> {
    let check_gain = |g: [f64; 2]| g.iter().all(|k| k.is_finite() && *k > 0.0 && *k < 1.0);
    let k = match &raw.k {
        None => Gain::PAPER,
        Some(s) if check_gain(s.get_ref().0) => Gain {
            kx: s.get_ref().0[0],
            ky: s.get_ref().0[1],
        },
        Some(s) => {
            return Err(ctx.err(
                Some(&s.span()),
                "gains.k",
                format!(
                    "= {:?} is out of range: kx and ky must lie in (0, 1)",
                    s.get_ref().0
                ),
            ));
        }
    };
    let Some(s) = &raw.per_agent else {
        return Ok(vec![k; n]);
    };
    let list = s.get_ref();
    if list.len() != n {
        return Err(ctx.err(Some(&s.span()), "gains.per_agent", format!("lists {} gains but there are {n} agents: give one [kx, ky] per agent, leader first", list.len())));
    }
    if let Some((i, g)) = list.iter().enumerate().find(|(_, g)| !check_gain(g.0)) {
        return Err(ctx.err(
            Some(&s.span()),
            "gains.per_agent",
            format!(
                "entry {i} = {:?} is out of range: kx and ky must lie in (0, 1)",
                g.0
            ),
        ));
    }
    Ok(list
        .iter()
        .map(|g| Gain {
            kx: g.0[0],
            ky: g.0[1],
        })
        .collect())
}

/// Every horizon fits a packet.
fn check_horizons(
    ctx: &Ctx<'_>,
    plan: &Plan,
    m_key: Option<&Spanned<i64>>,
) -> Result<(), ScenarioError> {
    let m = plan.m;
    match plan
        .horizons
        .iter()
        .enumerate()
        .find(|&(_, &h)| h + 1 > HORIZON_CAPACITY)
    {
        Some((i, h)) => Err(ctx.err(m_key.map(|s| s.span()).as_ref(), "M", format!("gives agent {i} a horizon of {h} samples (depth {} x M = {m}), above the packet capacity of {} entries: lower M, use horizon_rule = \"minimal\", or a shallower topology", plan.topology.depth(i), HORIZON_CAPACITY - 1))),
        None => Ok(()),
    }
}

/// Longest run a scenario may ask for, given or derived, s.
pub const MAX_DURATION_S: f64 = 86_400.0;

/// `--duration`, held to the limit a file's `duration_s` has.
pub fn check_duration_flag(d: f64) -> Result<(), String> {
    if d.is_finite() && d > 0.0 && d <= MAX_DURATION_S {
        Ok(())
    } else {
        Err(format!(
            "--duration {}: must be in (0, {MAX_DURATION_S}] seconds",
            number(d)
        ))
    }
}

/// Length of a "lap" of a reference without one (a line), s.
const LINE_LAP_S: f64 = 10.0;

/// `duration_s` or `laps`, and `steady_after_s` (the keys in that order: laps, duration,
/// steady window).
fn duration(
    ctx: &Ctx<'_>,
    [laps_key, duration_key, steady_key]: [&Option<Spanned<f64>>; 3],
    plan: &Plan,
) -> Result<(f64, f64), ScenarioError> {
    let ts_s = plan.ts_s();
    let lap_s = plan.reference.lap_s().unwrap_or(LINE_LAP_S);
    let laps = ctx.number(
        laps_key,
        "laps",
        3.0,
        |v| v > 0.0 && v <= 1000.0,
        "laps must be in (0, 1000]",
    )?;
    if laps_key.is_some() && duration_key.is_some() {
        return Err(ctx.err(
            laps_key.as_ref().map(|s| s.span()).as_ref(),
            "laps",
            "and `duration_s` are both given: give one of them".into(),
        ));
    }
    let duration_s = match duration_key {
        Some(_) => ctx.number(
            duration_key,
            "duration_s",
            0.0,
            |v| v > 0.0 && v <= MAX_DURATION_S,
            "the duration must be in (0, 86400] s",
        )?,
        None => duration_from_laps(ctx, laps_key, laps, plan)?,
    };
    let steady_default = (ts_s + lap_s).min(duration_s * 0.5);
    let steady_after_s = ctx.number(
        steady_key,
        "steady_after_s",
        steady_default,
        |v| v >= 0.0 && v < duration_s,
        "the steady window must start in [0, duration_s)",
    )?;
    Ok((duration_s, steady_after_s))
}

/// `ts + laps x lap`, held to the limit a given `duration_s` has: a lap derived from a
/// tiny time scale or angular speed would otherwise ask for a run of 1e300 s.
fn duration_from_laps(
    ctx: &Ctx<'_>,
    laps_key: &Option<Spanned<f64>>,
    laps: f64,
    plan: &Plan,
) -> Result<f64, ScenarioError> {
    let ts_s = plan.ts_s();
    let duration_s = ts_s + laps * plan.reference.lap_s().unwrap_or(LINE_LAP_S);
    if duration_s > 0.0 && duration_s <= MAX_DURATION_S {
        return Ok(duration_s);
    }
    let given = if laps_key.is_some() {
        ""
    } else {
        ", the default,"
    };
    let (field, lap, fix) = match plan.reference.lap_key() {
        Some((key, v)) => {
            // Rounded up to three digits, so the value suggested is itself accepted.
            let least = laps * std::f64::consts::TAU / (MAX_DURATION_S - ts_s);
            let unit = 10f64.powf(least.log10().floor() - 2.0);
            (
                key,
                format!("2 pi / {}", number(v.abs())),
                format!(
                    "raise `{key}` to at least {:.2e}, ",
                    (least / unit).ceil() * unit
                ),
            )
        }
        None => ("laps", format!("{LINE_LAP_S}"), String::new()),
    };
    let field = if laps_key.is_some() { "laps" } else { field };
    Err(ctx.err(
        laps_key.as_ref().map(|s| s.span()).as_ref(),
        field,
        format!(
            "gives a run of {} s ({} laps{given} of {lap} s each, after ts = {} s), outside \
             (0, {MAX_DURATION_S}] s: {fix}lower `laps`, or give `duration_s`",
            number(duration_s),
            number(laps),
            number(ts_s)
        ),
    ))
}

/// `[initial]`: explicit states, or the formation's places with an error.
fn initial(ctx: &Ctx<'_>, raw: &RawInitial, plan: &Plan) -> Result<Vec<State>, ScenarioError> {
    let n = plan.agents();
    if let Some(s) = &raw.states {
        let list = s.get_ref();
        if list.len() != n {
            return Err(ctx.err(Some(&s.span()), "initial.states", format!("lists {} states but there are {n} agents: give one [x, y, phi] per agent, leader first", list.len())));
        }
        if list.iter().flat_map(|a| a.0).any(|v| !v.is_finite()) {
            return Err(ctx.err(
                Some(&s.span()),
                "initial.states",
                "holds a value that is not a finite number".into(),
            ));
        }
        return Ok(list.iter().map(|a| State::from_array(a.0)).collect());
    }
    let err = match &raw.error_m {
        Some(s)
            if s.get_ref()
                .0
                .iter()
                .all(|v| v.is_finite() && v.abs() <= 10.0) =>
        {
            s.get_ref().0
        }
        Some(s) => {
            return Err(ctx.err(
                Some(&s.span()),
                "initial.error_m",
                format!(
                    "= {:?} is out of range: each component must be finite with |e| <= 10 m",
                    s.get_ref().0
                ),
            ));
        }
        None => [0.05, -0.04],
    };
    Ok(auto_initial(plan, err))
}

/// `[offsets]`: the policy, explicit offsets and the seed.
fn offsets(
    ctx: &Ctx<'_>,
    raw: &RawOffsets,
    period_ms: f64,
    n: usize,
    seed: u64,
) -> Result<OffsetSpec, ScenarioError> {
    let policy = raw.policy.unwrap_or(if raw.ms.is_some() {
        OffsetPolicy::Explicit
    } else {
        OffsetPolicy::Random
    });
    let explicit_ns = match (&raw.ms, policy) {
        (Some(s), OffsetPolicy::Explicit) => {
            let list = s.get_ref();
            if list.len() != n {
                return Err(ctx.err(Some(&s.span()), "offsets.ms", format!("lists {} offsets but there are {n} agents: give one per agent, leader first", list.len())));
            }
            if let Some(v) = list
                .iter()
                .find(|v| !(v.is_finite() && **v >= 0.0 && **v < period_ms))
            {
                return Err(ctx.err(
                    Some(&s.span()),
                    "offsets.ms",
                    format!("holds {v}: each offset must lie in [0, T) = [0, {period_ms}) ms"),
                ));
            }
            Some(list.iter().map(|v| (v * 1e6).round() as i64).collect())
        }
        (Some(s), other) => {
            return Err(ctx.err(
                Some(&s.span()),
                "offsets.ms",
                format!(
                    "is given with policy \"{}\": explicit offsets need policy = \"explicit\"",
                    other.as_str()
                ),
            ));
        }
        (None, OffsetPolicy::Explicit) => {
            return Err(ctx.err(
                None,
                "offsets.policy",
                "= \"explicit\" needs `offsets.ms`, one offset per agent".into(),
            ));
        }
        (None, _) => None,
    };
    Ok(OffsetSpec {
        policy,
        explicit_ns,
        seed: raw.seed.unwrap_or(seed),
    })
}

/// One link's delay and loss: valid, and the delay within the bound M T.
fn check_link(
    ctx: &Ctx<'_>,
    (delay, loss): (&DelayDistribution, f64),
    span: &Range<usize>,
    field: &str,
    (period_ms, bound_ms): (f64, f64),
) -> Result<(), ScenarioError> {
    delay
        .validate()
        .map_err(|e| ctx.err(Some(span), field, format!("delay is invalid: {e}")))?;
    if delay.max_ms() > bound_ms + 1e-9 {
        return Err(ctx.err(Some(span), field, format!(
            "delay reaches {} ms, above the bound M T = {bound_ms} ms that active prediction compensates: raise M to at least {} or lower the delay",
            delay.max_ms(),
            (delay.max_ms() / period_ms).ceil()
        )));
    }
    if !(loss.is_finite() && (0.0..1.0).contains(&loss)) {
        return Err(ctx.err(
            Some(span),
            field,
            format!("loss = {loss} is out of range: a probability in [0, 1)"),
        ));
    }
    Ok(())
}

/// `[network]`: the default link of every edge, then `[[network.edge]]` overrides.
fn network(
    ctx: &Ctx<'_>,
    raw: &RawNetwork,
    plan: &Plan,
    period_ms: f64,
    seed: u64,
) -> Result<NetworkSpec, ScenarioError> {
    let edges: Vec<(usize, usize)> = plan
        .topology
        .edges()
        .iter()
        .map(|e| (e.from, e.to))
        .collect();
    network_on(ctx, raw, (&edges, plan.m), period_ms, seed)
}

/// `[network]` over the edges `from -> to` of a graph with delay bound `m` samples.
fn network_on(
    ctx: &Ctx<'_>,
    raw: &RawNetwork,
    (edges, m): (&[(usize, usize)], usize),
    period_ms: f64,
    seed: u64,
) -> Result<NetworkSpec, ScenarioError> {
    let bounds = (period_ms, m as f64 * period_ms);
    let default_delay = raw
        .delay
        .as_ref()
        .map(|s| *s.get_ref())
        .unwrap_or(DelayDistribution::NONE);
    let default_loss = raw.loss.as_ref().map(|s| *s.get_ref()).unwrap_or(0.0);
    let net_span = raw
        .delay
        .as_ref()
        .map(|s| s.span())
        .or(raw.loss.as_ref().map(|s| s.span()))
        .unwrap_or(0..0);
    check_link(
        ctx,
        (&default_delay, default_loss),
        &net_span,
        "network",
        bounds,
    )?;
    let mut links: Vec<(usize, usize, LinkModel)> = edges
        .iter()
        .map(|&(from, to)| {
            (
                from,
                to,
                LinkModel {
                    delay: default_delay,
                    loss: default_loss,
                },
            )
        })
        .collect();
    for spanned in &raw.edge {
        let span = spanned.span();
        let e = spanned.get_ref();
        let Some(link) = links.iter_mut().find(|l| l.0 == e.from && l.1 == e.to) else {
            return Err(ctx.err(
                Some(&span),
                "network.edge",
                format!(
                    "{}->{} is not an edge of the topology: list only edges the topology has",
                    e.from, e.to
                ),
            ));
        };
        let model = LinkModel {
            delay: e.delay.unwrap_or(default_delay),
            loss: e.loss.unwrap_or(default_loss),
        };
        check_link(
            ctx,
            (&model.delay, model.loss),
            &span,
            "network.edge",
            bounds,
        )?;
        link.2 = model;
    }
    Ok(NetworkSpec {
        links,
        seed: raw.seed.unwrap_or(seed),
    })
}

/// `plant.mismatch`.
fn mismatch(ctx: &Ctx<'_>, raw: &RawPlant) -> Result<[f64; 2], ScenarioError> {
    match &raw.mismatch {
        None => Ok([1.0, 1.0]),
        Some(s)
            if s.get_ref()
                .0
                .iter()
                .all(|v| v.is_finite() && *v > 0.0 && *v <= 10.0) =>
        {
            Ok(s.get_ref().0)
        }
        Some(s) => Err(ctx.err(
            Some(&s.span()),
            "plant.mismatch",
            format!(
                "= {:?} is out of range: scale factors for (v, w) in (0, 10]",
                s.get_ref().0
            ),
        )),
    }
}

/// `[executor]` (and `plant.clock`).
fn executor(
    ctx: &Ctx<'_>,
    raw: &RawExecutor,
    plant: &RawPlant,
    period_ms: f64,
    n: usize,
) -> Result<ExecutorSpec, ScenarioError> {
    let priority = match &raw.priority {
        None => 80,
        Some(s) if (1..=98).contains(s.get_ref()) => *s.get_ref() as u8,
        Some(s) => return Err(ctx.err(Some(&s.span()), "executor.priority", format!("= {} is out of range: SCHED_FIFO priorities 1..=98 (99 is left to the kernel's own threads)", s.get_ref()))),
    };
    let deadline_ms = ctx.number(
        &raw.deadline_ms,
        "executor.deadline_ms",
        period_ms,
        |v| v > 0.0 && v <= period_ms,
        "the deadline must be in (0, T] ms",
    )?;
    let budgets_ns = budgets(
        ctx,
        raw.budgets_us.as_ref(),
        (period_ms * 1e6).round() as i64,
        n,
    )?;
    let max_restarts = match &raw.max_restarts {
        None => 3,
        Some(s) if (0..=1000).contains(s.get_ref()) => *s.get_ref() as u32,
        Some(s) => {
            return Err(ctx.err(
                Some(&s.span()),
                "executor.max_restarts",
                format!(
                    "= {} is out of range: 0..=1000 restarts per agent",
                    s.get_ref()
                ),
            ));
        }
    };
    let backoff_ms = ctx.number(
        &raw.restart_backoff_ms,
        "executor.restart_backoff_ms",
        200.0,
        |v| (0.0..=60_000.0).contains(&v),
        "the restart backoff must be in [0, 60000] ms",
    )?;
    Ok(ExecutorSpec {
        priority,
        cores: raw.cores.clone().unwrap_or_default(),
        deadline_ns: (deadline_ms * 1e6).round() as i64,
        overrun: raw.overrun.unwrap_or(OverrunPolicy::Skip),
        budgets_ns,
        plant_clock: plant.clock.unwrap_or(PlantClock::Wall),
        on_fault: raw.on_fault.unwrap_or(FaultPolicy::Restart),
        max_restarts,
        restart_backoff_ns: (backoff_ms * 1e6).round() as i64,
        restart_leader: raw.restart_leader.unwrap_or(false),
    })
}

/// `executor.budgets_us`: one per agent, each in (0, T).
fn budgets(
    ctx: &Ctx<'_>,
    raw: Option<&Spanned<Vec<f64>>>,
    period_ns: i64,
    n: usize,
) -> Result<Option<Vec<i64>>, ScenarioError> {
    let Some(s) = raw else {
        return Ok(None);
    };
    let list = s.get_ref();
    if list.len() != n {
        return Err(ctx.err(
            Some(&s.span()),
            "executor.budgets_us",
            format!(
                "lists {} budgets but there are {n} agents: give one per agent, leader first",
                list.len()
            ),
        ));
    }
    if let Some(v) = list
        .iter()
        .find(|v| !(v.is_finite() && **v > 0.0 && **v * 1e3 < period_ns as f64))
    {
        return Err(ctx.err(
            Some(&s.span()),
            "executor.budgets_us",
            format!(
                "holds {v}: each budget must be in (0, T) = (0, {}) us",
                period_ns / 1000
            ),
        ));
    }
    Ok(Some(
        list.iter().map(|v| (v * 1e3).round() as i64).collect(),
    ))
}

/// `[report]`'s late classes.
fn late_classes(
    ctx: &Ctx<'_>,
    raw: &RawReport,
    period_ms: f64,
) -> Result<LateClasses, ScenarioError> {
    let late_ms = ctx.number(
        &raw.late_ms,
        "report.late_ms",
        (0.2 * period_ms).min(5.0),
        |v| v > 0.0,
        "must be > 0 ms",
    )?;
    let too_late_ms = ctx.number(
        &raw.too_late_ms,
        "report.too_late_ms",
        period_ms.min(50.0),
        |v| v > 0.0,
        "must be > 0 ms",
    )?;
    if too_late_ms < late_ms {
        return Err(ctx.err(
            raw.too_late_ms.as_ref().map(|s| s.span()).as_ref(),
            "report.too_late_ms",
            format!(
                "= {too_late_ms} is below `report.late_ms` = {late_ms}: too_late must be >= late"
            ),
        ));
    }
    Ok(LateClasses {
        late_ns: (late_ms * 1e6).round() as i64,
        too_late_ns: (too_late_ms * 1e6).round() as i64,
    })
}

/// The differential drive of `[unicycle]`: `wheel_radius_m`, `half_axle_m` and the
/// optional `wheel_speed_max_rad_s` (defaults in [`Wheels::DEFAULT`]).
fn wheels(ctx: &Ctx<'_>, raw: &RawUnicycle) -> Result<Wheels, ScenarioError> {
    let d = Wheels::DEFAULT;
    let length = |v: f64| v > 0.0 && v <= 10.0;
    let radius_m = ctx.number(
        &raw.wheel_radius_m,
        "unicycle.wheel_radius_m",
        d.radius_m,
        length,
        "the wheel radius r must be in (0, 10] m",
    )?;
    let half_axle_m = ctx.number(
        &raw.half_axle_m,
        "unicycle.half_axle_m",
        d.half_axle_m,
        length,
        "the half axle b must be in (0, 10] m",
    )?;
    let speed_max_rad_s = match &raw.wheel_speed_max_rad_s {
        None => None,
        some => Some(ctx.number(
            some,
            "unicycle.wheel_speed_max_rad_s",
            0.0,
            |v| v > 0.0,
            "the wheel-speed limit must be > 0 rad/s",
        )?),
    };
    Ok(Wheels {
        radius_m,
        half_axle_m,
        speed_max_rad_s,
    })
}

/// A Zenoh endpoint as a scenario may write it: `tcp/` or `tls/`, then `address:port`.
fn endpoint_problem(e: &str) -> Option<&'static str> {
    let Some((proto, addr)) = e.split_once('/') else {
        return Some("has no protocol");
    };
    if proto != "tcp" && proto != "tls" {
        return Some("uses a protocol other than tcp and tls");
    }
    match addr.rsplit_once(':') {
        Some((h, p)) if !h.is_empty() && p.parse::<u16>().is_ok() => None,
        _ => Some("has no `address:port`"),
    }
}

/// The `[hosts]` section: a host per agent and each host's bridge endpoints.
fn hosts(ctx: &Ctx<'_>, raw: Option<RawHosts>, n: usize) -> Result<HostsSpec, ScenarioError> {
    let Some(raw) = raw else {
        return Ok(HostsSpec::default());
    };
    let agents = host_per_agent(ctx, raw.agents, n)?;
    let mut names: Vec<String> = agents.clone();
    names.sort();
    names.dedup();
    if let Some(unused) = raw.hosts.keys().find(|k| !names.contains(k)) {
        return Err(ctx.err_at(
            ctx.section_line(unused),
            &format!("hosts.{unused}"),
            format!(
                "names a host that runs no agent: `hosts.agents` = {agents:?} (remove the table or give it agents)"
            ),
        ));
    }
    let multi = names.len() > 1;
    let mut out = Vec::with_capacity(names.len());
    for name in &names {
        let Some(h) = raw.hosts.get(name) else {
            if multi {
                return Err(ctx.err_at(
                    None,
                    &format!("hosts.{name}"),
                    format!(
                        "is missing: host {name:?} runs agents {:?}, so it needs `[hosts.{name}]` with `listen` and/or `connect` endpoints for its bridge",
                        (0..n).filter(|&i| agents[i] == *name).collect::<Vec<_>>()
                    ),
                ));
            }
            out.push(HostSpec {
                name: name.clone(),
                listen: Vec::new(),
                connect: Vec::new(),
                tls: None,
            });
            continue;
        };
        out.push(host(ctx, name, h, multi)?);
    }
    if multi && out.iter().all(|h| h.listen.is_empty()) {
        return Err(ctx.err_at(None, "hosts", "has no host that listens: give at least one host `listen` endpoints for the others to `connect` to".into()));
    }
    Ok(HostsSpec { agents, hosts: out })
}

/// `hosts.agents`: a valid host name per agent, leader first.
fn host_per_agent(
    ctx: &Ctx<'_>,
    raw: Option<Spanned<Vec<String>>>,
    n: usize,
) -> Result<Vec<String>, ScenarioError> {
    let Some(agents) = raw else {
        return Err(ctx.err_at(
            ctx.text.lines().position(|l| l.trim() == "[hosts]").map(|i| i + 1),
            "hosts.agents",
            "is missing: name a host per agent, leader first, e.g. `agents = [\"a\", \"b\", \"b\"]`".into(),
        ));
    };
    let span = agents.span();
    let agents = agents.into_inner();
    if agents.len() != n {
        return Err(ctx.err(
            Some(&span),
            "hosts.agents",
            format!(
                "lists {} hosts but there are {n} agents: give one host per agent, leader first",
                agents.len()
            ),
        ));
    }
    if let Some(bad) = agents.iter().find(|h| {
        h.is_empty()
            || h.len() > 32
            || !h
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    }) {
        return Err(ctx.err(
            Some(&span),
            "hosts.agents",
            format!("holds {bad:?}: a host name is 1 to 32 characters of A-Z, a-z, 0-9, _ and -"),
        ));
    }
    Ok(agents)
}

/// `[hosts.NAME]`: its endpoints and TLS.
fn host(ctx: &Ctx<'_>, name: &str, h: &RawHost, multi: bool) -> Result<HostSpec, ScenarioError> {
    let field = format!("hosts.{name}");
    let line = ctx.section_line(name);
    if multi && h.listen.is_empty() && h.connect.is_empty() {
        return Err(ctx.err_at(line, &field, "has no endpoints: give `listen = [\"tcp/<address>:<port>\"]` and/or `connect = [...]` so its bridge reaches the other hosts".into()));
    }
    for (key, list) in [("listen", &h.listen), ("connect", &h.connect)] {
        for e in list {
            if let Some(why) = endpoint_problem(e) {
                return Err(ctx.err_at(
                    line,
                    &format!("{field}.{key}"),
                    format!(
                        "holds {e:?}, which {why}: write `tcp/<address>:<port>` or `tls/<address>:<port>`"
                    ),
                ));
            }
            if e.starts_with("tls/") && h.tls.is_none() {
                return Err(ctx.err_at(
                    line,
                    &format!("{field}.{key}"),
                    format!(
                        "holds {e:?} but the host has no `tls`: add `tls = {{ root_ca = \"...\", cert = \"...\", key = \"...\" }}` or use tcp/"
                    ),
                ));
            }
        }
    }
    let tls = match &h.tls {
        None => None,
        Some(t) => Some(host_tls(ctx, (&field, line), t, h)?),
    };
    Ok(HostSpec {
        name: name.to_string(),
        listen: h.listen.clone(),
        connect: h.connect.clone(),
        tls,
    })
}

/// `hosts.NAME.tls`: both or neither of `cert` and `key`, a certificate where the host
/// shows one, a root CA.
fn host_tls(
    ctx: &Ctx<'_>,
    (field, line): (&str, Option<usize>),
    t: &RawTls,
    h: &RawHost,
) -> Result<TlsSpec, ScenarioError> {
    if t.cert.is_some() != t.key.is_some() {
        return Err(ctx.err_at(
            line,
            &format!("{field}.tls"),
            "has only one of `cert` and `key`: give both (this host's identity) or neither".into(),
        ));
    }
    let listens_tls = h.listen.iter().any(|e| e.starts_with("tls/"));
    if (t.mutual || listens_tls) && t.cert.is_none() {
        return Err(ctx.err_at(
            line,
            &format!("{field}.tls"),
            format!(
                "needs `cert` and `key`: {}",
                if t.mutual {
                    "mutual TLS shows this host's certificate"
                } else {
                    "a tls/ listener shows this host's certificate"
                }
            ),
        ));
    }
    if t.root_ca.is_empty() {
        return Err(ctx.err_at(
            line,
            &format!("{field}.tls.root_ca"),
            "is empty: name the CA certificate (PEM) that signed the other hosts' certificates"
                .into(),
        ));
    }
    Ok(TlsSpec {
        root_ca: t.root_ca.clone(),
        cert: t.cert.clone(),
        key: t.key.clone(),
        mutual: t.mutual,
    })
}

/// A scenario's name becomes a directory (`out/<name>`) and appears in file names, so it
/// must be an identifier: letters, digits, `-`, `_` and `.`, neither `.` nor `..`, no
/// leading dot. Returns what is wrong otherwise.
pub fn check_name(name: &str) -> Result<(), String> {
    const RULE: &str = "use 1 to 64 letters, digits, `-`, `_` and `.`, with no leading dot (it names the output directory out/<name>)";
    let why = if name.is_empty() {
        "is empty"
    } else if name.len() > 64 {
        "is longer than 64 characters"
    } else if name.starts_with('.') {
        "starts with a dot"
    } else if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
    {
        "holds a character other than letters, digits, `-`, `_` and `.`"
    } else {
        return Ok(());
    };
    Err(format!("{why}: {RULE}"))
}

/// The name of a scenario without `name`: its file's stem, with every character a name
/// may not hold replaced by `_`.
fn stem_name(file: &str) -> String {
    let stem = std::path::Path::new(file)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("scenario");
    let name: String = stem
        .chars()
        .take(64)
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') {
                c
            } else {
                '_'
            }
        })
        .collect();
    match name.trim_start_matches('.') {
        "" => "scenario".to_string(),
        n => n.to_string(),
    }
}

/// Initial states on the desired formation at t = 0 plus an error: the leader at `r(0)`
/// facing along the reference, followers at `r(0) + rho_0i(0) + error`.
fn auto_initial(plan: &Plan, error: [f64; 2]) -> Vec<State> {
    let ts = plan.ts_s();
    let r0 = plan.reference.at(0.0, ts);
    let d = plan.reference.curve(1e-4) - plan.reference.curve(0.0);
    let phi0 = if d.norm() > 0.0 { d.y.atan2(d.x) } else { 0.0 };
    (0..plan.agents())
        .map(|i| {
            let p = r0 + plan.formation.rho0(i, 0.0, ts, phi0);
            if i == 0 {
                State::new(p.x, p.y, phi0)
            } else {
                State::new(p.x + error[0], p.y + error[1], phi0)
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scenario_is_the_papers_triangle_on_the_figure_eight() {
        let s = default_scenario();
        assert_eq!(s.plan.period_ns, 20_000_000);
        assert_eq!(s.plan.m, 5);
        assert_eq!(s.plan.law.l, 0.1);
        assert_eq!(s.plan.gains[1], Gain::PAPER);
        assert_eq!(s.plan.topology.len(), 3);
        assert_eq!(s.plan.formation, Formation::triangle());
        assert_eq!(s.plan.reference, Reference::figure_eight());
        assert_eq!(s.plan.ts_ns, 200_000_000);
        let l = s.network.links[0].2;
        assert_eq!(l.loss, 0.1);
        assert_eq!(l.delay.max_ms(), 100.0);
        // Three laps after ts.
        let laps = (Plan::seconds(s.duration_ns) - 0.2) / std::f64::consts::TAU;
        assert!((laps - 3.0).abs() < 1e-6);
    }

    #[test]
    fn a_duration_derived_from_laps_is_held_to_the_limit_of_a_given_one() {
        let file = |reference: &str| {
            format!("[reference]\n{reference}\n[topology]\npreset = \"star:3\"\n")
        };
        for (reference, field) in [
            (
                "kind = \"figure-eight\"\ntime_scale = 1e-300",
                "reference.time_scale",
            ),
            (
                "kind = \"figure-eight\"\ntime_scale = 1e-4",
                "reference.time_scale",
            ),
            (
                "kind = \"circle\"\ncenter = [0.0, 0.0]\nradius = 1.0\nomega_rad_s = -1e-9",
                "reference.omega_rad_s",
            ),
        ] {
            let e = parse("x.toml", &file(reference)).unwrap_err();
            assert_eq!(e.field, field, "{e}");
            assert!(e.message.contains("outside (0, 86400] s"), "{e}");
            assert!(e.message.len() < 300, "{e}");
        }
        // The smallest time scale the message suggests is accepted, and gives a day at most.
        let s = parse(
            "x.toml",
            &file("kind = \"figure-eight\"\ntime_scale = 2.19e-4"),
        )
        .unwrap();
        assert!(Plan::seconds(s.duration_ns) <= MAX_DURATION_S);
        // A given duration leaves the laps out of it.
        let text = format!(
            "duration_s = 10.0\n{}",
            file("kind = \"figure-eight\"\ntime_scale = 1e-300")
        );
        assert_eq!(parse("x.toml", &text).unwrap().duration_ns, 10_000_000_000);
    }

    #[test]
    fn unknown_key_names_the_line_and_key() {
        let e = parse(
            "x.toml",
            "period_ms = 20\nperiodd = 3\n[topology]\npreset = \"star:3\"\n",
        )
        .unwrap_err();
        assert_eq!(e.line, Some(2));
        assert!(e.message.contains("periodd"), "{e}");
        assert!(e.to_string().starts_with("x.toml:2:"), "{e}");
    }

    #[test]
    fn out_of_range_value_names_field_value_and_range() {
        let e = parse(
            "x.toml",
            "[topology]\npreset = \"star:3\"\n[network]\nloss = 1.5\n",
        )
        .unwrap_err();
        assert_eq!(e.field, "network");
        assert_eq!(e.line, Some(4));
        assert!(
            e.message.contains("1.5") && e.message.contains("[0, 1)"),
            "{e}"
        );
    }
}

impl Scenario {
    /// The simulator's configuration for this scenario with the given offsets.
    pub fn sim_config(&self, offsets_ns: Vec<i64>) -> crate::unicycle::sim::SimConfig {
        crate::unicycle::sim::SimConfig {
            plan: self.plan.clone(),
            offsets_ns,
            initial: self.initial.clone(),
            links: self.network.links.clone(),
            seed: self.network.seed,
            duration_ns: self.duration_ns,
            mismatch: self.mismatch,
        }
    }
}

/// Command-line overrides of a scenario's settings.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Overrides {
    pub mode: Option<Mode>,
    pub horizon_rule: Option<HorizonRule>,
    /// Seeds of the network and of random offsets.
    pub seed: Option<u64>,
    pub duration_s: Option<f64>,
}

impl Scenario {
    /// The scenario with `o` applied; horizons and the start moment follow the new mode and
    /// rule. A duration must be positive and finite.
    pub fn with_overrides(mut self, o: &Overrides) -> Result<Scenario, String> {
        let p = &self.plan;
        if o.mode.is_some() || o.horizon_rule.is_some() {
            self.plan = Plan::new(
                p.period_ns,
                p.law,
                p.m,
                o.mode.unwrap_or(p.mode),
                o.horizon_rule.unwrap_or(p.horizon_rule),
                p.topology.clone(),
                p.gains.clone(),
                p.formation.clone(),
                p.reference.clone(),
            );
        }
        if let Some(seed) = o.seed {
            self.network.seed = seed;
            self.offsets.seed = seed;
        }
        if let Some(d) = o.duration_s {
            check_duration_flag(d)?;
            self.duration_ns = (d * 1e9).round() as i64;
            if self.steady_after_s >= d {
                self.steady_after_s = d * 0.5;
            }
        }
        Ok(self)
    }
}

#[cfg(test)]
mod hosts_tests {
    use super::*;

    const BASE: &str = "period_ms = 20\n[topology]\npreset = \"star:3\"\n";

    fn with(hosts: &str) -> Result<Scenario, ScenarioError> {
        parse("h.toml", &format!("{BASE}{hosts}"))
    }

    #[test]
    fn restarting_the_leader_is_a_policy_choice_off_by_default() {
        assert!(!with("").unwrap().executor.restart_leader);
        let s = with("[executor]\nrestart_leader = true\n").unwrap();
        assert!(s.executor.restart_leader);
    }

    #[test]
    fn without_a_hosts_section_every_agent_runs_on_one_host() {
        let s = with("").unwrap();
        assert!(!s.hosts.is_multi_host());
        assert_eq!(s.hosts.host_of(0), None);
    }

    #[test]
    fn a_name_is_an_identifier_and_a_missing_one_comes_from_the_file() {
        for ok in ["triangle-star", "a.b_c-1", "x..y"] {
            assert_eq!(check_name(ok), Ok(()), "{ok}");
        }
        for bad in ["", ".", "..", ".hidden", "../../x", "a/b", "a b", "é"] {
            let why = check_name(bad).unwrap_err();
            assert!(why.contains("letters, digits"), "{bad}: {why}");
        }
        assert_eq!(stem_name("dir/my scenario.toml"), "my_scenario");
        assert_eq!(stem_name("..toml"), "scenario");
        let e = parse("x.toml", &format!("name = \"../../x\"\n{BASE}")).unwrap_err();
        assert_eq!((e.field.as_str(), e.line), ("name", Some(1)));
        assert!(e.to_string().contains("\"../../x\""), "{e}");
    }

    #[test]
    fn a_hosts_section_names_a_host_per_agent_and_each_bridge_endpoint() {
        let s = with(
            "[hosts]\nagents = [\"a\", \"b\", \"b\"]\n\
             [hosts.a]\nlisten = [\"tcp/10.99.0.1:7447\"]\n\
             [hosts.b]\nconnect = [\"tls/10.99.0.1:7447\"]\n\
             tls = { root_ca = \"ca.pem\", cert = \"b.pem\", key = \"b.key\", mutual = true }\n",
        )
        .unwrap();
        let h = &s.hosts;
        assert!(h.is_multi_host());
        assert_eq!(h.host_of(0), Some("a"));
        assert_eq!(h.host("a").unwrap().listen, vec!["tcp/10.99.0.1:7447"]);
        let tls = h.host("b").unwrap().tls.as_ref().unwrap();
        assert!(tls.mutual && tls.key.as_deref() == Some("b.key"));
    }

    #[test]
    fn host_errors_name_the_file_line_field_value_and_fix() {
        let e = with("[hosts]\nagents = [\"a\", \"b\"]\n").unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (Some(5), "hosts.agents"));
        assert!(e.message.contains("3 agents"), "{e}");

        let e = with("[hosts]\nagents = [\"a\", \"b\", \"b\"]\n[hosts.a]\nlisten = [\"udp/10.99.0.1:7447\"]\n[hosts.b]\nconnect = [\"tcp/10.99.0.1:7447\"]\n").unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (Some(6), "hosts.a.listen"));
        assert!(
            e.to_string().starts_with("h.toml:6:")
                && e.message.contains("udp/10.99.0.1:7447")
                && e.message.contains("tcp/<address>:<port>"),
            "{e}"
        );

        let e = with("[hosts]\nagents = [\"a\", \"b\", \"b\"]\n[hosts.a]\nlisten = [\"tcp/10.99.0.1:7447\"]\n").unwrap_err();
        assert_eq!(e.field, "hosts.b");
        assert!(e.message.contains("[hosts.b]"), "{e}");

        let e = with("[hosts]\nagents = [\"a\", \"a\", \"a\"]\n[hosts.c]\nlisten = [\"tcp/10.99.0.1:7447\"]\n").unwrap_err();
        assert_eq!((e.line, e.field.as_str()), (Some(6), "hosts.c"));

        let e = with("[hosts]\nagents = [\"a\", \"b\", \"b\"]\n[hosts.a]\nconnect = [\"tcp/10.99.0.2:7447\"]\n[hosts.b]\nconnect = [\"tcp/10.99.0.1:7447\"]\n").unwrap_err();
        assert!(e.message.contains("listens"), "{e}");

        let e = with("[hosts]\nagents = [\"a\", \"b\", \"b\"]\n[hosts.a]\nlisten = [\"tls/10.99.0.1:7447\"]\n[hosts.b]\nconnect = [\"tcp/10.99.0.1:7447\"]\n").unwrap_err();
        assert!(e.message.contains("no `tls`"), "{e}");

        let e = with("[hosts]\nagents = [\"a\", \"b\", \"b\"]\n[hosts.a]\nlisten = [\"tcp/10.99.0.1:7447\"]\nlisen = []\n[hosts.b]\nconnect = [\"tcp/10.99.0.1:7447\"]\n").unwrap_err();
        assert!(e.to_string().contains("lisen"), "{e}");
    }
}

// ---- the tables every model shares ----------------------------------------------------

/// The tables every model's scenario file may use beside its own table (`[vehicle]` for
/// a model named `vehicle`), validated as for seed 001: `name`, `description`,
/// `period_ms` (T), `M`, `duration_s`, `seed`, `[offsets]`, `[network]`, `plant.clock`,
/// `[executor]`, `[report]`.
#[derive(Clone, Debug, PartialEq)]
pub struct SharedTables {
    pub name: String,
    pub description: String,
    pub period_ns: i64,
    /// The delay bound in samples: the newest packet is at most M T old.
    pub m: usize,
    pub duration_ns: i64,
    pub offsets: OffsetSpec,
    /// One link per edge given, `[network]` and its `[[network.edge]]` overrides.
    pub network: NetworkSpec,
    pub executor: ExecutorSpec,
    pub late: LateClasses,
    /// Which host runs which agent (`[hosts]`; default: all on one host).
    pub hosts: HostsSpec,
}

#[derive(Deserialize)]
struct RawShared {
    name: Option<Spanned<String>>,
    description: Option<String>,
    model: Option<Spanned<String>>,
    period_ms: Option<Spanned<f64>>,
    #[serde(rename = "M")]
    m: Option<Spanned<i64>>,
    duration_s: Option<Spanned<f64>>,
    seed: Option<u64>,
    #[serde(default)]
    offsets: RawOffsets,
    #[serde(default)]
    network: RawNetwork,
    #[serde(default)]
    plant: RawPlant,
    #[serde(default)]
    executor: RawExecutor,
    #[serde(default)]
    report: RawReport,
    hosts: Option<RawHosts>,
    /// The model's own table, and anything unknown.
    #[serde(flatten)]
    rest: std::collections::BTreeMap<String, toml::Value>,
}

/// The shared tables of model `model`'s scenario `text` (`file` names it in messages), for
/// `n` agents whose packets travel the edges `from -> to`; the model's own table
/// (`[<model>]`) is left to the model, any other key is refused. `duration_s` is
/// required (no lap of a reference to count in).
pub fn shared_tables(
    file: &str,
    text: &str,
    model: &str,
    (n, edges): (usize, &[(usize, usize)]),
) -> Result<SharedTables, ScenarioError> {
    let ctx = Ctx { file, text };
    let raw = raw_shared(&ctx, model)?;
    let (period_ms, m) = shared_timing_of(&ctx, &raw)?;
    let Some(duration) = raw.duration_s.as_ref() else {
        return Err(ctx.err(
            None,
            "duration_s",
            "is missing: give the run's length in seconds, in (0, 86400]".into(),
        ));
    };
    let duration_s = ctx.number(
        &Some(duration.clone()),
        "duration_s",
        0.0,
        |v| v > 0.0 && v <= MAX_DURATION_S,
        "the duration must be in (0, 86400] s",
    )?;
    let seed = raw.seed.unwrap_or(1);
    Ok(SharedTables {
        name: match raw.name {
            Some(n) => name(&ctx, Some(n))?,
            None => stem_name(file),
        },
        description: raw.description.clone().unwrap_or_default(),
        period_ns: (period_ms * 1e6).round() as i64,
        m,
        duration_ns: (duration_s * 1e9).round() as i64,
        offsets: offsets(&ctx, &raw.offsets, period_ms, n, seed)?,
        network: network_on(&ctx, &raw.network, (edges, m), period_ms, seed)?,
        executor: executor(&ctx, &raw.executor, &raw.plant, period_ms, n)?,
        late: late_classes(&ctx, &raw.report, period_ms)?,
        hosts: hosts(&ctx, raw.hosts, n)?,
    })
}

/// The shared tables as written, checked for keys of other models and seed 001's.
fn raw_shared(ctx: &Ctx<'_>, model: &str) -> Result<RawShared, ScenarioError> {
    let raw: RawShared = toml::from_str(ctx.text).map_err(|e| {
        let span = e.span().filter(|s| !(s.start == 0 && s.end == 0));
        ScenarioError {
            file: ctx.file.to_string(),
            line: span.as_ref().map(|s| ctx.line_of(s)),
            field: String::new(),
            message: format!(
                "{}; see docs/scenario-reference.md for the keys",
                e.message().trim()
            ),
        }
    })?;
    if let Some(key) = raw.rest.keys().find(|k| k.as_str() != model) {
        let known = "name, description, model, period_ms, M, duration_s, seed, [offsets], [network], [plant], [executor], [report], [hosts]";
        return Err(ctx.err(
            None,
            key,
            format!("is not a key of a \"{model}\" scenario: use {known} or [{model}]"),
        ));
    }
    if let Some(m) = raw.model.as_ref().filter(|m| m.get_ref() != model) {
        return Err(ctx.err(
            Some(&m.span()),
            "model",
            format!("= \"{}\" is not \"{model}\"", m.get_ref()),
        ));
    }
    if let Some(s) = &raw.plant.mismatch {
        return Err(ctx.err(
            Some(&s.span()),
            "plant.mismatch",
            "is a unicycle setting: leave it out".into(),
        ));
    }
    Ok(raw)
}

/// The shared timing of model `model`'s scenario `text`: T in ns and M, before the model
/// (which may need them) says how many agents it has.
pub fn shared_timing(file: &str, text: &str, model: &str) -> Result<(i64, usize), ScenarioError> {
    let ctx = Ctx { file, text };
    let raw = raw_shared(&ctx, model)?;
    let (period_ms, m) = shared_timing_of(&ctx, &raw)?;
    Ok(((period_ms * 1e6).round() as i64, m))
}

/// `period_ms` (required: the model has no default T) and `M`.
fn shared_timing_of(ctx: &Ctx<'_>, raw: &RawShared) -> Result<(f64, usize), ScenarioError> {
    if raw.period_ms.is_none() {
        return Err(ctx.err(
            None,
            "period_ms",
            "is missing: give the sample period T in ms, in [0.1, 10000]".into(),
        ));
    }
    period_and_m(ctx, &raw.period_ms, &raw.m)
}

impl SharedTables {
    /// The tables with `o` applied: `--duration` and `--seed` (of the network and of
    /// random offsets); the unicycle settings (`--mode`, `--horizon`) are refused.
    pub fn with_overrides(mut self, o: &Overrides) -> Result<SharedTables, String> {
        if o.mode.is_some() || o.horizon_rule.is_some() {
            return Err("--mode and --horizon are unicycle settings (delay compensation, horizons): leave them out".into());
        }
        if let Some(seed) = o.seed {
            self.network.seed = seed;
            self.offsets.seed = seed;
        }
        if let Some(d) = o.duration_s {
            check_duration_flag(d)?;
            self.duration_ns = (d * 1e9).round() as i64;
        }
        Ok(self)
    }
}

#[cfg(test)]
mod shared_tests {
    use super::*;

    const FILE: &str = "model = \"m\"\nname = \"m3\"\nperiod_ms = 10.0\nM = 3\nduration_s = 2.0\n\
        [offsets]\npolicy = \"spread\"\n[network]\nloss = 0.1\n\
        [executor]\nmax_restarts = 2\n[m]\nanything = 1\n";

    fn parse(text: &str) -> Result<SharedTables, ScenarioError> {
        shared_tables("m.toml", text, "m", (3, &[(0, 1), (1, 2)]))
    }

    #[test]
    fn the_shared_tables_are_read_beside_the_models_own() {
        let s = parse(FILE).unwrap();
        assert_eq!((s.name.as_str(), s.period_ns, s.m), ("m3", 10_000_000, 3));
        assert_eq!(s.duration_ns, 2_000_000_000);
        assert_eq!(s.offsets.policy, OffsetPolicy::Spread);
        assert_eq!(s.network.links.len(), 2);
        assert_eq!(s.network.links[1].2.loss, 0.1);
        assert_eq!(s.executor.max_restarts, 2);
        assert_eq!(shared_timing("m.toml", FILE, "m").unwrap(), (10_000_000, 3));
        let o = Overrides {
            duration_s: Some(1.0),
            seed: Some(9),
            ..Overrides::default()
        };
        let s = s.with_overrides(&o).unwrap();
        assert_eq!((s.duration_ns, s.network.seed), (1_000_000_000, 9));
        assert!(
            s.with_overrides(&Overrides {
                mode: Some(Mode::Active),
                ..Overrides::default()
            })
            .is_err()
        );
    }

    #[test]
    fn a_key_of_no_table_a_missing_period_or_a_seed_001_setting_is_refused_by_name() {
        let e = parse(&format!("{FILE}[other]\nx = 1\n")).unwrap_err();
        assert_eq!(e.field, "other", "{e}");
        assert!(e.to_string().contains("[m]"), "{e}");
        let e = parse(&FILE.replace("period_ms = 10.0\n", "")).unwrap_err();
        assert_eq!(e.field, "period_ms", "{e}");
        let e = parse(&FILE.replace("duration_s = 2.0\n", "")).unwrap_err();
        assert_eq!(e.field, "duration_s", "{e}");
        let e = parse(&FILE.replace("M = 3", "M = 0")).unwrap_err();
        assert_eq!((e.field.as_str(), e.line), ("M", Some(4)), "{e}");
        let e = parse(&FILE.replace("[m]", "[plant]\nmismatch = [1.0, 1.0]\n[m]")).unwrap_err();
        assert_eq!(e.field, "plant.mismatch", "{e}");
        let e = parse(&FILE.replace("model = \"m\"", "model = \"n\"")).unwrap_err();
        assert_eq!(e.field, "model", "{e}");
        let e = shared_tables("m.toml", FILE, "m", (3, &[(0, 1)]))
            .map(|_| ())
            .and_then(|()| parse(&FILE.replace("policy = \"spread\"", "ms = [1.0]")).map(|_| ()))
            .unwrap_err();
        assert_eq!(e.field, "offsets.ms", "{e}");
    }
}
