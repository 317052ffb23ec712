//! The content of an active prediction packet, eq. (24), as the control code sees it.
//!
//! The body that crosses shared memory is [`UnicycleBody`], a `#[repr(C)]` [`Body`] behind
//! the model-independent header of the `channels` crate; this module gives the control code
//! a view of its fields as plain slices, so that the same law and predictor functions read
//! packets straight out of shared memory (real processes) or out of an [`OwnedPacket`] (the
//! simulator), and write their predictions straight into a loaned sample.
//!
//! Entry `m` of a packet holds the sender's state and input at `sample_ns + m T`: entry 0
//! is what it measured and applied, entries `1..len` are its predictions (20)-(23).

use crate::agent::{Body, BodyError, Stamped};

/// Most (state, input) pairs one packet holds: `H + 1 <= HORIZON_CAPACITY`.
pub const HORIZON_CAPACITY: usize = 256;

/// Most ancestors whose newest samples one packet relays (observer baseline).
pub const ANCESTOR_CAPACITY: usize = 32;

/// How a receiver compensates network delay; also written into every seed-001 packet body.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[repr(u8)]
pub enum Mode {
    /// Active prediction: senders publish their predicted trajectory, receivers shift it.
    Active = 0,
    /// Iterated-observer baseline: senders publish measured samples only, receivers
    /// re-run their ancestors' control laws to reconstruct the states they need.
    Observer = 1,
    /// No compensation: the newest received state is used as if it were current.
    None = 2,
}

impl Mode {
    /// The name used in scenario files, flags and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Active => "active",
            Mode::Observer => "observer",
            Mode::None => "none",
        }
    }

    /// The mode with this header code, if any.
    pub fn from_code(code: u8) -> Option<Mode> {
        match code {
            0 => Some(Mode::Active),
            1 => Some(Mode::Observer),
            2 => Some(Mode::None),
            _ => None,
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The leader's heading track relayed for formations defined in the leader frame (55)-(56):
/// heading `phi[m]` and angular velocity `w[m]` of the leader at `sample_ns + m T`.
#[derive(Clone, Copy, Debug)]
pub struct LeaderTrack<'a> {
    pub sample_ns: i64,
    pub phi: &'a [f64],
    pub w: &'a [f64],
}

/// The newest measured samples of the sender's ancestors (observer baseline), as parallel
/// slices of equal length.
#[derive(Clone, Copy, Debug)]
pub struct AncestorSamples<'a> {
    pub id: &'a [u32],
    pub sample_ns: &'a [i64],
    pub state: &'a [[f64; 3]],
    pub input: &'a [[f64; 2]],
}

/// A read-only view of one received packet.
#[derive(Clone, Copy, Debug)]
pub struct PacketView<'a> {
    /// Sender's agent index.
    pub agent: usize,
    /// Sender's sample counter k.
    pub sample_index: u64,
    /// Sender's sample instant `s_j^k`, ns since the run's t0; entry 0 is at this instant.
    pub sample_ns: i64,
    /// When the sender published it, ns since t0 (transport latency = receipt - this).
    pub send_ns: i64,
    pub mode: Mode,
    /// States of entries `0..len` (len = `states.len()`).
    pub states: &'a [[f64; 3]],
    /// Inputs of entries `0..len`.
    pub inputs: &'a [[f64; 2]],
    pub leader: LeaderTrack<'a>,
    pub ancestors: AncestorSamples<'a>,
}

/// Writable slots of a packet being built, each of full capacity. The controller fills a
/// prefix of each and reports the lengths in a [`PacketMeta`].
#[derive(Debug)]
pub struct PacketSlots<'a> {
    pub states: &'a mut [[f64; 3]],
    pub inputs: &'a mut [[f64; 2]],
    pub leader_phi: &'a mut [f64],
    pub leader_w: &'a mut [f64],
    pub ancestor_id: &'a mut [u32],
    pub ancestor_sample_ns: &'a mut [i64],
    pub ancestor_state: &'a mut [[f64; 3]],
    pub ancestor_input: &'a mut [[f64; 2]],
}

/// What the controller wrote into [`PacketSlots`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PacketMeta {
    /// Valid entries: `H + 1` when the whole horizon could be predicted.
    pub len: usize,
    pub leader_sample_ns: i64,
    pub leader_len: usize,
    pub ancestors: usize,
}

