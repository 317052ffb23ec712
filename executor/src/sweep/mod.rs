//! `phalanx sweep`: a scenario over a grid of its keys times seeds, each point and seed
//! the simulation `phalanx simulate` runs (the model's own parser, validation, pre-flight
//! and files), in parallel, each finished run appended to `runs.jsonl` at once, so that a
//! stopped sweep keeps what it finished and `--resume` runs only the rest.

pub mod grid;

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::Context as _;
use latency_tools::sweep::{Run, Status};

use crate::cmd::models::ModelEntry;
use crate::exit::BadInput;
use crate::request::{OverrideArgs, SimulateArgs};
use crate::scenario_file::ScenarioText;
use grid::Vary;

/// The stream of finished runs, one JSON object a line.
pub const RUNS_FILE: &str = "runs.jsonl";
/// The grid and seeds of the sweep in a folder, which `--resume` must match.
pub const GRID_FILE: &str = "grid.json";
/// Where each run's simulation writes its files (each removed once its outcomes are
/// read, unless `--keep-runs`).
pub const RUNS_DIR: &str = "runs";

/// A sweep as planned: the base scenario, its model, the grid, the seeds.
pub struct Plan {
    pub st: ScenarioText,
    pub entry: ModelEntry,
    pub doc: toml::Table,
    pub varies: Vec<Vary>,
    pub points: Vec<Vec<toml::Value>>,
    pub master_seed: u64,
    pub seeds: Vec<u64>,
    pub dir: PathBuf,
    pub keep_runs: bool,
    /// Per point, its pre-flight outcome (the problems, or why the model refused it),
    /// checked with the first of its seeds to run: the checks do not depend on the seed.
    pub preflights: Mutex<BTreeMap<usize, Result<Vec<String>, String>>>,
}

/// One run to do: a point of the grid and the index of a seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Job {
    pub point: usize,
    pub seed: usize,
}

impl Plan {
    /// The grid and seeds as `grid.json` holds them.
    pub fn grid_json(&self) -> serde_json::Value {
        serde_json::json!({
            "scenario": self.st.name,
            "keys": self.varies.iter().map(|v| &v.key).collect::<Vec<_>>(),
            "values": self.varies.iter().map(|v| v.values.iter().map(grid::shown).collect::<Vec<_>>()).collect::<Vec<_>>(),
            "master_seed": self.master_seed,
            "seeds": self.seeds,
        })
    }

    /// The scenario of a run: the base document with the point's values and the seed as
    /// its top-level `seed`, or, for a file without one (seed 000's), as the `--seed`
    /// override of `phalanx simulate`.
    fn scenario(&self, job: Job) -> Result<(ScenarioText, OverrideArgs), String> {
        let mut doc = self.doc.clone();
        let values = &self.points[job.point];
        for (v, x) in self.varies.iter().zip(values) {
            grid::set(&mut doc, &v.key, x.clone())?;
        }
        let seed = self.seeds[job.seed];
        let mut overrides = OverrideArgs::default();
        if doc.contains_key("seed") {
            doc.insert("seed".into(), toml::Value::Integer(seed as i64));
        } else {
            overrides.seed = Some(seed);
        }
        let text = toml::to_string(&doc).map_err(|e| e.to_string())?;
        let at: Vec<String> = (self.varies.iter().zip(values))
            .map(|(v, x)| format!("{}={}", v.key, grid::shown(x)))
            .collect();
        let st = ScenarioText {
            name: format!("{} [{}, seed={seed}]", self.st.name, at.join(", ")),
            text,
        };
        Ok((st, overrides))
    }

    /// The run of `job`: invalid (the model's parser or validation refused it), forced (a
    /// pre-flight check failed; run as with `--force`), failed, or ok; its outcomes from
    /// the simulation's `summary.json` and the model's claims.
    pub fn run(&self, job: Job) -> Run {
        let mut run = Run {
            point: job.point,
            values: self.points[job.point].iter().map(grid::shown).collect(),
            seed: self.seeds[job.seed],
            status: Status::Ok,
            reason: None,
            outcomes: Default::default(),
            claims: Default::default(),
        };
        let refused = |mut run: Run, status, e: String| {
            run.status = status;
            run.reason = Some(e.replace('\n', " "));
            run
        };
        let (st, overrides) = match self.scenario(job) {
            Ok(s) => s,
            Err(e) => return refused(run, Status::Invalid, e),
        };
        let checked = self.preflights.lock().map(|c| c.get(&job.point).cloned());
        let preflight = match checked.ok().flatten() {
            Some(p) => p,
            None => {
                let p =
                    (self.entry.preflight(&st, &overrides.overrides())).map_err(|e| e.to_string());
                if let Ok(mut c) = self.preflights.lock() {
                    c.insert(job.point, p.clone());
                }
                p
            }
        };
        match preflight {
            Err(e) => return refused(run, Status::Invalid, e),
            Ok(problems) if !problems.is_empty() => {
                run.status = Status::Forced;
                run.reason = Some(problems.join("; "));
            }
            Ok(_) => {}
        }
        let dir = self
            .runs_dir()
            .join(format!("p{:05}-s{:03}", job.point, job.seed));
        match self.simulate((&st, overrides), &dir, &mut run) {
            Ok(()) => run,
            Err(e) if e.chain().any(|c| c.is::<BadInput>()) => {
                refused(run, Status::Invalid, format!("{e:#}"))
            }
            Err(e) => refused(run, Status::Failed, format!("{e:#}")),
        }
    }

