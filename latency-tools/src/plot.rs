//! SVG plots of a run, drawn with plotters into strings for the report.

use plotters::prelude::*;

use crate::ReportError;

/// Plot size in pixels.
const WIDTH: u32 = 860;
const HEIGHT: u32 = 420;
/// More points than this per series are thinned ([`Thinned`]; the SVG stays small).
pub(crate) const MAX_POINTS: usize = 4000;

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    Line,
    /// A thicker black line: the reference, or a bound.
    Reference,
    Dashed,
    Points,
}

/// One named series of (x, y) points.
#[derive(Clone, Debug)]
pub struct Series {
    pub name: String,
    pub style: Style,
    /// Colour index into the palette (ignored for [`Style::Reference`]).
    pub colour: usize,
    pub points: Vec<(f64, f64)>,
}

/// A line or scatter chart.
#[derive(Clone, Debug)]
pub struct Chart<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub series: Vec<Series>,
    /// Equal scales on both axes (trajectories).
    pub equal_aspect: bool,
    /// Y axis starts at 0.
    pub y_from_zero: bool,
    /// Logarithmic y axis; values below [`LOG_FLOOR`] are drawn at it.
    pub log_y: bool,
}

/// Smallest value a logarithmic axis shows.
pub const LOG_FLOOR: f64 = 0.1;

fn err(what: &str, e: impl std::fmt::Display) -> ReportError {
    ReportError::Plot {
        plot: what.to_string(),
        message: e.to_string(),
    }
}

/// A series thinned while it streams: the items whose index is a multiple of a stride
/// that doubles whenever more than `limit` are kept, and the last item. Every item of a
/// series of at most `limit`; otherwise at most `limit` (at least 2) evenly spaced ones,
/// the first and the last among them. The one thinner of every plotted series.
#[derive(Clone, Debug)]
pub struct Thinned<T = (f64, f64)> {
    limit: usize,
    stride: usize,
    seen: usize,
    kept: Vec<T>,
    last: Option<T>,
}

impl<T: Clone> Thinned<T> {
    pub fn new(limit: usize) -> Self {
        Thinned {
            limit: limit.max(2),
            stride: 1,
            seen: 0,
            kept: Vec::new(),
            last: None,
        }
    }

    pub fn push(&mut self, item: T) {
        if self.seen.is_multiple_of(self.stride) {
            self.kept.push(item.clone());
            if self.kept.len() > self.limit {
                // Keep indices 0, 2 stride, 4 stride, ...
                let mut i = 0;
                self.kept.retain(|_| {
                    i += 1;
                    (i - 1) % 2 == 0
                });
                self.stride *= 2;
            }
        }
        self.seen += 1;
        self.last = Some(item);
    }

    pub fn is_empty(&self) -> bool {
        self.seen == 0
    }

    /// The kept items, the last one among them.
    pub fn finish(mut self) -> Vec<T> {
        // Every seen index that is a multiple of the stride is kept.
        let last_kept = self.seen > 0 && (self.seen - 1).is_multiple_of(self.stride);
        if let Some(last) = self.last
            && !last_kept
        {
            if self.kept.len() < self.limit {
                self.kept.push(last);
            } else if let Some(end) = self.kept.last_mut() {
                *end = last;
            }
        }
        self.kept
    }
}

impl Thinned<(f64, f64)> {
    /// [`Self::push`] of a point both of whose coordinates are finite; others are not
    /// counted.
    pub fn push_finite(&mut self, (x, y): (f64, f64)) {
        if x.is_finite() && y.is_finite() {
            self.push((x, y));
        }
    }
}

/// The finite points of `points`, thinned to at most [`MAX_POINTS`] ([`Thinned`]).
pub(crate) fn thin(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut thinned = Thinned::new(MAX_POINTS);
    points.iter().for_each(|&p| thinned.push_finite(p));
    thinned.finish()
}

