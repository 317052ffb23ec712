//! `report.html`: one self-contained page (inline SVG and CSS, no network) with the plots
//! and tables of a run.
//!
//! The page marks itself when it has loaded: a small inline script checks that every plot
//! in [`PLOTS`] holds an `<svg>` and sets `data-plots-ready="yes"` on `<body>` (or
//! `missing:<ids>`), and counts script errors in `data-errors`. Tests read these from the
//! DOM that headless Chromium dumps.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::ReportError;
use crate::files::{PacketRow, TrajectoryRow};
use crate::hist::{HistogramSet, MetricStats};
use crate::plot::{self, BarGroup, Chart, Series, Style, Thinned};
use crate::recorder::Metric;
use crate::schedule_plot::{self, ScheduleDiagram};
use crate::summary::RunSummary;

/// Every plot of the report, by element id suffix (`plot-<id>`), with its caption.
pub const PLOTS: [(&str, &str); 7] = [
    (
        "schedule",
        "The schedule as run: one period per core, each agent's release at its offset, its release lateness (p99) and execution (wake-up to publish, p50 and p99), and its packets to its children",
    ),
    (
        "trajectories",
        "Trajectories of all agents and the reference (paper Figs 6 and 10)",
    ),
    (
        "tracking_error",
        "Tracking error |e_i| = |y_i - r - rho_0i| over time (Figs 7 and 11)",
    ),
    (
        "consensus_error",
        "Consensus error |e_i - e_0| of the followers over time (Figs 8 and 12)",
    ),
    (
        "packet_delay",
        "Packet delay, publication to visibility, per edge (Figs 9 and 13)",
    ),
    (
        "lateness_percentiles",
        "Release lateness percentiles per agent",
    ),
    (
        "cpu_by_kind",
        "Thread CPU per sample by kind of work (mean)",
    ),
];

/// What the report is drawn from: exactly what the run directory's files hold.
pub struct ReportInput<'a> {
    pub summary: &'a RunSummary,
    pub reference: &'a [(f64, f64, f64)],
    pub trajectories: &'a [TrajectoryRow],
    pub packets: &'a [PacketRow],
    pub histograms: &'a HistogramSet<'a>,
}

/// What the report is drawn from, with the rows already turned into the plotted series
/// (see [`PlotSeries`]).
pub struct Plotted<'a> {
    pub summary: &'a RunSummary,
    pub reference: &'a [(f64, f64, f64)],
    pub series: &'a PlotSeries,
    pub histograms: &'a HistogramSet<'a>,
}

/// The points of the report's plots drawn from `trajectories.csv` and `packets.csv`, per
/// agent (per edge for the delays), thinned to at most what [`plot::chart`] draws. They
/// are gathered one row at a time ([`SeriesBuilder`]) in bounded memory, so that a long
/// run's rows need not be held nor read back.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlotSeries {
    /// (x, y) of every agent.
    pub positions: BTreeMap<u32, Vec<(f64, f64)>>,
    /// (t, |e_i|) of every agent.
    pub tracking: BTreeMap<u32, Vec<(f64, f64)>>,
    /// (t, |e_i - e_0|) of every follower.
    pub consensus: BTreeMap<u32, Vec<(f64, f64)>>,
    /// (t_send, delay in ms) of the delivered packets of every edge (from, to).
    pub delays: BTreeMap<(u32, u32), Vec<(f64, f64)>>,
}

impl PlotSeries {
    /// The series of whole files' rows.
    pub fn from_rows(trajectories: &[TrajectoryRow], packets: &[PacketRow]) -> PlotSeries {
        let mut b = SeriesBuilder::new();
        trajectories.iter().for_each(|r| b.trajectory(r));
        packets.iter().for_each(|p| b.packet(p));
        b.finish()
    }
}

/// A series of the run's plots, thinned to what a plot draws.
fn new_series() -> Thinned {
    Thinned::new(plot::MAX_POINTS)
}

/// Gathers [`PlotSeries`] from the rows in file order (time, then agent).
#[derive(Clone, Debug, Default)]
pub struct SeriesBuilder {
    positions: BTreeMap<u32, Thinned>,
    tracking: BTreeMap<u32, Thinned>,
    consensus: BTreeMap<u32, Thinned>,
    delays: BTreeMap<(u32, u32), Thinned>,
    /// The leader's newest error so far.
    leader: Option<(f64, f64)>,
    /// Followers' rows before the leader's first: they are compared with it.
    before_leader: Vec<TrajectoryRow>,
}

