//! The offset scheduler: gives each agent a core and a sample offset eps_i, and checks that
//! the plan is schedulable on each core.
//!
//! Policies ([`OffsetPolicy`]): `explicit` (from the file), `random` (seeded, the paper's
//! unsynchronised agents), `spread` (even spacing), `pipeline` (breadth-first, each agent
//! released after its parents have published, so a child samples right when its parents'
//! packets are fresh). Cores are then chosen so that no two agents' compute windows
//! `[eps_i, eps_i + budget_i)` overlap on one core.

use agents::scenario::OffsetPolicy;
use rand::{Rng, SeedableRng};

/// Fixed allowance per sample for the executor's own work (drain, publish, record), ns.
pub const EXECUTOR_OVERHEAD_NS: i64 = 30_000;

/// Extra gap a `pipeline` child leaves after its parents' budgets, for their release
/// lateness: the margin every packet is given ([`agents::network::lateness_margin_ns`],
/// T / 40). Without it a parent woken a little late publishes just after its child
/// sampled, and the packet waits a whole period.
pub fn pipeline_margin_ns(period_ns: i64) -> i64 {
    agents::network::lateness_margin_ns(period_ns)
}

/// One agent's place in the schedule.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Slot {
    pub agent: usize,
    pub core: usize,
    pub offset_ns: i64,
    pub budget_ns: i64,
}

/// Where every agent runs and when it samples.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Schedule {
    pub policy: &'static str,
    pub period_ns: i64,
    pub slots: Vec<Slot>,
    /// Cores in use, with the share of the period their agents' budgets take.
    pub utilisation: Vec<(usize, f64)>,
}

/// Why no schedule fits; `file` is the scenario's source.
#[derive(Debug, thiserror::Error)]
pub enum ScheduleError {
    #[error("{file}: no core to run on: `executor.cores` is empty and none was detected")]
    NoCores { file: String },
    #[error(
        "{file}: pipeline does not fit one period: agent {agent} would sample {offset_us} us after the leader, past T = {period_us} us; shorten the chain, lower the budgets (`executor.budgets_us`), or use policy \"spread\""
    )]
    PipelineTooLong {
        file: String,
        agent: usize,
        offset_us: i64,
        period_us: i64,
    },
    #[error(
        "{file}: agent {agent} (offset {offset_us} us, budget {budget_us} us) overlaps another agent on every core {cores:?}: budgets sum to {load_pct:.0} % of the period per core; {advice}"
    )]
    Overlap {
        file: String,
        /// What would help, given the policy that was used.
        advice: &'static str,
        agent: usize,
        offset_us: i64,
        budget_us: i64,
        cores: Vec<usize>,
        load_pct: f64,
    },
}

/// Offsets of any model's agents by `spec`'s policy, T = `period`: `explicit`, `random`
/// (seeded, whole microseconds, as for seed 001), `spread`, or `pipeline` (each agent
/// after the agents it reads, `parents[i]`, have published: their offset plus budget plus
/// [`pipeline_margin_ns`]); `pipeline` needs an order, so a graph with a cycle is refused.
pub fn offsets(
    spec: &agents::scenario::OffsetSpec,
    period: i64,
    budgets_ns: &[i64],
    parents: &[Vec<usize>],
) -> Result<Vec<i64>, String> {
    let n = parents.len();
    match spec.policy {
        OffsetPolicy::Explicit => spec
            .explicit_ns
            .clone()
            .ok_or_else(|| "explicit offsets need `offsets.ms`, one per agent".to_string()),
        OffsetPolicy::Random => {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(spec.seed);
            Ok((0..n)
                .map(|_| rng.random_range(0..period / 1000) * 1000)
                .collect())
        }
        OffsetPolicy::Spread => Ok((0..n as i64).map(|i| i * period / n as i64).collect()),
        OffsetPolicy::Pipeline => pipeline(period, budgets_ns, parents),
    }
}

/// `pipeline` offsets in an order where every agent comes after the agents it reads.
fn pipeline(period: i64, budgets_ns: &[i64], parents: &[Vec<usize>]) -> Result<Vec<i64>, String> {
    let n = parents.len();
    let mut o: Vec<Option<i64>> = vec![None; n];
    for _ in 0..n {
        for i in 0..n {
            if o[i].is_some() {
                continue;
            }
            let ready: Option<Vec<i64>> = parents[i]
                .iter()
                .map(|&j| o[j].map(|oj| oj + budgets_ns[j] + pipeline_margin_ns(period)))
                .collect();
            if let Some(after) = ready {
                o[i] = Some(after.into_iter().max().unwrap_or(0));
            }
        }
    }
    let Some(offsets) = o.iter().copied().collect::<Option<Vec<i64>>>() else {
        let left: Vec<usize> = (0..n).filter(|&i| o[i].is_none()).collect();
        return Err(format!(
            "pipeline offsets need an order of the agents (each after those it reads), and agents {left:?} read each other in a cycle; use random, spread or explicit"
        ));
    };
    if let Some(i) = (0..n).find(|&i| offsets[i] >= period) {
        return Err(format!(
            "pipeline does not fit one period: agent {i} would sample {} us after the first, past T = {} us; lower the budgets (`executor.budgets_us`) or use spread",
            offsets[i] / 1000,
            period / 1000
        ));
    }
    Ok(offsets)
}

