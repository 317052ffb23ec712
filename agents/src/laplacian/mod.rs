//! Seed 000: Laplacian consensus of double integrators, controllability and observability.
//!
//! [`graph`] reads the information graph (presets, edge lists, Laplacian text), [`exact`]
//! does exact rational linear algebra, [`spectrum`] finds the eigenvalues of `A = -L`,
//! [`analysis`] builds C and O and runs the PBH test from one agent (section III).

pub mod analysis;
pub mod exact;
pub mod graph;
pub mod spectrum;