pub(crate) fn colour(i: usize) -> RGBColor {
    // Colour-blind-safe palette (Okabe-Ito), then plotters' palette.
    const OKABE_ITO: [RGBColor; 7] = [
        RGBColor(0, 114, 178),
        RGBColor(213, 94, 0),
        RGBColor(0, 158, 115),
        RGBColor(204, 121, 167),
        RGBColor(230, 159, 0),
        RGBColor(86, 180, 233),
        RGBColor(120, 120, 120),
    ];
    if i < OKABE_ITO.len() {
        OKABE_ITO[i]
    } else {
        let c = Palette99::pick(i).to_rgba();
        RGBColor(c.0, c.1, c.2)
    }
}

/// Largest magnitude an axis may reach. Beyond it a plot shows a run that diverged, and
/// the arithmetic of margins, aspect and plotters' tick placement overflows (a span of
/// 2e308 is infinite, and plotters then looks for key points forever): the plot is
/// skipped with a note instead.
pub const MAX_AXIS: f64 = 1e100;

/// Narrowest span of an axis relative to its magnitude: below it the doubles near the
/// values cannot hold ticks apart (those near 1e20 are 16384 apart).
const MIN_RELATIVE_SPAN: f64 = 1e-9;

/// The one guard on the extremes `lo..=hi` of the finite values on an axis, before any
/// margin is added: beyond [`MAX_AXIS`] the reason the plot is not drawn (naming
/// `axis`), else the extremes with a span plotters can place ticks on (a single value,
/// or values too close for their magnitude, get a span of 1, or a millionth of it).
pub(crate) fn axis(axis: &str, lo: f64, hi: f64) -> Result<(f64, f64), String> {
    let magnitude = lo.abs().max(hi.abs());
    if !(lo.is_finite() && hi.is_finite() && magnitude <= MAX_AXIS) {
        return Err(format!(
            "the {axis} values span [{}, {}], beyond ±{} (a run that diverged?)",
            agents::number::number(lo),
            agents::number::number(hi),
            agents::number::number(MAX_AXIS)
        ));
    }
    if hi - lo >= (magnitude * MIN_RELATIVE_SPAN).max(1e-12) {
        return Ok((lo, hi));
    }
    Ok((lo, lo + (magnitude * 1e-6).max(1.0)))
}

/// The smallest and the largest finite value, if there is one.
pub(crate) fn finite_extremes(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.filter(|v| v.is_finite()).fold(None, |e, v| match e {
        None => Some((v, v)),
        Some((l, h)) => Some((v.min(l), v.max(h))),
    })
}

/// What stands in the page for a plot that is not drawn: an `<svg>` of the plot's size
/// with its title and why (so a page that waits for every plot's `<svg>` still loads).
pub(crate) fn skipped(title: &str, why: &str) -> String {
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH}\" height=\"80\" class=\"plot-skipped\">\
         <text x=\"10\" y=\"28\" font-family=\"sans-serif\" font-size=\"18\">{}</text>\
         <text x=\"10\" y=\"58\" font-family=\"sans-serif\" font-size=\"14\">Not drawn: {}.</text></svg>",
        html_escape::encode_double_quoted_attribute(title),
        html_escape::encode_double_quoted_attribute(why)
    )
}

/// Range of the values with a margin, through [`axis`]; a fixed range when there are none.
fn range(
    name: &str,
    values: impl Iterator<Item = f64>,
    from_zero: bool,
) -> Result<(f64, f64), String> {
    let Some((lo, hi)) = finite_extremes(values) else {
        return Ok((0.0, 1.0));
    };
    let lo = if from_zero { lo.min(0.0) } else { lo };
    let (lo, hi) = axis(name, lo, hi)?;
    let pad = (hi - lo) * 0.04;
    Ok((if from_zero && lo >= 0.0 { lo } else { lo - pad }, hi + pad))
}

