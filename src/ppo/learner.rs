//! The PPO update (Schulman et al. 2017) as RL-Games' `a2c_continuous` computes it,
//! written one equation per block in CleanRL's naming.

use std::time::Instant;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::adam::{Adam, clip_grad_norm};
use super::burn_path::{BurnGradients, GradientPath};
use super::config::{LrSchedule, PpoConfig};
use super::error::PpoError;
use super::gae::compute_gae;
use super::kernels::Isa;
use super::loss::{PpoLoss, PpoRows, bc_tile, ppo_tile};
use super::mlp::Net;
use super::network::{NetShape, gaussian_entropy};
use super::reduce::{Partial, sum_over_rows};
use super::normalizer::RunningMeanStd;
use super::policy::{Policy, PolicyWeights};
use super::RolloutBuffer;

/// Lower clamp of the adaptive learning rate (RL-Games `AdaptiveScheduler.min_lr`).
pub const MIN_LR: f32 = 1e-6;
/// Default upper clamp of the adaptive learning rate, `ppo.lr_max` (RL-Games `AdaptiveScheduler.max_lr`).
pub const MAX_LR: f32 = 1e-2;
/// Soft bound of RL-Games' bounds loss on the Gaussian mean.
pub const SOFT_BOUND: f32 = 1.1;

/// RL-Games' adaptive rule: `kl > 2·target ⇒ max(lr/1.5, 1e-6)`;
/// `kl < target/2 ⇒ min(lr·1.5, lr_max)` (RL-Games: `lr_max = 1e-2`); otherwise `lr`.
pub fn adaptive_lr(lr: f32, kl: f32, kl_target: f32, lr_max: f32) -> f32 {
    if kl > 2.0 * kl_target {
        (lr / 1.5).max(MIN_LR)
    } else if kl < 0.5 * kl_target {
        (lr * 1.5).min(lr_max)
    } else {
        lr
    }
}

/// Fraction of the return variance the value estimates explain:
/// `EV = 1 − Var(y − ŷ)/Var(y)` (NaN when `Var(y) = 0`).
pub fn explained_variance(y_pred: &[f32], y_true: &[f32]) -> f32 {
    let n = y_true.len() as f64;
    let var = |xs: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = xs.collect();
        let m = v.iter().sum::<f64>() / n;
        v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n
    };
    let var_y = var(&mut y_true.iter().map(|&y| y as f64));
    if var_y == 0.0 {
        return f32::NAN;
    }
    let var_res = var(&mut y_true.iter().zip(y_pred).map(|(&y, &p)| y as f64 - p as f64));
    (1.0 - var_res / var_y) as f32
}

/// Serialisable state of a ChaCha generator: seed, stream and word position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct RngState {
    /// The 32-byte key.
    pub seed: [u8; 32],
    /// Stream id.
    pub stream: u64,
    /// Position in the stream, in 32-bit words.
    pub word_pos: u128,
}

impl RngState {
    /// Captures `rng` exactly.
    pub fn capture(rng: &ChaCha8Rng) -> Self {
        Self { seed: rng.get_seed(), stream: rng.get_stream(), word_pos: rng.get_word_pos() }
    }

    /// A generator that continues exactly where the captured one stood.
    pub fn restore(&self) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(self.word_pos);
        rng
    }
}

/// Everything the learner needs to continue bitwise (checkpointed by [`crate::checkpoint`]).
#[derive(Debug, Clone, PartialEq)]
pub struct LearnerState {
    /// Network architecture.
    pub shape: NetShape,
    /// Flat parameters `[num_params]`.
    pub params: Vec<f32>,
    /// Adam moments and step count.
    pub adam: Adam,
    /// Observation statistics `[obs_dim]`.
    pub obs_rms: RunningMeanStd,
    /// Return statistics `[1]`.
    pub value_rms: RunningMeanStd,
    /// Current (adaptive) learning rate.
    pub lr: f32,
    /// Minibatch-shuffle generator.
    pub rng: RngState,
    /// PPO updates done (= policy version).
    pub updates: u64,
}

