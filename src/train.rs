//! The synchronous, single-threaded trainer: `envs` navigation tasks stepped
//! in lock-step, one batched policy forward per step, a PPO update per
//! rollout of `ppo.horizon` steps.
//!
//! It is the reference the tests and `colonav train --deterministic` use:
//! given the config and seed its results are bitwise reproducible, and a run
//! resumed from a checkpoint continues exactly as if never interrupted. The
//! actor runtime reuses the same task, policy and update code.

use std::collections::VecDeque;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use rand_chacha::ChaCha8Rng;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::baselines::{BaselineTraining, Controller};
use crate::checkpoint::{Checkpoint, CheckpointError, Counters};
use crate::config::ExperimentConfig;
use crate::eval::{EpisodeMetrics, EpisodeRecord, EvalSummary, episode_metrics, summarize};
use crate::nav::OBS_DIM;
use crate::ppo::{ActOut, Policy, PpoError, PpoLearner, RngState, RolloutBuffer, UpdateStats};
use crate::sim::colon::ColonModel;
use crate::sim::world::{WorldError, wall_shape};
use crate::perception::Perception;
use crate::task::{BatchStepper, NavTask, TaskError, TaskState};

/// Action dimension: `(pitch, yaw, axial)`.
pub const ACT_DIM: usize = 3;

/// Name of the env-state blob in a checkpoint.
const TASKS_BLOB: &str = "tasks";
/// Name of the action-sampling RNG stream in a checkpoint.
const ACTIONS_RNG: &str = "actions";
/// Name of the baseline-training blob (C-PPO's λ, HI-PPO's visit counts) in a checkpoint.
const BASELINE_BLOB: &str = "baselines";

/// Why training could not go on.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The colon model's wall could not be built.
    #[error(transparent)]
    World(#[from] WorldError),
    /// The colon model could not be built from its config.
    #[error(transparent)]
    Model(#[from] crate::sim::colon::ColonModelError),
    /// A task step failed.
    #[error(transparent)]
    Task(#[from] TaskError),
    /// PPO rejected its input.
    #[error(transparent)]
    Ppo(#[from] PpoError),
    /// A checkpoint could not be used.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The depth network of `nav.depth_source = "model"` could not be loaded.
    #[error(transparent)]
    Perception(#[from] crate::perception::PerceptionError),
    /// A checkpoint belongs to a different run setup.
    #[error("checkpoint does not fit this run: {0}")]
    Incompatible(String),
}

/// A seed for stream `tag`/`index` derived from the run's master seed (FNV-1a).
pub fn derive_seed(seed: u64, tag: &str, index: u64) -> u64 {
    let mut h = crate::ppo::codec::Fnv1a64::new();
    h.write(&seed.to_le_bytes());
    h.write(tag.as_bytes());
    h.write(&index.to_le_bytes());
    h.finish()
}

/// The dotted keys whose values differ between two config texts, as
/// `key (checkpoint → now)`, at most eight of them.
pub fn config_differences(old: &str, new: &str) -> String {
    fn flatten(prefix: &str, v: &toml::Value, out: &mut std::collections::BTreeMap<String, String>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                    flatten(&key, v, out);
                }
            }
            other => {
                out.insert(prefix.to_string(), other.to_string());
            }
        }
    }
    let parse = |s: &str| {
        let mut m = std::collections::BTreeMap::new();
        if let Ok(t) = s.parse::<toml::Table>() {
            flatten("", &toml::Value::Table(t), &mut m);
        }
        m
    };
    let (a, b) = (parse(old), parse(new));
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    let none = "(absent)".to_string();
    let diffs: Vec<String> = keys
        .into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| format!("{k} ({} → {})", a.get(k).unwrap_or(&none), b.get(k).unwrap_or(&none)))
        .collect();
    match diffs.len() {
        0 => "formatting only".into(),
        n if n > 8 => format!("{} and {} more", diffs[..8].join(", "), n - 8),
        _ => diffs.join(", "),
    }
}

