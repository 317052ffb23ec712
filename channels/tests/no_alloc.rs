//! Publishing and draining allocate nothing of ours once started (the only test of this
//! binary, so that the counting allocator sees no other test's allocations).
//!
//! iceoryx2 0.10 itself allocates one small shared-state object (`ChunkMutSharedState`,
//! an `Arc`) in every `loan_uninit`, also inside `send_copy`; it is freed on send, so the
//! allocator's thread cache serves it. The test pins that down as exactly one per publish,
//! so that any allocation of ours shows up.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use agents::network::{DelayDistribution, LinkModel};
use agents::packet::UnicycleBody;
use channels::{AgentPublisher, Clock, Inbox};
use common::*;

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator, only counting.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn draining_allocates_nothing_and_publishing_only_iceoryx2s_loan_state() {
    const T: i64 = 10_000_000;
    let domain = TestDomain::new();
    {
        let node = domain.node("agent1").unwrap();
        let link = LinkModel {
            delay: DelayDistribution::Uniform {
                min_ms: 0.0,
                max_ms: 30.0,
            },
            loss: 0.1,
        };
        let config = one_edge_inbox(link, 4, 3);
        let mut inbox = Inbox::<UnicycleBody>::create(&node, &config).unwrap();
        let mut publisher =
            AgentPublisher::<UnicycleBody>::create(&node, 0, 2, Clock::starting_now()).unwrap();
        let mut records = Vec::with_capacity(1000);
        let (mut in_publish, mut in_drain) = (0, 0);
        for k in 0..250u64 {
            let t = k as i64 * T;
            let a = ALLOCATIONS.load(Ordering::Relaxed);
            publisher
                .publish(&stamp(k, t), |s| fill_pattern(0, k, 21, s))
                .unwrap();
            let b = ALLOCATIONS.load(Ordering::Relaxed);
            inbox.drain(t, Some(&mut records));
            let c = ALLOCATIONS.load(Ordering::Relaxed);
            if k >= 50 {
                in_publish += b - a;
                in_drain += c - b;
            }
        }
        assert_eq!(in_drain, 0, "allocations in 200 drains");
        assert_eq!(
            in_publish, 200,
            "allocations in 200 publishes: iceoryx2's one per loan"
        );
        assert!(!records.is_empty());
    }
    domain.finish();
}