/// Diagnostics of one [`PpoLearner::update`]; losses and KLs are means over all minibatches.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Clipped surrogate loss `mean(max(−Â·ρ, −Â·clip(ρ, 1±ε)))`.
    pub pg_loss: f32,
    /// Value loss (normalised units) `mean(max((v−R̂)², (v_clip−R̂)²))`.
    pub v_loss: f32,
    /// Policy entropy (after the update).
    pub entropy: f32,
    /// Bounds loss `mean Σ_a relu(|μ_a| − 1.1)²`.
    pub bounds_loss: f32,
    /// Analytic `KL(π_new ‖ π_old)` (RL-Games' `kl`, drives the adaptive lr).
    pub kl: f32,
    /// CleanRL's estimator `mean((ρ − 1) − log ρ)` of `KL(π_old ‖ π_new)`.
    pub approx_kl: f32,
    /// Fraction of samples with `|ρ − 1| > ε`.
    pub clip_frac: f32,
    /// Gradient norm before clipping.
    pub grad_norm: f32,
    /// Learning rate after the update.
    pub lr: f32,
    /// `1 − Var(R − V)/Var(R)` of the rollout's value estimates.
    pub explained_variance: f32,
    /// Mean return target `R` of the batch (return units).
    pub mean_return: f32,
    /// Mean advantage before normalisation.
    pub mean_advantage: f32,
    /// Gradient samples per second: `batch · mini_epochs / wall_s`.
    pub samples_per_s: f32,
    /// Wall time of the update in seconds.
    pub wall_s: f32,
    /// Policy version after this update.
    pub policy_version: u64,
}

/// Optional terms of [`PpoLearner::update_with`] used by the baselines (all off by default,
/// and then the update is bitwise [`PpoLearner::update`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct UpdateExtras<'a> {
    /// Per-step costs `c_t`, `[horizon, n_envs]` like the rewards (C-PPO). With costs the
    /// reward and cost advantages are standardised over the batch and combined as
    /// `Â = (A − λ·A_c)/(1 + λ)`, `A_c` the GAE of the costs against a zero cost baseline
    /// (the `(γλ)`-discounted cost-to-go) — the penalised advantage of PPO-Lagrangian.
    pub costs: Option<&'a [f32]>,
    /// The Lagrange multiplier λ ≥ 0 of the cost advantage.
    pub lambda: f32,
    /// Behaviour-cloning demonstrations (HI-PPO): raw observations `[n, obs_dim]`
    /// and expert actions `[n, act_dim]`; empty = no BC term.
    pub bc_obs: &'a [f32],
    /// Expert actions of `bc_obs`.
    pub bc_actions: &'a [f32],
    /// Coefficient `β` of the BC term `β·mean Σ_a (μ_a(x̂) − a*_a)²` added to every
    /// minibatch loss, on a demonstration minibatch of the same size (at most all demos).
    pub bc_coef: f32,
}

impl UpdateExtras<'_> {
    fn bc_active(&self) -> bool {
        self.bc_coef > 0.0 && !self.bc_obs.is_empty()
    }
}

/// Diagnostics of the extra terms of the last [`PpoLearner::update_with`] / [`PpoLearner::bc_pretrain`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ExtraStats {
    /// Mean BC loss `mean Σ_a (μ_a − a*_a)²` over the update's minibatches (or the
    /// last pre-training epoch); 0 without BC.
    pub bc_loss: f32,
    /// Mean per-step cost of the rollout; 0 without costs.
    pub mean_cost: f32,
    /// λ the advantages were penalised with.
    pub lambda: f32,
}

/// The PPO learner: parameters, Adam, normalisers, adaptive lr and shuffle RNG.
///
/// Deterministic: given the seed and the same rollouts, every update is bitwise
/// identical, on any number of threads (parameters are initialised from a seeded
/// ChaCha8; the default [`GradientPath::HandWritten`] sums gradients in a fixed order).
#[derive(Debug)]
pub struct PpoLearner {
    cfg: PpoConfig,
    n_envs: usize,
    state: LearnerState,
    isa: Isa,
    /// `Some` when the gradients come from burn ([`GradientPath::Burn`]).
    burn: Option<BurnGradients>,
    extra: ExtraStats,
}

