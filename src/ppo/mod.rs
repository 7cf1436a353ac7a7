//! PPO: the D2RL actor-critic, GAE, normalisers and the clipped-surrogate update
//! (paper Sec. III-C; RL-Games `a2c_continuous` semantics), deterministic given a seed.
//!
//! Data flow: a [`Policy`] (loaded from [`PolicyWeights`]) acts for a batch of envs
//! → the caller records steps in a [`RolloutBuffer`] `[horizon, n_envs]` →
//! [`PpoLearner::update`] → new [`PolicyWeights`] (version + 1).
//!
//! The network is small and fixed, so its forward and backward passes are written
//! out by hand (`mlp`, `loss`) over one flat parameter vector, on SIMD kernels
//! (`kernels`: AVX-512 / AVX2 + FMA chosen at run time, portable fallback) and
//! summed over the minibatch in a fixed order on rayon's threads (`reduce`); the
//! optimiser ([`Adam`]), normalisers, GAE and diagnostics are plain Rust over flat
//! vectors. The learner state is trivially serialisable ([`crate::checkpoint`]) and
//! bitwise reproducible, on any number of threads. burn's autodiff of the same
//! network (`burn_path`) is the reference the gradient tests compare with, and a
//! learner can run on it instead ([`GradientPath::Burn`], for benchmarks).

#![warn(missing_docs)]

mod adam;
pub mod codec;
mod buffer;
mod burn_path;
mod config;
mod error;
mod gae;
mod kernels;
mod learner;
mod loss;
mod mlp;
mod network;
mod normalizer;
mod policy;
mod reduce;
mod synthetic;
mod warm_start;

#[cfg(test)]
mod reference;
#[cfg(test)]
pub(crate) mod tests;

pub use adam::{ADAM_BETA1, ADAM_BETA2, ADAM_EPS, Adam, clip_grad_norm};
pub use buffer::RolloutBuffer;
pub use burn_path::GradientPath;
pub use config::{Activation, LrSchedule, PpoConfig};
pub use error::PpoError;
pub use gae::compute_gae;
pub use learner::{
    ExtraStats, LearnerState, MAX_LR, MIN_LR, PpoLearner, RngState, SOFT_BOUND, UpdateExtras, UpdateStats, adaptive_lr,
    explained_variance,
};
pub use network::{HALF_LN_2PI, NetShape, ParamSpec, gaussian_entropy, gaussian_kl, gaussian_log_prob};
pub use normalizer::{INITIAL_COUNT, NORM_EPS, RunningMeanStd};
pub use synthetic::synthetic_rollout;
pub use policy::{ActOut, Policy, PolicyWeights, WEIGHTS_FORMAT_VERSION, WEIGHTS_MAGIC};
pub use warm_start::{ShapeMismatch, warm_start};
