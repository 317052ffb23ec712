//! Packets between Phalanx agents, for any model.
//!
//! A model's packet body is an [`agents::agent::Body`]: a fixed-size `#[repr(C)]` plain
//! type that this crate moves without knowing it. Every type here is generic over the body
//! (monomorphised, no `dyn` on the hot path); the body checks itself, this crate checks the
//! header around it.
//!
//! * [`packet`]: the zero-copy `#[repr(C)]` [`Packet<B>`], its model-independent
//!   [`PacketHeader`] and the receivers' validation.
//! * [`domain`]: a run's iceoryx2 prefix and root directory, node creation, dead-node
//!   cleanup and removal of everything a run left behind.
//! * [`service`]: [`packet_service`], the one function holding every QoS setting.
//! * [`publisher`]: [`AgentPublisher`], which lets the model write its body in place in
//!   shared memory.
//! * [`inbox`]: [`Inbox`], the receiving side with validation and the per-edge software
//!   delay and loss model of [`agents::network`]; it hands out [`agents::agent::Stamped`]
//!   bodies.
//! * [`wake`]: [`Wakeups`], listeners for receivers that block on a WaitSet.
//! * [`clock`]: the run's CLOCK_MONOTONIC time base.
//! * [`shared_clock`]: a t0 that several hosts share (CLOCK_REALTIME to CLOCK_MONOTONIC).
//! * [`wire`] and [`relay`]: a packet between hosts, and its re-publishing on the far host.
//! * [`run_key`]: the key the hosts of one run share, checked.
//! * `zenoh_bridge` (feature `zenoh`): the per-host bridge over Zenoh.

pub mod clock;
pub mod domain;
pub mod error;
pub mod inbox;
pub mod packet;
pub mod publisher;
pub mod relay;
pub mod run_key;
pub mod service;
pub mod shared_clock;
pub mod wake;
pub mod wire;
#[cfg(feature = "zenoh")]
pub mod zenoh_bridge;

pub use clock::{Clock, monotonic_ns};
pub use domain::{Domain, DomainGuard, remove_run_files};
pub use error::ChannelError;
pub use inbox::{EdgeConfig, EdgeCounters, Inbox, InboxConfig};
pub use packet::{Invalid, Packet, PacketHeader, RejectReason, Stamp};
pub use publisher::AgentPublisher;
pub use relay::{RelayCheck, RelayPublisher};
pub use service::{PacketService, packet_service, packet_service_name};
pub use wake::Wakeups;
