//! Tests of the hand-written gradients (`mlp` + `loss` + `reduce`) against the
//! reference: the same losses in burn tensors, differentiated by burn's autodiff
//! (`burn_path`, the learner's implementation before the hand-written one).
//!
//! Tolerance: every gradient element within `2·10⁻⁴·max_j |g_j| + 10⁻³·|g_i|` of
//! burn's (f32 sums in another order, `exp` within 2 ulp of burn's), every
//! diagnostic sum within `10⁻⁴` per row, relative.

use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::burn_path::{BurnGradients, GRAD_CHUNK};
use super::config::{Activation, PpoConfig};
use super::kernels::Isa;
use super::learner::ppo_gradient;
use super::loss::{LossSums, PpoRows, bc_tile};
use super::mlp::Net;
use super::network::{NetShape, forward, param_tensors};
use super::reduce::{Partial, leaf_rows, sum_over_rows};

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

impl Batch {
    fn rows(&self) -> PpoRows<'_> {
        PpoRows {
            actions: &self.actions,
            log_probs: &self.log_probs,
            neg_advantages: &self.neg_advantages,
            returns: &self.returns,
            values: &self.values,
            mus: &self.mus,
            log_stds: &self.log_stds,
        }
    }
}

/// burn's gradient of the PPO minibatch loss (incl. entropy) and its diagnostic sums.
fn burn_ppo(shape: &NetShape, params: &[f32], cfg: &PpoConfig, b: &Batch) -> Partial {
    BurnGradients::default().ppo(shape, params, cfg, &b.obs, &b.rows(), b.m)
}

/// The hand-written gradient of the same loss (the learner's `step` without the optimiser).
fn hand_ppo(isa: Isa, shape: &NetShape, params: &[f32], cfg: &PpoConfig, b: &Batch) -> Partial {
    ppo_gradient(&Net::with_backward(isa, shape, params), cfg, &b.obs, &b.rows(), b.m)
}

/// `|hand − burn| ≤ 1e-4·(1 + |burn|)` for every diagnostic sum (per row: the sums
/// grow with `m`), and the clipped-row counts within one row (a ratio within float
/// noise of `1 ± ε`).
fn assert_sums_close(hand: &LossSums, burn: &LossSums, m: usize, what: &str) {
    let mf = m as f64;
    for (name, h, r) in [
        ("pg", hand.pg, burn.pg),
        ("v", hand.v, burn.v),
        ("bounds", hand.bounds, burn.bounds),
        ("kl", hand.kl, burn.kl),
        ("approx_kl", hand.approx_kl, burn.approx_kl),
        ("bc", hand.bc, burn.bc),
    ] {
        assert!(((h - r) / mf).abs() <= 1e-4 * (1.0 + (r / mf).abs()), "{what}: sums.{name} = {h}, burn {r}");
    }
    assert!((hand.clipped - burn.clipped).abs() <= 1.0, "{what}: clipped rows {} vs burn {}", hand.clipped, burn.clipped);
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
    // Every term on (clipped value loss, entropy, a strong bounds loss), then the
    // unclipped value loss without entropy.
    let cfgs = [
        PpoConfig { entropy_coef: 0.01, bounds_loss_coef: 0.5, ..PpoConfig::default() },
        PpoConfig { clip_value: false, entropy_coef: 0.0, bounds_loss_coef: 0.5, ..PpoConfig::default() },
    ];
    for (k, shape) in shapes().into_iter().enumerate() {
        let mut params = shape.init_params(0.2, &mut ChaCha8Rng::seed_from_u64(k as u64));
        // Non-zero biases and a large head so that |μ| > 1.1 (bounds loss) occurs.
        for s in shape.param_specs() {
            if s.name.ends_with(".bias") {
                let mut rng = ChaCha8Rng::seed_from_u64(100 + k as u64);
                params[s.range()].iter_mut().for_each(|b| *b = rng.random_range(-0.5..0.5));
            }
            // The first mean's bias at the bounds loss's kink (|μ| = 1.1): about
            // half the rows lie beyond it, so every shape's largest minibatch
            // exercises the bounds term on both sides of the kink.
            if s.name == "head.bias" {
                params[s.range()][0] = 1.1;
            }
        }
        // 2500 rows: burn in two chunks, the hand-written sum over several leaves.
        let sizes: &[usize] = if k == 0 { &[1, 37, 300, 2500] } else { &[1, 37, 300] };
        assert!(2500 > GRAD_CHUNK && 2500 > leaf_rows(2500));
        for &m in sizes {
            let b = Batch::new(&shape, &params, m, 7 + m as u64);
            for (c, cfg) in cfgs.iter().enumerate() {
                let want = burn_ppo(&shape, &params, cfg, &b);
                // The coverage guard: each shape's largest minibatch reaches |μ| > 1.1.
                assert!(want.sums.bounds > 0.0 || m != *sizes.last().unwrap(), "{shape:?} m={m}: the bounds term is exercised");
                for isa in Isa::available() {
                    let what = format!("{shape:?} m={m} cfg {c} {isa:?}");
                    let got = hand_ppo(isa, &shape, &params, cfg, &b);
                    assert_close(&got.grads, &want.grads, &what);
                    assert_sums_close(&got.sums, &want.sums, m, &what);
                }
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
    let want = BurnGradients::default().bc(&shape, &params, &obs, &targets, m, coef);
    for isa in Isa::available() {
        let net = Net::with_backward(isa, &shape, &params);
        let got = sum_over_rows(m, params.len(), &|s, t, tape, part| {
            let xs = &obs[s * 4..(s + t) * 4];
            net.forward(xs, t, tape);
            bc_tile(isa, &tape.y, &mut tape.dy, &targets, 3, coef / m as f32, s, t, &mut part.sums);
            net.backward(xs, t, tape, &mut part.grads);
        });
        assert_close(&got.grads, &want.grads, &format!("bc {isa:?}"));
        assert_sums_close(&got.sums, &want.sums, m, &format!("bc {isa:?}"));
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
