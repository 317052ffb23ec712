//! Any model's run on real processes as run files: what every model's run writes besides
//! its own part (seed 000: [`crate::consensus`]'s `trajectories.csv`, summary section and
//! plots).
//!
//! From the loop's [`Logged`] timing and the packet ages, the same for every model:
//! - `metrics.csv` ([`crate::run::METRICS_HEADER`]): per agent lateness, compute time,
//!   the executor's CPU per sample and the age of the packets of each neighbour;
//! - `events.csv` ([`crate::files::EVENTS_HEADER`]): late and too-late releases, deadline
//!   misses;
//! - `packets.csv` ([`crate::files::PACKETS_HEADER`]): every packet on every edge, its
//!   stamps and fate;
//! - `histograms.hlog`: the same histograms, one interval over the whole run;
//! - the run part of `summary.json` ([`RunSection`]), merged into the model's part by
//!   [`merge_summary`] (per agent by index), and the timing table of `report.html`
//!   ([`append_report`]).
//!
//! [`timing_shell`] gives a sample in the shape the timeline (`trace.json`) and the
//! launcher's annotations read, so they serve every model.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Duration;

use crate::hlog::{HlogWriter, WHOLE_RUN_COMMENT};
use agents::run_records::{AgeRecord, AgentInfo, AgentRecords, LoopPhases, SampleRecord};
use agents::runner::Logged;

use crate::ReportError;
use crate::counts::ValueCounts;
use crate::files::{self, EventRow, write_atomic};
use crate::hist::MetricStats;
use crate::meta::Machine;
use crate::model_output::TimingStats;
use crate::recorder::{LateClasses, Metric, Tracked, tag};
use crate::summary::CpuStat;

/// What a model's run is written from.
pub struct ModelRunInput<'a, R> {
    pub scenario: &'a str,
    pub model: &'a str,
    /// `ideal` or `wall`.
    pub plant_clock: &'a str,
    pub period_ns: i64,
    pub duration_ns: i64,
    pub late_classes: LateClasses,
    /// The delay bound M T, ns: ages above it are counted.
    pub bound_ns: i64,
    /// The seed of the network's delay and loss.
    pub seed: u64,
    /// Per agent, in agent order (ids from 0).
    pub agents: &'a [AgentInfo],
    pub records: &'a [AgentRecords<Logged<R>>],
    pub machine: Machine,
}

/// One agent's part of a run, the same for every model.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AgentRun {
    /// From 0.
    pub id: u32,
    pub offset_ns: i64,
    pub core: Option<u32>,
    pub pid: Option<u32>,
    pub priority: Option<u32>,
    pub samples: u64,
    pub deadline_misses: u64,
    pub late: u64,
    pub too_late: u64,
    /// Packet ages above M T.
    pub ages_over_bound: u64,
    /// What happened to the packets this agent was sent (absent from earlier files).
    #[serde(default)]
    pub counters: PacketCounters,
    /// Thread CPU time per sample of the executor's own work (outside the model's step).
    pub cpu_per_sample: RunCpu,
    /// Percentiles per metric, by metric name (`lateness`, `age_from_1`, ...).
    pub metrics: BTreeMap<String, MetricStats>,
}

/// The packets sent to one agent, by fate ([`agents::run_records::PacketFate`]), as
/// seed 001's `counters` name them.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PacketCounters {
    pub packets_delivered: u64,
    /// Lost to the injected loss.
    pub drops: u64,
    /// Refused by the receiver's check of the body.
    pub rejections: u64,
}

impl PacketCounters {
    fn count(&mut self, fate: agents::run_records::PacketFate) {
        use agents::run_records::PacketFate;
        match fate {
            PacketFate::Delivered => self.packets_delivered += 1,
            PacketFate::Dropped => self.drops += 1,
            PacketFate::Rejected => self.rejections += 1,
        }
    }
}

/// CPU per sample of one agent, µs.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunCpu {
    /// The model's own step, as it times itself (0 where it times nothing).
    pub total: CpuStat,
    pub executor: CpuStat,
}

