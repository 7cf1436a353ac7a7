//! A rollout host (`colonav rollout-host`): connects to a learner's
//! endpoint, joins its run ([`super::join`]), then runs its env actors (the
//! global indices the learner assigned) and its own inference actor over its
//! local transport, exactly as they run on the learner's host; a gateway
//! forwards weights and control in and fragments, statistics and heartbeats
//! out. Its env actors end on the learner's `Stop`; the learner's last beats
//! say how its process ends ([`RunEnd`]): a finished run ends the host, any
//! other end (Ctrl-C with a checkpoint, an error) makes it wait up to
//! `--rejoin-timeout` for the learner to resume (`--resume latest`) and join
//! it again, as after a learner whose beat stopped for
//! `runtime.heartbeat_timeout_s`; past that it gives up with a clear line.
//! When the learner's beat stops listing it (a rollback after another host
//! was lost starts a new epoch; `on_host_loss = "continue"` dropped it), it
//! stops its actors and joins again, on the same connection.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use colonav::config::{ExperimentConfig, Isolation, TransportKind};

use super::auth::Auth;
use super::join::{Beat, Hello, JoinReply, RunEnd, Welcome};
use super::pipe::{self, PipeCounters};
use super::{CLUSTER_WIRE_VERSION, JOIN_PREFIX, TO_HOSTS, TO_LEARNER, epoch_prefix, run_prefix};
use crate::runtime::RunPlan;
use crate::runtime::env_actor::{self, EnvActorSpec, FaultMode};
use crate::runtime::transport::ice::{IceTransport, remove_stale_nodes};
use crate::runtime::transport::local::LocalTransport;
use crate::runtime::transport::zenoh_link::ZenohSession;
use crate::runtime::transport::{ActorId, Endpoint, Topic, Transport};

/// How to run a rollout host.
#[derive(Debug, Clone)]
pub struct HostOptions {
    /// The learner's endpoint, `tcp/HOST:PORT`.
    pub connect: String,
    /// Env actors to run.
    pub env_actors: usize,
    /// Envs per env actor (must equal the run's).
    pub envs_per_actor: usize,
    /// Join only this run.
    pub run_id: Option<String>,
    /// Join only a run with this resolved config's hash.
    pub config_hash: Option<String>,
    /// Where the host keeps its files (the run's resolved config).
    pub work_dir: PathBuf,
    /// Give up joining after this long.
    pub join_timeout: Duration,
    /// After losing the learner (its beat stopped: killed, restarted,
    /// connection cut), wait this long for it to answer again before giving up.
    pub rejoin_timeout: Duration,
    /// Credentials the host authenticates with (`--credentials`).
    pub auth: Auth,
}

/// What a finished rollout host reports.
#[derive(Debug, Clone)]
pub struct HostSummary {
    /// The run it served.
    pub run_id: String,
    /// Its env actors (global indices).
    pub actors: std::ops::Range<u32>,
    /// Messages and bytes it sent to the learner.
    pub sent: (u64, u64),
    /// Of those bytes, rollout fragments'.
    pub sent_fragment_bytes: u64,
    /// Messages and bytes it received from the learner.
    pub received: (u64, u64),
    /// Times it joined (1 + rejoins after being dropped or a rollback).
    pub joins: u32,
}

/// How one stint of serving the run ended.
enum Served {
    /// The learner finished the run.
    Done(HostSummary),
    /// The learner's process ended before the run did (Ctrl-C, an error):
    /// join again on a new connection, within `rejoin_timeout`.
    Stopped(RunEnd, HostSummary),
    /// The learner's beat no longer lists this host: join again.
    Dropped(String, HostSummary),
    /// The learner's beat stopped: join again on a new connection, within `rejoin_timeout`.
    LostLearner(String, HostSummary),
}

