//! The navigation task: one [`ColonEnv`] wrapped as an MDP step for PPO.
//!
//! One step (paper, Fig. "vision-based DRL navigation framework"):
//! 1. the frame of state `s_t` has given the navigation target `c_t`
//!    (depth quantile or dark lumen) and the observation `o_t`;
//! 2. the policy's action `a_t` is applied, insertion gated by `c_t`
//!    (target–centre distance / half-diagonal < 0.35);
//! 3. the reward `r_t = R(s_t, a_t)` is computed from `c_t` and `a_t` — the
//!    target the action responded to, so `r_dir` scores steering toward it;
//! 4. the new frame is rendered and its target `c_{t+1}` extracted;
//! 5. termination is checked (end reached, too many collision steps, horizon);
//!    a finished episode is recorded and the env reset.
//!
//! [`NavTask::step`] takes depth for the target from the renderer's ground
//! truth; [`batch::BatchStepper`] steps many tasks with any
//! [`crate::perception::Perception`] (e.g. DepthColNet), and the actor runtime
//! uses the split step ([`NavTask::advance`], then [`NavTask::complete`]).

pub mod batch;

pub use batch::BatchStepper;

use std::sync::Arc;

use rapier3d::prelude::SharedShape;

use crate::config::ExperimentConfig;
use crate::eval::{EpisodeRecord, StepRecord};
use crate::nav::{
    NavConfig, NavError, NavScratch, NavTarget, OBS_DIM, forward_gate, half_diagonal,
    observation, target_centre_distance,
};
use crate::perception::{Perceived, perceive_ground_truth};
use crate::reward::{RewardConfig, RewardState, RewardTarget, RewardTerms, Termination, termination};
use crate::sim::camera::RenderError;
use crate::sim::colon::ColonModel;
use crate::sim::env::{ColonEnv, EnvState, EnvStep};

/// A step of the task could not be computed.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    /// The camera could not render.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// The navigation target could not be extracted.
    #[error(transparent)]
    Nav(#[from] NavError),
}

/// Result of one task step.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskStep {
    /// The reward terms of `r_t`.
    pub reward: RewardTerms,
    /// Why the episode ended at this step, if it did.
    pub termination: Option<Termination>,
    /// Observation of the state reached by this step, before any reset
    /// (for bootstrapping truncated episodes).
    pub final_obs: [f32; OBS_DIM],
    /// The finished episode, if this step ended one.
    pub episode: Option<FinishedEpisode>,
}

/// A finished episode's summary and record.
#[derive(Debug, Clone, PartialEq)]
pub struct FinishedEpisode {
    /// Undiscounted sum of rewards.
    pub episode_return: f64,
    /// Number of steps.
    pub length: usize,
    /// Why it ended.
    pub termination: Termination,
    /// Step-by-step record for the paper's metrics (empty unless recording).
    pub record: EpisodeRecord,
}

impl FinishedEpisode {
    /// Centerline progress at the episode's last step, fraction of `L_c` (0 if it had no step recorded).
    pub fn final_progress(&self) -> f64 {
        self.record.steps.last().map_or(0.0, |s| s.s_mm as f64 / self.record.colon_length_mm as f64)
    }
}

/// A task's dynamic state mid-episode; [`NavTask::restore`] continues bitwise.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TaskState {
    /// The env.
    pub env: EnvState,
    /// The reward window.
    pub reward: RewardState,
    /// Steps of the current episode.
    pub steps: usize,
    /// Steps with a wall contact in the current episode.
    pub collision_steps: usize,
    /// Return so far.
    pub episode_return: f64,
    /// The current episode's record (empty unless recording).
    pub record: EpisodeRecord,
}

