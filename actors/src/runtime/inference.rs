//! The inference actor: gathers requests from every env actor, perceives
//! frames (depth → navigation target → observation) reading them in place
//! from the transport, and runs one batched policy forward pass with the
//! newest weights for up to `runtime.max_batch` envs. With ground truth a
//! request is answered at once: merging policy rows saves microseconds while
//! every wait leaves an env actor idle (the quickstart main job: 1.56–1.60 →
//! 1.77–1.84 cores busy, 1.15–1.38× the env steps/s,
//! `experiments/perf/results/no_wait_gt_f49275b/`). With learned depth it
//! still waits at most `runtime.max_wait_us` for more rows once it has some
//! (the depth pass itself runs on whatever frames have arrived; the wait
//! measured no difference there either way).
//! A request is answered only by weights of at least its `min_version`
//! (on-policy gating); the policy's rows are independent, so how requests
//! are batched never changes a result.
//!
//! It holds no state a restart would lose: weights come from the learner,
//! action sampling happens in the env actors.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use anyhow::Context;
use colonav::nav::{NavScratch, NavTarget, OBS_DIM, TargetSource, observation};
use colonav::perception::Perceived;
use colonav::ppo::{ActOut, Policy, PolicyWeights};

use super::RunPlan;
use super::perception::FramePerception;
use super::transport::{Endpoint, Publisher, Topic};
use super::wire::{self, ACT, Control, FrameLayout, ReplyHeader, ReplySlot, RequestKind, SlotKind};

/// A request waiting for the policy.
struct Request {
    actor: u32,
    half: u32,
    seq: u64,
    sent_ns: u64,
    min_version: u64,
    act: bool,
    arrived: Instant,
    slots: Vec<(u32, SlotKind, Perceived)>,
    obs: Vec<f32>,
    /// Staged frames awaiting the batched depth pass: their first index in
    /// the staging order (targets and observations are filled by [`complete_staged`]).
    staged_from: Option<usize>,
}

/// Counters the inference actor reports to the logger.
#[derive(Debug, Default, Clone, serde::Serialize)]
pub struct InferenceStats {
    /// Forward passes.
    pub batches: u64,
    /// Rows over all passes.
    pub rows: u64,
    /// Frames perceived.
    pub frames: u64,
    /// Time perceiving, s.
    pub perceive_s: f64,
    /// Time in the policy forward pass, s.
    pub policy_s: f64,
    /// Frame-batch transport latency (send → receive), µs samples.
    pub frames_transport_us: Vec<u32>,
    /// Bytes perception copied out of the frame transport (staged RGB for
    /// DepthColNet, decoded unaligned depth), cumulative.
    pub frames_bytes_copied: u64,
}

