//! A packet as it lies in shared memory: a model-independent header, then a model's body.
//!
//! One `#[repr(C)]` type, [`Packet<B>`], crosses iceoryx2 without copies: the fixed
//! [`PacketHeader`] that this crate writes and checks (sender, sequence, stamps, the body's
//! valid length and layout tag, version), followed by the body `B` that the model fills in
//! place. This crate never reads a body's fields: the model says what is valid
//! ([`Body::valid_bytes`]) and checks its own body ([`Body::check`]).
//!
//! The iceoryx2 type name is `phalanx.Packet.<layout>` with the body's [`Body::LAYOUT`], and
//! every header carries a hash of that layout, so that processes built for different
//! bodies (another model, or a changed layout) refuse to connect instead of misreading each
//! other. Change [`PACKET_VERSION`] whenever the header changes.

use std::marker::PhantomData;

use agents::agent::{Body, BodyError, Stamped};
use iceoryx2::prelude::ZeroCopySend;

/// Header layout version written into every header.
pub const PACKET_VERSION: u16 = 2;

/// Header flag: the first packet of this publisher incarnation (its `seq` is 0).
pub const FLAG_FIRST: u16 = 1 << 0;

/// The model-independent part of a packet.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PacketHeader {
    /// Sender's agent index.
    pub agent: u32,
    /// Bytes at the start of the body that carry meaning ([`Body::valid_bytes`]).
    pub body_bytes: u32,
    /// Per-publisher sequence number, from 0 for each incarnation.
    pub seq: u64,
    /// Identifies the publisher incarnation: CLOCK_MONOTONIC ns when it was created. A
    /// restarted publisher has a larger epoch, which restarts sequence checking.
    pub epoch: u64,
    /// Sender's sample counter k.
    pub sample_index: u64,
    /// Sender's sample instant, ns since the run's t0.
    pub sample_ns: i64,
    /// Publish time, ns since t0.
    pub send_ns: i64,
    /// [`layout_tag`] of the body's [`Body::LAYOUT`].
    pub layout: u64,
    /// `FLAG_*` bits.
    pub flags: u16,
    /// [`PACKET_VERSION`].
    pub version: u16,
    pub _pad: u32,
}

/// Size of the header in bytes: one cache line.
pub const HEADER_BYTES: usize = 64;

// The header is part of the wire contract: fail the build, not the run, if it drifts.
const _: () = {
    assert!(std::mem::size_of::<PacketHeader>() == HEADER_BYTES);
    assert!(std::mem::align_of::<PacketHeader>() == 8);
    assert!(std::mem::offset_of!(PacketHeader, layout) == 48);
};

/// The 64-bit FNV-1a hash of a body layout name, written into every header so that a
/// receiver tells a foreign body from its own without comparing strings.
pub const fn layout_tag(layout: &str) -> u64 {
    let bytes = layout.as_bytes();
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    let mut i = 0;
    while i < bytes.len() {
        hash ^= bytes[i] as u64;
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        i += 1;
    }
    hash
}

/// One packet of a model whose body is `B`, at the body's full size.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct Packet<B: Body> {
    pub header: PacketHeader,
    pub body: B,
}

impl<B: Body> std::fmt::Debug for Packet<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Packet")
            .field("layout", &B::LAYOUT)
            .field("header", &self.header)
            .finish_non_exhaustive()
    }
}

/// Prefix of every packet type name; the body's layout follows.
const TYPE_NAME_PREFIX: &str = "phalanx.Packet.";
/// Longest type name (iceoryx2 takes up to 256 bytes).
const TYPE_NAME_CAPACITY: usize = 128;

/// A type name built at compile time: the prefix and a layout, in a fixed buffer.
struct TypeNameBuf {
    bytes: [u8; TYPE_NAME_CAPACITY],
    len: usize,
}

