//! Information graphs of section II and their Laplacians: the presets (ring, chain, the
//! chain+ring cascade (20)), edge lists such as `1<=>2, 2->4` and Laplacians written out
//! in text. Agents are numbered from 1 as in the paper.

use num_traits::{Signed, Zero};

use super::exact::{Rational, RationalMatrix, integer};

/// The most agents a graph may have: the exact analysis is cubic in big rationals.
pub const MAX_AGENTS: usize = 256;

/// What is wrong with a graph description.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GraphError {
    #[error(
        "unknown preset '{0}': the presets are ring:N, chain:N and cascade:P:Q (a chain of P agents with a ring of Q agents at its last one)"
    )]
    UnknownPreset(String),
    #[error("'{text}': {field} must be an integer from {min} to {MAX_AGENTS}")]
    BadSize {
        text: String,
        field: &'static str,
        min: usize,
    },
    #[error(
        "malformed edge '{0}': write 'j->i' (i receives from j), 'i<-j' or 'i<=>j' with agent numbers from 1, edges separated by commas"
    )]
    MalformedEdge(String),
    #[error("edge '{edge}': unknown agent {agent}: agents are numbered from 1 to {MAX_AGENTS}")]
    UnknownAgent { edge: String, agent: String },
    #[error("self loop at agent {0}: an agent does not receive from itself (drop the edge)")]
    SelfLoop(usize),
    #[error("edge {from}->{to} is given twice: list each edge once")]
    DuplicateEdge { from: usize, to: usize },
    #[error("the edge list is empty: give at least one edge such as '1<=>2'")]
    Empty,
    #[error("agent {0} is in no edge: number the agents 1..n without gaps")]
    MissingAgent(usize),
    #[error(
        "the graph is disconnected: agents {reached} share no edge with agent {unreached}; connect every agent"
    )]
    Disconnected { reached: String, unreached: usize },
    #[error(
        "line {line}, entry {entry}: '{text}' is not a number (write integers, decimals or fractions like 1/2)"
    )]
    BadEntry {
        line: usize,
        entry: usize,
        text: String,
    },
    #[error("the Laplacian has {rows} rows but row {row} has {entries} entries: it must be square")]
    NotSquare {
        rows: usize,
        row: usize,
        entries: usize,
    },
    #[error(
        "row {row} sums to {sum}: every row of a Laplacian sums to 0 (L 1 = 0), so set L[{row}][{row}] to minus the rest of the row"
    )]
    RowSum { row: usize, sum: String },
    #[error(
        "entry L[{row}][{col}] = {value} is positive: off-diagonal entries are minus the edge weights and must be <= 0"
    )]
    PositiveOffDiagonal {
        row: usize,
        col: usize,
        value: String,
    },
    #[error("agent {agent} is not in this graph: choose an agent from 1 to {n}")]
    AgentOutOfRange { agent: usize, n: usize },
}

/// A connected information graph, held as its Laplacian `L` (row i: agent i's inputs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Graph {
    laplacian: RationalMatrix,
}

impl Graph {
    /// Parses a preset (`ring:N`, `chain:N`, `cascade:P:Q`) or an edge list.
    pub fn parse(text: &str) -> Result<Self, GraphError> {
        let text = text.trim();
        let mut parts = text.split(':');
        match parts.next() {
            Some("ring") => Self::ring(preset_size(text, &mut parts, "N", 2)?),
            Some("chain") => Self::chain(preset_size(text, &mut parts, "N", 2)?),
            Some("cascade") => {
                let p = preset_size(text, &mut parts, "P", 1)?;
                let q = preset_size(text, &mut parts, "Q", 2)?;
                Self::cascade(p, q)
            }
            _ if text.contains(':') => Err(GraphError::UnknownPreset(text.to_string())),
            _ => Self::from_edge_list(text),
        }
    }

    /// The ring (10): agent i receives from i+1, agent n from agent 1.
    pub fn ring(n: usize) -> Result<Self, GraphError> {
        let edges: Vec<Edge> = (1..=n)
            .map(|i| Edge {
                from: i % n + 1,
                to: i,
            })
            .collect();
        Self::from_edges(&edges)
    }

    /// The undirected chain (16): 1<=>2<=>...<=>n.
    pub fn chain(n: usize) -> Result<Self, GraphError> {
        let edges: Vec<Edge> = (1..n).flat_map(|i| Edge::both(i, i + 1)).collect();
        Self::from_edges(&edges)
    }