impl PpoLearner {
    /// A fresh learner for `obs_dim`/`act_dim`, rollouts of `cfg.horizon × n_envs`,
    /// parameters initialised from `seed`.
    pub fn new(cfg: &PpoConfig, obs_dim: usize, act_dim: usize, n_envs: usize, seed: u64) -> Result<Self, PpoError> {
        let shape = NetShape::from_config(cfg, obs_dim, act_dim);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Self::check(cfg, &shape, n_envs)?;
        let params = shape.init_params(cfg.init_log_std, &mut rng);
        let state = LearnerState {
            adam: Adam::new(params.len()),
            params,
            obs_rms: RunningMeanStd::new(obs_dim),
            value_rms: RunningMeanStd::new(1),
            lr: cfg.learning_rate,
            rng: RngState::capture(&rng),
            updates: 0,
            shape,
        };
        Self::from_state(cfg, n_envs, state)
    }

    /// Continues from a saved state (see [`PpoLearner::state`]); `cfg` must describe
    /// the same network as `state.shape`.
    pub fn from_state(cfg: &PpoConfig, n_envs: usize, state: LearnerState) -> Result<Self, PpoError> {
        let shape = NetShape::from_config(cfg, state.shape.obs_dim, state.shape.act_dim);
        if shape != state.shape {
            return Err(PpoError::shape("learner state: network", format!("{shape:?}"), format!("{:?}", state.shape)));
        }
        Self::check(cfg, &shape, n_envs)?;
        let n = shape.num_params();
        for (what, len) in [("params", state.params.len()), ("adam.m", state.adam.m.len()), ("adam.v", state.adam.v.len())] {
            if len != n {
                return Err(PpoError::shape(format!("learner state: {what}"), n, len));
            }
        }
        if state.obs_rms.dim() != shape.obs_dim || state.value_rms.dim() != 1 {
            return Err(PpoError::shape(
                "learner state: normaliser dims",
                format!("[{}], [1]", shape.obs_dim),
                format!("[{}], [{}]", state.obs_rms.dim(), state.value_rms.dim()),
            ));
        }
        Ok(Self { cfg: cfg.clone(), n_envs, state, isa: Isa::detect(), burn: None, extra: ExtraStats::default() })
    }

    fn check(cfg: &PpoConfig, shape: &NetShape, n_envs: usize) -> Result<(), PpoError> {
        cfg.validate().map_err(|(field, message)| PpoError::InvalidConfig { field, message })?;
        for (what, v) in [("obs_dim", shape.obs_dim), ("act_dim", shape.act_dim), ("n_envs", n_envs)] {
            if v == 0 {
                return Err(PpoError::ZeroDimension { what });
            }
        }
        let batch = cfg.horizon * n_envs;
        if !batch.is_multiple_of(cfg.minibatch_size) {
            return Err(PpoError::MinibatchDoesNotDivide {
                minibatch_size: cfg.minibatch_size,
                horizon: cfg.horizon,
                n_envs,
                batch,
            });
        }
        Ok(())
    }

    /// Chooses the implementation of the minibatch gradients (PPO update and BC
    /// pre-training); the learner state, and so checkpoints, do not depend on it.
    /// [`GradientPath::Burn`] is for benchmarks and tests: its sums follow burn's
    /// and rayon's order, so its updates are not bitwise reproducible across thread
    /// counts.
    pub fn set_gradient_path(&mut self, path: GradientPath) {
        self.burn = match path {
            GradientPath::HandWritten => None,
            GradientPath::Burn => Some(self.burn.take().unwrap_or_default()),
        };
    }

    /// The implementation of the minibatch gradients ([`PpoLearner::set_gradient_path`]).
    pub fn gradient_path(&self) -> GradientPath {
        if self.burn.is_some() { GradientPath::Burn } else { GradientPath::HandWritten }
    }

    /// The configuration in use.
    pub fn config(&self) -> &PpoConfig {
        &self.cfg
    }

    /// Network architecture.
    pub fn shape(&self) -> &NetShape {
        &self.state.shape
    }

    /// Envs per rollout.
    pub fn n_envs(&self) -> usize {
        self.n_envs
    }

    /// Current learning rate.
    pub fn lr(&self) -> f32 {
        self.state.lr
    }

    /// PPO updates done so far (= policy version).
    pub fn updates(&self) -> u64 {
        self.state.updates
    }

    /// A copy of the complete learner state.
    pub fn state(&self) -> LearnerState {
        self.state.clone()
    }

    /// An empty rollout buffer of this learner's `[horizon, n_envs]`.
    pub fn new_buffer(&self) -> RolloutBuffer {
        RolloutBuffer::new(self.cfg.horizon, self.n_envs, self.state.shape.obs_dim, self.state.shape.act_dim)
    }

