//! Histogram files: reading and merging interval logs (`.hlog`), percentile
//! distributions (`.hgrm`) and the percentile statistics of `summary.json`.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fmt::Write as _;

use base64::Engine as _;
use hdrhistogram::Histogram;
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};

use crate::ReportError;
use crate::recorder::{Metric, Tracked, new_histogram, parse_tag};

/// Histograms keyed by agent and metric, each the sum of all its intervals: read from an
/// interval log (owned), or the run's own totals (borrowed, not copied: a histogram of the
/// recorders' bounds is a 200-kB array).
#[derive(Clone, Debug, Default)]
pub struct HistogramSet<'h> {
    map: BTreeMap<(u32, Metric), Cow<'h, Histogram<u64>>>,
}

impl<'h> HistogramSet<'h> {
    /// The set of histograms `(agent, metric, histogram)`, borrowed as they are.
    pub fn borrowing(
        histograms: impl IntoIterator<Item = (u32, Metric, &'h Histogram<u64>)>,
    ) -> HistogramSet<'h> {
        HistogramSet {
            map: histograms
                .into_iter()
                .map(|(agent, metric, h)| ((agent, metric), Cow::Borrowed(h)))
                .collect(),
        }
    }

    /// Reads an interval log and adds every interval into the histogram of its tag;
    /// intervals without a recognised tag are an error (they would silently vanish).
    pub fn from_hlog(bytes: &[u8]) -> Result<HistogramSet<'static>, ReportError> {
        let mut set = HistogramSet::default();
        let mut deserializer = Deserializer::new();
        for entry in IntervalLogIterator::new(bytes) {
            let entry = entry.map_err(|e| ReportError::Histogram {
                tag: String::new(),
                message: format!("unreadable interval log: {e:?}"),
            })?;
            let LogEntry::Interval(interval) = entry else {
                continue;
            };
            let tag = interval
                .tag()
                .map(|t| t.as_str().to_string())
                .unwrap_or_default();
            let Some(key) = parse_tag(&tag) else {
                return Err(ReportError::Histogram {
                    tag,
                    message: "unknown tag".into(),
                });
            };
            let raw = base64::engine::general_purpose::STANDARD
                .decode(interval.encoded_histogram())
                .map_err(|e| ReportError::Histogram {
                    tag: tag.clone(),
                    message: e.to_string(),
                })?;
            let h: Histogram<u64> = deserializer.deserialize(&mut raw.as_slice()).map_err(|e| {
                ReportError::Histogram {
                    tag: tag.clone(),
                    message: format!("{e:?}"),
                }
            })?;
            set.add(key.0, key.1, &h)
                .map_err(|message| ReportError::Histogram {
                    tag: tag.clone(),
                    message,
                })?;
        }
        Ok(set)
    }

    /// Adds `h` into the histogram of (agent, metric).
    pub fn add(&mut self, agent: u32, metric: Metric, h: &Histogram<u64>) -> Result<(), String> {
        self.map
            .entry((agent, metric))
            .or_insert_with(|| Cow::Owned(new_histogram()))
            .to_mut()
            .add(h)
            .map_err(|e| format!("{e:?}"))
    }

    pub fn get(&self, agent: u32, metric: Metric) -> Option<&Histogram<u64>> {
        self.map.get(&(agent, metric)).map(|h| &**h)
    }

    pub fn iter(&self) -> impl Iterator<Item = (u32, Metric, &Histogram<u64>)> {
        self.map.iter().map(|((a, m), h)| (*a, *m, &**h))
    }

    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
}

fn ns_to_us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

/// Percentiles and counts of one metric of one agent, in microseconds.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MetricStats {
    pub count: u64,
    pub p50_us: Option<f64>,
    pub p90_us: Option<f64>,
    pub p99_us: Option<f64>,
    pub p999_us: Option<f64>,
    pub max_us: Option<f64>,
    pub mean_us: Option<f64>,
    /// Values above the histogram bound, recorded at the bound.
    pub clamped: u64,
    /// Negative values, recorded as 0.
    pub negative: u64,
    /// Counts in the late classes, where they apply to this metric.
    pub late: Option<u64>,
    pub too_late: Option<u64>,
}

impl MetricStats {
    /// The percentiles of `h` as `summary.json` reports them (the histogram's highest
    /// equivalent value at each quantile, in µs).
    pub fn from_histogram(h: &Histogram<u64>) -> MetricStats {
        let at = |q: f64| (!h.is_empty()).then(|| ns_to_us(h.value_at_quantile(q)));
        MetricStats {
            count: h.len(),
            p50_us: at(0.5),
            p90_us: at(0.9),
            p99_us: at(0.99),
            p999_us: at(0.999),
            max_us: (!h.is_empty()).then(|| ns_to_us(h.max())),
            mean_us: (!h.is_empty()).then(|| h.mean() / 1000.0),
            clamped: 0,
            negative: 0,
            late: None,
            too_late: None,
        }
    }

