//! A run's schedule, and the formation re-executed on it in virtual time.
//!
//! An agent is a pure function of its releases and of which packets it held when it
//! sampled (STYLE: the control code is pure in state, received packets and time). So an
//! agent process records, per sample, only what its loop consumed from outside: the
//! release's lateness, the publish instant (the wall-clock plant holds the input from
//! it), and for every neighbour slot which packet it used, named by the sender's sample
//! index k (a restarted agent keeps its k, so the name is unambiguous across restarts),
//! or none. The packets' bytes are not stored: [`replay`] runs every agent together
//! through the one sample loop ([`Runner::sample`]) and regenerates them, and a hash
//! of each published body checks that it regenerated the same bytes.
//!
//! # Format, version [`VERSION`]
//! A stream of little-endian `u32` words (an agent process pushes them through its
//! crash-proof record log, a whole row at a time, so a killed agent leaves whole rows).
//! The header: [`MAGIC`] (2 words), the version, the agent, its neighbour count, its
//! period T (ns, 2 words), its offset eps_i (ns, 2 words), the first sample k of this
//! incarnation (2 words), the sample index of the body it resumed from plus one (2
//! words, 0: started fresh), the length of the model's name in bytes, then the name
//! padded with zeros to whole words. Then one row per sample, `6 + neighbours` words:
//! k (2 words), lateness ns (i64, 2 words), publish minus wake-up ns (u32; [`SATURATED`]:
//! 4.29 s or more), the body's hash ([`body_hash`]), and per neighbour slot the distance
//! k - k_sender (i32; [`NO_PACKET`]: none held; [`TOO_FAR`]: beyond an i32).
//!
//! Version 2 hashes only the used parts of a body ([`Body::content_ranges`]); version 1
//! hashed its whole valid prefix, so a version-1 schedule is refused, not judged diverged.

use std::cell::Cell;
use std::collections::HashMap;
use std::convert::Infallible;

use crate::agent::{Body, Model, Stamped, boxed_zeroed};
use crate::instrument::CpuClock;
use crate::run_records::PacketRecord;
use crate::runner::{Clock, Runner, RunnerConfig, Sink, Stamp, Transport, with_newest};

/// "PHXR", "PLAY": the first two words of a schedule.
pub const MAGIC: [u32; 2] = [0x5248_5850, 0x5941_4c50];
/// The format this build writes and reads.
pub const VERSION: u32 = 2;
/// A slot that held no packet.
pub const NO_PACKET: i32 = i32::MIN;
/// A slot whose packet was more than 2^31 samples away (not named).
pub const TOO_FAR: i32 = i32::MIN + 1;
/// A publish 4.29 s or more after its wake-up: the instant is not recorded exactly.
pub const SATURATED: u32 = u32::MAX;
/// Words of a row before its slots.
pub const ROW_WORDS: usize = 6;

/// The fixed facts of one incarnation of one agent, at the head of its schedule.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Header {
    pub version: u32,
    pub agent: u32,
    pub neighbours: u32,
    pub period_ns: i64,
    pub offset_ns: i64,
    /// Its first sample.
    pub start_k: u64,
    /// The sample index of its own body it resumed from (a restarted agent).
    pub resumed_from: Option<u64>,
    /// The model's [`Model::NAME`].
    pub model: String,
}

fn split64(v: u64) -> [u32; 2] {
    [v as u32, (v >> 32) as u32]
}

fn join64(lo: u32, hi: u32) -> u64 {
    u64::from(lo) | (u64::from(hi) << 32)
}

impl Header {
    /// The header's words.
    pub fn words(&self) -> Vec<u32> {
        let mut w = MAGIC.to_vec();
        w.extend([self.version, self.agent, self.neighbours]);
        w.extend(split64(self.period_ns as u64));
        w.extend(split64(self.offset_ns as u64));
        w.extend(split64(self.start_k));
        w.extend(split64(self.resumed_from.map_or(0, |k| k + 1)));
        let name = self.model.as_bytes();
        w.push(name.len() as u32);
        w.extend(name.chunks(4).map(|c| {
            let mut b = [0u8; 4];
            b[..c.len()].copy_from_slice(c);
            u32::from_le_bytes(b)
        }));
        w
    }
}

/// One sample as the schedule recorded it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Row {
    pub k: u64,
    pub lateness_ns: i64,
    pub compute_wall_ns: u32,
    pub body_hash: u32,
}

/// The words of one row: `slots` holds, per neighbour slot, the sender's sample index
/// of the packet used (None: none held).
pub fn row_words(row: &Row, slots: &[Option<u64>], out: &mut [u32]) {
    debug_assert_eq!(out.len(), ROW_WORDS + slots.len());
    let [k0, k1] = split64(row.k);
    let [l0, l1] = split64(row.lateness_ns as u64);
    out[..ROW_WORDS].copy_from_slice(&[k0, k1, l0, l1, row.compute_wall_ns, row.body_hash]);
    for (w, s) in out[ROW_WORDS..].iter_mut().zip(slots) {
        let d = match s {
            None => NO_PACKET,
            Some(ks) => i32::try_from(row.k as i64 - *ks as i64)
                .ok()
                .filter(|d| *d > TOO_FAR)
                .unwrap_or(TOO_FAR),
        };
        *w = d as u32;
    }
}

