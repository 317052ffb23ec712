//! A packet on the wire between hosts: its header, its body's layout and size, and only
//! the body's valid bytes.
//!
//! A [`Packet`] in shared memory holds its body at full capacity, often mostly unused.
//! Between hosts the bridge sends the header, the body's layout name and full size, and the
//! body's valid prefix (the header's `body_bytes`, [`agents::agent::Body::valid_bytes`]) as
//! opaque bytes. [`decode`] rebuilds the full packet (bytes beyond the prefix zero) and
//! refuses anything whose framing does not hold: a body of another layout or size (a
//! bridge of another model or build, named in the error), or a length other than what the
//! header announces. The receiving bridge then validates it like any packet (the model
//! checks its body) before it reaches an agent.
//!
//! A valid prefix is not all meaning: a body of several arrays, each filled to a length,
//! has the unused tails of the earlier arrays inside its prefix (seed 001: the horizon's
//! states up to capacity before its inputs), and those stay zero as long as the publisher
//! never wrote them. So the prefix goes as runs of 8-byte words, zero words counted
//! instead of sent: this needs no knowledge of the body and is lossless for any bytes.
//!
//! Layout: a 4-byte magic `PHX2`, the 64-byte header field by field (little-endian), the
//! body's size (u32), its layout name's length (u16) and the name, then the prefix: runs
//! of (zero words u16, literal words u16, the literal words' bytes) covering
//! `body_bytes / 8` words, then the last `body_bytes % 8` bytes as they are. Words are the
//! body's bytes as they lie in memory.

use agents::agent::Body;

use crate::packet::{HEADER_BYTES, Packet, PacketHeader};

/// First bytes of every encoded packet; the digit is the wire format's version.
pub const WIRE_MAGIC: [u8; 4] = *b"PHX2";

/// Bytes before the layout name: magic, header, body size, name length.
const FIXED_BYTES: usize = WIRE_MAGIC.len() + HEADER_BYTES + 4 + 2;

// Bodies cross as the bytes they are in memory: both ends must share the byte order, and
// every target Phalanx builds for is little-endian, like the header's encoding.
const _: () = assert!(cfg!(target_endian = "little"));

/// Most words one run counts.
const MAX_RUN: usize = u16::MAX as usize;
/// Bytes of one run's counts.
const RUN_BYTES: usize = 4;

/// Largest encoded packet with body `B`: its full size, plus the counts of a run that
/// starts with literals and of each split of a run longer than a count holds (every other
/// run costs no more than the zero words it replaces).
pub fn wire_max_bytes<B: Body>() -> usize {
    let size = std::mem::size_of::<B>();
    FIXED_BYTES + B::LAYOUT.len() + size + RUN_BYTES * (2 + size / (8 * MAX_RUN))
}

/// Why received bytes are not a packet of this receiver's body.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error(
        "{len} bytes do not start with the magic `PHX2` (another program, or another wire version)"
    )]
    BadMagic { len: usize },
    #[error(
        "the packet carries a body of layout `{got}`, but this side carries `{expected}`: both hosts must run the same model and build"
    )]
    WrongLayout { got: String, expected: &'static str },
    #[error(
        "the packet's body of layout `{layout}` is {got} bytes, but this side's is {expected} bytes: both hosts must run the same build"
    )]
    WrongBodySize {
        layout: &'static str,
        got: u32,
        expected: usize,
    },
    #[error("`body_bytes` = {len} is above the body's size {capacity}")]
    AboveCapacity { len: u32, capacity: usize },
    #[error("{got} bytes, but the header announces {expected}")]
    WrongLength { got: usize, expected: usize },
    #[error("the body's runs do not make the {body_bytes} bytes the header announces")]
    BadRuns { body_bytes: u32 },
}