/// Statistics of one collected rollout.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RolloutStats {
    /// Transitions collected (`envs × horizon`).
    pub steps: u64,
    /// Episodes finished during the rollout.
    pub episodes: u64,
    /// Mean reward per transition.
    pub mean_reward: f64,
    /// Wall time of the collection, s.
    pub wall_s: f64,
}

/// Summary of the most recent finished episodes (a sliding window).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EpisodeWindow {
    /// Episodes in the window.
    pub n: usize,
    /// Mean undiscounted return.
    pub mean_return: f64,
    /// Mean length in steps.
    pub mean_length: f64,
    /// Fraction that reached the end of the colon.
    pub success_rate: f64,
    /// Mean centerline progress at the end, fraction of `L_c`.
    pub mean_progress: f64,
}

/// What one iteration (rollout + update) did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IterationStats {
    /// The rollout.
    pub rollout: RolloutStats,
    /// The PPO update.
    pub update: UpdateStats,
    /// Counters after the iteration.
    pub env_steps: u64,
    /// Episodes finished so far.
    pub episodes: u64,
    /// PPO updates so far.
    pub updates: u64,
    /// The recent episodes.
    pub window: EpisodeWindow,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct EpisodeStat {
    ret: f64,
    len: usize,
    success: bool,
    progress: f64,
}

/// The last [`WINDOW`] finished episodes, summarised as an [`EpisodeWindow`]
/// (the synchronous trainer's and the actor learner's progress statistics:
/// `success_rate`, `mean_return` of `metrics.csv` and the progress line).
/// It is part of every checkpoint (blob [`RecentEpisodes::BLOB`]), so a
/// resumed run reports the same window as an uninterrupted one.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecentEpisodes(VecDeque<EpisodeStat>);

impl RecentEpisodes {
    /// Name of the window's blob in a checkpoint.
    pub const BLOB: &'static str = "recent_episodes";

    /// Bytes of one episode in the blob: return (f64), length (u64),
    /// success (u8), progress (f64), little-endian.
    const BLOB_RECORD: usize = 8 + 8 + 1 + 8;

    /// The window as a checkpoint blob: one fixed-size little-endian record
    /// per episode, oldest first, so every value — NaN and ±inf included —
    /// comes back bit for bit.
    pub fn to_blob(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(self.0.len() * Self::BLOB_RECORD);
        for e in &self.0 {
            b.extend_from_slice(&e.ret.to_bits().to_le_bytes());
            b.extend_from_slice(&(e.len as u64).to_le_bytes());
            b.push(e.success as u8);
            b.extend_from_slice(&e.progress.to_bits().to_le_bytes());
        }
        b
    }

    /// The window of a checkpoint: its blob, or an empty window for a
    /// checkpoint written before the window was saved.
    pub fn from_checkpoint(ckpt: &Checkpoint) -> Result<Self, TrainError> {
        let Some(b) = ckpt.blob(Self::BLOB) else { return Ok(Self::default()) };
        let bad = |why: String| TrainError::Incompatible(format!("recent-episode window: {why}"));
        if b.len() % Self::BLOB_RECORD != 0 {
            return Err(bad(format!("{} bytes is not a whole number of {}-byte records", b.len(), Self::BLOB_RECORD)));
        }
        let n = b.len() / Self::BLOB_RECORD;
        if n > WINDOW {
            return Err(bad(format!("holds {n} episodes, at most {WINDOW}")));
        }
        let mut v = VecDeque::with_capacity(n);
        for r in b.chunks_exact(Self::BLOB_RECORD) {
            let word = |at: usize| u64::from_le_bytes(r[at..at + 8].try_into().expect("8 bytes"));
            let success = match r[16] {
                0 => false,
                1 => true,
                x => return Err(bad(format!("success flag {x} is neither 0 nor 1"))),
            };
            let len = usize::try_from(word(8)).map_err(|_| bad(format!("episode length {} does not fit", word(8))))?;
            v.push_back(EpisodeStat { ret: f64::from_bits(word(0)), len, success, progress: f64::from_bits(word(17)) });
        }
        Ok(Self(v))
    }

