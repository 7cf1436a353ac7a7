//! A scripted target follower: steers toward the navigation target the task
//! perceives (dark lumen or depth quantile), with no learning and no ground
//! truth. It answers "can a method that follows this target reach the end of
//! the colon at all?" — a check on the simulator, the target and the gate,
//! not a baseline of the comparison.
//!
//! With the target at `(t_x, t_y)` in a `W × H` image, `u = (t_x − W/2)/(W/2)`,
//! `v = (t_y − H/2)/(H/2)` (the reward's offsets), the command is
//! `a = (clip(g·v), clip(g·u), a_z)`: a positive pitch turns the view toward
//! image +y and a positive yaw toward +x (README, "Conventions"), so the
//! target moves toward the centre; insertion comes from the gate's forward
//! speed plus the constant axial command `a_z`.

use crate::baselines::Controller;
use crate::task::NavTask;

/// The scripted follower of the perceived target. See the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetFollower {
    /// Proportional gain `g` from the normalised offset to the steering command.
    pub gain: f32,
    /// Constant axial command `a_z` in [−1, 1].
    pub axial: f32,
}

impl TargetFollower {
    /// The command for a target at normalised offsets `(u, v)`.
    pub fn command(&self, u: f32, v: f32) -> [f32; 3] {
        [(self.gain * v).clamp(-1.0, 1.0), (self.gain * u).clamp(-1.0, 1.0), self.axial.clamp(-1.0, 1.0)]
    }
}

impl Controller for TargetFollower {
    fn reset(&mut self, _seed: u64) {}

    fn act(&mut self, task: &NavTask) -> [f32; 3] {
        let t = task.target();
        let (hw, hh) = (0.5 * t.width as f32, 0.5 * t.height as f32);
        self.command((t.x - hw) / hw, (t.y - hh) / hh)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ColonModelName, ExperimentConfig};
    use crate::nav::TargetMethod;
    use crate::train::evaluate_controller;

    #[test]
    fn diag_dark_lumen_follower() {
        for m in [ColonModelName::C0, ColonModelName::C1, ColonModelName::C2] {
            for target in [TargetMethod::DarkLumen, TargetMethod::DepthQuantile] {
                let mut cfg = ExperimentConfig::default();
                cfg.colon.set_builtin(m);
                cfg.camera.width = 64;
                cfg.camera.height = 64;
                cfg.camera.fov_deg = 100.0;
                cfg.nav.target = target;
                cfg.reward.horizon_steps = 1500;
                cfg.reward.max_collisions = 50;
                let mut f = TargetFollower { gain: 0.5, axial: 0.0 };
                let run = evaluate_controller(&cfg, &mut f, 2, 1000, 2).unwrap();
                let rec = &run.records[0];
                let last = rec.steps.last().unwrap();
                eprintln!("{m:?} {target:?}: success {:.2} progress {:.4} coll {:.1} steps {} L {} last s {} term {:?}",
                    run.summary.success_rate.mean, run.summary.progress.mean, run.summary.collision_steps.mean, rec.steps.len(), rec.colon_length_mm, last.s_mm, rec.termination);
                // where does it stall: print every 50th step of the last 300
                let n = rec.steps.len();
                for (i, s) in rec.steps.iter().enumerate().skip(n.saturating_sub(300)).step_by(25) {
                    eprintln!("   {i}: s {:.1} target ({:.1},{:.1}) d {:.2} true_d {:.2} r {:.1} contacts {}/{}", s.s_mm, s.target_px[0], s.target_px[1], s.d_px / s.d_max_px, s.true_d_px / s.d_max_px, s.radius_mm, s.tip_contacts, s.body_contacts);
                }
            }
        }
    }
}
