//! The minibatch losses of [`super::PpoLearner`] and their gradients with respect
//! to the head output `y = [μ | v̂]`, row by row (the backward pass of the network
//! takes it from there, [`super::mlp`]).
//!
//! PPO loss of a minibatch of `m` rows (RL-Games `a2c_continuous`):
//! `L = (1/m) Σ_rows [max(−Â·ρ, −Â·clip(ρ, 1±ε)) + ½c_v·ℓ_v + c_b·Σ_a relu(|μ_a| − 1.1)²] − c_e·H`
//! with `ρ = exp(log π(a|s) − log π_old)`, `log π = −½ Σ z² − Σ log σ − (A/2) ln 2π`,
//! `z = (a − μ)/σ`, and `ℓ_v = max((v̂ − R̂)², (V̂ + clip(v̂ − V̂, ±ε) − R̂)²)` (or `(v̂ − R̂)²`).
//!
//! Gradients (subgradients at the kinks as PyTorch takes them):
//! - `∂/∂ρ max(−Âρ, −Â·clip(ρ)) = −Â` when the unclipped term is the larger (or equal), else 0;
//!   `∂ρ/∂ log π = ρ`, `∂ log π/∂μ_a = z_a/σ_a`, `∂ log π/∂ log σ_a = z_a² − 1`;
//! - `∂ℓ_v/∂v̂ = 2(v̂ − R̂)` when the unclipped term is the larger (or equal), else
//!   `2(V̂ + clip(v̂ − V̂) − R̂)` inside the clip range and 0 outside;
//! - `∂/∂μ_a relu(|μ_a| − 1.1)² = 2·relu(|μ_a| − 1.1)·sign(μ_a)`;
//! - `∂(−c_e H)/∂ log σ_a = −c_e` (added once per minibatch by the learner).
//!
//! BC loss (HI-PPO) on demonstration rows: `L_BC = (β/n) Σ_rows Σ_a (μ_a − a*_a)²`,
//! `∂L_BC/∂μ_a = (2β/n)(μ_a − a*_a)`, no value gradient.

use super::config::PpoConfig;
use super::kernels::{exp, multiversion};
use super::learner::SOFT_BOUND;
use super::network::HALF_LN_2PI;

/// Diagnostic sums over a set of rows (added in a fixed order by the learner's reduction).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct LossSums {
    /// `Σ max(−Â·ρ, −Â·clip(ρ))`.
    pub pg: f64,
    /// `Σ ℓ_v`.
    pub v: f64,
    /// `Σ (ρ − 1) − log ρ`.
    pub approx_kl: f64,
    /// Rows with `|ρ − 1| > ε`.
    pub clipped: f64,
    /// `Σ KL(π_θ ‖ π_old)` (analytic, per row).
    pub kl: f64,
    /// `Σ_rows Σ_a relu(|μ_a| − 1.1)²`.
    pub bounds: f64,
    /// `Σ_rows Σ_a (μ_a − a*_a)²` of the BC loss.
    pub bc: f64,
}

impl LossSums {
    /// Field-wise `self += other`.
    pub(crate) fn add(&mut self, o: &LossSums) {
        self.pg += o.pg;
        self.v += o.v;
        self.approx_kl += o.approx_kl;
        self.clipped += o.clipped;
        self.kl += o.kl;
        self.bounds += o.bounds;
        self.bc += o.bc;
    }
}

/// The minibatch columns the PPO loss reads, row-major, `m` rows each.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PpoRows<'a> {
    /// Actions taken, `[m, A]`.
    pub actions: &'a [f32],
    /// `log π_old(a|s)`, `[m]`.
    pub log_probs: &'a [f32],
    /// `−Â` (normalised), `[m]`.
    pub neg_advantages: &'a [f32],
    /// Normalised return targets `R̂`, `[m]`.
    pub returns: &'a [f32],
    /// Normalised old values `V̂`, `[m]`.
    pub values: &'a [f32],
    /// Old means `μ_old`, `[m, A]`.
    pub mus: &'a [f32],
    /// Old `log σ_old`, `[m, A]`.
    pub log_stds: &'a [f32],
}

/// Constants of the PPO loss for one minibatch under the current parameters.
#[derive(Debug, Clone)]
pub(crate) struct PpoLoss {
    act_dim: usize,
    clip_eps: f32,
    clip_value: bool,
    /// `½·c_v/m`.
    value_scale: f32,
    /// `c_b/m`.
    bounds_scale: f32,
    inv_m: f32,
    /// Current `log σ`.
    log_std: Vec<f32>,
    /// `1/σ = e^{−log σ}`.
    inv_std: Vec<f32>,
    /// `σ² = e^{2 log σ}`.
    var: Vec<f32>,
    /// `Σ log σ + A·½ ln 2π`.
    logp_const: f32,
}

impl PpoLoss {
    /// The loss of an `m`-row minibatch under `log_std` (the current parameters' `log σ`).
    pub(crate) fn new(cfg: &PpoConfig, log_std: &[f32], m: usize) -> Self {
        let inv_m = 1.0 / m as f32;
        Self {
            act_dim: log_std.len(),
            clip_eps: cfg.clip_eps,
            clip_value: cfg.clip_value,
            value_scale: 0.5 * cfg.critic_coef * inv_m,
            bounds_scale: cfg.bounds_loss_coef * inv_m,
            inv_m,
            log_std: log_std.to_vec(),
            inv_std: log_std.iter().map(|&l| exp(-l)).collect(),
            var: log_std.iter().map(|&l| exp(2.0 * l)).collect(),
            logp_const: log_std.iter().sum::<f32>() + log_std.len() as f32 * HALF_LN_2PI,
        }
    }
}

