//! A platoon of vehicles on a line under cooperative adaptive cruise control (CACC): a
//! user's own model on Phalanx, written only against the public agent interface
//! ([`agents::agent`]). Read `docs/own-agent.md` beside it.
//!
//! Vehicle i (0 is the leader) has the first-order driveline of Ploeg et al. (2011),
//! eq. (1): `x' = v`, `v' = a`, `tau a' = u - a`, with the commanded acceleration `u` held
//! over each period (exact, [`Vehicle::held`]). Each follower keeps the constant
//! time-headway spacing `d_i = r + h v_i` behind its predecessor (Rajamani, *Vehicle
//! Dynamics and Control*, 2nd ed., sec. 7.6) with the CACC law
//!
//! `u_i = k_p e_i + k_d e_i' + k_ff u_{i-1}`,
//! `e_i = x_{i-1} - x_i - L - d_i`, `e_i' = v_{i-1} - v_i - h a_i`,
//!
//! (Ploeg, Scheepers, van Nunen, van de Wouw, Nijmeijer, "Design and experimental
//! evaluation of cooperative adaptive cruise control", IEEE ITSC 2011, eqs. (2)-(7), in
//! its static form), limited to `[-brake, accel]`. The predecessor's position, speed,
//! acceleration and planned `u_{i-1}` come from its packet; the packet's age is
//! compensated by extrapolating it to the follower's instant under that plan, exactly
//! as the predecessor's own plant moves (seed 001 compensates with its predictions the
//! same way). The leader tracks a speed profile, `u_0 = k_v (v_ref - v_0) + v_ref'`.

mod table;

use std::sync::Arc;

use agents::agent::{Agent, Model, Sample, Stamped, Start, Step};
use agents::instrument::CpuClock;
use agents::plan::Plan;
use executor::api::ScenarioText;

pub use table::{DEFAULT_SCENARIO, PlatoonTable, TableError};

agents::body! {
    /// What a vehicle measures of itself, also the first part of its packet.
    layout = "platoon.vehicle.state.v1";
    pub struct Vehicle {
        /// Along the road, m.
        pub position: f64,
        pub speed: f64,
        /// The driveline's actual acceleration, m/s^2.
        pub acceleration: f64,
    }
}

impl Vehicle {
    /// The vehicle `t_s` on while its driveline (lag `lag_s`) is commanded `u`: the exact
    /// solution of `tau a' = u - a` integrated twice.
    pub fn held(&self, u: f64, lag_s: f64, t_s: f64) -> Vehicle {
        let fade = (-t_s / lag_s).exp();
        let surplus = self.acceleration - u;
        Vehicle {
            position: self.position
                + self.speed * t_s
                + 0.5 * u * t_s * t_s
                + surplus * lag_s * (t_s - lag_s * (1.0 - fade)),
            speed: self.speed + u * t_s + surplus * lag_s * (1.0 - fade),
            acceleration: u + surplus * fade,
        }
    }
}

agents::body! {
    /// The packet: the sender's state at its sample instant and the acceleration it
    /// commands from then on.
    layout = "platoon.vehicle.v1";
    pub struct PlatoonBody {
        pub vehicle: Vehicle,
        /// The commanded (planned) acceleration held from the sample on.
        pub planned: f64,
    }
}

impl PlatoonBody {
    /// The sender `age_s` after its sample, under its plan: exactly where its plant is.
    pub fn extrapolated(&self, lag_s: f64, age_s: f64) -> Vehicle {
        self.vehicle.held(self.planned, lag_s, age_s)
    }
}

agents::record! {
    /// One sample of one vehicle: its state, the commanded acceleration held from this
    /// sample on, `e_i` as this follower judged it (0 for the leader), the leader's
    /// reference speed, and whether its data ran out (it brakes).
    pub struct PlatoonRecord {
        pub position: f64,
        pub speed: f64,
        pub acceleration: f64,
        pub input: f64,
        pub spacing_error_m: f64,
        pub reference_speed: f64,
        pub safe_stop: bool,
    }
}

