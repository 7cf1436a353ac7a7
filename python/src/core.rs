//! The Rust side of a Python env: one batch of [`NavTask`]s stepped together,
//! writing into caller buffers (the binding passes its numpy arrays).
//!
//! One [`Core::step`]:
//! 1. every task takes its action — with ground-truth depth each task is
//!    independent and the tasks are spread over the core's worker threads;
//!    with `nav.depth_source = "model"` one [`BatchStepper`] call steps them
//!    all (one DepthColNet pass per batch of frames);
//! 2. a task whose episode ended has already been reset by the domain
//!    ([`NavTask::step`]): the frame of the state reached is kept as the
//!    terminal observation ([`NavTask::step_observed`]), the new start's
//!    frame becomes the observation;
//! 3. per env: observation, reward and its terms, termination, contacts,
//!    progress and, at an episode end, the paper's metrics of that episode
//!    ([`episode_metrics`]) are written into the output buffers.
//!
//! Per task this is exactly [`NavTask::step`], so a Python env's trajectory
//! equals the domain's for the same seed and actions, bit for bit (tested
//! from Python against [`crate::reference`]).

use std::path::Path;
use std::sync::Arc;

use colonav::config::ExperimentConfig;
use colonav::eval::{EpisodeMetrics, episode_metrics};
use colonav::nav::OBS_DIM;
use colonav::perception::Perception;
use colonav::reward::Termination;
use colonav::sim::colon::ColonModel;
use colonav::sim::world::wall_shape;
use colonav::task::{BatchStepper, NavTask, TaskStep};
use colonav::train::derive_seed;
use rapier3d::prelude::SharedShape;
use rayon::prelude::*;

/// Columns of the per-step `f32` info array `[n, len]`.
pub const STEP_F32: [&str; 10] =
    ["r_dis", "r_dir", "r_succ", "r_step", "r_penalty", "r_rate", "progress", "s_mm", "target_x", "target_y"];
/// Columns of the per-step `i32` info array `[n, len]`; `termination` is a [`termination_code`].
pub const STEP_I32: [&str; 5] = ["tip_contact", "body_contacts", "target_lost", "centred", "termination"];
/// Columns of the per-episode `f64` array `[n, len]`, valid where an episode
/// ended this step (NaN for an undefined metric).
pub const EPISODE: [&str; 15] = [
    "return",
    "length",
    "success",
    "d_geo",
    "d_geo_true",
    "s_nav",
    "s_nav_literal",
    "s_nav_excess",
    "jerk_mm_s3",
    "collision_steps",
    "collision_events",
    "path_length_mm",
    "centerline_covered_mm",
    "progress",
    "duration_s",
];
/// Names of [`termination_code`]s, index = code.
pub const TERMINATIONS: [&str; 4] = ["", "reached_end", "too_many_collisions", "horizon"];

/// 0 while the episode goes on, else 1 + the index of the reason in [`TERMINATIONS`].
pub fn termination_code(t: Option<Termination>) -> i32 {
    match t {
        None => 0,
        Some(Termination::ReachedEnd) => 1,
        Some(Termination::TooManyCollisions) => 2,
        Some(Termination::Horizon) => 3,
    }
}

/// Why a batch could not be built or stepped: one line, as the CLI prints it.
#[derive(Debug)]
pub enum CoreError {
    /// The config, colon model or depth weights are unusable (the user's input).
    Config(String),
    /// The simulation failed (renderer or target extraction).
    Simulation(String),
    /// Bad actions (shape or value).
    Action(String),
}

/// An error and its sources joined by `": "` — exactly the line the CLI's
/// `main` prints after `error: `.
pub fn one_line(e: &dyn std::error::Error) -> String {
    let mut parts = vec![e.to_string()];
    let mut src = e.source();
    while let Some(s) = src {
        parts.push(s.to_string());
        src = s.source();
    }
    parts.join(": ")
}

