//! `phalanx simulate` of seed 001: the pre-flight checks, the schedule's offsets, the
//! unicycle formation in virtual time with its records streaming into seed 001's files,
//! and the per-agent table.

use agents::instrument::{CpuClock, MonotonicClock};
use agents::preflight;
use agents::unicycle::sim::{self, SimConfig, SimReport};
use anyhow::Context;
use latency_tools::stream::{StreamSetup, write_run_streamed};

use crate::cmd::simulate::Args;
use crate::exit::BadInput;
use crate::scenario_file;

/// Seed 001: the unicycle formation, with its pre-flight checks and schedule.
pub(crate) fn unicycle(st: &scenario_file::ScenarioText, args: &Args) -> anyhow::Result<()> {
    if args.continuous {
        return Err(anyhow::Error::new(BadInput(format!(
            "--continuous: {} is not a double-integrator scenario; only those have a continuous reference",
            st.name
        ))));
    }
    let scenario = super::parse(st, &args.overrides.overrides())?;
    let pre = preflight::check(&scenario.plan);
    if !pre.ok() && !args.force {
        return Err(anyhow::Error::new(BadInput(format!(
            "{}: pre-flight checks failed:\n  - {}\n(--force runs anyway)",
            st.name,
            pre.problems.join("\n  - ")
        ))));
    }
    let budgets = super::schedule::budgets(&scenario);
    let cores: Vec<usize> = (0..scenario.plan.agents()).collect();
    let sched = super::schedule::plan(&scenario, &cores, &budgets)
        .map_err(|e| anyhow::Error::new(BadInput(e.to_string())))?;
    let cfg = scenario.sim_config(sched.offsets_ns());
    let dir = scenario_file::sim_out_dir(args.out.clone(), &scenario.name);
    // A simulation writes the same files as a run: never into a live run's directory.
    let _claim = args.claim(&dir)?;
    let meta = super::meta::run_meta(&scenario, &pre, "virtual");
    let options = latency_tools::WriteOptions {
        decimate: args.decimate,
        ..Default::default()
    };
    // The control code's phases are timed with the monotonic clock, as in the agent
    // processes (a thread-CPU read is a system call, three per sample were a quarter of
    // the simulation's time).
    let (summary, _) = write_streamed(&dir, &meta, &cfg, &options, &MonotonicClock);
    let summary = summary.with_context(|| format!("writing the outputs into {}", dir.display()))?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_table(&summary);
        outln!(
            "files in {}/ (report: {}/report.html)",
            dir.display(),
            dir.display()
        );
    }
    Ok(())
}

/// Simulates seed 001's `cfg` with its records streaming into the files of `dir` (memory
/// does not grow with the run's length); the files are those
/// [`latency_tools::write_run_with`] writes from the records held whole.
fn write_streamed(
    dir: &std::path::Path,
    meta: &latency_tools::RunMeta,
    cfg: &SimConfig,
    options: &latency_tools::WriteOptions,
    clock: &impl CpuClock,
) -> (
    Result<latency_tools::RunSummary, latency_tools::ReportError>,
    SimReport,
) {
    let shape = sim::shape(cfg);
    let setup = StreamSetup {
        agents: shape.agents,
        neighbours: shape.neighbours,
        last_k: shape.last_k,
        lag_ns: shape.lag_ns,
    };
    write_run_streamed(dir, meta, setup, options, |stream| {
        sim::simulate_into(cfg, clock, stream)
    })
}

fn mm(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{:.4}", v * 1e3))
}

/// The per-agent table: depth, horizon, errors, evaluations per sample.
pub fn print_table(s: &latency_tools::RunSummary) {
    outln!(
        "{} | mode {} | horizon rule {} | T = {} ms | M = {} | steady after {:.2} s",
        s.scenario,
        s.mode,
        s.horizon_rule,
        s.period_s * 1e3,
        s.m,
        s.steady_after_s
    );
    outln!(
        "{:>5} {:>5} {:>7} {:>14} {:>14} {:>14} {:>9} {:>11} {:>10}",
        "agent",
        "depth",
        "horizon",
        "steady max mm",
        "steady rms mm",
        "pred. err mm",
        "h. misses",
        "laws/sample",
        "zoh/sample"
    );
    for a in &s.agents {
        outln!(
            "{:>5} {:>5} {:>7} {:>14} {:>14} {:>14} {:>9} {:>11.2} {:>10.2}",
            a.id,
            a.depth,
            a.horizon,
            mm(a.steady_error_max_m),
            mm(a.steady_error_rms_m),
            mm(a.prediction_error_max_m),
            a.horizon_misses,
            a.law_evals_per_sample_mean,
            a.zoh_steps_per_sample_mean
        );
    }
    let c = &s.condition_26;
    outln!(
        "condition (26): a priori {:.4}{}, measured max {}",
        c.a_priori,
        if c.a_priori_ok {
            " < 1"
        } else {
            " >= 1 (fails)"
        },
        c.measured_max.map_or("-".into(), |v| format!("{v:.4}"))
    );
    outln!(
        "heading limit: peak speed {:.2} m/s, V* = {:.2} m/s",
        s.heading_limit.v_peak_mps,
        s.heading_limit.v_star_mps
    );
}

