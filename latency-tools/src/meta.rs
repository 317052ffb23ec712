//! What the caller knows about a run that the records do not carry, and the machine.

use agents::packet::Mode;

use crate::recorder::LateClasses;

/// Norms of one agent's gain K_i = diag(kx, ky), for the measured side of condition (26).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GainNorms {
    /// ||K_i|| = max(kx, ky).
    pub k_norm: f64,
    /// ||K_i - I|| = max(1 - kx, 1 - ky).
    pub k_minus_i_norm: f64,
}

impl GainNorms {
    /// The norms of diag(kx, ky).
    pub fn diag(kx: f64, ky: f64) -> GainNorms {
        GainNorms {
            k_norm: kx.abs().max(ky.abs()),
            k_minus_i_norm: (1.0 - kx).abs().max((1.0 - ky).abs()),
        }
    }
}

/// Facts about a run that [`agents::run_records::RunRecords`] does not hold.
#[derive(Clone, Debug, PartialEq)]
pub struct RunMeta {
    pub scenario: String,
    /// The scenario file, when the run came from one.
    pub scenario_file: Option<String>,
    /// `"unicycle"`.
    pub model: String,
    pub mode: Mode,
    /// `"paper"` or `"minimal"`.
    pub horizon_rule: String,
    /// Sample period T, s.
    pub period_s: f64,
    /// Delay bound in samples.
    pub m: u32,
    pub seed: u64,
    pub duration_s: f64,
    /// The steady window (error statistics) starts here, s since t0.
    pub steady_after_s: f64,
    /// Left side of condition (26) with the a-priori bound on ||Gamma||, max over agents.
    pub condition_26_a_priori: f64,
    pub condition_26_a_priori_ok: bool,
    /// Gain norms per agent, in agent order; the measured side of (26) is computed for the
    /// agents listed here (an agent missing here gets `null`).
    pub gains: Vec<GainNorms>,
    /// Heading limit V* = l (1 + ky) / (2T), m/s.
    pub v_star_mps: f64,
    /// Peak speed the scenario demands (reference plus formation), m/s.
    pub v_peak_mps: f64,
    /// `"virtual"`, `"ideal"` or `"wall"`.
    pub plant_clock: String,
    pub late_classes: LateClasses,
    /// The reference r(t), sampled for the trajectory plot: (t_s, x, y).
    pub reference: Vec<(f64, f64, f64)>,
    /// A short wake-up baseline of the machine, measured before a real run.
    pub baseline: Option<WakeupBaseline>,
    /// Length of each interval in the `.hlog`, s.
    pub hlog_interval_s: f64,
    /// The model reports the phases of its control code (law, prediction, observer):
    /// false leaves `cpu_law`, `cpu_prediction` and `cpu_observer` out of the files,
    /// `cpu_total` being the model's own step.
    pub cpu_phases: bool,
    /// The clock packet stamps are comparable on, e.g. `CLOCK_REALTIME (synchronised via
    /// chronyd)` for a run on several hosts (None: one host's CLOCK_MONOTONIC).
    pub clock_source: Option<String>,
}

impl RunMeta {
    /// A meta with the defaults: model `unicycle`, horizon rule `paper`, virtual clock,
    /// late classes from T, 1 s log intervals; everything else zero or empty.
    pub fn new(scenario: &str, mode: Mode, period_s: f64, m: u32) -> RunMeta {
        RunMeta {
            scenario: scenario.to_string(),
            scenario_file: None,
            model: "unicycle".into(),
            mode,
            horizon_rule: "paper".into(),
            period_s,
            m,
            seed: 0,
            duration_s: 0.0,
            steady_after_s: 0.0,
            condition_26_a_priori: 0.0,
            condition_26_a_priori_ok: true,
            gains: Vec::new(),
            v_star_mps: 0.0,
            v_peak_mps: 0.0,
            plant_clock: "virtual".into(),
            late_classes: LateClasses::for_period((period_s * 1e9).round() as u64),
            reference: Vec::new(),
            baseline: None,
            hlog_interval_s: 1.0,
            cpu_phases: true,
            clock_source: None,
        }
    }

    pub fn period_ns(&self) -> i64 {
        (self.period_s * 1e9).round() as i64
    }
}

/// Release lateness of a plain periodic sleep on this machine: the executor's short
/// baseline, or the phalanx side of `phalanx bench wakeup`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WakeupBaseline {
    pub interval_us: u64,
    pub loops: u64,
    /// SCHED_FIFO priority it ran at (None: refused, ran at SCHED_OTHER).
    pub priority: Option<u32>,
    pub core: Option<usize>,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl WakeupBaseline {
    /// The baseline of a histogram of lateness values in ns.
    pub fn from_histogram(
        h: &hdrhistogram::Histogram<u64>,
        interval_us: u64,
        priority: Option<u32>,
        core: Option<usize>,
    ) -> WakeupBaseline {
        let us = |ns: u64| ns as f64 / 1000.0;
        WakeupBaseline {
            interval_us,
            loops: h.len(),
            priority,
            core,
            p50_us: us(h.value_at_quantile(0.5)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            max_us: us(h.max()),
        }
    }
}

/// The machine a run ran on.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Machine {
    pub kernel: String,
    pub cpu_model: String,
    pub cores: usize,
    /// Whether the kernel is PREEMPT_RT (from /sys/kernel/realtime or the version string).
    pub preempt_rt: bool,
    /// SCHED_FIFO priority granted per agent, in agent order (null: SCHED_OTHER or virtual time).
    pub priorities_granted: Vec<Option<u32>>,
    pub baseline: Option<WakeupBaseline>,
    /// The clock that stamps are compared on across hosts (see [`RunMeta::clock_source`]);
    /// absent for runs on one host.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clock_source: Option<String>,
}

impl Machine {
    /// This machine, read from /proc and /sys.
    pub fn detect(
        priorities_granted: Vec<Option<u32>>,
        baseline: Option<WakeupBaseline>,
    ) -> Machine {
        let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
        let kernel = read("/proc/sys/kernel/osrelease").trim().to_string();
        let version = read("/proc/sys/kernel/version");
        let cpu_model = read("/proc/cpuinfo")
            .lines()
            .find_map(|l| {
                l.strip_prefix("model name")
                    .and_then(|r| r.split_once(':'))
                    .map(|(_, m)| m.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".into());
        let cores = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        let preempt_rt =
            read("/sys/kernel/realtime").trim() == "1" || version.contains("PREEMPT_RT");
        Machine {
            kernel,
            cpu_model,
            cores,
            preempt_rt,
            priorities_granted,
            baseline,
            clock_source: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gain_norms_of_the_default_k() {
        let g = GainNorms::diag(0.8, 0.7);
        assert_eq!(g.k_norm, 0.8);
        assert!((g.k_minus_i_norm - 0.3).abs() < 1e-15);
    }

    #[test]
    fn machine_detection_finds_a_kernel_and_cores() {
        let m = Machine::detect(vec![Some(80), None], None);
        assert!(!m.kernel.is_empty());
        assert!(m.cores >= 1);
        assert_eq!(m.priorities_granted, vec![Some(80), None]);
    }
}
