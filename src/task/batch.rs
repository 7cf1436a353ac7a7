//! Stepping many tasks at once with one [`Perception`]: the batched form of
//! [`NavTask::step`], so a depth network sees all envs' frames in one forward
//! pass (the synchronous trainer and the evaluation use it; the actor runtime
//! does the same across processes).
//!
//! One batched step, for tasks `i = 1..n` with actions `a_i`:
//! 1. [`NavTask::advance`] every task with its action (gated by its current target);
//! 2. render every task's frame of the state reached; one perception call
//!    gives all targets `c_{t+1}`;
//! 3. continue each episode with its target, or end it (the env resets);
//! 4. render the reset frames; one more perception call gives their targets.
//!
//! Per task this is exactly the sequence of [`NavTask::step`], so with
//! ground-truth depth a batched step equals `n` single steps (tested).

use crate::nav::{NavScratch, observation};
use crate::perception::{Perceived, Perception};

use super::{NavTask, Reached, TaskError, TaskStep};

/// Steps a set of tasks with targets from one perception. See the module docs.
pub struct BatchStepper {
    perception: Perception,
    scratch: NavScratch,
}

impl BatchStepper {
    /// A stepper whose targets come from `perception`.
    pub fn new(perception: Perception) -> Self {
        Self { perception, scratch: NavScratch::new() }
    }

    /// The perception in use.
    pub fn perception(&self) -> &Perception {
        &self.perception
    }

    /// Gives every task the target of its current frame by this perception
    /// (after [`NavTask::new`] or [`NavTask::restore`], which use ground
    /// truth). A no-op for ground truth.
    pub fn perceive(&mut self, tasks: &mut [NavTask]) -> Result<(), TaskError> {
        if self.perception.is_ground_truth() {
            return Ok(());
        }
        let all: Vec<usize> = (0..tasks.len()).collect();
        let seen = self.perceive_frames(tasks, &all)?;
        for (task, p) in tasks.iter_mut().zip(seen) {
            task.set_perceived(p);
        }
        Ok(())
    }

    /// One step of every task, `actions[i]` for `tasks[i]`; the results in task order.
    ///
    /// # Panics
    /// If `actions.len() != tasks.len()`.
    pub fn step(&mut self, tasks: &mut [NavTask], actions: &[[f32; 3]]) -> Result<Vec<TaskStep>, TaskError> {
        self.step_observed(tasks, actions, &mut |_, _| {})
    }

