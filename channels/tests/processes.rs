//! The transport between real processes over real shared memory. Each test takes the
//! cross-crate process lock, uses its own run prefix and root directory, and checks that
//! nothing of it is left in /dev/shm afterwards. No assertion depends on timing.

mod common;

use agents::network::{DelayDistribution, DelayLine, LinkModel};
use agents::packet::UnicycleBody;
use agents::run_records::PacketFate;
use channels::service::{Control, control_service};
use channels::{Clock, Inbox, InboxConfig, RejectReason};
use common::*;
use phalanx_tests::process::process_lock;

const T: i64 = 10_000_000;

fn ideal_inbox(agent: u32, from: u32, n_agents: u32) -> InboxConfig {
    let mut config = InboxConfig {
        agent,
        n_agents,
        future_tolerance_ns: 1_000_000_000,
        ..one_edge_inbox(LinkModel::IDEAL, 5, 1)
    };
    config.edges[0].from = from;
    config
}

#[test]
fn packets_from_another_process_arrive_intact() {
    let _lock = process_lock();
    let domain = TestDomain::new();
    {
        let clock = Clock::starting_now();
        let node = domain.node("receiver").unwrap();
        let mut inbox = Inbox::<UnicycleBody>::create(&node, &ideal_inbox(1, 0, 2)).unwrap();
        let t0 = clock.t0_monotonic_ns().to_string();
        let probe = probe(
            &domain,
            &format!("--role publish --agent 0 --count 200 --len 9 --period-us 300 --t0 {t0}"),
        );
        let (mut first, mut last) = (None, None);
        wait_until("packet 199", GENEROUS, || {
            inbox.drain(clock.now_ns(), None);
            if let Some(v) = inbox.newest(0) {
                let k = check_pattern(0, 9, &v);
                assert!(
                    last.is_none_or(|l| k >= l),
                    "went back from {last:?} to {k}"
                );
                first.get_or_insert(k);
                last = Some(k);
            }
            last == Some(199)
        });
        probe.wait_success();
        let c = inbox.counters(0).unwrap();
        assert_eq!(c.rejected_total(), 0, "{c:?}");
        // Every packet from the first one accepted on is accepted or counted lost. Packets
        // overwritten in the queue before the receiver's first drain (a loaded box can
        // keep it off the CPU that long) come before the first accepted one, which is at
        // most the first one seen.
        let accounted = c.accepted + c.lost;
        assert!(accounted <= 200, "{c:?}");
        assert!(
            200 - accounted <= first.unwrap(),
            "first seen {first:?}, {c:?}"
        );
    }
    domain.finish();
}

/// What the same delay line gives in-process for the lock-step stamps: the sample index
/// visible at each receiver sample.
fn simulated(link: LinkModel, seed: u64, m: i64, phase: i64, count: u64) -> Vec<Option<u64>> {
    let mut line = DelayLine::new(link, seed, (0, 1), m * T, 0, m as usize + 4);
    let mut in_slot = vec![0u64; line.capacity()];
    let mut visible = None;
    (0..count)
        .map(|k| {
            let t = k as i64 * T;
            if let Some(a) = line.push(k, t) {
                in_slot[a.slot] = k;
            }
            line.release(t + phase, |slot, _| visible = Some(in_slot[slot]));
            visible
        })
        .collect()
}

/// The go-ahead a lock-step probe waits for after its packet `k`.
fn go_ahead(k: u64) -> Control {
    Control {
        kind: 0,
        agent: 1,
        value: k,
    }
}

