//! The mathematics of Phalanx, with no I/O and no processes.
//!
//! [`agent`] is the crate's main seam: the interface every model implements
//! ([`agent::Model`], [`agent::Agent`], its packet [`agent::Body`] and its
//! [`agent::Record`]). [`runner`] is the one sample loop that runs any model, generic over
//! the transport, the plant's clock and the record sink: the executor's agent processes
//! call it after sleeping on absolute time, [`sim`] calls it from its virtual-time event
//! queue. The two implementations are the examples to read: [`unicycle::Unicycle`]
//! (seed 001) and [`laplacian::sampled::DoubleIntegrator`] (seed 000 as sampled agents).
//!
//! Seed 001 (active predictive consensus tracking of unicycle agents) lives in
//! [`kinematics`] (the unicycle and its exact ZOH step), [`mapping`], [`laws`],
//! [`topology`], [`formation`], [`reference`], [`packet`] and [`controller`], wrapped as
//! a model in [`unicycle`]; seed 000
//! (Laplacian consensus of double integrators) in [`laplacian`]. [`scenario`] parses and validates
//! the scenario file, [`network`] models per-edge delay and loss, and [`sim`] runs a
//! whole network of agents of any model in virtual time through the same loop the
//! real-time agent processes run ([`unicycle::sim`]: seed 001's run with today's records).
//! [`replay`] is a real run's schedule (the releases and the packet each agent held) and the
//! formation re-executed on it through that loop again.

pub mod agent;
pub mod controller;
pub mod curve;
pub mod derive;
pub mod formation;
pub mod instrument;
pub mod kinematics;
pub mod laplacian;
pub mod laws;
pub mod mapping;
pub mod network;
pub mod number;
pub mod packet;
pub mod plan;
pub mod preflight;
pub mod reference;
pub mod replay;
pub mod run_records;
pub mod runner;
pub mod scenario;
pub mod sim;
pub mod topology;
pub mod unicycle;
