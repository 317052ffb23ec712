//! `phalanx compare A B [C ...]`, and the baseline flags `run`, `simulate` and the benches
//! share ([`BaselineArgs`]).

use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use latency_tools::compare::{self, Report, Settings, Side, Verdict, input, render};

use crate::exit::{BadInput, Regressed};

/// Did it get better or worse, and is the difference real? B (and C, ...) against A, for
/// every metric the sides share, overall and per agent.
///
/// Percentiles (p50, p90, p99, p99.9, max) of lateness, transport, age, compute and CPU
/// phases, and the rates of deadline misses and lost packets. One run per side: a seeded
/// bootstrap over the runs' `.hlog` intervals and a two-proportion z-test for the rates;
/// several runs per side (`--a DIR... --b DIR...`, or a directory of repeats): Mann-Whitney
/// U across the runs. The p-values are corrected together (Benjamini-Hochberg); a verdict
/// needs a corrected p-value at most --alpha and a change beyond --threshold.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output directories of `run`, `simulate` or a bench: the first is A, each other is
    /// compared with it. A directory without summary.json whose subdirectories have one
    /// is a directory of repeats (one side of several runs), or a bench's configurations
    /// (runs that differ in model, agents, period, topology, scenario, mode or horizon),
    /// each then compared with the run of the same name under each other DIR.
    #[arg(value_name = "DIR")]
    pub dirs: Vec<PathBuf>,
    /// The runs of side A (instead of the first DIR).
    #[arg(long = "a", value_name = "DIR", num_args = 1..)]
    pub a: Vec<PathBuf>,
    /// The runs of side B, compared with --a.
    #[arg(long = "b", value_name = "DIR", num_args = 1.., requires = "a")]
    pub b: Vec<PathBuf>,
    #[command(flatten)]
    pub verdicts: VerdictArgs,
    #[command(flatten)]
    pub gate: RegressionGate,
    /// Compare runs of a different model, agent count, period or topology anyway.
    #[arg(long)]
    pub force: bool,
    /// Print compare.json instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write compare.json and compare.html (the percentile plots) into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// How verdicts are reached.
#[derive(clap::Args, Debug, Clone)]
pub struct VerdictArgs {
    /// Test level: the false discovery rate of the Benjamini-Hochberg correction, and
    /// 1 - the confidence of the intervals.
    #[arg(long, default_value_t = 0.05)]
    pub alpha: f64,
    /// Noise threshold: a change of B/A within 1 +- this fraction is within noise.
    #[arg(long, default_value_t = 0.10)]
    pub threshold: f64,
    /// Bootstrap resamples.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(10..=100_000))]
    pub resamples: u32,
    /// Bootstrap seed: the same inputs and seed give the same answer.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// When a regression fails the command.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct RegressionGate {
    /// Exit with code 3 when a watched metric regressed.
    #[arg(long)]
    pub fail_on_regression: bool,
    /// The metrics --fail-on-regression watches, e.g. `lateness,cpu_total,transport`: a
    /// metric whose name starts with one of them [default: every metric].
    #[arg(long, value_delimiter = ',', value_name = "METRIC")]
    pub watch: Vec<String>,
}

/// Baselines, as criterion keeps them: `--save-baseline NAME` keeps this command's results
/// in out/baselines/NAME/, `--baseline NAME` compares them with that baseline.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct BaselineArgs {
    /// Keep this command's results as baseline NAME in out/baselines/NAME/ (replacing an
    /// earlier baseline of that name).
    #[arg(long, value_name = "NAME")]
    pub save_baseline: Option<String>,
    /// Compare this command's results with baseline NAME (out/baselines/NAME/) and print
    /// the comparison's table after the command's own output.
    #[arg(long, value_name = "NAME")]
    pub baseline: Option<String>,
    #[command(flatten)]
    pub gate: RegressionGate,
}

/// Where baselines are kept, relative to the working directory.
pub const BASELINES_DIR: &str = "out/baselines";

pub fn run(args: Args) -> anyhow::Result<()> {
    let settings = settings(&args.verdicts, args.force)?;
    if let Some(dir) = args.out.as_deref().filter(|d| d.exists() && !d.is_dir()) {
        return Err(BadInput(format!(
            "--out {}: a file, not a directory: give a directory for compare.json and compare.html",
            dir.display()
        ))
        .into());
    }
    let groups = groups(&args)?;
    let report = compare::compare_groups(&groups, &settings).map_err(bad)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        out!("{}", render::table(&report, colour()));
    }
    if let Some(dir) = &args.out {
        write(dir, &report)?;
    }
    args.gate.check(&report)
}

fn bad(e: compare::CompareError) -> anyhow::Error {
    anyhow::Error::new(BadInput(e.to_string()))
}