impl SeriesBuilder {
    pub fn new() -> Self {
        SeriesBuilder::default()
    }

    /// The next row of `trajectories.csv`.
    pub fn trajectory(&mut self, r: &TrajectoryRow) {
        // A follower has a consensus series (empty without a leader sample).
        if r.agent != 0 {
            self.consensus.entry(r.agent).or_insert_with(new_series);
        }
        self.positions
            .entry(r.agent)
            .or_insert_with(new_series)
            .push_finite((r.x, r.y));
        self.tracking
            .entry(r.agent)
            .or_insert_with(new_series)
            .push_finite((r.t_s, r.e_x.hypot(r.e_y)));
        if r.agent == 0 {
            let first = self.leader.is_none();
            self.leader = Some((r.e_x, r.e_y));
            if first {
                for f in std::mem::take(&mut self.before_leader) {
                    self.compare(&f);
                }
            }
        } else if self.leader.is_some() {
            self.compare(r);
        } else {
            self.before_leader.push(*r);
        }
    }

    /// The follower's distance to the leader's newest sample not after it (offsets lie in
    /// (-T, 0]), or to the leader's first one.
    fn compare(&mut self, r: &TrajectoryRow) {
        if let (Some((lx, ly)), Some(t)) = (self.leader, self.consensus.get_mut(&r.agent)) {
            t.push_finite((r.t_s, (r.e_x - lx).hypot(r.e_y - ly)));
        }
    }

    /// The next row of `packets.csv`.
    pub fn packet(&mut self, p: &PacketRow) {
        if p.fate == "delivered" {
            self.delivered(p);
        }
    }

    /// The next row of `packets.csv`, a delivered packet (its `fate` is not read).
    pub fn delivered(&mut self, p: &PacketRow) {
        self.delays
            .entry((p.from, p.to))
            .or_insert_with(new_series)
            .push_finite((p.t_send_s, p.delay_s() * 1e3));
    }

    pub fn finish(self) -> PlotSeries {
        let points =
            |m: BTreeMap<u32, Thinned>| m.into_iter().map(|(k, t)| (k, t.finish())).collect();
        PlotSeries {
            positions: points(self.positions),
            tracking: points(self.tracking),
            consensus: points(self.consensus),
            delays: self
                .delays
                .into_iter()
                .map(|(k, t)| (k, t.finish()))
                .collect(),
        }
    }
}

fn opt(x: Option<f64>, digits: usize) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.digits$}"),
        _ => "–".into(),
    }
}

fn agent_name(id: u32) -> String {
    if id == 0 {
        "leader 0".into()
    } else {
        format!("follower {id}")
    }
}

fn trajectories(input: &Plotted) -> Result<String, ReportError> {
    let mut series = vec![Series {
        name: "reference r(t)".into(),
        style: Style::Reference,
        colour: 0,
        points: input.reference.iter().map(|&(_, x, y)| (x, y)).collect(),
    }];
    for (&id, points) in &input.series.positions {
        series.push(Series {
            name: agent_name(id),
            style: Style::Line,
            colour: id as usize,
            points: points.clone(),
        });
    }
    plot::chart(&Chart {
        title: "Trajectories",
        x_label: "x (m)",
        y_label: "y (m)",
        series,
        equal_aspect: true,
        y_from_zero: false,
        log_y: false,
    })
}

fn agent_lines(of: &BTreeMap<u32, Vec<(f64, f64)>>) -> Vec<Series> {
    of.iter()
        .map(|(&id, points)| Series {
            name: agent_name(id),
            style: Style::Line,
            colour: id as usize,
            points: points.clone(),
        })
        .collect()
}

/// A chart whose y axis starts at 0, logarithmic or not, of unequal scales.
fn from_zero(
    title: &str,
    (x_label, y_label): (&str, &str),
    series: Vec<Series>,
    log_y: bool,
) -> Result<String, ReportError> {
    plot::chart(&Chart {
        title,
        x_label,
        y_label,
        series,
        equal_aspect: false,
        y_from_zero: true,
        log_y,
    })
}

