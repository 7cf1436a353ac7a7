//! The actor-critic: a shared D2RL MLP trunk with a Gaussian policy head and a
//! value head — RL-Games' `actor_critic` network with `separate = false`,
//! `fixed_sigma = true`, `d2rl = true`.
//!
//! Forward pass for `x: [batch, obs_dim]` (already normalised), hidden widths `h₁..h_L`:
//! - `z₁ = act(x·W₁ + b₁)`, `W₁: [obs_dim, h₁]`;
//! - `z_l = act([z_{l−1}, x]·W_l + b_l)`, `W_l: [h_{l−1} + obs_dim, h_l]` (D2RL; without
//!   D2RL `W_l: [h_{l−1}, h_l]` and the input is `z_{l−1}` alone);
//! - head `y = z_L·W_h + b_h`, `W_h: [h_L, act_dim + 1]`: columns `0..act_dim` are the
//!   Gaussian mean `μ` (no squashing), column `act_dim` is the normalised value `v̂`
//!   (RL-Games' separate `mu` and `value` linears fused into one matmul);
//! - `log σ: [act_dim]` is a free parameter (state independent).
//!
//! Parameters live in one flat `Vec<f32>` in the order of [`NetShape::param_specs`],
//! each matrix row-major `[in, out]`. Initialisation is RL-Games' `default`
//! initialiser (PyTorch's `Linear` default, `U(−1/√fan_in, 1/√fan_in)` weights)
//! with zero biases, and `log σ = init_log_std`, all drawn from a seeded ChaCha
//! generator so runs are bitwise reproducible.

use burn::tensor::{Device, Tensor, TensorData, activation};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::config::{Activation, PpoConfig};

/// `½·ln(2π)`.
pub const HALF_LN_2PI: f32 = 0.918_938_5;

/// Architecture of the actor-critic; two networks with equal shapes have
/// interchangeable flat parameter vectors.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct NetShape {
    /// Observation dimension (nav: 4).
    pub obs_dim: usize,
    /// Action dimension (nav: 3).
    pub act_dim: usize,
    /// Hidden widths of the shared trunk, e.g. `[128, 64]`.
    pub hidden: Vec<usize>,
    /// Trunk non-linearity.
    pub activation: Activation,
    /// Whether layers after the first also see the observation (D2RL).
    pub d2rl: bool,
}

/// Where one parameter tensor sits in the flat vector.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamSpec {
    /// Name, e.g. `trunk.0.weight`, `head.bias`, `log_std`.
    pub name: String,
    /// Offset of its first element in the flat vector.
    pub offset: usize,
    /// Shape `[rows, cols]` (biases and `log_std` are `[1, n]`).
    pub shape: [usize; 2],
}

impl ParamSpec {
    /// Number of elements `rows·cols`.
    pub fn len(&self) -> usize {
        self.shape[0] * self.shape[1]
    }

    /// Whether the tensor is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The element range in the flat vector.
    pub fn range(&self) -> std::ops::Range<usize> {
        self.offset..self.offset + self.len()
    }
}

impl NetShape {
    /// The shape configured by `cfg` for the given observation/action dimensions.
    pub fn from_config(cfg: &PpoConfig, obs_dim: usize, act_dim: usize) -> Self {
        Self { obs_dim, act_dim, hidden: cfg.hidden.clone(), activation: cfg.activation, d2rl: cfg.d2rl }
    }

    /// `(fan_in, fan_out)` of every linear layer: the hidden layers, then the fused head
    /// `[h_L, act_dim + 1]`.
    pub fn linear_dims(&self) -> Vec<(usize, usize)> {
        let mut dims = Vec::with_capacity(self.hidden.len() + 1);
        let mut prev = self.obs_dim;
        for (l, &h) in self.hidden.iter().enumerate() {
            let fan_in = if l > 0 && self.d2rl { prev + self.obs_dim } else { prev };
            dims.push((fan_in, h));
            prev = h;
        }
        dims.push((prev, self.act_dim + 1));
        dims
    }

    /// The parameter tensors in flat order: for each linear `weight [in, out]`,
    /// `bias [1, out]`; then `log_std [1, act_dim]`.
    pub fn param_specs(&self) -> Vec<ParamSpec> {
        let mut specs = Vec::new();
        let mut offset = 0;
        let n_lin = self.hidden.len() + 1;
        for (l, (fan_in, fan_out)) in self.linear_dims().into_iter().enumerate() {
            let prefix = if l + 1 == n_lin { "head".to_string() } else { format!("trunk.{l}") };
            for (suffix, shape) in [("weight", [fan_in, fan_out]), ("bias", [1, fan_out])] {
                specs.push(ParamSpec { name: format!("{prefix}.{suffix}"), offset, shape });
                offset += shape[0] * shape[1];
            }
        }
        specs.push(ParamSpec { name: "log_std".into(), offset, shape: [1, self.act_dim] });
        specs
    }

