//! Learning and determinism tests of the PPO learner on a toy task.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

/// Toy task: a 2-D point `p` that the action moves, `p ← p + 0.1·clip(a, −1, 1)`;
/// observation `p`, reward `−‖p‖`; the episode terminates when `‖p‖ < 0.1` and is
/// truncated after 16 steps. Random starts in `[−1, 1]²`.
pub(crate) struct PointEnv {
    pub pos: Vec<[f32; 2]>,
    pub t: Vec<u32>,
}

pub(crate) const EP_LEN: u32 = 16;

impl PointEnv {
    pub fn new(n: usize, rng: &mut ChaCha8Rng) -> Self {
        let mut env = Self { pos: vec![[0.0; 2]; n], t: vec![0; n] };
        for e in 0..n {
            env.reset_one(e, rng);
        }
        env
    }

    fn reset_one(&mut self, e: usize, rng: &mut ChaCha8Rng) {
        self.pos[e] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        self.t[e] = 0;
    }

    pub fn obs(&self) -> Vec<f32> {
        self.pos.iter().flat_map(|p| *p).collect()
    }
}

/// Fills `buf` with one rollout of `policy` on `env`; returns the mean reward per step.
pub(crate) fn collect(
    policy: &mut Policy,
    env: &mut PointEnv,
    buf: &mut RolloutBuffer,
    env_rng: &mut ChaCha8Rng,
    act_rng: &mut ChaCha8Rng,
) -> f32 {
    let n = env.pos.len();
    buf.clear();
    let mut out = ActOut::default();
    let mut total = 0.0f64;
    for _ in 0..buf.horizon {
        let obs = env.obs();
        policy.act(&obs, act_rng, &mut out).unwrap();
        let mut rewards = vec![0.0f32; n];
        let mut terminated = vec![false; n];
        let mut truncated = vec![false; n];
        let mut final_obs = Vec::new();
        let mut final_idx = Vec::new();
        for e in 0..n {
            let p = &mut env.pos[e];
            for (pi, &ai) in p.iter_mut().zip(&out.actions[e * 2..e * 2 + 2]) {
                *pi += 0.1 * ai.clamp(-1.0, 1.0);
            }
            let d = (p[0] * p[0] + p[1] * p[1]).sqrt();
            rewards[e] = -d;
            env.t[e] += 1;
            if d < 0.1 {
                terminated[e] = true;
            } else if env.t[e] >= EP_LEN {
                truncated[e] = true;
                final_obs.extend_from_slice(&env.pos[e]);
                final_idx.push(e);
            }
        }
        let mut boot = vec![0.0f32; n];
        if !final_idx.is_empty() {
            for (k, v) in policy.values(&final_obs).unwrap().into_iter().enumerate() {
                boot[final_idx[k]] = v;
            }
        }
        for e in 0..n {
            if terminated[e] || truncated[e] {
                env.reset_one(e, env_rng);
            }
        }
        total += rewards.iter().map(|&r| r as f64).sum::<f64>();
        buf.push(&obs, &out, &rewards, &terminated, &truncated, &boot).unwrap();
    }
    let last = policy.values(&env.obs()).unwrap();
    buf.set_last_values(&last).unwrap();
    (total / (n * buf.horizon) as f64) as f32
}

pub(crate) fn toy_config() -> PpoConfig {
    PpoConfig { hidden: vec![64, 64], horizon: 32, minibatch_size: 512, ..PpoConfig::default() }
}

pub(crate) const TOY_ENVS: usize = 64;

/// Mean reward per step of the first and of the last `window` rollouts over `updates` updates.
fn train(cfg: &PpoConfig, updates: usize, seed: u64) -> (f32, f32, Vec<UpdateStats>) {
    let mut learner = PpoLearner::new(cfg, 2, 2, TOY_ENVS, seed).unwrap();
    let mut env_rng = ChaCha8Rng::seed_from_u64(seed + 1);
    let mut act_rng = ChaCha8Rng::seed_from_u64(seed + 2);
    let mut env = PointEnv::new(TOY_ENVS, &mut env_rng);
    let mut buf = learner.new_buffer();
    let mut policy = learner.policy();
    let mut rewards = Vec::new();
    let mut stats = Vec::new();
    for _ in 0..updates {
        rewards.push(collect(&mut policy, &mut env, &mut buf, &mut env_rng, &mut act_rng));
        stats.push(learner.update(&buf).unwrap());
        policy.load(&learner.policy_weights()).unwrap();
    }
    let w = 3;
    let first = rewards[..w].iter().sum::<f32>() / w as f32;
    let last = rewards[rewards.len() - w..].iter().sum::<f32>() / w as f32;
    (first, last, stats)
}

