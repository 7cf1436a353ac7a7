//! The PPO and BC minibatch gradients by burn's autodiff (`flex` backend) of the
//! network written in burn tensors ([`super::network::forward`]) — the learner's
//! implementation before the hand-written one ([`super::mlp`], [`super::loss`]),
//! kept as its reference: the gradient tests compare the two
//! (`super::reference`), and [`GradientPath::Burn`] makes a learner run it, which
//! is the "burn" side of `colonav bench --only ppo`.
//!
//! It computes the same loss as [`super::loss`] (its module docs give the
//! equations), evaluated in row chunks of [`GRAD_CHUNK`] as
//! `Σ_chunks (Σ_rows ℓ)/m` with the chunks' gradients summed (the same gradient up
//! to float summation order, with every intermediate tensor small enough to stay
//! in cache); the entropy term enters once per minibatch.

use burn::tensor::{Device, Gradients, Tensor, TensorData};

use super::config::PpoConfig;
use super::learner::SOFT_BOUND;
use super::loss::{LossSums, PpoRows};
use super::network::{HALF_LN_2PI, NetShape, ParamSpec, forward, param_tensors};
use super::reduce::Partial;

/// Rows per burn forward/backward pass inside a minibatch: keeps the `[rows, 128]`
/// activations cache-resident; does not change the loss.
pub(crate) const GRAD_CHUNK: usize = 2048;

/// Which implementation computes a learner's minibatch gradients
/// ([`super::PpoLearner::set_gradient_path`]). Both compute `∂L/∂θ` of the same
/// loss (`super::loss`'s equations); the optimiser step, normalisers and
/// diagnostics around them are shared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GradientPath {
    /// The hand-written forward/backward pass on SIMD kernels, summed over rows in
    /// a fixed tree: bitwise the same on any number of threads. The default.
    #[default]
    HandWritten,
    /// burn's autodiff on the `flex` backend (the reference; benchmarks).
    Burn,
}

/// burn's devices for the gradients: `constants` holds the data, `device` (its
/// autodiff wrapper) the parameters that require gradients.
#[derive(Debug, Clone)]
pub(crate) struct BurnGradients {
    constants: Device,
    device: Device,
}

impl Default for BurnGradients {
    fn default() -> Self {
        let constants = Device::flex();
        let device = constants.clone().autodiff();
        Self { constants, device }
    }
}

/// The parameter tensors of `params` on `device`, each marked `require_grad`.
fn grad_params(shape: &NetShape, params: &[f32], device: &Device) -> Vec<Tensor<2>> {
    param_tensors(shape, params, device).into_iter().map(|p| p.require_grad()).collect()
}

/// Adds the gradient of every tensor in `p` (in [`NetShape::param_specs`] order)
/// into the flat `into` (parameter layout).
pub(crate) fn add_flat_grads(p: &[Tensor<2>], specs: &[ParamSpec], grads: &Gradients, into: &mut [f32]) {
    for (t, s) in p.iter().zip(specs) {
        if let Some(g) = t.grad(grads) {
            let g = g.into_data();
            let g = g.as_slice::<f32>().expect("f32 gradients");
            for (acc, &gi) in into[s.range()].iter_mut().zip(g) {
                *acc += gi;
            }
        }
    }
}

