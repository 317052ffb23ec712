//! The parts of an agent process that drive [`agents::runner::Runner`]: its transport
//! and clock, its record sink and schedule, and the body a restarted agent resumes from.

pub mod resume;
pub mod schedule_log;
pub mod sink;
pub mod transport;
