//! The active prediction packet as it lies in shared memory, eq. (24).
//!
//! One `#[repr(C)]` type, [`PredictionPacket`], crosses iceoryx2 without copies: a fixed
//! header and plain arrays at full capacity ([`HORIZON_CAPACITY`] entries of the horizon,
//! [`ANCESTOR_CAPACITY`] relayed ancestor samples). Only the valid prefix of each array
//! (the lengths in the header) means anything. Receivers look at a packet through
//! [`PredictionPacket::view`], which checks the structure and every number before it
//! hands out the [`PacketView`] the control law reads.
//!
//! The type name is pinned and versioned (`phalanx.PredictionPacket.v1`): change it, and
//! [`PACKET_VERSION`], whenever the layout changes, so that processes built from different
//! layouts refuse to connect instead of misreading each other.

use agents::packet::{
    ANCESTOR_CAPACITY, AncestorSamples, HORIZON_CAPACITY, LeaderTrack, Mode, PacketMeta,
    PacketSlots, PacketView,
};
use iceoryx2::prelude::ZeroCopySend;

/// Layout version written into every header; matches the `type_name` suffix.
pub const PACKET_VERSION: u16 = 1;

/// Header flag: the packet relays the leader's heading track.
pub const FLAG_LEADER: u8 = 1 << 0;
/// Header flag: the packet relays ancestor samples (observer baseline).
pub const FLAG_ANCESTORS: u8 = 1 << 1;
/// Header flag: the first packet of this publisher incarnation (its `seq` is 0).
pub const FLAG_FIRST: u8 = 1 << 2;

/// Fixed part of a packet.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("phalanx.PacketHeader.v1")]
pub struct PacketHeader {
    /// Sender's agent index.
    pub agent: u32,
    /// Valid entries of `states` and `inputs` (H + 1 or fewer).
    pub len: u32,
    /// Per-publisher sequence number, from 0 for each incarnation.
    pub seq: u64,
    /// Identifies the publisher incarnation: CLOCK_MONOTONIC ns when it was created. A
    /// restarted publisher has a larger epoch, which restarts sequence checking.
    pub epoch: u64,
    /// Sender's sample counter k.
    pub sample_index: u64,
    /// Sender's sample instant, ns since the run's t0; entry 0 is at this instant.
    pub sample_ns: i64,
    /// Publish time, ns since t0.
    pub send_ns: i64,
    /// Instant of entry 0 of the relayed leader track, ns since t0.
    pub leader_sample_ns: i64,
    /// Valid entries of `leader_phi` and `leader_w`.
    pub leader_len: u32,
    /// Valid entries of the ancestor arrays.
    pub ancestors: u32,
    /// [`Mode`] code.
    pub mode: u8,
    /// `FLAG_*` bits.
    pub flags: u8,
    /// [`PACKET_VERSION`].
    pub version: u16,
    pub _pad: u32,
}

/// One active prediction packet, eq. (24), at full capacity.
#[repr(C)]
#[derive(Clone, Copy, Debug, ZeroCopySend)]
#[type_name("phalanx.PredictionPacket.v1")]
pub struct PredictionPacket {
    pub header: PacketHeader,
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

/// Size of the header in bytes.
pub const HEADER_BYTES: usize = 72;
/// Size of one packet in bytes (the shared-memory sample, without iceoryx2's own header).
pub const PACKET_BYTES: usize = HEADER_BYTES
    + HORIZON_CAPACITY * (3 + 2 + 1 + 1) * 8
    + ANCESTOR_CAPACITY * (4 + 8 + 3 * 8 + 2 * 8);

// The layout is part of the wire contract: fail the build, not the run, if it drifts.
const _: () = {
    assert!(std::mem::size_of::<PacketHeader>() == HEADER_BYTES);
    assert!(std::mem::align_of::<PacketHeader>() == 8);
    assert!(std::mem::size_of::<PredictionPacket>() == PACKET_BYTES);
    assert!(std::mem::align_of::<PredictionPacket>() == 8);
    assert!(std::mem::offset_of!(PredictionPacket, states) == HEADER_BYTES);
    assert!(std::mem::offset_of!(PacketHeader, mode) == 64);
    // Every array starts 8-aligned (the u32 ids come in an even count).
    assert!(std::mem::offset_of!(PredictionPacket, ancestor_sample_ns) % 8 == 0);
    assert!(ANCESTOR_CAPACITY.is_multiple_of(2));
    // Header lengths are u32.
    assert!(HORIZON_CAPACITY <= u32::MAX as usize);
    assert!(ANCESTOR_CAPACITY <= u32::MAX as usize);
};

/// Why a packet was rejected; one counter per reason.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum RejectReason {
    NonFinite = 0,
    UnknownSender = 1,
    WrongSender = 2,
    AboveCapacity = 3,
    FutureStamp = 4,
    Replay = 5,
    UnknownMode = 6,
    WrongVersion = 7,
    Empty = 8,
}

