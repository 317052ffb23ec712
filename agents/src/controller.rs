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
//!   reconstructed by re-running its law from its newest known sample, leader first, as
//!   far as some law reads it. A reconstruction nothing new bears on is extended by a step
//!   instead of re-run: a fresh controller given the same packets computes the same input.
//! - `none`: the newest received state is used as if it were current.

use nalgebra::Vector2;

use crate::instrument::CpuClock;
use crate::kinematics::{Input, State, beta, zoh_step, zoh_step_with};
use crate::laws::{Gain, NeighbourTerm, follower_law, leader_law};
use crate::mapping::{Mapped, gamma_norm};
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

/// Counters threaded through one sample, and the ring of reference values already computed.
#[derive(Default)]
struct Counts {
    law_evals: u32,
    zoh_steps: u32,
    w_clips: u32,
    references: References,
}

impl Counts {
    /// r at `t_ns` (ns since t0), computed once per instant ([`References`]).
    fn reference(&mut self, plan: &Plan, t_ns: i64) -> Vector2<f64> {
        self.references.at(plan, t_ns)
    }
}

/// r(t) at the instants already evaluated, one slot per period modulo the ring's length.
/// The leader's law at s needs r(s) and r(s + T), eq. (13); its prediction (20)-(23) needs
/// r at every instant of its horizon `(d_0 + 1) M` and the next sample needs all of them
/// but one again. A slot holds its instant, so a value is only ever reused for the very
/// instant it was computed at, by the same expression: the outputs stay bit for bit.
#[derive(Clone, Debug, Default)]
struct References {
    /// `(t_ns, r(t))`; `i64::MIN` marks an empty slot.
    slots: Box<[(i64, Vector2<f64>)]>,
    /// The instant read last and its slot: the laws read the instants of a horizon in
    /// order, one period apart, so the next slot is found without a division.
    last: (i64, usize),
}

impl References {
    /// Room for a horizon of `HORIZON_CAPACITY` entries and the instant after it.
    fn new() -> References {
        References {
            slots: vec![(i64::MIN, Vector2::zeros()); HORIZON_CAPACITY + 1].into_boxed_slice(),
            last: (i64::MIN, 0),
        }
    }

    /// `r(t) = curve(max(0, t - ts))` at `t_ns`, from its slot when it holds that instant
    /// (computed directly while the ring is lent out and empty).
    fn at(&mut self, plan: &Plan, t_ns: i64) -> Vector2<f64> {
        let len = self.slots.len();
        if len == 0 {
            return plan.reference.at(Plan::seconds(t_ns), plan.ts_s());
        }
        let (last_ns, last_slot) = self.last;
        let index = if t_ns == last_ns {
            last_slot
        } else if last_ns != i64::MIN && t_ns == last_ns + plan.period_ns {
            (last_slot + 1) % len
        } else {
            t_ns.div_euclid(plan.period_ns).rem_euclid(len as i64) as usize
        };
        self.last = (t_ns, index);
        let slot = &mut self.slots[index];
        if slot.0 != t_ns {
            *slot = (t_ns, plan.reference.at(Plan::seconds(t_ns), plan.ts_s()));
        }
        slot.1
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
        let (now, next) = (
            plan.formation.at(t_s, ts_s, phi_now),
            plan.formation.at(next_s, ts_s, phi_next),
        );
        for &(j, a) in plan.topology.parents(agent) {
            let (y_now, y_next) = sources.positions(j, t_ns, counts)?;
            terms.push(NeighbourTerm {
                weight: a,
                y_now,
                y_next,
                rho_now: now.rho(j, agent),
                rho_next: next.rho(j, agent),
            });
        }
        follower_law(p, gain, x, w_prev, true, terms)
    };
    counts.law_evals += 1;
    counts.w_clips += u32::from(mapped.clipped);
    Some(mapped)
}

