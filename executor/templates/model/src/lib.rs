//! A model of your own on Phalanx, as `phalanx new` wrote it: N agents on a ring reaching
//! consensus. Agent i integrates its input, `x_i' = u_i`, held over each period, and steers
//! towards its two neighbours with the Laplacian consensus protocol (Olfati-Saber and Murray,
//! IEEE TAC 2004): `u_i = k sum_{j in {i-1, i+1}} (x_j - x_i)`. Its packet carries its state
//! and the input it holds from then on, so a receiver moves a neighbour on to its own instant.
//!
//! Replace the law, the state and the packet with yours; `docs/own-agent.md` in the Phalanx
//! checkout explains every item.

use std::sync::Arc;

use agents::agent::{Agent, Model, Sample, Stamped, Start, Step};
use agents::instrument::CpuClock;
use executor::api::ScenarioText;

/// The embedded default: what `run` and `simulate` without a file run.
pub const DEFAULT_SCENARIO: &str = include_str!("default.toml");

/// The scenario's own table of this model, `[<NAME>]`: every key required, none other.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table {
    /// k, 1/s.
    pub gain: f64,
    /// x_i at t = 0, one per agent (at least 3, a ring).
    pub initial: Vec<f64>,
}

agents::body! {
    /// The packet, written in place in shared memory: fixed size, numbers only (the
    /// macro makes it `#[repr(C)]` and checks that every number a receiver reads is
    /// finite).
    layout = concat!(env!("CARGO_PKG_NAME"), ".packet.v1");
    pub struct Packet {
        /// The sender's state at its sample instant.
        pub state: f64,
        /// The input it holds from then on.
        pub input: f64,
    }
}

agents::record! {
    /// One sample of one agent: a row of `trajectories.csv` after the executor's
    /// `t_s,agent` (one column per field, named as the field).
    pub struct Row {
        pub state: f64,
        pub input: f64,
        /// `sum_j (x_j - x_i)` as the agent judged it at its sample.
        pub disagreement: f64,
        /// A neighbour's data ran out: the agent holds still.
        pub safe_stop: bool,
    }
}

/// What every agent shares: the validated table and the scenario's timing.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    pub table: Table,
    /// T, ns.
    pub period_ns: i64,
    /// How long a packet stays good after its stamp (M T), ns.
    pub reach_ns: i64,
}

/// The model: agent i reads agents i - 1 and i + 1 (mod N).
#[derive(Clone, Debug)]
pub struct Consensus {
    config: Arc<Config>,
    neighbours: Vec<Vec<usize>>,
}

impl Consensus {
    pub fn new(config: Config) -> Self {
        let n = config.table.initial.len();
        let neighbours = (0..n).map(|i| vec![(i + n - 1) % n, (i + 1) % n]).collect();
        Consensus { config: Arc::new(config), neighbours }
    }
}

/// One agent's law (it remembers nothing between samples).
#[derive(Clone, Debug)]
pub struct ConsensusAgent {
    neighbours: [usize; 2],
    config: Arc<Config>,
}

