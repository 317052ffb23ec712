//! Any model's run files written while the virtual-time simulator runs, in bounded memory:
//! [`ModelStream`] is a [`Sink`] of the one sample loop that streams `trajectories.csv`
//! (every column of the model's record), `packets.csv` and `events.csv` as the records
//! come, gathers the histograms of `metrics.csv`, `histograms.hlog` and the run part of
//! `summary.json` one record at a time, and thins each chart series of `report.html` while
//! it streams ([`RecordSeries`]). Its memory is the histograms, the chart points (at most
//! [`crate::model_output::CHART_POINTS`] per column and agent), a window of samples of the
//! index the agents are at and of packets younger than [`ModelStreamSetup::lag_ns`].
//!
//! The files are those [`crate::model_run::write_run_files`] and a
//! [`TrajectoryWriter`] of the records held whole write (the held path of the executor's
//! generic `simulate`), byte for byte, for records as the simulator makes them: samples
//! in (time, agent) order, each agent taking every index up to its last, and every packet
//! recorded within the lag after it was sent. A record that breaks this is counted and
//! named as a failure of the file it would have changed ([`Streamed::failures`]).
//!
//! `--decimate N` keeps the samples k = 0, N, 2N, ... and each agent's last in
//! `trajectories.csv` and the charts, as seed 001's stream does; the summary and the other
//! files use every sample.

use std::collections::BTreeMap;
use std::io::{BufWriter, Write as _};
use std::path::Path;

use agents::agent::Record;
use agents::run_records::{AgeRecord, PacketRecord};
use agents::runner::{Logged, Sink};

use crate::files;
use crate::model_output::{OutputError, RecordSeries, TrajectoryWriter};
use crate::model_run::{AgentStats, RunHead, RunSection, finish_run_files};
use crate::plot::Series;
use crate::stream::StreamFile;
use crate::{FileFailure, ReportError};

/// What the stream must know before the first record.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelStreamSetup {
    /// Keep samples k = 0, N, 2N, ... and each agent's last (at least 1).
    pub decimate: u64,
    /// Per agent, the index of its last sample (None: it takes none); `trajectories.csv`
    /// ends at the smallest of them, the last index every agent reaches.
    pub last_k: Vec<Option<u64>>,
    /// No packet is recorded later than this after it was sent, and no record is older
    /// than the newest sample instant minus this, ns.
    pub lag_ns: i64,
    /// The record columns `report.html` charts (names of [`Record::COLUMNS`]).
    pub charted: Vec<&'static str>,
    /// Write `trajectories.csv` (false: the model writes its own).
    pub trajectories: bool,
}

/// Records that broke the stream's order, by the file they would have changed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
struct Broken {
    /// Packets recorded more than the lag after they were sent.
    late_packets: u64,
    /// Samples before one already written to `trajectories.csv`.
    late_samples: u64,
    /// Timing events before one already written to `events.csv`.
    late_events: u64,
    /// Records of agents the run does not have.
    unknown_agents: u64,
}

/// A model's run files streamed from the records of a virtual-time run (see the module).
pub struct ModelStream<'a, R: Record> {
    head: RunHead<'a>,
    setup: ModelStreamSetup,
    /// The last index every agent reaches: samples above it are not in the trajectories.
    end_k: Option<u64>,
    stats: Vec<AgentStats>,
    /// Per agent, the index of its newest sample.
    reached: Vec<Option<u64>>,
    /// Kept samples waiting for every agent to reach their index, by (k, t, agent).
    window: BTreeMap<(u64, i64, u32), Logged<R>>,
    last_row: Option<(u64, i64, u32)>,
    /// Rows gather in a buffer of their own: a row is many small writes.
    trajectories: Option<TrajectoryWriter<BufWriter<StreamFile>, R>>,
    series: RecordSeries<R>,
    packets: BufWriter<StreamFile>,
    /// Packets not yet written, by (send instant, from, to, arrival).
    unsent: BTreeMap<(i64, u32, u32, u64), PacketRecord>,
    arrivals: u64,
    /// Packets sent before this are written, ns.
    closed_ns: i64,
    now_ns: i64,
    events: StreamFile,
    event_rows: u64,
    last_event: Option<(f64, u32)>,
    line: String,
    broken: Broken,
}

