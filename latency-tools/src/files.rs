//! The CSV files of a run, written and read back, and atomic file writes.
//!
//! Every file is written to a temporary name in its directory and renamed into place, so
//! a reader never sees half a file. All CSV fields are numbers or plain identifiers, so no
//! quoting is needed (and none is accepted when reading).

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use crate::ReportError;

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Streams what `write` writes to `path` through an [`AtomicFile`]: a large file never has
/// to be held in memory whole, and a failed write leaves nothing half written.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut dyn io::Write) -> io::Result<()>,
) -> Result<(), ReportError> {
    (|| {
        let mut file = AtomicFile::create(path)?;
        write(&mut file)?;
        file.commit()
    })()
    .map_err(|source| ReportError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// A file written, buffered, under a temporary name in its directory (created if missing)
/// and renamed into place by [`AtomicFile::commit`], so a reader never sees half of it.
/// Dropped without a commit, or when the commit fails (a full disk, the file size
/// limit), it removes the temporary file.
///
/// A commit does not force the file to the disk (no fsync): a process that dies, Phalanx
/// or an agent, leaves every committed file whole, and the kernel writes them out as it
/// writes any file. One fsync per file cost a default 400-s `simulate` about 20 ms of its
/// 100 (30 files, each a journal commit on the test box's virtual disk), and a sweep one
/// per file of every run.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    /// `None` once committed.
    out: Option<io::BufWriter<fs::File>>,
}

impl AtomicFile {
    pub fn create(path: &Path) -> io::Result<AtomicFile> {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        fs::create_dir_all(dir)?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
        let out = io::BufWriter::with_capacity(1 << 16, fs::File::create(&tmp)?);
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            out: Some(out),
        })
    }

    /// Flushes the file and renames it into place.
    pub fn commit(mut self) -> io::Result<()> {
        if let Some(out) = self.out.take() {
            drop(out.into_inner().map_err(|e| e.into_error())?);
            fs::rename(&self.tmp, &self.path)?;
        }
        Ok(())
    }
}

impl io::Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        match self.out.as_mut() {
            Some(out) => out.write(buf),
            None => Err(io::Error::other("written after its commit")),
        }
    }

    fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        match self.out.as_mut() {
            Some(out) => out.write_all(buf),
            None => Err(io::Error::other("written after its commit")),
        }
    }

    fn flush(&mut self) -> io::Result<()> {
        self.out.as_mut().map_or(Ok(()), io::Write::flush)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        // Committed, the temporary name is gone already.
        let _ = fs::remove_file(&self.tmp);
    }
}

/// Parses the rows of a CSV file with the expected header one line at a time; `parse`
/// gets the fields of one row.
fn read_csv<T>(
    path: &Path,
    header: &str,
    mut parse: impl FnMut(&[&str]) -> Result<T, String>,
) -> Result<Vec<T>, ReportError> {
    use std::io::BufRead as _;
    let read = |source| ReportError::Read {
        path: path.to_path_buf(),
        source,
    };
    let file = fs::File::open(path).map_err(read)?;
    let mut reader = std::io::BufReader::with_capacity(1 << 16, file);
    let perr = |line: usize, message: String| ReportError::Parse {
        path: path.to_path_buf(),
        line,
        message,
    };
    let width = header.split(',').count();
    let mut rows = Vec::new();
    let mut buf = String::new();
    let mut number = 0;
    loop {
        buf.clear();
        if reader.read_line(&mut buf).map_err(read)? == 0 {
            break;
        }
        number += 1;
        let line = buf.strip_suffix('\n').unwrap_or(&buf);
        let line = line.strip_suffix('\r').unwrap_or(line);
        if number == 1 {
            if line != header {
                return Err(perr(1, format!("header is `{line}`, expected `{header}`")));
            }
            continue;
        }
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != width {
            return Err(perr(
                number,
                format!("{} fields, expected {width}", fields.len()),
            ));
        }
        rows.push(parse(&fields).map_err(|m| perr(number, m))?);
    }
    if number == 0 {
        return Err(perr(1, format!("header is ``, expected `{header}`")));
    }
    Ok(rows)
}

