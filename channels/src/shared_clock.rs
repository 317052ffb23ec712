//! A t0 that several hosts share: CLOCK_REALTIME, which NTP (chrony) or PTP disciplines
//! across machines, converted to each host's CLOCK_MONOTONIC.
//!
//! Every agent keeps stamping with CLOCK_MONOTONIC relative to t0 ([`crate::Clock`]); only
//! t0 itself comes from the shared clock. A launcher that is told "start at Unix time N"
//! computes `t0_mono = N - (realtime_now - monotonic_now)`, so stamps from different hosts
//! are comparable to the accuracy of the clock synchronisation between them.

use crate::clock::monotonic_ns;

/// CLOCK_REALTIME now, ns since the Unix epoch.
pub fn realtime_ns() -> i64 {
    agents::instrument::clock_ns(libc::CLOCK_REALTIME)
}

/// CLOCK_REALTIME minus CLOCK_MONOTONIC, read as a tight pair (the smallest of a few
/// bracketed readings, so a preemption between the two reads does not skew it).
pub fn realtime_minus_monotonic_ns() -> i64 {
    let mut best = (i64::MAX, 0);
    for _ in 0..5 {
        let a = monotonic_ns();
        let r = realtime_ns();
        let b = monotonic_ns();
        if b - a < best.0 {
            best = (b - a, r - (a + (b - a) / 2));
        }
    }
    best.1
}

/// The CLOCK_MONOTONIC instant of the Unix time `unix_ns` on this host.
pub fn monotonic_of_realtime(unix_ns: i64) -> i64 {
    unix_ns - realtime_minus_monotonic_ns()
}

/// Whether the kernel says CLOCK_REALTIME is disciplined (NTP or PTP), and by whom.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RealtimeSync {
    /// `adjtimex` reports the clock synchronised (STA_UNSYNC clear, no TIME_ERROR).
    pub synchronised: bool,
    /// A discipline daemon seen running (`chronyd`, `ptp4l`, `phc2sys`, `ntpd`, ...).
    pub daemons: Vec<String>,
}

impl RealtimeSync {
    /// Reads the kernel's time status and looks for discipline daemons in /proc.
    pub fn detect() -> RealtimeSync {
        // SAFETY: a zeroed timex with modes 0 only reads the status.
        let mut tx: libc::timex = unsafe { std::mem::zeroed() };
        // SAFETY: valid pointer to a timex; modes 0 changes nothing.
        let state = unsafe { libc::adjtimex(&mut tx) };
        let synchronised =
            state >= 0 && state != libc::TIME_ERROR && tx.status & libc::STA_UNSYNC == 0;
        const KNOWN: [&str; 6] = ["chronyd", "ptp4l", "phc2sys", "ntpd", "timesyncd", "ntpsec"];
        let mut daemons: Vec<String> = std::fs::read_dir("/proc")
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| std::fs::read_to_string(e.path().join("comm")).ok())
            .map(|c| c.trim().to_string())
            .filter(|c| KNOWN.iter().any(|k| c.contains(k)))
            .collect();
        daemons.sort();
        daemons.dedup();
        RealtimeSync {
            synchronised,
            daemons,
        }
    }

    /// How the report names the clock of a run whose t0 came from CLOCK_REALTIME.
    pub fn describe(&self) -> String {
        let by = if self.daemons.is_empty() {
            String::new()
        } else {
            format!(" via {}", self.daemons.join(", "))
        };
        let state = if self.synchronised {
            "synchronised"
        } else {
            "unsynchronised"
        };
        format!("CLOCK_REALTIME ({state}{by})")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_unix_time_maps_to_the_monotonic_instant_that_many_ns_ahead() {
        let ahead = 250_000_000;
        let t0 = monotonic_of_realtime(realtime_ns() + ahead);
        let d = t0 - monotonic_ns();
        assert!((ahead - 5_000_000..=ahead).contains(&d), "{d}");
    }

    #[test]
    fn the_clock_description_says_whether_it_is_synchronised() {
        let s = RealtimeSync {
            synchronised: true,
            daemons: vec!["chronyd".into()],
        };
        assert_eq!(s.describe(), "CLOCK_REALTIME (synchronised via chronyd)");
        let u = RealtimeSync {
            synchronised: false,
            daemons: vec![],
        };
        assert_eq!(u.describe(), "CLOCK_REALTIME (unsynchronised)");
        let _ = RealtimeSync::detect();
    }
}
