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

use agents::agent::{Agent, Model, Sample, Stamped, Start, Step};
use agents::plan::Plan;
use executor::api::ScenarioText;

pub use table::{DEFAULT_SCENARIO, PlatoonTable};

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
        // Where a driveline without lag would take it; the lag's share follows.
        let unlagged = self.position + self.speed * t_s + 0.5 * u * t_s * t_s;
        Vehicle {
            position: unlagged + surplus * lag_s * (t_s - lag_s * (1.0 - fade)),
            speed: self.speed + u * t_s + surplus * lag_s * (1.0 - fade),
            acceleration: u + surplus * fade,
        }
    }

    /// Vehicle `id` at t = 0: at the reference speed, spaced at `L + r + h v`.
    fn start(t: &PlatoonTable, id: usize) -> Vehicle {
        let speed = t.reference(0.0).0;
        let spacing = t.length_m + t.standstill_m + t.headway_s * speed;
        Vehicle { position: -(id as f64) * spacing, speed, acceleration: 0.0 }
    }

    /// Braking to a standstill: full braking while fast, easing off over the last half
    /// second so the driveline does not chatter at rest.
    fn brake(&self, t: &PlatoonTable) -> f64 {
        t.limit(-self.speed / 0.5).min(0.0)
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
    /// The sender `age_ns` after its sample, under its plan: exactly where its plant is.
    pub fn extrapolated(&self, lag_s: f64, age_ns: i64) -> Vehicle {
        self.vehicle.held(self.planned, lag_s, Plan::seconds(age_ns))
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

/// The platoon model: vehicle 0 leads, vehicle i reads vehicle i - 1.
#[derive(Clone, Debug)]
pub struct Platoon {
    config: PlatoonConfig,
    predecessor: Vec<Vec<usize>>,
}

/// One vehicle's law (it remembers nothing between samples).
#[derive(Clone, Debug)]
pub struct PlatoonAgent {
    id: usize,
    config: PlatoonConfig,
}

impl Agent<Platoon> for PlatoonAgent {
    /// The leader tracks the reference speed; a follower applies the CACC law (Ploeg et
    /// al. 2011) to its predecessor's newest packet (its start before the first),
    /// extrapolated to the sample instant (or taken as it is with the compensation off),
    /// and brakes when that packet is beyond its reach.
    fn step<C: agents::instrument::CpuClock>(
        &mut self,
        now: Sample,
        x: &Vehicle,
        inbox: &[Option<Stamped<'_, PlatoonBody>>],
        out: &mut PlatoonBody,
        cpu: &C,
    ) -> Step<f64, PlatoonRecord> {
        let (c0, t) = (cpu.now_ns(), &self.config.table);
        let (reference_speed, reference_rate) = t.reference(Plan::seconds(now.t_ns));
        let law = if self.id == 0 {
            // `u_0 = k_v (v_ref - v_0) + v_ref'`, no spacing error.
            Some((0.0, t.leader_gain * (reference_speed - x.speed) + reference_rate))
        } else {
            let start = PlatoonBody { vehicle: Vehicle::start(t, self.id - 1), planned: 0.0 };
            let (body, stamp_ns) = inbox[0].map_or((&start, 0), |p| (p.body, p.sample_ns));
            let age_ns = if t.compensate_age { now.t_ns - stamp_ns } else { 0 };
            let ahead = body.extrapolated(t.lag_s, age_ns);
            // The spacing error `e_i = x_{i-1} - x_i - L - d_i` (`d_i = r + h v_i`), then `u_i`.
            let spacing = t.standstill_m + t.headway_s * x.speed;
            let error = ahead.position - x.position - t.length_m - spacing;
            let rate = ahead.speed - x.speed - t.headway_s * x.acceleration;
            let u = t.kp * error + t.kd * rate + t.kff * body.planned;
            (now.t_ns <= stamp_ns + self.config.reach_ns).then_some((error, u))
        };
        let (spacing_error_m, input) = law.map_or((f64::NAN, x.brake(t)), |(e, u)| (e, t.limit(u)));
        *out = PlatoonBody { vehicle: *x, planned: input };
        let record = PlatoonRecord {
            position: x.position,
            speed: x.speed,
            acceleration: x.acceleration,
            input,
            spacing_error_m,
            reference_speed,
            safe_stop: law.is_none(),
        };
        Step { input, record, safe_stop: record.safe_stop, cpu_ns: cpu.now_ns().saturating_sub(c0) }
    }
}

impl Platoon {
    /// The platoon of a validated configuration: vehicle i reads vehicle i - 1.
    pub fn new(config: PlatoonConfig) -> Self {
        let predecessor = (0..config.table.vehicles).map(|i| (i.max(1) - 1..i).collect()).collect();
        Platoon { config, predecessor }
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
        let lag_s = self.config.table.lag_s;
        let x = match from {
            Start::Initial => Vehicle::start(&self.config.table, id),
            Start::Resume { last, at_ns } => last.body.extrapolated(lag_s, at_ns - last.sample_ns),
        };
        (PlatoonAgent { id, config: self.config.clone() }, x)
    }

    /// Exact for a held command, [`Vehicle::held`].
    fn plant(&self, _id: usize, x: &Vehicle, u: &f64, tau_ns: i64) -> Vehicle {
        x.held(*u, self.config.table.lag_s, Plan::seconds(tau_ns))
    }

    /// Braking, not "zero": a vehicle that coasts on would run into the one ahead.
    fn safe_input(&self, _id: usize, x: &Vehicle) -> f64 {
        x.brake(&self.config.table)
    }
}

/// What the executor needs besides: the default scenario, the key that sets the number
/// of vehicles (`bench scale`), and how the model reads its `[platoon]` table and checks
/// it (the executor reads the tables every model shares).
impl executor::Executable for Platoon {
    const DEFAULT_SCENARIO: Option<&'static str> = Some(DEFAULT_SCENARIO);
    const AGENT_COUNT_KEY: Option<&'static str> = Some("platoon.vehicles");

    fn from_scenario(st: &ScenarioText, period_ns: i64, m: usize) -> anyhow::Result<Self> {
        let table = st.checked_table("platoon", PlatoonTable::validate)?;
        Ok(Platoon::new(PlatoonConfig { table, period_ns, reach_ns: m as i64 * period_ns }))
    }
}