/// A time in seconds as the CSV files write it (`{:.9}` of [`secs`]): read back as the
/// exact value [`secs`] gave, through its nanoseconds.
fn time_field(field: &str, name: &str) -> Result<f64, String> {
    match nanos_of(field) {
        Some(ns) => Ok(secs(ns)),
        None => num(field, name),
    }
}

/// The nanoseconds of a decimal with exactly nine places, if it is one.
fn nanos_of(text: &str) -> Option<i64> {
    let (negative, body) = match text.strip_prefix('-') {
        Some(body) => (true, body),
        None => (false, text),
    };
    let (whole, frac) = body.split_once('.')?;
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if frac.len() != 9 || !digits(whole) || !digits(frac) {
        return None;
    }
    let ns = whole
        .parse::<i64>()
        .ok()?
        .checked_mul(1_000_000_000)?
        .checked_add(frac.parse::<i64>().ok()?)?;
    Some(if negative { -ns } else { ns })
}

fn num<T: std::str::FromStr>(field: &str, name: &str) -> Result<T, String> {
    field
        .parse()
        .map_err(|_| format!("{name} `{field}` is not a number"))
}

/// Empty fields are NaN (an absent value).
fn real(field: &str, name: &str) -> Result<f64, String> {
    if field.is_empty() {
        Ok(f64::NAN)
    } else {
        num(field, name)
    }
}

/// A real number as the CSV files write it: shortest round-trip text, empty when not
/// finite. Formats in place (no `String` per field).
struct Real(f64);

impl std::fmt::Display for Real {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.is_finite() {
            write!(f, "{}", self.0)
        } else {
            Ok(())
        }
    }
}

/// Appends `v` as [`Real`] writes it (`{}` of a finite f64: the shortest digits that read
/// back as `v`, laid out without an exponent; nothing when not finite), through `zmij`'s
/// shortest digits: the same bytes, several times faster than `core::fmt` (17 ns a value
/// against ryu's 38 ns on the 2-vCPU test box, 2026-12-25).
fn push_real(out: &mut Vec<u8>, v: f64) {
    if !v.is_finite() {
        return;
    }
    let mut buf = zmij::Buffer::new();
    let text = buf.format_finite(v).as_bytes();
    if push_plain_real(out, v, text) {
        return;
    }
    let (negative, text) = match text.split_first() {
        Some((b'-', rest)) => (true, rest),
        _ => (false, text),
    };
    // zmij writes `a.b`, `a.be±x` or `ae±x`: the digits of a and b, the point after a.
    let (mantissa, exponent) = match text.iter().position(|&b| b == b'e') {
        Some(e) => (&text[..e], parse_exponent(&text[e + 1..])),
        None => (text, 0),
    };
    let mut digits = [0u8; 24];
    let (mut len, mut point) = (0usize, None);
    for &b in mantissa {
        if b == b'.' {
            point = Some(len);
        } else {
            digits[len] = b;
            len += 1;
        }
    }
    // The value is 0.d1 d2 .. dn x 10^exp.
    let mut exp = point.unwrap_or(len) as i32 + exponent;
    let lead = digits[..len].iter().take_while(|&&d| d == b'0').count();
    let digits = &digits[lead..len];
    exp -= lead as i32;
    let digits = &digits[..digits.len() - digits.iter().rev().take_while(|&&d| d == b'0').count()];
    // Two shortest candidates equally near `v` (zmij may take the even one, core::fmt the
    // larger) need v = (2d + 1) 10^q / 2, q = exp - n: v's lowest set bit is 2^(q - 1).
    if !digits.is_empty() && lowest_bit_exponent(v) == exp - digits.len() as i32 - 1 {
        use std::io::Write as _;
        let _ = write!(out, "{v}");
        return;
    }
    if negative {
        out.push(b'-');
    }
    if digits.is_empty() {
        out.push(b'0');
    } else if exp <= 0 {
        out.extend_from_slice(b"0.");
        out.resize(out.len() + (-exp) as usize, b'0');
        out.extend_from_slice(digits);
    } else if (exp as usize) < digits.len() {
        let (whole, frac) = digits.split_at(exp as usize);
        out.extend_from_slice(whole);
        out.push(b'.');
        out.extend_from_slice(frac);
    } else {
        out.extend_from_slice(digits);
        out.resize(out.len() + exp as usize - digits.len(), b'0');
    }
}