/// Runs the inference actor until `Stop`.
pub fn run(plan: &RunPlan, ep: &dyn Endpoint, on_ready: &mut dyn FnMut()) -> anyhow::Result<()> {
    let cfg = &plan.cfg;
    // This host's envs: in a run split over hosts the others' frames go to their own inference actor.
    let host_envs = (plan.host_env_actors * plan.envs_per_actor).max(1);
    let max_batch = if cfg.runtime.max_batch == 0 { host_envs } else { cfg.runtime.max_batch };
    let max_wait = Duration::from_micros(cfg.runtime.max_wait_us);
    let n_actors = cfg.runtime.env_actors as u32;

    let mut frames = ep.subscriber(Topic::Frames, 2 * n_actors as usize + 2)?;
    let mut weights_sub = ep.subscriber(Topic::Weights, 2)?;
    let mut control = ep.subscriber(Topic::Control, 16)?;
    let half = plan.envs_per_actor.div_ceil(2);
    let mut replies: Vec<Box<dyn Publisher>> =
        (0..n_actors).map(|k| ep.publisher(Topic::Replies(k), wire::reply_len(2 * half))).collect::<Result<_, _>>()?;
    let mut stats_pub = ep.publisher(Topic::Stats, 4096)?;
    let mut waiter = ep.waiter()?;
    on_ready();

    let mut perception = FramePerception::new(cfg)?;
    let mut scratch = NavScratch::new();
    let mut policy: Option<Policy> = None;
    let mut pending: VecDeque<Request> = VecDeque::new();
    let mut out = ActOut::default();
    let mut obs_batch: Vec<f32> = Vec::new();
    let mut stats = InferenceStats::default();
    let mut last_report = Instant::now();

    loop {
        while let Some(msg) = control.recv_bytes()? {
            if Control::from_bytes(&msg) == Some(Control::Stop) {
                return Ok(());
            }
        }
        while let Some(msg) = weights_sub.recv_bytes()? {
            let version = u64::from_le_bytes(msg[..8].try_into().context("weights message too short")?);
            let w = PolicyWeights::from_bytes(&msg[8..]).map_err(|e| anyhow::anyhow!("inference: weights v{version}: {e}"))?;
            match policy.as_mut() {
                Some(p) => p.load(&w)?,
                None => policy = Some(Policy::new(w)?),
            }
        }
        // Perceive every queued frame batch in place.
        let mut err: Option<anyhow::Error> = None;
        while frames.recv_with(&mut |buf| {
            let t0 = Instant::now();
            match perceive_request(buf, &mut perception, &mut scratch, cfg, &mut stats) {
                Ok(r) => pending.push_back(r),
                Err(e) => err = Some(e),
            }
            stats.perceive_s += t0.elapsed().as_secs_f64();
        })? {
            if let Some(e) = err.take() {
                return Err(e);
            }
        }
        if perception.staged() > 0 {
            let t0 = Instant::now();
            complete_staged(&mut pending, &mut perception, &mut scratch, cfg)?;
            stats.perceive_s += t0.elapsed().as_secs_f64();
        }

        let version = policy.as_ref().map(Policy::version);
        let ready_rows: usize = pending
            .iter()
            .filter(|r| version.is_some_and(|v| v >= r.min_version))
            .map(|r| r.slots.len())
            .sum();
        let oldest = pending.iter().filter(|r| version.is_some_and(|v| v >= r.min_version)).map(|r| r.arrived).min();
        // Every env actor has a request waiting: more frames will come only after replies.
        let mut waiting_actors: Vec<u32> =
            pending.iter().filter(|r| version.is_some_and(|v| v >= r.min_version)).map(|r| r.actor).collect();
        waiting_actors.sort_unstable();
        waiting_actors.dedup();
        let all_in = waiting_actors.len() >= plan.host_env_actors;
        // Ground truth: at once (module docs); learned depth: the wait rule.
        let due = ready_rows > 0 && (!perception.batches() || ready_rows >= max_batch || all_in || oldest.is_some_and(|t| t.elapsed() >= max_wait));
        if due {
            let policy = policy.as_mut().expect("ready rows need weights");
            let v = policy.version();
            // Take ready requests in arrival order up to max_batch rows (at least one request).
            let mut batch = Vec::new();
            let mut rows = 0;
            let mut rest = VecDeque::new();
            while let Some(r) = pending.pop_front() {
                if v >= r.min_version && (batch.is_empty() || rows + r.slots.len() <= max_batch) {
                    rows += r.slots.len();
                    batch.push(r);
                } else {
                    rest.push_back(r);
                }
            }
            pending = rest;
            obs_batch.clear();
            for r in &batch {
                obs_batch.extend_from_slice(&r.obs);
            }
            let t0 = Instant::now();
            policy.act_deterministic(&obs_batch, &mut out)?;
            stats.policy_s += t0.elapsed().as_secs_f64();
            stats.batches += 1;
            stats.rows += rows as u64;
            let log_std: [f32; ACT] = std::array::from_fn(|i| out.log_std[i]);
            let mut row = 0;
            for r in &batch {
                let slots: Vec<ReplySlot> = r
                    .slots
                    .iter()
                    .enumerate()
                    .map(|(i, &(env, kind, seen))| {
                        let j = row + i;
                        ReplySlot {
                            env,
                            kind,
                            seen,
                            obs: std::array::from_fn(|k| r.obs[i * OBS_DIM + k]),
                            mu: std::array::from_fn(|k| out.mus[j * ACT + k]),
                            log_std,
                            value: out.values[j],
                        }
                    })
                    .collect();
                row += r.slots.len();
                let header = ReplyHeader {
                    half: r.half,
                    slots: slots.len() as u32,
                    policy_version: v,
                    seq: r.seq,
                    request_sent_ns: r.sent_ns,
                    sent_ns: 0,
                    batch_rows: rows as u32,
                    act: r.act,
                };
                let publ = replies.get_mut(r.actor as usize).context("request from an unknown env actor")?;
                publ.send_with(wire::reply_len(slots.len()), &mut |buf| {
                    let mut h = header;
                    h.sent_ns = wire::now_ns();
                    wire::write_reply(buf, &h, &slots);
                })?;
            }
            continue;
        }
        if last_report.elapsed() >= Duration::from_secs(1) && stats.batches > 0 {
            stats.frames_bytes_copied = perception.bytes_copied;
            let mut msg = serde_json::to_value(&stats)?;
            msg["kind"] = "inference".into();
            stats_pub.send_bytes(msg.to_string().as_bytes())?;
            stats.frames_transport_us.clear();
            last_report = Instant::now();
        }
        // Sleep until a message, or until the oldest ready request is due.
        let timeout = match oldest {
            Some(t) => max_wait.saturating_sub(t.elapsed()).max(Duration::from_micros(50)),
            None => Duration::from_millis(100),
        };
        waiter.wait(timeout)?;
    }
}