impl TypeNameBuf {
    const fn of(layout: &str) -> TypeNameBuf {
        let (prefix, layout) = (TYPE_NAME_PREFIX.as_bytes(), layout.as_bytes());
        assert!(
            prefix.len() + layout.len() <= TYPE_NAME_CAPACITY,
            "Body::LAYOUT is too long for a packet type name"
        );
        let mut bytes = [0u8; TYPE_NAME_CAPACITY];
        let mut i = 0;
        while i < prefix.len() {
            bytes[i] = prefix[i];
            i += 1;
        }
        let mut j = 0;
        while j < layout.len() {
            bytes[i + j] = layout[j];
            j += 1;
        }
        TypeNameBuf { bytes, len: i + j }
    }

    const fn as_str(&'static self) -> &'static str {
        match std::str::from_utf8(self.bytes.split_at(self.len).0) {
            Ok(s) => s,
            Err(_) => panic!("a prefix and a &str make UTF-8"),
        }
    }
}

/// The type name of `Packet<B>`, one per body type, evaluated at compile time.
struct PacketTypeName<B>(PhantomData<B>);

impl<B: Body> PacketTypeName<B> {
    const BUF: TypeNameBuf = TypeNameBuf::of(B::LAYOUT);
    const NAME: &'static str = {
        let buf: &'static TypeNameBuf = &Self::BUF;
        buf.as_str()
    };
}

// SAFETY: `Packet<B>` is `#[repr(C)]` plain data: the header is numbers with explicit
// padding, and `B: Body` promises the same of the body (no pointers, every bit pattern a
// value). The type name names the body's layout, so incompatible bodies never share a
// service.
unsafe impl<B: Body> ZeroCopySend for Packet<B> {
    unsafe fn type_name() -> &'static str {
        PacketTypeName::<B>::NAME
    }
}

impl<B: Body> Packet<B> {
    /// A packet with a zero header (current version, `B`'s layout tag) and a zero body.
    pub fn zeroed() -> Self {
        Packet {
            header: PacketHeader {
                layout: layout_tag(B::LAYOUT),
                version: PACKET_VERSION,
                ..PacketHeader::default()
            },
            body: B::zeroed(),
        }
    }

    /// Checks what the packet says about itself (the header's version and layout tag, a
    /// body its model accepts, the body length the header announces) and returns the body
    /// with its stamps. Who sent it, when and in which order is checked by the receiver
    /// ([`check_received`]), which knows the service and the clock.
    pub fn checked(&self) -> Result<Stamped<'_, B>, Invalid> {
        let h = &self.header;
        if h.version != PACKET_VERSION {
            return Err(Invalid::WrongVersion { version: h.version });
        }
        let expected_tag = layout_tag(B::LAYOUT);
        if h.layout != expected_tag {
            return Err(Invalid::WrongLayout {
                tag: h.layout,
                expected: B::LAYOUT,
                expected_tag,
            });
        }
        self.body.check().map_err(Invalid::Body)?;
        let valid_bytes = self.body.valid_bytes();
        if h.body_bytes as usize != valid_bytes {
            return Err(Invalid::WrongLength {
                body_bytes: h.body_bytes,
                valid_bytes,
            });
        }
        Ok(Stamped {
            from: h.agent as usize,
            sample_index: h.sample_index,
            sample_ns: h.sample_ns,
            send_ns: h.send_ns,
            body: &self.body,
        })
    }

    /// The body's valid bytes as the header announces them, cut to the body's size.
    pub fn body_prefix(&self) -> &[u8] {
        let n = (self.header.body_bytes as usize).min(std::mem::size_of::<B>());
        &body_bytes(&self.body)[..n]
    }
}

/// Every byte of a body.
pub(crate) fn body_bytes<B: Body>(body: &B) -> &[u8] {
    // SAFETY: `Body` promises no uninitialised padding and no pointers, so every byte of
    // the value is an initialised plain byte.
    unsafe { std::slice::from_raw_parts((body as *const B).cast::<u8>(), std::mem::size_of::<B>()) }
}

/// Every byte of a body, to overwrite.
pub(crate) fn body_bytes_mut<B: Body>(body: &mut B) -> &mut [u8] {
    // SAFETY: as for `body_bytes`; and every bit pattern is a `B` (the `Body` contract),
    // so whatever is written through the slice leaves a `B`.
    unsafe {
        std::slice::from_raw_parts_mut((body as *mut B).cast::<u8>(), std::mem::size_of::<B>())
    }
}

