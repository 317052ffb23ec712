//! One agent's controller: at each of its samples, from its measured state and the newest
//! packet of each neighbour, compute its input and fill its outgoing packet.
//!
//! This is the code both the real-time agent processes and the virtual-time simulator
//! call. It allocates nothing after [`Controller::new`], keeps no global state, and is
//! deterministic: the same state and packets give the same input and packet.
//!
//! Three compensation modes ([`Mode`]):
//! - `active`: neighbours' published predictions are shifted to this agent's instants
//!   (14)-(15); this agent then predicts its own horizon (20)-(23) into its packet (24).
//! - `observer`: packets hold measured samples only; every ancestor's trajectory is
//!   reconstructed by re-running its law from its newest known sample, leader first.
//! - `none`: the newest received state is used as if it were current.

use nalgebra::Vector2;

use crate::instrument::CpuClock;
use crate::laws::{Gain, NeighbourTerm, follower_law, leader_law};
use crate::mapping::{Mapped, gamma_norm};
use crate::model::{Input, State, zoh_step};
use crate::packet::{
    ANCESTOR_CAPACITY, HORIZON_CAPACITY, LeaderTrack, Mode, OwnedPacket, PacketMeta, PacketSlots,
    PacketView,
};
use crate::plan::Plan;

/// Work done in one sample, counted where it happens.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepStats {
    pub law_evals: u32,
    pub zoh_steps: u32,
    pub w_clips: u32,
    /// A needed neighbour entry was absent (after the start moment).
    pub horizon_miss: bool,
    /// No data for the actual input: zero input applied (safe stop).
    pub safe_stop: bool,
    /// A parent's newest packet was older than M T (it coasts on older predictions).
    pub coasted: bool,
    pub gamma_norm: f64,
    /// |y(s) - y^(s) predicted M samples ago| (NaN without such a prediction).
    pub prediction_error_m: f64,
    /// Consensus tracking error e_i = y_i - r - rho_0i, eq. (5) (NaN if rho is unknown).
    pub error: [f64; 2],
    pub cpu_law_ns: u64,
    pub cpu_prediction_ns: u64,
    pub cpu_observer_ns: u64,
}

/// What one sample produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutput {
    pub input: Input,
    pub meta: PacketMeta,
    pub stats: StepStats,
}

impl StepOutput {
    /// The record of this sample of agent `agent` (sample `k` at `t_ns`, measured state
    /// `x`). Timing fields (lateness, wall compute time, deadline miss) are zero: the real
    /// executor fills them in, virtual time has none.
    pub fn record(&self, agent: usize, k: u64, t_ns: i64, x: State) -> crate::record::SampleRecord {
        let s = &self.stats;
        crate::record::SampleRecord {
            agent: agent as u32,
            k,
            t_ns,
            state: x.to_array(),
            input: self.input.to_array(),
            error: s.error,
            law_evals: s.law_evals,
            zoh_steps: s.zoh_steps,
            w_clips: s.w_clips,
            cpu_law_ns: s.cpu_law_ns,
            cpu_prediction_ns: s.cpu_prediction_ns,
            cpu_observer_ns: s.cpu_observer_ns,
            cpu_executor_ns: 0,
            horizon_miss: s.horizon_miss,
            gamma_norm: s.gamma_norm,
            prediction_error_m: s.prediction_error_m,
            lateness_ns: 0,
            compute_wall_ns: 0,
            deadline_miss: false,
            coasted: s.coasted,
            safe_stop: s.safe_stop,
            phases: crate::record::LoopPhases::default(),
        }
    }
}

/// Counters threaded through one sample, and the last reference value computed: the
/// leader's law needs r(t) and r(t + T), and its next evaluation (the next prediction
/// step, or the next reconstruction step) needs r(t + T) again.
#[derive(Default)]
struct Counts {
    law_evals: u32,
    zoh_steps: u32,
    w_clips: u32,
    reference: Option<(i64, Vector2<f64>)>,
}

