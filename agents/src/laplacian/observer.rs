//! The Luenberger observer at the leader (section IV.C):
//! `w^' = A w^ + b u + G (y - w^_leader)`, `y` the leader's own output, with the gain `G`
//! placed by Ackermann's formula `G = p(A) O^-1 e_n` (p the desired characteristic
//! polynomial, O the observability matrix from the leader), in exact arithmetic.

use nalgebra::{DMatrix, DVector};

use super::analysis::observability_matrix;
use super::exact::{Rational, RationalMatrix, to_f64};
use super::graph::Graph;

/// Why the observer gain cannot be placed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObserverError {
    #[error("{given} poles given for {n} agents: give exactly one pole per agent")]
    PoleCount { given: usize, n: usize },
    #[error(
        "pole {0} is not a finite negative number: the observer error decays only for poles < 0"
    )]
    BadPole(f64),
    #[error(
        "the network is not observable from agent {leader} (rank O = {rank} of {n}), so its poles cannot all be placed; choose a leader or graph that is observable (see `phalanx analyze`)"
    )]
    NotObservable {
        leader: usize,
        rank: usize,
        n: usize,
    },
}

/// A Luenberger observer of the consensus variable of every agent, run by the leader.
#[derive(Clone, Debug, PartialEq)]
pub struct Observer {
    /// The leader, counted from 0.
    leader: usize,
    gain: DVector<f64>,
}

impl Observer {
    /// Places the eigenvalues of `A - G c^T` at `poles` (real, negative), `leader` from 1.
    pub fn by_pole_placement(
        graph: &Graph,
        leader: usize,
        poles: &[f64],
    ) -> Result<Self, ObserverError> {
        let n = graph.agent_count();
        if poles.len() != n {
            return Err(ObserverError::PoleCount {
                given: poles.len(),
                n,
            });
        }
        let a = graph.system_matrix();
        let c_row = RationalMatrix::unit_column(n, leader - 1).transpose();
        let o = observability_matrix(&a, &c_row);
        let unit_last = RationalMatrix::unit_column(n, n - 1);
        let Some(last_column_of_inverse) = o.solve(&unit_last) else {
            return Err(ObserverError::NotObservable {
                leader,
                rank: o.rank(),
                n,
            });
        };
        let mut p_of_a = RationalMatrix::identity(n);
        for &pole in poles {
            let exact = (pole.is_finite() && pole < 0.0)
                .then(|| Rational::from_float(pole))
                .flatten()
                .ok_or(ObserverError::BadPole(pole))?;
            p_of_a = p_of_a.mul(&a.minus_scalar_identity(&exact));
        }
        let g = p_of_a.mul(&last_column_of_inverse);
        Ok(Self {
            leader: leader - 1,
            gain: DVector::from_fn(n, |i, _| to_f64(g.get(i, 0))),
        })
    }

    /// The gain vector G.
    pub fn gain(&self) -> &DVector<f64> {
        &self.gain
    }

    /// `w^' = A w^ + b u + G (y - w^_leader)`.
    pub fn derivative(
        &self,
        a: &DMatrix<f64>,
        estimate: &DVector<f64>,
        input: f64,
        output: f64,
    ) -> DVector<f64> {
        let mut d = a * estimate + &self.gain * (output - estimate[self.leader]);
        d[self.leader] += input;
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_of_three_with_poles_3_4_5_gets_the_gain_9_26_25() {
        let g = Graph::parse("ring:3").unwrap();
        let observer = Observer::by_pole_placement(&g, 1, &[-3.0, -4.0, -5.0]).unwrap();
        assert_eq!(observer.gain().as_slice(), &[9.0, 26.0, 25.0]);
    }

    #[test]
    fn placed_poles_are_the_eigenvalues_of_a_minus_g_c() {
        let g = Graph::parse("cascade:2:3").unwrap();
        let poles = [-1.0, -2.0, -2.5, -6.0];
        let observer = Observer::by_pole_placement(&g, 1, &poles).unwrap();
        let mut closed = g.system_matrix().to_f64();
        for i in 0..4 {
            closed[(i, 0)] -= observer.gain()[i];
        }
        let mut eig: Vec<f64> = closed
            .complex_eigenvalues()
            .iter()
            .map(|z| {
                assert!(z.im.abs() < 1e-6);
                z.re
            })
            .collect();
        eig.sort_by(f64::total_cmp);
        for (e, p) in eig.iter().zip([-6.0, -2.5, -2.0, -1.0]) {
            assert!((e - p).abs() < 1e-6, "{eig:?}");
        }
    }

    #[test]
    fn an_unobservable_leader_is_refused() {
        let g = Graph::parse("chain:3").unwrap();
        assert_eq!(
            Observer::by_pole_placement(&g, 2, &[-1.0, -2.0, -3.0]),
            Err(ObserverError::NotObservable {
                leader: 2,
                rank: 2,
                n: 3
            })
        );
    }

    #[test]
    fn unstable_or_missing_poles_are_refused() {
        let g = Graph::parse("ring:3").unwrap();
        assert_eq!(
            Observer::by_pole_placement(&g, 1, &[-1.0, 2.0, -3.0]),
            Err(ObserverError::BadPole(2.0))
        );
        assert_eq!(
            Observer::by_pole_placement(&g, 1, &[-1.0]),
            Err(ObserverError::PoleCount { given: 1, n: 3 })
        );
    }
}
