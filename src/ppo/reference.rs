//! Test-only reference: the PPO and BC minibatch losses written in burn tensors and
//! differentiated by burn's autodiff (the learner's implementation before the
//! hand-written backward pass), against which `mlp` + `loss` + `reduce` are checked.

use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{Activation, PpoConfig};
use super::kernels::Isa;
use super::learner::SOFT_BOUND;
use super::loss::{LossSums, PpoLoss, PpoRows, bc_tile, ppo_tile};
use super::mlp::Net;
use super::network::{HALF_LN_2PI, NetShape, forward, param_tensors};
use super::reduce::{Partial, sum_over_rows};

/// A synthetic minibatch with every branch of the loss exercised.
struct Batch {
    m: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    neg_advantages: Vec<f32>,
    returns: Vec<f32>,
    values: Vec<f32>,
    mus: Vec<f32>,
    log_stds: Vec<f32>,
}

impl Batch {
    fn new(shape: &NetShape, params: &[f32], m: usize, seed: u64) -> Self {
        let (o, a) = (shape.obs_dim, shape.act_dim);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let obs: Vec<f32> = (0..m * o).map(|_| rng.random_range(-3.0..3.0)).collect();
        // Old log-probs near the current ones, so that ratios fall inside and outside 1 ± ε.
        let y = hand_forward(shape, params, &obs, m);
        let log_std = &params[shape.log_std_offset()..];
        let mut actions = vec![0.0; m * a];
        let mut log_probs = vec![0.0; m];
        for r in 0..m {
            for i in 0..a {
                actions[r * a + i] = y[r * (a + 1) + i] + rng.random_range(-1.5..1.5f32);
            }
            let lp = super::network::gaussian_log_prob(&actions[r * a..(r + 1) * a], &y[r * (a + 1)..r * (a + 1) + a], log_std);
            log_probs[r] = lp + rng.random_range(-0.4..0.4f32);
        }
        let values: Vec<f32> = (0..m).map(|r| y[r * (a + 1) + a] + rng.random_range(-0.5..0.5f32)).collect();
        Batch {
            m,
            obs,
            actions,
            log_probs,
            neg_advantages: (0..m).map(|_| rng.random_range(-2.0..2.0)).collect(),
            returns: (0..m).map(|_| rng.random_range(-1.0..1.0)).collect(),
            values,
            mus: (0..m * a).map(|_| rng.random_range(-1.0..1.0)).collect(),
            log_stds: (0..m * a).map(|_| rng.random_range(-0.5..0.5)).collect(),
        }
    }
}

fn hand_forward(shape: &NetShape, params: &[f32], obs: &[f32], m: usize) -> Vec<f32> {
    let net = Net::new(Isa::detect(), shape, params);
    let w = shape.act_dim + 1;
    let mut y = vec![0.0; m * w];
    super::reduce::for_each_tile(m, w, &mut y, usize::MAX, &|s, t, tape, rows| {
        net.forward(&obs[s * shape.obs_dim..(s + t) * shape.obs_dim], t, tape);
        rows.copy_from_slice(&tape.y[..t * w]);
    });
    y
}

/// burn's gradient of the PPO minibatch loss (incl. entropy) and its value.
fn burn_ppo(shape: &NetShape, params: &[f32], cfg: &PpoConfig, b: &Batch) -> (Vec<f32>, f32) {
    let (m, o, a) = (b.m, shape.obs_dim, shape.act_dim);
    let constants = Device::flex();
    let device = constants.clone().autodiff();
    let specs = shape.param_specs();
    let p: Vec<Tensor<2>> = param_tensors(shape, params, &device).into_iter().map(|t| t.require_grad()).collect();
    let log_std = p[specs.len() - 1].clone();
    let rows = |v: &[f32], w: usize| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [m, w]), &constants);
    let out = forward(shape, &p, rows(&b.obs, o));
    let mu = out.clone().narrow(1, 0, a);
    let newvalue = out.narrow(1, a, 1);
    let z = (rows(&b.actions, a) - mu.clone()) * log_std.clone().neg().exp();
    let newlogprob =
        z.square().sum_dim(1).mul_scalar(-0.5) - log_std.clone().sum_dim(1).add_scalar(a as f32 * HALF_LN_2PI);
    let ratio = (newlogprob - rows(&b.log_probs, 1)).exp();
    let nadv = rows(&b.neg_advantages, 1);
    let pg = (nadv.clone() * ratio.clone()).max_pair(nadv * ratio.clamp(1.0 - cfg.clip_eps, 1.0 + cfg.clip_eps));
    let pg_loss = pg.mean();
    let (ret, val) = (rows(&b.returns, 1), rows(&b.values, 1));
    let unclipped = (newvalue.clone() - ret.clone()).square();
    let v_clipped = val.clone() + (newvalue - val).clamp(-cfg.clip_eps, cfg.clip_eps);
    let v_loss = unclipped.max_pair((v_clipped - ret).square()).mean();
    let entropy = log_std.clone().sum().add_scalar(a as f32 * (0.5 + HALF_LN_2PI));
    let b_loss = (mu.abs() - SOFT_BOUND).clamp_min(0.0).square().sum().mul_scalar(1.0 / m as f32);
    let loss = pg_loss + v_loss.mul_scalar(0.5 * cfg.critic_coef) - entropy.mul_scalar(cfg.entropy_coef)
        + b_loss.mul_scalar(cfg.bounds_loss_coef);
    let value = loss.clone().into_scalar::<f32>();
    (flat_grads(&p, &specs, &loss.backward(), params.len()), value)
}

