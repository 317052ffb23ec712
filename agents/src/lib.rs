//! The mathematics of Phalanx, with no I/O and no processes.
//!
//! [`agent`] is the crate's main seam: the interface every model implements (its packet
//! [`agent::Body`] first), which the executor runs on real processes and [`sim`] in
//! virtual time.
//!
//! Seed 001 (active predictive consensus tracking of unicycle agents) lives in
//! [`model`], [`mapping`], [`laws`], [`topology`], [`formation`], [`reference`],
//! [`packet`], [`predictor`], [`observer`] and [`controller`]; seed 000 (Laplacian
//! consensus of double integrators) in [`laplacian`]. [`scenario`] parses and validates
//! the scenario file, [`network`] models per-edge delay and loss, and [`sim`] runs a
//! whole formation in virtual time with the same controller code the real-time agent
//! processes call.

pub mod agent;
pub mod controller;
pub mod curve;
pub mod formation;
pub mod instrument;
pub mod laplacian;
pub mod laws;
pub mod mapping;
pub mod model;
pub mod network;
pub mod packet;
pub mod plan;
pub mod preflight;
pub mod record;
pub mod reference;
pub mod scenario;
pub mod sim;
pub mod topology;
