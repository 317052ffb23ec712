//! Every iceoryx2 service of a run, created or opened through [`open_service`], the one
//! place that holds QoS settings, so that creator and opener can never disagree (an opener
//! asking for more than the creator configured gets `DoesNotSupportRequested...`, and
//! overflow behaviour must match exactly).
//!
//! Topology: one service per agent, `phalanx/agent/<id>`, with one publisher (plus a spare
//! slot for a restarted publisher whose dead predecessor is not cleaned yet) and one
//! subscriber per other agent (plus spares for the launcher, a bridge or telemetry). An
//! event service of the same name wakes receivers that block instead of polling.

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event, publish_subscribe};

use agents::agent::Body;

use crate::error::ChannelError;
use crate::packet::Packet;

/// Publishers per packet service: the agent, plus one spare for a restart.
pub const PACKET_PUBLISHERS: usize = 2;
/// Subscribers per packet service beyond one per agent: launcher, bridge, telemetry.
pub const SPARE_SUBSCRIBERS: usize = 4;
/// Queue per publisher-subscriber connection. Receivers drain every sample and keep
/// delayed packets in their own delay lines, so a few slots absorb offset jitter.
pub const PACKET_BUFFER: usize = 4;
/// Late joiners get the newest packet at once.
pub const PACKET_HISTORY: usize = 1;
/// Samples a subscriber may hold at once; receivers copy out and never hold any.
pub const PACKET_BORROWED: usize = 2;
/// Samples a publisher may loan at once: one packet is built at a time.
pub const PACKET_LOANED: usize = 1;
/// Event id a publisher notifies after each packet.
pub const EVENT_PACKET: usize = 1;
/// Event id iceoryx2 emits once the cleanup of a dead publisher removed its notifier.
pub const EVENT_PUBLISHER_DEAD: usize = 2;

const OPEN_ATTEMPTS: u32 = 50;
const OPEN_RETRY_PAUSE: Duration = Duration::from_millis(10);

pub type PubSubFactory<T> = publish_subscribe::PortFactory<ipc::Service, T, ()>;
pub type EventFactory = event::PortFactory<ipc::Service>;
pub type PacketPublisher<B> = Publisher<ipc::Service, Packet<B>, ()>;
pub type PacketSubscriber<B> = Subscriber<ipc::Service, Packet<B>, ()>;

/// Name of agent `agent`'s packet service (pub/sub and event).
pub fn packet_service_name(agent: u32) -> String {
    format!("phalanx/agent/{agent}")
}

/// The services of a run and their QoS; the only input of [`open_service`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ServiceKind {
    /// The packets of one agent in a run of `n_agents`.
    Packet { agent: u32, n_agents: u32 },
    /// Small control messages (launcher, tests, benchmarks).
    Control,
}

#[derive(Clone, Copy, Debug)]
struct Qos {
    publishers: usize,
    subscribers: usize,
    buffer: usize,
    history: usize,
    borrowed: usize,
    nodes: usize,
}

impl ServiceKind {
    fn qos(self) -> Qos {
        match self {
            ServiceKind::Packet { n_agents, .. } => {
                let subscribers = n_agents as usize + SPARE_SUBSCRIBERS;
                Qos {
                    publishers: PACKET_PUBLISHERS,
                    subscribers,
                    buffer: PACKET_BUFFER,
                    history: PACKET_HISTORY,
                    borrowed: PACKET_BORROWED,
                    nodes: subscribers + PACKET_PUBLISHERS,
                }
            }
            ServiceKind::Control => Qos {
                publishers: 4,
                subscribers: 4,
                buffer: 64,
                history: 1,
                borrowed: 2,
                nodes: 8,
            },
        }
    }
}

/// A small fixed message on a control service.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("phalanx.Control.v1")]
pub struct Control {
    pub kind: u32,
    pub agent: u32,
    pub value: u64,
}

/// A pub/sub service and the event service of the same name.
#[derive(Debug)]
pub struct Services<T: Debug + ZeroCopySend + 'static> {
    pub name: String,
    pub kind: ServiceKind,
    pub pubsub: PubSubFactory<T>,
    pub event: EventFactory,
}

