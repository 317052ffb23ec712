//! Eigenvalues of the system matrix `A = -L` (section IV.A), exact where they are rational.
//!
//! The eigenvalues come from nalgebra's real Schur form. A real one that lies near
//! `m / D` (D the common denominator of A's entries) is then checked exactly:
//! `det(A - (m/D) I) = 0` in rational arithmetic. That catches every rational eigenvalue,
//! since the eigenvalues of the integer matrix `D A` are algebraic integers, so its
//! rational eigenvalues are integers.

use nalgebra::{Complex, DMatrix, Schur};
use num_bigint::BigInt;
use num_traits::{Signed, Zero};
use serde::Serialize;

use super::exact::{Rational, RationalMatrix, to_f64};

/// Sweeps the Schur iteration may take before it is declared stuck.
const SCHUR_MAX_ITERATIONS: usize = 100_000;

/// How near (relative to `1 + ||A||`) a floating-point eigenvalue must be to a rational
/// candidate for the exact check to be tried; generous, so that defective eigenvalues,
/// which floating point splits by about `eps^(1/m)`, are still caught.
const SNAP_RELATIVE_TOLERANCE: f64 = 1e-4;

/// Irrational eigenvalues closer than this (relative to `1 + ||A||`) count as one.
const CLUSTER_RELATIVE_TOLERANCE: f64 = 1e-7;

/// The Schur iteration of nalgebra did not converge.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the eigenvalues of the {n}x{n} system matrix did not converge")]
pub struct SpectrumError {
    pub n: usize,
}

/// One eigenvalue of `A`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Eigenvalue {
    pub re: f64,
    pub im: f64,
    /// The exact value when the eigenvalue is rational, e.g. `"-3"` or `"-1/2"`.
    #[serde(
        skip_serializing_if = "Option::is_none",
        serialize_with = "serialize_exact"
    )]
    pub exact: Option<Rational>,
}

impl Eigenvalue {
    /// Asymptotically stable: negative real part (exactly decided for rational values).
    pub fn is_stable(&self) -> bool {
        self.exact
            .as_ref()
            .map_or(self.re < 0.0, Signed::is_negative)
    }

    pub fn to_complex(&self) -> Complex<f64> {
        Complex::new(self.re, self.im)
    }
}

impl std::fmt::Display for Eigenvalue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.exact {
            Some(q) => write!(f, "{q}"),
            None if self.im == 0.0 => write!(f, "{:.6}", self.re),
            None => write!(f, "{:.6}{:+.6}i", self.re, self.im),
        }
    }
}

fn serialize_exact<S: serde::Serializer>(v: &Option<Rational>, s: S) -> Result<S::Ok, S::Error> {
    match v {
        Some(q) => s.serialize_str(&q.to_string()),
        None => s.serialize_none(),
    }
}

/// A distinct eigenvalue and how many times it occurs.
#[derive(Clone, Debug, PartialEq)]
pub struct Mode {
    pub value: Eigenvalue,
    pub multiplicity: usize,
}

/// The eigenvalues of a square rational matrix, grouped into distinct modes.
#[derive(Clone, Debug, PartialEq)]
pub struct Spectrum {
    modes: Vec<Mode>,
}

impl Spectrum {
    /// The spectrum of `a`, sorted by decreasing real part, then decreasing imaginary part.
    pub fn of(a: &RationalMatrix) -> Result<Self, SpectrumError> {
        let n = a.rows();
        let numeric = a.to_f64();
        let scale = 1.0 + row_sum_norm(&numeric);
        let schur = Schur::try_new(numeric, f64::EPSILON, SCHUR_MAX_ITERATIONS)
            .ok_or(SpectrumError { n })?;
        let denominator = a.common_denominator();
        let mut modes: Vec<Mode> = Vec::new();
        for z in schur.complex_eigenvalues().iter() {
            let value = match rational_eigenvalue(a, *z, &denominator, scale) {
                Some(q) => Eigenvalue {
                    re: to_f64(&q),
                    im: 0.0,
                    exact: Some(q),
                },
                None => Eigenvalue {
                    re: z.re,
                    im: if z.im.abs() <= f64::EPSILON * scale {
                        0.0
                    } else {
                        z.im
                    },
                    exact: None,
                },
            };
            let same = modes
                .iter_mut()
                .find(|m| match (&m.value.exact, &value.exact) {
                    (Some(p), Some(q)) => p == q,
                    (None, None) => {
                        (m.value.to_complex() - value.to_complex()).norm()
                            <= CLUSTER_RELATIVE_TOLERANCE * scale
                    }
                    _ => false,
                });
            match same {
                Some(m) => m.multiplicity += 1,
                None => modes.push(Mode {
                    value,
                    multiplicity: 1,
                }),
            }
        }
        modes.sort_by(|a, b| {
            b.value
                .re
                .total_cmp(&a.value.re)
                .then(b.value.im.total_cmp(&a.value.im))
        });
        Ok(Self { modes })
    }

