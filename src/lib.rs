//! colonav — the domain library: a colon simulator with a follow-the-leader
//! endoscope robot and tip camera, the navigation target, the paper's reward
//! terms, PPO and the paper's metrics.
//!
//! Everything here is pure and deterministic given a seed: no threads, no
//! shared memory. The runtime (`colonav-actors`) wires it into actors.

pub mod config;
pub mod datagen;
pub mod sim;
pub mod ppo;
pub mod checkpoint;
pub mod depth;
pub mod nav;
pub mod perception;
pub mod reward;
pub mod eval;
pub mod task;
pub mod train;
pub mod baselines;
#[cfg(test)]
mod test_rng;
