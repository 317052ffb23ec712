//! `phalanx compare`: did a change make a run better or worse, and is the difference real?
//!
//! Each side is one or more output directories of `run`, `simulate` or a bench (a
//! `summary.json` and a `histograms.hlog` each). For every metric both sides have, overall
//! and per agent, at p50, p90, p99, p99.9 and the maximum, and for the rates of deadline
//! misses and lost packets (`counters.drops`), [`compare`] gives the ratio B/A, its
//! confidence interval, a p-value and a verdict:
//! - one run per side: a seeded bootstrap over the `.hlog` intervals (each interval
//!   histogram a resampling unit; [`stats::Grid::bootstrap`]), and the two-proportion
//!   z-test for the rates ([`stats::two_proportions`]);
//! - several runs per side: Mann-Whitney U across the runs' values (as benchstat does;
//!   [`stats::across_runs`]).
//!
//! The p-values of one comparison are corrected together (Benjamini-Hochberg, false
//! discovery rate at the level); a metric is `improved` or `regressed` when its corrected
//! p-value is at most the level and its ratio lies beyond the noise threshold (B/A above
//! 1 + threshold, or below 1 / (1 + threshold)); else `within_noise`. Every metric
//! compared here is better when smaller.

mod alike;
pub mod input;
#[cfg(test)]
mod known_answers;
mod metrics;
pub mod render;
pub mod stats;

pub use alike::are_configurations;

use std::collections::BTreeMap;
use std::path::PathBuf;

use alike::{CIRCUMSTANCES, CONFIGURATION, agents, differences, unlike};
use input::RunData;
use metrics::{curve, rates, side_counts, units};
use stats::{Counts, Estimate, Grid, QUANTILE_NAMES};

/// What stops a comparison before it starts.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error("{}: no such directory ({source}): give a run, simulation or bench output directory (one with summary.json)", path.display())]
    Missing {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{} is not a directory: give a run, simulation or bench output directory", .0.display())]
    NotADirectory(PathBuf),
    #[error("{}: no summary.json in it nor in any of its subdirectories: give the output directory of `phalanx run`, `simulate` or a bench (or a directory of such directories, one per repeat)", .0.display())]
    NoSummary(PathBuf),
    #[error("could not read {}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: not JSON ({message}): it must be the summary.json a Phalanx run writes; rerun the run or simulation", path.display())]
    Json { path: PathBuf, message: String },
    #[error("{}: field `{field}` is {found}; it must be {want}", path.display())]
    Field {
        path: PathBuf,
        field: String,
        found: String,
        want: &'static str,
    },
    #[error("{}: {message}; every run, simulation and bench directory has this HdrHistogram interval log: rerun it (for a run whose launcher died, `phalanx report {}` rebuilds it from the agents' logs)", path.display(), path.parent().map(|p| p.display().to_string()).unwrap_or_default())]
    Hlog { path: PathBuf, message: String },
    #[error(
        "not like for like ({what} differ): {list}; compare runs of one model, agent count, period and topology, or pass --force to compare them anyway"
    )]
    Unlike { what: String, list: String },
}

/// How the verdicts are reached.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Settings {
    /// Test level: the false discovery rate of the Benjamini-Hochberg correction.
    pub alpha: f64,
    /// Noise threshold: a change smaller than this fraction is within noise whatever its
    /// p-value.
    pub threshold: f64,
    /// Bootstrap resamples.
    pub resamples: usize,
    /// Bootstrap seed: the same inputs and seed give the same answer.
    pub seed: u64,
    /// Compare even runs that are not like for like.
    pub force: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            alpha: 0.05,
            threshold: 0.10,
            resamples: 1000,
            seed: 0,
            force: false,
        }
    }
}

/// The runs of one side, and how the output names it.
#[derive(Clone, Debug)]
pub struct Side {
    pub label: String,
    pub runs: Vec<RunData>,
}

/// A metric's verdict.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Improved,
    Regressed,
    WithinNoise,
}