/// Agent `agent`'s packet service, for packets with body `B`.
pub type PacketService<B> = Services<Packet<B>>;

/// Creates or opens agent `agent`'s packet service in a run of `n_agents`, after removing
/// what dead nodes of the run left behind. The service's type is `Packet<B>`: a process
/// built for another body gets `IncompatibleTypes` instead of a connection.
pub fn packet_service<B: Body>(
    node: &Node<ipc::Service>,
    agent: u32,
    n_agents: u32,
) -> Result<PacketService<B>, ChannelError> {
    if agent >= n_agents {
        return Err(ChannelError::AgentOutOfRange { agent, n_agents });
    }
    open_service(
        node,
        &packet_service_name(agent),
        ServiceKind::Packet { agent, n_agents },
    )
}

/// The sending end of an agent's packet service: its publisher, the notifier that wakes
/// blocked receivers, and the service (whose name the errors give).
#[derive(Debug)]
pub(crate) struct PacketPorts<B: Body> {
    pub(crate) publisher: PacketPublisher<B>,
    pub(crate) notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    pub(crate) service: PacketService<B>,
}

impl<B: Body> PacketPorts<B> {
    /// Opens agent `agent`'s packet service in a run of `n_agents` and creates its
    /// publisher and notifier, connected to the subscribers already there.
    pub(crate) fn open(
        node: &Node<ipc::Service>,
        agent: u32,
        n_agents: u32,
    ) -> Result<PacketPorts<B>, ChannelError> {
        use iceoryx2::port::update_connections::UpdateConnections as _;
        let service = packet_service(node, agent, n_agents)?;
        let publisher = service.publisher()?;
        let notifier = service.notifier()?;
        let _ = publisher.update_connections();
        Ok(PacketPorts {
            publisher,
            notifier,
            service,
        })
    }

    /// The error of iceoryx2 `e` while it did `op` on this service.
    pub(crate) fn error(&self, op: &'static str, e: impl Debug) -> ChannelError {
        ChannelError::iceoryx(op, &self.service.name, e)
    }

    /// Wakes the receivers blocked on this service.
    pub(crate) fn notify(&self) -> Result<(), ChannelError> {
        self.notifier
            .notify()
            .map(drop)
            .map_err(|e| self.error("notify on", e))
    }
}

/// Creates or opens the control service `name`.
pub fn control_service(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<Services<Control>, ChannelError> {
    open_service(node, name, ServiceKind::Control)
}

fn retryable_pubsub(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use PublishSubscribeOpenError as O;
    matches!(
        e,
        PublishSubscribeOpenOrCreateError::SystemInFlux
            | PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                O::ServiceInCorruptedState | O::IsMarkedForDestruction | O::DoesNotExist
            )
            | PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
                PublishSubscribeCreateError::AlreadyExists
                    | PublishSubscribeCreateError::IsBeingCreatedByAnotherInstance
            )
    )
}

fn retryable_event(e: &EventOpenOrCreateError) -> bool {
    matches!(
        e,
        EventOpenOrCreateError::SystemInFlux
            | EventOpenOrCreateError::EventOpenError(
                EventOpenError::ServiceInCorruptedState
                    | EventOpenError::IsMarkedForDestruction
                    | EventOpenError::DoesNotExist
            )
            | EventOpenOrCreateError::EventCreateError(
                EventCreateError::AlreadyExists | EventCreateError::IsBeingCreatedByAnotherInstance
            )
    )
}

/// The hint of an open that a signal interrupted: the wait inside iceoryx2 ended with
/// EINTR. Nothing is wrong with the run's files.
const INTERRUPTED_HINT: &str =
    " (a signal interrupted it: the process was being stopped, or its launcher died)";

/// The hint of an open that found a service made with other settings or types.
const OTHER_BUILD_HINT: &str = " (the service was made with other types or settings: processes of \
     different builds share a run id; use a fresh run id, or `phalanx clean`)";

