//! The files of `phalanx sweep`: a sweep's runs (one per point of its grid and seed) as
//! outcomes read from each run's `summary.json` by field name, per point as the mean,
//! spread and worst over the seeds; `sweep.csv`, `sweep.json` and `sweep.html`.
//!
//! Any model's summary serves: every number of its top level and its sections is an
//! outcome (`totals.drops`, `condition_26.measured_max`), and of its `agents` the leader's
//! (`leader.steady_error_max_m`) and the largest over the agents (`agents_max.…`); every
//! `true`/`false` whose name ends in `ok` (`condition_26.a_priori_ok`) is a claim, and a
//! point where a claim failed for some seed is marked.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use html_escape::encode_text;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::ReportError;
use crate::plot::{Chart, HeatMap, Series, Style, chart, heat_map};

/// Fields of a summary that are not outcomes: versions, the machine, the seed itself,
/// the agents' identities and placement.
const NOT_OUTCOMES: [&str; 16] = [
    "schema_version",
    "run_schema_version",
    "seed",
    "machine",
    "late_classes",
    "files",
    "hlog_interval_s",
    "metrics",
    "id",
    "pid",
    "core",
    "priority",
    "offset_ns",
    "depth",
    "horizon",
    "tolerance_m",
];

/// What became of one point and seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Ran; every pre-flight check passed.
    Ok,
    /// Ran as with `--force`: a pre-flight check failed (the reason says which).
    Forced,
    /// Not run: the model's parser or validation refused the point (the reason says why).
    Invalid,
    /// Started, but the simulation failed.
    Failed,
}

/// One line of `runs.jsonl`: a point and seed, its status and outcomes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Run {
    pub point: usize,
    /// The point's values, in TOML syntax, in the order of the varied keys.
    pub values: Vec<String>,
    pub seed: u64,
    pub status: Status,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    #[serde(default)]
    pub outcomes: BTreeMap<String, f64>,
    #[serde(default)]
    pub claims: BTreeMap<String, bool>,
}

/// The outcomes and claims of a summary (see the module's documentation).
pub fn outcomes(summary: &Value) -> (BTreeMap<String, f64>, BTreeMap<String, bool>) {
    let (mut numbers, mut claims) = (BTreeMap::new(), BTreeMap::new());
    let Some(top) = summary.as_object() else {
        return (numbers, claims);
    };
    for (k, v) in top.iter().filter(|(k, _)| *k != "agents") {
        flatten(k, v, &mut numbers, &mut claims);
    }
    let agents = top.get("agents").and_then(Value::as_array);
    let leader = top.get("leader").and_then(Value::as_u64).unwrap_or(0) as usize;
    for (i, a) in agents.into_iter().flatten().enumerate() {
        let (mut each, mut each_claims) = (BTreeMap::new(), BTreeMap::new());
        flatten("", a, &mut each, &mut each_claims);
        for (k, v) in each {
            if i == leader {
                numbers.insert(format!("leader.{k}"), v);
            }
            let max = numbers.entry(format!("agents_max.{k}")).or_insert(v);
            *max = max.max(v);
        }
        for (k, ok) in each_claims {
            let all = claims.entry(format!("agents.{k}")).or_insert(true);
            *all &= ok;
        }
    }
    (numbers, claims)
}

/// The numbers and claims of `v` under the dotted `path`.
fn flatten(
    path: &str,
    v: &Value,
    numbers: &mut BTreeMap<String, f64>,
    claims: &mut BTreeMap<String, bool>,
) {
    let last = path.rsplit('.').next().unwrap_or(path);
    if NOT_OUTCOMES.contains(&last) {
        return;
    }
    match v {
        Value::Number(n) => {
            if let Some(x) = n.as_f64().filter(|x| x.is_finite()) {
                numbers.insert(path.to_string(), x);
            }
        }
        Value::Bool(b) if last.ends_with("ok") => {
            claims.insert(path.to_string(), *b);
        }
        Value::Object(m) => {
            for (k, x) in m {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                flatten(&p, x, numbers, claims);
            }
        }
        _ => {}
    }
}

/// Mean, spread (the sample standard deviation; 0 for one seed) and worst (the largest)
/// of an outcome over a point's seeds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub mean: f64,
    pub std: f64,
    pub worst: f64,
    pub seeds: usize,
}

impl Stat {
    pub fn of(xs: &[f64]) -> Option<Stat> {
        let n = xs.len();
        if n == 0 {
            return None;
        }
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = if n > 1 {
            xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64
        } else {
            0.0
        };
        Some(Stat {
            mean,
            std: var.sqrt(),
            worst: xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            seeds: n,
        })
    }
}