/// A 32-bit hash of a body's content ([`Body::content_ranges`]): a replay regenerated the
/// same body when the hashes agree. The loop pays for this at every sample, so only the
/// used parts of a body's arrays are read, and each step takes 16 bytes into one
/// 64 x 64 -> 128-bit multiply (as wyhash does), in four independent lanes so that the
/// multiplies overlap. Each part's length goes into the hash, so parts cannot run together.
pub fn body_hash<B: Body>(body: &B) -> u32 {
    let n = body.valid_bytes().min(size_of::<B>());
    // SAFETY: `Body` promises its first `valid_bytes` bytes are initialised plain data;
    // every range is clamped to them below.
    let bytes = unsafe { std::slice::from_raw_parts((body as *const B).cast::<u8>(), n) };
    let mut lanes = [HASH_KEY[0], HASH_KEY[0], HASH_KEY[0] << 1, HASH_KEY[0] << 2];
    for r in body.content_ranges() {
        let (from, to) = (r.start.min(n), r.end.min(n));
        if from < to {
            lanes[0] ^= (to - from) as u64;
            absorb(&mut lanes, &bytes[from..to]);
        }
    }
    let mut last = [0u8; 16];
    let h = lanes.iter().fold(HASH_KEY[0], |h, &l| {
        last[..8].copy_from_slice(&l.to_le_bytes());
        hash_mix(h, &last)
    });
    (h ^ (h >> 32)) as u32
}

const HASH_KEY: [u64; 2] = [0xa076_1d64_78bd_642f, 0xe703_7ed1_a0b4_28db];

/// One 16-byte step of [`body_hash`].
#[inline(always)]
fn hash_mix(h: u64, c: &[u8]) -> u64 {
    let word = |c: &[u8]| u64::from_le_bytes(c[..8].try_into().expect("8 bytes"));
    let p = u128::from(h ^ word(c)) * u128::from(HASH_KEY[1] ^ word(&c[8..]));
    (p as u64) ^ ((p >> 64) as u64)
}

/// `bytes` into the four lanes, 64 at a time, the last block padded with zeros.
#[inline(always)]
fn absorb(lanes: &mut [u64; 4], bytes: &[u8]) {
    let mut blocks = bytes.chunks_exact(64);
    for block in &mut blocks {
        for (lane, c) in lanes.iter_mut().zip(block.chunks_exact(16)) {
            *lane = hash_mix(*lane, c);
        }
    }
    let rest = blocks.remainder();
    if !rest.is_empty() {
        let mut tail = [0u8; 64];
        tail[..rest.len()].copy_from_slice(rest);
        for (lane, c) in lanes.iter_mut().zip(tail.chunks_exact(16)) {
            *lane = hash_mix(*lane, c);
        }
    }
}

/// Why a schedule cannot be read. Each names what is wrong; the caller adds the file.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ScheduleError {
    #[error("it is empty (the agent wrote no header)")]
    Empty,
    #[error("it is not a schedule: it starts with {0:#010x} {1:#010x}, not the magic \"PHXRPLAY\"")]
    Magic(u32, u32),
    #[error(
        "it is format version {found}, this Phalanx reads version {VERSION}: replay it with the Phalanx that made the run"
    )]
    Version { found: u32 },
    #[error("it ends inside its header ({words} words)")]
    ShortHeader { words: usize },
    #[error("its model name is not UTF-8")]
    Name,
    #[error(
        "it ends inside a row: {rest} words after row {rows} (a row is {row} words): the file was cut or edited"
    )]
    CutRow {
        rows: usize,
        rest: usize,
        row: usize,
    },
    #[error("row {row} (sample {k}): slot {slot} names a packet more than 2^31 samples away")]
    TooFar { row: usize, k: u64, slot: usize },
    #[error("row {row}: sample {k} does not come after sample {before}")]
    Order { row: usize, k: u64, before: u64 },
}

/// One incarnation's schedule, read back.
#[derive(Clone, Debug, PartialEq)]
pub struct Incarnation {
    pub header: Header,
    pub rows: Vec<Row>,
    /// Per row, per slot, the sender's sample index used (`neighbours` entries a row).
    pub used: Vec<Option<u64>>,
}

