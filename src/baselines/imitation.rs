//! HI-PPO's additions to PPO: expert demonstrations for behaviour cloning,
//! the decayed BC coefficient, a count-based exploration bonus and a
//! collision penalty.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::baselines::Controller;
use crate::baselines::config::ImitationConfig;
use crate::baselines::expert::Expert;
use crate::config::ExperimentConfig;
use crate::nav::OBS_DIM;
use crate::sim::colon::ColonModel;
use crate::sim::world::wall_shape;
use crate::task::NavTask;
use crate::train::{ACT_DIM, TrainError, derive_seed};

/// Expert demonstrations: observation `o_t` and the expert's action `a*_t`, row-major.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Demonstrations {
    /// Observations `[n, OBS_DIM]`.
    pub obs: Vec<f32>,
    /// Expert actions `[n, ACT_DIM]` (clipped to `[-1, 1]`).
    pub actions: Vec<f32>,
}

impl Demonstrations {
    /// Number of transitions.
    pub fn len(&self) -> usize {
        self.obs.len() / OBS_DIM
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.obs.is_empty()
    }
}

/// Collects `cfg.baseline.imitation.demo_steps` transitions of the scripted
/// expert on the training colon, `demo_envs` tasks in lock-step, every stream
/// derived from `cfg.seed` (tag `demo`) — the same demonstrations for the same config.
pub fn collect_demonstrations(cfg: &ExperimentConfig) -> Result<Demonstrations, TrainError> {
    let im = &cfg.baseline.imitation;
    let model = Arc::new(ColonModel::from_config(&cfg.colon, Path::new(""))?);
    let wall = wall_shape(&model)?;
    let n = im.demo_envs;
    let mut tasks = Vec::with_capacity(n);
    let mut experts = Vec::with_capacity(n);
    for i in 0..n {
        tasks.push(NavTask::new(cfg, Arc::clone(&model), wall.clone(), derive_seed(cfg.seed, "demo-env", i as u64), false)?);
        experts.push(Expert::new(&cfg.baseline.expert, &cfg.robot, derive_seed(cfg.seed, "demo-expert", i as u64)));
    }
    let mut episodes = vec![0u64; n];
    let mut demos = Demonstrations { obs: Vec::with_capacity(im.demo_steps * OBS_DIM), actions: Vec::with_capacity(im.demo_steps * ACT_DIM) };
    while demos.len() < im.demo_steps {
        for (i, (task, expert)) in tasks.iter_mut().zip(&mut experts).enumerate() {
            if demos.len() >= im.demo_steps {
                break;
            }
            let a = expert.act(task);
            demos.obs.extend_from_slice(&task.observation());
            demos.actions.extend_from_slice(&a);
            if task.step(a)?.episode.is_some() {
                episodes[i] += 1;
                expert.reset(derive_seed(cfg.seed, "demo-expert", (i as u64) | (episodes[i] << 32)));
            }
        }
    }
    Ok(demos)
}

/// The BC coefficient of update `k`: `β_k = β₀·decay^k`.
pub fn bc_coefficient(cfg: &ImitationConfig, update: u64) -> f32 {
    (cfg.bc_coef as f64 * (cfg.bc_decay as f64).powf(update as f64)) as f32
}

/// Training-wide visit counts `N(b)` of centerline station bins `b = ⌊s/w⌋`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct VisitCounts {
    /// `bin → N`.
    pub counts: BTreeMap<i64, u64>,
}

impl VisitCounts {
    /// Counts a visit of station `s_mm` and returns the exploration bonus
    /// `r⁺ = b/√N(bin)` with `N` including this visit.
    pub fn visit(&mut self, cfg: &ImitationConfig, s_mm: f32) -> f32 {
        let bin = (s_mm / cfg.explore_bin_mm).floor() as i64;
        let n = self.counts.entry(bin).or_insert(0);
        *n += 1;
        cfg.explore_bonus / (*n as f32).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bonus_decays_with_visits_per_bin() {
        let c = ImitationConfig { explore_bonus: 1.0, explore_bin_mm: 10.0, ..ImitationConfig::default() };
        let mut v = VisitCounts::default();
        assert_eq!(v.visit(&c, 3.0), 1.0);
        assert_eq!(v.visit(&c, 7.0), 1.0 / 2f32.sqrt());
        assert_eq!(v.visit(&c, 12.0), 1.0, "a new bin");
        assert_eq!(v.counts.len(), 2);
    }

    #[test]
    fn bc_coefficient_decays_geometrically() {
        let c = ImitationConfig { bc_coef: 2.0, bc_decay: 0.5, ..ImitationConfig::default() };
        assert_eq!(bc_coefficient(&c, 0), 2.0);
        assert_eq!(bc_coefficient(&c, 2), 0.5);
    }

    #[test]
    fn demonstrations_are_deterministic_and_sized() {
        let mut cfg = ExperimentConfig::default();
        cfg.camera.width = 16;
        cfg.camera.height = 16;
        cfg.baseline.imitation.demo_steps = 30;
        cfg.baseline.imitation.demo_envs = 2;
        let a = collect_demonstrations(&cfg).unwrap();
        let b = collect_demonstrations(&cfg).unwrap();
        assert_eq!(a.len(), 30);
        assert_eq!(a, b);
        assert!(a.actions.iter().all(|x| (-1.0..=1.0).contains(x)));
    }
}
