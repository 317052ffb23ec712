//! The agent interface: the seam every model implements.
//!
//! Phalanx runs any networked agent that can say what it publishes, how it steps and how
//! its plant moves. This module holds the parts of that seam that every layer shares: the
//! packet [`Body`] a model publishes (plain bytes to `channels`, a typed value to the
//! model) and the [`Stamped`] form in which a receiver sees a neighbour's newest body.

use std::fmt;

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

    /// Checks what the body says about itself: lengths within capacity, finite numbers in
    /// the valid part. Called by the receiver before the model reads a body.
    fn check(&self) -> Result<(), BodyError>;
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
