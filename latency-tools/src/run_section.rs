//! The run part of any model's `summary.json` and `report.html`: the files every model
//! has (`metrics.csv`, `events.csv`, `packets.csv`, `histograms.hlog`, `hgrm/`) are
//! written by the one stream of a run's records ([`crate::stream`], with
//! [`crate::WriteOptions::timing_only`]); its summary's part that is the same for every
//! model is a [`RunSection`] ([`RunSection::of`]), whose agents the caller's summary
//! extends with the model's and the launcher's fields, and its timing table goes into the
//! model's page ([`append_report`]).
//!
//! [`timing_shell`] gives a sample in the shape the timeline (`trace.json`) and the
//! launcher's annotations read, so they serve every model.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use agents::run_records::{LoopPhases, SampleRecord};
use agents::runner::Logged;

use crate::breakdown::LoopBreakdown;
use crate::hist::MetricStats;
use crate::meta::Machine;
use crate::recorder::{Counters, LateClasses};
use crate::summary::{CpuStat, RunSummary};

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
    /// What happened to its samples and to the packets it was sent (absent from earlier
    /// files, which had only the packet counts).
    #[serde(default)]
    pub counters: Counters,
    /// Time per sample of the model's step and of the executor's own work, awake time on
    /// the monotonic clock (checked in `cpu_check`).
    pub cpu_per_sample: RunCpu,
    /// The executor's own CPU per sample by phase of the loop, ns (see
    /// [`crate::breakdown`]); null in virtual time and in earlier files.
    #[serde(default)]
    pub executor_cpu_breakdown_ns: Option<LoopBreakdown>,
    /// The per-sample figures checked against the thread CPU clock
    /// ([`crate::cpu_check`]); absent in virtual time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_check: Option<crate::cpu_check::CpuCheck>,
    /// Percentiles per metric, by metric name (`lateness`, `age_from_1`, ...).
    pub metrics: BTreeMap<String, MetricStats>,
}

/// CPU per sample of one agent, µs.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunCpu {
    /// The phases of the model's control code, where it reports them
    /// ([`crate::RunMeta::cpu_phases`]): the control law, active prediction, observer
    /// reconstruction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub law: Option<CpuStat>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prediction: Option<CpuStat>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observer: Option<CpuStat>,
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

/// The run part of `summary.json`, the same for every model; `A`, an agent's entry:
/// [`AgentRun`], or the caller's that holds it beside what the model and the launcher add.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunSection<A = AgentRun> {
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
    /// The length of each interval of `histograms.hlog`, s (absent from earlier files).
    #[serde(default)]
    pub hlog_interval_s: f64,
    pub totals: RunTotals,
    pub agents: Vec<A>,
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

impl RunSection {
    /// The part of a run's summary that is the same for every model (the rest of
    /// `summary`, seed 001's, the model's own part says where it has it); `phases`: the
    /// model reports the phases of its control code ([`crate::RunMeta::cpu_phases`]).
    pub fn of(summary: &RunSummary, phases: bool) -> RunSection {
        let phase = |s: &CpuStat| phases.then(|| s.clone());
        let agents = summary
            .agents
            .iter()
            .map(|a| AgentRun {
                id: a.id,
                offset_ns: a.offset_ns,
                core: a.core,
                pid: a.pid,
                priority: a.priority,
                samples: a.samples,
                deadline_misses: a.deadline_misses,
                late: a.late,
                too_late: a.too_late,
                ages_over_bound: a.counters.ages_over_bound,
                counters: a.counters,
                cpu_per_sample: RunCpu {
                    law: phase(&a.cpu_per_sample.law),
                    prediction: phase(&a.cpu_per_sample.prediction),
                    observer: phase(&a.cpu_per_sample.observer),
                    total: a.cpu_per_sample.total.clone(),
                    executor: a.cpu_per_sample.executor.clone(),
                },
                executor_cpu_breakdown_ns: a.executor_cpu_breakdown_ns,
                cpu_check: a.cpu_check.clone(),
                metrics: a.metrics.clone(),
            })
            .collect();
        let t = &summary.totals;
        RunSection {
            run_schema_version: crate::schema::MODEL_RUN,
            phalanx_version: summary.phalanx_version.clone(),
            plant_clock: summary.plant_clock.clone(),
            period_s: summary.period_s,
            run_duration_s: summary.duration_s,
            m: i64::from(summary.m),
            seed: summary.seed,
            duration_s: summary.duration_s,
            late_classes: summary.late_classes,
            hlog_interval_s: summary.hlog_interval_s,
            totals: RunTotals {
                samples: t.samples,
                deadline_misses: t.deadline_misses,
                late: t.late,
                too_late: t.too_late,
                ages_over_bound: t.ages_over_bound,
                drops: t.drops,
                rejections: t.rejections,
                events: t.events,
            },
            agents,
            machine: summary.machine.clone(),
            files: summary.files.clone(),
        }
    }
}

