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
//!
//! On the executor (section IV as agents): [`sampled`] is the model as sampled agents,
//! each with its own period, offset and packets, the second implementation of
//! [`crate::agent::Model`]; the RK4 integration of [`consensus`] stays the reference.

pub mod analysis;
pub mod consensus;
pub mod exact;
pub mod graph;
pub mod observer;
pub mod reference;
pub mod sampled;
pub mod sampled_run;
pub mod scenario;
pub mod spectrum;
pub mod summary;
