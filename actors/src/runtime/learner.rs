//! The learner actor: assembles the env actors' fragments of rollout `r`
//! into one PPO batch (envs in global order), runs update `r + 1`, publishes
//! the new weights (version = updates so far), and checkpoints — on schedule,
//! on request, on Ctrl-C (drain) and at the end — whenever every fragment of
//! the rollout carries its env states.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use colonav::checkpoint::{Checkpoint, CheckpointDir, Counters};
use colonav::nav::OBS_DIM;
use colonav::ppo::{PpoLearner, RngState};
use colonav::task::TaskState;
use colonav::train::{EpisodeWindow, IterationStats, RecentEpisodes, RolloutStats};

use super::RunPlan;
use super::env_actor::EnvSnapshot;
use super::transport::{Endpoint, Publisher, Topic};
use super::wire::{self, ACT, Control, Fragment};

/// Name of the per-env state blob (same as the synchronous trainer's).
pub const TASKS_BLOB: &str = "tasks";
/// Name of the blob naming the engine that wrote a checkpoint.
pub const ENGINE_BLOB: &str = "engine";
/// Checkpoint blob holding the `update` message of the checkpoint's own
/// update (`{"it": IterationStats, "sps": f64, ..}` JSON): the logger writes
/// that update's `metrics.csv` row asynchronously, so a kill right after the
/// checkpoint can lose the row; a resume writes it from here
/// ([`super::train_log::TrainLog::open`]).
pub const UPDATE_ROW_BLOB: &str = "update_row";
/// The actor engine's value of [`ENGINE_BLOB`].
pub const ENGINE_ACTORS: &[u8] = b"actors";

/// Progress the supervisor reads to restart an env actor where the learner
/// needs it, and the run's membership (which env actors' fragments a rollout
/// needs) that the supervisor and the rollout-host gateway change after a
/// host loss with `on_host_loss = "continue"`.
#[derive(Debug)]
pub struct LearnerProgress {
    /// PPO updates done.
    pub updates: AtomicU64,
    /// Per env actor: 1 + the newest rollout index received from it (0 = none).
    pub received: Vec<AtomicU64>,
    /// Which env actors each rollout needs.
    pub members: Mutex<Membership>,
    /// Per env actor: its envs' states (JSON `[EnvSnapshot]`) at the newest
    /// rollout boundary the learner has them for (the start's on resume,
    /// then those of every fragment that carries states); checkpoints take
    /// a lost env actor's envs from here.
    pub parked: Mutex<Vec<Option<Vec<u8>>>>,
}

/// Which env actors' fragments make a rollout complete. Invariant: the
/// membership of rollout `r` is fixed once the learner took it (`r < open`);
/// changes apply to rollouts `open ..` only.
#[derive(Debug, Clone)]
pub struct Membership {
    /// Per env actor: dropped from the run (its host was lost, `on_host_loss = "continue"`).
    pub lost: Vec<bool>,
    /// Per env actor: the first rollout it (again) contributes to.
    pub active_from: Vec<u64>,
    /// The first rollout whose membership is not fixed yet.
    pub open: u64,
}

impl Membership {
    /// Whether rollout `r` needs env actor `k`'s fragment.
    pub fn needs(&self, k: usize, r: u64) -> bool {
        !self.lost[k] && self.active_from[k] <= r
    }

    /// Env actors still in the run.
    pub fn in_run(&self) -> usize {
        self.lost.iter().filter(|l| !**l).count()
    }
}

impl LearnerProgress {
    /// Progress of a run at `updates` updates with `env_actors` actors, all of them members.
    pub fn new(updates: u64, env_actors: usize) -> Arc<Self> {
        Arc::new(Self {
            updates: AtomicU64::new(updates),
            received: (0..env_actors).map(|_| AtomicU64::new(updates)).collect(),
            members: Mutex::new(Membership { lost: vec![false; env_actors], active_from: vec![0; env_actors], open: updates }),
            parked: Mutex::new(vec![None; env_actors]),
        })
    }

