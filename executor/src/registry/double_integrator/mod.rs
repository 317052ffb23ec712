//! Seed 000, the double integrators of the Laplacian consensus paper, as sampled agents:
//! the flat seed-000 file (`graph`, `leader` counted from 1, `dt_s`, `[sampled]`), the
//! executor's defaults where the file has no `[executor]` table, and the consensus
//! summary and report of `phalanx simulate` for runs on processes too.

use std::path::{Path, PathBuf};

use agents::agent::Model;
use agents::laplacian::sampled::{DoubleIntegrator, DoubleIntegratorRecord};
use agents::runner::{Logged, OverrunPolicy, PlantClock};
use agents::scenario::{ExecutorSpec, FaultPolicy, HostsSpec, OffsetPolicy, Overrides};
use latency_tools::LateClasses;

use super::{Executable, ModelFiles, OwnFiles, ProcessScenario, RunSettings, measured_budgets};

use crate::exit::BadInput;
use crate::request::RunRequest;
use crate::request::SimulateArgs;
use crate::scenario_file::ScenarioText;

mod bench;
mod report;
pub(crate) mod simulate;

impl Executable for DoubleIntegrator {
    /// The whole file, as seed 000's parser reads it (T and M are its own).
    fn from_scenario(st: &ScenarioText, _period_ns: i64, _m: usize) -> anyhow::Result<Self> {
        Ok(Self::process(st, &Overrides::default())?.model)
    }

    /// The file's `[sampled]` timing and link on every edge; the executor's defaults
    /// (deadline T, overrun `skip`) and the seed-001 late classes (`min(T/5, 5 ms)`,
    /// `min(T, 50 ms)`); cycles are fine, so depth and horizon are 0.
    fn process(st: &ScenarioText, overrides: &Overrides) -> anyhow::Result<ProcessScenario<Self>> {
        let bad = |e: agents::laplacian::scenario::ScenarioError| {
            anyhow::Error::new(BadInput(e.to_string()))
        };
        let s = seed_000(st, overrides)?;
        let model = DoubleIntegrator::new(
            agents::laplacian::sampled::DoubleIntegratorConfig::from_scenario(&s).map_err(bad)?,
        );
        let sampled = &s.sampled;
        let period = sampled.period_ns;
        let n = model.agents();
        let links = (0..n)
            .flat_map(|to| model.neighbours(to).iter().map(move |&from| (from, to)))
            .map(|(from, to)| (from, to, sampled.link))
            .collect();
        Ok(ProcessScenario {
            duration_ns: (s.duration_s * 1e9).round() as i64,
            links,
            network_seed: sampled.network_seed,
            bound_ns: sampled.m as i64 * period,
            in_flight: sampled.m + 4,
            publish_ns: agents::network::publish_allowances_ns(
                sampled.budgets_ns.as_deref(),
                n,
                period,
            ),
            late: LateClasses {
                late_ns: (period / 5).min(5_000_000) as u64,
                too_late_ns: period.min(50_000_000) as u64,
            },
            deadline_ns: period,
            overrun: OverrunPolicy::Skip,
            depth: vec![0; n],
            horizon: vec![0; n],
            model,
        })
    }

    /// The consensus table, as `--continuous` prints it too.
    fn summary_table(summary: &serde_json::Value) -> Option<String> {
        let s = serde_json::from_value(summary.clone()).ok()?;
        Some(simulate::table(&s))
    }

    /// `--continuous`: the RK4 reference of the whole network, this model's own (the
    /// sampled agents go through the one path, as every model).
    fn continuous(st: &ScenarioText, args: &SimulateArgs) -> Option<anyhow::Result<()>> {
        Some(simulate::continuous(st, args))
    }

    /// Seed 000 has no `[executor]` table: the executor's defaults (priority 80, every
    /// core, restart at most 3 times after 200 ms, the leader not restarted, the wall
    /// plant clock) and budgets measured as any model's ([`measured_budgets`]). The offsets
    /// are those `phalanx simulate` uses (`[offsets]`, `spread` by default), so that the
    /// ideal plant clock reproduces the simulation.
    fn run_settings(st: &ScenarioText, req: &RunRequest) -> anyhow::Result<RunSettings> {
        let mut s = seed_000(st, &req.overrides.overrides())?;
        let process = Self::process(st, &req.overrides.overrides())?;
        let n = process.model.agents();
        if let Some(p) = req.policy {
            let refuse = |why: &str| {
                Err(anyhow::Error::new(BadInput(format!(
                    "{}: --policy {}: {why}",
                    st.name,
                    p.as_str()
                ))))
            };
            match p {
                OffsetPolicy::Pipeline => {
                    return refuse(
                        "pipeline offsets need an order of the agents (parents before children), and this model's graphs have cycles; use random, spread or explicit",
                    );
                }
                OffsetPolicy::Explicit if s.sampled.offsets.explicit_ns.is_none() => {
                    return refuse("explicit offsets need `offsets.ms` in the scenario");
                }
                _ => s.sampled.offsets.policy = p,
            }
        }
        let period = s.sampled.period_ns;
        Ok(RunSettings {
            name: s.name.clone(),
            leader: s.leader - 1,
            executor: ExecutorSpec {
                priority: 80,
                cores: Vec::new(),
                deadline_ns: period,
                overrun: OverrunPolicy::Skip,
                budgets_ns: Some(s.sampled.budgets_ns.clone().unwrap_or_else(|| {
                    measured_budgets(&process.model, process.network(), process.duration_ns)
                })),
                plant_clock: PlantClock::Wall,
                on_fault: FaultPolicy::Restart,
                max_restarts: 3,
                restart_backoff_ns: 200_000_000,
                restart_leader: false,
            },
            policy: s.sampled.offsets.policy.as_str(),
            offsets_ns: s.sampled.offsets_ns(n),
            hosts: HostsSpec::default(),
        })
    }