impl Incarnation {
    /// Reads the words of a schedule, checking every row.
    pub fn parse(words: &[u32]) -> Result<Incarnation, ScheduleError> {
        let header = parse_header(words)?;
        let n = header.neighbours as usize;
        let name_words = header.model.len().div_ceil(4);
        let body = &words[14 + name_words..];
        let row = ROW_WORDS + n;
        if !body.len().is_multiple_of(row) {
            return Err(ScheduleError::CutRow {
                rows: body.len() / row,
                rest: body.len() % row,
                row,
            });
        }
        let mut rows = Vec::with_capacity(body.len() / row);
        let mut used = Vec::with_capacity(body.len() / row * n);
        for (i, w) in body.chunks_exact(row).enumerate() {
            let k = join64(w[0], w[1]);
            if let Some(before) = rows.last().map(|r: &Row| r.k)
                && k <= before
            {
                return Err(ScheduleError::Order { row: i, k, before });
            }
            rows.push(Row {
                k,
                lateness_ns: join64(w[2], w[3]) as i64,
                compute_wall_ns: w[4],
                body_hash: w[5],
            });
            for (slot, &d) in w[ROW_WORDS..].iter().enumerate() {
                used.push(match d as i32 {
                    NO_PACKET => None,
                    TOO_FAR => return Err(ScheduleError::TooFar { row: i, k, slot }),
                    d => Some((k as i64 - i64::from(d)) as u64),
                });
            }
        }
        Ok(Incarnation { header, rows, used })
    }

    /// The packets row `i` used, per slot.
    pub fn used(&self, i: usize) -> &[Option<u64>] {
        let n = self.header.neighbours as usize;
        &self.used[i * n..(i + 1) * n]
    }
}

fn parse_header(words: &[u32]) -> Result<Header, ScheduleError> {
    if words.is_empty() {
        return Err(ScheduleError::Empty);
    }
    if words.len() < 3 || words[..2] != MAGIC {
        let w = |i: usize| words.get(i).copied().unwrap_or(0);
        if words.len() >= 2 && words[..2] != MAGIC {
            return Err(ScheduleError::Magic(w(0), w(1)));
        }
        return Err(ScheduleError::ShortHeader { words: words.len() });
    }
    if words[2] != VERSION {
        return Err(ScheduleError::Version { found: words[2] });
    }
    let short = ScheduleError::ShortHeader { words: words.len() };
    if words.len() < 14 {
        return Err(short);
    }
    let len = words[13] as usize;
    let name_words = len.div_ceil(4);
    let name = words.get(14..14 + name_words).ok_or(short)?;
    let bytes: Vec<u8> = name
        .iter()
        .flat_map(|w| w.to_le_bytes())
        .take(len)
        .collect();
    let resumed = join64(words[11], words[12]);
    Ok(Header {
        version: words[2],
        agent: words[3],
        neighbours: words[4],
        period_ns: join64(words[5], words[6]) as i64,
        offset_ns: join64(words[7], words[8]) as i64,
        start_k: join64(words[9], words[10]),
        resumed_from: resumed.checked_sub(1),
        model: String::from_utf8(bytes).map_err(|_| ScheduleError::Name)?,
    })
}

/// A transport that records, for the schedule, which packet each neighbour slot held
/// when the step read it and the hash of the body published; everything else is the
/// wrapped transport's.
pub struct Recording<T> {
    pub inner: T,
    /// Per slot, the sender's sample index used at the last sample.
    pub used: Vec<Option<u64>>,
    /// [`body_hash`] of the body published at the last sample.
    pub body_hash: u32,
}

impl<T> Recording<T> {
    pub fn new(inner: T, neighbours: usize) -> Self {
        Recording {
            inner,
            used: vec![None; neighbours],
            body_hash: 0,
        }
    }
}

impl<B: Body, T: Transport<B>> Transport<B> for Recording<T> {
    type Error = T::Error;

    fn deliver(&mut self, sample_ns: i64, wake_ns: i64, record: &mut impl FnMut(&PacketRecord)) {
        self.inner.deliver(sample_ns, wake_ns, record);
    }

    fn newest(&self, slot: usize) -> Option<Stamped<'_, B>> {
        self.inner.newest(slot)
    }

    fn publish<R>(
        &mut self,
        stamp: Stamp,
        write: impl FnOnce(&[Option<Stamped<'_, B>>], &mut B) -> R,
    ) -> (R, Result<(), Self::Error>) {
        let (used, hash) = (&mut self.used, &mut self.body_hash);
        self.inner.publish(stamp, |inbox, out| {
            for (u, p) in used.iter_mut().zip(inbox) {
                *u = p.map(|p| p.sample_index);
            }
            let r = write(inbox, out);
            *hash = body_hash(out);
            r
        })
    }

    fn warm(&mut self) {
        self.inner.warm();
    }
}

/// Where a replay and its run part: the first sample at which they differ.
#[derive(Clone, Debug, PartialEq)]
pub struct Divergence {
    pub agent: usize,
    pub k: u64,
    /// The sample's planned instant, ns since t0.
    pub t_ns: i64,
    /// What differs: a record column, `body` or `packet from agent j`.
    pub field: String,
    pub detail: String,
}

/// One agent to replay: how its runner is set up and its incarnations, in order.
pub struct Replayed<'a> {
    pub cfg: RunnerConfig,
    pub incarnations: &'a [Incarnation],
}

