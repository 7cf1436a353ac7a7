//! The paper's reward (Sec. "Reward Function"),
//! `r_t = r_dis(t) + r_dir(t) + r_succ(t) + r_step + r_penalty(t)`,
//! each term in one function named as in the paper, switchable and weighted
//! from [`RewardConfig`] (the reward ablation switches them on one by one:
//! `r_dis`; `+r_dir`; `+r_succ`; `+r_penalty`; `+r_step`, see
//! [`RewardConfig::ablation_stage`]); the L-PPO baseline's 2-D lumen-distance
//! reward ([`r_lumen`]); and the episode termination rule ([`termination`]).
//!
//! `(u_t, v_t)` = [`normalized_target`]: `u = (c_x − W/2)/(W/2)`,
//! `v = (c_y − H/2)/(H/2)`, `(c_x, c_y)` the navigation target in pixels.
//! All rewards are dimensionless.
//!
//! # Sign of `r_dir`
//!
//! Robot convention: the camera looks along its local +Z, image +x = local +X
//! (right), image +y = local +Y (down); a positive **yaw** action (`a[1]`)
//! turns the view toward +X, a positive **pitch** action (`a[0]`) toward +Y.
//! So `a_lr = a[1]` (yaw) and `a_ud = a[0]` (pitch), and
//! `r_dir = (a_lr·u + a_ud·v)/√(u² + v² + ε)` is positive exactly when the
//! steering command turns the view toward the target: e.g. target right of
//! centre (`u > 0`) and positive yaw (turn right) → `r_dir > 0`. No extra
//! sign is needed.
//!
//! # `r_penalty`: which rewards, which window
//!
//! The paper: −0.5 "if more than five of the last N rewards are non-positive",
//! equation `Σ_{i=t−N}^{t} [r_i ≤ 0] ≥ 5`, N = 10. Decisions:
//! - "rewards" are the step totals **before** the penalty (`r_dis + r_dir +
//!   r_succ + r_step` as configured): counting the penalised totals would let
//!   the penalty feed itself (a penalty makes the next window more negative).
//! - the window is the last `N` such rewards **including the current step's**
//!   (`i = t−N+1 … t`; the equation's `t−N … t` would be N+1 terms, the text
//!   says "the last N"), and the condition is `≥ penalty_count` (the
//!   equation's ≥ 5, not the text's "more than five"). Early in an episode the
//!   window holds fewer than `N` rewards and is counted as is.
//!
//! # Lost target
//!
//! When the target is the image centre only because nothing was seen
//! (`TargetSource::is_centre_fallback`: constant / uniform / all-invalid
//! image), the literal formulas would pay the *maximum* alignment reward
//! (`u = v = 0` → `r_dis ≈ 1`, `r_succ = 300`) for, e.g., pressing the camera
//! against the wall — a reward hack. [`RewardState::step`] therefore treats
//! such a step as *lost*: `r_dis` (or `r_lumen`) takes its worst value, at an
//! image corner `(u, v) = (1, 1)`; `r_dir = 0`; no success (`r_succ = 0`,
//! `r_step` paid); the penalty window counts it as usual.
//! [`RewardState::step_uv`] is the paper's formula without this rule.
//!
//! # Action-rate term (extension, off by default)
//!
//! `r_rate(t) = −w_action_rate · ‖a_t − a_{t−1}‖²` on the clamped actions
//! `(pitch, yaw, axial)` ([`r_action_rate`]); not in the paper, 0 unless
//! `reward.w_action_rate > 0`, and then the default resolved config, the
//! checkpointed [`RewardState`] and every reward are bitwise what they were
//! without it. Why, and why this and not an action filter:
//!
//! - The robot integrates the action: heading rate `∝ (a_pitch, a_yaw)`,
//!   axial speed `v = g·v_fwd + a_z·v_axial`. So the tip's lateral jerk is
//!   `≈ v·ω_max·|Δa_steer|/Δt` and its axial jerk `= v_axial·|Δ²a_z|/Δt²`:
//!   the jerk index `J` is a function of the action *differences*, and no
//!   paper term depends on them (`r_dir` rewards the steering sign, `r_succ`
//!   pays the same 300 to a bang-bang and a smooth centring controller; no
//!   term depends on `a_z` at all). Penalising `‖Δa‖²` puts the quantity the
//!   metric measures into the objective, which the paper's own stability
//!   penalty (on the sign of past rewards) does not.
//! - Markov property: `a_{t−1}` is not in the 4-D observation, so `r_rate`
//!   depends on state the policy does not see — as the paper's `r_penalty`
//!   already does (its 10-reward window). For the deterministic policy
//!   `a_t = μ(o_t)` the term is `‖μ(o_t) − μ(o_{t−1})‖²`: it asks for a
//!   policy that varies slowly along the trajectory, which needs no
//!   `a_{t−1}` input. During training its expectation also contains the
//!   exploration variance, which only lowers σ. The command filter
//!   (`robot.command_filter`, the other smoothing option) instead puts
//!   hidden state into the *dynamics* (the executed command, unseen by policy
//!   and critic) and adds lag; the reward term alone leaves the dynamics
//!   paper-literal, but does not remove the axial jerk (a quadratic penalty
//!   is nearly flat for small `Δa_z`), so the measured best uses both
//!   (`experiments/smoothness`).
//! - The window of `r_penalty` counts the paper's terms only (pre-penalty
//!   total without `r_rate`): switching the extension on does not change
//!   when the paper's penalty fires.
//! - `a_{−1}` does not exist: the first step of an episode pays no `r_rate`.
//!   The previous action lives in [`RewardState`] (checkpointed with the
//!   task), reset with it at every episode start.
//!
//! # Success
//!
//! "Success" for `r_succ` and `r_step` is the alignment condition
//! `|u| < τ ∧ |v| < τ` of this step, evaluated whether or not `r_succ` is
//! switched on. τ is not given in the paper; default 0.1.
//!
//! # No success on contact steps (extension, off by default)
//!
//! With `reward.succ_on_contact = false`, a step whose motion touched the
//! wall (tip or body, what `N_col` counts) is not a success: no `r_succ`,
//! `r_step` paid. Not in the paper; the default (`true`) leaves the resolved
//! config, and every reward, bitwise what they were. Why: with the
//! depth-quantile target a tip pressed into a tilted wall can see its target
//! within τ of the image centre — in the ground-truth depth too — so the
//! paper's `r_succ` pays 300 on every contact step until the collision limit
//! ends the episode, a local optimum one of the paper preset's 16 validation
//! seeds converged on (`experiments/nav_seed9/`). The paper's reward has no
//! collision term; this removes that optimum's pay without adding one.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::config::{check_count, check_range};
use crate::nav::{ACTION_PITCH, ACTION_YAW, NavTarget, normalized_target};

