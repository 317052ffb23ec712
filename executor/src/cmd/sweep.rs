//! `phalanx sweep`: a scenario over a grid of its keys times seeds, in virtual time, on
//! every core; `sweep.csv`, `sweep.json` and `sweep.html`.

use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::time::Instant;

use latency_tools::files::write_atomic;
use latency_tools::sweep::{Status, Sweep};

use crate::cmd::models;
use crate::scenario_file;
use crate::sweep::{self, GRID_FILE, Plan, bad, grid};

/// The outcomes the page charts when no --metric is given, those the summary has.
const DEFAULT_METRICS: [&str; 5] = [
    "agents_max.steady_error_max_m",
    "leader.steady_error_max_m",
    "condition_26.measured_max",
    "totals.drops",
    "agents_max.cpu_per_sample.total.mean_us",
];

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scenario file (TOML); the embedded default if omitted.
    pub scenario: Option<PathBuf>,
    /// A key of the scenario as a dotted path and its values: a list (network.loss=0,0.05,0.1;
    /// strings and arrays in TOML syntax, gains.k=[0.8,0.7],[0.5,0.5]) or an inclusive range
    /// LO..HI:STEP (network.loss=0..0.3:0.05). Several make the grid.
    #[arg(long = "vary", value_name = "KEY=VALUES", required = true)]
    pub vary: Vec<String>,
    /// Seeds per point, derived from the master seed: each set as the scenario's top-level
    /// `seed` (for a file without one, as `simulate --seed` sets it).
    #[arg(long, value_name = "N", default_value_t = 1,
          value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub seeds: u64,
    /// The master seed the seeds derive from [default: the scenario's `seed`, else 1].
    #[arg(long, value_name = "MASTER")]
    pub seed: Option<u64>,
    /// Simulations at once [default: the cores available].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1024))]
    pub jobs: Option<u64>,
    /// Output folder [default: out/<scenario name>-sweep].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Finish the sweep in --out: run only the points and seeds its runs.jsonl lacks (the
    /// way into an occupied folder).
    #[arg(long)]
    pub resume: bool,
    /// Keep every run's full file set in <out>/runs/ (by default each is removed once its
    /// outcomes are read).
    #[arg(long)]
    pub keep_runs: bool,
    /// An outcome to chart and tabulate in sweep.html (a column of sweep.csv); repeatable
    /// [default: the largest steady error over the agents, the leader's, condition (26)
    /// measured, drops, CPU per sample, those the summary has].
    #[arg(long = "metric", value_name = "NAME")]
    pub metrics: Vec<String>,
}

/// The scenario, its model, the grid and the seeds, the folder; exit 2 on bad input.
fn plan(args: &Args) -> anyhow::Result<Plan> {
    let st = scenario_file::read(args.scenario.as_deref())?;
    let entry = models::for_scenario(&st)?;
    // The base scenario's own errors, in the model's words.
    entry.preflight(&st, &Default::default())?;
    let doc: toml::Table =
        toml::from_str(&st.text).map_err(|e| bad(format!("{}: not TOML: {e}", st.name)))?;
    let varies = (args.vary.iter())
        .map(|v| v.parse::<grid::Vary>().map_err(anyhow::Error::new))
        .collect::<anyhow::Result<Vec<_>>>()?;
    for (i, v) in varies.iter().enumerate() {
        if varies[..i].iter().any(|w| w.key == v.key) {
            return Err(bad(format!(
                "--vary {}: the key is varied twice; give its values in one --vary",
                v.key
            )));
        }
        if v.key == "seed" {
            return Err(bad(
                "--vary seed: the seeds are the sweep's own; give --seeds N (and --seed MASTER)"
                    .into(),
            ));
        }
        if !grid::has(&doc, &v.key) {
            errln!(
                "warning: --vary {}: {} has no such key; it is added, and the model's parser says whether it knows it",
                v.key,
                st.name
            );
        }
    }
    let master_seed = (args.seed)
        .or_else(|| {
            doc.get("seed")
                .and_then(toml::Value::as_integer)
                .map(|s| s as u64)
        })
        .unwrap_or(1);
    let name = (doc.get("name").and_then(toml::Value::as_str))
        .map(str::to_owned)
        .unwrap_or_else(|| crate::request::stem(&st.name));
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(format!("{name}-sweep")));
    Ok(Plan {
        points: grid::points(&varies),
        seeds: grid::seeds(master_seed, args.seeds as usize),
        st,
        entry,
        doc,
        varies,
        master_seed,
        dir,
        keep_runs: args.keep_runs,
        preflights: Default::default(),
    })
}