/// Counts over all agents.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunTotals {
    pub samples: u64,
    pub deadline_misses: u64,
    pub late: u64,
    pub too_late: u64,
    pub ages_over_bound: u64,
    /// Packets lost to the injected loss, and refused by their receiver (absent from
    /// earlier files).
    #[serde(default)]
    pub drops: u64,
    #[serde(default)]
    pub rejections: u64,
    pub events: u64,
}

/// The run part of `summary.json`, the same for every model.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunSection {
    /// [`crate::schema::MODEL_RUN`].
    pub run_schema_version: u32,
    pub phalanx_version: String,
    pub plant_clock: String,
    #[serde(rename = "T_s")]
    pub period_s: f64,
    pub run_duration_s: f64,
    /// The delay bound in samples: M T is the age beyond which a packet counts as late
    /// (absent from earlier files).
    #[serde(rename = "M", default)]
    pub m: i64,
    /// The seed of the network's delay and loss (absent from earlier files).
    #[serde(default)]
    pub seed: u64,
    /// The run's length, s, as seed 001's summary names it (`run_duration_s` too).
    #[serde(default)]
    pub duration_s: f64,
    pub late_classes: LateClasses,
    pub totals: RunTotals,
    pub agents: Vec<AgentRun>,
    pub machine: Machine,
    /// The files of the run, relative to its directory (the model's and these).
    pub files: Vec<String>,
}

/// A sample of any model in the shape of a seed-001 record: the loop's timing, the
/// model's safe stop, and nothing of seed 001's state (NaN) or counts (0), for the
/// timeline and the launcher's fault counts.
pub fn timing_shell<R>(l: &Logged<R>, safe_stop: bool) -> SampleRecord {
    let t = &l.timing;
    SampleRecord {
        agent: l.agent,
        k: l.k,
        t_ns: l.t_ns,
        state: [f64::NAN; 3],
        input: [f64::NAN; 2],
        error: [f64::NAN; 2],
        law_evals: 0,
        zoh_steps: 0,
        w_clips: 0,
        cpu_law_ns: 0,
        cpu_prediction_ns: 0,
        cpu_observer_ns: 0,
        cpu_executor_ns: t.cpu_executor_ns,
        horizon_miss: false,
        gamma_norm: f64::NAN,
        prediction_error_m: f64::NAN,
        lateness_ns: t.lateness_ns,
        compute_wall_ns: t.compute_wall_ns,
        deadline_miss: t.deadline_miss,
        coasted: false,
        safe_stop,
        phases: LoopPhases { ..t.phases },
    }
}

/// What the run part of a model's files is written from besides the records: a
/// [`ModelRunInput`] without them (a stream, [`crate::model_stream`], has none held).
#[derive(Clone, Debug)]
pub struct RunHead<'a> {
    pub scenario: &'a str,
    pub model: &'a str,
    /// `ideal`, `wall` or `virtual`.
    pub plant_clock: &'a str,
    pub period_ns: i64,
    pub duration_ns: i64,
    pub late_classes: LateClasses,
    /// The delay bound M T, ns: ages above it are counted.
    pub bound_ns: i64,
    /// The seed of the network's delay and loss.
    pub seed: u64,
    /// Per agent, in agent order (ids from 0).
    pub agents: &'a [AgentInfo],
    pub machine: Machine,
}

impl<'a, R> ModelRunInput<'a, R> {
    /// Everything but the records.
    pub fn head(&self) -> RunHead<'a> {
        RunHead {
            scenario: self.scenario,
            model: self.model,
            plant_clock: self.plant_clock,
            period_ns: self.period_ns,
            duration_ns: self.duration_ns,
            late_classes: self.late_classes,
            bound_ns: self.bound_ns,
            seed: self.seed,
            agents: self.agents,
            machine: self.machine.clone(),
        }
    }
}

/// One agent's histograms, gathered one record at a time: the loop's timing, the ages
/// per neighbour, and the executor's CPU per sample (counted by value in bounded memory,
/// [`ValueCounts`]: exact in virtual time, where it is 0).
pub(crate) struct AgentStats {
    timing: TimingStats,
    ages: BTreeMap<u32, Tracked>,
    ages_over_bound: u64,
    bound_ns: i64,
    packets: PacketCounters,
    model_cpu_ns: ValueCounts,
    executor_cpu_ns: ValueCounts,
}

