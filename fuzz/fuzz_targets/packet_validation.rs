//! Any bytes as a packet in shared memory: `view()` accepts or rejects, never panics, and
//! what it accepts holds lengths within capacity and finite numbers only.

#![no_main]

use agents::packet::{ANCESTOR_CAPACITY, HORIZON_CAPACITY};
use channels::{PACKET_BYTES, PredictionPacket};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // A properly aligned packet, zeroed, then overwritten by as many bytes as there are:
    // the fuzzer's buffer itself has neither the size nor the alignment of a packet.
    let mut packet = Box::new(PredictionPacket::zeroed());
    let n = data.len().min(PACKET_BYTES);
    // SAFETY: the packet is `#[repr(C)]` integers and floats with no implicit padding, so
    // every byte pattern is a valid packet; `n` bytes fit inside it and do not overlap
    // `data`.
    unsafe {
        std::ptr::copy_nonoverlapping(
            data.as_ptr(),
            (&mut *packet as *mut PredictionPacket).cast::<u8>(),
            n,
        );
    }
    let Ok(v) = packet.view() else {
        return;
    };
    assert!(!v.states.is_empty() && v.states.len() <= HORIZON_CAPACITY);
    assert_eq!(v.states.len(), v.inputs.len());
    assert!(v.leader.phi.len() <= HORIZON_CAPACITY);
    assert_eq!(v.leader.phi.len(), v.leader.w.len());
    assert!(v.ancestors.id.len() <= ANCESTOR_CAPACITY);
    assert_eq!(v.ancestors.id.len(), v.ancestors.state.len());
    assert_eq!(v.ancestors.id.len(), v.ancestors.input.len());
    assert_eq!(v.ancestors.id.len(), v.ancestors.sample_ns.len());
    let finite = |x: &f64| x.is_finite();
    assert!(v.states.iter().flatten().all(finite));
    assert!(v.inputs.iter().flatten().all(finite));
    assert!(v.leader.phi.iter().chain(v.leader.w).all(finite));
    assert!(v.ancestors.state.iter().flatten().all(finite));
    assert!(v.ancestors.input.iter().flatten().all(finite));
});
