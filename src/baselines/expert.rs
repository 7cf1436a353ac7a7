//! The scripted expert: a human-like operator who steers toward the true
//! centerline (the paper's human-expert comparison). It reads the simulator's
//! ground truth — the tip pose and the centerline — not the camera.
//!
//! At step `t` the aim point is `q = C(s_t + L)` (the centerline point
//! `lookahead_mm` ahead of the tip's station `s_t`); in the tip frame
//! `d = R_tipᵀ(q − p_tip)`, the yaw and pitch angles to it are
//! `α = atan2(d_x, d_z)`, `β = atan2(d_y, d_z)`, and the command is
//! `u_t = clip(g·(β/(ω_p·Δt), α/(ω_y·Δt)), −1, 1)` — `g` times the rate that
//! turns the view onto `q` in one step. A human reacts late and imprecisely:
//! the action applied at `t` is `a_t = clip(u_{t−k} + n_t, −1, 1)` with the
//! reaction delay `k = delay_steps` (zero commands before the first `k`) and
//! `n_t ~ N(0, σ²)` on pitch and yaw from a ChaCha8 generator seeded per episode.

use std::collections::VecDeque;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::baselines::Controller;
use crate::baselines::config::ExpertConfig;
use crate::config::RobotConfig;
use crate::task::NavTask;

/// The scripted expert. See the module docs.
#[derive(Debug, Clone)]
pub struct Expert {
    cfg: ExpertConfig,
    /// `ω_p·Δt`, `ω_y·Δt` in radians: the turn of a full command in one step.
    step_rad: [f32; 2],
    pending: VecDeque<[f32; 3]>,
    rng: ChaCha8Rng,
}

impl Expert {
    /// An expert for a robot with `robot`'s rate limits; noise from `seed` until the next [`Controller::reset`].
    pub fn new(cfg: &ExpertConfig, robot: &RobotConfig, seed: u64) -> Self {
        let dt = robot.dt_s;
        Self {
            cfg: cfg.clone(),
            step_rad: [robot.max_pitch_rate_deg_s.to_radians() * dt, robot.max_yaw_rate_deg_s.to_radians() * dt],
            pending: VecDeque::with_capacity(cfg.delay_steps + 1),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The undelayed, noise-free command `u_t` for the task's current state.
    pub fn command(&self, task: &NavTask) -> [f32; 3] {
        let env = task.env();
        let model = env.model();
        let s = (env.tip().s + self.cfg.lookahead_mm).min(model.length());
        let aim = model.frame_at(s).pos;
        let robot = env.robot();
        let d = robot.tip_rotation().inverse() * (aim - robot.tip_position());
        let yaw = d.x.atan2(d.z);
        let pitch = d.y.atan2(d.z);
        let g = self.cfg.gain;
        [
            (g * pitch / self.step_rad[0]).clamp(-1.0, 1.0),
            (g * yaw / self.step_rad[1]).clamp(-1.0, 1.0),
            self.cfg.axial,
        ]
    }
}

impl Controller for Expert {
    fn reset(&mut self, seed: u64) {
        self.pending.clear();
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    fn act(&mut self, task: &NavTask) -> [f32; 3] {
        self.pending.push_back(self.command(task));
        let u = if self.pending.len() > self.cfg.delay_steps {
            self.pending.pop_front().expect("non-empty")
        } else {
            [0.0, 0.0, self.cfg.axial]
        };
        let noise = Normal::new(0.0f32, self.cfg.noise_std.max(0.0)).expect("finite std");
        let mut a = u;
        if self.cfg.noise_std > 0.0 {
            a[0] += noise.sample(&mut self.rng);
            a[1] += noise.sample(&mut self.rng);
        }
        a.map(|x| x.clamp(-1.0, 1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ColonModelName, ExperimentConfig};
    use crate::train::evaluate_controller;

    fn cfg(model: ColonModelName) -> ExperimentConfig {
        let mut cfg = ExperimentConfig::default();
        cfg.colon.set_builtin(model);
        cfg.camera.width = 32;
        cfg.camera.height = 32;
        cfg.reward.horizon_steps = 400;
        cfg
    }

    #[test]
    fn expert_steers_toward_an_aim_point_off_axis() {
        let c = cfg(ColonModelName::C1);
        let model = std::sync::Arc::new(crate::sim::colon::ColonModel::builtin(ColonModelName::C1));
        let wall = crate::sim::world::wall_shape(&model).unwrap();
        let task = NavTask::new(&c, model, wall, 3, false).unwrap();
        let e = Expert::new(&c.baseline.expert, &c.robot, 0);
        let u = e.command(&task);
        // Recompute the sign by hand: the command turns the heading toward the aim point.
        let env = task.env();
        let aim = env.model().frame_at(env.tip().s + c.baseline.expert.lookahead_mm).pos;
        let d = env.robot().tip_rotation().inverse() * (aim - env.robot().tip_position());
        assert!(d.z > 0.0, "the aim point is ahead");
        assert_eq!(u[1].signum(), d.x.signum());
        assert_eq!(u[0].signum(), d.y.signum());
    }

    #[test]
    fn delay_holds_back_commands_and_noise_is_seeded() {
        let c = cfg(ColonModelName::C0);
        let model = std::sync::Arc::new(crate::sim::colon::ColonModel::builtin(ColonModelName::C0));
        let wall = crate::sim::world::wall_shape(&model).unwrap();
        let task = NavTask::new(&c, model, wall, 4, false).unwrap();
        let ec = ExpertConfig { delay_steps: 2, noise_std: 0.0, ..ExpertConfig::default() };
        let mut e = Expert::new(&ec, &c.robot, 0);
        let u = e.command(&task);
        assert_eq!(e.act(&task), [0.0, 0.0, 0.0]);
        assert_eq!(e.act(&task), [0.0, 0.0, 0.0]);
        assert_eq!(e.act(&task), u);
        let noisy = ExpertConfig { delay_steps: 0, noise_std: 0.3, ..ExpertConfig::default() };
        let (mut a, mut b) = (Expert::new(&noisy, &c.robot, 7), Expert::new(&noisy, &c.robot, 7));
        let (xa, xb) = (a.act(&task), b.act(&task));
        assert_eq!(xa, xb);
        assert_ne!(xa, u, "noise is applied");
        b.reset(8);
        assert_ne!(a.act(&task), b.act(&task));
    }

    #[test]
    fn expert_traverses_c0_and_a_blind_controller_does_not() {
        let c = cfg(ColonModelName::C0);
        let mut e = Expert::new(&c.baseline.expert, &c.robot, 0);
        let run = evaluate_controller(&c, &mut e, 2, 11, 0).unwrap();
        assert!(run.summary.progress.mean > 0.5, "expert progress {}", run.summary.progress.mean);
        struct Blind;
        impl Controller for Blind {
            fn reset(&mut self, _: u64) {}
            fn act(&mut self, _: &NavTask) -> [f32; 3] {
                [1.0, 0.0, 0.0]
            }
        }
        let blind = evaluate_controller(&c, &mut Blind, 2, 11, 0).unwrap();
        assert!(blind.summary.progress.mean < run.summary.progress.mean, "{} vs {}", blind.summary.progress.mean, run.summary.progress.mean);
    }
}
