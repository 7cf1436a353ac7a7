//! The paper's bottleneck adapter `X' = X + W_up·GELU(W_down·X)` (Eq. 1).

use burn::module::Module;
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::tensor::{Device, Tensor, activation};

/// Sizes of one adapter: token width `d` and bottleneck `k ≪ d`.
#[derive(Debug, Clone, Copy)]
pub struct AdapterConfig {
    /// Token width `d`.
    pub dim: usize,
    /// Bottleneck `k`.
    pub bottleneck: usize,
}

/// `X' = X + W_up·GELU(W_down·X)`; `down: [d → k]`, `up: [k → d]`, both with bias.
/// `W_up` (and its bias) start at zero, so an untrained adapter is the identity.
#[derive(Module, Debug)]
pub struct Adapter {
    /// `W_down`, `[d, k]` in burn layout.
    pub down: Linear,
    /// `W_up`, `[k, d]` in burn layout; zero-initialised.
    pub up: Linear,
}

impl AdapterConfig {
    /// Builds the adapter with zero weights (random values come from `depth::init`).
    pub fn init(&self, device: &Device) -> Adapter {
        let lin = |i, o| LinearConfig::new(i, o).with_initializer(Initializer::Zeros).init(device);
        Adapter { down: lin(self.dim, self.bottleneck), up: lin(self.bottleneck, self.dim) }
    }
}

impl Adapter {
    /// `x: [B, N, d] → [B, N, d]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let h = activation::gelu(self.down.forward(x.clone()));
        x + self.up.forward(h)
    }
}