/// What a failed open or creation of a packet service means, said after its error.
fn pubsub_hint(e: &PublishSubscribeOpenOrCreateError) -> &'static str {
    use PublishSubscribeCreateError as C;
    use PublishSubscribeOpenError as O;
    use PublishSubscribeOpenOrCreateError as E;
    match e {
        E::PublishSubscribeOpenError(O::Interrupt)
        | E::PublishSubscribeCreateError(C::Interrupt) => INTERRUPTED_HINT,
        E::PublishSubscribeOpenError(
            O::IncompatibleTypes
            | O::IncompatibleMessagingPattern
            | O::IncompatibleAttributes
            | O::DoesNotSupportRequestedMinBufferSize
            | O::DoesNotSupportRequestedMinHistorySize
            | O::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | O::DoesNotSupportRequestedAmountOfPublishers
            | O::DoesNotSupportRequestedAmountOfSubscribers
            | O::DoesNotSupportRequestedAmountOfNodes
            | O::IncompatibleOverflowBehavior
            | O::VersionMismatch,
        ) => OTHER_BUILD_HINT,
        _ => "",
    }
}

/// What a failed open or creation of an event service means, said after its error.
fn event_hint(e: &EventOpenOrCreateError) -> &'static str {
    use EventOpenOrCreateError as E;
    match e {
        E::EventOpenError(EventOpenError::Interrupt)
        | E::EventCreateError(EventCreateError::Interrupt) => INTERRUPTED_HINT,
        E::EventOpenError(
            EventOpenError::IncompatibleMessagingPattern
            | EventOpenError::IncompatibleAttributes
            | EventOpenError::IncompatibleDeadline
            | EventOpenError::IncompatibleNotifierCreatedEvent
            | EventOpenError::IncompatibleNotifierDroppedEvent
            | EventOpenError::IncompatibleNotifierDeadEvent
            | EventOpenError::DoesNotSupportRequestedAmountOfNotifiers
            | EventOpenError::DoesNotSupportRequestedAmountOfListeners
            | EventOpenError::DoesNotSupportRequestedMaxEventId
            | EventOpenError::DoesNotSupportRequestedAmountOfNodes
            | EventOpenError::VersionMismatch,
        ) => OTHER_BUILD_HINT,
        _ => "",
    }
}

/// Creates or opens the pub/sub and event services `name` with the QoS of `kind`. Dead
/// nodes are cleaned first; races with a concurrent creator or a cleanup are retried a
/// bounded number of times (iceoryx2 issue #1578).
pub fn open_service<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    kind: ServiceKind,
) -> Result<Services<T>, ChannelError> {
    node.try_cleanup_dead_nodes();
    let q = kind.qos();
    let service_name = ServiceName::new(name)
        .map_err(|e| ChannelError::iceoryx("use the service name", name, e))?;
    let mut attempt = 0;
    let pubsub = loop {
        let result = node
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            .max_publishers(q.publishers)
            .max_subscribers(q.subscribers)
            .max_nodes(q.nodes)
            .subscriber_max_buffer_size(q.buffer)
            .subscriber_max_borrowed_samples(q.borrowed)
            .history_size(q.history)
            .enable_safe_overflow(true)
            .open_or_create();
        match result {
            Ok(s) => break s,
            Err(e) if retryable_pubsub(&e) && attempt + 1 < OPEN_ATTEMPTS => {
                attempt += 1;
                std::thread::sleep(OPEN_RETRY_PAUSE);
            }
            Err(e) => {
                let hint = pubsub_hint(&e);
                return Err(
                    ChannelError::iceoryx("open the packet service", name, e).with_hint(hint)
                );
            }
        }
    };
    let mut attempt = 0;
    let event = loop {
        let result = node
            .service_builder(&service_name)
            .event()
            .max_notifiers(q.publishers)
            .max_listeners(q.subscribers)
            .max_nodes(q.nodes)
            .notifier_dead_event(EventId::new(EVENT_PUBLISHER_DEAD))
            .open_or_create();
        match result {
            Ok(s) => break s,
            Err(e) if retryable_event(&e) && attempt + 1 < OPEN_ATTEMPTS => {
                attempt += 1;
                std::thread::sleep(OPEN_RETRY_PAUSE);
            }
            Err(e) => {
                let hint = event_hint(&e);
                return Err(
                    ChannelError::iceoryx("open the event service", name, e).with_hint(hint)
                );
            }
        }
    };
    Ok(Services {
        name: name.to_string(),
        kind,
        pubsub,
        event,
    })
}

