//! The DepthColNet architecture as one validated config (serde, TOML section `[model]`).

use serde::{Deserialize, Serialize};

use super::error::DepthError;

/// How the pretrained position-embedding grid is resized bicubically (A = −0.75,
/// half-pixel centres, borders clamped) to the input's patch grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PosResize {
    /// Official DINOv2 / Depth Anything: `scale_factor = (n + 0.1)/M`, so the
    /// source coordinate is `x = (i + ½)·M/(n + 0.1) − ½`.
    Offset,
    /// Hugging Face transformers: `size = n`, so `x = (i + ½)·M/n − ½`.
    Exact,
}

/// What the network's (non-negative) output means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum OutputKind {
    /// Depth in units of the training config's `depth_unit_mm` (our trained models).
    #[default]
    Depth,
    /// Affine-invariant inverse depth (Depth Anything's relative models).
    Disparity,
}

/// Architecture of a Depth Anything V2 model with the DepthColNet extensions.
///
/// Built only through [`DepthModelConfig::validate`] → [`crate::depth::DepthAnything::init`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthModelConfig {
    /// Token width `D` of the ViT.
    pub embed_dim: usize,
    /// Number of transformer blocks.
    pub depth: usize,
    /// Attention heads; `D` must be divisible by it.
    pub num_heads: usize,
    /// Hidden width of each block's FFN (DINOv2: `4·D`).
    pub ffn_dim: usize,
    /// Patch side in pixels (DINOv2: 14).
    pub patch_size: usize,
    /// Side `M` of the pretrained position-embedding grid (`M² + 1` positions; 37 for 518 px).
    pub pos_grid: usize,
    /// How the position embeddings are resized to the input grid.
    pub pos_resize: PosResize,
    /// LayerNorm ε (DINOv2: 1e-6).
    pub ln_eps: f64,
    /// Initial LayerScale γ (used only for random initialisation).
    pub layer_scale_init: f32,
    /// Indices of the four blocks whose (normed) outputs feed the decoder.
    pub intermediate_layers: [usize; 4],
    /// DPT fusion width (`features`; Hugging Face `fusion_hidden_size`).
    pub features: usize,
    /// DPT projection widths (`out_channels`; Hugging Face `neck_hidden_sizes`).
    pub out_channels: [usize; 4],
    /// Width of the last 3×3 head conv (Depth Anything: 32).
    pub head_hidden: usize,
    /// Bottleneck `k` of the adapters after attention and FFN of every block; 0 = no adapters.
    pub adapter_bottleneck: usize,
    /// CDEB on each intermediate feature map.
    pub cdeb: bool,
    /// Channel-attention reduction `r` of CDEB (hidden width `max(D/r, 1)`).
    pub cdeb_reduction: usize,
    /// Square input side in pixels used for training and default prediction
    /// (a multiple of `patch_size`).
    pub input_size: usize,
    /// Meaning of the output (depth for our models, disparity for imported ones).
    #[serde(default)]
    pub output: OutputKind,
}

impl DepthModelConfig {
    /// Depth Anything V2 ViT-S (the paper's scale): 384 dim, 12 blocks, 6 heads, 518 px,
    /// features 64, out channels [48, 96, 192, 384]; adapters k = 64 and CDEB on.
    pub fn vits() -> Self {
        Self {
            embed_dim: 384,
            depth: 12,
            num_heads: 6,
            ffn_dim: 1536,
            patch_size: 14,
            pos_grid: 37,
            pos_resize: PosResize::Offset,
            ln_eps: 1e-6,
            layer_scale_init: 1.0,
            intermediate_layers: [2, 5, 8, 11],
            features: 64,
            out_channels: [48, 96, 192, 384],
            head_hidden: 32,
            adapter_bottleneck: 64,
            cdeb: true,
            cdeb_reduction: 16,
            input_size: 518,
            output: OutputKind::Depth,
        }
    }

    /// The CPU config the navigation actors run: 128 dim, 4 blocks, 2 heads, 70 px
    /// (5×5 patches), features 32.
    pub fn cpu() -> Self {
        Self {
            embed_dim: 128,
            depth: 4,
            num_heads: 2,
            ffn_dim: 512,
            patch_size: 14,
            pos_grid: 5,
            pos_resize: PosResize::Offset,
            ln_eps: 1e-6,
            layer_scale_init: 1.0,
            intermediate_layers: [0, 1, 2, 3],
            features: 32,
            out_channels: [32, 64, 96, 128],
            head_hidden: 16,
            adapter_bottleneck: 16,
            cdeb: true,
            cdeb_reduction: 8,
            input_size: 70,
            output: OutputKind::Depth,
        }
    }