fn flat_grads(p: &[Tensor<2>], specs: &[super::network::ParamSpec], grads: &burn::tensor::Gradients, n: usize) -> Vec<f32> {
    let mut flat = vec![0.0f32; n];
    for (t, s) in p.iter().zip(specs) {
        if let Some(g) = t.grad(grads) {
            flat[s.range()].copy_from_slice(g.into_data().as_slice::<f32>().unwrap());
        }
    }
    flat
}

/// The hand-written gradient of the same loss (the learner's `step` without the optimiser).
fn hand_ppo(isa: Isa, shape: &NetShape, params: &[f32], cfg: &PpoConfig, b: &Batch) -> (Vec<f32>, LossSums) {
    let (o, ls) = (shape.obs_dim, shape.log_std_offset());
    let net = Net::with_backward(isa, shape, params);
    let loss = PpoLoss::new(cfg, &params[ls..], b.m);
    let rows = PpoRows {
        actions: &b.actions,
        log_probs: &b.log_probs,
        neg_advantages: &b.neg_advantages,
        returns: &b.returns,
        values: &b.values,
        mus: &b.mus,
        log_stds: &b.log_stds,
    };
    let Partial { mut grads, sums } = sum_over_rows(b.m, params.len(), &|s, t, tape, p| {
        let x = &b.obs[s * o..(s + t) * o];
        net.forward(x, t, tape);
        ppo_tile(isa, &loss, &tape.y, &mut tape.dy, &rows, s, t, &mut p.grads[ls..], &mut p.sums);
        net.backward(x, t, tape, &mut p.grads);
    });
    grads[ls..].iter_mut().for_each(|g| *g -= cfg.entropy_coef);
    (grads, sums)
}

fn assert_close(hand: &[f32], burn: &[f32], what: &str) {
    let scale = burn.iter().fold(0.0f32, |s, g| s.max(g.abs()));
    assert!(scale > 0.0, "{what}: zero reference gradient");
    for (i, (h, r)) in hand.iter().zip(burn).enumerate() {
        assert!((h - r).abs() <= 2e-4 * scale + 1e-3 * r.abs(), "{what}: grad[{i}] = {h}, burn {r} (scale {scale})");
    }
}

fn shapes() -> Vec<NetShape> {
    vec![
        NetShape::from_config(&PpoConfig::default(), 4, 3),
        NetShape { obs_dim: 2, act_dim: 2, hidden: vec![64, 64], activation: Activation::Elu, d2rl: true },
        NetShape { obs_dim: 5, act_dim: 1, hidden: vec![17, 9, 33], activation: Activation::Tanh, d2rl: true },
        NetShape { obs_dim: 3, act_dim: 2, hidden: vec![20], activation: Activation::Relu, d2rl: false },
        NetShape { obs_dim: 4, act_dim: 3, hidden: vec![40, 24], activation: Activation::Elu, d2rl: false },
    ]
}

