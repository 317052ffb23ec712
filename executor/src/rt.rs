//! Real-time primitives: SCHED_FIFO, core pinning, memory locking, absolute-time sleep, thread CPU clock.
//!
//! Each function acts on the calling thread (Linux applies `sched_setscheduler(0, ..)` and
//! affinity per thread), so an agent process calls them from its control thread before the
//! loop starts. Refusals come back as [`RtError`] with what to do about them; nothing here
//! panics, so a launcher can run on with a warning when it has no RT rights.

use std::io;

use agents::instrument::clock_ns;

/// The highest SCHED_FIFO priority we hand out: 99 is left to the kernel's own threads
/// (watchdogs, migration), as cyclictest's documentation advises.
pub const MAX_PRIORITY: u32 = 98;

/// What [`set_fifo`] obtained.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Granted {
    /// The SCHED_FIFO priority now in force for the calling thread.
    pub priority: u32,
}

/// Why a real-time request was not granted.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    #[error("SCHED_FIFO priority {priority} is out of range: use 1..={MAX_PRIORITY}")]
    PriorityOutOfRange { priority: u32 },
    #[error(
        "SCHED_FIFO priority {priority} refused ({source}); run as root, or grant CAP_SYS_NICE \
         or an RLIMIT_RTPRIO of at least {priority} (ulimit -r)"
    )]
    FifoRefused { priority: u32, source: io::Error },
    #[error("core {core} does not exist or is not allowed (this thread may use {allowed:?})")]
    NoSuchCore { core: usize, allowed: Vec<usize> },
    #[error("pinning to core {core} was refused")]
    PinRefused { core: usize },
    #[error(
        "mlockall(MCL_CURRENT | MCL_FUTURE) refused ({source}); run as root, or grant \
         CAP_IPC_LOCK or raise RLIMIT_MEMLOCK (ulimit -l)"
    )]
    LockRefused { source: io::Error },
}

/// Switches the calling thread to SCHED_FIFO at `priority` (1..=[`MAX_PRIORITY`]).
pub fn set_fifo(priority: u32) -> Result<Granted, RtError> {
    if priority == 0 || priority > MAX_PRIORITY {
        return Err(RtError::PriorityOutOfRange { priority });
    }
    let param = libc::sched_param {
        sched_priority: priority as libc::c_int,
    };
    // SAFETY: `param` is a valid sched_param for the duration of the call; pid 0 is the caller.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc != 0 {
        return Err(RtError::FifoRefused {
            priority,
            source: io::Error::last_os_error(),
        });
    }
    Ok(Granted { priority })
}

/// Returns the calling thread to the default time-sharing policy (SCHED_OTHER).
pub fn set_normal() -> io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: as in `set_fifo`.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// Cores the calling thread may run on now (its affinity mask), by id.
pub fn allowed_cores() -> Vec<usize> {
    core_affinity::get_core_ids()
        .unwrap_or_default()
        .into_iter()
        .map(|c| c.id)
        .collect()
}

/// Pins the calling thread to `core`.
pub fn pin_to_core(core: usize) -> Result<(), RtError> {
    let allowed = allowed_cores();
    // A cpu_set_t holds CPU_SETSIZE cores; larger ids cannot even be asked for.
    if core >= libc::CPU_SETSIZE as usize {
        return Err(RtError::NoSuchCore { core, allowed });
    }
    if core_affinity::set_for_current(core_affinity::CoreId { id: core }) {
        Ok(())
    } else if allowed.contains(&core) {
        Err(RtError::PinRefused { core })
    } else {
        Err(RtError::NoSuchCore { core, allowed })
    }
}

/// Locks every current and future page of the process in RAM, so the loop never page-faults.
pub fn lock_memory() -> Result<(), RtError> {
    // SAFETY: mlockall takes only flags.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc != 0 {
        return Err(RtError::LockRefused {
            source: io::Error::last_os_error(),
        });
    }
    Ok(())
}

/// Touches `bytes` of stack below the caller, so those pages are mapped (and, after
/// [`lock_memory`], locked) before the loop needs them. Keep `bytes` well below the
/// thread's stack size (each 4 KiB step also costs a small frame).
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 4096;
    fn touch(remaining: usize) {
        let mut page = [0u8; CHUNK];
        // black_box keeps the writes: without it the optimiser may drop the array.
        std::hint::black_box(&mut page)[0] = 1;
        if remaining > CHUNK {
            touch(remaining - CHUNK);
        }
        std::hint::black_box(&page);
    }
    if bytes > 0 {
        touch(bytes);
    }
}

/// Holds a PM QoS request on `/dev/cpu_dma_latency` while alive: the CPUs stay out of
/// deep idle states, whose exit latency would otherwise add to every wake-up. cyclictest
/// makes the same request (0 µs) unless told not to, so the two are compared alike.
#[derive(Debug)]
pub struct DmaLatencyGuard {
    _file: std::fs::File,
}

