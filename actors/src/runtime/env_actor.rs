//! The env actor: `M` navigation tasks, stepped in two halves so one half
//! steps (physics + render) while the other waits for inference.
//!
//! Per env and step: the reply to its last frame gives the target `c_t`, the
//! observation `o_t`, `μ(o_t)`, `log σ` and `V(o_t)`; the actor samples
//! `a_t = μ + σ·ξ` from the env's own generator, advances the task, renders
//! the frame of the state reached straight into the loaned frame batch and,
//! when the episode ended, also the new start's frame. A reply completes the
//! previous step (its record needs `c_{t+1}`); an ended episode's first
//! slot gives the bootstrap value `V(o_final)` of a truncation.
//!
//! Env `g` (global index) draws resets from `derive_seed(seed, "env", g)` and
//! actions from `derive_seed(seed, "actions", g)`, so what it does depends
//! only on the policy versions it acted with — not on actor count or timing.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use colonav::config::ExperimentConfig;
use colonav::eval::episode_metrics;
use colonav::nav::OBS_DIM;
use colonav::ppo::{RngState, gaussian_log_prob};
use colonav::sim::colon::ColonModel;
use colonav::sim::world::wall_shape;
use colonav::task::{Advanced, EndingEpisode, NavTask, TaskState};
use colonav::train::derive_seed;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::transport::{Endpoint, Publisher, Topic};
use super::wire::{
    self, ACT, Control, EpisodeSummary, Fragment, FrameLayout, Heartbeat, ReplySlot, RequestHeader, RequestKind, SlotEntry,
    SlotKind,
};
use super::RunPlan;

/// One env's state at a rollout boundary, for checkpoints and restarts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvSnapshot {
    /// The task mid-episode.
    pub task: TaskState,
    /// Its action generator.
    pub rng: RngState,
}

/// What to do when fault injection fires.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultMode {
    /// Panic the actor's thread.
    Panic,
    /// Abort the actor's process (as `kill -9` would leave it: no clean-up).
    Abort,
}

/// How one env actor starts.
#[derive(Debug, Clone)]
pub struct EnvActorSpec {
    /// Actor index `k`; it runs envs `k·M .. (k+1)·M`.
    pub actor: u32,
    /// Rollout to collect first.
    pub start_rollout: u64,
    /// Env states to continue from (`M` of them), else fresh envs.
    pub restore: Option<Vec<EnvSnapshot>>,
    /// Restarts of this actor so far: a restarted actor's fresh envs draw new starts.
    pub generation: u32,
    /// Die on reaching this rollout (fault injection).
    pub fault_at_rollout: Option<u64>,
    /// How to die.
    pub fault_mode: FaultMode,
}

/// Per-env bookkeeping between a step and the reply that completes it.
enum Pending {
    /// Nothing to complete (fresh start, restore or act request).
    None,
    /// A step that did not end its episode.
    Step(Advanced),
    /// A step that ended its episode; the reply's main slot finishes it.
    Ending(EndingEpisode, bool),
}

struct EnvSlot {
    task: NavTask,
    rng: ChaCha8Rng,
    pending: Pending,
    /// The reply for the current state: what the next action is computed from.
    current: Option<ReplySlot>,
    /// Version of the weights that computed `current`.
    version: u64,
}

/// Rollout storage of one env actor, `[t][e]` local.
struct RolloutStore {
    m: usize,
    frag: Fragment,
}

impl RolloutStore {
    fn new(actor: u32, first_env: u32, m: usize, horizon: usize, rollout: u64) -> Self {
        let hm = horizon * m;
        let frag = Fragment {
            actor,
            first_env,
            n_envs: m as u32,
            horizon: horizon as u32,
            rollout,
            sent_ns: 0,
            obs: vec![0.0; hm * OBS_DIM],
            actions: vec![0.0; hm * ACT],
            log_probs: vec![0.0; hm],
            values: vec![0.0; hm],
            mus: vec![0.0; hm * ACT],
            log_stds: vec![0.0; hm * ACT],
            rewards: vec![0.0; hm],
            terminated: vec![false; hm],
            truncated: vec![false; hm],
            bootstrap: vec![0.0; hm],
            last_obs: vec![0.0; m * OBS_DIM],
            last_values: vec![0.0; m],
            episodes: Vec::new(),
            max_lag: 0,
            states: None,
        };
        Self { m, frag }
    }