fn tracking_error(input: &Plotted) -> Result<String, ReportError> {
    let series = agent_lines(&input.series.tracking);
    from_zero("Tracking error", ("t (s)", "|e_i| (m)"), series, false)
}

fn consensus_error(input: &Plotted) -> Result<String, ReportError> {
    let series = agent_lines(&input.series.consensus);
    from_zero(
        "Consensus error",
        ("t (s)", "|e_i - e_0| (m)"),
        series,
        false,
    )
}

fn packet_delay(input: &Plotted) -> Result<String, ReportError> {
    let mut series: Vec<Series> = input
        .series
        .delays
        .iter()
        .enumerate()
        .map(|(i, (&(from, to), points))| Series {
            name: format!("{from} → {to}"),
            style: Style::Points,
            colour: i,
            points: points.clone(),
        })
        .collect();
    let s = input.summary;
    let bound_ms = s.m as f64 * s.period_s * 1e3;
    series.push(Series {
        name: format!("bound M T = {bound_ms:.0} ms"),
        style: Style::Dashed,
        colour: 6,
        points: vec![(0.0, bound_ms), (s.duration_s.max(1e-3), bound_ms)],
    });
    from_zero("Packet delay", ("t_send (s)", "delay (ms)"), series, false)
}

fn lateness_percentiles(input: &Plotted) -> Result<String, ReportError> {
    let mut series = Vec::new();
    for (agent, metric, h) in input.histograms.iter() {
        if metric != Metric::Lateness || h.is_empty() {
            continue;
        }
        let points = h
            .iter_quantiles(5)
            .filter(|v| v.quantile_iterated_to() < 1.0)
            .map(|v| {
                (
                    -(1.0 - v.quantile_iterated_to()).log10(),
                    v.value_iterated_to() as f64 / 1000.0,
                )
            })
            .collect();
        series.push(Series {
            name: agent_name(agent),
            style: Style::Line,
            colour: agent as usize,
            points,
        });
    }
    from_zero(
        "Release lateness by percentile (x: 1 = p90, 2 = p99, 3 = p99.9)",
        ("nines: -log10(1 - p)", "lateness (µs, log)"),
        series,
        true,
    )
}

fn cpu_by_kind(input: &Plotted) -> Result<String, ReportError> {
    let phases = input.summary.agents.iter().any(|a| {
        let c = &a.cpu_per_sample;
        [&c.law, &c.prediction, &c.observer]
            .iter()
            .any(|s| s.p50_us.or(s.mean_us).is_some())
    });
    if !phases {
        // A model that reports no phases of its control code: its step and the executor.
        let groups: Vec<BarGroup> = (input.summary.agents.iter())
            .map(|a| {
                let c = &a.cpu_per_sample;
                let v = |s: &crate::summary::CpuStat| s.p50_us.or(s.mean_us).unwrap_or(0.0);
                BarGroup {
                    label: agent_name(a.id),
                    values: vec![v(&c.total), v(&c.executor)],
                }
            })
            .collect();
        return plot::grouped_bars(
            "CPU per sample by kind of work",
            "thread CPU, median (µs)",
            &["control code", "executor"],
            &groups,
        );
    }
    let groups: Vec<BarGroup> = input
        .summary
        .agents
        .iter()
        .map(|a| {
            let c = &a.cpu_per_sample;
            // Medians: a host stall charged to one sample moves a mean, not a median
            // (summaries written before medians were recorded fall back to the mean).
            let v = |s: &crate::summary::CpuStat| s.p50_us.or(s.mean_us).unwrap_or(0.0);
            BarGroup {
                label: agent_name(a.id),
                values: vec![v(&c.law), v(&c.prediction), v(&c.observer), v(&c.executor)],
            }
        })
        .collect();
    plot::grouped_bars(
        "CPU per sample by kind of work",
        "thread CPU, median (µs)",
        &["law", "prediction", "observer", "executor"],
        &groups,
    )
}

fn schedule(input: &Plotted) -> Result<String, ReportError> {
    Ok(schedule_plot::svg(&ScheduleDiagram::from_summary(
        input.summary,
    )))
}