/// Output buffers of one batch, row `i` for env `i` (`n` envs, `W × H` frames).
pub struct Outputs<'a> {
    /// Observation after the step (after an episode's reset: the new start's) `[n, 4]`.
    pub obs: &'a mut [f32],
    /// Observation of the state the step reached, before any reset `[n, 4]`.
    pub final_obs: &'a mut [f32],
    /// Frames: current RGB `[n, H, W, 3]` and depth mm `[n, H, W]`, and those
    /// of the states reached; `None` when the env keeps no frames.
    pub frames: Option<FrameOutputs<'a>>,
    /// `r_t` (the reward total) `[n]`.
    pub reward: &'a mut [f64],
    /// The episode ended in a terminal state (reached the end, too many collisions) `[n]`, 0/1.
    pub terminated: &'a mut [u8],
    /// The episode was cut at the horizon `[n]`, 0/1.
    pub truncated: &'a mut [u8],
    /// [`STEP_F32`] columns `[n, 10]`.
    pub step_f32: &'a mut [f32],
    /// [`STEP_I32`] columns `[n, 5]`.
    pub step_i32: &'a mut [i32],
    /// [`EPISODE`] columns `[n, 15]` (rows of envs whose episode ended).
    pub episode: &'a mut [f64],
}

/// The frame buffers of [`Outputs`].
pub struct FrameOutputs<'a> {
    /// Current RGB8 `[n, H, W, 3]`.
    pub rgb: &'a mut [u8],
    /// Current depth, mm `[n, H, W]`.
    pub depth: &'a mut [f32],
    /// RGB8 of the states reached `[n, H, W, 3]`.
    pub final_rgb: &'a mut [u8],
    /// Depth of the states reached, mm `[n, H, W]`.
    pub final_depth: &'a mut [f32],
}

/// One env's frame rows.
struct FrameRows<'a> {
    rgb: &'a mut [u8],
    depth: &'a mut [f32],
    final_rgb: &'a mut [u8],
    final_depth: &'a mut [f32],
}

/// What one env's step gave (before it is written out).
struct EnvOut {
    step: TaskStep,
    target: [f32; 2],
    tip_contact: bool,
    body_contacts: u32,
    s_mm: f32,
    metrics: Option<EpisodeMetrics>,
}

/// A batch of tasks; see the module docs.
pub struct Core {
    cfg: ExperimentConfig,
    model: Arc<ColonModel>,
    wall: SharedShape,
    tasks: Vec<NavTask>,
    fresh: Vec<bool>,
    stepper: Option<BatchStepper>,
    pool: Option<rayon::ThreadPool>,
}