/// Runs the lock-step probe against an inbox with `link` and `seed`; returns the visible
/// sample index at each receiver sample, and the inbox's records.
fn lockstep_run(
    link: LinkModel,
    seed: u64,
    m: i64,
    phase: i64,
    count: u64,
) -> (Vec<Option<u64>>, Vec<agents::run_records::PacketRecord>) {
    let domain = TestDomain::new();
    let out;
    {
        let node = domain.node("receiver").unwrap();
        let config = one_edge_inbox(link, m, seed);
        let mut inbox = Inbox::<UnicycleBody>::create(&node, &config).unwrap();
        let acks = control_service(&node, "phalanx/test/ack").unwrap();
        let ack = acks.publisher().unwrap();
        let probe = probe(
            &domain,
            &format!("--role lockstep --count {count} --len 3 --t-ns {T}"),
        );
        let mut records = Vec::with_capacity(2 * count as usize);
        let mut seen = Vec::with_capacity(count as usize);
        for k in 0..count {
            wait_until(&format!("packet {k}"), GENEROUS, || inbox.has_pending());
            let now = k as i64 * T + phase;
            inbox.drain(now, Some(&mut records));
            let visible = inbox.newest(0).map(|v| {
                assert!(now - v.sample_ns <= m * T, "age above M T at sample {k}");
                check_pattern(0, 3, &v)
            });
            seen.push(visible);
            ack.send_copy(go_ahead(k)).unwrap();
        }
        probe.wait_success();
        let c = inbox.counters(0).unwrap();
        assert_eq!(c.accepted, count, "{c:?}");
        assert_eq!(c.rejected_total() + c.lost, 0, "{c:?}");
        out = (seen, records);
    }
    domain.finish();
    out
}

#[test]
fn injected_delay_keeps_its_bound_and_follows_its_seed() {
    let _lock = process_lock();
    let (m, phase, count) = (5, 3_000_000, 150);
    let link = LinkModel {
        delay: DelayDistribution::Uniform {
            min_ms: 0.0,
            max_ms: 80.0,
        },
        loss: 0.2,
    };
    let (a, records) = lockstep_run(link, 42, m, phase, count);
    assert_eq!(
        a,
        simulated(link, 42, m, phase, count),
        "differs from the simulator"
    );
    let (b, _) = lockstep_run(link, 42, m, phase, count);
    assert_eq!(a, b, "same seed, different network");
    let (c, _) = lockstep_run(link, 43, m, phase, count);
    assert_ne!(a, c, "another seed gave the same network");
    assert_eq!(c, simulated(link, 43, m, phase, count));
    // Reordering happened, loss was injected, and the records tell delivered from dropped.
    let delivered: Vec<_> = records
        .iter()
        .filter(|r| r.fate == PacketFate::Delivered)
        .collect();
    assert!(
        delivered
            .windows(2)
            .all(|w| w[0].sample_ns < w[1].sample_ns)
    );
    assert!(
        delivered
            .iter()
            .all(|r| r.visible_ns - r.sample_ns <= m * T)
    );
    assert!(records.iter().any(|r| r.fate == PacketFate::Dropped));
    assert!(delivered.len() < count as usize);
}

#[test]
fn bad_packets_are_rejected_counted_and_never_visible() {
    let _lock = process_lock();
    let domain = TestDomain::new();
    {
        let node = domain.node("receiver").unwrap();
        let config = InboxConfig {
            future_tolerance_ns: T,
            ..ideal_inbox(1, 0, 3)
        };
        let mut inbox = Inbox::<UnicycleBody>::create(&node, &config).unwrap();
        let acks = control_service(&node, "phalanx/test/ack").unwrap();
        let ack = acks.publisher().unwrap();
        let probe = probe(
            &domain,
            &format!("--role bad --n-agents 3 --len 4 --t-ns {T}"),
        );
        let mut visible = Vec::new();
        for k in 0..10u64 {
            wait_until(&format!("packet {k}"), GENEROUS, || inbox.has_pending());
            inbox.drain(k as i64 * T + 1, None);
            if let Some(v) = inbox.newest(0) {
                // Only the good packets 0, 2 and 9 may ever be seen, intact.
                let seen = check_pattern(0, 4, &v);
                assert!(
                    [0, 2, 9].contains(&seen),
                    "bad packet {seen} became visible"
                );
                visible.push(seen);
            }
            ack.send_copy(go_ahead(k)).unwrap();
        }
        probe.wait_success();
        visible.dedup();
        assert_eq!(visible, [0, 2, 9]);
        let c = inbox.counters(0).unwrap();
        let expect = [
            (RejectReason::NonFinite, 2),
            (RejectReason::UnknownSender, 1),
            (RejectReason::WrongSender, 1),
            (RejectReason::AboveCapacity, 1),
            (RejectReason::FutureStamp, 1),
            (RejectReason::Replay, 1),
        ];
        for (reason, n) in expect {
            assert_eq!(c.rejected_for(reason), n, "{}: {c:?}", reason.as_str());
        }
        assert_eq!(c.rejected_total(), 7);
        assert_eq!((c.received, c.accepted, c.delivered), (10, 3, 3));
        // Packets 1 and 3-8 never arrived valid: the gap from 2 to 9 counts as lost.
        assert_eq!(c.lost, 1 + 6);
    }
    domain.finish();
}

