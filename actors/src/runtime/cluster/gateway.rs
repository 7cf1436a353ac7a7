//! The learner's gateway: listens on `runtime.cluster.listen`, admits rollout
//! hosts (the join handshake, [`super::join`]) and assigns each the next free
//! env actors of the run's layout, forwards weights and control to the hosts
//! and admitted fragments, statistics and heartbeats to the learner's host.
//! Every second it publishes a [`Beat`] on `<run>/beat` (its epoch and the
//! hosts that hold env actors), by which hosts notice a lost learner, a
//! rollback (another epoch) or that they were dropped.
//!
//! One gateway serves one epoch of the learner (one start of the
//! supervisor): the Zenoh session ([`ClusterLink`]) outlives it, so a
//! rollback after a host loss keeps the endpoint and the hosts' connections.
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
use super::auth::{self, Auth};
use super::join::{self, Beat, Hello, JoinReply, RunEnd, RunIdentity, Welcome};
use super::pipe::{self, PipeCounters};
use super::{JOIN_PREFIX, TO_HOSTS, TO_LEARNER, epoch_prefix, run_prefix};
use crate::runtime::RunPlan;
use crate::runtime::env_actor::EnvSnapshot;
use crate::runtime::learner::LearnerProgress;
use colonav::config::OnHostLoss;
use crate::runtime::transport::zenoh_link::ZenohSession;
use crate::runtime::transport::{ActorId, Publisher, Topic, Transport};
use crate::runtime::wire::Heartbeat;

/// The learner's Zenoh session and what it was opened with; it outlives the
/// gateways of the learner's epochs (a rollback keeps the endpoint).
#[derive(Clone)]
pub struct ClusterLink {
    /// The listening session.
    pub session: ZenohSession,
    /// Its endpoint.
    pub listen: String,
    /// Whether hosts must authenticate.
    pub authenticated: bool,
    /// The current epoch (bumped by the caller for each start of the supervisor).
    pub epoch: u64,
}

impl std::fmt::Debug for ClusterLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ClusterLink({}, authenticated {}, epoch {})", self.listen, self.authenticated, self.epoch)
    }
}

impl ClusterLink {
    /// Listens on `listen` (only hosts that authenticate get in when `auth` is on).
    pub fn listen(listen: &str, auth: &Auth) -> anyhow::Result<Self> {
        if auth.is_on() {
            auth::refusal_watch();
        }
        let session = ZenohSession::listen(listen, auth).with_context(|| format!("runtime.cluster.listen = \"{listen}\": cannot listen"))?;
        // Epochs differ between starts of the learner's process too.
        let epoch = crate::runtime::wire::now_ns() % 0xffff_ffff;
        Ok(Self { session, listen: listen.to_string(), authenticated: auth.is_on(), epoch })
    }

    /// Closes the session on a plain thread (Zenoh refuses to close inside a tokio runtime).
    pub fn close(self) {
        let s = self.session;
        let _ = std::thread::spawn(move || s.close()).join();
    }
}

/// A rollout host that joined.
#[derive(Debug, Clone)]
pub struct JoinedHost {
    /// Its name and process (from its hello).
    pub host: String,
    /// Its hello's nonce (listed in the beat while it holds env actors).
    pub nonce: String,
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
    /// Per global env actor: free for a joining host.
    pub free: Mutex<Vec<bool>>,
    /// Set for a rollback: beats list no host (every host stops and joins
    /// the next epoch), no hello is answered, no control message goes out.
    pub dropping_all: AtomicBool,
    /// Session attempts Zenoh refused for wrong or missing credentials (printed).
    pub refused_reported: std::sync::atomic::AtomicU64,
    /// How the learner's process ends, once known ([`Gateway::announce_end`]):
    /// every beat from then on carries it.
    pub end: Mutex<Option<RunEnd>>,
    /// Beats sent that carried [`GatewayStatus::end`].
    pub end_beats: std::sync::atomic::AtomicU64,
}

impl GatewayStatus {
    /// A run of `n` env actors whose first `local` run on the learner's
    /// host: no host joined, env actors `local..n` free.
    pub fn new(n: usize, local: usize) -> Self {
        Self {
            hosts: Mutex::default(),
            remote_joined: Mutex::new(vec![false; n]),
            last_weights: Mutex::new(None),
            out: Arc::default(),
            inn: Arc::default(),
            unassigned: Mutex::new(n.saturating_sub(local)),
            free: Mutex::new((0..n).map(|k| k >= local).collect()),
            dropping_all: AtomicBool::new(false),
            refused_reported: Default::default(),
            end: Mutex::new(None),
            end_beats: Default::default(),
        }
    }

