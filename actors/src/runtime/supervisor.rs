//! The supervisor: starts the logger, inference and learner actors as
//! threads and the env actors as threads or child processes of this binary
//! (`runtime.isolation`), watches them (thread exits, process exits,
//! heartbeats), restarts a dead env actor where the learner needs it, turns
//! Ctrl-C / SIGTERM into a drain (finish the rollout, checkpoint, stop) and
//! SIGUSR1 into a checkpoint at the next rollout, and
//! shuts everything down cleanly. Its event loop is a single-threaded tokio
//! runtime: signals, child processes and the watch timer in one `select!`.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use colonav::checkpoint::{CheckpointDir, Counters};
use colonav::config::{Isolation, OnHostLoss, TransportKind};
use colonav::ppo::PpoLearner;

use super::RunPlan;
use super::cluster::gateway::{ClusterLink, Gateway, GatewayStatus};
use super::cluster::join::RunEnd;
use super::env_actor::{self, EnvActorSpec, EnvSnapshot, FaultMode};
use super::learner::{self, LearnerOutcome, LearnerProgress};
use super::logger::{self, LoggerSummary};
use super::transport::ice::{IceTransport, remove_stale_nodes};
use super::transport::local::LocalTransport;
use super::transport::{ActorId, Topic, Transport};
use super::wire::{Control, Heartbeat};

/// Fault injection: env actor `actor` dies when it reaches rollout `rollout` (once).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fault {
    /// Which env actor.
    pub actor: u32,
    /// At which rollout.
    pub rollout: u64,
}

/// How to supervise a run.
#[derive(Debug, Clone, Default)]
pub struct SupervisorOptions {
    /// No progress bar; log lines instead.
    pub quiet: bool,
    /// Kill one env actor once (tests, `colonav bench`).
    pub fault: Option<Fault>,
    /// The binary to start env actor processes from (default: this one).
    pub exe: Option<PathBuf>,
    /// Drain (checkpoint and stop) after this long (soak runs).
    pub stop_after: Option<Duration>,
    /// Append `seconds,rss_mib` of this process (and env actor processes) every 10 s here.
    pub memory_log: Option<PathBuf>,
    /// Faults on a timer (soak runs).
    pub chaos: Option<Chaos>,
    /// The learner's Zenoh session for rollout hosts (`runtime.cluster.listen`);
    /// opened here without authentication when unset.
    pub cluster: Option<ClusterLink>,
}

/// Faults injected on a timer by the supervisor (`colonav bench --soak-minutes`):
/// each is the real thing, not a simulation, and is appended to `log` as
/// `seconds,event,detail`.
#[derive(Debug, Clone, Default)]
pub struct Chaos {
    /// `SIGKILL` to one env actor process (round robin) this often; needs
    /// `runtime.isolation = "process"`.
    pub kill_env_every: Option<Duration>,
    /// `SIGUSR1` to this process (a checkpoint at the next rollout) this often.
    pub usr1_every: Option<Duration>,
    /// The fault log (CSV).
    pub log: Option<PathBuf>,
}

/// Resident set size of process `pid` in MiB (Linux `/proc`), 0 if unknown.
pub fn rss_mib(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/statm"))
        .ok()
        .and_then(|s| s.split_whitespace().nth(1).and_then(|v| v.parse::<f64>().ok()))
        .map_or(0.0, |pages| pages * 4096.0 / (1024.0 * 1024.0))
}

/// Where the run starts from.
pub struct RunStart {
    /// The learner (fresh or restored).
    pub learner: PpoLearner,
    /// Counters so far.
    pub counters: Counters,
    /// The recent-episode window (restored on resume).
    pub recent: colonav::train::RecentEpisodes,
    /// Every env's state, when resuming.
    pub snapshots: Option<Vec<EnvSnapshot>>,
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// The learner's result.
    pub outcome: LearnerOutcome,
    /// The logger's observations.
    pub log: LoggerSummary,
    /// Env actor restarts.
    pub restarts: u32,
    /// Wall time, s.
    pub wall_s: f64,
    /// Set when the run stopped for a rollback after a rollout host was lost
    /// (`on_host_loss = "wait"`): what happened, as one line. The caller
    /// starts it again from its last checkpoint.
    pub host_lost: Option<String>,
}