    /// Records a finished episode: its undiscounted return, length, whether it
    /// reached the end, and its final centerline progress (fraction of `L_c`).
    pub fn push(&mut self, episode_return: f64, length: usize, success: bool, progress: f64) {
        if self.0.len() == WINDOW {
            self.0.pop_front();
        }
        self.0.push_back(EpisodeStat { ret: episode_return, len: length, success, progress });
    }

    /// Means over the window (all zero when it is empty).
    pub fn window(&self) -> EpisodeWindow {
        let n = self.0.len();
        if n == 0 {
            return EpisodeWindow::default();
        }
        let f = n as f64;
        EpisodeWindow {
            n,
            mean_return: self.0.iter().map(|e| e.ret).sum::<f64>() / f,
            mean_length: self.0.iter().map(|e| e.len as f64).sum::<f64>() / f,
            success_rate: self.0.iter().filter(|e| e.success).count() as f64 / f,
            mean_progress: self.0.iter().map(|e| e.progress).sum::<f64>() / f,
        }
    }
}

/// The synchronous trainer. See the module docs.
pub struct SyncTrainer {
    cfg: ExperimentConfig,
    config_toml: String,
    tasks: Vec<NavTask>,
    stepper: BatchStepper,
    depth_digest: Option<String>,
    actions: Vec<[f32; 3]>,
    learner: PpoLearner,
    policy: Policy,
    act_rng: ChaCha8Rng,
    buffer: RolloutBuffer,
    act: ActOut,
    obs: Vec<f32>,
    counters: Counters,
    recent: RecentEpisodes,
    /// Episodes finished in the last rollout, for the logs.
    last_episodes: Vec<EpisodeLog>,
    baseline: Option<BaselineTraining>,
}

/// A finished episode of a rollout as the logs report it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeLog {
    /// Env steps of the run when it ended (`env_steps` before the rollout +
    /// `(k + 1) · envs` for step `k` of the rollout): its TensorBoard step.
    pub env_steps: u64,
    /// Undiscounted return.
    pub episode_return: f64,
    /// Length, steps.
    pub length: usize,
    /// Whether it reached the end of the colon.
    pub success: bool,
    /// Final centerline progress, fraction of `L_c`.
    pub progress: f64,
    /// The paper's metrics of the episode.
    pub metrics: EpisodeMetrics,
}

/// Length of the recent-episode window.
pub const WINDOW: usize = 100;

impl SyncTrainer {
    /// A fresh run of `cfg` (already validated), all streams derived from `cfg.seed`.
    pub fn new(cfg: &ExperimentConfig) -> Result<Self, TrainError> {
        Self::build(cfg, true)
    }

    /// A fresh run; `pretrain` runs HI-PPO's behaviour cloning (skipped when the
    /// learner is about to be replaced by a checkpoint's).
    fn build(cfg: &ExperimentConfig, pretrain: bool) -> Result<Self, TrainError> {
        let n = cfg.train.envs;
        // Mesh paths were made absolute by `ExperimentConfig::load`.
        let model = Arc::new(ColonModel::from_config(&cfg.colon, Path::new(""))?);
        let wall = wall_shape(&model)?;
        let mut tasks = (0..n)
            .map(|i| NavTask::new(cfg, Arc::clone(&model), wall.clone(), derive_seed(cfg.seed, "env", i as u64), true))
            .collect::<Result<Vec<_>, _>>()?;
        // Frames read as depth alone are rendered without colour (bitwise the
        // same depth); the logged frames take `Trainer::frame_with_rgb`.
        for t in &mut tasks {
            t.set_render_rgb(cfg.nav.reads_rgb());
        }
        let mut stepper = BatchStepper::new(Perception::from_config(&cfg.nav)?);
        stepper.perceive(&mut tasks)?;
        let depth_digest = crate::perception::weights_digest(&cfg.nav)?;
        let mut learner = PpoLearner::new(&cfg.ppo, OBS_DIM, ACT_DIM, n, derive_seed(cfg.seed, "learner", 0))?;
        let baseline = BaselineTraining::new(cfg)?;
        if let (Some(b), true) = (&baseline, pretrain) {
            b.pretrain(&mut learner, cfg.seed)?;
        }
        let policy = learner.policy();
        let buffer = learner.new_buffer();
        Ok(Self {
            cfg: cfg.clone(),
            config_toml: cfg.to_toml_string(),
            tasks,
            stepper,
            depth_digest,
            actions: vec![[0.0; 3]; n],
            learner,
            policy,
            act_rng: ChaCha8Rng::seed_from_u64(derive_seed(cfg.seed, "actions", 0)),
            buffer,
            act: ActOut::default(),
            obs: vec![0.0; n * OBS_DIM],
            counters: Counters::default(),
            recent: RecentEpisodes::default(),
            last_episodes: Vec::new(),
            baseline,
        })
    }