    /// The joined host that runs env actor `k`, if any.
    pub fn host_of(&self, k: u32) -> Option<JoinedHost> {
        self.hosts.lock().expect("gateway lock").iter().find(|h| h.actors.contains(&k)).cloned()
    }

    /// Drops the host that runs env actor `k` (its beats stop listing it, its
    /// messages are no longer admitted, its env actors are free for the next
    /// host); returns it.
    pub fn drop_host_of(&self, k: u32) -> Option<JoinedHost> {
        let mut hosts = self.hosts.lock().expect("gateway lock");
        let i = hosts.iter().position(|h| h.actors.contains(&k))?;
        let h = hosts.remove(i);
        self.mark(&h.actors, false);
        Some(h)
    }

    /// Lists `host` and marks its env actors joined (not free for another
    /// host); returns how many env actors are still unassigned. Listed and
    /// marked under the hosts lock, as [`Self::drop_host_of`] undoes it:
    /// whoever sees an env actor joined finds its host.
    pub fn assign(&self, host: JoinedHost) -> usize {
        let mut hosts = self.hosts.lock().expect("gateway lock");
        let left = self.mark(&host.actors, true);
        hosts.push(host);
        left
    }

    /// Sets env actors `actors` joined (or not) and not free (or free), and
    /// the unassigned count; returns that count. Called with the hosts lock held.
    fn mark(&self, actors: &std::ops::Range<u32>, joined_now: bool) -> usize {
        let (mut joined, mut free) = (self.remote_joined.lock().expect("gateway lock"), self.free.lock().expect("gateway lock"));
        for a in actors.clone() {
            joined[a as usize] = joined_now;
            free[a as usize] = !joined_now;
        }
        let left = free.iter().filter(|f| **f).count();
        *self.unassigned.lock().expect("gateway lock") = left;
        left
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
}

impl Gateway {
    /// Starts the threads of epoch `link.epoch` on `link`'s session; returns
    /// once `net_out` subscribes to the learner's weights (start it before
    /// the learner). `remote_snapshots` are the remote env actors' states on
    /// resume, indexed by global env actor; `progress` is the learner's
    /// (hosts that take over env actors dropped with `on_host_loss =
    /// "continue"` start where its membership allows).
    pub fn start(
        plan: &Arc<RunPlan>,
        transport: &Arc<dyn Transport>,
        link: &ClusterLink,
        local_actors: usize,
        remote_snapshots: Vec<Option<Vec<EnvSnapshot>>>,
        progress: &Arc<LearnerProgress>,
    ) -> anyhow::Result<Self> {
        let n = plan.cfg.runtime.env_actors;
        let session = link.session.clone();
        let listen = link.listen.as_str();
        let epoch = link.epoch;
        let run_id = super::run_id(&plan.cfg.name, &plan.run_dir);
        let status = Arc::new(GatewayStatus::new(n, local_actors));
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel::<&'static str>();
        let mut threads = Vec::new();
        let spawn = |name: &'static str, f: Box<dyn FnOnce() -> anyhow::Result<()> + Send>| {
            std::thread::Builder::new().name(name.into()).spawn(f).with_context(|| format!("cannot start the gateway's {name} thread"))
        };

