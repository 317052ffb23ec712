//! The agent interface: the seam every model implements.
//!
//! Phalanx runs any networked agent that can say what it publishes, how it steps and how
//! its plant moves. This module holds the parts of that seam that every layer shares: the
//! packet [`Body`] a model publishes (plain bytes to `channels`, a typed value to the
//! model) and the [`Stamped`] form in which a receiver sees a neighbour's newest body.
//!
//! Above them the model itself: [`Model`] (what a model declares) and [`Agent`] (one
//! agent's step), which [`crate::runner::Runner`] runs.

use std::fmt;

use crate::instrument::CpuClock;

/// A packet body: the model-specific part of a packet, after the model-independent header
/// that `channels` writes (sender, sample index, sample instant, send instant, body length,
/// layout tag).
///
/// # Safety
/// Implementors are `#[repr(C)]`, `Copy`, hold no pointers, references or handles, have
/// no padding bytes that [`Body::valid_bytes`] covers uninitialised, and every bit pattern
/// of the type is a value (any byte sequence read from shared memory may land in it; the
/// model checks its meaning in [`Body::check`]). The type crosses process boundaries as
/// bytes and is read in place in shared memory.
pub unsafe trait Body: Copy + Send + Sync + 'static {
    /// Names the layout, checked on both ends of every link (shared memory and between
    /// hosts): change it whenever the layout changes, e.g. `"phalanx.unicycle.v1"`.
    const LAYOUT: &'static str;

    /// A body with every field zero.
    fn zeroed() -> Self;

    /// Bytes at the start of the body that carry meaning for its current content (a body
    /// with capacity for a long horizon may use only a prefix). At most `size_of::<Self>()`.
    fn valid_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
    }

    /// The byte ranges that carry the current content, each within the first
    /// [`Body::valid_bytes`] (empty ranges are skipped): what [`crate::replay::body_hash`]
    /// reads at every sample. By default the whole valid prefix; a body whose arrays are
    /// filled only in part names the used part of each, so the hash does not read
    /// kilobytes of unused capacity (a unicycle body of 16 entries: 664 bytes, not 6,424).
    fn content_ranges(&self) -> [std::ops::Range<usize>; CONTENT_RANGES] {
        std::array::from_fn(|i| if i == 0 { 0..self.valid_bytes() } else { 0..0 })
    }

    /// Checks what the body says about itself: lengths within capacity, finite numbers in
    /// the valid part. Called by the receiver before the model reads a body.
    fn check(&self) -> Result<(), BodyError>;
}

/// Most ranges [`Body::content_ranges`] names.
pub const CONTENT_RANGES: usize = 10;

/// A body with every byte zero on the heap, allocated zeroed: its pages are mapped only
/// when first written (a pool of large bodies costs only the parts in use).
pub fn boxed_zeroed<B: Body>() -> Box<B> {
    let layout = std::alloc::Layout::new::<B>();
    if layout.size() == 0 {
        return Box::new(B::zeroed());
    }
    // SAFETY: the layout is B's and not zero-sized; a null result is handled; the memory
    // is all zero bytes, which `Body` promises is a value of B; Box frees it with the
    // same layout.
    unsafe {
        let p = std::alloc::alloc_zeroed(layout);
        if p.is_null() {
            std::alloc::handle_alloc_error(layout);
        }
        Box::from_raw(p.cast::<B>())
    }
}

/// Why a received body was refused by its model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BodyError {
    /// A length field above the body's capacity.
    #[error("{field} = {len} is above the capacity {capacity}")]
    AboveCapacity {
        field: &'static str,
        len: u32,
        capacity: usize,
    },
    /// A number in the valid part is NaN or infinite.
    #[error("{field} holds a number that is not finite")]
    NotFinite { field: &'static str },
    /// The body holds no entry where one is required.
    #[error("the body is empty")]
    Empty,
    /// A code field (a mode, a flag) with no meaning.
    #[error("{field} = {code} is not a known code")]
    UnknownCode { field: &'static str, code: u32 },
}

/// A neighbour's newest body as a receiver sees it, with the header's stamps.
#[derive(Clone, Copy)]
pub struct Stamped<'a, B> {
    /// Sender's agent index.
    pub from: usize,
    /// Sender's sample counter k.
    pub sample_index: u64,
    /// Sender's sample instant, ns since the run's t0.
    pub sample_ns: i64,
    /// When the sender published it, ns since t0.
    pub send_ns: i64,
    pub body: &'a B,
}

impl<B> fmt::Debug for Stamped<'_, B> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Stamped")
            .field("from", &self.from)
            .field("sample_index", &self.sample_index)
            .field("sample_ns", &self.sample_ns)
            .field("send_ns", &self.send_ns)
            .finish_non_exhaustive()
    }
}

/// One sample of one agent: its counter k and its planned instant `kT + eps_i`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sample {
    /// Sample counter k.
    pub k: u64,
    /// The planned instant, ns since the run's t0.
    pub t_ns: i64,
}

/// What one step of an agent produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step<U, R> {
    /// The input to hold from this sample on. Ignored when `safe_stop` is set: the
    /// runner then applies [`Model::safe_input`].
    pub input: U,
    /// The model's record of this sample.
    pub record: R,
    /// The data the law needs ran out (a neighbour never heard, or beyond its reach).
    pub safe_stop: bool,
    /// Thread CPU time the model measured on itself in this step, ns (0 without a clock);
    /// the runner charges the rest of the sample to the executor.
    pub cpu_ns: u64,
}