impl RejectReason {
    /// Number of reasons (length of a per-reason counter array).
    pub const COUNT: usize = 9;
    /// Every reason, in counter order.
    pub const ALL: [RejectReason; RejectReason::COUNT] = [
        RejectReason::NonFinite,
        RejectReason::UnknownSender,
        RejectReason::WrongSender,
        RejectReason::AboveCapacity,
        RejectReason::FutureStamp,
        RejectReason::Replay,
        RejectReason::UnknownMode,
        RejectReason::WrongVersion,
        RejectReason::Empty,
    ];

    /// A short name for counters and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            RejectReason::NonFinite => "non_finite",
            RejectReason::UnknownSender => "unknown_sender",
            RejectReason::WrongSender => "wrong_sender",
            RejectReason::AboveCapacity => "above_capacity",
            RejectReason::FutureStamp => "future_stamp",
            RejectReason::Replay => "replay",
            RejectReason::UnknownMode => "unknown_mode",
            RejectReason::WrongVersion => "wrong_version",
            RejectReason::Empty => "empty",
        }
    }
}

/// A packet that must not reach the control law, and why.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum Invalid {
    #[error("`{field}[{index}]` is {value}: packets must hold finite numbers only")]
    NonFinite {
        field: &'static str,
        index: usize,
        value: f64,
    },
    #[error("sender agent {agent} is unknown: this run has agents 0..{n_agents}")]
    UnknownSender { agent: u32, n_agents: u32 },
    #[error("packet claims sender agent {agent} but came on the service of agent {service_agent}")]
    WrongSender { agent: u32, service_agent: u32 },
    #[error("`{field}` = {len} is above the capacity {capacity}")]
    AboveCapacity {
        field: &'static str,
        len: u32,
        capacity: usize,
    },
    #[error(
        "`{field}` = {stamp_ns} ns lies in the future: now is {now_ns} ns, tolerance {tolerance_ns} ns"
    )]
    FutureStamp {
        field: &'static str,
        stamp_ns: i64,
        now_ns: i64,
        tolerance_ns: i64,
    },
    #[error(
        "replayed packet: seq {seq} of epoch {epoch} is not newer than seq {last_seq} of epoch {last_epoch}"
    )]
    Replay {
        epoch: u64,
        seq: u64,
        last_epoch: u64,
        last_seq: u64,
    },
    #[error("unknown mode code {code}: known are 0 (active), 1 (observer), 2 (none)")]
    UnknownMode { code: u8 },
    #[error("packet layout version {version}, this build reads version {PACKET_VERSION}")]
    WrongVersion { version: u16 },
    #[error("packet has no entries (`len` = 0): entry 0 is the sender's measured sample")]
    Empty,
}

impl Invalid {
    pub fn reason(&self) -> RejectReason {
        match self {
            Invalid::NonFinite { .. } => RejectReason::NonFinite,
            Invalid::UnknownSender { .. } => RejectReason::UnknownSender,
            Invalid::WrongSender { .. } => RejectReason::WrongSender,
            Invalid::AboveCapacity { .. } => RejectReason::AboveCapacity,
            Invalid::FutureStamp { .. } => RejectReason::FutureStamp,
            Invalid::Replay { .. } => RejectReason::Replay,
            Invalid::UnknownMode { .. } => RejectReason::UnknownMode,
            Invalid::WrongVersion { .. } => RejectReason::WrongVersion,
            Invalid::Empty => RejectReason::Empty,
        }
    }
}

