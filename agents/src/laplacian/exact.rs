//! Exact rational matrices: products, rank, determinant and linear solves with no
//! floating-point tolerance, so the ranks and determinants of section III are exact.

use std::fmt;

use nalgebra::DMatrix;
use num_bigint::BigInt;
use num_rational::BigRational;
use num_traits::{One, Signed, ToPrimitive, Zero};

/// An exact rational number.
pub type Rational = BigRational;

/// The rational number `value / 1`.
pub fn integer(value: i64) -> Rational {
    Rational::from_integer(BigInt::from(value))
}

/// A dense matrix of exact rationals, stored row by row.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RationalMatrix {
    rows: usize,
    cols: usize,
    entries: Vec<Rational>,
}

impl RationalMatrix {
    /// The `rows x cols` zero matrix.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            entries: vec![Rational::zero(); rows * cols],
        }
    }

    /// The `n x n` identity.
    pub fn identity(n: usize) -> Self {
        let mut m = Self::zeros(n, n);
        for i in 0..n {
            m.set(i, i, Rational::one());
        }
        m
    }

    /// The unit column vector `e_k` of length `n` (`k` counted from 0).
    pub fn unit_column(n: usize, k: usize) -> Self {
        let mut m = Self::zeros(n, 1);
        m.set(k, 0, Rational::one());
        m
    }

    /// A matrix from integer rows; every row must have the same length.
    pub fn from_integer_rows(rows: &[&[i64]]) -> Self {
        let cols = rows.first().map_or(0, |r| r.len());
        debug_assert!(rows.iter().all(|r| r.len() == cols));
        Self {
            rows: rows.len(),
            cols,
            entries: rows
                .iter()
                .flat_map(|r| r.iter().map(|&v| integer(v)))
                .collect(),
        }
    }

    /// A matrix from rows of rationals; every row must have the same length.
    pub fn from_rows(rows: Vec<Vec<Rational>>) -> Self {
        let cols = rows.first().map_or(0, Vec::len);
        debug_assert!(rows.iter().all(|r| r.len() == cols));
        Self {
            rows: rows.len(),
            cols,
            entries: rows.into_iter().flatten().collect(),
        }
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    pub fn get(&self, i: usize, j: usize) -> &Rational {
        &self.entries[i * self.cols + j]
    }

    pub fn set(&mut self, i: usize, j: usize, value: Rational) {
        self.entries[i * self.cols + j] = value;
    }

    pub fn transpose(&self) -> Self {
        let mut t = Self::zeros(self.cols, self.rows);
        for i in 0..self.rows {
            for j in 0..self.cols {
                t.set(j, i, self.get(i, j).clone());
            }
        }
        t
    }

    /// `-self`.
    pub fn negated(&self) -> Self {
        Self {
            rows: self.rows,
            cols: self.cols,
            entries: self.entries.iter().map(|v| -v).collect(),
        }
    }

    /// `self - value * I` (square matrices).
    pub fn minus_scalar_identity(&self, value: &Rational) -> Self {
        let mut m = self.clone();
        for i in 0..self.rows.min(self.cols) {
            let d = m.get(i, i) - value;
            m.set(i, i, d);
        }
        m
    }

    /// The matrix product `self * other`; `self.cols()` must equal `other.rows()`.
    pub fn mul(&self, other: &Self) -> Self {
        assert_eq!(
            self.cols, other.rows,
            "matrix product of incompatible shapes"
        );
        let mut p = Self::zeros(self.rows, other.cols);
        for i in 0..self.rows {
            for k in 0..self.cols {
                let a = self.get(i, k);
                if a.is_zero() {
                    continue;
                }
                for j in 0..other.cols {
                    let v = p.get(i, j) + a * other.get(k, j);
                    p.set(i, j, v);
                }
            }
        }
        p
    }

    /// `[self, other]`, side by side; both must have the same number of rows.
    pub fn beside(&self, other: &Self) -> Self {
        assert_eq!(
            self.rows, other.rows,
            "side-by-side matrices need equal rows"
        );
        let mut m = Self::zeros(self.rows, self.cols + other.cols);
        for i in 0..self.rows {
            for j in 0..self.cols {
                m.set(i, j, self.get(i, j).clone());
            }
            for j in 0..other.cols {
                m.set(i, self.cols + j, other.get(i, j).clone());
            }
        }
        m
    }

    /// The least common multiple of the entries' denominators.
    pub fn common_denominator(&self) -> BigInt {
        self.entries
            .iter()
            .fold(BigInt::one(), |acc, v| lcm(&acc, v.denom()))
    }

    /// The nearest `f64` matrix.
    pub fn to_f64(&self) -> DMatrix<f64> {
        DMatrix::from_fn(self.rows, self.cols, |i, j| to_f64(self.get(i, j)))
    }

    /// Exact rank, by fraction-free elimination.
    pub fn rank(&self) -> usize {
        self.fraction_free_elimination().rank
    }

    /// Exact determinant of a square matrix; `None` if it is not square.
    pub fn determinant(&self) -> Option<Rational> {
        self.rank_and_determinant().1
    }

    /// [`Self::rank`] and [`Self::determinant`] from one elimination (the costly part of
    /// both on a large matrix of large entries).
    pub fn rank_and_determinant(&self) -> (usize, Option<Rational>) {
        let e = self.fraction_free_elimination();
        let determinant = (self.rows == self.cols).then(|| {
            if e.rank < self.rows {
                Rational::zero()
            } else {
                Rational::new(e.last_pivot.clone(), e.row_scale.clone())
            }
        });
        (e.rank, determinant)
    }

    /// The matrix with row `i` moved to row `sigma[i]`, i.e. `P self` for the permutation
    /// matrix with `P e_i = e_sigma(i)`.
    pub fn rows_permuted(&self, sigma: &[usize]) -> Self {
        assert_eq!(sigma.len(), self.rows, "a permutation of the rows");
        let mut m = Self::zeros(self.rows, self.cols);
        for (i, &to) in sigma.iter().enumerate() {
            for j in 0..self.cols {
                m.set(to, j, self.get(i, j).clone());
            }
        }
        m
    }

    /// The Krylov matrix `[b, self b, ..., self^(k-1) b]` of a square `self` and a column
    /// `b`, `k` = `self`'s size. Computed on integers (`self` and `b` scaled by their
    /// common denominators, the rows of `self` kept sparse) and turned into rationals
    /// once: rational arithmetic reduces every product by a gcd, and a gcd of a huge
    /// entry with 1 costs the square of its length.
    pub fn krylov(&self, b: &Self) -> Self {
        assert!(
            self.rows == self.cols && b.rows == self.rows && b.cols == 1,
            "a Krylov matrix needs a square matrix and a column of its size"
        );
        let n = self.rows;
        let d = self.common_denominator();
        let rows: Vec<Vec<(usize, BigInt)>> = (0..n)
            .map(|i| {
                (0..n)
                    .filter(|&j| !self.get(i, j).is_zero())
                    .map(|j| (j, scaled_integer(self.get(i, j), &d)))
                    .collect()
            })
            .collect();
        let mut denominator = b.common_denominator();
        let mut v: Vec<BigInt> = (0..n)
            .map(|i| scaled_integer(b.get(i, 0), &denominator))
            .collect();
        let mut k = Self::zeros(n, n);
        for j in 0..n {
            for (i, x) in v.iter().enumerate() {
                let entry = if denominator.is_one() {
                    Rational::from_integer(x.clone())
                } else {
                    Rational::new(x.clone(), denominator.clone())
                };
                k.set(i, j, entry);
            }
            if j + 1 < n {
                v = rows
                    .iter()
                    .map(|row| row.iter().map(|(c, a)| a * &v[*c]).sum())
                    .collect();
                denominator *= &d;
            }
        }
        k
    }

    /// The exact solution `x` of `self * x = rhs` for a square non-singular `self`;
    /// `None` if `self` is singular or the shapes do not fit.
    pub fn solve(&self, rhs: &Self) -> Option<Self> {
        if self.rows != self.cols || rhs.rows != self.rows {
            return None;
        }
        let n = self.rows;
        let (rank, echelon) = self.beside(rhs).row_echelon();
        if rank < n || (0..n).any(|i| echelon.get(i, i).is_zero()) {
            return None;
        }
        let mut x = Self::zeros(n, rhs.cols);
        for j in 0..rhs.cols {
            for i in (0..n).rev() {
                let mut v = echelon.get(i, n + j).clone();
                for k in i + 1..n {
                    v -= echelon.get(i, k) * x.get(k, j);
                }
                x.set(i, j, v / echelon.get(i, i));
            }
        }
        Some(x)
    }

    /// Row echelon form by Gaussian elimination over the rationals: (rank, echelon matrix).
    fn row_echelon(mut self) -> (usize, Self) {
        let mut pivot_row = 0;
        for col in 0..self.cols {
            if pivot_row == self.rows {
                break;
            }
            let Some(p) = (pivot_row..self.rows).find(|&r| !self.get(r, col).is_zero()) else {
                continue;
            };
            self.swap_rows(p, pivot_row);
            let pivot = self.get(pivot_row, col).clone();
            for r in pivot_row + 1..self.rows {
                let factor = self.get(r, col) / &pivot;
                if factor.is_zero() {
                    continue;
                }
                for c in col..self.cols {
                    let v = self.get(r, c) - &factor * self.get(pivot_row, c);
                    self.set(r, c, v);
                }
            }
            pivot_row += 1;
        }
        (pivot_row, self)
    }

    /// Bareiss's fraction-free elimination of the matrix with each row scaled to integers.
    /// Every intermediate entry is a minor of the scaled matrix, so each division is exact
    /// and the numbers stay as small as the minors (no gcd per operation).
    fn fraction_free_elimination(&self) -> Elimination {
        let mut row_scale = BigInt::one();
        let mut a: Vec<Vec<BigInt>> = (0..self.rows)
            .map(|i| {
                let row = &self.entries[i * self.cols..(i + 1) * self.cols];
                let scale = row
                    .iter()
                    .fold(BigInt::one(), |acc, v| lcm(&acc, v.denom()));
                let integers = row.iter().map(|v| scaled_integer(v, &scale)).collect();
                row_scale *= &scale;
                integers
            })
            .collect();
        let mut negate = false;
        let mut previous = BigInt::one();
        let mut rank = 0;
        for col in 0..self.cols {
            if rank == self.rows {
                break;
            }
            let Some(p) = (rank..self.rows).find(|&r| !a[r][col].is_zero()) else {
                continue;
            };
            if p != rank {
                a.swap(p, rank);
                negate = !negate;
            }
            let (done, below) = a.split_at_mut(rank + 1);
            let pivot_row = &done[rank];
            for row in below.iter_mut() {
                for j in col + 1..self.cols {
                    row[j] = (&row[j] * &pivot_row[col] - &row[col] * &pivot_row[j]) / &previous;
                }
                row[col] = BigInt::zero();
            }
            previous = pivot_row[col].clone();
            rank += 1;
        }
        Elimination {
            rank,
            last_pivot: if negate { -previous } else { previous },
            row_scale,
        }
    }

    fn swap_rows(&mut self, a: usize, b: usize) {
        for c in 0..self.cols {
            self.entries.swap(a * self.cols + c, b * self.cols + c);
        }
    }
}