/// The whole page.
pub fn html(input: &ReportInput) -> Result<String, ReportError> {
    let series = PlotSeries::from_rows(input.trajectories, input.packets);
    html_of(&Plotted {
        summary: input.summary,
        reference: input.reference,
        series: &series,
        histograms: input.histograms,
    })
}

/// Draws one plot of the page.
type Drawer = fn(&Plotted) -> Result<String, ReportError>;

/// The whole page, from the plotted series.
pub fn html_of(input: &Plotted) -> Result<String, ReportError> {
    let drawers: [Drawer; 7] = [
        schedule,
        trajectories,
        tracking_error,
        consensus_error,
        packet_delay,
        lateness_percentiles,
        cpu_by_kind,
    ];
    let s = input.summary;
    let mut h = String::with_capacity(1 << 20);
    let title = format!("Phalanx report: {} ({})", s.scenario, s.mode.as_str());
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{CSS}</style>\n</head>\n<body data-plots-ready=\"no\" data-errors=\"0\">\n",
        html_escape::encode_double_quoted_attribute(&title)
    );
    let _ = writeln!(
        h,
        "<script>window.addEventListener('error', function () {{ var b = document.body; b.setAttribute('data-errors', String(Number(b.getAttribute('data-errors')) + 1)); }});</script>"
    );
    let _ = writeln!(
        h,
        "<h1>{}</h1>",
        html_escape::encode_double_quoted_attribute(&title)
    );
    run_table(&mut h, s);
    agents_table(&mut h, s);
    for ((id, caption), svg) in PLOTS.iter().zip(draw_all(input, &drawers)) {
        figure(&mut h, input, (id, caption), svg?);
    }
    metrics_table(&mut h, s);
    machine_table(&mut h, s);
    let ids: Vec<String> = PLOTS.iter().map(|(id, _)| format!("'{id}'")).collect();
    let _ = writeln!(
        h,
        "<script>(function () {{ var ids = [{}]; var missing = ids.filter(function (id) {{ var f = document.getElementById('plot-' + id); return !f || !f.querySelector('svg'); }}); document.body.setAttribute('data-plots-ready', missing.length === 0 ? 'yes' : 'missing:' + missing.join(',')); }})();</script>",
        ids.join(", ")
    );
    h.push_str("</body>\n</html>\n");
    Ok(h)
}

/// Every plot of `drawers`, each drawn on a thread of its own (they share only what they
/// read): the page is drawn at the end of a run, after everything else.
fn draw_all(input: &Plotted, drawers: &[Drawer]) -> Vec<Result<String, ReportError>> {
    std::thread::scope(|scope| {
        let drawing: Vec<_> = drawers
            .iter()
            .map(|draw| scope.spawn(move || draw(input)))
            .collect();
        drawing
            .into_iter()
            .map(|d| d.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    })
}

/// One plot of the page, `svg`, as a `<figure id="plot-<id>">` with its caption.
fn figure(h: &mut String, input: &Plotted, (id, caption): (&str, &str), svg: String) {
    // In virtual time nothing wakes late; say so under the lateness plot.
    let virtual_note = input.summary.plant_clock == "virtual" && id == "lateness_percentiles";
    let caption = if virtual_note {
        format!("{caption} (virtual time: lateness is zero by construction)")
    } else {
        caption.to_string()
    };
    let _ = writeln!(
        h,
        "<figure id=\"plot-{id}\" class=\"plot\">\n{svg}\n<figcaption>{}</figcaption>\n</figure>",
        html_escape::encode_double_quoted_attribute(&caption)
    );
}

/// The plots every model's run has, the same as seed 001's page draws them: the schedule
/// as run, packet delay per edge, release lateness percentiles and CPU per sample (the
/// model's phases where it reports them), as figures for a model's own page.
pub fn timing_figures(input: &Plotted) -> Result<String, ReportError> {
    let mut h = String::new();
    let plots = [0, 4, 5, 6];
    let drawers: [Drawer; 4] = [schedule, packet_delay, lateness_percentiles, cpu_by_kind];
    for (i, svg) in plots.into_iter().zip(draw_all(input, &drawers)) {
        figure(&mut h, input, PLOTS[i], svg?);
    }
    Ok(h)
}

const CSS: &str = "body{font-family:system-ui,sans-serif;margin:2em;max-width:1100px;color:#222}\
table{border-collapse:collapse;margin:1em 0;font-size:13px;display:block;overflow-x:auto}td,th{border:1px solid #ccc;padding:3px 7px;text-align:right}\
th{background:#f3f3f3}td.l,th.l{text-align:left}.bad{color:#b00;font-weight:bold}figure{margin:1.5em 0}\
figcaption{font-size:13px;color:#555}";

fn row(h: &mut String, key: &str, value: &str) {
    let _ = writeln!(
        h,
        "<tr><th class=\"l\">{}</th><td class=\"l\">{}</td></tr>",
        html_escape::encode_double_quoted_attribute(key),
        html_escape::encode_double_quoted_attribute(value)
    );
}

fn ok(b: bool) -> &'static str {
    if b { "holds" } else { "VIOLATED" }
}