/// Reads one request in place: perceives each frame (or takes the sent observations).
fn perceive_request(
    buf: &[u8],
    perception: &mut FramePerception,
    scratch: &mut NavScratch,
    cfg: &colonav::config::ExperimentConfig,
    stats: &mut InferenceStats,
) -> anyhow::Result<Request> {
    let (h, entries) = wire::read_request_header(buf).map_err(|e| anyhow::anyhow!("inference: {}", e.0))?;
    let n = h.slots as usize;
    stats.frames_transport_us.push((wire::now_ns().saturating_sub(h.sent_ns) / 1000) as u32);
    let mut slots = Vec::with_capacity(n);
    let mut obs = Vec::with_capacity(n * OBS_DIM);
    let mut staged_from = None;
    match h.kind {
        RequestKind::Act => {
            for (i, e) in entries.iter().enumerate() {
                obs.extend_from_slice(&wire::read_act_obs(buf, n, i));
                let none = NavTarget::centre(0, 0, TargetSource::NoValidPixels, 0);
                slots.push((e.env, e.kind, Perceived::exact(none)));
            }
        }
        RequestKind::Frames => {
            let layout = FrameLayout::new(n, h.width, h.height);
            let (w, hh) = (h.width as usize, h.height as usize);
            let (rgb, depth): (Vec<&[u8]>, Vec<&[u8]>) = (0..n)
                .map(|i| {
                    let (rgb_r, depth_r) = layout.ranges(i);
                    (&buf[rgb_r], &buf[depth_r])
                })
                .unzip();
            if perception.batches() {
                staged_from = Some(perception.staged());
                let truths = perception.stage(&rgb, &depth, w, hh, &cfg.nav, scratch)?;
                for (e, truth) in entries.iter().zip(truths) {
                    slots.push((e.env, e.kind, Perceived { target: truth, truth }));
                    stats.frames += 1;
                }
            } else {
                let seen = perception.perceive(&rgb, &depth, w, hh, &cfg.nav, scratch)?;
                for (e, s) in entries.iter().zip(seen) {
                    obs.extend_from_slice(&observation(&s.target, cfg.nav.literal_paper_delta));
                    slots.push((e.env, e.kind, s));
                    stats.frames += 1;
                }
            }
        }
    }
    Ok(Request {
        actor: h.actor,
        half: h.half,
        seq: h.seq,
        sent_ns: h.sent_ns,
        min_version: h.min_version,
        act: h.kind == RequestKind::Act,
        arrived: Instant::now(),
        slots,
        obs,
        staged_from,
    })
}

/// Runs the batched depth pass over every staged frame and completes the
/// requests that staged them: perceived target and observation per slot.
fn complete_staged(
    pending: &mut VecDeque<Request>,
    perception: &mut FramePerception,
    scratch: &mut NavScratch,
    cfg: &colonav::config::ExperimentConfig,
) -> anyhow::Result<()> {
    let targets = perception.flush(&cfg.nav, scratch)?;
    for r in pending.iter_mut() {
        if let Some(first) = r.staged_from.take() {
            r.obs.clear();
            for (i, slot) in r.slots.iter_mut().enumerate() {
                let t = *targets.get(first + i).context("inference: staged frame without a prediction")?;
                slot.2.target = t;
                r.obs.extend_from_slice(&observation(&t, cfg.nav.literal_paper_delta));
            }
        }
    }
    Ok(())
}
