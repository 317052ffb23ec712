//! The statistics of `phalanx compare`: a seeded bootstrap of percentiles over interval
//! histograms, Mann-Whitney U across runs, a test of two proportions, and the
//! Benjamini-Hochberg correction for testing many metrics at once.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The standard normal distribution function Phi(x), through [`erfc`].
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// Two-sided p-value of a standard normal statistic `z`.
pub fn two_sided_normal_p(z: f64) -> f64 {
    erfc(z.abs() / std::f64::consts::SQRT_2).min(1.0)
}

/// The standard normal quantile Phi^-1(p), 0 < p < 1 (Acklam's rational approximation,
/// relative error below 1.2e-9, then one Newton step on [`normal_cdf`]).
pub fn normal_quantile(p: f64) -> f64 {
    debug_assert!(p > 0.0 && p < 1.0, "{p}");
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    let x = if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    };
    let e = normal_cdf(x) - p;
    x - e * (2.0 * std::f64::consts::PI).sqrt() * (x * x / 2.0).exp()
}

/// The complementary error function (libm's port of FreeBSD's msun, accurate to an ulp
/// or so, also far in the tails where 1 - erf would lose every digit).
pub fn erfc(x: f64) -> f64 {
    libm::erfc(x)
}

/// Benjamini-Hochberg adjusted p-values (q-values), in the order of `p`: a discovery at
/// false discovery rate `alpha` is a q-value at or below `alpha`.
pub fn benjamini_hochberg(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&i, &j| p[i].total_cmp(&p[j]));
    let mut q = vec![1.0; m];
    let mut running = 1.0f64;
    for (rank, &i) in order.iter().enumerate().rev() {
        running = running.min(p[i] * m as f64 / (rank + 1) as f64);
        q[i] = running.min(1.0);
    }
    q
}

/// A two-sided test and the ratio it is about, with its confidence interval.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// B over A; `None` when A is 0 and B is not.
    pub ratio: Option<f64>,
    /// Confidence interval of the ratio at the comparison's level; `None` with no ratio.
    pub ci: Option<[f64; 2]>,
    /// Two-sided p-value of "no change".
    pub p: f64,
}

impl Estimate {
    /// Nothing to tell apart (two zeros, two empty sides).
    pub const SAME: Estimate = Estimate {
        ratio: Some(1.0),
        ci: Some([1.0, 1.0]),
        p: 1.0,
    };
}

/// `b / a`, 1 for two zeros, `None` for a zero A under a non-zero B.
pub fn ratio(a: f64, b: f64) -> Option<f64> {
    if a == 0.0 {
        (b == 0.0).then_some(1.0)
    } else {
        Some(b / a)
    }
}

/// Mann-Whitney U of two samples, two-sided, as scipy's `mannwhitneyu(x, y)`
/// (`method="auto"`): the exact distribution when neither sample is larger than 8 and
/// there are no ties, else the normal approximation with the tie correction and a
/// continuity correction. Returns (U of `x`, p).
pub fn mann_whitney_u(x: &[f64], y: &[f64]) -> (f64, f64) {
    let (n1, n2) = (x.len(), y.len());
    if n1 == 0 || n2 == 0 {
        return (0.0, 1.0);
    }
    let mut all: Vec<(f64, usize)> = x
        .iter()
        .map(|&v| (v, 0))
        .chain(y.iter().map(|&v| (v, 1)))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Mid-ranks, and the sum of t^3 - t over groups of ties.
    let mut rank_x = 0.0;
    let mut ties = 0.0;
    let mut i = 0;
    while i < all.len() {
        let mut j = i;
        while j + 1 < all.len() && all[j + 1].0 == all[i].0 {
            j += 1;
        }
        let mid = (i + j) as f64 / 2.0 + 1.0;
        let t = (j - i + 1) as f64;
        ties += t * t * t - t;
        rank_x += mid * all[i..=j].iter().filter(|e| e.1 == 0).count() as f64;
        i = j + 1;
    }
    let (f1, f2) = (n1 as f64, n2 as f64);
    let u1 = rank_x - f1 * (f1 + 1.0) / 2.0;
    let u2 = f1 * f2 - u1;
    let big = u1.max(u2);
    let p = if n1.min(n2) <= 8 && ties == 0.0 {
        2.0 * exact_u_sf(big as usize, n1, n2)
    } else {
        let n = f1 + f2;
        let mu = f1 * f2 / 2.0;
        let var = f1 * f2 / 12.0 * ((n + 1.0) - ties / (n * (n - 1.0)));
        if var <= 0.0 {
            1.0
        } else {
            2.0 * (1.0 - normal_cdf((big - mu - 0.5) / var.sqrt()))
        }
    };
    (u1, p.min(1.0))
}