    /// The rollout a restarted env actor `k` must collect next.
    pub fn restart_rollout(&self, k: usize) -> u64 {
        self.received[k].load(Ordering::SeqCst).max(self.updates.load(Ordering::SeqCst))
    }
}

/// How the learner finished.
#[derive(Debug, Clone)]
pub struct LearnerOutcome {
    /// Updates done.
    pub updates: u64,
    /// Counters at the end.
    pub counters: Counters,
    /// The last checkpoint written.
    pub last_checkpoint: Option<std::path::PathBuf>,
    /// The update of the run's newest checkpoint: the last one written here,
    /// else the one the run started from (none for a fresh start).
    pub checkpoint_updates: Option<u64>,
    /// Recent episodes at the end.
    pub window: EpisodeWindow,
    /// Whether the run was interrupted (drained) before its last update.
    pub interrupted: bool,
}

/// Runs the learner until the last update (or a drain) is checkpointed.
#[allow(clippy::too_many_arguments)]
pub fn run(
    plan: &RunPlan,
    mut learner: PpoLearner,
    mut counters: Counters,
    mut recent: RecentEpisodes,
    ckpts: &CheckpointDir,
    progress: &LearnerProgress,
    ep: &dyn Endpoint,
    on_ready: &mut dyn FnMut(),
) -> anyhow::Result<LearnerOutcome> {
    let cfg = &plan.cfg;
    let n_actors = cfg.runtime.env_actors;
    let m = plan.envs_per_actor;
    let horizon = cfg.ppo.horizon;
    // Minibatches per epoch, kept when fewer env actors remain.
    let minibatches = cfg.train.envs * horizon / cfg.ppo.minibatch_size;

    let mut fragments_sub = ep.subscriber(Topic::Fragments, 2 * n_actors + 2)?;
    let mut control_sub = ep.subscriber(Topic::Control, 16)?;
    let mut control_pub = ep.publisher(Topic::Control, 16)?;
    let mut weights_pub = ep.publisher(Topic::Weights, 64 * 1024)?;
    let mut stats_pub = ep.publisher(Topic::Stats, 8192)?;
    let mut waiter = ep.waiter()?;
    on_ready();

    publish_weights(&learner, &mut *weights_pub)?;
    let mut pending: BTreeMap<u64, Vec<Option<Fragment>>> = BTreeMap::new();
    let mut buffer = learner.new_buffer();
    let mut draining = false;
    let mut want_checkpoint = false;
    let mut best = f64::NEG_INFINITY;
    let mut last_checkpoint = None;
    let mut checkpoint_updates = (plan.start_updates > 0).then_some(plan.start_updates);
    let started = Instant::now();
    // Steady-state throughput is measured from the end of the first update on,
    // so actor start-up (process launch, colon meshes) does not count.
    let mut steady: Option<(Instant, u64)> = None;
    let mut rollout_started = Instant::now();
    let mut learner_s = 0.0;
    // Fragment payload bytes copied by the learner (decode + batch assembly) since the last update message.
    let mut copied_bytes = 0u64;
    // Fragment latencies (µs) since the last update message: this host's env actors, rollout hosts'.
    let local_actors = cfg.runtime.cluster.local_actors(n_actors);
    let mut latency: (Vec<u32>, Vec<u32>) = (Vec::new(), Vec::new());

    loop {
        while let Some(msg) = control_sub.recv_bytes()? {
            match Control::from_bytes(&msg) {
                Some(Control::Drain) => draining = true,
                Some(Control::CheckpointNow) => want_checkpoint = true,
                // The supervisor's Stop (a second Ctrl-C, a rollback after a
                // host loss): end now; the last checkpoint written stays.
                Some(Control::Stop) => {
                    return Ok(LearnerOutcome {
                        updates: learner.updates(),
                        counters,
                        last_checkpoint,
                        checkpoint_updates,
                        window: recent.window(),
                        interrupted: true,
                    });
                }
                None => {}
            }
        }
        let mut err = None;
        while fragments_sub.recv_with(&mut |buf| match Fragment::from_bytes(buf) {
            Ok(f) => {
                // Decoding copies the message out of the transport.
                copied_bytes += buf.len() as u64;
                let k = f.actor as usize;
                let us = (wire::now_ns().saturating_sub(f.sent_ns) / 1000).min(u32::MAX as u64) as u32;
                if k < local_actors { latency.0.push(us) } else { latency.1.push(us) }
                if k < n_actors && f.n_envs as usize == m && f.horizon as usize == horizon && f.first_env as usize == k * m {
                    // A fragment from before env actor k (re)joined (its lost host's) is stale.
                    if f.rollout < progress.members.lock().expect("members lock").active_from[k] {
                        return;
                    }
                    progress.received[k].fetch_max(f.rollout + 1, Ordering::SeqCst);
                    let slot = pending.entry(f.rollout).or_insert_with(|| vec![None; n_actors]);
                    slot[k] = Some(f);
                } else {
                    err = Some(anyhow::anyhow!("learner: fragment of actor {k} does not fit the run's layout"));
                }
            }
            Err(e) => err = Some(anyhow::anyhow!("learner: {}", e.0)),
        })? {
            if let Some(e) = err.take() {
                return Err(e);
            }
        }
        // Stale fragments (of rollouts already trained on, e.g. from a restarted actor) are dropped.
        let next = learner.updates();
        pending.retain(|&r, _| r >= next);
        // The env actors this rollout needs; taking it fixes its membership.
        let frags: Vec<Fragment> = {
            let mut members = progress.members.lock().expect("members lock");
            let needed: Vec<usize> = (0..n_actors).filter(|&k| members.needs(k, next)).collect();
            let complete = !needed.is_empty() && pending.get(&next).is_some_and(|v| needed.iter().all(|&k| v[k].is_some()));
            if !complete {
                drop(members);
                waiter.wait(Duration::from_millis(100))?;
                continue;
            }
            members.open = next + 1;
            let mut all = pending.remove(&next).expect("complete");
            needed.iter().map(|&k| all[k].take().expect("complete")).collect()
        };
        // Fewer env actors after a host loss (`on_host_loss = "continue"`):
        // the same number of minibatches over the smaller batch.
        let n = frags.len() * m;
        if n != learner.n_envs() {
            let mut ppo = cfg.ppo.clone();
            ppo.minibatch_size = n * horizon / minibatches;
            learner = PpoLearner::from_state(&ppo, n, learner.state()).context("the learner over the env actors left")?;
            buffer = learner.new_buffer();
        }

        // One batch, envs in global order: row (t, g) with g = k·M + e.
        let t0 = Instant::now();
        let mut reward_sum = 0.0f64;
        let mut episodes = 0u64;
        let mut max_lag = 0;
        for (j, f) in frags.iter().enumerate() {
            for t in 0..horizon {
                for e in 0..m {
                    let (src, dst) = (t * m + e, t * n + j * m + e);
                    buffer.obs[dst * OBS_DIM..(dst + 1) * OBS_DIM].copy_from_slice(&f.obs[src * OBS_DIM..(src + 1) * OBS_DIM]);
                    buffer.actions[dst * ACT..(dst + 1) * ACT].copy_from_slice(&f.actions[src * ACT..(src + 1) * ACT]);
                    buffer.mus[dst * ACT..(dst + 1) * ACT].copy_from_slice(&f.mus[src * ACT..(src + 1) * ACT]);
                    buffer.log_stds[dst * ACT..(dst + 1) * ACT].copy_from_slice(&f.log_stds[src * ACT..(src + 1) * ACT]);
                    buffer.log_probs[dst] = f.log_probs[src];
                    buffer.values[dst] = f.values[src];
                    buffer.rewards[dst] = f.rewards[src];
                    buffer.terminated[dst] = f.terminated[src];
                    buffer.truncated[dst] = f.truncated[src];
                    buffer.bootstrap_values[dst] = f.bootstrap[src];
                    reward_sum += f.rewards[src] as f64;
                }
            }
            buffer.last_values[j * m..(j + 1) * m].copy_from_slice(&f.last_values);
            // The batch assembly above copied every per-step field and the last values.
            copied_bytes += (horizon * m * ((OBS_DIM + 3 * ACT + 4) * 4 + 2) + m * 4) as u64;
            for e in &f.episodes {
                recent.push(e.episode_return, e.length as usize, e.success, e.progress);
                episodes += 1;
            }
            max_lag = max_lag.max(f.max_lag);
        }
        buffer.steps = horizon;
        let update = learner.update(&buffer)?;
        publish_weights(&learner, &mut *weights_pub)?;
        progress.updates.store(learner.updates(), Ordering::SeqCst);
        learner_s += t0.elapsed().as_secs_f64();
        let steps = (n * horizon) as u64;
        counters.env_steps += steps;
        counters.episodes += episodes;
        let it = IterationStats {
            rollout: RolloutStats {
                steps,
                episodes,
                mean_reward: reward_sum / steps as f64,
                wall_s: rollout_started.elapsed().as_secs_f64() - t0.elapsed().as_secs_f64(),
            },
            update,
            env_steps: counters.env_steps,
            episodes: counters.episodes,
            updates: learner.updates(),
            window: recent.window(),
        };
        rollout_started = Instant::now();
        let wall = started.elapsed().as_secs_f64();
        let sps = match steady {
            Some((t, steps)) => (counters.env_steps - steps) as f64 / t.elapsed().as_secs_f64().max(1e-9),
            None => {
                steady = Some((Instant::now(), counters.env_steps));
                steps as f64 / wall.max(1e-9)
            }
        };
        let msg = serde_json::json!({
            "kind": "update", "it": it, "sps": sps, "env_actors": frags.len(),
            "learner_share": learner_s / wall, "max_policy_lag": max_lag, "total_updates": plan.total_updates,
            "fragment_bytes_copied": copied_bytes,
            "fragment_local_us": std::mem::take(&mut latency.0), "fragment_remote_us": std::mem::take(&mut latency.1),
        });
        copied_bytes = 0;
        let update_row = msg.to_string();
        stats_pub.send_bytes(update_row.as_bytes())?;

        let updates = learner.updates();
        let has_states = frags.iter().all(|f| f.states.is_some());
        if has_states {
            let mut parked = progress.parked.lock().expect("parked lock");
            for f in &frags {
                parked[f.actor as usize] = f.states.clone();
            }
        }
        let last = updates >= plan.total_updates;
        let scheduled = updates % cfg.train.checkpoint_every == 0;
        if has_states && (scheduled || last || want_checkpoint || draining) {
            let states = all_states(plan, progress)?;
            let ckpt = checkpoint(plan, &learner, counters, &recent, &states, update_row.as_bytes())?;
            let w = it.window;
            let is_best = w.n > 0 && w.mean_return > best;
            if is_best {
                best = w.mean_return;
            }
            last_checkpoint = Some(ckpts.save(&ckpt, is_best)?);
            checkpoint_updates = Some(updates);
            want_checkpoint = false;
            let msg = serde_json::json!({"kind": "checkpoint", "updates": updates, "path": last_checkpoint});
            stats_pub.send_bytes(msg.to_string().as_bytes())?;
        }
        if last || (draining && has_states) {
            control_pub.send_bytes(&[Control::Stop.to_byte()])?;
            return Ok(LearnerOutcome {
                updates,
                counters,
                last_checkpoint,
                checkpoint_updates,
                window: recent.window(),
                interrupted: !last,
            });
        }
    }
}