    /// [`BatchStepper::step`] that also shows `reached(i, frame)` the frame
    /// of the state task `i` reached, before any episode reset replaces it
    /// (as [`NavTask::step_observed`]).
    ///
    /// # Panics
    /// If `actions.len() != tasks.len()`.
    pub fn step_observed(
        &mut self,
        tasks: &mut [NavTask],
        actions: &[[f32; 3]],
        reached: &mut dyn FnMut(usize, Reached<'_>),
    ) -> Result<Vec<TaskStep>, TaskError> {
        assert_eq!(actions.len(), tasks.len(), "one action per task");
        if self.perception.is_ground_truth() {
            return tasks.iter_mut().zip(actions).enumerate().map(|(i, (t, a))| t.step_observed(*a, |f| reached(i, f))).collect();
        }
        self.step_batched(tasks, actions, reached)
    }

    /// The batched path of [`BatchStepper::step`] (any perception).
    fn step_batched(
        &mut self,
        tasks: &mut [NavTask],
        actions: &[[f32; 3]],
        reached: &mut dyn FnMut(usize, Reached<'_>),
    ) -> Result<Vec<TaskStep>, TaskError> {
        let advanced: Vec<_> = tasks.iter_mut().zip(actions).map(|(t, a)| t.advance(*a)).collect();
        let all: Vec<usize> = (0..tasks.len()).collect();
        for task in tasks.iter_mut() {
            task.render()?;
        }
        let seen = self.perceive_frames(tasks, &all)?;
        let mut out = Vec::with_capacity(tasks.len());
        let mut endings = Vec::new();
        for (i, (task, (adv, p))) in tasks.iter_mut().zip(advanced.into_iter().zip(&seen)).enumerate() {
            let (rgb, depth) = task.frame();
            reached(i, Reached { rgb, depth, seen: *p });
            let final_obs = observation(&p.target, task.nav().literal_paper_delta);
            out.push(TaskStep { reward: adv.reward, termination: adv.termination, final_obs, episode: None });
            match task.end_episode(adv) {
                Ok(ending) => {
                    task.render()?;
                    endings.push((i, ending));
                }
                Err(adv) => task.continue_episode(adv, *p),
            }
        }
        if !endings.is_empty() {
            let reset: Vec<usize> = endings.iter().map(|(i, _)| *i).collect();
            let fresh = self.perceive_frames(tasks, &reset)?;
            for ((i, ending), p) in endings.into_iter().zip(fresh) {
                out[i].episode = Some(ending.finish(seen[i]));
                tasks[i].set_perceived(p);
            }
        }
        Ok(out)
    }

    /// The current frames (as last rendered) of `tasks[which[..]]`, perceived.
    fn perceive_frames(&mut self, tasks: &[NavTask], which: &[usize]) -> Result<Vec<Perceived>, TaskError> {
        let Some(first) = which.first() else { return Ok(Vec::new()) };
        let cam = tasks[*first].env().camera();
        let (w, h) = (cam.width as usize, cam.height as usize);
        let rgb: Vec<&[u8]> = which.iter().map(|&i| tasks[i].frame().0).collect();
        let depth: Vec<&[f32]> = which.iter().map(|&i| tasks[i].frame().1).collect();
        Ok(self.perception.perceive(tasks[*first].nav(), w, h, &rgb, &depth, &mut self.scratch)?)
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::config::ExperimentConfig;
    use crate::sim::colon::ColonModel;
    use crate::sim::world::wall_shape;

    fn tasks(cfg: &ExperimentConfig, n: usize) -> Vec<NavTask> {
        let model = Arc::new(ColonModel::from_config(&cfg.colon, std::path::Path::new("")).unwrap());
        let wall = wall_shape(&model).unwrap();
        (0..n).map(|i| NavTask::new(cfg, Arc::clone(&model), wall.clone(), 100 + i as u64, true).unwrap()).collect()
    }

    /// With ground truth, the batched path (render all, one perception call,
    /// then continue or end each episode, render the resets) is the same MDP
    /// step as `NavTask::step` per task, episode ends and resets included.
    #[test]
    fn batched_path_equals_single_steps_across_episode_ends() {
        let mut cfg = ExperimentConfig::default();
        cfg.camera.width = 24;
        cfg.camera.height = 24;
        cfg.reward.horizon_steps = 23; // truncations
        cfg.reward.max_collisions = 4; // and terminations
        let mut single = tasks(&cfg, 3);
        let mut batched = tasks(&cfg, 3);
        let mut stepper = BatchStepper::new(Perception::GroundTruth);
        let mut ends = 0;
        for t in 0..120usize {
            let actions: Vec<[f32; 3]> = (0..3)
                .map(|i| [((t * 7 + i) % 11) as f32 / 5.5 - 1.0, ((t * 3 + 2 * i) % 7) as f32 / 3.5 - 1.0, 0.7])
                .collect();
            let mut want_frames = vec![Vec::new(); 3];
            let want: Vec<TaskStep> = single
                .iter_mut()
                .zip(&actions)
                .zip(&mut want_frames)
                .map(|((k, a), f)| k.step_observed(*a, |r| *f = r.rgb.to_vec()).unwrap())
                .collect();
            let mut got_frames = vec![Vec::new(); 3];
            let got = stepper.step_batched(&mut batched, &actions, &mut |i, r| got_frames[i] = r.rgb.to_vec()).unwrap();
            assert_eq!(got_frames, want_frames, "step {t}: the frames of the states reached");
            ends += want.iter().filter(|s| s.episode.is_some()).count();
            assert_eq!(got, want, "step {t}");
            for (a, b) in single.iter().zip(&batched) {
                assert_eq!(a.state(), b.state(), "step {t}");
                assert_eq!(a.observation(), b.observation(), "step {t}");
            }
        }
        assert!(ends >= 6, "the test must cross episode ends ({ends})");
    }

    #[test]
    fn ground_truth_perceive_keeps_the_targets() {
        let cfg = ExperimentConfig { camera: crate::config::CameraConfig { width: 24, height: 24, ..Default::default() }, ..Default::default() };
        let mut ts = tasks(&cfg, 2);
        let before: Vec<crate::nav::NavTarget> = ts.iter().map(|t| *t.target()).collect();
        BatchStepper::new(Perception::GroundTruth).perceive(&mut ts).unwrap();
        assert_eq!(ts.iter().map(|t| *t.target()).collect::<Vec<_>>(), before);
    }
}