impl Verdict {
    pub fn text(self) -> &'static str {
        match self {
            Verdict::Improved => "improved",
            Verdict::Regressed => "regressed",
            Verdict::WithinNoise => "within noise",
        }
    }
}

/// One tested statistic of one metric.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    /// `all` (every agent, every edge together) or `a<agent>`.
    pub scope: String,
    /// The metric (`lateness`, `transport_from_0`, `deadline_miss_rate`, ...); overall
    /// rows of per-edge metrics read `transport_from_*`.
    pub metric: String,
    /// `p50`, `p90`, `p99`, `p99.9`, `max`, or `rate`.
    pub stat: String,
    /// `us`, or `fraction` for a rate.
    pub unit: &'static str,
    /// The value of each side (the median over its runs with several runs).
    pub a: f64,
    pub b: f64,
    #[serde(flatten)]
    pub estimate: Estimate,
    /// The p-value after the Benjamini-Hochberg correction over the comparison's tests.
    pub q: f64,
    pub verdict: Verdict,
}

/// One named difference between the sides: refused, or listed.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Difference {
    pub what: String,
    pub a: String,
    pub b: String,
}

/// Side B against side A.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Comparison {
    pub a: String,
    pub b: String,
    pub a_runs: Vec<PathBuf>,
    pub b_runs: Vec<PathBuf>,
    /// `bootstrap over intervals` or `Mann-Whitney U across runs`.
    pub method: String,
    /// How many statistics were tested together (the m of the correction).
    pub tested: usize,
    /// Like-for-like differences passed with `--force`.
    pub forced: Vec<Difference>,
    /// Every other setting in which the sides differ.
    pub differences: Vec<Difference>,
    /// Metrics one side has and the other lacks.
    pub missing: Vec<String>,
    pub notes: Vec<String>,
    pub rows: Vec<Row>,
    pub regressed: usize,
    pub improved: usize,
}

/// Every comparison of one `phalanx compare`, with the percentile curves of each side.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    pub schema_version: u32,
    pub settings: Settings,
    pub correction: &'static str,
    pub comparisons: Vec<Comparison>,
    /// Per overall metric, per side: (percentile, value in µs) from 0 to 99.99 %.
    pub curves: Curves,
}

/// Per overall metric, per side (its label): its percentile curve, (percentile, µs).
pub type Curves = BTreeMap<String, Vec<(String, Vec<(f64, f64)>)>>;

/// The version of `compare.json`'s layout.
pub const SCHEMA_VERSION: u32 = 1;

/// Every side after the first against the first.
pub fn compare(sides: &[Side], settings: &Settings) -> Result<Report, CompareError> {
    let (a, rest) = sides.split_first().expect("at least two sides");
    for side in sides {
        unlike(&side.runs[..1], &side.runs[1..], settings.force)?;
    }
    let mut comparisons = Vec::new();
    for b in rest {
        comparisons.push(compare_two(a, b, settings)?);
    }
    let mut curves = Curves::new();
    for side in sides {
        for (family, counts) in side_counts(side) {
            curves
                .entry(family)
                .or_default()
                .push((side.label.clone(), curve(&counts)));
        }
    }
    Ok(Report {
        schema_version: SCHEMA_VERSION,
        settings: settings.clone(),
        correction: "Benjamini-Hochberg (false discovery rate)",
        comparisons,
        curves,
    })
}

/// Several comparisons in one report (a bench's configurations, each against its own
/// baseline): each group's sides after the first against its first.
pub fn compare_groups(groups: &[Vec<Side>], settings: &Settings) -> Result<Report, CompareError> {
    let mut merged: Option<Report> = None;
    for group in groups {
        let r = compare(group, settings)?;
        match &mut merged {
            None => merged = Some(r),
            Some(m) => {
                m.comparisons.extend(r.comparisons);
                for (family, sides) in r.curves {
                    m.curves.entry(family).or_default().extend(sides);
                }
            }
        }
    }
    Ok(merged.expect("at least one group"))
}

