//! Helpers shared by the cross-crate tests.
//!
//! [`fixtures`] holds a simulation's deterministic outputs against the files committed in
//! `tests/fixtures/`, so that a change of the code paths keeps what a user sees;
//! [`process`] serialises the tests that start real-time processes; [`netns`] makes two
//! hosts of one machine.

pub mod fixtures;
pub mod netns;
pub mod process;
