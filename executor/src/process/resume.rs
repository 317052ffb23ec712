//! The body a restarted agent resumes from ([`agents::agent::Model::resume`]): the
//! launcher saves the newest body it saw of a dead agent to a file, and the new process
//! reads it (`phalanx agent --resume FILE`).
//!
//! Format: the line `phalanx-resume v1 <layout>`, then the sender, sample index, sample
//! instant and send instant (8 bytes each, little endian), then the body's valid bytes.

use std::path::Path;

use agents::agent::{Body, Stamped, boxed_zeroed};
use anyhow::Context;

const MAGIC: &str = "phalanx-resume v1";

/// A saved body with its header stamps.
pub struct Saved<B: Body> {
    pub from: usize,
    pub sample_index: u64,
    pub sample_ns: i64,
    pub send_ns: i64,
    pub body: Box<B>,
}

impl<B: Body> Saved<B> {
    /// A copy of a received packet.
    pub fn of(p: &Stamped<'_, B>) -> Self {
        Saved {
            from: p.from,
            sample_index: p.sample_index,
            sample_ns: p.sample_ns,
            send_ns: p.send_ns,
            body: Box::new(*p.body),
        }
    }

    pub fn stamped(&self) -> Stamped<'_, B> {
        Stamped {
            from: self.from,
            sample_index: self.sample_index,
            sample_ns: self.sample_ns,
            send_ns: self.send_ns,
            body: &self.body,
        }
    }
}

fn body_bytes<B: Body>(body: &B) -> &[u8] {
    let n = body.valid_bytes().min(std::mem::size_of::<B>());
    // SAFETY: `Body` promises the first `valid_bytes` bytes are initialised plain data.
    unsafe { std::slice::from_raw_parts((body as *const B).cast::<u8>(), n) }
}

/// Writes `saved` to `path`.
pub fn write<B: Body>(path: &Path, saved: &Saved<B>) -> anyhow::Result<()> {
    let mut bytes = format!("{MAGIC} {}\n", B::LAYOUT).into_bytes();
    bytes.extend((saved.from as u64).to_le_bytes());
    bytes.extend(saved.sample_index.to_le_bytes());
    bytes.extend(saved.sample_ns.to_le_bytes());
    bytes.extend(saved.send_ns.to_le_bytes());
    bytes.extend(body_bytes(&*saved.body));
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// Reads a body saved by [`write`] for a body of type `B`; refuses another layout.
pub fn read<B: Body>(path: &Path) -> anyhow::Result<Saved<B>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let want = format!("{MAGIC} {}\n", B::LAYOUT);
    let rest = bytes.strip_prefix(want.as_bytes()).with_context(|| {
        format!(
            "{}: not a resume file of layout {} (it starts with {:?})",
            path.display(),
            B::LAYOUT,
            String::from_utf8_lossy(&bytes[..bytes.len().min(want.len())])
        )
    })?;
    anyhow::ensure!(
        rest.len() >= 32 && rest.len() - 32 <= std::mem::size_of::<B>(),
        "{}: {} bytes after the header, not 32 plus at most a {}-byte body",
        path.display(),
        rest.len(),
        std::mem::size_of::<B>()
    );
    let word = |i: usize| u64::from_le_bytes(rest[i * 8..i * 8 + 8].try_into().expect("8 bytes"));
    let mut body = boxed_zeroed::<B>();
    let tail = &rest[32..];
    // SAFETY: at most size_of::<B>() bytes into a B, every bit pattern of which is a value.
    unsafe {
        std::ptr::copy_nonoverlapping(
            tail.as_ptr(),
            (&mut *body as *mut B).cast::<u8>(),
            tail.len(),
        )
    };
    body.check()
        .with_context(|| format!("{}: the saved body is not valid", path.display()))?;
    Ok(Saved {
        from: word(0) as usize,
        sample_index: word(1),
        sample_ns: word(2) as i64,
        send_ns: word(3) as i64,
        body,
    })
}

#[cfg(test)]
mod tests {
    use agents::agent::BodyError;

    use super::*;

    /// Two bodies of different layouts, as two models would publish.
    #[derive(Clone, Copy)]
    #[repr(C)]
    struct Position {
        sample_ns: i64,
        x: f64,
    }

    #[derive(Clone, Copy)]
    #[repr(C)]
    struct Pose {
        xy: [f64; 2],
    }

    // SAFETY: plain #[repr(C)] numbers without padding; every bit pattern is a value.
    unsafe impl Body for Position {
        const LAYOUT: &'static str = "test.position.v1";
        fn zeroed() -> Self {
            Position {
                sample_ns: 0,
                x: 0.0,
            }
        }
        fn check(&self) -> Result<(), BodyError> {
            Ok(())
        }
    }

    // SAFETY: as for Position.
    unsafe impl Body for Pose {
        const LAYOUT: &'static str = "test.pose.v1";
        fn zeroed() -> Self {
            Pose { xy: [0.0; 2] }
        }
        fn check(&self) -> Result<(), BodyError> {
            Ok(())
        }
    }

    #[test]
    fn a_saved_body_reads_back_and_another_layout_is_refused() {
        let path = std::env::temp_dir().join(format!("phalanx-resume-{}", std::process::id()));
        let mut body = Position::zeroed();
        body.sample_ns = 40;
        body.x = 1.5;
        let stamped = Stamped {
            from: 2,
            sample_index: 4,
            sample_ns: 40,
            send_ns: 41,
            body: &body,
        };
        write(&path, &Saved::of(&stamped)).unwrap();
        let back = read::<Position>(&path).unwrap();
        assert_eq!(
            (back.from, back.sample_index, back.sample_ns, back.send_ns),
            (2, 4, 40, 41)
        );
        assert_eq!((back.body.sample_ns, back.body.x), (40, 1.5));
        let e = read::<Pose>(&path).err().unwrap();
        assert!(e.to_string().contains("not a resume file"), "{e}");
        let _ = std::fs::remove_file(&path);
    }
}