/// A stable seed for one metric: the user's seed mixed with the metric's name.
fn seed_of(seed: u64, key: &str) -> u64 {
    input::fnv1a(seed, key.as_bytes())
}

/// A statistic's test before the correction.
struct Tested {
    scope: String,
    metric: String,
    stat: String,
    unit: &'static str,
    a: f64,
    b: f64,
    estimate: Estimate,
}

fn compare_two(a: &Side, b: &Side, settings: &Settings) -> Result<Comparison, CompareError> {
    let forced = unlike(&a.runs, &b.runs, settings.force)?;
    let across = a.runs.len() > 1 && b.runs.len() > 1;
    let mut missing = Vec::new();
    let pair = Pair {
        a,
        b,
        s: settings,
        one_agent: a.runs.iter().chain(&b.runs).all(|r| agents(r).len() == 1),
    };
    let mut tested = if across {
        across_runs(&pair, &mut missing)
    } else {
        bootstrap(&pair, &mut missing)
    };
    tested.sort_by_key(order);
    let q = stats::benjamini_hochberg(&tested.iter().map(|t| t.estimate.p).collect::<Vec<_>>());
    let rows: Vec<Row> = tested
        .into_iter()
        .zip(q)
        .map(|(t, q)| Row {
            verdict: verdict(&t.estimate, q, settings),
            scope: t.scope,
            metric: t.metric,
            stat: t.stat,
            unit: t.unit,
            a: t.a,
            b: t.b,
            estimate: t.estimate,
            q,
        })
        .collect();
    let count = |v: Verdict| rows.iter().filter(|r| r.verdict == v).count();
    Ok(Comparison {
        a: a.label.clone(),
        b: b.label.clone(),
        a_runs: a.runs.iter().map(|r| r.dir.clone()).collect(),
        b_runs: b.runs.iter().map(|r| r.dir.clone()).collect(),
        method: if across {
            "Mann-Whitney U across runs".into()
        } else {
            "bootstrap over intervals".into()
        },
        tested: rows.len(),
        forced,
        differences: [CONFIGURATION.as_slice(), &CIRCUMSTANCES]
            .iter()
            .flat_map(|settings| differences(&a.runs, &b.runs, settings))
            .collect(),
        notes: notes(a, b, across, rows.len(), settings),
        missing,
        regressed: count(Verdict::Regressed),
        improved: count(Verdict::Improved),
        rows,
    })
}

/// Rows in reading order: overall first, then agent by agent; latency metrics, then
/// rates; statistics in quantile order.
fn order(t: &Tested) -> (u32, bool, String, usize) {
    let scope = match t
        .scope
        .strip_prefix('a')
        .and_then(|n| n.parse::<u32>().ok())
    {
        Some(n) => n + 1,
        None => 0,
    };
    let stat = QUANTILE_NAMES
        .iter()
        .position(|s| *s == t.stat)
        .unwrap_or(QUANTILE_NAMES.len());
    (scope, t.unit != "us", t.metric.clone(), stat)
}

fn verdict(e: &Estimate, q: f64, s: &Settings) -> Verdict {
    if q > s.alpha {
        return Verdict::WithinNoise;
    }
    match e.ratio {
        None => Verdict::Regressed,
        Some(r) if r > 1.0 + s.threshold => Verdict::Regressed,
        Some(r) if r < 1.0 / (1.0 + s.threshold) => Verdict::Improved,
        Some(_) => Verdict::WithinNoise,
    }
}

/// Names the keys of one map that the other lacks.
fn name_missing<V, W>(
    a: &BTreeMap<(String, String), V>,
    b: &BTreeMap<(String, String), W>,
    missing: &mut Vec<String>,
) {
    for (k, side, other) in a
        .keys()
        .filter(|k| !b.contains_key(*k))
        .map(|k| (k, "A", "B"))
        .chain(
            b.keys()
                .filter(|k| !a.contains_key(*k))
                .map(|k| (k, "B", "A")),
        )
    {
        missing.push(format!("{} {}: only in {side}, not in {other}", k.0, k.1));
    }
}