fn run_table(h: &mut String, s: &RunSummary) {
    h.push_str("<h2>Run</h2>\n<table>\n");
    row(h, "scenario", &s.scenario);
    row(
        h,
        "scenario file",
        s.scenario_file.as_deref().unwrap_or("(embedded)"),
    );
    row(
        h,
        "model / mode / horizon rule",
        &format!("{} / {} / {}", s.model, s.mode.as_str(), s.horizon_rule),
    );
    row(h, "plant clock", &s.plant_clock);
    row(h, "T, M", &format!("{} s, {}", s.period_s, s.m));
    row(
        h,
        "seed, duration, steady after",
        &format!("{}, {} s, {} s", s.seed, s.duration_s, s.steady_after_s),
    );
    let c = &s.condition_26;
    row(
        h,
        "condition (26), a priori",
        &format!("{:.4} < 1: {}", c.a_priori, ok(c.a_priori_ok)),
    );
    row(
        h,
        "condition (26), measured",
        &match (c.measured_max, c.measured_ok) {
            (Some(v), Some(okay)) => format!(
                "{v:.4} < 1: {} (max ||Gamma|| = {:.4})",
                ok(okay),
                c.gamma_norm_max
            ),
            _ => format!("gains not given (max ||Gamma|| = {:.4})", c.gamma_norm_max),
        },
    );
    let hl = &s.heading_limit;
    row(
        h,
        "heading limit",
        &format!(
            "peak {:.3} m/s < V* = {:.3} m/s: {}",
            hl.v_peak_mps,
            hl.v_star_mps,
            ok(hl.ok)
        ),
    );
    let lc = &s.late_classes;
    row(
        h,
        "late classes",
        &format!(
            "late > {} µs, too late > {} µs",
            lc.late_ns / 1000,
            lc.too_late_ns / 1000
        ),
    );
    let t = &s.totals;
    row(
        h,
        "totals",
        &format!(
            "{} samples, {} deadline misses, {} horizon misses, {} late, {} too late, {} drops, {} rejections, {} ages over M T, {} events",
            t.samples,
            t.deadline_misses,
            t.horizon_misses,
            t.late,
            t.too_late,
            t.drops,
            t.rejections,
            t.ages_over_bound,
            t.events
        ),
    );
    h.push_str("</table>\n");
}

fn agents_table(h: &mut String, s: &RunSummary) {
    h.push_str("<h2>Agents</h2>\n<table>\n<tr><th>id</th><th>depth</th><th>horizon</th><th>offset (µs)</th><th>core</th><th>prio</th><th>samples</th><th>steady |e| max (m)</th><th>steady |e| rms (m)</th><th>prediction error max (m)</th><th>horizon misses</th><th>law evals / sample</th><th>ZOH steps / sample</th><th>w clips</th><th>deadline misses</th><th>late / too late</th><th>control CPU p50 / p99 (µs)</th><th>executor CPU p50 / p99 (µs)</th></tr>\n");
    for a in &s.agents {
        let show = |x: Option<u32>| x.map(|v| v.to_string()).unwrap_or_else(|| "–".into());
        let bad = if a.deadline_misses > 0 || a.horizon_misses > 0 {
            " class=\"bad\""
        } else {
            ""
        };
        let _ = writeln!(
            h,
            "<tr{bad}><td>{}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.2} (max {})</td><td>{:.2} (max {})</td><td>{}</td><td>{}</td><td>{} / {}</td><td>{} / {}</td><td>{} / {}</td></tr>",
            a.id,
            a.depth,
            a.horizon,
            a.offset_ns as f64 / 1000.0,
            show(a.core),
            show(a.priority),
            a.samples,
            opt(a.steady_error_max_m, 6),
            opt(a.steady_error_rms_m, 6),
            opt(a.prediction_error_max_m, 9),
            a.horizon_misses,
            a.law_evals_per_sample_mean,
            a.law_evals_per_sample_max,
            a.zoh_steps_per_sample_mean,
            a.zoh_steps_per_sample_max,
            a.w_clips,
            a.deadline_misses,
            a.late,
            a.too_late,
            opt(a.cpu_per_sample.total.p50_us, 2),
            opt(a.cpu_per_sample.total.p99_us, 2),
            opt(a.cpu_per_sample.executor.p50_us, 2),
            opt(a.cpu_per_sample.executor.p99_us, 2),
        );
    }
    h.push_str("</table>\n");
}