#[test]
fn hand_written_ppo_gradient_matches_burn_autodiff() {
    let cfg = PpoConfig { entropy_coef: 0.01, bounds_loss_coef: 0.5, ..PpoConfig::default() };
    for (k, shape) in shapes().into_iter().enumerate() {
        let mut params = shape.init_params(0.2, &mut ChaCha8Rng::seed_from_u64(k as u64));
        // Non-zero biases and a large head so that |μ| > 1.1 (bounds loss) occurs.
        for s in shape.param_specs() {
            if s.name.ends_with(".bias") {
                let mut rng = ChaCha8Rng::seed_from_u64(100 + k as u64);
                params[s.range()].iter_mut().for_each(|b| *b = rng.random_range(-0.5..0.5));
            }
        }
        for &m in &[1usize, 37, 300] {
            let b = Batch::new(&shape, &params, m, 7 + m as u64);
            let (want, value) = burn_ppo(&shape, &params, &cfg, &b);
            for isa in Isa::available() {
                let (got, sums) = hand_ppo(isa, &shape, &params, &cfg, &b);
                assert_close(&got, &want, &format!("{shape:?} m={m} {isa:?}"));
                // The loss value the diagnostics add up to.
                let a = shape.act_dim as f64;
                let ls: f64 = params[shape.log_std_offset()..].iter().map(|&l| l as f64).sum();
                let h = ls + a * (0.5 + HALF_LN_2PI as f64);
                let loss = (sums.pg + 0.5 * cfg.critic_coef as f64 * sums.v + cfg.bounds_loss_coef as f64 * sums.bounds)
                    / m as f64
                    - cfg.entropy_coef as f64 * h;
                assert!((loss - value as f64).abs() < 1e-4 * (1.0 + value.abs() as f64), "loss {loss} vs burn {value}");
            }
        }
    }
}

#[test]
fn hand_written_bc_gradient_matches_burn_autodiff() {
    let shape = NetShape::from_config(&PpoConfig::default(), 4, 3);
    let params = shape.init_params(0.0, &mut ChaCha8Rng::seed_from_u64(3));
    let m = 250;
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let obs: Vec<f32> = (0..m * 4).map(|_| rng.random_range(-2.0..2.0)).collect();
    let targets: Vec<f32> = (0..m * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
    let coef = 0.7f32;
    // burn: coef · mean Σ_a (μ − a*)².
    let device = Device::flex().autodiff();
    let specs = shape.param_specs();
    let p: Vec<Tensor<2>> = param_tensors(&shape, &params, &device).into_iter().map(|t| t.require_grad()).collect();
    let x = Tensor::<2>::from_data(TensorData::new(obs.clone(), [m, 4]), &Device::flex());
    let tgt = Tensor::<2>::from_data(TensorData::new(targets.clone(), [m, 3]), &Device::flex());
    let loss = (forward(&shape, &p, x).narrow(1, 0, 3) - tgt).square().sum().mul_scalar(coef / m as f32);
    let want = flat_grads(&p, &specs, &loss.backward(), params.len());
    for isa in Isa::available() {
        let net = Net::with_backward(isa, &shape, &params);
        let got = sum_over_rows(m, params.len(), &|s, t, tape, part| {
            let xs = &obs[s * 4..(s + t) * 4];
            net.forward(xs, t, tape);
            bc_tile(isa, &tape.y, &mut tape.dy, &targets, 3, coef / m as f32, s, t, &mut part.sums);
            net.backward(xs, t, tape, &mut part.grads);
        });
        assert_close(&got.grads, &want, &format!("bc {isa:?}"));
    }
}

#[test]
fn hand_written_forward_matches_burn_and_is_the_same_on_every_path() {
    for shape in shapes() {
        let params = shape.init_params(0.0, &mut ChaCha8Rng::seed_from_u64(9));
        let m = 203;
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let obs: Vec<f32> = (0..m * shape.obs_dim).map(|_| rng.random_range(-4.0..4.0)).collect();
        let p = param_tensors(&shape, &params, &Device::flex());
        let x = Tensor::<2>::from_data(TensorData::new(obs.clone(), [m, shape.obs_dim]), &Device::flex());
        let want: Vec<f32> = forward(&shape, &p, x).into_data().as_slice::<f32>().unwrap().to_vec();
        let got = hand_forward(&shape, &params, &obs, m);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-4 * (1.0 + w.abs()), "{shape:?}: {g} vs burn {w}");
        }
        // Every instruction set gives the same bits (the kernels' invariant).
        for isa in Isa::available() {
            let net = Net::new(isa, &shape, &params);
            let w = shape.act_dim + 1;
            let mut y = vec![0.0; m * w];
            super::reduce::for_each_tile(m, w, &mut y, usize::MAX, &|s, t, tape, rows| {
                net.forward(&obs[s * shape.obs_dim..(s + t) * shape.obs_dim], t, tape);
                rows.copy_from_slice(&tape.y[..t * w]);
            });
            assert!(y.iter().zip(&got).all(|(a, b)| a.to_bits() == b.to_bits()), "{isa:?} {shape:?}");
        }
    }
}