impl Core {
    /// `n` tasks of `cfg` (validated), task `i` seeded `derive_seed(cfg.seed,
    /// "env", i)` as in `colonav train`; ground-truth steps spread over
    /// `threads` worker threads (1: on the calling thread).
    pub fn new(cfg: ExperimentConfig, n: usize, threads: usize) -> Result<Self, CoreError> {
        if n == 0 {
            return Err(CoreError::Config("num_envs = 0: give at least one env".into()));
        }
        let model = Arc::new(ColonModel::from_config(&cfg.colon, Path::new("")).map_err(|e| CoreError::Config(one_line(&e)))?);
        let wall = wall_shape(&model).map_err(|e| CoreError::Config(one_line(&e)))?;
        let perception = Perception::from_config(&cfg.nav).map_err(|e| CoreError::Config(one_line(&e)))?;
        let stepper = (!perception.is_ground_truth()).then(|| BatchStepper::new(perception));
        let pool = match threads {
            0 => return Err(CoreError::Config("threads = 0: give at least one thread".into())),
            1 => None,
            k => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(k)
                    .thread_name(|i| format!("colonav-env-{i}"))
                    .build()
                    .map_err(|e| CoreError::Config(format!("cannot start {k} worker threads: {e}")))?,
            ),
        };
        let mut core = Self { cfg, model, wall, tasks: Vec::with_capacity(n), fresh: vec![true; n], stepper, pool };
        for i in 0..n {
            let t = core.task(derive_seed(core.cfg.seed, "env", i as u64))?;
            core.tasks.push(t);
        }
        core.perceive()?;
        Ok(core)
    }

    /// A fresh task whose resets are drawn from `seed`.
    fn task(&self, seed: u64) -> Result<NavTask, CoreError> {
        NavTask::new(&self.cfg, Arc::clone(&self.model), self.wall.clone(), seed, true).map_err(|e| CoreError::Simulation(one_line(&e)))
    }

    /// Learned depth: the targets of every task's current frame by the network.
    fn perceive(&mut self) -> Result<(), CoreError> {
        if let Some(s) = &mut self.stepper {
            s.perceive(&mut self.tasks).map_err(|e| CoreError::Simulation(one_line(&e)))?;
        }
        Ok(())
    }

    /// The config.
    pub fn config(&self) -> &ExperimentConfig {
        &self.cfg
    }

    /// The colon model.
    pub fn model(&self) -> &ColonModel {
        &self.model
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.tasks.len()
    }

    /// Starts a new episode in every env: `seeds[i] = Some(s)` rebuilds env
    /// `i` with its resets drawn from task seed `s` (deterministic per seed);
    /// `None` takes the next start of its stream — unless the env has not
    /// stepped since its last start (after an episode end, or a reset), whose
    /// start is then kept, so that an env reset after every episode end walks
    /// the same starts as one reset by the domain. Writes the observations
    /// (and frames) into `out`.
    pub fn reset(&mut self, seeds: &[Option<u64>], out: &mut Outputs<'_>) -> Result<(), CoreError> {
        assert_eq!(seeds.len(), self.tasks.len(), "one seed per env");
        for (i, seed) in seeds.iter().enumerate() {
            match seed {
                Some(s) => self.tasks[i] = self.task(*s)?,
                None if self.fresh[i] => {}
                None => self.tasks[i].reset().map_err(|e| CoreError::Simulation(one_line(&e)))?,
            }
            self.fresh[i] = true;
        }
        self.perceive()?;
        let frames = out.frames.as_mut();
        let mut rows = frame_rows(frames, self.tasks.len());
        for (i, task) in self.tasks.iter().enumerate() {
            out.obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&task.observation());
            if let Some(r) = rows[i].as_mut() {
                let (rgb, depth) = task.frame();
                r.rgb.copy_from_slice(rgb);
                r.depth.copy_from_slice(depth);
            }
        }
        Ok(())
    }

    /// Checks a batch of actions `[n·3]`: every component finite.
    pub fn check_actions(&self, actions: &[f32]) -> Result<Vec<[f32; 3]>, CoreError> {
        let n = self.tasks.len();
        if actions.len() != 3 * n {
            return Err(CoreError::Action(format!("expected {} action values ({n} envs × 3), got {}", 3 * n, actions.len())));
        }
        let mut out = Vec::with_capacity(n);
        for (i, a) in actions.chunks_exact(3).enumerate() {
            if let Some(k) = a.iter().position(|x| !x.is_finite()) {
                let env = if n > 1 { format!(" of env {i}") } else { String::new() };
                return Err(CoreError::Action(format!(
                    "action{env} = [{}, {}, {}]: component {k} ({}) is not a finite number; actions are (pitch, yaw, axial) in [-1, 1] (values outside are clipped)",
                    a[0],
                    a[1],
                    a[2],
                    ["pitch", "yaw", "axial"][k]
                )));
            }
            out.push([a[0], a[1], a[2]]);
        }
        Ok(out)
    }

    /// One step of every env with `actions[i]` (checked by
    /// [`Core::check_actions`]); returns the number of episodes that ended.
    /// See the module docs.
    pub fn step(&mut self, actions: &[[f32; 3]], out: &mut Outputs<'_>) -> Result<usize, CoreError> {
        let n = self.tasks.len();
        assert_eq!(actions.len(), n, "one action per env");
        let eval = self.cfg.eval.clone();
        let mut rows = frame_rows(out.frames.as_mut(), n);
        let results: Vec<Result<EnvOut, CoreError>> = match (&mut self.stepper, &self.pool) {
            (None, Some(pool)) => pool.install(|| {
                self.tasks.par_iter_mut().zip(actions.par_iter()).zip(rows.par_iter_mut()).map(|((t, a), r)| step_one(t, *a, r.as_mut(), &eval)).collect()
            }),
            (None, None) => {
                self.tasks.iter_mut().zip(actions).zip(rows.iter_mut()).map(|((t, a), r)| step_one(t, *a, r.as_mut(), &eval)).collect()
            }
            (Some(stepper), _) => {
                let mut targets = vec![[0.0f32; 2]; n];
                let steps = stepper
                    .step_observed(&mut self.tasks, actions, &mut |i, f| {
                        targets[i] = [f.seen.target.x, f.seen.target.y];
                        if let Some(r) = rows[i].as_mut() {
                            r.final_rgb.copy_from_slice(f.rgb);
                            r.final_depth.copy_from_slice(f.depth);
                        }
                    })
                    .map_err(|e| CoreError::Simulation(one_line(&e)))?;
                steps
                    .into_iter()
                    .zip(&self.tasks)
                    .zip(rows.iter_mut())
                    .zip(targets)
                    .map(|(((step, task), r), target)| Ok(env_out(task, step, target, r.as_mut(), &eval)))
                    .collect()
            }
        };
        let mut ended = 0;
        for (i, res) in results.into_iter().enumerate() {
            let o = res?;
            let done = o.step.termination.is_some();
            ended += done as usize;
            self.fresh[i] = done;
            write_row(i, &self.tasks[i], &o, out);
        }
        Ok(ended)
    }
}

