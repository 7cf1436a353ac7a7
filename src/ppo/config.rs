//! `[ppo]`: hyper-parameters of the PPO learner and its actor-critic network.
//!
//! Defaults follow the paper where it speaks (Sec. "Implementation details":
//! MLP [128, 64], ELU, D2RL, γ = 0.99, τ = λ = 0.95, lr 3·10⁻⁴, "batch size 16"
//! which in RL-Games is the per-env rollout `horizon_length`) and RL-Games'
//! continuous-control defaults (the IsaacGymEnvs / Isaac Lab `rl_games_ppo_cfg`
//! files the paper's Isaac Lab setup derives from) everywhere else. Each field
//! names its source.

use serde::{Deserialize, Serialize};

use crate::config::{check_count, check_range};

/// Hidden-layer non-linearity of the shared trunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `elu(x) = x` for `x > 0`, `exp(x) − 1` otherwise (α = 1) — the paper's choice.
    Elu,
    /// `relu(x) = max(x, 0)`.
    Relu,
    /// `tanh(x)`.
    Tanh,
}

impl Activation {
    /// Stable small integer used in checkpoints and weight snapshots.
    pub fn code(self) -> u32 {
        match self {
            Activation::Elu => 0,
            Activation::Relu => 1,
            Activation::Tanh => 2,
        }
    }

    /// Inverse of [`Activation::code`].
    pub fn from_code(code: u32) -> Option<Self> {
        match code {
            0 => Some(Activation::Elu),
            1 => Some(Activation::Relu),
            2 => Some(Activation::Tanh),
            _ => None,
        }
    }

    /// The lowercase config name.
    pub fn as_str(self) -> &'static str {
        match self {
            Activation::Elu => "elu",
            Activation::Relu => "relu",
            Activation::Tanh => "tanh",
        }
    }
}

/// Learning-rate schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    /// RL-Games' `AdaptiveScheduler` ("legacy" schedule type, its default): after
    /// every minibatch, `kl > 2·kl_threshold ⇒ lr ← max(lr/1.5, 1e-6)`,
    /// `kl < kl_threshold/2 ⇒ lr ← min(lr·1.5, ppo.lr_max)` (default 1e-2).
    Adaptive,
    /// Constant learning rate.
    Fixed,
}