    /// A fresh run of `cfg` whose policy starts from `source`'s weights and
    /// normalisers ([`crate::ppo::warm_start`]; optimiser, counters and envs
    /// fresh; HI-PPO's behaviour cloning is skipped). Fails in one line when
    /// the networks differ in shape.
    pub fn warm_start(cfg: &ExperimentConfig, source: &crate::ppo::LearnerState) -> Result<Self, TrainError> {
        let mut t = Self::build(cfg, false)?;
        let state = crate::ppo::warm_start(t.learner.state(), source).map_err(|e| TrainError::Incompatible(e.to_string()))?;
        t.learner = PpoLearner::from_state(&cfg.ppo, cfg.train.envs, state)?;
        t.policy = t.learner.policy();
        Ok(t)
    }

    /// Continues the run saved in `ckpt`: learner, counters, RNG streams and
    /// every env mid-episode are restored, so training goes on bitwise as if
    /// never stopped. `cfg` must be the checkpoint's config (same hash).
    pub fn resume(cfg: &ExperimentConfig, ckpt: Checkpoint) -> Result<Self, TrainError> {
        let toml = cfg.to_toml_string();
        // Compare resolved configs: older checkpoints may spell the same config
        // with keys since moved (e.g. `runtime.depth_source`).
        let theirs = ExperimentConfig::from_toml_str(&ckpt.config_toml, Path::new("checkpoint config"))
            .map(|c| c.to_toml_string())
            .unwrap_or_else(|_| ckpt.config_toml.clone());
        if toml != theirs {
            return Err(TrainError::Incompatible(format!(
                "config hash {:016x} differs from the checkpoint's {:016x}; changed: {}",
                crate::ppo::codec::fnv1a64(toml.as_bytes()),
                ckpt.config_hash(),
                config_differences(&ckpt.config_toml, &toml)
            )));
        }
        let mut t = Self::build(cfg, false)?;
        crate::perception::check_weights_digest(t.depth_digest.as_deref(), ckpt.blob(crate::perception::WEIGHTS_BLOB))
            .map_err(TrainError::Incompatible)?;
        t.learner = PpoLearner::from_state(&cfg.ppo, cfg.train.envs, ckpt.learner.clone())?;
        t.policy = t.learner.policy();
        t.counters = ckpt.counters;
        t.recent = RecentEpisodes::from_checkpoint(&ckpt)?;
        let actions = ckpt.rng(ACTIONS_RNG).ok_or_else(|| TrainError::Incompatible("no `actions` RNG stream".into()))?;
        t.act_rng = actions.restore();
        let blob = ckpt.blob(TASKS_BLOB).ok_or_else(|| TrainError::Incompatible("no env states".into()))?;
        let states: Vec<TaskState> =
            serde_json::from_slice(blob).map_err(|e| TrainError::Incompatible(format!("env states do not decode: {e}")))?;
        if states.len() != t.tasks.len() {
            return Err(TrainError::Incompatible(format!("{} env states for {} envs", states.len(), t.tasks.len())));
        }
        for (i, (task, st)) in t.tasks.iter_mut().zip(states).enumerate() {
            if !task.restore(st)? {
                return Err(TrainError::Incompatible(format!("env {i}: empty robot trail")));
            }
        }
        t.stepper.perceive(&mut t.tasks)?;
        if let Some(b) = &mut t.baseline {
            let blob = ckpt.blob(BASELINE_BLOB).ok_or_else(|| TrainError::Incompatible("no baseline state (λ, visit counts)".into()))?;
            let state = serde_json::from_slice(blob)
                .map_err(|e| TrainError::Incompatible(format!("baseline state does not decode: {e}")))?;
            b.restore(state).map_err(TrainError::Incompatible)?;
        }
        Ok(t)
    }

