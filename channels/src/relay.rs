//! Re-publishing packets that arrived from another host: the bridge stands in for a remote
//! agent in this host's domain.
//!
//! Each agent has its own packet service ([`packet_service`]), so the bridge opens the
//! service of every remote agent that a local agent listens to and takes its publisher
//! slot. Local agents then receive through their unchanged [`crate::Inbox`]. A relayed
//! packet keeps its header as the sender wrote it (agent, epoch, sequence number, stamps),
//! so the receivers' sequence and replay checks see the remote publisher, not the bridge.
//!
//! Before a packet is relayed, [`RelayCheck`] applies the checks an inbox applies
//! ([`crate::packet::check_received`]: sender, header version and body layout, the body's
//! own [`Body::check`], its length, future stamp and replay). A packet that fails never
//! enters this host's shared memory.

use agents::agent::Body;
use iceoryx2::prelude::*;

use crate::error::ChannelError;
use crate::packet::{Invalid, Packet, RejectReason};
use crate::service::PacketPorts;

/// The publisher of a remote agent's packets (with body `B`) in this host's domain.
#[derive(Debug)]
pub struct RelayPublisher<B: Body> {
    agent: u32,
    ports: PacketPorts<B>,
}

impl<B: Body> RelayPublisher<B> {
    /// Opens agent `agent`'s packet service in a run of `n_agents` and creates its
    /// publisher and notifier, as [`crate::AgentPublisher::create`] would for the agent.
    pub fn create(
        node: &Node<ipc::Service>,
        agent: u32,
        n_agents: u32,
    ) -> Result<RelayPublisher<B>, ChannelError> {
        let ports = PacketPorts::open(node, agent, n_agents)?;
        Ok(RelayPublisher { agent, ports })
    }

    pub fn agent(&self) -> u32 {
        self.agent
    }

    /// Copies `packet` into a loaned sample, sends it and notifies blocked receivers.
    /// Returns the number of subscribers reached. The caller has validated it.
    pub fn relay(&mut self, packet: &Packet<B>) -> Result<usize, ChannelError> {
        let ports = &self.ports;
        let sample = ports
            .publisher
            .loan_uninit()
            .map_err(|e| ports.error("loan a sample on", e))?;
        let sample = sample.write_payload(*packet);
        let reached = sample
            .send()
            .map_err(|e| ports.error("send a packet on", e))?;
        ports.notify()?;
        Ok(reached)
    }
}

/// The checks a bridge applies to packets of one remote agent before relaying them: the
/// same as an [`crate::Inbox`] edge (what the packet says about itself, who sent it, a
/// stamp not in the future, no replay).
#[derive(Clone, Debug)]
pub struct RelayCheck {
    agent: u32,
    n_agents: u32,
    future_tolerance_ns: i64,
    last: Option<(u64, u64)>,
    rejected: [u64; RejectReason::COUNT],
    accepted: u64,
}

impl RelayCheck {
    /// Checks for packets that claim to come from `agent`, in a run of `n_agents`.
    pub fn new(agent: u32, n_agents: u32, future_tolerance_ns: i64) -> RelayCheck {
        RelayCheck {
            agent,
            n_agents,
            future_tolerance_ns,
            last: None,
            rejected: [0; RejectReason::COUNT],
            accepted: 0,
        }
    }

    /// Accepts `p` (and remembers its sequence number) or says why not. `now_ns` is this
    /// host's time since the run's t0.
    pub fn check<B: Body>(&mut self, p: &Packet<B>, now_ns: i64) -> Result<(), Invalid> {
        match self.validate(p, now_ns) {
            Ok(()) => {
                self.last = Some((p.header.epoch, p.header.seq));
                self.accepted += 1;
                Ok(())
            }
            Err(why) => {
                self.rejected[why.reason() as usize] += 1;
                Err(why)
            }
        }
    }

    fn validate<B: Body>(&self, p: &Packet<B>, now_ns: i64) -> Result<(), Invalid> {
        crate::packet::check_received(
            p,
            self.agent,
            self.n_agents,
            now_ns,
            self.future_tolerance_ns,
            self.last,
        )
        .map(|_| ())
    }

    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    /// Rejections per [`RejectReason`] (index `reason as usize`).
    pub fn rejected(&self) -> [u64; RejectReason::COUNT] {
        self.rejected
    }

    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::packet::UnicycleBody;

    fn packet(agent: u32, seq: u64, sample_ns: i64) -> Packet<UnicycleBody> {
        let mut p = Packet::<UnicycleBody>::zeroed();
        p.body.len = 1;
        p.header.agent = agent;
        p.header.body_bytes = p.body.valid_bytes() as u32;
        p.header.seq = seq;
        p.header.epoch = 5;
        p.header.sample_ns = sample_ns;
        p.header.send_ns = sample_ns;
        p
    }

    #[test]
    fn the_relay_check_refuses_what_an_inbox_refuses() {
        let mut c = RelayCheck::new(1, 3, 2_000_000);
        assert!(c.check(&packet(1, 0, 0), 0).is_ok());
        let reason = |r: Result<(), Invalid>| r.unwrap_err().reason();
        assert_eq!(
            reason(c.check(&packet(1, 0, 0), 0)),
            RejectReason::Replay,
            "the same sequence number twice"
        );
        assert_eq!(
            reason(c.check(&packet(2, 1, 0), 0)),
            RejectReason::WrongSender
        );
        assert_eq!(
            reason(c.check(&packet(7, 1, 0), 0)),
            RejectReason::UnknownSender
        );
        assert_eq!(
            reason(c.check(&packet(1, 1, 10_000_000), 0)),
            RejectReason::FutureStamp
        );
        let mut nan = packet(1, 1, 0);
        nan.body.states[0][1] = f64::NAN;
        assert_eq!(reason(c.check(&nan, 0)), RejectReason::NonFinite);
        assert!(c.check(&packet(1, 1, 0), 0).is_ok());
        assert_eq!(c.accepted(), 2);
        assert_eq!(c.rejected_total(), 5);
    }
}
