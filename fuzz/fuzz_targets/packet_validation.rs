//! Any bytes as a seed-001 packet body in shared memory: `Body::check` accepts or rejects,
//! never panics, and the view of what it accepts holds lengths within capacity and finite
//! numbers only. (The header's checks are plain comparisons, tested in `channels`.)

#![no_main]

use agents::agent::{Body, Stamped};
use agents::packet::{ANCESTOR_CAPACITY, HORIZON_CAPACITY, UnicycleBody};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // A properly aligned body, zeroed, then overwritten by as many bytes as there are:
    // the fuzzer's buffer itself has neither the size nor the alignment of a body.
    let mut body = Box::new(UnicycleBody::zeroed());
    let n = data.len().min(std::mem::size_of::<UnicycleBody>());
    // SAFETY: the body is a `Body`: `#[repr(C)]` integers and floats with no implicit
    // padding, so every byte pattern is a valid body; `n` bytes fit inside it and do not
    // overlap `data`.
    unsafe {
        std::ptr::copy_nonoverlapping(
            data.as_ptr(),
            (&mut *body as *mut UnicycleBody).cast::<u8>(),
            n,
        );
    }
    if body.check().is_err() {
        return;
    }
    assert!(body.valid_bytes() <= std::mem::size_of::<UnicycleBody>());
    let v = Stamped {
        from: 0,
        sample_index: 0,
        sample_ns: 0,
        send_ns: 0,
        body: &*body,
    }
    .view();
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
