//! `phalanx simulate`: a scenario in deterministic virtual time, with the same files a real
//! run writes.

pub use crate::request::SimulateArgs as Args;
pub use crate::request::{HorizonArg, OverrideArgs};