#[test]
fn ppo_learns_the_point_task_and_flipped_advantages_do_not() {
    let cfg = toy_config();
    let (first, last, stats) = train(&cfg, 30, 11);
    eprintln!("normal: first {first:.3} last {last:.3}; last stats {:?}", stats.last().unwrap());
    assert!(last > first + 0.15, "PPO did not improve: mean reward {first:.3} → {last:.3}");
    assert!(stats.iter().all(|s| s.pg_loss.is_finite() && s.v_loss.is_finite() && s.kl.is_finite()));
    assert!(stats.last().unwrap().explained_variance > 0.5, "critic did not learn: {:?}", stats.last());

    let flipped = PpoConfig { debug_flip_advantage: true, ..cfg };
    let (f_first, f_last, _) = train(&flipped, 30, 11);
    eprintln!("flipped: first {f_first:.3} last {f_last:.3}");
    assert!(f_last < f_first + 0.02, "flipped advantage improved: {f_first:.3} → {f_last:.3}");
    assert!(last > f_last + 0.2);
}

#[test]
fn updates_are_bitwise_deterministic() {
    let cfg = PpoConfig { hidden: vec![16, 16], horizon: 8, minibatch_size: 128, ..PpoConfig::default() };
    let run = || {
        let mut learner = PpoLearner::new(&cfg, 2, 2, 32, 5).unwrap();
        let mut env_rng = ChaCha8Rng::seed_from_u64(6);
        let mut act_rng = ChaCha8Rng::seed_from_u64(7);
        let mut env = PointEnv::new(32, &mut env_rng);
        let mut buf = learner.new_buffer();
        for _ in 0..3 {
            let mut policy = learner.policy();
            collect(&mut policy, &mut env, &mut buf, &mut env_rng, &mut act_rng);
            learner.update(&buf).unwrap();
        }
        learner.state()
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    assert_eq!(a.updates, 3);
}

#[test]
fn adaptive_lr_follows_the_rl_games_rule() {
    let t = 0.008;
    assert_eq!(adaptive_lr(1e-3, 0.017, t, MAX_LR), 1e-3 / 1.5);
    assert_eq!(adaptive_lr(1e-3, 0.003, t, MAX_LR), 1e-3 * 1.5);
    assert_eq!(adaptive_lr(1e-3, 0.008, t, MAX_LR), 1e-3);
    assert_eq!(adaptive_lr(1e-3, 0.016, t, MAX_LR), 1e-3, "boundary 2·target keeps lr");
    assert_eq!(adaptive_lr(1e-3, 0.004, t, MAX_LR), 1e-3, "boundary target/2 keeps lr");
    assert_eq!(adaptive_lr(1.2e-6, 1.0, t, MAX_LR), MIN_LR);
    assert_eq!(adaptive_lr(9e-3, 0.0, t, MAX_LR), MAX_LR);
    assert_eq!(adaptive_lr(9e-4, 0.0, t, 1e-3), 1e-3, "ppo.lr_max clamps the rise");
    assert_eq!(adaptive_lr(6e-4, 0.0, t, 1e-3), 6e-4 * 1.5, "below the clamp the rule is unchanged");
}

#[test]
fn explained_variance_of_perfect_and_constant_predictions() {
    let y = [1.0f32, 2.0, 3.0, 4.0];
    assert!((explained_variance(&y, &y) - 1.0).abs() < 1e-6);
    assert!(explained_variance(&[2.5; 4], &y).abs() < 1e-6);
    assert!(explained_variance(&y, &[1.0; 4]).is_nan());
}

#[test]
fn minibatch_must_divide_the_batch_and_buffers_must_fit() {
    let cfg = PpoConfig { horizon: 16, minibatch_size: 100, ..PpoConfig::default() };
    let err = PpoLearner::new(&cfg, 4, 3, 10, 0).unwrap_err();
    assert!(matches!(err, PpoError::MinibatchDoesNotDivide { batch: 160, .. }), "{err}");
    assert!(err.to_string().contains("ppo.minibatch_size"), "{err}");

    let cfg = PpoConfig { gamma: 2.0, ..PpoConfig::default() };
    assert!(matches!(PpoLearner::new(&cfg, 4, 3, 256, 0), Err(PpoError::InvalidConfig { .. })));

    let cfg = PpoConfig { horizon: 4, minibatch_size: 8, ..PpoConfig::default() };
    let mut learner = PpoLearner::new(&cfg, 4, 3, 2, 0).unwrap();
    let buf = learner.new_buffer();
    assert!(matches!(learner.update(&buf), Err(PpoError::BufferNotFull { steps: 0, horizon: 4 })));
    let wrong = RolloutBuffer::new(4, 3, 4, 3);
    assert!(matches!(learner.update(&wrong), Err(PpoError::Shape { .. })));
}

#[test]
fn policy_batches_envs_and_weights_round_trip_through_bytes() {
    let cfg = PpoConfig::default();
    let learner = PpoLearner::new(&cfg, 4, 3, 256, 1).unwrap();
    let w = learner.policy_weights();
    let bytes = w.to_bytes();
    assert_eq!(PolicyWeights::from_bytes(&bytes).unwrap(), w);
    assert!(PolicyWeights::from_bytes(&bytes[..bytes.len() - 1]).is_err());
    let mut bad = bytes.clone();
    bad[0] ^= 1;
    assert!(matches!(PolicyWeights::from_bytes(&bad), Err(PpoError::Decode(_))));

    // One forward pass for 3 envs equals 3 single-env passes.
    let mut policy = Policy::new(w).unwrap();
    let obs = [0.1f32, -0.2, 0.3, 0.0, 1.0, 2.0, -3.0, 0.5, -0.7, 0.0, 0.2, 0.9];
    let mut batched = ActOut::default();
    policy.act_deterministic(&obs, &mut batched).unwrap();
    assert_eq!(batched.actions.len(), 9);
    for e in 0..3 {
        let mut single = ActOut::default();
        policy.act_deterministic(&obs[e * 4..(e + 1) * 4], &mut single).unwrap();
        for i in 0..3 {
            assert!((single.actions[i] - batched.actions[e * 3 + i]).abs() < 1e-5);
        }
        assert!((single.values[0] - batched.values[e]).abs() < 1e-5);
    }
    // Stochastic log-probs are those of the sampled actions.
    let mut out = ActOut::default();
    policy.act(&obs, &mut ChaCha8Rng::seed_from_u64(0), &mut out).unwrap();
    for e in 0..3 {
        let lp = gaussian_log_prob(&out.actions[e * 3..e * 3 + 3], &out.mus[e * 3..e * 3 + 3], &out.log_std);
        assert_eq!(lp, out.log_probs[e]);
    }
    assert!(policy.act(&obs[..5], &mut ChaCha8Rng::seed_from_u64(0), &mut out).is_err());
}

#[test]
fn learner_and_policy_can_move_to_actor_threads() {
    fn is_send<T: Send>() {}
    is_send::<PpoLearner>();
    is_send::<Policy>();
    is_send::<PolicyWeights>();
    is_send::<RolloutBuffer>();
}

/// Runs `updates` updates on the point task; `extras(buf)` gives each update's
/// costs and λ (as owned vectors) plus optional BC data; returns the learner.
fn train_with(
    cfg: &PpoConfig,
    updates: usize,
    seed: u64,
    costs: &dyn Fn(&RolloutBuffer) -> Option<Vec<f32>>,
    lambda: f32,
    bc: (&[f32], &[f32], f32),
) -> PpoLearner {
    let mut learner = PpoLearner::new(cfg, 2, 2, TOY_ENVS, seed).unwrap();
    let mut env_rng = ChaCha8Rng::seed_from_u64(seed + 1);
    let mut act_rng = ChaCha8Rng::seed_from_u64(seed + 2);
    let mut env = PointEnv::new(TOY_ENVS, &mut env_rng);
    let mut buf = learner.new_buffer();
    let mut policy = learner.policy();
    for _ in 0..updates {
        collect(&mut policy, &mut env, &mut buf, &mut env_rng, &mut act_rng);
        let c = costs(&buf);
        let extras = UpdateExtras { costs: c.as_deref(), lambda, bc_obs: bc.0, bc_actions: bc.1, bc_coef: bc.2 };
        learner.update_with(&buf, &extras).unwrap();
        policy.load(&learner.policy_weights()).unwrap();
    }
    learner
}

/// Mean Gaussian mean `μ` of the learner's policy over a grid of observations.
fn mean_mu(learner: &PpoLearner) -> [f32; 2] {
    let obs: Vec<f32> = (0..11).flat_map(|i| (0..11).flat_map(move |j| [i as f32 / 5.0 - 1.0, j as f32 / 5.0 - 1.0])).collect();
    let mut p = learner.policy();
    let mut out = ActOut::default();
    p.act_deterministic(&obs, &mut out).unwrap();
    let n = obs.len() / 2;
    let sx = out.mus.iter().step_by(2).sum::<f32>() / n as f32;
    let sy = out.mus.iter().skip(1).step_by(2).sum::<f32>() / n as f32;
    [sx, sy]
}

#[test]
fn update_with_no_extras_is_bitwise_the_plain_update() {
    let cfg = PpoConfig { hidden: vec![16, 16], horizon: 8, minibatch_size: 128, ..PpoConfig::default() };
    let run = |extras: bool| {
        let mut learner = PpoLearner::new(&cfg, 2, 2, 32, 5).unwrap();
        let mut env_rng = ChaCha8Rng::seed_from_u64(6);
        let mut act_rng = ChaCha8Rng::seed_from_u64(7);
        let mut env = PointEnv::new(32, &mut env_rng);
        let mut buf = learner.new_buffer();
        for _ in 0..3 {
            let mut policy = learner.policy();
            collect(&mut policy, &mut env, &mut buf, &mut env_rng, &mut act_rng);
            if extras {
                learner.update_with(&buf, &UpdateExtras::default()).unwrap();
            } else {
                learner.update(&buf).unwrap();
            }
        }
        learner.state()
    };
    assert_eq!(run(true), run(false));
}

#[test]
fn cost_penalised_advantage_moves_the_policy_away_from_costly_actions() {
    // Cost of moving right: c_t = max(0, clip(a_x)). With a large λ the policy's
    // mean x-action falls well below the unconstrained one (the reward is symmetric in x).
    let cfg = PpoConfig { horizon: 16, minibatch_size: 512, ..toy_config() };
    let cost = |b: &RolloutBuffer| Some(b.actions.chunks_exact(2).map(|a| a[0].clamp(-1.0, 1.0).max(0.0)).collect());
    let free = train_with(&cfg, 12, 3, &|_| None, 0.0, (&[], &[], 0.0));
    let constrained = train_with(&cfg, 12, 3, &cost, 4.0, (&[], &[], 0.0));
    let (f, c) = (mean_mu(&free), mean_mu(&constrained));
    eprintln!("mean μ_x: free {:.3}, constrained {:.3}", f[0], c[0]);
    assert!(c[0] < f[0] - 0.1, "free {f:?} constrained {c:?}");
}

#[test]
fn bc_term_pulls_the_actor_mean_toward_the_demonstrations() {
    let cfg = PpoConfig { horizon: 16, minibatch_size: 512, ..toy_config() };
    let demo_obs: Vec<f32> = (0..64).flat_map(|i| [(i % 8) as f32 / 4.0 - 1.0, (i / 8) as f32 / 4.0 - 1.0]).collect();
    let demo_act: Vec<f32> = (0..64).flat_map(|_| [0.8f32, -0.8]).collect();
    let plain = train_with(&cfg, 6, 4, &|_| None, 0.0, (&[], &[], 0.0));
    let bc = train_with(&cfg, 6, 4, &|_| None, 0.0, (&demo_obs, &demo_act, 5.0));
    let (p, b) = (mean_mu(&plain), mean_mu(&bc));
    eprintln!("mean μ: plain {p:?}, with BC {b:?}");
    assert!(b[0] > p[0] + 0.1 && b[1] < p[1] - 0.1, "plain {p:?} bc {b:?}");
    assert!(bc.extra_stats().bc_loss.is_finite() && bc.extra_stats().bc_loss > 0.0);
}

/// `f` run inside a rayon pool of `threads` threads.
fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(f)
}