impl<A> RunSection<A> {
    /// The same section with each agent's entry made by `entry`.
    pub fn with_agents<B>(self, entry: impl FnMut(A) -> B) -> RunSection<B> {
        RunSection {
            run_schema_version: self.run_schema_version,
            phalanx_version: self.phalanx_version,
            plant_clock: self.plant_clock,
            period_s: self.period_s,
            run_duration_s: self.run_duration_s,
            m: self.m,
            seed: self.seed,
            duration_s: self.duration_s,
            late_classes: self.late_classes,
            hlog_interval_s: self.hlog_interval_s,
            totals: self.totals,
            agents: self.agents.into_iter().map(entry).collect(),
            machine: self.machine,
            files: self.files,
        }
    }
}

/// The plots every model's run has ([`crate::report::timing_figures`]) drawn again from
/// the files of the run in `dir` (scenario `scenario`, run part `run`): `packets.csv` and
/// `histograms.hlog`; the same figures as the run's page holds.
pub fn timing_figures_of(
    dir: &std::path::Path,
    scenario: &str,
    run: &RunSection,
) -> Result<String, crate::ReportError> {
    let packets = crate::files::read_packets(&dir.join(crate::files::PACKETS_CSV))?;
    let hlog_path = dir.join(crate::files::HLOG);
    let hlog = std::fs::read(&hlog_path).map_err(|source| crate::ReportError::Read {
        path: hlog_path.clone(),
        source,
    })?;
    let histograms = crate::HistogramSet::from_hlog(&hlog)?;
    let series = crate::report::PlotSeries::from_rows(&[], &packets);
    crate::report::timing_figures(&crate::report::Plotted {
        summary: &plotted_summary(scenario, run),
        reference: &[],
        series: &series,
        histograms: &histograms,
    })
}

/// A run part as the summary the timing plots read (seed 001's fields left at zero).
fn plotted_summary(scenario: &str, run: &RunSection) -> RunSummary {
    let stat = |s: &Option<CpuStat>| s.clone().unwrap_or_default();
    let agents = (run.agents.iter())
        .map(|a| crate::summary::AgentSummary {
            id: a.id,
            depth: 0,
            horizon: 0,
            offset_ns: a.offset_ns,
            core: a.core,
            pid: a.pid,
            priority: a.priority,
            samples: a.samples,
            steady_error_max_m: None,
            steady_error_rms_m: None,
            prediction_error_max_m: None,
            settled_s: None,
            horizon_misses: a.counters.horizon_misses,
            law_evals_per_sample_mean: 0.0,
            law_evals_per_sample_max: 0,
            zoh_steps_per_sample_mean: 0.0,
            zoh_steps_per_sample_max: 0,
            w_clips: 0,
            gamma_norm_max: 0.0,
            condition_26_measured: None,
            deadline_misses: a.deadline_misses,
            late: a.late,
            too_late: a.too_late,
            counters: a.counters,
            cpu_per_sample: crate::summary::CpuPerSample {
                law: stat(&a.cpu_per_sample.law),
                prediction: stat(&a.cpu_per_sample.prediction),
                observer: stat(&a.cpu_per_sample.observer),
                total: a.cpu_per_sample.total.clone(),
                executor: a.cpu_per_sample.executor.clone(),
            },
            executor_cpu_breakdown_ns: a.executor_cpu_breakdown_ns,
            cpu_check: a.cpu_check.clone(),
            steady_cost: None,
            metrics: a.metrics.clone(),
        })
        .collect();
    RunSummary {
        schema_version: crate::schema::RUN_SUMMARY,
        phalanx_version: run.phalanx_version.clone(),
        scenario: scenario.to_string(),
        scenario_file: None,
        model: String::new(),
        mode: agents::packet::Mode::Active,
        horizon_rule: String::new(),
        plant_clock: run.plant_clock.clone(),
        period_s: run.period_s,
        m: run.m.max(0) as u32,
        seed: run.seed,
        duration_s: run.duration_s,
        steady_after_s: 0.0,
        late_classes: run.late_classes,
        hlog_interval_s: run.hlog_interval_s,
        condition_26: crate::summary::Condition26 {
            a_priori: 0.0,
            a_priori_ok: true,
            measured_max: None,
            measured_ok: None,
            gamma_norm_max: 0.0,
        },
        heading_limit: crate::summary::HeadingLimit {
            v_star_mps: 0.0,
            v_peak_mps: 0.0,
            ok: true,
        },
        consensus: None,
        totals: crate::summary::Totals {
            samples: run.totals.samples,
            deadline_misses: run.totals.deadline_misses,
            horizon_misses: 0,
            late: run.totals.late,
            too_late: run.totals.too_late,
            drops: run.totals.drops,
            rejections: run.totals.rejections,
            ages_over_bound: run.totals.ages_over_bound,
            events: run.totals.events,
        },
        agents,
        machine: run.machine.clone(),
        files: run.files.clone(),
        timing_figures: None,
    }
}