/// The validated `[platoon]` table with the shared timing.
#[derive(Clone, Debug, PartialEq)]
pub struct PlatoonConfig {
    pub table: PlatoonTable,
    /// T, ns.
    pub period_ns: i64,
    /// How long a packet stays good after its stamp (M T), ns.
    pub reach_ns: i64,
}

impl PlatoonConfig {
    /// The leader's reference speed and its rate at `t_s`: the profile interpolated
    /// linearly, constant beyond its ends.
    pub fn reference(&self, t_s: f64) -> (f64, f64) {
        let p = &self.table.speed_profile;
        let next = p.iter().position(|&[t, _]| t > t_s).unwrap_or(p.len());
        let [t0, v0] = p[next.max(1) - 1];
        match p.get(next) {
            Some(&[t1, v1]) if next > 0 => {
                let rate = (v1 - v0) / (t1 - t0);
                (v0 + rate * (t_s - t0), rate)
            }
            _ => (v0, 0.0),
        }
    }

    /// Vehicle `id` at t = 0: at the reference speed, spaced at `L + r + h v`.
    fn start(&self, id: usize) -> Vehicle {
        let t = &self.table;
        let speed = self.reference(0.0).0;
        let spacing = t.length_m + t.standstill_m + t.headway_s * speed;
        Vehicle { position: -(id as f64) * spacing, speed, acceleration: 0.0 }
    }

    fn limit(&self, u: f64) -> f64 {
        u.clamp(-self.table.brake_mps2, self.table.accel_mps2)
    }
}

/// The platoon model: vehicle 0 leads, vehicle i reads vehicle i - 1.
#[derive(Clone, Debug)]
pub struct Platoon {
    config: Arc<PlatoonConfig>,
    predecessor: Vec<Vec<usize>>,
}

/// One vehicle's law (it remembers nothing between samples).
#[derive(Clone, Debug)]
pub struct PlatoonAgent {
    id: usize,
    config: Arc<PlatoonConfig>,
}

impl PlatoonAgent {
    /// The predecessor at `t_ns` and its planned acceleration: its newest packet (its
    /// start before the first) extrapolated to `t_ns`, or taken as it is with the
    /// compensation off. `None` when that is beyond the packet's reach.
    fn predecessor(
        &self,
        t_ns: i64,
        packet: Option<&Stamped<'_, PlatoonBody>>,
    ) -> Option<(Vehicle, f64)> {
        let cfg = &*self.config;
        let start = PlatoonBody { vehicle: cfg.start(self.id - 1), planned: 0.0 };
        let (body, stamp_ns) = packet.map_or((&start, 0), |p| (p.body, p.sample_ns));
        let age_s = if cfg.table.compensate_age { Plan::seconds(t_ns - stamp_ns) } else { 0.0 };
        let ahead = body.extrapolated(cfg.table.lag_s, age_s);
        (t_ns <= stamp_ns + cfg.reach_ns).then_some((ahead, body.planned))
    }

    /// The CACC law (Ploeg et al. 2011): the spacing error `e_i` and the command `u_i`.
    fn follow(&self, x: &Vehicle, (ahead, ahead_planned): (Vehicle, f64)) -> (f64, f64) {
        let t = &self.config.table;
        let spacing = t.standstill_m + t.headway_s * x.speed;
        let error = ahead.position - x.position - t.length_m - spacing;
        let rate = ahead.speed - x.speed - t.headway_s * x.acceleration;
        (error, t.kp * error + t.kd * rate + t.kff * ahead_planned)
    }
}

