//! What the agents of a run left on disk, read back in time order with bounded memory.
//!
//! Every agent incarnation leaves crash-proof record logs (`agents/agent-<i>.<n>.samples`,
//! `.packets`, `.ages`) and, at a clean exit, its exit file (`.info`). [`RunLogs`] holds
//! where they are; [`RunLogs::merge`] reads every log at once, a chunk at a time, and
//! hands the records on in time order across agents (a k-way merge), with the releases
//! each agent skipped filled in between its samples. So the launcher, and `phalanx report`
//! of a dead run, stream what they merge into the run's files as `simulate` streams the
//! simulator's records: their memory does not grow with the run's length.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::path::{Path, PathBuf};

use agents::run_records::{AgeRecord, PacketRecord, Timed};

use crate::agent_file::log_paths;
use crate::agent_file::{AgentFile, read_agent_file};
use crate::agent_log::LogReader;
use latency_tools::run::packet_time;

/// What one agent left: its incarnations' record-log stems (`agents/agent-<i>.<n>`), in
/// order, and the exit file of its last incarnation (None: it left none, e.g. killed).
#[derive(Clone, Debug, Default)]
pub struct AgentLogs {
    pub stems: Vec<PathBuf>,
    pub file: Option<AgentFile>,
}

impl AgentLogs {
    /// The logs of the incarnations `stems`, in order, with the last one's exit file.
    pub fn of(stems: Vec<PathBuf>) -> AgentLogs {
        let file = stems
            .last()
            .and_then(|s| read_agent_file(&log_paths(s)[3]).ok());
        AgentLogs { stems, file }
    }

    /// How many times the agent was restarted.
    pub fn restarts(&self) -> u32 {
        self.stems.len().saturating_sub(1) as u32
    }
}