/// P(U >= u) under the null hypothesis, samples of `n1` and `n2` without ties: the count
/// of rank arrangements with each U (the recursion f(n1, n2) = f(n1 - 1, n2) shifted by
/// n2, plus f(n1, n2 - 1)) over C(n1 + n2, n1).
fn exact_u_sf(u: usize, n1: usize, n2: usize) -> f64 {
    let max_u = n1 * n2;
    // counts[a][b] = distribution of U for samples of a and b, built over b.
    let mut prev: Vec<Vec<f64>> = (0..=n1).map(|_| vec![1.0]).collect();
    for b in 1..=n2 {
        let mut cur: Vec<Vec<f64>> = Vec::with_capacity(n1 + 1);
        cur.push(vec![1.0]);
        for a in 1..=n1 {
            let mut d = vec![0.0; a * b + 1];
            for (k, c) in cur[a - 1].iter().enumerate() {
                d[k + b] += c;
            }
            for (k, c) in prev[a].iter().enumerate() {
                d[k] += c;
            }
            cur.push(d);
        }
        prev = cur;
    }
    let dist = &prev[n1];
    debug_assert_eq!(dist.len(), max_u + 1);
    let total: f64 = dist.iter().sum();
    dist[u.min(max_u + 1)..].iter().sum::<f64>() / total
}

/// Two proportions `x1 / n1` (A) and `x2 / n2` (B): the pooled two-sided z-test, and the
/// ratio of the proportions with its log (Katz) confidence interval at `level`, with 0.5
/// added to each count (1 to each total) when a count is zero.
pub fn two_proportions(x1: u64, n1: u64, x2: u64, n2: u64, level: f64) -> Estimate {
    if n1 == 0 || n2 == 0 {
        return Estimate::SAME;
    }
    let (x1f, n1f, x2f, n2f) = (x1 as f64, n1 as f64, x2 as f64, n2 as f64);
    let pooled = (x1f + x2f) / (n1f + n2f);
    let se = (pooled * (1.0 - pooled) * (1.0 / n1f + 1.0 / n2f)).sqrt();
    let p = if se == 0.0 {
        1.0
    } else {
        two_sided_normal_p((x2f / n2f - x1f / n1f) / se)
    };
    let (a, na, b, nb) = if x1 == 0 || x2 == 0 {
        (x1f + 0.5, n1f + 1.0, x2f + 0.5, n2f + 1.0)
    } else {
        (x1f, n1f, x2f, n2f)
    };
    let log_ratio = ((b / nb) / (a / na)).ln();
    let se_log = (1.0 / b - 1.0 / nb + 1.0 / a - 1.0 / na).max(0.0).sqrt();
    let z = normal_quantile(0.5 + level / 2.0);
    Estimate {
        ratio: ratio(x1f / n1f, x2f / n2f),
        ci: Some([
            (log_ratio - z * se_log).exp(),
            (log_ratio + z * se_log).exp(),
        ]),
        p,
    }
}

/// The statistics compared for every latency metric, as quantiles (the last, 1.0, is
/// the maximum).
pub const QUANTILES: [f64; 5] = [0.5, 0.9, 0.99, 0.999, 1.0];
/// Their names, in the order of [`QUANTILES`].
pub const QUANTILE_NAMES: [&str; 5] = ["p50", "p90", "p99", "p99.9", "max"];

/// The intervals of one metric on both sides of a comparison, on one grid of values: each
/// interval (a resampling unit) as (index into `values`, count) pairs.
#[derive(Clone, Debug, Default)]
pub struct Grid {
    values: Vec<u64>,
    a: Vec<Vec<(u32, u64)>>,
    b: Vec<Vec<(u32, u64)>>,
}

/// An interval histogram as (value, count) pairs of its recorded values.
pub type Counts = Vec<(u64, u64)>;