/// One value of a record column.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    Int(i64),
    Float(f64),
    Bool(bool),
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Int(v) => write!(f, "{v}"),
            Value::Float(v) => write!(f, "{v}"),
            Value::Bool(v) => write!(f, "{}", u8::from(*v)),
        }
    }
}

/// A model's per-sample record: a plain fixed-size value with named columns, so that
/// recorders and reports write any model's records without knowing its type.
pub trait Record: Copy + Send + fmt::Debug + 'static {
    /// Column names, in the order [`Record::values`] gives them.
    const COLUMNS: &'static [&'static str];

    /// Calls `out` once per column, in [`Record::COLUMNS`] order.
    fn values(&self, out: &mut impl FnMut(Value));
}

/// A model of a networked agent: the crate's main seam.
///
/// A model says what it publishes ([`Model::Body`]), how one agent steps ([`Agent`]),
/// whom each agent reads ([`Model::graph`]), how an agent starts or resumes
/// ([`Model::start`]) and how its plant moves under a held input ([`Model::plant`]). The
/// number of agents and one agent's neighbours follow from the graph. Two more items have
/// defaults: what an agent applies when its data ran out
/// ([`Model::safe_input`], no actuation) and how far its packets reach
/// ([`Model::reach_ns`], the scenario's delay bound M T after the sample). The one sample
/// loop ([`crate::runner::Runner`]) runs any model, in virtual time ([`crate::sim`]) and on
/// real-time processes alike; it is generic over the model, so nothing on the hot path
/// goes through `dyn`.
///
/// The implementations to read: the platoon of `examples/platoon` (a user's model), and
/// the papers' models, [`crate::unicycle::Unicycle`] (seed 001, active predictive
/// consensus tracking of unicycles) and [`crate::laplacian::sampled::DoubleIntegrator`]
/// (seed 000, Laplacian consensus of double integrators, each agent sampled on its own).
pub trait Model: Sized + Send + Sync + 'static {
    /// The scenario's `model = "..."`.
    const NAME: &'static str;
    /// What an agent measures of its plant.
    type State: Copy + Send + fmt::Debug;
    /// What an agent applies to its plant; `Default` is no actuation at all (what the
    /// plant holds before its agent's first sample).
    type Input: Copy + Send + Default + fmt::Debug;
    /// The packet body every agent publishes.
    type Body: Body;
    /// The per-sample record.
    type Record: Record;
    /// One agent's law and memory.
    type Agent: Agent<Self>;

    /// The sample period T, ns.
    fn period_ns(&self) -> i64;
    /// Per agent (its index, from 0), the agents whose bodies it reads, in the order of
    /// its inbox: the graph's in-neighbours. Its length is the number of agents.
    fn graph(&self) -> &[Vec<usize>];
    /// Agent `id` and its plant state, at the start of a run or when a restarted agent
    /// resumes ([`Start`]).
    fn start(&self, id: usize, from: Start<'_, Self::Body>) -> (Self::Agent, Self::State);
    /// The true plant of agent `id`: its state `tau_ns` after `x` while holding `u`.
    fn plant(&self, id: usize, x: &Self::State, u: &Self::Input, tau_ns: i64) -> Self::State;

    /// Number of agents: [`Model::graph`]'s length.
    fn agents(&self) -> usize {
        self.graph().len()
    }

    /// The agents whose bodies agent `id` reads, in the order of its inbox.
    fn neighbours(&self, id: usize) -> &[usize] {
        &self.graph()[id]
    }

    /// What agent `id` applies when its data ran out: by default no actuation
    /// (`Input::default()`).
    fn safe_input(&self, _id: usize, _x: &Self::State) -> Self::Input {
        Self::Input::default()
    }

    /// The last receiver instant (ns since t0) at which `packet` still covers its sender:
    /// a receiver later than that coasts, and a sender whose newest packet is beyond it
    /// everywhere is stuck. None (the default): the scenario's delay bound M T after the
    /// packet's sample.
    fn reach_ns(&self, _packet: &Stamped<'_, Self::Body>) -> Option<i64> {
        None
    }
}

/// How an agent starts ([`Model::start`]).
#[derive(Clone, Copy, Debug)]
pub enum Start<'a, B> {
    /// At the start of the run, sample 0.
    Initial,
    /// A restarted agent's first sample, at `at_ns` (ns since t0), after the body it last
    /// published (read back from shared memory, not text on a command line).
    Resume { last: Stamped<'a, B>, at_ns: i64 },
}

/// One agent of a model: its law and whatever it remembers between samples. Created by
/// [`Model::start`] before the loop; [`Agent::step`] allocates nothing and does no I/O.
pub trait Agent<M: Model>: Send {
    /// One sample: at `now`, with the measured state `x` and the newest body of each
    /// neighbour (`inbox[n]` for `model.neighbours(id)[n]`, `None` if never heard), fills
    /// the outgoing body `out` in place (a loaned sample in shared memory on processes)
    /// and returns the input and the record. `cpu` times the model's own phases.
    fn step<C: CpuClock>(
        &mut self,
        now: Sample,
        x: &M::State,
        inbox: &[Option<Stamped<'_, M::Body>>],
        out: &mut M::Body,
        cpu: &C,
    ) -> Step<M::Input, M::Record>;
}