/// One record of the merged stream.
#[derive(Clone, Copy, Debug)]
pub enum Merged<'a, S> {
    /// A sample, of the agent's incarnation `incarnation` (from 0).
    Sample {
        incarnation: usize,
        sample: &'a S,
    },
    /// A release the agent skipped (its wake-up came after the next release), filled in
    /// between two of its samples as the held records are ([`latency_tools::run::skipped_releases`]).
    Skipped {
        agent: u32,
        release_ns: i64,
        lateness_ns: i64,
    },
    Packet(&'a PacketRecord),
    Age(&'a AgeRecord),
}

/// Where one agent's sample logs end: its first and last sample.
#[derive(Clone, Copy, Debug)]
pub struct SampleEnds<S> {
    pub first: S,
    pub last: S,
}

/// The earliest and latest sample instant of any agent's `ends`, ns since t0 ((0, 0)
/// when no agent took a sample).
pub fn extent<S: Timed>(ends: &[Option<SampleEnds<S>>]) -> (i64, i64) {
    ends.iter()
        .flatten()
        .fold(None, |e: Option<(i64, i64)>, a| {
            let (lo, hi) = (a.first.t_ns(), a.last.t_ns());
            Some(e.map_or((lo, hi), |(l, h)| (l.min(lo), h.max(hi))))
        })
        .unwrap_or((0, 0))
}

/// The record logs of every agent of a run, in agent order.
#[derive(Clone, Debug, Default)]
pub struct RunLogs {
    pub agents: Vec<AgentLogs>,
}

impl RunLogs {
    /// Per agent, how many times it was restarted.
    pub fn restarts(&self) -> Vec<u32> {
        self.agents.iter().map(AgentLogs::restarts).collect()
    }

    /// Per agent, its last incarnation (from 0).
    pub fn last_incarnations(&self) -> Vec<usize> {
        (self.agents.iter())
            .map(|a| a.stems.len().saturating_sub(1))
            .collect()
    }

    /// Per agent, the exit file of its last incarnation.
    pub fn files(&self) -> Vec<Option<AgentFile>> {
        self.agents.iter().map(|a| a.file.clone()).collect()
    }

    /// Per agent, its first and last sample (None: it logged none), read from the ends
    /// of its logs; and what could not be read.
    pub fn sample_ends<S: Timed>(&self) -> (Vec<Option<SampleEnds<S>>>, Vec<String>) {
        let mut failures = Vec::new();
        let ends = self
            .agents
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let mut first = None;
                let mut last = None;
                for stem in &a.stems {
                    match ends_of::<S>(&log_paths(stem)[0]) {
                        Ok(Some((f, l))) => {
                            first = first.or(Some(f));
                            last = Some(l);
                        }
                        Ok(None) => {}
                        Err(e) => failures.push(unreadable(i, stem, &e)),
                    }
                }
                Some(SampleEnds {
                    first: first?,
                    last: last?,
                })
            })
            .collect();
        (ends, failures)
    }

    /// How far the merged stream may run behind what it has shown, ns: the latest any
    /// logged packet became visible (or was received) after it was sent, plus how far the
    /// packets of one receiver's log run behind each other in the merge's order (a
    /// dropped packet enters at its sending). A stream writer waits about twice this
    /// before it writes what can no longer change.
    pub fn packet_lag_ns(&self) -> i64 {
        let (mut transit, mut disorder) = (0i64, 0i64);
        for a in &self.agents {
            let mut newest = i64::MIN;
            for stem in &a.stems {
                let Ok(reader) = LogReader::<PacketRecord>::open(&log_paths(stem)[1]) else {
                    continue;
                };
                for p in reader.map_while(Result::ok) {
                    let key = packet_time(&p);
                    newest = newest.max(key);
                    transit = transit.max(p.visible_ns.max(p.recv_ns).saturating_sub(p.send_ns));
                    disorder = disorder.max(newest - key);
                }
            }
        }
        transit.saturating_add(disorder)
    }

    /// How long a stream writer of the merged logs waits before it writes what can no
    /// longer change: twice how far they may run behind ([`Self::packet_lag_ns`], at
    /// least the delay bound `bound_ns`: a packet shown at its visibility moves the
    /// writer's clock ahead by up to that much, and the next record may be as far behind),
    /// and two periods.
    pub fn stream_lag_ns(&self, period_ns: i64, bound_ns: i64) -> i64 {
        2 * self.packet_lag_ns().max(bound_ns) + 2 * period_ns
    }

    /// Hands every record of every agent to `visit` in time order (planned release of a
    /// sample or skipped release, reception of a packet (sending, if dropped), sample
    /// instant of an age; ties by agent), a chunk of each log at a time. With
    /// `fill_skipped` (a real clock), the releases an agent skipped between two of its
    /// samples come in between them. Returns what could not be read, by agent and file;
    /// the rest is merged all the same.
    pub fn merge<S: Timed>(
        &self,
        period_ns: i64,
        fill_skipped: bool,
        mut visit: impl FnMut(Merged<'_, S>),
    ) -> Vec<String> {
        let mut failures = Vec::new();
        let mut cursors: Vec<Cursor<S>> = Vec::with_capacity(3 * self.agents.len());
        for (i, a) in self.agents.iter().enumerate() {
            let stems = || a.stems.clone();
            cursors.push(Cursor::Samples(SampleCursor::new(
                Chain::new(i, stems(), 0),
                period_ns,
                fill_skipped,
            )));
            cursors.push(Cursor::Packets(Chain::new(i, stems(), 1), None));
            cursors.push(Cursor::Ages(Chain::new(i, stems(), 2), None));
        }
        let mut heap = BinaryHeap::new();
        for (c, cursor) in cursors.iter_mut().enumerate() {
            if let Some(key) = cursor.advance(&mut failures) {
                heap.push(Reverse((key, c)));
            }
        }
        while let Some(Reverse((_, c))) = heap.pop() {
            cursors[c].visit(&mut visit);
            if let Some(key) = cursors[c].advance(&mut failures) {
                heap.push(Reverse((key, c)));
            }
        }
        failures
    }
}

/// A record's place in the merged stream: its instant, then its kind (samples and
/// skipped releases, packets, ages), then its agent.
type Key = (i64, u8, u32);