    /// The current policy as a snapshot (version = updates done).
    pub fn policy_weights(&self) -> PolicyWeights {
        PolicyWeights {
            version: self.state.updates,
            shape: self.state.shape.clone(),
            params: self.state.params.clone(),
            normalize_input: self.cfg.normalize_input,
            obs_clip: self.cfg.obs_clip,
            obs_rms: self.state.obs_rms.clone(),
            normalize_value: self.cfg.normalize_value,
            value_rms: self.state.value_rms.clone(),
        }
    }

    /// A [`Policy`] acting with the current weights.
    pub fn policy(&self) -> Policy {
        Policy::new(self.policy_weights()).expect("the learner's own weights fit its shape")
    }

    /// One PPO update on a full rollout: `mini_epochs` passes of shuffled minibatches.
    ///
    /// 1. Observation statistics absorb the batch, then `x̂ = clip((x−μ)/σ, ±obs_clip)`.
    /// 2. GAE (`compute_gae`) in return units gives `Â`, `R = Â + V`.
    /// 3. Return statistics absorb `R`; targets `R̂ = norm(R)`, old values `V̂ = norm(V)`.
    /// 4. Per minibatch: `Â ← (Â − mean)/(std + 1e-8)`; `ρ = exp(log π − log π_old)`;
    ///    `loss = pg_loss + ½·c_v·v_loss − c_e·H + c_b·b_loss`; backward; clip ‖g‖; Adam;
    ///    adaptive lr from the analytic KL of that minibatch.
    pub fn update(&mut self, buf: &RolloutBuffer) -> Result<UpdateStats, PpoError> {
        self.update_with(buf, &UpdateExtras::default())
    }

    /// Diagnostics of the extra terms of the last update or BC pre-training.
    pub fn extra_stats(&self) -> ExtraStats {
        self.extra
    }