/// The common case of [`push_real`]: zmij wrote `text` without an exponent (`-a.b`, `a.0`),
/// which core::fmt writes the same but for the `.0`; false (nothing written) otherwise.
fn push_plain_real(out: &mut Vec<u8>, v: f64, text: &[u8]) -> bool {
    if v == 0.0 || text.contains(&b'e') {
        return false;
    }
    let Some(point) = text.iter().position(|&b| b == b'.') else {
        return false;
    };
    let (whole, frac) = (&text[..point], &text[point + 1..]);
    // The last digit's place, 10^q (see the tie in `push_real`).
    let (shown, q) = if frac == b"0" {
        let zeros = whole.iter().rev().take_while(|&&d| d == b'0').count();
        (whole, zeros as i32)
    } else {
        (text, -(frac.len() as i32))
    };
    if lowest_bit_exponent(v) == q - 1 {
        return false;
    }
    out.extend_from_slice(shown);
    true
}

/// The e of a finite, non-zero `v` = m 2^e with m odd.
fn lowest_bit_exponent(v: f64) -> i32 {
    let bits = v.to_bits();
    let field = ((bits >> 52) & 0x7ff) as i32;
    let fraction = bits & ((1 << 52) - 1);
    let (m, e) = if field == 0 {
        (fraction, -1074)
    } else {
        (fraction | (1 << 52), field - 1075)
    };
    e + m.trailing_zeros() as i32
}

/// The decimal exponent zmij wrote after its `e` (`-9`, `+20`).
fn parse_exponent(text: &[u8]) -> i32 {
    let (sign, body) = match text.split_first() {
        Some((b'-', rest)) => (-1, rest),
        Some((b'+', rest)) => (1, rest),
        _ => (1, text),
    };
    sign * body.iter().fold(0i32, |n, &d| n * 10 + i32::from(d - b'0'))
}

/// Below this many seconds `{:.9}` of a time is its nanoseconds' text (the f64's error is
/// far below half a nanosecond).
const EXACT_NS_BELOW_S: f64 = 1e5;

/// Appends `t_s` as `{:.9}` writes it: from its nanoseconds with integer text when the
/// time is small enough for that to be exact and within a quarter of a nanosecond of a
/// whole one (every time [`secs`] gives), through `core::fmt` otherwise.
fn push_secs9(out: &mut Vec<u8>, t_s: f64) {
    let scaled = t_s * 1e9;
    let plain = t_s.abs() < EXACT_NS_BELOW_S
        && (scaled - scaled.round()).abs() < 0.25
        && !(t_s == 0.0 && t_s.is_sign_negative());
    if !plain {
        use std::io::Write as _;
        let _ = write!(out, "{t_s:.9}");
        return;
    }
    let ns = scaled.round() as i64;
    if ns < 0 || t_s < 0.0 {
        out.push(b'-');
    }
    let ns = ns.unsigned_abs();
    push_int(out, ns / 1_000_000_000);
    out.push(b'.');
    let mut frac = itoa::Buffer::new();
    let frac = frac.format(ns % 1_000_000_000).as_bytes();
    out.resize(out.len() + 9 - frac.len(), b'0');
    out.extend_from_slice(frac);
}

fn push_int(out: &mut Vec<u8>, n: impl itoa::Integer) {
    out.extend_from_slice(itoa::Buffer::new().format(n).as_bytes());
}

/// ns since t0 to seconds, exactly as written in the CSV files.
pub fn secs(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

/// One row of `trajectories.csv`: one sample of one agent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectoryRow {
    pub t_s: f64,
    pub agent: u32,
    pub x: f64,
    pub y: f64,
    pub phi: f64,
    pub v: f64,
    pub w: f64,
    pub e_x: f64,
    pub e_y: f64,
}