/// The two sides of one comparison and how it is made.
struct Pair<'a> {
    a: &'a Side,
    b: &'a Side,
    s: &'a Settings,
    /// One agent's rows are the overall rows: they are tested once.
    one_agent: bool,
}

impl Pair<'_> {
    fn keep<V>(&self, (k, _): &((String, String), V)) -> bool {
        !self.one_agent || k.0 == "all"
    }
}

/// One run per side (or one on either): every interval of every run of a side pooled.
fn bootstrap(pair: &Pair, missing: &mut Vec<String>) -> Vec<Tested> {
    let Pair { a, b, s, .. } = *pair;
    let pooled = |side: &Side| {
        let mut m: BTreeMap<(String, String), Vec<Counts>> = BTreeMap::new();
        for run in &side.runs {
            for (k, u) in units(run).into_iter().filter(|e| pair.keep(e)) {
                m.entry(k).or_default().extend(u);
            }
        }
        m
    };
    let (ua, ub) = (pooled(a), pooled(b));
    name_missing(&ua, &ub, missing);
    let mut out = Vec::new();
    for (key, units_a) in &ua {
        let Some(units_b) = ub.get(key) else { continue };
        let grid = Grid::new(units_a, units_b);
        let seed = seed_of(s.seed, &format!("{}.{}", key.0, key.1));
        let (Some(pa), Some(pb), Some(est)) = (
            grid.point(false),
            grid.point(true),
            grid.bootstrap(s.resamples, seed, 1.0 - s.alpha),
        ) else {
            missing.push(format!("{} {}: no values on one side", key.0, key.1));
            continue;
        };
        for i in 0..QUANTILE_NAMES.len() {
            out.push(latency(key, i, pa[i], pb[i], est[i]));
        }
    }
    let pooled_rates = |side: &Side| {
        let mut m: BTreeMap<(String, String), (u64, u64)> = BTreeMap::new();
        for run in &side.runs {
            for (k, (x, n)) in rates(run).into_iter().filter(|e| pair.keep(e)) {
                let e = m.entry(k).or_default();
                e.0 += x;
                e.1 += n;
            }
        }
        m
    };
    let (ra, rb) = (pooled_rates(a), pooled_rates(b));
    name_missing(&ra, &rb, missing);
    for (key, &(x1, n1)) in &ra {
        let Some(&(x2, n2)) = rb.get(key) else {
            continue;
        };
        let frac = |x: u64, n: u64| if n == 0 { 0.0 } else { x as f64 / n as f64 };
        out.push(rate(
            key,
            frac(x1, n1),
            frac(x2, n2),
            stats::two_proportions(x1, n1, x2, n2, 1.0 - s.alpha),
        ));
    }
    out
}

fn latency(key: &(String, String), i: usize, a: f64, b: f64, estimate: Estimate) -> Tested {
    Tested {
        scope: key.0.clone(),
        metric: key.1.clone(),
        stat: QUANTILE_NAMES[i].into(),
        unit: "us",
        a: a / 1000.0,
        b: b / 1000.0,
        estimate,
    }
}

fn rate(key: &(String, String), a: f64, b: f64, estimate: Estimate) -> Tested {
    Tested {
        scope: key.0.clone(),
        metric: key.1.clone(),
        stat: "rate".into(),
        unit: "fraction",
        a,
        b,
        estimate,
    }
}