impl Grid {
    pub fn new(a: &[Counts], b: &[Counts]) -> Grid {
        let mut values: Vec<u64> = a.iter().chain(b).flatten().map(|&(v, _)| v).collect();
        values.sort_unstable();
        values.dedup();
        let index = |units: &[Counts]| -> Vec<Vec<(u32, u64)>> {
            units
                .iter()
                .filter(|u| u.iter().any(|&(_, c)| c > 0))
                .map(|u| {
                    u.iter()
                        .map(|&(v, c)| (values.binary_search(&v).unwrap_or(0) as u32, c))
                        .collect()
                })
                .collect()
        };
        Grid {
            a: index(a),
            b: index(b),
            values,
        }
    }

    /// Quantiles (as [`QUANTILES`]) of the units `pick` chooses from `units`, as
    /// HdrHistogram's `value_at_quantile` takes them: the value at rank ceil(q N), at
    /// least 1. `None` when they hold no value.
    fn quantiles(
        &self,
        units: &[Vec<(u32, u64)>],
        pick: impl Iterator<Item = usize>,
        dense: &mut Vec<u64>,
    ) -> Option<[f64; 5]> {
        dense.clear();
        dense.resize(self.values.len(), 0);
        for u in pick {
            for &(i, c) in &units[u] {
                dense[i as usize] += c;
            }
        }
        let total: u64 = dense.iter().sum();
        if total == 0 {
            return None;
        }
        let mut out = [0.0; 5];
        let mut k = 0;
        let mut cumulative = 0;
        for (q, slot) in QUANTILES.iter().zip(out.iter_mut()) {
            let rank = ((q * total as f64).ceil() as u64).max(1);
            while cumulative + dense[k] < rank {
                cumulative += dense[k];
                k += 1;
            }
            *slot = self.values[k] as f64;
        }
        Some(out)
    }

    /// The quantiles of every interval of side A (`side_b` false) or B together.
    pub fn point(&self, side_b: bool) -> Option<[f64; 5]> {
        let units = if side_b { &self.b } else { &self.a };
        self.quantiles(units, 0..units.len(), &mut Vec::new())
    }

    /// B against A at every quantile: the ratio of the two sides' quantiles, a percentile
    /// bootstrap confidence interval at `level` from `resamples` resamples of each side's
    /// intervals (with replacement, seeded by `seed`), and a two-sided p-value from the
    /// bootstrap's standard error of the log ratio (values in ns plus 0.001 ns, so that a
    /// zero does not divide) under a normal approximation; for the maximum, whose bootstrap
    /// distribution is degenerate (a resample's maximum is never above the sample's), the
    /// p-value of Rosenbaum's exceedance test ([`Grid::exceedance_p`]).
    pub fn bootstrap(&self, resamples: usize, seed: u64, level: f64) -> Option<[Estimate; 5]> {
        let a = self.point(false)?;
        let b = self.point(true)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut dense = Vec::new();
        let mut logs: Vec<[f64; 5]> = Vec::with_capacity(resamples);
        for _ in 0..resamples {
            let (na, nb) = (self.a.len(), self.b.len());
            let ra = self.quantiles(
                &self.a,
                (0..na).map(|_| rng.random_range(0..na)),
                &mut dense,
            );
            let rb = self.quantiles(
                &self.b,
                (0..nb).map(|_| rng.random_range(0..nb)),
                &mut dense,
            );
            if let (Some(ra), Some(rb)) = (ra, rb) {
                logs.push(std::array::from_fn(|i| log_ratio(ra[i], rb[i])));
            }
        }
        let mut out: [Estimate; 5] = std::array::from_fn(|i| {
            let mut l: Vec<f64> = logs.iter().map(|r| r[i]).collect();
            let point = log_ratio(a[i], b[i]);
            estimate_from_logs(&mut l, point, ratio(a[i], b[i]), level)
        });
        out[4].p = self.exceedance_p();
        Some(out)
    }

