//! The run's time base: CLOCK_MONOTONIC, which every process on the host shares, read
//! relative to the run's t0.

/// CLOCK_MONOTONIC now, in ns.
pub fn monotonic_ns() -> i64 {
    agents::instrument::clock_ns(libc::CLOCK_MONOTONIC)
}

/// Time since the run's t0, in ns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Clock {
    t0_monotonic_ns: i64,
}

impl Clock {
    /// A clock whose t0 is the given CLOCK_MONOTONIC instant (the launcher hands the same
    /// value to every agent process).
    pub fn from_t0(t0_monotonic_ns: i64) -> Self {
        Clock { t0_monotonic_ns }
    }

    /// A clock whose t0 is now.
    pub fn starting_now() -> Self {
        Clock::from_t0(monotonic_ns())
    }

    pub fn t0_monotonic_ns(&self) -> i64 {
        self.t0_monotonic_ns
    }

    /// ns since t0.
    pub fn now_ns(&self) -> i64 {
        monotonic_ns() - self.t0_monotonic_ns
    }
}