/// The lock a sweep holds on its folder while it runs.
const LOCK_FILE: &str = ".phalanx-sweep";

/// Holds an exclusive `flock` on the folder's [`LOCK_FILE`] (dropped with the file, or by
/// the kernel when the process dies): a second sweep into a folder that one is running in
/// is refused (exit 2).
fn lock(dir: &std::path::Path) -> anyhow::Result<std::fs::File> {
    use std::os::fd::AsRawFd as _;
    let path = dir.join(LOCK_FILE);
    let file = std::fs::File::create(&path).map_err(|e| {
        bad(format!(
            "cannot write {}: {e}; give another --out",
            path.display()
        ))
    })?;
    // SAFETY: flock on a descriptor this function owns.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        return Err(bad(format!(
            "a sweep is running in {} now: wait for it to end, or give another --out",
            dir.display()
        )));
    }
    Ok(file)
}

/// The folder of the sweep: made, or with --resume an earlier sweep of the same grid;
/// an occupied folder without --resume is refused (exit 2).
fn claim_folder(plan: &Plan, resume: bool) -> anyhow::Result<()> {
    let dir = &plan.dir;
    let occupied = std::fs::read_dir(dir).is_ok_and(|mut d| d.next().is_some());
    let grid_path = dir.join(GRID_FILE);
    let grid = serde_json::to_string_pretty(&plan.grid_json())?;
    if occupied && !resume {
        return Err(bad(format!(
            "{} is not empty (an earlier sweep?): give --resume to finish the sweep there, or another --out",
            dir.display()
        )));
    }
    if occupied {
        let earlier = std::fs::read_to_string(&grid_path).unwrap_or_default();
        if earlier.trim() != grid.trim() {
            return Err(bad(format!(
                "--resume: {} holds no sweep of this grid and these seeds ({} differs or is missing): give the same scenario, --vary, --seeds and --seed, or another --out",
                dir.display(),
                grid_path.display()
            )));
        }
        return Ok(());
    }
    std::fs::create_dir_all(dir)
        .map_err(|e| bad(format!("cannot make --out {}: {e}", dir.display())))?;
    write_atomic(&grid_path, format!("{grid}\n").as_bytes())?;
    Ok(())
}

/// The bar of a sweep's runs: drawn on a terminal only.
fn progress(total: usize) -> indicatif::ProgressBar {
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total as u64);
    let style = indicatif::ProgressStyle::with_template(
        "{bar:40} {pos}/{len} runs (point x seed), {per_sec}, {elapsed} gone, {eta} left",
    )
    .expect("a valid template");
    bar.set_style(style);
    bar
}

/// Asks glibc's allocator to keep the memory a run frees for the next run (up to 512 MB
/// free at the heap's top, blocks up to 32 MB from the heap), instead of returning it to the
/// system and faulting it in again: every run allocates the same 5 MB of recorders'
/// histograms. With `--jobs 1` the worldwide sweep spent 4.6 s of its 10.9 s in the kernel,
/// and 1.0 s of 6.1 s so (2026-12-25).
fn keep_freed_memory() {
    #[cfg(target_env = "gnu")]
    // SAFETY: mallopt only sets the allocator's thresholds; no memory is touched.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
    }
}

/// `phalanx sweep`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let plan = plan(&args)?;
    keep_freed_memory();
    claim_folder(&plan, args.resume)?;
    let _lock = lock(&plan.dir)?;
    crate::signals::stop_flag();
    let todo = sweep::missing(&plan, &sweep::finished(&plan.dir)?);
    let total = plan.points.len() * plan.seeds.len();
    let threads = args.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |j| j as usize,
    );
    let started = Instant::now();
    let bar = progress(todo.len());
    let ran = sweep::run_jobs(&plan, &todo, threads, &bar)?;
    bar.finish_and_clear();
    // Each run's folder is gone once read, unless --keep-runs (now or in an earlier
    // part of the sweep): the folder is removed only when empty.
    let _ = std::fs::remove_dir(plan.dir.join(sweep::RUNS_DIR));
    let elapsed = started.elapsed().as_secs_f64();
    let runs = dedup(sweep::finished(&plan.dir)?);
    write_files(&plan, &args, &runs)?;
    say(&plan, &runs, (ran, total - todo.len()), (threads, elapsed));
    if crate::signals::stop_requested() {
        errln!(
            "stopped: {} of {total} runs done; `--resume` with the same arguments runs the rest",
            runs.len()
        );
        return Err(anyhow::Error::new(crate::exit::Interrupted));
    }
    if !runs.is_empty() && runs.iter().all(|r| r.status == Status::Invalid) {
        return Err(bad(format!(
            "{}: the model refused every point of the grid (listed above): check the --vary keys and values against the scenario",
            plan.st.name
        )));
    }
    Ok(())
}