#[test]
fn policy_rows_are_bitwise_independent_of_the_batch_and_the_thread_count() {
    // The actor runtime's layout independence (actors/tests/runtime.rs) relies on it.
    let learner = PpoLearner::new(&PpoConfig::default(), 4, 3, 16, 2).unwrap();
    let mut w = learner.policy_weights();
    w.obs_rms.mean = vec![0.1, -0.2, 0.0, 0.3];
    w.obs_rms.var = vec![0.5, 2.0, 1.0, 0.25];
    let n = 2 * super::policy::PARALLEL_ROWS + 37;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let obs: Vec<f32> = (0..n * 4).map(|_| rng.random_range(-3.0..3.0)).collect();
    let run = |threads: usize, obs: &[f32]| {
        on_threads(threads, || {
            let mut p = Policy::new(w.clone()).unwrap();
            let mut out = ActOut::default();
            p.act_deterministic(obs, &mut out).unwrap();
            out
        })
    };
    let all = run(1, &obs);
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for threads in [2, 3] {
        let o = run(threads, &obs);
        assert_eq!(bits(&o.mus), bits(&all.mus), "{threads} threads");
        assert_eq!(bits(&o.values), bits(&all.values), "{threads} threads");
    }
    // Sub-batches of every size class, at offsets that cut the kernels' tiles and blocks.
    for &(start, len) in &[(0, 1), (5, 1), (3, 7), (10, 16), (95, 2), (100, 97), (200, 256), (1, 1500)] {
        let o = run(2, &obs[start * 4..(start + len) * 4]);
        assert_eq!(bits(&o.mus), bits(&all.mus[start * 3..(start + len) * 3]), "rows {start}..+{len}");
        assert_eq!(bits(&o.values), bits(&all.values[start..start + len]), "rows {start}..+{len}");
    }
}