/// `[ppo]`: the PPO learner (clipped surrogate, GAE, normalisers, Adam).
///
/// Loss of one minibatch (RL-Games `a2c_continuous`):
/// `loss = pg_loss + 0.5·critic_coef·v_loss − entropy_coef·entropy + bounds_loss_coef·b_loss`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Widths of the shared trunk's hidden layers; paper: `[128, 64]`.
    /// 1–8 layers, each 1–4096 wide.
    pub hidden: Vec<usize>,
    /// Trunk non-linearity; paper: `elu`.
    pub activation: Activation,
    /// D2RL dense connections (the observation is concatenated into the input of
    /// every hidden layer after the first); paper: `true`.
    pub d2rl: bool,
    /// Initial Adam learning rate; paper: 3·10⁻⁴. In (0, 0.01].
    pub learning_rate: f32,
    /// Learning-rate schedule; RL-Games Isaac configs: `adaptive`.
    pub lr_schedule: LrSchedule,
    /// Target KL(π_new ‖ π_old) of the adaptive schedule; RL-Games: 0.008. In (0, 1].
    pub kl_threshold: f32,
    /// Upper clamp of the adaptive schedule, `lr ← min(lr·1.5, lr_max)`;
    /// RL-Games: 1e-2 (`AdaptiveScheduler.max_lr`, [`crate::ppo::MAX_LR`]).
    /// With the paper's 300-per-step `r_succ` the adaptive rule climbs to
    /// 1e-2 and the policy's entropy collapses (experiments/long_run);
    /// a lower clamp keeps the rule without that. In [learning_rate, 0.01]
    /// (checked whatever the schedule; unused by `fixed`).
    /// Left out of the resolved config while at 1e-2, so configs that do not
    /// set it hash as before.
    #[serde(skip_serializing_if = "is_default_lr_max")]
    pub lr_max: f32,
    /// Discount factor γ; paper: 0.99. In [0, 1].
    pub gamma: f32,
    /// GAE parameter λ (RL-Games' `tau`); paper: 0.95. In [0, 1].
    pub gae_lambda: f32,
    /// PPO ratio clip ε (RL-Games `e_clip`); RL-Games: 0.2. Also the value clip. In (0, 1].
    pub clip_eps: f32,
    /// Clip the value prediction to `old ± clip_eps` (RL-Games `clip_value`); RL-Games: `true`.
    pub clip_value: bool,
    /// Critic coefficient `c` in `0.5·c·v_loss`; RL-Games Isaac configs: 4
    /// (IsaacGymEnvs / Isaac Lab use 4 for most tasks, 2 for a few; 4 with the
    /// 0.5 factor is a plain 2·MSE on the normalised return). In [0, 100].
    pub critic_coef: f32,
    /// Entropy bonus coefficient; RL-Games continuous configs: 0. In [0, 1].
    pub entropy_coef: f32,
    /// Coefficient of RL-Games' bounds loss on the Gaussian mean
    /// `Σ_a relu(μ_a − 1.1)² + relu(−μ_a − 1.1)²`; RL-Games Isaac configs: 1e-4. In [0, 10].
    pub bounds_loss_coef: f32,
    /// Global gradient-norm clip (RL-Games `grad_norm` with `truncate_grads`); RL-Games: 1.
    /// 0 disables clipping. In [0, 1000].
    pub max_grad_norm: f32,
    /// Passes over the batch per update (RL-Games `mini_epochs`); RL-Games: 5. In [1, 100].
    pub mini_epochs: usize,
    /// Rollout length per env between updates (RL-Games `horizon_length`); paper's
    /// "batch size of 16" = RL-Games horizon 16. In [1, 100000].
    pub horizon: usize,
    /// Samples per gradient step (RL-Games `minibatch_size`); `horizon × n_envs` must be a
    /// multiple of it (checked by [`crate::ppo::PpoLearner::new`]). Large minibatches amortise
    /// per-op overhead on the CPU. Our default: 256 (= the default 16 envs × horizon 16, one minibatch per epoch). In [1, 16777216].
    pub minibatch_size: usize,
    /// Minibatches per epoch instead of their size (CleanRL's
    /// `num_minibatches`): `minibatch_size = train.envs × horizon / num_minibatches`,
    /// derived when the config is loaded (`ExperimentConfig::resolve_minibatch`),
    /// so the minibatch follows the env count and any actor layout whose batch
    /// it divides works. Exclusive with `minibatch_size` in a file (`--set`
    /// of one replaces the other). Not written to the resolved config, which
    /// holds the derived `minibatch_size` (so it hashes like that explicit
    /// config). In [1, 16777216].
    #[serde(skip_serializing)]
    pub num_minibatches: Option<usize>,
    /// Normalise observations with a running mean/std (RL-Games `normalize_input`): `true`.
    pub normalize_input: bool,
    /// Normalise value targets with a running mean/std of returns (RL-Games `normalize_value`): `true`.
    pub normalize_value: bool,
    /// Normalise advantages to zero mean, unit std — per minibatch here (CleanRL),
    /// RL-Games normalises per batch (`normalize_advantage`): `true`.
    pub normalize_advantage: bool,
    /// Clip of normalised observations to `[−obs_clip, obs_clip]`; RL-Games: 5. In (0, 1000].
    pub obs_clip: f32,
    /// Bootstrap truncated (time-out) episodes with the value of their final observation
    /// (RL-Games `value_bootstrap`); `true`. When `false` truncation is treated as termination.
    pub bootstrap_truncated: bool,
    /// Initial state-independent log-std of the Gaussian policy; RL-Games
    /// `sigma_init: const_initializer val 0`: 0. In [-5, 2].
    pub init_log_std: f32,
    /// Test-only: flip the sign of the advantage (the learner must then not improve).
    #[doc(hidden)]
    #[serde(skip)]
    pub debug_flip_advantage: bool,
}

fn is_default_lr_max(v: &f32) -> bool {
    *v == crate::ppo::MAX_LR
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            hidden: vec![128, 64],
            activation: Activation::Elu,
            d2rl: true,
            learning_rate: 3e-4,
            lr_schedule: LrSchedule::Adaptive,
            kl_threshold: 0.008,
            lr_max: crate::ppo::MAX_LR,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_eps: 0.2,
            clip_value: true,
            critic_coef: 4.0,
            entropy_coef: 0.0,
            bounds_loss_coef: 1e-4,
            max_grad_norm: 1.0,
            mini_epochs: 5,
            horizon: 16,
            minibatch_size: 256,
            num_minibatches: None,
            normalize_input: true,
            normalize_value: true,
            normalize_advantage: true,
            obs_clip: 5.0,
            bootstrap_truncated: true,
            init_log_std: 0.0,
            debug_flip_advantage: false,
        }
    }
}

