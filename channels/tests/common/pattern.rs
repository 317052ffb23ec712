//! The content of every test packet, shared by the tests and by `channels-probe` (which
//! includes this file), so sender and checker cannot disagree.

use agents::agent::BodyError;
use agents::packet::{Mode, PacketMeta, PacketSlots, UnicycleBody};

/// The content every test packet carries: entry m of packet k from agent a.
pub fn expected_state(agent: u32, k: u64, m: usize) -> [f64; 3] {
    [agent as f64, k as f64, m as f64 * 0.5]
}

pub fn expected_input(_agent: u32, k: u64, m: usize) -> [f64; 2] {
    [k as f64 + 0.25, -(m as f64)]
}

/// Fills `len` entries of a seed-001 body with the test pattern.
pub fn fill_pattern(agent: u32, k: u64, len: usize, b: &mut UnicycleBody) -> Result<(), BodyError> {
    b.fill(Mode::Active, |s| fill_slots(agent, k, len, s))
        .map(drop)
}

/// Writes the test pattern into the slots.
pub fn fill_slots(agent: u32, k: u64, len: usize, s: PacketSlots<'_>) -> PacketMeta {
    for m in 0..len {
        s.states[m] = expected_state(agent, k, m);
        s.inputs[m] = expected_input(agent, k, m);
    }
    s.leader_phi[0] = 0.125;
    s.leader_w[0] = -0.5;
    PacketMeta {
        len,
        leader_sample_ns: k as i64,
        leader_len: 1,
        ancestors: 0,
    }
}