    fn reset(&mut self, rollout: u64) {
        let f = &mut self.frag;
        f.rollout = rollout;
        f.terminated.fill(false);
        f.truncated.fill(false);
        f.bootstrap.fill(0.0);
        f.episodes.clear();
        f.max_lag = 0;
        f.states = None;
    }
}

/// A half of the actor's envs and where it stands.
struct Half {
    envs: std::ops::Range<usize>,
    /// Steps taken in this rollout.
    t: usize,
    /// A request is in flight.
    waiting: bool,
    seq: u64,
}

/// The tasks and action generators of env actor `k`'s envs as it starts:
/// from `restore`, else fresh (generation 0: the run's own starts; a
/// restarted actor's generation draws new ones).
fn build_envs(plan: &RunPlan, k: u32, generation: u32, restore: Option<&[EnvSnapshot]>) -> anyhow::Result<Vec<(NavTask, ChaCha8Rng)>> {
    let cfg = &plan.cfg;
    let m = plan.envs_per_actor;
    let first = k as usize * m;
    let model = Arc::new(ColonModel::from_config(&cfg.colon, std::path::Path::new("")).context("colon model")?);
    let wall = wall_shape(&model).context("colon wall")?;
    let mut envs = Vec::with_capacity(m);
    for i in 0..m {
        let g = (first + i) as u64;
        let seed = if generation == 0 {
            derive_seed(cfg.seed, "env", g)
        } else {
            derive_seed(cfg.seed, &format!("env-restart-{generation}"), g)
        };
        let mut task = NavTask::new(cfg, Arc::clone(&model), wall.clone(), seed, true)?;
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(cfg.seed, "actions", g));
        if let Some(states) = restore {
            let s = states.get(i).with_context(|| format!("env actor {k}: no saved state for env {}", first + i))?;
            if !task.restore(s.task.clone())? {
                bail!("env {}: saved state has an empty robot trail", first + i);
            }
            rng = s.rng.restore();
        }
        envs.push((task, rng));
    }
    Ok(envs)
}

/// The states of env actor `k`'s envs before their first step (what a
/// checkpoint holds for an env actor that never reported states, e.g. one
/// dropped after a host loss before the run's first checkpoint).
pub fn initial_snapshots(plan: &RunPlan, k: u32) -> anyhow::Result<Vec<EnvSnapshot>> {
    Ok(build_envs(plan, k, 0, None)?.iter().map(|(task, rng)| EnvSnapshot { task: task.state(), rng: RngState::capture(rng) }).collect())
}