/// What a finished [`ModelStream`] hands back for `summary.json` and `report.html`.
pub struct Streamed {
    /// The run part of `summary.json` (`metrics.csv` and `histograms.hlog` are written).
    pub section: RunSection,
    /// Per charted column with points, one series per agent ([`RecordSeries::finish`]).
    pub series: Vec<(&'static str, Vec<Series>)>,
    /// The streamed files that could not be written, or that records out of order made
    /// differ from the records held whole.
    pub failures: Vec<FileFailure>,
}

impl<'a, R: Record> ModelStream<'a, R> {
    /// A stream into `dir` (created if missing), its files' headers written.
    pub fn new(
        dir: &Path,
        head: RunHead<'a>,
        setup: ModelStreamSetup,
    ) -> Result<Self, OutputError> {
        let n = head.agents.len();
        let series = RecordSeries::new(&setup.charted)?;
        let trajectories = setup
            .trajectories
            .then(|| {
                TrajectoryWriter::new(
                    BufWriter::with_capacity(
                        1 << 16,
                        StreamFile::create(dir, files::TRAJECTORIES_CSV),
                    ),
                    R::COLUMNS,
                    0,
                )
            })
            .transpose()?;
        let mut packets =
            BufWriter::with_capacity(1 << 16, StreamFile::create(dir, files::PACKETS_CSV));
        let mut events = StreamFile::create(dir, files::EVENTS_CSV);
        // A StreamFile keeps its first error for `finish`; writes never fail here.
        let _ = writeln!(packets, "{}", files::PACKETS_HEADER);
        let _ = writeln!(events, "{}", files::EVENTS_HEADER);
        Ok(ModelStream {
            stats: AgentStats::of_agents(&head, n),
            end_k: setup.last_k.iter().flatten().copied().min(),
            reached: vec![None; n],
            head,
            setup: ModelStreamSetup {
                decimate: setup.decimate.max(1),
                ..setup
            },
            window: BTreeMap::new(),
            last_row: None,
            trajectories,
            series,
            packets,
            unsent: BTreeMap::new(),
            arrivals: 0,
            closed_ns: i64::MIN,
            now_ns: i64::MIN,
            events,
            event_rows: 0,
            last_event: None,
            line: String::new(),
            broken: Broken::default(),
        })
    }

    /// The agent index of a record's agent, if the run has it.
    fn index(&mut self, agent: u32) -> Option<usize> {
        let a = agent as usize;
        if a < self.stats.len() {
            Some(a)
        } else {
            self.broken.unknown_agents += 1;
            None
        }
    }

    /// Whether sample `k` of agent `a` is kept: k = 0, N, 2N, ... and the agent's last.
    fn kept(&self, a: usize, k: u64) -> bool {
        k.is_multiple_of(self.setup.decimate)
            || self.setup.last_k.get(a).copied().flatten() == Some(k)
    }

    /// Writes the events of agent `a`'s newest sample to `events.csv`.
    fn write_events(&mut self, a: usize) {
        for e in self.stats[a].take_events() {
            let key = (e.t_s, e.agent);
            if self
                .last_event
                .is_some_and(|l| key.0.total_cmp(&l.0).then(key.1.cmp(&l.1)).is_lt())
            {
                self.broken.late_events += 1;
            }
            self.last_event = Some(key);
            self.line.clear();
            let _ = files::write_event_row(&mut self.line, &e);
            let _ = self.events.write_all(self.line.as_bytes());
            self.event_rows += 1;
        }
    }