/// Joins the learner at `opts.connect` and serves its run until it stops.
pub fn run(opts: &HostOptions) -> anyhow::Result<HostSummary> {
    let connect = || ZenohSession::connect(&opts.connect, &opts.auth).with_context(|| format!("--connect {}", opts.connect));
    let close = |s: ZenohSession| {
        let _ = std::thread::spawn(move || s.close()).join();
    };
    let mut session = connect()?;
    let mut total: Option<HostSummary> = None;
    let mut timeout = (opts.join_timeout, "--join-timeout");
    // Why this host waits for the learner, for the line if it gives up.
    let mut waiting_for: Option<String> = None;
    let r = loop {
        let (welcome, nonce) = match join(&session, opts, timeout, waiting_for.as_deref()) {
            Ok(w) => w,
            Err(e) => break Err(e),
        };
        waiting_for = None;
        let served = match serve(&session, opts, welcome, &nonce) {
            Ok(s) => s,
            Err(e) => break Err(e),
        };
        let (served, next) = match served {
            Served::Done(s) => (s, None),
            Served::Dropped(why, s) => (s, Some((format!("{why}; joining again"), false, None))),
            Served::LostLearner(why, s) => {
                let line = format!("{why}; waiting up to {:.0} s for it to answer again (--rejoin-timeout)", opts.rejoin_timeout.as_secs_f64());
                (s, Some((line, true, None)))
            }
            Served::Stopped(end, s) => (s, Some((end.host_line(&opts.connect, opts.rejoin_timeout.as_secs_f64()), true, Some(end.what(&opts.connect))))),
        };
        let t = total.get_or_insert(HostSummary { joins: 0, sent: (0, 0), received: (0, 0), sent_fragment_bytes: 0, ..served.clone() });
        t.sent_fragment_bytes += served.sent_fragment_bytes;
        t.joins += 1;
        t.actors = served.actors.clone();
        t.sent = (t.sent.0 + served.sent.0, t.sent.1 + served.sent.1);
        t.received = (t.received.0 + served.received.0, t.received.1 + served.received.1);
        match next {
            None => break Ok(total.take().expect("set")),
            Some((line, true, what)) => {
                eprintln!("{line}");
                // A new connection: the old one may be half dead, or its learner gone.
                close(std::mem::replace(&mut session, connect()?));
                timeout = (opts.rejoin_timeout, "--rejoin-timeout");
                waiting_for = what;
            }
            Some((line, false, _)) => {
                eprintln!("{line}");
                timeout = (opts.join_timeout, "--join-timeout");
            }
        }
    };
    close(session);
    r
}

/// The handshake: hello every 500 ms until the learner answers; the welcome and this hello's nonce.
/// `waiting_for` says why this host waits (the learner's process ended
/// before the run: how), for the line if it gives up.
fn join(session: &ZenohSession, opts: &HostOptions, (limit, flag): (Duration, &str), waiting_for: Option<&str>) -> anyhow::Result<(Welcome, String)> {
    let nonce = format!("{}-{}", std::process::id(), crate::runtime::wire::now_ns());
    let host = format!("{}:{}", hostname(), std::process::id());
    let hello = Hello {
        wire_version: CLUSTER_WIRE_VERSION,
        nonce: nonce.clone(),
        run_id: opts.run_id.clone(),
        config_hash: opts.config_hash.clone(),
        env_actors: opts.env_actors,
        envs_per_actor: opts.envs_per_actor,
        host,
    };
    let ep = session.endpoint(JOIN_PREFIX);
    let mut replies = ep.subscriber_on(&format!("reply/{nonce}"))?;
    let mut hellos = ep.publisher_on("hello")?;
    let mut waiter = ep.waiter()?;
    let hello_bytes = serde_json::to_vec(&hello)?;
    let started = Instant::now();
    let mut said_waiting = false;
    loop {
        hellos.send_bytes(&hello_bytes)?;
        waiter.wait(Duration::from_millis(500))?;
        if let Some(msg) = replies.recv_bytes()? {
            return match serde_json::from_slice::<JoinReply>(&msg) {
                Ok(JoinReply::Welcome(w)) => Ok((w, nonce)),
                Ok(JoinReply::Refused(why)) => bail!("the learner at {} refused this rollout host: {why}", opts.connect),
                Err(e) => bail!("the learner at {} sent a reply this build cannot read ({e}); run the same colonav build on every host", opts.connect),
            };
        }
        if started.elapsed() > limit {
            if let Some(what) = waiting_for {
                bail!(
                    "{what} and did not come back within {:.0} s ({flag}){}; resume it (colonav train CONFIG --resume latest with the same --listen), then start this host again",
                    limit.as_secs_f64(),
                    why_no_session(session, opts)
                );
            }
            bail!("no learner answered at {} within {:.0} s ({flag}){}", opts.connect, limit.as_secs_f64(), why_no_session(session, opts));
        }
        if !said_waiting && started.elapsed() > Duration::from_secs(5) {
            eprintln!("waiting for the learner at {} …{}", opts.connect, why_no_session(session, opts));
            said_waiting = true;
        }
    }
}

