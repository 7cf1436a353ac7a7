//! Colon Depth Enhancement Block (CDEB): `Y = X + CA(PW(DW(X)))`, a 3×3
//! depthwise + 1×1 pointwise convolution followed by channel attention, with a
//! residual connection, on each intermediate feature map fed to the decoder.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Initializer, Linear, LinearConfig, PaddingConfig2d};
use burn::tensor::{Device, Tensor, activation};

/// Sizes of one CDEB: channels `C` and channel-attention hidden width `C/r`.
#[derive(Debug, Clone, Copy)]
pub struct CdebConfig {
    /// Channels `C` (the ViT width `D`).
    pub channels: usize,
    /// Channel-attention hidden width.
    pub hidden: usize,
}

/// CDEB on `[B, C, h, w]`:
/// 1. `U = PW(DW(X))`: 3×3 depthwise conv (groups = C) then 1×1 pointwise conv;
/// 2. channel attention `s = σ(W₂·ReLU(W₁·avgpool(U)))`, `s: [B, C]`;
/// 3. `Y = X + s ⊙ U`.
///
/// The pointwise conv starts at zero, so an untrained CDEB is the identity.
#[derive(Module, Debug)]
pub struct Cdeb {
    /// Depthwise 3×3, weight `[C, 1, 3, 3]`.
    pub dw: Conv2d,
    /// Pointwise 1×1, weight `[C, C, 1, 1]`; zero-initialised.
    pub pw: Conv2d,
    /// Channel-attention squeeze `[C, C/r]`.
    pub ca_fc1: Linear,
    /// Channel-attention excite `[C/r, C]`.
    pub ca_fc2: Linear,
}

impl CdebConfig {
    /// Builds the block with zero weights (random values come from `depth::init`).
    pub fn init(&self, device: &Device) -> Cdeb {
        let c = self.channels;
        let lin = |i, o| LinearConfig::new(i, o).with_initializer(Initializer::Zeros).init(device);
        Cdeb {
            dw: Conv2dConfig::new([c, c], [3, 3])
                .with_groups(c)
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .with_initializer(Initializer::Zeros)
                .init(device),
            pw: Conv2dConfig::new([c, c], [1, 1]).with_initializer(Initializer::Zeros).init(device),
            ca_fc1: lin(c, self.hidden),
            ca_fc2: lin(self.hidden, c),
        }
    }
}

impl Cdeb {
    /// `x: [B, C, h, w] → [B, C, h, w]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [b, c, _, _] = x.dims();
        let u = self.pw.forward(self.dw.forward(x.clone()));
        let pooled = u.clone().mean_dim(3).mean_dim(2).reshape([b, c]);
        let s = activation::sigmoid(self.ca_fc2.forward(activation::relu(self.ca_fc1.forward(pooled))));
        x + u * s.reshape([b, c, 1, 1])
    }
}
