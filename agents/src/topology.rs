//! The communication digraph of seed 001, section 3: weights `a_ij > 0` iff agent i
//! receives from agent j, agent 0 the leader.
//!
//! A topology is valid only if (1) agent 0 is the root of a spanning tree, (2) indices
//! follow breadth-first order from the leader, (3) `a_ij = 0` for `j >= i`, and
//! (4) `sum_j a_ij = 1` for every follower i. Then every agent's information comes from
//! lower indices only, which is what lets predictions be computed leader first.

use serde::{Deserialize, Serialize};

/// An edge `from -> to`: agent `to` receives from agent `from` with weight `a_to,from`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Edge {
    pub from: usize,
    pub to: usize,
    #[serde(default = "unit_weight")]
    pub weight: f64,
}

fn unit_weight() -> f64 {
    1.0
}

/// Most agents a topology may hold, the leader included: a bound that catches a typo
/// (`chain:30000000`) before it is allocated.
pub const MAX_AGENTS: usize = 1024;

/// Why a topology is invalid; each names the edge, row or agent at fault.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum TopologyError {
    #[error(
        "unknown preset `{0}`: use `star:N` or `chain:N` (N agents including the leader, N >= 2), or list `edges`"
    )]
    UnknownPreset(String),
    #[error("preset `{0}` needs N >= 2 agents (the leader and at least one follower)")]
    TooSmall(String),
    #[error("preset `{0}` has more than {MAX_AGENTS} agents, the most a topology may hold")]
    TooLarge(String),
    #[error(
        "edge {from}->{to}: agent indices must be below {MAX_AGENTS}, the most agents a topology may hold"
    )]
    IndexTooLarge { from: usize, to: usize },
    #[error("no edges: list at least one edge, e.g. {{ from = 0, to = 1 }}")]
    Empty,
    #[error("edge {from}->{to}: weight {weight} must be a finite number > 0")]
    BadWeight { from: usize, to: usize, weight: f64 },
    #[error("edge {from}->{to} is a self loop: an agent does not receive from itself")]
    SelfLoop { from: usize, to: usize },
    #[error("edge {from}->{to} appears twice: list each edge once")]
    Duplicate { from: usize, to: usize },
    #[error("edge {from}->{to} points at the leader: agent 0 receives from nobody (condition 1)")]
    IntoLeader { from: usize, to: usize },
    #[error(
        "edge {from}->{to}: a_ij must be 0 for j >= i, so agents receive only from lower indices (condition 3); renumber the agents"
    )]
    NotLowerTriangular { from: usize, to: usize },
    #[error(
        "agent {0} receives from nobody, so the leader is not the root of a spanning tree (condition 1); add an edge into agent {0}"
    )]
    Unreached(usize),
    #[error(
        "row {row}: the weights into agent {row} sum to {sum}, not 1 (condition 4); scale them, e.g. two parents with weight 0.5 each"
    )]
    RowSum { row: usize, sum: f64 },
    #[error(
        "agent {late} (hop {late_hop} from the leader) is numbered before agent {early} (hop {early_hop}): indices must follow breadth-first order (condition 2)"
    )]
    NotBreadthFirst {
        late: usize,
        late_hop: usize,
        early: usize,
        early_hop: usize,
    },
}

/// A validated topology.
#[derive(Clone, Debug, PartialEq)]
pub struct Topology {
    /// `parents[i]`: the agents i receives from, with `a_ij`, in increasing j.
    parents: Vec<Vec<(usize, f64)>>,
    /// `children[j]`: the agents that receive from j, increasing.
    children: Vec<Vec<usize>>,
    depth: Vec<usize>,
    hops: Vec<usize>,
}

impl Topology {
    /// `star:N` or `chain:N` (N agents, including the leader).
    pub fn preset(spec: &str) -> Result<Topology, TopologyError> {
        let unknown = || TopologyError::UnknownPreset(spec.to_string());
        let (kind, n) = spec.split_once(':').ok_or_else(unknown)?;
        let n: usize = n.trim().parse().map_err(|_| unknown())?;
        if n < 2 {
            return Err(TopologyError::TooSmall(spec.to_string()));
        }
        if n > MAX_AGENTS {
            return Err(TopologyError::TooLarge(spec.to_string()));
        }
        let edges: Vec<Edge> = match kind.trim() {
            "star" => (1..n)
                .map(|i| Edge {
                    from: 0,
                    to: i,
                    weight: 1.0,
                })
                .collect(),
            "chain" => (1..n)
                .map(|i| Edge {
                    from: i - 1,
                    to: i,
                    weight: 1.0,
                })
                .collect(),
            _ => return Err(unknown()),
        };
        Topology::from_edges(&edges)
    }

