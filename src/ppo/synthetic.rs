//! A synthetic rollout for benchmarks of the learner (`benches/ppo.rs`,
//! `colonav bench --only ppo`, and `experiments/perf/bench_ppo_torch.py`'s recipe).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{ActOut, PpoLearner, RolloutBuffer};

/// A full `[horizon, n_envs]` rollout of the learner's shape: observations and rewards
/// uniform in `[−1, 1]`, actions sampled by the learner's own policy, env `e`
/// terminated at step `t` when `(e + t) mod 97 = 0` and truncated when
/// `(e + t) mod 61 = 0` (bootstrapped with the step's value), last values 0.
pub fn synthetic_rollout(learner: &PpoLearner, seed: u64) -> RolloutBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = learner.n_envs();
    let o = learner.shape().obs_dim;
    let mut policy = learner.policy();
    let mut buf = learner.new_buffer();
    let mut out = ActOut::default();
    for t in 0..buf.horizon {
        let obs: Vec<f32> = (0..n * o).map(|_| rng.random_range(-1.0..1.0)).collect();
        policy.act(&obs, &mut rng, &mut out).expect("the learner's policy fits its observations");
        let rewards: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let terminated: Vec<bool> = (0..n).map(|e| (e + t) % 97 == 0).collect();
        let truncated: Vec<bool> = (0..n).map(|e| (e + t) % 61 == 0).collect();
        let boot = out.values.clone();
        buf.push(&obs, &out, &rewards, &terminated, &truncated, &boot).expect("rollout shapes");
    }
    buf.set_last_values(&vec![0.0; n]).expect("rollout shapes");
    buf
}
