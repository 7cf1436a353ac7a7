//! PPO update throughput of the paper's network (obs 4 → [128, 64] ELU D2RL → 3 + value)
//! at minibatch sizes 1k–64k, and batched policy inference.
//!
//! Each measured iteration is one `PpoLearner::update` with `mini_epochs = 1` and
//! `minibatch = batch`: one gradient step over the whole batch plus the per-update
//! work (normalisers, GAE, shuffle and gather, diagnostics). Throughput is reported in
//! samples (transitions) per second, for burn's autodiff (`burn/…`, `GradientPath::Burn`)
//! and the hand-written gradients (`colonav/…`). `colonav bench CONFIG --only ppo` times the same
//! (and prints JSON); `experiments/perf/bench_ppo_torch.py` is the PyTorch side.
//!
//! Run: `RAYON_NUM_THREADS=2 cargo bench -p colonav --bench ppo`.

use std::time::Duration;

use colonav::ppo::{ActOut, GradientPath, PpoConfig, PpoLearner, synthetic_rollout};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const OBS: usize = 4;
const ACT: usize = 3;
const HORIZON: usize = 16;

fn bench_update(c: &mut Criterion) {
    let mut group = c.benchmark_group("ppo_update");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    for &mb in &[1024usize, 4096, 16384, 65536] {
        let cfg = PpoConfig { horizon: HORIZON, minibatch_size: mb, mini_epochs: 1, ..PpoConfig::default() };
        for (side, path) in [("burn", GradientPath::Burn), ("colonav", GradientPath::HandWritten)] {
            let mut learner = PpoLearner::new(&cfg, OBS, ACT, mb / HORIZON, 0).unwrap();
            learner.set_gradient_path(path);
            let buf = synthetic_rollout(&learner, 1);
            group.throughput(Throughput::Elements(mb as u64));
            group.bench_with_input(BenchmarkId::new(format!("{side}/minibatch"), mb), &mb, |b, _| {
                b.iter(|| learner.update(&buf).unwrap());
            });
        }
    }
    group.finish();
}

fn bench_act(c: &mut Criterion) {
    let mut group = c.benchmark_group("policy_act");
    group.sample_size(20).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(2));
    let learner = PpoLearner::new(&PpoConfig::default(), OBS, ACT, 256, 0).unwrap();
    for &n in &[16usize, 256, 4096] {
        let mut policy = learner.policy();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let obs: Vec<f32> = (0..n * OBS).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut out = ActOut::default();
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::new("envs", n), &n, |b, _| {
            b.iter(|| policy.act(&obs, &mut rng, &mut out).unwrap());
        });
    }
    group.finish();
}

criterion_group!(benches, bench_update, bench_act);
criterion_main!(benches);