/// Appends the header's fields, little-endian.
fn put_header(out: &mut Vec<u8>, h: &PacketHeader) {
    out.extend_from_slice(&h.agent.to_le_bytes());
    out.extend_from_slice(&h.body_bytes.to_le_bytes());
    out.extend_from_slice(&h.seq.to_le_bytes());
    out.extend_from_slice(&h.epoch.to_le_bytes());
    out.extend_from_slice(&h.sample_index.to_le_bytes());
    out.extend_from_slice(&h.sample_ns.to_le_bytes());
    out.extend_from_slice(&h.send_ns.to_le_bytes());
    out.extend_from_slice(&h.layout.to_le_bytes());
    out.extend_from_slice(&h.flags.to_le_bytes());
    out.extend_from_slice(&h.version.to_le_bytes());
    out.extend_from_slice(&h._pad.to_le_bytes());
}

/// Writes `p` to `out` (cleared first): header, layout, size and the body's valid bytes.
/// A `body_bytes` above the body's size is cut to it: such a packet fails validation on
/// the receiving side anyway.
pub fn encode<B: Body>(p: &Packet<B>, out: &mut Vec<u8>) {
    let body = p.body_prefix();
    let header = PacketHeader {
        body_bytes: body.len() as u32,
        ..p.header
    };
    let layout = B::LAYOUT.as_bytes();
    out.clear();
    out.reserve(FIXED_BYTES + layout.len() + body.len());
    out.extend_from_slice(&WIRE_MAGIC);
    put_header(out, &header);
    out.extend_from_slice(&(std::mem::size_of::<B>() as u32).to_le_bytes());
    out.extend_from_slice(&(layout.len() as u16).to_le_bytes());
    out.extend_from_slice(layout);
    put_runs(out, body);
}

/// Whole 8-byte words at the front of `words` that are zero (or not), at most a run.
fn run_of(words: &[u8], zero: bool) -> usize {
    words
        .chunks_exact(8)
        .take(MAX_RUN)
        .take_while(|w| (*w == [0u8; 8]) == zero)
        .count()
}

/// Appends `body` as runs of zero and literal words, then its last `len % 8` bytes.
fn put_runs(out: &mut Vec<u8>, body: &[u8]) {
    let (mut words, tail) = body.split_at(body.len() / 8 * 8);
    while !words.is_empty() {
        let zeros = run_of(words, true);
        let literal = &words[zeros * 8..];
        let literals = run_of(literal, false);
        out.extend_from_slice(&(zeros as u16).to_le_bytes());
        out.extend_from_slice(&(literals as u16).to_le_bytes());
        out.extend_from_slice(&literal[..literals * 8]);
        words = &literal[literals * 8..];
    }
    out.extend_from_slice(tail);
}

/// Fills `dst` (zero on entry) from the runs in `src`; refuses runs that overrun `dst`,
/// stop short of it, or leave bytes over.
fn read_runs(mut src: &[u8], dst: &mut [u8]) -> Result<(), ()> {
    let words_end = dst.len() / 8 * 8;
    let mut at = 0;
    while at < words_end {
        let (counts, rest) = src.split_at_checked(RUN_BYTES).ok_or(())?;
        let zeros = usize::from(u16::from_le_bytes([counts[0], counts[1]]));
        let literals = usize::from(u16::from_le_bytes([counts[2], counts[3]]));
        let start = at + zeros * 8;
        let end = start + literals * 8;
        if zeros + literals == 0 || end > words_end {
            return Err(());
        }
        let (literal, rest) = rest.split_at_checked(literals * 8).ok_or(())?;
        dst[start..end].copy_from_slice(literal);
        at = end;
        src = rest;
    }
    if src.len() != dst.len() - words_end {
        return Err(());
    }
    dst[words_end..].copy_from_slice(src);
    Ok(())
}

/// Reads little-endian fields off the front of a byte slice whose length was checked.
struct Reader<'a>(&'a [u8]);

