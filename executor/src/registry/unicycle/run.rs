//! `phalanx run` of seed 001: validate the unicycle scenario (pre-flight checks (26) and
//! the heading limit), schedule it from the budgets the unicycle simulator measures,
//! launch one process per agent and write seed 001's files (summary, CSVs, the
//! prediction and observer CPU phases, the trace, the report).

use agents::preflight;

use super::meta;
use crate::cmd::run::{
    Footprint, KillSpec, RunOutcome, RunRequest, check_priority, check_room, host_launch,
    kill_in_run, prepare_dir, print_faults, run_paths, say_cleanup, stopped_starting,
};
use crate::exit::BadInput;
use crate::launcher::{self, LaunchOptions};
use crate::{annotate, scenario_file, schedule};

/// Checks `--kill` values against the scenario: the agent exists (and runs on this host)
/// and the time is within the run. Returns the launcher's kills.
pub fn check_kills(
    kills: &[KillSpec],
    scenario: &agents::scenario::Scenario,
    host: Option<&str>,
) -> Result<Vec<launcher::InjectedKill>, BadInput> {
    let n = scenario.plan.agents();
    let duration_s = agents::plan::Plan::seconds(scenario.duration_ns);
    kills
        .iter()
        .map(|k| {
            if let Some(h) = host
                && k.agent < n
                && let Some(on) = scenario.hosts.host_of(k.agent)
                && on != h
            {
                return Err(BadInput(format!(
                    "--kill {k}: agent {} runs on host {on:?}, not on {h:?}: give this --kill to the launcher of host {on:?}",
                    k.agent
                )));
            }
            kill_in_run(k, (n, 0), duration_s, &scenario.name)
        })
        .collect()
}

/// The seed-001 scenario with the request's offset policy, and its pre-flight checks
/// (refused unless `--force`).
fn checked_unicycle(
    st: &scenario_file::ScenarioText,
    req: &RunRequest,
) -> anyhow::Result<(agents::scenario::Scenario, preflight::Preflight)> {
    let mut scenario = crate::registry::unicycle::parse(st, &req.overrides.overrides())?;
    if let Some(p) = req.policy {
        if p == agents::scenario::OffsetPolicy::Explicit && scenario.offsets.explicit_ns.is_none() {
            return Err(anyhow::Error::new(BadInput(
                "--policy explicit needs `offsets.ms` in the scenario".into(),
            )));
        }
        scenario.offsets.policy = p;
    }
    let pre = preflight::check(&scenario.plan);
    if !pre.ok() && !req.force {
        return Err(anyhow::Error::new(BadInput(format!(
            "{}: pre-flight checks failed:\n  - {}\n(--force runs anyway)",
            st.name,
            pre.problems.join("\n  - ")
        ))));
    }
    Ok((scenario, pre))
}

/// Seed 001 on processes: validates, schedules, launches (agents publishing bodies `B`),
/// collects and writes the files.
pub fn unicycle<B: agents::agent::Body>(
    st: &scenario_file::ScenarioText,
    req: &RunRequest,
) -> anyhow::Result<RunOutcome> {
    let st = st.clone();
    let (scenario, pre) = checked_unicycle(&st, req)?;
    let kills = check_kills(&req.kills, &scenario, req.host.as_deref())?;
    let priority = check_priority(
        req.priority
            .unwrap_or(u32::from(scenario.executor.priority)),
    )?;
    let cores = super::schedule::cores(req.cores.clone(), &scenario)?;
    let budgets = super::schedule::budgets(&scenario);
    let sched = super::schedule::plan(&scenario, &cores, &budgets)
        .map_err(|e| anyhow::Error::new(BadInput(e.to_string())))?;

    let dir = scenario_file::out_dir(req.out.clone(), &scenario.name);
    let (work, effective) = run_paths(&dir);
    let host = host_launch(
        req,
        (&scenario.name, scenario.plan.agents(), &scenario.hosts),
        &effective,
        &work,
    )?;
    check_room(&dir, &footprint(&scenario))?;
    // A stop during the planning ends the run here, before anything is written.
    stopped_starting(&dir)?;
    // First, so that a runs root that is not private is refused before anything is written.
    say_cleanup(&crate::run_dir::clean_stale_runs()?, req.quiet);
    let run_id = launcher::new_run_id();
    // Held until the run's files are written: no other run writes here meanwhile.
    let mut prepared = prepare_dir(&dir, &run_id, &st.text, req)?;

    let baseline = if req.baseline {
        crate::cmd::bench::wakeup::machine_baseline().ok()
    } else {
        None
    };
    let plant_clock = req.plant_clock.unwrap_or(scenario.executor.plant_clock);
    crate::rebuild::write_launch_args(&work, &req.overrides, plant_clock)?;
    let opts = LaunchOptions {
        plant_clock,
        priority,
        quiet: req.quiet,
        on_fault: req.on_fault.unwrap_or(scenario.executor.on_fault),
        max_restarts: scenario.executor.max_restarts,
        restart_backoff_ns: scenario.executor.restart_backoff_ns,
        host,
        kills,
        run_id,
    };
    // The baseline ends early on a stop, which ends the run before any agent starts.
    stopped_starting(&dir)?;
    prepared.launching();
    let launched = launcher::launch::<B>(
        &launch_plan(&scenario),
        &effective,
        &req.overrides,
        &sched,
        &opts,
        &work,
    )?;

    // Whatever happened, write what the agents left.
    let run = Ran {
        dir,
        scenario: &scenario,
        pre: &pre,
        sched: &sched,
        plant_clock,
        baseline,
    };
    run.write(req, launched)
}

