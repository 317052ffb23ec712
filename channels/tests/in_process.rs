//! The transport within one process (real shared memory, one process).

mod common;

use std::os::unix::fs::PermissionsExt;

use agents::agent::Body;
use agents::network::{DelayDistribution, LinkModel};
use agents::packet::UnicycleBody;
use agents::run_records::PacketFate;
use channels::inbox::LatePacket;
use channels::{AgentPublisher, Clock, Inbox, RejectReason};
use common::*;
use iceoryx2::prelude::*;

const T: i64 = 10_000_000;

/// In a fresh domain, agent 1's inbox over `link` (bound 3 T) and agent 0's publisher on
/// agent 1's node, for `test`; then the domain must leave nothing behind.
fn one_link<B: Body>(
    link: LinkModel,
    test: impl FnOnce(&TestDomain, &Node<ipc::Service>, Inbox<B>, AgentPublisher<B>),
) {
    let domain = TestDomain::new();
    {
        let node = domain.node("agent1").unwrap();
        let inbox = Inbox::<B>::create(&node, &one_edge_inbox(link, 3, 42)).unwrap();
        let publisher = AgentPublisher::<B>::create(&node, 0, 2, Clock::starting_now()).unwrap();
        test(&domain, &node, inbox, publisher);
    }
    domain.finish();
}

/// Publishes agent 0's packet `k`, `len` entries of the test pattern stamped k T: how many
/// receivers it reached.
fn publish_pattern(publisher: &mut AgentPublisher<UnicycleBody>, k: u64, len: usize) -> usize {
    let fill = |s: &mut UnicycleBody| fill_pattern(0, k, len, s);
    publisher.publish(&stamp(k, k as i64 * T), fill).unwrap()
}

#[test]
fn packets_written_in_place_arrive_intact_and_visible_at_once_on_an_ideal_link() {
    one_link::<UnicycleBody>(LinkModel::IDEAL, |domain, _, mut inbox, mut publisher| {
        let mut records = Vec::with_capacity(64);
        for k in 0..20u64 {
            let t = k as i64 * T;
            let reached = publish_pattern(&mut publisher, k, 7);
            assert_eq!(reached, 1);
            assert_eq!(inbox.drain(t, Some(&mut records)), 1);
            let v = inbox.newest(0).expect("visible at once");
            assert_eq!(check_pattern(0, 7, &v), k);
        }
        let c = inbox.counters(0).unwrap();
        assert_eq!((c.received, c.accepted, c.delivered), (20, 20, 20));
        assert_eq!(c.lost + c.rejected_total() + c.dropped, 0);
        assert_eq!(records.len(), 20);
        assert!(records.iter().all(|r| r.fate == PacketFate::Delivered));

        // Owner-only files, shared memory and root directory alike.
        for path in domain.shm_files() {
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            assert_eq!(mode & 0o077, 0, "{} has mode {mode:o}", path.display());
        }
        let mode = std::fs::metadata(domain.root_dir())
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o077, 0, "root dir has mode {mode:o}");
    });
}

#[test]
fn packets_in_samples_loaned_ahead_arrive_intact_and_the_segment_never_runs_out() {
    one_link::<UnicycleBody>(LinkModel::IDEAL, |_, _, mut inbox, mut publisher| {
        // As an agent does: one loan ahead before the loop, one after every publish (a
        // second call while one is held keeps that one). Far more packets than the data
        // segment has chunks: every loaned-ahead sample is sent and returned.
        publisher.loan_ahead().unwrap();
        for k in 0..200u64 {
            let t = k as i64 * T;
            let reached = publish_pattern(&mut publisher, k, 5);
            assert_eq!(reached, 1);
            publisher.loan_ahead().unwrap();
            publisher.loan_ahead().unwrap();
            assert_eq!(inbox.drain(t, None), 1);
            assert_eq!(check_pattern(0, 5, &inbox.newest(0).unwrap()), k);
        }
    });
}

#[test]
fn a_fixed_delay_makes_packets_visible_only_at_their_release_time() {
    let link = LinkModel {
        delay: DelayDistribution::Fixed { ms: 20.0 },
        loss: 0.0,
    };
    one_link::<UnicycleBody>(link, |_, _, mut inbox, mut publisher| {
        for k in 0..10u64 {
            let t = k as i64 * T;
            publish_pattern(&mut publisher, k, 2);
            inbox.drain(t, None);
            let newest = inbox.newest(0).map(|v| v.sample_index);
            // 20 ms = 2 T: packet k is visible from sample k + 2 on.
            assert_eq!(newest, k.checked_sub(2), "at sample {k}");
        }
    });
}

/// A drain takes a sender's packets up to the first whose successor (stamped T later)
/// cannot be visible at the sample, leaves the rest for the next drain, and the agent
/// sees what it would have seen had it taken them all.
#[test]
fn a_drain_stops_at_the_packet_whose_successor_cannot_be_visible_yet() {
    one_link::<UnicycleBody>(LinkModel::IDEAL, |_, _, mut inbox, mut publisher| {
        for k in 0..4u64 {
            publish_pattern(&mut publisher, k, 2);
        }
        inbox.drain(T, None);
        assert_eq!(inbox.newest(0).map(|v| v.sample_index), Some(1));
        assert_eq!(
            inbox.counters(0).unwrap().received,
            2,
            "packets 2 and 3 wait"
        );
        inbox.drain(3 * T, None);
        assert_eq!(inbox.newest(0).map(|v| v.sample_index), Some(3));
        let c = inbox.counters(0).unwrap();
        assert_eq!((c.received, c.delivered, c.late, c.lost), (4, 2, 0, 0));
    });
}