/// Runs env actor `spec.actor` until a `Stop` control message; see the module docs.
pub fn run(plan: &RunPlan, spec: EnvActorSpec, ep: &dyn Endpoint, on_ready: &mut dyn FnMut()) -> anyhow::Result<()> {
    let cfg: &ExperimentConfig = &plan.cfg;
    let m = plan.envs_per_actor;
    let k = spec.actor;
    let first = k as usize * m;
    let (w, h) = (cfg.camera.width, cfg.camera.height);
    let horizon = cfg.ppo.horizon;
    let lag = cfg.runtime.max_policy_lag;

    let envs = build_envs(plan, k, spec.generation, spec.restore.as_deref())?;
    let mut envs: Vec<EnvSlot> =
        envs.into_iter().map(|(task, rng)| EnvSlot { task, rng, pending: Pending::None, current: None, version: 0 }).collect();

    let half_len = m.div_ceil(2);
    // Sequence numbers carry the actor's generation: a restarted actor
    // ignores replies meant for its predecessor.
    let seq0 = (spec.generation as u64) << 40;
    let mut halves: Vec<Half> = if m >= 2 {
        vec![Half { envs: 0..half_len, t: 0, waiting: false, seq: seq0 }, Half { envs: half_len..m, t: 0, waiting: false, seq: seq0 }]
    } else {
        vec![Half { envs: 0..m, t: 0, waiting: false, seq: seq0 }]
    };

    // Ports: a frame batch holds up to two slots per env of a half.
    let max_frames = FrameLayout::new(2 * half_len, w, h).len();
    let mut frames_pub = ep.publisher(Topic::Frames, max_frames)?;
    let mut replies = ep.subscriber(Topic::Replies(k), 4)?;
    let mut fragments_pub = ep.publisher(Topic::Fragments, 64 * 1024)?;
    let mut stats_pub = ep.publisher(Topic::Stats, 4096)?;
    let sample_publ =
        if k == 0 && cfg.runtime.log_frame_every > 0 { Some(ep.publisher(Topic::Samples, 8 * (w * h) as usize + 4096)?) } else { None };
    let mut samples = Sampler { publ: sample_publ, every: cfg.runtime.log_frame_every, batches: 0 };
    let ctx = Ctx { plan, actor: k, first, frame_copies: std::cell::Cell::new(0) };
    // Copies of frame and fragment payload, reported per rollout (deltas).
    let (mut frames_copied_reported, mut fragment_copies, mut fragments_copied_reported) = (0u64, 0u64, 0u64);
    let mut heartbeat_pub = ep.publisher(Topic::Heartbeat, 64)?;
    let mut control = ep.subscriber(Topic::Control, 16)?;
    let mut waiter = ep.waiter()?;
    on_ready();

    let mut store = RolloutStore::new(k, first as u32, m, horizon, spec.start_rollout);
    let mut rollout = spec.start_rollout;
    let mut states_budget: u64 = 0; // fragments that must carry states (CheckpointNow)
    let mut draining = false;
    let mut beat = 0u64;
    let mut last_beat = Instant::now() - Duration::from_secs(10);
    let mut timing = Timing::default();

    // The first request of each half: its current frames.
    for hh in 0..halves.len() {
        send_frames(&ctx, &mut envs, &mut halves[hh], hh, rollout.saturating_sub(lag), &mut *frames_pub, &mut samples)?;
    }

    loop {
        // Control first: Stop ends the actor wherever it is.
        while let Some(msg) = control.recv_bytes()? {
            match Control::from_bytes(&msg) {
                Some(Control::Stop) => return Ok(()),
                Some(Control::Drain) => draining = true,
                Some(Control::CheckpointNow) => states_budget = lag + 2,
                None => {}
            }
        }
        if last_beat.elapsed() >= Duration::from_millis(500) {
            beat += 1;
            heartbeat_pub.send_bytes(&Heartbeat { actor: k, pid: std::process::id(), beat, rollout }.to_bytes())?;
            last_beat = Instant::now();
        }
        let mut reply = None;
        replies.recv_with(&mut |b| reply = Some(b.to_vec()))?;
        let Some(reply) = reply else {
            let t0 = Instant::now();
            waiter.wait(Duration::from_millis(100))?;
            timing.wait_s += t0.elapsed().as_secs_f64();
            continue;
        };
        let t0 = Instant::now();
        let (rh, slots) = wire::read_reply(&reply).map_err(|e| anyhow::anyhow!("env actor {k}: {}", e.0))?;
        timing.round_trip_us.push(((wire::now_ns().saturating_sub(rh.request_sent_ns)) / 1000) as u32);
        timing.reply_transport_us.push(((wire::now_ns().saturating_sub(rh.sent_ns)) / 1000) as u32);
        let hh = rh.half as usize;
        if rh.seq >> 40 != spec.generation as u64 {
            continue;
        }
        if hh >= halves.len() || rh.seq != halves[hh].seq {
            bail!("env actor {k}: reply for half {} seq {} does not match a request in flight", rh.half, rh.seq);
        }
        halves[hh].waiting = false;
        if rh.act {
            apply_act_reply(&mut envs, first, &slots, rh.policy_version)?;
        } else {
            apply_reply(&mut envs, first, &slots, rh.policy_version, &mut store, halves[hh].t, &mut stats_pub, cfg)?;
        }

        let boundary = halves[hh].t == horizon;
        if boundary {
            // o_H and V(o_H) of this half for GAE.
            for e in halves[hh].envs.clone() {
                let cur = envs[e].current.as_ref().expect("a reply sets the current slot");
                store.frag.last_obs[e * OBS_DIM..(e + 1) * OBS_DIM].copy_from_slice(&cur.obs);
                store.frag.last_values[e] = cur.value;
            }
            if halves.iter().all(|h| h.t == horizon && !h.waiting) {
                // The rollout is complete: ship it, then act on the next one.
                let with_states = draining
                    || states_budget > 0
                    || (rollout + 1) % cfg.train.checkpoint_every == 0
                    || rollout + 1 >= plan.total_updates;
                if with_states {
                    let snaps: Vec<EnvSnapshot> =
                        envs.iter().map(|s| EnvSnapshot { task: s.task.state(), rng: RngState::capture(&s.rng) }).collect();
                    store.frag.states = Some(serde_json::to_vec(&snaps)?);
                    states_budget = states_budget.saturating_sub(1);
                }
                // Encoding copies the rollout into a buffer, send_bytes copies that into the loan.
                store.frag.sent_ns = wire::now_ns();
                let encoded = store.frag.to_bytes();
                fragment_copies += encoded.len() as u64;
                fragments_pub.send_bytes(&encoded)?;
                let frames_copied = frames_pub.bytes_copied() + ctx.frame_copies.get();
                let fragments_copied = fragment_copies + fragments_pub.bytes_copied();
                let stats = serde_json::json!({
                    "kind": "env_timing", "actor": k, "rollout": rollout,
                    "busy_s": timing.busy_s, "wait_s": timing.wait_s,
                    "round_trip_us": timing.round_trip_us, "reply_transport_us": timing.reply_transport_us,
                    "frames_bytes_copied": frames_copied - frames_copied_reported,
                    "fragment_bytes_copied": fragments_copied - fragments_copied_reported,
                });
                (frames_copied_reported, fragments_copied_reported) = (frames_copied, fragments_copied);
                stats_pub.send_bytes(stats.to_string().as_bytes())?;
                timing = Timing::default();
                rollout += 1;
                if let Some(fault) = spec.fault_at_rollout.filter(|&f| rollout >= f) {
                    match spec.fault_mode {
                        FaultMode::Panic => panic!("fault injection: env actor {k} killed at rollout {fault}"),
                        FaultMode::Abort => {
                            eprintln!("fault injection: env actor {k} aborts at rollout {fault}");
                            std::process::abort()
                        }
                    }
                }
                store.reset(rollout);
                for (i, half) in halves.iter_mut().enumerate() {
                    half.t = 0;
                    let need = rollout.saturating_sub(lag);
                    if half.envs.clone().any(|e| envs[e].version < need) {
                        // The boundary replies came from older weights: ask again.
                        send_act(&ctx, &envs, half, i, need, &mut *frames_pub)?;
                    } else {
                        step_half(&ctx, &mut envs, half, i, &mut store, rollout, &mut *frames_pub, &mut samples)?;
                    }
                }
            }
        } else {
            step_half(&ctx, &mut envs, &mut halves[hh], hh, &mut store, rollout, &mut *frames_pub, &mut samples)?;
        }
        timing.busy_s += t0.elapsed().as_secs_f64();
    }
}

