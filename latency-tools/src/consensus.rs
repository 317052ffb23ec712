//! Outputs of seed-000 consensus simulations: CSV, summary and plots.
//!
//! A run directory of a double-integrator scenario holds:
//! - `summary.json`: [`ConsensusSummary`], the final consensus, tracking and observer errors.
//! - `trajectories.csv`: `t_s,agent,position,velocity,reference,estimate`, one row per time
//!   and agent; `estimate` is the leader's estimate of the agent's coupled variable
//!   (`xdot`, or `Ydot = xdot + lambda x`) and is empty without an observer.
//! - `report.html`: one self-contained page with inline SVG plots: the tracked quantity of
//!   every agent against the reference and the centre of mass, the spread between the
//!   agents, the centre-of-mass tracking error, and the observer error.
//!
//! Every file is written to a temporary file in the same directory, then renamed.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::ReportError;
use crate::plot::{Chart, Series, Style};
use agents::laplacian::consensus::{Consensus, Trajectory};
use agents::laplacian::summary::ConsensusSummary;
use agents::number::fixed;

pub const SUMMARY_FILE: &str = "summary.json";
pub const TRAJECTORIES_FILE: &str = "trajectories.csv";
pub const REPORT_FILE: &str = "report.html";
/// The columns of a seed-000 `trajectories.csv`.
pub const TRAJECTORIES_HEADER: &str = "t_s,agent,position,velocity,reference,estimate";

/// A plot keeps at most this many points per line, enough for a 900-pixel-wide chart.
const MAX_PLOT_POINTS: usize = 1000;