/// The input applied at `t_ns`: the law of `law`'s agent evaluated on `sources`, or zero
/// (a safe stop, a horizon miss once the formation started) where it cannot be evaluated.
fn actual_input(
    (plan, agent, gain): (&Plan, usize, Gain),
    (t_ns, x, w_prev): (i64, State, f64),
    sources: &impl Sources,
    terms: &mut Vec<NeighbourTerm>,
    (counts, stats): (&mut Counts, &mut StepStats),
) -> Input {
    match evaluate(plan, agent, gain, t_ns, x, w_prev, sources, terms, counts) {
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
fn tracking_error(
    plan: &Plan,
    agent: usize,
    (t_ns, x, phi0): (i64, State, Option<f64>),
    counts: &mut Counts,
) -> [f64; 2] {
    let (t_s, ts_s) = (Plan::seconds(t_ns), plan.ts_s());
    let phi0 = if agent == 0 { Some(x.phi) } else { phi0 };
    if plan.formation.needs_leader_heading() && phi0.is_none() {
        return [f64::NAN; 2];
    }
    let rho = plan.formation.rho0(agent, t_s, ts_s, phi0.unwrap_or(0.0));
    let e = x.p - counts.reference(plan, t_ns) - rho;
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
    /// A track with room for `capacity` entries (0 for agents that are not ancestors).
    fn new(capacity: usize) -> Track {
        Track {
            valid: false,
            t0_ns: 0,
            len: 0,
            states: vec![[0.0; 3]; capacity].into_boxed_slice(),
            inputs: vec![[0.0; 2]; capacity].into_boxed_slice(),
        }
    }

    /// Starts the reconstruction again from `known`, the newest measured sample.
    fn restart(&mut self, known: KnownSample) {
        self.valid = true;
        self.t0_ns = known.sample_ns;
        self.states[0] = known.state;
        self.inputs[0] = known.input;
        self.len = 1;
    }

    /// Extends the reconstruction of `agent` to `wanted` entries (at most the capacity) by
    /// re-running its law, (13) or (18)-(19), on the exact ZOH step (4) from its last entry,
    /// with its parents' reconstructions in `sources`. Stops at the first law whose data is
    /// missing. Extending gives what re-running from entry 0 would give as long as neither
    /// this agent's known sample nor anything its parents' tracks hold has changed.
    fn extend(
        &mut self,
        plan: &Plan,
        agent: usize,
        wanted: usize,
        sources: &ReconstructedSources<'_>,
        terms: &mut Vec<NeighbourTerm>,
        counts: &mut Counts,
    ) {
        let end = wanted.min(self.states.len());
        while self.len < end {
            let kk = self.len;
            let tk = self.t0_ns + kk as i64 * plan.period_ns;
            let (x_prev, u_prev) = (
                State::from_array(self.states[kk - 1]),
                Input::from_array(self.inputs[kk - 1]),
            );
            let xk = zoh_step(x_prev, u_prev, plan.law.period_s, plan.law.l);
            counts.zoh_steps += 1;
            let gain = plan.gains[agent];
            let Some(m) = evaluate(plan, agent, gain, tk, xk, u_prev.w, sources, terms, counts)
            else {
                break;
            };
            self.states[kk] = xk.to_array();
            self.inputs[kk] = m.input.to_array();
            self.len = kk + 1;
        }
    }
}

/// Entries a track starting at `t0_ns` needs to give a state at `until_ns`: entry m lies at
/// `t0 + m T`, and the last one is advanced by up to a full period, (14)-(15).
fn entries_until(until_ns: i64, t0_ns: i64, period_ns: i64) -> usize {
    let span = until_ns.saturating_sub(t0_ns);
    if span <= 0 {
        1
    } else {
        (span as u64).div_ceil(period_ns as u64) as usize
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
    /// Per agent index: its reconstruction started again at this sample, because a newer
    /// sample of it or of one of its ancestors arrived (or it has none).
    restarted: Vec<bool>,
}

impl Observer {
    /// The buffers of agent `id`: a full track per ancestor, allocated once.
    fn new(plan: &Plan, id: usize) -> Observer {
        let n = plan.agents();
        let ancestors = plan.topology.ancestors(id);
        let capacity = |j| {
            if ancestors.contains(&j) {
                HORIZON_CAPACITY
            } else {
                0
            }
        };
        let tracks = (0..n).map(|j| Track::new(capacity(j))).collect();
        Observer {
            ancestors,
            known: vec![None; n],
            tracks,
            need_ns: vec![0; n],
            restarted: vec![false; n],
        }
    }

    /// Step 1: the newest measured sample known of every ancestor, from the parents' own
    /// samples and the samples they relay.
    fn learn(&mut self, inbox: &[Option<PacketView<'_>>]) {
        for v in inbox.iter().flatten() {
            if let (Some(&s), Some(&u)) = (v.states.first(), v.inputs.first()) {
                self.learn_one(v.agent, v.sample_ns, s, u);
            }
            let a = v.ancestors;
            for n in 0..a.id.len() {
                self.learn_one(a.id[n] as usize, a.sample_ns[n], a.state[n], a.input[n]);
            }
        }
    }

    fn learn_one(&mut self, agent: usize, sample_ns: i64, state: [f64; 3], input: [f64; 2]) {
        if let Some(known) = self.known.get_mut(agent)
            && known.is_none_or(|k| k.sample_ns < sample_ns)
        {
            *known = Some(KnownSample {
                sample_ns,
                state,
                input,
            });
        }
    }

    /// Step 2: how far each ancestor must be reconstructed. Agent `id`'s law at t needs its
    /// parents' positions at t and t + T (and, for leader-frame formations, the leader's
    /// heading there). A state at E needs the owner's law only at its instants before E, and
    /// its law at s needs its own parents up to s + T. So nothing is reconstructed past what
    /// some descendant's law reads; with offsets 0 every ancestor is needed up to t + T.
    fn plan_reach(&mut self, plan: &Plan, id: usize, t_ns: i64) {
        for &h in &self.ancestors {
            self.need_ns[h] = i64::MIN;
        }
        self.require_parents_of(plan, id, t_ns + plan.period_ns);
        for idx in (0..self.ancestors.len()).rev() {
            let c = self.ancestors[idx];
            let Some(known) = self.known[c] else {
                continue;
            };
            let entries = entries_until(self.need_ns[c], known.sample_ns, plan.period_ns);
            let laws = entries.min(HORIZON_CAPACITY) - 1;
            if laws > 0 {
                let last_law_ns = known.sample_ns + laws as i64 * plan.period_ns;
                self.require_parents_of(plan, c, last_law_ns + plan.period_ns);
            }
        }
    }

    /// Agent `c`'s law reads its parents (and the leader's heading) up to `until_ns`.
    fn require_parents_of(&mut self, plan: &Plan, c: usize, until_ns: i64) {
        for &(j, _) in plan.topology.parents(c) {
            self.need_ns[j] = self.need_ns[j].max(until_ns);
        }
        if c != 0 && plan.formation.needs_leader_heading() {
            self.need_ns[0] = self.need_ns[0].max(until_ns);
        }
    }

    /// Step 3: reconstruct, leader first, each ancestor up to its reach with the
    /// reconstructions of its own parents. An ancestor is re-run from its newest known
    /// sample only when that sample, or one of its ancestors' reconstructions, is new;
    /// otherwise last sample's reconstruction is extended, which gives the same entries.
    /// False when some ancestor could not be reconstructed as far as needed.
    fn reconstruct(
        &mut self,
        plan: &Plan,
        terms: &mut Vec<NeighbourTerm>,
        counts: &mut Counts,
    ) -> bool {
        let mut complete = true;
        for idx in 0..self.ancestors.len() {
            let h = self.ancestors[idx];
            let Some(known) = self.known[h] else {
                self.tracks[h].valid = false;
                self.restarted[h] = true;
                complete = false;
                continue;
            };
            let restart = !self.tracks[h].valid
                || self.tracks[h].t0_ns != known.sample_ns
                || plan
                    .topology
                    .parents(h)
                    .iter()
                    .any(|&(j, _)| self.restarted[j]);
            self.restarted[h] = restart;
            let wanted = entries_until(self.need_ns[h], known.sample_ns, plan.period_ns);
            let (done, rest) = self.tracks.split_at_mut(h);
            let track = &mut rest[0];
            if restart {
                track.restart(known);
            }
            let sources = ReconstructedSources { plan, tracks: done };
            track.extend(plan, h, wanted, &sources, terms, counts);
            complete &= track.len >= wanted;
        }
        complete
    }

    /// Step 5: the newest known samples of every ancestor, relayed in this agent's packet.
    /// Returns how many were written.
    fn relay(&self, out: &mut PacketSlots<'_>) -> usize {
        let mut n = 0;
        for &h in self.ancestors.iter().take(ANCESTOR_CAPACITY) {
            if let Some(k) = self.known[h] {
                out.ancestor_id[n] = h as u32;
                out.ancestor_sample_ns[n] = k.sample_ns;
                out.ancestor_state[n] = k.state;
                out.ancestor_input[n] = k.input;
                n += 1;
            }
        }
        n
    }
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
    /// r(t) at the instants this agent's laws already read, kept from sample to sample.
    references: References,
}

impl Controller {
    /// The controller of agent `id` of `plan`.
    pub fn new(plan: &Plan, id: usize) -> Controller {
        let parents = plan.topology.parents(id).to_vec();
        let observer = (plan.mode == Mode::Observer).then(|| Observer::new(plan, id));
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
            references: References::new(),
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
        let mut counts = Counts {
            references: std::mem::take(&mut self.references),
            ..Counts::default()
        };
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
        self.references = counts.references;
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
        mut out: PacketSlots<'_>,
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
        let law = (plan, self.id, self.gain);
        let now = (t_ns, x, self.w_prev);
        let u0 = actual_input(law, now, &sources, &mut self.terms, (counts, stats));
        let phi0 = sources.leader_heading(t_ns);
        stats.error = tracking_error(plan, self.id, (t_ns, x, phi0), counts);
        let c1 = clock.now_ns();
        stats.cpu_law_ns = c1.saturating_sub(c0);

        // Entry 0: what was measured and applied. Entries 1..=H: predictions (20)-(23).
        out.states[0] = x.to_array();
        out.inputs[0] = u0.to_array();
        let horizon = if stale || stats.safe_stop {
            0
        } else {
            self.horizon
        };
        let len = predict(
            law,
            t_ns,
            (x, u0),
            horizon,
            &sources,
            &mut self.terms,
            &mut out,
            (counts, stats),
        );
        note_prediction(&mut self.predicted, plan.m, (k, x), len, &out, stats);
        let (leader_sample_ns, leader_len) =
            relay_leader_track(self.id, needs_heading, t_ns, len, leader.as_ref(), &mut out);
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

    /// The observer baseline's sample: learn the ancestors' newest samples, reconstruct
    /// them as far as the laws need, evaluate this agent's law on the reconstructions and
    /// relay what it knows.
    #[allow(clippy::too_many_arguments)]
    fn step_observer(
        &mut self,
        t_ns: i64,
        x: State,
        inbox: &[Option<PacketView<'_>>],
        mut out: PacketSlots<'_>,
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
        obs.learn(inbox);
        obs.plan_reach(plan, self.id, t_ns);
        let complete = obs.reconstruct(plan, &mut self.terms, counts);
        let c1 = clock.now_ns();
        stats.cpu_observer_ns = c1.saturating_sub(c0);
        // 4. This agent's own law on the reconstructions.
        let sources = ReconstructedSources {
            plan,
            tracks: &obs.tracks,
        };
        let law = (plan, self.id, self.gain);
        let now = (t_ns, x, self.w_prev);
        let u0 = actual_input(law, now, &sources, &mut self.terms, (counts, stats));
        stats.horizon_miss |= !complete && t_ns >= plan.ts_ns;
        let phi0 = if plan.formation.needs_leader_heading() {
            sources.leader_heading(t_ns)
        } else {
            None
        };
        // The packet: own sample, and the newest known samples of every ancestor.
        out.states[0] = x.to_array();
        out.inputs[0] = u0.to_array();
        let ancestors = obs.relay(&mut out);
        let c2 = clock.now_ns();
        stats.cpu_law_ns = c2.saturating_sub(c1);
        stats.error = tracking_error(plan, self.id, (t_ns, x, phi0), counts);
        StepOutput {
            input: u0,
            meta: PacketMeta {
                len: 1,
                leader_sample_ns: 0,
                leader_len: 0,
                ancestors,
            },
            stats: *stats,
        }
    }
}

/// Active prediction (20)-(23): entries `1..=horizon` of agent `id`'s own trajectory
/// from `(x, u0)` at `t_ns`, each the exact ZOH step of the one before under the law
/// evaluated there. Returns the number of valid entries (it stops at the first the law
/// cannot evaluate).
#[allow(clippy::too_many_arguments)]
fn predict(
    (plan, id, gain): (&Plan, usize, Gain),
    t_ns: i64,
    (x, u0): (State, Input),
    horizon: usize,
    sources: &impl Sources,
    terms: &mut Vec<NeighbourTerm>,
    out: &mut PacketSlots<'_>,
    (counts, stats): (&mut Counts, &mut StepStats),
) -> usize {
    let mut len = 1;
    let (mut xm, mut um) = (x, u0);
    let mut beta_m = beta(u0.w, plan.law.period_s);
    for m in 1..=horizon {
        let tm = t_ns + m as i64 * plan.period_ns;
        xm = zoh_step_with(xm, um, plan.law.period_s, plan.law.l, beta_m);
        counts.zoh_steps += 1;
        match evaluate(plan, id, gain, tm, xm, um.w, sources, terms, counts) {
            Some(mp) => (um, beta_m) = (mp.input, mp.beta_s),
            None => {
                stats.horizon_miss |= t_ns >= plan.ts_ns;
                break;
            }
        }
        out.states[m] = xm.to_array();
        out.inputs[m] = um.to_array();
        len = m + 1;
    }
    len
}

/// Prediction error: compares the position now with what was predicted for now M samples
/// ago (`predicted`, one slot per sample modulo M + 1), and keeps this sample's prediction
/// M samples on.
fn note_prediction(
    predicted: &mut [Option<(u64, Vector2<f64>)>],
    m: usize,
    (k, x): (u64, State),
    len: usize,
    out: &PacketSlots<'_>,
    stats: &mut StepStats,
) {
    let slots = predicted.len() as u64;
    let mm = m as u64;
    if k >= mm
        && let Some((k_made, y)) = predicted[((k - mm) % slots) as usize]
        && k_made + mm == k
    {
        stats.prediction_error_m = (x.p - y).norm();
    }
    predicted[(k % slots) as usize] = (len > m).then(|| {
        let s = out.states[m];
        (k, Vector2::new(s[0], s[1]))
    });
}

/// The leader's heading track, relayed for leader-frame formations (55)-(56): the
/// leader builds it from its own `len` entries, a follower passes on the newest it got.
/// Returns the track's instant and length.
fn relay_leader_track(
    id: usize,
    needs_heading: bool,
    t_ns: i64,
    len: usize,
    newest: Option<&LeaderTrack<'_>>,
    out: &mut PacketSlots<'_>,
) -> (i64, usize) {
    if !needs_heading {
        (0, 0)
    } else if id == 0 {
        for m in 0..len {
            out.leader_phi[m] = out.states[m][2];
            out.leader_w[m] = out.inputs[m][1];
        }
        (t_ns, len)
    } else if let Some(l) = newest {
        let n = l.phi.len().min(l.w.len());
        out.leader_phi[..n].copy_from_slice(&l.phi[..n]);
        out.leader_w[..n].copy_from_slice(&l.w[..n]);
        (l.sample_ns, n)
    } else {
        (0, 0)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formation::Formation;
    use crate::instrument::NoClock;
    use crate::laws::LawParams;
    use crate::network::{DelayDistribution, LinkModel};
    use crate::reference::Reference;
    use crate::topology::{Edge, HorizonRule, Topology};
    use crate::unicycle::sim::{SimConfig, SimOutput, simulate};

    const T: i64 = 20_000_000;

    /// Figure-eight, world-frame fixed formation (one offset per follower, so any n works).
    fn plan(topology: Topology, m: usize, mode: Mode) -> Plan {
        let n = topology.len();
        let offsets = (1..n)
            .map(|i| {
                let row = i.div_ceil(2) as f64;
                [-0.5 * row, if i % 2 == 1 { -0.5 } else { 0.5 } * row]
            })
            .collect();
        Plan::new(
            T,
            LawParams::new(0.02, 0.1, 10.0),
            m,
            mode,
            HorizonRule::Paper,
            topology,
            vec![Gain::PAPER; n],
            Formation::Fixed { offsets },
            Reference::figure_eight(),
        )
    }

    /// Start of the counted window, `(2 d_0 - 1) M T`: from then on every ancestor sample an
    /// observer starts from lies after ts (as in `bench cost`).
    fn steady_ns(plan: &Plan) -> i64 {
        (2 * plan.topology.depth(0) as i64 - 1) * plan.bound_ns()
    }

    /// The worst case: offsets 0, every delay exactly M T, no loss, `samples` samples in the
    /// counted window.
    fn worst_case(plan: Plan, samples: i64) -> SimConfig {
        let n = plan.agents();
        let delay_ms = plan.m as f64 * 20.0;
        let links = plan
            .topology
            .edges()
            .iter()
            .map(|e| {
                let delay = DelayDistribution::Fixed { ms: delay_ms };
                (e.from, e.to, LinkModel { delay, loss: 0.0 })
            })
            .collect();
        SimConfig {
            duration_ns: steady_ns(&plan) + samples * T,
            initial: initial_states(&plan),
            plan,
            offsets_ns: vec![0; n],
            links,
            seed: 7,
            mismatch: [1.0, 1.0],
        }
    }

    /// The normal case: spread offsets, delay uniform up to M T, 10 % loss.
    fn normal_case(plan: Plan, duration_ns: i64) -> SimConfig {
        let n = plan.agents();
        let max_ms = plan.m as f64 * 20.0;
        let links = plan
            .topology
            .edges()
            .iter()
            .map(|e| {
                let delay = DelayDistribution::Uniform {
                    min_ms: 0.0,
                    max_ms,
                };
                (e.from, e.to, LinkModel { delay, loss: 0.1 })
            })
            .collect();
        SimConfig {
            duration_ns,
            initial: initial_states(&plan),
            plan,
            offsets_ns: (0..n as i64).map(|i| (i * 7_300_000) % T).collect(),
            links,
            seed: 42,
            mismatch: [1.0, 1.0],
        }
    }

    fn initial_states(plan: &Plan) -> Vec<State> {
        (0..plan.agents())
            .map(|i| {
                let rho = plan.formation.rho0(i, 0.0, plan.ts_s(), 0.0);
                State::new(rho.x + 0.05, 1.5 + rho.y - 0.04, 0.1)
            })
            .collect()
    }

    /// The observer's worst-case count of agent `i` in a tree:
    /// `1 + M * sum over its ancestors a of hop(a)`.
    fn lower_bound(topology: &Topology, i: usize, m: usize) -> u32 {
        let hops: usize = topology
            .ancestors(i)
            .iter()
            .map(|&a| topology.hops(i) - topology.hops(a))
            .sum();
        (1 + m * hops) as u32
    }

    /// Each agent's law evaluations per sample in the counted window, which must be the
    /// same at every sample there.
    fn counted_law_evals(out: &SimOutput, from_ns: i64) -> Vec<u32> {
        out.records
            .records
            .iter()
            .map(|r| {
                let counted: Vec<u32> = r
                    .samples
                    .iter()
                    .filter(|s| s.t_ns >= from_ns)
                    .map(|s| s.law_evals)
                    .collect();
                assert!(!counted.is_empty(), "no sample counted");
                assert!(counted.iter().all(|&c| c == counted[0]), "{counted:?}");
                counted[0]
            })
            .collect()
    }

    fn max_input_diff(a: &SimOutput, b: &SimOutput) -> f64 {
        let mut worst: f64 = 0.0;
        for (ra, rb) in a.records.records.iter().zip(&b.records.records) {
            assert_eq!(ra.samples.len(), rb.samples.len());
            for (x, y) in ra.samples.iter().zip(&rb.samples) {
                let d = (x.input[0] - y.input[0])
                    .abs()
                    .max((x.input[1] - y.input[1]).abs());
                worst = worst.max(d);
            }
        }
        worst
    }

    fn misses(out: &SimOutput) -> usize {
        let samples = out.records.records.iter().flat_map(|r| &r.samples);
        samples.filter(|s| s.horizon_miss).count()
    }

    /// Agent `i`'s law evaluations in one observer sample at `t_ns` with the packets the
    /// worst case delivers: each parent's sample of `t - M T`, relaying every ancestor a at
    /// `t - hop(a) M T` (agents at rest on their formation places, which a count ignores).
    fn worst_case_step(plan: &Plan, i: usize, t_ns: i64) -> u32 {
        let topology = &plan.topology;
        let places = initial_states(plan);
        let at_rest = |a: usize| places[a].to_array();
        let hop = |a: usize| (topology.hops(i) - topology.hops(a)) as i64;
        let mut controller = Controller::new(plan, i);
        let packets: Vec<OwnedPacket> = controller
            .parents()
            .iter()
            .map(|&(p, _)| {
                let mut packet = OwnedPacket::new();
                let slots = packet.slots();
                slots.states[0] = at_rest(p);
                let ancestors = topology.ancestors(p);
                for (n, &a) in ancestors.iter().enumerate() {
                    slots.ancestor_id[n] = a as u32;
                    slots.ancestor_sample_ns[n] = t_ns - hop(a) * plan.bound_ns();
                    slots.ancestor_state[n] = at_rest(a);
                }
                let meta = PacketMeta {
                    len: 1,
                    ancestors: ancestors.len(),
                    ..PacketMeta::default()
                };
                let sample_ns = t_ns - plan.bound_ns();
                stamp_packet(&mut packet, p, 0, sample_ns, Mode::Observer, meta);
                packet
            })
            .collect();
        let inbox: Vec<Option<PacketView<'_>>> = packets.iter().map(|p| Some(p.view())).collect();
        let x = State::from_array(at_rest(i));
        let mut out = OwnedPacket::new();
        let k = (t_ns / plan.period_ns) as u64;
        let step = controller.step(k, t_ns, x, &inbox, out.slots(), &NoClock);
        assert!(!step.stats.horizon_miss, "agent {i} missed data");
        step.stats.law_evals
    }

    #[test]
    fn the_reference_ring_gives_r_exactly_at_any_instant_in_any_order() {
        let plan = plan(Topology::preset("star:3").unwrap(), 5, Mode::Active);
        let mut ring = References::new();
        let eps = 7_300_000;
        // A horizon read in order, the next sample's, one far ahead (the same slot as an
        // earlier instant), instants off the grid, before ts and back again.
        let mut instants: Vec<i64> = (0..17).map(|m| eps + m * T).collect();
        instants.extend((1..18).map(|m| eps + m * T));
        instants.extend([
            eps + 257 * T,
            eps,
            3,
            eps + 1,
            0,
            eps + 16 * T,
            eps + 257 * T,
        ]);
        for t_ns in instants {
            let want = plan.reference.at(Plan::seconds(t_ns), plan.ts_s());
            assert_eq!(ring.at(&plan, t_ns), want, "at {t_ns} ns");
        }
    }

    #[test]
    fn observer_evaluates_the_lower_bound_on_every_chain_and_star_up_to_20_agents_and_m_10() {
        for kind in ["chain", "star"] {
            for n in 2..=20 {
                let topology = Topology::preset(&format!("{kind}:{n}")).unwrap();
                for m in 1..=10 {
                    let plan = plan(topology.clone(), m, Mode::Observer);
                    let t_ns = steady_ns(&plan);
                    for i in 0..n {
                        let counted = worst_case_step(&plan, i, t_ns);
                        let bound = lower_bound(&topology, i, m);
                        assert_eq!(counted, bound, "{kind}:{n} M = {m} agent {i}");
                    }
                }
            }
        }
    }

    /// The observer in the worst case, in virtual time: each agent's counts from the
    /// steady window on, against the lower bound, and its inputs against active prediction's.
    fn observer_in_the_worst_case_is_minimal_and_exact(topology: &Topology, m: usize) {
        let what = format!("{} agents, M = {m}", topology.len());
        let observer = worst_case(plan(topology.clone(), m, Mode::Observer), 2);
        let out = simulate(&observer, &NoClock);
        let counted = counted_law_evals(&out, steady_ns(&observer.plan));
        let bound: Vec<u32> = (0..topology.len())
            .map(|i| lower_bound(topology, i, m))
            .collect();
        assert_eq!(counted, bound, "{what}: observer law evaluations");
        let active = worst_case(plan(topology.clone(), m, Mode::Active), 2);
        let active = simulate(&active, &NoClock);
        let d = max_input_diff(&active, &out);
        assert!(
            d < 1e-9,
            "{what}: observer inputs differ from active ones by {d}"
        );
        assert_eq!(misses(&out), 0, "{what}");
    }

    #[test]
    fn worst_case_observer_in_virtual_time_evaluates_the_lower_bound_and_the_active_inputs() {
        for n in 2..=20 {
            for kind in ["chain", "star"] {
                let topology = Topology::preset(&format!("{kind}:{n}")).unwrap();
                let ms = if n <= 6 { 1..=10 } else { 1..=1 };
                for m in ms {
                    observer_in_the_worst_case_is_minimal_and_exact(&topology, m);
                }
            }
        }
    }

    #[test]
    fn worst_case_observer_on_a_branching_tree_evaluates_the_lower_bound() {
        let tree = branching_tree();
        for m in [1, 3] {
            observer_in_the_worst_case_is_minimal_and_exact(&tree, m);
        }
    }

    #[test]
    fn worst_case_active_prediction_evaluates_its_law_once_per_horizon_step_and_once_more() {
        let topologies = [
            Topology::preset("chain:5").unwrap(),
            Topology::preset("star:5").unwrap(),
            branching_tree(),
        ];
        for topology in topologies {
            for m in [1, 4] {
                let cfg = worst_case(plan(topology.clone(), m, Mode::Active), 2);
                let out = simulate(&cfg, &NoClock);
                let expected: Vec<u32> = cfg.plan.horizons.iter().map(|&h| 1 + h as u32).collect();
                let counted = counted_law_evals(&out, steady_ns(&cfg.plan));
                assert_eq!(counted, expected, "{} agents, M = {m}", topology.len());
            }
        }
    }

    #[test]
    fn observer_reproduces_the_active_inputs_with_offsets_random_delay_and_loss() {
        for topology in [Topology::preset("chain:5").unwrap(), branching_tree()] {
            let duration_ns = 4_000_000_000;
            let observer = normal_case(plan(topology.clone(), 3, Mode::Observer), duration_ns);
            let active = normal_case(plan(topology.clone(), 3, Mode::Active), duration_ns);
            let (observer, active) = (simulate(&observer, &NoClock), simulate(&active, &NoClock));
            let d = max_input_diff(&active, &observer);
            assert!(d < 1e-9, "{} agents: inputs differ by {d}", topology.len());
            assert_eq!(misses(&observer), 0);
        }
    }

    #[test]
    fn under_model_error_the_observer_still_gives_the_active_inputs_on_a_tree() {
        // Both schemes act on the same information: a parent's prediction made at its
        // sample from its measured state and its own parents' predictions is what the
        // observer reconstructs from the same samples, relayed.
        for topology in [Topology::preset("chain:4").unwrap(), branching_tree()] {
            let run = |mode, mismatch| {
                let mut cfg = normal_case(plan(topology.clone(), 3, mode), 3_000_000_000);
                cfg.mismatch = [mismatch, mismatch];
                simulate(&cfg, &NoClock)
            };
            let (active, observer) = (run(Mode::Active, 1.02), run(Mode::Observer, 1.02));
            let d = max_input_diff(&active, &observer);
            assert!(d < 1e-9, "{} agents: inputs differ by {d}", topology.len());
            let ideal = run(Mode::Active, 1.0);
            assert!(
                max_input_diff(&active, &ideal) > 1e-3,
                "the model error changed nothing"
            );
        }
    }

    /// Runs `topology` by hand at offsets 0, each receiver seeing at sample k its parent's
    /// packet of sample `k - lag`, the lag cycling through 0..=M so that M samples in M + 1
    /// bring nothing new; the plant applies `mismatch` to (v, w). Each agent's controller
    /// extends what it reconstructed before; a fresh controller stepped with the same
    /// packets re-runs everything, and must compute the same input to the last bit.
    /// Returns the law evaluations of both.
    fn extended_and_rerun(topology: Topology, m: usize, mismatch: f64, samples: u64) -> (u64, u64) {
        let plan = plan(topology, m, Mode::Observer);
        let n = plan.agents();
        let mut controllers: Vec<Controller> = (0..n).map(|i| Controller::new(&plan, i)).collect();
        let mut plants = initial_states(&plan);
        let mut w_prev = vec![0.0; n];
        let mut sent: Vec<Vec<OwnedPacket>> = vec![Vec::new(); n];
        let (mut extended, mut rerun) = (0, 0);
        for k in 0..samples {
            let t_ns = k as i64 * T;
            for i in 0..n {
                let lag = (k as usize + i) % (m + 1);
                let inbox: Vec<Option<PacketView<'_>>> = controllers[i]
                    .parents()
                    .iter()
                    .map(|&(p, _)| (k as usize).checked_sub(lag).map(|j| sent[p][j].view()))
                    .collect();
                let (x, mut out, mut scratch) = (plants[i], OwnedPacket::new(), OwnedPacket::new());
                let step = controllers[i].step(k, t_ns, x, &inbox, out.slots(), &NoClock);
                let mut fresh = Controller::new(&plan, i);
                fresh.restore_turn_rate(w_prev[i]);
                let again = fresh.step(k, t_ns, x, &inbox, scratch.slots(), &NoClock);
                assert_eq!(step.input, again.input, "agent {i} sample {k}");
                (extended, rerun) = (
                    extended + u64::from(step.stats.law_evals),
                    rerun + u64::from(again.stats.law_evals),
                );
                stamp_packet(&mut out, i, k, t_ns, Mode::Observer, step.meta);
                sent[i].push(out);
                w_prev[i] = step.input.w;
                let applied = Input::new(step.input.v * mismatch, step.input.w * mismatch);
                plants[i] = zoh_step(x, applied, plan.law.period_s, plan.law.l);
            }
        }
        (extended, rerun)
    }

    #[test]
    fn extending_a_reconstruction_gives_what_re_running_it_gives_with_and_without_model_error() {
        for mismatch in [1.0, 1.02] {
            let (extended, rerun) = extended_and_rerun(branching_tree(), 3, mismatch, 120);
            assert!(
                3 * extended < 2 * rerun,
                "mismatch {mismatch}: {extended} law evaluations extending, {rerun} re-running"
            );
        }
    }

    /// A branching tree in breadth-first order: 0 -> 1, 2; 1 -> 3, 4; 2 -> 5; 4 -> 6 -> 7.
    fn branching_tree() -> Topology {
        let e = |from, to| Edge {
            from,
            to,
            weight: 1.0,
        };
        Topology::from_edges(&[
            e(0, 1),
            e(0, 2),
            e(1, 3),
            e(1, 4),
            e(2, 5),
            e(4, 6),
            e(6, 7),
        ])
        .unwrap()
    }
}