/// Zenoh gives an unauthenticated peer no session and says nothing: when
/// this host has no session but the learner's port takes TCP connections,
/// the credentials are the likely cause (a sentence to append, else "").
fn why_no_session(session: &ZenohSession, opts: &HostOptions) -> String {
    if session.peers() > 0 {
        return String::new();
    }
    let Some(addr) = opts.connect.strip_prefix("tcp/") else { return String::new() };
    let open = std::net::ToSocketAddrs::to_socket_addrs(addr)
        .ok()
        .and_then(|mut a| a.next())
        .is_some_and(|a| std::net::TcpStream::connect_timeout(&a, Duration::from_secs(2)).is_ok());
    if !open {
        return format!("; nothing accepts connections at {addr} yet");
    }
    let creds = if opts.auth.is_on() { "the user/password of --credentials are not among the learner's" } else { "the learner requires credentials (--credentials FILE)" };
    format!("; {addr} takes TCP connections but refuses a Zenoh session: likely {creds} (runtime.cluster.credentials)")
}

/// Runs the host's actors and gateway for the run of `w` until the learner
/// stops the run or drops this host (`nonce`).
fn serve(session: &ZenohSession, opts: &HostOptions, w: Welcome, nonce: &str) -> anyhow::Result<Served> {
    let mut cfg = ExperimentConfig::from_toml_str(&w.config_toml, std::path::Path::new("(the learner's config)"))
        .context("the learner's config does not load in this build; run the same colonav build on every host")?;
    // Actors of this host are threads of this process.
    cfg.runtime.isolation = Isolation::Thread;
    std::fs::create_dir_all(&opts.work_dir).with_context(|| format!("cannot create {}", opts.work_dir.display()))?;
    colonav::checkpoint::write_atomic(&opts.work_dir.join("config.toml"), w.config_toml.as_bytes())?;
    let n = cfg.runtime.env_actors;
    let mut plan = RunPlan::new(cfg, opts.work_dir.clone(), w.start_updates, w.total_updates);
    plan.host_env_actors = opts.env_actors;
    let plan = Arc::new(plan);
    if plan.envs_per_actor != opts.envs_per_actor {
        bail!("the learner's run has {} envs per env actor, this host was started with --envs-per-actor {}", plan.envs_per_actor, opts.envs_per_actor);
    }
    let actors = w.first_actor..w.first_actor + opts.env_actors as u32;
    if actors.end as usize > n {
        bail!("the learner assigned env actors {}..{} of a run with {n}", actors.start, actors.end);
    }
    let m = plan.envs_per_actor as u32;
    eprintln!(
        "joined run {} at {}: env actors {}..{} (envs {}..{}), from update {}",
        w.run_id, opts.connect, actors.start, actors.end, actors.start * m, actors.end * m, w.start_updates
    );
    let weights = w.weights().map_err(anyhow::Error::msg)?;
    let transport: Arc<dyn Transport> = match plan.cfg.runtime.transport {
        TransportKind::Iceoryx2 => {
            remove_stale_nodes()?;
            Arc::new(IceTransport::new(&plan.prefix, n))
        }
        TransportKind::Crossbeam => Arc::new(LocalTransport::new(n as u32)),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::channel::<&'static str>();
    let (out, inn) = (Arc::new(PipeCounters::default()), Arc::new(PipeCounters::default()));
    let prefix = epoch_prefix(&w.run_id, w.epoch);

    // Inference first (it subscribes to weights), then the gateway, then the env actors.
    let inference = {
        let (plan, t, ready) = (Arc::clone(&plan), Arc::clone(&transport), ready_tx.clone());
        std::thread::Builder::new().name("inference".into()).spawn(move || {
            let ep = t.endpoint(ActorId::Inference)?;
            crate::runtime::inference::run(&plan, &*ep, &mut || {
                let _ = ready.send("inference");
            })
        })?
    };
    await_ready(&ready_rx, "inference", &inference)?;
    let net_out = {
        let (t, s, stop, ready, out, prefix) = (Arc::clone(&transport), session.clone(), Arc::clone(&stop), ready_tx.clone(), Arc::clone(&out), prefix.clone());
        std::thread::Builder::new().name("net_out".into()).spawn(move || -> anyhow::Result<()> {
            let local = t.endpoint(ActorId::NetOut)?;
            let remote = s.endpoint(&prefix);
            let mut topics = TO_LEARNER.to_vec();
            topics.push(Topic::Heartbeat);
            pipe::run("rollout host", &*local, &remote, &topics, &mut |_, _| Ok(true), &stop, &out, &[], &mut || {
                let _ = ready.send("net_out");
            })?;
            Ok(())
        })?
    };
    await_ready(&ready_rx, "net_out", &net_out)?;
    let net_in = {
        let (t, s, stop, ready, inn, prefix) = (Arc::clone(&transport), session.clone(), Arc::clone(&stop), ready_tx.clone(), Arc::clone(&inn), prefix.clone());
        std::thread::Builder::new().name("net_in".into()).spawn(move || -> anyhow::Result<()> {
            let local = t.endpoint(ActorId::NetIn)?;
            let remote = s.endpoint(&prefix);
            // The weights the learner had when this host joined go first; newer ones follow on the topic.
            let first = [(Topic::Weights, weights)];
            pipe::run("rollout host", &remote, &*local, &TO_HOSTS, &mut learner_message_refusal, &stop, &inn, &first, &mut || {
                let _ = ready.send("net_in");
            })?;
            Ok(())
        })?
    };
    await_ready(&ready_rx, "net_in", &net_in)?;

    let mut envs: Vec<(u32, JoinHandle<anyhow::Result<()>>)> = Vec::new();
    let mut snapshots = w.snapshots.clone().map(|v| v.into_iter());
    for k in actors.clone() {
        let restore = snapshots.as_mut().and_then(Iterator::next);
        let spec = EnvActorSpec { actor: k, start_rollout: w.start_updates, restore, generation: 0, fault_at_rollout: None, fault_mode: FaultMode::Panic };
        let (plan, t) = (Arc::clone(&plan), Arc::clone(&transport));
        let h = std::thread::Builder::new().name(format!("env{k}")).spawn(move || {
            let ep = t.endpoint(ActorId::Env(k))?;
            env_actor::run(&plan, spec, &*ep, &mut || {})
        })?;
        envs.push((k, h));
    }

    // Watch: env actors end on the learner's Stop, and its last beats say how
    // its process ends; a silent learner ends this stint too.
    // The watch's own Control publisher exists from the start (a publisher
    // created at the moment of need may reach nobody with its first send).
    let watch_ep = transport.endpoint(ActorId::Supervisor)?;
    let mut control = watch_ep.publisher(Topic::Control, 16)?;
    let beat_ep = session.endpoint(&run_prefix(&w.run_id));
    let mut beats = beat_ep.subscriber_on("beat")?;
    let mut last_beat = Instant::now();
    let timeout = Duration::from_secs_f32(plan.cfg.runtime.heartbeat_timeout_s);
    let mut failure: Option<String> = None;
    let mut dropped = None;
    let mut lost_learner = None;
    let mut inference_done: Option<Instant> = None;
    let mut ended: Option<RunEnd> = None;
    let mut envs_done: Option<Instant> = None;
    loop {
        std::thread::sleep(Duration::from_millis(100));
        while let Some(msg) = beats.recv_bytes()? {
            last_beat = Instant::now();
            match serde_json::from_slice::<Beat>(&msg) {
                Ok(Beat { epoch, end: Some(end), .. }) if epoch == w.epoch => ended = Some(end),
                Ok(b) if b.keeps(nonce, w.epoch, w.beat_seq) => {}
                Ok(b) if b.epoch != w.epoch => dropped = Some("the learner rolled the run back to its last checkpoint (a rollout host was lost)".to_string()),
                Ok(_) => dropped = Some("the learner dropped this host from the run".to_string()),
                Err(_) => {}
            }
        }
        if dropped.is_some() || ended.is_some() {
            break;
        }
        if last_beat.elapsed() > timeout {
            lost_learner = Some(format!(
                "lost the learner at {}: no beat for {:.0} s (runtime.heartbeat_timeout_s); stopped this host's env actors",
                opts.connect,
                timeout.as_secs_f64()
            ));
            break;
        }
        if envs.iter().all(|(_, h)| h.is_finished()) {
            // They end on the learner's Stop; its next beat says how the run
            // ended. None within the heartbeat timeout: the learner went away
            // without saying (or the env actors failed: reported below).
            if envs_done.get_or_insert_with(Instant::now).elapsed() > timeout {
                break;
            }
            continue;
        }
        if net_in.is_finished() || net_out.is_finished() {
            failure = Some("a gateway thread of this host ended early".into());
            break;
        }
        // Inference ends on the learner's Stop like the env actors; alone, it failed.
        if inference.is_finished() && *inference_done.get_or_insert_with(Instant::now) + Duration::from_secs(10) < Instant::now() {
            failure = Some("the inference actor of this host ended while its env actors still run".into());
            break;
        }
    }
    if lost_learner.is_some() {
        dropped = lost_learner.clone();
    }
    let stop_here = failure.is_some() || dropped.is_some() || ended.is_some();
    if stop_here {
        // Stop the local actors ourselves.
        control.send_bytes(&[crate::runtime::wire::Control::Stop.to_byte()])?;
    }
    // Env actors end on Stop; one still starting up (building its envs)
    // subscribes later and would miss a single Stop, so repeat it.
    if stop_here {
        while !envs.iter().all(|(_, h)| h.is_finished()) {
            control.send_bytes(&[crate::runtime::wire::Control::Stop.to_byte()])?;
            std::thread::sleep(Duration::from_millis(200));
        }
    }
    let mut errors = Vec::new();
    for (k, h) in envs {
        match h.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => errors.push(format!("env actor {k}: {e:#}")),
            Err(_) => errors.push(format!("env actor {k} panicked")),
        }
    }
    // Let net_out send the last fragments and statistics, then stop the gateway.
    std::thread::sleep(Duration::from_millis(300));
    stop.store(true, Ordering::SeqCst);
    // Inference stops on the same Stop; repeat it for a while in case it missed it.
    let t0 = Instant::now();
    while !inference.is_finished() && t0.elapsed() < Duration::from_secs(10) {
        control.send_bytes(&[crate::runtime::wire::Control::Stop.to_byte()])?;
        std::thread::sleep(Duration::from_millis(200));
    }
    if !inference.is_finished() {
        errors.push("the inference actor did not stop within 10 s".into());
    }
    let mut threads = vec![("net_out", net_out), ("net_in", net_in)];
    if inference.is_finished() {
        threads.push(("inference", inference));
    }
    for (name, h) in threads {
        match h.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => errors.push(format!("{name}: {e:#}")),
            Err(_) => errors.push(format!("{name} panicked")),
        }
    }
    if let Some(f) = failure {
        bail!("{f}");
    }
    if !errors.is_empty() {
        bail!("{}", errors.join("; "));
    }
    let load = |c: &PipeCounters| (c.forwarded.load(Ordering::SeqCst), c.bytes.load(Ordering::SeqCst));
    let summary = HostSummary {
        run_id: w.run_id,
        actors,
        sent: load(&out),
        received: load(&inn),
        joins: 1,
        sent_fragment_bytes: out.fragment_bytes.load(Ordering::SeqCst),
    };
    Ok(match (lost_learner, dropped, ended) {
        (Some(why), ..) => Served::LostLearner(why, summary),
        (None, Some(why), _) => Served::Dropped(why, summary),
        (None, None, Some(end)) if end.resumable() => Served::Stopped(end, summary),
        (None, None, Some(end)) => {
            eprintln!("{}", end.host_line(&opts.connect, opts.rejoin_timeout.as_secs_f64()));
            Served::Done(summary)
        }
        (None, None, None) => {
            Served::LostLearner(format!("the learner at {} stopped this host's env actors without saying how its run ended", opts.connect), summary)
        }
    })
}