    /// Rosenbaum's test of the maximum (Ann. Math. Statist. 25, 1954), two-sided: with j
    /// values of one side above every value of the other, the chance under "one
    /// distribution" that the j largest of all values fall on that side, doubled:
    /// 2 n_s (n_s - 1) ... (n_s - j + 1) / (n (n - 1) ... (n - j + 1)). 1 when the maxima
    /// are equal.
    pub fn exceedance_p(&self) -> f64 {
        let sum = |units: &[Vec<(u32, u64)>]| -> Vec<u64> {
            let mut d = vec![0; self.values.len()];
            for &(i, c) in units.iter().flatten() {
                d[i as usize] += c;
            }
            d
        };
        let (da, db) = (sum(&self.a), sum(&self.b));
        let top = |d: &[u64]| d.iter().rposition(|&c| c > 0);
        let (Some(ta), Some(tb)) = (top(&da), top(&db)) else {
            return 1.0;
        };
        let (na, nb) = (da.iter().sum::<u64>(), db.iter().sum::<u64>());
        let (side, n_side, j) = if tb > ta {
            (&db, nb, db[ta + 1..].iter().sum::<u64>())
        } else {
            (&da, na, da[tb + 1..].iter().sum::<u64>())
        };
        debug_assert!(j <= side.iter().sum::<u64>());
        let n = na + nb;
        let p = (0..j).fold(2.0, |acc, i| acc * (n_side - i) as f64 / (n - i) as f64);
        p.min(1.0)
    }
}

fn log_ratio(a: f64, b: f64) -> f64 {
    ((b + 1e-3) / (a + 1e-3)).ln()
}

/// An [`Estimate`] from bootstrap draws of a log ratio and its point value.
fn estimate_from_logs(logs: &mut [f64], point: f64, ratio: Option<f64>, level: f64) -> Estimate {
    if logs.is_empty() {
        return Estimate::SAME;
    }
    logs.sort_by(f64::total_cmp);
    let n = logs.len() as f64;
    let mean = logs.iter().sum::<f64>() / n;
    let sd = (logs.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    let p = if sd == 0.0 {
        if point == 0.0 { 1.0 } else { 0.0 }
    } else {
        two_sided_normal_p(point / sd)
    };
    let at = |q: f64| logs[((q * (n - 1.0)).round() as usize).min(logs.len() - 1)].exp();
    Estimate {
        ratio,
        ci: ratio.map(|_| [at((1.0 - level) / 2.0), at((1.0 + level) / 2.0)]),
        p,
    }
}

/// The median of `v` (not empty).
pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    }
}

/// One statistic measured once per run on each side: Mann-Whitney U's p-value, the ratio
/// of the medians, and a seeded percentile bootstrap interval of that ratio (resampling
/// the runs of each side).
pub fn across_runs(a: &[f64], b: &[f64], resamples: usize, seed: u64, level: f64) -> Estimate {
    if a.is_empty() || b.is_empty() {
        return Estimate::SAME;
    }
    let (_, p) = mann_whitney_u(a, b);
    let (ma, mb) = (median(a), median(b));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let draw = |rng: &mut ChaCha8Rng, v: &[f64]| -> f64 {
        let r: Vec<f64> = (0..v.len())
            .map(|_| v[rng.random_range(0..v.len())])
            .collect();
        median(&r)
    };
    let mut logs: Vec<f64> = (0..resamples)
        .map(|_| {
            let ra = draw(&mut rng, a);
            let rb = draw(&mut rng, b);
            log_ratio(ra, rb)
        })
        .collect();
    Estimate {
        p,
        ..estimate_from_logs(&mut logs, log_ratio(ma, mb), ratio(ma, mb), level)
    }
}