pub const TRAJECTORIES_HEADER: &str = "t,agent,x,y,phi,v,w,e_x,e_y";

/// Writes `trajectories.csv`: the header, then one line per row.
pub fn write_trajectories(
    s: &mut dyn std::io::Write,
    rows: &[TrajectoryRow],
) -> std::io::Result<()> {
    write_rows(s, TRAJECTORIES_HEADER, rows, push_trajectory_row)
}

/// Writes `header`, then each of `rows` as a line `push` lays out.
fn write_rows<R>(
    s: &mut dyn std::io::Write,
    header: &str,
    rows: &[R],
    push: fn(&mut Vec<u8>, &R),
) -> std::io::Result<()> {
    writeln!(s, "{header}")?;
    let mut line = Vec::with_capacity(256);
    for r in rows {
        line.clear();
        push(&mut line, r);
        s.write_all(&line)?;
    }
    Ok(())
}

/// Appends one line of `trajectories.csv` to `out` (see [`write_trajectories`]).
pub fn push_trajectory_row(out: &mut Vec<u8>, r: &TrajectoryRow) {
    push_secs9(out, r.t_s);
    out.push(b',');
    push_int(out, r.agent);
    for v in [r.x, r.y, r.phi, r.v, r.w, r.e_x, r.e_y] {
        out.push(b',');
        push_real(out, v);
    }
    out.push(b'\n');
}

pub fn read_trajectories(path: &Path) -> Result<Vec<TrajectoryRow>, ReportError> {
    read_csv(path, TRAJECTORIES_HEADER, trajectory_fields)
}

fn trajectory_fields(f: &[&str]) -> Result<TrajectoryRow, String> {
    Ok(TrajectoryRow {
        t_s: time_field(f[0], "t")?,
        agent: num(f[1], "agent")?,
        x: real(f[2], "x")?,
        y: real(f[3], "y")?,
        phi: real(f[4], "phi")?,
        v: real(f[5], "v")?,
        w: real(f[6], "w")?,
        e_x: real(f[7], "e_x")?,
        e_y: real(f[8], "e_y")?,
    })
}

/// One row of `packets.csv`: one packet on one edge. Times in s since t0; `age` is
/// t_visible - t_sample (how old the sender's stamp was when the receiver could use it),
/// empty for packets that were never delivered.
#[derive(Clone, Debug, PartialEq)]
pub struct PacketRow {
    pub t_send_s: f64,
    pub t_recv_s: f64,
    pub from: u32,
    pub to: u32,
    pub age_s: f64,
    pub t_sample_s: f64,
    pub t_visible_s: f64,
    /// `delivered`, `dropped` or `rejected`.
    pub fate: String,
}

impl PacketRow {
    /// Publication to visibility at the receiver (network plus injected delay), s.
    pub fn delay_s(&self) -> f64 {
        self.t_visible_s - self.t_send_s
    }
}

pub const PACKETS_HEADER: &str = "t_send,t_recv,from,to,age,t_sample,t_visible,fate";

/// Writes `packets.csv`: the header, then one line per row.
pub fn write_packets(s: &mut dyn std::io::Write, rows: &[PacketRow]) -> std::io::Result<()> {
    write_rows(s, PACKETS_HEADER, rows, push_packet_row)
}

/// Appends one line of `packets.csv` to `out` (see [`write_packets`]).
pub fn push_packet_row(out: &mut Vec<u8>, r: &PacketRow) {
    push_packet_fields(out, r, &r.fate);
}

/// Appends one line of `packets.csv` of `r`'s times and ends with `fate` (what a row
/// without its own `fate` text writes).
pub(crate) fn push_packet_fields(out: &mut Vec<u8>, r: &PacketRow, fate: &str) {
    push_secs9(out, r.t_send_s);
    out.push(b',');
    push_real(out, r.t_recv_s);
    out.push(b',');
    push_int(out, r.from);
    out.push(b',');
    push_int(out, r.to);
    for v in [r.age_s, r.t_sample_s, r.t_visible_s] {
        out.push(b',');
        push_real(out, v);
    }
    out.push(b',');
    out.extend_from_slice(fate.as_bytes());
    out.push(b'\n');
}