impl<'a> Reader<'a> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let (head, rest) = self.0.split_at(N);
        self.0 = rest;
        head.try_into().expect("split_at gives N bytes")
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn i64(&mut self) -> i64 {
        i64::from_le_bytes(self.take())
    }
    fn header(&mut self) -> PacketHeader {
        PacketHeader {
            agent: self.u32(),
            body_bytes: self.u32(),
            seq: self.u64(),
            epoch: self.u64(),
            sample_index: self.u64(),
            sample_ns: self.i64(),
            send_ns: self.i64(),
            layout: self.u64(),
            flags: self.u16(),
            version: self.u16(),
            _pad: self.u32(),
        }
    }
}

/// Checks that the sender's body is this side's `B`: the same layout name and size.
fn check_body_kind<B: Body>(layout: &[u8], size: u32) -> Result<(), WireError> {
    if layout != B::LAYOUT.as_bytes() {
        return Err(WireError::WrongLayout {
            got: String::from_utf8_lossy(layout).into_owned(),
            expected: B::LAYOUT,
        });
    }
    if size as usize != std::mem::size_of::<B>() {
        return Err(WireError::WrongBodySize {
            layout: B::LAYOUT,
            got: size,
            expected: std::mem::size_of::<B>(),
        });
    }
    Ok(())
}