    /// [`PpoLearner::update`] with the baselines' optional terms ([`UpdateExtras`]):
    /// cost-penalised advantages (C-PPO) and a behaviour-cloning loss (HI-PPO).
    pub fn update_with(&mut self, buf: &RolloutBuffer, extras: &UpdateExtras<'_>) -> Result<UpdateStats, PpoError> {
        let started = Instant::now();
        let cfg = self.cfg.clone();
        let (o, a) = (self.state.shape.obs_dim, self.state.shape.act_dim);
        if buf.horizon != cfg.horizon || buf.n_envs != self.n_envs || buf.obs_dim != o || buf.act_dim != a {
            return Err(PpoError::shape(
                "rollout buffer [horizon, n_envs, obs_dim, act_dim]",
                format!("[{}, {}, {o}, {a}]", cfg.horizon, self.n_envs),
                format!("[{}, {}, {}, {}]", buf.horizon, buf.n_envs, buf.obs_dim, buf.act_dim),
            ));
        }
        buf.check()?;
        let batch_size = buf.batch_size();

        // 1. Observation normalisation.
        let mut b_obs = buf.obs.clone();
        if cfg.normalize_input {
            self.state.obs_rms.update(&buf.obs);
            self.state.obs_rms.normalize_in_place(&mut b_obs, cfg.obs_clip);
        }

        // 2. GAE in return units.
        let (b_advantages, b_returns) = compute_gae(
            &buf.rewards,
            &buf.values,
            &buf.terminated,
            &buf.truncated,
            &buf.bootstrap_values,
            &buf.last_values,
            cfg.gamma,
            cfg.gae_lambda,
            cfg.bootstrap_truncated,
        );
        let explained_var = explained_variance(&buf.values, &b_returns);
        self.extra = ExtraStats::default();
        let mut b_advantages = b_advantages;
        if let Some(costs) = extras.costs {
            if costs.len() != batch_size {
                return Err(PpoError::shape("update costs", batch_size, costs.len()));
            }
            let zeros = vec![0.0f32; batch_size];
            let (cost_adv, _) = compute_gae(
                costs,
                &zeros,
                &buf.terminated,
                &buf.truncated,
                &zeros,
                &vec![0.0; self.n_envs],
                cfg.gamma,
                cfg.gae_lambda,
                cfg.bootstrap_truncated,
            );
            let mut cost_adv = cost_adv;
            standardize(&mut b_advantages);
            standardize(&mut cost_adv);
            crate::baselines::lagrangian::penalised_advantage(&mut b_advantages, &cost_adv, extras.lambda);
            self.extra.mean_cost = (costs.iter().map(|&c| c as f64).sum::<f64>() / batch_size as f64) as f32;
            self.extra.lambda = extras.lambda;
        }
        let bc = if extras.bc_active() {
            let n = extras.bc_obs.len() / o;
            if extras.bc_obs.len() != n * o || extras.bc_actions.len() != n * a {
                return Err(PpoError::shape("update bc_actions", n * a, extras.bc_actions.len()));
            }
            let mut x = extras.bc_obs.to_vec();
            if cfg.normalize_input {
                self.state.obs_rms.normalize_in_place(&mut x, cfg.obs_clip);
            }
            Some((x, n))
        } else {
            None
        };
        // Demonstration minibatches come from their own stream, seeded by the update count,
        // so the PPO shuffle stream is the same with and without BC.
        let mut bc_rng = ChaCha8Rng::seed_from_u64(0xb0c1_0000_0000_0000 ^ self.state.updates);
        let mut bc_rows = BcRows::default();
        let mut bc_sum = 0.0f64;

        // 3. Value normalisation: the critic regresses normalised returns.
        let (b_values_n, b_returns_n): (Vec<f32>, Vec<f32>) = if cfg.normalize_value {
            self.state.value_rms.update(&b_returns);
            let rms = &self.state.value_rms;
            (
                buf.values.iter().map(|&v| rms.normalize_scalar(0, v)).collect(),
                b_returns.iter().map(|&r| rms.normalize_scalar(0, r)).collect(),
            )
        } else {
            (buf.values.clone(), b_returns.clone())
        };

        // 4. Mini-epochs over shuffled minibatches.
        let mb_size = cfg.minibatch_size;
        let n_mb = batch_size / mb_size;
        let mut rng = self.state.rng.restore();
        let mut b_inds: Vec<usize> = (0..batch_size).collect();
        let mut sums = UpdateStats::default();
        let mut mb = Minibatch::with_capacity(mb_size, o, a);
        for _epoch in 0..cfg.mini_epochs {
            b_inds.shuffle(&mut rng);
            for chunk in b_inds.chunks_exact(mb_size) {
                mb.gather(
                    chunk,
                    &b_obs,
                    buf,
                    &b_advantages,
                    &b_returns_n,
                    &b_values_n,
                    cfg.normalize_advantage,
                    cfg.debug_flip_advantage,
                );
                if let Some((x, n)) = &bc {
                    bc_rows.draw(&mut bc_rng, x, extras.bc_actions, *n, mb_size.min(*n), o, a);
                }
                let bc_mb = bc.as_ref().map(|_| (&bc_rows, extras.bc_coef));
                let (s, bc_value) = self.step(&mb, &cfg, bc_mb);
                bc_sum += bc_value as f64;
                sums.pg_loss += s.pg_loss;
                sums.v_loss += s.v_loss;
                sums.bounds_loss += s.bounds_loss;
                sums.kl += s.kl;
                sums.approx_kl += s.approx_kl;
                sums.clip_frac += s.clip_frac;
                sums.grad_norm += s.grad_norm;
                if cfg.lr_schedule == LrSchedule::Adaptive {
                    self.state.lr = adaptive_lr(self.state.lr, s.kl, cfg.kl_threshold, cfg.lr_max);
                }
            }
        }
        self.state.rng = RngState::capture(&rng);
        self.state.updates += 1;

        let k = (cfg.mini_epochs * n_mb) as f32;
        if bc.is_some() {
            self.extra.bc_loss = (bc_sum / k as f64) as f32;
        }
        let wall_s = started.elapsed().as_secs_f32();
        let n = batch_size as f64;
        Ok(UpdateStats {
            pg_loss: sums.pg_loss / k,
            v_loss: sums.v_loss / k,
            entropy: gaussian_entropy(&self.state.params[self.state.shape.log_std_offset()..]),
            bounds_loss: sums.bounds_loss / k,
            kl: sums.kl / k,
            approx_kl: sums.approx_kl / k,
            clip_frac: sums.clip_frac / k,
            grad_norm: sums.grad_norm / k,
            lr: self.state.lr,
            explained_variance: explained_var,
            mean_return: (b_returns.iter().map(|&r| r as f64).sum::<f64>() / n) as f32,
            mean_advantage: (b_advantages.iter().map(|&x| x as f64).sum::<f64>() / n) as f32,
            samples_per_s: (batch_size * cfg.mini_epochs) as f32 / wall_s.max(1e-9),
            wall_s,
            policy_version: self.state.updates,
        })
    }