#[derive(Default)]
struct Timing {
    busy_s: f64,
    wait_s: f64,
    round_trip_us: Vec<u32>,
    reply_transport_us: Vec<u32>,
}

/// Applies the reply to an act request: new `μ`, `log σ`, `V` (from newer
/// weights) for the observations the envs already have.
fn apply_act_reply(envs: &mut [EnvSlot], first: usize, slots: &[ReplySlot], version: u64) -> anyhow::Result<()> {
    for s in slots {
        let e = (s.env as usize).checked_sub(first).filter(|&e| e < envs.len()).context("reply for an env of another actor")?;
        let cur = envs[e].current.as_mut().context("act reply for an env without a current frame")?;
        cur.mu = s.mu;
        cur.log_std = s.log_std;
        cur.value = s.value;
        envs[e].version = version;
    }
    Ok(())
}

/// Applies a reply to a frame batch: completes each env's previous step, sets its current slot.
#[allow(clippy::too_many_arguments)]
fn apply_reply(
    envs: &mut [EnvSlot],
    first: usize,
    slots: &[ReplySlot],
    version: u64,
    store: &mut RolloutStore,
    t: usize,
    stats_pub: &mut Box<dyn Publisher>,
    cfg: &ExperimentConfig,
) -> anyhow::Result<()> {
    let mut i = 0;
    while i < slots.len() {
        let main = slots[i];
        let e = (main.env as usize).checked_sub(first).filter(|&e| e < envs.len()).context("reply for an env of another actor")?;
        let restart = slots.get(i + 1).filter(|s| s.kind == SlotKind::Restart && s.env == main.env).copied();
        i += 1 + restart.is_some() as usize;
        let slot = &mut envs[e];
        match std::mem::replace(&mut slot.pending, Pending::None) {
            Pending::None => {
                // The first frame after a start or restore.
                slot.task.set_perceived(main.seen);
                slot.current = Some(main);
            }
            Pending::Step(adv) => {
                slot.task.continue_episode(adv, main.seen);
                slot.current = Some(main);
            }
            Pending::Ending(ending, truncated) => {
                let restart = restart.context("an ended episode's reply lacks its restart slot")?;
                // The step that ended it is t − 1 of this rollout.
                if truncated && t > 0 {
                    store.frag.bootstrap[(t - 1) * store.m + e] = main.value;
                }
                let fin = ending.finish(main.seen);
                let progress = fin.final_progress();
                store.frag.episodes.push(EpisodeSummary {
                    env: main.env,
                    episode_return: fin.episode_return,
                    length: fin.length as u32,
                    success: fin.termination.is_success(),
                    progress,
                });
                let metrics = episode_metrics(&fin.record, &cfg.eval);
                // Env steps of the whole run when the episode ended: the step of its
                // TensorBoard scalars (the synchronous trainer counts the same way).
                let n = cfg.train.envs as u64;
                let env_steps = store.frag.rollout * n * cfg.ppo.horizon as u64 + t as u64 * n;
                let msg = serde_json::json!({
                    "kind": "episode", "env": main.env, "env_steps": env_steps, "return": fin.episode_return, "length": fin.length,
                    "success": fin.termination.is_success(), "termination": format!("{:?}", fin.termination),
                    "progress": progress, "metrics": metrics,
                });
                stats_pub.send_bytes(msg.to_string().as_bytes())?;
                slot.task.set_perceived(restart.seen);
                slot.current = Some(restart);
            }
        }
        slot.version = version;
    }
    Ok(())
}