#[test]
fn runs_with_different_prefixes_do_not_see_each_other() {
    let _lock = process_lock();
    let a = TestDomain::new();
    let b = TestDomain::new();
    assert_ne!(a.prefix(), b.prefix());
    {
        let clock = Clock::starting_now();
        let t0 = clock.t0_monotonic_ns().to_string();
        let node_a = a.node("receiver").unwrap();
        let node_b = b.node("receiver").unwrap();
        let mut inbox_a = Inbox::<UnicycleBody>::create(&node_a, &ideal_inbox(1, 0, 2)).unwrap();
        let mut inbox_b = Inbox::<UnicycleBody>::create(&node_b, &ideal_inbox(1, 0, 2)).unwrap();
        let args =
            |len: usize| format!("--role publish --count 0 --len {len} --period-us 500 --t0 {t0}");
        let _probe_a = probe(&a, &args(3));
        let _probe_b = probe(&b, &args(5));
        wait_until("20 packets in each run", GENEROUS, || {
            inbox_a.drain(clock.now_ns(), None);
            inbox_b.drain(clock.now_ns(), None);
            if let Some(v) = inbox_a.newest(0) {
                assert_eq!(v.view().states.len(), 3, "run A saw run B's packet");
                check_pattern(0, 3, &v);
            }
            if let Some(v) = inbox_b.newest(0) {
                assert_eq!(v.view().states.len(), 5, "run B saw run A's packet");
                check_pattern(0, 5, &v);
            }
            inbox_a.counters(0).unwrap().accepted >= 20
                && inbox_b.counters(0).unwrap().accepted >= 20
        });
        for inbox in [&inbox_a, &inbox_b] {
            let c = inbox.counters(0).unwrap();
            assert_eq!(c.rejected_total(), 0, "{c:?}");
        }
    }
    a.finish();
    b.finish();
}

#[test]
fn a_publisher_killed_with_sigkill_and_restarted_is_received_again() {
    let _lock = process_lock();
    let domain = TestDomain::new();
    {
        let clock = Clock::starting_now();
        let t0 = clock.t0_monotonic_ns().to_string();
        let node = domain.node("receiver").unwrap();
        let mut inbox = Inbox::<UnicycleBody>::create(&node, &ideal_inbox(1, 0, 2)).unwrap();
        let args = format!("--role publish --count 0 --len 6 --period-us 1000 --t0 {t0}");
        let accepted = |inbox: &Inbox<UnicycleBody>| inbox.counters(0).unwrap().accepted;
        let mut first = probe(&domain, &args);
        wait_until("packets from the first publisher", GENEROUS, || {
            inbox.drain(clock.now_ns(), None);
            accepted(&inbox) >= 10
        });
        first.kill9();
        inbox.drain(clock.now_ns(), None);
        let before = accepted(&inbox);
        let newest_before = inbox.newest(0).unwrap().sample_ns;
        // The killed publisher's node is dead; clean it as the launcher would.
        assert_eq!(domain.cleanup_dead_nodes().unwrap(), 1);

        let second = probe(&domain, &args);
        wait_until("packets from the restarted publisher", GENEROUS, || {
            inbox.drain(clock.now_ns(), None);
            accepted(&inbox) >= before + 10
        });
        let v = inbox.newest(0).unwrap();
        check_pattern(0, 6, &v);
        assert!(v.sample_ns > newest_before);
        let c = inbox.counters(0).unwrap();
        assert_eq!(c.rejected_total(), 0, "{c:?}");
        drop(second);
    }
    domain.finish();
}
