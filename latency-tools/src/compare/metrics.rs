//! What is compared of a run: the resampling units of every metric (per agent, and
//! overall), the rates, and the percentile curves of the plots.

use std::collections::BTreeMap;

use super::input::RunData;
use super::stats::Counts;
use super::{Side, alike::agents};

/// The overall name of a metric: `transport_from_0` -> `transport_from_*`.
pub(super) fn family(metric: &str) -> String {
    match metric.rsplit_once("_from_") {
        Some((base, from)) if from.chars().all(|c| c.is_ascii_digit()) => {
            format!("{base}_from_*")
        }
        _ => metric.to_string(),
    }
}

/// One run's resampling units per (scope, metric): each tag's intervals for its agent,
/// and for `all` the intervals of every tag of a family summed by interval start.
pub(super) fn units(run: &RunData) -> BTreeMap<(String, String), Vec<Counts>> {
    let mut out: BTreeMap<(String, String), Vec<Counts>> = BTreeMap::new();
    let mut overall: BTreeMap<String, BTreeMap<u64, Counts>> = BTreeMap::new();
    for (tag, intervals) in &run.intervals {
        let Some((scope, metric)) = tag.split_once('.') else {
            continue;
        };
        out.insert(
            (scope.to_string(), metric.to_string()),
            intervals.iter().map(|(_, c)| c.clone()).collect(),
        );
        let by_start = overall.entry(family(metric)).or_default();
        for (start, counts) in intervals {
            let slot = by_start.entry((start * 1000.0).round() as u64).or_default();
            slot.extend_from_slice(counts);
        }
    }
    for (family, by_start) in overall {
        let units = by_start.into_values().map(merged).collect();
        out.insert(("all".into(), family), units);
    }
    out
}

/// (value, count) pairs in value order, each value once with its counts summed.
pub(super) fn merged(mut counts: Counts) -> Counts {
    counts.sort_unstable_by_key(|c| c.0);
    let mut out: Counts = Vec::with_capacity(counts.len());
    for (v, c) in counts {
        match out.last_mut() {
            Some(last) if last.0 == v => last.1 += c,
            _ => out.push((v, c)),
        }
    }
    out
}

/// The overall metrics of every run of a side, all intervals together.
pub(super) fn side_counts(side: &Side) -> BTreeMap<String, Counts> {
    let mut all: BTreeMap<String, Counts> = BTreeMap::new();
    for run in &side.runs {
        for ((scope, metric), units) in units(run) {
            if scope == "all" {
                all.entry(metric)
                    .or_default()
                    .extend(units.into_iter().flatten());
            }
        }
    }
    all.into_iter().map(|(k, c)| (k, merged(c))).collect()
}

/// An HdrHistogram percentile curve: (percentile, µs) from 0 % to 99.99 %, evenly spaced
/// in log(1 / (1 - q)), and the maximum at 100 %.
pub(super) fn curve(counts: &Counts) -> Vec<(f64, f64)> {
    let total: u64 = counts.iter().map(|c| c.1).sum();
    if total == 0 {
        return Vec::new();
    }
    let at = |q: f64| -> f64 {
        let rank = ((q * total as f64).ceil() as u64).max(1);
        let mut cumulative = 0;
        for &(v, c) in counts {
            cumulative += c;
            if cumulative >= rank {
                return v as f64 / 1000.0;
            }
        }
        counts.last().map_or(0.0, |c| c.0 as f64 / 1000.0)
    };
    (0..=80)
        .map(|i| {
            let q = 1.0 - 10f64.powf(-(i as f64) / 20.0);
            (q * 100.0, at(q))
        })
        .collect()
}

/// A rate per (scope, name): (events, opportunities) summed over the side's runs, or per
/// run.
pub(super) fn rates(run: &RunData) -> BTreeMap<(String, String), (u64, u64)> {
    let mut out: BTreeMap<(String, String), (u64, u64)> = BTreeMap::new();
    for agent in agents(run) {
        let scope = format!("a{}", agent["id"].as_u64().unwrap_or(0));
        let counter = |k: &str| agent["counters"][k].as_u64().or_else(|| agent[k].as_u64());
        let mut add = |name: &str, x: Option<u64>, n: Option<u64>| {
            if let (Some(x), Some(n)) = (x, n) {
                for s in [scope.clone(), "all".into()] {
                    let e = out.entry((s, name.to_string())).or_default();
                    e.0 += x;
                    e.1 += n;
                }
            }
        };
        add(
            "deadline_miss_rate",
            counter("deadline_misses"),
            counter("samples"),
        );
        let drops = counter("drops");
        let delivered = counter("packets_delivered");
        add("drop_rate", drops, drops.zip(delivered).map(|(d, p)| d + p));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn families_group_the_edges_of_a_metric() {
        assert_eq!(family("transport_from_12"), "transport_from_*");
        assert_eq!(family("age_from_0"), "age_from_*");
        assert_eq!(family("cpu_total"), "cpu_total");
    }

    #[test]
    fn merged_counts_are_in_value_order_each_value_once() {
        assert_eq!(merged(vec![(5, 1), (2, 3), (5, 2)]), vec![(2, 3), (5, 3)]);
    }
}