/// A point of the grid over its seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Point {
    pub point: usize,
    pub values: BTreeMap<String, Value>,
    /// `ok`, `forced`, `invalid` or `failed`: the worst of its seeds'.
    pub status: Status,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    pub seeds_done: usize,
    pub outcomes: BTreeMap<String, Stat>,
    /// Per claim, the seeds where it failed (0: it held for every seed).
    pub claims_failed: BTreeMap<String, usize>,
}

impl Point {
    /// A claim of the paper failed here: for some seed, or a pre-flight check.
    pub fn marked(&self) -> bool {
        self.status == Status::Forced || self.claims_failed.values().any(|&n| n > 0)
    }
}

/// A sweep as its files describe it.
#[derive(Clone, Debug, Serialize)]
pub struct Sweep {
    pub scenario: String,
    pub command: String,
    /// The varied keys and their values (in TOML syntax).
    pub grid: Vec<(String, Vec<Value>)>,
    pub master_seed: u64,
    pub seeds: Vec<u64>,
    pub points: Vec<Point>,
}

/// The points of a grid from its runs: `values[p]` are point p's values (per key), the
/// runs of any order.
pub fn points(keys: &[String], values: &[Vec<Value>], runs: &[Run]) -> Vec<Point> {
    values
        .iter()
        .enumerate()
        .map(|(p, vals)| {
            let mine: Vec<&Run> = runs.iter().filter(|r| r.point == p).collect();
            let names: BTreeSet<&String> = mine.iter().flat_map(|r| r.outcomes.keys()).collect();
            let outcomes = names
                .into_iter()
                .filter_map(|n| {
                    let xs: Vec<f64> = mine
                        .iter()
                        .filter_map(|r| r.outcomes.get(n))
                        .copied()
                        .collect();
                    Some((n.clone(), Stat::of(&xs)?))
                })
                .collect();
            let mut claims_failed = BTreeMap::new();
            for (n, ok) in mine.iter().flat_map(|r| r.claims.iter()) {
                *claims_failed.entry(n.clone()).or_insert(0) += usize::from(!ok);
            }
            let status = (mine.iter().map(|r| r.status))
                .max_by_key(|s| match s {
                    Status::Ok => 0,
                    Status::Forced => 1,
                    Status::Failed => 2,
                    Status::Invalid => 3,
                })
                .unwrap_or(Status::Ok);
            Point {
                point: p,
                values: keys.iter().cloned().zip(vals.iter().cloned()).collect(),
                status,
                reason: mine.iter().find_map(|r| r.reason.clone()),
                seeds_done: mine
                    .iter()
                    .filter(|r| !matches!(r.status, Status::Invalid))
                    .count(),
                outcomes,
                claims_failed,
            }
        })
        .collect()
}

/// A CSV field, quoted when it must be.
fn field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// `sweep.csv`: one row per point and seed (sorted), the varied keys, the seed, the status
/// and reason, every outcome and every claim any run has (an outcome named as a varied
/// key, e.g. the summary's `M`, is that key's column).
pub fn csv(keys: &[String], runs: &[Run]) -> String {
    let names: BTreeSet<&String> = (runs.iter().flat_map(|r| r.outcomes.keys()))
        .filter(|n| !keys.contains(n))
        .collect();
    let claims: BTreeSet<&String> = runs.iter().flat_map(|r| r.claims.keys()).collect();
    let mut out = String::from("point");
    for k in keys
        .iter()
        .map(String::as_str)
        .chain(["seed", "status", "reason"])
    {
        let _ = write!(out, ",{}", field(k));
    }
    for n in names.iter().chain(claims.iter()) {
        let _ = write!(out, ",{}", field(n));
    }
    out.push('\n');
    let mut sorted: Vec<&Run> = runs.iter().collect();
    sorted.sort_by_key(|r| (r.point, r.seed));
    for r in sorted {
        let _ = write!(out, "{}", r.point);
        for v in &r.values {
            let _ = write!(out, ",{}", field(v));
        }
        let status = serde_json::to_value(r.status).unwrap_or_default();
        let _ = write!(
            out,
            ",{},{},{}",
            r.seed,
            status.as_str().unwrap_or(""),
            field(r.reason.as_deref().unwrap_or(""))
        );
        for n in &names {
            let _ = write!(
                out,
                ",{}",
                r.outcomes.get(*n).map_or(String::new(), |v| v.to_string())
            );
        }
        for n in &claims {
            let _ = write!(
                out,
                ",{}",
                r.claims.get(*n).map_or(String::new(), |v| v.to_string())
            );
        }
        out.push('\n');
    }
    out
}