impl AgentStats {
    pub(crate) fn new(id: u32, head: &RunHead<'_>) -> Self {
        AgentStats {
            timing: TimingStats::new(id, head.late_classes),
            ages: BTreeMap::new(),
            ages_over_bound: 0,
            bound_ns: head.bound_ns,
            packets: PacketCounters::default(),
            model_cpu_ns: ValueCounts::default(),
            executor_cpu_ns: ValueCounts::default(),
        }
    }

    /// The stats of every agent of `head`, ids from its agents (or the index).
    pub(crate) fn of_agents(head: &RunHead<'_>, n: usize) -> Vec<AgentStats> {
        (0..n)
            .map(|i| AgentStats::new(head.agents.get(i).map_or(i as u32, |a| a.id), head))
            .collect()
    }

    pub(crate) fn sample<R>(&mut self, s: &Logged<R>) {
        self.timing.push(s);
        self.model_cpu_ns.add(s.timing.cpu_model_ns);
        self.executor_cpu_ns.add(s.timing.cpu_executor_ns);
    }

    /// A packet sent to this agent, whatever its fate.
    pub(crate) fn packet(&mut self, p: &agents::run_records::PacketRecord) {
        self.packets.count(p.fate);
    }

    pub(crate) fn age(&mut self, a: &AgeRecord) {
        self.ages
            .entry(a.from)
            .or_insert_with(Tracked::new)
            .record(a.age_ns);
        self.ages_over_bound += u64::from(a.age_ns > self.bound_ns);
    }

    /// The agent's id.
    fn agent(&self) -> u32 {
        self.timing.agent()
    }

    /// The timing events since the last take, in sample order.
    pub(crate) fn take_events(&mut self) -> Vec<EventRow> {
        self.timing.take_events()
    }

    /// Every histogram with its metric, per-agent metrics first.
    fn tracked(&self) -> Vec<(Metric, &Tracked)> {
        let ages = self.ages.iter().map(|(&from, t)| (Metric::Age { from }, t));
        self.timing.tracked().chain(ages).collect()
    }
}

/// Mean, median and p99 of ns values counted by value, in µs (none: all None); the
/// median and p99 are the values at ranks n / 2 and n 99 / 100 of the sorted values.
fn cpu_stat(counts: &ValueCounts) -> CpuStat {
    let n = counts.count();
    if n == 0 {
        return CpuStat::default();
    }
    let at_rank = |rank: u64| counts.at_rank(rank).map(|v| v as f64 / 1e3);
    CpuStat {
        mean_us: counts.mean().map(|m| m / 1e3),
        p50_us: at_rank(n / 2),
        p99_us: at_rank((n * 99 / 100).min(n - 1)),
    }
}

fn agent_run(info: &AgentInfo, s: &AgentStats) -> AgentRun {
    let metrics: BTreeMap<String, MetricStats> = s
        .tracked()
        .into_iter()
        .map(|(m, t)| (m.name(), MetricStats::from_tracked(m, t)))
        .collect();
    let late = metrics.get("lateness");
    AgentRun {
        id: info.id,
        offset_ns: info.offset_ns,
        core: info.core,
        pid: info.pid,
        priority: info.priority,
        samples: s.timing.samples(),
        deadline_misses: s.timing.deadline_misses(),
        late: late.and_then(|m| m.late).unwrap_or(0),
        too_late: late.and_then(|m| m.too_late).unwrap_or(0),
        ages_over_bound: s.ages_over_bound,
        counters: s.packets,
        cpu_per_sample: RunCpu {
            total: cpu_stat(&s.model_cpu_ns),
            executor: cpu_stat(&s.executor_cpu_ns),
        },
        metrics,
    }
}