/// Copies the content of `from` into `to`: its [`Body::content_ranges`], the used part of
/// each array, within its valid prefix. The other bytes of `to` keep what they held (they
/// mean nothing). Allocation-free; a unicycle body that relays a leader track of 21
/// entries has a valid prefix of 12 kB (its arrays count whole up to the last one in use)
/// and a content of under 1 kB.
pub fn copy_content<B: Body>(to: &mut B, from: &B) {
    let n = from.valid_bytes().min(std::mem::size_of::<B>());
    let (src, dst) = ((from as *const B).cast::<u8>(), (to as *mut B).cast::<u8>());
    for r in from.content_ranges() {
        let (start, end) = (r.start.min(n), r.end.min(n));
        if start < end {
            // SAFETY: two distinct values of `B`, `start..end` within both; every bit
            // pattern is a `B` (the `Body` contract), so overwriting any bytes of `to`
            // with bytes of `from` leaves a `B`.
            unsafe { std::ptr::copy_nonoverlapping(src.add(start), dst.add(start), end - start) };
        }
    }
}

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
    /// A code field of the body (seed 001: its mode) with no meaning.
    UnknownMode = 6,
    WrongVersion = 7,
    Empty = 8,
    /// The body is of another model or layout.
    WrongLayout = 9,
    /// The header's body length is not what the body says of itself.
    WrongLength = 10,
}

impl RejectReason {
    /// Number of reasons (length of a per-reason counter array).
    pub const COUNT: usize = 11;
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
        RejectReason::WrongLayout,
        RejectReason::WrongLength,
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
            RejectReason::WrongLayout => "wrong_layout",
            RejectReason::WrongLength => "wrong_length",
        }
    }

    /// The counter of a body's own refusal.
    pub fn of_body(e: &BodyError) -> RejectReason {
        match e {
            BodyError::AboveCapacity { .. } => RejectReason::AboveCapacity,
            BodyError::NotFinite { .. } => RejectReason::NonFinite,
            BodyError::Empty => RejectReason::Empty,
            BodyError::UnknownCode { .. } => RejectReason::UnknownMode,
        }
    }
}

/// A packet that must not reach the model, and why.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum Invalid {
    #[error("sender agent {agent} is unknown: this run has agents 0..{n_agents}")]
    UnknownSender { agent: u32, n_agents: u32 },
    #[error("packet claims sender agent {agent} but came on the service of agent {service_agent}")]
    WrongSender { agent: u32, service_agent: u32 },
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
    #[error("packet header version {version}, this build reads version {PACKET_VERSION}")]
    WrongVersion { version: u16 },
    #[error(
        "packet body has layout tag {tag:#018x}, but this receiver reads `{expected}` (tag {expected_tag:#018x})"
    )]
    WrongLayout {
        tag: u64,
        expected: &'static str,
        expected_tag: u64,
    },
    #[error("header announces {body_bytes} valid body bytes, the body says {valid_bytes}")]
    WrongLength { body_bytes: u32, valid_bytes: usize },
    #[error("the body is refused by its model: {0}")]
    Body(#[source] BodyError),
}

impl Invalid {
    pub fn reason(&self) -> RejectReason {
        match self {
            Invalid::UnknownSender { .. } => RejectReason::UnknownSender,
            Invalid::WrongSender { .. } => RejectReason::WrongSender,
            Invalid::FutureStamp { .. } => RejectReason::FutureStamp,
            Invalid::Replay { .. } => RejectReason::Replay,
            Invalid::WrongVersion { .. } => RejectReason::WrongVersion,
            Invalid::WrongLayout { .. } => RejectReason::WrongLayout,
            Invalid::WrongLength { .. } => RejectReason::WrongLength,
            Invalid::Body(e) => RejectReason::of_body(e),
        }
    }
}

/// What the publisher needs besides the body to fill: the stamps of this sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stamp {
    /// Sender's sample counter k.
    pub sample_index: u64,
    /// Sender's sample instant, ns since t0.
    pub sample_ns: i64,
    /// Publish time, ns since t0; `None` reads the publisher's clock just before sending
    /// (the normal case). `Some` is for virtual-time replays and tests.
    pub send_ns: Option<i64>,
}