    /// Validates conditions 1-4 for an explicit list of weighted edges.
    pub fn from_edges(edges: &[Edge]) -> Result<Topology, TopologyError> {
        if edges.is_empty() {
            return Err(TopologyError::Empty);
        }
        if let Some(e) = edges.iter().find(|e| e.from.max(e.to) >= MAX_AGENTS) {
            return Err(TopologyError::IndexTooLarge {
                from: e.from,
                to: e.to,
            });
        }
        let n = edges.iter().map(|e| e.from.max(e.to)).max().unwrap_or(0) + 1;
        let mut parents: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        for e in edges {
            if !(e.weight.is_finite() && e.weight > 0.0) {
                return Err(TopologyError::BadWeight {
                    from: e.from,
                    to: e.to,
                    weight: e.weight,
                });
            }
            if e.from == e.to {
                return Err(TopologyError::SelfLoop {
                    from: e.from,
                    to: e.to,
                });
            }
            if e.to == 0 {
                return Err(TopologyError::IntoLeader {
                    from: e.from,
                    to: e.to,
                });
            }
            if e.from > e.to {
                return Err(TopologyError::NotLowerTriangular {
                    from: e.from,
                    to: e.to,
                });
            }
            if parents[e.to].iter().any(|&(j, _)| j == e.from) {
                return Err(TopologyError::Duplicate {
                    from: e.from,
                    to: e.to,
                });
            }
            parents[e.to].push((e.from, e.weight));
        }
        for (i, row) in parents.iter_mut().enumerate().skip(1) {
            if row.is_empty() {
                return Err(TopologyError::Unreached(i));
            }
            row.sort_by_key(|&(j, _)| j);
            let sum: f64 = row.iter().map(|&(_, a)| a).sum();
            if (sum - 1.0).abs() > 1e-9 {
                return Err(TopologyError::RowSum { row: i, sum });
            }
        }
        // Every follower has a lower-index parent, so by induction all are reachable from 0.
        let mut children = vec![Vec::new(); n];
        for (i, row) in parents.iter().enumerate() {
            for &(j, _) in row {
                children[j].push(i);
            }
        }
        let mut hops = vec![0usize; n];
        for i in 1..n {
            hops[i] = parents[i]
                .iter()
                .map(|&(j, _)| hops[j] + 1)
                .min()
                .unwrap_or(0);
        }
        for i in 1..n {
            if hops[i] < hops[i - 1] {
                return Err(TopologyError::NotBreadthFirst {
                    late: i,
                    late_hop: hops[i],
                    early: i - 1,
                    early_hop: hops[i - 1],
                });
            }
        }
        let mut depth = vec![1usize; n];
        for j in (0..n).rev() {
            depth[j] = 1 + children[j].iter().map(|&c| depth[c]).max().unwrap_or(0);
        }
        Ok(Topology {
            parents,
            children,
            depth,
            hops,
        })
    }

    /// Number of agents, leader included.
    pub fn len(&self) -> usize {
        self.parents.len()
    }

    /// Always false: a valid topology has a leader and a follower.
    pub fn is_empty(&self) -> bool {
        self.parents.is_empty()
    }

    pub fn parents(&self, i: usize) -> &[(usize, f64)] {
        &self.parents[i]
    }

    pub fn children(&self, i: usize) -> &[usize] {
        &self.children[i]
    }

    /// `d_i`: the most nodes on a path from i down to a leaf, both ends counted.
    pub fn depth(&self, i: usize) -> usize {
        self.depth[i]
    }

    /// Fewest hops from the leader to i.
    pub fn hops(&self, i: usize) -> usize {
        self.hops[i]
    }

    /// All agents i receives information from, directly or through others, increasing.
    pub fn ancestors(&self, i: usize) -> Vec<usize> {
        let mut seen = vec![false; self.len()];
        let mut stack: Vec<usize> = self.parents[i].iter().map(|&(j, _)| j).collect();
        while let Some(j) = stack.pop() {
            if !seen[j] {
                seen[j] = true;
                stack.extend(self.parents[j].iter().map(|&(p, _)| p));
            }
        }
        (0..self.len()).filter(|&j| seen[j]).collect()
    }

    /// The edges, in (to, from) order.
    pub fn edges(&self) -> Vec<Edge> {
        let mut out = Vec::new();
        for (i, row) in self.parents.iter().enumerate() {
            for &(j, a) in row {
                out.push(Edge {
                    from: j,
                    to: i,
                    weight: a,
                });
            }
        }
        out
    }
}

/// How long each agent's published horizon is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HorizonRule {
    /// The paper's `H_i = (d_i + 1) M` for agents with followers.
    Paper,
    /// The least sufficient `H_i = (d_i - 1) M`: every parent j of i needs `H_j >= H_i + M`.
    Minimal,
}