    /// Writes the kept samples of every index all agents have reached.
    fn write_reached(&mut self) {
        let Some(&(first, _, _)) = self.window.keys().next() else {
            return;
        };
        let all_reached = self
            .setup
            .last_k
            .iter()
            .zip(&self.reached)
            .filter(|(last, _)| last.is_some())
            .map(|(_, r)| *r)
            .min()
            .flatten();
        let Some(all_reached) = all_reached else {
            return;
        };
        if first > all_reached {
            return;
        }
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
            self.broken.late_samples += 1;
        }
        self.last_row = Some(key);
        // The writer is a StreamFile: an error is kept there for `finish`.
        if let Some(t) = self.trajectories.as_mut() {
            let _ = t.push(s);
        }
        self.series.push(s);
    }

    /// Writes the packets sent before the newest instant minus the lag, in send order.
    fn write_packets_until(&mut self, until_ns: i64) {
        self.closed_ns = self.closed_ns.max(until_ns);
        while let Some(entry) = self.unsent.first_entry() {
            if entry.key().0 >= until_ns {
                break;
            }
            let p = entry.remove();
            let _ = files::write_packet_row(&mut self.packets, &crate::run::packet_row(&p));
        }
    }

    /// Writes what is left, closes the streamed files and writes `metrics.csv` and
    /// `histograms.hlog`; `model_files` are the files the model's part names.
    pub fn finish(mut self, dir: &Path, model_files: &[&str]) -> Result<Streamed, ReportError> {
        while let Some((_, s)) = self.window.pop_first() {
            self.write_row(&s);
        }
        self.write_packets_until(i64::MAX);
        while let Some((_, p)) = self.unsent.pop_first() {
            let _ = files::write_packet_row(&mut self.packets, &crate::run::packet_row(&p));
        }
        let b = self.broken;
        let mut failures = Vec::new();
        let mut close = |name: &str, file: Result<StreamFile, String>, broken: Option<String>| {
            let closed = file.and_then(StreamFile::finish).err();
            if let Some(message) = closed
                .into_iter()
                .chain(broken)
                .reduce(|a, b| format!("{a}; {b}"))
            {
                failures.push(FileFailure {
                    path: dir.join(name),
                    message,
                });
            }
        };
        let said = |count: u64, what: &str| (count > 0).then(|| format!("{count} {what}"));
        if let Some(trajectories) = self.trajectories {
            close(
                files::TRAJECTORIES_CSV,
                (trajectories.finish().map_err(|e| e.to_string()))
                    .and_then(|w| w.into_inner().map_err(|e| e.error().to_string())),
                said(
                    b.late_samples,
                    "samples came out of (index, time, agent) order",
                )
                .or(said(
                    b.unknown_agents,
                    "records of agents the run does not have were left out",
                )),
            );
        }
        close(
            files::PACKETS_CSV,
            (self.packets.into_inner()).map_err(|e| e.error().to_string()),
            said(
                b.late_packets,
                "packets were recorded later than the lag after they were sent",
            ),
        );
        close(
            files::EVENTS_CSV,
            Ok(self.events),
            said(b.late_events, "events came out of time order"),
        );
        let section = finish_run_files(dir, &self.head, &self.stats, self.event_rows, model_files)?;
        Ok(Streamed {
            section,
            series: self.series.finish(),
            failures,
        })
    }
}

impl<R: Record> Sink<R> for ModelStream<'_, R> {
    fn sample(&mut self, s: &Logged<R>) {
        let Some(a) = self.index(s.agent) else {
            return;
        };
        self.now_ns = self.now_ns.max(s.t_ns);
        self.reached[a] = Some(s.k);
        self.stats[a].sample(s);
        self.write_events(a);
        if self.kept(a, s.k) && self.end_k.is_some_and(|end| s.k <= end) {
            self.window.insert((s.k, s.t_ns, s.agent), *s);
        }
        self.write_reached();
        self.write_packets_until(self.now_ns.saturating_sub(self.setup.lag_ns));
    }

    fn packet(&mut self, p: &PacketRecord) {
        let Some(a) = self.index(p.to) else {
            return;
        };
        self.stats[a].packet(p);
        if p.send_ns < self.closed_ns {
            self.broken.late_packets += 1;
        }
        self.unsent
            .insert((p.send_ns, p.from, p.to, self.arrivals), *p);
        self.arrivals += 1;
    }

    fn age(&mut self, r: &AgeRecord) {
        if let Some(a) = self.index(r.to) {
            self.stats[a].age(r);
        }
    }
}

