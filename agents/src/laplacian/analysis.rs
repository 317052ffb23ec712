//! Controllability and observability of (8) from the input and output of one agent
//! (section III): `C = [b, Ab, ..., A^(n-1) b]`, `O = [c^T; c^T A; ...; c^T A^(n-1)]`
//! with `A = -L` and `b = c = e_k`, their exact ranks and determinants, and the PBH test
//! at every eigenvalue when the exact rank says some mode is lost (by Hautus's lemma a
//! full rank means no eigenvalue fails the test).
//!
//! The PBH test is exact at rational eigenvalues (exact rank of `[lambda I - A, b]`). At
//! irrational ones it compares the smallest singular value of that matrix with
//! [`PBH_RELATIVE_TOLERANCE`] times the largest. The verdicts stabilizable and detectable
//! never depend on that tolerance: by Gershgorin's theorem every eigenvalue of `-L` other
//! than 0 has a negative real part, and 0 is rational, so it is always tested exactly.

use nalgebra::{Complex, DMatrix};
use num_traits::ToPrimitive;
use serde::Serialize;

use super::exact::{Rational, RationalMatrix};
use super::graph::{Graph, GraphError};
use super::spectrum::{Eigenvalue, Mode, Spectrum, SpectrumError};

/// At an irrational eigenvalue, `[lambda I - A, b]` counts as rank deficient when its
/// smallest singular value is at most this fraction of its largest.
pub const PBH_RELATIVE_TOLERANCE: f64 = 1e-9;

const SVD_MAX_ITERATIONS: usize = 100_000;

/// Why an analysis could not be made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AnalysisError {
    #[error(transparent)]
    Graph(#[from] GraphError),
    #[error(transparent)]
    Spectrum(#[from] SpectrumError),
    #[error("the singular values for the PBH test at {0} did not converge")]
    Svd(String),
}

/// Everything section III asks about the network seen from one agent.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AgentAnalysis {
    /// Number of agents.
    pub n: usize,
    /// The agent holding the input and the output, from 1.
    pub agent: usize,
    pub rank_c: usize,
    pub rank_o: usize,
    /// Exact `det C`: a JSON number when it is an integer that fits 64 bits, else a string.
    #[serde(serialize_with = "serialize_rational")]
    pub det_c: Rational,
    #[serde(serialize_with = "serialize_rational")]
    pub det_o: Rational,
    pub controllable: bool,
    pub observable: bool,
    pub stabilizable: bool,
    pub detectable: bool,
    /// The n eigenvalues of `A = -L`, repeated by multiplicity.
    pub eigenvalues: Vec<Eigenvalue>,
    /// The distinct eigenvalues at which `rank [lambda I - A, b] < n`.
    pub uncontrollable_modes: Vec<Eigenvalue>,
    /// The distinct eigenvalues at which `rank [lambda I - A; c^T] < n`.
    pub unobservable_modes: Vec<Eigenvalue>,
    #[serde(skip)]
    pub controllability_matrix: RationalMatrix,
    #[serde(skip)]
    pub observability_matrix: RationalMatrix,
}