    /// The distinct eigenvalues with their multiplicities.
    pub fn modes(&self) -> &[Mode] {
        &self.modes
    }

    /// All n eigenvalues, repeated by multiplicity.
    pub fn eigenvalues(&self) -> Vec<Eigenvalue> {
        self.modes
            .iter()
            .flat_map(|m| std::iter::repeat_n(m.value.clone(), m.multiplicity))
            .collect()
    }
}

/// The exact rational eigenvalue `z` is close to, if there is one.
fn rational_eigenvalue(
    a: &RationalMatrix,
    z: Complex<f64>,
    denominator: &BigInt,
    scale: f64,
) -> Option<Rational> {
    let tolerance = SNAP_RELATIVE_TOLERANCE * scale;
    if z.im.abs() > tolerance || !z.re.is_finite() {
        return None;
    }
    let den = to_f64(&Rational::from_integer(denominator.clone()));
    let numerator = Rational::from_float((z.re * den).round())?.to_integer();
    let candidate = Rational::new(numerator, denominator.clone());
    if (to_f64(&candidate) - z.re).abs() > tolerance {
        return None;
    }
    a.minus_scalar_identity(&candidate)
        .determinant()
        .filter(Zero::is_zero)
        .map(|_| candidate)
}

fn row_sum_norm(m: &DMatrix<f64>) -> f64 {
    m.row_iter()
        .map(|r| r.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laplacian::exact::integer;
    use crate::laplacian::graph::Graph;

    fn spectrum(graph: &str) -> Spectrum {
        Spectrum::of(&Graph::parse(graph).unwrap().system_matrix()).unwrap()
    }

    #[test]
    fn three_chain_has_the_exact_eigenvalues_0_minus_1_minus_3_of_section_iv_a() {
        let exact: Vec<Option<Rational>> = spectrum("chain:3")
            .eigenvalues()
            .into_iter()
            .map(|e| e.exact)
            .collect();
        assert_eq!(
            exact,
            vec![Some(integer(0)), Some(integer(-1)), Some(integer(-3))]
        );
    }

    #[test]
    fn ring_of_three_has_zero_and_a_complex_pair() {
        let e = spectrum("ring:3").eigenvalues();
        assert_eq!(e.len(), 3);
        assert_eq!(e[0].exact, Some(integer(0)));
        for (z, sign) in [(&e[1], 1.0), (&e[2], -1.0)] {
            assert!(z.exact.is_none());
            assert!((z.re + 1.5).abs() < 1e-12);
            assert!((z.im - sign * 3f64.sqrt() / 2.0).abs() < 1e-12);
        }
    }

    #[test]
    fn repeated_eigenvalues_are_grouped_with_their_multiplicity() {
        // The complete graph on 4 agents: 0 once and -4 three times.
        let s = spectrum("1<=>2, 1<=>3, 1<=>4, 2<=>3, 2<=>4, 3<=>4");
        assert_eq!(s.modes().len(), 2);
        assert_eq!(s.modes()[1].value.exact, Some(integer(-4)));
        assert_eq!(s.modes()[1].multiplicity, 3);
    }

    #[test]
    fn rational_eigenvalues_of_fractional_weights_are_found_exactly() {
        let g = Graph::from_laplacian_text("1/2 -1/2\n-1/2 1/2").unwrap();
        let s = Spectrum::of(&g.system_matrix()).unwrap();
        let exact: Vec<_> = s.eigenvalues().into_iter().map(|e| e.exact).collect();
        assert_eq!(exact, vec![Some(integer(0)), Some(integer(-1))]);
    }
}