#[cfg(test)]
mod tests {
    use agents::agent::Value;
    use agents::run_records::{AgentInfo, PacketFate};
    use agents::runner::Timing;

    use super::*;
    use crate::meta::Machine;
    use crate::recorder::LateClasses;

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

    fn packet(from: u32, to: u32, send_ns: i64) -> PacketRecord {
        PacketRecord {
            from,
            to,
            sample_ns: send_ns,
            send_ns,
            recv_ns: send_ns + 1,
            visible_ns: send_ns + 1,
            fate: PacketFate::Delivered,
        }
    }

    #[test]
    fn records_out_of_order_are_written_and_named_as_failures_of_their_files() {
        let dir = std::env::temp_dir().join(format!("model-stream-{}", std::process::id()));
        let agents: Vec<AgentInfo> = (0..2)
            .map(|id| AgentInfo {
                id,
                depth: 0,
                horizon: 0,
                offset_ns: i64::from(id),
                core: None,
                pid: None,
                priority: None,
            })
            .collect();
        let head = RunHead {
            scenario: "s",
            model: "m",
            plant_clock: "virtual",
            period_ns: T,
            duration_ns: 4 * T,
            late_classes: LateClasses::for_period(T as u64),
            bound_ns: 2 * T,
            seed: 1,
            agents: &agents,
            machine: Machine::detect(vec![], None),
        };
        let setup = ModelStreamSetup {
            decimate: 2,
            last_k: vec![Some(3), Some(3)],
            lag_ns: 2 * T,
            charted: vec!["x"],
            trajectories: true,
        };
        let mut stream = ModelStream::<Rec>::new(&dir, head, setup).unwrap();
        for k in 0..4 {
            for a in 0..2 {
                stream.packet(&packet(1 - a, a, k as i64 * T));
                stream.sample(&sample(a, k));
            }
        }
        // Sent at 0, recorded after the stream wrote what was sent before 11.
        stream.packet(&packet(1, 0, 0));
        stream.sample(&sample(7, 4));
        let streamed = stream.finish(&dir, &[]).unwrap();
        let failed: Vec<(String, &str)> = streamed
            .failures
            .iter()
            .map(|f| {
                let name = f.path.file_name().unwrap().to_string_lossy().into_owned();
                (name, f.message.as_str())
            })
            .collect();
        assert_eq!(
            failed,
            [
                (
                    "trajectories.csv".to_string(),
                    "1 records of agents the run does not have were left out"
                ),
                (
                    "packets.csv".to_string(),
                    "1 packets were recorded later than the lag after they were sent"
                )
            ]
        );
        // k = 0, 2 and the last, 3, of each agent; the summary counts every sample.
        let rows = std::fs::read_to_string(dir.join(files::TRAJECTORIES_CSV)).unwrap();
        let ks: Vec<&str> = rows
            .lines()
            .skip(1)
            .map(|l| l.rsplit(',').next().unwrap())
            .collect();
        assert_eq!(ks, ["0", "0", "2", "2", "3", "3"]);
        assert_eq!(streamed.section.totals.samples, 8);
        let packets = std::fs::read_to_string(dir.join(files::PACKETS_CSV)).unwrap();
        assert_eq!(packets.lines().count(), 1 + 9, "every packet is written");
        assert_eq!(streamed.series.len(), 1);
        assert_eq!(streamed.series[0].1.len(), 2, "one series per agent");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
