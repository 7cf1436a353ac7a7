//! The channels between actors: one trait, two implementations.
//!
//! Every message is a byte payload on a [`Topic`]. A publisher writes its
//! message straight into the transport's buffer ([`Publisher::send_with`]
//! hands the closure the loaned memory: with iceoryx2 that is the shared
//! memory the subscriber reads, so pixels are never copied between actors);
//! a subscriber reads it in place ([`Subscriber::recv_with`]). Each actor has
//! one [`Waiter`]: every message to it — on any topic — rings it, so an actor
//! blocks on a single wake-up and never busy-spins.
//!
//! - [`ice::IceTransport`]: iceoryx2 publish–subscribe services plus one event
//!   service per actor; works between threads and between processes.
//! - [`local::LocalTransport`]: crossbeam channels inside one process (tests,
//!   debugging); the same semantics, messages are copied once.
//! - [`zenoh_link::ZenohEndpoint`]: a Zenoh session between hosts (TCP); only
//!   the rollout-host gateway ([`crate::runtime::cluster`]) uses it, to carry
//!   weights, control, fragments and statistics — never frames.
//!
//! Ports are created inside the actor's thread through its [`Endpoint`] and
//! are not `Send` (iceoryx2 ports are bound to their thread).

pub mod ice;
pub mod local;
pub mod zenoh_link;

use std::fmt;
use std::time::Duration;

/// An actor, as an address for wake-ups.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ActorId {
    /// The supervisor (heartbeats).
    Supervisor,
    /// The inference actor.
    Inference,
    /// The learner actor.
    Learner,
    /// The logger actor.
    Logger,
    /// The video actor (`train.video_every`).
    Video,
    /// Env actor `k`.
    Env(u32),
    /// The gateway's thread that forwards this host's messages to other
    /// hosts (rung by weights, control, fragments and statistics).
    NetOut,
    /// The gateway's thread that publishes messages from other hosts here
    /// (never rung by a local topic).
    NetIn,
}

impl fmt::Display for ActorId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ActorId::Supervisor => f.write_str("supervisor"),
            ActorId::Inference => f.write_str("inference"),
            ActorId::Learner => f.write_str("learner"),
            ActorId::Logger => f.write_str("logger"),
            ActorId::Video => f.write_str("video"),
            ActorId::Env(k) => write!(f, "env{k}"),
            ActorId::NetOut => f.write_str("net_out"),
            ActorId::NetIn => f.write_str("net_in"),
        }
    }
}

/// A message stream. Each topic has fixed receivers, whose waiters a send rings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    /// Env actors → inference: frame batches (pixels) and observation-only act requests.
    Frames,
    /// Inference → env actor `k`: per-env target, observation, action mean, value.
    Replies(u32),
    /// Env actors → learner: complete rollout fragments.
    Fragments,
    /// Learner → inference: versioned policy weights (the newest is kept for late subscribers).
    Weights,
    /// Env actors, learner → logger: episode and update statistics (JSON).
    Stats,
    /// Env actor → logger: sampled frames with pose and target.
    Samples,
    /// Supervisor, learner → every actor: stop, drain, checkpoint now.
    Control,
    /// Every actor → supervisor: liveness.
    Heartbeat,
}

impl Topic {
    /// The service name below the run's prefix.
    pub fn name(&self) -> String {
        match self {
            Topic::Frames => "frames".into(),
            Topic::Replies(k) => format!("replies/{k}"),
            Topic::Fragments => "fragments".into(),
            Topic::Weights => "weights".into(),
            Topic::Stats => "stats".into(),
            Topic::Samples => "samples".into(),
            Topic::Control => "control".into(),
            Topic::Heartbeat => "heartbeat".into(),
        }
    }

