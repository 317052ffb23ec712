//! The schedule drawn: one period on a time axis, a lane per core, each agent's window
//! at its sample offset, and the packets from parents to children.
//!
//! Before a run (`phalanx schedule --svg`) a window is the agent's planned budget; after
//! one (the report) it is what the agent measured: release lateness, then its execution
//! (wake-up to publish) at p50 and p99. Windows are drawn at least a few pixels wide (a
//! window of 50 µs in a 20 ms period is a quarter of a pixel), and labelled with the
//! real numbers. Drawn from timing and topology only, so every model gets it.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::summary::RunSummary;

const WIDTH: f64 = 860.0;
const LEFT: f64 = 78.0;
const RIGHT: f64 = 16.0;
const TOP: f64 = 34.0;
const ROW: f64 = 38.0;
const LANE_GAP: f64 = 8.0;
/// Narrowest a window is drawn, px.
const MIN_PX: f64 = 4.0;

/// What one agent's window shows, measured in a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measured {
    pub lateness_p50_ns: i64,
    pub lateness_p99_ns: i64,
    /// Wake-up to publish.
    pub execution_p50_ns: i64,
    pub execution_p99_ns: i64,
}

/// One agent's place in the diagram.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgentWindow {
    pub agent: u32,
    /// None in virtual time (one lane).
    pub core: Option<u32>,
    pub offset_ns: i64,
    /// The planned budget (before a run).
    pub budget_ns: Option<i64>,
    /// What the run measured (after a run).
    pub measured: Option<Measured>,
}

impl AgentWindow {
    /// Its release, ns after the period's start.
    fn start_ns(&self, period_ns: i64) -> i64 {
        self.offset_ns.rem_euclid(period_ns)
    }

    /// From its release to its packet being out: measured lateness and execution at
    /// p50, else the budget.
    fn window_ns(&self) -> i64 {
        match (self.measured, self.budget_ns) {
            (Some(m), _) => m.lateness_p50_ns + m.execution_p50_ns,
            (None, Some(b)) => b,
            (None, None) => 0,
        }
    }
}

/// A schedule to draw.
#[derive(Clone, Debug, PartialEq)]
pub struct ScheduleDiagram {
    pub title: String,
    pub period_ns: i64,
    pub windows: Vec<AgentWindow>,
    /// Packet edges `(parent, child)`.
    pub edges: Vec<(u32, u32)>,
}

impl ScheduleDiagram {
    /// The schedule a run measured, from its summary alone: offsets and cores, the
    /// `lateness` and `compute_wall` percentiles, and the edges its age metrics name.
    pub fn from_summary(s: &RunSummary) -> ScheduleDiagram {
        let ns = |us: Option<f64>| us.map_or(0, |v| (v * 1e3).round() as i64);
        let mut edges = Vec::new();
        let windows = s
            .agents
            .iter()
            .map(|a| {
                let stats = |m: &str| a.metrics.get(m);
                let lat = stats("lateness");
                let exe = stats("compute_wall");
                let parents = a.metrics.keys().filter_map(|k| k.strip_prefix("age_from_"));
                edges.extend(parents.filter_map(|j| j.parse().ok()).map(|j| (j, a.id)));
                AgentWindow {
                    agent: a.id,
                    core: a.core,
                    offset_ns: a.offset_ns,
                    budget_ns: None,
                    measured: Some(Measured {
                        lateness_p50_ns: ns(lat.and_then(|m| m.p50_us)),
                        lateness_p99_ns: ns(lat.and_then(|m| m.p99_us)),
                        execution_p50_ns: ns(exe.and_then(|m| m.p50_us)),
                        execution_p99_ns: ns(exe.and_then(|m| m.p99_us)),
                    }),
                }
            })
            .collect();
        ScheduleDiagram {
            title: format!(
                "Schedule as run: {} (T = {} ms, one period)",
                s.scenario,
                s.period_s * 1e3
            ),
            period_ns: (s.period_s * 1e9).round() as i64,
            windows,
            edges,
        }
    }
}

/// Where each agent's row is: lanes by core, rows by offset inside a lane.
struct Layout {
    /// Per core lane: its label, top y and height.
    lanes: Vec<(String, f64, f64)>,
    /// Agent id -> row centre y.
    row_y: BTreeMap<u32, f64>,
    height: f64,
}