/// Steps every env of `half` with an action sampled from its current reply,
/// renders the frames reached into a loaned batch and sends it.
#[allow(clippy::too_many_arguments)]
fn step_half(
    ctx: &Ctx<'_>,
    envs: &mut [EnvSlot],
    half: &mut Half,
    hh: usize,
    store: &mut RolloutStore,
    rollout: u64,
    frames_pub: &mut dyn Publisher,
    samples: &mut Sampler,
) -> anyhow::Result<()> {
    let t = half.t;
    let m = store.m;
    for e in half.envs.clone() {
        let slot = &mut envs[e];
        let cur = slot.current.expect("a reply sets the current slot");
        let mut a = [0.0f32; ACT];
        for i in 0..ACT {
            let xi: f32 = slot.rng.sample(StandardNormal);
            a[i] = cur.mu[i] + cur.log_std[i].exp() * xi;
        }
        let lp = gaussian_log_prob(&a, &cur.mu, &cur.log_std);
        let row = t * m + e;
        let f = &mut store.frag;
        f.obs[row * OBS_DIM..(row + 1) * OBS_DIM].copy_from_slice(&cur.obs);
        f.actions[row * ACT..(row + 1) * ACT].copy_from_slice(&a);
        f.mus[row * ACT..(row + 1) * ACT].copy_from_slice(&cur.mu);
        f.log_stds[row * ACT..(row + 1) * ACT].copy_from_slice(&cur.log_std);
        f.log_probs[row] = lp;
        f.values[row] = cur.value;
        f.max_lag = f.max_lag.max(rollout.saturating_sub(slot.version));
        let adv = slot.task.advance(a);
        f.rewards[row] = adv.reward.total;
        let truncated = adv.termination.is_some_and(|t| slot.task.bootstraps(t));
        f.truncated[row] = truncated;
        f.terminated[row] = adv.termination.is_some() && !truncated;
        slot.pending = Pending::Step(adv);
    }
    half.t += 1;
    let min_version = rollout.saturating_sub(ctx.plan.cfg.runtime.max_policy_lag);
    send_frames(ctx, envs, half, hh, min_version, frames_pub, samples)
}