/// What a run's disk takes, from the scenario's shape ([`check_room`]).
fn footprint(scenario: &agents::scenario::Scenario) -> Footprint {
    let plan = &scenario.plan;
    Footprint {
        agents: plan.agents(),
        samples_per_agent: (scenario.duration_ns / plan.period_ns + 1) as u64,
        edges: (0..plan.agents())
            .map(|i| plan.topology.parents(i).len())
            .sum(),
        sample_bytes: size_of::<agents::runner::Logged<agents::unicycle::UnicycleRecord>>(),
    }
}

/// A seed-001 run on processes, once launched: what its files are written from besides
/// what the agents left.
struct Ran<'a> {
    dir: std::path::PathBuf,
    scenario: &'a agents::scenario::Scenario,
    pre: &'a preflight::Preflight,
    sched: &'a schedule::Schedule,
    plant_clock: agents::runner::PlantClock,
    baseline: Option<latency_tools::WakeupBaseline>,
}

impl Ran<'_> {
    /// Writes the files from the agents' logs, then the launcher's annotations; the outcome.
    fn write(self, req: &RunRequest, launched: launcher::Launched) -> anyhow::Result<RunOutcome> {
        let (dir, scenario) = (self.dir, self.scenario);
        let agents = agent_infos(&launched, scenario, self.sched, req.quiet);
        let mut meta = meta::run_meta(scenario, self.pre, self.plant_clock.as_str());
        meta.scenario_file = req.scenario.as_ref().map(|p| p.display().to_string());
        meta.baseline = self.baseline;
        if req.start_at_unix_ms.is_some() {
            meta.clock_source = Some(channels::shared_clock::RealtimeSync::detect().describe());
        }
        let streamed = super::files::write(
            &dir,
            &meta,
            scenario,
            (&launched.logs, agents.clone()),
            req.trace,
        );
        let (mut json, failed) = streamed.summary_json(&dir)?;
        let tally = &streamed.gathered.tally;
        warn_ages(tally, scenario.plan.bound_ns());
        let summary = &mut json;
        let faults =
            annotate::faults((&dir, summary), tally, &launched.faults, &launched.restarts)?;
        annotate::trace(
            (&dir, summary),
            (&scenario.name, scenario.plan.period_ns),
            (&agents, &streamed.gathered.trace),
            faults,
            req.trace,
        )?;
        annotate::processes(summary, tally, &launched.logs.files());
        annotate::completion(
            summary,
            &annotate::Completion::collected(tally, launched.stopped_at_s, &launched.faults),
        )?;
        // Once, with everything the launcher knows; then what failed of the other files.
        annotate::write_summary(&dir, summary)?;
        if let Some(failed) = failed {
            anyhow::bail!("{failed}");
        }
        let summary = streamed.summary.ok();
        let mut failures = launched.failures;
        failures.extend(streamed.failures);
        if launched.leader_lost {
            failures.push(annotate::leader_message(tally, 0, &launched.faults));
        }
        print_faults(faults);
        let mut outcome = RunOutcome::of(dir, "unicycle", summary, json, &launched.restarts);
        outcome.interrupted = launched.interrupted;
        outcome.failures = failures;
        Ok(outcome)
    }
}