/// The navigation MDP over one env.
pub struct NavTask {
    env: ColonEnv,
    nav: NavConfig,
    reward_cfg: RewardConfig,
    reward: RewardState,
    scratch: NavScratch,
    rgb: Vec<u8>,
    depth: Vec<f32>,
    target: NavTarget,
    truth: NavTarget,
    steps: usize,
    collision_steps: usize,
    episode_return: f64,
    record_episodes: bool,
    record: EpisodeRecord,
    dt_s: f64,
    last_env_step: Option<EnvStep>,
    /// Whether the task's own renders include colour ([`NavTask::set_render_rgb`]).
    render_rgb: bool,
    /// `rgb` is older than `depth` (rendered depth-only since).
    rgb_stale: bool,
}

impl NavTask {
    /// Whether PPO bootstraps an episode that ended with `t`
    /// ([`RewardConfig::bootstraps`] of this task's reward config).
    pub fn bootstraps(&self, t: crate::reward::Termination) -> bool {
        self.reward_cfg.bootstraps(t)
    }

    /// A task on `model` (wall collider `wall`), resets drawn from `seed`.
    /// `record_episodes` keeps a [`StepRecord`] per step for the metrics.
    /// The first frame is perceived with ground-truth depth; with
    /// `nav.depth_source = "model"` call [`BatchStepper::perceive`] (or
    /// [`NavTask::set_perceived`]) before the first step.
    pub fn new(
        cfg: &ExperimentConfig,
        model: Arc<ColonModel>,
        wall: SharedShape,
        seed: u64,
        record_episodes: bool,
    ) -> Result<Self, TaskError> {
        let env = ColonEnv::new(cfg, model, wall, seed);
        let (w, h) = (cfg.camera.width as usize, cfg.camera.height as usize);
        let mut task = Self {
            env,
            nav: cfg.nav.clone(),
            reward_cfg: cfg.reward.clone(),
            reward: RewardState::new(),
            scratch: NavScratch::new(),
            rgb: vec![0; 3 * w * h],
            depth: vec![0.0; w * h],
            target: NavTarget::centre(w as u32, h as u32, crate::nav::TargetSource::NoValidPixels, 0),
            truth: NavTarget::centre(w as u32, h as u32, crate::nav::TargetSource::NoValidPixels, 0),
            steps: 0,
            collision_steps: 0,
            episode_return: 0.0,
            record_episodes,
            record: EpisodeRecord::default(),
            dt_s: cfg.robot.dt_s as f64,
            last_env_step: None,
            render_rgb: true,
            rgb_stale: false,
        };
        task.begin_episode()?;
        Ok(task)
    }

    /// Abandons the current episode (it is not recorded) and starts a new
    /// one from the next start of the task's reset stream, perceived with
    /// ground-truth depth as after [`NavTask::new`] (with `nav.depth_source =
    /// "model"`, re-perceive with [`BatchStepper::perceive`]). The Python
    /// binding's `reset()` without a seed.
    pub fn reset(&mut self) -> Result<(), TaskError> {
        self.begin_episode()
    }

    /// Resets counters and the env, renders the first frame.
    fn begin_episode(&mut self) -> Result<(), TaskError> {
        self.reset_episode();
        self.perceive()
    }

    /// Resets counters and the env to a new start (not rendered).
    fn reset_episode(&mut self) {
        self.env.reset();
        self.reward.reset();
        self.steps = 0;
        self.collision_steps = 0;
        self.episode_return = 0.0;
        self.record = EpisodeRecord { colon_length_mm: self.env.model().length(), ..EpisodeRecord::default() };
    }

    /// Renders the tip camera into the task's frame ([`NavTask::frame`])
    /// without extracting a target (see [`batch::BatchStepper`]).
    pub fn render(&mut self) -> Result<(), TaskError> {
        if self.render_rgb {
            self.env.render(&mut self.rgb, &mut self.depth)?;
            self.rgb_stale = false;
        } else {
            self.env.render_depth(&mut self.depth)?;
            self.rgb_stale = true;
        }
        Ok(())
    }

    /// Whether the task renders colour with every frame (the default) or
    /// depth alone (bitwise the same depth; ≈ 30 % less camera time). Only
    /// for tasks whose frames are read as depth — `!nav.reads_rgb()` and no
    /// RGB observation or image log: while off, the RGB of [`NavTask::frame`]
    /// and [`Reached`] is that of the last colour frame, and
    /// [`NavTask::frame_with_rgb`] gives the current one. Rewards, targets and
    /// episodes do not depend on it.
    pub fn set_render_rgb(&mut self, on: bool) {
        self.render_rgb = on;
    }