impl Agent<Consensus> for ConsensusAgent {
    /// The consensus law on each neighbour's newest packet (its start before the first),
    /// moved on to `now` under the input it holds. Runs between release and deadline on
    /// processes: no allocation, no blocking, no I/O.
    fn step<C: CpuClock>(
        &mut self,
        now: Sample,
        x: &f64,
        inbox: &[Option<Stamped<'_, Packet>>],
        out: &mut Packet,
        cpu: &C,
    ) -> Step<f64, Row> {
        let c0 = cpu.now_ns();
        let cfg = &*self.config;
        let (mut disagreement, mut safe_stop) = (0.0, false);
        for (packet, &j) in inbox.iter().zip(&self.neighbours) {
            let (xj, stamp_ns) = match packet {
                Some(p) => {
                    (p.body.state + p.body.input * seconds(now.t_ns - p.sample_ns), p.sample_ns)
                }
                None => (cfg.table.initial[j], 0),
            };
            disagreement += xj - x;
            safe_stop |= now.t_ns > stamp_ns + cfg.reach_ns;
        }
        let input = if safe_stop { 0.0 } else { cfg.table.gain * disagreement };
        *out = Packet { state: *x, input };
        let record = Row { state: *x, input, disagreement, safe_stop };
        // The model times its own step: its CPU per sample in the run's files.
        Step { input, record, safe_stop, cpu_ns: cpu.now_ns().saturating_sub(c0) }
    }
}

fn seconds(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

/// The required items. Two more have defaults: `safe_input` (what an agent applies when
/// its data ran out: no actuation, here 0) and `reach_ns` (how long a packet covers its
/// sender: the scenario's delay bound M T after its sample).
impl Model for Consensus {
    /// The scenario's `model = "..."`: the crate's name.
    const NAME: &'static str = env!("CARGO_PKG_NAME");
    type State = f64;
    type Input = f64;
    type Body = Packet;
    type Record = Row;
    type Agent = ConsensusAgent;

    fn period_ns(&self) -> i64 {
        self.config.period_ns
    }

    /// Per agent, whose packets it reads, in the order of its inbox.
    fn graph(&self) -> &[Vec<usize>] {
        &self.neighbours
    }

    /// An agent at the start of the run, or restarted after a crash: then it resumes
    /// where the packet it last published puts it at the restart instant.
    fn start(&self, id: usize, from: Start<'_, Packet>) -> (ConsensusAgent, f64) {
        let x = match from {
            Start::Initial => self.config.table.initial[id],
            Start::Resume { last, at_ns } => {
                last.body.state + last.body.input * seconds(at_ns - last.sample_ns)
            }
        };
        let neighbours = [self.neighbours[id][0], self.neighbours[id][1]];
        (ConsensusAgent { neighbours, config: Arc::clone(&self.config) }, x)
    }

    /// The true plant, in virtual time and on processes alike: exact under a held input.
    fn plant(&self, _id: usize, x: &f64, u: &f64, tau_ns: i64) -> f64 {
        x + u * seconds(tau_ns)
    }
}

/// What the executor needs besides: the default scenario, the key that sets the number
/// of agents (`bench scale` makes scenarios of N agents from the default with it), and how
/// the model reads its own table (the executor reads the shared ones: `period_ms`,
/// `[network]`, `[offsets]`, `[executor]`, ...).
impl executor::Executable for Consensus {
    const DEFAULT_SCENARIO: Option<&'static str> = Some(DEFAULT_SCENARIO);

    /// Bad input exits 2 before anything starts, naming the file, the key and the value.
    fn from_scenario(st: &ScenarioText, period_ns: i64, m: usize) -> anyhow::Result<Self> {
        let table: Table = st.model_table(Self::NAME)?;
        check(&table, period_ns).map_err(|e| executor::BadInput(format!("{}: {e}", st.name)))?;
        Ok(Consensus::new(Config { table, period_ns, reach_ns: m as i64 * period_ns }))
    }
}

/// The values of the table `[<NAME>]`, checked (a missing, unknown or mistyped key is
/// refused by `model_table` with its line).
fn check(t: &Table, period_ns: i64) -> Result<(), String> {
    let name = Consensus::NAME;
    if t.initial.len() < 3 || !t.initial.iter().all(|x| x.is_finite()) {
        return Err(format!("{name}.initial = {:?}: 3 or more finite numbers", t.initial));
    }
    // The ring's largest Laplacian eigenvalue is 4: the sampled law settles for k T < 1/2.
    if !(t.gain > 0.0 && t.gain * seconds(period_ns) < 0.5) {
        return Err(format!("{name}.gain = {}: > 0 and below 1 / (2 T)", t.gain));
    }
    Ok(())
}