/// Who the actor is, for building messages.
struct Ctx<'a> {
    plan: &'a RunPlan,
    actor: u32,
    first: usize,
    /// Frame payload bytes copied outside the transport (depth slots that
    /// are not `f32`-aligned go through a scratch buffer; never with iceoryx2).
    frame_copies: std::cell::Cell<u64>,
}

/// Every `log_frame_every`-th frame batch of the first half, env 0's frame
/// goes to the logger (actor 0 only).
struct Sampler {
    publ: Option<Box<dyn Publisher>>,
    every: u64,
    batches: u64,
}

/// Renders the frames of `half` — for each env the frame of its current
/// state; for an env whose step ended the episode, the last frame, then
/// (after the reset) the new start's frame — into one loaned batch and sends it.
fn send_frames(
    ctx: &Ctx<'_>,
    envs: &mut [EnvSlot],
    half: &mut Half,
    hh: usize,
    min_version: u64,
    frames_pub: &mut dyn Publisher,
    samples: &mut Sampler,
) -> anyhow::Result<()> {
    let cfg = &ctx.plan.cfg;
    let (w, h) = (cfg.camera.width, cfg.camera.height);
    let mut entries = Vec::with_capacity(2 * half.envs.len());
    for e in half.envs.clone() {
        let g = (ctx.first + e) as u32;
        entries.push(SlotEntry { env: g, kind: SlotKind::Main });
        if matches!(&envs[e].pending, Pending::Step(adv) if adv.termination.is_some()) {
            entries.push(SlotEntry { env: g, kind: SlotKind::Restart });
        }
    }
    let layout = FrameLayout::new(entries.len(), w, h);
    half.seq += 1;
    let header = RequestHeader {
        kind: RequestKind::Frames,
        actor: ctx.actor,
        half: hh as u32,
        slots: entries.len() as u32,
        width: w,
        height: h,
        min_version,
        seq: half.seq,
        sent_ns: 0,
    };
    if hh == 0 {
        samples.batches += 1;
    }
    let sample_now = samples.publ.is_some() && hh == 0 && samples.batches % samples.every.max(1) == 0;
    let mut sample: Option<Vec<u8>> = None;
    let mut result: anyhow::Result<()> = Ok(());
    let mut scratch: Vec<f32> = Vec::new();
    // Frames read as depth alone (ground-truth depth-quantile targets) are
    // rendered without colour, except the logger's sample; their RGB bytes
    // in the batch are left as they were (no reader).
    let rgb_read = cfg.nav.reads_rgb();
    frames_pub.send_with(layout.len(), &mut |buf| {
        let mut i = 0;
        for e in half.envs.clone() {
            let (rgb_r, depth_r) = layout.ranges(i);
            let with_rgb = rgb_read || (sample_now && e == 0);
            match render_slot(&mut envs[e].task, buf, rgb_r.clone(), depth_r.clone(), with_rgb, &mut scratch) {
                Ok(copied) => ctx.frame_copies.set(ctx.frame_copies.get() + copied),
                Err(err) => result = Err(err),
            }
            if sample_now && e == 0 {
                sample = Some(sample_message(&envs[0].task, ctx.first, samples.batches, &buf[rgb_r], &buf[depth_r]));
            }
            i += 1;
            let slot = &mut envs[e];
            if let Pending::Step(adv) = std::mem::replace(&mut slot.pending, Pending::None) {
                slot.pending = match slot.task.end_episode(adv) {
                    Ok(ending) => {
                        let truncated = slot.task.bootstraps(ending.termination());
                        let (rgb_r, depth_r) = layout.ranges(i);
                        match render_slot(&mut slot.task, buf, rgb_r, depth_r, rgb_read, &mut scratch) {
                            Ok(copied) => ctx.frame_copies.set(ctx.frame_copies.get() + copied),
                            Err(err) => result = Err(err),
                        }
                        i += 1;
                        Pending::Ending(ending, truncated)
                    }
                    Err(adv) => Pending::Step(adv),
                };
            }
        }
        let mut hdr = header;
        hdr.sent_ns = wire::now_ns();
        wire::write_request_header(buf, &hdr, &entries);
    })?;
    result?;
    half.waiting = true;
    if let (Some(msg), Some(publ)) = (sample, samples.publ.as_mut()) {
        publ.send_bytes(&msg)?;
    }
    Ok(())
}