/// The [`PacketSlots`] over the arrays of `$p` (an [`OwnedPacket`] or a [`UnicycleBody`]:
/// the same fields, boxed or inline).
macro_rules! slots_of {
    ($p:expr) => {
        PacketSlots {
            states: &mut $p.states,
            inputs: &mut $p.inputs,
            leader_phi: &mut $p.leader_phi,
            leader_w: &mut $p.leader_w,
            ancestor_id: &mut $p.ancestor_id,
            ancestor_sample_ns: &mut $p.ancestor_sample_ns,
            ancestor_state: &mut $p.ancestor_state,
            ancestor_input: &mut $p.ancestor_input,
        }
    };
}

/// A packet held in ordinary memory, with every array allocated once at full capacity.
#[derive(Clone, Debug)]
pub struct OwnedPacket {
    pub agent: usize,
    pub sample_index: u64,
    pub sample_ns: i64,
    pub send_ns: i64,
    pub mode: Mode,
    pub meta: PacketMeta,
    states: Box<[[f64; 3]]>,
    inputs: Box<[[f64; 2]]>,
    leader_phi: Box<[f64]>,
    leader_w: Box<[f64]>,
    ancestor_id: Box<[u32]>,
    ancestor_sample_ns: Box<[i64]>,
    ancestor_state: Box<[[f64; 3]]>,
    ancestor_input: Box<[[f64; 2]]>,
}

impl Default for OwnedPacket {
    fn default() -> Self {
        Self::new()
    }
}

impl OwnedPacket {
    /// An empty packet (no entries) with all capacity allocated.
    pub fn new() -> Self {
        OwnedPacket {
            agent: 0,
            sample_index: 0,
            sample_ns: 0,
            send_ns: 0,
            mode: Mode::Active,
            meta: PacketMeta::default(),
            states: vec![[0.0; 3]; HORIZON_CAPACITY].into_boxed_slice(),
            inputs: vec![[0.0; 2]; HORIZON_CAPACITY].into_boxed_slice(),
            leader_phi: vec![0.0; HORIZON_CAPACITY].into_boxed_slice(),
            leader_w: vec![0.0; HORIZON_CAPACITY].into_boxed_slice(),
            ancestor_id: vec![0; ANCESTOR_CAPACITY].into_boxed_slice(),
            ancestor_sample_ns: vec![0; ANCESTOR_CAPACITY].into_boxed_slice(),
            ancestor_state: vec![[0.0; 3]; ANCESTOR_CAPACITY].into_boxed_slice(),
            ancestor_input: vec![[0.0; 2]; ANCESTOR_CAPACITY].into_boxed_slice(),
        }
    }

    /// The writable slots, for the controller to fill.
    pub fn slots(&mut self) -> PacketSlots<'_> {
        slots_of!(self)
    }

    /// The valid part, as a receiver sees it.
    pub fn view(&self) -> PacketView<'_> {
        let m = self.meta;
        PacketView {
            agent: self.agent,
            sample_index: self.sample_index,
            sample_ns: self.sample_ns,
            send_ns: self.send_ns,
            mode: self.mode,
            states: &self.states[..m.len],
            inputs: &self.inputs[..m.len],
            leader: LeaderTrack {
                sample_ns: m.leader_sample_ns,
                phi: &self.leader_phi[..m.leader_len],
                w: &self.leader_w[..m.leader_len],
            },
            ancestors: AncestorSamples {
                id: &self.ancestor_id[..m.ancestors],
                sample_ns: &self.ancestor_sample_ns[..m.ancestors],
                state: &self.ancestor_state[..m.ancestors],
                input: &self.ancestor_input[..m.ancestors],
            },
        }
    }
}