/// Builds the header for a packet whose body `body` was just filled.
pub(crate) fn header_for<B: Body>(
    agent: u32,
    seq: u64,
    epoch: u64,
    stamp: &Stamp,
    send_ns: i64,
    body: &B,
) -> PacketHeader {
    const {
        assert!(
            std::mem::size_of::<B>() <= u32::MAX as usize,
            "a body above 4 GiB"
        )
    };
    let body_bytes = body.valid_bytes().min(std::mem::size_of::<B>());
    PacketHeader {
        agent,
        body_bytes: body_bytes as u32,
        seq,
        epoch,
        sample_index: stamp.sample_index,
        sample_ns: stamp.sample_ns,
        send_ns,
        layout: layout_tag(B::LAYOUT),
        flags: if seq == 0 { FLAG_FIRST } else { 0 },
        version: PACKET_VERSION,
        _pad: 0,
    }
}

/// The checks every receiver applies to a packet taken from agent `service_agent`'s
/// service (an agent's inbox and a host bridge alike): a known sender that matches its
/// service, the current header version and the receiver's body layout, a body its model
/// accepts whose valid length the header announces, stamps not beyond `now_ns` plus
/// `future_tolerance_ns`, and no replay of the newest `(epoch, seq)` accepted so far.
pub fn check_received<B: Body>(
    p: &Packet<B>,
    service_agent: u32,
    n_agents: u32,
    now_ns: i64,
    future_tolerance_ns: i64,
    last: Option<(u64, u64)>,
) -> Result<Stamped<'_, B>, Invalid> {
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
    let stamped = p.checked()?;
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
    Ok(stamped)
}

/// A second body for tests: channels must carry any model's body without knowing it.
#[cfg(test)]
pub(crate) mod testing {
    use agents::agent::{Body, BodyError};

    /// Two numbers, always valid.
    #[repr(C)]
    #[derive(Clone, Copy, Debug, PartialEq)]
    pub(crate) struct PairBody {
        pub(crate) values: [f64; 2],
    }

