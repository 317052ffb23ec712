//! Like for like: what must be equal for a comparison to mean something (refused
//! otherwise, unless forced), and what is listed because users compare on purpose.

use std::collections::BTreeSet;

use super::input::RunData;
use super::{CompareError, Difference};

/// Whether the runs of one directory are a bench's configurations (they differ in what
/// a comparison must hold equal, or in scenario, mode or horizon), to be compared one by
/// one with the other side's of the same name, rather than repeats of one run.
pub fn are_configurations(runs: &[RunData]) -> bool {
    let (first, rest) = runs.split_at(1.min(runs.len()));
    !differences(first, rest, &LIKE_FOR_LIKE).is_empty()
        || !differences(first, rest, &CONFIGURATION).is_empty()
}

/// Errors when the runs are not like for like (unless `force`); the differences forced.
pub(super) fn unlike(
    a: &[RunData],
    b: &[RunData],
    force: bool,
) -> Result<Vec<Difference>, CompareError> {
    let diffs = differences(a, b, &LIKE_FOR_LIKE);
    if diffs.is_empty() || force {
        return Ok(diffs);
    }
    let what: Vec<&str> = diffs.iter().map(|d| d.what.as_str()).collect();
    let list: Vec<String> = diffs
        .iter()
        .map(|d| {
            format!(
                "{} {} in {} against {} in {}",
                d.what,
                d.b,
                dirs(b),
                d.a,
                dirs(a)
            )
        })
        .collect();
    Err(CompareError::Unlike {
        what: what.join(", "),
        list: list.join("; "),
    })
}

fn dirs(runs: &[RunData]) -> String {
    match runs {
        [one] => one.dir.display().to_string(),
        [first, ..] => format!("{} (and {} more)", first.dir.display(), runs.len() - 1),
        [] => String::new(),
    }
}

/// A setting of a run, as the output shows it.
type Setting = (&'static str, fn(&RunData) -> String);

/// What must be equal for a comparison to mean something.
const LIKE_FOR_LIKE: [Setting; 4] = [
    ("model", |r| field(r, "/model")),
    ("agent count", |r| agents(r).len().to_string()),
    ("period T_s", |r| field(r, "/T_s")),
    ("topology", topology),
];

/// What users compare on purpose, and what tells a bench's configurations apart: listed,
/// never refused.
pub(super) const CONFIGURATION: [Setting; 7] = [
    ("scenario", |r| field(r, "/scenario")),
    ("scenario (content hash)", |r| {
        r.scenario_hash.clone().unwrap_or_else(|| "-".into())
    }),
    ("scenario file", |r| field(r, "/scenario_file")),
    ("mode", |r| field(r, "/mode")),
    ("horizon M", |r| field(r, "/M")),
    ("horizon rule", |r| field(r, "/horizon_rule")),
    ("agent horizons", |r| per_agent(r, "horizon")),
];

/// The circumstances of a run: listed, never refused.
pub(super) const CIRCUMSTANCES: [Setting; 10] = [
    ("seed", |r| field(r, "/seed")),
    ("plant clock (virtual: a simulation)", |r| {
        field(r, "/plant_clock")
    }),
    ("duration_s", |r| field(r, "/duration_s")),
    ("agent cores", |r| per_agent(r, "core")),
    ("agent priorities", |r| per_agent(r, "priority")),
    ("machine cores", |r| field(r, "/machine/cores")),
    ("CPU model", |r| field(r, "/machine/cpu_model")),
    ("kernel", |r| field(r, "/machine/kernel")),
    ("PREEMPT_RT", |r| field(r, "/machine/preempt_rt")),
    ("priorities granted", |r| {
        field(r, "/machine/priorities_granted")
    }),
];

fn field(r: &RunData, pointer: &str) -> String {
    match r.summary.pointer(pointer) {
        None => "-".into(),
        Some(serde_json::Value::String(s)) => s.clone(),
        Some(v) => v.to_string(),
    }
}

pub(super) fn agents(r: &RunData) -> &[serde_json::Value] {
    r.summary["agents"].as_array().map_or(&[], Vec::as_slice)
}

fn per_agent(r: &RunData, key: &str) -> String {
    let v: Vec<String> = agents(r)
        .iter()
        .map(|a| a.get(key).map_or("-".into(), |v| v.to_string()))
        .collect();
    v.join(",")
}

/// The edges the runs' packet metrics show, `j->i` for agent i receiving from j.
fn topology(r: &RunData) -> String {
    let edges: BTreeSet<(u32, u32)> = r
        .intervals
        .keys()
        .filter_map(|tag| {
            let (agent, metric) = tag.strip_prefix('a')?.split_once('.')?;
            let (_, from) = metric.rsplit_once("_from_")?;
            Some((from.parse().ok()?, agent.parse().ok()?))
        })
        .collect();
    let e: Vec<String> = edges.iter().map(|(j, i)| format!("{j}->{i}")).collect();
    e.join(" ")
}

/// The settings in which any run of `a` differs from any of `b`, each side's values
/// joined by ` | `.
pub(super) fn differences(a: &[RunData], b: &[RunData], settings: &[Setting]) -> Vec<Difference> {
    let values = |runs: &[RunData], f: fn(&RunData) -> String| -> BTreeSet<String> {
        runs.iter().map(f).collect()
    };
    settings
        .iter()
        .filter_map(|(what, f)| {
            let (va, vb) = (values(a, *f), values(b, *f));
            if b.is_empty() || va == vb {
                return None;
            }
            let join = |v: BTreeSet<String>| v.into_iter().collect::<Vec<_>>().join(" | ");
            Some(Difference {
                what: what.to_string(),
                a: join(va),
                b: join(vb),
            })
        })
        .collect()
}