    /// The complete state at this update boundary.
    pub fn checkpoint(&self) -> Checkpoint {
        let states: Vec<TaskState> = self.tasks.iter().map(NavTask::state).collect();
        let mut blobs = vec![
            (TASKS_BLOB.to_string(), serde_json::to_vec(&states).expect("task states serialise")),
            (RecentEpisodes::BLOB.to_string(), self.recent.to_blob()),
        ];
        if let Some(b) = &self.baseline {
            blobs.push((BASELINE_BLOB.to_string(), serde_json::to_vec(b.state()).expect("baseline state serialises")));
        }
        if let Some(d) = &self.depth_digest {
            blobs.push((crate::perception::WEIGHTS_BLOB.to_string(), d.as_bytes().to_vec()));
        }
        Checkpoint {
            config_toml: self.config_toml.clone(),
            counters: self.counters,
            learner: self.learner.state(),
            rngs: vec![(ACTIONS_RNG.to_string(), RngState::capture(&self.act_rng))],
            blobs,
        }
    }

    /// Collects one rollout of `ppo.horizon` steps of every env:
    /// observe → batched policy forward → step every task → record, with
    /// truncated episodes bootstrapped from the value of their final state.
    pub fn collect_rollout(&mut self) -> Result<RolloutStats, TrainError> {
        let start = Instant::now();
        let n = self.tasks.len();
        self.buffer.clear();
        let mut rewards = vec![0.0f32; n];
        let mut terminated = vec![false; n];
        let mut truncated = vec![false; n];
        let mut bootstrap = vec![0.0f32; n];
        let mut final_obs = Vec::new();
        let mut reward_sum = 0.0f64;
        let mut episodes = 0u64;
        let mut finished = Vec::new();
        self.last_episodes.clear();
        if let Some(b) = &mut self.baseline {
            b.begin_rollout();
        }
        for k in 0..self.cfg.ppo.horizon {
            for (e, task) in self.tasks.iter().enumerate() {
                self.obs[e * OBS_DIM..(e + 1) * OBS_DIM].copy_from_slice(&task.observation());
            }
            self.policy.act(&self.obs, &mut self.act_rng, &mut self.act)?;
            final_obs.clear();
            for (e, a) in self.actions.iter_mut().enumerate() {
                a.copy_from_slice(&self.act.actions[e * ACT_DIM..(e + 1) * ACT_DIM]);
            }
            let outs = self.stepper.step(&mut self.tasks, &self.actions)?;
            for (e, (task, out)) in self.tasks.iter().zip(outs).enumerate() {
                rewards[e] = out.reward.total;
                reward_sum += out.reward.total as f64;
                if let Some(b) = &mut self.baseline {
                    let step = task.last_env_step().expect("the task just stepped");
                    rewards[e] += b.on_step(e, step, out.episode.is_some());
                }
                truncated[e] = out.termination.is_some_and(|t| task.bootstraps(t));
                terminated[e] = out.termination.is_some() && !truncated[e];
                if truncated[e] {
                    final_obs.extend_from_slice(&out.final_obs);
                }
                if let Some(ep) = out.episode {
                    episodes += 1;
                    let stat = EpisodeStat {
                        ret: ep.episode_return,
                        len: ep.length,
                        success: ep.termination.is_success(),
                        progress: ep.final_progress(),
                    };
                    finished.push(stat);
                    self.last_episodes.push(EpisodeLog {
                        env_steps: self.counters.env_steps + ((k + 1) * n) as u64,
                        episode_return: stat.ret,
                        length: stat.len,
                        success: stat.success,
                        progress: stat.progress,
                        metrics: episode_metrics(&ep.record, &self.cfg.eval),
                    });
                }
            }
            if !final_obs.is_empty() {
                let v = self.policy.values(&final_obs)?;
                let mut k = 0;
                for e in 0..n {
                    if truncated[e] {
                        bootstrap[e] = v[k];
                        k += 1;
                    }
                }
            }
            self.buffer.push(&self.obs, &self.act, &rewards, &terminated, &truncated, &bootstrap)?;
            for e in finished.drain(..) {
                self.recent.push(e.ret, e.len, e.success, e.progress);
            }
        }
        for (e, task) in self.tasks.iter().enumerate() {
            self.obs[e * OBS_DIM..(e + 1) * OBS_DIM].copy_from_slice(&task.observation());
        }
        let last = self.policy.values(&self.obs)?;
        self.buffer.set_last_values(&last)?;
        let steps = (n * self.cfg.ppo.horizon) as u64;
        self.counters.env_steps += steps;
        self.counters.episodes += episodes;
        Ok(RolloutStats { steps, episodes, mean_reward: reward_sum / steps as f64, wall_s: start.elapsed().as_secs_f64() })
    }