fn unreadable(agent: usize, stem: &Path, e: &anyhow::Error) -> String {
    format!(
        "agent {agent}: records of {} unreadable: {e:#}",
        stem.display()
    )
}

/// The first and last record of the log at `path` (None: it holds none).
fn ends_of<S: Copy>(path: &Path) -> anyhow::Result<Option<(S, S)>> {
    let mut reader = LogReader::<S>::open(path)?;
    let Some(last) = reader.last_record()? else {
        return Ok(None);
    };
    let first = reader.next().transpose()?.unwrap_or(last);
    Ok(Some((first, last)))
}

/// One kind of log of one agent over its incarnations, read in order.
struct Chain<T> {
    agent: usize,
    stems: std::vec::IntoIter<PathBuf>,
    /// Which of [`log_paths`] (0 samples, 1 packets, 2 ages).
    which: usize,
    reader: Option<LogReader<T>>,
    /// The incarnation `reader` reads.
    incarnation: usize,
    started: usize,
}

impl<T: Copy> Chain<T> {
    fn new(agent: usize, stems: Vec<PathBuf>, which: usize) -> Chain<T> {
        Chain {
            agent,
            stems: stems.into_iter(),
            which,
            reader: None,
            incarnation: 0,
            started: 0,
        }
    }

    /// The next record and its incarnation; a log that cannot be read is named in
    /// `failures` and the next incarnation's is read.
    fn next(&mut self, failures: &mut Vec<String>) -> Option<(usize, T)> {
        loop {
            if let Some(reader) = &mut self.reader {
                match reader.next() {
                    Some(Ok(r)) => return Some((self.incarnation, r)),
                    Some(Err(e)) => {
                        failures.push(format!("agent {}: {e:#}", self.agent));
                        self.reader = None;
                    }
                    None => self.reader = None,
                }
            }
            let stem = self.stems.next()?;
            self.incarnation = self.started;
            self.started += 1;
            match LogReader::open(&log_paths(&stem)[self.which]) {
                Ok(r) => self.reader = Some(r),
                Err(e) => failures.push(unreadable(self.agent, &stem, &e)),
            }
        }
    }
}

/// An agent's samples, with the releases it skipped between them.
struct SampleCursor<S> {
    chain: Chain<S>,
    period_ns: i64,
    fill_skipped: bool,
    /// The last sample handed on: `(k, t_ns)`.
    prev: Option<(u64, i64)>,
    /// The next sample, once read, and the skipped releases before it still to hand on.
    next: Option<(usize, S)>,
    gap: std::vec::IntoIter<(i64, i64)>,
    /// What [`Cursor::visit`] hands on next.
    head: Option<SampleHead<S>>,
}

#[derive(Clone, Copy)]
enum SampleHead<S> {
    Sample(usize, S),
    Skipped(i64, i64),
}

impl<S: Timed> SampleCursor<S> {
    fn new(chain: Chain<S>, period_ns: i64, fill_skipped: bool) -> Self {
        SampleCursor {
            chain,
            period_ns,
            fill_skipped,
            prev: None,
            next: None,
            gap: Vec::new().into_iter(),
            head: None,
        }
    }

    /// Moves to the next item: a skipped release of the gap before the next sample, or
    /// the sample itself; returns its key.
    fn advance(&mut self, failures: &mut Vec<String>) -> Option<Key> {
        let agent = self.chain.agent as u32;
        if let Some((release, lateness)) = self.gap.next() {
            self.head = Some(SampleHead::Skipped(release, lateness));
            return Some((release, 0, agent));
        }
        if self.next.is_none() {
            self.next = self.chain.next(failures);
            if let (Some((_, s)), Some(prev), true) = (&self.next, self.prev, self.fill_skipped) {
                let wake = s.t_ns() + s.lateness_ns();
                let gap: Vec<(i64, i64)> =
                    latency_tools::run::skipped_releases(prev, s.k(), wake, self.period_ns)
                        .collect();
                if !gap.is_empty() {
                    self.gap = gap.into_iter();
                    return self.advance(failures);
                }
            }
        }
        let (incarnation, s) = self.next.take()?;
        self.prev = Some((s.k(), s.t_ns()));
        self.head = Some(SampleHead::Sample(incarnation, s));
        Some((s.t_ns(), 0, agent))
    }
}