impl Counts {
    /// r at `t_ns` (ns since t0), from the cache when it was the last one computed.
    fn reference(&mut self, plan: &Plan, t_ns: i64) -> Vector2<f64> {
        match self.reference {
            Some((t, r)) if t == t_ns => r,
            _ => {
                let r = plan.reference.at(Plan::seconds(t_ns), plan.ts_s());
                self.reference = Some((t_ns, r));
                r
            }
        }
    }
}

/// The state of a sender at instant `t_ns`, from its entries anchored at `t0_ns`, by the
/// offset shift (14)-(15): entry `m = floor((t - t0) / T)` advanced by an exact partial ZOH
/// step of `t - t0 - m T` with input `u_m`. Covers `[t0, t0 + len T]`; None outside.
fn shifted_state(
    states: &[[f64; 3]],
    inputs: &[[f64; 2]],
    t0_ns: i64,
    t_ns: i64,
    period_ns: i64,
    l: f64,
    counts: &mut Counts,
) -> Option<State> {
    let len = states.len().min(inputs.len()) as i64;
    let off = t_ns - t0_ns;
    if len == 0 || off < 0 || off > len * period_ns {
        return None;
    }
    let m = (off / period_ns).min(len - 1);
    let tau_ns = off - m * period_ns;
    let x = State::from_array(states[m as usize]);
    if tau_ns == 0 {
        return Some(x);
    }
    counts.zoh_steps += 1;
    Some(zoh_step(
        x,
        Input::from_array(inputs[m as usize]),
        Plan::seconds(tau_ns),
        l,
    ))
}

/// The leader's heading at `t_ns` from a relayed track (exact: phi advances by w tau).
fn heading_at(track: &LeaderTrack<'_>, t_ns: i64, period_ns: i64) -> Option<f64> {
    let len = track.phi.len().min(track.w.len()) as i64;
    let off = t_ns - track.sample_ns;
    if len == 0 || off < 0 || off > len * period_ns {
        return None;
    }
    let m = (off / period_ns).min(len - 1);
    let tau = Plan::seconds(off - m * period_ns);
    Some(track.phi[m as usize] + track.w[m as usize] * tau)
}

/// Where a law evaluation gets its neighbours' positions and the leader's heading.
trait Sources {
    /// `(y^_j(t), y^_j(t + T))`.
    fn positions(
        &self,
        j: usize,
        t_ns: i64,
        counts: &mut Counts,
    ) -> Option<(Vector2<f64>, Vector2<f64>)>;
    /// `phi_0(t)`.
    fn leader_heading(&self, t_ns: i64) -> Option<f64>;
}

/// Active prediction and no compensation: the newest packet of each parent.
struct PacketSources<'a, 'b> {
    plan: &'a Plan,
    parents: &'a [(usize, f64)],
    inbox: &'a [Option<PacketView<'b>>],
    leader: Option<LeaderTrack<'b>>,
    /// `none` mode: use entry 0 as if it were current.
    stale: bool,
}

impl Sources for PacketSources<'_, '_> {
    fn positions(
        &self,
        j: usize,
        t_ns: i64,
        counts: &mut Counts,
    ) -> Option<(Vector2<f64>, Vector2<f64>)> {
        let slot = self.parents.iter().position(|&(p, _)| p == j)?;
        let v = self.inbox.get(slot).copied().flatten()?;
        let (t_, l) = (self.plan.period_ns, self.plan.law.l);
        if self.stale {
            let x = State::from_array(*v.states.first()?);
            let u = Input::from_array(*v.inputs.first()?);
            counts.zoh_steps += 1;
            let next = zoh_step(x, u, self.plan.law.period_s, l);
            return Some((x.p, next.p));
        }
        let now = shifted_state(v.states, v.inputs, v.sample_ns, t_ns, t_, l, counts)?;
        let next = shifted_state(v.states, v.inputs, v.sample_ns, t_ns + t_, t_, l, counts)?;
        Some((now.p, next.p))
    }

