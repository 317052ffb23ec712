//! The content of an active prediction packet, eq. (24), as the control code sees it.
//!
//! The packet that crosses shared memory is the `#[repr(C)]` type of the `channels` crate;
//! this module gives the control code a view of its fields as plain slices, so that the
//! same law and predictor functions read packets straight out of shared memory (real
//! processes) or out of an [`OwnedPacket`] (the simulator, and the receivers' "newest packet
//! per neighbour" copies), and write their predictions straight into a loaned sample.
//!
//! Entry `m` of a packet holds the sender's state and input at `sample_ns + m T`: entry 0
//! is what it measured and applied, entries `1..len` are its predictions (20)-(23).

/// Most (state, input) pairs one packet holds: `H + 1 <= HORIZON_CAPACITY`.
pub const HORIZON_CAPACITY: usize = 256;

/// Most ancestors whose newest samples one packet relays (observer baseline).
pub const ANCESTOR_CAPACITY: usize = 32;

/// How a receiver compensates network delay; also written into every packet header.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
#[repr(u8)]
pub enum Mode {
    /// Active prediction: senders publish their predicted trajectory, receivers shift it.
    Active = 0,
    /// Iterated-observer baseline: senders publish measured samples only, receivers
    /// re-run their ancestors' control laws to reconstruct the states they need.
    Observer = 1,
    /// No compensation: the newest received state is used as if it were current.
    None = 2,
}

impl Mode {
    /// The name used in scenario files, flags and reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Active => "active",
            Mode::Observer => "observer",
            Mode::None => "none",
        }
    }

    /// The mode with this header code, if any.
    pub fn from_code(code: u8) -> Option<Mode> {
        match code {
            0 => Some(Mode::Active),
            1 => Some(Mode::Observer),
            2 => Some(Mode::None),
            _ => None,
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The leader's heading track relayed for formations defined in the leader frame (55)-(56):
/// heading `phi[m]` and angular velocity `w[m]` of the leader at `sample_ns + m T`.
#[derive(Clone, Copy, Debug)]
pub struct LeaderTrack<'a> {
    pub sample_ns: i64,
    pub phi: &'a [f64],
    pub w: &'a [f64],
}

/// The newest measured samples of the sender's ancestors (observer baseline), as parallel
/// slices of equal length.
#[derive(Clone, Copy, Debug)]
pub struct AncestorSamples<'a> {
    pub id: &'a [u32],
    pub sample_ns: &'a [i64],
    pub state: &'a [[f64; 3]],
    pub input: &'a [[f64; 2]],
}

/// A read-only view of one received packet.
#[derive(Clone, Copy, Debug)]
pub struct PacketView<'a> {
    /// Sender's agent index.
    pub agent: usize,
    /// Sender's sample counter k.
    pub sample_index: u64,
    /// Sender's sample instant `s_j^k`, ns since the run's t0; entry 0 is at this instant.
    pub sample_ns: i64,
    /// When the sender published it, ns since t0 (transport latency = receipt - this).
    pub send_ns: i64,
    pub mode: Mode,
    /// States of entries `0..len` (len = `states.len()`).
    pub states: &'a [[f64; 3]],
    /// Inputs of entries `0..len`.
    pub inputs: &'a [[f64; 2]],
    pub leader: LeaderTrack<'a>,
    pub ancestors: AncestorSamples<'a>,
}

/// Writable slots of a packet being built, each of full capacity. The controller fills a
/// prefix of each and reports the lengths in a [`PacketMeta`].
#[derive(Debug)]
pub struct PacketSlots<'a> {
    pub states: &'a mut [[f64; 3]],
    pub inputs: &'a mut [[f64; 2]],
    pub leader_phi: &'a mut [f64],
    pub leader_w: &'a mut [f64],
    pub ancestor_id: &'a mut [u32],
    pub ancestor_sample_ns: &'a mut [i64],
    pub ancestor_state: &'a mut [[f64; 3]],
    pub ancestor_input: &'a mut [[f64; 2]],
}

/// What the controller wrote into [`PacketSlots`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PacketMeta {
    /// Valid entries: `H + 1` when the whole horizon could be predicted.
    pub len: usize,
    pub leader_sample_ns: i64,
    pub leader_len: usize,
    pub ancestors: usize,
}

/// A packet held in ordinary memory, with every array allocated once at full capacity.
#[derive(Clone, Debug)]
pub struct OwnedPacket {
    pub agent: usize,
    pub sample_index: u64,
    pub sample_ns: i64,
    pub send_ns: i64,
    pub mode: Mode,
    pub meta: PacketMeta,
    states: Box<[[f64; 3]]>,
    inputs: Box<[[f64; 2]]>,
    leader_phi: Box<[f64]>,
    leader_w: Box<[f64]>,
    ancestor_id: Box<[u32]>,
    ancestor_sample_ns: Box<[i64]>,
    ancestor_state: Box<[[f64; 3]]>,
    ancestor_input: Box<[[f64; 2]]>,
}

impl Default for OwnedPacket {
    fn default() -> Self {
        Self::new()
    }
}