impl<T: Debug + ZeroCopySend + 'static> Services<T> {
    /// Subscribers currently connected (live, or dead and not cleaned yet).
    pub fn subscribers(&self) -> usize {
        use iceoryx2::prelude::PortFactory as _;
        self.pubsub.dynamic_config().number_of_subscribers()
    }

    /// Publishers currently connected.
    pub fn publishers(&self) -> usize {
        use iceoryx2::prelude::PortFactory as _;
        self.pubsub.dynamic_config().number_of_publishers()
    }

    /// Listeners currently attached to the event service.
    pub fn listeners(&self) -> usize {
        use iceoryx2::prelude::PortFactory as _;
        self.event.dynamic_config().number_of_listeners()
    }

    /// A publisher for this service; on `ExceedsMaxSupportedPublishers` (a dead, unreaped
    /// or uncleaned predecessor) it cleans the service's dead nodes and retries once.
    pub fn publisher(&self) -> Result<Publisher<ipc::Service, T, ()>, ChannelError> {
        use iceoryx2::port::publisher::PublisherCreateError;
        use iceoryx2::prelude::PortFactory as _;
        let build = || {
            self.pubsub
                .publisher_builder()
                .max_loaned_samples(PACKET_LOANED)
                .backpressure_strategy(BackpressureStrategy::DiscardData)
                .create()
        };
        match build() {
            Ok(p) => Ok(p),
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {
                self.pubsub
                    .blocking_cleanup_dead_nodes(Duration::from_millis(100));
                build().map_err(|e| {
                    ChannelError::iceoryx("create a publisher on", &self.name, e).with_hint(
                        " (another live process publishes this agent: is an old run still \
                         running, or a crashed agent not reaped with waitpid?)",
                    )
                })
            }
            Err(e) => Err(ChannelError::iceoryx(
                "create a publisher on",
                &self.name,
                e,
            )),
        }
    }

    /// A subscriber for this service.
    pub fn subscriber(&self) -> Result<Subscriber<ipc::Service, T, ()>, ChannelError> {
        self.pubsub
            .subscriber_builder()
            .create()
            .map_err(|e| ChannelError::iceoryx("create a subscriber on", &self.name, e))
    }

    /// A notifier for this service's event.
    pub fn notifier(
        &self,
    ) -> Result<iceoryx2::port::notifier::Notifier<ipc::Service>, ChannelError> {
        self.event
            .notifier_builder()
            .default_event_id(EventId::new(EVENT_PACKET))
            .create()
            .map_err(|e| ChannelError::iceoryx("create a notifier on", &self.name, e))
    }

    /// A listener for this service's event.
    pub fn listener(
        &self,
    ) -> Result<iceoryx2::port::listener::Listener<ipc::Service>, ChannelError> {
        self.event
            .listener_builder()
            .create()
            .map_err(|e| ChannelError::iceoryx("create a listener on", &self.name, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_interrupted_open_says_so_and_only_a_mismatch_blames_other_builds() {
        use PublishSubscribeOpenOrCreateError as E;
        let interrupted = [
            E::PublishSubscribeCreateError(PublishSubscribeCreateError::Interrupt),
            E::PublishSubscribeOpenError(PublishSubscribeOpenError::Interrupt),
        ];
        for e in &interrupted {
            assert_eq!(pubsub_hint(e), INTERRUPTED_HINT, "{e:?}");
        }
        let mismatch = E::PublishSubscribeOpenError(PublishSubscribeOpenError::IncompatibleTypes);
        assert_eq!(pubsub_hint(&mismatch), OTHER_BUILD_HINT);
        let other = E::PublishSubscribeCreateError(PublishSubscribeCreateError::InternalFailure);
        assert_eq!(pubsub_hint(&other), "");
        let event = EventOpenOrCreateError::EventCreateError(EventCreateError::Interrupt);
        assert_eq!(event_hint(&event), INTERRUPTED_HINT);
        let message = ChannelError::iceoryx("open the packet service", "x", interrupted[0])
            .with_hint(pubsub_hint(&interrupted[0]))
            .to_string();
        assert!(
            message.contains("interrupted") && !message.contains("builds"),
            "{message}"
        );
    }
}