    /// The current frame with its colour, rendered now if the task has drawn
    /// depth alone since ([`NavTask::set_render_rgb`]; the depth is re-drawn
    /// bitwise the same).
    pub fn frame_with_rgb(&mut self) -> Result<(&[u8], &[f32]), TaskError> {
        if self.rgb_stale {
            self.env.render(&mut self.rgb, &mut self.depth)?;
            self.rgb_stale = false;
        }
        Ok((&self.rgb, &self.depth))
    }

    /// The task's `[nav]` settings.
    pub fn nav(&self) -> &NavConfig {
        &self.nav
    }

    /// Renders the tip camera and perceives the frame with ground-truth depth.
    fn perceive(&mut self) -> Result<(), TaskError> {
        self.render()?;
        let cam = self.env.camera();
        let (w, h) = (cam.width as usize, cam.height as usize);
        let seen = perceive_ground_truth(&self.nav, w, h, &self.rgb, &self.depth, &mut self.scratch)?;
        (self.target, self.truth) = (seen.target, seen.truth);
        Ok(())
    }

    /// The dynamic state, for checkpoints.
    pub fn state(&self) -> TaskState {
        TaskState {
            env: self.env.state(),
            reward: self.reward.clone(),
            steps: self.steps,
            collision_steps: self.collision_steps,
            episode_return: self.episode_return,
            record: self.record.clone(),
        }
    }

    /// Continues from `state` (of a task with the same config and model): the
    /// frame and targets are re-derived from the restored pose, with
    /// ground-truth depth — as after [`NavTask::new`], re-perceive with the
    /// run's perception before the next step.
    pub fn restore(&mut self, state: TaskState) -> Result<bool, TaskError> {
        if !self.env.restore(state.env) {
            return Ok(false);
        }
        self.reward = state.reward;
        self.steps = state.steps;
        self.collision_steps = state.collision_steps;
        self.episode_return = state.episode_return;
        self.record = state.record;
        self.perceive()?;
        Ok(true)
    }

    /// The observation `o_t` of the current state.
    pub fn observation(&self) -> [f32; OBS_DIM] {
        observation(&self.target, self.nav.literal_paper_delta)
    }

    /// What the env did in the most recent [`NavTask::step`] (contacts, the tip's
    /// centerline projection and local radius), from before any episode reset;
    /// `None` before the first step.
    pub fn last_env_step(&self) -> Option<&EnvStep> {
        self.last_env_step.as_ref()
    }

    /// The current (perceived) navigation target.
    pub fn target(&self) -> &NavTarget {
        &self.target
    }

    /// The depth-quantile target of the current frame's ground-truth depth
    /// ([`crate::perception::Perceived::truth`]).
    pub fn truth(&self) -> &NavTarget {
        &self.truth
    }

    /// The env.
    pub fn env(&self) -> &ColonEnv {
        &self.env
    }

    /// The current frame: RGB8 `[H·W·3]` and depth in mm `[H·W]` (the RGB
    /// of the last colour frame if [`NavTask::set_render_rgb`] is off).
    pub fn frame(&self) -> (&[u8], &[f32]) {
        (&self.rgb, &self.depth)
    }

    /// Applies `action` (clamped to `[-1, 1]³`) and advances one step; see the module docs.
    ///
    /// Equals [`NavTask::advance`], then [`NavTask::perceive`] of the state
    /// reached, then [`NavTask::complete`] with its target — the path the
    /// actor runtime takes with the target computed elsewhere.
    pub fn step(&mut self, action: [f32; 3]) -> Result<TaskStep, TaskError> {
        self.step_observed(action, |_| {})
    }