/// The drawing of a chart once its coordinates are built; a macro because linear and
/// logarithmic axes are different types.
macro_rules! draw_series_and_legend {
    ($ctx:ident, $c:ident, $series:ident) => {{
        $ctx.configure_mesh()
            .x_desc($c.x_label)
            .y_desc($c.y_label)
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| err($c.title, e))?;
        for s in &$series {
            let col = colour(s.colour);
            let drawn = match s.style {
                Style::Line => $ctx.draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    col.stroke_width(2),
                )),
                Style::Reference => $ctx.draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    BLACK.stroke_width(2),
                )),
                Style::Dashed => $ctx.draw_series(DashedLineSeries::new(
                    s.points.iter().copied(),
                    6,
                    4,
                    col.stroke_width(2),
                )),
                Style::Points => {
                    $ctx.draw_series(s.points.iter().map(|&p| Circle::new(p, 2, col.filled())))
                }
            }
            .map_err(|e| err($c.title, e))?;
            let legend = match s.style {
                Style::Reference => BLACK,
                _ => col,
            };
            drawn.label(s.name.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], legend.stroke_width(3))
            });
        }
        legend(&mut $ctx, SeriesLabelPosition::UpperRight, $c.title)?;
    }};
}

/// The legend box every plot draws, at `position`.
fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    ctx: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    title: &str,
) -> Result<(), ReportError> {
    ctx.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .position(position)
        .draw()
        .map_err(|e| err(title, e))
}

/// The frame every plot shares: its title, margin and axis label areas.
fn builder<'a, 'b, DB: DrawingBackend>(
    root: &'a DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
) -> ChartBuilder<'a, 'b, DB> {
    let mut b = ChartBuilder::on(root);
    b.caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60);
    b
}

/// Draws `chart` and returns the `<svg>` element.
pub fn chart(c: &Chart) -> Result<String, ReportError> {
    let series: Vec<Series> = c
        .series
        .iter()
        .map(|s| Series {
            points: thin(&s.points),
            ..s.clone()
        })
        .collect();
    let xs = series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let ys = series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
    let ranges =
        range("x", xs, false).and_then(|x| Ok((x, range("y", ys, c.y_from_zero && !c.log_y)?)));
    let ((mut x0, mut x1), (mut y0, mut y1)) = match ranges {
        Ok(ranges) => ranges,
        Err(why) => return Ok(skipped(c.title, &why)),
    };
    let series: Vec<Series> = if c.log_y {
        let floor = |(x, y): (f64, f64)| (x, y.max(LOG_FLOOR));
        series
            .into_iter()
            .map(|s| Series {
                points: s.points.into_iter().map(floor).collect(),
                ..s
            })
            .collect()
    } else {
        series
    };
    if c.equal_aspect {
        // Plot area is about (WIDTH - 90) x (HEIGHT - 80) pixels; widen the narrow axis.
        let aspect = (WIDTH - 90) as f64 / (HEIGHT - 80) as f64;
        let (w, h) = (x1 - x0, y1 - y0);
        if w / h < aspect {
            let extra = (h * aspect - w) / 2.0;
            (x0, x1) = (x0 - extra, x1 + extra);
        } else {
            let extra = (w / aspect - h) / 2.0;
            (y0, y1) = (y0 - extra, y1 + extra);
        }
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(c.title, e))?;
        if c.log_y {
            let mut ctx = builder(&root, c.title)
                .build_cartesian_2d(
                    x0..x1,
                    (y0.max(LOG_FLOOR)..y1.max(LOG_FLOOR * 10.0)).log_scale(),
                )
                .map_err(|e| err(c.title, e))?;
            draw_series_and_legend!(ctx, c, series);
        } else {
            let mut ctx = builder(&root, c.title)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| err(c.title, e))?;
            draw_series_and_legend!(ctx, c, series);
        }
        root.present().map_err(|e| err(c.title, e))?;
    }
    Ok(svg)
}

/// Range of the positive values on a logarithmic axis, a quarter of a decade wider on each
/// side (so never degenerate); one decade when there are none. Values beyond
/// [`MAX_AXIS`] are refused as by [`axis`].
fn log_range(name: &str, values: impl Iterator<Item = f64>) -> Result<(f64, f64), String> {
    let Some((lo, hi)) = finite_extremes(values.filter(|v| *v > 0.0)) else {
        return Ok((1.0, 10.0));
    };
    axis(name, lo, hi)?;
    let pad = 10f64.powf(0.25);
    Ok((lo / pad, hi * pad))
}