    fn leader_heading(&self, t_ns: i64) -> Option<f64> {
        let track = self.leader.as_ref()?;
        if self.stale {
            return track.phi.first().copied();
        }
        heading_at(track, t_ns, self.plan.period_ns)
    }
}

/// Observer baseline: reconstructed trajectories, indexed by agent.
struct ReconstructedSources<'a> {
    plan: &'a Plan,
    tracks: &'a [Track],
}

impl Sources for ReconstructedSources<'_> {
    fn positions(
        &self,
        j: usize,
        t_ns: i64,
        counts: &mut Counts,
    ) -> Option<(Vector2<f64>, Vector2<f64>)> {
        let tr = &self.tracks[j];
        if !tr.valid {
            return None;
        }
        let (t_, l) = (self.plan.period_ns, self.plan.law.l);
        let (s, u) = (&tr.states[..tr.len], &tr.inputs[..tr.len]);
        let now = shifted_state(s, u, tr.t0_ns, t_ns, t_, l, counts)?;
        let next = shifted_state(s, u, tr.t0_ns, t_ns + t_, t_, l, counts)?;
        Some((now.p, next.p))
    }

    fn leader_heading(&self, t_ns: i64) -> Option<f64> {
        let tr = &self.tracks[0];
        if !tr.valid {
            return None;
        }
        let period_ns = self.plan.period_ns;
        let off = t_ns - tr.t0_ns;
        if tr.len == 0 || off < 0 || off > tr.len as i64 * period_ns {
            return None;
        }
        let m = ((off / period_ns) as usize).min(tr.len - 1);
        let tau = Plan::seconds(off - m as i64 * period_ns);
        Some(tr.states[m][2] + tr.inputs[m][1] * tau)
    }
}

/// One agent's control law at instant `t_ns` with state `x` and previous turn rate
/// `w_prev`: the leader's (13) or a follower's (18)-(19). None when a neighbour's position
/// or the leader's heading at `t` or `t + T` is unknown (only after the start moment).
#[allow(clippy::too_many_arguments)]
fn evaluate(
    plan: &Plan,
    agent: usize,
    gain: Gain,
    t_ns: i64,
    x: State,
    w_prev: f64,
    sources: &impl Sources,
    terms: &mut Vec<NeighbourTerm>,
    counts: &mut Counts,
) -> Option<Mapped> {
    let started = t_ns >= plan.ts_ns;
    let p = &plan.law;
    if !started {
        return Some(leader_law(
            p,
            gain,
            x,
            w_prev,
            false,
            Vector2::zeros(),
            Vector2::zeros(),
        ));
    }
    let (t_s, next_s, ts_s) = (
        Plan::seconds(t_ns),
        Plan::seconds(t_ns + plan.period_ns),
        plan.ts_s(),
    );
    let mapped = if agent == 0 {
        let r_now = counts.reference(plan, t_ns);
        let r_next = counts.reference(plan, t_ns + plan.period_ns);
        leader_law(p, gain, x, w_prev, true, r_now, r_next)
    } else {
        let (phi_now, phi_next) = if plan.formation.needs_leader_heading() {
            (
                sources.leader_heading(t_ns)?,
                sources.leader_heading(t_ns + plan.period_ns)?,
            )
        } else {
            (0.0, 0.0)
        };
        terms.clear();
        for &(j, a) in plan.topology.parents(agent) {
            let (y_now, y_next) = sources.positions(j, t_ns, counts)?;
            terms.push(NeighbourTerm {
                weight: a,
                y_now,
                y_next,
                rho_now: plan.formation.rho(j, agent, t_s, ts_s, phi_now),
                rho_next: plan.formation.rho(j, agent, next_s, ts_s, phi_next),
            });
        }
        follower_law(p, gain, x, w_prev, true, terms)
    };
    counts.law_evals += 1;
    counts.w_clips += u32::from(mapped.clipped);
    Some(mapped)
}

