//! Any model's default `trajectories.csv` and charts, written while the records stream
//! by, in bounded memory: [`RecordStream`] takes a model's samples one at a time (as the
//! one sample loop or a run's merged logs hand them over) and writes every column of the
//! record ([`TrajectoryWriter`]), thinning each chart series of `report.html` as it goes
//! ([`RecordSeries`]). Its memory is the chart points (at most
//! [`crate::record_files::CHART_POINTS`] per column and agent) and a window of samples
//! of the index the agents are at.
//!
//! Rows are in (index, time, agent) order and end at the last index every agent
//! reaches. `--decimate N` keeps the samples k = 0, N, 2N, ... and each agent's last.
//! The files every model has (`metrics.csv`, `packets.csv`, ...) are the run stream's
//! ([`crate::stream`]).

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

use agents::agent::Record;
use agents::runner::Logged;

use crate::FileFailure;
use crate::files;
use crate::plot::Series;
use crate::record_files::{OutputError, RecordSeries, TrajectoryWriter};
use crate::stream::StreamFile;

/// A model's default `trajectories.csv` and chart series, streamed (see the module).
pub struct RecordStream<R: Record> {
    /// Keep samples k = 0, N, 2N, ... and each agent's last (at least 1).
    decimate: u64,
    /// Per agent, the index of its last sample (None: it takes none).
    last_k: Vec<Option<u64>>,
    /// The last index every agent reaches: samples above it are not in the file.
    end_k: Option<u64>,
    /// Per agent, the index of its newest sample.
    reached: Vec<Option<u64>>,
    /// Kept samples waiting for every agent to reach their index, by (k, t, agent).
    window: BTreeMap<(u64, i64, u32), Logged<R>>,
    last_row: Option<(u64, i64, u32)>,
    /// Rows gather in a buffer of their own: a row is many small writes.
    trajectories: TrajectoryWriter<BufWriter<StreamFile>, R>,
    series: RecordSeries<R>,
    /// Samples that came before one already written.
    late_samples: u64,
    /// Samples of agents the run does not have.
    unknown_agents: u64,
}

impl<R: Record> RecordStream<R> {
    /// `trajectories.csv` in `dir` (created if missing) with its header, and the series
    /// of the `charted` columns; `last_k` per agent the index of its last sample.
    pub fn new(
        dir: &Path,
        decimate: u64,
        last_k: Vec<Option<u64>>,
        charted: &[&str],
    ) -> Result<Self, OutputError> {
        let file = StreamFile::create(dir, files::TRAJECTORIES_CSV);
        Ok(RecordStream {
            decimate: decimate.max(1),
            end_k: last_k.iter().flatten().copied().min(),
            reached: vec![None; last_k.len()],
            last_k,
            window: BTreeMap::new(),
            last_row: None,
            trajectories: TrajectoryWriter::new(
                BufWriter::with_capacity(1 << 16, file),
                R::COLUMNS,
                0,
            )?,
            series: RecordSeries::new(charted)?,
            late_samples: 0,
            unknown_agents: 0,
        })
    }

    /// One sample, in (time, agent) order.
    pub fn sample(&mut self, s: &Logged<R>) {
        let a = s.agent as usize;
        if a >= self.reached.len() {
            self.unknown_agents += 1;
            return;
        }
        self.reached[a] = Some(s.k);
        let kept = s.k.is_multiple_of(self.decimate) || self.last_k[a] == Some(s.k);
        if kept && self.end_k.is_some_and(|end| s.k <= end) {
            self.window.insert((s.k, s.t_ns, s.agent), *s);
        }
        self.write_reached();
    }

    /// Writes the kept samples of every index all agents have reached.
    fn write_reached(&mut self) {
        let all_reached = (self.last_k.iter().zip(&self.reached))
            .filter(|(last, _)| last.is_some())
            .map(|(_, r)| *r)
            .min()
            .flatten();
        let Some(all_reached) = all_reached else {
            return;
        };
        while let Some(entry) = self.window.first_entry() {
            if entry.key().0 > all_reached {
                break;
            }
            let s = entry.remove();
            self.write_row(&s);
        }
    }

    fn write_row(&mut self, s: &Logged<R>) {
        let key = (s.k, s.t_ns, s.agent);
        if self.last_row.is_some_and(|l| key < l) {
            self.late_samples += 1;
        }
        self.last_row = Some(key);
        // The writer is a StreamFile: an error is kept there for `finish`.
        let _ = self.trajectories.push(s);
        self.series.push(s);
    }

    /// Writes what is left and closes the file; the chart series per charted column,
    /// and the failure of the file if it failed or records out of order changed it.
    pub fn finish(mut self, dir: &Path) -> (Vec<(&'static str, Vec<Series>)>, Option<FileFailure>) {
        while let Some((_, s)) = self.window.pop_first() {
            self.write_row(&s);
        }
        let closed = (self.trajectories.finish().map_err(|e| e.to_string()))
            .and_then(|w| w.into_inner().map_err(|e| e.error().to_string()))
            .and_then(StreamFile::finish)
            .err();
        let said = |count: u64, what: &str| (count > 0).then(|| format!("{count} {what}"));
        let broken = said(
            self.late_samples,
            "samples came out of (index, time, agent) order",
        )
        .or(said(
            self.unknown_agents,
            "records of agents the run does not have were left out",
        ));
        let failure = closed
            .into_iter()
            .chain(broken)
            .reduce(|a, b| format!("{a}; {b}"))
            .map(|message| FileFailure {
                path: dir.join(files::TRAJECTORIES_CSV),
                message,
            });
        (self.series.finish(), failure)
    }
}

#[cfg(test)]
mod tests {
    use agents::agent::Value;
    use agents::runner::Timing;

    use super::*;

    #[derive(Clone, Copy, Debug)]
    struct Rec(f64);

    impl Record for Rec {
        const COLUMNS: &'static [&'static str] = &["x"];
        fn values(&self, out: &mut impl FnMut(Value)) {
            out(Value::Float(self.0));
        }
    }

    const T: i64 = 10;

    fn sample(agent: u32, k: u64) -> Logged<Rec> {
        Logged {
            agent,
            k,
            t_ns: k as i64 * T + i64::from(agent),
            timing: Timing::default(),
            record: Rec(k as f64),
        }
    }

    #[test]
    fn rows_keep_every_nth_index_and_the_last_and_name_strangers_as_a_failure() {
        let dir = std::env::temp_dir().join(format!("record-stream-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let mut stream = RecordStream::<Rec>::new(&dir, 2, vec![Some(3), Some(3)], &["x"]).unwrap();
        for k in 0..4 {
            for a in 0..2 {
                stream.sample(&sample(a, k));
            }
        }
        stream.sample(&sample(7, 4));
        let (series, failure) = stream.finish(&dir);
        assert_eq!(
            failure.map(|f| f.message),
            Some("1 records of agents the run does not have were left out".to_string())
        );
        // k = 0, 2 and the last, 3, of each agent.
        let rows = std::fs::read_to_string(dir.join(files::TRAJECTORIES_CSV)).unwrap();
        let ks: Vec<&str> = rows
            .lines()
            .skip(1)
            .map(|l| l.rsplit(',').next().unwrap())
            .collect();
        assert_eq!(ks, ["0", "0", "2", "2", "3", "3"]);
        assert_eq!(series.len(), 1);
        assert_eq!(series[0].1.len(), 2, "one series per agent");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