/// Analyses the network from the input and output of `agent` (from 1); `spectrum` is
/// the spectrum of `graph.system_matrix()`, shared by all agents.
pub fn analyze_agent(
    graph: &Graph,
    spectrum: &Spectrum,
    agent: usize,
) -> Result<AgentAnalysis, AnalysisError> {
    let agent = graph.agent(agent)?;
    let n = graph.agent_count();
    let a = graph.system_matrix();
    let b = RationalMatrix::unit_column(n, agent - 1);
    let a_transposed = a.transpose();
    // On an undirected graph A = A^T, so O = C^T (b = c): its rank, determinant and PBH
    // verdicts are C's, and only C is eliminated.
    let symmetric = a == a_transposed;
    let controllability = controllability_matrix(&a, &b);
    let (rank_c, det_c) = controllability.rank_and_determinant();
    let (observability, rank_o, det_o) = if symmetric {
        (controllability.transpose(), rank_c, det_c.clone())
    } else {
        let o = observability_matrix(&a, &b.transpose());
        let (rank, det) = o.rank_and_determinant();
        (o, rank, det)
    };
    let square = "C and O are n x n by construction";
    let (det_c, det_o) = (det_c.expect(square), det_o.expect(square));
    // Hautus: full rank means no mode fails PBH, so the test runs only on deficient ranks.
    let mut uncontrollable_modes = Vec::new();
    let mut unobservable_modes = Vec::new();
    for mode in spectrum.modes() {
        let uncontrollable = rank_c < n && !pbh_full_rank(&a, &b, mode)?;
        if uncontrollable {
            uncontrollable_modes.push(mode.value.clone());
        }
        // rank [lambda I - A; c^T] = rank [lambda I - A^T, c].
        let unobservable = match symmetric {
            true => uncontrollable,
            false => rank_o < n && !pbh_full_rank(&a_transposed, &b, mode)?,
        };
        if unobservable {
            unobservable_modes.push(mode.value.clone());
        }
    }
    Ok(AgentAnalysis {
        n,
        agent,
        rank_c,
        rank_o,
        det_c,
        det_o,
        controllable: rank_c == n,
        observable: rank_o == n,
        stabilizable: uncontrollable_modes.iter().all(Eigenvalue::is_stable),
        detectable: unobservable_modes.iter().all(Eigenvalue::is_stable),
        eigenvalues: spectrum.eigenvalues(),
        uncontrollable_modes,
        unobservable_modes,
        controllability_matrix: controllability,
        observability_matrix: observability,
    })
}

/// Analyses the network from every agent in turn, calling `done` with each agent's
/// analysis as it is made (a large network takes a while: the caller can show progress).
///
/// An agent that a symmetry of the graph (a rotation or a reflection of the numbering,
/// such as every ring has) maps agent 1 onto sees the network as agent 1 does: its
/// analysis is agent 1's carried over exactly (see [`carried_over`]) instead of being
/// eliminated again, which is where the time of a large network goes.
pub fn analyze_all(
    graph: &Graph,
    mut done: impl FnMut(&AgentAnalysis),
) -> Result<Vec<AgentAnalysis>, AnalysisError> {
    let a = graph.system_matrix();
    let spectrum = Spectrum::of(&a)?;
    let mut all: Vec<AgentAnalysis> = Vec::with_capacity(graph.agent_count());
    for k in 1..=graph.agent_count() {
        let analysis = match (all.first(), symmetry_onto(&a, k - 1)) {
            (Some(first), Some(sigma)) => carried_over(first, &sigma),
            _ => analyze_agent(graph, &spectrum, k)?,
        };
        done(&analysis);
        all.push(analysis);
    }
    Ok(all)
}

/// A permutation `sigma` of the agents (from 0) with `sigma(0) = k` that maps `a` onto
/// itself (`a[sigma(i)][sigma(j)] = a[i][j]`): the rotation `i + k` or the reflection
/// `k - i` (mod n), when one of them does.
fn symmetry_onto(a: &RationalMatrix, k: usize) -> Option<Vec<usize>> {
    let n = a.rows();
    let rotation: Vec<usize> = (0..n).map(|i| (i + k) % n).collect();
    let reflection: Vec<usize> = (0..n).map(|i| (k + n - i) % n).collect();
    let preserves = |sigma: &Vec<usize>| {
        (0..n).all(|i| (0..n).all(|j| a.get(sigma[i], sigma[j]) == a.get(i, j)))
    };
    [rotation, reflection].into_iter().find(preserves)
}