/// Rows `start..start + t` of the minibatch: from the head output `y: [t, A+1]`,
/// writes `∂L/∂y` into `dy`, adds `∂L/∂ log σ` into `grad_log_std` and the
/// diagnostics into `sums`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn ppo_rows(
    loss: &PpoLoss,
    y: &[f32],
    dy: &mut [f32],
    rows: &PpoRows<'_>,
    start: usize,
    t: usize,
    grad_log_std: &mut [f32],
    sums: &mut LossSums,
) {
    let a = loss.act_dim;
    let w = a + 1;
    let eps = loss.clip_eps;
    let mut z = [0.0f32; 16];
    assert!(a <= z.len(), "at most 16 action dimensions");
    // ½e^{−2 log σ_old} of the previous row's log σ_old (rows of one rollout share it).
    let mut half_inv_var_old = [(f32::NAN, 0.0f32); 16];
    for r in 0..t {
        let g = start + r;
        let (yr, dyr) = (&y[r * w..(r + 1) * w], &mut dy[r * w..(r + 1) * w]);
        let act = &rows.actions[g * a..(g + 1) * a];
        // log π(a|s) = −½ Σ z² − Σ log σ − (A/2) ln 2π.
        let mut sumsq = 0.0f32;
        for i in 0..a {
            z[i] = (act[i] - yr[i]) * loss.inv_std[i];
            sumsq += z[i] * z[i];
        }
        let logratio = (-0.5 * sumsq - loss.logp_const) - rows.log_probs[g];
        let ratio = exp(logratio);
        // Clipped surrogate; ∂L/∂ log π = ρ·∂/∂ρ, the unclipped branch on ties.
        let nadv = rows.neg_advantages[g];
        let pg1 = nadv * ratio;
        let pg2 = nadv * ratio.clamp(1.0 - eps, 1.0 + eps);
        let dlogp = if pg1 >= pg2 { nadv * ratio * loss.inv_m } else { 0.0 };
        sums.pg += pg1.max(pg2) as f64;
        sums.approx_kl += ((ratio - 1.0) - logratio) as f64;
        sums.clipped += ((ratio - 1.0).abs() > eps) as u8 as f64;
        let (mut kl, mut bounds) = (0.0f32, 0.0f32);
        for i in 0..a {
            let mu = yr[i];
            // ∂ log π/∂μ = z/σ, ∂ log π/∂ log σ = z² − 1.
            let mut d = dlogp * z[i] * loss.inv_std[i];
            grad_log_std[i] += dlogp * (z[i] * z[i] - 1.0);
            let excess = mu.abs() - SOFT_BOUND;
            if excess > 0.0 {
                bounds += excess * excess;
                d += loss.bounds_scale * 2.0 * excess * mu.signum();
            }
            dyr[i] = d;
            // KL(π_θ ‖ π_old) = Σ log(σ_old/σ) + (σ² + (μ − μ_old)²)/(2σ_old²) − ½.
            let ls_old = rows.log_stds[g * a + i];
            if half_inv_var_old[i].0.to_bits() != ls_old.to_bits() {
                half_inv_var_old[i] = (ls_old, 0.5 * exp(-2.0 * ls_old));
            }
            let dm = mu - rows.mus[g * a + i];
            kl += ls_old - loss.log_std[i] + (loss.var[i] + dm * dm) * half_inv_var_old[i].1 - 0.5;
        }
        sums.kl += kl as f64;
        sums.bounds += bounds as f64;
        // Value loss.
        let (v, ret, old) = (yr[a], rows.returns[g], rows.values[g]);
        let d = v - ret;
        let (v_loss, dv) = if loss.clip_value {
            let dv_clip = (v - old).clamp(-eps, eps);
            let e = (old + dv_clip) - ret;
            let (unclipped, clipped) = (d * d, e * e);
            if unclipped >= clipped {
                (unclipped, 2.0 * d)
            } else {
                (clipped, if (v - old).abs() <= eps { 2.0 * e } else { 0.0 })
            }
        } else {
            (d * d, 2.0 * d)
        };
        sums.v += v_loss as f64;
        dyr[a] = loss.value_scale * dv;
    }
}

multiversion! {
    /// [`ppo_rows`] compiled for `isa`.
    #[allow(clippy::too_many_arguments)]
    fn ppo_tile(
        loss: &PpoLoss,
        y: &[f32],
        dy: &mut [f32],
        rows: &PpoRows<'_>,
        start: usize,
        t: usize,
        grad_log_std: &mut [f32],
        sums: &mut LossSums,
    ) => ppo_rows
}

/// BC rows `start..start + t`: `dy = (2β/n)(μ − a*)`, value gradient 0;
/// adds `Σ (μ − a*)²` to `sums.bc`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn bc_rows(y: &[f32], dy: &mut [f32], targets: &[f32], act_dim: usize, scale: f32, start: usize, t: usize, sums: &mut LossSums) {
    let (a, w) = (act_dim, act_dim + 1);
    let mut s = 0.0f32;
    for r in 0..t {
        let target = &targets[(start + r) * a..(start + r + 1) * a];
        for i in 0..a {
            let e = y[r * w + i] - target[i];
            s += e * e;
            dy[r * w + i] = scale * 2.0 * e;
        }
        dy[r * w + a] = 0.0;
    }
    sums.bc += s as f64;
}

multiversion! {
    /// [`bc_rows`] compiled for `isa`; `scale = β/n`.
    #[allow(clippy::too_many_arguments)]
    fn bc_tile(y: &[f32], dy: &mut [f32], targets: &[f32], act_dim: usize, scale: f32, start: usize, t: usize, sums: &mut LossSums) => bc_rows
}
