//! The learner's gateway: listens on `runtime.cluster.listen`, admits rollout
//! hosts (the join handshake, [`super::join`]) and assigns each the next free
//! env actors of the run's layout, forwards weights and control to the hosts
//! and admitted fragments, statistics and heartbeats to the learner's host.
//! Every second it publishes a beat on `<run>/beat`, by which hosts notice a
//! lost learner.
//!
//! Threads: `net_out` (local → Zenoh, [`super::pipe`]), `net_in` (Zenoh →
//! local, through [`super::admit`]) and `join` (handshake and beat). None of
//! them touches the training: they only move the runtime's messages.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};

use super::admit::{self, FragmentRules};
use super::join::{self, Hello, JoinReply, RunIdentity, Welcome};
use super::pipe::{self, PipeCounters};
use super::{JOIN_PREFIX, TO_HOSTS, TO_LEARNER, run_prefix};
use crate::runtime::RunPlan;
use crate::runtime::env_actor::EnvSnapshot;
use crate::runtime::transport::zenoh_link::ZenohSession;
use crate::runtime::transport::{ActorId, Publisher, Topic, Transport};
use crate::runtime::wire::Heartbeat;

/// A rollout host that joined.
#[derive(Debug, Clone)]
pub struct JoinedHost {
    /// Its name and process (from its hello).
    pub host: String,
    /// Its env actors (global indices).
    pub actors: std::ops::Range<u32>,
}

/// State the gateway's threads share with the supervisor.
#[derive(Debug)]
pub struct GatewayStatus {
    /// Hosts that joined, in order.
    pub hosts: Mutex<Vec<JoinedHost>>,
    /// Per global env actor: whether a joined host runs it.
    pub remote_joined: Mutex<Vec<bool>>,
    /// The newest weights message the learner published.
    pub last_weights: Mutex<Option<Vec<u8>>>,
    /// Learner's host → hosts.
    pub out: Arc<PipeCounters>,
    /// Hosts → learner's host (refused messages in `dropped`).
    pub inn: Arc<PipeCounters>,
    /// Env actors of the run not yet assigned to a host.
    pub unassigned: Mutex<usize>,
}

impl GatewayStatus {
    /// The joined host that runs env actor `k`, if any.
    pub fn host_of(&self, k: u32) -> Option<JoinedHost> {
        self.hosts.lock().expect("gateway lock").iter().find(|h| h.actors.contains(&k)).cloned()
    }
}

/// The running gateway of a run split over hosts.
pub struct Gateway {
    /// What it shares.
    pub status: Arc<GatewayStatus>,
    /// The endpoint it listens on.
    pub listen: String,
    /// The run's id.
    pub run_id: String,
    stop: Arc<AtomicBool>,
    threads: Vec<(&'static str, JoinHandle<anyhow::Result<()>>)>,
    /// Taken by [`Drop`], which closes it on a thread of its own.
    session: Option<ZenohSession>,
}

impl Gateway {
    /// Listens on `listen` and starts the threads; returns once `net_out`
    /// subscribes to the learner's weights (start it before the learner).
    /// `remote_snapshots` are the remote env actors' states on resume,
    /// indexed by global env actor.
    pub fn start(
        plan: &Arc<RunPlan>,
        transport: &Arc<dyn Transport>,
        listen: &str,
        local_actors: usize,
        remote_snapshots: Vec<Option<Vec<EnvSnapshot>>>,
    ) -> anyhow::Result<Self> {
        let n = plan.cfg.runtime.env_actors;
        let session = ZenohSession::listen(listen).with_context(|| format!("runtime.cluster.listen = \"{listen}\": cannot listen"))?;
        let run_id = super::run_id(&plan.cfg.name, &plan.run_dir);
        let status = Arc::new(GatewayStatus {
            hosts: Mutex::default(),
            remote_joined: Mutex::new(vec![false; n]),
            last_weights: Mutex::new(None),
            out: Arc::default(),
            inn: Arc::default(),
            unassigned: Mutex::new(n - local_actors),
        });
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel::<&'static str>();
        let mut threads = Vec::new();
        let spawn = |name: &'static str, f: Box<dyn FnOnce() -> anyhow::Result<()> + Send>| {
            std::thread::Builder::new().name(name.into()).spawn(f).with_context(|| format!("cannot start the gateway's {name} thread"))
        };

