//! iceoryx2 transport: every topic is a publish–subscribe service of byte
//! slices under the run's prefix (`colonav/<run>/<topic>`), every actor's
//! waiter an event service (`colonav/<run>/wake/<actor>`). Messages are
//! written into loaned shared memory and read in place by the subscriber —
//! between threads or processes, no payload is copied.
//!
//! Queues never drop data except on the weights topic (newest wins): a full
//! queue blocks the publisher until the receiver catches up.

use std::mem::MaybeUninit;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IcePub;
use iceoryx2::port::subscriber::Subscriber as IceSub;
use iceoryx2::prelude::*;

use super::{ActorId, Endpoint, Publisher, Subscriber, Topic, Transport, TransportError, Waiter};

/// Service layout of one topic: the same for every endpoint of a run, as
/// iceoryx2 requires when services are opened.
#[derive(Debug, Clone, Copy)]
struct TopicLayout {
    buffer: usize,
    publishers: usize,
    subscribers: usize,
    safe_overflow: bool,
    history: usize,
}

fn layout(topic: Topic, env_actors: usize) -> TopicLayout {
    let n = env_actors;
    let (buffer, publishers, subscribers, safe_overflow, history) = match topic {
        // Each env actor has at most two requests in flight (double buffering).
        Topic::Frames => (2 * n + 2, n + 2, 2, false, 0),
        Topic::Replies(_) => (4, 2, 2, false, 0),
        Topic::Fragments => (2 * n + 2, n + 2, 2, false, 0),
        Topic::Weights => (2, 2, 4, true, 1),
        Topic::Stats => (256, n + 4, 2, false, 0),
        Topic::Samples => (16, n + 2, 2, false, 0),
        Topic::Control => (16, 4, n + 8, false, 0),
        Topic::Heartbeat => (8 * n + 8, n + 6, 2, false, 0),
    };
    TopicLayout { buffer, publishers, subscribers, safe_overflow, history }
}

/// The iceoryx2 transport of one run; `prefix` keeps runs on one machine apart.
#[derive(Debug, Clone)]
pub struct IceTransport {
    prefix: String,
    env_actors: usize,
}

impl IceTransport {
    /// A transport for the run named `prefix` (letters, digits, `-`, `_`) with `env_actors` env actors.
    pub fn new(prefix: &str, env_actors: usize) -> Self {
        Self { prefix: prefix.to_string(), env_actors }
    }

    fn service_name(&self, what: &str) -> Result<ServiceName, TransportError> {
        let name = format!("colonav/{}/{what}", self.prefix);
        ServiceName::new(&name).map_err(|e| TransportError::new("name service", &name, format!("{e:?}")))
    }
}

/// Removes the shared-memory resources of dead iceoryx2 nodes on this
/// machine (left by a killed run or a killed actor process); returns how many
/// nodes were cleaned up.
pub fn remove_stale_nodes() -> Result<usize, TransportError> {
    let mut dead = Vec::new();
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| TransportError::new("list nodes", "-", format!("{e:?}")))?;
    let n = dead.len();
    for view in dead {
        // Another process may be cleaning the same node; that is fine.
        let _ = view.try_remove_stale_resources();
    }
    Ok(n)
}

impl Transport for IceTransport {
    fn endpoint(&self, actor: ActorId) -> Result<Box<dyn Endpoint>, TransportError> {
        let node_name = format!("colonav-{}-{actor}", self.prefix);
        let name = NodeName::new(&node_name).map_err(|e| TransportError::new("name node", &node_name, format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&name)
            // The runtime handles Ctrl-C itself.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| TransportError::new("create node", &node_name, format!("{e:?}")))?;
        Ok(Box::new(IceEndpoint { t: self.clone(), node, actor }))
    }
}

struct IceEndpoint {
    t: IceTransport,
    node: Node<ipc::Service>,
    actor: ActorId,
}

impl IceEndpoint {
    fn pubsub(&self, topic: Topic) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], ()>, TransportError> {
        let l = layout(topic, self.t.env_actors);
        let name = self.t.service_name(&topic.name())?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<[u8]>()
            .payload_alignment(Alignment::new(64).expect("power of two"))
            .subscriber_max_buffer_size(l.buffer)
            .history_size(l.history)
            .max_publishers(l.publishers)
            .max_subscribers(l.subscribers)
            .max_nodes(self.t.env_actors + 16)
            .enable_safe_overflow(l.safe_overflow)
            .open_or_create()
            .map_err(|e| TransportError::new("open service", topic.name(), format!("{e:?}")))
    }

    fn event(&self, actor: ActorId) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, TransportError> {
        let name = self.t.service_name(&format!("wake/{actor}"))?;
        self.node
            .service_builder(&name)
            .event()
            .max_notifiers(self.t.env_actors * 8 + 32)
            .max_listeners(2)
            .max_nodes(self.t.env_actors * 2 + 16)
            .open_or_create()
            .map_err(|e| TransportError::new("open event", format!("wake/{actor}"), format!("{e:?}")))
    }
}