impl Agent<Platoon> for PlatoonAgent {
    fn step<C: CpuClock>(
        &mut self,
        now: Sample,
        x: &Vehicle,
        inbox: &[Option<Stamped<'_, PlatoonBody>>],
        out: &mut PlatoonBody,
        cpu: &C,
    ) -> Step<f64, PlatoonRecord> {
        let c0 = cpu.now_ns();
        let cfg = &*self.config;
        let (reference_speed, reference_rate) = cfg.reference(Plan::seconds(now.t_ns));
        let law = match self.id {
            // The leader's speed tracking `u_0 = k_v (v_ref - v_0) + v_ref'` (no spacing error).
            0 => Some((0.0, cfg.table.leader_gain * (reference_speed - x.speed) + reference_rate)),
            _ => self.predecessor(now.t_ns, inbox[0].as_ref()).map(|p| self.follow(x, p)),
        };
        let safe_stop = law.is_none();
        let (spacing_error_m, input) =
            law.map_or((f64::NAN, brake(cfg, x)), |(e, u)| (e, cfg.limit(u)));
        *out = PlatoonBody { vehicle: *x, planned: input };
        let (position, speed, acceleration) = (x.position, x.speed, x.acceleration);
        let record = PlatoonRecord {
            position,
            speed,
            acceleration,
            input,
            spacing_error_m,
            reference_speed,
            safe_stop,
        };
        Step { input, record, safe_stop, cpu_ns: cpu.now_ns().saturating_sub(c0) }
    }
}

/// Braking to a standstill: full braking while fast, easing off over the last half
/// second so the driveline does not chatter at rest.
fn brake(cfg: &PlatoonConfig, x: &Vehicle) -> f64 {
    cfg.limit(-x.speed / 0.5).min(0.0)
}

impl Platoon {
    /// The platoon of a validated configuration: vehicle i reads vehicle i - 1.
    pub fn new(config: PlatoonConfig) -> Self {
        let predecessor = (0..config.table.vehicles).map(|i| (i.max(1) - 1..i).collect()).collect();
        Platoon { config: Arc::new(config), predecessor }
    }

    pub fn config(&self) -> &PlatoonConfig {
        &self.config
    }
}

impl Model for Platoon {
    const NAME: &'static str = "platoon";
    type State = Vehicle;
    type Input = f64;
    type Body = PlatoonBody;
    type Record = PlatoonRecord;
    type Agent = PlatoonAgent;

    fn period_ns(&self) -> i64 {
        self.config.period_ns
    }

    fn graph(&self) -> &[Vec<usize>] {
        &self.predecessor
    }

    /// At its place in the column; a restarted vehicle where its last packet, under the
    /// command it published, puts it at the restart instant.
    fn start(&self, id: usize, from: Start<'_, PlatoonBody>) -> (PlatoonAgent, Vehicle) {
        let cfg = &self.config;
        let x = match from {
            Start::Initial => cfg.start(id),
            Start::Resume { last, at_ns } => {
                last.body.extrapolated(cfg.table.lag_s, Plan::seconds(at_ns - last.sample_ns))
            }
        };
        (PlatoonAgent { id, config: Arc::clone(cfg) }, x)
    }

    /// Exact for a held command, [`Vehicle::held`].
    fn plant(&self, _id: usize, x: &Vehicle, u: &f64, tau_ns: i64) -> Vehicle {
        x.held(*u, self.config.table.lag_s, Plan::seconds(tau_ns))
    }

    /// Braking, not "zero": a vehicle that coasts on would run into the one ahead.
    fn safe_input(&self, _id: usize, x: &Vehicle) -> f64 {
        brake(&self.config, x)
    }
}

/// What the executor needs besides: the default scenario, the key that sets the number
/// of vehicles (`bench scale`), and how the model reads its `[platoon]` table (the
/// executor reads the tables every model shares).
impl executor::Executable for Platoon {
    const DEFAULT_SCENARIO: Option<&'static str> = Some(DEFAULT_SCENARIO);
    const AGENT_COUNT_KEY: Option<&'static str> = Some("platoon.vehicles");

    fn from_scenario(st: &ScenarioText, period_ns: i64, m: usize) -> anyhow::Result<Self> {
        let table: PlatoonTable = st.model_table("platoon")?;
        table.validate().map_err(|e| executor::BadInput(format!("{}: {e}", st.name)))?;
        Ok(Platoon::new(PlatoonConfig { table, period_ns, reach_ns: m as i64 * period_ns }))
    }
}
