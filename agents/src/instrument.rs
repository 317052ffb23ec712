//! Measuring the control code's own time.
//!
//! The real-time loop times the control code and its own phases with [`MonotonicClock`]:
//! on Linux it is read through the vDSO, without a system call, where every
//! [`ThreadCpuClock`] read is one (1.4 us hot and up to 2.2 us as the first read after a
//! sleep on the 2-vCPU KVM test box). The loop reads the thread CPU clock only on its
//! check samples, one in [`crate::runner::Clock::checks`]'s few. The virtual-time
//! simulator times its model on [`PhaseClock`]: the TSC where it is invariant.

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

/// The x86-64 time-stamp counter scaled to ns against CLOCK_MONOTONIC: a phase timer for
/// the virtual-time simulator, which reads its model's clock three times a sample. One
/// `rdtsc` and a multiply cost 13 ns where a vDSO `clock_gettime` costs 31 ns on the 2-vCPU
/// test box (a loop of 10^7 reads each, 2026-12-24). Like [`MonotonicClock`] it is wall
/// time.
#[derive(Clone, Copy, Debug)]
pub struct TscClock {
    base_ticks: u64,
    ns_per_tick: f64,
}

impl TscClock {
    /// The counter calibrated over about `span_ns` of CLOCK_MONOTONIC (the caller's thread
    /// spins that long), or None where there is no invariant TSC (another architecture, or
    /// a CPU or hypervisor that does not promise a constant rate in every state): then
    /// time phases with [`MonotonicClock`]. The error of the scale is the spread of one
    /// pair of reads over `span_ns`: about 1e-4 at 250 us.
    pub fn calibrated(span_ns: i64) -> Option<TscClock> {
        if !invariant_tsc() {
            return None;
        }
        let (mono0, tick0) = paired_read();
        let (mut mono1, mut tick1) = (mono0, tick0);
        while mono1 - mono0 < span_ns {
            (mono1, tick1) = paired_read();
        }
        let ticks = tick1.checked_sub(tick0).filter(|&t| t > 0)?;
        let ns_per_tick = (mono1 - mono0) as f64 / ticks as f64;
        ns_per_tick.is_finite().then_some(TscClock {
            base_ticks: tick0,
            ns_per_tick,
        })
    }
}

impl CpuClock for TscClock {
    fn now_ns(&self) -> u64 {
        (tsc().wrapping_sub(self.base_ticks) as f64 * self.ns_per_tick) as u64
    }
}

/// The model's phase clock of the simulator: the TSC where it is invariant, else the
/// monotonic clock.
#[derive(Clone, Copy, Debug)]
pub enum PhaseClock {
    Tsc(TscClock),
    Monotonic(MonotonicClock),
}

impl PhaseClock {
    /// [`TscClock::calibrated`] over 250 us, or [`MonotonicClock`]: calibrated once per
    /// process (the counter's rate is the machine's, and a sweep asks for thousands of
    /// simulations' clocks).
    pub fn fastest() -> PhaseClock {
        static CALIBRATED: std::sync::OnceLock<Option<TscClock>> = std::sync::OnceLock::new();
        CALIBRATED
            .get_or_init(|| TscClock::calibrated(250_000))
            .map_or(PhaseClock::Monotonic(MonotonicClock), PhaseClock::Tsc)
    }
}

impl CpuClock for PhaseClock {
    fn now_ns(&self) -> u64 {
        match self {
            PhaseClock::Tsc(c) => c.now_ns(),
            PhaseClock::Monotonic(c) => c.now_ns(),
        }
    }
}

/// CLOCK_MONOTONIC and the TSC read together: of three tries, the one whose two monotonic
/// reads around the counter lie closest, with the counter at their midpoint (a preemption
/// inside a try only makes that try lose).
fn paired_read() -> (i64, u64) {
    let mut best = (i64::MAX, 0i64, 0u64);
    for _ in 0..3 {
        let before = clock_ns(libc::CLOCK_MONOTONIC);
        let tick = tsc();
        let after = clock_ns(libc::CLOCK_MONOTONIC);
        if after - before < best.0 {
            best = (after - before, before + (after - before) / 2, tick);
        }
    }
    (best.1, best.2)
}

#[cfg(target_arch = "x86_64")]
fn tsc() -> u64 {
    // SAFETY: `rdtsc` exists on every x86-64 CPU and reads a counter, nothing else.
    unsafe { std::arch::x86_64::_rdtsc() }
}

#[cfg(not(target_arch = "x86_64"))]
fn tsc() -> u64 {
    0
}

/// CPUID's invariant-TSC bit (leaf 0x8000_0007, EDX bit 8): the counter runs at one rate
/// in every power state, so it measures wall time (Linux shows it as `nonstop_tsc`).
#[cfg(target_arch = "x86_64")]
fn invariant_tsc() -> bool {
    use std::arch::x86_64::__cpuid;
    // Leaf 0x8000_0000 gives the highest extended leaf, checked before 0x8000_0007 is read.
    __cpuid(0x8000_0000).eax >= 0x8000_0007 && __cpuid(0x8000_0007).edx & (1 << 8) != 0
}

#[cfg(not(target_arch = "x86_64"))]
fn invariant_tsc() -> bool {
    false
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_calibrated_tsc_measures_what_the_monotonic_clock_measures() {
        let Some(tsc) = TscClock::calibrated(250_000) else {
            eprintln!("no invariant TSC here: the simulator times phases on CLOCK_MONOTONIC");
            return;
        };
        // A sleep is wall time on both clocks, however loaded the box is.
        let (m0, t0) = (MonotonicClock.now_ns(), tsc.now_ns());
        std::thread::sleep(std::time::Duration::from_millis(20));
        let (m1, t1) = (MonotonicClock.now_ns(), tsc.now_ns());
        let (mono, counted) = ((m1 - m0) as f64, (t1 - t0) as f64);
        assert!(
            (counted / mono - 1.0).abs() < 0.01,
            "the TSC counted {counted} ns of {mono} ns on CLOCK_MONOTONIC"
        );
    }

    #[test]
    fn the_phase_clock_never_runs_backwards() {
        let clock = PhaseClock::fastest();
        let mut last = clock.now_ns();
        for _ in 0..100_000 {
            let now = clock.now_ns();
            assert!(now >= last, "{now} ns after {last} ns");
            last = now;
        }
    }
}
