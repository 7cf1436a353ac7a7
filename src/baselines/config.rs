//! `[baseline]`: settings of the paper's comparison methods — the scripted
//! expert, the constrained (Lagrangian) PPO of C-PPO and the imitation,
//! exploration and penalty terms of HI-PPO. Every field has a default and
//! the whole section is omitted from a resolved config while it is at its
//! defaults, so configs and checkpoints written before it existed are unchanged.

use serde::{Deserialize, Serialize};

use crate::config::{check_count, check_range};

/// `[baseline]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineConfig {
    /// The scripted centerline-following expert.
    pub expert: ExpertConfig,
    /// C-PPO: Lagrangian constraint on a wall cost.
    pub constraint: ConstraintConfig,
    /// HI-PPO: behaviour cloning, exploration bonus, collision penalty.
    pub imitation: ImitationConfig,
}

impl BaselineConfig {
    /// Whether every value is the default (the section is then not serialised).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Whether the trainer must do anything beyond plain PPO.
    pub fn changes_training(&self) -> bool {
        self.constraint.enabled || self.imitation.enabled
    }

    /// Checks every value against its documented range; `(dotted field, message)` of the first violation.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let e = &self.expert;
        check_count("baseline.expert.delay_steps", e.delay_steps, 0, 1000)?;
        check_range("baseline.expert.noise_std", e.noise_std, 0.0, 2.0, true)?;
        check_range("baseline.expert.lookahead_mm", e.lookahead_mm, 0.0, 500.0, false)?;
        check_range("baseline.expert.gain", e.gain, 0.0, 10.0, false)?;
        check_range("baseline.expert.axial", e.axial, -1.0, 1.0, true)?;
        let c = &self.constraint;
        check_range("baseline.constraint.contact_cost", c.contact_cost, 0.0, 100.0, true)?;
        check_range("baseline.constraint.proximity_cost", c.proximity_cost, 0.0, 100.0, true)?;
        check_range("baseline.constraint.proximity_frac", c.proximity_frac, 0.0, 1.0, true)?;
        if c.proximity_frac >= 1.0 {
            return Err(("baseline.constraint.proximity_frac".into(), format!("= {} must be < 1", c.proximity_frac)));
        }
        check_range("baseline.constraint.cost_limit", c.cost_limit, 0.0, 1e6, true)?;
        check_range("baseline.constraint.lambda_init", c.lambda_init, 0.0, 1e3, true)?;
        check_range("baseline.constraint.lambda_lr", c.lambda_lr, 0.0, 10.0, false)?;
        check_range("baseline.constraint.lambda_max", c.lambda_max, 0.0, 1e3, false)?;
        if c.lambda_init > c.lambda_max {
            return Err((
                "baseline.constraint.lambda_init".into(),
                format!("= {} exceeds baseline.constraint.lambda_max = {}", c.lambda_init, c.lambda_max),
            ));
        }
        if c.enabled && c.contact_cost == 0.0 && c.proximity_cost == 0.0 {
            return Err(("baseline.constraint.contact_cost".into(), "and proximity_cost are both 0: the constraint has no cost".into()));
        }
        let i = &self.imitation;
        check_count("baseline.imitation.demo_steps", i.demo_steps, 0, 10_000_000)?;
        check_count("baseline.imitation.demo_envs", i.demo_envs, 1, 4096)?;
        check_count("baseline.imitation.bc_epochs", i.bc_epochs, 0, 10_000)?;
        check_count("baseline.imitation.bc_minibatch", i.bc_minibatch, 1, 1 << 20)?;
        check_range("baseline.imitation.bc_lr", i.bc_lr, 0.0, 0.1, false)?;
        check_range("baseline.imitation.bc_coef", i.bc_coef, 0.0, 100.0, true)?;
        check_range("baseline.imitation.bc_decay", i.bc_decay, 0.0, 1.0, true)?;
        check_range("baseline.imitation.explore_bonus", i.explore_bonus, 0.0, 100.0, true)?;
        check_range("baseline.imitation.explore_bin_mm", i.explore_bin_mm, 0.0, 1000.0, false)?;
        check_range("baseline.imitation.collision_penalty", i.collision_penalty, 0.0, 1000.0, true)?;
        if i.enabled && i.bc_epochs > 0 && i.demo_steps == 0 {
            return Err(("baseline.imitation.demo_steps".into(), "= 0 but bc_epochs > 0: behaviour cloning needs demonstrations".into()));
        }
        Ok(())
    }
}