fn layout(d: &ScheduleDiagram) -> Layout {
    let mut by_core: BTreeMap<Option<u32>, Vec<&AgentWindow>> = BTreeMap::new();
    for w in &d.windows {
        by_core.entry(w.core).or_default().push(w);
    }
    let mut y = TOP;
    let mut lanes = Vec::new();
    let mut row_y = BTreeMap::new();
    for (core, mut ws) in by_core {
        ws.sort_by_key(|w| (w.offset_ns.rem_euclid(d.period_ns.max(1)), w.agent));
        let h = ws.len() as f64 * ROW;
        for (i, w) in ws.iter().enumerate() {
            row_y.insert(w.agent, y + (i as f64 + 0.5) * ROW);
        }
        let label = core.map_or("virtual".to_string(), |c| format!("core {c}"));
        lanes.push((label, y, h));
        y += h + LANE_GAP;
    }
    Layout {
        lanes,
        row_y,
        height: y + 70.0,
    }
}

/// The diagram as a standalone `<svg>` element.
pub fn svg(d: &ScheduleDiagram) -> String {
    let l = layout(d);
    let mut h = String::with_capacity(16 << 10);
    let _ = write!(
        h,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" class=\"schedule\" width=\"{WIDTH}\" height=\"{:.0}\" viewBox=\"0 0 {WIDTH} {:.0}\" font-family=\"sans-serif\" font-size=\"11\">\n<defs><marker id=\"schedule-arrow\" viewBox=\"0 0 8 8\" refX=\"7\" refY=\"4\" markerWidth=\"7\" markerHeight=\"7\" orient=\"auto\"><path d=\"M0,0 L8,4 L0,8 z\" fill=\"#333\"/></marker></defs>\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{LEFT}\" y=\"20\" font-size=\"14\">{}</text>\n",
        l.height,
        l.height,
        html_escape::encode_double_quoted_attribute(&d.title)
    );
    lanes(&mut h, &l);
    axis(&mut h, d, &l);
    for &(from, to) in &d.edges {
        let (Some(a), Some(b)) = (find(d, from), find(d, to)) else {
            continue;
        };
        arrow(&mut h, d, a, b, &l);
    }
    for w in &d.windows {
        window(&mut h, d, w, l.row_y[&w.agent]);
    }
    legend(
        &mut h,
        l.height - 22.0,
        d.windows.iter().any(|w| w.measured.is_some()),
    );
    h.push_str("</svg>");
    h
}

fn find(d: &ScheduleDiagram, agent: u32) -> Option<&AgentWindow> {
    d.windows.iter().find(|w| w.agent == agent)
}

fn plot_width() -> f64 {
    WIDTH - LEFT - RIGHT
}

/// x of an instant in the period (wrapped into it).
fn x_at(d: &ScheduleDiagram, t_ns: i64) -> f64 {
    let t = t_ns.rem_euclid(d.period_ns.max(1));
    LEFT + plot_width() * t as f64 / d.period_ns.max(1) as f64
}

/// Width of a span on the time axis, px.
fn scale(d: &ScheduleDiagram, dur_ns: i64) -> f64 {
    plot_width() * dur_ns.max(0) as f64 / d.period_ns.max(1) as f64
}

/// Width of a window, never under [`MIN_PX`].
fn px(d: &ScheduleDiagram, dur_ns: i64) -> f64 {
    scale(d, dur_ns).max(MIN_PX)
}

fn colour(agent: u32) -> String {
    let c = crate::plot::colour(agent as usize);
    format!("rgb({},{},{})", c.0, c.1, c.2)
}

fn lanes(h: &mut String, l: &Layout) {
    for (i, (label, y, height)) in l.lanes.iter().enumerate() {
        let fill = if i % 2 == 0 { "#f4f6f8" } else { "#eceff3" };
        let _ = writeln!(
            h,
            "<rect class=\"lane\" x=\"{LEFT}\" y=\"{y:.1}\" width=\"{:.1}\" height=\"{height:.1}\" fill=\"{fill}\"/><text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\" font-weight=\"bold\">{}</text>",
            plot_width(),
            LEFT - 8.0,
            y + height / 2.0 + 4.0,
            html_escape::encode_double_quoted_attribute(label)
        );
    }
}

fn axis(h: &mut String, d: &ScheduleDiagram, l: &Layout) {
    let bottom = l.height - 62.0;
    let period_ms = d.period_ns as f64 / 1e6;
    for i in 0..=10 {
        let x = LEFT + plot_width() * i as f64 / 10.0;
        let _ = writeln!(
            h,
            "<line x1=\"{x:.1}\" y1=\"{TOP}\" x2=\"{x:.1}\" y2=\"{bottom:.1}\" stroke=\"#ccc\" stroke-width=\"0.5\"/><text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
            bottom + 14.0,
            trim(period_ms * i as f64 / 10.0)
        );
    }
    let _ = writeln!(
        h,
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">time in the period (ms); T = {} ms, every core repeats it</text>",
        LEFT + plot_width() / 2.0,
        bottom + 30.0,
        trim(period_ms)
    );
}