/// Draws `chart` with logarithmic x and y axes (its `equal_aspect`, `y_from_zero` and
/// `log_y` do not apply) and returns the `<svg>` element. Points with a coordinate that is
/// not positive cannot be placed on such axes and are left out.
pub fn log_log_chart(c: &Chart) -> Result<String, ReportError> {
    let positive = |&(x, y): &(f64, f64)| x > 0.0 && y > 0.0;
    let series: Vec<Series> = c
        .series
        .iter()
        .map(|s| Series {
            points: thin(&s.points).into_iter().filter(positive).collect(),
            ..s.clone()
        })
        .collect();
    let xs = series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let ys = series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
    let ranges = log_range("x", xs).and_then(|x| Ok((x, log_range("y", ys)?)));
    let ((x0, x1), (y0, y1)) = match ranges {
        Ok(ranges) => ranges,
        Err(why) => return Ok(skipped(c.title, &why)),
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(c.title, e))?;
        let mut ctx = builder(&root, c.title)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(|e| err(c.title, e))?;
        draw_series_and_legend!(ctx, c, series);
        root.present().map_err(|e| err(c.title, e))?;
    }
    Ok(svg)
}

/// One group of bars: a label on the x axis and one value per kind.
#[derive(Clone, Debug)]
pub struct BarGroup {
    pub label: String,
    pub values: Vec<f64>,
}

/// Grouped bars: one group per agent, one bar per kind (named by `kinds`).
pub fn grouped_bars(
    title: &str,
    y_label: &str,
    kinds: &[&str],
    groups: &[BarGroup],
) -> Result<String, ReportError> {
    let values = groups.iter().flat_map(|g| g.values.iter().copied());
    let top = match finite_extremes(values).map_or(Ok((0.0, 0.0)), |(l, h)| axis("y", l, h)) {
        Ok((_, top)) if top > 0.0 => top * 1.15,
        Ok(_) => 1.0,
        Err(why) => return Ok(skipped(title, &why)),
    };
    let n = groups.len().max(1) as f64;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(title, e))?;
        let mut ctx = builder(&root, title)
            .build_cartesian_2d(-0.5..n - 0.5, 0.0..top)
            .map_err(|e| err(title, e))?;
        let labels: Vec<String> = groups.iter().map(|g| g.label.clone()).collect();
        ctx.configure_mesh()
            .disable_x_mesh()
            .x_labels(groups.len().max(1))
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    labels.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_desc(y_label)
            .draw()
            .map_err(|e| err(title, e))?;
        let k = kinds.len().max(1) as f64;
        let width = 0.8 / k;
        for (j, kind) in kinds.iter().enumerate() {
            let col = colour(j);
            let bars = groups.iter().enumerate().filter_map(move |(i, g)| {
                let v = g.values.get(j).copied().filter(|v| v.is_finite())?;
                let left = i as f64 - 0.4 + j as f64 * width;
                Some(Rectangle::new(
                    [(left, 0.0), (left + width * 0.9, v)],
                    col.filled(),
                ))
            });
            ctx.draw_series(bars)
                .map_err(|e| err(title, e))?
                .label(*kind)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], col.filled()));
        }
        legend(&mut ctx, SeriesLabelPosition::UpperRight, title)?;
        root.present().map_err(|e| err(title, e))?;
    }
    Ok(svg)
}

