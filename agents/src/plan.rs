//! The validated, immutable description of a formation that every controller shares:
//! timing, the law's constants, topology, gains, horizons, formation and reference.

use crate::formation::Formation;
use crate::kinematics::Wheels;
use crate::laws::{Gain, LawParams};
use crate::packet::Mode;
use crate::reference::Reference;
use crate::topology::{HorizonRule, Topology};

/// Everything the control code of every agent needs, identical in every process.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// T, ns.
    pub period_ns: i64,
    pub law: LawParams,
    /// M: the delay bound in samples.
    pub m: usize,
    /// Start moment `ts = d_0 M T`, ns since t0.
    pub ts_ns: i64,
    pub mode: Mode,
    pub horizon_rule: HorizonRule,
    pub topology: Topology,
    /// `K_i` per agent.
    pub gains: Vec<Gain>,
    /// `H_i` per agent.
    pub horizons: Vec<usize>,
    pub formation: Formation,
    pub reference: Reference,
    /// The differential drive under each unicycle (its records' wheel speeds, eq. (53)).
    pub wheels: Wheels,
}

impl Plan {
    /// A plan with horizons from `rule`, `ts = d_0 M T` and the default [`Wheels`].
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        period_ns: i64,
        law: LawParams,
        m: usize,
        mode: Mode,
        horizon_rule: HorizonRule,
        topology: Topology,
        gains: Vec<Gain>,
        formation: Formation,
        reference: Reference,
    ) -> Plan {
        let horizons = (0..topology.len())
            .map(|i| horizon_rule.horizon(&topology, i, m))
            .collect();
        let ts_ns = (topology.depth(0) * m) as i64 * period_ns;
        Plan {
            period_ns,
            law,
            m,
            ts_ns,
            mode,
            horizon_rule,
            topology,
            gains,
            horizons,
            formation,
            reference,
            wheels: Wheels::DEFAULT,
        }
    }

    /// Number of agents, leader included.
    pub fn agents(&self) -> usize {
        self.topology.len()
    }

    /// Seconds since t0 for ns since t0.
    pub fn seconds(ns: i64) -> f64 {
        ns as f64 * 1e-9
    }

    pub fn ts_s(&self) -> f64 {
        Plan::seconds(self.ts_ns)
    }

    /// The delay bound `M T`, ns.
    pub fn bound_ns(&self) -> i64 {
        self.m as i64 * self.period_ns
    }
}