fn trim(v: f64) -> String {
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn us(ns: i64) -> String {
    if ns >= 1_000_000 {
        format!("{:.2} ms", ns as f64 / 1e6)
    } else {
        format!("{:.1} µs", ns as f64 / 1e3)
    }
}

/// One agent's window: its release, lateness and execution (or budget) as bars, and
/// under them a label with the numbers.
fn window(h: &mut String, d: &ScheduleDiagram, w: &AgentWindow, y: f64) {
    let x0 = x_at(d, w.offset_ns);
    let col = colour(w.agent);
    // The bar sits in the upper part of the row, the label under it.
    let (top, bar) = (y - 14.0, 16.0);
    let _ = write!(
        h,
        "<g class=\"window\" data-agent=\"{}\"><line x1=\"{x0:.1}\" y1=\"{:.1}\" x2=\"{x0:.1}\" y2=\"{:.1}\" stroke=\"#222\" stroke-width=\"1.5\"/>",
        w.agent,
        top - 3.0,
        top + bar + 6.0
    );
    if let Some(b) = w.budget_ns {
        let _ = write!(
            h,
            "<rect x=\"{x0:.1}\" y=\"{top:.1}\" width=\"{:.1}\" height=\"{bar}\" fill=\"{col}\" fill-opacity=\"0.45\" stroke=\"{col}\"/>",
            px(d, b)
        );
    }
    if let Some(m) = w.measured {
        let xs = x0 + scale(d, m.lateness_p50_ns);
        let _ = write!(
            h,
            "<rect x=\"{x0:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"4\" fill=\"#c0392b\"/><rect x=\"{xs:.1}\" y=\"{top:.1}\" width=\"{:.1}\" height=\"{bar}\" fill=\"{col}\" fill-opacity=\"0.3\" stroke=\"{col}\"/><rect x=\"{xs:.1}\" y=\"{top:.1}\" width=\"{:.1}\" height=\"{bar}\" fill=\"{col}\"/>",
            top + bar + 1.0,
            scale(d, m.lateness_p99_ns).max(2.0),
            px(d, m.execution_p99_ns),
            px(d, m.execution_p50_ns)
        );
    }
    let text = label(w);
    // From the release on, moved left as far as needed to stay inside the plot.
    let width = 5.6 * text.chars().count() as f64;
    let lx = x0.min(WIDTH - RIGHT - width).max(LEFT + 2.0);
    let _ = writeln!(
        h,
        "<text x=\"{lx:.1}\" y=\"{:.1}\" font-size=\"10\" stroke=\"white\" stroke-width=\"3\" paint-order=\"stroke\">{}</text></g>",
        y + 13.0,
        html_escape::encode_double_quoted_attribute(&text)
    );
}

fn label(w: &AgentWindow) -> String {
    let mut label = format!(
        "agent {} · offset {:.3} ms",
        w.agent,
        w.offset_ns as f64 / 1e6
    );
    if let Some(b) = w.budget_ns {
        let _ = write!(label, " · budget {}", us(b));
    }
    if let Some(m) = w.measured {
        let _ = write!(
            label,
            " · execution {} / {} · late {} / {} (p50 / p99)",
            us(m.execution_p50_ns),
            us(m.execution_p99_ns),
            us(m.lateness_p50_ns),
            us(m.lateness_p99_ns)
        );
    }
    label
}

/// A packet from `a`'s publish to `b`'s next release, drawn along the bars' level (under
/// it are the labels): an elbow along `a`'s row and down (or up) onto `b`'s bar, or, dashed,
/// out at the period's end on `a`'s row and in again at its start on `b`'s row when that
/// release is in the next period.
fn arrow(h: &mut String, d: &ScheduleDiagram, a: &AgentWindow, b: &AgentWindow, l: &Layout) {
    // Bars run from 14 px above their row's centre to 2 px below it.
    let (ra, rb) = (l.row_y[&a.agent], l.row_y[&b.agent]);
    let period = d.period_ns.max(1);
    let sent = a.start_ns(period) + a.window_ns();
    let xa = (x_at(d, a.offset_ns) + px(d, a.window_ns())).min(WIDTH - RIGHT);
    let xb = x_at(d, b.offset_ns);
    let wraps = b.start_ns(period) < sent;
    let path = if wraps {
        let right = WIDTH - RIGHT;
        format!(
            "M{xa:.1},{:.1} H{right:.1} M{LEFT:.1},{:.1} H{:.1}",
            ra - 6.0,
            rb - 6.0,
            xb - 1.0
        )
    } else {
        let end = if rb > ra { rb - 15.0 } else { rb + 3.0 };
        format!("M{xa:.1},{:.1} H{:.1} V{end:.1}", ra - 6.0, xb + 2.0)
    };
    let dash = if wraps {
        " stroke-dasharray=\"5,3\""
    } else {
        ""
    };
    let _ = writeln!(
        h,
        "<path class=\"packet\" d=\"{path}\" fill=\"none\" stroke=\"#333\" stroke-width=\"1.2\"{dash} marker-end=\"url(#schedule-arrow)\"/>"
    );
}

/// Legend swatches, by kind.
#[derive(Clone, Copy)]
enum Swatch {
    Release,
    Lateness,
    Box { opacity: f64 },
    Packet,
}

fn swatch(h: &mut String, kind: Swatch, x: f64, y: f64) {
    let _ = match kind {
        Swatch::Release => write!(
            h,
            "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#222\" stroke-width=\"1.5\"/>",
            x + 6.0,
            y - 6.0,
            x + 6.0,
            y + 6.0
        ),
        Swatch::Lateness => write!(
            h,
            "<rect x=\"{x:.1}\" y=\"{:.1}\" width=\"14\" height=\"4\" fill=\"#c0392b\"/>",
            y - 2.0
        ),
        Swatch::Box { opacity } => write!(
            h,
            "<rect x=\"{x:.1}\" y=\"{:.1}\" width=\"14\" height=\"10\" fill=\"#555\" fill-opacity=\"{opacity}\" stroke=\"#555\"/>",
            y - 5.0
        ),
        Swatch::Packet => write!(
            h,
            "<line x1=\"{x:.1}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"#333\" marker-end=\"url(#schedule-arrow)\"/>",
            x + 14.0
        ),
    };
}

fn legend(h: &mut String, y: f64, measured: bool) {
    let mut items = vec![(Swatch::Release, "release (offset)")];
    if measured {
        items.extend([
            (Swatch::Lateness, "lateness p99"),
            (
                Swatch::Box { opacity: 1.0 },
                "execution p50 (wake to publish)",
            ),
            (Swatch::Box { opacity: 0.3 }, "p99"),
        ]);
    } else {
        items.push((Swatch::Box { opacity: 0.45 }, "budget"));
    }
    items.push((Swatch::Packet, "packet to a child (dashed: next period)"));
    let mut x = LEFT;
    for (kind, text) in items {
        swatch(h, kind, x, y);
        let _ = write!(
            h,
            "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\">{}</text>",
            x + 18.0,
            y + 4.0,
            html_escape::encode_double_quoted_attribute(text)
        );
        x += 26.0 + 5.6 * text.chars().count() as f64;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn star(offsets: [i64; 3], cores: [u32; 3]) -> ScheduleDiagram {
        ScheduleDiagram {
            title: "star".into(),
            period_ns: 20_000_000,
            windows: (0..3)
                .map(|i| AgentWindow {
                    agent: i as u32,
                    core: Some(cores[i]),
                    offset_ns: offsets[i],
                    budget_ns: Some(60_000),
                    measured: None,
                })
                .collect(),
            edges: vec![(0, 1), (0, 2)],
        }
    }

    #[test]
    fn one_window_per_agent_and_an_arrow_per_edge() {
        let s = svg(&star([0, 6_666_666, 13_333_333], [0, 1, 0]));
        assert_eq!(s.matches("class=\"window\"").count(), 3);
        assert_eq!(s.matches("class=\"packet\"").count(), 2);
        assert_eq!(s.matches("class=\"lane\"").count(), 2);
        assert!(s.contains("budget 60.0 µs"), "{s}");
        assert!(!s.contains("stroke-dasharray"), "no packet waits a period");
    }

    #[test]
    fn a_child_released_before_its_parent_publishes_waits_a_period_dashed() {
        let s = svg(&star([10_000_000, 2_000_000, 12_000_000], [0, 1, 1]));
        assert_eq!(s.matches("stroke-dasharray=\"5,3\"").count(), 1);
    }

    #[test]
    fn the_measured_schedule_comes_from_the_summary() {
        let (meta, run) = crate::synthetic::synthetic_run(3.0);
        let dir = std::env::temp_dir().join(format!("phalanx-sched-{}", std::process::id()));
        let summary = crate::write_run(&dir, &meta, &run).unwrap();
        let d = ScheduleDiagram::from_summary(&summary);
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(d.windows.len(), 3);
        assert_eq!(d.edges, vec![(0, 1), (0, 2)]);
        let m = d.windows[1].measured.unwrap();
        assert!(m.execution_p50_ns > 0 && m.execution_p99_ns >= m.execution_p50_ns);
        assert!(m.lateness_p99_ns >= m.lateness_p50_ns && m.lateness_p50_ns > 0);
        assert_eq!(svg(&d).matches("class=\"window\"").count(), 3);
    }
}