    // SAFETY: two f64, no padding, every bit pattern a value.
    unsafe impl Body for PairBody {
        const LAYOUT: &'static str = "test.pair.v1";
        fn zeroed() -> Self {
            PairBody { values: [0.0; 2] }
        }
        fn check(&self) -> Result<(), BodyError> {
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::packet::{
        ANCESTOR_CAPACITY, HORIZON_CAPACITY, Mode, PacketMeta, UNICYCLE_BODY_BYTES, UnicycleBody,
    };

    fn filled(len: usize) -> Packet<UnicycleBody> {
        let mut p = Packet::<UnicycleBody>::zeroed();
        p.body
            .fill(Mode::Active, |s| {
                for m in 0..len {
                    s.states[m] = [m as f64, 1.0, 2.0];
                    s.inputs[m] = [0.5, -0.5];
                }
                PacketMeta {
                    len,
                    ..PacketMeta::default()
                }
            })
            .unwrap();
        p.header = header_for(
            1,
            0,
            0,
            &Stamp {
                sample_index: 3,
                sample_ns: 30,
                send_ns: None,
            },
            31,
            &p.body,
        );
        p
    }

    fn check(p: &Packet<UnicycleBody>) -> Result<(), Invalid> {
        check_received(p, 1, 3, 100, 0, None).map(|_| ())
    }

    #[test]
    fn the_layout_and_type_name_follow_the_body() {
        assert_eq!(
            std::mem::size_of::<Packet<UnicycleBody>>(),
            HEADER_BYTES + UNICYCLE_BODY_BYTES
        );
        // SAFETY: type_name only returns the name built at compile time.
        let name = unsafe { <Packet<UnicycleBody> as ZeroCopySend>::type_name() };
        assert_eq!(name, "phalanx.Packet.phalanx.unicycle.v1");
        assert_ne!(
            layout_tag("phalanx.unicycle.v1"),
            layout_tag("phalanx.unicycle.v2")
        );
    }

    #[test]
    fn a_well_formed_packet_gives_its_stamps_and_body() {
        let p = filled(3);
        let s = check_received(&p, 1, 3, 100, 0, None).unwrap();
        assert_eq!(
            (s.from, s.sample_index, s.sample_ns, s.send_ns),
            (1, 3, 30, 31)
        );
        let v = s.view();
        assert_eq!(v.states.len(), 3);
        assert_eq!(v.states[2], [2.0, 1.0, 2.0]);
        assert!(v.leader.phi.is_empty());
    }

    #[test]
    fn the_body_refusals_keep_their_reasons() {
        let reason = |p: &Packet<UnicycleBody>| check(p).unwrap_err().reason();
        let mut p = filled(3);
        p.body.inputs[1][1] = f64::INFINITY;
        assert_eq!(reason(&p), RejectReason::NonFinite);
        let e = check(&p).unwrap_err();
        assert!(e.to_string().contains("inputs"), "{e}");
        assert!(std::error::Error::source(&e).is_some());
        let mut p = filled(1);
        p.body.len = HORIZON_CAPACITY as u32 + 1;
        assert_eq!(reason(&p), RejectReason::AboveCapacity);
        let mut p = filled(1);
        p.body.ancestors = ANCESTOR_CAPACITY as u32 + 1;
        assert_eq!(reason(&p), RejectReason::AboveCapacity);
        let mut p = filled(1);
        p.body.mode = 9;
        assert_eq!(reason(&p), RejectReason::UnknownMode);
        let mut p = filled(1);
        p.body.len = 0;
        assert_eq!(reason(&p), RejectReason::Empty);
    }

    #[test]
    fn the_header_refusals_name_what_is_wrong() {
        let reason = |p: &Packet<UnicycleBody>| check(p).unwrap_err().reason();
        let mut p = filled(1);
        p.header.version = 1;
        assert_eq!(reason(&p), RejectReason::WrongVersion);
        let mut p = filled(1);
        p.header.layout = layout_tag("phalanx.another-model.v1");
        assert_eq!(reason(&p), RejectReason::WrongLayout);
        let msg = check(&p).unwrap_err().to_string();
        assert!(msg.contains("phalanx.unicycle.v1"), "{msg}");
        let mut p = filled(2);
        p.header.body_bytes -= 1;
        assert_eq!(reason(&p), RejectReason::WrongLength);
        let mut p = filled(1);
        p.header.agent = 2;
        assert_eq!(reason(&p), RejectReason::WrongSender);
        p.header.agent = 3;
        assert_eq!(reason(&p), RejectReason::UnknownSender);
        let mut p = filled(1);
        p.header.send_ns = 101;
        assert_eq!(reason(&p), RejectReason::FutureStamp);
        let p = filled(1);
        let replay = check_received(&p, 1, 3, 100, 0, Some((0, 0))).unwrap_err();
        assert_eq!(replay.reason(), RejectReason::Replay);
    }

    #[test]
    fn copy_content_moves_the_used_entries_only_and_the_copy_reads_as_the_original() {
        let mut p = filled(2);
        assert_eq!(p.body_prefix().len(), p.body.valid_bytes());
        p.body.leader_len = 3;
        p.body.leader_phi[..3].copy_from_slice(&[0.1, 0.2, 0.3]);
        p.body.leader_w[..3].copy_from_slice(&[1.0, 2.0, 3.0]);
        p.body.states[7] = [7.0; 3];
        let mut to = UnicycleBody::zeroed();
        to.leader_phi[5] = 9.0;
        to.inputs[9] = [9.0; 2];
        copy_content(&mut to, &p.body);
        let view = |b: &UnicycleBody| {
            let s = Stamped {
                from: 1,
                sample_index: 3,
                sample_ns: 30,
                send_ns: 31,
                body: b,
            };
            format!("{:?}", s.view())
        };
        assert_eq!(view(&to), view(&p.body));
        assert_eq!(
            agents::replay::body_hash(&to),
            agents::replay::body_hash(&p.body)
        );
        assert_eq!(to.states[7], [0.0; 3], "an unused entry is not copied");
        assert_eq!(
            to.leader_phi[5], 9.0,
            "beyond the content nothing is written"
        );
        assert_eq!(to.inputs[9], [9.0; 2]);
    }
}