/// A body the replay regenerated, with how many samples still read it.
struct Kept<B> {
    body: Box<B>,
    send_ns: i64,
    uses: u32,
    /// Its sender's replay has sampled it.
    produced: bool,
}

/// The clock of a replayed sample: the recorded wake-up until the body is published,
/// then the recorded publish instant (so lateness, compute time, the deadline and the
/// wall-clock plant see the run's instants). The model's own timer reads `cpu`.
struct ReplayClock<'c, C> {
    now: Cell<i64>,
    cpu: &'c C,
}

impl<C: CpuClock> Clock for ReplayClock<'_, C> {
    type Cpu = C;
    fn now_ns(&self, _planned_ns: i64) -> i64 {
        self.now.get()
    }
    fn cpu(&self) -> &C {
        self.cpu
    }
}

/// The transport of a replayed sample: the recorded packets, with the bodies the replay
/// of their senders regenerated; the step writes into `out`.
struct Presented<'a, B: Body> {
    inbox: &'a [Option<Stamped<'a, B>>],
    out: &'a mut B,
    now: &'a Cell<i64>,
    publish_ns: i64,
}

impl<B: Body> Transport<B> for Presented<'_, B> {
    type Error = Infallible;

    fn deliver(&mut self, _: i64, _: i64, _: &mut impl FnMut(&PacketRecord)) {}

    fn newest(&self, slot: usize) -> Option<Stamped<'_, B>> {
        self.inbox[slot]
    }

    fn publish<R>(
        &mut self,
        _stamp: Stamp,
        write: impl FnOnce(&[Option<Stamped<'_, B>>], &mut B) -> R,
    ) -> (R, Result<(), Infallible>) {
        let inbox = self.inbox;
        let r = with_newest(inbox.len(), |s| inbox[s], |views| write(views, self.out));
        self.now.set(self.publish_ns);
        (r, Ok(()))
    }
}

/// Where one agent stands in the replay: its incarnation and row, and its runner once
/// the incarnation started.
struct Cursor<'m, M: Model> {
    runner: Option<Runner<'m, M>>,
    incarnation: usize,
    row: usize,
}

impl<M: Model> Cursor<'_, M> {
    /// The incarnation and row it samples next, past incarnations that took no sample (an
    /// agent stopped while it set up); None: its schedule is done.
    fn next(&self, a: &Replayed<'_>) -> Option<(usize, usize)> {
        let (mut e, mut r) = (self.incarnation, self.row);
        loop {
            if r < a.incarnations.get(e)?.rows.len() {
                return Some((e, r));
            }
            (e, r) = (e + 1, 0);
        }
    }
}

/// Bodies the replay regenerates and some sample (or resume) still reads, by (agent, k).
type Store<B> = HashMap<(usize, u64), Kept<B>>;

/// The send instant each packet carried, by (sender, sample index), as the run's receivers
/// recorded it: what a replayed packet is stamped with.
pub type SendInstants = HashMap<(usize, u64), i64>;

/// What a replay found besides its records.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Replay {
    /// The first published body whose hash differs from the run's (when checked).
    pub first_body: Option<Divergence>,
    /// Packets read by some sample whose send instant no receiver recorded (their
    /// records were lost): stamped with their sender's recorded publish instant instead.
    pub send_estimated: u64,
}