/// Splits the frame buffers into one set of rows per env (`None`s without frames).
fn frame_rows<'a>(frames: Option<&'a mut FrameOutputs<'_>>, n: usize) -> Vec<Option<FrameRows<'a>>> {
    match frames {
        None => (0..n).map(|_| None).collect(),
        Some(f) => {
            let px = f.depth.len() / n;
            f.rgb
                .chunks_exact_mut(3 * px)
                .zip(f.depth.chunks_exact_mut(px))
                .zip(f.final_rgb.chunks_exact_mut(3 * px).zip(f.final_depth.chunks_exact_mut(px)))
                .map(|((rgb, depth), (final_rgb, final_depth))| Some(FrameRows { rgb, depth, final_rgb, final_depth }))
                .collect()
        }
    }
}

/// One ground-truth step of one task (a worker thread's job).
fn step_one(task: &mut NavTask, action: [f32; 3], rows: Option<&mut FrameRows<'_>>, eval: &colonav::eval::EvalConfig) -> Result<EnvOut, CoreError> {
    let mut target = [0.0f32; 2];
    let mut rows = rows;
    let step = task
        .step_observed(action, |f| {
            target = [f.seen.target.x, f.seen.target.y];
            if let Some(r) = rows.as_mut() {
                r.final_rgb.copy_from_slice(f.rgb);
                r.final_depth.copy_from_slice(f.depth);
            }
        })
        .map_err(|e| CoreError::Simulation(one_line(&e)))?;
    Ok(env_out(task, step, target, rows, eval))
}

/// The outputs of a stepped task; copies its current frame and computes the
/// metrics of an episode that ended.
fn env_out(task: &NavTask, step: TaskStep, target: [f32; 2], rows: Option<&mut FrameRows<'_>>, eval: &colonav::eval::EvalConfig) -> EnvOut {
    if let Some(r) = rows {
        let (rgb, depth) = task.frame();
        r.rgb.copy_from_slice(rgb);
        r.depth.copy_from_slice(depth);
    }
    let env = task.last_env_step().expect("the task just stepped");
    let metrics = step.episode.as_ref().map(|ep| episode_metrics(&ep.record, eval));
    EnvOut { target, tip_contact: env.robot.tip_contact, body_contacts: env.robot.body_contacts, s_mm: env.tip.s, metrics, step }
}

