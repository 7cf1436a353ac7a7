//! Warm starts: a new run's learner begins from another run's policy
//! (`colonav train CONFIG --init-from CHECKPOINT`), e.g. to fine-tune a C0
//! policy on an imported colon or to continue under a longer schedule.
//!
//! What carries over is what the policy *is*: the network parameters
//! (trunk, heads and the state-independent log-std) and the observation and
//! return normalisers the parameters were trained against. What starts fresh
//! is what belongs to the optimisation: Adam's moments and step, the
//! learning rate (the new config's), the minibatch-shuffle generator (the new
//! seed's) and the update count.

use super::learner::LearnerState;
use super::network::NetShape;

/// The network of the source and of the new run differ; the message names
/// the `[ppo]` fields (or dimensions) that do, in one line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("its network ({}) differs from this config's ({}): {}", describe(.source_shape), describe(.target_shape), .changed)]
pub struct ShapeMismatch {
    /// The source's network.
    pub source_shape: NetShape,
    /// The new run's network.
    pub target_shape: NetShape,
    /// `field (source → new)` of every difference.
    pub changed: String,
}

fn describe(s: &NetShape) -> String {
    format!("ppo.hidden = {:?}, ppo.activation = {}, ppo.d2rl = {}", s.hidden, s.activation.as_str(), s.d2rl)
}

/// The learner state of a new run: `fresh` (the new config's initial state)
/// with `source`'s parameters and normalisers.
///
/// # Parameters
/// - `fresh`: `PpoLearner::new(..)`'s state for the new config and seed;
/// - `source`: the learner state of the checkpoint to start from.
///
/// Fails when the two networks differ in shape (hidden widths, activation,
/// D2RL, observation or action dimension): their flat parameter vectors would
/// not mean the same weights.
pub fn warm_start(fresh: LearnerState, source: &LearnerState) -> Result<LearnerState, ShapeMismatch> {
    let (a, b) = (&source.shape, &fresh.shape);
    let mut changed = Vec::new();
    if a.hidden != b.hidden {
        changed.push(format!("ppo.hidden ({:?} → {:?})", a.hidden, b.hidden));
    }
    if a.activation != b.activation {
        changed.push(format!("ppo.activation ({} → {})", a.activation.as_str(), b.activation.as_str()));
    }
    if a.d2rl != b.d2rl {
        changed.push(format!("ppo.d2rl ({} → {})", a.d2rl, b.d2rl));
    }
    if a.obs_dim != b.obs_dim {
        changed.push(format!("observation dimension ({} → {})", a.obs_dim, b.obs_dim));
    }
    if a.act_dim != b.act_dim {
        changed.push(format!("action dimension ({} → {})", a.act_dim, b.act_dim));
    }
    if source.params.len() != fresh.params.len() && changed.is_empty() {
        changed.push(format!("parameter count ({} → {})", source.params.len(), fresh.params.len()));
    }
    if !changed.is_empty() {
        return Err(ShapeMismatch { source_shape: a.clone(), target_shape: b.clone(), changed: changed.join(", ") });
    }
    Ok(LearnerState { params: source.params.clone(), obs_rms: source.obs_rms.clone(), value_rms: source.value_rms.clone(), ..fresh })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ppo::{Activation, PpoConfig, PpoLearner};

    fn learner(cfg: &PpoConfig, seed: u64) -> PpoLearner {
        PpoLearner::new(cfg, 4, 3, 16, seed).unwrap()
    }

    #[test]
    fn weights_and_normalisers_carry_over_the_optimiser_starts_fresh() {
        let cfg = PpoConfig::default();
        let mut source = learner(&cfg, 1).state();
        // A trained-looking source: moved weights, moments, statistics, counters.
        source.params.iter_mut().for_each(|p| *p += 0.5);
        source.adam.m.iter_mut().for_each(|m| *m = 1.0);
        source.obs_rms.update(&[1.0, 2.0, 3.0, 4.0, 2.0, 3.0, 4.0, 5.0]);
        source.value_rms.update(&[7.0, 9.0]);
        source.updates = 40;
        source.lr = 1e-5;
        let new_cfg = PpoConfig { learning_rate: 1e-4, ..cfg };
        let fresh = learner(&new_cfg, 2).state();
        let w = warm_start(fresh.clone(), &source).unwrap();
        assert_eq!((&w.params, &w.obs_rms, &w.value_rms), (&source.params, &source.obs_rms, &source.value_rms));
        assert_eq!((&w.adam, w.lr, w.updates, &w.rng), (&fresh.adam, 1e-4, 0, &fresh.rng));
        assert!(w.adam.m.iter().all(|&m| m == 0.0));
        // And it is a valid learner of the new config.
        PpoLearner::from_state(&new_cfg, 16, w).unwrap();
    }

    #[test]
    fn another_network_is_one_line_naming_the_fields() {
        let source = learner(&PpoConfig::default(), 1).state();
        let other = PpoConfig { hidden: vec![64, 64], activation: Activation::Tanh, ..PpoConfig::default() };
        let e = warm_start(learner(&other, 1).state(), &source).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("ppo.hidden ([128, 64] → [64, 64])") && msg.contains("ppo.activation (elu → tanh)"), "{msg}");
        assert!(!msg.contains('\n') && !msg.contains("ppo.d2rl (") , "{msg}");
    }
}