    /// One gradient step on one minibatch; returns its diagnostics.
    ///
    /// 1. `∂L/∂θ` of the minibatch loss (`super::loss`'s equations) and its
    ///    diagnostic sums, by [`ppo_gradient`] (or burn, [`GradientPath::Burn`]);
    /// 2. plus `∂(β·L_BC)/∂θ` on the demonstration rows (HI-PPO);
    /// 3. `g ← g·min(1, c/‖g‖)`, then Adam.
    fn step(&mut self, mb: &Minibatch, cfg: &PpoConfig, bc: Option<(&BcRows, f32)>) -> (UpdateStats, f32) {
        let (shape, params) = (&self.state.shape, &self.state.params[..]);
        let rows = PpoRows {
            actions: &mb.actions,
            log_probs: &mb.log_probs,
            neg_advantages: &mb.neg_advantages,
            returns: &mb.returns,
            values: &mb.values,
            mus: &mb.mus,
            log_stds: &mb.log_stds,
        };
        let m = mb.len;
        let net = Net::with_backward(self.isa, shape, params);
        let Partial { mut grads, sums } = match &self.burn {
            None => ppo_gradient(&net, cfg, &mb.obs, &rows, m),
            Some(b) => b.ppo(shape, params, cfg, &mb.obs, &rows, m),
        };
        let mut bc_value = 0.0f32;
        if let Some((rows, coef)) = bc {
            // HI-PPO: β·mean Σ_a (μ_a(x̂_demo) − a*_a)², once per minibatch.
            let bc = match &self.burn {
                None => bc_gradient(&net, rows, coef),
                Some(b) => b.bc(shape, params, &rows.obs, &rows.actions, rows.len, coef),
            };
            bc_value = bc.sums.bc as f32 / rows.len as f32;
            grads.iter_mut().zip(&bc.grads).for_each(|(g, b)| *g += b);
        }

        let grad_norm = clip_grad_norm(&mut grads, cfg.max_grad_norm);
        self.state.adam.step(&mut self.state.params, &grads, self.state.lr);

        let mf = m as f64;
        let stats = UpdateStats {
            pg_loss: (sums.pg / mf) as f32,
            v_loss: (sums.v / mf) as f32,
            bounds_loss: (sums.bounds / mf) as f32,
            kl: (sums.kl / mf) as f32,
            approx_kl: (sums.approx_kl / mf) as f32,
            clip_frac: (sums.clipped / mf) as f32,
            grad_norm,
            ..UpdateStats::default()
        };
        (stats, bc_value)
    }

    /// Behaviour-cloning pre-training of the actor mean (HI-PPO): the observation
    /// statistics absorb the demonstrations, then `epochs` passes of shuffled minibatches
    /// minimise `L_BC = mean Σ_a (μ_a(x̂) − a*_a)²` with a fresh Adam at `lr` (gradient
    /// norm clipped at `ppo.max_grad_norm`); the PPO optimiser state, lr, shuffle stream
    /// and update count are untouched. `seed` drives the shuffles. Returns the mean loss
    /// of the last epoch (NaN for zero epochs).
    pub fn bc_pretrain(
        &mut self,
        obs: &[f32],
        actions: &[f32],
        epochs: usize,
        minibatch: usize,
        lr: f32,
        seed: u64,
    ) -> Result<f32, PpoError> {
        let (o, a) = (self.state.shape.obs_dim, self.state.shape.act_dim);
        let n = obs.len() / o;
        if n == 0 || obs.len() != n * o {
            return Err(PpoError::shape("bc_pretrain obs", format!("[n > 0, {o}]"), obs.len()));
        }
        if actions.len() != n * a {
            return Err(PpoError::shape("bc_pretrain actions", n * a, actions.len()));
        }
        let mut x = obs.to_vec();
        if self.cfg.normalize_input {
            self.state.obs_rms.update(obs);
            self.state.obs_rms.normalize_in_place(&mut x, self.cfg.obs_clip);
        }
        let mut adam = Adam::new(self.state.params.len());
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut inds: Vec<usize> = (0..n).collect();
        let mut rows = BcRows::default();
        let mut last = f32::NAN;
        for _ in 0..epochs {
            inds.shuffle(&mut rng);
            let (mut sum, mut count) = (0.0f64, 0usize);
            for chunk in inds.chunks(minibatch.max(1)) {
                rows.gather(chunk, &x, actions, o, a);
                let Partial { mut grads, sums } = match &self.burn {
                    None => bc_gradient(&Net::with_backward(self.isa, &self.state.shape, &self.state.params), &rows, 1.0),
                    Some(b) => b.bc(&self.state.shape, &self.state.params, &rows.obs, &rows.actions, rows.len, 1.0),
                };
                clip_grad_norm(&mut grads, self.cfg.max_grad_norm);
                adam.step(&mut self.state.params, &grads, lr);
                sum += sums.bc / rows.len as f64;
                count += 1;
            }
            last = (sum / count as f64) as f32;
        }
        self.extra = ExtraStats { bc_loss: last, ..ExtraStats::default() };
        Ok(last)
    }
}

