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
    fn the_command_turns_toward_the_target_and_saturates() {
        let f = TargetFollower { gain: 2.0, axial: 0.25 };
        // Target right of and below the centre: positive yaw and pitch.
        assert_eq!(f.command(0.25, 0.1), [0.2, 0.5, 0.25]);
        assert_eq!(f.command(-0.9, 0.8), [1.0, -1.0, 0.25]);
    }

    /// Issue 14: no method may be held back by the simulator. A scripted
    /// follower of the dark-lumen target (the L-PPO / C-PPO / HI-PPO target)
    /// and of the depth-quantile target (ours) reaches the end of C0, C1 and
    /// C2 without running into the collision limit, in the baselines' camera
    /// and episode setting. Before the end cap was drawn as an opening, the
    /// dark-lumen follower stalled at ~0.93 of `L_c` on C0 and C2 (the lit cap
    /// pushed the darkest region to the walls and closed the gate).
    #[test]
    fn a_scripted_target_follower_reaches_the_end_of_c0_c1_and_c2() {
        for target in [TargetMethod::DarkLumen, TargetMethod::DepthQuantile] {
            for m in [ColonModelName::C0, ColonModelName::C1, ColonModelName::C2] {
                let mut cfg = ExperimentConfig::default();
                cfg.colon.set_builtin(m);
                (cfg.camera.width, cfg.camera.height, cfg.camera.fov_deg) = (64, 64, 100.0);
                cfg.nav.target = target;
                (cfg.reward.horizon_steps, cfg.reward.max_collisions) = (1500, 50);
                let mut f = TargetFollower { gain: 1.0, axial: 0.0 };
                let run = evaluate_controller(&cfg, &mut f, 1, 1000, 1).unwrap();
                let (rec, s) = (&run.records[0], &run.summary);
                assert!(
                    rec.success,
                    "{target:?} on {m:?}: {:?} after {} steps at progress {:.3}, {} collision steps",
                    rec.termination,
                    rec.steps.len(),
                    s.progress.mean,
                    s.collision_steps.mean
                );
            }
        }
    }
}

