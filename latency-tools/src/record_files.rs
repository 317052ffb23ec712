//! Any model's records as run files: the columns come from the model's
//! [`agents::agent::Record::COLUMNS`], the timing parts (lateness, compute time, the
//! executor's CPU, deadline misses) from the loop's [`Logged`] timing, the same for every
//! model.
//!
//! - [`TrajectoryWriter`] streams `trajectories.csv`: `t_s,agent,` then the model
//!   columns the caller chooses (seed 000: `position,velocity,reference,estimate`, as
//!   `phalanx simulate` writes them), one row per sample, in bounded memory.
//! - [`record_charts`] draws one SVG time chart per float column of the records, one
//!   line per agent, for the model's page of `report.html`.

use std::io::{self, Write};

use agents::agent::{Record, Value};
use agents::runner::Logged;

use crate::ReportError;
use crate::files::secs;
use crate::plot::{Chart, Series, Style, Thinned};

/// Why a model's records could not be written as asked.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A column asked for is not one the model's record names.
    #[error("column `{column}` is not in the model's record (its columns: {known})")]
    UnknownColumn { column: String, known: String },
    #[error("writing the records: {0}")]
    Io(#[from] io::Error),
    #[error("plotting the records: {0}")]
    Plot(#[from] ReportError),
    /// A `trajectories.csv` read back that is not as [`TrajectoryWriter`] writes it.
    #[error("trajectories.csv line {line}: {what}")]
    Csv { line: usize, what: String },
}

/// Streams `trajectories.csv` rows of any model's records to `W`.
pub struct TrajectoryWriter<W: Write, R: Record> {
    out: W,
    /// For each record column, whether it is written.
    keep: Vec<bool>,
    /// Added to the record's agent index (seed 000 numbers its agents from 1 here).
    first_agent: u32,
    _record: std::marker::PhantomData<R>,
}

impl<W: Write, R: Record> TrajectoryWriter<W, R> {
    /// Writes the header `t_s,agent,<columns>`; `columns` are names of
    /// [`Record::COLUMNS`], written in the record's order; the agent column holds the
    /// record's index plus `first_agent`.
    pub fn new(mut out: W, columns: &[&str], first_agent: u32) -> Result<Self, OutputError> {
        if let Some(c) = columns.iter().find(|c| !R::COLUMNS.contains(c)) {
            return Err(OutputError::UnknownColumn {
                column: (*c).to_string(),
                known: R::COLUMNS.join(", "),
            });
        }
        let keep: Vec<bool> = R::COLUMNS.iter().map(|c| columns.contains(c)).collect();
        let mut header = String::from("t_s,agent");
        for (c, _) in R::COLUMNS.iter().zip(&keep).filter(|(_, k)| **k) {
            header.push(',');
            header.push_str(c);
        }
        writeln!(out, "{header}")?;
        Ok(TrajectoryWriter {
            out,
            keep,
            first_agent,
            _record: std::marker::PhantomData,
        })
    }

    /// One row: the sample instant in s, the agent, the chosen columns.
    pub fn push(&mut self, r: &Logged<R>) -> Result<(), OutputError> {
        write!(
            self.out,
            "{:.9},{}",
            secs(r.t_ns),
            r.agent + self.first_agent
        )?;
        let mut column = 0;
        let mut result = Ok(());
        r.record.values(&mut |v| {
            if self.keep[column] && result.is_ok() {
                result = write_value(&mut self.out, v);
            }
            column += 1;
        });
        result?;
        writeln!(self.out)?;
        Ok(())
    }

    /// Flushes and hands back the writer.
    pub fn finish(mut self) -> Result<W, OutputError> {
        self.out.flush()?;
        Ok(self.out)
    }
}

fn write_value(out: &mut impl Write, v: Value) -> io::Result<()> {
    match v {
        Value::Float(x) if !x.is_finite() => write!(out, ","),
        v => write!(out, ",{v}"),
    }
}

/// At most this many points of one agent's series in a [`record_charts`] chart.
pub const CHART_POINTS: usize = 2000;

/// Per chosen float column of `R` (record order): the column and one series per agent
/// (in agent order, t in s against the value), each thinned to [`CHART_POINTS`] evenly
/// spaced finite samples that keep its first and last ([`Thinned`]). `samples` in time
/// order; `columns` are names of [`Record::COLUMNS`]; a column none of whose values is a
/// [`Value::Float`] is left out. The same as [`RecordSeries`] fed one sample at a time.
pub fn record_series<R: Record>(
    columns: &[&str],
    samples: &[&Logged<R>],
) -> Result<Vec<(&'static str, Vec<Series>)>, OutputError> {
    let mut series = RecordSeries::<R>::new(columns)?;
    for s in samples {
        series.push(s);
    }
    Ok(series.finish())
}

/// The chart series of [`record_series`] gathered while the records stream by, in
/// bounded memory: at most [`CHART_POINTS`] points per column and agent, whatever the
/// length of the run.
pub struct RecordSeries<R: Record> {
    /// For each record column, whether it is charted.
    charted: Vec<bool>,
    /// points[column][agent]
    points: Vec<Vec<Thinned>>,
    _record: std::marker::PhantomData<R>,
}

impl<R: Record> RecordSeries<R> {
    /// Series of `columns` (names of [`Record::COLUMNS`]).
    pub fn new(columns: &[&str]) -> Result<Self, OutputError> {
        if let Some(c) = columns.iter().find(|c| !R::COLUMNS.contains(c)) {
            return Err(OutputError::UnknownColumn {
                column: (*c).to_string(),
                known: R::COLUMNS.join(", "),
            });
        }
        Ok(RecordSeries {
            charted: R::COLUMNS.iter().map(|c| columns.contains(c)).collect(),
            points: vec![Vec::new(); R::COLUMNS.len()],
            _record: std::marker::PhantomData,
        })
    }

    /// One sample (samples in time order).
    pub fn push(&mut self, s: &Logged<R>) {
        let agent = s.agent as usize;
        let mut column = 0;
        s.record.values(&mut |v| {
            if let Value::Float(x) = v
                && x.is_finite()
                && self.charted[column]
            {
                let per_agent = &mut self.points[column];
                if per_agent.len() <= agent {
                    per_agent.resize_with(agent + 1, || Thinned::new(CHART_POINTS));
                }
                per_agent[agent].push((secs(s.t_ns), x));
            }
            column += 1;
        });
    }

    /// Per charted column with points: the column and one series per agent that has some.
    pub fn finish(self) -> Vec<(&'static str, Vec<Series>)> {
        R::COLUMNS
            .iter()
            .zip(self.points)
            .filter(|(_, per_agent)| per_agent.iter().any(|p| !p.is_empty()))
            .map(|(c, per_agent)| (*c, agent_series(per_agent)))
            .collect()
    }
}

/// The chart series of `columns` read back from a `trajectories.csv` that
/// [`TrajectoryWriter`] wrote (header `t_s,agent,<columns>`, rows in time order, agents
/// from 0), thinned as [`RecordSeries`] thins them: the series the records gave, for
/// `phalanx report` of a finished run. A column with no value in the file is left out.
pub fn csv_series(
    text: &str,
    columns: &[String],
) -> Result<Vec<(String, Vec<Series>)>, OutputError> {
    let bad = |line: usize, what: String| OutputError::Csv { line, what };
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    if header.len() < 2 || header[0] != "t_s" || header[1] != "agent" {
        return Err(bad(1, "the header does not start with t_s,agent".into()));
    }
    let index: Vec<usize> = columns
        .iter()
        .map(|c| {
            header.iter().position(|h| h == c).ok_or_else(|| {
                bad(
                    1,
                    format!("no column `{c}` (its columns: {})", header.join(",")),
                )
            })
        })
        .collect::<Result<_, _>>()?;
    // points[column][agent]
    let mut points: Vec<Vec<Thinned>> = vec![Vec::new(); columns.len()];
    for (i, row) in lines.enumerate() {
        let line = i + 2;
        let fields: Vec<&str> = row.split(',').collect();
        if fields.len() != header.len() {
            return Err(bad(
                line,
                format!("{} fields, the header has {}", fields.len(), header.len()),
            ));
        }
        let t_s: f64 = fields[0]
            .parse()
            .map_err(|_| bad(line, format!("t_s = {:?}", fields[0])))?;
        let agent: usize = fields[1]
            .parse()
            .map_err(|_| bad(line, format!("agent = {:?}", fields[1])))?;
        // The instant as the records hold it (whole ns), so the points are the records'.
        let t = secs((t_s * 1e9).round() as i64);
        for (c, &at) in index.iter().enumerate() {
            // An empty field is a value that was not finite.
            let Ok(x) = fields[at].parse::<f64>() else {
                continue;
            };
            let per_agent = &mut points[c];
            if per_agent.len() <= agent {
                per_agent.resize_with(agent + 1, || Thinned::new(CHART_POINTS));
            }
            per_agent[agent].push((t, x));
        }
    }
    Ok(columns
        .iter()
        .zip(points)
        .filter(|(_, per_agent)| per_agent.iter().any(|p| !p.is_empty()))
        .map(|(c, per_agent)| (c.clone(), agent_series(per_agent)))
        .collect())
}

/// One line per agent that has points, coloured by its index.
fn agent_series(per_agent: Vec<Thinned>) -> Vec<Series> {
    per_agent
        .into_iter()
        .enumerate()
        .filter(|(_, p)| !p.is_empty())
        .map(|(agent, p)| Series {
            name: format!("agent {agent}"),
            style: Style::Line,
            colour: agent,
            points: p.finish(),
        })
        .collect()
}

/// The model's page part for its records: a heading and one `<svg>` time chart per
/// series of [`record_series`], titled with the column and the model's name.
pub fn record_charts<R: Record>(
    model: &str,
    columns: &[&str],
    samples: &[&Logged<R>],
) -> Result<String, OutputError> {
    series_charts(model, record_series(columns, samples)?)
}

/// The page part of [`record_charts`] from series already gathered (a stream's
/// [`RecordSeries::finish`]).
pub fn series_charts<C: AsRef<str>>(
    model: &str,
    charted: Vec<(C, Vec<Series>)>,
) -> Result<String, OutputError> {
    let mut html = String::from("<h2>Records</h2>\n");
    for (column, series) in charted {
        let column = column.as_ref();
        let title = format!("{column} ({model})");
        let svg = crate::plot::chart(&Chart {
            title: &title,
            x_label: "t (s)",
            y_label: column,
            series,
            equal_aspect: false,
            y_from_zero: false,
            log_y: false,
        })?;
        html.push_str("<figure>");
        html.push_str(&svg);
        html.push_str("</figure>\n");
    }
    Ok(html)
}

#[cfg(test)]
mod tests {
    use agents::runner::Timing;

    use super::*;

    #[derive(Clone, Copy, Debug)]
    struct Rec {
        p: f64,
        v: f64,
        stop: bool,
    }

    impl Record for Rec {
        const COLUMNS: &'static [&'static str] = &["position", "velocity", "safe_stop"];
        fn values(&self, out: &mut impl FnMut(Value)) {
            out(Value::Float(self.p));
            out(Value::Float(self.v));
            out(Value::Bool(self.stop));
        }
    }

    fn logged(agent: u32, k: u64, lateness_ns: i64, miss: bool) -> Logged<Rec> {
        Logged {
            agent,
            k,
            t_ns: k as i64 * 10_000_000,
            timing: Timing {
                lateness_ns,
                compute_wall_ns: 5_000,
                deadline_miss: miss,
                ..Timing::default()
            },
            record: Rec {
                p: 1.5,
                v: f64::NAN,
                stop: true,
            },
        }
    }

    #[test]
    fn trajectories_hold_the_chosen_columns_in_record_order() {
        let mut w =
            TrajectoryWriter::<_, Rec>::new(Vec::new(), &["safe_stop", "position", "velocity"], 1)
                .unwrap();
        w.push(&logged(0, 2, 0, false)).unwrap();
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        assert_eq!(
            text,
            "t_s,agent,position,velocity,safe_stop\n0.020000000,1,1.5,,1\n"
        );
        let mut w = TrajectoryWriter::<_, Rec>::new(Vec::new(), &["position"], 0).unwrap();
        w.push(&logged(2, 1, 0, false)).unwrap();
        let text = String::from_utf8(w.finish().unwrap()).unwrap();
        assert_eq!(text, "t_s,agent,position\n0.010000000,2,1.5\n");
    }

    #[test]
    fn an_unknown_column_is_refused_with_the_known_ones() {
        let e = TrajectoryWriter::<_, Rec>::new(Vec::new(), &["x"], 0)
            .err()
            .unwrap();
        assert_eq!(
            e.to_string(),
            "column `x` is not in the model's record (its columns: position, velocity, safe_stop)"
        );
    }

    #[test]
    fn each_float_column_gives_one_chart_with_one_thinned_series_per_agent() {
        let mut samples = Vec::new();
        for k in 0..5000 {
            for agent in 0..3 {
                let mut s = logged(agent, k, 0, false);
                s.record.v = k as f64;
                samples.push(s);
            }
        }
        let refs: Vec<&Logged<Rec>> = samples.iter().collect();
        let charts = record_series(Rec::COLUMNS, &refs).unwrap();
        let names: Vec<&str> = charts.iter().map(|(c, _)| *c).collect();
        assert_eq!(names, ["position", "velocity"]);
        for (_, series) in &charts {
            assert_eq!(series.len(), 3, "one series per agent");
            for s in series {
                assert!(s.points.len() <= CHART_POINTS, "{}", s.points.len());
            }
        }
        let velocity = &charts[1].1[2].points;
        assert_eq!(velocity[0], (0.0, 0.0));
        assert_eq!(*velocity.last().unwrap(), (secs(4999 * 10_000_000), 4999.0));
        let html = record_charts("platoon", Rec::COLUMNS, &refs).unwrap();
        assert_eq!(html.matches("<svg").count(), 2);
        assert!(html.contains("velocity (platoon)"));
        let only = record_series(&["velocity", "safe_stop"], &refs).unwrap();
        assert_eq!(only.len(), 1);
        assert!(record_series(&["x"], &refs).is_err());
    }
}