    /// [`NavTask::step`] that also shows `reached` the frame of the state the
    /// step reached, with its targets, before any episode reset replaces it
    /// (the Python binding returns it as the terminal observation).
    pub fn step_observed(&mut self, action: [f32; 3], reached: impl FnOnce(Reached<'_>)) -> Result<TaskStep, TaskError> {
        let advanced = self.advance(action);
        self.perceive()?;
        let seen = Perceived { target: self.target, truth: self.truth };
        reached(Reached { rgb: &self.rgb, depth: &self.depth, seen });
        let episode = self.complete(advanced, seen);
        let final_obs = observation(&seen.target, self.nav.literal_paper_delta);
        if episode.is_some() {
            self.perceive()?;
        }
        Ok(TaskStep { reward: advanced.reward, termination: advanced.termination, final_obs, episode })
    }

    /// Phase 1 of a step (steps 2, 3 and 5 of the module docs): the action,
    /// gated by the current target `c_t`, moves the robot; `r_t = R(s_t, a_t)`
    /// is computed from `c_t`; termination is decided. The frame of the state
    /// reached is not rendered: call [`NavTask::render_into`] (or let
    /// [`NavTask::step`] do it), find its target, then [`NavTask::complete`].
    pub fn advance(&mut self, action: [f32; 3]) -> Advanced {
        let a = action.map(|x| if x.is_finite() { x.clamp(-1.0, 1.0) } else { 0.0 });
        let gate = forward_gate(&self.target, self.nav.gate_threshold);
        let out = self.env.step(a, gate);
        self.last_env_step = Some(out);
        let paid_on = match self.reward_cfg.target {
            RewardTarget::Perceived => &self.target,
            RewardTarget::GroundTruth => &self.truth,
        };
        let contact = out.robot.tip_contact || out.robot.body_contacts > 0;
        let reward = self.reward.step(&self.reward_cfg, paid_on, a, contact);
        self.steps += 1;
        self.collision_steps += contact as usize;
        self.episode_return += reward.total as f64;
        let termination =
            termination(&self.reward_cfg, out.tip.s, self.env.model().length(), self.collision_steps, self.steps);
        let cam = self.env.camera();
        let pending = StepRecord {
            t_s: self.steps as f64 * self.dt_s,
            tip_mm: self.env.robot().tip_position(),
            target_px: [0.0, 0.0],
            image_size: [cam.width, cam.height],
            d_px: 0.0,
            true_d_px: 0.0,
            d_max_px: half_diagonal(cam.width, cam.height),
            tip_contacts: out.robot.tip_contact as u32,
            body_contacts: out.robot.body_contacts,
            centerline_point_mm: out.tip.closest,
            s_mm: out.tip.s,
            radius_mm: out.local_radius,
        };
        Advanced { reward, termination, pending }
    }

    /// Phase 2 of a step: `seen` holds `c_{t+1}`, the navigation target of the
    /// frame of the state [`NavTask::advance`] reached, and its truth. They
    /// become current and complete the step's record. If the step ended the
    /// episode, the episode is returned and the env reset to a new start, whose
    /// frame the caller must perceive next (its targets replace these).
    pub fn complete(&mut self, advanced: Advanced, seen: Perceived) -> Option<FinishedEpisode> {
        match self.end_episode(advanced) {
            Ok(ending) => Some(ending.finish(seen)),
            Err(advanced) => {
                self.continue_episode(advanced, seen);
                None
            }
        }
    }

    /// Phase 2 of a step that did not end the episode: `seen` is the frame of
    /// the state reached; its targets become current and complete the step's record.
    pub fn continue_episode(&mut self, advanced: Advanced, seen: Perceived) {
        debug_assert!(advanced.termination.is_none(), "the step ended the episode: use end_episode");
        (self.target, self.truth) = (seen.target, seen.truth);
        if self.record_episodes {
            self.record.steps.push(advanced.pending.with_seen(&seen));
        }
    }

    /// Phase 2 of a step that ended the episode, before the target of its
    /// last frame is known: the episode is taken out and the env reset to a
    /// new start (render it next). The last step's record is completed by
    /// [`EndingEpisode::finish`] once that target is known. Hands `advanced`
    /// back when the step did not end the episode.
    pub fn end_episode(&mut self, advanced: Advanced) -> Result<EndingEpisode, Advanced> {
        let Some(termination) = advanced.termination else {
            return Err(advanced);
        };
        let ending = EndingEpisode {
            record: std::mem::take(&mut self.record),
            pending: self.record_episodes.then_some(advanced.pending),
            episode_return: self.episode_return,
            length: self.steps,
            termination,
        };
        self.reset_episode();
        Ok(ending)
    }

    /// Sets the targets of the current frame (e.g. after a reset or a
    /// restore, from the actor runtime's inference).
    pub fn set_perceived(&mut self, seen: Perceived) {
        (self.target, self.truth) = (seen.target, seen.truth);
    }

    /// Renders the current state's frame into caller buffers: RGB8 `[H·W·3]`,
    /// depth in mm `[H·W]` (the actor runtime renders into shared memory).
    pub fn render_into(&mut self, rgb: &mut [u8], depth: &mut [f32]) -> Result<(), TaskError> {
        self.env.render(rgb, depth)?;
        Ok(())
    }

    /// [`NavTask::render_into`] without the colour: depth in mm `[H·W]`,
    /// bitwise the depth `render_into` writes (for frames read as depth alone).
    pub fn render_depth_into(&mut self, depth: &mut [f32]) -> Result<(), TaskError> {
        self.env.render_depth(depth)?;
        Ok(())
    }

    /// Perceives a frame with ground-truth depth and this task's `nav`
    /// settings (depth quantile or dark lumen), using `scratch`.
    pub fn target_of(nav: &NavConfig, width: usize, height: usize, rgb: &[u8], depth: &[f32], scratch: &mut NavScratch) -> Result<Perceived, TaskError> {
        Ok(perceive_ground_truth(nav, width, height, rgb, depth, scratch)?)
    }
}

/// The frame of the state a step reached, before any episode reset: RGB8
/// `[H·W·3]`, ground-truth depth in mm `[H·W]`, and its perceived targets.
#[derive(Debug, Clone, Copy)]
pub struct Reached<'a> {
    /// RGB8 `[H·W·3]` (of the last colour frame while
    /// [`NavTask::set_render_rgb`] is off).
    pub rgb: &'a [u8],
    /// Ground-truth z-depth in mm `[H·W]`.
    pub depth: &'a [f32],
    /// The frame's perceived target `c_{t+1}` and its truth.
    pub seen: Perceived,
}