    /// Total number of parameters.
    pub fn num_params(&self) -> usize {
        self.param_specs().last().map(|s| s.offset + s.len()).unwrap_or(0)
    }

    /// Offset of `log_std` in the flat vector (it is the last tensor).
    pub fn log_std_offset(&self) -> usize {
        self.num_params() - self.act_dim
    }

    /// Fresh parameters: weights `U(−1/√fan_in, 1/√fan_in)`, biases 0, `log σ = init_log_std`.
    pub fn init_params(&self, init_log_std: f32, rng: &mut impl Rng) -> Vec<f32> {
        let mut p = vec![0.0f32; self.num_params()];
        for spec in self.param_specs() {
            if spec.name.ends_with(".weight") {
                let bound = 1.0 / (spec.shape[0] as f32).sqrt();
                for w in &mut p[spec.range()] {
                    *w = rng.random_range(-bound..bound);
                }
            } else if spec.name == "log_std" {
                p[spec.range()].fill(init_log_std);
            }
        }
        p
    }
}

/// Builds the parameter tensors from the flat vector on `device` (as constants;
/// [`super::burn_path`] marks them `require_grad`). burn is the reference
/// implementation of the network: [`super::mlp`] computes the same by hand.
pub(crate) fn param_tensors(shape: &NetShape, flat: &[f32], device: &Device) -> Vec<Tensor<2>> {
    shape
        .param_specs()
        .iter()
        .map(|s| Tensor::<2>::from_data(TensorData::new(flat[s.range()].to_vec(), s.shape), device))
        .collect()
}

/// The trunk non-linearity (reference). ELU is computed as `r + exp(x − r) − 1` with `r = relu(x)`
/// (so `x − r = min(x, 0)`), which equals `x` for `x > 0` and `exp(x) − 1` otherwise,
/// using only branch-free ops: burn's `activation::elu` (`mask_where`) and `clamp`
/// (`mask_fill`) are branchy scalar loops on the flex backend, forward and backward,
/// and were the largest cost of the burn update.
fn apply_activation(a: Activation, x: Tensor<2>) -> Tensor<2> {
    match a {
        Activation::Elu => {
            let r = activation::relu(x.clone());
            r.clone() + (x - r).exp().sub_scalar(1.0)
        }
        Activation::Relu => activation::relu(x),
        Activation::Tanh => x.tanh(),
    }
}

/// The forward pass (module docs) on normalised observations `x: [batch, obs_dim]`,
/// returning the head output `[batch, act_dim + 1]` = `[μ | v̂]`, in burn (the
/// reference of [`super::mlp::Net::forward`]).
/// `params` are the tensors of [`param_tensors`] in [`NetShape::param_specs`] order.
pub(crate) fn forward(shape: &NetShape, params: &[Tensor<2>], x: Tensor<2>) -> Tensor<2> {
    let n_hidden = shape.hidden.len();
    let mut z = x.clone();
    for l in 0..n_hidden {
        let (w, b) = (params[2 * l].clone(), params[2 * l + 1].clone());
        let pre = if l > 0 && shape.d2rl {
            // [z, x]·W = z·W[..h] + x·W[h..]: no concatenated copy of the activations.
            let h = shape.hidden[l - 1];
            z.matmul(w.clone().narrow(0, 0, h)) + x.clone().matmul(w.narrow(0, h, shape.obs_dim))
        } else {
            z.matmul(w)
        };
        z = apply_activation(shape.activation, pre + b);
    }
    z.matmul(params[2 * n_hidden].clone()) + params[2 * n_hidden + 1].clone()
}

/// Gaussian log-density of `a` under `N(μ, diag σ²)`:
/// `log π(a) = −½ Σ_i ((a_i − μ_i)/σ_i)² − Σ_i log σ_i − (d/2)·ln 2π`.
pub fn gaussian_log_prob(a: &[f32], mu: &[f32], log_std: &[f32]) -> f32 {
    let mut s = 0.0f32;
    for i in 0..a.len() {
        let z = (a[i] - mu[i]) * (-log_std[i]).exp();
        s += -0.5 * z * z - log_std[i] - HALF_LN_2PI;
    }
    s
}

/// Entropy of `N(μ, diag σ²)`: `H = Σ_i (log σ_i + ½ + ½ ln 2π)`.
pub fn gaussian_entropy(log_std: &[f32]) -> f32 {
    log_std.iter().map(|&l| l + 0.5 + HALF_LN_2PI).sum()
}

