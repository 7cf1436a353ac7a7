//! C-PPO's constraint (PPO-Lagrangian, Ray et al. 2019; as in OmniSafe's `PPOLag`):
//! a per-step wall cost, the multiplier's gradient ascent and the penalised advantage.

use serde::{Deserialize, Serialize};

use crate::baselines::config::ConstraintConfig;

/// Per-step wall cost `c_t = w_c·[contact] + w_p·max(0, (δ/r − f₀)/(1 − f₀))`:
/// `contact` any tip or body wall contact of the step, `δ` the tip's distance
/// from the centerline and `r` the local radius (mm), `f₀ = proximity_frac`.
pub fn step_cost(cfg: &ConstraintConfig, contact: bool, distance_mm: f32, radius_mm: f32) -> f32 {
    let rel = if radius_mm > 0.0 { distance_mm / radius_mm } else { 0.0 };
    let prox = ((rel - cfg.proximity_frac) / (1.0 - cfg.proximity_frac)).max(0.0);
    cfg.contact_cost * contact as u8 as f32 + cfg.proximity_cost * prox
}

/// The Lagrange multiplier λ ≥ 0 of `max_π J_r(π) s.t. J_c(π) ≤ d`; saved in checkpoints.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Lagrangian {
    /// Current λ.
    pub lambda: f32,
}

impl Lagrangian {
    /// `λ = lambda_init`.
    pub fn new(cfg: &ConstraintConfig) -> Self {
        Self { lambda: cfg.lambda_init }
    }

    /// Gradient ascent of the Lagrangian in λ: `λ ← clip(λ + η·(J_c − d), 0, λ_max)`,
    /// `J_c` the mean undiscounted episode cost, `d = cost_limit`.
    pub fn update(&mut self, cfg: &ConstraintConfig, mean_episode_cost: f64) {
        let l = self.lambda as f64 + cfg.lambda_lr as f64 * (mean_episode_cost - cfg.cost_limit as f64);
        self.lambda = l.clamp(0.0, cfg.lambda_max as f64) as f32;
    }
}

/// The penalised advantage `Â = (A − λ·A_c)/(1 + λ)`, in place on `adv`.
pub fn penalised_advantage(adv: &mut [f32], cost_adv: &[f32], lambda: f32) {
    for (a, &c) in adv.iter_mut().zip(cost_adv) {
        *a = (*a - lambda * c) / (1.0 + lambda);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cost_counts_contacts_and_proximity_beyond_the_threshold() {
        let c = ConstraintConfig { contact_cost: 1.0, proximity_cost: 2.0, proximity_frac: 0.5, ..ConstraintConfig::default() };
        assert_eq!(step_cost(&c, false, 2.0, 10.0), 0.0);
        assert_eq!(step_cost(&c, true, 2.0, 10.0), 1.0);
        assert!((step_cost(&c, false, 7.5, 10.0) - 1.0).abs() < 1e-6); // (0.75 − 0.5)/0.5 · 2
        assert!((step_cost(&c, true, 10.0, 10.0) - 3.0).abs() < 1e-6);
    }

    #[test]
    fn multiplier_rises_above_the_limit_falls_below_and_stays_in_bounds() {
        let c = ConstraintConfig { cost_limit: 5.0, lambda_lr: 0.1, lambda_max: 1.0, ..ConstraintConfig::default() };
        let mut l = Lagrangian::new(&c);
        l.update(&c, 8.0);
        assert!((l.lambda - 0.3).abs() < 1e-6);
        l.update(&c, 4.0);
        assert!((l.lambda - 0.2).abs() < 1e-6);
        l.update(&c, 0.0);
        assert_eq!(l.lambda, 0.0);
        l.update(&c, 1000.0);
        assert_eq!(l.lambda, 1.0);
    }

    #[test]
    fn penalised_advantage_is_identity_at_zero_and_mixes_at_one() {
        let mut a = vec![1.0, -2.0];
        penalised_advantage(&mut a, &[3.0, 1.0], 0.0);
        assert_eq!(a, vec![1.0, -2.0]);
        penalised_advantage(&mut a, &[3.0, 1.0], 1.0);
        assert_eq!(a, vec![-1.0, -1.5]);
    }
}