    /// The cascade (20) and its family (Remark 1): the chain 1<=>...<=>P and a ring of Q
    /// agents P, P+1, ..., P+Q-1 in which each receives from the next and the last from P
    /// (`cascade:3:4` is 1<=>2<=>3, 3->6->5->4->3).
    pub fn cascade(p: usize, q: usize) -> Result<Self, GraphError> {
        let mut edges: Vec<Edge> = (1..p).flat_map(|i| Edge::both(i, i + 1)).collect();
        let ring: Vec<usize> = (p..p + q).collect();
        for (k, &to) in ring.iter().enumerate() {
            edges.push(Edge {
                from: ring[(k + 1) % q],
                to,
            });
        }
        Self::from_edges(&edges)
    }

    /// Parses an edge list: `j->i` (i receives from j), `i<-j`, `i<=>j`, chained as in
    /// `1<=>2<=>3` and separated by commas, semicolons or new lines.
    pub fn from_edge_list(text: &str) -> Result<Self, GraphError> {
        let mut edges = Vec::new();
        for term in text.split([',', ';', '\n']).map(str::trim) {
            if term.is_empty() {
                continue;
            }
            parse_term(term, &mut edges)?;
        }
        Self::from_edges(&edges)
    }

    /// Parses a Laplacian written row by row: entries separated by spaces or commas, rows
    /// by new lines or `;`, `#` starts a comment, brackets are ignored.
    pub fn from_laplacian_text(text: &str) -> Result<Self, GraphError> {
        let mut rows: Vec<Vec<Rational>> = Vec::new();
        for (line_no, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("");
            for row_text in line.split(';') {
                let row_text = row_text.replace(['[', ']'], " ");
                let cells: Vec<&str> = row_text
                    .split([' ', '\t', ','])
                    .filter(|c| !c.is_empty())
                    .collect();
                if cells.is_empty() {
                    continue;
                }
                let row = cells
                    .iter()
                    .enumerate()
                    .map(|(k, cell)| {
                        parse_rational(cell).ok_or_else(|| GraphError::BadEntry {
                            line: line_no + 1,
                            entry: k + 1,
                            text: (*cell).to_string(),
                        })
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                rows.push(row);
            }
        }
        if rows.is_empty() {
            return Err(GraphError::BadSize {
                text: "(empty Laplacian)".into(),
                field: "the number of rows",
                min: 2,
            });
        }
        if rows.len() > MAX_AGENTS || rows.len() < 2 {
            return Err(GraphError::BadSize {
                text: format!("{} rows", rows.len()),
                field: "the number of rows",
                min: 2,
            });
        }
        if let Some((row, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != rows.len()) {
            return Err(GraphError::NotSquare {
                rows: rows.len(),
                row: row + 1,
                entries: r.len(),
            });
        }
        Self::from_laplacian(RationalMatrix::from_rows(rows))
    }

    /// Validates a square Laplacian: rows sum to 0, off-diagonal entries are <= 0, and the
    /// graph is connected.
    pub fn from_laplacian(laplacian: RationalMatrix) -> Result<Self, GraphError> {
        let n = laplacian.rows();
        for i in 0..n {
            let mut sum = Rational::zero();
            for j in 0..n {
                let v = laplacian.get(i, j);
                if i != j && v.is_positive() {
                    return Err(GraphError::PositiveOffDiagonal {
                        row: i + 1,
                        col: j + 1,
                        value: v.to_string(),
                    });
                }
                sum += v;
            }
            if !sum.is_zero() {
                return Err(GraphError::RowSum {
                    row: i + 1,
                    sum: sum.to_string(),
                });
            }
        }
        let graph = Self { laplacian };
        graph.check_connected()?;
        Ok(graph)
    }

    fn from_edges(edges: &[Edge]) -> Result<Self, GraphError> {
        let n = edges
            .iter()
            .map(|e| e.from.max(e.to))
            .max()
            .ok_or(GraphError::Empty)?;
        let mut laplacian = RationalMatrix::zeros(n, n);
        let mut seen = vec![false; n];
        for e in edges {
            let (i, j) = (e.to - 1, e.from - 1);
            if i == j {
                return Err(GraphError::SelfLoop(e.to));
            }
            if !laplacian.get(i, j).is_zero() {
                return Err(GraphError::DuplicateEdge {
                    from: e.from,
                    to: e.to,
                });
            }
            laplacian.set(i, j, integer(-1));
            let d = laplacian.get(i, i) + integer(1);
            laplacian.set(i, i, d);
            seen[i] = true;
            seen[j] = true;
        }
        if let Some(k) = seen.iter().position(|s| !s) {
            return Err(GraphError::MissingAgent(k + 1));
        }
        Self::from_laplacian(laplacian)
    }

    /// Weak connectivity: every agent is reached from agent 1 along edges of either direction.
    fn check_connected(&self) -> Result<(), GraphError> {
        let n = self.agent_count();
        let mut reached = vec![false; n];
        let mut stack = vec![0];
        reached[0] = true;
        while let Some(i) = stack.pop() {
            for (j, seen) in reached.iter_mut().enumerate() {
                let linked =
                    !self.laplacian.get(i, j).is_zero() || !self.laplacian.get(j, i).is_zero();
                if linked && !*seen {
                    *seen = true;
                    stack.push(j);
                }
            }
        }
        match reached.iter().position(|r| !r) {
            None => Ok(()),
            Some(unreached) => {
                let names: Vec<String> = (0..n)
                    .filter(|&i| reached[i])
                    .map(|i| (i + 1).to_string())
                    .collect();
                Err(GraphError::Disconnected {
                    reached: names.join(", "),
                    unreached: unreached + 1,
                })
            }
        }
    }

    /// The number of agents n.
    pub fn agent_count(&self) -> usize {
        self.laplacian.rows()
    }

    /// The Laplacian L.
    pub fn laplacian(&self) -> &RationalMatrix {
        &self.laplacian
    }

    /// The system matrix `A = -L` of (8).
    pub fn system_matrix(&self) -> RationalMatrix {
        self.laplacian.negated()
    }

    /// Balanced (section II): every column also sums to 0, so `1^T L = 0` (property 3) and
    /// the centre of mass moves only with the leader's input.
    pub fn is_balanced(&self) -> bool {
        let n = self.agent_count();
        (0..n).all(|j| {
            (0..n)
                .map(|i| self.laplacian.get(i, j))
                .fold(Rational::zero(), |acc, v| acc + v)
                .is_zero()
        })
    }

    /// Checks that `agent` (numbered from 1) is in the graph and returns it.
    pub fn agent(&self, agent: usize) -> Result<usize, GraphError> {
        if (1..=self.agent_count()).contains(&agent) {
            Ok(agent)
        } else {
            Err(GraphError::AgentOutOfRange {
                agent,
                n: self.agent_count(),
            })
        }
    }
}

/// `to` receives `xdot_from`.
#[derive(Clone, Copy, Debug)]
struct Edge {
    from: usize,
    to: usize,
}

impl Edge {
    fn both(a: usize, b: usize) -> [Edge; 2] {
        [Edge { from: a, to: b }, Edge { from: b, to: a }]
    }
}

fn preset_size<'a>(
    text: &str,
    parts: &mut impl Iterator<Item = &'a str>,
    field: &'static str,
    min: usize,
) -> Result<usize, GraphError> {
    let bad = || GraphError::BadSize {
        text: text.to_string(),
        field,
        min,
    };
    let value: usize = parts
        .next()
        .ok_or_else(bad)?
        .trim()
        .parse()
        .map_err(|_| bad())?;
    if (min..=MAX_AGENTS).contains(&value) {
        Ok(value)
    } else {
        Err(bad())
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Arrow {
    /// `j->i`: the right agent receives from the left one.
    Right,
    /// `i<-j`: the left agent receives from the right one.
    Left,
    /// `i<=>j`: both.
    Both,
}

/// Parses one term such as `1<=>2<=>3` or `3->6->5` into edges.
fn parse_term(term: &str, edges: &mut Vec<Edge>) -> Result<(), GraphError> {
    let malformed = || GraphError::MalformedEdge(term.to_string());
    let mut agents = Vec::new();
    let mut arrows = Vec::new();
    let mut rest = term;
    loop {
        rest = rest.trim_start();
        let digits = rest.len() - rest.trim_start_matches(|c: char| c.is_ascii_digit()).len();
        if digits == 0 {
            return Err(malformed());
        }
        let number = &rest[..digits];
        match number.parse::<usize>() {
            Ok(agent) if (1..=MAX_AGENTS).contains(&agent) => agents.push(agent),
            _ => {
                return Err(GraphError::UnknownAgent {
                    edge: term.to_string(),
                    agent: number.to_string(),
                });
            }
        }
        rest = rest[digits..].trim_start();
        if rest.is_empty() {
            break;
        }
        let (arrow, len) = if rest.starts_with("<=>") {
            (Arrow::Both, 3)
        } else if rest.starts_with("->") {
            (Arrow::Right, 2)
        } else if rest.starts_with("<-") {
            (Arrow::Left, 2)
        } else {
            return Err(malformed());
        };
        arrows.push(arrow);
        rest = &rest[len..];
    }
    if arrows.is_empty() {
        return Err(malformed());
    }
    for (k, arrow) in arrows.iter().enumerate() {
        let (a, b) = (agents[k], agents[k + 1]);
        match arrow {
            Arrow::Right => edges.push(Edge { from: a, to: b }),
            Arrow::Left => edges.push(Edge { from: b, to: a }),
            Arrow::Both => edges.extend(Edge::both(a, b)),
        }
    }
    Ok(())
}

/// An exact rational from `3`, `-0.25` or `1/3`.
fn parse_rational(text: &str) -> Option<Rational> {
    if let Some((num, den)) = text.split_once('/') {
        let num: num_bigint::BigInt = num.parse().ok()?;
        let den: num_bigint::BigInt = den.parse().ok()?;
        return (!den.is_zero()).then(|| Rational::new(num, den));
    }
    let (negative, digits) = match text.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, text.strip_prefix('+').unwrap_or(text)),
    };
    let (whole, fraction) = digits.split_once('.').unwrap_or((digits, ""));
    if whole.is_empty() && fraction.is_empty()
        || !whole
            .chars()
            .chain(fraction.chars())
            .all(|c| c.is_ascii_digit())
    {
        return None;
    }
    let mantissa: num_bigint::BigInt = format!("{whole}{fraction}").parse().ok()?;
    let scale = num_bigint::BigInt::from(10).pow(u32::try_from(fraction.len()).ok()?);
    let value = Rational::new(mantissa, scale);
    Some(if negative { -value } else { value })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn laplacian(rows: &[&[i64]]) -> RationalMatrix {
        RationalMatrix::from_integer_rows(rows)
    }

    #[test]
    fn ring_and_chain_of_three_have_the_laplacians_of_eqs_1_and_3() {
        let cases: [(&str, &[&[i64]]); 2] = [
            ("ring:3", &[&[-1, 1, 0], &[0, -1, 1], &[1, 0, -1]]),
            ("chain:3", &[&[-1, 1, 0], &[1, -2, 1], &[0, 1, -1]]),
        ];
        for (text, rows) in cases {
            let g = Graph::parse(text).unwrap();
            assert_eq!(g.system_matrix(), laplacian(rows), "{text}");
        }
    }

    #[test]
    fn cascade_3_4_is_the_topology_of_eq_20() {
        let g = Graph::parse("cascade:3:4").unwrap();
        let expected = laplacian(&[
            &[-1, 1, 0, 0, 0, 0],
            &[1, -2, 1, 0, 0, 0],
            &[0, 1, -2, 1, 0, 0],
            &[0, 0, 0, -1, 1, 0],
            &[0, 0, 0, 0, -1, 1],
            &[0, 0, 1, 0, 0, -1],
        ]);
        assert_eq!(g.system_matrix(), expected);
        let listed = Graph::parse("1<=>2<=>3, 3->6->5->4->3").unwrap();
        assert_eq!(listed, g);
    }

    #[test]
    fn edge_list_reads_arrows_as_who_receives_from_whom() {
        let g = Graph::parse("1<=>2, 2->4, 4->3, 3->2, 4<=>5").unwrap();
        assert_eq!(g.agent_count(), 5);
        let l = g.laplacian();
        // Agent 4 receives from 2 and 5; agent 2 receives from 1 and 3.
        assert_eq!(l.get(3, 1), &integer(-1));
        assert_eq!(l.get(3, 4), &integer(-1));
        assert_eq!(l.get(3, 3), &integer(2));
        assert_eq!(l.get(1, 3), &integer(0));
        assert_eq!(l.get(1, 2), &integer(-1));
        assert_eq!(
            Graph::parse("2<-1, 1<-2").unwrap(),
            Graph::parse("1<=>2").unwrap()
        );
    }

    #[test]
    fn ring_and_cascade_are_balanced_and_a_star_digraph_is_not() {
        assert!(Graph::parse("ring:5").unwrap().is_balanced());
        assert!(Graph::parse("cascade:2:3").unwrap().is_balanced());
        assert!(!Graph::parse("1->2, 1->3").unwrap().is_balanced());
    }

    #[test]
    fn laplacian_text_accepts_integers_decimals_fractions_and_comments() {
        let text = "# weighted chain\n[0.5 -0.5 0]\n-1/2, 1.5, -1\n0 -1 1 # last\n";
        let g = Graph::from_laplacian_text(text).unwrap();
        assert_eq!(g.laplacian().get(1, 0), &(integer(-1) / integer(2)));
        assert_eq!(g.laplacian().get(1, 1), &(integer(3) / integer(2)));
        let inline = Graph::from_laplacian_text("1 -1; -1 1").unwrap();
        assert_eq!(inline, Graph::parse("chain:2").unwrap());
    }

    #[test]
    fn bad_graphs_are_rejected_with_the_reason() {
        let cases: &[(&str, GraphError)] = &[
            ("2->2, 1->2", GraphError::SelfLoop(2)),
            (
                "0->1",
                GraphError::UnknownAgent {
                    edge: "0->1".into(),
                    agent: "0".into(),
                },
            ),
            ("1-2", GraphError::MalformedEdge("1-2".into())),
            ("1->", GraphError::MalformedEdge("1->".into())),
            ("1 2", GraphError::MalformedEdge("1 2".into())),
            ("1->2, 1->2", GraphError::DuplicateEdge { from: 1, to: 2 }),
            ("1<=>2, 4<=>5", GraphError::MissingAgent(3)),
            (
                "1<=>2, 3<=>4",
                GraphError::Disconnected {
                    reached: "1, 2".into(),
                    unreached: 3,
                },
            ),
            ("", GraphError::Empty),
            ("star:3", GraphError::UnknownPreset("star:3".into())),
        ];
        for (text, expected) in cases {
            assert_eq!(&Graph::parse(text).unwrap_err(), expected, "graph '{text}'");
        }
        assert!(matches!(
            Graph::parse("ring:1"),
            Err(GraphError::BadSize { .. })
        ));
        assert!(matches!(
            Graph::parse("cascade:3"),
            Err(GraphError::BadSize { .. })
        ));
        assert!(matches!(
            Graph::parse("chain:100000"),
            Err(GraphError::BadSize { .. })
        ));
    }

    #[test]
    fn bad_laplacians_are_rejected_with_the_offending_entry() {
        assert_eq!(
            Graph::from_laplacian_text("1 -1\n0 1").unwrap_err(),
            GraphError::RowSum {
                row: 2,
                sum: "1".into()
            }
        );
        assert_eq!(
            Graph::from_laplacian_text("-1 1\n1 -1").unwrap_err(),
            GraphError::PositiveOffDiagonal {
                row: 1,
                col: 2,
                value: "1".into()
            }
        );
        assert!(matches!(
            Graph::from_laplacian_text("1 -1 0\n-1 1"),
            Err(GraphError::NotSquare {
                row: 1,
                entries: 3,
                ..
            })
        ));
        assert!(matches!(
            Graph::from_laplacian_text("1 x\n-1 1"),
            Err(GraphError::BadEntry {
                line: 1,
                entry: 2,
                ..
            })
        ));
        assert!(matches!(
            Graph::from_laplacian_text("0 0\n0 0"),
            Err(GraphError::Disconnected { .. })
        ));
    }

    #[test]
    fn agent_numbers_outside_the_graph_are_refused() {
        let g = Graph::parse("ring:3").unwrap();
        assert_eq!(g.agent(3), Ok(3));
        assert_eq!(
            g.agent(0),
            Err(GraphError::AgentOutOfRange { agent: 0, n: 3 })
        );
        assert_eq!(
            g.agent(4),
            Err(GraphError::AgentOutOfRange { agent: 4, n: 3 })
        );
    }
}