    pub fn from_tracked(metric: Metric, t: &Tracked) -> MetricStats {
        let classes = metric.has_late_classes();
        MetricStats {
            clamped: t.clamped,
            negative: t.negative,
            late: classes.then_some(t.late),
            too_late: classes.then_some(t.too_late),
            ..MetricStats::from_histogram(&t.hist)
        }
    }
}

/// The percentile distribution of `h` in the `.hgrm` text format of HdrHistogram's
/// `HistogramLogProcessor`, values in µs.
pub fn hgrm(h: &Histogram<u64>) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>12} {:>14} {:>10} {:>14}\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    if !h.is_empty() {
        // The count up to each line's value, summed along the iteration (the count below
        // a value taken again for every line walked every bucket up to it).
        let mut total = 0u64;
        for v in h.iter_quantiles(5) {
            total += v.count_since_last_iteration();
            let q = v.quantile_iterated_to();
            let inverse = if q < 1.0 {
                format!("{:14.2}", 1.0 / (1.0 - q))
            } else {
                String::new()
            };
            let _ = writeln!(
                s,
                "{:12.3} {:2.12} {:10} {}",
                ns_to_us(v.value_iterated_to()),
                q,
                total,
                inverse
            );
        }
    }
    let mean = if h.is_empty() { 0.0 } else { h.mean() / 1000.0 };
    let stdev = if h.is_empty() {
        0.0
    } else {
        h.stdev() / 1000.0
    };
    let _ = writeln!(s, "#[Mean    = {mean:12.3}, StdDeviation   = {stdev:12.3}]");
    let _ = writeln!(
        s,
        "#[Max     = {:12.3}, Total count    = {:12}]",
        ns_to_us(h.max()),
        h.len()
    );
    let _ = writeln!(
        s,
        "#[Buckets = {:12}, SubBuckets     = {:12}]",
        h.buckets(),
        sub_buckets(h)
    );
    s
}

/// Sub-buckets per bucket, as the Java implementation prints it: 2 * 10^digits rounded up
/// to a power of two (2048 at 3 digits).
fn sub_buckets(h: &Histogram<u64>) -> u64 {
    (2 * 10u64.pow(u32::from(h.sigfig()))).next_power_of_two()
}

/// The (max, total count) lines of an `.hgrm` file, for checking it against other files.
pub fn parse_hgrm_footer(text: &str) -> Option<(f64, u64)> {
    let line = text.lines().find(|l| l.starts_with("#[Max"))?;
    let (max, count) = line
        .trim_start_matches("#[Max")
        .trim_end_matches(']')
        .split_once(',')?;
    let max = max.trim().trim_start_matches('=').trim().parse().ok()?;
    let count = count
        .trim()
        .trim_start_matches("Total count")
        .trim()
        .trim_start_matches('=')
        .trim()
        .parse()
        .ok()?;
    Some((max, count))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_of_an_empty_histogram_are_null_not_zero() {
        let s = MetricStats::from_histogram(&new_histogram());
        assert_eq!(s.count, 0);
        assert_eq!(s.p99_us, None);
        assert_eq!(s.max_us, None);
    }

    #[test]
    fn hgrm_total_count_is_the_count_up_to_each_lines_value() {
        let mut h = new_histogram();
        for v in 1..=5_000u64 {
            h.record_n(v * v, v % 7).unwrap();
        }
        let text = hgrm(&h);
        let rows = text.lines().skip(2).take_while(|l| !l.starts_with('#'));
        let totals: Vec<u64> = rows
            .map(|l| l.split_whitespace().nth(2).unwrap().parse().unwrap())
            .collect();
        let expected: Vec<u64> = h
            .iter_quantiles(5)
            .map(|v| h.count_between(0, v.value_iterated_to()))
            .collect();
        assert_eq!(totals, expected);
    }

    #[test]
    fn hgrm_footer_matches_the_histogram() {
        let mut h = new_histogram();
        for v in 1..=10_000u64 {
            h.record(v * 100).unwrap();
        }
        let text = hgrm(&h);
        let (max, count) = parse_hgrm_footer(&text).unwrap();
        assert_eq!(count, 10_000);
        assert!((max - h.max() as f64 / 1000.0).abs() < 1e-3);
        assert!(text.lines().filter(|l| !l.starts_with('#')).count() > 20);
    }
}