    /// One PPO update on the collected rollout; the acting policy then takes the new weights.
    pub fn update(&mut self) -> Result<UpdateStats, TrainError> {
        let stats = match &mut self.baseline {
            Some(b) => {
                b.before_update();
                let extras = b.extras(self.learner.updates());
                self.learner.update_with(&self.buffer, &extras)?
            }
            None => self.learner.update(&self.buffer)?,
        };
        self.policy.load(&self.learner.policy_weights())?;
        Ok(stats)
    }

    /// A rollout followed by an update.
    pub fn iteration(&mut self) -> Result<IterationStats, TrainError> {
        let rollout = self.collect_rollout()?;
        let update = self.update()?;
        Ok(IterationStats {
            rollout,
            update,
            env_steps: self.counters.env_steps,
            episodes: self.counters.episodes,
            updates: self.learner.updates(),
            window: self.window(),
        })
    }

    /// The recent-episode window.
    pub fn window(&self) -> EpisodeWindow {
        self.recent.window()
    }

    /// The envs' tasks (env 0's frame goes to the logs).
    pub fn tasks(&self) -> &[NavTask] {
        &self.tasks
    }

    /// Env `env`'s current frame with its colour ([`NavTask::frame_with_rgb`]:
    /// the trainer renders frames read as depth alone without it).
    ///
    /// # Panics
    /// If `env` is not below `train.envs`.
    pub fn frame_with_rgb(&mut self, env: usize) -> Result<(&[u8], &[f32]), TrainError> {
        Ok(self.tasks[env].frame_with_rgb()?)
    }

    /// The episodes that ended in the last rollout, in the order they ended.
    pub fn last_episodes(&self) -> &[EpisodeLog] {
        &self.last_episodes
    }

    /// Env steps, episodes so far.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// PPO updates so far (= policy version).
    pub fn updates(&self) -> u64 {
        self.learner.updates()
    }

    /// The acting policy.
    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    /// The learner.
    pub fn learner(&self) -> &PpoLearner {
        &self.learner
    }

    /// The run's config.
    pub fn config(&self) -> &ExperimentConfig {
        &self.cfg
    }

    /// The C-PPO / HI-PPO terms of this run (`None` for plain PPO).
    pub fn baseline(&self) -> Option<&BaselineTraining> {
        self.baseline.as_ref()
    }
}

/// The result of an evaluation: every episode's metrics, their summary and
/// the step records of the first episodes (for trajectory plots).
#[derive(Debug, Clone)]
pub struct EvalRun {
    /// Per-episode metrics.
    pub metrics: Vec<EpisodeMetrics>,
    /// Mean ± std of each metric.
    pub summary: EvalSummary,
    /// Records of the first `keep_records` episodes.
    pub records: Vec<EpisodeRecord>,
}

/// How [`evaluate_with`] gets each action: `act(task, k)`, `k` the episode index.
pub type ActFn<'a> = dyn FnMut(&NavTask, usize) -> Result<[f32; 3], TrainError> + 'a;