#[test]
fn updates_are_bitwise_independent_of_the_thread_count() {
    // 64 envs × 32 steps, one 2048-row minibatch: 22 leaves summed in the fixed tree.
    let cfg = PpoConfig { minibatch_size: 2048, mini_epochs: 2, ..toy_config() };
    let run = |threads: usize| {
        on_threads(threads, || {
            let mut learner = PpoLearner::new(&cfg, 2, 2, TOY_ENVS, 5).unwrap();
            let mut env_rng = ChaCha8Rng::seed_from_u64(6);
            let mut act_rng = ChaCha8Rng::seed_from_u64(7);
            let mut env = PointEnv::new(TOY_ENVS, &mut env_rng);
            let mut buf = learner.new_buffer();
            let mut stats = Vec::new();
            for _ in 0..2 {
                let mut policy = learner.policy();
                collect(&mut policy, &mut env, &mut buf, &mut env_rng, &mut act_rng);
                let mut s = learner.update(&buf).unwrap();
                s.wall_s = 0.0;
                s.samples_per_s = 0.0;
                stats.push(s);
            }
            (learner.state(), stats)
        })
    };
    let one = run(1);
    for threads in [2, 4] {
        assert_eq!(run(threads), one, "{threads} threads");
    }
}

#[test]
fn the_burn_gradient_path_gives_the_hand_written_update() {
    // One minibatch of the whole 2048-row batch, so both paths step from the same
    // parameters; entropy, bounds and a BC term on, so every term goes through both.
    let cfg = PpoConfig { minibatch_size: 2048, mini_epochs: 1, entropy_coef: 0.01, bounds_loss_coef: 0.5, ..toy_config() };
    let demo_obs: Vec<f32> = (0..64).flat_map(|i| [(i % 8) as f32 / 4.0 - 1.0, (i / 8) as f32 / 4.0 - 1.0]).collect();
    // Demonstrations beyond the soft bound, so that pre-training drives |μ| > 1.1.
    let demo_act: Vec<f32> = (0..64).flat_map(|_| [2.0f32, -2.0]).collect();
    let extras = UpdateExtras { bc_obs: &demo_obs, bc_actions: &demo_act, bc_coef: 2.0, ..UpdateExtras::default() };
    let init = PpoLearner::new(&cfg, 2, 2, TOY_ENVS, 5).unwrap().state().params;
    let run = |path: GradientPath| {
        let mut learner = PpoLearner::new(&cfg, 2, 2, TOY_ENVS, 5).unwrap();
        learner.set_gradient_path(path);
        assert_eq!(learner.gradient_path(), path);
        let pre = learner.bc_pretrain(&demo_obs, &demo_act, 10, 16, 1e-2, 9).unwrap();
        let before = learner.state().params;
        let mut env_rng = ChaCha8Rng::seed_from_u64(6);
        let mut act_rng = ChaCha8Rng::seed_from_u64(7);
        let mut env = PointEnv::new(TOY_ENVS, &mut env_rng);
        let mut buf = learner.new_buffer();
        collect(&mut learner.policy(), &mut env, &mut buf, &mut env_rng, &mut act_rng);
        let s = learner.update_with(&buf, &extras).unwrap();
        let step: Vec<f32> = learner.state().params.iter().zip(&before).map(|(a, b)| a - b).collect();
        (pre, s, learner.extra_stats().bc_loss, before, step)
    };
    let (h_pre, h, h_bc, h_before, h_step) = run(GradientPath::HandWritten);
    let (b_pre, b, b_bc, b_before, b_step) = run(GradientPath::Burn);
    let close = |x: f32, y: f32, what: &str| assert!((x - y).abs() <= 1e-4 * (1.0 + y.abs()), "{what}: hand {x}, burn {y}");
    let l1 = |v: &mut dyn Iterator<Item = f32>| v.map(f32::abs).sum::<f32>();
    close(h_pre, b_pre, "bc_pretrain loss");
    // BC pre-training (10 epochs × 4 Adam steps) moved both alike.
    let moved = l1(&mut b_before.iter().zip(&init).map(|(x, y)| x - y));
    let pre_diff = l1(&mut h_before.iter().zip(&b_before).map(|(x, y)| x - y));
    assert!(moved > 0.0 && pre_diff <= 1e-3 * moved, "BC pre-training: moved {moved}, paths differ by {pre_diff} (L1)");
    for (x, y, what) in [
        (h.pg_loss, b.pg_loss, "pg_loss"),
        (h.v_loss, b.v_loss, "v_loss"),
        (h.bounds_loss, b.bounds_loss, "bounds_loss"),
        (h.kl, b.kl, "kl"),
        (h.approx_kl, b.approx_kl, "approx_kl"),
        (h.grad_norm, b.grad_norm, "grad_norm"),
        (h.entropy, b.entropy, "entropy"),
        (h_bc, b_bc, "bc_loss"),
    ] {
        close(x, y, what);
    }
    assert!(h.bounds_loss > 0.0 && h_bc > 0.0, "the bounds and BC terms are exercised");
    // The Adam step from (nearly) the same parameters: the same direction overall, and
    // per element on the log-std (the entropy term's only parameters).
    let diff = l1(&mut h_step.iter().zip(&b_step).map(|(x, y)| x - y));
    assert!(diff <= 0.01 * l1(&mut b_step.iter().copied()), "update steps differ: L1 {diff}");
    let n = h_step.len();
    for i in n - 2..n {
        assert!((h_step[i] - b_step[i]).abs() <= 0.01 * cfg.learning_rate, "log σ step {i}: {} vs {}", h_step[i], b_step[i]);
    }
}