        // net_out: weights and control to the hosts; the newest weights are kept for late joiners.
        {
            let (t, s, st, stop, ready, prefix) =
                (Arc::clone(transport), session.clone(), Arc::clone(&status), Arc::clone(&stop), ready_tx.clone(), epoch_prefix(&run_id, epoch));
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
                            // A rollback's Stop ends this epoch's local actors, not the hosts.
                            Ok::<bool, String>(!(topic == Topic::Control && st.dropping_all.load(Ordering::SeqCst)))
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
                (Arc::clone(transport), session.clone(), Arc::clone(&status), Arc::clone(&stop), ready_tx.clone(), epoch_prefix(&run_id, epoch));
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
                                    Some(h) if msg.len() == 24 && joined.get(h.actor as usize).copied().unwrap_or(false) => Ok(true),
                                    _ => Err("heartbeat of no joined env actor".to_string()),
                                };
                            }
                            let rules = FragmentRules { envs_per_actor: m, horizon, remote_joined: joined };
                            admit::refusal(topic, msg, &rules).map_or(Ok(true), Err)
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
            let (plan, progress, authenticated, listen) = (Arc::clone(plan), Arc::clone(progress), link.authenticated, listen.to_string());
            threads.push((
                "join",
                spawn(
                    "join",
                    Box::new(move || {
                        let mut admitter = Admitter {
                            me,
                            plan,
                            status: st,
                            replies: HashMap::new(),
                            snapshots: remote_snapshots,
                            epoch,
                            beat_seq: 0,
                            progress,
                            authenticated,
                            listen,
                        };
                        admitter.run(&s, &stop, &mut || {
                            let _ = ready.send("join");
                        })
                    }),
                )?,
            ));
        }
        drop(ready_tx);
        let mut gw = Self { status, listen: listen.to_string(), run_id, stop, threads };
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
    /// learner's `Stop`); the session stays open (its [`ClusterLink`]).
    pub fn stop(mut self) -> anyhow::Result<()> {
        // Let net_out forward the final Stop.
        std::thread::sleep(Duration::from_millis(300));
        self.stop.store(true, Ordering::SeqCst);
        self.join_threads()
    }

    /// Starts a rollback: the next beat lists no host, so every host stops
    /// its env actors and joins again (the next epoch); no hello is answered
    /// and no control message goes to the hosts any more. Returns after
    /// that beat went out.
    pub fn drop_all_hosts(&self) {
        self.status.dropping_all.store(true, Ordering::SeqCst);
        let t0 = Instant::now();
        while !self.status.hosts.lock().expect("gateway lock").is_empty() && t0.elapsed() < Duration::from_secs(3) {
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Tells the hosts how the learner's process ends (the run finished:
    /// they exit; stopped or failed: they wait for a resume): the join
    /// thread beats at once with it and keeps beating it until stopped.
    /// Returns after two such beats went out (or 3 s).
    pub fn announce_end(&self, end: RunEnd) {
        *self.status.end.lock().expect("gateway lock") = Some(end);
        let t0 = Instant::now();
        while self.status.end_beats.load(Ordering::SeqCst) < 2 && t0.elapsed() < Duration::from_secs(3) && !self.failed() {
            std::thread::sleep(Duration::from_millis(20));
        }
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
    /// Stops the threads (the session belongs to the [`ClusterLink`]).
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        let _ = self.join_threads();
    }
}

/// The join thread's state: who may join and what each host got.
struct Admitter {
    me: RunIdentity,
    plan: Arc<RunPlan>,
    status: Arc<GatewayStatus>,
    /// Answers by nonce (a repeated hello gets the same one).
    replies: HashMap<String, Vec<u8>>,
    snapshots: Vec<Option<Vec<EnvSnapshot>>>,
    epoch: u64,
    beat_seq: u64,
    progress: Arc<LearnerProgress>,
    authenticated: bool,
    listen: String,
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
        let mut beat_dropping = false;
        let mut beat_ended = false;
        let mut last_refusal_note = Instant::now() - Duration::from_secs(60);
        while !stop.load(Ordering::SeqCst) {
            let dropping = self.status.dropping_all.load(Ordering::SeqCst);
            let end = *self.status.end.lock().expect("gateway lock");
            // The end of the run is beaten at once and then every 100 ms (the process is about to go).
            let period = if end.is_some() { Duration::from_millis(100) } else { Duration::from_secs(1) };
            if last_beat.elapsed() >= period || dropping != beat_dropping || end.is_some() != beat_ended {
                if dropping {
                    self.status.hosts.lock().expect("gateway lock").clear();
                }
                self.beat_seq += 1;
                let hosts = self.status.hosts.lock().expect("gateway lock").iter().map(|h| h.nonce.clone()).collect();
                // A rollback announces the next epoch: every host joins again.
                let b = Beat { epoch: self.epoch + dropping as u64, seq: self.beat_seq, hosts, end };
                beat.send_bytes(&serde_json::to_vec(&b).expect("a beat serialises"))?;
                last_beat = Instant::now();
                beat_dropping = dropping;
                beat_ended = end.is_some();
                if beat_ended {
                    self.status.end_beats.fetch_add(1, Ordering::SeqCst);
                }
            }
            if self.authenticated {
                self.report_refusals(&mut last_refusal_note);
            }
            while let Some(msg) = hellos.recv_bytes()? {
                let Ok(hello) = serde_json::from_slice::<Hello>(&msg) else {
                    self.status.inn.dropped.fetch_add(1, Ordering::Relaxed);
                    eprintln!("gateway: dropped a join message that is not a hello");
                    continue;
                };
                // A rollback, or the learner's process ending: no new host.
                if dropping || end.is_some() {
                    continue;
                }
                let Some(reply) = self.answer(&hello) else { continue };
                if !reply_pubs.contains_key(&hello.nonce) {
                    reply_pubs.insert(hello.nonce.clone(), join_ep.publisher_on(&format!("reply/{}", hello.nonce))?);
                }
                reply_pubs.get_mut(&hello.nonce).expect("inserted").send_bytes(&reply)?;
            }
            waiter.wait(Duration::from_millis(if end.is_some() { 50 } else { 200 }))?;
        }
        Ok(())
    }

    /// Says when Zenoh refused sessions for wrong or missing credentials
    /// (the first at once, then at most every 10 s).
    fn report_refusals(&self, last_note: &mut Instant) {
        let w = auth::refusal_watch();
        let n = w.count.load(Ordering::SeqCst);
        let reported = self.status.refused_reported.load(Ordering::SeqCst);
        if n > reported && (reported == 0 || last_note.elapsed() >= Duration::from_secs(10)) {
            let why = w.last.lock().expect("refusals lock").clone();
            eprintln!(
                "refused a Zenoh session on {}: {why} — a rollout host with wrong or missing credentials (runtime.cluster.credentials); {n} refused so far",
                self.listen
            );
            self.status.refused_reported.store(n, Ordering::SeqCst);
            *last_note = Instant::now();
        }
    }

    /// The first run of `len` free env actors, if any.
    fn free_run(&self, len: usize) -> Option<u32> {
        let free = self.status.free.lock().expect("gateway lock");
        (0..=free.len().saturating_sub(len)).find(|&a| len > 0 && free[a..a + len].iter().all(|f| *f)).map(|a| a as u32)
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
        let free = *self.status.unassigned.lock().expect("gateway lock") as u32;
        let first = self.free_run(hello.env_actors);
        let reply = match (join::refusal(hello, &self.me), first) {
            (Some(why), _) => JoinReply::Refused(why),
            (None, None) if hello.env_actors as u32 > free => JoinReply::Refused(format!(
                "the run has {free} env actor(s) left for rollout hosts, the rollout host offers {} (--env-actors)",
                hello.env_actors
            )),
            (None, None) => JoinReply::Refused(format!(
                "the run's {free} free env actor(s) are not {} in a row (--env-actors)",
                hello.env_actors
            )),
            (None, Some(first)) => {
                let actors = first..first + hello.env_actors as u32;
                let continued = self.plan.cfg.runtime.cluster.on_host_loss == OnHostLoss::Continue;
                // Env actors dropped after a host loss ("continue") come back at
                // the first rollout whose membership is still open, from their
                // newest parked states; otherwise they start with the run.
                let (start, snapshots) = {
                    let mut members = self.progress.members.lock().expect("members lock");
                    let retaken = continued && actors.clone().any(|k| members.lost[k as usize]);
                    if retaken {
                        let parked = self.progress.parked.lock().expect("parked lock");
                        let snaps: Option<Vec<Vec<EnvSnapshot>>> = actors
                            .clone()
                            .map(|k| parked[k as usize].as_deref().and_then(|b| serde_json::from_slice(b).ok()))
                            .collect();
                        let open = members.open;
                        for k in actors.clone() {
                            members.lost[k as usize] = false;
                            members.active_from[k as usize] = open;
                        }
                        (open, snaps)
                    } else {
                        let snaps: Option<Vec<Vec<EnvSnapshot>>> =
                            actors.clone().map(|k| self.snapshots.get(k as usize).cloned().flatten()).collect();
                        (self.plan.start_updates, snaps)
                    }
                };
                let m = self.plan.envs_per_actor as u32;
                let left = self.status.assign(JoinedHost { host: hello.host.clone(), nonce: hello.nonce.clone(), actors: actors.clone() });
                eprintln!(
                    "rollout host {} joined: env actors {}..{} (envs {}..{}) from rollout {start}; {left} env actor(s) still unassigned",
                    hello.host,
                    actors.start,
                    actors.end,
                    actors.start * m,
                    actors.end * m,
                );
                JoinReply::Welcome(Welcome {
                    run_id: self.me.run_id.clone(),
                    config_toml: self.plan.config_toml.clone(),
                    first_actor: first,
                    start_updates: start,
                    total_updates: self.plan.total_updates,
                    weights_b64: join::encode_weights(&weights),
                    snapshots,
                    epoch: self.epoch,
                    beat_seq: self.beat_seq,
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