fn check_len(field: &'static str, len: u32, capacity: usize) -> Result<usize, Invalid> {
    if len as usize > capacity {
        Err(Invalid::AboveCapacity {
            field,
            len,
            capacity,
        })
    } else {
        Ok(len as usize)
    }
}

fn check_finite<const N: usize>(field: &'static str, rows: &[[f64; N]]) -> Result<(), Invalid> {
    for (index, row) in rows.iter().enumerate() {
        if let Some(&value) = row.iter().find(|v| !v.is_finite()) {
            return Err(Invalid::NonFinite {
                field,
                index,
                value,
            });
        }
    }
    Ok(())
}

fn check_finite_1(field: &'static str, values: &[f64]) -> Result<(), Invalid> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Invalid::NonFinite {
            field,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

impl PredictionPacket {
    /// A packet with every field zero (mode active, current version, no entries).
    pub fn zeroed() -> Self {
        PredictionPacket {
            header: PacketHeader {
                version: PACKET_VERSION,
                ..PacketHeader::default()
            },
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

    /// Checks what the packet says about itself (version, mode, lengths within capacity,
    /// at least one entry, only finite numbers in the valid parts) and returns the view
    /// the control law reads. Who sent it, when and in which order is checked by the
    /// receiver ([`crate::Inbox`]), which knows the service and the clock.
    pub fn view(&self) -> Result<PacketView<'_>, Invalid> {
        let h = &self.header;
        if h.version != PACKET_VERSION {
            return Err(Invalid::WrongVersion { version: h.version });
        }
        let mode = Mode::from_code(h.mode).ok_or(Invalid::UnknownMode { code: h.mode })?;
        let len = check_len("len", h.len, HORIZON_CAPACITY)?;
        let leader_len = check_len("leader_len", h.leader_len, HORIZON_CAPACITY)?;
        let ancestors = check_len("ancestors", h.ancestors, ANCESTOR_CAPACITY)?;
        if len == 0 {
            return Err(Invalid::Empty);
        }
        let states = &self.states[..len];
        let inputs = &self.inputs[..len];
        let leader_phi = &self.leader_phi[..leader_len];
        let leader_w = &self.leader_w[..leader_len];
        let ancestor_state = &self.ancestor_state[..ancestors];
        let ancestor_input = &self.ancestor_input[..ancestors];
        check_finite("states", states)?;
        check_finite("inputs", inputs)?;
        check_finite_1("leader_phi", leader_phi)?;
        check_finite_1("leader_w", leader_w)?;
        check_finite("ancestor_state", ancestor_state)?;
        check_finite("ancestor_input", ancestor_input)?;
        Ok(PacketView {
            agent: h.agent as usize,
            sample_index: h.sample_index,
            sample_ns: h.sample_ns,
            send_ns: h.send_ns,
            mode,
            states,
            inputs,
            leader: LeaderTrack {
                sample_ns: h.leader_sample_ns,
                phi: leader_phi,
                w: leader_w,
            },
            ancestors: AncestorSamples {
                id: &self.ancestor_id[..ancestors],
                sample_ns: &self.ancestor_sample_ns[..ancestors],
                state: ancestor_state,
                input: ancestor_input,
            },
        })
    }

    /// The writable slots of a packet in ordinary memory (tests, the raw benchmark path).
    pub fn slots(&mut self) -> PacketSlots<'_> {
        PacketSlots {
            states: &mut self.states,
            inputs: &mut self.inputs,
            leader_phi: &mut self.leader_phi,
            leader_w: &mut self.leader_w,
            ancestor_id: &mut self.ancestor_id,
            ancestor_sample_ns: &mut self.ancestor_sample_ns,
            ancestor_state: &mut self.ancestor_state,
            ancestor_input: &mut self.ancestor_input,
        }
    }

    /// The slots of the packet at `p`, which may lie in shared memory.
    ///
    /// # Safety
    /// `p` must point to a packet whose every byte is initialised (any bit pattern is a
    /// valid packet), and nothing else may access it during `'a`.
    pub(crate) unsafe fn slots_raw<'a>(p: *mut PredictionPacket) -> PacketSlots<'a> {
        use std::ptr::addr_of_mut;
        // SAFETY: the caller guarantees initialised, exclusive memory; every array is a
        // field of `*p`, so the slices cover exactly that field.
        unsafe {
            PacketSlots {
                states: &mut *addr_of_mut!((*p).states),
                inputs: &mut *addr_of_mut!((*p).inputs),
                leader_phi: &mut *addr_of_mut!((*p).leader_phi),
                leader_w: &mut *addr_of_mut!((*p).leader_w),
                ancestor_id: &mut *addr_of_mut!((*p).ancestor_id),
                ancestor_sample_ns: &mut *addr_of_mut!((*p).ancestor_sample_ns),
                ancestor_state: &mut *addr_of_mut!((*p).ancestor_state),
                ancestor_input: &mut *addr_of_mut!((*p).ancestor_input),
            }
        }
    }

    /// Bytes that carry meaning for these lengths: the header plus the valid prefixes.
    pub fn valid_bytes(meta: &PacketMeta) -> usize {
        HEADER_BYTES
            + meta.len * (3 + 2) * 8
            + meta.leader_len * 2 * 8
            + meta.ancestors * (4 + 8 + 3 * 8 + 2 * 8)
    }
}

/// What the publisher needs besides the slots to fill: the stamps of this sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stamp {
    /// Sender's sample counter k.
    pub sample_index: u64,
    /// Sender's sample instant, ns since t0.
    pub sample_ns: i64,
    /// Publish time, ns since t0; `None` reads the publisher's clock just before sending
    /// (the normal case). `Some` is for virtual-time replays and tests.
    pub send_ns: Option<i64>,
    pub mode: Mode,
}

