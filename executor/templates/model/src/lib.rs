//! A model of your own on Phalanx, as `phalanx new` wrote it: N agents on a ring reaching
//! consensus. Agent i integrates its input, `x_i' = u_i`, held over each period, and steers
//! towards its two neighbours with the Laplacian consensus protocol (Olfati-Saber and Murray,
//! IEEE TAC 2004): `u_i = k sum_{j in {i-1, i+1}} (x_j - x_i)`. Its packet carries its state
//! and the input it holds from then on, so a receiver moves a neighbour on to its own instant.
//!
//! Replace the law, the state and the packet with yours; `docs/own-agent.md` in the Phalanx
//! checkout explains every item.

use std::sync::Arc;

use agents::agent::{Agent, Body, BodyError, Model, Record, Sample, Stamped, Step, Value};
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

/// The packet, written in place in shared memory: fixed size, `#[repr(C)]`, numbers only.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Packet {
    /// The sender's state at its sample instant.
    pub state: f64,
    /// The input it holds from then on.
    pub input: f64,
}

// SAFETY: `#[repr(C)]`, two f64 and no padding: every byte is initialised, every bit
// pattern is a value, no pointers.
unsafe impl Body for Packet {
    /// Checked on both ends of every link: change it whenever the layout changes.
    const LAYOUT: &'static str = concat!(env!("CARGO_PKG_NAME"), ".packet.v1");

    fn zeroed() -> Self {
        Packet::default()
    }

    /// Called by the receiver before the law sees the packet.
    fn check(&self) -> Result<(), BodyError> {
        let finite = self.state.is_finite() && self.input.is_finite();
        finite.then_some(()).ok_or(BodyError::NotFinite { field: "packet" })
    }
}

/// One sample of one agent: a row of `trajectories.csv` after the executor's `t_s,agent`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    pub state: f64,
    pub input: f64,
    /// `sum_j (x_j - x_i)` as the agent judged it at its sample.
    pub disagreement: f64,
    /// A neighbour's data ran out: the agent holds still.
    pub safe_stop: bool,
}

impl Record for Row {
    const COLUMNS: &'static [&'static str] = &["state", "input", "disagreement", "safe_stop"];

    fn values(&self, out: &mut impl FnMut(Value)) {
        let floats = [self.state, self.input, self.disagreement];
        floats.into_iter().for_each(|x| out(Value::Float(x)));
        out(Value::Bool(self.safe_stop));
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
    neighbours: Vec<[usize; 2]>,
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
        Step { input, record, safe_stop, cpu_ns: cpu.now_ns().saturating_sub(c0) }
    }
}

fn seconds(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

impl Model for Consensus {
    /// The scenario's `model = "..."`: the crate's name.
    const NAME: &'static str = env!("CARGO_PKG_NAME");
    type Config = Config;
    type State = f64;
    type Input = f64;
    type Body = Packet;
    type Record = Row;
    type Agent = ConsensusAgent;

    fn new(config: Config) -> Self {
        let n = config.table.initial.len();
        let neighbours = (0..n).map(|i| [(i + n - 1) % n, (i + 1) % n]).collect();
        Consensus { config: Arc::new(config), neighbours }
    }

    fn config(&self) -> &Config {
        &self.config
    }

    fn agents(&self) -> usize {
        self.neighbours.len()
    }

    fn period_ns(&self) -> i64 {
        self.config.period_ns
    }

    /// Whose packets agent `id` reads, in the order of its inbox.
    fn neighbours(&self, id: usize) -> &[usize] {
        &self.neighbours[id]
    }

    fn agent(&self, id: usize) -> ConsensusAgent {
        ConsensusAgent { neighbours: self.neighbours[id], config: Arc::clone(&self.config) }
    }

    fn initial_state(&self, id: usize) -> f64 {
        self.config.table.initial[id]
    }

    /// The true plant, in virtual time and on processes alike: exact under a held input.
    fn plant(&self, _id: usize, x: &f64, u: &f64, tau_ns: i64) -> f64 {
        x + u * seconds(tau_ns)
    }

    /// What an agent applies when its data ran out: it holds still.
    fn safe_input(&self, _id: usize, _x: &f64) -> f64 {
        0.0
    }

    /// The last instant a packet covers its sender: a later receiver stops safely.
    fn reach_ns(&self, packet: &Stamped<'_, Packet>) -> i64 {
        packet.sample_ns + self.config.reach_ns
    }

    /// A restarted agent: one period on from the packet it last published.
    fn resume(&self, id: usize, last: &Stamped<'_, Packet>) -> (ConsensusAgent, f64) {
        let x = self.plant(id, &last.body.state, &last.body.input, self.config.period_ns);
        (self.agent(id), x)
    }
}

/// What the executor does with this model's scenarios: it reads the shared tables
/// (`period_ms`, `[network]`, `[offsets]`, `[executor]`, ...), the model its own.
impl executor::Executable for Consensus {
    const DEFAULT_SCENARIO: Option<&'static str> = Some(DEFAULT_SCENARIO);
    /// What each agent process logs per sample: the loop's record as it is.
    type Logged = agents::runner::Logged<Row>;

    fn logged(r: &Self::Logged) -> Self::Logged {
        *r
    }

    /// Bad input exits 2 before anything starts, naming the file, the key and the value.
    fn from_scenario(st: &ScenarioText, period_ns: i64, m: usize) -> anyhow::Result<Self> {
        let bad = |e: String| executor::BadInput(format!("{}: {e}", st.name));
        let table = table(&st.text, period_ns).map_err(bad)?;
        Ok(Consensus::new(Config { table, period_ns, reach_ns: m as i64 * period_ns }))
    }

    fn stopped_safely(r: &Row) -> bool {
        r.safe_stop
    }
}

/// The table `[<NAME>]` of a scenario, checked.
fn table(text: &str, period_ns: i64) -> Result<Table, String> {
    let name = Consensus::NAME;
    let mut scenario: toml::Table = text.parse().map_err(|e| format!("{e}"))?;
    let own = scenario.remove(name).ok_or_else(|| format!("no table [{name}]"))?;
    let t: Table = own.try_into().map_err(|e| format!("[{name}]: {e}"))?;
    if t.initial.len() < 3 || !t.initial.iter().all(|x| x.is_finite()) {
        return Err(format!("{name}.initial = {:?}: 3 or more finite numbers", t.initial));
    }
    // The ring's largest Laplacian eigenvalue is 4: the sampled law settles for k T < 1/2.
    if !(t.gain > 0.0 && t.gain * seconds(period_ns) < 0.5) {
        return Err(format!("{name}.gain = {}: > 0 and below 1 / (2 T)", t.gain));
    }
    Ok(t)
}