/// Which reward function the environment pays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardKind {
    /// The paper's composite reward `r_dis + r_dir + r_succ + r_step + r_penalty`.
    Paper,
    /// The L-PPO baseline: only the 2-D lumen distance [`r_lumen`] (weighted
    /// by `w_dis`, switched by `use_dis`).
    LumenDistance,
}

/// `[reward]`: reward terms, constants and episode termination.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// `paper` (default) or `lumen_distance` (L-PPO baseline).
    pub kind: RewardKind,
    /// Pay `r_dis`.
    pub use_dis: bool,
    /// Pay `r_dir`.
    pub use_dir: bool,
    /// Pay `r_succ`.
    pub use_succ: bool,
    /// Pay `r_step`.
    pub use_step: bool,
    /// Pay `r_penalty`.
    pub use_penalty: bool,
    /// Weight of `r_dis`, in [0, 1000].
    pub w_dis: f32,
    /// Weight of `r_dir`, in [0, 1000].
    pub w_dir: f32,
    /// Weight of `r_succ`, in [0, 1000].
    pub w_succ: f32,
    /// Weight of `r_step`, in [0, 1000].
    pub w_step: f32,
    /// Weight of `r_penalty`, in [0, 1000].
    pub w_penalty: f32,
    /// ε of `√(u² + v² + ε)`, in (0, 0.01]; the paper uses 1e-6.
    pub eps: f32,
    /// Success tolerance τ on `|u|` and `|v|`, in (0, 1]; not given in the paper.
    pub tau: f32,
    /// `r_succ` value on success, in [0, 1e6]; the paper uses 300.
    pub succ_reward: f32,
    /// `r_step` value when not successful, in [−100, 0]; the paper uses −0.015.
    pub step_reward: f32,
    /// `r_penalty` value when triggered, in [−1000, 0]; the paper uses −0.5.
    pub penalty_reward: f32,
    /// Window N of past (pre-penalty) rewards, in [1, 10000]; the paper uses 10.
    pub penalty_window: usize,
    /// Number of non-positive rewards in the window that triggers the
    /// penalty, in [1, penalty_window]; the paper uses 5.
    pub penalty_count: usize,
    /// Weight `c` of the action-rate term `r_rate = −c·‖a_t − a_{t−1}‖²`
    /// (module docs; not in the paper), in [0, 1000]. 0 (default) switches it
    /// off and leaves it out of the resolved config.
    #[serde(skip_serializing_if = "is_zero")]
    pub w_action_rate: f32,
    /// Which target the reward terms (`r_dis`, `r_dir`, `r_succ`, `r_lumen`)
    /// are computed from: `perceived` (default; the target the agent sees)
    /// or `ground_truth` (the depth-quantile target of the renderer's depth:
    /// a privileged training reward, see [`RewardTarget`]). Left out of the
    /// resolved config while at its default.
    #[serde(skip_serializing_if = "RewardTarget::is_perceived")]
    pub target: RewardTarget,
    /// Episode ends (success) once centerline progress `s ≥ L_c − end_margin_mm`,
    /// mm, in [0, 10000].
    pub end_margin_mm: f32,
    /// Whether reaching the end is a truncation for the value targets (PPO
    /// then bootstraps `V(s_final)`, as at the horizon) instead of a terminal
    /// state. A built-in or procedural model is a segment of a colon that goes
    /// on past `L_c`, and the observation carries no sign of where the segment
    /// stops, so with a per-step `r_succ` a terminal end reads to the critic
    /// as an unforeseeable loss of `≈ r_succ/(1 − γ)` right after the best
    /// behaviour (see `ReachedEnd`). `false` (default): terminal. The episode
    /// ends and counts as a success either way. Left out of the resolved
    /// config while `false`.
    #[serde(skip_serializing_if = "is_false")]
    pub end_bootstrap: bool,
    /// Whether a step whose motion touched the wall can be a success (pay
    /// `r_succ`): `true` (default, the paper); `false` is the extension of
    /// the module docs. Left out of the resolved config while `true`.
    #[serde(skip_serializing_if = "is_true")]
    pub succ_on_contact: bool,
    /// Episode ends (failure) once this many steps had a wall contact, in [1, 10⁷].
    pub max_collisions: usize,
    /// Episode ends (truncated) after this many steps, in [1, 10⁸].
    pub horizon_steps: usize,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            kind: RewardKind::Paper,
            use_dis: true,
            use_dir: true,
            use_succ: true,
            use_step: true,
            use_penalty: true,
            w_dis: 1.0,
            w_dir: 1.0,
            w_succ: 1.0,
            w_step: 1.0,
            w_penalty: 1.0,
            eps: 1e-6,
            tau: 0.1,
            succ_reward: 300.0,
            step_reward: -0.015,
            penalty_reward: -0.5,
            penalty_window: 10,
            penalty_count: 5,
            w_action_rate: 0.0,
            target: RewardTarget::Perceived,
            end_margin_mm: 20.0,
            end_bootstrap: false,
            succ_on_contact: true,
            max_collisions: 50,
            horizon_steps: 5000,
        }
    }
}