/// Runs `episodes` episodes on the colon `cfg.colon` selects, episode `k`
/// starting from `derive_seed(seed, "eval", k)`; `act(task, k)` gives each action
/// (`k` the episode index). Keeps the step records of the first `keep_records` episodes.
pub fn evaluate_with(
    cfg: &ExperimentConfig,
    episodes: usize,
    seed: u64,
    keep_records: usize,
    act: &mut ActFn<'_>,
) -> Result<EvalRun, TrainError> {
    evaluate_frames(cfg, episodes, seed, keep_records, true, act)
}

/// [`evaluate_with`], the task rendering colour only with `render_rgb`
/// ([`NavTask::set_render_rgb`]; off only where `act` reads no frame and the
/// navigation reads depth alone — the episodes are the same).
fn evaluate_frames(
    cfg: &ExperimentConfig,
    episodes: usize,
    seed: u64,
    keep_records: usize,
    render_rgb: bool,
    act: &mut ActFn<'_>,
) -> Result<EvalRun, TrainError> {
    let model = Arc::new(ColonModel::from_config(&cfg.colon, Path::new(""))?);
    let wall = wall_shape(&model)?;
    let mut metrics = Vec::with_capacity(episodes);
    let mut records = Vec::new();
    let mut stepper = BatchStepper::new(Perception::from_config(&cfg.nav)?);
    for k in 0..episodes {
        let mut task = NavTask::new(cfg, Arc::clone(&model), wall.clone(), derive_seed(seed, "eval", k as u64), true)?;
        task.set_render_rgb(render_rgb);
        let mut one = [task];
        stepper.perceive(&mut one)?;
        loop {
            let a = act(&one[0], k)?;
            let step = stepper.step(&mut one, &[a])?.pop().expect("one task, one step");
            if let Some(ep) = step.episode {
                metrics.push(episode_metrics(&ep.record, &cfg.eval));
                if k < keep_records {
                    records.push(ep.record);
                }
                break;
            }
        }
    }
    let summary = summarize(&metrics);
    Ok(EvalRun { metrics, summary, records })
}

/// [`evaluate_with`] for a [`Controller`] (e.g. the scripted expert), reset
/// before episode `k` with `derive_seed(seed, "eval-controller", k)`.
pub fn evaluate_controller(
    cfg: &ExperimentConfig,
    controller: &mut dyn Controller,
    episodes: usize,
    seed: u64,
    keep_records: usize,
) -> Result<EvalRun, TrainError> {
    let mut current = usize::MAX;
    evaluate_with(cfg, episodes, seed, keep_records, &mut |task, k| {
        if k != current {
            controller.reset(derive_seed(seed, "eval-controller", k as u64));
            current = k;
        }
        Ok(controller.act(task))
    })
}

/// [`evaluate`] that also keeps the first `keep_records` episode records.
/// The policy reads only the observation, so frames are rendered without
/// colour where the navigation reads depth alone (`NavConfig::reads_rgb`).
pub fn evaluate_policy(
    cfg: &ExperimentConfig,
    policy: &mut Policy,
    episodes: usize,
    seed: u64,
    keep_records: usize,
) -> Result<EvalRun, TrainError> {
    let mut out = ActOut::default();
    evaluate_frames(cfg, episodes, seed, keep_records, cfg.nav.reads_rgb(), &mut |task, _| {
        policy.act_deterministic(&task.observation(), &mut out)?;
        Ok([out.actions[0], out.actions[1], out.actions[2]])
    })
}

/// Runs `episodes` evaluation episodes of `policy` (deterministic: the
/// Gaussian mean, clipped) on the colon `cfg.colon` selects, with starts drawn
/// from `seed`, and returns each episode's metrics and their summary.
pub fn evaluate(
    cfg: &ExperimentConfig,
    policy: &mut Policy,
    episodes: usize,
    seed: u64,
) -> Result<(Vec<EpisodeMetrics>, EvalSummary), TrainError> {
    let run = evaluate_policy(cfg, policy, episodes, seed, 0)?;
    Ok((run.metrics, run.summary))
}