/// Rebuilds the packet in `out` from `bytes`; body bytes beyond the valid prefix become
/// zero. Checks only the framing and the body's kind: what the packet says is validated
/// by the caller.
pub fn decode<B: Body>(bytes: &[u8], out: &mut Packet<B>) -> Result<(), WireError> {
    if bytes.len() < FIXED_BYTES || bytes[..WIRE_MAGIC.len()] != WIRE_MAGIC {
        return Err(WireError::BadMagic { len: bytes.len() });
    }
    let mut r = Reader(&bytes[WIRE_MAGIC.len()..]);
    let header = r.header();
    let size = r.u32();
    let layout_len = usize::from(r.u16());
    let Some((layout, runs)) = r.0.split_at_checked(layout_len) else {
        return Err(WireError::WrongLength {
            got: bytes.len(),
            expected: FIXED_BYTES + layout_len,
        });
    };
    check_body_kind::<B>(layout, size)?;
    let body_bytes = header.body_bytes as usize;
    if body_bytes > std::mem::size_of::<B>() {
        return Err(WireError::AboveCapacity {
            len: header.body_bytes,
            capacity: std::mem::size_of::<B>(),
        });
    }
    *out = Packet::zeroed();
    out.header = header;
    let dst = &mut crate::packet::body_bytes_mut(&mut out.body)[..body_bytes];
    read_runs(runs, dst).map_err(|()| WireError::BadRuns {
        body_bytes: header.body_bytes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::packet::testing::PairBody;
    use crate::packet::{Stamp, header_for};
    use agents::packet::{Mode, PacketMeta, UnicycleBody};

    fn sample() -> Packet<UnicycleBody> {
        let mut p = Packet::<UnicycleBody>::zeroed();
        p.body
            .fill(Mode::Active, |s| {
                for m in 0..6 {
                    s.states[m] = [m as f64, -1.5, 0.25 * m as f64];
                    s.inputs[m] = [0.5, -0.125];
                }
                PacketMeta {
                    len: 6,
                    ..PacketMeta::default()
                }
            })
            .unwrap();
        let stamp = Stamp {
            sample_index: 12,
            sample_ns: 240_000_000,
            send_ns: None,
        };
        p.header = header_for(2, 41, 7_000, &stamp, 240_050_000, &p.body);
        p
    }

    fn body_bytes<B: Body>(p: &Packet<B>) -> Vec<u8> {
        crate::packet::body_bytes(&p.body).to_vec()
    }

    #[test]
    fn a_packet_survives_the_wire_bit_for_bit_in_its_valid_bytes_only() {
        let p = sample();
        let mut bytes = Vec::new();
        encode(&p, &mut bytes);
        assert_eq!(p.body.valid_bytes(), 6168 + 6 * 16);
        // The zero tail of the states goes as a count: 6 entries cost what they hold.
        assert!(bytes.len() < 600, "{} bytes", bytes.len());
        let mut q = Packet::<UnicycleBody>::zeroed();
        q.body.leader_phi[100] = 9.0; // garbage beyond the valid part must not survive
        decode(&bytes, &mut q).unwrap();
        assert_eq!(q.header, p.header);
        assert_eq!(body_bytes(&q), body_bytes(&p));
        assert!(crate::packet::check_received(&q, 2, 3, 240_050_000, 0, None).is_ok());
    }

    #[test]
    fn any_body_crosses_and_a_foreign_layout_is_refused_by_name() {
        let mut p = Packet::<PairBody>::zeroed();
        p.body.values = [1.5, -2.0];
        p.header.body_bytes = 16;
        let mut bytes = Vec::new();
        encode(&p, &mut bytes);
        let mut q = Packet::<PairBody>::zeroed();
        decode(&bytes, &mut q).unwrap();
        assert_eq!(q.body, p.body);
        let mut u = Packet::<UnicycleBody>::zeroed();
        let e = decode(&bytes, &mut u).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("`test.pair.v1`") && msg.contains("`phalanx.unicycle.v1`"),
            "{msg}"
        );
        // Same name, another size: a build whose layout changed without a new name.
        let size_at = FIXED_BYTES - 6;
        bytes[size_at..size_at + 4].copy_from_slice(&24u32.to_le_bytes());
        let e = decode(&bytes, &mut q).unwrap_err();
        assert!(matches!(e, WireError::WrongBodySize { got: 24, .. }), "{e}");
    }

    #[test]
    fn truncated_padded_and_foreign_bytes_are_refused() {
        let mut bytes = Vec::new();
        encode(&sample(), &mut bytes);
        let mut q = Packet::<UnicycleBody>::zeroed();
        let short = &bytes[..bytes.len() - 1];
        assert!(matches!(
            decode(short, &mut q),
            Err(WireError::BadRuns { .. })
        ));
        let mut long = bytes.clone();
        long.push(0);
        assert!(matches!(
            decode(&long, &mut q),
            Err(WireError::BadRuns { .. })
        ));
        // A layout name longer than the bytes.
        let name_at = FIXED_BYTES - 2;
        bytes[name_at..name_at + 2].copy_from_slice(&u16::MAX.to_le_bytes());
        assert!(matches!(
            decode(&bytes, &mut q),
            Err(WireError::WrongLength { .. })
        ));
        encode(&sample(), &mut bytes);
        assert!(matches!(
            decode(b"hello", &mut q),
            Err(WireError::BadMagic { len: 5 })
        ));
        let mut huge = bytes.clone();
        huge[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = decode(&huge, &mut q).unwrap_err();
        assert!(e.to_string().contains("`body_bytes`"), "{e}");
        let mut fewer = bytes.clone();
        fewer[8..12].copy_from_slice(&8u32.to_le_bytes());
        let e = decode(&fewer, &mut q).unwrap_err();
        assert_eq!(e, WireError::BadRuns { body_bytes: 8 });
    }

    /// Any bytes at all survive the runs: zero and non-zero words in every arrangement,
    /// runs longer than a count holds, and a tail that is not a whole word.
    #[test]
    fn the_runs_are_lossless_and_never_much_longer_than_the_bytes() {
        let mut body = vec![0u8; 8 * (MAX_RUN + 70_000) + 5];
        for (i, b) in body.iter_mut().enumerate() {
            let word = i / 8;
            if word % 3 == 0 || (1000..1010).contains(&word) || word > MAX_RUN + 20_000 {
                *b = (i % 251) as u8 + 1;
            }
        }
        for len in [0, 3, 8, 13, 8 * 1003, body.len()] {
            let mut out = Vec::new();
            put_runs(&mut out, &body[..len]);
            assert!(
                out.len() <= len + RUN_BYTES * (2 + len / (8 * MAX_RUN)),
                "{len}"
            );
            let mut back = vec![0u8; len];
            read_runs(&out, &mut back).unwrap();
            assert_eq!(back, body[..len], "{len}");
            let mut longer = vec![0u8; len + 8];
            assert!(read_runs(&out, &mut longer).is_err(), "{len}");
        }
    }
}