/// The run's part of a `summary.json` as a run or simulation wrote it, the model's own
/// fields beside it left out (None: no run part, a file of an earlier Phalanx).
pub fn run_section_of(summary: &serde_json::Value) -> Option<RunSection> {
    summary.get("run_schema_version")?;
    serde_json::from_value(summary.clone()).ok()
}

/// The first cells of a run's table of agents, on the terminal and in the report: the
/// agent, its process id and core (`-` in virtual time), its sample offset in ms.
pub fn process_cells(id: u32, pid: Option<u32>, core: Option<u32>, offset_ns: i64) -> [String; 4] {
    let dash = |v: Option<u32>| v.map_or_else(|| "-".into(), |v| v.to_string());
    [
        id.to_string(),
        dash(pid),
        dash(core),
        format!("{:.3}", offset_ns as f64 / 1e6),
    ]
}

/// `page` with the run's timing table inserted before its end: per agent its process,
/// core, offset, samples, deadline misses, lateness, compute time, the executor's CPU
/// per sample and the oldest packet it used.
pub fn append_report(page: &str, run: &RunSection, figures: &str) -> String {
    let mut t = String::from(figures);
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
        let [id, pid, core, offset] = process_cells(a.id, a.pid, a.core, a.offset_ns);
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
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td>{}</td><td>{}</td></tr>",
            id,
            pid,
            core,
            offset,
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

    /// A run part of two agents, as [`RunSection::of`] gives it.
    fn two_agents() -> RunSection {
        RunSection {
            run_schema_version: crate::schema::MODEL_RUN,
            phalanx_version: "0".into(),
            plant_clock: "wall".into(),
            period_s: 0.01,
            run_duration_s: 1.0,
            m: 5,
            seed: 1,
            duration_s: 1.0,
            late_classes: LateClasses::for_period(10_000_000),
            hlog_interval_s: 1.0,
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
                    counters: Counters::default(),
                    cpu_per_sample: RunCpu::default(),
                    executor_cpu_breakdown_ns: None,
                    cpu_check: None,
                    metrics: BTreeMap::new(),
                })
                .collect(),
            machine: Machine::detect(vec![], None),
            files: vec!["summary.json".into()],
        }
    }

    #[test]
    fn the_run_part_reads_back_from_beside_the_models_fields() {
        let run = two_agents();
        let mut summary = serde_json::to_value(&run).unwrap();
        summary["max_consensus_error"] = 0.25.into();
        summary["agents"][1]["position"] = 1.5.into();
        assert_eq!(run_section_of(&summary), Some(run.clone()));
        assert_eq!(run_section_of(&serde_json::json!({"model": "m"})), None);
        let entries = run.clone().with_agents(|a| a.pid);
        assert_eq!(entries.agents, [Some(100), Some(101)]);
        assert_eq!(entries.plant_clock, run.plant_clock);
        let page = append_report(
            "<html><body><p>x</p></body></html>",
            &run,
            "<figure></figure>\n",
        );
        assert!(page.contains("<figure></figure>\n<h2>On real processes</h2>"));
        assert!(page.ends_with("</table>\n</body></html>"), "{page}");
    }
}