impl HorizonRule {
    pub fn as_str(self) -> &'static str {
        match self {
            HorizonRule::Paper => "paper",
            HorizonRule::Minimal => "minimal",
        }
    }

    /// `H_i`, in samples. Leaves have no followers and publish no predictions.
    pub fn horizon(self, topology: &Topology, i: usize, m: usize) -> usize {
        if topology.children(i).is_empty() {
            return 0;
        }
        let d = topology.depth(i);
        match self {
            HorizonRule::Paper => (d + 1) * m,
            HorizonRule::Minimal => (d - 1) * m,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn e(from: usize, to: usize, weight: f64) -> Edge {
        Edge { from, to, weight }
    }

    #[test]
    fn star_and_chain_depths_match_section_3() {
        let star = Topology::preset("star:3").unwrap();
        assert_eq!((0..3).map(|i| star.depth(i)).collect::<Vec<_>>(), [2, 1, 1]);
        let chain = Topology::preset("chain:3").unwrap();
        assert_eq!(
            (0..3).map(|i| chain.depth(i)).collect::<Vec<_>>(),
            [3, 2, 1]
        );
        assert_eq!(chain.ancestors(2), [0, 1]);
    }

    #[test]
    fn mixed_dag_with_half_weights_is_valid() {
        let t = Topology::from_edges(&[e(0, 1, 1.0), e(0, 2, 0.5), e(1, 2, 0.5)]).unwrap();
        assert_eq!(t.parents(2), &[(0, 0.5), (1, 0.5)]);
        assert_eq!(t.depth(0), 3);
        assert_eq!(t.hops(2), 1);
    }

    #[test]
    fn horizon_rules_follow_depth() {
        let chain = Topology::preset("chain:3").unwrap();
        let paper: Vec<_> = (0..3)
            .map(|i| HorizonRule::Paper.horizon(&chain, i, 5))
            .collect();
        let minimal: Vec<_> = (0..3)
            .map(|i| HorizonRule::Minimal.horizon(&chain, i, 5))
            .collect();
        assert_eq!(paper, [20, 15, 0]);
        assert_eq!(minimal, [10, 5, 0]);
    }

    #[test]
    fn each_violated_condition_gives_its_own_error() {
        use TopologyError::*;
        // Condition 1: agent 2 receives from nobody.
        assert_eq!(
            Topology::from_edges(&[e(0, 1, 1.0), e(0, 3, 1.0)]).unwrap_err(),
            Unreached(2)
        );
        assert_eq!(
            Topology::from_edges(&[e(1, 0, 1.0)]).unwrap_err(),
            IntoLeader { from: 1, to: 0 }
        );
        // Condition 2: agent 2 is one hop away but numbered after a two-hop agent.
        assert_eq!(
            Topology::from_edges(&[e(0, 1, 1.0), e(1, 2, 1.0), e(0, 3, 1.0)]).unwrap_err(),
            NotBreadthFirst {
                late: 3,
                late_hop: 1,
                early: 2,
                early_hop: 2
            }
        );
        // Condition 3.
        assert_eq!(
            Topology::from_edges(&[e(0, 1, 0.5), e(2, 1, 0.5), e(0, 2, 1.0)]).unwrap_err(),
            NotLowerTriangular { from: 2, to: 1 }
        );
        // Condition 4.
        assert_eq!(
            Topology::from_edges(&[e(0, 1, 0.7)]).unwrap_err(),
            RowSum { row: 1, sum: 0.7 }
        );
        assert_eq!(
            Topology::from_edges(&[e(1, 1, 1.0)]).unwrap_err(),
            SelfLoop { from: 1, to: 1 }
        );
        assert_eq!(
            Topology::from_edges(&[e(0, 1, -1.0)]).unwrap_err(),
            BadWeight {
                from: 0,
                to: 1,
                weight: -1.0
            }
        );
        assert_eq!(
            Topology::from_edges(&[e(0, 1, 1.0), e(0, 1, 1.0)]).unwrap_err(),
            Duplicate { from: 0, to: 1 }
        );
        assert!(matches!(Topology::preset("ring:3"), Err(UnknownPreset(_))));
        assert!(matches!(Topology::preset("star:1"), Err(TooSmall(_))));
        assert!(matches!(
            Topology::preset("chain:5000000000"),
            Err(TooLarge(_))
        ));
        assert_eq!(
            Topology::from_edges(&[e(0, usize::MAX, 1.0)]).unwrap_err(),
            IndexTooLarge {
                from: 0,
                to: usize::MAX
            }
        );
    }
}
