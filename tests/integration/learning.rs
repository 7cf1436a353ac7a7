//! PPO really learns the navigation task: with ground-truth depth on C0 the
//! policy learns to follow the lumen, and the same run with the advantage sign
//! flipped does not. The full learning curve is in `experiments/quickstart/`.

use colonav::config::ExperimentConfig;
use colonav::train::SyncTrainer;

fn small_run(flip: bool) -> (f64, f64) {
    let mut cfg = ExperimentConfig::default();
    cfg.name = "learning-test".into();
    cfg.seed = 1;
    cfg.camera.width = 32;
    cfg.camera.height = 32;
    cfg.train.envs = 16;
    cfg.ppo.horizon = 32;
    cfg.ppo.minibatch_size = 512;
    cfg.reward.horizon_steps = 1500;
    cfg.ppo.debug_flip_advantage = flip;
    cfg.validate().expect("valid test config");
    let mut t = SyncTrainer::new(&cfg).unwrap();
    let mut first = None;
    let mut last = Default::default();
    for _ in 0..30 {
        let it = t.iteration().unwrap();
        if first.is_none() && it.window.n > 0 {
            first = Some(it.window.mean_progress);
        }
        last = it.window;
    }
    eprintln!("flip={flip}: first window progress {first:?}, last {last:?}");
    (first.unwrap_or(0.0), last.mean_progress)
}

#[test]
fn ppo_learns_to_follow_the_lumen_and_fails_with_flipped_advantages() {
    let (start, end) = small_run(false);
    assert!(end > 0.45 && end > start + 0.2, "progress went from {start:.2} to {end:.2}: PPO did not learn");
    let (fstart, fend) = small_run(true);
    assert!(fend < 0.3, "with the advantage sign flipped progress still reached {fend:.2} (from {fstart:.2})");
}
