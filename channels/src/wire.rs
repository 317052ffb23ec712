//! A packet on the wire between hosts: only its valid bytes, little-endian.
//!
//! A [`PredictionPacket`] in shared memory is 16 KiB at full capacity, most of it unused
//! (the header says how many entries of each array are valid). Between hosts the bridge
//! sends the header and the valid prefix of each array and nothing else: a few hundred
//! bytes for the paper's horizons. [`decode`] rebuilds the full packet (unused entries
//! zero) and refuses anything whose length does not match what its header announces; the
//! receiving bridge then validates it like any packet before it reaches an agent.
//!
//! Layout: a 4-byte magic `PHX1`, the 72-byte header field by field, then `states`,
//! `inputs`, `leader_phi`, `leader_w`, `ancestor_id`, `ancestor_sample_ns`,
//! `ancestor_state`, `ancestor_input`, each cut to its valid length.

use agents::packet::{ANCESTOR_CAPACITY, HORIZON_CAPACITY};

use crate::packet::{HEADER_BYTES, PacketHeader, PredictionPacket};

/// First bytes of every encoded packet; the digit is the wire format's version.
pub const WIRE_MAGIC: [u8; 4] = *b"PHX1";

/// Largest encoded packet (full capacity).
pub const WIRE_MAX_BYTES: usize = WIRE_MAGIC.len() + crate::packet::PACKET_BYTES;

/// Why received bytes are not a packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error(
        "{len} bytes do not start with the magic `PHX1` (another program, or another wire version)"
    )]
    BadMagic { len: usize },
    #[error("`{field}` = {len} is above the capacity {capacity}")]
    AboveCapacity {
        field: &'static str,
        len: u32,
        capacity: usize,
    },
    #[error("{got} bytes, but the header announces {expected}")]
    WrongLength { got: usize, expected: usize },
}

/// Encoded size of a packet with these lengths.
fn encoded_len(len: usize, leader_len: usize, ancestors: usize) -> usize {
    WIRE_MAGIC.len()
        + HEADER_BYTES
        + len * (3 + 2) * 8
        + leader_len * 2 * 8
        + ancestors * (4 + 8 + 3 * 8 + 2 * 8)
}

fn capped(field: &'static str, len: u32, capacity: usize) -> Result<usize, WireError> {
    if len as usize > capacity {
        Err(WireError::AboveCapacity {
            field,
            len,
            capacity,
        })
    } else {
        Ok(len as usize)
    }
}

/// Appends the valid bytes of `p` to `out` (cleared first). Lengths above capacity are
/// cut to capacity: such a packet fails validation on the receiving side anyway.
pub fn encode(p: &PredictionPacket, out: &mut Vec<u8>) {
    let h = &p.header;
    let len = (h.len as usize).min(HORIZON_CAPACITY);
    let leader_len = (h.leader_len as usize).min(HORIZON_CAPACITY);
    let ancestors = (h.ancestors as usize).min(ANCESTOR_CAPACITY);
    out.clear();
    out.reserve(encoded_len(len, leader_len, ancestors));
    out.extend_from_slice(&WIRE_MAGIC);
    out.extend_from_slice(&h.agent.to_le_bytes());
    out.extend_from_slice(&(len as u32).to_le_bytes());
    out.extend_from_slice(&h.seq.to_le_bytes());
    out.extend_from_slice(&h.epoch.to_le_bytes());
    out.extend_from_slice(&h.sample_index.to_le_bytes());
    out.extend_from_slice(&h.sample_ns.to_le_bytes());
    out.extend_from_slice(&h.send_ns.to_le_bytes());
    out.extend_from_slice(&h.leader_sample_ns.to_le_bytes());
    out.extend_from_slice(&(leader_len as u32).to_le_bytes());
    out.extend_from_slice(&(ancestors as u32).to_le_bytes());
    out.push(h.mode);
    out.push(h.flags);
    out.extend_from_slice(&h.version.to_le_bytes());
    out.extend_from_slice(&h._pad.to_le_bytes());
    let f64s = |out: &mut Vec<u8>, v: &[f64]| {
        for x in v {
            out.extend_from_slice(&x.to_le_bytes());
        }
    };
    f64s(out, p.states[..len].as_flattened());
    f64s(out, p.inputs[..len].as_flattened());
    f64s(out, &p.leader_phi[..leader_len]);
    f64s(out, &p.leader_w[..leader_len]);
    for id in &p.ancestor_id[..ancestors] {
        out.extend_from_slice(&id.to_le_bytes());
    }
    for t in &p.ancestor_sample_ns[..ancestors] {
        out.extend_from_slice(&t.to_le_bytes());
    }
    f64s(out, p.ancestor_state[..ancestors].as_flattened());
    f64s(out, p.ancestor_input[..ancestors].as_flattened());
}

/// Reads little-endian fields off the front of a byte slice whose length was checked.
struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let (head, rest) = self.0.split_at(N);
        self.0 = rest;
        head.try_into().expect("split_at gives N bytes")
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
    fn f64s(&mut self, out: &mut [f64]) {
        for x in out {
            *x = f64::from_le_bytes(self.take());
        }
    }
}

