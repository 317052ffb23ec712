//! Seed 001's schedule: per-agent budgets measured by simulating the unicycle scenario
//! for a moment, offsets by the file's policy (`pipeline` along the topology's parents),
//! cores by [`crate::schedule::place`]: what the unicycle's
//! [`crate::registry::Executable::run_settings`] gives every command.

use agents::instrument::MonotonicClock;
use agents::scenario::{OffsetPolicy, Scenario};

use agents::unicycle::sim::simulate;

use crate::schedule;
use crate::schedule::{EXECUTOR_OVERHEAD_NS, Schedule, ScheduleError};

/// Per-agent compute budgets: configured, or measured by simulating the scenario for a
/// moment: three times the 90th percentile of the control code's time per sample after the
/// start moment, plus the executor's overhead. The time is read on the monotonic clock, as
/// the real-time loop reads the model's (vDSO, 30 ns; the thread CPU clock is a system call
/// of 1.4 us, three a sample, which made this probe 1.4 ms of every `run` and `simulate`).
/// Not the maximum: on a VM a host stall lands in the running sample, and one such sample
/// would make every budget huge.
pub fn budgets(scenario: &Scenario) -> Vec<i64> {
    if let Some(b) = &scenario.executor.budgets_ns {
        return b.clone();
    }
    let n = scenario.plan.agents();
    let mut probe = scenario.clone();
    probe.duration_ns = probe.duration_ns.min(probe.plan.ts_ns + 2_000_000_000);
    let spread: Vec<i64> = (0..n as i64)
        .map(|i| i * probe.plan.period_ns / n as i64)
        .collect();
    let out = simulate(&probe.sim_config(spread), &MonotonicClock);
    let ts = probe.plan.ts_ns;
    out.records
        .records
        .iter()
        .map(|r| {
            let mut cpu: Vec<i64> = r
                .samples
                .iter()
                .filter(|s| s.t_ns >= ts)
                .map(|s| (s.cpu_law_ns + s.cpu_prediction_ns + s.cpu_observer_ns) as i64)
                .collect();
            cpu.sort_unstable();
            let p90 = cpu.get(cpu.len() * 9 / 10).copied().unwrap_or(0);
            3 * p90 + EXECUTOR_OVERHEAD_NS
        })
        .collect()
}

/// Offsets by policy, then cores.
pub fn plan(
    scenario: &Scenario,
    cores: &[usize],
    budgets_ns: &[i64],
) -> Result<Schedule, ScheduleError> {
    if cores.is_empty() {
        return Err(ScheduleError::NoCores {
            file: scenario.source.clone(),
        });
    }
    let p = &scenario.plan;
    let n = p.agents();
    let period = p.period_ns;
    let offsets: Vec<i64> = match scenario.offsets.policy {
        OffsetPolicy::Pipeline => {
            let mut o = vec![0i64; n];
            for i in 1..n {
                o[i] = p
                    .topology
                    .parents(i)
                    .iter()
                    .map(|&(j, _)| o[j] + budgets_ns[j] + schedule::pipeline_margin_ns(period))
                    .max()
                    .unwrap_or(0);
                if o[i] >= period {
                    return Err(ScheduleError::PipelineTooLong {
                        file: scenario.source.clone(),
                        agent: i,
                        offset_us: o[i] / 1000,
                        period_us: period / 1000,
                    });
                }
            }
            o
        }
        // Explicit offsets are checked against the agents when the file is parsed.
        _ => {
            let readers_free = vec![Vec::new(); n];
            schedule::offsets(&scenario.offsets, period, budgets_ns, &readers_free)
                .expect("explicit offsets are checked when the scenario is parsed")
        }
    };
    schedule::place(
        &scenario.source,
        scenario.offsets.policy.as_str(),
        period,
        &offsets,
        cores,
        budgets_ns,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schedule::{expected_age_ns, overlaps, pipeline_margin_ns};
    use agents::scenario::default_scenario;

    fn chain(policy: OffsetPolicy) -> Scenario {
        let text =
            agents::scenario::DEFAULT_TOML.replace("preset = \"star:3\"", "preset = \"chain:3\"");
        let mut s = agents::scenario::parse("chain.toml", &text).unwrap();
        s.offsets.policy = policy;
        s
    }

    #[test]
    fn pipeline_releases_children_after_their_parents_publish() {
        let s = chain(OffsetPolicy::Pipeline);
        let sch = plan(&s, &[0, 1], &[100_000, 200_000, 50_000]).unwrap();
        let m = pipeline_margin_ns(20_000_000);
        assert_eq!(sch.offsets_ns(), vec![0, 100_000 + m, 300_000 + 2 * m]);
        // Declared budgets: each packet is due right at its child's sample.
        assert_eq!(expected_age_ns(&sch, (0, 1), 100_000 + m), 100_000 + m);
        assert_eq!(expected_age_ns(&sch, (1, 2), 200_000 + m), 200_000 + m);
        // Measured ones (the allowance is the margin alone): due earlier, used there.
        assert_eq!(expected_age_ns(&sch, (1, 2), m), 200_000 + m);
    }

    #[test]
    fn pipeline_gives_younger_packets_than_spread() {
        let b = [100_000, 100_000, 100_000];
        let pipe = plan(&chain(OffsetPolicy::Pipeline), &[0, 1], &b).unwrap();
        let spread = plan(&chain(OffsetPolicy::Spread), &[0, 1], &b).unwrap();
        let m = pipeline_margin_ns(20_000_000);
        let age = |s: &Schedule, edge| expected_age_ns(s, edge, m);
        let mean = |s: &Schedule| (age(s, (0, 1)) + age(s, (1, 2))) / 2;
        assert!(mean(&pipe) < mean(&spread));
    }

    #[test]
    fn windows_never_overlap_on_one_core() {
        let s = default_scenario();
        let sch = plan(&s, &[0], &[5_000_000, 5_000_000, 5_000_000]);
        if let Ok(sch) = sch {
            for a in &sch.slots {
                for b in sch
                    .slots
                    .iter()
                    .filter(|b| b.agent != a.agent && b.core == a.core)
                {
                    assert!(!overlaps(
                        (a.offset_ns, a.budget_ns),
                        (b.offset_ns, b.budget_ns),
                        sch.period_ns
                    ));
                }
            }
        }
        let err = plan(&s, &[0], &[15_000_000, 15_000_000, 15_000_000]).unwrap_err();
        assert!(err.to_string().contains("overlaps"), "{err}");
    }

    #[test]
    fn random_offsets_follow_their_seed() {
        let mut s = default_scenario();
        let a = plan(&s, &[0, 1], &[1000; 3]).unwrap().offsets_ns();
        let b = plan(&s, &[0, 1], &[1000; 3]).unwrap().offsets_ns();
        s.offsets.seed += 1;
        let c = plan(&s, &[0, 1], &[1000; 3]).unwrap().offsets_ns();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.iter().all(|&o| (0..20_000_000).contains(&o)));
    }
}
