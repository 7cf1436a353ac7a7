//! PPO: the D2RL actor-critic, GAE, normalisers and the clipped-surrogate update
//! (paper Sec. III-C; RL-Games `a2c_continuous` semantics), deterministic given a seed.
//!
//! Data flow: a [`Policy`] (loaded from [`PolicyWeights`]) acts for a batch of envs
//! → the caller records steps in a [`RolloutBuffer`] `[horizon, n_envs]` →
//! [`PpoLearner::update`] → new [`PolicyWeights`] (version + 1).
//!
//! Burn (`flex` CPU backend + autodiff) computes the forward pass and the
//! gradients; the optimiser ([`Adam`]), normalisers, GAE and all diagnostics are
//! plain Rust over flat vectors, which keeps the learner state trivially
//! serialisable ([`crate::checkpoint`]) and bitwise reproducible.

#![warn(missing_docs)]

mod adam;
pub mod codec;
mod buffer;
mod config;
mod error;
mod gae;
mod learner;
mod network;
mod normalizer;
mod policy;
mod warm_start;

#[cfg(test)]
pub(crate) mod tests;

pub use adam::{ADAM_BETA1, ADAM_BETA2, ADAM_EPS, Adam, clip_grad_norm};
pub use buffer::RolloutBuffer;
pub use config::{Activation, LrSchedule, PpoConfig};
pub use error::PpoError;
pub use gae::compute_gae;
pub use learner::{
    ExtraStats, GRAD_CHUNK, LearnerState, MAX_LR, MIN_LR, PpoLearner, RngState, SOFT_BOUND, UpdateExtras, UpdateStats, adaptive_lr,
    explained_variance,
};
pub use network::{HALF_LN_2PI, NetShape, ParamSpec, gaussian_entropy, gaussian_kl, gaussian_log_prob};
pub use normalizer::{INITIAL_COUNT, NORM_EPS, RunningMeanStd};
pub use policy::{ActOut, Policy, PolicyWeights, WEIGHTS_FORMAT_VERSION, WEIGHTS_MAGIC};
pub use warm_start::{ShapeMismatch, warm_start};