enum EnvHandle {
    Thread(JoinHandle<anyhow::Result<()>>),
    Process(tokio::process::Child),
    Done,
}

/// Runs a training run to its end (or a drain); see the module docs.
pub fn run(plan: RunPlan, start: RunStart, ckpts: CheckpointDir, opts: SupervisorOptions) -> anyhow::Result<RunSummary> {
    let started = Instant::now();
    let plan = Arc::new(plan);
    let rt = &plan.cfg.runtime;
    // `n` env actors in the run's global order; the first `local` run here,
    // the rest on rollout hosts (`runtime.cluster`).
    let n = rt.env_actors;
    let local = rt.cluster.local_actors(n);
    let transport: Arc<dyn Transport> = match rt.transport {
        TransportKind::Iceoryx2 => {
            let stale = remove_stale_nodes()?;
            if stale > 0 && !opts.quiet {
                eprintln!("removed the shared-memory resources of {stale} dead iceoryx2 node(s)");
            }
            Arc::new(IceTransport::new(&plan.prefix, n))
        }
        TransportKind::Crossbeam => Arc::new(LocalTransport::new(n as u32)),
    };
    if rt.isolation == Isolation::Process && rt.transport != TransportKind::Iceoryx2 {
        bail!("runtime.isolation = \"process\" needs runtime.transport = \"iceoryx2\"");
    }

    let (ready_tx, ready_rx) = mpsc::channel::<ActorId>();
    let spawn = |name: &str, f: Box<dyn FnOnce() -> anyhow::Result<()> + Send>| -> anyhow::Result<JoinHandle<anyhow::Result<()>>> {
        std::thread::Builder::new().name(name.into()).spawn(f).with_context(|| format!("cannot start the {name} thread"))
    };

    // Logger, inference, learner: each is up (ports created) before the next starts.
    let (log_tx, log_rx) = mpsc::channel::<LoggerSummary>();
    let logger_handle = {
        let (plan, t, ready) = (Arc::clone(&plan), Arc::clone(&transport), ready_tx.clone());
        let quiet = opts.quiet;
        spawn(
            "logger",
            Box::new(move || {
                let ep = t.endpoint(ActorId::Logger)?;
                let sum = logger::run(&plan, &*ep, quiet, &mut || {
                    let _ = ready.send(ActorId::Logger);
                })?;
                let _ = log_tx.send(sum);
                Ok(())
            }),
        )?
    };
    await_ready(&ready_rx, ActorId::Logger, &logger_handle)?;
    let inference_handle = {
        let (plan, t, ready) = (Arc::clone(&plan), Arc::clone(&transport), ready_tx.clone());
        spawn(
            "inference",
            Box::new(move || {
                let ep = t.endpoint(ActorId::Inference)?;
                super::inference::run(&plan, &*ep, &mut || {
                    let _ = ready.send(ActorId::Inference);
                })
            }),
        )?
    };
    await_ready(&ready_rx, ActorId::Inference, &inference_handle)?;
    // Env states on resume: the local actors' go to them, the remote ones' to the gateway.
    let m = plan.envs_per_actor;
    let mut snapshots: Vec<Option<Vec<EnvSnapshot>>> = match start.snapshots {
        Some(all) => all.chunks(m).map(|c| Some(c.to_vec())).collect(),
        None => vec![None; n],
    };
    let progress = LearnerProgress::new(start.learner.updates(), n);
    {
        // Env states the run starts from (resume): what a checkpoint holds for an env actor dropped before it reports states.
        let mut parked = progress.parked.lock().expect("parked lock");
        for (k, s) in snapshots.iter().enumerate() {
            parked[k] = s.as_ref().map(|s| serde_json::to_vec(s)).transpose()?;
        }
    }
    // The gateway subscribes to the weights before the learner publishes its first.
    let mut own_link = None;
    let gateway = match &rt.cluster.listen {
        Some(listen) => {
            let link = match &opts.cluster {
                Some(l) => l.clone(),
                None => own_link.insert(ClusterLink::listen(listen, &super::cluster::auth::Auth::None)?).clone(),
            };
            let remote: Vec<Option<Vec<EnvSnapshot>>> = (0..n).map(|k| if k >= local { snapshots[k].take() } else { None }).collect();
            let gw = Gateway::start(&plan, &transport, &link, local, remote, &progress)?;
            eprintln!(
                "listening on {listen} for rollout hosts (run id {}): env actors {local}..{n} of {n} run there; start them with `colonav rollout-host --connect tcp/<this host>:<port> --env-actors {} --envs-per-actor {m}`",
                gw.run_id,
                n - local
            );
            Some(gw)
        }
        None => None,
    };
    let (out_tx, out_rx) = mpsc::channel::<LearnerOutcome>();
    let learner_handle = {
        let (plan, t, ready, progress) = (Arc::clone(&plan), Arc::clone(&transport), ready_tx.clone(), Arc::clone(&progress));
        let (l, counters, recent) = (start.learner, start.counters, start.recent);
        spawn(
            "learner",
            Box::new(move || {
                let ep = t.endpoint(ActorId::Learner)?;
                let out = learner::run(&plan, l, counters, recent, &ckpts, &progress, &*ep, &mut || {
                    let _ = ready.send(ActorId::Learner);
                })?;
                let _ = out_tx.send(out);
                Ok(())
            }),
        )?
    };
    await_ready(&ready_rx, ActorId::Learner, &learner_handle)?;
    // `train.video_every`: the video actor (weights in, GIF files out).
    let video_handle = if plan.cfg.train.video_every > 0 {
        let (plan, t, ready) = (Arc::clone(&plan), Arc::clone(&transport), ready_tx.clone());
        let h = spawn(
            "video",
            Box::new(move || {
                let ep = t.endpoint(ActorId::Video)?;
                super::video::run(&plan, &*ep, &mut || {
                    let _ = ready.send(ActorId::Video);
                })
            }),
        )?;
        await_ready(&ready_rx, ActorId::Video, &h)?;
        Some(h)
    } else {
        None
    };

    let ep = transport.endpoint(ActorId::Supervisor)?;
    let mut control = ep.publisher(Topic::Control, 16)?;
    let mut heartbeats = ep.subscriber(Topic::Heartbeat, 8 * n + 8)?;
    // What happened to the run's hosts goes to the logger: the progress line, the log, run.mcap.
    let mut notes = ep.publisher(Topic::Stats, 8192)?;
    let mut host_lost: Option<String> = None;

    // Env actors (the local ones).
    let mut generations = vec![0u32; n];
    let mut fault = opts.fault;
    let start_rollout = plan.start_updates;
    let rt_runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().context("cannot start the supervisor's event loop")?;
    let _guard = rt_runtime.enter();
    let mut envs: Vec<EnvHandle> = Vec::with_capacity(local);
    for k in 0..local {
        let f = fault.filter(|f| f.actor as usize == k);
        envs.push(start_env(&plan, &transport, &opts, k, start_rollout, snapshots[k].take(), 0, f.map(|f| f.rollout))?);
    }
    let mut last_beat: Vec<Instant> = vec![Instant::now(); n];
    let timeout = Duration::from_secs_f32(rt.heartbeat_timeout_s);
    let mut restarts = 0u32;
    let mut draining = false;
    // Remote env actors currently lost (no heartbeat within the timeout), and when waiting for hosts was last said.
    let mut lost: Vec<Option<(bool, Instant)>> = vec![None; n];
    let mut last_wait_note = Instant::now();

    let result: anyhow::Result<()> = rt_runtime.block_on(async {
        let mut sigint = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())?;
        let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        let mut sigusr1 = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::user_defined1())?;
        let mut tick = tokio::time::interval(Duration::from_millis(100));
        let mut last_mem = Instant::now() - Duration::from_secs(60);
        let (mut last_kill, mut last_usr1, mut kills) = (Instant::now(), Instant::now(), 0usize);
        let chaos_log = |event: &str, detail: String| -> std::io::Result<()> {
            if let Some(path) = opts.chaos.as_ref().and_then(|c| c.log.as_ref()) {
                use std::io::Write;
                let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
                writeln!(f, "{:.1},{event},{detail}", started.elapsed().as_secs_f64())?;
            }
            Ok(())
        };
        loop {
            if let Some(c) = &opts.chaos {
                if c.kill_env_every.is_some_and(|d| last_kill.elapsed() >= d) && !draining {
                    last_kill = Instant::now();
                    let k = kills % local.max(1);
                    kills += 1;
                    if let EnvHandle::Process(child) = &mut envs[k] {
                        let pid = child.id().unwrap_or(0);
                        let _ = child.start_kill();
                        chaos_log("kill_env_actor", format!("actor {k} pid {pid}"))?;
                    }
                }
                if c.usr1_every.is_some_and(|d| last_usr1.elapsed() >= d) && !draining {
                    last_usr1 = Instant::now();
                    // SAFETY: kill(2) on our own pid with a signal tokio handles.
                    unsafe { libc::kill(libc::getpid(), libc::SIGUSR1) };
                    chaos_log("sigusr1", String::new())?;
                }
            }
            if let Some(path) = &opts.memory_log {
                if last_mem.elapsed() >= Duration::from_secs(10) {
                    last_mem = Instant::now();
                    let children: f64 = envs
                        .iter()
                        .filter_map(|h| match h {
                            EnvHandle::Process(c) => c.id(),
                            _ => None,
                        })
                        .map(rss_mib)
                        .sum();
                    use std::io::Write;
                    let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
                    writeln!(f, "{:.1},{:.1},{:.1}", started.elapsed().as_secs_f64(), rss_mib(std::process::id()), children)?;
                }
            }
            if !draining && opts.stop_after.is_some_and(|d| started.elapsed() >= d) {
                control.send_bytes(&[Control::Drain.to_byte()])?;
                draining = true;
            }
            let signal = tokio::select! {
                _ = sigint.recv() => true,
                _ = sigterm.recv() => true,
                _ = sigusr1.recv() => {
                    // `kill -USR1 <pid>`: checkpoint at the next rollout, keep training.
                    control.send_bytes(&[Control::CheckpointNow.to_byte()])?;
                    false
                }
                _ = tick.tick() => false,
            };
            if signal {
                if draining {
                    eprintln!("second interrupt: stopping now; the last scheduled checkpoint is kept");
                    control.send_bytes(&[Control::Stop.to_byte()])?;
                    return Ok(());
                }
                eprintln!("interrupt: finishing the current rollout and writing a checkpoint (Ctrl-C again to stop at once)");
                control.send_bytes(&[Control::Drain.to_byte()])?;
                draining = true;
            }
            while let Some(msg) = heartbeats.recv_bytes()? {
                if let Some(hb) = Heartbeat::from_bytes(&msg).filter(|h| (h.actor as usize) < n) {
                    last_beat[hb.actor as usize] = Instant::now();
                }
            }
            if learner_handle.is_finished() || inference_handle.is_finished() || logger_handle.is_finished() {
                return Ok(());
            }
            if let Some(gw) = &gateway {
                if gw.failed() {
                    control.send_bytes(&[Control::Stop.to_byte()])?;
                    bail!("the rollout-host gateway ended; stopping the run");
                }
                for (host, actors) in watch_hosts(&gw.status, &gw.listen, &mut last_beat, &mut lost, local, timeout, &mut last_wait_note, &mut |m| note(&mut *notes, m)) {
                    if draining {
                        note(&mut *notes, &format!("rollout host {host} lost while draining: env actors {}..{}; stop with a second Ctrl-C (the last checkpoint is kept)", actors.start, actors.end));
                        continue;
                    }
                    let t = timeout.as_secs_f32();
                    match plan.cfg.runtime.cluster.on_host_loss {
                        OnHostLoss::Wait => {
                            let line = format!(
                                "rollout host {host} lost: env actors {}..{} sent no heartbeat for {t:.0} s; rolling the run back to its last checkpoint and waiting for rollout hosts (start one again with the same --connect; on_host_loss = \"wait\")",
                                actors.start, actors.end
                            );
                            note(&mut *notes, &line);
                            // Every host stops and joins the next epoch; this epoch's actors stop.
                            gw.drop_all_hosts();
                            control.send_bytes(&[Control::Stop.to_byte()])?;
                            host_lost = Some(line);
                            return Ok(());
                        }
                        OnHostLoss::Continue => {
                            gw.status.drop_host_of(actors.start);
                            // Watched again from the next host that takes them over.
                            for k in actors.clone() {
                                lost[k as usize] = None;
                            }
                            let left = {
                                let mut members = progress.members.lock().expect("members lock");
                                for k in actors.clone() {
                                    members.lost[k as usize] = true;
                                }
                                members.in_run()
                            };
                            note(&mut *notes, &format!(
                                "rollout host {host} lost: env actors {}..{} sent no heartbeat for {t:.0} s; continuing with {left} of {n} env actors (on_host_loss = \"continue\"); a rollout host that joins takes them over",
                                actors.start, actors.end
                            ));
                        }
                    }
                }
            }
            for k in 0..local {
                let dead = match &mut envs[k] {
                    EnvHandle::Thread(h) if h.is_finished() => Some("thread ended".to_string()),
                    EnvHandle::Process(c) => match c.try_wait()? {
                        Some(status) => Some(format!("process exited with {status}")),
                        None if last_beat[k].elapsed() > timeout => {
                            let _ = c.start_kill();
                            Some(format!("no heartbeat for {:.0} s; killed", timeout.as_secs_f32()))
                        }
                        None => None,
                    },
                    EnvHandle::Thread(_) if last_beat[k].elapsed() > timeout => {
                        bail!("env actor {k} (thread) sent no heartbeat for {:.0} s", timeout.as_secs_f32())
                    }
                    _ => None,
                };
                let Some(reason) = dead else { continue };
                let why = match std::mem::replace(&mut envs[k], EnvHandle::Done) {
                    EnvHandle::Thread(h) => match h.join() {
                        Ok(Ok(())) => {
                            // A clean exit: it saw Stop.
                            continue;
                        }
                        Ok(Err(e)) => format!("{reason}: {e:#}"),
                        Err(p) => format!("{reason}: panicked: {}", panic_message(&p)),
                    },
                    _ => reason,
                };
                if restarts >= plan.cfg.runtime.max_restarts {
                    control.send_bytes(&[Control::Stop.to_byte()])?;
                    bail!("env actor {k} died ({why}) and runtime.max_restarts = {} restarts are used up", plan.cfg.runtime.max_restarts);
                }
                restarts += 1;
                generations[k] += 1;
                if plan.cfg.runtime.transport == TransportKind::Iceoryx2 {
                    remove_stale_nodes()?;
                }
                let r = progress.restart_rollout(k);
                eprintln!("env actor {k} died ({why}); restarting it at rollout {r} with fresh envs (restart {restarts})");
                if fault.is_some_and(|f| f.actor as usize == k) {
                    fault = None;
                }
                envs[k] = start_env(&plan, &transport, &opts, k, r, None, generations[k], None)?;
                last_beat[k] = Instant::now();
            }
        }
    });

    // Shutdown: the learner sent Stop (or we do now); everyone exits on it.
    let learner_result = learner_handle.join();
    control.send_bytes(&[Control::Stop.to_byte()])?;
    let inference_result = inference_handle.join();
    let logger_result = logger_handle.join();
    let video_result = video_handle.map(JoinHandle::join);
    let outcome = out_rx.try_recv().ok();
    if let Some(gw) = gateway.as_ref().filter(|_| host_lost.is_none()) {
        // The hosts of a finished run exit; after any other end they wait for a resume.
        let end = match (&result, &learner_result, &outcome) {
            (Ok(()), Ok(Ok(())), Some(o)) if !o.interrupted => RunEnd::Finished { updates: o.updates },
            (Ok(()), Ok(Ok(())), Some(o)) => RunEnd::Stopped { updates: o.updates, checkpoint: o.checkpoint_updates },
            _ => RunEnd::Failed,
        };
        gw.announce_end(end);
    }
    let gateway_result = gateway.map(Gateway::stop);
    // An env actor thread still building its envs subscribes to Control
    // later and would miss one Stop: repeat it until every thread ended.
    let t0 = Instant::now();
    while envs.iter().any(|h| matches!(h, EnvHandle::Thread(h) if !h.is_finished())) && t0.elapsed() < Duration::from_secs(120) {
        control.send_bytes(&[Control::Stop.to_byte()])?;
        std::thread::sleep(Duration::from_millis(200));
    }
    for (k, h) in envs.into_iter().enumerate() {
        match h {
            EnvHandle::Thread(h) => match h.join() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => eprintln!("env actor {k}: {e:#}"),
                Err(p) => eprintln!("env actor {k} panicked: {}", panic_message(&p)),
            },
            EnvHandle::Process(mut c) => {
                let status = rt_runtime.block_on(async { tokio::time::timeout(Duration::from_secs(10), c.wait()).await });
                if status.is_err() {
                    let _ = rt_runtime.block_on(c.kill());
                }
            }
            EnvHandle::Done => {}
        }
    }
    result?;
    joined("learner", learner_result)?;
    joined("inference", inference_result)?;
    joined("logger", logger_result)?;
    if let Some(r) = video_result {
        joined("video", r)?;
    }
    if let Some(r) = gateway_result {
        r.context("rollout-host gateway")?;
    }
    if let Some(l) = own_link {
        l.close();
    }
    let outcome = outcome.context("the learner ended without a result")?;
    let log = log_rx.try_recv().unwrap_or_default();
    Ok(RunSummary { outcome, log, restarts, wall_s: started.elapsed().as_secs_f64(), host_lost })
}

