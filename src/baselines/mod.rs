//! The paper's comparison methods (Sec. "Navigation comparison"):
//!
//! - **Expert** ([`expert`]): a scripted operator that follows the true
//!   centerline with a reaction delay and motor noise;
//! - **L-PPO**: the dark-lumen target with the 2-D lumen-distance reward — no
//!   code of its own, a config preset (`configs/baselines/l_ppo.toml`:
//!   `nav.target = "dark_lumen"`, `reward.kind = "lumen_distance"`);
//! - **C-PPO** ([`lagrangian`]): PPO-Lagrangian on a wall cost;
//! - **HI-PPO** ([`imitation`]): behaviour cloning from expert demonstrations,
//!   an exploration bonus and a collision penalty.
//!
//! [`follower`] is a scripted follower of the perceived target, a check that
//! the simulator lets a target-following method reach the end.
//!
//! [`BaselineTraining`] is what the synchronous trainer runs beside plain PPO
//! for C-PPO and HI-PPO; it is deterministic and checkpointed with the run.

pub mod config;
pub mod expert;
pub mod follower;
pub mod imitation;
pub mod lagrangian;

use serde::{Deserialize, Serialize};

use crate::config::ExperimentConfig;
use crate::ppo::{PpoError, PpoLearner, UpdateExtras};
use crate::sim::env::EnvStep;
use crate::task::NavTask;
use crate::train::{TrainError, derive_seed};

pub use config::{BaselineConfig, ConstraintConfig, ExpertConfig, ImitationConfig};
use imitation::{Demonstrations, VisitCounts};
use lagrangian::Lagrangian;

/// A controller that acts from the task's state (the policy acts from the
/// observation alone; the expert may read the simulator's ground truth).
pub trait Controller {
    /// Starts a new episode; `seed` drives the controller's own randomness.
    fn reset(&mut self, seed: u64);
    /// The action `(pitch, yaw, axial) ∈ [-1, 1]³` for the task's current state.
    fn act(&mut self, task: &NavTask) -> [f32; 3];
}

/// The checkpointed part of [`BaselineTraining`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BaselineState {
    /// C-PPO's multiplier.
    pub lagrangian: Lagrangian,
    /// HI-PPO's station visit counts.
    pub visits: VisitCounts,
    /// Cost of every env's current episode so far.
    pub episode_cost: Vec<f64>,
    /// Mean episode cost `J_c` of the last λ update (diagnostics).
    pub last_episode_cost: f64,
}

/// C-PPO / HI-PPO state of a training run: per-step costs of the current
/// rollout, the multiplier, visit counts and the demonstrations.
#[derive(Debug, Clone)]
pub struct BaselineTraining {
    cfg: BaselineConfig,
    state: BaselineState,
    costs: Vec<f32>,
    finished: Vec<f64>,
    demos: Demonstrations,
}

impl BaselineTraining {
    /// The baseline terms of `cfg`, or `None` when it trains plain PPO.
    /// HI-PPO's demonstrations are collected here (deterministic in `cfg.seed`).
    pub fn new(cfg: &ExperimentConfig) -> Result<Option<Self>, TrainError> {
        let b = &cfg.baseline;
        if !b.changes_training() {
            return Ok(None);
        }
        let demos = if b.imitation.enabled && b.imitation.demo_steps > 0 {
            imitation::collect_demonstrations(cfg)?
        } else {
            Demonstrations::default()
        };
        Ok(Some(Self {
            cfg: b.clone(),
            state: BaselineState {
                lagrangian: Lagrangian::new(&b.constraint),
                visits: VisitCounts::default(),
                episode_cost: vec![0.0; cfg.train.envs],
                last_episode_cost: 0.0,
            },
            costs: Vec::new(),
            finished: Vec::new(),
            demos,
        }))
    }

    /// Behaviour-cloning pre-training of a fresh learner (HI-PPO; a no-op otherwise).
    pub fn pretrain(&self, learner: &mut PpoLearner, seed: u64) -> Result<(), PpoError> {
        let im = &self.cfg.imitation;
        if im.enabled && im.bc_epochs > 0 && !self.demos.is_empty() {
            learner.bc_pretrain(&self.demos.obs, &self.demos.actions, im.bc_epochs, im.bc_minibatch, im.bc_lr, derive_seed(seed, "bc", 0))?;
        }
        Ok(())
    }

    /// Starts a rollout (forgets the previous one's costs and finished episodes).
    pub fn begin_rollout(&mut self) {
        self.costs.clear();
        self.finished.clear();
    }

    /// Records env `env`'s step (called in env order within each rollout step)
    /// and returns the reward adjustment `r⁺ − κ·[contact]` (HI-PPO; 0 otherwise).
    /// `episode_ended` closes the env's episode cost.
    pub fn on_step(&mut self, env: usize, step: &EnvStep, episode_ended: bool) -> f32 {
        let contact = step.robot.tip_contact || step.robot.body_contacts > 0;
        let c = &self.cfg.constraint;
        if c.enabled {
            let cost = lagrangian::step_cost(c, contact, step.tip.distance, step.local_radius);
            self.costs.push(cost);
            self.state.episode_cost[env] += cost as f64;
            if episode_ended {
                self.finished.push(self.state.episode_cost[env]);
                self.state.episode_cost[env] = 0.0;
            }
        }
        let im = &self.cfg.imitation;
        if im.enabled {
            let bonus = if im.explore_bonus > 0.0 { self.state.visits.visit(im, step.tip.s) } else { 0.0 };
            bonus - im.collision_penalty * contact as u8 as f32
        } else {
            0.0
        }
    }

    /// Before the PPO update: λ ascends on `J_c − d` with `J_c` the mean cost of the
    /// episodes finished in this rollout (unchanged when none finished).
    pub fn before_update(&mut self) {
        if self.cfg.constraint.enabled && !self.finished.is_empty() {
            let jc = self.finished.iter().sum::<f64>() / self.finished.len() as f64;
            self.state.last_episode_cost = jc;
            self.state.lagrangian.update(&self.cfg.constraint, jc);
        }
    }

    /// The extra terms of PPO update number `update` (0-based).
    pub fn extras(&self, update: u64) -> UpdateExtras<'_> {
        let im = &self.cfg.imitation;
        let (bc_obs, bc_actions, bc_coef): (&[f32], &[f32], f32) = if im.enabled && im.bc_coef > 0.0 {
            (&self.demos.obs, &self.demos.actions, imitation::bc_coefficient(im, update))
        } else {
            (&[], &[], 0.0)
        };
        UpdateExtras {
            costs: self.cfg.constraint.enabled.then_some(self.costs.as_slice()),
            lambda: self.state.lagrangian.lambda,
            bc_obs,
            bc_actions,
            bc_coef,
        }
    }

    /// The multiplier λ.
    pub fn lambda(&self) -> f32 {
        self.state.lagrangian.lambda
    }

    /// Mean episode cost of the last λ update.
    pub fn last_episode_cost(&self) -> f64 {
        self.state.last_episode_cost
    }

    /// The demonstrations (empty unless HI-PPO).
    pub fn demonstrations(&self) -> &Demonstrations {
        &self.demos
    }

    /// The checkpointed state.
    pub fn state(&self) -> &BaselineState {
        &self.state
    }

    /// Continues from a checkpointed state.
    pub fn restore(&mut self, state: BaselineState) -> Result<(), String> {
        if state.episode_cost.len() != self.state.episode_cost.len() {
            return Err(format!("{} episode costs for {} envs", state.episode_cost.len(), self.state.episode_cost.len()));
        }
        self.state = state;
        Ok(())
    }
}