/// An episode whose last step is done but whose last frame's target is not yet known.
#[derive(Debug, Clone, PartialEq)]
#[must_use = "the episode is finished by EndingEpisode::finish"]
pub struct EndingEpisode {
    record: EpisodeRecord,
    pending: Option<StepRecord>,
    episode_return: f64,
    length: usize,
    termination: Termination,
}

impl EndingEpisode {
    /// Why the episode ended.
    pub fn termination(&self) -> Termination {
        self.termination
    }

    /// Completes the record with `seen`, the targets of the episode's last frame.
    pub fn finish(self, seen: Perceived) -> FinishedEpisode {
        let mut record = self.record;
        if let Some(p) = self.pending {
            record.steps.push(p.with_seen(&seen));
        }
        record.success = self.termination.is_success();
        record.termination = Some(self.termination);
        FinishedEpisode { episode_return: self.episode_return, length: self.length, termination: self.termination, record }
    }
}

impl StepRecord {
    /// The record with the perceived target `p_i`, its distance `d_i` to the
    /// image centre and the truth's distance.
    fn with_seen(mut self, seen: &Perceived) -> Self {
        self.target_px = [seen.target.x, seen.target.y];
        self.d_px = target_centre_distance(&seen.target);
        self.true_d_px = target_centre_distance(&seen.truth);
        self
    }
}