/// `histograms.hlog`: every histogram of every agent as one interval over the run.
fn hlog(stats: &[AgentStats], duration_ns: i64) -> Result<Vec<u8>, ReportError> {
    let mut log = HlogWriter::begin(Vec::new(), WHOLE_RUN_COMMENT)?;
    let length = Duration::from_nanos(duration_ns.max(1) as u64);
    for s in stats {
        for (metric, t) in s.tracked() {
            let name = tag(s.timing.agent(), metric);
            log.recorded(&name, Duration::ZERO, length, &t.hist)
                .map_err(|e| ReportError::Histogram {
                    tag: name.clone(),
                    message: e.to_string(),
                })?;
        }
    }
    Ok(log.into_inner())
}

/// The `.hgrm` file (`hgrm/a<i>.<metric>.hgrm`, name and text) of every histogram of
/// `stats` that holds a value, as seed 001's run writes them.
fn hgrm_files(stats: &[AgentStats]) -> Vec<(String, String)> {
    stats
        .iter()
        .flat_map(|s| s.tracked().into_iter().map(move |(m, t)| (s.agent(), m, t)))
        .filter(|(_, _, t)| !t.hist.is_empty())
        .map(|(a, m, t)| {
            let name = format!("{}/{}.hgrm", files::HGRM_DIR, crate::recorder::tag(a, m));
            (name, crate::hist::hgrm(&t.hist))
        })
        .collect()
}

/// Writes `metrics.csv`, `events.csv` and `histograms.hlog` into `dir` and returns the
/// run part of `summary.json`; `model_files` are the files the model wrote itself.
pub fn write_run_files<R>(
    dir: &Path,
    input: &ModelRunInput<'_, R>,
    model_files: &[&str],
) -> Result<RunSection, ReportError> {
    let head = input.head();
    let mut stats = AgentStats::of_agents(&head, input.records.len());
    for (s, r) in stats.iter_mut().zip(input.records) {
        r.samples.iter().for_each(|l| s.sample(l));
        r.ages.iter().for_each(|a| s.age(a));
        r.packets.iter().for_each(|p| s.packet(p));
    }
    let mut events: Vec<EventRow> = stats.iter_mut().flat_map(|s| s.take_events()).collect();
    events.sort_by(|a, b| a.t_s.total_cmp(&b.t_s).then(a.agent.cmp(&b.agent)));
    let put = |name: &str, bytes: &[u8]| write_atomic(&dir.join(name), bytes);
    put(files::EVENTS_CSV, files::events_csv(&events).as_bytes())?;
    let mut packets = Vec::new();
    files::write_packets(&mut packets, &crate::run::packet_rows(input.records)).map_err(
        |source| ReportError::Write {
            path: dir.join(files::PACKETS_CSV),
            source,
        },
    )?;
    put(files::PACKETS_CSV, &packets)?;
    finish_run_files(dir, &head, &stats, events.len() as u64, model_files)
}

/// Writes `metrics.csv` and `histograms.hlog` from every agent's stats and returns the
/// run part of `summary.json` (`events`: the rows of `events.csv`).
pub(crate) fn finish_run_files(
    dir: &Path,
    head: &RunHead<'_>,
    stats: &[AgentStats],
    events: u64,
    model_files: &[&str],
) -> Result<RunSection, ReportError> {
    let agents: Vec<AgentRun> = head
        .agents
        .iter()
        .zip(stats)
        .map(|(info, s)| agent_run(info, s))
        .collect();
    let mut metrics = String::from(crate::run::METRICS_HEADER);
    metrics.push('\n');
    for (a, s) in agents.iter().zip(stats) {
        for (m, _) in s.tracked() {
            if let Some(stats) = a.metrics.get(&m.name()) {
                metrics.push_str(&crate::run::metrics_row(a.id, &m.name(), stats));
            }
        }
    }
    let put = |name: &str, bytes: &[u8]| write_atomic(&dir.join(name), bytes);
    put(files::METRICS_CSV, metrics.as_bytes())?;
    put(files::HLOG, &hlog(stats, head.duration_ns)?)?;
    let hgrm = hgrm_files(stats);
    if !hgrm.is_empty() {
        let hgrm_dir = dir.join(files::HGRM_DIR);
        std::fs::create_dir_all(&hgrm_dir).map_err(|source| ReportError::Write {
            path: hgrm_dir,
            source,
        })?;
    }
    for (name, text) in &hgrm {
        put(name, text.as_bytes())?;
    }
    let totals = RunTotals {
        samples: agents.iter().map(|a| a.samples).sum(),
        deadline_misses: agents.iter().map(|a| a.deadline_misses).sum(),
        late: agents.iter().map(|a| a.late).sum(),
        too_late: agents.iter().map(|a| a.too_late).sum(),
        ages_over_bound: agents.iter().map(|a| a.ages_over_bound).sum(),
        drops: agents.iter().map(|a| a.counters.drops).sum(),
        rejections: agents.iter().map(|a| a.counters.rejections).sum(),
        events,
    };
    let files = model_files
        .iter()
        .copied()
        .chain([
            files::METRICS_CSV,
            files::EVENTS_CSV,
            files::PACKETS_CSV,
            files::HLOG,
        ])
        .map(String::from)
        .chain(hgrm.into_iter().map(|(name, _)| name))
        .collect();
    Ok(RunSection {
        run_schema_version: crate::schema::MODEL_RUN,
        phalanx_version: env!("CARGO_PKG_VERSION").to_string(),
        plant_clock: head.plant_clock.to_string(),
        period_s: head.period_ns as f64 * 1e-9,
        run_duration_s: head.duration_ns as f64 * 1e-9,
        m: head.bound_ns / head.period_ns.max(1),
        seed: head.seed,
        duration_s: head.duration_ns as f64 * 1e-9,
        late_classes: head.late_classes,
        totals,
        agents,
        machine: head.machine.clone(),
        files,
    })
}

