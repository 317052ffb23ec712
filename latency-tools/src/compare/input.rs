//! What `phalanx compare` reads of an output directory: `summary.json` as JSON (only the
//! fields compared, so that files of an older Phalanx are compared on what they have) and
//! every interval of `histograms.hlog`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use base64::Engine as _;
use hdrhistogram::Histogram;
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};

use super::CompareError;
use super::stats::Counts;

/// One run, simulation or bench configuration: its summary and its interval histograms.
#[derive(Clone, Debug)]
pub struct RunData {
    pub dir: PathBuf,
    pub summary: serde_json::Value,
    /// Per tag (`a<agent>.<metric>`): each interval's start (s) and recorded values (ns).
    pub intervals: BTreeMap<String, Vec<(f64, Counts)>>,
    /// The effective scenario by a content hash: the summary's `scenario_hash`, or for
    /// a run of an older Phalanx the hash of the `scenario.toml` it keeps.
    pub scenario_hash: Option<String>,
}

/// The runs one side of a comparison holds: `dir` itself when it has a `summary.json`,
/// else each of its subdirectories that has one (a directory of repeats), in name order.
pub fn side(dir: &Path) -> Result<Vec<RunData>, CompareError> {
    let meta = std::fs::metadata(dir).map_err(|source| CompareError::Missing {
        path: dir.to_path_buf(),
        source,
    })?;
    if !meta.is_dir() {
        return Err(CompareError::NotADirectory(dir.to_path_buf()));
    }
    if dir.join("summary.json").is_file() {
        return Ok(vec![read(dir)?]);
    }
    let read_dir = std::fs::read_dir(dir).map_err(|source| CompareError::Read {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut repeats: Vec<PathBuf> = read_dir
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("summary.json").is_file())
        .collect();
    repeats.sort();
    if repeats.is_empty() {
        return Err(CompareError::NoSummary(dir.to_path_buf()));
    }
    repeats.iter().map(|d| read(d)).collect()
}

/// One directory with a `summary.json` and a `histograms.hlog`.
pub fn read(dir: &Path) -> Result<RunData, CompareError> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path).map_err(|source| CompareError::Read {
        path: path.clone(),
        source,
    })?;
    let summary: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| CompareError::Json {
            path: path.clone(),
            message: e.to_string(),
        })?;
    if !summary.get("agents").is_some_and(|a| a.is_array()) {
        return Err(CompareError::Field {
            path,
            field: "agents".into(),
            found: short(summary.get("agents")),
            want: "an array of agents, as a run or simulation of Phalanx writes",
        });
    }
    let hlog = dir.join("histograms.hlog");
    let bytes = std::fs::read(&hlog).map_err(|e| CompareError::Hlog {
        path: hlog.clone(),
        message: format!("not readable ({e})"),
    })?;
    let intervals = intervals(&bytes).map_err(|message| CompareError::Hlog {
        path: hlog,
        message,
    })?;
    let scenario_hash = match summary.get("scenario_hash").and_then(|h| h.as_str()) {
        Some(h) => Some(h.to_string()),
        None => std::fs::read(dir.join("scenario.toml"))
            .ok()
            .map(|text| scenario_hash(&text, "")),
    };
    Ok(RunData {
        dir: dir.to_path_buf(),
        summary,
        intervals,
        scenario_hash,
    })
}

/// The content hash of an effective scenario (`summary.json`'s `scenario_hash`): FNV-1a,
/// 64 bits, hex, of the scenario file's text and then of the command line's overrides of
/// it (as `overrides` spells them; empty when none).
pub fn scenario_hash(text: &[u8], overrides: &str) -> String {
    let h = fnv1a(0, text);
    let h = overrides
        .bytes()
        .fold(h, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
    format!("{h:016x}")
}

/// FNV-1a (64 bits) of `bytes`, its offset basis mixed with `salt`.
pub(crate) fn fnv1a(salt: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325 ^ salt, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// A JSON value as an error message shows it: short.
pub(crate) fn short(v: Option<&serde_json::Value>) -> String {
    match v {
        None => "nothing (the field is absent)".into(),
        Some(v) => {
            let s = v.to_string();
            if s.len() > 60 {
                let end = (0..=60).rev().find(|&i| s.is_char_boundary(i)).unwrap_or(0);
                format!("{}...", &s[..end])
            } else {
                s
            }
        }
    }
}

/// Every interval of an HdrHistogram interval log, by tag, as its recorded values.
fn intervals(bytes: &[u8]) -> Result<BTreeMap<String, Vec<(f64, Counts)>>, String> {
    let mut out: BTreeMap<String, Vec<(f64, Counts)>> = BTreeMap::new();
    let mut deserializer = Deserializer::new();
    for (n, entry) in IntervalLogIterator::new(bytes).enumerate() {
        let entry = entry.map_err(|e| format!("entry {}: unreadable ({e:?})", n + 1))?;
        let LogEntry::Interval(interval) = entry else {
            continue;
        };
        let tag = interval
            .tag()
            .map(|t| t.as_str().to_string())
            .ok_or_else(|| format!("interval {}: no tag (Tag=a<agent>.<metric>)", n + 1))?;
        let raw = base64::engine::general_purpose::STANDARD
            .decode(interval.encoded_histogram())
            .map_err(|e| format!("interval {tag}: not base64 ({e})"))?;
        let h: Histogram<u64> = deserializer
            .deserialize(&mut raw.as_slice())
            .map_err(|e| format!("interval {tag}: not an HdrHistogram ({e:?})"))?;
        let counts = h
            .iter_recorded()
            .map(|v| (v.value_iterated_to(), v.count_at_value()))
            .collect();
        out.entry(tag)
            .or_default()
            .push((interval.start_timestamp().as_secs_f64(), counts));
    }
    Ok(out)
}