pub fn read_packets(path: &Path) -> Result<Vec<PacketRow>, ReportError> {
    read_csv(path, PACKETS_HEADER, packet_fields)
}

fn packet_fields(f: &[&str]) -> Result<PacketRow, String> {
    Ok(PacketRow {
        t_send_s: time_field(f[0], "t_send")?,
        t_recv_s: real(f[1], "t_recv")?,
        from: num(f[2], "from")?,
        to: num(f[3], "to")?,
        age_s: real(f[4], "age")?,
        t_sample_s: real(f[5], "t_sample")?,
        t_visible_s: real(f[6], "t_visible")?,
        fate: f[7].to_string(),
    })
}

pub const REFERENCE_HEADER: &str = "t,x,y";

/// `reference.csv`: `{t},{x},{y}` of every point, finite values through [`push_real`] (the
/// same text, about a tenth of the time of `core::fmt`).
pub fn reference_csv(points: &[(f64, f64, f64)]) -> Vec<u8> {
    let mut s = Vec::with_capacity(REFERENCE_HEADER.len() + 1 + 64 * points.len());
    s.extend_from_slice(REFERENCE_HEADER.as_bytes());
    s.push(b'\n');
    for &(t, x, y) in points {
        for (i, v) in [t, x, y].into_iter().enumerate() {
            if i > 0 {
                s.push(b',');
            }
            if v.is_finite() {
                push_real(&mut s, v);
            } else {
                use std::io::Write as _;
                let _ = write!(s, "{v}");
            }
        }
        s.push(b'\n');
    }
    s
}

pub fn read_reference(path: &Path) -> Result<Vec<(f64, f64, f64)>, ReportError> {
    read_csv(path, REFERENCE_HEADER, |f| {
        Ok((num(f[0], "t")?, num(f[1], "x")?, num(f[2], "y")?))
    })
}

/// One row of `events.csv`: a deadline miss, late release, late or lost packet, ...
#[derive(Clone, Debug, PartialEq)]
pub struct EventRow {
    pub t_s: f64,
    pub agent: u32,
    pub kind: &'static str,
    /// The other end of the edge, for packet events.
    pub peer: Option<u32>,
    /// The value that made it an event (lateness, age, latency, compute time), µs.
    pub value_us: f64,
}

pub const EVENTS_HEADER: &str = "t,agent,kind,peer,value_us";

pub fn events_csv(rows: &[EventRow]) -> String {
    let mut s = String::from(EVENTS_HEADER);
    s.push('\n');
    for r in rows {
        let _ = write_event_row(&mut s, r);
    }
    s
}

/// One line of `events.csv` (see [`events_csv`]).
pub fn write_event_row(s: &mut impl std::fmt::Write, r: &EventRow) -> std::fmt::Result {
    let peer = r.peer.map(|p| p.to_string()).unwrap_or_default();
    writeln!(
        s,
        "{:.9},{},{},{peer},{}",
        r.t_s,
        r.agent,
        r.kind,
        Real(r.value_us)
    )
}