/// The model's part of `summary.json` with the run's part merged in: the run's fields at
/// the top level (where the model has none of that name), and each agent's run fields
/// into the model's entry of the same index (the model's agents list, or a new one).
pub fn merge_summary(model: serde_json::Value, run: &RunSection) -> serde_json::Value {
    let mut out = match model {
        serde_json::Value::Object(m) => m,
        _ => serde_json::Map::new(),
    };
    let Ok(serde_json::Value::Object(run)) = serde_json::to_value(run) else {
        return serde_json::Value::Object(out);
    };
    for (key, value) in run {
        if key == "agents" {
            let runs = value.as_array().cloned().unwrap_or_default();
            let entries = out
                .entry("agents")
                .or_insert_with(|| serde_json::Value::Array(Vec::new()));
            merge_agents(entries, runs);
        } else {
            out.entry(key).or_insert(value);
        }
    }
    serde_json::Value::Object(out)
}

fn merge_agents(entries: &mut serde_json::Value, runs: Vec<serde_json::Value>) {
    let Some(list) = entries.as_array_mut() else {
        return;
    };
    for (i, run) in runs.into_iter().enumerate() {
        if i >= list.len() {
            list.push(serde_json::Value::Object(serde_json::Map::new()));
        }
        if let (Some(entry), serde_json::Value::Object(fields)) = (list[i].as_object_mut(), run) {
            for (k, v) in fields {
                entry.insert(k, v);
            }
        }
    }
}

/// The run's part of a `summary.json` written by [`merge_summary`] (None: not a model
/// run on processes).
pub fn run_section_of(summary: &serde_json::Value) -> Option<RunSection> {
    summary.get("run_schema_version")?;
    let mut v = summary.clone();
    if let Some(agents) = v.get_mut("agents").and_then(|a| a.as_array_mut()) {
        for a in agents.iter_mut() {
            // The model's own fields stay beside the run's; the run's are read back.
            if let Some(o) = a.as_object_mut() {
                o.retain(|k, _| RUN_AGENT_FIELDS.contains(&k.as_str()));
            }
        }
    }
    serde_json::from_value(v).ok()
}

const RUN_AGENT_FIELDS: [&str; 13] = [
    "id",
    "offset_ns",
    "core",
    "pid",
    "priority",
    "samples",
    "deadline_misses",
    "late",
    "too_late",
    "ages_over_bound",
    "counters",
    "cpu_per_sample",
    "metrics",
];