/// What went wrong while writing the outputs of a consensus run.
#[derive(Debug, thiserror::Error)]
pub enum ConsensusOutputError {
    /// A file not written, read or parsed ([`ReportError::Write`], `Read`, `Parse`).
    #[error(transparent)]
    File(#[from] ReportError),
    #[error("could not serialize the summary: {0}")]
    Json(#[from] serde_json::Error),
}

/// Redraws `report.html` in `dir` from the `summary.json` and `trajectories.csv` of an
/// earlier seed-000 simulation, and returns its path.
pub fn redraw_report(dir: &Path) -> Result<PathBuf, ConsensusOutputError> {
    let read = |name: &str| {
        let path = dir.join(name);
        std::fs::read_to_string(&path)
            .map_err(|source| ConsensusOutputError::File(ReportError::Read { path, source }))
    };
    let summary: ConsensusSummary = serde_json::from_str(&read(SUMMARY_FILE)?).map_err(|e| {
        ConsensusOutputError::File(ReportError::Parse {
            path: dir.join(SUMMARY_FILE),
            line: e.line(),
            message: e.to_string(),
        })
    })?;
    let consensus = match summary.lambda {
        Some(lambda) if summary.consensus == "position" => Consensus::Position { lambda },
        _ => Consensus::Velocity,
    };
    let run = parse_trajectories(
        &dir.join(TRAJECTORIES_FILE),
        &read(TRAJECTORIES_FILE)?,
        consensus,
    )?;
    let page = report_html(
        &summary,
        "Rebuilt from summary.json and trajectories.csv.",
        &plots(&run)?,
    );
    let path = dir.join(REPORT_FILE);
    crate::files::write_atomic(&path, page.as_bytes())?;
    Ok(path)
}

/// `trajectories.csv` back into a run: one sample per time, agents counted from 1.
fn parse_trajectories(
    path: &Path,
    text: &str,
    consensus: Consensus,
) -> Result<Trajectory, ConsensusOutputError> {
    use agents::laplacian::consensus::{Sample, State};
    let perr = |line: usize, message: String| {
        ConsensusOutputError::File(ReportError::Parse {
            path: path.to_path_buf(),
            line,
            message,
        })
    };
    let mut lines = text.lines();
    if lines.next() != Some(TRAJECTORIES_HEADER) {
        return Err(perr(1, format!("header is not `{TRAJECTORIES_HEADER}`")));
    }
    let mut rows: Vec<(f64, usize, [f64; 4])> = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.is_empty()) {
        let f: Vec<&str> = line.split(',').collect();
        let num = |s: &str| {
            if s.is_empty() {
                Ok(f64::NAN)
            } else {
                s.parse::<f64>()
            }
        };
        let parsed = (f.len() == 6)
            .then(|| -> Result<_, std::num::ParseFloatError> {
                let agent = num(f[1])? as usize;
                Ok((
                    num(f[0])?,
                    agent,
                    [num(f[2])?, num(f[3])?, num(f[4])?, num(f[5])?],
                ))
            })
            .ok_or_else(|| perr(i + 2, format!("{} fields, expected 6", f.len())))?;
        let row = parsed.map_err(|e| perr(i + 2, e.to_string()))?;
        if row.1 == 0 {
            return Err(perr(i + 2, "agents count from 1".into()));
        }
        rows.push(row);
    }
    let n = rows.iter().map(|r| r.1).max().unwrap_or(0);
    let mut samples: Vec<Sample> = Vec::new();
    for (t, agent, [position, velocity, reference, estimate]) in rows {
        if samples.last().is_none_or(|s| s.t != t) {
            samples.push(Sample {
                t,
                state: State {
                    position: nalgebra::DVector::zeros(n),
                    velocity: nalgebra::DVector::zeros(n),
                    estimate: None,
                },
                reference,
                input: 0.0,
            });
        }
        let s = samples.last_mut().expect("pushed above");
        s.state.position[agent - 1] = position;
        s.state.velocity[agent - 1] = velocity;
        if !estimate.is_nan() {
            s.state
                .estimate
                .get_or_insert_with(|| nalgebra::DVector::from_element(n, f64::NAN))[agent - 1] =
                estimate;
        }
    }
    Ok(Trajectory { consensus, samples })
}

/// Writes `summary.json`, `trajectories.csv` and `report.html` into `out_dir` (created if
/// missing) and returns their paths.
pub fn write_outputs(
    out_dir: &Path,
    summary: &ConsensusSummary,
    description: &str,
    run: &Trajectory,
) -> Result<Vec<PathBuf>, ConsensusOutputError> {
    let page = write_trajectories(out_dir, summary, description, run)?;
    let json = serde_json::to_string_pretty(summary)? + "\n";
    crate::files::write_atomic(&out_dir.join(SUMMARY_FILE), json.as_bytes())?;
    crate::files::write_atomic(&out_dir.join(REPORT_FILE), page.as_bytes())?;
    Ok([SUMMARY_FILE, TRAJECTORIES_FILE, REPORT_FILE]
        .iter()
        .map(|f| out_dir.join(f))
        .collect())
}

/// Writes `trajectories.csv` into `out_dir` and returns the report page, for a caller
/// that writes `summary.json` and `report.html` itself (a run, once, with its own
/// sections added).
pub fn write_trajectories(
    out_dir: &Path,
    summary: &ConsensusSummary,
    description: &str,
    run: &Trajectory,
) -> Result<String, ConsensusOutputError> {
    std::fs::create_dir_all(out_dir).map_err(|source| {
        ConsensusOutputError::File(ReportError::Write {
            path: out_dir.to_path_buf(),
            source,
        })
    })?;
    let plots = plots(run)?;
    crate::files::write_atomic(
        &out_dir.join(TRAJECTORIES_FILE),
        trajectories_csv(run).as_bytes(),
    )?;
    Ok(report_html(summary, description, &plots))
}

/// A sampled run's `trajectories.csv` written sample by sample, with what the summary
/// and the report's plots need kept in bounded memory: the last sample and the samples
/// the plots draw ([`crate::plot::Thinned`], the points the held run's plots keep).
pub struct TrajectoryStream {
    file: Option<crate::files::AtomicFile>,
    path: PathBuf,
    error: Option<std::io::Error>,
    text: String,
    consensus: agents::laplacian::consensus::Consensus,
    plotted: crate::plot::Thinned<agents::laplacian::consensus::Sample>,
    last: Option<agents::laplacian::consensus::Sample>,
}

impl TrajectoryStream {
    /// `trajectories.csv` in `out_dir`, begun with its header.
    pub fn create(
        out_dir: &Path,
        consensus: agents::laplacian::consensus::Consensus,
    ) -> Result<Self, ConsensusOutputError> {
        let path = out_dir.join(TRAJECTORIES_FILE);
        let file = crate::files::AtomicFile::create(&path).map_err(|source| {
            ConsensusOutputError::File(ReportError::Write {
                path: path.clone(),
                source,
            })
        })?;
        Ok(TrajectoryStream {
            file: Some(file),
            path,
            error: None,
            text: format!("{TRAJECTORIES_HEADER}\n"),
            consensus,
            plotted: crate::plot::Thinned::new(MAX_PLOT_POINTS),
            last: None,
        })
    }

    /// One more sample (every agent at one index), in order.
    pub fn push(&mut self, sample: agents::laplacian::consensus::Sample) {
        trajectory_rows(&mut self.text, &sample);
        if self.text.len() > 1 << 16 {
            self.flush();
        }
        self.plotted.push(sample.clone());
        self.last = Some(sample);
    }