/// File names inside a run directory.
pub const SUMMARY_JSON: &str = "summary.json";
pub const METRICS_CSV: &str = "metrics.csv";
pub const EVENTS_CSV: &str = "events.csv";
pub const TRAJECTORIES_CSV: &str = "trajectories.csv";
pub const PACKETS_CSV: &str = "packets.csv";
pub const REFERENCE_CSV: &str = "reference.csv";
/// The timeline of a real run (Chrome trace event format), see [`crate::trace`].
pub const TRACE_JSON: &str = "trace.json";
pub const HLOG: &str = "histograms.hlog";
/// Directory of the `.hgrm` files, one per agent and metric: `hgrm/<tag>.hgrm`.
pub const HGRM_DIR: &str = "hgrm";
pub const REPORT_HTML: &str = "report.html";

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn tmp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("latency-tools-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn trajectories_round_trip_including_absent_values() {
        let dir = tmp_dir("traj");
        let rows = vec![
            TrajectoryRow {
                t_s: 0.02,
                agent: 1,
                x: 1.5,
                y: -0.25,
                phi: 0.1,
                v: 1.0,
                w: 0.0,
                e_x: 1e-9,
                e_y: 0.0,
            },
            TrajectoryRow {
                t_s: 0.04,
                agent: 2,
                x: f64::NAN,
                y: 0.0,
                phi: 0.0,
                v: 0.0,
                w: 0.0,
                e_x: 0.0,
                e_y: 0.0,
            },
        ];
        let path = dir.join("t.csv");
        write_atomic_with(&path, |w| write_trajectories(w, &rows)).unwrap();
        let back = read_trajectories(&path).unwrap();
        assert_eq!(back[0], rows[0]);
        assert!(back[1].x.is_nan());
        assert_eq!(
            fs::read_dir(&dir).unwrap().count(),
            1,
            "no temporary file is left"
        );
        fs::remove_dir_all(&dir).unwrap();
    }

    /// A reproducible spread of doubles: random bit patterns, and values near the
    /// magnitudes and times the files hold.
    fn doubles(n: usize) -> Vec<f64> {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut v = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.1,
            1e-9,
            1e20,
            1e21,
            1e300,
            5e-324,
            1.0 / 1024.0,
        ];
        while v.len() < n {
            let bits = next();
            let x = f64::from_bits(bits);
            v.push(x);
            v.push((bits % 4_000_000_000_000) as f64 * 1e-9);
            v.push(-((bits % 40_000_000) as f64) * 1e-9);
            v.push((bits >> 11) as f64 / (1u64 << 53) as f64 * 3.0 - 1.5);
            v.push(((bits >> 40) as f64) / 1024.0 * 1e-6);
        }
        v
    }

    #[test]
    fn fast_field_text_is_the_text_of_core_fmt() {
        let mut out = Vec::new();
        for x in doubles(400_000) {
            out.clear();
            push_real(&mut out, x);
            assert_eq!(String::from_utf8_lossy(&out), Real(x).to_string(), "{x:e}");
            out.clear();
            push_secs9(&mut out, x);
            assert_eq!(String::from_utf8_lossy(&out), format!("{x:.9}"), "{x:e}");
        }
    }

    #[test]
    fn the_reference_file_is_the_text_of_core_fmt() {
        let mut values = doubles(30_000);
        values.extend([f64::NAN, f64::INFINITY, f64::NEG_INFINITY]);
        let points: Vec<(f64, f64, f64)> =
            values.chunks_exact(3).map(|c| (c[0], c[1], c[2])).collect();
        let mut expected = format!("{REFERENCE_HEADER}\n");
        for (t, x, y) in &points {
            expected.push_str(&format!("{t},{x},{y}\n"));
        }
        assert_eq!(String::from_utf8(reference_csv(&points)).unwrap(), expected);
    }

    #[test]
    fn a_wrong_header_names_the_file_and_line() {
        let dir = tmp_dir("hdr");
        let path = dir.join("p.csv");
        write_atomic(&path, b"a,b\n1,2\n").unwrap();
        let e = read_packets(&path).unwrap_err().to_string();
        assert!(e.contains("p.csv") && e.contains(":1:"), "{e}");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn write_atomic_into_a_missing_parent_that_cannot_be_created_fails_naming_the_file() {
        let e = write_atomic(Path::new("/proc/nope/x.csv"), b"x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("/proc/nope/x.csv"), "{e}");
    }

    #[test]
    fn an_atomic_file_appears_whole_at_its_commit_and_not_at_all_when_dropped() {
        use std::io::Write as _;
        let dir = tmp_dir("atomic");
        let path = dir.join("a.csv");
        let mut f = AtomicFile::create(&path).unwrap();
        f.write_all(b"a,b\n").unwrap();
        assert!(!path.exists(), "not before its commit");
        f.commit().unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"a,b\n");
        let mut g = AtomicFile::create(&dir.join("b.csv")).unwrap();
        g.write_all(b"half").unwrap();
        drop(g);
        let names: Vec<_> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["a.csv"], "no temporary file is left");
        fs::remove_dir_all(&dir).unwrap();
    }
}