#[cfg(test)]
mod tests {
    use std::cell::Cell;
    use std::path::{Path, PathBuf};

    use agents::scenario::Overrides;

    use super::*;

    /// A thread CPU clock that advances by an uneven but reproducible step at each read,
    /// so that two runs record the same CPU times and the histograms hold real spreads.
    struct Ticks(Cell<u64>);

    impl CpuClock for Ticks {
        fn now_ns(&self) -> u64 {
            let t = self.0.get();
            self.0.set(t + 300 + (t.wrapping_mul(7919) >> 3) % 4000);
            t
        }
    }

    fn tmp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "phalanx-simulate-stream-{name}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// Every file under `dir`, by path relative to it, with its bytes.
    fn files(dir: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
        let mut out = std::collections::BTreeMap::new();
        let mut todo = vec![dir.to_path_buf()];
        while let Some(d) = todo.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    todo.push(p);
                } else {
                    let rel = p.strip_prefix(dir).unwrap().to_path_buf();
                    out.insert(rel, std::fs::read(&p).unwrap());
                }
            }
        }
        out
    }

    #[test]
    fn streamed_outputs_equal_the_outputs_of_the_records_held_whole() {
        let file = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenarios/triangle-chain-worldwide.toml"
        );
        for (path, decimate) in [
            (None, 1),
            (Some(Path::new(file)), 1),
            (Some(Path::new(file)), 7),
        ] {
            let st = scenario_file::read(path).unwrap();
            let overrides = Overrides {
                duration_s: Some(23.0),
                ..Overrides::default()
            };
            let scenario = super::super::parse(&st, &overrides).unwrap();
            let pre = preflight::check(&scenario.plan);
            let budgets = super::super::schedule::budgets(&scenario);
            let cores: Vec<usize> = (0..scenario.plan.agents()).collect();
            let sched = super::super::schedule::plan(&scenario, &cores, &budgets).unwrap();
            let cfg = scenario.sim_config(sched.offsets_ns());
            let meta = super::super::meta::run_meta(&scenario, &pre, "virtual");
            let options = latency_tools::WriteOptions {
                decimate,
                ..Default::default()
            };
            let (held, streamed) = (tmp_dir("held"), tmp_dir("streamed"));
            let out = sim::simulate(&cfg, &Ticks(Cell::new(0)));
            let a = latency_tools::write_run_with(&held, &meta, &out.records, &options).unwrap();
            let (b, report) =
                write_streamed(&streamed, &meta, &cfg, &options, &Ticks(Cell::new(0)));
            let b = b.unwrap();
            assert_eq!(report.final_states, out.final_states);
            assert_eq!(
                serde_json::to_value(&a).unwrap(),
                serde_json::to_value(&b).unwrap()
            );
            let (fa, fb) = (files(&held), files(&streamed));
            assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
            for (name, bytes) in &fa {
                assert!(
                    bytes == &fb[name],
                    "{name:?} differs ({path:?}, decimate {decimate})"
                );
            }
            // Real spreads, events and packets were compared, not empty files.
            assert!(a.agents.iter().all(|x| x.metrics["cpu_law"].count > 100));
            if path.is_some() {
                assert!(fa[Path::new("packets.csv")].len() > 10_000);
            }
            let rows = String::from_utf8_lossy(&fa[Path::new("trajectories.csv")])
                .lines()
                .count();
            assert!(rows > 1, "no trajectory rows");
            let _ = std::fs::remove_dir_all(&held);
            let _ = std::fs::remove_dir_all(&streamed);
        }
    }
}
