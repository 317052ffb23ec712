//! Helpers shared by the channels integration tests.
#![allow(dead_code)]

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use agents::agent::{Body, BodyError, Stamped};
use agents::network::LinkModel;
use agents::packet::UnicycleBody;
use channels::{Domain, EdgeConfig, InboxConfig, Packet, Stamp};

mod pattern;
pub use pattern::*;

/// Agent 1's inbox (of two agents) reading agent 0 over `link`: bound M T and M + 4
/// packets in flight, with T = 10 ms, and stamps up to T ahead accepted. Agent 0 stamps
/// its packets T apart, as every agent of a run does (`EdgeConfig::period_ns`).
pub fn one_edge_inbox(link: LinkModel, m: i64, seed: u64) -> InboxConfig {
    const T: i64 = 10_000_000;
    InboxConfig {
        agent: 1,
        n_agents: 2,
        edges: vec![EdgeConfig {
            from: 0,
            link,
            publish_ns: 0,
            period_ns: Some(T),
        }],
        seed,
        bound_ns: m * T,
        in_flight: m as usize + 4,
        future_tolerance_ns: T,
    }
}

/// A unique domain that must leave nothing behind.
pub struct TestDomain(pub Domain);

impl TestDomain {
    pub fn new() -> TestDomain {
        TestDomain(Domain::unique("t").expect("domain"))
    }

    /// Removes the run's files and checks that none is left.
    pub fn finish(self) {
        self.0.remove_all().expect("remove the run's files");
        let left = self.0.leftovers();
        assert!(left.is_empty(), "files left behind: {left:?}");
    }
}

impl Drop for TestDomain {
    fn drop(&mut self) {
        let _ = self.0.remove_all();
    }
}

impl std::ops::Deref for TestDomain {
    type Target = Domain;
    fn deref(&self) -> &Domain {
        &self.0
    }
}

/// A second model's body: channels must carry it as it carries seed 001's.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairBody {
    pub values: [f64; 2],
}

// SAFETY: two f64, no padding, every bit pattern a value.
unsafe impl Body for PairBody {
    const LAYOUT: &'static str = "test.pair.v1";
    fn zeroed() -> Self {
        PairBody { values: [0.0; 2] }
    }
    fn check(&self) -> Result<(), BodyError> {
        if self.values.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(BodyError::NotFinite { field: "values" })
        }
    }
}

/// Checks a received body against the pattern; returns its sample index.
pub fn check_pattern(agent: u32, len: usize, s: &Stamped<'_, UnicycleBody>) -> u64 {
    let v = s.view();
    let k = v.sample_index;
    assert_eq!(v.agent, agent as usize);
    assert_eq!(v.states.len(), len);
    for m in 0..len {
        assert_eq!(
            v.states[m],
            expected_state(agent, k, m),
            "entry {m} of packet {k}"
        );
        assert_eq!(
            v.inputs[m],
            expected_input(agent, k, m),
            "entry {m} of packet {k}"
        );
    }
    assert_eq!(v.leader.phi, &[0.125]);
    assert_eq!(v.leader.w, &[-0.5]);
    assert_eq!(v.leader.sample_ns, k as i64);
    k
}

/// A packet taken straight from shared memory, checked for what it says about itself.
pub fn received(p: &Packet<UnicycleBody>) -> Stamped<'_, UnicycleBody> {
    p.checked().expect("a well-formed packet")
}

pub fn stamp(k: u64, t_ns: i64) -> Stamp {
    Stamp {
        sample_index: k,
        sample_ns: t_ns,
        send_ns: Some(t_ns),
    }
}

/// Waits for `cond` with a generous timeout (a loaded box must pass); panics with `what`.
pub fn wait_until(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_micros(200));
    }
}

pub const GENEROUS: Duration = Duration::from_secs(60);

/// The probe binary in `domain`, with the options of `line` (words without spaces).
pub fn probe(domain: &Domain, line: &str) -> Reaped {
    let child = Command::new(env!("CARGO_BIN_EXE_channels-probe"))
        .arg("--run-id")
        .arg(domain.run_id())
        .arg("--root")
        .arg(domain.root_dir())
        .args(line.split_whitespace())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn channels-probe");
    Reaped(Some(child))
}

/// Kills (if needed) and reaps a child, so that it never lingers as a zombie.
pub struct Reaped(pub Option<Child>);

impl Reaped {
    pub fn wait_success(mut self) {
        let mut c = self.0.take().unwrap();
        let deadline = Instant::now() + GENEROUS;
        loop {
            if let Some(status) = c.try_wait().expect("try_wait") {
                assert!(status.success(), "probe failed: {status}");
                return;
            }
            if Instant::now() > deadline {
                let _ = c.kill();
                let _ = c.wait();
                panic!("probe did not finish");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    pub fn kill9(&mut self) {
        if let Some(mut c) = self.0.take() {
            // SAFETY: sending a signal to our own child by pid.
            unsafe { libc::kill(c.id() as i32, libc::SIGKILL) };
            let _ = c.wait();
        }
    }
}

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