/// `page` with the run's timing table inserted before its end: per agent its process,
/// core, offset, samples, deadline misses, lateness, compute time, the executor's CPU
/// per sample and the oldest packet it used.
pub fn append_report(page: &str, run: &RunSection) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "<h2>On real processes</h2>\n<p>Plant clock {}, T = {} ms; {} samples, {} deadline misses, \
         {} late and {} too-late releases, {} packet ages above M T.</p>",
        run.plant_clock,
        run.period_s * 1e3,
        run.totals.samples,
        run.totals.deadline_misses,
        run.totals.late,
        run.totals.too_late,
        run.totals.ages_over_bound
    );
    t.push_str(
        "<table><tr><th>agent</th><th>pid</th><th>core</th><th>offset ms</th><th>samples</th>\
         <th>deadline misses</th><th>lateness p99 us</th><th>compute p99 us</th>\
         <th>executor CPU p50 us</th><th>packet age max ms</th></tr>\n",
    );
    let opt =
        |v: Option<f64>, scale: f64| v.map_or_else(|| "-".into(), |x| format!("{:.1}", x * scale));
    for a in &run.agents {
        let metric = |name: &str| a.metrics.get(name).and_then(|m| m.p99_us);
        let age_max = a
            .metrics
            .iter()
            .filter(|(n, _)| n.starts_with("age_from_"))
            .filter_map(|(_, m)| m.max_us)
            .fold(None, |acc: Option<f64>, x| {
                Some(acc.map_or(x, |a| a.max(x)))
            });
        let _ = writeln!(
            t,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.3}</td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{}</td><td>{}</td></tr>",
            a.id,
            a.pid.map_or_else(|| "-".into(), |p| p.to_string()),
            a.core.map_or_else(|| "-".into(), |c| c.to_string()),
            a.offset_ns as f64 / 1e6,
            a.samples,
            a.deadline_misses,
            opt(metric("lateness"), 1.0),
            opt(metric("compute_wall"), 1.0),
            opt(a.cpu_per_sample.executor.p50_us, 1.0),
            opt(age_max, 1e-3)
        );
    }
    t.push_str("</table>\n");
    match page.rfind("</body>") {
        Some(at) => format!("{}{t}{}", &page[..at], &page[at..]),
        None => format!("{page}{t}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_run_part_merges_into_the_model_part_by_agent_index() {
        let model = serde_json::json!({
            "model": "m",
            "schema_version": 1,
            "agents": [{"agent": 1, "position": 0.5}, {"agent": 2, "position": 1.5}],
        });
        let run = RunSection {
            run_schema_version: crate::schema::MODEL_RUN,
            phalanx_version: "0".into(),
            plant_clock: "wall".into(),
            period_s: 0.01,
            run_duration_s: 1.0,
            m: 5,
            seed: 1,
            duration_s: 1.0,
            late_classes: LateClasses::for_period(10_000_000),
            totals: RunTotals::default(),
            agents: (0..2)
                .map(|id| AgentRun {
                    id,
                    offset_ns: i64::from(id) * 5_000_000,
                    core: Some(id),
                    pid: Some(100 + id),
                    priority: None,
                    samples: 100,
                    deadline_misses: u64::from(id),
                    late: 0,
                    too_late: 0,
                    ages_over_bound: 0,
                    counters: PacketCounters::default(),
                    cpu_per_sample: RunCpu::default(),
                    metrics: BTreeMap::new(),
                })
                .collect(),
            machine: Machine::detect(vec![], None),
            files: vec!["summary.json".into()],
        };
        let merged = merge_summary(model, &run);
        assert_eq!(merged["schema_version"], 1);
        assert_eq!(merged["model"], "m");
        assert_eq!(merged["agents"][1]["agent"], 2);
        assert_eq!(merged["agents"][1]["position"], 1.5);
        assert_eq!(merged["agents"][1]["id"], 1);
        assert_eq!(merged["agents"][1]["pid"], 101);
        assert_eq!(merged["agents"][1]["deadline_misses"], 1);
        assert_eq!(merged["plant_clock"], "wall");
        assert_eq!(run_section_of(&merged), Some(run.clone()));
        let page = append_report("<html><body><p>x</p></body></html>", &run);
        assert!(page.contains("<h2>On real processes</h2>"));
        assert!(page.ends_with("</table>\n</body></html>"), "{page}");
    }
}