/// The HdrHistogram percentile plot: `series` of (percentile in %, value) drawn against
/// log10(1 / (1 - q)), so that 90 %, 99 %, 99.9 % and 99.99 % are evenly spaced; values
/// from 0, percentiles to 99.99 % (points beyond are left out).
pub fn percentile_chart(
    title: &str,
    y_label: &str,
    series: Vec<Series>,
) -> Result<String, ReportError> {
    let x_of = |pct: f64| (100.0 / (100.0 - pct)).log10();
    let series: Vec<Series> = series
        .into_iter()
        .map(|s| Series {
            points: s
                .points
                .iter()
                .filter(|p| p.0 <= 99.99 + 1e-9)
                .map(|&(pct, y)| (x_of(pct), y))
                .collect(),
            ..s
        })
        .collect();
    let ys = series.iter().flat_map(|s| s.points.iter().map(|p| p.1));
    let (y0, y1) = match range("y", ys, true) {
        Ok((lo, hi)) if hi > lo => (lo, hi),
        Ok((lo, _)) => (lo, lo + 1.0),
        Err(why) => return Ok(skipped(title, &why)),
    };
    let label = |x: &f64| {
        let pct = 100.0 * (1.0 - 10f64.powf(-x));
        format!("{pct:.*} %", (x.round() as usize).saturating_sub(2))
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(title, e))?;
        let mut ctx = builder(&root, title)
            .build_cartesian_2d(0.0..4.05, y0..y1)
            .map_err(|e| err(title, e))?;
        ctx.configure_mesh()
            .x_desc("percentile")
            .y_desc(y_label)
            .x_labels(5)
            .x_label_formatter(&label)
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| err(title, e))?;
        for s in &series {
            let col = colour(s.colour);
            ctx.draw_series(LineSeries::new(
                s.points.iter().copied(),
                col.stroke_width(2),
            ))
            .map_err(|e| err(title, e))?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(3)));
        }
        legend(&mut ctx, SeriesLabelPosition::UpperLeft, title)?;
        root.present().map_err(|e| err(title, e))?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_heat_map_writes_each_cell_frames_the_marked_and_says_its_scale() {
        let map = HeatMap {
            title: "e",
            x_label: "loss",
            y_label: "delay",
            x_ticks: vec!["0".into(), "0.1".into()],
            y_ticks: vec!["0".into()],
            values: vec![vec![Some(952.1), None]],
            marked: vec![vec![false, true]],
        };
        let svg = heat_map(&map).unwrap();
        assert!(svg.contains("\n952.1\n") && svg.contains("\n-\n"), "{svg}");
        assert!(svg.contains("[pale 952.1 .. dark 952.1]"), "{svg}");
        assert!(svg.contains("#C80000"), "the marked cell's red frame");
        let none = HeatMap {
            values: vec![vec![None, None]],
            ..map
        };
        assert!(
            heat_map(&none)
                .unwrap()
                .contains("Not drawn: no point has a value")
        );
    }

    #[test]
    fn a_chart_with_no_points_still_draws() {
        let svg = chart(&Chart {
            title: "empty",
            x_label: "t (s)",
            y_label: "m",
            series: vec![Series {
                name: "none".into(),
                style: Style::Line,
                colour: 0,
                points: vec![(f64::NAN, 1.0)],
            }],
            equal_aspect: false,
            y_from_zero: true,
            log_y: false,
        })
        .unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("empty"));
    }

    #[test]
    fn a_log_chart_floors_zero_values() {
        let svg = chart(&Chart {
            title: "log",
            x_label: "nines",
            y_label: "µs",
            series: vec![Series {
                name: "a".into(),
                style: Style::Line,
                colour: 1,
                points: vec![(0.0, 0.0), (1.0, 10.0), (2.0, 5000.0)],
            }],
            equal_aspect: false,
            y_from_zero: true,
            log_y: true,
        })
        .unwrap();
        assert!(svg.contains("<polyline"));
    }

    #[test]
    fn a_log_log_chart_places_the_positive_points_and_leaves_out_the_others() {
        let chart = |points| Chart {
            title: "cost and error",
            x_label: "law evaluations",
            y_label: "mm",
            series: vec![Series {
                name: "observer".into(),
                style: Style::Points,
                colour: 0,
                points,
            }],
            equal_aspect: false,
            y_from_zero: false,
            log_y: true,
        };
        let svg = log_log_chart(&chart(vec![(3.0, 1e-4), (1350.0, 2.5), (10.0, 0.0)])).unwrap();
        assert_eq!(svg.matches("<circle").count(), 2);
        let empty = log_log_chart(&chart(vec![(0.0, 1.0)])).unwrap();
        assert!(empty.starts_with("<svg") && !empty.contains("<circle"));
    }

    fn line(points: Vec<(f64, f64)>, equal_aspect: bool) -> Chart<'static> {
        Chart {
            title: "positions <x>",
            x_label: "t (s)",
            y_label: "m",
            series: vec![Series {
                name: "agent 0".into(),
                style: Style::Line,
                colour: 0,
                points,
            }],
            equal_aspect,
            y_from_zero: false,
            log_y: false,
        }
    }

    #[test]
    fn values_beyond_the_axis_limit_skip_the_plot_with_a_note_and_close_ones_are_widened() {
        // A span of 2e308 is infinite: plotters looked for key points forever.
        for equal_aspect in [false, true] {
            let svg = chart(&line(vec![(0.0, 1e308), (1.0, -1e308)], equal_aspect)).unwrap();
            assert!(
                svg.starts_with("<svg") && !svg.contains("<polyline"),
                "{svg}"
            );
            assert!(
                svg.contains("Not drawn: the y values span [-1e308, 1e308]"),
                "{svg}"
            );
            assert!(svg.contains("positions &lt;x&gt;"), "{svg}");
        }
        let svg = log_log_chart(&line(vec![(1.0, 1e300), (2.0, 1.0)], false)).unwrap();
        assert!(svg.contains("Not drawn: the y values"), "{svg}");
        let bars = [BarGroup {
            label: "agent 0".into(),
            values: vec![1e200],
        }];
        let svg = grouped_bars("cpu", "µs", &["law"], &bars).unwrap();
        assert!(
            svg.contains("Not drawn") && !svg.contains("agent 0"),
            "{svg}"
        );
        // Values too close for their magnitude get a span that holds ticks, and are drawn.
        let svg = chart(&line(vec![(0.0, 1e20), (1.0, 1e20 + 16384.0)], true)).unwrap();
        assert!(svg.contains("<polyline"), "{svg}");
        assert_eq!(axis("y", 1e20, 1e20), Ok((1e20, 1e20 + 1e14)));
        assert_eq!(axis("y", 2.0, 2.0), Ok((2.0, 3.0)));
        assert_eq!(axis("y", -1.0, 1.0), Ok((-1.0, 1.0)));
        assert!(axis("x", f64::NEG_INFINITY, 0.0).is_err());
        assert!(axis("x", 0.0, f64::NAN).is_err());
    }

    #[test]
    fn a_thinned_series_keeps_its_first_and_last_and_at_most_its_limit_evenly_spaced() {
        const LIMIT: usize = 2000;
        for n in [1, 2, 7, 2000, 2001, 4001, 10_000] {
            let mut t = Thinned::new(LIMIT);
            (0..n).for_each(|i| t.push((i as f64, 0.0)));
            let p = t.finish();
            assert!(p.len() <= LIMIT, "{n}: {}", p.len());
            assert!(
                n > LIMIT || p.len() == n,
                "{n}: every point of a short series"
            );
            assert_eq!((p[0].0, p[p.len() - 1].0), (0.0, (n - 1) as f64), "{n}");
            assert!(p.windows(2).all(|w| w[0].0 < w[1].0), "{n}: in order");
            // Evenly spaced but for the last.
            let gaps: Vec<f64> = p.windows(2).map(|w| w[1].0 - w[0].0).collect();
            assert!(
                gaps[..gaps.len().saturating_sub(1)]
                    .windows(2)
                    .all(|g| g[0] == g[1]),
                "{n}"
            );
        }
    }

    #[test]
    fn points_that_are_not_finite_are_not_counted() {
        let mut t = Thinned::new(MAX_POINTS);
        for i in 0..10_000 {
            t.push_finite((i as f64, 0.0));
            t.push_finite((f64::NAN, 1.0));
            t.push_finite((1.0, f64::INFINITY));
        }
        let mut only_finite = Thinned::new(MAX_POINTS);
        (0..10_000).for_each(|i| only_finite.push((i as f64, 0.0)));
        assert_eq!(t.finish(), only_finite.finish());
    }

    #[test]
    fn long_series_are_thinned() {
        let points: Vec<(f64, f64)> = (0..100_000).map(|i| (i as f64, 1.0)).collect();
        assert!(thin(&points).len() <= MAX_POINTS);
    }

    #[test]
    fn bars_draw_one_rect_per_value() {
        let groups = vec![BarGroup {
            label: "agent 0".into(),
            values: vec![1.0, 2.0],
        }];
        let svg = grouped_bars("cpu", "µs", &["law", "prediction"], &groups).unwrap();
        assert!(svg.contains("agent 0"));
        assert!(svg.matches("<rect").count() >= 3);
    }
}