impl RewardConfig {
    /// The paper's reward ablation (Table "Ablation on reward components"):
    /// stage 1 = `r_dis`; 2 = `+r_dir`; 3 = `+r_succ`; 4 = `+r_penalty`
    /// (stability); 5 = `+r_step` (the full reward). Stages above 5 give the
    /// full reward, 0 no term at all.
    pub fn ablation_stage(stage: usize) -> Self {
        Self {
            use_dis: stage >= 1,
            use_dir: stage >= 2,
            use_succ: stage >= 3,
            use_penalty: stage >= 4,
            use_step: stage >= 5,
            ..Self::default()
        }
    }

    /// Checks every value against its documented range; returns
    /// `(dotted field, message)` of the first violation.
    pub fn validate(&self) -> Result<(), (String, String)> {
        for (f, w) in [
            ("reward.w_dis", self.w_dis),
            ("reward.w_dir", self.w_dir),
            ("reward.w_succ", self.w_succ),
            ("reward.w_step", self.w_step),
            ("reward.w_penalty", self.w_penalty),
        ] {
            check_range(f, w, 0.0, 1000.0, true)?;
        }
        check_range("reward.eps", self.eps, 0.0, 0.01, false)?;
        check_range("reward.tau", self.tau, 0.0, 1.0, false)?;
        check_range("reward.succ_reward", self.succ_reward, 0.0, 1e6, true)?;
        check_range("reward.step_reward", self.step_reward, -100.0, 0.0, true)?;
        check_range("reward.penalty_reward", self.penalty_reward, -1000.0, 0.0, true)?;
        check_count("reward.penalty_window", self.penalty_window, 1, 10_000)?;
        check_count("reward.penalty_count", self.penalty_count, 1, self.penalty_window)?;
        check_range("reward.w_action_rate", self.w_action_rate, 0.0, 1000.0, true)?;
        check_range("reward.end_margin_mm", self.end_margin_mm, 0.0, 10_000.0, true)?;
        check_count("reward.max_collisions", self.max_collisions, 1, 10_000_000)?;
        check_count("reward.horizon_steps", self.horizon_steps, 1, 100_000_000)?;
        Ok(())
    }
}

/// Distance reward (paper, Eq. `r_dis`): `r_dis = 1 − √(u² + v² + ε)`; at most
/// `1 − √ε` (target at the centre), `1 − √(2+ε)` at a corner.
pub fn r_dis(u: f32, v: f32, eps: f32) -> f32 {
    1.0 - (u * u + v * v + eps).sqrt()
}

/// Direction-consistency reward (paper, Eq. `r_dir`):
/// `r_dir = (a_lr·u + a_ud·v)/√(u² + v² + ε)`, `a_lr` = yaw command, `a_ud` =
/// pitch command, each in [−1, 1]; positive when the command turns the view
/// toward the target (module docs), in `[−√2, √2]`.
pub fn r_dir(u: f32, v: f32, a_lr: f32, a_ud: f32, eps: f32) -> f32 {
    (a_lr * u + a_ud * v) / (u * u + v * v + eps).sqrt()
}

/// The success (alignment) condition `|u| < τ ∧ |v| < τ`.
pub fn is_success(u: f32, v: f32, tau: f32) -> bool {
    u.abs() < tau && v.abs() < tau
}

/// Success reward (paper, Eq. `r_succ`): `value` (300) if `|u| < τ ∧ |v| < τ`, else 0.
pub fn r_succ(u: f32, v: f32, tau: f32, value: f32) -> f32 {
    if is_success(u, v, tau) { value } else { 0.0 }
}

/// Step penalty (paper, Eq. `r_step`): 0 on success, else `value` (−0.015).
pub fn r_step(success: bool, value: f32) -> f32 {
    if success { 0.0 } else { value }
}

/// Stability penalty (paper, Eq. `r_penalty`): `value` (−0.5) if at least
/// `count` (5) of the rewards in `window` (the last N = 10 pre-penalty
/// rewards, current included; module docs) are `≤ 0`, else 0.
pub fn r_penalty(window: impl IntoIterator<Item = f32>, count: usize, value: f32) -> f32 {
    let non_positive = window.into_iter().filter(|&r| r <= 0.0).count();
    if non_positive >= count { value } else { 0.0 }
}

/// The target the reward is computed from (`reward.target`).
///
/// With ground-truth depth both are the same (for the depth-quantile target).
/// With a depth network they differ where the network is wrong — notably on
/// close, texture-poor wall views, where a monocular model cannot see the
/// wall's tilt and predicts a near-uniform depth whose quantile target lands
/// near the image centre. Paid on that *perceived* target, `r_succ = 300`
/// rewards pressing the camera against the wall (measured:
/// `experiments/learned_depth`). The simulator knows the true depth, so
/// the reward can be computed from it while the policy still observes, and
/// is gated by, the perceived target — the deployment setting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardTarget {
    /// The perceived target (observation and gate use it too): the paper's literal reading.
    #[default]
    Perceived,
    /// The depth-quantile target of the ground-truth depth (privileged).
    GroundTruth,
}

impl RewardTarget {
    /// `true` for the default.
    pub fn is_perceived(&self) -> bool {
        *self == RewardTarget::Perceived
    }
}