/// `[baseline.expert]`: the scripted expert ([`crate::baselines::expert::Expert`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExpertConfig {
    /// Reaction delay: the command applied at step `t` was computed from the
    /// state of step `t − delay_steps`, in [0, 1000]. Default 3 (0.3 s at the
    /// default `robot.dt_s = 0.1`, a human visuomotor reaction time of 0.2–0.3 s).
    pub delay_steps: usize,
    /// Standard deviation of the Gaussian noise added to the pitch and yaw
    /// commands, in [0, 2]. Default 0.15.
    pub noise_std: f32,
    /// The expert aims at the centerline point this far ahead of the tip's
    /// station, mm, in (0, 500]. Default 25.
    pub lookahead_mm: f32,
    /// Proportional gain: the command is `gain` times the rate that turns the
    /// view onto the aim point in one step, clamped to [−1, 1]; in (0, 10].
    /// Default 0.25: a proportional loop with a `k`-step delay is stable for
    /// `g < 2·sin(π/(2(2k+1)))` (0.445 at k = 3); 0.5 oscillates around the centerline.
    pub gain: f32,
    /// Axial command (insertion still needs the forward gate), in [−1, 1]. Default 0.
    pub axial: f32,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self { delay_steps: 3, noise_std: 0.15, lookahead_mm: 25.0, gain: 0.25, axial: 0.0 }
    }
}

/// `[baseline.constraint]`: C-PPO, PPO-Lagrangian on the per-step wall cost
/// `c_t = contact_cost·[contact] + proximity_cost·max(0, (δ/r − f₀)/(1 − f₀))`
/// (`δ` the tip's distance from the centerline, `r` the local radius, `f₀ = proximity_frac`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConstraintConfig {
    /// Train with the constraint.
    pub enabled: bool,
    /// Cost of a step with any tip or body wall contact, in [0, 100]. Default 1.
    pub contact_cost: f32,
    /// Weight of the proximity cost, in [0, 100]. Default 0.5.
    pub proximity_cost: f32,
    /// Fraction of the local radius off-centre where the proximity cost starts, in [0, 1). Default 0.6.
    pub proximity_frac: f32,
    /// Cost limit `d` on the mean undiscounted episode cost, in [0, 1e6]. Default 5.
    pub cost_limit: f32,
    /// Initial multiplier λ₀, in [0, lambda_max]. Default 0.
    pub lambda_init: f32,
    /// Step size of the ascent `λ ← clip(λ + η·(J_c − d), 0, λ_max)`, in (0, 10]. Default 0.05.
    pub lambda_lr: f32,
    /// Upper clamp of λ, in (0, 1000]. Default 100.
    pub lambda_max: f32,
}

impl Default for ConstraintConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            contact_cost: 1.0,
            proximity_cost: 0.5,
            proximity_frac: 0.6,
            cost_limit: 5.0,
            lambda_init: 0.0,
            lambda_lr: 0.05,
            lambda_max: 100.0,
        }
    }
}

/// `[baseline.imitation]`: HI-PPO — behaviour cloning from expert
/// demonstrations, a count-based exploration bonus and a collision penalty.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImitationConfig {
    /// Train with these terms.
    pub enabled: bool,
    /// Expert transitions collected before training, in [0, 10⁷]. Default 4096.
    pub demo_steps: usize,
    /// Envs the demonstrations are collected on (in lock-step), in [1, 4096]. Default 8.
    pub demo_envs: usize,
    /// Behaviour-cloning pre-training epochs over the demonstrations, in [0, 10000]. Default 20.
    pub bc_epochs: usize,
    /// Minibatch of the pre-training, in [1, 2²⁰]. Default 256.
    pub bc_minibatch: usize,
    /// Adam learning rate of the pre-training, in (0, 0.1]. Default 1e-3.
    pub bc_lr: f32,
    /// Coefficient `β₀` of the BC loss added to the PPO loss, in [0, 100]; 0 = pre-training only. Default 0.5.
    pub bc_coef: f32,
    /// Per-update decay: the BC coefficient at update `k` is `β₀·decay^k`, in [0, 1]. Default 0.97.
    pub bc_decay: f32,
    /// Exploration bonus `b/√N(bin)` per step, `N` the training-wide visit count
    /// of the tip's centerline station bin, in [0, 100]. Default 0.05.
    pub explore_bonus: f32,
    /// Width of a station bin, mm, in (0, 1000]. Default 10.
    pub explore_bin_mm: f32,
    /// Reward penalty per step with a wall contact, in [0, 1000]. Default 0.5.
    pub collision_penalty: f32,
}

impl Default for ImitationConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            demo_steps: 4096,
            demo_envs: 8,
            bc_epochs: 20,
            bc_minibatch: 256,
            bc_lr: 1e-3,
            bc_coef: 0.5,
            bc_decay: 0.97,
            explore_bonus: 0.05,
            explore_bin_mm: 10.0,
            collision_penalty: 0.5,
        }
    }
}