/// Gathered `mb_*` arrays of one minibatch (row `i` = batch index `inds[i]`).
#[derive(Debug, Default)]
struct Minibatch {
    len: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    advantages: Vec<f32>,
    /// `−Â` (the surrogate is written as a loss).
    neg_advantages: Vec<f32>,
    returns: Vec<f32>,
    values: Vec<f32>,
    mus: Vec<f32>,
    log_stds: Vec<f32>,
}

impl Minibatch {
    fn with_capacity(m: usize, o: usize, a: usize) -> Self {
        Self {
            len: 0,
            obs: Vec::with_capacity(m * o),
            actions: Vec::with_capacity(m * a),
            log_probs: Vec::with_capacity(m),
            advantages: Vec::with_capacity(m),
            neg_advantages: Vec::with_capacity(m),
            returns: Vec::with_capacity(m),
            values: Vec::with_capacity(m),
            mus: Vec::with_capacity(m * a),
            log_stds: Vec::with_capacity(m * a),
        }
    }

    /// Gathers rows `inds`; with `normalize_advantage`, `Â ← (Â − mean)/(std + 1e-8)`
    /// over the minibatch (population std).
    #[allow(clippy::too_many_arguments)]
    fn gather(
        &mut self,
        inds: &[usize],
        b_obs: &[f32],
        buf: &RolloutBuffer,
        b_advantages: &[f32],
        b_returns: &[f32],
        b_values: &[f32],
        normalize_advantage: bool,
        flip_advantage: bool,
    ) {
        let (o, a) = (buf.obs_dim, buf.act_dim);
        self.len = inds.len();
        for v in [
            &mut self.obs,
            &mut self.actions,
            &mut self.log_probs,
            &mut self.advantages,
            &mut self.neg_advantages,
            &mut self.returns,
            &mut self.values,
            &mut self.mus,
            &mut self.log_stds,
        ] {
            v.clear();
        }
        for &i in inds {
            self.obs.extend_from_slice(&b_obs[i * o..(i + 1) * o]);
            self.actions.extend_from_slice(&buf.actions[i * a..(i + 1) * a]);
            self.mus.extend_from_slice(&buf.mus[i * a..(i + 1) * a]);
            self.log_stds.extend_from_slice(&buf.log_stds[i * a..(i + 1) * a]);
            self.log_probs.push(buf.log_probs[i]);
            self.advantages.push(b_advantages[i]);
            self.returns.push(b_returns[i]);
            self.values.push(b_values[i]);
        }
        if normalize_advantage {
            let n = self.len as f64;
            let mean = self.advantages.iter().map(|&x| x as f64).sum::<f64>() / n;
            let var = self.advantages.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
            let denom = var.sqrt() + 1e-8;
            for x in &mut self.advantages {
                *x = ((*x as f64 - mean) / denom) as f32;
            }
        }
        if flip_advantage {
            self.advantages.iter_mut().for_each(|x| *x = -*x);
        }
        self.neg_advantages.extend(self.advantages.iter().map(|&x| -x));
    }
}