/// Re-executes every agent of `model` on its recorded schedule, in virtual time, with
/// the one sample loop: each sample is presented exactly the packets the run used (the
/// bodies regenerated by the replay of their senders, so an agent samples only once
/// every packet it needs was produced), woken and published at the recorded instants; a
/// restarted agent resumes ([`Runner::resume`]) from the body it resumed from in the run.
/// A presented packet carries the send instant `sends` has of it. The model's own
/// phases read `cpu` (`NoClock`: none). Records go to `sink`.
/// With `check_bodies`, the first body whose hash differs from the run's is returned (the
/// replay goes on); a packet used but never regenerated ends the replay with that
/// [`Divergence`].
pub fn replay<M: Model, S: Sink<M::Record>>(
    model: &M,
    agents: &[Replayed<'_>],
    (sends, check_bodies): (&SendInstants, bool),
    cpu: &impl CpuClock,
    sink: &mut S,
) -> Result<Replay, Divergence> {
    let mut store = count_uses::<M>(model, agents);
    let mut cursors: Vec<Cursor<'_, M>> = (0..agents.len())
        .map(|_| Cursor {
            runner: None,
            incarnation: 0,
            row: 0,
        })
        .collect();
    // Each agent writes into its own body, zeroed at first, as an agent process writes
    // into its publisher's loans: bytes of the valid part a step leaves alone (unused
    // entries of a fixed array) stay what they were, in the run and here alike.
    let mut outs: Vec<Box<M::Body>> = (0..agents.len()).map(|_| boxed_zeroed()).collect();
    let mut found = Replay::default();
    while let Some(i) = next_ready(model, agents, &cursors, &store)? {
        let a = &agents[i];
        let (e, row_i) = cursors[i].next(a).expect("a ready agent has a next sample");
        (cursors[i].incarnation, cursors[i].row) = (e, row_i);
        let inc = &a.incarnations[e];
        let row = inc.rows[row_i];
        if row_i == 0 {
            cursors[i].runner = Some(start(model, a.cfg, inc, &mut store));
        }
        let t_ns = release_ns(model, a.cfg.offset_ns, row.k);
        let wake_ns = t_ns + row.lateness_ns;
        let publish_ns = wake_ns + i64::from(row.compute_wall_ns);
        let used = inc.used(row_i);
        let neighbours = model.neighbours(i);
        {
            let inbox: Vec<Option<Stamped<'_, M::Body>>> = (used.iter().zip(neighbours))
                .map(|(u, &j)| u.and_then(|ks| stamped(model, agents, &store, j, ks)))
                .collect();
            let clock = ReplayClock {
                now: Cell::new(wake_ns),
                cpu,
            };
            let mut transport = Presented {
                inbox: &inbox,
                out: &mut outs[i],
                now: &clock.now,
                publish_ns,
            };
            let runner = cursors[i].runner.as_mut().expect("started above");
            runner.sample(row.k, wake_ns, &mut transport, &clock, sink);
        }
        let out = &outs[i];
        let hash = body_hash(&**out);
        if check_bodies && found.first_body.is_none() && hash != row.body_hash {
            found.first_body = Some(Divergence {
                agent: i,
                k: row.k,
                t_ns,
                field: "body".into(),
                detail: format!(
                    "the published body hashes to {hash:#010x}, the run's to {:#010x}",
                    row.body_hash
                ),
            });
        }
        for (u, &j) in used.iter().zip(neighbours) {
            if let Some(ks) = *u {
                release(&mut store, j, ks);
            }
        }
        if let Some(k) = store.get_mut(&(i, row.k)) {
            *k.body = **out;
            k.send_ns = match sends.get(&(i, row.k)) {
                Some(&send_ns) => send_ns,
                None => {
                    found.send_estimated += 1;
                    publish_ns
                }
            };
            k.produced = true;
        }
        cursors[i].row += 1;
    }
    Ok(found)
}

/// The planned instant of sample `k` of an agent of offset `offset_ns`, `kT + eps_i`.
fn release_ns<M: Model>(model: &M, offset_ns: i64, k: u64) -> i64 {
    k as i64 * model.period_ns() + offset_ns
}

/// Agent `j`'s regenerated body of sample `k`, as a receiver is presented it.
fn stamped<'s, M: Model>(
    model: &M,
    agents: &[Replayed<'_>],
    store: &'s Store<M::Body>,
    j: usize,
    k: u64,
) -> Option<Stamped<'s, M::Body>> {
    let kept = store.get(&(j, k)).filter(|kept| kept.produced)?;
    Some(Stamped {
        from: j,
        sample_index: k,
        sample_ns: release_ns(model, agents[j].cfg.offset_ns, k),
        send_ns: kept.send_ns,
        body: &kept.body,
    })
}

/// The runner of an incarnation: from the start, or resumed at its first sample from
/// the body it resumed from in the run.
fn start<'m, M: Model>(
    model: &'m M,
    cfg: RunnerConfig,
    inc: &Incarnation,
    store: &mut Store<M::Body>,
) -> Runner<'m, M> {
    let Some(from) = inc.header.resumed_from else {
        return Runner::new(model, cfg);
    };
    let id = cfg.id;
    let runner = {
        // next_ready let this incarnation start only once the body was regenerated.
        let kept = &store[&(id, from)];
        let last = Stamped {
            from: id,
            sample_index: from,
            sample_ns: release_ns(model, cfg.offset_ns, from),
            send_ns: kept.send_ns,
            body: &*kept.body,
        };
        Runner::resume(model, cfg, inc.header.start_k, &last)
    };
    release(store, id, from);
    runner
}

/// One read of a kept body is done; the last one frees it.
fn release<B>(store: &mut Store<B>, j: usize, k: u64) {
    if let Some(kept) = store.get_mut(&(j, k)) {
        kept.uses -= 1;
        if kept.uses == 0 {
            store.remove(&(j, k));
        }
    }
}