/// What the launcher needs of a seed-001 scenario: the leader is agent 0; an agent is
/// stuck after its horizon (or M) plus one period and 300 ms for host stalls; followers
/// coast for at most their parents' horizons.
fn launch_plan(s: &agents::scenario::Scenario) -> launcher::LaunchPlan {
    let plan = &s.plan;
    let period = plan.period_ns;
    launcher::LaunchPlan {
        name: s.name.clone(),
        agents: plan.agents(),
        period_ns: period,
        duration_ns: s.duration_ns,
        leader: 0,
        restart_leader: s.executor.restart_leader,
        stuck_after_ns: plan
            .horizons
            .iter()
            .map(|&h| (h.max(plan.m) as i64 + 1) * period + 300_000_000)
            .collect(),
        coast_ns: (plan.horizons.iter().max().copied().unwrap_or(0) + plan.m + 2) as i64 * period,
        horizons: plan.horizons.clone(),
    }
}

/// Per agent, what its last exit file says (its warnings printed unless `quiet`), or for
/// an agent killed or abandoned, what the launcher knows.
fn agent_infos(
    launched: &launcher::Launched,
    scenario: &agents::scenario::Scenario,
    sched: &schedule::Schedule,
    quiet: bool,
) -> Vec<agents::run_records::AgentInfo> {
    let n = scenario.plan.agents();
    let mut agents = Vec::with_capacity(n);
    for (i, a) in launched.logs.agents.iter().enumerate() {
        match &a.file {
            Some(f) => {
                if !quiet {
                    for w in &f.warnings {
                        errln!("warning: {w}");
                    }
                }
                agents.push(f.info.clone());
            }
            // Killed, or abandoned: what the launcher knows.
            None => agents.push(agents::run_records::AgentInfo {
                id: i as u32,
                depth: scenario.plan.topology.depth(i) as u32,
                horizon: scenario.plan.horizons[i] as u32,
                offset_ns: sched.slots[i].offset_ns,
                core: Some(sched.slots[i].core as u32),
                pid: launched.pids.get(i).copied(),
                priority: None,
            }),
        }
    }
    agents
}

/// Warns about packet ages that break the delay model: negative (the sender's stamp is
/// after the receiver's instant: clocks of different hosts disagree) or above M T.
fn warn_ages(tally: &annotate::Tally, bound_ns: i64) {
    let ms = |ns: Option<i64>| ns.unwrap_or(0) as f64 / 1e6;
    if tally.ages_negative > 0 {
        errln!(
            "warning: {} packet age(s) below zero (min {:.3} ms): the hosts' clocks disagree; check their synchronisation (chrony or PTP)",
            tally.ages_negative,
            ms(tally.age_min_ns)
        );
    }
    if tally.ages_over_bound > 0 {
        errln!(
            "warning: {} packet age(s) above the bound M T = {:.1} ms (max {:.3} ms): followers coasted on old predictions",
            tally.ages_over_bound,
            bound_ns as f64 / 1e6,
            ms(tally.age_max_ns)
        );
    }
}

#[cfg(test)]
mod tests {
    use super::{KillSpec, check_kills};

    #[test]
    fn kills_are_checked_against_the_agents_and_the_duration() {
        let scenario = agents::scenario::default_scenario();
        let kill = |agent, at_s| [KillSpec { agent, at_s }];
        let ok = check_kills(&kill(0, 0.0), &scenario, None).unwrap();
        assert_eq!((ok[0].agent, ok[0].at_ns), (0, 0));
        assert_eq!(
            check_kills(&kill(2, 1.25), &scenario, None).unwrap()[0].at_ns,
            1_250_000_000
        );
        let end_s = agents::plan::Plan::seconds(scenario.duration_ns);
        for (agent, at_s) in [(3, 1.0), (1, end_s), (1, -0.001)] {
            let e = check_kills(&kill(agent, at_s), &scenario, None).unwrap_err();
            assert!(e.0.starts_with(&format!("--kill {agent}@{at_s}:")), "{e}");
        }
    }
}