/// Broadcasts the current weights as version `learner.updates()`.
fn publish_weights(learner: &PpoLearner, publ: &mut dyn Publisher) -> anyhow::Result<()> {
    let w = learner.policy_weights();
    publ.send_bytes(&wire::weights_message(w.version, &w.to_bytes()))?;
    Ok(())
}

/// Every env actor's env states (JSON `[EnvSnapshot]`) in global order for
/// a checkpoint: those of this rollout's fragments (just parked), and for an
/// env actor dropped after a host loss its newest parked ones, else its
/// envs' initial states.
fn all_states(plan: &RunPlan, progress: &LearnerProgress) -> anyhow::Result<Vec<Vec<u8>>> {
    let parked = progress.parked.lock().expect("parked lock").clone();
    parked
        .into_iter()
        .enumerate()
        .map(|(k, s)| match s {
            Some(s) => Ok(s),
            None => Ok(serde_json::to_vec(&super::env_actor::initial_snapshots(plan, k as u32)?)?),
        })
        .collect()
}

/// The run's state after this update: learner, counters, and every env's
/// state at the rollout boundary (`states`: per env actor, in global env order).
fn checkpoint(
    plan: &RunPlan,
    learner: &PpoLearner,
    counters: Counters,
    recent: &RecentEpisodes,
    states: &[Vec<u8>],
    update_row: &[u8],
) -> anyhow::Result<Checkpoint> {
    let mut tasks: Vec<TaskState> = Vec::with_capacity(plan.cfg.train.envs);
    let mut rngs = Vec::with_capacity(plan.cfg.train.envs);
    for s in states {
        let snaps: Vec<EnvSnapshot> = serde_json::from_slice(s).context("env states of a fragment do not decode")?;
        for s in snaps {
            tasks.push(s.task);
            rngs.push(s.rng);
        }
    }
    let rngs: Vec<(String, RngState)> = rngs.into_iter().enumerate().map(|(g, r)| (format!("actions/{g}"), r)).collect();
    Ok(Checkpoint {
        config_toml: plan.config_toml.clone(),
        counters,
        learner: learner.state(),
        rngs,
        blobs: {
            let mut b = vec![
                (TASKS_BLOB.to_string(), serde_json::to_vec(&tasks)?),
                (ENGINE_BLOB.to_string(), ENGINE_ACTORS.to_vec()),
                (RecentEpisodes::BLOB.to_string(), recent.to_blob()),
                (UPDATE_ROW_BLOB.to_string(), update_row.to_vec()),
            ];
            if let Some(d) = colonav::perception::weights_digest(&plan.cfg.nav)? {
                b.push((colonav::perception::WEIGHTS_BLOB.to_string(), d.into_bytes()));
            }
            b
        },
    })
}