/// Sends `line` to the logger, which prints it (above the progress bar) and
/// logs it; a note that cannot be sent is printed here.
fn note(notes: &mut dyn super::transport::Publisher, line: &str) {
    let msg = serde_json::json!({"kind": "note", "text": line}).to_string();
    if notes.send_bytes(msg.as_bytes()).is_err() {
        eprintln!("{line}");
    }
}

/// Says once when the env actors of a joined rollout host fall silent for
/// `timeout` (and when they are back), and every 10 s which env actors no
/// host has joined for yet. Returns the hosts newly lost (name and env
/// actors), each once; the caller decides what the run does
/// (`runtime.cluster.on_host_loss`).
fn watch_hosts(
    status: &GatewayStatus,
    listen: &str,
    last_beat: &mut [Instant],
    lost: &mut [Option<(bool, Instant)>],
    local: usize,
    timeout: Duration,
    last_note: &mut Instant,
    say: &mut dyn FnMut(&str),
) -> Vec<(String, std::ops::Range<u32>)> {
    let unassigned = *status.unassigned.lock().expect("gateway lock");
    if unassigned > 0 && last_note.elapsed() >= Duration::from_secs(10) {
        say(&format!("waiting for rollout hosts on {listen}: {unassigned} env actor(s) of the run have no host yet"));
        *last_note = Instant::now();
    }
    let joined = status.remote_joined.lock().expect("gateway lock").clone();
    let mut newly_lost: Vec<(String, std::ops::Range<u32>)> = Vec::new();
    for k in local..last_beat.len() {
        if !joined[k] {
            // Dropped or never joined: watched again from its next join.
            lost[k] = None;
            continue;
        }
        let Some((was_lost, joined_at)) = lost[k] else {
            // Just joined: its heartbeats count from now.
            last_beat[k] = Instant::now();
            lost[k] = Some((false, Instant::now()));
            continue;
        };
        // Before its first heartbeat a host is starting up (its colon, its
        // inference actor): allow it a minute at least.
        let silent = if last_beat[k] > joined_at { last_beat[k].elapsed() > timeout } else { joined_at.elapsed() > timeout.max(Duration::from_secs(60)) };
        if silent != was_lost {
            // Not listed yet (the join thread marks an env actor joined just
            // before it lists its host): decided again at the next tick, so a
            // change is never recorded without being reported.
            let Some(h) = status.host_of(k as u32) else { continue };
            lost[k] = Some((silent, joined_at));
            if silent {
                if !newly_lost.iter().any(|(_, a)| a.contains(&(k as u32))) {
                    newly_lost.push((h.host, h.actors));
                }
            } else {
                say(&format!("rollout host {} is back: env actor {k} sends heartbeats again", h.host));
            }
        }
    }
    newly_lost
}