/// Asks the kernel to keep CPU wake-up latency at or below `max_us` until the guard drops.
pub fn request_cpu_dma_latency(max_us: i32) -> io::Result<DmaLatencyGuard> {
    use std::io::Write as _;
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")?;
    // The device takes a binary s32.
    file.write_all(&max_us.to_ne_bytes())?;
    Ok(DmaLatencyGuard { _file: file })
}

fn timespec_from_ns(ns: i64) -> libc::timespec {
    libc::timespec {
        tv_sec: ns.div_euclid(1_000_000_000) as libc::time_t,
        tv_nsec: ns.rem_euclid(1_000_000_000) as libc::c_long,
    }
}

/// CLOCK_MONOTONIC now, ns.
pub fn monotonic_ns() -> i64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

/// CPU time consumed by the calling thread (CLOCK_THREAD_CPUTIME_ID), ns.
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID) as u64
}

/// The calling thread's involuntary context switches so far (`getrusage(RUSAGE_THREAD)`,
/// one system call): another thread or an interrupt took its core.
pub fn involuntary_switches() -> u64 {
    // SAFETY: an all-zero rusage is a valid value to overwrite.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `usage` is a valid out-pointer; RUSAGE_THREAD exists since Linux 2.6.26.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut usage) };
    if rc != 0 {
        return 0;
    }
    usage.ru_nivcsw.max(0) as u64
}

/// What a pair of [`thread_cpu_ns`] reads adds to the span between them, ns, read as a
/// check sample reads them: after a sleep (the first read after one is the costly one:
/// 1.5-2.2 us on the 2-vCPU KVM test box, 1.4 us hot), thread clock, monotonic clock,
/// monotonic clock, thread clock. The median over `rounds` rounds of the thread span less
/// the monotonic span, each round `sleep_ns` after the last; 0 rounds: no sleep, hot reads.
/// `quit` is asked after each round; once it says yes, the rounds so far decide.
pub fn thread_read_bias_ns(rounds: usize, sleep_ns: i64, mut quit: impl FnMut() -> bool) -> u64 {
    let mut bias: Vec<i64> = Vec::with_capacity(rounds.max(1));
    while bias.len() < rounds.max(1) {
        if rounds > 0 {
            // A relative sleep: a trace tells it from the loop's absolute ones.
            std::thread::sleep(std::time::Duration::from_nanos(sleep_ns.max(0) as u64));
        }
        let thread_a = thread_cpu_ns() as i64;
        let mono_a = monotonic_ns();
        let mono_b = monotonic_ns();
        let thread_b = thread_cpu_ns() as i64;
        bias.push((thread_b - thread_a) - (mono_b - mono_a));
        if quit() {
            break;
        }
    }
    bias.sort_unstable();
    bias[bias.len() / 2].max(0) as u64
}

/// CPU time consumed by the whole process, every thread (CLOCK_PROCESS_CPUTIME_ID), ns:
/// work moved to iceoryx2's or any other thread shows here and not in [`thread_cpu_ns`].
pub fn process_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_PROCESS_CPUTIME_ID) as u64
}

/// One `clock_nanosleep` until CLOCK_MONOTONIC reaches `abs_ns`; false when a signal
/// interrupted it (EINTR).
fn sleep_once(abs_ns: i64) -> bool {
    // CLOCK_MONOTONIC starts at boot, so a negative deadline is past anyway (and EINVAL).
    let deadline = timespec_from_ns(abs_ns.max(0));
    // SAFETY: `deadline` is valid; with TIMER_ABSTIME the remainder pointer is unused.
    let rc = unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &deadline,
            std::ptr::null_mut(),
        )
    };
    // clock_nanosleep returns the error number instead of setting errno.
    debug_assert!(rc == 0 || rc == libc::EINTR, "clock_nanosleep failed: {rc}");
    rc != libc::EINTR
}

/// Sleeps until CLOCK_MONOTONIC reaches `abs_ns`, resuming after signals (EINTR). Returns
/// at once when `abs_ns` is already past. An absolute deadline keeps the period exact: the
/// time spent computing never shifts the next release.
pub fn sleep_until(abs_ns: i64) {
    while !sleep_once(abs_ns) {}
}