/// Splits a checkpoint of the actor engine into the learner, the counters,
/// the recent-episode window and each env's snapshot.
pub fn restore(plan: &RunPlan, ckpt: &Checkpoint) -> anyhow::Result<(PpoLearner, Counters, RecentEpisodes, Vec<EnvSnapshot>)> {
    match ckpt.blob(ENGINE_BLOB) {
        Some(e) if e == ENGINE_ACTORS => {}
        _ => anyhow::bail!(
            "the checkpoint was written by the synchronous trainer; resume it with `colonav train --deterministic`"
        ),
    }
    let digest = colonav::perception::weights_digest(&plan.cfg.nav)?;
    colonav::perception::check_weights_digest(digest.as_deref(), ckpt.blob(colonav::perception::WEIGHTS_BLOB))
        .map_err(anyhow::Error::msg)?;
    let n = plan.cfg.train.envs;
    let learner = PpoLearner::from_state(&plan.cfg.ppo, n, ckpt.learner.clone())?;
    let tasks: Vec<TaskState> =
        serde_json::from_slice(ckpt.blob(TASKS_BLOB).context("checkpoint has no env states")?).context("env states do not decode")?;
    if tasks.len() != n {
        anyhow::bail!("checkpoint holds {} env states, the config runs train.envs = {n}", tasks.len());
    }
    let snaps = tasks
        .into_iter()
        .enumerate()
        .map(|(g, task)| {
            let rng = ckpt.rng(&format!("actions/{g}")).with_context(|| format!("checkpoint lacks the action RNG of env {g}"))?;
            Ok(EnvSnapshot { task, rng })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let recent = RecentEpisodes::from_checkpoint(ckpt)?;
    Ok((learner, ckpt.counters, recent, snaps))
}
