//! Walking parameters by path, and the seeded random initialisation.
//!
//! [`map_params`] and [`visit_params`] give every float parameter's official key
//! (see [`super::paths::official_key`]) and shape in burn layout; the
//! initialiser draws each tensor from its own ChaCha8 stream keyed by that name,
//! so values do not depend on traversal order.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::DepthModelConfig;
use super::paths::official_key;

struct PathMapper<F> {
    path: Vec<String>,
    f: F,
}

impl<F: FnMut(&str, &[usize]) -> Option<Vec<f32>>> ModuleMapper for PathMapper<F> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let key = official_key(&self.path.join("."));
        let shape = param.lazy_shape().to_vec();
        match (self.f)(&key, &shape) {
            None => param,
            Some(values) => {
                assert_eq!(values.len(), shape.iter().product::<usize>(), "{key}: value count");
                let device = param.lazy_device();
                let req = param.is_require_grad();
                let t = Tensor::<D>::from_data(TensorData::new(values, shape), &device).set_require_grad(req);
                Param::initialized(param.id, t)
            }
        }
    }
}

/// Rewrites every float parameter for which `f(key, burn_shape)` returns
/// `Some(values)` (row-major, burn layout); `None` keeps it.
pub fn map_params<M: Module>(module: M, f: impl FnMut(&str, &[usize]) -> Option<Vec<f32>>) -> M {
    let mut mapper = PathMapper { path: Vec::new(), f };
    module.map(&mut mapper)
}

struct PathVisitor<'a> {
    path: Vec<String>,
    f: &'a mut dyn FnMut(&str, &[usize], bool, Option<Vec<f32>>),
    with_values: bool,
}

impl ModuleVisitor for PathVisitor<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let key = official_key(&self.path.join("."));
        let shape = param.lazy_shape().to_vec();
        let values = self.with_values.then(|| {
            let data = param.val().into_data().convert::<f32>();
            data.try_to_vec::<f32>().expect("f32 parameter")
        });
        (self.f)(&key, &shape, param.is_require_grad(), values);
    }
}

/// Calls `f(key, burn_shape, requires_grad, values)` for every float parameter;
/// `values` is read back only when `with_values`.
pub fn visit_params<M: Module>(
    module: &M,
    with_values: bool,
    f: &mut dyn FnMut(&str, &[usize], bool, Option<Vec<f32>>),
) {
    let mut v = PathVisitor { path: Vec::new(), f, with_values };
    module.visit(&mut v);
}

/// FNV-1a of a key: the ChaCha8 stream of that parameter.
fn stream_of(key: &str) -> u64 {
    key.bytes().fold(0xcbf29ce484222325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100000001b3))
}

/// Normal(0, σ²) truncated to ±2σ (timm `trunc_normal_`), by rejection.
fn trunc_normal(rng: &mut ChaCha8Rng, std: f32) -> f32 {
    loop {
        let (u1, u2): (f32, f32) = (rng.random::<f32>().max(1e-12), rng.random::<f32>());
        let z = (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos();
        if z.abs() <= 2.0 {
            return z * std;
        }
    }
}

/// The initial value of the parameter `key` with burn shape `shape`:
/// 1. LayerNorm weight 1, every bias 0 but the last conv's (1, so the final ReLU starts active), LayerScale `γ = layer_scale_init`;
/// 2. `W_up` of each adapter and the CDEB pointwise conv 0 (identity at start);
/// 3. Linear weights, class token and position embeddings trunc-normal(σ = 0.02);
/// 4. conv weights U(±1/√fan_in) (PyTorch's default), fan_in = `shape[1]·k²`.
pub fn init_value(cfg: &DepthModelConfig, seed: u64, key: &str, shape: &[usize]) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream_of(key));
    let is_norm = key.contains(".norm1.") || key.contains(".norm2.") || key.starts_with("pretrained.norm.");
    if key == "depth_head.scratch.output_conv2.2.bias" {
        // Keeps the final ReLU active everywhere at the start of training.
        return vec![1.0; n];
    }
    if key.ends_with(".bias") {
        return vec![0.0; n];
    }
    if is_norm {
        return vec![1.0; n];
    }
    if key.ends_with("ls1.gamma") || key.ends_with("ls2.gamma") {
        return vec![cfg.layer_scale_init; n];
    }
    if (key.contains(".adapter_") && key.contains(".up.")) || (key.starts_with("cdeb.") && key.contains(".pw.")) {
        return vec![0.0; n];
    }
    if key.ends_with("mask_token") {
        return vec![0.0; n];
    }
    if shape.len() == 4 {
        let fan_in = (shape[1] * shape[2] * shape[3]).max(1) as f32;
        let bound = 1.0 / fan_in.sqrt();
        return (0..n).map(|_| rng.random_range(-bound..bound)).collect();
    }
    (0..n).map(|_| trunc_normal(&mut rng, 0.02)).collect()
}