/// Several runs per side: each statistic once per run, Mann-Whitney U across the runs.
fn across_runs(pair: &Pair, missing: &mut Vec<String>) -> Vec<Tested> {
    let Pair { a, b, s, .. } = *pair;
    // Per (scope, metric): per run, the quantiles (ns) or the rate.
    let per_run = |side: &Side| {
        let mut lat: BTreeMap<(String, String), Vec<[f64; 5]>> = BTreeMap::new();
        let mut rat: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
        for run in &side.runs {
            for (k, u) in units(run).into_iter().filter(|e| pair.keep(e)) {
                if let Some(q) = Grid::new(&u, &[]).point(false) {
                    lat.entry(k).or_default().push(q);
                }
            }
            for (k, (x, n)) in rates(run).into_iter().filter(|e| pair.keep(e)) {
                if n > 0 {
                    rat.entry(k).or_default().push(x as f64 / n as f64);
                }
            }
        }
        (lat, rat)
    };
    let ((la, ra), (lb, rb)) = (per_run(a), per_run(b));
    name_missing(&la, &lb, missing);
    name_missing(&ra, &rb, missing);
    let level = 1.0 - s.alpha;
    let mut out = Vec::new();
    for (key, va) in &la {
        let Some(vb) = lb.get(key) else { continue };
        for i in 0..QUANTILE_NAMES.len() {
            let xa: Vec<f64> = va.iter().map(|q| q[i]).collect();
            let xb: Vec<f64> = vb.iter().map(|q| q[i]).collect();
            let seed = seed_of(s.seed, &format!("{}.{}.{i}", key.0, key.1));
            let e = stats::across_runs(&xa, &xb, s.resamples, seed, level);
            out.push(latency(key, i, stats::median(&xa), stats::median(&xb), e));
        }
    }
    for (key, xa) in &ra {
        let Some(xb) = rb.get(key) else { continue };
        let seed = seed_of(s.seed, &format!("{}.{}", key.0, key.1));
        let e = stats::across_runs(xa, xb, s.resamples, seed, level);
        out.push(rate(key, stats::median(xa), stats::median(xb), e));
    }
    out
}

/// How many intervals the runs of a side hold (the most of any metric, per run).
fn intervals(side: &Side) -> usize {
    let of_run = |r: &RunData| r.intervals.values().map(Vec::len).max().unwrap_or(0);
    side.runs.iter().map(of_run).sum()
}

fn notes(a: &Side, b: &Side, across: bool, tested: usize, s: &Settings) -> Vec<String> {
    let (na, nb) = (a.runs.len(), b.runs.len());
    let mut notes = vec![format!(
        "level {} with the Benjamini-Hochberg correction over the {tested} statistics tested; a verdict needs a corrected p-value (q) at most {} and a change beyond the noise threshold of {} % (B/A above {:.2} or below {:.2})",
        s.alpha,
        s.alpha,
        s.threshold * 100.0,
        1.0 + s.threshold,
        1.0 / (1.0 + s.threshold)
    )];
    if across {
        let smallest = stats::smallest_mann_whitney_p(na, nb);
        if smallest > s.alpha {
            notes.push(format!(
                "{na} and {nb} runs are too few to call any change: the smallest p-value Mann-Whitney U can give them is {smallest:.3}, above the level {}; repeat each side at least 5 times",
                s.alpha
            ));
        }
    } else {
        notes.push(format!(
            "{na} run(s) of A and {nb} of B: the bootstrap over their intervals ({} and {}) sees the noise within a run, not from one run to the next (often +-30 % on a busy box), so one run per side is too few to call a change for sure; repeat each side (5 runs: --a DIR... --b DIR..., or a directory of repeats) to compare across runs with Mann-Whitney U",
            intervals(a),
            intervals(b)
        ));
    }
    notes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_verdict_needs_significance_and_a_change_beyond_the_threshold() {
        let s = Settings::default();
        let e = |ratio| Estimate {
            ratio,
            ci: None,
            p: 0.0,
        };
        assert_eq!(verdict(&e(Some(1.3)), 0.01, &s), Verdict::Regressed);
        assert_eq!(verdict(&e(Some(1.3)), 0.2, &s), Verdict::WithinNoise);
        assert_eq!(verdict(&e(Some(1.05)), 0.0, &s), Verdict::WithinNoise);
        assert_eq!(verdict(&e(Some(0.5)), 0.0, &s), Verdict::Improved);
        assert_eq!(verdict(&e(None), 0.0, &s), Verdict::Regressed);
    }
}