/// What the host accepts from the learner: weights that decode, known control messages.
fn learner_message_refusal(topic: Topic, msg: &[u8]) -> Result<bool, String> {
    match topic {
        Topic::Weights if msg.len() >= 8 => colonav::ppo::PolicyWeights::from_bytes(&msg[8..]).map(|_| true).map_err(|e| format!("weights do not decode: {e}")),
        Topic::Weights => Err(format!("weights message of {} bytes", msg.len())),
        Topic::Control if msg.len() == 1 && crate::runtime::wire::Control::from_bytes(msg).is_some() => Ok(true),
        Topic::Control => Err("unknown control message".into()),
        other => Err(format!("topic {} does not come from the learner", other.name())),
    }
}

fn await_ready(rx: &mpsc::Receiver<&'static str>, who: &'static str, h: &JoinHandle<anyhow::Result<()>>) -> anyhow::Result<()> {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(w) if w == who => return Ok(()),
            Ok(_) => {}
            Err(_) if h.is_finished() => bail!("the {who} thread ended during start-up"),
            Err(_) if Instant::now() > deadline => bail!("the {who} thread did not start within 120 s"),
            Err(_) => {}
        }
    }
}

fn hostname() -> String {
    std::fs::read_to_string("/etc/hostname").map(|s| s.trim().to_string()).ok().filter(|s| !s.is_empty()).unwrap_or_else(|| "host".into())
}