/// What [`NavTask::advance`] did; hand it to [`NavTask::complete`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[must_use = "a step is finished only by NavTask::complete"]
pub struct Advanced {
    /// The reward terms of `r_t`.
    pub reward: RewardTerms,
    /// Why the episode ends at this step, if it does.
    pub termination: Option<Termination>,
    /// The step's record, lacking the target of the state reached.
    pending: StepRecord,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::world::wall_shape;

    /// A task that renders depth alone steps through the same MDP — rewards,
    /// observations, targets, depth and episodes — as one that renders
    /// colour, across episode ends; `frame_with_rgb` gives the colour frame
    /// of the current state, and the split step's `render_depth_into` the
    /// depth of `render_into`.
    #[test]
    fn depth_only_rendering_changes_nothing_but_the_colour() {
        let mut cfg = ExperimentConfig::default();
        cfg.camera.width = 32;
        cfg.camera.height = 32;
        cfg.reward.horizon_steps = 29;
        cfg.reward.max_collisions = 5;
        assert!(!cfg.nav.reads_rgb(), "ground-truth depth-quantile targets read depth alone");
        let model = Arc::new(ColonModel::from_config(&cfg.colon, std::path::Path::new("")).unwrap());
        let wall = wall_shape(&model).unwrap();
        let mut full = NavTask::new(&cfg, Arc::clone(&model), wall.clone(), 7, true).unwrap();
        let mut lean = NavTask::new(&cfg, Arc::clone(&model), wall.clone(), 7, true).unwrap();
        let mut split = NavTask::new(&cfg, model, wall, 7, true).unwrap();
        lean.set_render_rgb(false);
        let n = 32 * 32;
        let (mut rgb, mut depth, mut depth2) = (vec![0u8; 3 * n], vec![0f32; n], vec![f32::NAN; n]);
        let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let mut episodes = 0;
        for t in 0..120 {
            let act = [((t * 5) % 9) as f32 / 4.5 - 1.0, ((t * 3) % 7) as f32 / 3.5 - 1.0, 0.6];
            let a = full.step(act).unwrap();
            let b = lean.step(act).unwrap();
            assert_eq!((a.reward, a.termination, a.final_obs), (b.reward, b.termination, b.final_obs), "step {t}");
            assert_eq!(a.episode, b.episode, "step {t}");
            episodes += a.episode.is_some() as usize;
            assert_eq!((full.target(), full.truth()), (lean.target(), lean.truth()), "step {t}");
            assert_eq!(bits(full.frame().1), bits(lean.frame().1), "step {t}");
            if t % 10 == 3 {
                let (full_rgb, full_depth) = (full.frame().0.to_vec(), bits(full.frame().1));
                assert_ne!(lean.frame().0, &full_rgb[..], "step {t}: the lean task's colour is stale");
                let (rgb_now, depth_now) = lean.frame_with_rgb().unwrap();
                assert_eq!(rgb_now, &full_rgb[..], "step {t}");
                assert_eq!(bits(depth_now), full_depth, "step {t}");
            }
            let adv = split.advance(act);
            split.render_into(&mut rgb, &mut depth).unwrap();
            split.render_depth_into(&mut depth2).unwrap();
            assert_eq!(bits(&depth), bits(&depth2), "step {t}");
            let target = NavTask::target_of(&cfg.nav, 32, 32, &rgb, &depth, &mut scratch_of()).unwrap();
            match split.end_episode(adv) {
                Ok(ending) => {
                    let _ = ending.finish(target);
                    split.render_into(&mut rgb, &mut depth).unwrap();
                    split.set_perceived(NavTask::target_of(&cfg.nav, 32, 32, &rgb, &depth, &mut scratch_of()).unwrap());
                }
                Err(adv) => split.continue_episode(adv, target),
            }
        }
        assert!(episodes >= 2, "{episodes} episode ends");
    }

    fn scratch_of() -> NavScratch {
        NavScratch::new()
    }

