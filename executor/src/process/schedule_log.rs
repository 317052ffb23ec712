//! The schedule an agent process records for `phalanx replay` ([`agents::replay`] has
//! the format): `<stem>.schedule`, beside the incarnation's other record logs, through
//! the same crash-proof ring ([`crate::agent_log`]) that the flusher thread empties. One
//! row per sample, pushed whole after the sample: a copy into the mapped ring and a
//! counter store, no system call.

use std::path::{Path, PathBuf};

use agents::agent::Model;
use agents::replay::{Header, Incarnation, ROW_WORDS, Row, SATURATED, row_words};
use agents::runner::Logged;

use crate::agent_log::{LogReader, RecordLog, Ring};
use crate::exit::BadInput;

/// The schedule of the incarnation whose record logs are `stem.*`.
pub fn path(stem: &Path) -> PathBuf {
    let mut p = stem.as_os_str().to_owned();
    p.push(".schedule");
    PathBuf::from(p)
}

/// The writing side, owned by the agent's record sink.
pub struct ScheduleLog {
    log: RecordLog<u32>,
    /// The row of the sample in progress (its timing comes with its record, its packets
    /// from the transport after the sample).
    row: Row,
    words: Vec<u32>,
    /// Rows that did not fit the ring (0 in a healthy run).
    pub lost: u64,
}

impl ScheduleLog {
    /// Creates `stem.schedule` with a ring of `rows` rows and writes `header` into it.
    pub fn create(stem: &Path, header: &Header, rows: usize) -> anyhow::Result<ScheduleLog> {
        let head = header.words();
        let row = ROW_WORDS + header.neighbours as usize;
        let mut log = RecordLog::create(&path(stem), head.len() + rows * row)?;
        anyhow::ensure!(log.push_all(&head), "the schedule's header fits its ring");
        Ok(ScheduleLog {
            log,
            row: Row {
                k: 0,
                lateness_ns: 0,
                compute_wall_ns: 0,
                body_hash: 0,
            },
            words: vec![0; row],
            lost: 0,
        })
    }

    /// The ring, for the flusher.
    pub fn ring(&self) -> std::sync::Arc<Ring> {
        self.log.ring()
    }

    /// The timing of the sample `logged` records: its row's first part.
    pub fn sampled<R>(&mut self, logged: &Logged<R>) {
        let t = &logged.timing;
        self.row.k = logged.k;
        self.row.lateness_ns = t.lateness_ns;
        self.row.compute_wall_ns = u32::try_from(t.compute_wall_ns).unwrap_or(SATURATED);
    }

    /// Completes the sample's row with the packets its step read (per slot, the sender's
    /// sample index) and its body's hash, and appends it.
    pub fn row(&mut self, used: &[Option<u64>], body_hash: u32) {
        self.row.body_hash = body_hash;
        row_words(&self.row, used, &mut self.words);
        self.lost += u64::from(!self.log.push_all(&self.words));
    }
}

/// The header of agent `id`'s incarnation starting at `start_k` (resumed from its body
/// of sample `resumed_from`), for model `M` with offset `offset_ns`.
pub fn header<M: Model>(
    model: &M,
    id: usize,
    offset_ns: i64,
    (start_k, resumed_from): (u64, Option<u64>),
) -> Header {
    Header {
        version: agents::replay::VERSION,
        agent: id as u32,
        neighbours: model.neighbours(id).len() as u32,
        period_ns: model.period_ns(),
        offset_ns,
        start_k,
        resumed_from,
        model: M::NAME.into(),
    }
}

/// Reads the schedule of the incarnation `stem`; what is wrong with it is bad input
/// naming the file.
pub fn read(stem: &Path) -> anyhow::Result<Incarnation> {
    let file = path(stem);
    let bad = |why: String| anyhow::Error::new(BadInput(format!("{}: {why}", file.display())));
    if !file.exists() {
        return Err(bad(
            "missing: the run was made by a Phalanx without schedules (before `phalanx replay`), or the file was removed; make the run again to replay it".into(),
        ));
    }
    let reader = LogReader::<u32>::open(&file).map_err(|e| bad(format!("{e:#}")))?;
    let words: Vec<u32> = reader
        .collect::<anyhow::Result<_>>()
        .map_err(|e| bad(format!("{e:#}")))?;
    Incarnation::parse(&words).map_err(|e| bad(e.to_string()))
}