/// Every body some sample reads (by its slots' senders in the model's graph) or some
/// incarnation resumes from, with its number of reads.
fn count_uses<M: Model>(model: &M, agents: &[Replayed<'_>]) -> Store<M::Body> {
    let mut store: Store<M::Body> = HashMap::new();
    let mut need = |j: usize, k: u64| {
        store
            .entry((j, k))
            .or_insert_with(|| Kept {
                body: boxed_zeroed::<M::Body>(),
                send_ns: 0,
                uses: 0,
                produced: false,
            })
            .uses += 1;
    };
    for (i, a) in agents.iter().enumerate() {
        let neighbours = model.neighbours(i);
        for inc in a.incarnations {
            if let Some(k) = inc.header.resumed_from {
                need(i, k);
            }
            for r in 0..inc.rows.len() {
                for (u, &j) in inc.used(r).iter().zip(neighbours) {
                    if let Some(ks) = *u {
                        need(j, ks);
                    }
                }
            }
        }
    }
    store
}

/// The agent to sample next: of those whose next sample has every body it reads
/// regenerated, the one with the earliest planned instant (None: every schedule is
/// done). When some agent still has samples but none can go on, the earliest of them
/// diverged: it reads a packet its sender's replay never produces.
fn next_ready<M: Model>(
    model: &M,
    agents: &[Replayed<'_>],
    cursors: &[Cursor<'_, M>],
    store: &Store<M::Body>,
) -> Result<Option<usize>, Divergence> {
    let produced = |j: usize, k: u64| store.get(&(j, k)).is_some_and(|kept| kept.produced);
    let mut best: Option<(i64, usize)> = None;
    let mut waiting: Option<(i64, usize, String)> = None;
    for (i, (a, c)) in agents.iter().zip(cursors).enumerate() {
        let Some((e, r)) = c.next(a) else { continue };
        let inc = &a.incarnations[e];
        let k = inc.rows[r].k;
        let t = release_ns(model, a.cfg.offset_ns, k);
        let resume = (r == 0)
            .then_some(inc.header.resumed_from)
            .flatten()
            .filter(|&from| !produced(i, from))
            .map(|from| (i, from));
        let missing = resume.or_else(|| {
            (inc.used(r).iter().zip(model.neighbours(i)))
                .find_map(|(u, &j)| u.filter(|&ks| !produced(j, ks)).map(|ks| (j, ks)))
        });
        match missing {
            None if best.is_none_or(|(bt, _)| t < bt) => best = Some((t, i)),
            None => {}
            Some((j, ks)) if waiting.as_ref().is_none_or(|w| t < w.0) => {
                let what = if j == i { "resumes from" } else { "reads" };
                waiting = Some((
                    t,
                    i,
                    format!(
                        "sample {k} {what} agent {j}'s packet of sample {ks}, which the replay of agent {j} has not produced"
                    ),
                ));
            }
            Some(_) => {}
        }
    }
    match (best, waiting) {
        (Some((_, i)), _) => Ok(Some(i)),
        (None, None) => Ok(None),
        (None, Some((t_ns, i, why))) => {
            let (e, r) = cursors[i].next(&agents[i]).expect("it waits for a sample");
            let k = agents[i].incarnations[e].rows[r].k;
            Err(Divergence {
                agent: i,
                k,
                t_ns,
                field: "packet".into(),
                detail: format!("{why}: its schedule has no such sample, or one that comes after"),
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(neighbours: u32) -> Header {
        Header {
            version: VERSION,
            agent: 2,
            neighbours,
            period_ns: 20_000_000,
            offset_ns: 1_607_000,
            start_k: 81,
            resumed_from: Some(50),
            model: "unicycle".into(),
        }
    }

    /// A schedule of two rows of an agent with two neighbours.
    fn words() -> Vec<u32> {
        let mut w = header(2).words();
        let mut row = [0u32; ROW_WORDS + 2];
        let first = Row {
            k: 81,
            lateness_ns: -3,
            compute_wall_ns: 350_000,
            body_hash: 7,
        };
        row_words(&first, &[Some(80), None], &mut row);
        w.extend(row);
        let second = Row { k: 83, ..first };
        row_words(&second, &[Some(82), Some(84)], &mut row);
        w.extend(row);
        w
    }

    #[test]
    fn a_schedule_reads_back_as_written_with_each_slot_named_by_the_senders_sample() {
        let inc = Incarnation::parse(&words()).unwrap();
        assert_eq!(inc.header, header(2));
        assert_eq!(inc.rows.len(), 2);
        assert_eq!(inc.rows[0].lateness_ns, -3);
        assert_eq!(inc.used(0), [Some(80), None]);
        // A sender's sample after the receiver's (it woke late) is named too; one more
        // than 2^31 samples away is not.
        assert_eq!(inc.used(1)[1], Some(84));
        let mut far = [0u32; ROW_WORDS + 2];
        let row = Row {
            k: 83,
            ..inc.rows[0]
        };
        row_words(&row, &[Some(u64::MAX / 2), None], &mut far);
        assert_eq!(far[ROW_WORDS], TOO_FAR as u32);
        let mut w = words();
        let slot = w.len() - 2;
        w[slot] = far[ROW_WORDS];
        assert!(matches!(
            Incarnation::parse(&w),
            Err(ScheduleError::TooFar {
                row: 1,
                slot: 0,
                ..
            })
        ));
    }

    #[test]
    fn a_cut_a_foreign_or_an_other_version_schedule_says_what_is_wrong() {
        let w = words();
        assert_eq!(Incarnation::parse(&[]), Err(ScheduleError::Empty));
        assert!(matches!(
            Incarnation::parse(&[1, 2, 3]),
            Err(ScheduleError::Magic(1, 2))
        ));
        assert!(matches!(
            Incarnation::parse(&w[..10]),
            Err(ScheduleError::ShortHeader { words: 10 })
        ));
        let cut = Incarnation::parse(&w[..w.len() - 3]).unwrap_err();
        assert_eq!(
            cut,
            ScheduleError::CutRow {
                rows: 1,
                rest: 5,
                row: 8
            }
        );
        assert!(cut.to_string().contains("ends inside a row"), "{cut}");
        let mut old = w.clone();
        old[2] = 0;
        let e = Incarnation::parse(&old).unwrap_err();
        assert!(e.to_string().contains("format version 0"), "{e}");
        let mut back = w.clone();
        let second_k = back.len() - (ROW_WORDS + 2);
        back[second_k] = 81;
        assert!(matches!(
            Incarnation::parse(&back),
            Err(ScheduleError::Order {
                row: 1,
                k: 81,
                before: 81
            })
        ));
    }

    /// Two agents on a line: agent 1 reads agent 0, which reads nobody; each publishes
    /// its state plus what it read, and drives its state towards it.
    struct Line;

    #[repr(C)]
    #[derive(Clone, Copy, Debug, PartialEq)]
    struct Value1(f64);

    // SAFETY: one f64; every bit pattern is a value.
    unsafe impl Body for Value1 {
        const LAYOUT: &'static str = "line: f64";
        fn zeroed() -> Self {
            Value1(0.0)
        }
        fn check(&self) -> Result<(), crate::agent::BodyError> {
            Ok(())
        }
    }

    impl crate::agent::Record for f64 {
        const COLUMNS: &'static [&'static str] = &["value"];
        fn values(&self, out: &mut impl FnMut(crate::agent::Value)) {
            out(crate::agent::Value::Float(*self));
        }
    }

    struct LineAgent;

    impl crate::agent::Agent<Line> for LineAgent {
        fn step<C: crate::instrument::CpuClock>(
            &mut self,
            _now: crate::agent::Sample,
            x: &f64,
            inbox: &[Option<Stamped<'_, Value1>>],
            out: &mut Value1,
            _cpu: &C,
        ) -> crate::agent::Step<f64, f64> {
            let read = inbox.first().copied().flatten().map_or(1.0, |p| p.body.0);
            *out = Value1(x + read);
            crate::agent::Step {
                input: read - x,
                record: out.0,
                safe_stop: false,
                cpu_ns: 0,
            }
        }
    }

    static LINE: std::sync::LazyLock<Vec<Vec<usize>>> =
        std::sync::LazyLock::new(|| vec![vec![], vec![0]]);

    impl Model for Line {
        const NAME: &'static str = "line";
        type State = f64;
        type Input = f64;
        type Body = Value1;
        type Record = f64;
        type Agent = LineAgent;
        fn period_ns(&self) -> i64 {
            10_000_000
        }
        fn graph(&self) -> &[Vec<usize>] {
            &LINE
        }
        fn start(&self, _id: usize, from: crate::agent::Start<'_, Value1>) -> (LineAgent, f64) {
            match from {
                crate::agent::Start::Initial => (LineAgent, 0.0),
                crate::agent::Start::Resume { last, .. } => (LineAgent, last.body.0),
            }
        }
        fn plant(&self, _id: usize, x: &f64, u: &f64, tau_ns: i64) -> f64 {
            x + u * tau_ns as f64 * 1e-9
        }
    }

    /// An incarnation of agent `agent` from `start_k` (resumed from `resumed_from`)
    /// whose samples `ks` read, per sample, `used` of their one slot (if it has one).
    fn incarnation(
        agent: u32,
        (start_k, resumed_from): (u64, Option<u64>),
        ks: &[u64],
        used: &[Option<u64>],
    ) -> Incarnation {
        let neighbours = u32::from(agent == 1);
        let mut w = Header {
            agent,
            neighbours,
            start_k,
            resumed_from,
            model: "line".into(),
            offset_ns: i64::from(agent) * 1_000_000,
            ..header(0)
        }
        .words();
        for (i, &k) in ks.iter().enumerate() {
            let row = Row {
                k,
                lateness_ns: 50_000,
                compute_wall_ns: 20_000,
                body_hash: 0,
            };
            let slots = if neighbours == 0 {
                &[][..]
            } else {
                &used[i..=i]
            };
            let mut words = vec![0; ROW_WORDS + slots.len()];
            row_words(&row, slots, &mut words);
            w.extend(words);
        }
        Incarnation::parse(&w).unwrap()
    }

    /// The line's two agents with these schedules.
    fn line<'a>(leader: &'a [Incarnation], follower: &'a [Incarnation]) -> [Replayed<'a>; 2] {
        let agent = |id, incarnations| Replayed {
            cfg: cfg(id),
            incarnations,
        };
        [agent(0, leader), agent(1, follower)]
    }

    /// Replays the line with these schedules into a fresh sink, checking the bodies when
    /// `check_bodies`.
    fn replay_line(
        leader: &[Incarnation],
        follower: &[Incarnation],
        check_bodies: bool,
    ) -> (Result<Replay, Divergence>, crate::runner::Collect<f64>) {
        let mut sink = crate::runner::Collect::with_capacity(2, 8, 1);
        let agents = line(leader, follower);
        let sends = SendInstants::new();
        let r = replay(
            &Line,
            &agents,
            (&sends, check_bodies),
            &crate::instrument::NoClock,
            &mut sink,
        );
        (r, sink)
    }

    fn cfg(id: usize) -> RunnerConfig {
        RunnerConfig {
            id,
            offset_ns: id as i64 * 1_000_000,
            deadline_ns: 10_000_000,
            overrun: crate::runner::OverrunPolicy::Skip,
            plant_clock: crate::runner::PlantClock::Wall,
            bound_ns: 50_000_000,
        }
    }

    #[test]
    fn a_replay_feeds_each_sample_the_packets_it_used_and_resumes_a_restart_from_its_body() {
        let leader = [incarnation(0, (0, None), &[0, 1, 2, 3, 4, 5], &[])];
        let follower = [
            incarnation(1, (0, None), &[0, 1, 2], &[None, Some(0), Some(1)]),
            // Killed while it set up: it took no sample.
            incarnation(1, (3, Some(2)), &[], &[]),
            incarnation(1, (4, Some(2)), &[4, 5], &[Some(4), Some(3)]),
        ];
        let (body, sink) = replay_line(&leader, &follower, true);
        let body = body.unwrap();
        // Every hash was recorded as 0: the first body differs, at the earliest sample.
        assert_eq!(body.send_estimated, 5, "every body read, none recorded");
        let body = body.first_body.unwrap();
        assert_eq!((body.agent, body.k, body.field.as_str()), (0, 0, "body"));
        let ks = |a: usize| {
            sink.agents[a]
                .samples
                .iter()
                .map(|s| s.k)
                .collect::<Vec<_>>()
        };
        assert_eq!(
            (ks(0), ks(1)),
            (vec![0, 1, 2, 3, 4, 5], vec![0, 1, 2, 4, 5])
        );
        let value = |a: usize, k: u64| {
            (sink.agents[a].samples.iter())
                .find(|s| s.k == k)
                .unwrap()
                .record
        };
        // Its first sample held no packet (it reads 1); its sample 4 resumed from its own
        // body of sample 2 (the plant starts at that value and holds no input yet) and
        // read the leader's body of sample 4.
        assert_eq!(value(1, 0), 1.0);
        assert_eq!(value(1, 4), value(1, 2) + value(0, 4));
        // The instants are the recorded ones: lateness and compute time in the records.
        let t = sink.agents[1].samples[0].timing;
        assert_eq!((t.lateness_ns, t.compute_wall_ns), (50_000, 20_000));
        // The same schedule replays the same records; one in which sample 5 read the
        // leader's sample 4 instead of 3 differs there by what the two bodies differ by.
        let (replayed, again) = replay_line(&leader, &follower, false);
        replayed.unwrap();
        assert_eq!(again.agents[1].samples, sink.agents[1].samples);
        let other = [
            incarnation(1, (0, None), &[0, 1, 2], &[None, Some(0), Some(1)]),
            incarnation(1, (4, Some(2)), &[4, 5], &[Some(4), Some(4)]),
        ];
        let (replayed, b) = replay_line(&leader, &other, false);
        replayed.unwrap();
        let fifth = b.agents[1].samples.last().unwrap().record;
        let moved = fifth - value(1, 5);
        assert!(
            (moved - (value(0, 4) - value(0, 3))).abs() < 1e-12,
            "{moved}"
        );
    }

    #[test]
    fn a_packet_its_sender_never_produced_ends_the_replay_with_a_divergence() {
        let leader = [incarnation(0, (0, None), &[0, 1], &[])];
        let follower = [incarnation(1, (0, None), &[0, 1], &[Some(0), Some(9)])];
        let d = replay_line(&leader, &follower, false).0.unwrap_err();
        assert_eq!((d.agent, d.k, d.field.as_str()), (1, 1, "packet"));
        assert!(
            d.detail.contains("agent 0's packet of sample 9"),
            "{}",
            d.detail
        );
    }

    #[test]
    fn the_body_hash_sees_every_valid_byte() {
        #[repr(C)]
        #[derive(Clone, Copy)]
        struct Bytes([u8; 13]);
        // SAFETY: plain bytes; every pattern is a value.
        unsafe impl Body for Bytes {
            const LAYOUT: &'static str = "bytes13";
            fn zeroed() -> Self {
                Bytes([0; 13])
            }
            fn check(&self) -> Result<(), crate::agent::BodyError> {
                Ok(())
            }
        }
        let base = body_hash(&Bytes([0; 13]));
        for i in 0..13 {
            let mut b = Bytes([0; 13]);
            b.0[i] = 1;
            assert_ne!(body_hash(&b), base, "byte {i}");
        }
    }
}