        // net_out: weights and control to the hosts; the newest weights are kept for late joiners.
        {
            let (t, s, st, stop, ready, prefix) =
                (Arc::clone(transport), session.clone(), Arc::clone(&status), Arc::clone(&stop), ready_tx.clone(), run_prefix(&run_id));
            threads.push((
                "net_out",
                spawn(
                    "net_out",
                    Box::new(move || {
                        let local = t.endpoint(ActorId::NetOut)?;
                        let remote = s.endpoint(&prefix);
                        let mut gate = |topic: Topic, msg: &[u8]| {
                            if topic == Topic::Weights {
                                *st.last_weights.lock().expect("gateway lock") = Some(msg.to_vec());
                            }
                            Ok::<(), String>(())
                        };
                        pipe::run("gateway", &*local, &remote, &TO_HOSTS, &mut gate, &stop, &st.out, &[], &mut || {
                            let _ = ready.send("net_out");
                        })?;
                        Ok(())
                    }),
                )?,
            ));
        }
        // net_in: fragments, statistics and heartbeats of joined hosts, admitted one by one.
        {
            let (t, s, st, stop, ready, prefix) =
                (Arc::clone(transport), session.clone(), Arc::clone(&status), Arc::clone(&stop), ready_tx.clone(), run_prefix(&run_id));
            let (m, horizon) = (plan.envs_per_actor, plan.cfg.ppo.horizon);
            threads.push((
                "net_in",
                spawn(
                    "net_in",
                    Box::new(move || {
                        let local = t.endpoint(ActorId::NetIn)?;
                        let remote = s.endpoint(&prefix);
                        let mut gate = |topic: Topic, msg: &[u8]| {
                            let joined = st.remote_joined.lock().expect("gateway lock").clone();
                            if topic == Topic::Heartbeat {
                                return match Heartbeat::from_bytes(msg) {
                                    Some(h) if msg.len() == 24 && joined.get(h.actor as usize).copied().unwrap_or(false) => Ok(()),
                                    _ => Err("heartbeat of no joined env actor".to_string()),
                                };
                            }
                            let rules = FragmentRules { envs_per_actor: m, horizon, remote_joined: joined };
                            admit::refusal(topic, msg, &rules).map_or(Ok(()), Err)
                        };
                        let mut topics = TO_LEARNER.to_vec();
                        topics.push(Topic::Heartbeat);
                        pipe::run("gateway", &remote, &*local, &topics, &mut gate, &stop, &st.inn, &[], &mut || {
                            let _ = ready.send("net_in");
                        })?;
                        Ok(())
                    }),
                )?,
            ));
        }
        // join: the handshake, and the learner's beat.
        {
            let (s, st, stop, ready) = (session.clone(), Arc::clone(&status), Arc::clone(&stop), ready_tx.clone());
            let me = RunIdentity { run_id: run_id.clone(), config_hash: join::config_hash(&plan.config_toml), envs_per_actor: plan.envs_per_actor };
            let plan = Arc::clone(plan);
            threads.push((
                "join",
                spawn(
                    "join",
                    Box::new(move || {
                        let mut admitter = Admitter { me, plan, status: st, next_free: local_actors as u32, replies: HashMap::new(), snapshots: remote_snapshots };
                        admitter.run(&s, &stop, &mut || {
                            let _ = ready.send("join");
                        })
                    }),
                )?,
            ));
        }
        drop(ready_tx);
        let mut gw = Self { status, listen: listen.to_string(), run_id, stop, threads, session: Some(session) };
        let mut up = 0;
        let deadline = Instant::now() + Duration::from_secs(60);
        while up < 3 {
            match ready_rx.recv_timeout(Duration::from_millis(100)) {
                Ok(_) => up += 1,
                Err(_) if gw.threads.iter().any(|(_, h)| h.is_finished()) || Instant::now() > deadline => {
                    gw.stop.store(true, Ordering::SeqCst);
                    let errs = gw.join_threads();
                    bail!("the rollout-host gateway did not start: {}", errs.unwrap_err());
                }
                Err(_) => {}
            }
        }
        Ok(gw)
    }

    /// Whether a gateway thread ended (an error: they run until stopped).
    pub fn failed(&self) -> bool {
        self.threads.iter().any(|(_, h)| h.is_finished())
    }

    /// Stops the threads (after they forwarded what is queued, e.g. the
    /// learner's `Stop`) and closes the session.
    pub fn stop(mut self) -> anyhow::Result<()> {
        // Let net_out forward the final Stop before the session goes.
        std::thread::sleep(Duration::from_millis(300));
        self.stop.store(true, Ordering::SeqCst);
        self.join_threads()
        // Drop closes the session.
    }

    fn join_threads(&mut self) -> anyhow::Result<()> {
        let mut errors = Vec::new();
        for (name, h) in self.threads.drain(..) {
            match h.join() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => errors.push(format!("{name}: {e:#}")),
                Err(_) => errors.push(format!("{name}: panicked")),
            }
        }
        if errors.is_empty() { Ok(()) } else { bail!("{}", errors.join("; ")) }
    }
}

impl Drop for Gateway {
    /// Stops the threads and closes the Zenoh session on a plain thread: Zenoh
    /// refuses to close inside the supervisor's current-thread tokio runtime.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        let _ = self.join_threads();
        if let Some(s) = self.session.take() {
            let _ = std::thread::spawn(move || s.close()).join();
        }
    }
}