    /// The consensus report drawn again from `summary.json` and `trajectories.csv`, with
    /// the timing table of a run on processes.
    fn report(dir: &Path) -> Option<anyhow::Result<PathBuf>> {
        Some(report::redraw(dir))
    }

    fn scale_scenario(n: usize, rate_hz: f64, duration_s: f64) -> anyhow::Result<String> {
        Ok(bench::ring_scenario(n, rate_hz, duration_s))
    }

    /// What `phalanx simulate --continuous` writes of the same scenario, streamed:
    /// `trajectories.csv` (agents from 1), and the consensus, tracking and observer
    /// errors of `summary.json` and the report's plots, from the last sample and the
    /// samples the plots draw.
    fn own_files(
        dir: &Path,
        st: &ScenarioText,
        overrides: &Overrides,
        decimate: u64,
    ) -> anyhow::Result<Option<Box<dyn OwnFiles<DoubleIntegratorRecord>>>> {
        let s = seed_000(st, overrides)?;
        let stream = latency_tools::consensus::TrajectoryStream::create(dir, s.consensus)?;
        let sink = agents::laplacian::sampled_run::TrajectorySink::new(&s, decimate);
        Ok(Some(Box::new(ConsensusFiles {
            scenario: s,
            sink,
            stream,
        })))
    }
}

/// Seed 000's own files, streamed ([`Executable::own_files`]).
struct ConsensusFiles {
    scenario: agents::laplacian::scenario::Scenario,
    sink: agents::laplacian::sampled_run::TrajectorySink,
    stream: latency_tools::consensus::TrajectoryStream,
}

impl OwnFiles<DoubleIntegratorRecord> for ConsensusFiles {
    fn sample(&mut self, s: &Logged<DoubleIntegratorRecord>) {
        use agents::runner::Sink as _;
        self.sink.sample(s);
        for closed in self.sink.drain_closed() {
            self.stream.push(closed);
        }
    }

    fn finish(self: Box<Self>) -> anyhow::Result<ModelFiles> {
        let ConsensusFiles {
            scenario: s,
            sink,
            mut stream,
        } = *self;
        let (rest, peak_input) = sink.finish();
        for closed in rest.samples {
            stream.push(closed);
        }
        let trajectory = stream.finish()?;
        anyhow::ensure!(
            !trajectory.samples.is_empty(),
            "no agent recorded a sample: nothing to summarise"
        );
        let mut summary = agents::laplacian::summary::ConsensusSummary::new(&s, &trajectory);
        summary.integration = "sampled".into();
        summary.dt_s = s.sampled.period_ns as f64 * 1e-9;
        summary.peak_input = peak_input;
        let report = latency_tools::consensus::report_page(&summary, &s.description, &trajectory)?;
        Ok(ModelFiles {
            summary: serde_json::to_value(&summary)?,
            report,
            files: vec![
                latency_tools::files::SUMMARY_JSON,
                latency_tools::files::TRAJECTORIES_CSV,
                latency_tools::files::REPORT_HTML,
            ],
        })
    }
}

/// A seed-000 scenario with the overrides that apply to it (`--duration`, `--seed` of
/// the network and of random offsets); the seed-001 ones are refused with exit 2.
pub(crate) fn seed_000(
    st: &ScenarioText,
    o: &Overrides,
) -> anyhow::Result<agents::laplacian::scenario::Scenario> {
    let bad = |m: String| anyhow::Error::new(BadInput(m));
    let mut s = agents::laplacian::scenario::Scenario::from_toml(&st.name, &st.text)
        .map_err(|e| bad(e.to_string()))?;
    if o.mode.is_some() || o.horizon_rule.is_some() {
        return Err(bad(format!(
            "{}: --mode and --horizon are unicycle settings (delay compensation, horizons); model \"{}\" has neither: leave them out",
            st.name,
            DoubleIntegrator::NAME
        )));
    }
    if let Some(d) = o.duration_s {
        agents::scenario::check_duration_flag(d).map_err(|e| bad(format!("{}: {e}", st.name)))?;
        s = s.with_duration(d).map_err(|e| bad(e.to_string()))?;
    }
    if let Some(seed) = o.seed {
        s.sampled.network_seed = seed;
        s.sampled.offsets.seed = seed;
    }
    Ok(s)
}