    /// The actor runtime's path — advance, render into outside buffers, find the
    /// target there, then continue or end the episode — is the same MDP step as
    /// `NavTask::step`, records and resets included.
    #[test]
    fn split_step_equals_step_across_episode_ends() {
        let mut cfg = ExperimentConfig::default();
        cfg.camera.width = 32;
        cfg.camera.height = 32;
        cfg.reward.horizon_steps = 37; // truncations
        cfg.reward.max_collisions = 5; // and terminations
        let model = Arc::new(ColonModel::from_config(&cfg.colon, std::path::Path::new("")).unwrap());
        let wall = wall_shape(&model).unwrap();
        let mut a = NavTask::new(&cfg, Arc::clone(&model), wall.clone(), 11, true).unwrap();
        let mut b = NavTask::new(&cfg, model, wall, 11, true).unwrap();
        let (w, h) = (32usize, 32usize);
        let (mut rgb, mut depth) = (vec![0u8; 3 * w * h], vec![0f32; w * h]);
        let mut scratch = NavScratch::new();
        let (mut ends_a, mut ends_b) = (Vec::new(), Vec::new());
        for t in 0..200 {
            let act = [((t * 7) % 11) as f32 / 5.5 - 1.0, ((t * 3) % 7) as f32 / 3.5 - 1.0, 0.8];
            let mut seen_rgb = Vec::new();
            let mut seen_target = None;
            let sa = a
                .step_observed(act, |f| {
                    seen_rgb = f.rgb.to_vec();
                    seen_target = Some(f.seen);
                })
                .unwrap();
            let adv = b.advance(act);
            assert_eq!(adv.reward, sa.reward, "step {t}");
            b.render_into(&mut rgb, &mut depth).unwrap();
            let target = NavTask::target_of(&cfg.nav, w, h, &rgb, &depth, &mut scratch).unwrap();
            assert_eq!(observation(&target.target, cfg.nav.literal_paper_delta), sa.final_obs, "step {t}");
            // `step_observed` shows the frame of the state reached, also when the episode then resets.
            assert_eq!(seen_rgb, rgb, "step {t}");
            assert_eq!(seen_target, Some(target), "step {t}");
            if sa.episode.is_some() {
                assert_ne!(a.frame().0, &rgb[..], "step {t}: after the reset the task holds the new start's frame");
            }
            match b.end_episode(adv) {
                Ok(ending) => {
                    let fin = ending.finish(target);
                    b.render_into(&mut rgb, &mut depth).unwrap();
                    b.set_perceived(NavTask::target_of(&cfg.nav, w, h, &rgb, &depth, &mut scratch).unwrap());
                    ends_b.push(fin);
                }
                Err(adv) => b.continue_episode(adv, target),
            }
            if let Some(e) = sa.episode {
                ends_a.push(e);
            }
            assert_eq!(a.state(), b.state(), "step {t}");
            assert_eq!(a.observation(), b.observation(), "step {t}");
        }
        assert!(ends_a.len() >= 3, "the test must cross episode ends");
        assert_eq!(ends_a, ends_b);
    }

    /// `reset()` starts from the same next start of the reset stream as an
    /// episode end does, and discards the current episode unrecorded.
    #[test]
    fn reset_draws_the_start_an_episode_end_would() {
        let mut cfg = ExperimentConfig::default();
        cfg.camera.width = 24;
        cfg.camera.height = 24;
        cfg.reward.horizon_steps = 5;
        let model = Arc::new(ColonModel::from_config(&cfg.colon, std::path::Path::new("")).unwrap());
        let wall = wall_shape(&model).unwrap();
        let mut ended = NavTask::new(&cfg, Arc::clone(&model), wall.clone(), 3, true).unwrap();
        let mut reset = NavTask::new(&cfg, model, wall, 3, true).unwrap();
        let first = reset.state();
        for t in 0..5 {
            let out = ended.step([0.1, -0.2, 0.5]).unwrap();
            assert_eq!(out.episode.is_some(), t == 4);
        }
        reset.step([0.3, 0.3, 0.3]).unwrap();
        reset.reset().unwrap();
        assert_ne!(reset.state().env, first.env, "a new start");
        assert_eq!(reset.state(), ended.state());
        assert_eq!(reset.observation(), ended.observation());
        assert_eq!(reset.frame(), ended.frame());
    }