/// Renders a task's current frame into a slot of a loaned batch: RGB in
/// place; depth in place when the slot is `f32`-aligned (always with
/// iceoryx2's 64-byte payload alignment), else through `scratch`. Without
/// `with_rgb` only the depth is rendered (bitwise the same), the RGB slot
/// left as it was. Returns the bytes copied (the depth slot when it went
/// through `scratch`).
fn render_slot(
    task: &mut NavTask,
    buf: &mut [u8],
    rgb_r: std::ops::Range<usize>,
    depth_r: std::ops::Range<usize>,
    with_rgb: bool,
    scratch: &mut Vec<f32>,
) -> anyhow::Result<u64> {
    let (head, tail) = buf.split_at_mut(depth_r.start);
    let rgb = &mut head[rgb_r];
    let depth_bytes = &mut tail[..depth_r.len()];
    let mut draw = |depth: &mut [f32]| if with_rgb { task.render_into(rgb, depth) } else { task.render_depth_into(depth) };
    match bytemuck::try_cast_slice_mut::<u8, f32>(depth_bytes) {
        Ok(depth) => {
            draw(depth)?;
            Ok(0)
        }
        Err(_) => {
            scratch.resize(depth_bytes.len() / 4, 0.0);
            draw(scratch)?;
            write_f32s(depth_bytes, scratch);
            Ok(depth_bytes.len() as u64)
        }
    }
}

fn write_f32s(dst: &mut [u8], src: &[f32]) {
    dst.copy_from_slice(bytemuck::cast_slice(src));
}

/// Asks for actions on the current observations of `half` from weights of
/// at least `min_version` (no new frames: perception is already done).
fn send_act(ctx: &Ctx<'_>, envs: &[EnvSlot], half: &mut Half, hh: usize, min_version: u64, frames_pub: &mut dyn Publisher) -> anyhow::Result<()> {
    let first = ctx.first;
    let n = half.envs.len();
    let entries: Vec<SlotEntry> = half.envs.clone().map(|e| SlotEntry { env: (first + e) as u32, kind: SlotKind::Main }).collect();
    half.seq += 1;
    let header = RequestHeader {
        kind: RequestKind::Act,
        actor: ctx.actor,
        half: hh as u32,
        slots: n as u32,
        width: 0,
        height: 0,
        min_version,
        seq: half.seq,
        sent_ns: wire::now_ns(),
    };
    frames_pub.send_with(wire::act_request_len(n), &mut |buf| {
        wire::write_request_header(buf, &header, &entries);
        for (i, e) in half.envs.clone().enumerate() {
            let cur = envs[e].current.expect("current slot");
            wire::write_act_obs(buf, n, i, &cur.obs);
        }
    })?;
    half.waiting = true;
    Ok(())
}

/// One sampled frame for the logger: JSON (pose, target), RGB, depth bytes.
fn sample_message(task: &NavTask, env: usize, batch: u64, rgb: &[u8], depth: &[u8]) -> Vec<u8> {
    let robot = task.env().robot();
    let tip = robot.tip_position();
    let q = robot.tip_rotation();
    let body: Vec<[f32; 3]> = robot.body().iter().map(|p| [p.x, p.y, p.z]).collect();
    let target = task.target();
    let cam = task.env().camera();
    let meta = serde_json::json!({
        "env": env, "batch": batch, "width": cam.width, "height": cam.height,
        "tip": [tip.x, tip.y, tip.z], "rotation": [q.x, q.y, q.z, q.w], "body": body,
        "target": [target.x, target.y],
    });
    let mut w = colonav::ppo::codec::Writer::default();
    w.str(&meta.to_string());
    w.bytes(rgb);
    w.bytes(depth);
    w.buf
}