/// Writes env `i`'s outputs into row `i` of the buffers.
fn write_row(i: usize, task: &NavTask, o: &EnvOut, out: &mut Outputs<'_>) {
    let r = &o.step.reward;
    out.obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&task.observation());
    out.final_obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&o.step.final_obs);
    out.reward[i] = r.total as f64;
    let truncated = o.step.termination.is_some_and(|t| task.bootstraps(t));
    out.truncated[i] = truncated as u8;
    out.terminated[i] = (o.step.termination.is_some() && !truncated) as u8;
    let length = task.env().model().length();
    let f = [r.dis, r.dir, r.succ, r.step, r.penalty, r.action_rate, o.s_mm / length, o.s_mm, o.target[0], o.target[1]];
    out.step_f32[i * STEP_F32.len()..(i + 1) * STEP_F32.len()].copy_from_slice(&f);
    let k = [o.tip_contact as i32, o.body_contacts as i32, r.lost as i32, r.success as i32, termination_code(o.step.termination)];
    out.step_i32[i * STEP_I32.len()..(i + 1) * STEP_I32.len()].copy_from_slice(&k);
    if let (Some(ep), Some(m)) = (&o.step.episode, &o.metrics) {
        let opt = |x: Option<f64>| x.unwrap_or(f64::NAN);
        let e = [
            ep.episode_return,
            ep.length as f64,
            m.success as u8 as f64,
            opt(m.d_geo),
            opt(m.d_geo_true),
            m.s_nav,
            m.s_nav_literal,
            m.s_nav_excess,
            opt(m.jerk_mm_s3),
            m.collision_steps as f64,
            m.collision_events as f64,
            m.path_length_mm,
            m.centerline_covered_mm,
            m.progress,
            m.duration_s,
        ];
        out.episode[i * EPISODE.len()..(i + 1) * EPISODE.len()].copy_from_slice(&e);
    }
}

/// Plain buffers for an [`Outputs`] (the Rust-only loops: reference and bench).
pub struct OwnedOutputs {
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    frames: Option<[Vec<u8>; 2]>,
    depths: Option<[Vec<f32>; 2]>,
    reward: Vec<f64>,
    terminated: Vec<u8>,
    truncated: Vec<u8>,
    step_f32: Vec<f32>,
    step_i32: Vec<i32>,
    episode: Vec<f64>,
}

impl OwnedOutputs {
    /// Buffers for `n` envs of `w × h` frames (`frames`: keep them).
    pub fn new(n: usize, w: usize, h: usize, frames: bool) -> Self {
        Self {
            obs: vec![0.0; n * OBS_DIM],
            final_obs: vec![0.0; n * OBS_DIM],
            frames: frames.then(|| [vec![0; n * w * h * 3], vec![0; n * w * h * 3]]),
            depths: frames.then(|| [vec![0.0; n * w * h], vec![0.0; n * w * h]]),
            reward: vec![0.0; n],
            terminated: vec![0; n],
            truncated: vec![0; n],
            step_f32: vec![0.0; n * STEP_F32.len()],
            step_i32: vec![0; n * STEP_I32.len()],
            episode: vec![0.0; n * EPISODE.len()],
        }
    }

    /// The buffers as [`Outputs`].
    pub fn outputs(&mut self) -> Outputs<'_> {
        let frames = match (&mut self.frames, &mut self.depths) {
            (Some([rgb, final_rgb]), Some([depth, final_depth])) => Some(FrameOutputs { rgb, depth, final_rgb, final_depth }),
            _ => None,
        };
        Outputs {
            obs: &mut self.obs,
            final_obs: &mut self.final_obs,
            frames,
            reward: &mut self.reward,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            step_f32: &mut self.step_f32,
            step_i32: &mut self.step_i32,
            episode: &mut self.episode,
        }
    }
}