/// A grid of cells coloured by value: `values[y][x]` over the categories `x_ticks` and
/// `y_ticks` (None: no value, drawn grey); a cell of `marked` gets a red frame and a cross.
#[derive(Clone, Debug)]
pub struct HeatMap<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub x_ticks: Vec<String>,
    pub y_ticks: Vec<String>,
    pub values: Vec<Vec<Option<f64>>>,
    pub marked: Vec<Vec<bool>>,
}

/// A heat map's value in a few characters: 952.1, 0.043, 2.368e-4.
fn short(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-2..1e5).contains(&a) {
        format!("{v:.3e}")
    } else if a >= 100.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

/// The colour of `t` in [0, 1] from pale yellow (low) to dark red (high).
fn heat(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let mix = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    RGBColor(mix(255.0, 140.0), mix(245.0, 20.0), mix(200.0, 30.0))
}

/// Draws `map` (each cell's value written in it) and returns the `<svg>` element.
pub fn heat_map(map: &HeatMap) -> Result<String, ReportError> {
    let (nx, ny) = (map.x_ticks.len().max(1), map.y_ticks.len().max(1));
    let all = map.values.iter().flatten().flatten().copied();
    let Some((lo, hi)) = finite_extremes(all) else {
        return Ok(skipped(map.title, "no point has a value"));
    };
    let span = if hi > lo { hi - lo } else { 1.0 };
    let tick = |ticks: &[String], v: f64| {
        let i = v.floor();
        let near = (v - i - 0.5).abs() < 1e-6;
        (near && i >= 0.0)
            .then(|| ticks.get(i as usize).cloned())
            .flatten()
            .unwrap_or_default()
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT + 60)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(map.title, e))?;
        // The colour scale in the caption: pale the lowest value, dark red the highest.
        let caption = format!("{} [pale {} .. dark {}]", map.title, short(lo), short(hi));
        let mut ctx = builder(&root, &caption)
            .build_cartesian_2d(0.0..nx as f64, 0.0..ny as f64)
            .map_err(|e| err(map.title, e))?;
        ctx.configure_mesh()
            .disable_mesh()
            .x_desc(map.x_label)
            .y_desc(map.y_label)
            .x_labels(2 * nx + 1)
            .y_labels(2 * ny + 1)
            .x_label_formatter(&|v| tick(&map.x_ticks, *v))
            .y_label_formatter(&|v| tick(&map.y_ticks, *v))
            .draw()
            .map_err(|e| err(map.title, e))?;
        for (y, row) in map.values.iter().enumerate() {
            for (x, v) in row.iter().enumerate() {
                let (x0, y0) = (x as f64, y as f64);
                let fill = v.map_or(RGBColor(200, 200, 200), |v| heat((v - lo) / span));
                let cell = [(x0 + 0.02, y0 + 0.02), (x0 + 0.98, y0 + 0.98)];
                ctx.draw_series(std::iter::once(Rectangle::new(cell, fill.filled())))
                    .map_err(|e| err(map.title, e))?;
                let label = v.map_or_else(|| "-".to_string(), short);
                ctx.draw_series(std::iter::once(Text::new(
                    label,
                    (x0 + 0.08, y0 + 0.6),
                    ("sans-serif", 12),
                )))
                .map_err(|e| err(map.title, e))?;
                if map.marked.get(y).and_then(|r| r.get(x)).copied() == Some(true) {
                    let red = RGBColor(200, 0, 0).stroke_width(3);
                    let frame = [(x0 + 0.05, y0 + 0.05), (x0 + 0.95, y0 + 0.95)];
                    let cross = [(x0 + 0.8, y0 + 0.1), (x0 + 0.92, y0 + 0.3)];
                    ctx.draw_series([
                        PathElement::new(vec![cross[0], cross[1]], red),
                        PathElement::new(
                            vec![(cross[0].0, cross[1].1), (cross[1].0, cross[0].1)],
                            red,
                        ),
                    ])
                    .map_err(|e| err(map.title, e))?;
                    ctx.draw_series(std::iter::once(Rectangle::new(frame, red)))
                        .map_err(|e| err(map.title, e))?;
                }
            }
        }
        root.present().map_err(|e| err(map.title, e))?;
    }
    Ok(svg)
}