/// Applies the safe-stop rule to the actual input: zero input when data is missing
/// (a horizon miss when it happens after the start moment).
fn actual_input(plan: &Plan, t_ns: i64, mapped: Option<Mapped>, stats: &mut StepStats) -> Input {
    match mapped {
        Some(m) => m.input,
        None => {
            stats.horizon_miss = t_ns >= plan.ts_ns;
            stats.safe_stop = true;
            Input::ZERO
        }
    }
}

/// Consensus tracking error e_i = y_i - r - rho_0i, eq. (5); NaN when rho needs the
/// leader's heading and it is unknown.
fn tracking_error(plan: &Plan, agent: usize, t_ns: i64, x: State, phi0: Option<f64>) -> [f64; 2] {
    let (t_s, ts_s) = (Plan::seconds(t_ns), plan.ts_s());
    let phi0 = if agent == 0 { Some(x.phi) } else { phi0 };
    if plan.formation.needs_leader_heading() && phi0.is_none() {
        return [f64::NAN; 2];
    }
    let rho = plan.formation.rho0(agent, t_s, ts_s, phi0.unwrap_or(0.0));
    let e = x.p - plan.reference.at(t_s, ts_s) - rho;
    [e.x, e.y]
}

/// A reconstructed (or received) trajectory on its owner's sample grid.
#[derive(Clone, Debug)]
struct Track {
    valid: bool,
    t0_ns: i64,
    len: usize,
    states: Box<[[f64; 3]]>,
    inputs: Box<[[f64; 2]]>,
}

impl Track {
    fn new() -> Track {
        Track {
            valid: false,
            t0_ns: 0,
            len: 0,
            states: vec![[0.0; 3]; HORIZON_CAPACITY].into_boxed_slice(),
            inputs: vec![[0.0; 2]; HORIZON_CAPACITY].into_boxed_slice(),
        }
    }
}

/// The newest measured sample known of one agent.
#[derive(Clone, Copy, Debug, PartialEq)]
struct KnownSample {
    sample_ns: i64,
    state: [f64; 3],
    input: [f64; 2],
}

/// Observer-baseline state of one agent: what it knows of each ancestor, and buffers.
#[derive(Clone, Debug)]
struct Observer {
    /// Ancestors, increasing (parents before children: a_ij = 0 for j >= i).
    ancestors: Vec<usize>,
    /// Newest known sample per agent index.
    known: Vec<Option<KnownSample>>,
    /// Reconstructed trajectory per agent index.
    tracks: Vec<Track>,
    /// Time up to which each agent must be reconstructed, per agent index.
    need_ns: Vec<i64>,
}

/// One agent's controller. Create once before the loop; call [`Controller::step`] at
/// every sample.
#[derive(Clone, Debug)]
pub struct Controller {
    plan: Plan,
    id: usize,
    gain: Gain,
    horizon: usize,
    parents: Vec<(usize, f64)>,
    w_prev: f64,
    terms: Vec<NeighbourTerm>,
    /// y^(s_k + M T) predicted at sample k, at slot k mod (M + 1).
    predicted: Vec<Option<(u64, Vector2<f64>)>>,
    observer: Option<Observer>,
}

impl Controller {
    /// The controller of agent `id` of `plan`.
    pub fn new(plan: &Plan, id: usize) -> Controller {
        let parents = plan.topology.parents(id).to_vec();
        let observer = (plan.mode == Mode::Observer).then(|| {
            let n = plan.agents();
            let ancestors = plan.topology.ancestors(id);
            let tracks = (0..n)
                .map(|j| {
                    if ancestors.contains(&j) {
                        Track::new()
                    } else {
                        Track {
                            valid: false,
                            t0_ns: 0,
                            len: 0,
                            states: Box::new([]),
                            inputs: Box::new([]),
                        }
                    }
                })
                .collect();
            Observer {
                ancestors,
                known: vec![None; n],
                tracks,
                need_ns: vec![0; n],
            }
        });
        let max_parents = (0..plan.agents())
            .map(|j| plan.topology.parents(j).len())
            .max()
            .unwrap_or(0);
        Controller {
            gain: plan.gains[id],
            // Only active prediction publishes a horizon.
            horizon: if plan.mode == Mode::Active {
                plan.horizons[id].min(HORIZON_CAPACITY - 1)
            } else {
                0
            },
            terms: Vec::with_capacity(max_parents),
            predicted: vec![None; plan.m + 1],
            plan: plan.clone(),
            id,
            parents,
            w_prev: 0.0,
            observer,
        }
    }