fn settings(v: &VerdictArgs, force: bool) -> anyhow::Result<Settings> {
    if !(v.alpha > 0.0 && v.alpha < 0.5) {
        return Err(BadInput(format!(
            "--alpha {}: the test level must be above 0 and below 0.5, e.g. 0.05",
            v.alpha
        ))
        .into());
    }
    if !(v.threshold >= 0.0 && v.threshold < 10.0) {
        return Err(BadInput(format!(
            "--threshold {}: the noise threshold is a fraction from 0 to 10, e.g. 0.1 for 10 %",
            v.threshold
        ))
        .into());
    }
    Ok(Settings {
        alpha: v.alpha,
        threshold: v.threshold,
        resamples: v.resamples as usize,
        seed: v.seed,
        force,
    })
}

/// What is compared: --a against --b; or each DIR against the first, and when the first
/// holds a bench's configurations ([`compare::are_configurations`]) each of its runs
/// against the run at the same path under each other DIR.
fn groups(args: &Args) -> anyhow::Result<Vec<Vec<Side>>> {
    if !args.a.is_empty() {
        if args.b.is_empty() || !args.dirs.is_empty() {
            return Err(BadInput(
                "--a DIR... needs --b DIR... and no other DIR: `phalanx compare --a out/a1 out/a2 --b out/b1 out/b2`".into(),
            )
            .into());
        }
        return Ok(vec![vec![side_of(&args.a)?, side_of(&args.b)?]]);
    }
    if args.dirs.len() < 2 {
        return Err(BadInput(format!(
            "compare needs at least two output directories (A and B), got {}: `phalanx compare out/a out/b`, or `--a DIR... --b DIR...`",
            args.dirs.len()
        ))
        .into());
    }
    let sides = args
        .dirs
        .iter()
        .map(|d| side_of(std::slice::from_ref(d)))
        .collect::<anyhow::Result<Vec<Side>>>()?;
    if !compare::are_configurations(&sides[0].runs) {
        return Ok(vec![sides]);
    }
    let mut groups = Vec::new();
    for run in &sides[0].runs {
        let name = run.dir.strip_prefix(&args.dirs[0]).unwrap_or(&run.dir);
        let mut group = Vec::new();
        for (dir, side) in args.dirs.iter().zip(&sides) {
            match side
                .runs
                .iter()
                .find(|r| r.dir.strip_prefix(dir).ok() == Some(name))
            {
                Some(r) => group.push(Side {
                    label: r.dir.display().to_string(),
                    runs: vec![r.clone()],
                }),
                None => errln!("not compared: {} has no {}", dir.display(), name.display()),
            }
        }
        if group.len() > 1 {
            groups.push(group);
        }
    }
    if groups.is_empty() {
        return Err(BadInput(format!(
            "{} holds a bench's configurations, and no other DIR has any of them by name: compare the output directories of one bench",
            args.dirs[0].display()
        ))
        .into());
    }
    Ok(groups)
}

fn side_of(dirs: &[PathBuf]) -> anyhow::Result<Side> {
    let mut runs = Vec::new();
    for d in dirs {
        runs.extend(input::side(d).map_err(bad)?);
    }
    let label = match dirs {
        [one] => one.display().to_string(),
        [first, ..] => format!("{} (+{} more)", first.display(), dirs.len() - 1),
        [] => String::new(),
    };
    Ok(Side { label, runs })
}

/// compare.json and compare.html into `dir` (made if missing).
fn write(dir: &Path, report: &Report) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let json = dir.join("compare.json");
    std::fs::write(&json, serde_json::to_string_pretty(report)? + "\n")
        .with_context(|| format!("writing {}", json.display()))?;
    let html = dir.join("compare.html");
    std::fs::write(&html, render::html(report)?)
        .with_context(|| format!("writing {}", html.display()))?;
    Ok(())
}

impl RegressionGate {
    /// Exit code 3 (through [`Regressed`]) when asked and a watched metric regressed.
    fn check(&self, report: &Report) -> anyhow::Result<()> {
        if !self.fail_on_regression {
            return Ok(());
        }
        let regressed: Vec<String> = report
            .comparisons
            .iter()
            .flat_map(|c| c.rows.iter().map(move |r| (c, r)))
            .filter(|(_, r)| r.verdict == Verdict::Regressed)
            .filter(|(_, r)| {
                self.watch.is_empty() || self.watch.iter().any(|w| r.metric.starts_with(w.as_str()))
            })
            .map(|(c, r)| format!("{} {} {} in {}", r.scope, r.metric, r.stat, c.b))
            .collect();
        if regressed.is_empty() {
            return Ok(());
        }
        let shown = regressed.len().min(5);
        Err(Regressed(format!(
            "{} regressed: {}{}",
            regressed.len(),
            regressed[..shown].join(", "),
            if regressed.len() > shown { ", ..." } else { "" }
        ))
        .into())
    }
}