    fn flush(&mut self) {
        if let (Some(f), None) = (self.file.as_mut(), &self.error)
            && let Err(e) = std::io::Write::write_all(f, self.text.as_bytes())
        {
            self.error = Some(e);
        }
        self.text.clear();
    }

    /// Commits the file; returns the run as the summary and the plots see it: the samples
    /// the plots draw, the last sample last.
    pub fn finish(mut self) -> Result<Trajectory, ConsensusOutputError> {
        self.flush();
        let committed = match (self.file.take(), self.error.take()) {
            (Some(f), None) => f.commit(),
            (_, Some(e)) => Err(e),
            (None, None) => Ok(()),
        };
        committed.map_err(|source| {
            ConsensusOutputError::File(ReportError::Write {
                path: self.path.clone(),
                source,
            })
        })?;
        let mut samples = self.plotted.finish();
        if let Some(last) = self.last
            && samples.last().is_none_or(|s| s.t != last.t)
        {
            samples.push(last);
        }
        Ok(Trajectory {
            consensus: self.consensus,
            samples,
        })
    }
}

/// The report page of a run: the summary's table and the plots of `run`'s samples.
pub fn report_page(
    summary: &ConsensusSummary,
    description: &str,
    run: &Trajectory,
) -> Result<String, ConsensusOutputError> {
    Ok(report_html(summary, description, &plots(run)?))
}

/// `t_s,agent,position,velocity,reference,estimate`, agents from 1.
pub fn trajectories_csv(run: &Trajectory) -> String {
    let mut out = format!("{TRAJECTORIES_HEADER}\n");
    for s in &run.samples {
        trajectory_rows(&mut out, s);
    }
    out
}

/// The rows of one sample in `trajectories.csv`, one per agent.
fn trajectory_rows(out: &mut String, s: &agents::laplacian::consensus::Sample) {
    for i in 0..s.state.position.len() {
        let estimate = s
            .state
            .estimate
            .as_ref()
            .filter(|w| w[i].is_finite())
            .map_or_else(String::new, |w| w[i].to_string());
        let _ = writeln!(
            out,
            "{},{},{},{},{},{}",
            s.t,
            i + 1,
            s.state.position[i],
            s.state.velocity[i],
            s.reference,
            estimate
        );
    }
}

/// Every plot of the page, with its id.
fn plots(run: &Trajectory) -> Result<Vec<(&'static str, String)>, ConsensusOutputError> {
    let mut plots = vec![
        ("tracking", tracking_plot_svg(run)?),
        ("spread", spread_plot_svg(run)?),
        ("centre-error", centre_error_plot_svg(run)?),
    ];
    plots.extend(observer_error_plot_svg(run)?.map(|svg| ("observer-error", svg)));
    Ok(plots)
}

/// Velocities (8) or positions (30) of every agent against the reference and the centre.
pub fn tracking_plot_svg(run: &Trajectory) -> Result<String, ConsensusOutputError> {
    let (title, unit) = match run.consensus {
        Consensus::Velocity => ("Velocity consensus and tracking", "Velocity (m/s)"),
        Consensus::Position { .. } => ("Position consensus and tracking", "Position (m)"),
    };
    let samples = decimated(run);
    let n = samples.first().map_or(0, |s| s.state.position.len());
    let mut lines = vec![
        line("Reference", Style::Reference, 0, &samples, |s| s.reference),
        line("Center of Mass", Style::Dashed, 6, &samples, |s| {
            run.tracked(s).mean()
        }),
    ];
    for i in 0..n {
        let name = format!("Agent {}", i + 1);
        lines.push(line(&name, Style::Line, i, &samples, |s| run.tracked(s)[i]));
    }
    line_chart(title, unit, lines)
}

/// The spread between the agents: the largest minus the smallest tracked quantity.
pub fn spread_plot_svg(run: &Trajectory) -> Result<String, ConsensusOutputError> {
    let samples = decimated(run);
    let spread = |s: &agents::laplacian::consensus::Sample| {
        let x = run.tracked(s);
        x.max() - x.min()
    };
    let lines = vec![line(
        "max - min over the agents",
        Style::Line,
        0,
        &samples,
        spread,
    )];
    line_chart("Spread between the agents", tracked_unit(run), lines)
}

/// The centre of mass minus the reference: the leader's tracking error.
pub fn centre_error_plot_svg(run: &Trajectory) -> Result<String, ConsensusOutputError> {
    let samples = decimated(run);
    let lines = vec![line(
        "centre of mass - reference",
        Style::Line,
        3,
        &samples,
        |s| run.tracked(s).mean() - s.reference,
    )];
    line_chart("Centre-of-mass tracking error", tracked_unit(run), lines)
}

fn tracked_unit(run: &Trajectory) -> &'static str {
    match run.consensus {
        Consensus::Velocity => "Velocity (m/s)",
        Consensus::Position { .. } => "Position (m)",
    }
}