/// The visibility rule on processes: a packet due by a sample the receiver already took
/// (it came after its logical instant, a host stall) is used at the next one and
/// reported, first ones kept; one that comes in time is not.
#[test]
fn a_packet_that_comes_after_a_sample_it_was_due_at_is_used_late_and_reported() {
    one_link::<UnicycleBody>(LinkModel::IDEAL, |_, _, mut inbox, mut publisher| {
        // Packet 0 in time for sample 0 (due at 0, the allowance is 0 here).
        publish_pattern(&mut publisher, 0, 2);
        inbox.drain(0, None);
        assert_eq!(inbox.newest(0).map(|v| v.sample_index), Some(0));
        // Sample 1 drains before packet 1 (due at T) comes: it keeps packet 0.
        inbox.drain(T, None);
        assert_eq!(inbox.newest(0).map(|v| v.sample_index), Some(0));
        publish_pattern(&mut publisher, 1, 2);
        inbox.drain(2 * T, None);
        assert_eq!(inbox.newest(0).map(|v| v.sample_index), Some(1));
        assert_eq!(inbox.counters(0).unwrap().late, 1);
        let late: Vec<_> = inbox.late_packets().copied().collect();
        assert_eq!(
            late,
            [LatePacket {
                from: 0,
                sample_index: 1,
                visible_ns: T,
                used_at_ns: 2 * T,
            }]
        );
    });
}

#[test]
fn another_models_body_crosses_checked_by_its_model_and_cannot_share_a_seed_001_service() {
    one_link::<PairBody>(LinkModel::IDEAL, |_, node, mut inbox, mut publisher| {
        for (k, x) in [(0, 1.5), (1, f64::NAN), (2, -2.0)] {
            let t = k as i64 * T;
            publisher
                .publish(&stamp(k, t), |b| {
                    b.values = [x, k as f64];
                    Ok(())
                })
                .unwrap();
            inbox.drain(t, None);
        }
        let s = inbox.newest(0).unwrap();
        assert_eq!((s.from, s.sample_index, s.sample_ns), (0, 2, 2 * T));
        assert_eq!(s.body.values, [-2.0, 2.0]);
        let c = inbox.counters(0).unwrap();
        assert_eq!(
            (c.accepted, c.rejected_for(RejectReason::NonFinite)),
            (2, 1)
        );
        // A seed-001 process opening the same agent's service is refused by iceoryx2.
        let e = channels::packet_service::<UnicycleBody>(&node, 0, 2).unwrap_err();
        assert!(e.to_string().contains("IncompatibleTypes"), "{e}");
    });
}

#[test]
fn the_sender_of_a_horizon_above_capacity_gets_a_clear_error() {
    let domain = TestDomain::new();
    {
        let node = domain.node("agent0").unwrap();
        let mut publisher =
            AgentPublisher::<UnicycleBody>::create(&node, 0, 2, Clock::starting_now()).unwrap();
        let e = publisher
            .publish(&stamp(0, 0), |b| {
                let fill = |s: agents::packet::PacketSlots<'_>| {
                    let mut m = fill_slots(0, 0, 1, s);
                    m.len = agents::packet::HORIZON_CAPACITY + 1;
                    m
                };
                b.fill(agents::packet::Mode::Active, fill).map(drop)
            })
            .unwrap_err()
            .to_string();
        assert!(e.contains("len = 257") && e.contains("capacity 256"), "{e}");
    }
    domain.finish();
}

#[test]
fn future_stamps_are_rejected_and_counted() {
    one_link::<UnicycleBody>(LinkModel::IDEAL, |_, _, mut inbox, mut publisher| {
        publisher
            .publish(&stamp(0, 5 * T), |s| fill_pattern(0, 0, 1, s))
            .unwrap();
        inbox.drain(0, None);
        assert!(inbox.newest(0).is_none());
        let c = inbox.counters(0).unwrap();
        assert_eq!(c.rejected_for(RejectReason::FutureStamp), 1);
        let why = inbox.last_rejection(0).unwrap().to_string();
        assert!(why.contains("sample_ns") && why.contains("future"), "{why}");
    });
}

#[test]
fn a_run_is_listed_counts_its_live_nodes_and_is_removed_completely() {
    let domain = TestDomain::new();
    {
        let node = domain.node("agent0").unwrap();
        let _publisher =
            AgentPublisher::<UnicycleBody>::create(&node, 0, 2, Clock::starting_now()).unwrap();
        assert!(
            channels::domain::run_ids()
                .unwrap()
                .contains(&domain.run_id().to_string())
        );
        assert_eq!(domain.live_nodes().unwrap(), 1);
        assert_eq!(domain.cleanup_dead_nodes().unwrap(), 0);
        assert!(!domain.shm_files().is_empty());
    }
    assert_eq!(domain.live_nodes().unwrap(), 0);
    domain.finish();
}