/// Builds the header for a packet filled with `meta`; checks the lengths so that a
/// scenario above capacity fails loudly at the sender.
pub(crate) fn header_for(
    agent: u32,
    seq: u64,
    epoch: u64,
    stamp: &Stamp,
    send_ns: i64,
    meta: &PacketMeta,
) -> Result<PacketHeader, Invalid> {
    let len = |field, v: usize, cap: usize| {
        if v > cap {
            Err(Invalid::AboveCapacity {
                field,
                len: u32::try_from(v).unwrap_or(u32::MAX),
                capacity: cap,
            })
        } else {
            Ok(v as u32)
        }
    };
    let n = len("len", meta.len, HORIZON_CAPACITY)?;
    let leader_len = len("leader_len", meta.leader_len, HORIZON_CAPACITY)?;
    let ancestors = len("ancestors", meta.ancestors, ANCESTOR_CAPACITY)?;
    let mut flags = 0;
    if leader_len > 0 {
        flags |= FLAG_LEADER;
    }
    if ancestors > 0 {
        flags |= FLAG_ANCESTORS;
    }
    if seq == 0 {
        flags |= FLAG_FIRST;
    }
    Ok(PacketHeader {
        agent,
        len: n,
        seq,
        epoch,
        sample_index: stamp.sample_index,
        sample_ns: stamp.sample_ns,
        send_ns,
        leader_sample_ns: meta.leader_sample_ns,
        leader_len,
        ancestors,
        mode: stamp.mode as u8,
        flags,
        version: PACKET_VERSION,
        _pad: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filled(len: usize) -> PredictionPacket {
        let mut p = PredictionPacket::zeroed();
        for m in 0..len {
            p.states[m] = [m as f64, 1.0, 2.0];
            p.inputs[m] = [0.5, -0.5];
        }
        p.header.len = len as u32;
        p
    }

    #[test]
    fn layout_is_what_the_wire_contract_says() {
        assert_eq!(std::mem::size_of::<PredictionPacket>(), PACKET_BYTES);
        assert_eq!(PACKET_BYTES, 16_072);
        // SAFETY: type_name only returns the pinned literal.
        let name = unsafe { <PredictionPacket as ZeroCopySend>::type_name() };
        assert_eq!(name, "phalanx.PredictionPacket.v1");
    }

    #[test]
    fn a_well_formed_packet_gives_its_valid_prefix() {
        let p = filled(3);
        let v = p.view().unwrap();
        assert_eq!(v.states.len(), 3);
        assert_eq!(v.states[2], [2.0, 1.0, 2.0]);
        assert!(v.leader.phi.is_empty());
    }

    #[test]
    fn non_finite_values_in_the_valid_part_are_rejected() {
        let mut p = filled(3);
        p.inputs[1][1] = f64::INFINITY;
        let e = p.view().unwrap_err();
        assert_eq!(e.reason(), RejectReason::NonFinite);
        assert!(e.to_string().contains("inputs[1]"), "{e}");
        // Outside the valid prefix a NaN means nothing.
        let mut p = filled(3);
        p.states[3][0] = f64::NAN;
        assert!(p.view().is_ok());
    }

    #[test]
    fn lengths_above_capacity_mode_and_version_are_rejected() {
        let mut p = filled(1);
        p.header.len = HORIZON_CAPACITY as u32 + 1;
        assert_eq!(p.view().unwrap_err().reason(), RejectReason::AboveCapacity);
        let mut p = filled(1);
        p.header.ancestors = ANCESTOR_CAPACITY as u32 + 1;
        assert_eq!(p.view().unwrap_err().reason(), RejectReason::AboveCapacity);
        let mut p = filled(1);
        p.header.mode = 9;
        assert_eq!(p.view().unwrap_err().reason(), RejectReason::UnknownMode);
        let mut p = filled(1);
        p.header.version = 0;
        assert_eq!(p.view().unwrap_err().reason(), RejectReason::WrongVersion);
        assert_eq!(filled(0).view().unwrap_err(), Invalid::Empty);
    }

    #[test]
    fn the_sender_refuses_a_horizon_above_capacity() {
        let meta = PacketMeta {
            len: HORIZON_CAPACITY + 1,
            ..PacketMeta::default()
        };
        let stamp = Stamp {
            sample_index: 0,
            sample_ns: 0,
            send_ns: None,
            mode: Mode::Active,
        };
        let e = header_for(0, 0, 0, &stamp, 0, &meta).unwrap_err();
        assert!(e.to_string().contains("257"), "{e}");
    }
}

/// The checks every receiver applies to a packet taken from agent `service_agent`'s
/// service (an agent's inbox and a host bridge alike): a known sender that matches its
/// service, a well-formed finite packet within capacity, stamps not beyond `now_ns` plus
/// `future_tolerance_ns`, and no replay of the newest `(epoch, seq)` accepted so far.
pub fn check_received(
    p: &PredictionPacket,
    service_agent: u32,
    n_agents: u32,
    now_ns: i64,
    future_tolerance_ns: i64,
    last: Option<(u64, u64)>,
) -> Result<PacketView<'_>, Invalid> {
    let h = &p.header;
    if h.agent >= n_agents {
        return Err(Invalid::UnknownSender {
            agent: h.agent,
            n_agents,
        });
    }
    if h.agent != service_agent {
        return Err(Invalid::WrongSender {
            agent: h.agent,
            service_agent,
        });
    }
    let view = p.view()?;
    let latest = now_ns.saturating_add(future_tolerance_ns);
    for (field, stamp_ns) in [("sample_ns", h.sample_ns), ("send_ns", h.send_ns)] {
        if stamp_ns > latest {
            return Err(Invalid::FutureStamp {
                field,
                stamp_ns,
                now_ns,
                tolerance_ns: future_tolerance_ns,
            });
        }
    }
    if let Some((last_epoch, last_seq)) = last
        && (h.epoch < last_epoch || (h.epoch == last_epoch && h.seq <= last_seq))
    {
        return Err(Invalid::Replay {
            epoch: h.epoch,
            seq: h.seq,
            last_epoch,
            last_seq,
        });
    }
    Ok(view)
}