    /// The actors a message on this topic wakes; `env_actors` is the run's count.
    /// The topics that cross hosts (weights, control, fragments, statistics)
    /// also wake [`ActorId::NetOut`], the gateway of a run split over hosts.
    pub fn receivers(&self, env_actors: u32) -> Vec<ActorId> {
        match self {
            Topic::Frames => vec![ActorId::Inference],
            Topic::Weights => vec![ActorId::Inference, ActorId::NetOut],
            Topic::Replies(k) => vec![ActorId::Env(*k)],
            Topic::Fragments => vec![ActorId::Learner, ActorId::NetOut],
            Topic::Stats => vec![ActorId::Logger, ActorId::NetOut],
            Topic::Samples => vec![ActorId::Logger],
            Topic::Heartbeat => vec![ActorId::Supervisor],
            Topic::Control => {
                let mut v = vec![ActorId::Inference, ActorId::Learner, ActorId::Logger, ActorId::Supervisor, ActorId::NetOut];
                v.extend((0..env_actors).map(ActorId::Env));
                v
            }
        }
    }

    /// Whether a subscriber that joins late still gets the last message
    /// (weights only; iceoryx2 delivers it with the publisher's next send, so
    /// the runtime starts the inference actor before the learner).
    pub fn keeps_last(&self) -> bool {
        matches!(self, Topic::Weights)
    }
}

/// A transport failure: which operation on which topic, and why.
#[derive(Debug, thiserror::Error)]
#[error("transport: {op} `{topic}`: {reason}")]
pub struct TransportError {
    /// What was attempted (`create publisher`, `send`, …).
    pub op: &'static str,
    /// The topic or waiter concerned.
    pub topic: String,
    /// The cause.
    pub reason: String,
}

impl TransportError {
    /// An error of `op` on `topic`.
    pub fn new(op: &'static str, topic: impl fmt::Display, reason: impl fmt::Display) -> Self {
        Self { op, topic: topic.to_string(), reason: reason.to_string() }
    }
}

/// Sends messages on one topic.
pub trait Publisher {
    /// Loans `len` bytes, lets `fill` write the message in place, sends it and
    /// rings the receivers' waiters. Blocks while a receiver's queue is full.
    fn send_with(&mut self, len: usize, fill: &mut dyn FnMut(&mut [u8])) -> Result<(), TransportError>;

    /// Sends a prepared message: copies it into the loan (counted in
    /// [`Publisher::bytes_copied`]).
    fn send_bytes(&mut self, bytes: &[u8]) -> Result<(), TransportError>;

    /// Payload bytes this publisher copied so far, for `colonav bench`: the
    /// prepared messages of [`Publisher::send_bytes`]. A message written in
    /// place by [`Publisher::send_with`] copies nothing on either transport
    /// (iceoryx2: the loan is the subscriber's shared memory; crossbeam: the
    /// buffer `fill` wrote is handed to the subscribers by reference count).
    fn bytes_copied(&self) -> u64;
}

/// Receives messages of one topic.
pub trait Subscriber {
    /// Hands the next queued message to `read` (in place) and returns `true`,
    /// or returns `false` at once when none is queued.
    fn recv_with(&mut self, read: &mut dyn FnMut(&[u8])) -> Result<bool, TransportError>;

    /// The next message as an owned buffer, if any.
    fn recv_bytes(&mut self) -> Result<Option<Vec<u8>>, TransportError> {
        let mut out = None;
        self.recv_with(&mut |b| out = Some(b.to_vec()))?;
        Ok(out)
    }
}

/// An actor's wake-up: rung by every message sent to it.
pub trait Waiter {
    /// Blocks until rung or `timeout` passes; consumes all pending rings.
    /// Returns whether it was rung.
    fn wait(&mut self, timeout: Duration) -> Result<bool, TransportError>;
}

/// One actor's access to the transport, created inside its thread.
pub trait Endpoint {
    /// A publisher on `topic` whose messages are at most `max_len` bytes
    /// (a hint: larger messages are still accepted where the transport can grow).
    fn publisher(&self, topic: Topic, max_len: usize) -> Result<Box<dyn Publisher>, TransportError>;
    /// A subscriber on `topic`, queueing up to `queue` messages.
    fn subscriber(&self, topic: Topic, queue: usize) -> Result<Box<dyn Subscriber>, TransportError>;
    /// This actor's waiter.
    fn waiter(&self) -> Result<Box<dyn Waiter>, TransportError>;
}

/// A transport for one run: hands each actor its endpoint.
pub trait Transport: Send + Sync {
    /// The endpoint of `actor`; call it inside the actor's thread.
    fn endpoint(&self, actor: ActorId) -> Result<Box<dyn Endpoint>, TransportError>;
}

#[cfg(test)]
mod tests;