impl Endpoint for IceEndpoint {
    fn publisher(&self, topic: Topic, max_len: usize) -> Result<Box<dyn Publisher>, TransportError> {
        let l = layout(topic, self.t.env_actors);
        let service = self.pubsub(topic)?;
        let port = service
            .publisher_builder()
            .initial_max_slice_len(max_len.max(64))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .backpressure_strategy(if l.safe_overflow {
                BackpressureStrategy::DiscardData
            } else {
                BackpressureStrategy::RetryUntilDelivered
            })
            .create()
            .map_err(|e| TransportError::new("create publisher", topic.name(), format!("{e:?}")))?;
        let mut bells = Vec::new();
        for receiver in topic.receivers(self.t.env_actors as u32) {
            let event = self.event(receiver)?;
            let notifier = event
                .notifier_builder()
                .create()
                .map_err(|e| TransportError::new("create notifier", format!("wake/{receiver}"), format!("{e:?}")))?;
            bells.push(notifier);
        }
        Ok(Box::new(IcePublisher { port, bells, topic, copied: 0 }))
    }

    fn subscriber(&self, topic: Topic, queue: usize) -> Result<Box<dyn Subscriber>, TransportError> {
        let l = layout(topic, self.t.env_actors);
        let service = self.pubsub(topic)?;
        let port = service
            .subscriber_builder()
            .buffer_size(queue.clamp(1, l.buffer))
            .create()
            .map_err(|e| TransportError::new("create subscriber", topic.name(), format!("{e:?}")))?;
        Ok(Box::new(IceSubscriber { port, topic }))
    }

    fn waiter(&self) -> Result<Box<dyn Waiter>, TransportError> {
        let event = self.event(self.actor)?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| TransportError::new("create listener", format!("wake/{}", self.actor), format!("{e:?}")))?;
        Ok(Box::new(IceWaiter { listener, actor: self.actor }))
    }
}

struct IcePublisher {
    port: IcePub<ipc::Service, [u8], ()>,
    bells: Vec<Notifier<ipc::Service>>,
    topic: Topic,
    copied: u64,
}

impl Publisher for IcePublisher {
    fn send_with(&mut self, len: usize, fill: &mut dyn FnMut(&mut [u8])) -> Result<(), TransportError> {
        // A publisher can miss a subscriber that appeared moments before it
        // (observed with iceoryx2 0.10: the send reaches 0 receivers). On the
        // topics whose receiver always exists while the run is up, a send that
        // reached nobody is repeated for a while before it is given up.
        let must_deliver = matches!(self.topic, Topic::Frames | Topic::Replies(_) | Topic::Fragments);
        let deadline = std::time::Instant::now() + Duration::from_millis(500);
        loop {
            let delivered = self.send_once(len, fill)?;
            if delivered > 0 || !must_deliver || std::time::Instant::now() >= deadline {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        for bell in &self.bells {
            // A receiver that has not created its listener yet polls its queues on start.
            let _ = bell.notify();
        }
        Ok(())
    }

    fn send_bytes(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        self.copied += bytes.len() as u64;
        self.send_with(bytes.len(), &mut |buf| buf.copy_from_slice(bytes))
    }

    fn bytes_copied(&self) -> u64 {
        self.copied
    }
}

impl IcePublisher {
    /// One loan, fill and send; returns the number of receivers reached.
    fn send_once(&mut self, len: usize, fill: &mut dyn FnMut(&mut [u8])) -> Result<usize, TransportError> {
        let mut sample = self
            .port
            .loan_slice_uninit(len)
            .map_err(|e| TransportError::new("loan", self.topic.name(), format!("{e:?}")))?;
        let payload: &mut [MaybeUninit<u8>] = sample.payload_mut();
        // Zero the loan once (a memset, not a copy of the message) so it can be
        // handed out as initialised bytes; `fill` then writes the message in place.
        let buf: &mut [u8] = unsafe {
            std::ptr::write_bytes(payload.as_mut_ptr(), 0, payload.len());
            std::slice::from_raw_parts_mut(payload.as_mut_ptr().cast::<u8>(), payload.len())
        };
        fill(buf);
        // SAFETY: every byte was initialised above.
        let sample = unsafe { sample.assume_init() };
        sample.send().map_err(|e| TransportError::new("send", self.topic.name(), format!("{e:?}")))
    }
}

struct IceSubscriber {
    port: IceSub<ipc::Service, [u8], ()>,
    topic: Topic,
}

impl Subscriber for IceSubscriber {
    fn recv_with(&mut self, read: &mut dyn FnMut(&[u8])) -> Result<bool, TransportError> {
        match self.port.receive().map_err(|e| TransportError::new("receive", self.topic.name(), format!("{e:?}")))? {
            Some(sample) => {
                read(sample.payload());
                Ok(true)
            }
            None => Ok(false),
        }
    }
}

struct IceWaiter {
    listener: Listener<ipc::Service>,
    actor: ActorId,
}

impl Waiter for IceWaiter {
    fn wait(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => Ok(n > 0),
            // A signal for the process (`kill -USR1`, Ctrl-C: the supervisor
            // handles them) interrupted the wait: a spurious wake-up.
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(TransportError::new("wait", format!("wake/{}", self.actor), format!("{e:?}"))),
        }
    }
}