    /// With the action-rate term on, `a_{t−1}` travels in the task state: a
    /// task restored mid-episode (through the checkpoint's JSON) continues
    /// with bitwise the same rewards as the original, and pays `r_rate`.
    #[test]
    fn action_rate_state_survives_restore_bitwise() {
        let mut cfg = ExperimentConfig::default();
        cfg.camera.width = 32;
        cfg.camera.height = 32;
        cfg.reward.w_action_rate = 2.0;
        let model = Arc::new(ColonModel::from_config(&cfg.colon, std::path::Path::new("")).unwrap());
        let wall = wall_shape(&model).unwrap();
        let act = |t: usize| [((t * 7) % 11) as f32 / 5.5 - 1.0, ((t * 3) % 7) as f32 / 3.5 - 1.0, 0.8];
        let mut a = NavTask::new(&cfg, Arc::clone(&model), wall.clone(), 5, false).unwrap();
        for t in 0..10 {
            a.step(act(t)).unwrap();
        }
        let state = a.state();
        assert_eq!(state.reward.prev_action(), Some(act(9)));
        let json = serde_json::to_vec(&state).unwrap();
        let mut b = NavTask::new(&cfg, model, wall, 99, false).unwrap();
        assert!(b.restore(serde_json::from_slice(&json).unwrap()).unwrap());
        for t in 10..30 {
            let (ra, rb) = (a.step(act(t)).unwrap().reward, b.step(act(t)).unwrap().reward);
            assert_eq!(ra.total.to_bits(), rb.total.to_bits(), "step {t}");
            assert_eq!(ra, rb, "step {t}");
            if t == 10 {
                // Δa between act(9) and act(10), hand-computed from the
                // pattern: pitch 8/5.5−1 → 4/5.5−1 (−4/5.5), yaw 6/3.5−1 →
                // 2/3.5−1 (−4/3.5), axial 0.8 → 0.8.
                let want = -2.0 * ((4.0f32 / 5.5).powi(2) + (4.0f32 / 3.5).powi(2));
                assert!((ra.action_rate - want).abs() < 1e-5, "{ra:?} vs {want}");
            }
        }
        assert_eq!(a.state(), b.state());
    }

    /// `reward.target = "ground_truth"` pays the reward on the truth (the
    /// ground-truth-depth target) while the perceived target (here the dark
    /// lumen) still drives the gate: the first reward of a dark-lumen task
    /// with the privileged reward equals that of a depth-quantile task from
    /// the same start, and differs from the perceived-target reward.
    #[test]
    fn the_privileged_reward_is_paid_on_the_truth() {
        use crate::nav::TargetMethod;
        let mut cfg = ExperimentConfig::default();
        cfg.camera.width = 32;
        cfg.camera.height = 32;
        let model = Arc::new(ColonModel::from_config(&cfg.colon, std::path::Path::new("")).unwrap());
        let wall = wall_shape(&model).unwrap();
        let task = |nav: TargetMethod, target: RewardTarget| {
            let mut c = cfg.clone();
            c.nav.target = nav;
            c.reward.target = target;
            NavTask::new(&c, Arc::clone(&model), wall.clone(), 21, true).unwrap()
        };
        let mut privileged = task(TargetMethod::DarkLumen, RewardTarget::GroundTruth);
        let mut perceived = task(TargetMethod::DarkLumen, RewardTarget::Perceived);
        let mut depth = task(TargetMethod::DepthQuantile, RewardTarget::Perceived);
        assert_eq!(privileged.truth(), depth.target());
        assert_ne!(privileged.target(), privileged.truth(), "the test needs a dark-lumen target off the truth");
        let a = [0.3, -0.2, 0.5];
        let (rp, rq, rd) = (privileged.step(a).unwrap().reward, perceived.step(a).unwrap().reward, depth.step(a).unwrap().reward);
        assert_eq!(rp, rd);
        assert_ne!(rp, rq);
    }
}
