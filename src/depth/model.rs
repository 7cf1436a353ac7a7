//! DepthColNet / Depth Anything V2: `depth = DPT(CDEB(ViT_{layers}(x)))`.

use burn::module::Module;
use burn::tensor::{Device, Tensor};

use super::cdeb::{Cdeb, CdebConfig};
use super::config::DepthModelConfig;
use super::dpt::{DptHead, init_dpt};
use super::error::DepthError;
use super::init::{init_value, map_params, visit_params};
use super::paths::{TrainMode, is_trainable};
use super::vit::{DinoVit, init_vit};

/// The whole model. Parameter paths are the official checkpoint keys
/// (`pretrained.*`, `depth_head.*`) plus the extensions
/// (`pretrained.blocks.i.adapter_{attn,ffn}.*`, `cdeb.j.*`).
#[derive(Module, Debug)]
pub struct DepthAnything {
    /// The ViT encoder.
    pub pretrained: DinoVit,
    /// One CDEB per intermediate feature (empty when `cfg.cdeb` is false).
    pub cdeb: Vec<Cdeb>,
    /// The DPT decoder.
    pub depth_head: DptHead,
    /// The architecture this model was built from.
    #[module(skip)]
    pub cfg: DepthModelConfig,
}

/// Parameter counts of a model in a training mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ParamCount {
    /// All float parameters.
    pub total: usize,
    /// Those that train in the mode.
    pub trainable: usize,
}

impl DepthAnything {
    /// Builds the model of a validated `cfg` with seeded random weights
    /// ([`init_value`]); adapters and CDEB start as the identity.
    pub fn init(cfg: &DepthModelConfig, seed: u64, device: &Device) -> Result<Self, DepthError> {
        cfg.validate()?;
        let cdeb = if cfg.cdeb {
            (0..4).map(|_| CdebConfig { channels: cfg.embed_dim, hidden: cfg.cdeb_hidden() }.init(device)).collect()
        } else {
            Vec::new()
        };
        let m = Self { pretrained: init_vit(cfg, device), cdeb, depth_head: init_dpt(cfg, device), cfg: cfg.clone() };
        Ok(map_params(m, |key, shape| Some(init_value(cfg, seed, key, shape))))
    }

    /// `x: [B, 3, H, W]` (normalised, `H, W` multiples of the patch) → relative
    /// depth (disparity-like, larger = nearer) `[B, H, W]`, ≥ 0.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<3> {
        let (mut feats, h, w) = self.pretrained.intermediate_layers(x, &self.cfg.intermediate_layers);
        if !self.cdeb.is_empty() {
            feats = feats.into_iter().zip(&self.cdeb).map(|(f, c)| c.forward(f)).collect();
        }
        self.depth_head.forward(feats, h, w)
    }

    /// Marks each parameter as requiring gradients iff it trains in `mode`
    /// ([`is_trainable`]); on a device without autodiff this only records the flag.
    pub fn with_train_mode(self, mode: TrainMode) -> Self {
        let mut flags = Vec::new();
        visit_params(&self, false, &mut |key, _, _, _| flags.push(is_trainable(key, mode)));
        let mut i = 0;
        self.map(&mut FlagMapper { flags: &flags, i: &mut i })
    }

    /// Total and trainable parameter counts in `mode`.
    pub fn param_count(&self, mode: TrainMode) -> ParamCount {
        let mut c = ParamCount { total: 0, trainable: 0 };
        visit_params(self, false, &mut |key, shape, _, _| {
            let n: usize = shape.iter().product();
            c.total += n;
            if is_trainable(key, mode) {
                c.trainable += n;
            }
        });
        c
    }
}

struct FlagMapper<'a> {
    flags: &'a [bool],
    i: &'a mut usize,
}

impl burn::module::ModuleMapper for FlagMapper<'_> {
    fn map_float<const D: usize>(
        &mut self,
        param: burn::module::Param<Tensor<D>>,
    ) -> burn::module::Param<Tensor<D>> {
        let flag = self.flags[*self.i];
        *self.i += 1;
        param.set_require_grad(flag)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    fn input(b: usize, h: usize, w: usize, device: &Device) -> Tensor<4> {
        let n = b * 3 * h * w;
        let v: Vec<f32> = (0..n).map(|i| ((i * 7919 % 1000) as f32 / 500.0) - 1.0).collect();
        Tensor::from_data(TensorData::new(v, [b, 3, h, w]), device)
    }

    #[test]
    fn forward_shapes_and_nonnegative_output() {
        let device = Device::flex();
        let cfg = DepthModelConfig::tiny();
        let m = DepthAnything::init(&cfg, 1, &device).unwrap();
        let y = m.forward(input(2, 42, 56, &device));
        assert_eq!(y.dims(), [2, 42, 56]);
        let v = y.into_data().try_into_vec::<f32>().unwrap();
        assert!(v.iter().all(|x| x.is_finite() && *x >= 0.0));
        assert!(v.iter().any(|x| *x > 0.0), "output is all zero");
    }

    #[test]
    fn untrained_adapters_and_cdeb_are_the_identity() {
        let device = Device::flex();
        let mut base = DepthModelConfig::tiny();
        base.adapter_bottleneck = 0;
        base.cdeb = false;
        let mut ext = base.clone();
        ext.adapter_bottleneck = 4;
        ext.cdeb = true;
        let a = DepthAnything::init(&base, 3, &device).unwrap();
        let b = DepthAnything::init(&ext, 3, &device).unwrap();
        let x = input(1, 28, 28, &device);
        let ya = a.forward(x.clone()).into_data().try_into_vec::<f32>().unwrap();
        let yb = b.forward(x).into_data().try_into_vec::<f32>().unwrap();
        assert_eq!(ya, yb);
    }

    #[test]
    fn same_seed_same_weights_other_seed_other_weights() {
        let device = Device::flex();
        let cfg = DepthModelConfig::tiny();
        let x = input(1, 28, 28, &device);
        let run = |seed| DepthAnything::init(&cfg, seed, &device).unwrap().forward(x.clone()).into_data().try_into_vec::<f32>().unwrap();
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn extension_modes_train_adapters_cdeb_and_what_they_name_of_the_decoder() {
        let device = Device::flex();
        let cfg = DepthModelConfig::tiny();
        let m = DepthAnything::init(&cfg, 1, &device).unwrap();
        let full = m.param_count(TrainMode::Full);
        let adapt = m.param_count(TrainMode::ExtensionsDecoder);
        let paper = m.param_count(TrainMode::Extensions);
        let head = m.param_count(TrainMode::HeadOnly);
        assert_eq!(full.trainable, full.total);
        assert!(head.trainable < adapt.trainable && adapt.trainable < full.total);
        // The paper's set: adapters + CDEB + the output 1×1 conv (head_hidden → 1, with bias).
        // adapters: 2 per block × (d·k + k + k·d + d); CDEB: 4 × (9d + d + d² + d + d·h + h + h·d + d).
        let (d, k, h) = (cfg.embed_dim, cfg.adapter_bottleneck, cfg.cdeb_hidden());
        let adapters = cfg.depth * 2 * (d * k + k + k * d + d);
        let cdeb = 4 * (9 * d + d + d * d + d + d * h + h + h * d + d);
        assert_eq!(adapt.trainable - head.trainable, adapters + cdeb);
        assert_eq!(paper.trainable, adapters + cdeb + cfg.head_hidden + 1);
    }
}