/// The smallest two-sided p-value Mann-Whitney U can give for samples of `n1` and `n2`:
/// 2 / C(n1 + n2, n1). Above the test level, no change can be called.
pub fn smallest_mann_whitney_p(n1: usize, n2: usize) -> f64 {
    let (k, n) = (n1.min(n2), n1 + n2);
    let arrangements = (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64);
    (2.0 / arrangements).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1e-300)
    }

    #[test]
    fn the_normal_distribution_matches_tabulated_values() {
        // Values from Python's math.erfc / statistics.NormalDist.
        assert!(close(normal_cdf(0.0), 0.5, 1e-15));
        assert!(close(normal_cdf(1.959963984540054), 0.975, 1e-12));
        assert!(close(normal_cdf(-1.0), 0.15865525393145707, 1e-12));
        assert!(close(normal_cdf(-3.0), 0.0013498980316301035, 1e-12));
        assert!(close(normal_cdf(-6.0), 9.865876450376946e-10, 1e-10));
        assert!(close(erfc(0.3), 0.6713732405408726, 1e-14));
        assert!(close(erfc(5.0), 1.5374597944280351e-12, 1e-10));
        assert!(close(normal_quantile(0.975), 1.959963984540054, 1e-12));
        assert!(close(normal_quantile(0.001), -3.090232306167813, 1e-12));
    }

    #[test]
    fn mann_whitney_matches_scipys_example() {
        // scipy.stats.mannwhitneyu docs: males [19, 22, 16, 29, 24] against females
        // [20, 11, 17, 12]: U = 17, exact p = 0.1111, asymptotic p = 0.11134688653314041.
        let x = [19.0, 22.0, 16.0, 29.0, 24.0];
        let y = [20.0, 11.0, 17.0, 12.0];
        let (u, p) = mann_whitney_u(&x, &y);
        assert_eq!(u, 17.0);
        assert!(close(p, 1.0 / 9.0, 1e-12), "{p}");
        // Nine values on each side: the normal approximation, as scipy's "auto".
        let x: Vec<f64> = (0..9).map(|i| (i * 2) as f64).collect();
        let y: Vec<f64> = (0..9).map(|i| (i * 2 + 5) as f64).collect();
        // Even against odd values, no ties: U = 21, z = (60 - 40.5 - 0.5) / sqrt(81 * 19 / 12),
        // p = 0.0933977 (Python).
        let (u, p) = mann_whitney_u(&x, &y);
        assert_eq!(u, 21.0);
        assert!(close(p, 0.09339767452879277, 1e-9), "{p}");
    }

    #[test]
    fn mann_whitney_with_ties_uses_the_tie_corrected_normal_approximation() {
        // [1, 2, 2, 3] against [2, 3, 3, 4]: mid-ranks 1, 3, 3, 6 for x, U = 13 - 10 = 3;
        // two groups of three ties (tie term 48), z = (13 - 8 - 0.5) / sqrt(16 / 12 (9 - 48 / 56)),
        // p = 0.1720337 (Python; scipy's mannwhitneyu gives the same).
        let (u, p) = mann_whitney_u(&[1.0, 2.0, 2.0, 3.0], &[2.0, 3.0, 3.0, 4.0]);
        assert_eq!(u, 3.0);
        assert!(close(p, 0.1720337089218229, 1e-9), "{p}");
    }

    #[test]
    fn too_few_runs_cannot_reach_the_usual_levels() {
        assert_eq!(smallest_mann_whitney_p(1, 1), 1.0);
        assert!(close(smallest_mann_whitney_p(2, 2), 1.0 / 3.0, 1e-12));
        assert!(close(smallest_mann_whitney_p(3, 3), 0.1, 1e-12));
        assert!(close(smallest_mann_whitney_p(5, 5), 2.0 / 252.0, 1e-12));
        // The exact test reaches that bound when the sides do not overlap.
        let (_, p) = mann_whitney_u(&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]);
        assert!(close(p, 0.1, 1e-12), "{p}");
    }

    #[test]
    fn two_proportions_match_a_worked_example() {
        // 45 of 100 against 60 of 100: pooled 0.525, z = 2.1240, p = 0.0336721 (Python).
        let e = two_proportions(45, 100, 60, 100, 0.95);
        assert!(close(e.p, 0.033672068856345876, 1e-9), "{}", e.p);
        assert!(close(e.ratio.unwrap(), 60.0 / 45.0, 1e-12));
        assert!(e.ci.is_some_and(|ci| ci[0] > 1.0 && ci[1] > ci[0]));
        // Misses from 0.5 % to 1.5 % of 10^5 samples are told apart; equal ones are not.
        assert!(two_proportions(500, 100_000, 1500, 100_000, 0.95).p < 1e-12);
        assert_eq!(two_proportions(0, 1000, 0, 1000, 0.95).p, 1.0);
        assert!(two_proportions(5, 1000, 5, 1000, 0.95).p > 0.99);
    }

    #[test]
    fn benjamini_hochberg_matches_its_definition() {
        // Sorted 0.005, 0.01, 0.03, 0.04 of m = 4: 0.02, 0.02, 0.04, 0.04 (as scipy's
        // false_discovery_control).
        let q = benjamini_hochberg(&[0.01, 0.04, 0.03, 0.005]);
        for (got, want) in q.iter().zip([0.02, 0.04, 0.04, 0.02]) {
            assert!(close(*got, want, 1e-12), "{q:?}");
        }
        assert_eq!(benjamini_hochberg(&[1.0, 1.0]), vec![1.0, 1.0]);
    }

    fn unit(values: &[(u64, u64)]) -> Counts {
        values.to_vec()
    }

    #[test]
    fn quantiles_are_those_of_hdrhistogram() {
        let mut h = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 1 << 40, 3).unwrap();
        let mut units = Vec::new();
        for i in 0..10u64 {
            let mut u = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 1 << 40, 3).unwrap();
            for k in 0..(100 + i * 7) {
                let v = 1000 + (k * k * 37 + i * 1013) % 90_000;
                h.record(v).unwrap();
                u.record(v).unwrap();
            }
            units.push(
                u.iter_recorded()
                    .map(|v| (v.value_iterated_to(), v.count_at_value()))
                    .collect(),
            );
        }
        let grid = Grid::new(&units, &units);
        let got = grid.point(false).unwrap();
        for (q, g) in QUANTILES.iter().zip(got) {
            assert_eq!(g, h.value_at_quantile(*q) as f64, "q {q}");
        }
    }

    #[test]
    fn the_bootstrap_is_seeded_and_sees_a_shift_but_not_noise() {
        let side = |shift: u64, salt: u64| -> Vec<Counts> {
            (0..20u64)
                .map(|i| {
                    (0..50u64)
                        .map(|k| (100 + shift + (k * 13 + i * 7 + salt) % 50, 1))
                        .collect()
                })
                .collect()
        };
        let same = Grid::new(&side(0, 0), &side(0, 3));
        let e = same.bootstrap(500, 7, 0.95).unwrap();
        assert!(e.iter().all(|e| e.p > 0.05), "{e:?}");
        assert_eq!(e, same.bootstrap(500, 7, 0.95).unwrap());
        let shifted = Grid::new(&side(0, 0), &side(60, 0));
        let e = shifted.bootstrap(500, 7, 0.95).unwrap();
        assert!(
            e.iter().all(|e| e.p < 1e-6 && e.ci.unwrap()[0] > 1.2),
            "{e:?}"
        );
        // Zero against zero is no change.
        let zeros = Grid::new(&[unit(&[(0, 5)])], &[unit(&[(0, 9)])]);
        assert_eq!(zeros.bootstrap(100, 1, 0.95).unwrap()[2], Estimate::SAME);
    }

    #[test]
    fn the_maximum_is_tested_by_the_values_beyond_the_other_sides_maximum() {
        // Ten values a side, three of B above A's maximum:
        // p = 2 (10 9 8) / (20 19 18) = 0.2105.
        let a: Vec<Counts> = vec![(1..=10).map(|v| (v, 1)).collect()];
        let b: Vec<Counts> = vec![(4..=13).map(|v| (v, 1)).collect()];
        let grid = Grid::new(&a, &b);
        assert!(close(grid.exceedance_p(), 2.0 * 720.0 / 6840.0, 1e-12));
        assert!(close(
            Grid::new(&b, &a).exceedance_p(),
            2.0 * 720.0 / 6840.0,
            1e-12
        ));
        assert_eq!(Grid::new(&a, &a).exceedance_p(), 1.0);
        let est = grid.bootstrap(100, 1, 0.95).unwrap();
        assert_eq!(est[4].p, grid.exceedance_p());
        assert_eq!(est[4].ratio, Some(13.0 / 10.0));
    }

    #[test]
    fn across_runs_gives_mann_whitneys_p_and_the_ratio_of_medians() {
        let a = [10.0, 11.0, 9.0, 10.5, 9.5];
        let b = [12.0, 13.0, 12.5, 11.8, 12.2];
        let e = across_runs(&a, &b, 500, 3, 0.95);
        assert!(close(e.p, 2.0 / 252.0, 1e-12), "{}", e.p);
        assert!(close(e.ratio.unwrap(), 12.2 / 10.0, 1e-12));
        assert!(e.ci.unwrap()[0] > 1.0, "{e:?}");
    }
}