impl BurnGradients {
    /// `∂L/∂θ` of the PPO minibatch loss
    /// `L = (1/m) Σ_rows [max(−Â·ρ, −Â·clip(ρ, 1±ε)) + ½c_v·ℓ_v + c_b·Σ_a relu(|μ_a| − 1.1)²] − c_e·H`
    /// (`super::loss`) at `params`, on the `m` rows `obs: [m, obs_dim]` and `rows`, with
    /// the same diagnostic sums as the hand-written path (`sums.bc` = 0).
    pub(crate) fn ppo(&self, shape: &NetShape, params: &[f32], cfg: &PpoConfig, obs: &[f32], rows: &PpoRows<'_>, m: usize) -> Partial {
        let (o, a) = (shape.obs_dim, shape.act_dim);
        let specs = shape.param_specs();
        let p = grad_params(shape, params, &self.device);
        let log_std = p[specs.len() - 1].clone();
        let old_log_std = &params[shape.log_std_offset()..];
        let inv_m = 1.0 / m as f32;
        let mut out = Partial { grads: vec![0.0; params.len()], sums: LossSums::default() };
        let sums = &mut out.sums;
        for start in (0..m).step_by(GRAD_CHUNK) {
            let c = GRAD_CHUNK.min(m - start);
            let dev = &self.constants;
            let chunk = |v: &[f32], w: usize| {
                Tensor::<2>::from_data(TensorData::new(v[start * w..(start + c) * w].to_vec(), [c, w]), dev)
            };
            let mb_obs = chunk(obs, o);
            let mb_actions = chunk(rows.actions, a);
            let mb_logprobs = chunk(rows.log_probs, 1);
            let mb_neg_advantages = chunk(rows.neg_advantages, 1);
            let mb_returns = chunk(rows.returns, 1);
            let mb_values = chunk(rows.values, 1);

            // Forward: [μ | v̂] = net(x̂).
            let y = forward(shape, &p, mb_obs);
            let mu = y.clone().narrow(1, 0, a);
            let newvalue = y.narrow(1, a, 1);

            // log π(a|s) = −½ Σ ((a − μ)/σ)² − Σ log σ − (A/2) ln 2π.
            let z = (mb_actions - mu.clone()) * log_std.clone().neg().exp();
            let newlogprob =
                z.square().sum_dim(1).mul_scalar(-0.5) - log_std.clone().sum_dim(1).add_scalar(a as f32 * HALF_LN_2PI);

            // ρ = π/π_old; Σ max(−Â·ρ, −Â·clip(ρ, 1−ε, 1+ε)).
            let logratio = newlogprob - mb_logprobs;
            let ratio = logratio.clone().exp();
            let pg_loss1 = mb_neg_advantages.clone() * ratio.clone();
            let pg_loss2 = mb_neg_advantages * ratio.clone().clamp(1.0 - cfg.clip_eps, 1.0 + cfg.clip_eps);
            let pg_sum = pg_loss1.max_pair(pg_loss2).sum();

            // Σ max((v − R̂)², (V̂ + clip(v − V̂, ±ε) − R̂)²) (or Σ (v − R̂)²).
            let v_sum = if cfg.clip_value {
                let v_loss_unclipped = (newvalue.clone() - mb_returns.clone()).square();
                let v_clipped = mb_values.clone() + (newvalue - mb_values).clamp(-cfg.clip_eps, cfg.clip_eps);
                let v_loss_clipped = (v_clipped - mb_returns).square();
                v_loss_unclipped.max_pair(v_loss_clipped).sum()
            } else {
                (newvalue - mb_returns).square().sum()
            };

            // Σ Σ_a relu(|μ_a| − 1.1)².
            let b_sum = (mu.clone().abs() - SOFT_BOUND).clamp_min(0.0).square().sum();

            // loss chunk = (pg + ½·c_v·v + c_b·b)/m, and −c_e·H once.
            let mut loss = pg_sum.clone().mul_scalar(inv_m) + v_sum.clone().mul_scalar(0.5 * cfg.critic_coef * inv_m);
            if cfg.entropy_coef > 0.0 && start == 0 {
                // H = Σ log σ + A·(½ + ½ ln 2π), independent of the data.
                let entropy = log_std.clone().sum().add_scalar(a as f32 * (0.5 + HALF_LN_2PI));
                loss = loss - entropy.mul_scalar(cfg.entropy_coef);
            }
            if cfg.bounds_loss_coef > 0.0 {
                loss = loss + b_sum.clone().mul_scalar(cfg.bounds_loss_coef * inv_m);
            }
            add_flat_grads(&p, &specs, &loss.backward(), &mut out.grads);

            // Diagnostics beside the loss, from the pre-step forward pass.
            sums.pg += pg_sum.into_scalar::<f32>() as f64;
            sums.v += v_sum.into_scalar::<f32>() as f64;
            sums.bounds += b_sum.into_scalar::<f32>() as f64;
            let ratio_d = ratio.into_data();
            let ratio_v = ratio_d.as_slice::<f32>().expect("f32");
            let logratio_d = logratio.into_data();
            let logratio_v = logratio_d.as_slice::<f32>().expect("f32");
            let mu_d = mu.into_data();
            let mu_v = mu_d.as_slice::<f32>().expect("f32");
            for i in 0..c {
                let r = start + i;
                sums.approx_kl += ((ratio_v[i] - 1.0) - logratio_v[i]) as f64;
                sums.clipped += ((ratio_v[i] - 1.0).abs() > cfg.clip_eps) as u8 as f64;
                sums.kl += super::network::gaussian_kl(
                    &mu_v[i * a..(i + 1) * a],
                    old_log_std,
                    &rows.mus[r * a..(r + 1) * a],
                    &rows.log_stds[r * a..(r + 1) * a],
                ) as f64;
            }
        }
        out
    }

    /// `∂L_BC/∂θ` of `L_BC = (coef/n) Σ_rows Σ_a (μ_a(x̂) − a*_a)²` on the `n` rows
    /// `obs: [n, obs_dim]`, `targets: [n, act_dim]`; `sums.bc = Σ_rows Σ_a (μ_a − a*_a)²`.
    pub(crate) fn bc(&self, shape: &NetShape, params: &[f32], obs: &[f32], targets: &[f32], n: usize, coef: f32) -> Partial {
        let (o, a) = (shape.obs_dim, shape.act_dim);
        let specs = shape.param_specs();
        let p = grad_params(shape, params, &self.device);
        let x = Tensor::<2>::from_data(TensorData::new(obs[..n * o].to_vec(), [n, o]), &self.constants);
        let target = Tensor::<2>::from_data(TensorData::new(targets[..n * a].to_vec(), [n, a]), &self.constants);
        let sq_sum = (forward(shape, &p, x).narrow(1, 0, a) - target).square().sum();
        let mut out = Partial { grads: vec![0.0; params.len()], sums: LossSums::default() };
        add_flat_grads(&p, &specs, &sq_sum.clone().mul_scalar(coef / n as f32).backward(), &mut out.grads);
        out.sums.bc = sq_sum.into_scalar::<f32>() as f64;
        out
    }
}