/// `x == 0` (serde: the action-rate weight is left out of the resolved
/// config while off, so default configs hash as before).
fn is_false(x: &bool) -> bool {
    !*x
}

fn is_true(x: &bool) -> bool {
    *x
}

fn is_zero(x: &f32) -> bool {
    *x == 0.0
}

/// Action-rate term (extension, module docs):
/// `r_rate = −c·‖a − a_prev‖² = −c·Σ_k (a_k − a_prev,k)²` over the three
/// action components `(pitch, yaw, axial)`, each in [−1, 1]; 0 without a
/// previous action (first step of an episode). In `[−12c, 0]`.
pub fn r_action_rate(a: [f32; 3], prev: Option<[f32; 3]>, c: f32) -> f32 {
    let Some(p) = prev else { return 0.0 };
    let sq: f32 = (0..3).map(|k| (a[k] - p[k]) * (a[k] - p[k])).sum();
    -c * sq
}

/// The L-PPO baseline's 2-D lumen-distance reward: `r_lumen = −√(u² + v²)`,
/// the negative normalised distance between the (dark-lumen) target and the
/// image centre; 0 when centred, −√2 at a corner. Only the 2-D alignment is
/// rewarded — the paper's criticism of such rewards.
pub fn r_lumen(u: f32, v: f32) -> f32 {
    -(u * u + v * v).sqrt()
}

/// The reward of one step, term by term. Each field is the term's weighted
/// contribution (0 when switched off); `total` is their sum.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RewardTerms {
    /// `u_t`, normalised horizontal target offset.
    pub u: f32,
    /// `v_t`, normalised vertical target offset.
    pub v: f32,
    /// Whether `|u| < τ ∧ |v| < τ` (always `false` when `lost`).
    pub success: bool,
    /// The target was a centre fallback (nothing seen); see the module docs.
    pub lost: bool,
    /// `w_dis · r_dis` (or `w_dis · r_lumen` for [`RewardKind::LumenDistance`]).
    pub dis: f32,
    /// `w_dir · r_dir`.
    pub dir: f32,
    /// `w_succ · r_succ`.
    pub succ: f32,
    /// `w_step · r_step`.
    pub step: f32,
    /// `w_penalty · r_penalty`.
    pub penalty: f32,
    /// The action-rate term `r_rate = −w_action_rate·‖a_t − a_{t−1}‖²`
    /// (0 while `w_action_rate = 0`).
    #[serde(default)]
    pub action_rate: f32,
    /// `dis + dir + succ + step + penalty + action_rate`.
    pub total: f32,
}

impl RewardTerms {
    /// The paper's step total before the stability penalty,
    /// `dis + dir + succ + step` (`= total − penalty − action_rate`): the
    /// quantity the penalty window counts.
    pub fn pre_penalty(&self) -> f32 {
        self.dis + self.dir + self.succ + self.step
    }
}

/// Per-episode reward state: the window of the last N pre-penalty rewards
/// (newest last) and, only while `w_action_rate > 0`, the previous action
/// `a_{t−1}` of the action-rate term. [`RewardState::reset`] at every episode
/// start. Serialised with the task for checkpoints (`prev_action` is left
/// out while `None`, so the paper-literal state serialises as before).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardState {
    history: VecDeque<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    prev_action: Option<[f32; 3]>,
}

impl RewardState {
    /// Empty history.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the history and the previous action (episode start).
    pub fn reset(&mut self) {
        self.history.clear();
        self.prev_action = None;
    }

    /// The previous step's action `a_{t−1}` as the action-rate term saw it
    /// (`None` at an episode start and while `w_action_rate = 0`).
    pub fn prev_action(&self) -> Option<[f32; 3]> {
        self.prev_action
    }

    /// The remembered pre-penalty rewards, oldest first.
    pub fn history(&self) -> impl Iterator<Item = f32> + '_ {
        self.history.iter().copied()
    }

    /// The reward of one step for the target `target` and the executed
    /// action `a = (pitch, yaw, axial)` (clamped to [−1, 1], e.g. from
    /// `nav::gate_action`; the paper's terms use only pitch and yaw, the
    /// action-rate extension all three), with the lost-target rule of the
    /// module docs; `contact`: the step's motion touched the wall (read only
    /// with `succ_on_contact = false`).
    pub fn step(&mut self, cfg: &RewardConfig, target: &NavTarget, action: [f32; 3], contact: bool) -> RewardTerms {
        let (u, v) = normalized_target(target);
        self.step_inner(cfg, u, v, action, target.source.is_centre_fallback(), contact)
    }

    /// The paper's reward from `(u, v)` directly (no lost-target rule, no contact).
    pub fn step_uv(&mut self, cfg: &RewardConfig, u: f32, v: f32, action: [f32; 3]) -> RewardTerms {
        self.step_inner(cfg, u, v, action, false, false)
    }

    fn step_inner(&mut self, cfg: &RewardConfig, u: f32, v: f32, action: [f32; 3], lost: bool, contact: bool) -> RewardTerms {
        // Under the extension a contact step is no success (module docs).
        let may_succeed = cfg.succ_on_contact || !contact;
        let success = !lost && is_success(u, v, cfg.tau) && may_succeed;
        let on = |b: bool, w: f32, r: f32| if b { w * r } else { 0.0 };
        // A lost target is scored as if it sat in an image corner.
        let (du, dv) = if lost { (1.0, 1.0) } else { (u, v) };
        let mut t = RewardTerms { u, v, success, lost, ..RewardTerms::default() };
        match cfg.kind {
            RewardKind::Paper => {
                let (a_lr, a_ud) = (action[ACTION_YAW], action[ACTION_PITCH]);
                t.dis = on(cfg.use_dis, cfg.w_dis, r_dis(du, dv, cfg.eps));
                if !lost {
                    t.dir = on(cfg.use_dir, cfg.w_dir, r_dir(u, v, a_lr, a_ud, cfg.eps));
                    let succ = if may_succeed { r_succ(u, v, cfg.tau, cfg.succ_reward) } else { 0.0 };
                    t.succ = on(cfg.use_succ, cfg.w_succ, succ);
                }
                t.step = on(cfg.use_step, cfg.w_step, r_step(success, cfg.step_reward));
            }
            RewardKind::LumenDistance => t.dis = on(cfg.use_dis, cfg.w_dis, r_lumen(du, dv)),
        }
        let n = cfg.penalty_window.max(1);
        while self.history.len() >= n {
            self.history.pop_front();
        }
        self.history.push_back(t.pre_penalty());
        if cfg.kind == RewardKind::Paper {
            let p = r_penalty(self.history.iter().copied(), cfg.penalty_count, cfg.penalty_reward);
            t.penalty = on(cfg.use_penalty, cfg.w_penalty, p);
        }
        t.total = t.pre_penalty() + t.penalty;
        // Only while switched on: with w_action_rate = 0 the total, and the
        // serialised state, are bitwise the paper-literal ones.
        if cfg.w_action_rate > 0.0 {
            t.action_rate = r_action_rate(action, self.prev_action, cfg.w_action_rate);
            self.prev_action = Some(action);
            t.total += t.action_rate;
        }
        t
    }
}

