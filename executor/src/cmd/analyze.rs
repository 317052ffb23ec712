//! `phalanx analyze`: controllability and observability of a Laplacian network (seed 000,
//! section III) from one agent or from every agent.

use std::fmt::Write as _;
use std::path::Path;

use agents::laplacian::analysis::{AgentAnalysis, analyze_agent, analyze_all};
use agents::laplacian::exact::RationalMatrix;
use agents::laplacian::graph::{Graph, GraphError};
use agents::laplacian::spectrum::{Eigenvalue, Spectrum};
use anyhow::Context as _;

use crate::exit::BadInput;

const GRAPH_FORMS: &str = "GRAPH is a preset (ring:N, chain:N, cascade:P:Q), an edge list \
     such as '1<=>2, 2->4, 4->3' (j->i: i receives from j; agents from 1) or the path of a \
     file holding the Laplacian row by row";

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The graph: `ring:N`, `chain:N`, `cascade:P:Q`, an edge list such as
    /// `1<=>2, 2->4, 4->3, 3->2, 4<=>5` (`j->i`: i receives from j), or a Laplacian file.
    pub graph: String,
    /// Input and output at agent K (numbered from 1); the default is agent 1, the leader.
    #[arg(long, value_name = "K", conflicts_with = "all")]
    pub agent: Option<usize>,
    /// Analyse from every agent in turn.
    #[arg(long)]
    pub all: bool,
    /// Also print A = -L and the controllability and observability matrices.
    #[arg(long)]
    pub matrices: bool,
    /// Print a JSON array with one object per agent instead of tables.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let graph = read_graph(&args.graph)?;
    let reports = if args.all {
        analyze_all(&graph, progress(graph.agent_count()))?
    } else {
        let agent = args.agent.unwrap_or(1);
        graph
            .agent(agent)
            .map_err(|e| bad_input(format!("--agent {agent}: {e}")))?;
        let spectrum = Spectrum::of(&graph.system_matrix())?;
        vec![analyze_agent(&graph, &spectrum, agent)?]
    };
    let text = if args.json {
        json(&graph, &reports, args.matrices)?
    } else {
        tables(&args.graph, &graph, &reports, args.matrices)
    };
    out!("{text}");
    Ok(())
}

/// With `--all`, one line on stderr per agent done, when stderr is a terminal (a network
/// of 256 agents takes about a minute); nothing in a pipe or a file.
fn progress(n: usize) -> impl FnMut(&AgentAnalysis) {
    use std::io::IsTerminal as _;
    let shown = n > 1 && std::io::stderr().is_terminal();
    let start = std::time::Instant::now();
    move |a: &AgentAnalysis| {
        if shown {
            let end = if a.agent == n { "\n" } else { "" };
            crate::stdio::write_err(format_args!(
                "\ranalyze: agent {} of {n} done ({:.0} s){end}",
                a.agent,
                start.elapsed().as_secs_f64()
            ));
        }
    }
}

/// A file when one exists at that path, otherwise a preset or an edge list.
fn read_graph(arg: &str) -> anyhow::Result<Graph> {
    let path = Path::new(arg);
    if path.is_file() {
        let text = std::fs::read_to_string(path)
            .map_err(|e| bad_input(format!("cannot read Laplacian file '{arg}': {e}")))?;
        return Graph::from_laplacian_text(&text)
            .map_err(|e| bad_input(format!("Laplacian file '{arg}': {e}")));
    }
    Graph::parse(arg).map_err(|e| match e {
        GraphError::MalformedEdge(_)
        | GraphError::UnknownPreset(_)
        | GraphError::BadSize { .. }
        | GraphError::Empty => bad_input(format!(
            "graph '{arg}': {e}\n  ({GRAPH_FORMS}; no file '{arg}' exists)"
        )),
        _ => bad_input(format!("graph '{arg}': {e}")),
    })
}

fn bad_input(message: String) -> anyhow::Error {
    anyhow::Error::new(BadInput(message))
}

fn tables(name: &str, graph: &Graph, reports: &[AgentAnalysis], matrices: bool) -> String {
    let mut out = String::new();
    let n = graph.agent_count();
    let _ = writeln!(out, "graph {name}: {n} agents, system (8) with A = -L");
    let eigenvalues = reports
        .first()
        .map_or(Vec::new(), |r| r.eigenvalues.clone());
    let _ = writeln!(out, "eigenvalues of A: {}", list(&eigenvalues));
    if matrices {
        let _ = write!(out, "A =\n{}", graph.system_matrix());
    }
    for r in reports {
        let _ = writeln!(out, "\nagent {} (b = c = e_{})", r.agent, r.agent);
        let rows = [
            ("rank C", format!("{} of {n}", r.rank_c)),
            ("det C", r.det_c.to_string()),
            ("controllable", yes_no(r.controllable)),
            ("uncontrollable modes", list(&r.uncontrollable_modes)),
            ("stabilizable", yes_no(r.stabilizable)),
            ("rank O", format!("{} of {n}", r.rank_o)),
            ("det O", r.det_o.to_string()),
            ("observable", yes_no(r.observable)),
            ("unobservable modes", list(&r.unobservable_modes)),
            ("detectable", yes_no(r.detectable)),
        ];
        for (key, value) in rows {
            let _ = writeln!(out, "  {key:<22}{value}");
        }
        if matrices {
            let _ = write!(out, "  C =\n{}", r.controllability_matrix);
            let _ = write!(out, "  O =\n{}", r.observability_matrix);
        }
    }
    out
}

/// One agent's analysis, with the matrices when `--matrices` asks for them.
#[derive(serde::Serialize)]
struct AgentJson<'a> {
    #[serde(flatten)]
    analysis: &'a AgentAnalysis,
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    matrices: Option<MatricesJson>,
}

#[derive(serde::Serialize)]
struct MatricesJson {
    a: serde_json::Value,
    controllability_matrix: serde_json::Value,
    observability_matrix: serde_json::Value,
}

fn json(graph: &Graph, reports: &[AgentAnalysis], matrices: bool) -> anyhow::Result<String> {
    let values: Vec<AgentJson> = reports
        .iter()
        .map(|r| AgentJson {
            analysis: r,
            matrices: matrices.then(|| MatricesJson {
                a: matrix_json(&graph.system_matrix()),
                controllability_matrix: matrix_json(&r.controllability_matrix),
                observability_matrix: matrix_json(&r.observability_matrix),
            }),
        })
        .collect();
    Ok(serde_json::to_string_pretty(&values).context("serializing the analysis")? + "\n")
}

/// Rows of exact entries: integers as JSON numbers, other rationals as strings.
fn matrix_json(m: &RationalMatrix) -> serde_json::Value {
    (0..m.rows())
        .map(|i| {
            (0..m.cols())
                .map(|j| {
                    let v = m.get(i, j);
                    match v
                        .is_integer()
                        .then(|| v.to_string().parse::<i64>().ok())
                        .flatten()
                    {
                        Some(k) => serde_json::Value::from(k),
                        None => serde_json::Value::from(v.to_string()),
                    }
                })
                .collect::<Vec<_>>()
        })
        .collect::<Vec<_>>()
        .into()
}

fn list(values: &[Eigenvalue]) -> String {
    if values.is_empty() {
        return "none".into();
    }
    values
        .iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

fn yes_no(value: bool) -> String {
    if value { "yes" } else { "no" }.into()
}