    pub fn id(&self) -> usize {
        self.id
    }

    /// Sets the turn rate applied before the first sample, for Psi~ (9): a restarted agent
    /// continues from the input its robot last received.
    pub fn restore_turn_rate(&mut self, w: f64) {
        self.w_prev = w;
    }

    /// `H_i`, the predicted steps this agent publishes (0 unless in active mode).
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The parents whose packets [`Controller::step`] expects, in `inbox` order.
    pub fn parents(&self) -> &[(usize, f64)] {
        &self.parents
    }

    /// The plan this controller follows.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Computes the input for sample `k` at instant `t_ns` (ns since t0) from the measured
    /// state `x` and the newest packet of each parent (`inbox[n]` for `parents()[n]`), and
    /// fills `out` with this agent's packet.
    pub fn step(
        &mut self,
        k: u64,
        t_ns: i64,
        x: State,
        inbox: &[Option<PacketView<'_>>],
        out: PacketSlots<'_>,
        clock: &impl CpuClock,
    ) -> StepOutput {
        let c0 = clock.now_ns();
        let mut stats = StepStats {
            prediction_error_m: f64::NAN,
            ..StepStats::default()
        };
        let mut counts = Counts::default();
        let out = match self.plan.mode {
            Mode::Active | Mode::None => {
                self.step_packets(k, t_ns, x, inbox, out, clock, c0, &mut counts, &mut stats)
            }
            Mode::Observer => {
                self.step_observer(t_ns, x, inbox, out, clock, c0, &mut counts, &mut stats)
            }
        };
        let bound = self.plan.bound_ns();
        stats.coasted = t_ns >= self.plan.ts_ns
            && inbox
                .iter()
                .any(|v| v.is_none_or(|v| t_ns - v.sample_ns > bound));
        stats.law_evals = counts.law_evals;
        stats.zoh_steps = counts.zoh_steps;
        stats.w_clips = counts.w_clips;
        stats.gamma_norm = gamma_norm(out.input.w, self.w_prev, self.plan.law.period_s);
        self.w_prev = out.input.w;
        StepOutput { stats, ..out }
    }

    #[allow(clippy::too_many_arguments)]
    fn step_packets(
        &mut self,
        k: u64,
        t_ns: i64,
        x: State,
        inbox: &[Option<PacketView<'_>>],
        out: PacketSlots<'_>,
        clock: &impl CpuClock,
        c0: u64,
        counts: &mut Counts,
        stats: &mut StepStats,
    ) -> StepOutput {
        let plan = &self.plan;
        let stale = plan.mode == Mode::None;
        let needs_heading = plan.formation.needs_leader_heading();
        // The newest leader track among the parents' packets (the leader's own is built
        // from its entries below).
        let leader = if self.id == 0 || !needs_heading {
            None
        } else {
            inbox
                .iter()
                .flatten()
                .map(|v| v.leader)
                .filter(|l| !l.phi.is_empty())
                .max_by_key(|l| l.sample_ns)
        };
        let sources = PacketSources {
            plan,
            parents: &self.parents,
            inbox,
            leader,
            stale,
        };
        let mapped = evaluate(
            plan,
            self.id,
            self.gain,
            t_ns,
            x,
            self.w_prev,
            &sources,
            &mut self.terms,
            counts,
        );
        let u0 = actual_input(plan, t_ns, mapped, stats);
        stats.error = tracking_error(plan, self.id, t_ns, x, sources.leader_heading(t_ns));
        let c1 = clock.now_ns();
        stats.cpu_law_ns = c1.saturating_sub(c0);

        // Entry 0: what was measured and applied. Entries 1..=H: predictions (20)-(23).
        out.states[0] = x.to_array();
        out.inputs[0] = u0.to_array();
        let mut len = 1;
        let horizon = if stale || stats.safe_stop {
            0
        } else {
            self.horizon
        };
        let (mut xm, mut um) = (x, u0);
        for m in 1..=horizon {
            let tm = t_ns + m as i64 * plan.period_ns;
            xm = zoh_step(xm, um, plan.law.period_s, plan.law.l);
            counts.zoh_steps += 1;
            match evaluate(
                plan,
                self.id,
                self.gain,
                tm,
                xm,
                um.w,
                &sources,
                &mut self.terms,
                counts,
            ) {
                Some(mp) => um = mp.input,
                None => {
                    stats.horizon_miss |= t_ns >= plan.ts_ns;
                    break;
                }
            }
            out.states[m] = xm.to_array();
            out.inputs[m] = um.to_array();
            len = m + 1;
        }

        // Prediction error: compare now with what was predicted M samples ago.
        let slots = self.predicted.len() as u64;
        let mm = plan.m as u64;
        if k >= mm
            && let Some((k_made, y)) = self.predicted[((k - mm) % slots) as usize]
            && k_made + mm == k
        {
            stats.prediction_error_m = (x.p - y).norm();
        }
        self.predicted[(k % slots) as usize] = (len > plan.m).then(|| {
            let s = out.states[plan.m];
            (k, Vector2::new(s[0], s[1]))
        });

        // The leader's heading track, relayed for leader-frame formations.
        let (leader_sample_ns, leader_len) = if !needs_heading {
            (0, 0)
        } else if self.id == 0 {
            for m in 0..len {
                out.leader_phi[m] = out.states[m][2];
                out.leader_w[m] = out.inputs[m][1];
            }
            (t_ns, len)
        } else if let Some(l) = leader {
            let n = l.phi.len().min(l.w.len());
            out.leader_phi[..n].copy_from_slice(&l.phi[..n]);
            out.leader_w[..n].copy_from_slice(&l.w[..n]);
            (l.sample_ns, n)
        } else {
            (0, 0)
        };
        stats.cpu_prediction_ns = clock.now_ns().saturating_sub(c1);
        StepOutput {
            input: u0,
            meta: PacketMeta {
                len,
                leader_sample_ns,
                leader_len,
                ancestors: 0,
            },
            stats: *stats,
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn step_observer(
        &mut self,
        t_ns: i64,
        x: State,
        inbox: &[Option<PacketView<'_>>],
        out: PacketSlots<'_>,
        clock: &impl CpuClock,
        c0: u64,
        counts: &mut Counts,
        stats: &mut StepStats,
    ) -> StepOutput {
        let plan = &self.plan;
        let obs = self
            .observer
            .as_mut()
            .expect("observer mode has observer state");
        // 1. The newest measured sample known of every ancestor: the parents' own samples
        //    and the samples they relay.
        for v in inbox.iter().flatten() {
            let mut learn = |agent: usize, sample_ns: i64, state: [f64; 3], input: [f64; 2]| {
                if agent < obs.known.len()
                    && obs.known[agent].is_none_or(|k| k.sample_ns < sample_ns)
                {
                    obs.known[agent] = Some(KnownSample {
                        sample_ns,
                        state,
                        input,
                    });
                }
            };
            if let (Some(&s), Some(&u)) = (v.states.first(), v.inputs.first()) {
                learn(v.agent, v.sample_ns, s, u);
            }
            let a = v.ancestors;
            for n in 0..a.id.len() {
                learn(a.id[n] as usize, a.sample_ns[n], a.state[n], a.input[n]);
            }
        }
        // 2. How far each ancestor must be reconstructed: this agent needs its parents up to
        //    t + T; reconstructing agent c up to E needs c's parents up to E + T.
        for &h in &obs.ancestors {
            obs.need_ns[h] = i64::MIN;
        }
        for &(j, _) in plan.topology.parents(self.id) {
            obs.need_ns[j] = t_ns + plan.period_ns;
        }
        for &c in obs.ancestors.iter().rev() {
            let e = obs.need_ns[c] + plan.period_ns;
            for &(j, _) in plan.topology.parents(c) {
                obs.need_ns[j] = obs.need_ns[j].max(e);
            }
        }
        // 3. Reconstruct, leader first, by re-running each ancestor's law from its newest
        //    known sample with the reconstructions of its own parents.
        let mut complete = true;
        for idx in 0..obs.ancestors.len() {
            let h = obs.ancestors[idx];
            let Some(known) = obs.known[h] else {
                obs.tracks[h].valid = false;
                complete = false;
                continue;
            };
            let span = obs.need_ns[h] - known.sample_ns;
            let wanted = if span <= 0 {
                1
            } else {
                ((span + plan.period_ns - 1) / plan.period_ns) as usize
            };
            let (done, rest) = obs.tracks.split_at_mut(h);
            let track = &mut rest[0];
            track.valid = true;
            track.t0_ns = known.sample_ns;
            track.states[0] = known.state;
            track.inputs[0] = known.input;
            track.len = 1;
            let sources = ReconstructedSources { plan, tracks: done };
            let (mut xk, mut uk) = (
                State::from_array(known.state),
                Input::from_array(known.input),
            );
            for kk in 1..wanted.min(HORIZON_CAPACITY) {
                let tk = known.sample_ns + kk as i64 * plan.period_ns;
                xk = zoh_step(xk, uk, plan.law.period_s, plan.law.l);
                counts.zoh_steps += 1;
                match evaluate(
                    plan,
                    h,
                    plan.gains[h],
                    tk,
                    xk,
                    uk.w,
                    &sources,
                    &mut self.terms,
                    counts,
                ) {
                    Some(m) => uk = m.input,
                    None => break,
                }
                track.states[kk] = xk.to_array();
                track.inputs[kk] = uk.to_array();
                track.len = kk + 1;
            }
            complete &= track.len >= wanted;
        }
        let c1 = clock.now_ns();
        stats.cpu_observer_ns = c1.saturating_sub(c0);
        // 4. This agent's own law on the reconstructions.
        let sources = ReconstructedSources {
            plan,
            tracks: &obs.tracks,
        };
        let mapped = evaluate(
            plan,
            self.id,
            self.gain,
            t_ns,
            x,
            self.w_prev,
            &sources,
            &mut self.terms,
            counts,
        );
        let u0 = actual_input(plan, t_ns, mapped, stats);
        stats.horizon_miss |= !complete && t_ns >= plan.ts_ns;
        let phi0 = if plan.formation.needs_leader_heading() {
            sources.leader_heading(t_ns)
        } else {
            None
        };
        // 5. The packet: own sample, and the newest known samples of every ancestor.
        out.states[0] = x.to_array();
        out.inputs[0] = u0.to_array();
        let mut n = 0;
        for &h in obs.ancestors.iter().take(ANCESTOR_CAPACITY) {
            if let Some(k) = obs.known[h] {
                out.ancestor_id[n] = h as u32;
                out.ancestor_sample_ns[n] = k.sample_ns;
                out.ancestor_state[n] = k.state;
                out.ancestor_input[n] = k.input;
                n += 1;
            }
        }
        let c2 = clock.now_ns();
        stats.cpu_law_ns = c2.saturating_sub(c1);
        stats.error = tracking_error(plan, self.id, t_ns, x, phi0);
        StepOutput {
            input: u0,
            meta: PacketMeta {
                len: 1,
                leader_sample_ns: 0,
                leader_len: 0,
                ancestors: n,
            },
            stats: *stats,
        }
    }
}

/// Fills the header of a packet kept in ordinary memory (the simulator's packets).
pub fn stamp_packet(
    packet: &mut OwnedPacket,
    agent: usize,
    k: u64,
    t_ns: i64,
    mode: Mode,
    meta: PacketMeta,
) {
    packet.agent = agent;
    packet.sample_index = k;
    packet.sample_ns = t_ns;
    packet.send_ns = t_ns;
    packet.mode = mode;
    packet.meta = meta;
}