fn stats_cells(m: &MetricStats) -> String {
    let n = |x: Option<u64>| x.map(|v| v.to_string()).unwrap_or_else(|| "–".into());
    format!(
        "<td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>",
        m.count,
        opt(m.p50_us, 2),
        opt(m.p90_us, 2),
        opt(m.p99_us, 2),
        opt(m.p999_us, 2),
        opt(m.max_us, 2),
        n(m.late),
        n(m.too_late),
        m.clamped + m.negative
    )
}

fn metrics_table(h: &mut String, s: &RunSummary) {
    h.push_str("<h2>Latency and cost percentiles (µs)</h2>\n<table>\n<tr><th class=\"l\">agent</th><th class=\"l\">metric</th><th>count</th><th>p50</th><th>p90</th><th>p99</th><th>p99.9</th><th>max</th><th>late</th><th>too late</th><th>out of range</th></tr>\n");
    for a in &s.agents {
        for (name, m) in &a.metrics {
            let _ = writeln!(
                h,
                "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td>{}</tr>",
                a.id,
                html_escape::encode_double_quoted_attribute(name),
                stats_cells(m)
            );
        }
    }
    h.push_str("</table>\n");
}

fn machine_table(h: &mut String, s: &RunSummary) {
    let m = &s.machine;
    h.push_str("<h2>Machine</h2>\n<table>\n");
    row(
        h,
        "kernel",
        &format!(
            "{}{}",
            m.kernel,
            if m.preempt_rt { " (PREEMPT_RT)" } else { "" }
        ),
    );
    row(h, "CPU", &format!("{} ({} cores)", m.cpu_model, m.cores));
    let prios: Vec<String> = m
        .priorities_granted
        .iter()
        .map(|p| p.map(|v| v.to_string()).unwrap_or_else(|| "none".into()))
        .collect();
    row(h, "SCHED_FIFO priorities granted", &prios.join(", "));
    match &m.baseline {
        Some(b) => row(
            h,
            "wake-up baseline",
            &format!(
                "{} loops at {} µs, priority {}: p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs",
                b.loops,
                b.interval_us,
                b.priority
                    .map(|p| p.to_string())
                    .unwrap_or_else(|| "none".into()),
                b.p50_us,
                b.p99_us,
                b.p999_us,
                b.max_us
            ),
        ),
        None => row(h, "wake-up baseline", "not measured (virtual-time run)"),
    }
    h.push_str("</table>\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_series_of_delays_keeps_its_first_and_last_packet_and_no_more_than_the_plot_draws() {
        let mut b = SeriesBuilder::new();
        let n = 123_457;
        for i in 0..n {
            let t = i as f64 * 0.02;
            b.delivered(&PacketRow {
                t_send_s: t,
                t_recv_s: t,
                from: 0,
                to: 1,
                age_s: 0.0,
                t_sample_s: t,
                t_visible_s: if i % 3 == 1 { f64::NAN } else { t + 0.001 },
                fate: "delivered".into(),
            });
        }
        let delays = &b.finish().delays[&(0, 1)];
        assert!(delays.len() <= plot::MAX_POINTS, "{}", delays.len());
        assert_eq!(delays[0].0, 0.0);
        assert_eq!(delays[delays.len() - 1].0, (n - 1) as f64 * 0.02);
        assert!(
            delays.iter().all(|p| p.1.is_finite()),
            "no delay that is not finite"
        );
    }
}