impl RewardConfig {
    /// Whether an episode that ended with `t` is bootstrapped by PPO (a
    /// truncation): the horizon always, reaching the end with
    /// `end_bootstrap`, too many collisions never.
    pub fn bootstraps(&self, t: Termination) -> bool {
        t.is_truncation() || (self.end_bootstrap && t == Termination::ReachedEnd)
    }
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// The tip reached the end of the colon: centerline progress
    /// `s ≥ L_c − end_margin_mm`. A success; terminal (no bootstrapping)
    /// unless `reward.end_bootstrap` ([`RewardConfig::bootstraps`]).
    ReachedEnd,
    /// The number of steps with a tip or body wall contact reached
    /// `max_collisions`. A failure; terminal.
    TooManyCollisions,
    /// The step count reached `horizon_steps` (the MDP's horizon H). Not a
    /// failure of the agent: a truncation (PPO bootstraps the value).
    Horizon,
}

impl Termination {
    /// `true` only for [`Termination::ReachedEnd`].
    pub fn is_success(self) -> bool {
        self == Termination::ReachedEnd
    }

    /// `true` for [`Termination::Horizon`]: the episode was cut, not ended.
    pub fn is_truncation(self) -> bool {
        self == Termination::Horizon
    }
}

/// The termination rule, checked after each step in this priority order:
/// reached end (`progress_s_mm ≥ colon_length_mm − end_margin_mm`), then too
/// many collisions (`collision_steps ≥ max_collisions`), then horizon
/// (`steps ≥ horizon_steps`); `None` while the episode goes on.
/// `progress_s_mm` is the tip's centerline arc length in mm, `steps` the
/// number of steps taken so far.
pub fn termination(
    cfg: &RewardConfig,
    progress_s_mm: f32,
    colon_length_mm: f32,
    collision_steps: usize,
    steps: usize,
) -> Option<Termination> {
    if progress_s_mm >= colon_length_mm - cfg.end_margin_mm {
        Some(Termination::ReachedEnd)
    } else if collision_steps >= cfg.max_collisions {
        Some(Termination::TooManyCollisions)
    } else if steps >= cfg.horizon_steps {
        Some(Termination::Horizon)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPS: f32 = 1e-6;

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-5
    }

    #[test]
    fn r_dis_hand_values() {
        // u = 0.3, v = 0.4: √(0.25 + 1e-6) = 0.500001 → 0.499999.
        assert!(close(r_dis(0.3, 0.4, EPS), 1.0 - 0.250001f32.sqrt()));
        assert!(close(r_dis(0.3, 0.4, EPS), 0.499999));
        // Centre: 1 − √ε = 0.999.
        assert!(close(r_dis(0.0, 0.0, EPS), 0.999));
        // Corner: 1 − √(2 + ε).
        assert!(close(r_dis(1.0, -1.0, EPS), 1.0 - 2.000001f32.sqrt()));
    }

    #[test]
    fn r_dir_hand_values_and_sign() {
        // Target right (u = 0.6, v = 0): yaw right (+1) → ≈ +1, yaw left → ≈ −1.
        assert!(close(r_dir(0.6, 0.0, 1.0, 0.0, EPS), 0.6 / 0.360001f32.sqrt()));
        assert!(r_dir(0.6, 0.0, 1.0, 0.0, EPS) > 0.999);
        assert!(r_dir(0.6, 0.0, -1.0, 0.0, EPS) < -0.999);
        // Target down-left (u = −0.3, v = 0.4), action yaw −0.5, pitch +1:
        // (0.15 + 0.4)/0.500001 = 1.0999978.
        assert!(close(r_dir(-0.3, 0.4, -0.5, 1.0, EPS), 0.55 / 0.500001));
        // Perpendicular steering earns nothing.
        assert_eq!(r_dir(0.6, 0.0, 0.0, 1.0, EPS), 0.0);
        // Centred target: numerator 0, ε keeps it finite.
        assert_eq!(r_dir(0.0, 0.0, 1.0, 1.0, EPS), 0.0);
    }

    #[test]
    fn action_components_map_to_lr_and_ud() {
        // action = (pitch, yaw, axial); target right → yaw is rewarded.
        let cfg = RewardConfig { use_dis: false, use_succ: false, use_step: false, use_penalty: false, ..Default::default() };
        let mut s = RewardState::new();
        let t = s.step_uv(&cfg, 0.5, 0.0, [0.0, 1.0, 0.0]);
        assert!(t.dir > 0.99, "{t:?}");
        let t = s.step_uv(&cfg, 0.5, 0.0, [1.0, 0.0, 0.0]);
        assert_eq!(t.dir, 0.0);
        let t = s.step_uv(&cfg, 0.0, 0.5, [1.0, 0.0, 0.0]);
        assert!(t.dir > 0.99, "target below, pitch down: {t:?}");
    }

    #[test]
    fn succ_and_step() {
        assert_eq!(r_succ(0.05, -0.09, 0.1, 300.0), 300.0);
        assert_eq!(r_succ(0.1, 0.0, 0.1, 300.0), 0.0, "strict |u| < τ");
        assert_eq!(r_step(true, -0.015), 0.0);
        assert_eq!(r_step(false, -0.015), -0.015);
    }

    #[test]
    fn full_reward_hand_values() {
        let cfg = RewardConfig::default();
        let mut s = RewardState::new();
        // (u, v) = (0.3, 0.4), action (pitch 0.5, yaw −1, axial 1):
        // r_dis = 1 − 0.500001 = 0.499999; r_dir = (−0.3 + 0.2)/0.500001
        // = −0.1999996; r_succ = 0; r_step = −0.015; pre-penalty = 0.2849994 > 0
        // → no penalty; total = 0.2849994.
        let t = s.step_uv(&cfg, 0.3, 0.4, [0.5, -1.0, 1.0]);
        assert!(!t.success);
        assert!(close(t.dis, 0.499999) && close(t.dir, -0.1999996) && t.succ == 0.0, "{t:?}");
        assert!(close(t.step, -0.015) && t.penalty == 0.0 && close(t.total, 0.2849994), "{t:?}");
        // Aligned: (0.02, −0.01), no steering: r_dis = 1 − √(5e-4 + 1e-6),
        // r_succ = 300, r_step = 0.
        let t = s.step_uv(&cfg, 0.02, -0.01, [0.0, 0.0, 0.0]);
        assert!(t.success && t.succ == 300.0 && t.step == 0.0);
        assert!(close(t.total, 301.0 - 0.000501f32.sqrt()), "{t:?}");
        // Weights scale each term.
        let cfg2 = RewardConfig { w_dis: 2.0, w_succ: 0.5, ..cfg };
        let t2 = RewardState::new().step_uv(&cfg2, 0.02, -0.01, [0.0; 3]);
        assert!(close(t2.dis, 2.0 * t.dis) && t2.succ == 150.0);
    }

    #[test]
    fn penalty_window_exactly_five_of_ten_triggers_four_does_not() {
        // Five non-positive (0 counts as non-positive) → penalty.
        assert_eq!(r_penalty([0.0, -1.0, -2.0, -0.1, 2.0, -3.0, 1.0, 1.0, 1.0, 1.0], 5, -0.5), -0.5);
        // Four → none.
        assert_eq!(r_penalty([0.1, -1.0, -2.0, -0.1, 2.0, -3.0, 1.0, 1.0, 1.0, 1.0], 5, -0.5), 0.0);
    }

    #[test]
    fn penalty_window_through_reward_state() {
        // Only r_step (−0.015) and r_dis on; steps far off-centre have
        // r_dis + r_step < 0, centred-ish ones > 0.
        let cfg = RewardConfig { use_dir: false, use_succ: false, ..Default::default() };
        let bad = (1.0, 0.5); // r_dis = 1 − √1.25 < 0
        let good = (0.2, 0.0); // r_dis ≈ 0.8 > 0
        let mut s = RewardState::new();
        // 6 good, then 4 bad: window (10) has 4 non-positive → no penalty.
        for _ in 0..6 {
            assert_eq!(s.step_uv(&cfg, good.0, good.1, [0.0; 3]).penalty, 0.0);
        }
        for _ in 0..4 {
            assert_eq!(s.step_uv(&cfg, bad.0, bad.1, [0.0; 3]).penalty, 0.0);
        }
        // 5th bad: exactly 5 of the last 10 → penalty, added to the total.
        let t = s.step_uv(&cfg, bad.0, bad.1, [0.0; 3]);
        assert_eq!(t.penalty, -0.5);
        assert!(close(t.total, t.dis + t.step - 0.5));
        // The history stores pre-penalty rewards and keeps only N of them.
        assert_eq!(s.history().count(), 10);
        assert!(s.history().all(|r| r != t.total));
        // Window now = good×5, bad×5. One more good step drops an old good
        // one: good×4, bad×5, good → still 5 non-positive → penalty.
        assert_eq!(s.step_uv(&cfg, good.0, good.1, [0.0; 3]).penalty, -0.5, "window: 4 good, 5 bad, 1 good");
        s.reset();
        assert_eq!(s.history().count(), 0);
        // Disabled penalty: never paid.
        let off = RewardConfig { use_penalty: false, ..cfg };
        for _ in 0..10 {
            assert_eq!(s.step_uv(&off, bad.0, bad.1, [0.0; 3]).penalty, 0.0);
        }
    }

    #[test]
    fn action_rate_hand_values() {
        // a − a_prev = (0.5, −1.5, 0.2): 0.25 + 2.25 + 0.04 = 2.54 → −2·2.54 = −5.08.
        assert!(close(r_action_rate([0.5, -1.0, 0.2], Some([0.0, 0.5, 0.0]), 2.0), -5.08));
        // Bang-bang on every axis: (2, 2, 2) → −12c.
        assert_eq!(r_action_rate([1.0, 1.0, 1.0], Some([-1.0; 3]), 0.5), -6.0);
        // Constant action and the first step of an episode cost nothing.
        assert_eq!(r_action_rate([0.3, -0.2, 1.0], Some([0.3, -0.2, 1.0]), 3.0), 0.0);
        assert_eq!(r_action_rate([1.0; 3], None, 3.0), 0.0);
    }

    #[test]
    fn action_rate_through_reward_state() {
        let cfg = RewardConfig { w_action_rate: 0.5, ..Default::default() };
        let mut s = RewardState::new();
        // Step 1 (no a_{−1}): same as the paper-literal reward, a_0 remembered.
        let t0 = s.step_uv(&cfg, 0.3, 0.4, [0.5, -1.0, 1.0]);
        let p0 = RewardState::new().step_uv(&RewardConfig::default(), 0.3, 0.4, [0.5, -1.0, 1.0]);
        assert_eq!(t0.action_rate, 0.0);
        assert_eq!(t0, p0);
        assert_eq!(s.prev_action(), Some([0.5, -1.0, 1.0]));
        // Step 2: Δa = (−0.5, 1.5, −2): 0.25 + 2.25 + 4 = 6.5 → −3.25,
        // added to the total; the paper's terms as in the hand test above.
        let t1 = s.step_uv(&cfg, 0.3, 0.4, [0.0, 0.5, -1.0]);
        assert!(close(t1.action_rate, -3.25), "{t1:?}");
        // r_dis = 0.499999, r_dir = (0.5·0.3 + 0)/0.500001, r_step = −0.015.
        assert!(close(t1.pre_penalty(), 0.499999 + 0.15 / 0.500001 - 0.015), "{t1:?}");
        assert!(close(t1.total, t1.pre_penalty() + t1.penalty - 3.25), "{t1:?}");
        // The penalty window holds the paper's pre-penalty totals, not r_rate.
        assert!(s.history().all(|r| r > 0.0), "{:?}", s.history().collect::<Vec<_>>());
        // Reset forgets a_{t−1}: the next step pays no r_rate.
        s.reset();
        assert_eq!(s.prev_action(), None);
        assert_eq!(s.step_uv(&cfg, 0.3, 0.4, [-1.0; 3]).action_rate, 0.0);
    }

    #[test]
    fn action_rate_off_is_bitwise_the_paper_reward_and_state() {
        let on = RewardConfig { w_action_rate: 1.0, ..Default::default() };
        let off = RewardConfig::default();
        let (mut a, mut b) = (RewardState::new(), RewardState::new());
        for k in 0..25 {
            let act = [((k * 7) % 11) as f32 / 5.5 - 1.0, ((k * 3) % 7) as f32 / 3.5 - 1.0, 0.8];
            let (u, v) = (((k * 5) % 9) as f32 / 4.5 - 1.0, 0.05);
            let ta = a.step_uv(&off, u, v, act);
            let tb = b.step_uv(&on, u, v, act);
            assert_eq!(ta.action_rate, 0.0);
            assert_eq!(ta.total.to_bits(), (tb.pre_penalty() + tb.penalty).to_bits(), "step {k}");
            assert_eq!((ta.dis, ta.dir, ta.succ, ta.step, ta.penalty), (tb.dis, tb.dir, tb.succ, tb.step, tb.penalty), "step {k}");
        }
        assert_eq!(a.prev_action(), None, "off: nothing remembered");
        // Off: the state serialises exactly as before the extension existed.
        let json = serde_json::to_string(&a).unwrap();
        assert!(!json.contains("prev_action"), "{json}");
        let old: RewardState = serde_json::from_str(&json).unwrap();
        assert_eq!(old, a);
        // On: a_{t−1} round-trips (checkpoints), and the continued reward is bitwise equal.
        let json = serde_json::to_string(&b).unwrap();
        let mut b2: RewardState = serde_json::from_str(&json).unwrap();
        assert_eq!(b2, b);
        let (x, y) = (b.step_uv(&on, 0.2, 0.1, [1.0, -1.0, 0.0]), b2.step_uv(&on, 0.2, 0.1, [1.0, -1.0, 0.0]));
        assert_eq!(x.total.to_bits(), y.total.to_bits());
        assert!(x.action_rate < 0.0);
        // Off: the default config's TOML/JSON does not mention the field.
        assert!(!serde_json::to_string(&off).unwrap().contains("w_action_rate"));
        assert!(serde_json::to_string(&on).unwrap().contains("\"w_action_rate\":1.0"));
        let bad = RewardConfig { w_action_rate: -0.1, ..Default::default() };
        assert_eq!(bad.validate().unwrap_err().0, "reward.w_action_rate");
    }

    #[test]
    fn ablation_stages_switch_terms_in_paper_order() {
        let s1 = RewardConfig::ablation_stage(1);
        assert!(s1.use_dis && !s1.use_dir && !s1.use_succ && !s1.use_penalty && !s1.use_step);
        let s4 = RewardConfig::ablation_stage(4);
        assert!(s4.use_penalty && !s4.use_step);
        assert_eq!(RewardConfig::ablation_stage(5), RewardConfig::default());
        let t = RewardState::new().step_uv(&s1, 0.3, 0.4, [1.0, 1.0, 0.0]);
        assert_eq!((t.dir, t.succ, t.step, t.penalty), (0.0, 0.0, 0.0, 0.0));
        assert!(close(t.total, 0.499999));
    }

    #[test]
    fn lost_target_is_not_rewarded_as_aligned() {
        use crate::nav::TargetSource;
        let cfg = RewardConfig::default();
        let lost = NavTarget::centre(64, 64, TargetSource::DepthConstant, 0);
        let t = RewardState::new().step(&cfg, &lost, [1.0, 1.0, 0.0], false);
        assert!(t.lost && !t.success && t.succ == 0.0 && t.dir == 0.0, "{t:?}");
        assert!(close(t.dis, 1.0 - 2.000001f32.sqrt()) && close(t.step, -0.015), "{t:?}");
        // A real centred target is aligned.
        let seen = NavTarget { source: TargetSource::DepthLevel, ..lost };
        let t = RewardState::new().step(&cfg, &seen, [0.0; 3], false);
        assert!(!t.lost && t.success && t.succ == 300.0);
    }

    /// `succ_on_contact = false` (extension): an aligned step that touched
    /// the wall is no success — `r_succ = 0`, `r_step = −0.015` paid, the
    /// penalty window counts its pre-penalty total — while without contact,
    /// and with the default on any step, the reward is bitwise the paper's.
    #[test]
    fn no_success_on_contact_steps_when_switched_off() {
        use crate::nav::TargetSource;
        let paper = RewardConfig::default();
        let ext = RewardConfig { succ_on_contact: false, ..RewardConfig::default() };
        let aligned = NavTarget { source: TargetSource::DepthLevel, ..NavTarget::centre(64, 64, TargetSource::DepthConstant, 0) };
        let (u, v) = normalized_target(&aligned);
        assert!(is_success(u, v, paper.tau), "the centred target is aligned");
        // The default ignores contact: the same bits with and without it.
        let (a, b) = (RewardState::new().step(&paper, &aligned, [0.2, -0.1, 0.5], true), RewardState::new().step(&paper, &aligned, [0.2, -0.1, 0.5], false));
        assert_eq!(a.total.to_bits(), b.total.to_bits());
        assert!(a.success && a.succ == 300.0 && a.step == 0.0);
        // The extension without contact: the paper's reward, bitwise.
        let c = RewardState::new().step(&ext, &aligned, [0.2, -0.1, 0.5], false);
        assert_eq!(c.total.to_bits(), b.total.to_bits());
        // With contact: r_dis and r_dir as before, no r_succ, r_step paid.
        let mut s = RewardState::new();
        let d = s.step(&ext, &aligned, [0.2, -0.1, 0.5], true);
        assert!(!d.success && d.succ == 0.0 && close(d.step, -0.015), "{d:?}");
        assert_eq!((d.dis.to_bits(), d.dir.to_bits()), (b.dis.to_bits(), b.dir.to_bits()));
        assert!(close(d.total, b.total - 300.0 - 0.015), "{d:?} vs {b:?}");
        assert_eq!(s.history().last(), Some(d.pre_penalty()));
        // Resolved configs: the default leaves the field out (hashes as before), the extension writes it.
        assert!(!serde_json::to_string(&paper).unwrap().contains("succ_on_contact"));
        assert!(serde_json::to_string(&ext).unwrap().contains("\"succ_on_contact\":false"));
        let back: RewardConfig = toml::from_str("succ_on_contact = false").unwrap();
        assert_eq!(back, ext);
    }

    #[test]
    fn lumen_distance_variant() {
        assert!(close(r_lumen(0.3, 0.4), -0.5));
        let cfg = RewardConfig { kind: RewardKind::LumenDistance, ..Default::default() };
        let t = RewardState::new().step_uv(&cfg, 0.3, 0.4, [1.0, 1.0, 0.0]);
        assert_eq!((t.dis, t.dir, t.succ, t.step, t.penalty, t.total), (-0.5, 0.0, 0.0, 0.0, 0.0, -0.5));
    }

    #[test]
    fn termination_rule() {
        let cfg = RewardConfig { end_margin_mm: 20.0, max_collisions: 3, horizon_steps: 100, ..Default::default() };
        assert_eq!(termination(&cfg, 500.0, 1000.0, 0, 10), None);
        assert_eq!(termination(&cfg, 980.0, 1000.0, 5, 200), Some(Termination::ReachedEnd));
        assert_eq!(termination(&cfg, 979.9, 1000.0, 3, 200), Some(Termination::TooManyCollisions));
        assert_eq!(termination(&cfg, 979.9, 1000.0, 2, 100), Some(Termination::Horizon));
        assert!(Termination::ReachedEnd.is_success() && Termination::Horizon.is_truncation());
        assert!(!Termination::TooManyCollisions.is_success() && !Termination::TooManyCollisions.is_truncation());
        let (terminal, boot) = (RewardConfig::default(), RewardConfig { end_bootstrap: true, ..Default::default() });
        assert!(!terminal.bootstraps(Termination::ReachedEnd) && boot.bootstraps(Termination::ReachedEnd));
        for c in [&terminal, &boot] {
            assert!(c.bootstraps(Termination::Horizon) && !c.bootstraps(Termination::TooManyCollisions));
        }
    }

    #[test]
    fn config_validation_and_serde() {
        RewardConfig::default().validate().unwrap();
        let bad = RewardConfig { penalty_count: 11, ..Default::default() };
        let (f, m) = bad.validate().unwrap_err();
        assert_eq!(f, "reward.penalty_count");
        assert!(m.contains("[1, 10]"), "{m}");
        let bad = RewardConfig { tau: 0.0, ..Default::default() };
        assert_eq!(bad.validate().unwrap_err().0, "reward.tau");
        let bad = RewardConfig { step_reward: 0.1, ..Default::default() };
        assert_eq!(bad.validate().unwrap_err().0, "reward.step_reward");
        let c = RewardConfig { kind: RewardKind::LumenDistance, ..Default::default() };
        let s = serde_json::to_string(&c).unwrap();
        assert!(s.contains("\"lumen_distance\""));
        assert_eq!(serde_json::from_str::<RewardConfig>(&s).unwrap(), c);
        assert!(serde_json::from_str::<RewardConfig>("{\"taux\": 1}").is_err());
    }
}