/// The runs of the grid, one per point and seed (the last line of a run written twice).
fn dedup(runs: Vec<latency_tools::sweep::Run>) -> Vec<latency_tools::sweep::Run> {
    let mut by = std::collections::BTreeMap::new();
    for r in runs {
        by.insert((r.point, r.seed), r);
    }
    by.into_values().collect()
}

/// `sweep.csv`, `sweep.json`, `sweep.html` (and the charts' SVG beside) from the runs.
fn write_files(plan: &Plan, args: &Args, runs: &[latency_tools::sweep::Run]) -> anyhow::Result<()> {
    let keys: Vec<String> = plan.varies.iter().map(|v| v.key.clone()).collect();
    let values: Vec<Vec<serde_json::Value>> = (plan.points.iter())
        .map(|p| p.iter().map(json_of).collect())
        .collect();
    let s = Sweep {
        scenario: plan.st.name.clone(),
        command: std::env::args().collect::<Vec<_>>().join(" "),
        grid: (plan.varies.iter())
            .map(|v| (v.key.clone(), v.values.iter().map(json_of).collect()))
            .collect(),
        master_seed: plan.master_seed,
        seeds: plan.seeds.clone(),
        points: latency_tools::sweep::points(&keys, &values, runs),
    };
    let metrics: Vec<String> = if args.metrics.is_empty() {
        let have = |m: &str| s.points.iter().any(|p| p.outcomes.contains_key(m));
        let mut m: Vec<String> = (DEFAULT_METRICS.iter())
            .filter(|m| have(m))
            .map(|m| m.to_string())
            .collect();
        if m.is_empty() {
            m.extend(
                s.points
                    .iter()
                    .find_map(|p| p.outcomes.keys().next().cloned()),
            );
        }
        m
    } else {
        for m in &args.metrics {
            if !s.points.iter().any(|p| p.outcomes.contains_key(m)) {
                errln!(
                    "warning: --metric {m}: no run has this outcome; its chart is empty (the outcomes are the columns of sweep.csv after `reason`)"
                );
            }
        }
        args.metrics.clone()
    };
    let dir = &plan.dir;
    write_atomic(
        &dir.join("sweep.csv"),
        latency_tools::sweep::csv(&keys, runs).as_bytes(),
    )?;
    write_atomic(
        &dir.join("sweep.json"),
        serde_json::to_string_pretty(&s)?.as_bytes(),
    )?;
    write_atomic(
        &dir.join("sweep.html"),
        latency_tools::sweep::html(&s, &metrics)?.as_bytes(),
    )?;
    if let Some(first) = metrics.first()
        && let Some(svg) = latency_tools::sweep::svg(&s, first)?
    {
        write_atomic(&dir.join("sweep.svg"), svg.as_bytes())?;
    }
    Ok(())
}

/// A TOML value as JSON (the grid in sweep.json).
fn json_of(v: &toml::Value) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

/// What ran, what was skipped and why, where the files are.
fn say(
    plan: &Plan,
    runs: &[latency_tools::sweep::Run],
    (ran, before): (usize, usize),
    (threads, elapsed_s): (usize, f64),
) {
    let count = |s: Status| runs.iter().filter(|r| r.status == s).count();
    let mut invalid: Vec<(usize, &str)> = (runs.iter())
        .filter(|r| r.status == Status::Invalid)
        .map(|r| (r.point, r.reason.as_deref().unwrap_or("")))
        .collect();
    invalid.dedup_by_key(|(p, _)| *p);
    for (p, why) in &invalid {
        let at: Vec<String> = (plan.varies.iter().zip(&plan.points[*p]))
            .map(|(v, x)| format!("{}={}", v.key, grid::shown(x)))
            .collect();
        outln!("skipped point {p} ({}): {why}", at.join(", "));
    }
    outln!(
        "{} points x {} seeds: {ran} runs now ({before} from before) in {elapsed_s:.1} s on {threads} threads; {} ok, {} forced past a pre-flight check, {} invalid, {} failed; files in {}/ (sweep.html, sweep.csv, sweep.json)",
        plan.points.len(),
        plan.seeds.len(),
        count(Status::Ok),
        count(Status::Forced),
        count(Status::Invalid),
        count(Status::Failed),
        plan.dir.display()
    );
}