impl PpoConfig {
    /// Checks every value against its documented range.
    ///
    /// Returns `(dotted field, message)` of the first violation, e.g.
    /// `("ppo.gamma", "= 1.5 is outside [0, 1]")`.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if !(1..=8).contains(&self.hidden.len()) {
            return Err(("ppo.hidden".into(), format!("has {} layers; allowed: 1 to 8", self.hidden.len())));
        }
        for (i, &w) in self.hidden.iter().enumerate() {
            check_count(&format!("ppo.hidden[{i}]"), w, 1, 4096)?;
        }
        check_range("ppo.learning_rate", self.learning_rate, 0.0, 0.01, false)?;
        check_range("ppo.kl_threshold", self.kl_threshold, 0.0, 1.0, false)?;
        check_range("ppo.lr_max", self.lr_max, 0.0, 0.01, false)?;
        if self.lr_max < self.learning_rate {
            return Err(("ppo.lr_max".into(), format!("= {} is below ppo.learning_rate = {}", self.lr_max, self.learning_rate)));
        }
        check_range("ppo.gamma", self.gamma, 0.0, 1.0, true)?;
        check_range("ppo.gae_lambda", self.gae_lambda, 0.0, 1.0, true)?;
        check_range("ppo.clip_eps", self.clip_eps, 0.0, 1.0, false)?;
        check_range("ppo.critic_coef", self.critic_coef, 0.0, 100.0, true)?;
        check_range("ppo.entropy_coef", self.entropy_coef, 0.0, 1.0, true)?;
        check_range("ppo.bounds_loss_coef", self.bounds_loss_coef, 0.0, 10.0, true)?;
        check_range("ppo.max_grad_norm", self.max_grad_norm, 0.0, 1000.0, true)?;
        check_count("ppo.mini_epochs", self.mini_epochs, 1, 100)?;
        check_count("ppo.horizon", self.horizon, 1, 100_000)?;
        check_count("ppo.minibatch_size", self.minibatch_size, 1, 1 << 24)?;
        if let Some(k) = self.num_minibatches {
            check_count("ppo.num_minibatches", k, 1, 1 << 24)?;
        }
        check_range("ppo.obs_clip", self.obs_clip, 0.0, 1000.0, false)?;
        check_range("ppo.init_log_std", self.init_log_std, -5.0, 2.0, true)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip_through_toml() {
        let c = PpoConfig::default();
        c.validate().unwrap();
        let text = toml::to_string(&c).unwrap();
        let back: PpoConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, c);
        let empty: PpoConfig = toml::from_str("").unwrap();
        assert_eq!(empty, c);
    }

    #[test]
    fn validation_names_the_field_and_range() {
        let c = PpoConfig { gamma: 1.5, ..PpoConfig::default() };
        let (field, msg) = c.validate().unwrap_err();
        assert_eq!(field, "ppo.gamma");
        assert!(msg.contains("[0, 1]"), "{msg}");

        let c = PpoConfig { hidden: vec![128, 0], ..PpoConfig::default() };
        assert_eq!(c.validate().unwrap_err().0, "ppo.hidden[1]");

        let c = PpoConfig { lr_max: 1e-4, ..PpoConfig::default() };
        let (field, msg) = c.validate().unwrap_err();
        assert_eq!(field, "ppo.lr_max");
        assert!(msg.contains("below ppo.learning_rate"), "{msg}");
        let c = PpoConfig { lr_max: 1e-3, ..PpoConfig::default() };
        assert!(c.validate().is_ok());
        let text = toml::to_string(&PpoConfig::default()).unwrap();
        assert!(!text.contains("lr_max"), "the default clamp stays out of resolved configs (their hash is unchanged)");
        assert!(toml::to_string(&c).unwrap().contains("lr_max = 0.001"));

        let c = PpoConfig { hidden: vec![], ..PpoConfig::default() };
        assert_eq!(c.validate().unwrap_err().0, "ppo.hidden");

        assert!(toml::from_str::<PpoConfig>("gama = 0.9").is_err());
        assert!(toml::from_str::<PpoConfig>("debug_flip_advantage = true").is_err());
    }
}