fn joined(name: &str, r: std::thread::Result<anyhow::Result<()>>) -> anyhow::Result<()> {
    match r {
        Ok(r) => r.with_context(|| format!("{name} actor")),
        Err(p) => bail!("{name} actor panicked: {}", panic_message(&p)),
    }
}

fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_else(|| "unknown panic".into())
}

/// Waits until `who` has created its ports, or reports why its thread ended.
fn await_ready(rx: &mpsc::Receiver<ActorId>, who: ActorId, handle: &JoinHandle<anyhow::Result<()>>) -> anyhow::Result<()> {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(a) if a == who => return Ok(()),
            Ok(_) => {}
            Err(_) if handle.is_finished() => bail!("the {who} actor ended during start-up"),
            Err(_) if Instant::now() > deadline => bail!("the {who} actor did not start within 120 s"),
            Err(_) => {}
        }
    }
}

/// Starts env actor `k` as a thread or child process.
#[allow(clippy::too_many_arguments)]
fn start_env(
    plan: &Arc<RunPlan>,
    transport: &Arc<dyn Transport>,
    opts: &SupervisorOptions,
    k: usize,
    start_rollout: u64,
    restore: Option<Vec<EnvSnapshot>>,
    generation: u32,
    fault_at_rollout: Option<u64>,
) -> anyhow::Result<EnvHandle> {
    match plan.cfg.runtime.isolation {
        Isolation::Thread => {
            let spec = EnvActorSpec { actor: k as u32, start_rollout, restore, generation, fault_at_rollout, fault_mode: FaultMode::Panic };
            let (plan, t) = (Arc::clone(plan), Arc::clone(transport));
            let h = std::thread::Builder::new().name(format!("env{k}")).spawn(move || {
                let ep = t.endpoint(ActorId::Env(k as u32))?;
                env_actor::run(&plan, spec, &*ep, &mut || {})
            })?;
            Ok(EnvHandle::Thread(h))
        }
        Isolation::Process => {
            let exe = match &opts.exe {
                Some(p) => p.clone(),
                None => std::env::current_exe().context("cannot find this binary to start env actor processes")?,
            };
            let mut cmd = tokio::process::Command::new(exe);
            cmd.arg("actor-env")
                .arg("--run-dir")
                .arg(&plan.run_dir)
                .args(["--prefix", &plan.prefix])
                .args(["--actor", &k.to_string()])
                .args(["--start-rollout", &start_rollout.to_string()])
                .args(["--total-updates", &plan.total_updates.to_string()])
                .args(["--generation", &generation.to_string()])
                .kill_on_drop(true);
            if let Some(r) = fault_at_rollout {
                cmd.args(["--fault-at-rollout", &r.to_string()]);
            }
            if let Some(states) = restore {
                let dir = plan.run_dir.join("actors");
                std::fs::create_dir_all(&dir)?;
                let path = dir.join(format!("env{k}.restore.json"));
                colonav::checkpoint::write_atomic(&path, &serde_json::to_vec(&states)?)?;
                cmd.arg("--restore").arg(path);
            }
            let child = cmd.spawn().context("cannot start an env actor process")?;
            Ok(EnvHandle::Process(child))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::cluster::gateway::JoinedHost;

    /// One env actor on the learner's host (0) and one on a rollout host (1),
    /// heartbeat timeout 250 ms.
    struct Watch {
        status: GatewayStatus,
        last_beat: Vec<Instant>,
        lost: Vec<Option<(bool, Instant)>>,
        last_note: Instant,
        said: Vec<String>,
    }

    const TIMEOUT: Duration = Duration::from_millis(250);

    impl Watch {
        fn new() -> Self {
            Self { status: GatewayStatus::new(2, 1), last_beat: vec![Instant::now(); 2], lost: vec![None; 2], last_note: Instant::now(), said: Vec::new() }
        }

        fn tick(&mut self) -> Vec<(String, std::ops::Range<u32>)> {
            let said = &mut self.said;
            watch_hosts(&self.status, "tcp/127.0.0.1:1", &mut self.last_beat, &mut self.lost, 1, TIMEOUT, &mut self.last_note, &mut |m| said.push(m.to_string()))
        }

        /// Host `b` joins with env actor 1 (`listed`: as the join thread
        /// does it, else marked joined but not listed yet), is seen by a
        /// tick, and sends its first heartbeat.
        fn beating(listed: bool) -> Self {
            let mut w = Self::new();
            if listed {
                w.status.assign(host_b());
            } else {
                w.status.remote_joined.lock().unwrap()[1] = true;
            }
            assert!(w.tick().is_empty(), "just joined");
            std::thread::sleep(Duration::from_millis(2));
            w.last_beat[1] = Instant::now();
            w
        }
    }

    fn host_b() -> JoinedHost {
        JoinedHost { host: "b".into(), nonce: "n".into(), actors: 1..2 }
    }

    /// A host falls silent for the timeout: reported lost once; its
    /// heartbeats again: reported back once.
    #[test]
    fn a_silent_host_is_lost_once_and_back_once() {
        let mut w = Watch::beating(true);
        assert!(w.tick().is_empty());
        std::thread::sleep(TIMEOUT + Duration::from_millis(10));
        let lost = w.tick();
        assert_eq!(lost.len(), 1, "{lost:?}");
        assert_eq!((lost[0].0.as_str(), lost[0].1.clone()), ("b", 1..2));
        assert!(w.tick().is_empty(), "reported twice");
        w.last_beat[1] = Instant::now();
        assert!(w.tick().is_empty());
        assert_eq!(w.said, ["rollout host b is back: env actor 1 sends heartbeats again"]);
    }

    /// An env actor marked joined before its host is listed, silent past the
    /// timeout, is reported as soon as the host is listed — not never.
    #[test]
    fn a_loss_seen_before_the_host_is_listed_is_reported_once_it_is() {
        let mut w = Watch::beating(false);
        std::thread::sleep(TIMEOUT + Duration::from_millis(10));
        assert!(w.tick().is_empty(), "no host to name yet");
        w.status.hosts.lock().unwrap().push(host_b());
        let lost = w.tick();
        assert_eq!(lost.len(), 1, "the loss was never reported: {lost:?}");
        assert!(w.tick().is_empty(), "reported twice");
    }
}