/// The join thread's state: who may join and what each host got.
struct Admitter {
    me: RunIdentity,
    plan: Arc<RunPlan>,
    status: Arc<GatewayStatus>,
    next_free: u32,
    /// Answers by nonce (a repeated hello gets the same one).
    replies: HashMap<String, Vec<u8>>,
    snapshots: Vec<Option<Vec<EnvSnapshot>>>,
}

impl Admitter {
    fn run(&mut self, s: &ZenohSession, stop: &AtomicBool, on_ready: &mut dyn FnMut()) -> anyhow::Result<()> {
        let join_ep = s.endpoint(JOIN_PREFIX);
        let mut hellos = join_ep.subscriber_on("hello")?;
        let run_ep = s.endpoint(&run_prefix(&self.me.run_id));
        let mut beat = run_ep.publisher_on("beat")?;
        let mut waiter = crate::runtime::transport::Endpoint::waiter(&join_ep)?;
        let mut reply_pubs: HashMap<String, Box<dyn Publisher>> = HashMap::new();
        on_ready();
        let mut last_beat = Instant::now() - Duration::from_secs(10);
        while !stop.load(Ordering::SeqCst) {
            if last_beat.elapsed() >= Duration::from_secs(1) {
                beat.send_bytes(&crate::runtime::wire::now_ns().to_le_bytes())?;
                last_beat = Instant::now();
            }
            while let Some(msg) = hellos.recv_bytes()? {
                let Ok(hello) = serde_json::from_slice::<Hello>(&msg) else {
                    self.status.inn.dropped.fetch_add(1, Ordering::Relaxed);
                    eprintln!("gateway: dropped a join message that is not a hello");
                    continue;
                };
                let Some(reply) = self.answer(&hello) else { continue };
                if !reply_pubs.contains_key(&hello.nonce) {
                    reply_pubs.insert(hello.nonce.clone(), join_ep.publisher_on(&format!("reply/{}", hello.nonce))?);
                }
                reply_pubs.get_mut(&hello.nonce).expect("inserted").send_bytes(&reply)?;
            }
            waiter.wait(Duration::from_millis(200))?;
        }
        Ok(())
    }

    /// The reply to `hello` (JSON), or `None` while the learner has not
    /// published its first weights yet (the host repeats its hello).
    fn answer(&mut self, hello: &Hello) -> Option<Vec<u8>> {
        if hello.nonce.is_empty() || hello.nonce.len() > 64 || !hello.nonce.chars().all(|c| c.is_ascii_alphanumeric() || c == '-') {
            eprintln!("gateway: refused a hello with a malformed nonce");
            return None;
        }
        if let Some(r) = self.replies.get(&hello.nonce) {
            return Some(r.clone());
        }
        let weights = self.status.last_weights.lock().expect("gateway lock").clone()?;
        let n = self.plan.cfg.runtime.env_actors as u32;
        let free = n - self.next_free;
        let reply = match join::refusal(hello, &self.me) {
            Some(why) => JoinReply::Refused(why),
            None if hello.env_actors as u32 > free => JoinReply::Refused(format!(
                "the run has {free} env actor(s) left for rollout hosts, the rollout host offers {} (--env-actors)",
                hello.env_actors
            )),
            None => {
                let first = self.next_free;
                let actors = first..first + hello.env_actors as u32;
                self.next_free = actors.end;
                let snapshots: Option<Vec<Vec<EnvSnapshot>>> =
                    actors.clone().map(|k| self.snapshots.get(k as usize).cloned().flatten()).collect();
                let m = self.plan.envs_per_actor as u32;
                eprintln!(
                    "rollout host {} joined: env actors {}..{} (envs {}..{}); {} env actor(s) still unassigned",
                    hello.host,
                    actors.start,
                    actors.end,
                    actors.start * m,
                    actors.end * m,
                    n - actors.end
                );
                {
                    let mut joined = self.status.remote_joined.lock().expect("gateway lock");
                    for k in actors.clone() {
                        joined[k as usize] = true;
                    }
                }
                *self.status.unassigned.lock().expect("gateway lock") = (n - actors.end) as usize;
                self.status.hosts.lock().expect("gateway lock").push(JoinedHost { host: hello.host.clone(), actors: actors.clone() });
                JoinReply::Welcome(Welcome {
                    run_id: self.me.run_id.clone(),
                    config_toml: self.plan.config_toml.clone(),
                    first_actor: first,
                    start_updates: self.plan.start_updates,
                    total_updates: self.plan.total_updates,
                    weights_b64: join::encode_weights(&weights),
                    snapshots,
                })
            }
        };
        if let JoinReply::Refused(why) = &reply {
            eprintln!("refused rollout host {}: {why}", hello.host);
        }
        let bytes = serde_json::to_vec(&reply).expect("a reply serialises");
        self.replies.insert(hello.nonce.clone(), bytes.clone());
        Some(bytes)
    }
}