impl OwnedPacket {
    /// An empty packet (no entries) with all capacity allocated.
    pub fn new() -> Self {
        OwnedPacket {
            agent: 0,
            sample_index: 0,
            sample_ns: 0,
            send_ns: 0,
            mode: Mode::Active,
            meta: PacketMeta::default(),
            states: vec![[0.0; 3]; HORIZON_CAPACITY].into_boxed_slice(),
            inputs: vec![[0.0; 2]; HORIZON_CAPACITY].into_boxed_slice(),
            leader_phi: vec![0.0; HORIZON_CAPACITY].into_boxed_slice(),
            leader_w: vec![0.0; HORIZON_CAPACITY].into_boxed_slice(),
            ancestor_id: vec![0; ANCESTOR_CAPACITY].into_boxed_slice(),
            ancestor_sample_ns: vec![0; ANCESTOR_CAPACITY].into_boxed_slice(),
            ancestor_state: vec![[0.0; 3]; ANCESTOR_CAPACITY].into_boxed_slice(),
            ancestor_input: vec![[0.0; 2]; ANCESTOR_CAPACITY].into_boxed_slice(),
        }
    }

    /// The writable slots, for the controller to fill.
    pub fn slots(&mut self) -> PacketSlots<'_> {
        PacketSlots {
            states: &mut self.states,
            inputs: &mut self.inputs,
            leader_phi: &mut self.leader_phi,
            leader_w: &mut self.leader_w,
            ancestor_id: &mut self.ancestor_id,
            ancestor_sample_ns: &mut self.ancestor_sample_ns,
            ancestor_state: &mut self.ancestor_state,
            ancestor_input: &mut self.ancestor_input,
        }
    }

    /// The valid part, as a receiver sees it.
    pub fn view(&self) -> PacketView<'_> {
        let m = self.meta;
        PacketView {
            agent: self.agent,
            sample_index: self.sample_index,
            sample_ns: self.sample_ns,
            send_ns: self.send_ns,
            mode: self.mode,
            states: &self.states[..m.len],
            inputs: &self.inputs[..m.len],
            leader: LeaderTrack {
                sample_ns: m.leader_sample_ns,
                phi: &self.leader_phi[..m.leader_len],
                w: &self.leader_w[..m.leader_len],
            },
            ancestors: AncestorSamples {
                id: &self.ancestor_id[..m.ancestors],
                sample_ns: &self.ancestor_sample_ns[..m.ancestors],
                state: &self.ancestor_state[..m.ancestors],
                input: &self.ancestor_input[..m.ancestors],
            },
        }
    }

    /// Copies the valid part of `view` in, without allocating. Lengths above capacity are
    /// cut to capacity (validation in `channels` rejects such packets before they get here).
    pub fn copy_from(&mut self, view: &PacketView<'_>) {
        let len = view
            .states
            .len()
            .min(view.inputs.len())
            .min(HORIZON_CAPACITY);
        let leader_len = view
            .leader
            .phi
            .len()
            .min(view.leader.w.len())
            .min(HORIZON_CAPACITY);
        let ancestors = view.ancestors.id.len().min(ANCESTOR_CAPACITY);
        self.agent = view.agent;
        self.sample_index = view.sample_index;
        self.sample_ns = view.sample_ns;
        self.send_ns = view.send_ns;
        self.mode = view.mode;
        self.states[..len].copy_from_slice(&view.states[..len]);
        self.inputs[..len].copy_from_slice(&view.inputs[..len]);
        self.leader_phi[..leader_len].copy_from_slice(&view.leader.phi[..leader_len]);
        self.leader_w[..leader_len].copy_from_slice(&view.leader.w[..leader_len]);
        self.ancestor_id[..ancestors].copy_from_slice(&view.ancestors.id[..ancestors]);
        self.ancestor_sample_ns[..ancestors]
            .copy_from_slice(&view.ancestors.sample_ns[..ancestors]);
        self.ancestor_state[..ancestors].copy_from_slice(&view.ancestors.state[..ancestors]);
        self.ancestor_input[..ancestors].copy_from_slice(&view.ancestors.input[..ancestors]);
        self.meta = PacketMeta {
            len,
            leader_sample_ns: view.leader.sample_ns,
            leader_len,
            ancestors,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn copy_from_keeps_only_the_valid_prefix() {
        let mut a = OwnedPacket::new();
        {
            let s = a.slots();
            s.states[0] = [1.0, 2.0, 3.0];
            s.states[1] = [4.0, 5.0, 6.0];
            s.inputs[0] = [0.5, 0.1];
            s.inputs[1] = [0.6, 0.2];
            s.leader_phi[0] = 0.3;
            s.leader_w[0] = 0.4;
        }
        a.meta = PacketMeta {
            len: 2,
            leader_sample_ns: -5,
            leader_len: 1,
            ancestors: 0,
        };
        a.agent = 3;
        a.sample_ns = 40;
        let mut b = OwnedPacket::new();
        b.copy_from(&a.view());
        let v = b.view();
        assert_eq!(v.agent, 3);
        assert_eq!(v.sample_ns, 40);
        assert_eq!(v.states, &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert_eq!(v.inputs.len(), 2);
        assert_eq!(v.leader.sample_ns, -5);
        assert_eq!(v.leader.phi, &[0.3]);
        assert!(v.ancestors.id.is_empty());
    }
}
