//! The histogram log's serializer: the bytes of hdrhistogram's [`V2DeflateSerializer`]
//! (V2 encoding, zlib-compressed at the default level), with one compressor kept for every
//! histogram instead of a new one each: a new compressor zeroes some 300 kB, which
//! dominated writing a long run's log (one histogram per agent, metric and interval).

use std::io::{self, Write as _};

use flate2::Compression;
use flate2::write::ZlibEncoder;
use hdrhistogram::serialization::{Serializer, V2Serializer};
use hdrhistogram::{Counter, Histogram};

/// The cookie of a V2 deflate-compressed histogram.
const V2_COMPRESSED_COOKIE: u32 = 0x1c84_9304 | 0x10;

/// See the module doc.
pub struct HlogSerializer {
    v2: V2Serializer,
    raw: Vec<u8>,
    zlib: ZlibEncoder<Vec<u8>>,
    /// The buffer the next compressed histogram goes into.
    spare: Vec<u8>,
}

impl Default for HlogSerializer {
    fn default() -> Self {
        HlogSerializer::new()
    }
}

impl HlogSerializer {
    pub fn new() -> Self {
        HlogSerializer {
            v2: V2Serializer::new(),
            raw: Vec::new(),
            zlib: ZlibEncoder::new(Vec::new(), Compression::default()),
            spare: Vec::new(),
        }
    }
}

impl Serializer for HlogSerializer {
    type SerializeError = io::Error;

    fn serialize<T: Counter, W: io::Write>(
        &mut self,
        h: &Histogram<T>,
        writer: &mut W,
    ) -> io::Result<usize> {
        self.raw.clear();
        let len = self
            .v2
            .serialize(h, &mut self.raw)
            .map_err(|e| io::Error::other(format!("V2 serialization: {e:?}")))?;
        self.zlib.write_all(&self.raw[..len])?;
        // Finishes this histogram's stream and starts the next in the spare buffer.
        let mut compressed = self.zlib.reset(std::mem::take(&mut self.spare))?;
        writer.write_all(&V2_COMPRESSED_COOKIE.to_be_bytes())?;
        writer.write_all(&(compressed.len() as u32).to_be_bytes())?;
        writer.write_all(&compressed)?;
        let written = compressed.len() + 8;
        compressed.clear();
        self.spare = compressed;
        Ok(written)
    }
}

#[cfg(test)]
mod tests {
    use hdrhistogram::serialization::V2DeflateSerializer;

    use super::*;

    #[test]
    fn the_bytes_are_those_of_hdrhistograms_deflate_serializer_histogram_after_histogram() {
        let mut mine = HlogSerializer::new();
        let mut theirs = V2DeflateSerializer::new();
        let mut h = crate::recorder::new_histogram();
        let mut x: u64 = 12_345;
        for round in 0..40 {
            h.reset();
            for i in 0..(round * 37 + 1) {
                x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                let v = (x >> 20) % (1 + 10u64.pow(1 + (i % 9) as u32));
                h.saturating_record(v);
            }
            let (mut a, mut b) = (Vec::new(), Vec::new());
            let n = mine.serialize(&h, &mut a).unwrap();
            theirs.serialize(&h, &mut b).unwrap();
            assert_eq!(n, a.len());
            assert!(a == b, "round {round}: the bytes differ");
        }
    }
}