    /// Where the runs' simulations write: beside the sweep with `--keep-runs`; otherwise in
    /// memory (`/dev/shm`, a tmpfs, where syncing a file costs nothing), since each run's
    /// files are read once and removed.
    fn runs_dir(&self) -> std::path::PathBuf {
        let shm = std::path::Path::new("/dev/shm");
        if self.keep_runs || !shm.is_dir() {
            return self.dir.join(RUNS_DIR);
        }
        shm.join(format!("phalanx-sweep-{}", std::process::id()))
    }

    /// The simulation of one run into `dir`, its outcomes into `run`; `dir` removed after
    /// unless `--keep-runs`.
    fn simulate(
        &self,
        (st, overrides): (&ScenarioText, OverrideArgs),
        dir: &Path,
        run: &mut Run,
    ) -> anyhow::Result<()> {
        let args = SimulateArgs {
            overrides,
            out: Some(dir.to_path_buf()),
            overwrite: true,
            force: true,
            quiet: true,
            // A run's summary, all the sweep reads, uses every sample whatever is written to
            // `trajectories.csv`; a run that is not kept writes only its summary and
            // `metrics.csv`.
            decimate: if self.keep_runs { 1 } else { UNKEPT_DECIMATE },
            outcomes_only: !self.keep_runs,
            ..SimulateArgs::default()
        };
        let done = self.entry.simulate(st, &args).and_then(|()| {
            let path = dir.join("summary.json");
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("reading {}", path.display()))?;
            let summary: serde_json::Value = serde_json::from_str(&text)?;
            (run.outcomes, run.claims) = latency_tools::sweep::outcomes(&summary);
            let claims = self.entry.claims(st, &summary)?;
            run.outcomes.extend(claims.bounds);
            run.claims.extend(claims.held);
            Ok(())
        });
        if !self.keep_runs {
            let _ = std::fs::remove_dir_all(dir);
        }
        done
    }
}

/// `--decimate` of a run that is not kept: only sample 0 of each agent becomes a row of
/// `trajectories.csv`, and that is dropped (such a run streams no file); every row was
/// about 5 % of a run's CPU.
const UNKEPT_DECIMATE: u64 = 1_000_000;

/// The runs already in `runs.jsonl` of `dir` (none when there is no file); a line cut
/// short by a kill is skipped.
pub fn finished(dir: &Path) -> anyhow::Result<Vec<Run>> {
    let path = dir.join(RUNS_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    Ok(text
        .lines()
        .filter_map(|l| serde_json::from_str::<Run>(l).ok())
        .collect())
}

/// The jobs of `plan` that `done` lacks (a run matches by its point's values and seed).
pub fn missing(plan: &Plan, done: &[Run]) -> Vec<Job> {
    let have: BTreeSet<(Vec<String>, u64)> =
        done.iter().map(|r| (r.values.clone(), r.seed)).collect();
    (0..plan.points.len())
        .flat_map(|point| (0..plan.seeds.len()).map(move |seed| Job { point, seed }))
        .filter(|j| {
            let values = plan.points[j.point].iter().map(grid::shown).collect();
            !have.contains(&(values, plan.seeds[j.seed]))
        })
        .collect()
}

/// Runs `jobs` on `threads` threads, each finished run appended to `runs.jsonl` (and
/// flushed) as it finishes and counted on `bar`; a stop signal ends the sweep after the
/// runs under way. Returns how many ran.
pub fn run_jobs(
    plan: &Plan,
    jobs: &[Job],
    threads: usize,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<usize> {
    let path = plan.dir.join(RUNS_FILE);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    let out = Mutex::new(file);
    let (next, ran) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let failure = Mutex::new(None::<anyhow::Error>);
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| {
                while !crate::signals::stop_requested() {
                    let Some(&job) = jobs.get(next.fetch_add(1, Ordering::Relaxed)) else {
                        break;
                    };
                    let run = plan.run(job);
                    let line = serde_json::to_string(&run).expect("a run serialises");
                    let mut f = out.lock().unwrap_or_else(|p| p.into_inner());
                    if let Err(e) = writeln!(f, "{line}").and_then(|()| f.flush()) {
                        let e = anyhow::Error::new(e)
                            .context(format!("appending to {}", path.display()));
                        failure
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .get_or_insert(e);
                        break;
                    }
                    ran.fetch_add(1, Ordering::Relaxed);
                    bar.inc(1);
                }
            });
        }
    });
    if !plan.keep_runs {
        let _ = std::fs::remove_dir(plan.runs_dir());
    }
    match failure.into_inner().unwrap_or_else(|p| p.into_inner()) {
        Some(e) => Err(e),
        None => Ok(ran.into_inner()),
    }
}

/// A `--vary` refused as a whole sweep's bad input.
pub fn bad(msg: String) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg))
}