/// Seed 001's packet body, eq. (24), as it lies in shared memory behind the
/// model-independent header that `channels` writes: the lengths, the mode and the leader
/// track's instant, then plain arrays at full capacity ([`HORIZON_CAPACITY`] entries of
/// the horizon, [`ANCESTOR_CAPACITY`] relayed ancestor samples). Only the valid prefix of
/// each array (the lengths) means anything.
///
/// The control code never sees this type: it writes through [`UnicycleBody::slots`] and
/// reads a received body through [`Stamped::view`], the same [`PacketSlots`] and
/// [`PacketView`] as for an [`OwnedPacket`].
#[repr(C)]
#[derive(Clone, Copy)]
pub struct UnicycleBody {
    /// Valid entries of `states` and `inputs` (H + 1 or fewer).
    pub len: u32,
    /// Valid entries of `leader_phi` and `leader_w`.
    pub leader_len: u32,
    /// Valid entries of the ancestor arrays.
    pub ancestors: u32,
    /// [`Mode`] code.
    pub mode: u8,
    /// Explicit padding, so that no byte of the body is uninitialised.
    pub _pad: [u8; 3],
    /// Instant of entry 0 of the relayed leader track, ns since t0.
    pub leader_sample_ns: i64,
    /// (px, py, phi) at `sample_ns + m T`, m in `0..len`.
    pub states: [[f64; 3]; HORIZON_CAPACITY],
    /// (v, w) at `sample_ns + m T`, m in `0..len`.
    pub inputs: [[f64; 2]; HORIZON_CAPACITY],
    /// Leader heading at `leader_sample_ns + m T`, m in `0..leader_len`.
    pub leader_phi: [f64; HORIZON_CAPACITY],
    /// Leader angular velocity at the same instants.
    pub leader_w: [f64; HORIZON_CAPACITY],
    pub ancestor_id: [u32; ANCESTOR_CAPACITY],
    pub ancestor_sample_ns: [i64; ANCESTOR_CAPACITY],
    pub ancestor_state: [[f64; 3]; ANCESTOR_CAPACITY],
    pub ancestor_input: [[f64; 2]; ANCESTOR_CAPACITY],
}

/// Bytes of [`UnicycleBody`] before its arrays (lengths, mode, leader instant).
pub const UNICYCLE_FIXED_BYTES: usize = 24;
/// Size of [`UnicycleBody`] in bytes.
pub const UNICYCLE_BODY_BYTES: usize = UNICYCLE_FIXED_BYTES
    + HORIZON_CAPACITY * (3 + 2 + 1 + 1) * 8
    + ANCESTOR_CAPACITY * (4 + 8 + 3 * 8 + 2 * 8);

// The layout is part of the wire contract, and `Body` demands no padding: fail the
// build, not the run, if it drifts.
const _: () = {
    use std::mem::{align_of, offset_of, size_of};
    assert!(size_of::<UnicycleBody>() == UNICYCLE_BODY_BYTES);
    assert!(align_of::<UnicycleBody>() == 8);
    assert!(offset_of!(UnicycleBody, leader_sample_ns) == 16);
    assert!(offset_of!(UnicycleBody, states) == UNICYCLE_FIXED_BYTES);
    // Every array starts 8-aligned right after the one before (the u32 ids come in an
    // even count), so there are no padding holes.
    assert!(ANCESTOR_CAPACITY.is_multiple_of(2));
    assert!(
        offset_of!(UnicycleBody, ancestor_sample_ns)
            == offset_of!(UnicycleBody, ancestor_id) + ANCESTOR_CAPACITY * 4
    );
    // Lengths are u32.
    assert!(HORIZON_CAPACITY <= u32::MAX as usize);
    assert!(ANCESTOR_CAPACITY <= u32::MAX as usize);
};

impl std::fmt::Debug for UnicycleBody {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UnicycleBody")
            .field("len", &self.len)
            .field("leader_len", &self.leader_len)
            .field("ancestors", &self.ancestors)
            .field("mode", &self.mode)
            .field("leader_sample_ns", &self.leader_sample_ns)
            .finish_non_exhaustive()
    }
}

fn within(field: &'static str, len: u32, capacity: usize) -> Result<usize, BodyError> {
    if len as usize > capacity {
        Err(BodyError::AboveCapacity {
            field,
            len,
            capacity,
        })
    } else {
        Ok(len as usize)
    }
}

/// Whether every value is finite (an exponent of all ones is an infinity or a NaN),
/// without a branch per value, so it vectorises: a receiver checks every body.
fn every_finite(values: &[f64]) -> bool {
    const EXPONENT: u64 = 0x7ff0_0000_0000_0000;
    values.iter().fold(0u64, |bad, v| {
        bad | u64::from(v.to_bits() & EXPONENT == EXPONENT)
    }) == 0
}

fn all_finite(field: &'static str, values: &[f64]) -> Result<(), BodyError> {
    if every_finite(values) {
        Ok(())
    } else {
        Err(BodyError::NotFinite { field })
    }
}

impl UnicycleBody {
    /// The lengths, cut to capacity (a checked body needs no cut).
    fn lengths(&self) -> (usize, usize, usize) {
        (
            (self.len as usize).min(HORIZON_CAPACITY),
            (self.leader_len as usize).min(HORIZON_CAPACITY),
            (self.ancestors as usize).min(ANCESTOR_CAPACITY),
        )
    }