/// The outcome of [`RationalMatrix::fraction_free_elimination`].
struct Elimination {
    rank: usize,
    /// With the row-swap sign: the determinant of the row-scaled matrix when it is square
    /// and of full rank.
    last_pivot: BigInt,
    /// The product of the row scales.
    row_scale: BigInt,
}

/// `lcm(a, b) = a * (b / gcd(a, b))` for positive a, b; `b / gcd(a, b)` is the reduced
/// denominator of `a / b`.
fn lcm(a: &BigInt, b: &BigInt) -> BigInt {
    if b.is_one() {
        return a.clone();
    }
    a * Rational::new(a.clone(), b.clone()).denom()
}

/// `v * scale` as an integer, for a `scale` that `v`'s denominator divides; with no gcd
/// when `v` is already an integer.
fn scaled_integer(v: &Rational, scale: &BigInt) -> BigInt {
    if v.denom().is_one() {
        v.numer() * scale
    } else {
        (v * Rational::from_integer(scale.clone())).to_integer()
    }
}

/// The nearest `f64` to an exact rational (infinite only beyond the `f64` range).
pub fn to_f64(value: &Rational) -> f64 {
    value.to_f64().unwrap_or_else(|| {
        if value.is_negative() {
            f64::NEG_INFINITY
        } else {
            f64::INFINITY
        }
    })
}

