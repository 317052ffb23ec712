//! Wake-ups for receivers that block instead of polling: one listener per neighbour on the
//! event service of its packet service, notified by the publisher after each packet.
//!
//! Kept apart from [`crate::Inbox`] so that a WaitSet can borrow the listeners while the
//! inbox is drained.

use agents::agent::Body;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;

use crate::error::ChannelError;
use crate::service::{PacketService, packet_service};

/// Listeners for the packets (with body `B`) of some neighbours.
#[derive(Debug)]
pub struct Wakeups<B: Body> {
    listeners: Vec<(u32, Listener<ipc::Service>, PacketService<B>)>,
}

impl<B: Body> Wakeups<B> {
    /// A listener on each of `neighbours`' packet services, in a run of `n_agents`.
    pub fn create(
        node: &Node<ipc::Service>,
        neighbours: impl IntoIterator<Item = u32>,
        n_agents: u32,
    ) -> Result<Wakeups<B>, ChannelError> {
        let mut listeners = Vec::new();
        for from in neighbours {
            let service = packet_service(node, from, n_agents)?;
            let listener = service.listener()?;
            listeners.push((from, listener, service));
        }
        Ok(Wakeups { listeners })
    }

    /// The listeners, to attach to a WaitSet with `attach_notification`.
    pub fn listeners(&self) -> impl Iterator<Item = &Listener<ipc::Service>> + '_ {
        self.listeners.iter().map(|(_, l, _)| l)
    }

    /// Takes every pending event (a level-triggered WaitSet spins otherwise). Returns how
    /// many were taken.
    pub fn consume(&self) -> usize {
        let mut n = 0;
        for (_, l, _) in &self.listeners {
            let _ = l.try_wait(|_| n += 1);
        }
        n
    }
}