    /// The writable slots, each of full capacity, for the controller to fill in place
    /// (in shared memory, or in ordinary memory for tests and benchmarks).
    pub fn slots(&mut self) -> PacketSlots<'_> {
        slots_of!(self)
    }

    /// Writes what the controller filled (`meta`) and the sender's `mode`. Refuses lengths
    /// above capacity, so that a scenario beyond capacity fails loudly at the sender.
    pub fn set_meta(&mut self, mode: Mode, meta: &PacketMeta) -> Result<(), BodyError> {
        let len = |field, v: usize, capacity: usize| {
            let len = u32::try_from(v).unwrap_or(u32::MAX);
            within(field, len, capacity).map(|_| len)
        };
        self.len = len("len", meta.len, HORIZON_CAPACITY)?;
        self.leader_len = len("leader_len", meta.leader_len, HORIZON_CAPACITY)?;
        self.ancestors = len("ancestors", meta.ancestors, ANCESTOR_CAPACITY)?;
        self.mode = mode as u8;
        self.leader_sample_ns = meta.leader_sample_ns;
        Ok(())
    }

    /// Lets `fill` write the slots (the controller's step), then records its lengths and
    /// `mode` with [`UnicycleBody::set_meta`].
    pub fn fill(
        &mut self,
        mode: Mode,
        fill: impl FnOnce(PacketSlots<'_>) -> PacketMeta,
    ) -> Result<PacketMeta, BodyError> {
        let meta = fill(self.slots());
        self.set_meta(mode, &meta)?;
        Ok(meta)
    }

    /// The valid part as the control code reads it, with the header's stamps. Meant for
    /// a body that passed [`Body::check`]; on any other, lengths are cut to capacity and
    /// an unknown mode reads as active, so it never panics.
    fn view_with<'a>(&'a self, s: &Stamped<'_, UnicycleBody>) -> PacketView<'a> {
        let (len, leader_len, ancestors) = self.lengths();
        PacketView {
            agent: s.from,
            sample_index: s.sample_index,
            sample_ns: s.sample_ns,
            send_ns: s.send_ns,
            mode: Mode::from_code(self.mode).unwrap_or(Mode::Active),
            states: &self.states[..len],
            inputs: &self.inputs[..len],
            leader: LeaderTrack {
                sample_ns: self.leader_sample_ns,
                phi: &self.leader_phi[..leader_len],
                w: &self.leader_w[..leader_len],
            },
            ancestors: AncestorSamples {
                id: &self.ancestor_id[..ancestors],
                sample_ns: &self.ancestor_sample_ns[..ancestors],
                state: &self.ancestor_state[..ancestors],
                input: &self.ancestor_input[..ancestors],
            },
        }
    }
}

impl<'a> Stamped<'a, UnicycleBody> {
    /// The received packet as the control law reads it, eq. (24): its valid prefixes and
    /// the sender's stamps.
    pub fn view(&self) -> PacketView<'a> {
        self.body.view_with(self)
    }
}

// SAFETY: `#[repr(C)]`, plain numbers and arrays of numbers with explicit padding (the
// layout asserts above leave no hole), so every byte is initialised and every bit pattern
// is a value; no pointers. `valid_bytes` stays within the type.
unsafe impl Body for UnicycleBody {
    const LAYOUT: &'static str = "phalanx.unicycle.v1";

    fn zeroed() -> Self {
        UnicycleBody {
            len: 0,
            leader_len: 0,
            ancestors: 0,
            mode: Mode::Active as u8,
            _pad: [0; 3],
            leader_sample_ns: 0,
            states: [[0.0; 3]; HORIZON_CAPACITY],
            inputs: [[0.0; 2]; HORIZON_CAPACITY],
            leader_phi: [0.0; HORIZON_CAPACITY],
            leader_w: [0.0; HORIZON_CAPACITY],
            ancestor_id: [0; ANCESTOR_CAPACITY],
            ancestor_sample_ns: [0; ANCESTOR_CAPACITY],
            ancestor_state: [[0.0; 3]; ANCESTOR_CAPACITY],
            ancestor_input: [[0.0; 2]; ANCESTOR_CAPACITY],
        }
    }

    /// Up to the end of the last array in use: the ancestors' inputs when it relays
    /// ancestors, else the leader track when it relays one, else the horizon's inputs.
    /// The arrays in between count whole (they are not contiguous prefixes).
    fn valid_bytes(&self) -> usize {
        use std::mem::offset_of;
        let (len, leader_len, ancestors) = self.lengths();
        if ancestors > 0 {
            offset_of!(UnicycleBody, ancestor_input) + ancestors * 2 * 8
        } else if leader_len > 0 {
            offset_of!(UnicycleBody, leader_w) + leader_len * 8
        } else {
            offset_of!(UnicycleBody, inputs) + len * 2 * 8
        }
    }