/// The observer error (coupled variable minus its estimate) of every agent, if the
/// leader ran an observer.
pub fn observer_error_plot_svg(run: &Trajectory) -> Result<Option<String>, ConsensusOutputError> {
    let samples = decimated(run);
    let Some(first) = samples.first().and_then(|s| run.observer_error(s)) else {
        return Ok(None);
    };
    let lines: Vec<Series> = (0..first.len())
        .map(|i| Series {
            name: format!("Agent {}", i + 1),
            style: Style::Line,
            colour: i,
            // A sampled follower that reads no packet of the leader has no estimate
            // (NaN): it gets no line rather than one at the axis.
            points: samples
                .iter()
                .filter_map(|s| run.observer_error(s).map(|e| (s.t, e[i])))
                .filter(|(_, e)| e.is_finite())
                .collect(),
        })
        .filter(|l| !l.points.is_empty())
        .collect();
    let unit = match run.consensus {
        Consensus::Velocity => "Observer error in velocity (m/s)",
        Consensus::Position { .. } => "Observer error in Ydot (m/s)",
    };
    line_chart("Luenberger observer error at the leader", unit, lines).map(Some)
}

/// The page: parameters, the per-agent table and the plots.
/// `plots` are `(id, svg)`, each drawn in a `<figure id="plot-<id>">`.
pub fn report_html(
    summary: &ConsensusSummary,
    description: &str,
    plots: &[(&str, String)],
) -> String {
    let mut out = String::new();
    let title = html_escape::encode_double_quoted_attribute(&summary.scenario);
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>\n\
         <style>body{{font-family:sans-serif;max-width:960px;margin:2em auto}}\
         table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 8px;text-align:right}}</style>\n\
         </head><body>\n<h1>{title}</h1>\n<p>{}</p>\n",
        html_escape::encode_double_quoted_attribute(description)
    );
    let observer = match (&summary.observer_poles, &summary.observer_gain) {
        (Some(p), Some(g)) => format!("Luenberger observer, poles {p:?}, gain G = {g:?}"),
        _ => "full state at the leader".into(),
    };
    let lambda = summary
        .lambda
        .map_or_else(String::new, |l| format!(", lambda = {l}"));
    let _ = writeln!(
        out,
        "<p>Model {} ({} consensus), graph <code>{}</code>, N = {}, leader {}, k = {}, \
         saturation {}{lambda}; {observer}; {} s at dt = {} s.</p>",
        summary.model,
        summary.consensus,
        html_escape::encode_double_quoted_attribute(&summary.graph),
        summary.n,
        summary.leader,
        summary.gain,
        summary.saturation,
        summary.duration_s,
        summary.dt_s
    );
    let _ = writeln!(
        out,
        "<p>At the end: centre {}, reference {}, centre tracking error {:.3e}, \
         largest consensus error {:.3e}, largest tracking error {:.3e}, peak leader input {}.</p>",
        fixed(summary.final_centre, 6),
        fixed(summary.final_reference, 6),
        summary.centre_tracking_error,
        summary.max_consensus_error,
        summary.max_tracking_error,
        fixed(summary.peak_input, 4)
    );
    out.push_str(
        "<table><tr><th>agent</th><th>position</th><th>velocity</th><th>consensus error</th>\
         <th>tracking error</th><th>observer error</th></tr>\n",
    );
    for a in &summary.agents {
        let _ = writeln!(out, "<tr><td>{}</td></tr>", a.cells().join("</td><td>"));
    }
    out.push_str("</table>\n");
    for (id, plot) in plots {
        let _ = writeln!(out, "<figure id=\"plot-{id}\">{plot}</figure>");
    }
    out.push_str("</body></html>\n");
    out
}

fn decimated(run: &Trajectory) -> Vec<&agents::laplacian::consensus::Sample> {
    let mut kept = crate::plot::Thinned::new(MAX_PLOT_POINTS);
    run.samples.iter().for_each(|s| kept.push(s));
    kept.finish()
}

/// The series `name` of `value` at every sample.
fn line(
    name: &str,
    style: Style,
    colour: usize,
    samples: &[&agents::laplacian::consensus::Sample],
    value: impl Fn(&agents::laplacian::consensus::Sample) -> f64,
) -> Series {
    Series {
        name: name.to_string(),
        style,
        colour,
        points: samples.iter().map(|s| (s.t, value(s))).collect(),
    }
}

