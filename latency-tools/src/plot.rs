//! SVG plots of a run, drawn with plotters into strings for the report.

use plotters::prelude::*;

use crate::ReportError;

/// Plot size in pixels.
const WIDTH: u32 = 860;
const HEIGHT: u32 = 420;
/// More points than this per series are thinned by a stride (the SVG stays small).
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

fn thin(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let finite = points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite());
    finite.step_by(thin_stride(points.len())).collect()
}

/// Of a series of `len` points, every this-many-th finite one is drawn.
pub(crate) fn thin_stride(len: usize) -> usize {
    len.div_ceil(MAX_POINTS).max(1)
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

/// Range of the values with a margin; a fixed range when there are none.
fn range(values: impl Iterator<Item = f64>, from_zero: bool) -> (f64, f64) {
    let (mut lo, mut hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
        (l.min(v), h.max(v))
    });
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    if from_zero {
        lo = lo.min(0.0);
    }
    if hi - lo < 1e-12 {
        hi = lo + 1.0;
    }
    let pad = (hi - lo) * 0.04;
    (if from_zero && lo >= 0.0 { lo } else { lo - pad }, hi + pad)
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
        $ctx.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| err($c.title, e))?;
    }};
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
    let (mut x0, mut x1) = range(
        series.iter().flat_map(|s| s.points.iter().map(|p| p.0)),
        false,
    );
    let (mut y0, mut y1) = range(
        series.iter().flat_map(|s| s.points.iter().map(|p| p.1)),
        c.y_from_zero && !c.log_y,
    );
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
        let builder = || {
            let mut b = ChartBuilder::on(&root);
            b.caption(c.title, ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(60);
            b
        };
        if c.log_y {
            let mut ctx = builder()
                .build_cartesian_2d(
                    x0..x1,
                    (y0.max(LOG_FLOOR)..y1.max(LOG_FLOOR * 10.0)).log_scale(),
                )
                .map_err(|e| err(c.title, e))?;
            draw_series_and_legend!(ctx, c, series);
        } else {
            let mut ctx = builder()
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| err(c.title, e))?;
            draw_series_and_legend!(ctx, c, series);
        }
        root.present().map_err(|e| err(c.title, e))?;
    }
    Ok(svg)
}

/// Range of the positive values on a logarithmic axis, a quarter of a decade wider on each
/// side; one decade when there are none.
fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(v), h.max(v))
        });
    if !lo.is_finite() {
        return (1.0, 10.0);
    }
    let pad = 10f64.powf(0.25);
    (lo / pad, hi * pad)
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
    let (x0, x1) = log_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let (y0, y1) = log_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(c.title, e))?;
        let mut ctx = ChartBuilder::on(&root)
            .caption(c.title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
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
    let top = groups
        .iter()
        .flat_map(|g| g.values.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let top = if top > 0.0 { top * 1.15 } else { 1.0 };
    let n = groups.len().max(1) as f64;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(title, e))?;
        let mut ctx = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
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
        ctx.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| err(title, e))?;
        root.present().map_err(|e| err(title, e))?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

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
