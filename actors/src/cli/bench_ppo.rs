//! `colonav bench CONFIG --only ppo`: the Rust side of the PPO benchmark
//! (`experiments/perf/bench_ppo_torch.py` is the PyTorch side; `benches/ppo.rs`
//! times the same with criterion).
//!
//! - `ppo_update`: one `PpoLearner::update` of the config's network (its `[ppo]`
//!   section with `horizon = 16`, `mini_epochs = 1`, `minibatch = batch`) on a
//!   synthetic rollout (`colonav::ppo::synthetic_rollout`) of `minibatch / 16` envs:
//!   normalisers, GAE, shuffle and gather, forward, loss, backward, gradient clip,
//!   Adam, diagnostics — one gradient step on `minibatch` samples. Timed for both
//!   gradient paths back to back at each size: side `burn` (burn's autodiff,
//!   `GradientPath::Burn`, what the learner ran before) then side `colonav` (the
//!   hand-written passes, the default); everything around the gradient is shared;
//! - `policy_act`: one `Policy::act` (normalise, forward, sample) for `envs` rows.
//!
//! 3 warm-up iterations, then iterations until `seconds` have passed (at least 5);
//! the figure is rows / median iteration time. Threads: rayon's pool
//! (`RAYON_NUM_THREADS`); every row carries the 1/5/15-minute load average.

use std::time::Instant;

use colonav::ppo::{ActOut, GradientPath, PpoConfig, PpoLearner, synthetic_rollout};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Minibatch sizes of `ppo_update`.
pub const MINIBATCHES: [usize; 4] = [1024, 4096, 16384, 65536];
/// Batch sizes of `policy_act`.
pub const ACT_ROWS: [usize; 4] = [16, 64, 256, 4096];

/// One measured case.
#[derive(Debug, Clone, Serialize)]
pub struct PpoRow {
    /// `"colonav"` (hand-written gradients) or `"burn"` (burn autodiff); the PyTorch
    /// script writes `"pytorch"`.
    pub side: &'static str,
    /// `ppo_update` or `policy_act`.
    pub bench: &'static str,
    /// Rows per iteration (minibatch or envs).
    pub minibatch: usize,
    /// rayon threads.
    pub threads: usize,
    /// Rows / median iteration time.
    pub samples_per_s: f64,
    /// Rows / mean iteration time.
    pub samples_per_s_mean: f64,
    /// Iterations timed.
    pub iterations: usize,
    /// Median iteration time, s.
    pub median_s: f64,
    /// The 1/5/15-minute load average after the case.
    pub load_average: String,
}

fn time(side: &'static str, bench: &'static str, rows: usize, seconds: f64, mut f: impl FnMut()) -> PpoRow {
    for _ in 0..3 {
        f();
    }
    let mut times = Vec::new();
    let end = Instant::now() + std::time::Duration::from_secs_f64(seconds);
    while Instant::now() < end || times.len() < 5 {
        let t0 = Instant::now();
        f();
        times.push(t0.elapsed().as_secs_f64());
    }
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    times.sort_by(f64::total_cmp);
    let n = times.len();
    let median = if n % 2 == 1 { times[n / 2] } else { 0.5 * (times[n / 2 - 1] + times[n / 2]) };
    PpoRow {
        side,
        bench,
        minibatch: rows,
        threads: rayon::current_num_threads(),
        samples_per_s: rows as f64 / median,
        samples_per_s_mean: rows as f64 / mean,
        iterations: n,
        median_s: median,
        load_average: crate::cli::load_average(),
    }
}

/// Runs both benchmarks for the network of `base` (module docs), printing one JSON line per case to stderr.
pub fn run(base: &PpoConfig, seconds: f64) -> anyhow::Result<Vec<PpoRow>> {
    const OBS: usize = colonav::nav::OBS_DIM;
    const ACT: usize = colonav::train::ACT_DIM;
    let mut rows = Vec::new();
    for mb in MINIBATCHES {
        let cfg = PpoConfig { horizon: 16, minibatch_size: mb, num_minibatches: None, mini_epochs: 1, ..base.clone() };
        for (side, path) in [("burn", GradientPath::Burn), ("colonav", GradientPath::HandWritten)] {
            let mut learner = PpoLearner::new(&cfg, OBS, ACT, mb / 16, 0)?;
            learner.set_gradient_path(path);
            let buf = synthetic_rollout(&learner, 1);
            let row = time(side, "ppo_update", mb, seconds, || {
                learner.update(&buf).expect("synthetic rollout fits the learner");
            });
            eprintln!("{}", serde_json::to_string(&row)?);
            rows.push(row);
        }
    }
    let learner = PpoLearner::new(&PpoConfig { horizon: 16, minibatch_size: 256, num_minibatches: None, ..base.clone() }, OBS, ACT, 16, 0)?;
    for n in ACT_ROWS {
        let mut policy = learner.policy();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let obs: Vec<f32> = (0..n * OBS).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut out = ActOut::default();
        let row = time("colonav", "policy_act", n, seconds, || {
            policy.act(&obs, &mut rng, &mut out).expect("observations fit the policy");
        });
        eprintln!("{}", serde_json::to_string(&row)?);
        rows.push(row);
    }
    Ok(rows)
}

/// The rows as a markdown table.
pub fn markdown(rows: &[PpoRow]) -> String {
    let mut s = String::from(
        "| side | bench | rows | threads | samples/s (median) | samples/s (mean) | iterations | load avg 1/5/15 |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.0} | {:.0} | {} | {} |\n",
            r.side,
            r.bench,
            r.minibatch,
            r.threads,
            r.samples_per_s,
            r.samples_per_s_mean,
            r.iterations,
            r.load_average.replace(' ', " / ")
        ));
    }
    s
}
