//! Seed 000: Laplacian consensus of double integrators, controllability and observability.
//!
//! Analysis (section III): [`graph`] reads the information graph (presets, edge lists,
//! Laplacian text), [`exact`] does exact rational linear algebra, [`spectrum`] finds the
//! eigenvalues of `A = -L`, [`analysis`] builds C and O and runs the PBH test from one agent.
//!
//! Tracking (section IV): [`consensus`] simulates the double integrators (8) and (30) under
//! the leader laws (29) and (31), [`observer`] is the leader's Luenberger observer,
//! [`reference`] the reference signal, [`scenario`] reads scenario files of this model and
//! [`summary`] condenses a run.

pub mod analysis;
pub mod consensus;
pub mod exact;
pub mod graph;
pub mod observer;
pub mod reference;
pub mod scenario;
pub mod spectrum;
pub mod summary;
