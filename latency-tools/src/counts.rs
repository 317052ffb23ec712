//! How often each value occurred, in bounded memory: exact below 1024, and above it per
//! bucket of values that agree in their 10 leading bits (within 0.1 % of each other),
//! with the bucket's count and sum. A run's per-sample CPU times take a few thousand
//! buckets whatever the run's length, where a map of distinct nanosecond values grows with
//! it; a rank's value is then its bucket's mean, within 0.1 % of the exact one.

use std::collections::BTreeMap;

/// Values counted by bucket (see the module doc).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ValueCounts {
    /// Bucket (its lowest value) -> (count, sum of its values).
    buckets: BTreeMap<u64, (u64, u128)>,
    count: u64,
    sum: u128,
}

/// The bucket of `v`: itself below 1024, else its 10 leading bits (also the loop
/// breakdown's buckets of executor CPU).
pub(crate) fn bucket(v: u64) -> u64 {
    let bits = 64 - v.leading_zeros();
    let shift = bits.saturating_sub(10);
    (v >> shift) << shift
}

impl ValueCounts {
    pub fn add(&mut self, v: u64) {
        let b = self.buckets.entry(bucket(v)).or_default();
        b.0 += 1;
        b.1 += u128::from(v);
        self.count += 1;
        self.sum += u128::from(v);
    }

    /// How many values were added.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The exact mean (None: no value).
    pub fn mean(&self) -> Option<f64> {
        (self.count > 0).then(|| self.sum as f64 / self.count as f64)
    }

    /// The exact mean rounded down (0: no value).
    pub fn mean_floor(&self) -> u64 {
        (self.sum / u128::from(self.count.max(1))) as u64
    }

    /// The value at `rank` (from 0) of the values sorted: exact below 1024, else the mean
    /// of its bucket, rounded (None: fewer values than that).
    pub fn at_rank(&self, rank: u64) -> Option<u64> {
        let mut below = 0;
        self.buckets.values().find_map(|&(count, sum)| {
            below += count;
            (below > rank).then(|| ((sum + u128::from(count) / 2) / u128::from(count)) as u64)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_are_exact_below_1024_and_within_a_tenth_of_a_percent_above() {
        let mut c = ValueCounts::default();
        for v in [5, 3, 3, 900, 1] {
            c.add(v);
        }
        let sorted = [1, 3, 3, 5, 900];
        for (rank, v) in sorted.iter().enumerate() {
            assert_eq!(c.at_rank(rank as u64), Some(*v));
        }
        assert_eq!(c.at_rank(5), None);
        assert_eq!((c.count(), c.mean(), c.mean_floor()), (5, Some(182.4), 182));
        // 100 000 values from 10 us to 2 ms: every rank within 0.1 % of the sorted value.
        let mut big = ValueCounts::default();
        let mut values: Vec<u64> = (0..100_000u64)
            .map(|i| 10_000 + (i * 7919) % 1_990_000)
            .collect();
        values.iter().for_each(|&v| big.add(v));
        values.sort_unstable();
        for rank in [0, 50_000, 99_000, 99_999] {
            let (got, want) = (
                big.at_rank(rank).unwrap() as f64,
                values[rank as usize] as f64,
            );
            assert!(
                (got - want).abs() <= want * 1e-3,
                "rank {rank}: {got} against {want}"
            );
        }
        assert!(big.buckets.len() < 10_000, "{} buckets", big.buckets.len());
        assert_eq!(ValueCounts::default().mean(), None);
    }
}