/// A chart of `lines` over time; a note instead where no point is finite.
fn line_chart(
    title: &str,
    y_label: &str,
    lines: Vec<Series>,
) -> Result<String, ConsensusOutputError> {
    let finite = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite();
    if !lines.iter().any(|l| l.points.iter().any(finite)) {
        return Ok(crate::plot::skipped(title, "no sample has finite values"));
    }
    Ok(crate::plot::chart(&Chart {
        title,
        x_label: "Time (sec)",
        y_label,
        series: lines,
        equal_aspect: false,
        y_from_zero: false,
        log_y: false,
    })?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::laplacian::scenario::Scenario;

    /// The agents crate's test ring of three, 2 s long, named with characters to escape.
    fn scenario_text() -> String {
        include_str!("../../agents/tests/data/ring3-constant.toml")
            .replacen("name = \"t\"", "name = \"ring3 <test>\"", 1)
            .replacen("duration_s = 10.0", "duration_s = 2.0", 1)
    }

    fn run() -> (Scenario, Trajectory) {
        let scenario = Scenario::from_toml("t.toml", &scenario_text()).unwrap();
        let run = scenario.run();
        (scenario, run)
    }

    #[test]
    fn csv_has_one_row_per_time_and_agent_with_the_estimate() {
        let (_, run) = run();
        let csv = trajectories_csv(&run);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "t_s,agent,position,velocity,reference,estimate");
        assert_eq!(lines.len(), 1 + 201 * 3);
        assert_eq!(lines[1], "0,1,0,2,1,0");
        assert_eq!(lines[3], "0,3,-1,0.5,1,0");
    }

    #[test]
    fn report_is_one_page_with_its_four_plots_and_escaped_names() {
        let (scenario, run) = run();
        let summary = ConsensusSummary::new(&scenario, &run);
        let dir = std::env::temp_dir().join(format!("phalanx-consensus-{}", std::process::id()));
        let written = write_outputs(&dir, &summary, "a <b> test", &run).unwrap();
        assert_eq!(written.len(), 3);
        let html = std::fs::read_to_string(dir.join(REPORT_FILE)).unwrap();
        assert_eq!(html.matches("<svg").count(), 4);
        for id in ["tracking", "spread", "centre-error", "observer-error"] {
            assert!(html.contains(&format!("<figure id=\"plot-{id}\">")), "{id}");
        }
        assert!(html.contains("ring3 &lt;test&gt;") && html.contains("a &lt;b&gt; test"));
        assert!(html.contains("Agent 3") && html.contains("Reference"));
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(SUMMARY_FILE)).unwrap())
                .unwrap();
        assert_eq!(json["agents"].as_array().map(Vec::len), Some(3));
        let leftovers = std::fs::read_dir(&dir).unwrap().filter(|e| {
            e.as_ref()
                .is_ok_and(|e| e.file_name().to_string_lossy().contains(".tmp"))
        });
        assert_eq!(leftovers.count(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn redraw_report_draws_every_plot_again_from_the_files() {
        let (scenario, run) = run();
        let summary = ConsensusSummary::new(&scenario, &run);
        let dir = std::env::temp_dir().join(format!("phalanx-consensus-rb-{}", std::process::id()));
        write_outputs(&dir, &summary, "first", &run).unwrap();
        let first = std::fs::read_to_string(dir.join(REPORT_FILE)).unwrap();
        std::fs::remove_file(dir.join(REPORT_FILE)).unwrap();
        redraw_report(&dir).unwrap();
        let again = std::fs::read_to_string(dir.join(REPORT_FILE)).unwrap();
        for id in ["tracking", "spread", "centre-error", "observer-error"] {
            let figure = |html: &str| {
                let at = html.find(&format!("<figure id=\"plot-{id}\">")).unwrap();
                html[at..at + html[at..].find("</figure>").unwrap()].to_string()
            };
            assert_eq!(figure(&first), figure(&again), "{id}");
        }
        std::fs::write(dir.join(TRAJECTORIES_FILE), "t,x\n").unwrap();
        assert!(matches!(
            redraw_report(&dir),
            Err(ConsensusOutputError::File(ReportError::Parse {
                line: 1,
                ..
            }))
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn no_observer_means_no_observer_plot_and_an_empty_estimate_column() {
        let text = scenario_text();
        let text = text.split("[observer]").next().unwrap();
        let run = Scenario::from_toml("t.toml", text).unwrap().run();
        assert!(observer_error_plot_svg(&run).unwrap().is_none());
        assert!(
            trajectories_csv(&run)
                .lines()
                .nth(1)
                .unwrap()
                .ends_with(",1,")
        );
    }
}