    /// A very small config for unit tests: 32 dim, 4 blocks, 28 px.
    pub fn tiny() -> Self {
        Self {
            embed_dim: 32,
            depth: 4,
            num_heads: 2,
            ffn_dim: 64,
            patch_size: 14,
            pos_grid: 2,
            pos_resize: PosResize::Offset,
            ln_eps: 1e-6,
            layer_scale_init: 1.0,
            intermediate_layers: [0, 1, 2, 3],
            features: 8,
            out_channels: [8, 8, 16, 16],
            head_hidden: 8,
            adapter_bottleneck: 4,
            cdeb: true,
            cdeb_reduction: 4,
            input_size: 28,
            output: OutputKind::Depth,
        }
    }

    /// The named preset (`vits`, `cpu`, `tiny`).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "vits" => Some(Self::vits()),
            "cpu" => Some(Self::cpu()),
            "tiny" => Some(Self::tiny()),
            _ => None,
        }
    }

    /// Head width `D / num_heads`.
    pub fn head_dim(&self) -> usize {
        self.embed_dim / self.num_heads
    }

    /// CDEB channel-attention hidden width `max(D / r, 1)`.
    pub fn cdeb_hidden(&self) -> usize {
        (self.embed_dim / self.cdeb_reduction.max(1)).max(1)
    }

    /// Multiply-adds of one frame's forward pass as the inference engine runs
    /// it (`src/depth/engine/`), with the last two head convs at
    /// `head_size × head_size`: the patch embedding, the blocks up to the last
    /// tapped one (the engine skips the rest), attention products
    /// (`2·T²·D` per block), adapters, CDEB (depthwise + pointwise), and the
    /// DPT decoder (the deepest fusion block has no skip unit). Not counted:
    /// LayerNorm, softmax, activations, bilinear resizes, the input resize.
    pub fn multiply_adds(&self, head_size: usize) -> u64 {
        let (d, f, c, k) = (self.embed_dim as u64, self.features as u64, self.out_channels.map(|x| x as u64), self.adapter_bottleneck as u64);
        let g = (self.input_size / self.patch_size) as u64;
        let p = self.patch_size as u64;
        let (hw, t) = (g * g, g * g + 1);
        let blocks = self.intermediate_layers.iter().copied().max().unwrap_or(0) as u64 + 1;
        let per_block = t * (4 * d * d + 2 * d * self.ffn_dim as u64) + 2 * t * t * d + 2 * t * 2 * d * k;
        let encoder = hw * d * 3 * p * p + blocks * per_block;
        let cdeb = if self.cdeb { 4 * (9 * hw * d + hw * d * d + 2 * d * self.cdeb_hidden() as u64) } else { 0 };
        let (l1, l2, l3, l4) = (4 * g, 2 * g, g, (g - 1) / 2 + 1);
        let conv3 = |side: u64, cin: u64, cout: u64| side * side * 9 * cin * cout;
        let reassemble = hw * d * c.iter().sum::<u64>()
            + l1 * l1 * c[0] * c[0]
            + l2 * l2 * c[1] * c[1]
            + conv3(l4, c[3], c[3])
            + [l1, l2, l3, l4].iter().zip(c).map(|(&side, cj)| conv3(side, cj, f)).sum::<u64>();
        let fusion = 2 * conv3(l4, f, f) + l3 * l3 * f * f
            + 4 * conv3(l3, f, f) + l2 * l2 * f * f
            + 4 * conv3(l2, f, f) + l1 * l1 * f * f
            + 4 * conv3(l1, f, f) + 4 * l1 * l1 * f * f;
        let hs = head_size as u64;
        let head = conv3(2 * l1, f, f / 2) + conv3(hs, f / 2, self.head_hidden as u64) + hs * hs * self.head_hidden as u64;
        encoder + cdeb + reassemble + fusion + head
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), DepthError> {
        let positive = [
            ("model.embed_dim", self.embed_dim),
            ("model.depth", self.depth),
            ("model.num_heads", self.num_heads),
            ("model.ffn_dim", self.ffn_dim),
            ("model.patch_size", self.patch_size),
            ("model.pos_grid", self.pos_grid),
            ("model.features", self.features),
            ("model.head_hidden", self.head_hidden),
            ("model.cdeb_reduction", self.cdeb_reduction),
            ("model.input_size", self.input_size),
        ];
        for (field, v) in positive {
            if v == 0 {
                return Err(DepthError::config(field, "must be > 0"));
            }
        }
        if self.embed_dim % self.num_heads != 0 {
            return Err(DepthError::config(
                "model.num_heads",
                format!("embed_dim {} is not divisible by num_heads {}", self.embed_dim, self.num_heads),
            ));
        }
        if !(self.ln_eps > 0.0 && self.ln_eps < 1.0) {
            return Err(DepthError::config("model.ln_eps", format!("must be in (0, 1), got {}", self.ln_eps)));
        }
        if !self.layer_scale_init.is_finite() {
            return Err(DepthError::config("model.layer_scale_init", "must be finite"));
        }
        let l = self.intermediate_layers;
        if l.iter().any(|&i| i >= self.depth) {
            return Err(DepthError::config(
                "model.intermediate_layers",
                format!("{l:?}: every index must be < depth {}", self.depth),
            ));
        }
        if l.windows(2).any(|w| w[0] >= w[1]) {
            return Err(DepthError::config("model.intermediate_layers", format!("{l:?}: must be strictly increasing")));
        }
        if self.out_channels.contains(&0) {
            return Err(DepthError::config("model.out_channels", "every width must be > 0"));
        }
        if self.input_size % self.patch_size != 0 {
            return Err(DepthError::config(
                "model.input_size",
                format!("{} is not a multiple of patch_size {}", self.input_size, self.patch_size),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid() {
        for p in ["vits", "cpu", "tiny"] {
            DepthModelConfig::preset(p).unwrap().validate().unwrap();
        }
    }

    #[test]
    fn multiply_adds_of_the_navigation_shape() {
        // configs/depth_c0_depthcolnet_nav.toml: 12 blocks (11 run), width 64, features 32.
        let mut c = DepthModelConfig::cpu();
        (c.embed_dim, c.depth, c.ffn_dim, c.intermediate_layers, c.out_channels) = (64, 12, 256, [2, 4, 7, 10], [32, 64, 64, 64]);
        // Counted layer by layer from src/depth/engine/{encoder,decoder}.rs, head 56
        // (the stride-2 conv maps 5 × 5 to 3 × 3).
        let enc = 25 * 64 * 588 + 11 * (26 * (4 * 64 * 64 + 2 * 64 * 256) + 2 * 26 * 26 * 64 + 2 * 26 * 2 * 64 * 16);
        let cdeb = 4 * (9 * 25 * 64 + 25 * 64 * 64 + 2 * 64 * 8);
        let reassemble = 25 * 64 * 224 + 400 * 32 * 32 + 100 * 64 * 64 + 9 * 9 * 64 * 64 + 9 * (400 * 32 * 32 + 100 * 64 * 32 + 25 * 64 * 32 + 9 * 64 * 32);
        let fusion = 9 * 32 * 32 * (2 * 9 + 4 * 25 + 4 * 100 + 4 * 400) + 32 * 32 * (25 + 100 + 400 + 1600);
        let head = 1600 * 9 * 32 * 16 + 56 * 56 * 9 * 16 * 16 + 56 * 56 * 16;
        assert_eq!(c.multiply_adds(56), (enc + cdeb + reassemble + fusion + head) as u64);
        // Halving every decoder width quarters its convs: less than half the total is left.
        let mut half = c.clone();
        (half.features, half.out_channels, half.head_hidden) = (16, [16, 32, 32, 32], 8);
        assert!(half.multiply_adds(56) < c.multiply_adds(56) / 2);
        // The head size only moves the last two convs.
        assert_eq!(c.multiply_adds(56) - c.multiply_adds(40), (56 * 56 - 40 * 40) * (9 * 16 * 16 + 16));
    }

    #[test]
    fn errors_name_the_field() {
        let mut c = DepthModelConfig::tiny();
        c.num_heads = 3;
        assert!(c.validate().unwrap_err().to_string().contains("model.num_heads"));
        let mut c = DepthModelConfig::tiny();
        c.intermediate_layers = [0, 1, 2, 9];
        assert!(c.validate().unwrap_err().to_string().contains("model.intermediate_layers"));
        let mut c = DepthModelConfig::tiny();
        c.input_size = 30;
        assert!(c.validate().unwrap_err().to_string().contains("model.input_size"));
    }

    #[test]
    fn toml_round_trip_and_unknown_fields_rejected() {
        let c = DepthModelConfig::cpu();
        let s = toml::to_string(&c).unwrap();
        assert_eq!(toml::from_str::<DepthModelConfig>(&s).unwrap(), c);
        let bad = format!("{s}\nbogus = 1\n");
        assert!(toml::from_str::<DepthModelConfig>(&bad).unwrap_err().to_string().contains("bogus"));
    }
}