/// The analysis from agent `sigma(0) + 1`, given `first`'s (agent 1) and a symmetry
/// `sigma` of the graph: with `P e_i = e_sigma(i)`, `P A P^T = A` gives `C_k = P C_1` and
/// `O_k = O_1 P^T`, so the ranks, the PBH modes and the eigenvalues are agent 1's and the
/// determinants are multiplied by the sign of `sigma`.
fn carried_over(first: &AgentAnalysis, sigma: &[usize]) -> AgentAnalysis {
    let sign = Rational::from_integer(permutation_sign(sigma).into());
    AgentAnalysis {
        agent: sigma[0] + 1,
        det_c: &first.det_c * &sign,
        det_o: &first.det_o * &sign,
        controllability_matrix: first.controllability_matrix.rows_permuted(sigma),
        observability_matrix: first
            .observability_matrix
            .transpose()
            .rows_permuted(sigma)
            .transpose(),
        ..first.clone()
    }
}

/// +1 or -1: `(-1)^(n - number of cycles)`.
fn permutation_sign(sigma: &[usize]) -> i64 {
    let mut seen = vec![false; sigma.len()];
    let mut cycles = 0;
    for start in 0..sigma.len() {
        if !seen[start] {
            cycles += 1;
            let mut i = start;
            while !seen[i] {
                seen[i] = true;
                i = sigma[i];
            }
        }
    }
    if (sigma.len() - cycles) % 2 == 0 {
        1
    } else {
        -1
    }
}

/// `C = [b, Ab, ..., A^(n-1) b]`.
pub fn controllability_matrix(a: &RationalMatrix, b: &RationalMatrix) -> RationalMatrix {
    a.krylov(b)
}

/// `O = [c^T; c^T A; ...; c^T A^(n-1)]`, `c_row` being the row `c^T`.
pub fn observability_matrix(a: &RationalMatrix, c_row: &RationalMatrix) -> RationalMatrix {
    controllability_matrix(&a.transpose(), &c_row.transpose()).transpose()
}

/// PBH: whether `[lambda I - a, b]` has full row rank at the mode's eigenvalue.
fn pbh_full_rank(
    a: &RationalMatrix,
    b: &RationalMatrix,
    mode: &Mode,
) -> Result<bool, AnalysisError> {
    let n = a.rows();
    if let Some(lambda) = &mode.value.exact {
        let shifted = a.minus_scalar_identity(lambda).negated();
        return Ok(shifted.beside(b).rank() == n);
    }
    let lambda = mode.value.to_complex();
    let a = a.to_f64();
    let b = b.to_f64();
    let m = DMatrix::<Complex<f64>>::from_fn(n, n + 1, |i, j| {
        if j == n {
            Complex::from(b[(i, 0)])
        } else {
            let diagonal = if i == j { lambda } else { Complex::from(0.0) };
            diagonal - Complex::from(a[(i, j)])
        }
    });
    let svd = m
        .try_svd(false, false, f64::EPSILON, SVD_MAX_ITERATIONS)
        .ok_or_else(|| AnalysisError::Svd(mode.value.to_string()))?;
    let s = svd.singular_values;
    let largest = s.max();
    let smallest = s.min();
    Ok(smallest > PBH_RELATIVE_TOLERANCE * largest)
}

