//! Measuring the control code's own time.
//!
//! The real-time loop times the control code and its own phases with [`MonotonicClock`]:
//! on Linux it is read through the vDSO, without a system call, where every
//! [`ThreadCpuClock`] read is one (1.4 us hot and up to 2.2 us as the first read after a
//! sleep on the 2-vCPU KVM test box). The loop reads the thread CPU clock only on its
//! check samples, one in [`crate::runner::Clock::checks`]'s few.

/// Asks the CPU to bring every cache line of `value` into its caches (x86-64 `prefetcht0`;
/// nothing elsewhere): a hint, no read, so padding and uninitialised bytes are no
/// concern. The loop's warm-up ([`crate::runner::Runner::warm`]) calls it before a
/// release on what the sample will touch.
pub fn prefetch<T: ?Sized>(value: &T) {
    #[cfg(target_arch = "x86_64")]
    {
        let start = (value as *const T).cast::<u8>();
        let len = std::mem::size_of_val(value);
        for offset in (0..len).step_by(64) {
            // SAFETY: SSE is part of x86-64; a prefetch of an address inside `value` never
            // faults and reads nothing into the program.
            unsafe {
                std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                    start.wrapping_add(offset).cast(),
                )
            };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = value;
}

/// Clock `clock` (a Linux clock id, e.g. `libc::CLOCK_MONOTONIC`) now, ns: the one read of
/// a clock every crate of the workspace goes through.
pub fn clock_ns(clock: libc::clockid_t) -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock ids used always exist on Linux.
    let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
    debug_assert_eq!(rc, 0, "clock_gettime({clock}) failed");
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

/// A clock of the control code's time, ns. The controller reads it around each kind of work.
pub trait CpuClock {
    fn now_ns(&self) -> u64;
}

/// The calling thread's CPU time (`CLOCK_THREAD_CPUTIME_ID`).
#[derive(Clone, Copy, Debug, Default)]
pub struct ThreadCpuClock;

impl CpuClock for ThreadCpuClock {
    fn now_ns(&self) -> u64 {
        clock_ns(libc::CLOCK_THREAD_CPUTIME_ID) as u64
    }
}

/// CLOCK_MONOTONIC (vDSO, no system call), ns: wall time, so a preemption inside a timed
/// phase counts in it; on an idle pinned core at RT priority the two agree.
#[derive(Clone, Copy, Debug, Default)]
pub struct MonotonicClock;

impl CpuClock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        clock_ns(libc::CLOCK_MONOTONIC) as u64
    }
}

/// A clock that always reads 0: for tests and counts that must not depend on timing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoClock;

impl CpuClock for NoClock {
    fn now_ns(&self) -> u64 {
        0
    }
}

impl<C: CpuClock + ?Sized> CpuClock for &C {
    fn now_ns(&self) -> u64 {
        (**self).now_ns()
    }
}