/// Sleeps until CLOCK_MONOTONIC reaches `abs_ns` as [`sleep_until`] does, but asks `quit`
/// after every signal that interrupts the sleep and at least every `step_ns`, and gives up
/// as soon as it says yes. Returns the instant it woke at `abs_ns` (None: it gave up). A
/// deadline at most `step_ns` away costs one sleep, as with [`sleep_until`]: the step
/// only cuts long waits (an agent's first release) into pieces.
pub fn sleep_until_checking(
    abs_ns: i64,
    step_ns: i64,
    mut quit: impl FnMut() -> bool,
) -> Option<i64> {
    loop {
        let now = monotonic_ns();
        if now >= abs_ns {
            return Some(now);
        }
        // `now + step_ns < abs_ns` when the step is the shorter: no overflow.
        let until = if abs_ns - now > step_ns {
            now + step_ns
        } else {
            abs_ns
        };
        let slept = sleep_once(until);
        if (!slept || until < abs_ns) && quit() {
            return None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ns_from_timespec(ts: &libc::timespec) -> i64 {
        ts.tv_sec * 1_000_000_000 + ts.tv_nsec
    }

    #[test]
    fn sleep_until_never_returns_before_the_deadline() {
        for _ in 0..20 {
            let deadline = monotonic_ns() + 200_000;
            sleep_until(deadline);
            assert!(monotonic_ns() >= deadline);
        }
    }

    #[test]
    fn a_checking_sleep_reaches_its_deadline_or_gives_up_at_a_step() {
        let deadline = monotonic_ns() + 30_000_000;
        let mut asked = 0;
        let woke = sleep_until_checking(deadline, 5_000_000, || {
            asked += 1;
            false
        });
        assert!(woke.is_some_and(|t| t >= deadline), "{woke:?}");
        // At least twice (each step may oversleep on a loaded box).
        assert!(asked >= 2, "asked {asked} times in 30 ms of 5 ms steps");
        // A step longer than the wait: the deadline in one sleep.
        let deadline = monotonic_ns() + 2_000_000;
        assert!(
            sleep_until_checking(deadline, 10_000_000, || false).is_some_and(|t| t >= deadline)
        );
        // Giving up at the first step, long before the deadline.
        let start = monotonic_ns();
        assert_eq!(
            sleep_until_checking(start + 60_000_000_000, 1_000_000, || true),
            None
        );
        assert!(monotonic_ns() - start < 30_000_000_000);
    }

    #[test]
    fn sleep_until_a_past_deadline_returns_at_once() {
        let start = monotonic_ns();
        sleep_until(start - 1_000_000_000);
        assert!(monotonic_ns() - start < 50_000_000);
    }

    #[test]
    fn thread_cpu_clock_counts_work_not_sleep() {
        let cpu0 = thread_cpu_ns();
        sleep_until(monotonic_ns() + 20_000_000);
        let slept = thread_cpu_ns() - cpu0;
        let mut x = 0u64;
        let cpu1 = thread_cpu_ns();
        while thread_cpu_ns() - cpu1 < 5_000_000 {
            x = std::hint::black_box(x.wrapping_add(1));
        }
        assert!(slept < 5_000_000, "20 ms of sleep cost {slept} ns of CPU");
        assert!(thread_cpu_ns() - cpu1 >= 5_000_000);
    }

    #[test]
    fn timespec_round_trips_negative_and_positive() {
        for ns in [
            -1_500_000_001i64,
            -1,
            0,
            1,
            999_999_999,
            1_000_000_000,
            123_456_789_012,
        ] {
            let ts = timespec_from_ns(ns);
            assert!((0..1_000_000_000).contains(&ts.tv_nsec));
            assert_eq!(ns_from_timespec(&ts), ns);
        }
    }

    #[test]
    fn priorities_outside_1_to_98_are_refused_before_the_kernel_is_asked() {
        for priority in [0, 99, 120] {
            assert!(matches!(
                set_fifo(priority),
                Err(RtError::PriorityOutOfRange { .. })
            ));
        }
    }

    #[test]
    fn fifo_is_granted_or_refused_with_advice_and_can_be_undone() {
        // Run in a fresh thread so the test harness's threads keep their policy.
        std::thread::spawn(|| match set_fifo(10) {
            Ok(granted) => {
                assert_eq!(granted.priority, 10);
                set_normal().unwrap();
            }
            Err(e) => assert!(e.to_string().contains("CAP_SYS_NICE"), "{e}"),
        })
        .join()
        .unwrap();
    }

    #[test]
    fn pinning_to_an_allowed_core_works_and_to_a_missing_one_says_which_exist() {
        std::thread::spawn(|| {
            let cores = allowed_cores();
            assert!(!cores.is_empty());
            pin_to_core(cores[0]).unwrap();
            assert_eq!(allowed_cores(), vec![cores[0]]);
            for missing in [1000, 100_000] {
                match pin_to_core(missing) {
                    Err(RtError::NoSuchCore { allowed, .. }) => assert_eq!(allowed, vec![cores[0]]),
                    other => panic!("expected NoSuchCore for {missing}, got {other:?}"),
                }
            }
            // Pinning again, to any core of the process, still works.
            pin_to_core(*cores.last().unwrap()).unwrap();
        })
        .join()
        .unwrap();
    }

    #[test]
    fn sleep_until_a_negative_deadline_returns_at_once() {
        sleep_until(-5);
    }

    #[test]
    fn memory_locking_is_granted_or_refused_with_advice() {
        match lock_memory() {
            // SAFETY: munlockall takes no arguments; it undoes the lock for the other tests.
            Ok(()) => assert_eq!(unsafe { libc::munlockall() }, 0),
            Err(e) => assert!(e.to_string().contains("RLIMIT_MEMLOCK"), "{e}"),
        }
    }

    #[test]
    fn prefault_stack_survives_a_megabyte() {
        std::thread::Builder::new()
            .stack_size(4 << 20)
            .spawn(|| prefault_stack(1 << 20))
            .unwrap()
            .join()
            .unwrap();
    }
}