const STYLE: &str = "body{font-family:sans-serif;margin:2em;max-width:1200px}\
table{border-collapse:collapse;font-size:13px}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}\
th{background:#f4f4f4}tr.marked td{background:#fde8e8}tr.invalid td{color:#888}code{background:#f4f4f4}";

/// The chart of `metric`'s mean over the grid: a heat map for two varied keys (the first
/// across, the second up), lines for one (one line per value of any other key there is
/// none), nothing for more.
fn metric_chart(s: &Sweep, metric: &str) -> Result<Option<String>, ReportError> {
    let mean = |p: &Point| p.outcomes.get(metric).map(|st| st.mean);
    match s.grid.as_slice() {
        [(kx, xs)] => {
            let points: Vec<(f64, f64)> = s
                .points
                .iter()
                .zip(xs)
                .filter_map(|(p, x)| Some((x.as_f64()?, mean(p)?)))
                .collect();
            let marked: Vec<(f64, f64)> = s
                .points
                .iter()
                .zip(xs)
                .filter(|(p, _)| p.marked())
                .filter_map(|(p, x)| Some((x.as_f64()?, mean(p)?)))
                .collect();
            let title = format!("{metric} (mean over the seeds)");
            let mut series = vec![Series {
                name: metric.to_string(),
                style: Style::Line,
                colour: 0,
                points,
            }];
            if !marked.is_empty() {
                series.push(Series {
                    name: "a claim failed".into(),
                    style: Style::Points,
                    colour: 3,
                    points: marked,
                });
            }
            Ok(Some(chart(&Chart {
                title: &title,
                x_label: kx,
                y_label: metric,
                series,
                equal_aspect: false,
                y_from_zero: true,
                log_y: false,
            })?))
        }
        [(kx, xs), (ky, ys)] => {
            let at = |ix: usize, iy: usize| &s.points[ix * ys.len() + iy];
            let title = format!("{metric}, mean over the seeds (red frame: a claim failed)");
            Ok(Some(heat_map(&HeatMap {
                title: &title,
                x_label: kx,
                y_label: ky,
                x_ticks: xs.iter().map(shown).collect(),
                y_ticks: ys.iter().map(shown).collect(),
                values: (0..ys.len())
                    .map(|iy| (0..xs.len()).map(|ix| mean(at(ix, iy))).collect())
                    .collect(),
                marked: (0..ys.len())
                    .map(|iy| (0..xs.len()).map(|ix| at(ix, iy).marked()).collect())
                    .collect(),
            })?))
        }
        _ => Ok(None),
    }
}

