//! Zenoh transport between hosts: the same [`Endpoint`] / [`Publisher`] /
//! [`Subscriber`] / [`Waiter`] traits as iceoryx2 and crossbeam, over a Zenoh
//! session (TCP only). A topic is the key `<prefix>/<topic name>`; the
//! prefix names the run (`colonav/<run id>`), so two runs never share a key.
//!
//! Only the rollout-host gateway ([`crate::runtime::cluster`]) opens this
//! transport: it carries weights, control and rollout fragments across
//! hosts, never frames. Every publication is reliable and blocks under
//! congestion (nothing is dropped on the way); a subscriber's queue is
//! unbounded, because the runtime's protocol bounds what is in flight (an env
//! actor waits for new weights at each rollout boundary).

use std::sync::Arc;

use crossbeam_channel::{Receiver, Sender, bounded, unbounded};
use ::zenoh::Wait;
use ::zenoh::qos::CongestionControl;

use super::{Endpoint, Publisher, Subscriber, Topic, TransportError, Waiter};
use crate::runtime::cluster::auth::Auth;

/// One Zenoh session of this process: the learner listens, a rollout host
/// connects. Cloning shares the session.
#[derive(Clone)]
pub struct ZenohSession {
    session: ::zenoh::Session,
}

impl ZenohSession {
    /// A peer session listening on `endpoint` (`tcp/HOST:PORT`), with
    /// multicast and gossip scouting off: only hosts that connect to it
    /// explicitly take part.
    /// With `auth` ([`crate::runtime::cluster::auth`]) only peers that
    /// authenticate get a session.
    pub fn listen(endpoint: &str, auth: &Auth) -> Result<Self, TransportError> {
        Self::open(endpoint, "listen/endpoints", auth)
    }

    /// A peer session connecting to `endpoint` (`tcp/HOST:PORT`); Zenoh
    /// retries the connection in the background, so the learner may start later.
    /// With `auth` it authenticates with the learner's user/password.
    pub fn connect(endpoint: &str, auth: &Auth) -> Result<Self, TransportError> {
        Self::open(endpoint, "connect/endpoints", auth)
    }

    fn open(endpoint: &str, key: &str, auth: &Auth) -> Result<Self, TransportError> {
        let err = |reason: String| TransportError::new("open zenoh session", endpoint, reason);
        let mut config = ::zenoh::Config::default();
        let endpoints = serde_json::to_string(&[endpoint]).map_err(|e| err(e.to_string()))?;
        for (k, v) in [
            ("mode", "\"peer\"".to_string()),
            (key, endpoints),
            ("scouting/multicast/enabled", "false".to_string()),
            ("scouting/gossip/enabled", "false".to_string()),
        ] {
            config.insert_json5(k, &v).map_err(|e| err(format!("config {k}: {e}")))?;
        }
        for (k, v) in crate::runtime::cluster::auth::zenoh_settings(auth) {
            // The message never shows the value (it may be a password).
            config.insert_json5(k, &v).map_err(|e| err(format!("config {k}: {}", e.to_string().replace(&v, "***"))))?;
        }
        if key == "listen/endpoints" {
            // A peer listens on a random port by default too; only ours.
            config.insert_json5("connect/endpoints", "[]").map_err(|e| err(e.to_string()))?;
        } else {
            config.insert_json5("listen/endpoints", "[]").map_err(|e| err(e.to_string()))?;
        }
        let session = ::zenoh::open(config).wait().map_err(|e| err(e.to_string()))?;
        Ok(Self { session })
    }

    /// An endpoint whose topics live below `prefix` (e.g. `colonav/<run id>`).
    pub fn endpoint(&self, prefix: &str) -> ZenohEndpoint {
        let (tx, rx) = bounded(1);
        ZenohEndpoint { session: self.session.clone(), prefix: prefix.to_string(), bell: (tx, rx) }
    }

    /// Zenoh peers this session is connected to (0 until a connection was
    /// established and authenticated).
    pub fn peers(&self) -> usize {
        self.session.info().peers_zid().wait().count()
    }

    /// Closes the session after the queued publications went out.
    pub fn close(&self) {
        let _ = self.session.close().wait();
    }
}

/// One thread's access to a [`ZenohSession`] below a key prefix. Its waiter
/// is rung by every message that reaches one of its subscribers.
pub struct ZenohEndpoint {
    session: ::zenoh::Session,
    prefix: String,
    bell: (Sender<()>, Receiver<()>),
}

impl ZenohEndpoint {
    /// The key of `leaf` below this endpoint's prefix.
    pub fn key(&self, leaf: &str) -> String {
        format!("{}/{leaf}", self.prefix)
    }

    /// A publisher on the key `<prefix>/<leaf>` (reliable, blocking when congested).
    pub fn publisher_on(&self, leaf: &str) -> Result<Box<dyn Publisher>, TransportError> {
        let key = self.key(leaf);
        let p = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| TransportError::new("create publisher", &key, e))?;
        Ok(Box::new(ZenohPublisher { p, key, copied: 0 }))
    }

    /// A subscriber on the key `<prefix>/<leaf>`; each message rings this endpoint's waiter.
    pub fn subscriber_on(&self, leaf: &str) -> Result<Box<dyn Subscriber>, TransportError> {
        let key = self.key(leaf);
        let (tx, rx) = unbounded::<Vec<u8>>();
        let bell = self.bell.0.clone();
        let sub = self
            .session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let _ = tx.send(sample.payload().to_bytes().into_owned());
                let _ = bell.try_send(());
            })
            .wait()
            .map_err(|e| TransportError::new("create subscriber", &key, e))?;
        Ok(Box::new(ZenohSubscriber { rx, _sub: Arc::new(sub) }))
    }
}

impl Endpoint for ZenohEndpoint {
    fn publisher(&self, topic: Topic, _max_len: usize) -> Result<Box<dyn Publisher>, TransportError> {
        self.publisher_on(&topic.name())
    }

    fn subscriber(&self, topic: Topic, _queue: usize) -> Result<Box<dyn Subscriber>, TransportError> {
        self.subscriber_on(&topic.name())
    }

    fn waiter(&self) -> Result<Box<dyn Waiter>, TransportError> {
        Ok(Box::new(super::local::LocalWaiter { rx: self.bell.1.clone() }))
    }
}

struct ZenohPublisher {
    p: ::zenoh::pubsub::Publisher<'static>,
    key: String,
    copied: u64,
}

impl Publisher for ZenohPublisher {
    fn send_with(&mut self, len: usize, fill: &mut dyn FnMut(&mut [u8])) -> Result<(), TransportError> {
        let mut buf = vec![0u8; len];
        fill(&mut buf);
        self.p.put(buf).wait().map_err(|e| TransportError::new("send", &self.key, e))
    }

    fn send_bytes(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        self.copied += bytes.len() as u64;
        self.p.put(bytes.to_vec()).wait().map_err(|e| TransportError::new("send", &self.key, e))
    }

    fn bytes_copied(&self) -> u64 {
        self.copied
    }
}

struct ZenohSubscriber {
    rx: Receiver<Vec<u8>>,
    _sub: Arc<::zenoh::pubsub::Subscriber<()>>,
}

impl Subscriber for ZenohSubscriber {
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
