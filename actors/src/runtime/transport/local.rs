//! In-process transport over crossbeam channels: the semantics of the
//! iceoryx2 transport (bounded queues that block the sender when full, the
//! last weights kept for late subscribers, one waiter per actor) without
//! shared memory. Each message is copied once, into its queue.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};

use super::{ActorId, Endpoint, Publisher, Subscriber, Topic, Transport, TransportError, Waiter};

#[derive(Default)]
struct TopicState {
    /// Each subscriber's queue; the receiver clone lets a newest-wins
    /// publisher drop the oldest message of a full queue.
    subscribers: Vec<(Sender<Arc<Vec<u8>>>, Receiver<Arc<Vec<u8>>>)>,
    last: Option<Arc<Vec<u8>>>,
}

struct Hub {
    env_actors: u32,
    topics: Mutex<HashMap<Topic, TopicState>>,
    waiters: Mutex<HashMap<ActorId, (Sender<()>, Receiver<()>)>>,
}

impl Hub {
    fn bell(&self, actor: ActorId) -> (Sender<()>, Receiver<()>) {
        self.waiters.lock().expect("hub lock").entry(actor).or_insert_with(|| bounded(1)).clone()
    }
}

/// The crossbeam transport of one run (see the module docs).
#[derive(Clone)]
pub struct LocalTransport {
    hub: Arc<Hub>,
}

impl LocalTransport {
    /// A transport for a run with `env_actors` env actors.
    pub fn new(env_actors: u32) -> Self {
        Self { hub: Arc::new(Hub { env_actors, topics: Mutex::default(), waiters: Mutex::default() }) }
    }
}

impl Transport for LocalTransport {
    fn endpoint(&self, actor: ActorId) -> Result<Box<dyn Endpoint>, TransportError> {
        Ok(Box::new(LocalEndpoint { hub: Arc::clone(&self.hub), actor }))
    }
}

struct LocalEndpoint {
    hub: Arc<Hub>,
    actor: ActorId,
}

impl Endpoint for LocalEndpoint {
    fn publisher(&self, topic: Topic, _max_len: usize) -> Result<Box<dyn Publisher>, TransportError> {
        let bells = topic.receivers(self.hub.env_actors).into_iter().map(|a| self.hub.bell(a).0).collect();
        Ok(Box::new(LocalPublisher { hub: Arc::clone(&self.hub), topic, bells, copied: 0 }))
    }

    fn subscriber(&self, topic: Topic, queue: usize) -> Result<Box<dyn Subscriber>, TransportError> {
        let (tx, rx) = bounded(queue.max(1));
        let mut topics = self.hub.topics.lock().expect("hub lock");
        let state = topics.entry(topic).or_default();
        if let Some(last) = &state.last {
            let _ = tx.try_send(Arc::clone(last));
        }
        state.subscribers.push((tx, rx.clone()));
        Ok(Box::new(LocalSubscriber { rx }))
    }

    fn waiter(&self) -> Result<Box<dyn Waiter>, TransportError> {
        Ok(Box::new(LocalWaiter { rx: self.hub.bell(self.actor).1 }))
    }
}

struct LocalPublisher {
    hub: Arc<Hub>,
    topic: Topic,
    bells: Vec<Sender<()>>,
    copied: u64,
}

impl Publisher for LocalPublisher {
    fn send_with(&mut self, len: usize, fill: &mut dyn FnMut(&mut [u8])) -> Result<(), TransportError> {
        let mut buf = vec![0u8; len];
        fill(&mut buf);
        let msg = Arc::new(buf);
        let subscribers: Vec<(Sender<Arc<Vec<u8>>>, Receiver<Arc<Vec<u8>>>)> = {
            let mut topics = self.hub.topics.lock().expect("hub lock");
            let state = topics.entry(self.topic).or_default();
            if self.topic.keeps_last() {
                state.last = Some(Arc::clone(&msg));
            }
            state.subscribers.clone()
        };
        let mut gone = Vec::new();
        for (s, r) in subscribers {
            let sent = if self.topic.keeps_last() {
                // Newest wins: never block the learner on a slow reader.
                let mut m = Arc::clone(&msg);
                loop {
                    match s.try_send(m) {
                        Ok(()) => break Ok(()),
                        Err(TrySendError::Disconnected(_)) => break Err(()),
                        Err(TrySendError::Full(back)) => {
                            let _ = r.try_recv();
                            m = back;
                        }
                    }
                }
            } else {
                s.send(Arc::clone(&msg)).map_err(|_| ())
            };
            if sent.is_err() {
                gone.push(s);
            }
        }
        if !gone.is_empty() {
            // Forget queues whose subscriber is gone (a finished actor).
            let mut topics = self.hub.topics.lock().expect("hub lock");
            if let Some(state) = topics.get_mut(&self.topic) {
                state.subscribers.retain(|(s, _)| !gone.iter().any(|g| g.same_channel(s)));
            }
        }
        for b in &self.bells {
            let _ = b.try_send(());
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

struct LocalSubscriber {
    rx: Receiver<Arc<Vec<u8>>>,
}

impl Subscriber for LocalSubscriber {
    fn recv_with(&mut self, read: &mut dyn FnMut(&[u8])) -> Result<bool, TransportError> {
        match self.rx.try_recv() {
            Ok(m) => {
                read(&m);
                Ok(true)
            }
            Err(_) => Ok(false),
        }
    }
}

/// A waiter on a crossbeam bell: every ring sends `()`; a wake-up drains
/// the rings that piled up, so one wait answers all of them (also the
/// Zenoh endpoint's waiter, whose subscribers ring such a bell).
pub(super) struct LocalWaiter {
    pub(super) rx: Receiver<()>,
}

impl Waiter for LocalWaiter {
    fn wait(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        let rung = self.rx.recv_timeout(timeout).is_ok();
        while self.rx.try_recv().is_ok() {}
        Ok(rung)
    }
}