/// One of the three streams of one agent, with the record it hands on next.
enum Cursor<S> {
    Samples(SampleCursor<S>),
    Packets(Chain<PacketRecord>, Option<PacketRecord>),
    Ages(Chain<AgeRecord>, Option<AgeRecord>),
}

impl<S: Timed> Cursor<S> {
    /// Reads the next record; returns its key (None: this stream is done).
    fn advance(&mut self, failures: &mut Vec<String>) -> Option<Key> {
        match self {
            Cursor::Samples(c) => c.advance(failures),
            Cursor::Packets(chain, head) => {
                *head = chain.next(failures).map(|(_, p)| p);
                head.as_ref().map(|p| (packet_time(p), 1, p.to))
            }
            Cursor::Ages(chain, head) => {
                *head = chain.next(failures).map(|(_, a)| a);
                head.as_ref().map(|a| (a.t_ns, 2, a.to))
            }
        }
    }

    /// Hands the record read last on to `visit`.
    fn visit(&self, visit: &mut impl FnMut(Merged<'_, S>)) {
        match self {
            Cursor::Samples(c) => match &c.head {
                Some(SampleHead::Sample(incarnation, sample)) => visit(Merged::Sample {
                    incarnation: *incarnation,
                    sample,
                }),
                Some(SampleHead::Skipped(release_ns, lateness_ns)) => visit(Merged::Skipped {
                    agent: c.chain.agent as u32,
                    release_ns: *release_ns,
                    lateness_ns: *lateness_ns,
                }),
                None => {}
            },
            Cursor::Packets(_, Some(p)) => visit(Merged::Packet(p)),
            Cursor::Ages(_, Some(a)) => visit(Merged::Age(a)),
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent_log::RecordLog;
    use agents::run_records::{PacketFate, SampleRecord};

    const T: i64 = 10_000_000;

    fn sample(agent: u32, k: u64, lateness_ns: i64) -> SampleRecord {
        let logged = agents::runner::Logged {
            agent,
            k,
            t_ns: k as i64 * T + i64::from(agent) * 1000,
            timing: agents::runner::Timing {
                lateness_ns,
                ..Default::default()
            },
            record: (),
        };
        latency_tools::run_section::timing_shell(&logged, false)
    }

    fn packet(from: u32, to: u32, send_ns: i64, fate: PacketFate) -> PacketRecord {
        PacketRecord {
            from,
            to,
            sample_ns: send_ns,
            send_ns,
            recv_ns: send_ns + 1000,
            visible_ns: send_ns + 3 * T,
            fate,
        }
    }

    /// Writes one incarnation's logs at `stem` (each written and flushed, as a clean exit
    /// leaves them; the last `unflushed` samples only in the ring, as a kill leaves them).
    fn incarnation(
        stem: &Path,
        samples: &[SampleRecord],
        packets: &[PacketRecord],
        unflushed: usize,
    ) {
        let [s, p, a, _] = log_paths(stem);
        let mut log = RecordLog::<SampleRecord>::create(&s, 64).unwrap();
        for (i, r) in samples.iter().enumerate() {
            assert!(log.push(*r));
            if i + unflushed + 1 == samples.len() {
                log.ring().flush().unwrap();
            }
        }
        std::mem::forget(log.ring());
        let mut plog = RecordLog::<PacketRecord>::create(&p, 64).unwrap();
        packets.iter().for_each(|r| assert!(plog.push(*r)));
        plog.ring().flush().unwrap();
        let alog = RecordLog::<AgeRecord>::create(&a, 4).unwrap();
        alog.ring().flush().unwrap();
    }

    #[test]
    fn every_agents_records_come_in_time_order_with_skipped_releases_between_incarnations() {
        let dir = std::env::temp_dir().join(format!("phalanx-run-logs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let stem = |a: u32, n: u32| dir.join(format!("agent-{a}.{n}"));
        // Agent 0 ran samples 0..3, was killed (its last two samples only in the ring),
        // and its restart resumed at 6, woken 2 ms late: releases 3, 4, 5 were skipped.
        let first: Vec<_> = (0..3).map(|k| sample(0, k, 0)).collect();
        incarnation(&stem(0, 0), &first, &[], 2);
        incarnation(
            &stem(0, 1),
            &[sample(0, 6, 2_000_000), sample(0, 7, 0)],
            &[],
            0,
        );
        let from_0 = [
            packet(0, 1, 0, PacketFate::Delivered),
            packet(0, 1, T, PacketFate::Dropped),
        ];
        let second: Vec<_> = (0..8).map(|k| sample(1, k, 0)).collect();
        incarnation(&stem(1, 0), &second, &from_0, 0);
        let logs = RunLogs {
            agents: vec![
                AgentLogs::of(vec![stem(0, 0), stem(0, 1)]),
                AgentLogs::of(vec![stem(1, 0)]),
            ],
        };
        assert_eq!(logs.restarts(), [1, 0]);
        let (ends, failures) = logs.sample_ends::<SampleRecord>();
        assert!(failures.is_empty(), "{failures:?}");
        let ends: Vec<(u64, u64)> = ends
            .iter()
            .map(|e| e.map(|e| (e.first.k, e.last.k)).unwrap())
            .collect();
        assert_eq!(ends, [(0, 7), (0, 7)]);
        // The delivered packet became visible 3 T after it was sent.
        assert_eq!(logs.packet_lag_ns(), 3 * T);

        let mut seen = Vec::new();
        let failures = logs.merge::<SampleRecord>(T, true, |m| {
            seen.push(match m {
                Merged::Sample {
                    incarnation,
                    sample,
                } => (
                    sample.t_ns,
                    format!("s{}.{}@{incarnation}", sample.agent, sample.k),
                ),
                Merged::Skipped {
                    agent,
                    release_ns,
                    lateness_ns,
                } => {
                    let wake = 6 * T + 2_000_000;
                    assert_eq!(release_ns + lateness_ns, wake);
                    (release_ns, format!("skip{agent}"))
                }
                Merged::Packet(p) => (packet_time(p), format!("p{}>{}", p.from, p.to)),
                Merged::Age(a) => (a.t_ns, format!("a{}", a.to)),
            })
        });
        assert!(failures.is_empty(), "{failures:?}");
        assert!(seen.windows(2).all(|w| w[0].0 <= w[1].0), "{seen:?}");
        let names: Vec<&str> = seen.iter().map(|(_, n)| n.as_str()).collect();
        assert_eq!(&names[..4], ["s0.0@0", "s1.0@0", "p0>1", "s0.1@0"]);
        assert_eq!(names.iter().filter(|n| **n == "skip0").count(), 3);
        assert!(names.contains(&"s0.6@1") && names.contains(&"s0.7@1"));
        assert_eq!(names.iter().filter(|n| n.starts_with("s1.")).count(), 8);
        // Without a real clock nothing is filled in.
        let mut skipped = 0;
        logs.merge::<SampleRecord>(T, false, |m| {
            skipped += matches!(m, Merged::Skipped { .. }) as u32
        });
        assert_eq!(skipped, 0);
        // A log that cannot be read is named, and the others still merge.
        std::fs::write(log_paths(&stem(0, 1))[0].clone(), b"not a log").unwrap();
        let mut samples = 0;
        let failures = logs.merge::<SampleRecord>(T, true, |m| {
            samples += matches!(m, Merged::Sample { .. }) as u32
        });
        assert_eq!(samples, 3 + 8);
        assert!(
            failures.len() == 1 && failures[0].contains("agent-0.1"),
            "{failures:?}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