    /// The header, then the used entries of each array.
    fn content_ranges(&self) -> [std::ops::Range<usize>; crate::agent::CONTENT_RANGES] {
        use std::mem::offset_of;
        let (len, leader_len, ancestors) = self.lengths();
        let used = |at: usize, n: usize| at..at + n;
        let mut r = std::array::from_fn(|_| 0..0);
        let parts = [
            0..offset_of!(UnicycleBody, states),
            used(offset_of!(UnicycleBody, states), len * 3 * 8),
            used(offset_of!(UnicycleBody, inputs), len * 2 * 8),
            used(offset_of!(UnicycleBody, leader_phi), leader_len * 8),
            used(offset_of!(UnicycleBody, leader_w), leader_len * 8),
            used(offset_of!(UnicycleBody, ancestor_id), ancestors * 4),
            used(offset_of!(UnicycleBody, ancestor_sample_ns), ancestors * 8),
            used(offset_of!(UnicycleBody, ancestor_state), ancestors * 3 * 8),
            used(offset_of!(UnicycleBody, ancestor_input), ancestors * 2 * 8),
        ];
        for (slot, part) in r.iter_mut().zip(parts) {
            *slot = part;
        }
        r
    }

    /// Mode, lengths within capacity, at least one entry (entry 0 is the sender's
    /// measured sample), and only finite numbers in the valid parts.
    fn check(&self) -> Result<(), BodyError> {
        if Mode::from_code(self.mode).is_none() {
            return Err(BodyError::UnknownCode {
                field: "mode",
                code: u32::from(self.mode),
            });
        }
        let len = within("len", self.len, HORIZON_CAPACITY)?;
        let leader_len = within("leader_len", self.leader_len, HORIZON_CAPACITY)?;
        let ancestors = within("ancestors", self.ancestors, ANCESTOR_CAPACITY)?;
        if len == 0 {
            return Err(BodyError::Empty);
        }
        all_finite("states", self.states[..len].as_flattened())?;
        all_finite("inputs", self.inputs[..len].as_flattened())?;
        all_finite("leader_phi", &self.leader_phi[..leader_len])?;
        all_finite("leader_w", &self.leader_w[..leader_len])?;
        all_finite(
            "ancestor_state",
            self.ancestor_state[..ancestors].as_flattened(),
        )?;
        all_finite(
            "ancestor_input",
            self.ancestor_input[..ancestors].as_flattened(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fast_finite_check_agrees_with_is_finite() {
        let special = [
            0.0,
            -0.0,
            1.0,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            f64::INFINITY,
        ];
        for v in special
            .into_iter()
            .chain([f64::NEG_INFINITY, f64::NAN, -f64::NAN])
        {
            assert_eq!(every_finite(&[1.0, v, 2.0]), v.is_finite(), "{v}");
        }
        assert!(every_finite(&[]));
    }

    fn filled(len: usize) -> UnicycleBody {
        let mut b = UnicycleBody::zeroed();
        for m in 0..len {
            b.states[m] = [m as f64, 1.0, 2.0];
            b.inputs[m] = [0.5, -0.5];
        }
        b.len = len as u32;
        b
    }

    fn stamped(b: &UnicycleBody) -> Stamped<'_, UnicycleBody> {
        Stamped {
            from: 2,
            sample_index: 7,
            sample_ns: 70,
            send_ns: 71,
            body: b,
        }
    }

    #[test]
    fn the_unicycle_body_layout_is_what_the_wire_contract_says() {
        assert_eq!(std::mem::size_of::<UnicycleBody>(), UNICYCLE_BODY_BYTES);
        assert_eq!(UNICYCLE_BODY_BYTES, 16_024);
        assert_eq!(UnicycleBody::LAYOUT, "phalanx.unicycle.v1");
    }

    #[test]
    fn a_well_formed_body_gives_its_valid_prefix_with_the_stamps() {
        let b = filled(3);
        assert_eq!(b.check(), Ok(()));
        let v = stamped(&b).view();
        assert_eq!(
            (v.agent, v.sample_index, v.sample_ns, v.send_ns),
            (2, 7, 70, 71)
        );
        assert_eq!(v.mode, Mode::Active);
        assert_eq!(v.states.len(), 3);
        assert_eq!(v.states[2], [2.0, 1.0, 2.0]);
        assert!(v.leader.phi.is_empty());
    }

    #[test]
    fn non_finite_values_in_the_valid_part_are_rejected() {
        let mut b = filled(3);
        b.inputs[1][1] = f64::INFINITY;
        let e = b.check().unwrap_err();
        assert_eq!(e, BodyError::NotFinite { field: "inputs" });
        assert!(e.to_string().contains("inputs"), "{e}");
        // Outside the valid prefix a NaN means nothing.
        let mut b = filled(3);
        b.states[3][0] = f64::NAN;
        assert_eq!(b.check(), Ok(()));
    }

    #[test]
    fn lengths_above_capacity_an_unknown_mode_and_no_entry_are_rejected() {
        let mut b = filled(1);
        b.len = HORIZON_CAPACITY as u32 + 1;
        assert!(matches!(
            b.check(),
            Err(BodyError::AboveCapacity { field: "len", .. })
        ));
        let mut b = filled(1);
        b.ancestors = ANCESTOR_CAPACITY as u32 + 1;
        assert!(matches!(
            b.check(),
            Err(BodyError::AboveCapacity {
                field: "ancestors",
                ..
            })
        ));
        let mut b = filled(1);
        b.mode = 9;
        assert_eq!(
            b.check(),
            Err(BodyError::UnknownCode {
                field: "mode",
                code: 9
            })
        );
        assert_eq!(filled(0).check(), Err(BodyError::Empty));
    }

    #[test]
    fn the_sender_refuses_a_horizon_above_capacity() {
        let mut b = UnicycleBody::zeroed();
        let e = b
            .fill(Mode::Observer, |_| PacketMeta {
                len: HORIZON_CAPACITY + 1,
                ..PacketMeta::default()
            })
            .unwrap_err();
        assert!(e.to_string().contains("257"), "{e}");
        let meta = b
            .fill(Mode::Observer, |s| {
                s.states[0] = [1.0, 2.0, 3.0];
                PacketMeta {
                    len: 1,
                    leader_sample_ns: -4,
                    ..PacketMeta::default()
                }
            })
            .unwrap();
        assert_eq!(meta.len, 1);
        assert_eq!((b.len, b.mode, b.leader_sample_ns), (1, 1, -4));
        assert_eq!(stamped(&b).view().mode, Mode::Observer);
    }

    #[test]
    fn the_body_hash_reads_the_used_entries_and_no_unused_capacity() {
        use crate::replay::body_hash;
        let base = filled(16);
        let h = body_hash(&base);
        // Unused capacity (a reused loan may hold an older, longer horizon there) is not
        // content: a replay that left it zero still regenerated the same body.
        let mut stale = base;
        stale.states[20] = [9.0, 9.0, 9.0];
        stale.inputs[16] = [9.0, 9.0];
        stale.leader_phi[0] = 9.0;
        assert_eq!(body_hash(&stale), h);
        let mut changed = base;
        changed.states[15][2] = 2.5;
        assert_ne!(body_hash(&changed), h, "the last used state");
        let mut changed = base;
        changed.inputs[0][0] = 0.25;
        assert_ne!(body_hash(&changed), h, "the first input");
        let mut changed = base;
        changed.leader_len = 1;
        assert_ne!(body_hash(&changed), h, "the leader track's length");
        let mut shorter = base;
        shorter.len = 15;
        assert_ne!(body_hash(&shorter), h, "the horizon's length");
    }

    #[test]
    fn valid_bytes_end_with_the_last_array_in_use() {
        use std::mem::offset_of;
        let mut b = filled(4);
        assert_eq!(b.valid_bytes(), offset_of!(UnicycleBody, inputs) + 4 * 16);
        b.leader_len = 2;
        assert_eq!(b.valid_bytes(), offset_of!(UnicycleBody, leader_w) + 2 * 8);
        b.ancestors = 3;
        assert_eq!(
            b.valid_bytes(),
            offset_of!(UnicycleBody, ancestor_input) + 3 * 16
        );
        b.ancestors = ANCESTOR_CAPACITY as u32;
        assert_eq!(b.valid_bytes(), UNICYCLE_BODY_BYTES);
        // Lengths beyond capacity never reach outside the body.
        b.ancestors = u32::MAX;
        assert_eq!(b.valid_bytes(), UNICYCLE_BODY_BYTES);
    }
}