/// Cores for agents whose offsets are chosen (any model): each agent on the least-loaded
/// core where its compute window `[eps_i, eps_i + budget_i)` overlaps no other. `file`
/// names the scenario in errors; `policy` is the offsets' policy.
pub fn place(
    file: &str,
    policy: &'static str,
    period: i64,
    offsets: &[i64],
    cores: &[usize],
    budgets_ns: &[i64],
) -> Result<Schedule, ScheduleError> {
    if cores.is_empty() {
        return Err(ScheduleError::NoCores {
            file: file.to_string(),
        });
    }
    let n = offsets.len();
    // Cores: each agent on the least-loaded core where its window overlaps no other.
    let mut windows: Vec<Vec<(i64, i64)>> = vec![Vec::new(); cores.len()];
    let mut slots = Vec::with_capacity(n);
    for i in 0..n {
        let w = (offsets[i], budgets_ns[i]);
        let mut order: Vec<usize> = (0..cores.len()).collect();
        order.sort_by_key(|&c| (windows[c].iter().map(|x| x.1).sum::<i64>(), c));
        let Some(&c) = order
            .iter()
            .find(|&&c| windows[c].iter().all(|&x| !overlaps(x, w, period)))
        else {
            let load: i64 = budgets_ns.iter().sum();
            return Err(ScheduleError::Overlap {
                file: file.to_string(),
                advice: overlap_advice(policy),
                agent: i,
                offset_us: w.0 / 1000,
                budget_us: w.1 / 1000,
                cores: cores.to_vec(),
                load_pct: 100.0 * load as f64 / (period as f64 * cores.len() as f64),
            });
        };
        windows[c].push(w);
        slots.push(Slot {
            agent: i,
            core: cores[c],
            offset_ns: offsets[i],
            budget_ns: budgets_ns[i],
        });
    }
    let utilisation = cores
        .iter()
        .enumerate()
        .filter(|(c, _)| !windows[*c].is_empty())
        .map(|(c, &core)| {
            (
                core,
                windows[c].iter().map(|x| x.1).sum::<i64>() as f64 / period as f64,
            )
        })
        .collect();
    Ok(Schedule {
        policy,
        period_ns: period,
        slots,
        utilisation,
    })
}

/// What helps when windows overlap on every core under `policy`: evenly spread windows
/// that still overlap need more cores or smaller budgets (back to back they would not fit
/// either), other offsets can be spread.
fn overlap_advice(policy: &str) -> &'static str {
    match policy {
        "spread" => {
            "add cores (`executor.cores`, --cores) or lower the budgets (`executor.budgets_us`)"
        }
        "explicit" => {
            "move the offsets apart (`offsets.ms`), add cores, lower the budgets, or use policy \"spread\""
        }
        "pipeline" => "add cores, lower the budgets, or use policy \"spread\"",
        _ => "add cores, lower the budgets, or use policy \"spread\" or \"pipeline\"",
    }
}

/// Whether two windows `(start, length)` on a circular period overlap.
pub(crate) fn overlaps(a: (i64, i64), b: (i64, i64), period: i64) -> bool {
    let d = (b.0 - a.0).rem_euclid(period);
    d < a.1 || period - d < b.1
}

/// Expected age at use of the packets on edge `from -> to` with no added delay: by the
/// visibility rule ([`agents::network`]), the receiver's first sample at or after the
/// sender's offset plus its publish allowance `publish_ns`.
pub fn expected_age_ns(s: &Schedule, (from, to): (usize, usize), publish_ns: i64) -> i64 {
    let (a, b) = (s.slots[from], s.slots[to]);
    (b.offset_ns - a.offset_ns - publish_ns).rem_euclid(s.period_ns) + publish_ns
}

impl Schedule {
    /// The offsets, in agent order.
    pub fn offsets_ns(&self) -> Vec<i64> {
        self.slots.iter().map(|s| s.offset_ns).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pipeline_offsets_follow_whom_each_agent_reads_and_refuse_a_cycle() {
        let spec = agents::scenario::OffsetSpec {
            policy: OffsetPolicy::Pipeline,
            explicit_ns: None,
            seed: 1,
        };
        let m = pipeline_margin_ns(10_000_000);
        // A chain 0 <- 1 <- 2, listed out of order.
        let chain = [vec![], vec![0], vec![1]];
        let o = offsets(&spec, 10_000_000, &[100_000; 3], &chain).unwrap();
        assert_eq!(o, [0, 100_000 + m, 200_000 + 2 * m]);
        let ring = [vec![2], vec![0], vec![1]];
        let e = offsets(&spec, 10_000_000, &[100_000; 3], &ring).unwrap_err();
        assert!(e.contains("cycle"), "{e}");
        let e = offsets(&spec, 1_000_000, &[600_000; 3], &chain).unwrap_err();
        assert!(e.contains("does not fit one period"), "{e}");
        let spread = agents::scenario::OffsetSpec {
            policy: OffsetPolicy::Spread,
            ..spec
        };
        assert_eq!(
            offsets(&spread, 9_000, &[1; 3], &ring).unwrap(),
            [0, 3_000, 6_000]
        );
    }

    #[test]
    fn a_refusal_suggests_only_what_would_help_under_its_policy() {
        // Three windows of 4 ms in 10 ms on one core overlap however they are spaced.
        let refusal = |policy, offsets: &[i64]| {
            place("s.toml", policy, 10_000_000, offsets, &[0], &[4_000_000; 3])
                .unwrap_err()
                .to_string()
        };
        let spread = refusal("spread", &[0, 3_333_333, 6_666_666]);
        assert!(spread.contains("add cores") && spread.contains("lower the budgets"));
        assert!(!spread.contains("policy"), "{spread}");
        let random = refusal("random", &[0, 1_000_000, 2_000_000]);
        assert!(random.contains("\"spread\""), "{random}");
        let pipeline = refusal("pipeline", &[0, 1_000_000, 2_000_000]);
        assert!(!pipeline.contains("\"pipeline\""), "{pipeline}");
    }
}