/// A JSON value of the grid as a label.
fn shown(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// The chart of `metric` alone (for the guide's image); None without one or two keys.
pub fn svg(s: &Sweep, metric: &str) -> Result<Option<String>, ReportError> {
    metric_chart(s, metric)
}

/// `sweep.html`: the command, a chart per metric, and a table of every point with the
/// metrics' mean, spread and worst and the claims that failed.
pub fn html(s: &Sweep, metrics: &[String]) -> Result<String, ReportError> {
    let mut page = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>phalanx sweep: {}</title><style>{STYLE}</style></head><body>\n<h1>phalanx sweep: {}</h1>\n<p><code>{}</code></p>\n<p>{} points, {} seeds each (master seed {}). Red: a claim failed at the point for some seed (a pre-flight check, condition (26), bound (32)).</p>\n",
        encode_text(&s.scenario),
        encode_text(&s.scenario),
        encode_text(&s.command),
        s.points.len(),
        s.seeds.len(),
        s.master_seed
    );
    for m in metrics {
        if let Some(svg) = metric_chart(s, m)? {
            let _ = writeln!(page, "<figure>{svg}</figure>");
        }
    }
    page.push_str("<table><tr><th>point</th>");
    for (k, _) in &s.grid {
        let _ = write!(page, "<th>{}</th>", encode_text(k));
    }
    page.push_str("<th>status</th><th>seeds</th>");
    for m in metrics {
        let _ = write!(page, "<th>{} mean ± std (worst)</th>", encode_text(m));
    }
    page.push_str("<th>claims failed</th></tr>\n");
    for p in &s.points {
        let class = match (p.status, p.marked()) {
            (Status::Invalid, _) => " class=\"invalid\"",
            (_, true) => " class=\"marked\"",
            _ => "",
        };
        let _ = write!(page, "<tr{class}><td>{}</td>", p.point);
        for (k, _) in &s.grid {
            let v = p.values.get(k).map(shown).unwrap_or_default();
            let _ = write!(page, "<td>{}</td>", encode_text(&v));
        }
        let status = serde_json::to_value(p.status).unwrap_or_default();
        let status = match &p.reason {
            Some(r) => format!("{}: {r}", status.as_str().unwrap_or("")),
            None => status.as_str().unwrap_or("").to_string(),
        };
        let _ = write!(
            page,
            "<td style=\"text-align:left\">{}</td><td>{}</td>",
            encode_text(&status),
            p.seeds_done
        );
        for m in metrics {
            let cell = p.outcomes.get(m).map_or(String::new(), |st| {
                format!("{:.4e} ± {:.1e} ({:.4e})", st.mean, st.std, st.worst)
            });
            let _ = write!(page, "<td>{cell}</td>");
        }
        let failed: Vec<String> = (p.claims_failed.iter())
            .filter(|(_, n)| **n > 0)
            .map(|(c, n)| format!("{c} ({n}/{})", p.seeds_done))
            .collect();
        let _ = writeln!(
            page,
            "<td style=\"text-align:left\">{}</td></tr>",
            encode_text(&failed.join(", "))
        );
    }
    page.push_str("</table>\n</body></html>\n");
    Ok(page)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn every_number_of_a_summary_is_an_outcome_and_every_ok_a_claim() {
        let s = json!({
            "seed": 3, "schema_version": 2, "steady_after_s": 6.5,
            "condition_26": {"a_priori": 0.86, "a_priori_ok": true, "measured_ok": false},
            "totals": {"drops": 12}, "machine": {"cores": 2},
            "agents": [
                {"id": 0, "steady_error_max_m": 1e-4, "cpu_per_sample": {"total": {"mean_us": 6.0}}, "metrics": {"x": {"max_us": 1.0}}},
                {"id": 1, "steady_error_max_m": 3e-4, "prediction_error_max_m": null, "cpu_per_sample": {"total": {"mean_us": 2.0}}}
            ]
        });
        let (n, c) = outcomes(&s);
        let names: Vec<&str> = n.keys().map(String::as_str).collect();
        assert_eq!(
            names,
            [
                "agents_max.cpu_per_sample.total.mean_us",
                "agents_max.steady_error_max_m",
                "condition_26.a_priori",
                "leader.cpu_per_sample.total.mean_us",
                "leader.steady_error_max_m",
                "steady_after_s",
                "totals.drops"
            ]
        );
        assert_eq!(n["agents_max.steady_error_max_m"], 3e-4);
        assert_eq!(n["leader.steady_error_max_m"], 1e-4);
        assert!(c["condition_26.a_priori_ok"]);
        assert!(!c["condition_26.measured_ok"]);
    }

    #[test]
    fn a_points_stats_are_the_mean_the_sample_spread_and_the_largest() {
        let s = Stat::of(&[1.0, 2.0, 6.0]).unwrap();
        assert_eq!((s.mean, s.worst, s.seeds), (3.0, 6.0, 3));
        assert!((s.std - 7f64.sqrt()).abs() < 1e-12);
        assert_eq!(Stat::of(&[2.0]).unwrap().std, 0.0);
        assert_eq!(Stat::of(&[]), None);
    }

    #[test]
    fn a_point_with_a_failed_claim_is_marked_and_the_csv_has_a_row_per_seed() {
        let run = |seed, ok| Run {
            point: 0,
            values: vec!["0.1".into()],
            seed,
            status: Status::Ok,
            reason: None,
            outcomes: BTreeMap::from([("e".to_string(), seed as f64)]),
            claims: BTreeMap::from([("bound_ok".to_string(), ok)]),
        };
        let runs = [run(2, true), run(1, false)];
        let keys = ["network.loss".to_string()];
        let p = points(&keys, &[vec![json!(0.1)]], &runs);
        assert!(p[0].marked());
        assert_eq!(p[0].claims_failed["bound_ok"], 1);
        assert_eq!(p[0].outcomes["e"].mean, 1.5);
        let csv = csv(&keys, &runs);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "point,network.loss,seed,status,reason,e,bound_ok");
        assert_eq!(lines[1], "0,0.1,1,ok,,1,false");
        assert_eq!(lines.len(), 3);
    }
}
