//! Any model's records as run files: the columns come from the model's
//! [`agents::agent::Record::COLUMNS`], the timing parts (lateness, compute time, the
//! executor's CPU, deadline misses) from the loop's [`Logged`] timing, the same for every
//! model.
//!
//! - [`TrajectoryWriter`] streams `trajectories.csv`: `t_s,agent,` then the model
//!   columns the caller chooses (seed 000: `position,velocity,reference,estimate`, as
//!   `phalanx simulate` writes them), one row per sample, in bounded memory.
//! - [`TimingStats`] gathers, per agent, the timing histograms for `metrics.csv` (rows
//!   in [`crate::run::METRICS_HEADER`] order, metric names of [`Metric`]) and the timing
//!   events for `events.csv` ([`EventRow`]: `late`, `too_late`, `deadline_miss`).

use std::io::{self, Write};

use agents::agent::{Record, Value};
use agents::runner::Logged;

use crate::files::{EventRow, secs};
use crate::hist::MetricStats;
use crate::recorder::{LateClass, LateClasses, Metric, Tracked};

/// Why a model's records could not be written as asked.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A column asked for is not one the model's record names.
    #[error("column `{column}` is not in the model's record (its columns: {known})")]
    UnknownColumn { column: String, known: String },
    #[error("writing the records: {0}")]
    Io(#[from] io::Error),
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

/// The timing metrics every model has, in [`Metric::PER_AGENT`] order.
const TIMING_METRICS: [Metric; 3] = [Metric::Lateness, Metric::ComputeWall, Metric::CpuExecutor];

/// One agent's timing over a run: histograms of lateness, compute time and the
/// executor's CPU per sample, deadline misses, and the timing events.
pub struct TimingStats {
    agent: u32,
    classes: LateClasses,
    tracked: [Tracked; 3],
    samples: u64,
    deadline_misses: u64,
    events: Vec<EventRow>,
}

impl TimingStats {
    pub fn new(agent: u32, classes: LateClasses) -> Self {
        TimingStats {
            agent,
            classes,
            tracked: [Tracked::new(), Tracked::new(), Tracked::new()],
            samples: 0,
            deadline_misses: 0,
            events: Vec::new(),
        }
    }

    /// Adds one sample of this agent (any model).
    pub fn push<R>(&mut self, r: &Logged<R>) {
        let t = &r.timing;
        let t_s = secs(r.t_ns);
        let class = self.tracked[0].record_classified(t.lateness_ns, &self.classes);
        let kind = match class {
            LateClass::OnTime => None,
            LateClass::Late => Some("late"),
            LateClass::TooLate => Some("too_late"),
        };
        if let Some(kind) = kind {
            self.event(t_s, kind, t.lateness_ns as f64 / 1e3);
        }
        self.tracked[1].record(t.compute_wall_ns as i64);
        self.tracked[2].record(t.cpu_executor_ns as i64);
        self.samples += 1;
        if t.deadline_miss {
            self.deadline_misses += 1;
            self.event(t_s, "deadline_miss", t.compute_wall_ns as f64 / 1e3);
        }
    }

    fn event(&mut self, t_s: f64, kind: &'static str, value_us: f64) {
        self.events.push(EventRow {
            t_s,
            agent: self.agent,
            kind,
            peer: None,
            value_us,
        });
    }

    pub fn samples(&self) -> u64 {
        self.samples
    }

    pub fn agent(&self) -> u32 {
        self.agent
    }

    pub fn deadline_misses(&self) -> u64 {
        self.deadline_misses
    }

    /// The timing events, in sample order.
    pub fn events(&self) -> &[EventRow] {
        &self.events
    }

    /// Each timing metric's name (as in `metrics.csv` and `summary.json`) and statistics.
    pub fn metrics(&self) -> impl Iterator<Item = (String, MetricStats)> + '_ {
        TIMING_METRICS
            .iter()
            .zip(&self.tracked)
            .map(|(m, t)| (m.name(), MetricStats::from_tracked(*m, t)))
    }

    /// Each timing metric and its histogram (for `histograms.hlog`).
    pub(crate) fn tracked(&self) -> impl Iterator<Item = (Metric, &Tracked)> + '_ {
        TIMING_METRICS.iter().copied().zip(&self.tracked)
    }

    /// This agent's `metrics.csv` rows, in [`crate::run::METRICS_HEADER`] order.
    pub fn metrics_rows(&self) -> String {
        self.metrics()
            .map(|(name, m)| crate::run::metrics_row(self.agent, &name, &m))
            .collect()
    }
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
    fn timing_counts_misses_and_late_releases_as_events() {
        let classes = LateClasses {
            late_ns: 100_000,
            too_late_ns: 1_000_000,
        };
        let mut t = TimingStats::new(1, classes);
        t.push(&logged(1, 0, 10, false));
        t.push(&logged(1, 1, 200_000, true));
        t.push(&logged(1, 2, 2_000_000, false));
        assert_eq!((t.samples(), t.deadline_misses()), (3, 1));
        let kinds: Vec<&str> = t.events().iter().map(|e| e.kind).collect();
        assert_eq!(kinds, ["late", "deadline_miss", "too_late"]);
        let rows = t.metrics_rows();
        let lines: Vec<&str> = rows.lines().collect();
        assert_eq!(lines.len(), 3);
        assert!(lines[0].starts_with("1,lateness,3,"), "{}", lines[0]);
        assert!(lines[0].ends_with(",1,1,0,0"), "{}", lines[0]);
        assert!(lines[1].starts_with("1,compute_wall,3,"), "{}", lines[1]);
        assert!(lines[2].starts_with("1,cpu_executor,3,"), "{}", lines[2]);
    }
}