impl BaselineArgs {
    /// After a bench wrote its runs under `out`: [`Self::after`] over every run directory
    /// there (up to three levels down), each kept in the baseline at its path under `out`.
    pub fn after_bench(&self, out: &Path, json: bool) -> anyhow::Result<()> {
        if self.baseline.is_none() && self.save_baseline.is_none() {
            return Ok(());
        }
        let mut dirs = Vec::new();
        run_dirs(out, 3, &mut dirs);
        dirs.sort();
        if dirs.is_empty() {
            return Err(BadInput(format!(
                "no run directory (with summary.json and histograms.hlog) under {}: this bench keeps none to compare",
                out.display()
            ))
            .into());
        }
        self.after(out, &dirs, json)
    }

    /// After a command wrote its results into `dirs` (under `root`: one run directory
    /// that is `root` itself, or a bench's several): saves them as the named baseline,
    /// and/or compares them with one (the table on stderr when the command's `--json`
    /// holds stdout).
    pub fn after(&self, root: &Path, dirs: &[PathBuf], json: bool) -> anyhow::Result<()> {
        if let Some(name) = &self.baseline {
            let base = baseline_dir(name)?;
            if !base.is_dir() {
                return Err(BadInput(format!(
                    "--baseline {name}: no baseline of that name in {BASELINES_DIR}/ ({} is missing): save one first with --save-baseline {name}",
                    base.display()
                ))
                .into());
            }
            let groups = saved_paths(&base, root, dirs)
                .into_iter()
                .map(|(saved, dir)| {
                    Ok(vec![
                        side_of(&[saved])?,
                        side_of(std::slice::from_ref(dir))?,
                    ])
                })
                .collect::<anyhow::Result<Vec<_>>>()?;
            let report = compare::compare_groups(&groups, &Settings::default()).map_err(bad)?;
            if json {
                errln!("{}", render::table(&report, false));
            } else {
                out!("{}", render::table(&report, colour()));
            }
            self.gate.check(&report)?;
        }
        if let Some(name) = &self.save_baseline {
            save(&baseline_dir(name)?, root, dirs)?;
        }
        Ok(())
    }
}

fn colour() -> bool {
    std::io::stdout().is_terminal() && std::env::var_os("NO_COLOR").is_none()
}

/// Where each of `dirs` is kept in baseline `base`: at its path under `root`, so `base`
/// itself for `root`.
fn saved_paths<'a>(base: &Path, root: &Path, dirs: &'a [PathBuf]) -> Vec<(PathBuf, &'a PathBuf)> {
    dirs.iter()
        .map(|d| match d.strip_prefix(root) {
            Ok(rel) if rel.as_os_str().is_empty() => (base.to_path_buf(), d),
            Ok(rel) => (base.join(rel), d),
            Err(_) => (base.join(d), d),
        })
        .collect()
}

/// The directories under `dir` (itself included, `depth` levels down) that hold a run.
fn run_dirs(dir: &Path, depth: usize, found: &mut Vec<PathBuf>) {
    if KEPT.iter().all(|f| dir.join(f).is_file()) {
        found.push(dir.to_path_buf());
        return;
    }
    if depth == 0 {
        return;
    }
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            run_dirs(&e.path(), depth - 1, found);
        }
    }
}

/// out/baselines/NAME, for a NAME of letters, digits, `_`, `-` and `.`.
fn baseline_dir(name: &str) -> anyhow::Result<PathBuf> {
    let ok = !name.is_empty()
        && !name.starts_with('.')
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if !ok {
        return Err(BadInput(format!(
            "baseline name {name:?}: use 1 to 64 of A-Z, a-z, 0-9, _, - and . (not first), e.g. main or before-fix"
        ))
        .into());
    }
    Ok(Path::new(BASELINES_DIR).join(name))
}

/// What a baseline keeps of each run directory: what `compare` reads.
const KEPT: [&str; 2] = ["summary.json", "histograms.hlog"];

/// Replaces baseline `base` with the comparable files of `dirs` (as [`saved_paths`]).
fn save(base: &Path, root: &Path, dirs: &[PathBuf]) -> anyhow::Result<()> {
    if base.exists() {
        std::fs::remove_dir_all(base).with_context(|| format!("replacing {}", base.display()))?;
    }
    for (to, dir) in saved_paths(base, root, dirs) {
        std::fs::create_dir_all(&to).with_context(|| format!("creating {}", to.display()))?;
        for file in KEPT {
            let from = dir.join(file);
            std::fs::copy(&from, to.join(file)).with_context(|| {
                format!("saving {} into baseline {}", from.display(), base.display())
            })?;
        }
    }
    errln!("baseline saved: {}", base.display());
    Ok(())
}