/// Prints the matrix with right-aligned columns, one row per line.
impl fmt::Display for RationalMatrix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let cells: Vec<String> = self.entries.iter().map(ToString::to_string).collect();
        let width = cells.iter().map(String::len).max().unwrap_or(1);
        for i in 0..self.rows {
            let line: Vec<String> = (0..self.cols)
                .map(|j| format!("{:>width$}", cells[i * self.cols + j]))
                .collect();
            writeln!(f, "  [{}]", line.join(" "))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_krylov_matrix_on_integers_is_the_rational_products_side_by_side() {
        let half = Rational::new(BigInt::from(1), BigInt::from(2));
        let mut a = RationalMatrix::from_integer_rows(&[&[-2, 1, 0], &[0, -1, 3], &[1, 0, 0]]);
        a.set(0, 2, half.clone());
        a.set(2, 1, -half.clone() / integer(3));
        let mut b = RationalMatrix::unit_column(3, 1);
        b.set(2, 0, half);
        let mut naive = b.clone();
        let mut power = b.clone();
        for _ in 1..3 {
            power = a.mul(&power);
            naive = naive.beside(&power);
        }
        assert_eq!(a.krylov(&b), naive);
        let (rank, det) = naive.rank_and_determinant();
        assert_eq!((rank, det.clone()), (naive.rank(), naive.determinant()));
        assert!(det.is_some());
    }

    #[test]
    fn determinant_of_a_permuted_identity_carries_the_permutation_sign() {
        let p = RationalMatrix::from_integer_rows(&[&[0, 1, 0], &[1, 0, 0], &[0, 0, 1]]);
        assert_eq!(p.determinant(), Some(integer(-1)));
    }

    #[test]
    fn rank_counts_independent_rows_exactly() {
        let m = RationalMatrix::from_integer_rows(&[&[1, 2, 3], &[2, 4, 6], &[1, 0, 1]]);
        assert_eq!(m.rank(), 2);
        assert_eq!(m.determinant(), Some(integer(0)));
    }

    #[test]
    fn determinant_is_exact_where_floating_point_would_round() {
        // Rows that differ by 1 in 10^18: f64 elimination sees a singular matrix.
        let big = 1_000_000_000_000_000_000_i64;
        let m = RationalMatrix::from_integer_rows(&[&[big, big - 1], &[big + 1, big]]);
        assert_eq!(m.determinant(), Some(integer(1)));
    }

    #[test]
    fn rank_and_determinant_of_fractional_entries_are_exact() {
        let half = integer(1) / integer(2);
        let third = integer(1) / integer(3);
        let m = RationalMatrix::from_rows(vec![
            vec![half.clone(), third.clone(), integer(0)],
            vec![integer(0), half.clone(), third.clone()],
            vec![half.clone(), integer(5) / integer(6), third],
        ]);
        // Row 3 = row 1 + row 2.
        assert_eq!(m.rank(), 2);
        assert_eq!(m.determinant(), Some(integer(0)));
        let d = RationalMatrix::from_rows(vec![
            vec![half.clone(), integer(1)],
            vec![integer(1) / integer(3), integer(2)],
        ]);
        assert_eq!(d.determinant(), Some(integer(2) / integer(3)));
    }

    #[test]
    fn rank_skips_zero_columns_without_losing_exactness() {
        let m = RationalMatrix::from_integer_rows(&[&[0, 2, 4, 1], &[0, 1, 2, 3], &[0, 3, 6, 4]]);
        assert_eq!(m.rank(), 2);
        let n = RationalMatrix::from_integer_rows(&[&[0, 2, 4], &[0, 1, 5], &[3, 3, 6]]);
        assert_eq!(n.determinant(), Some(integer(18)));
    }

    #[test]
    fn solve_returns_the_exact_rational_solution() {
        let a = RationalMatrix::from_integer_rows(&[&[2, 1], &[1, 3]]);
        let b = RationalMatrix::from_integer_rows(&[&[1], &[0]]);
        let x = a.solve(&b).expect("non-singular");
        assert_eq!(a.mul(&x), b);
        assert_eq!(x.get(0, 0), &(integer(3) / integer(5)));
    }

    #[test]
    fn solve_refuses_a_singular_matrix() {
        let a = RationalMatrix::from_integer_rows(&[&[1, 2], &[2, 4]]);
        let b = RationalMatrix::from_integer_rows(&[&[1], &[0]]);
        assert_eq!(a.solve(&b), None);
    }
}