/// `x ← (x − mean)/(std + 1e-8)` over the whole slice (population std).
fn standardize(x: &mut [f32]) {
    let n = x.len() as f64;
    if n == 0.0 {
        return;
    }
    let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n;
    let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
    let denom = var.sqrt() + 1e-8;
    for v in x {
        *v = ((*v as f64 - mean) / denom) as f32;
    }
}

/// Rows of a behaviour-cloning minibatch: normalised observations and expert actions.
#[derive(Debug, Default)]
struct BcRows {
    len: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
}

impl BcRows {
    fn gather(&mut self, inds: &[usize], x: &[f32], actions: &[f32], o: usize, a: usize) {
        self.obs.clear();
        self.actions.clear();
        for &i in inds {
            self.obs.extend_from_slice(&x[i * o..(i + 1) * o]);
            self.actions.extend_from_slice(&actions[i * a..(i + 1) * a]);
        }
        self.len = inds.len();
    }

    /// `m` rows drawn uniformly with replacement from `n` demonstrations.
    #[allow(clippy::too_many_arguments)]
    fn draw(&mut self, rng: &mut ChaCha8Rng, x: &[f32], actions: &[f32], n: usize, m: usize, o: usize, a: usize) {
        use rand::Rng;
        let inds: Vec<usize> = (0..m).map(|_| rng.random_range(0..n)).collect();
        self.gather(&inds, x, actions, o, a);
    }
}

/// `∂L/∂θ` of the PPO minibatch loss
/// `L = (1/m) Σ_rows [max(−Â·ρ, −Â·clip(ρ, 1±ε)) + ½c_v·ℓ_v + c_b·Σ_a relu(|μ_a| − 1.1)²] − c_e·H`
/// (`super::loss`) at `net`'s parameters, on the `m` rows `obs: [m, obs_dim]` and `rows`,
/// and its diagnostic sums, by the hand-written passes:
/// 1. per tile of rows, [`Net::forward`] gives `y = [μ | v̂]`;
/// 2. [`ppo_tile`] writes each row's `∂L/∂y` (and adds `∂L/∂ log σ`);
/// 3. [`Net::backward`] adds the tile's `∂L/∂θ`;
/// 4. tiles are summed in the fixed tree of [`sum_over_rows`] (bitwise the same on any
///    number of threads); the data-independent `∂(−c_e H)/∂ log σ_a = −c_e` enters once.
pub(crate) fn ppo_gradient(net: &Net<'_>, cfg: &PpoConfig, obs: &[f32], rows: &PpoRows<'_>, m: usize) -> Partial {
    let (o, isa, params) = (net.obs_dim(), net.isa(), net.params());
    let ls = params.len() - (net.out_dim() - 1);
    let loss = PpoLoss::new(cfg, &params[ls..], m);
    let mut total = sum_over_rows(m, params.len(), &|start, t, tape, p| {
        let x = &obs[start * o..(start + t) * o];
        net.forward(x, t, tape);
        ppo_tile(isa, &loss, &tape.y, &mut tape.dy, rows, start, t, &mut p.grads[ls..], &mut p.sums);
        net.backward(x, t, tape, &mut p.grads);
    });
    if cfg.entropy_coef > 0.0 {
        // −c_e·H, H = Σ log σ + A·(½ + ½ ln 2π): ∂/∂ log σ_a = −c_e.
        total.grads[ls..].iter_mut().for_each(|g| *g -= cfg.entropy_coef);
    }
    total
}

/// Gradient of `L_BC = (coef/n) Σ_rows Σ_a (μ_a(x̂) − a*_a)²` on the `n` demonstration
/// `rows` (`sums.bc` = `Σ_rows Σ_a (μ_a − a*_a)²`).
fn bc_gradient(net: &Net<'_>, rows: &BcRows, coef: f32) -> Partial {
    let (o, a) = (net.obs_dim(), net.out_dim() - 1);
    let scale = coef / rows.len as f32;
    sum_over_rows(rows.len, net.num_params(), &|start, t, tape, p| {
        let x = &rows.obs[start * o..(start + t) * o];
        net.forward(x, t, tape);
        bc_tile(net.isa(), &tape.y, &mut tape.dy, &rows.actions, a, scale, start, t, &mut p.sums);
        net.backward(x, t, tape, &mut p.grads);
    })
}