/// `KL(N(μ₀, σ₀²) ‖ N(μ₁, σ₁²))` summed over action dimensions:
/// `Σ_i log(σ₁/σ₀) + (σ₀² + (μ₀ − μ₁)²)/(2σ₁²) − ½` (RL-Games `policy_kl` with
/// `p0` = new policy, `p1` = old policy, without its 1e-5 guards).
pub fn gaussian_kl(mu0: &[f32], log_std0: &[f32], mu1: &[f32], log_std1: &[f32]) -> f32 {
    let mut kl = 0.0f32;
    for i in 0..mu0.len() {
        let var0 = (2.0 * log_std0[i]).exp();
        let var1 = (2.0 * log_std1[i]).exp();
        let d = mu0[i] - mu1[i];
        kl += log_std1[i] - log_std0[i] + (var0 + d * d) / (2.0 * var1) - 0.5;
    }
    kl
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn paper_shape() -> NetShape {
        NetShape::from_config(&PpoConfig::default(), 4, 3)
    }

    #[test]
    fn layout_of_the_papers_network() {
        let s = paper_shape();
        assert_eq!(s.linear_dims(), vec![(4, 128), (132, 64), (64, 4)]);
        // 4·128+128 + 132·64+64 + 64·4+4 + 3
        assert_eq!(s.num_params(), 640 + 8512 + 260 + 3);
        let specs = s.param_specs();
        assert_eq!(specs.last().unwrap().name, "log_std");
        assert_eq!(s.log_std_offset(), specs.last().unwrap().offset);
        let no_d2rl = NetShape { d2rl: false, ..s };
        assert_eq!(no_d2rl.linear_dims()[1], (128, 64));
    }

    #[test]
    fn init_is_seeded_and_bounded() {
        let s = paper_shape();
        let a = s.init_params(-0.5, &mut ChaCha8Rng::seed_from_u64(3));
        let b = s.init_params(-0.5, &mut ChaCha8Rng::seed_from_u64(3));
        assert_eq!(a, b);
        let specs = s.param_specs();
        assert!(a[specs[0].range()].iter().all(|w| w.abs() <= 0.5));
        assert!(a[specs[1].range()].iter().all(|&b| b == 0.0));
        assert!(a[specs[2].range()].iter().all(|w| w.abs() <= 1.0 / 132f32.sqrt()));
        assert!(a[s.log_std_offset()..].iter().all(|&l| l == -0.5));
    }

    #[test]
    fn gaussian_log_prob_matches_closed_form() {
        // 1-D: N(0.5, 0.3²) at 1.1: −½(0.6/0.3)² − ln 0.3 − ½ ln 2π.
        let ls = 0.3f32.ln();
        let lp = gaussian_log_prob(&[1.1], &[0.5], &[ls]);
        let expect = -0.5 * 4.0 - 0.3f64.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
        assert!((lp as f64 - expect).abs() < 1e-5, "{lp} vs {expect}");
        // Factorises over dimensions.
        let lp2 = gaussian_log_prob(&[1.1, -0.2], &[0.5, 0.0], &[ls, 0.0]);
        assert!((lp2 - lp - gaussian_log_prob(&[-0.2], &[0.0], &[0.0])).abs() < 1e-6);
        // Entropy of N(·, 1) in 1-D: ½ ln(2πe).
        let h = gaussian_entropy(&[0.0]);
        assert!((h as f64 - 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln()).abs() < 1e-6);
        // KL of identical Gaussians is 0; of N(1,1)‖N(0,1) is ½.
        assert!(gaussian_kl(&[0.2], &[0.1], &[0.2], &[0.1]).abs() < 1e-7);
        assert!((gaussian_kl(&[1.0], &[0.0], &[0.0], &[0.0]) - 0.5).abs() < 1e-7);
    }

    #[test]
    fn burn_forward_matches_a_scalar_reference() {
        let s = NetShape { obs_dim: 2, act_dim: 1, hidden: vec![3, 2], activation: Activation::Elu, d2rl: true };
        let flat = s.init_params(0.0, &mut ChaCha8Rng::seed_from_u64(1));
        let device = Device::flex();
        let params = param_tensors(&s, &flat, &device);
        let x = [0.3f32, -1.2];
        let out = forward(&s, &params, Tensor::<2>::from_data(TensorData::new(x.to_vec(), [1, 2]), &device));
        let out: Vec<f32> = out.into_data().as_slice::<f32>().unwrap().to_vec();

        let elu = |v: f32| if v > 0.0 { v } else { v.exp() - 1.0 };
        let specs = s.param_specs();
        let lin = |inp: &[f32], w: &ParamSpec, b: &ParamSpec| -> Vec<f32> {
            (0..w.shape[1])
                .map(|j| {
                    flat[b.offset + j] + (0..w.shape[0]).map(|i| inp[i] * flat[w.offset + i * w.shape[1] + j]).sum::<f32>()
                })
                .collect()
        };
        let z1: Vec<f32> = lin(&x, &specs[0], &specs[1]).into_iter().map(elu).collect();
        let cat: Vec<f32> = z1.iter().chain(&x).copied().collect();
        let z2: Vec<f32> = lin(&cat, &specs[2], &specs[3]).into_iter().map(elu).collect();
        let y = lin(&z2, &specs[4], &specs[5]);
        for (a, b) in out.iter().zip(&y) {
            assert!((a - b).abs() < 1e-5, "{out:?} vs {y:?}");
        }
    }
}
