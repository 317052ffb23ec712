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
//! Layout: a 4-byte magic `PHX2`, the 64-byte header field by field (little-endian), the
//! body's size (u32), its layout name's length (u16) and the name, then the body's valid
//! bytes as they lie in memory.

use agents::agent::Body;

use crate::packet::{HEADER_BYTES, Packet, PacketHeader};

/// First bytes of every encoded packet; the digit is the wire format's version.
pub const WIRE_MAGIC: [u8; 4] = *b"PHX2";

/// Bytes before the layout name: magic, header, body size, name length.
const FIXED_BYTES: usize = WIRE_MAGIC.len() + HEADER_BYTES + 4 + 2;

// Bodies cross as the bytes they are in memory: both ends must share the byte order, and
// every target Phalanx builds for is little-endian, like the header's encoding.
const _: () = assert!(cfg!(target_endian = "little"));

/// Largest encoded packet with body `B` (its full size).
pub fn wire_max_bytes<B: Body>() -> usize {
    FIXED_BYTES + B::LAYOUT.len() + std::mem::size_of::<B>()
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
    out.extend_from_slice(body);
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
    let Some((layout, body)) = r.0.split_at_checked(layout_len) else {
        return Err(WireError::WrongLength {
            got: bytes.len(),
            expected: FIXED_BYTES + layout_len,
        });
    };
    check_body_kind::<B>(layout, size)?;
    if header.body_bytes as usize > std::mem::size_of::<B>() {
        return Err(WireError::AboveCapacity {
            len: header.body_bytes,
            capacity: std::mem::size_of::<B>(),
        });
    }
    if body.len() != header.body_bytes as usize {
        return Err(WireError::WrongLength {
            got: bytes.len(),
            expected: FIXED_BYTES + layout_len + header.body_bytes as usize,
        });
    }
    *out = Packet::zeroed();
    out.header = header;
    // SAFETY: `body` is at most the size of `B` (checked above), and every bit pattern is
    // a `B` (the `Body` contract), so overwriting a prefix of the body leaves a `B`.
    unsafe {
        std::ptr::copy_nonoverlapping(
            body.as_ptr(),
            (&mut out.body as *mut B).cast::<u8>(),
            body.len(),
        );
    }
    Ok(())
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
        let expected = FIXED_BYTES + UnicycleBody::LAYOUT.len() + p.body.valid_bytes();
        assert_eq!(bytes.len(), expected);
        assert!(
            bytes.len() < wire_max_bytes::<UnicycleBody>() / 2,
            "{}",
            bytes.len()
        );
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
            Err(WireError::WrongLength { .. })
        ));
        let mut long = bytes.clone();
        long.push(0);
        assert!(matches!(
            decode(&long, &mut q),
            Err(WireError::WrongLength { .. })
        ));
        assert!(matches!(
            decode(b"hello", &mut q),
            Err(WireError::BadMagic { len: 5 })
        ));
        let mut huge = bytes.clone();
        huge[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = decode(&huge, &mut q).unwrap_err();
        assert!(e.to_string().contains("`body_bytes`"), "{e}");
    }
}