/// Rebuilds the packet in `out` from `bytes`; entries beyond the valid lengths become
/// zero. Checks only the framing: what the packet says is validated by the caller.
pub fn decode(bytes: &[u8], out: &mut PredictionPacket) -> Result<(), WireError> {
    let fixed = WIRE_MAGIC.len() + HEADER_BYTES;
    if bytes.len() < fixed || bytes[..4] != WIRE_MAGIC {
        return Err(WireError::BadMagic { len: bytes.len() });
    }
    let mut r = Reader(&bytes[4..]);
    let agent = r.u32();
    let len_raw = r.u32();
    let seq = r.u64();
    let epoch = r.u64();
    let sample_index = r.u64();
    let sample_ns = r.i64();
    let send_ns = r.i64();
    let leader_sample_ns = r.i64();
    let leader_len_raw = r.u32();
    let ancestors_raw = r.u32();
    let [mode, flags] = r.take();
    let version = u16::from_le_bytes(r.take());
    let pad = r.u32();
    let len = capped("len", len_raw, HORIZON_CAPACITY)?;
    let leader_len = capped("leader_len", leader_len_raw, HORIZON_CAPACITY)?;
    let ancestors = capped("ancestors", ancestors_raw, ANCESTOR_CAPACITY)?;
    let expected = encoded_len(len, leader_len, ancestors);
    if bytes.len() != expected {
        return Err(WireError::WrongLength {
            got: bytes.len(),
            expected,
        });
    }
    *out = PredictionPacket::zeroed();
    out.header = PacketHeader {
        agent,
        len: len_raw,
        seq,
        epoch,
        sample_index,
        sample_ns,
        send_ns,
        leader_sample_ns,
        leader_len: leader_len_raw,
        ancestors: ancestors_raw,
        mode,
        flags,
        version,
        _pad: pad,
    };
    r.f64s(out.states[..len].as_flattened_mut());
    r.f64s(out.inputs[..len].as_flattened_mut());
    r.f64s(&mut out.leader_phi[..leader_len]);
    r.f64s(&mut out.leader_w[..leader_len]);
    for id in &mut out.ancestor_id[..ancestors] {
        *id = r.u32();
    }
    for t in &mut out.ancestor_sample_ns[..ancestors] {
        *t = r.i64();
    }
    r.f64s(out.ancestor_state[..ancestors].as_flattened_mut());
    r.f64s(out.ancestor_input[..ancestors].as_flattened_mut());
    debug_assert!(r.0.is_empty());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PredictionPacket {
        let mut p = PredictionPacket::zeroed();
        p.header.agent = 2;
        p.header.len = 6;
        p.header.seq = 41;
        p.header.epoch = 7_000;
        p.header.sample_index = 12;
        p.header.sample_ns = 240_000_000;
        p.header.send_ns = 240_050_000;
        p.header.leader_sample_ns = 220_000_000;
        p.header.leader_len = 3;
        p.header.ancestors = 2;
        p.header.flags = 3;
        for m in 0..6 {
            p.states[m] = [m as f64, -1.5, 0.25 * m as f64];
            p.inputs[m] = [0.5, -0.125];
        }
        for m in 0..3 {
            p.leader_phi[m] = 0.1 * m as f64;
            p.leader_w[m] = -0.2;
        }
        p.ancestor_id[..2].copy_from_slice(&[0, 1]);
        p.ancestor_sample_ns[..2].copy_from_slice(&[200_000_000, 220_000_000]);
        p.ancestor_state[1] = [1.0, 2.0, 3.0];
        p.ancestor_input[1] = [4.0, 5.0];
        p
    }

    fn same(a: &PredictionPacket, b: &PredictionPacket) -> bool {
        // SAFETY: plain-data packets without padding holes (the layout asserts cover
        // every field), so their bytes are initialised.
        let bytes = |p: &PredictionPacket| unsafe {
            std::slice::from_raw_parts(
                (p as *const PredictionPacket).cast::<u8>(),
                std::mem::size_of::<PredictionPacket>(),
            )
            .to_vec()
        };
        bytes(a) == bytes(b)
    }

    #[test]
    fn a_packet_survives_the_wire_bit_for_bit_in_its_valid_bytes_only() {
        let p = sample();
        let mut bytes = Vec::new();
        encode(&p, &mut bytes);
        assert_eq!(bytes.len(), encoded_len(6, 3, 2));
        assert!(bytes.len() < 800, "{} bytes", bytes.len());
        let mut q = PredictionPacket::zeroed();
        q.states[100] = [9.0; 3]; // garbage beyond the valid part must not survive
        decode(&bytes, &mut q).unwrap();
        assert!(same(&p, &q));
        assert!(q.view().is_ok());
    }

    #[test]
    fn truncated_padded_and_foreign_bytes_are_refused() {
        let mut bytes = Vec::new();
        encode(&sample(), &mut bytes);
        let mut q = PredictionPacket::zeroed();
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
        huge[8..12].copy_from_slice(&(HORIZON_CAPACITY as u32 + 1).to_le_bytes());
        let e = decode(&huge, &mut q).unwrap_err();
        assert!(e.to_string().contains("`len`"), "{e}");
    }
}