fn serialize_rational<S: serde::Serializer>(v: &Rational, s: S) -> Result<S::Ok, S::Error> {
    match v.is_integer().then(|| v.to_integer().to_i64()).flatten() {
        Some(i) => s.serialize_i64(i),
        None => s.serialize_str(&v.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laplacian::exact::integer;

    fn analyze(graph: &str, agent: usize) -> AgentAnalysis {
        let g = Graph::parse(graph).unwrap();
        let spectrum = Spectrum::of(&g.system_matrix()).unwrap();
        analyze_agent(&g, &spectrum, agent).unwrap()
    }

    fn matrix(rows: &[&[i64]]) -> RationalMatrix {
        RationalMatrix::from_integer_rows(rows)
    }

    fn exact_modes(modes: &[Eigenvalue]) -> Vec<Option<Rational>> {
        modes.iter().map(|m| m.exact.clone()).collect()
    }

    #[test]
    fn ring_of_three_from_agent_1_has_det_o_1_and_det_c_minus_1_as_in_section_iii_a() {
        let r = analyze("ring:3", 1);
        assert_eq!(r.det_o, integer(1));
        assert_eq!(r.det_c, integer(-1));
        assert!(r.controllable && r.observable && r.stabilizable && r.detectable);
        assert!(r.uncontrollable_modes.is_empty() && r.unobservable_modes.is_empty());
    }

    #[test]
    fn chain_of_three_from_agent_1_has_det_o_1_and_det_c_1_as_in_section_iii_b() {
        let r = analyze("chain:3", 1);
        assert_eq!(r.det_o, integer(1));
        assert_eq!(r.det_c, integer(1));
        assert!(r.controllable && r.observable);
    }

    #[test]
    fn chain_of_three_from_agent_2_reproduces_the_matrices_of_section_iii_c() {
        let r = analyze("chain:3", 2);
        assert_eq!(
            r.observability_matrix,
            matrix(&[&[0, 1, 0], &[1, -2, 1], &[-3, 6, -3]])
        );
        assert_eq!(
            r.controllability_matrix,
            matrix(&[&[0, 1, -3], &[1, -2, 6], &[0, 1, -3]])
        );
        assert_eq!((r.det_o.clone(), r.det_c.clone()), (integer(0), integer(0)));
        assert_eq!((r.rank_c, r.rank_o), (2, 2));
        assert!(!r.controllable && !r.observable);
        // The stable mode x1' - x3' ~ e^-t is the one that cannot be reached or seen.
        assert_eq!(
            exact_modes(&r.uncontrollable_modes),
            vec![Some(integer(-1))]
        );
        assert_eq!(exact_modes(&r.unobservable_modes), vec![Some(integer(-1))]);
        assert!(r.stabilizable && r.detectable);
    }

    #[test]
    fn reduced_chain_system_of_section_iii_c_has_det_c_2_and_det_o_1() {
        let a = matrix(&[&[-2, 1], &[2, -1]]);
        let b = matrix(&[&[1], &[0]]);
        let c = controllability_matrix(&a, &b);
        let o = observability_matrix(&a, &b.transpose());
        assert_eq!(c, matrix(&[&[1, -2], &[0, 2]]));
        assert_eq!(o, matrix(&[&[1, 0], &[-2, 1]]));
        assert_eq!(c.determinant(), Some(integer(2)));
        assert_eq!(o.determinant(), Some(integer(1)));
    }

    #[test]
    fn star_of_example_h3_reproduces_its_printed_c_and_o() {
        let r = analyze("1<=>2, 1<=>3", 1);
        assert_eq!(
            r.controllability_matrix,
            matrix(&[&[1, -2, 6], &[0, 1, -3], &[0, 1, -3]])
        );
        assert_eq!(
            r.observability_matrix,
            matrix(&[&[1, 0, 0], &[-2, 1, 1], &[6, -3, -3]])
        );
        assert_eq!((r.det_c.clone(), r.det_o.clone()), (integer(0), integer(0)));
        assert!(r.stabilizable && r.detectable);
    }

    #[test]
    fn rings_of_3_to_8_are_controllable_and_observable_from_every_agent() {
        for n in 3..=8 {
            let g = Graph::ring(n).unwrap();
            for r in analyze_all(&g, |_| ()).unwrap() {
                assert!(
                    r.controllable && r.observable,
                    "ring:{n} from agent {}",
                    r.agent
                );
                assert_eq!((r.rank_c, r.rank_o), (n, n));
                assert!(r.uncontrollable_modes.is_empty() && r.unobservable_modes.is_empty());
            }
        }
    }

    #[test]
    fn an_analysis_carried_over_a_symmetry_is_the_one_made_from_scratch() {
        // Rotations (rings), reflections (chains, undirected rings), and none (cascade,
        // a graph without symmetry); directed and undirected; sign +1 and -1.
        for graph in [
            "ring:5",
            "ring:6",
            "chain:5",
            "chain:6",
            "cascade:2:3",
            "1<=>2, 2<=>3, 3<=>4, 4<=>1",
            "1<=>2, 2<=>3, 3<=>4, 4<=>5, 5<=>1",
            "1<=>2, 2->4, 4->3, 3->2, 4<=>5",
        ] {
            let g = Graph::parse(graph).unwrap();
            let spectrum = Spectrum::of(&g.system_matrix()).unwrap();
            let all = analyze_all(&g, |_| ()).unwrap();
            for (k, carried) in (1..).zip(&all) {
                let direct = analyze_agent(&g, &spectrum, k).unwrap();
                assert_eq!(carried, &direct, "{graph} from agent {k}");
            }
        }
        assert_eq!(permutation_sign(&[1, 2, 0]), 1);
        assert_eq!(permutation_sign(&[1, 2, 3, 0]), -1);
    }

    #[test]
    fn every_agent_is_reported_done_in_order_as_it_is_analysed() {
        let mut done = Vec::new();
        let all = analyze_all(&Graph::ring(5).unwrap(), |a| done.push(a.agent)).unwrap();
        assert_eq!(done, [1, 2, 3, 4, 5]);
        assert_eq!(all.len(), 5);
    }

    #[test]
    fn chains_of_3_to_8_are_controllable_and_observable_from_either_end() {
        for n in 3..=8 {
            let g = Graph::chain(n).unwrap();
            let all = analyze_all(&g, |_| ()).unwrap();
            for end in [&all[0], &all[n - 1]] {
                assert!(
                    end.controllable && end.observable,
                    "chain:{n} from agent {}",
                    end.agent
                );
                assert!(end.uncontrollable_modes.is_empty());
            }
        }
    }

    #[test]
    fn chains_are_only_stabilizable_and_detectable_from_an_inner_agent() {
        for n in 3..=8 {
            let all = analyze_all(&Graph::chain(n).unwrap(), |_| ()).unwrap();
            for r in &all {
                assert!(
                    r.stabilizable && r.detectable,
                    "chain:{n} from agent {}",
                    r.agent
                );
                // PBH agrees with the exact rank.
                assert_eq!(r.controllable, r.uncontrollable_modes.is_empty());
                assert_eq!(r.observable, r.unobservable_modes.is_empty());
            }
            // The middle agent of an odd chain cannot tell the two halves apart.
            if n % 2 == 1 {
                assert!(!all[n / 2].controllable && !all[n / 2].observable);
            }
        }
    }

    #[test]
    fn the_cascade_family_is_controllable_and_observable_from_the_chain_head() {
        for p in 1..=4 {
            for q in 2..=5 {
                let r = analyze(&format!("cascade:{p}:{q}"), 1);
                assert!(r.controllable && r.observable, "cascade:{p}:{q}");
                assert_eq!(r.n, p + q - 1);
            }
        }
    }

    #[test]
    fn uncontrollable_mode_at_an_irrational_eigenvalue_is_found_by_the_svd_test() {
        // Two identical chains 2<=>3<=>4 hanging off agent 1 (each arm mirrored):
        // the antisymmetric modes are invisible from agent 1, some of them irrational.
        let r = analyze("1<=>2, 2<=>3, 1<=>4, 4<=>5, 3<=>6, 5<=>7", 1);
        assert!(!r.controllable && r.stabilizable);
        assert_eq!(r.n - r.rank_c, r.uncontrollable_modes.len());
        assert!(r.uncontrollable_modes.iter().any(|m| m.exact.is_none()));
    }

    #[test]
    fn json_report_has_the_fields_of_the_issue() {
        let v = serde_json::to_value(analyze("chain:3", 2)).unwrap();
        for field in [
            "n",
            "agent",
            "rank_c",
            "rank_o",
            "det_c",
            "det_o",
            "controllable",
            "observable",
            "stabilizable",
            "detectable",
            "eigenvalues",
            "uncontrollable_modes",
            "unobservable_modes",
        ] {
            assert!(v.get(field).is_some(), "missing {field}");
        }
        assert_eq!(v["det_c"], 0);
        assert_eq!(v["uncontrollable_modes"][0]["exact"], "-1");
    }
}
