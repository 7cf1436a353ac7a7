//! Parameter paths: how a burn parameter path (`pretrained.blocks.0.norm1.gamma`)
//! maps to its official Depth Anything V2 key (`pretrained.blocks.0.norm1.weight`)
//! and to the Hugging Face `DepthAnythingForDepthEstimation` key(s), which parts
//! are the DepthColNet extensions, and which parts train in each mode.

use serde::{Deserialize, Serialize};

/// Official key of a burn parameter path: LayerNorm `gamma`/`beta` → `weight`/`bias`,
/// `resize_layers.{up4, up2, down2}` → `resize_layers.{0, 1, 3}`,
/// `output_conv2_{0,2}` → `output_conv2.{0,2}`, `res_conf_unit{1,2}` → `resConfUnit{1,2}`.
/// Other segments are kept.
pub fn official_key(path: &str) -> String {
    let segs: Vec<&str> = path.split('.').collect();
    let mut out: Vec<String> = Vec::with_capacity(segs.len());
    for (i, s) in segs.iter().enumerate() {
        let parent = if i > 0 { segs[i - 1] } else { "" };
        let is_norm = matches!(parent, "norm" | "norm1" | "norm2");
        let mapped = match *s {
            "gamma" if is_norm => "weight".to_string(),
            "beta" if is_norm => "bias".to_string(),
            "up4" if parent == "resize_layers" => "0".to_string(),
            "up2" if parent == "resize_layers" => "1".to_string(),
            "down2" if parent == "resize_layers" => "3".to_string(),
            "output_conv2_0" => "output_conv2.0".to_string(),
            "output_conv2_2" => "output_conv2.2".to_string(),
            "res_conf_unit1" => "resConfUnit1".to_string(),
            "res_conf_unit2" => "resConfUnit2".to_string(),
            other => other.to_string(),
        };
        out.push(mapped);
    }
    out.join(".")
}

/// Whether an official key belongs to a DepthColNet extension (adapters, CDEB),
/// which base Depth Anything checkpoints do not contain.
pub fn is_extension(key: &str) -> bool {
    key.contains(".adapter_") || key.starts_with("cdeb.")
}

/// Whether a parameter of rank `rank` at `key` is a Linear weight, stored
/// `[out, in]` in PyTorch files and `[in, out]` in burn.
pub fn is_linear_weight(key: &str, rank: usize) -> bool {
    rank == 2 && key.ends_with(".weight")
}

/// How the Hugging Face checkpoint stores one official tensor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HfSource {
    /// One tensor under this key.
    Key(String),
    /// Concatenation along dim 0 of these keys (`qkv` = `[query; key; value]`).
    Concat(Vec<String>),
}

/// The Hugging Face source of an official key, or `None` when the key has no
/// Hugging Face counterpart (only the DepthColNet extensions, which keep their names).
pub fn hf_source(key: &str) -> Option<HfSource> {
    if is_extension(key) {
        return Some(HfSource::Key(key.to_string()));
    }
    let k = |s: String| Some(HfSource::Key(s));
    if let Some(rest) = key.strip_prefix("pretrained.") {
        return match rest {
            "cls_token" => k("backbone.embeddings.cls_token".into()),
            "mask_token" => k("backbone.embeddings.mask_token".into()),
            "pos_embed" => k("backbone.embeddings.position_embeddings".into()),
            "norm.weight" => k("backbone.layernorm.weight".into()),
            "norm.bias" => k("backbone.layernorm.bias".into()),
            _ => {
                if let Some(p) = rest.strip_prefix("patch_embed.proj.") {
                    return k(format!("backbone.embeddings.patch_embeddings.projection.{p}"));
                }
                let rest = rest.strip_prefix("blocks.")?;
                let (i, tail) = rest.split_once('.')?;
                let pre = format!("backbone.encoder.layer.{i}");
                match tail {
                    "attn.qkv.weight" | "attn.qkv.bias" => {
                        let p = tail.rsplit('.').next()?;
                        Some(HfSource::Concat(
                            ["query", "key", "value"].iter().map(|q| format!("{pre}.attention.attention.{q}.{p}")).collect(),
                        ))
                    }
                    "ls1.gamma" => k(format!("{pre}.layer_scale1.lambda1")),
                    "ls2.gamma" => k(format!("{pre}.layer_scale2.lambda1")),
                    t => {
                        if let Some(p) = t.strip_prefix("attn.proj.") {
                            k(format!("{pre}.attention.output.dense.{p}"))
                        } else if t.starts_with("norm1.") || t.starts_with("norm2.") || t.starts_with("mlp.") {
                            k(format!("{pre}.{t}"))
                        } else {
                            None
                        }
                    }
                }
            }
        };
    }
    let rest = key.strip_prefix("depth_head.")?;
    if let Some(t) = rest.strip_prefix("projects.") {
        let (i, p) = t.split_once('.')?;
        return k(format!("neck.reassemble_stage.layers.{i}.projection.{p}"));
    }
    if let Some(t) = rest.strip_prefix("resize_layers.") {
        let (i, p) = t.split_once('.')?;
        return k(format!("neck.reassemble_stage.layers.{i}.resize.{p}"));
    }
    let t = rest.strip_prefix("scratch.")?;
    for n in 1..=4 {
        if let Some(p) = t.strip_prefix(&format!("layer{n}_rn.")) {
            return k(format!("neck.convs.{}.{p}", n - 1));
        }
        if let Some(p) = t.strip_prefix(&format!("refinenet{n}.")) {
            let pre = format!("neck.fusion_stage.layers.{}", 4 - n);
            let p = p
                .replace("out_conv", "projection")
                .replace("resConfUnit1", "residual_layer1")
                .replace("resConfUnit2", "residual_layer2")
                .replace("conv1", "convolution1")
                .replace("conv2", "convolution2");
            return k(format!("{pre}.{p}"));
        }
    }
    if let Some(p) = t.strip_prefix("output_conv1.") {
        return k(format!("head.conv1.{p}"));
    }
    if let Some(p) = t.strip_prefix("output_conv2.0.") {
        return k(format!("head.conv2.{p}"));
    }
    if let Some(p) = t.strip_prefix("output_conv2.2.") {
        return k(format!("head.conv3.{p}"));
    }
    None
}

/// Which parameters train.
///
/// The paper's DepthColNet (its Eq. for the bottleneck adapter: "only
/// W_up and W_down are updated … all pretrained parameters remain frozen")
/// is [`TrainMode::Extensions`]: the adapters and CDEB (new modules, so they
/// train too) and nothing else of the foundation, except the head's last
/// 1 × 1 convolution ([`is_output_conv`]), 33 parameters that map the frozen
/// decoder's features to the target domain's depth scale (the foundation is
/// trained on other colons with another depth range; SILog with λ < 1 is not
/// scale invariant).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrainMode {
    /// Everything (full fine-tuning, or pretraining the foundation).
    Full,
    /// DepthColNet as the paper: the foundation frozen; the adapters, CDEB
    /// and the output 1 × 1 conv train.
    Extensions,
    /// Ours, not the paper's: adapters, CDEB and the whole DPT decoder train
    /// (the pre-issue-13 `adapt` mode).
    ExtensionsDecoder,
    /// Only the decoder (the zero-shot base with a re-fitted DPT head).
    HeadOnly,
}

impl TrainMode {
    /// The config names, in declaration order.
    pub const NAMES: [&'static str; 4] = ["full", "extensions", "extensions_decoder", "head_only"];
}

impl<'de> Deserialize<'de> for TrainMode {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        match s.as_str() {
            "full" => Ok(Self::Full),
            "extensions" => Ok(Self::Extensions),
            "extensions_decoder" => Ok(Self::ExtensionsDecoder),
            "head_only" => Ok(Self::HeadOnly),
            "adapt" => Err(serde::de::Error::custom(
                "`adapt` was split: \"extensions\" trains only the adapters and CDEB (the paper's DepthColNet), \"extensions_decoder\" also the DPT decoder (the old `adapt`)",
            )),
            other => Err(serde::de::Error::custom(format!("unknown mode `{other}`, expected one of {}", Self::NAMES.join(", ")))),
        }
    }
}

/// Whether `key` is the DPT head's last 1 × 1 convolution (to one channel).
pub fn is_output_conv(key: &str) -> bool {
    key.starts_with("depth_head.scratch.output_conv2.2.")
}

/// Whether the parameter with official key `key` trains in `mode`.
pub fn is_trainable(key: &str, mode: TrainMode) -> bool {
    match mode {
        TrainMode::Full => true,
        TrainMode::Extensions => is_extension(key) || is_output_conv(key),
        TrainMode::ExtensionsDecoder => is_extension(key) || key.starts_with("depth_head."),
        TrainMode::HeadOnly => key.starts_with("depth_head."),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn official_keys_rename_norms_resize_and_output_convs() {
        assert_eq!(official_key("pretrained.blocks.3.norm1.gamma"), "pretrained.blocks.3.norm1.weight");
        assert_eq!(official_key("pretrained.norm.beta"), "pretrained.norm.bias");
        assert_eq!(official_key("pretrained.blocks.3.ls1.gamma"), "pretrained.blocks.3.ls1.gamma");
        assert_eq!(official_key("depth_head.resize_layers.down2.weight"), "depth_head.resize_layers.3.weight");
        assert_eq!(official_key("depth_head.scratch.output_conv2_2.bias"), "depth_head.scratch.output_conv2.2.bias");
        assert_eq!(
            official_key("depth_head.scratch.refinenet2.res_conf_unit1.conv2.weight"),
            "depth_head.scratch.refinenet2.resConfUnit1.conv2.weight"
        );
    }

    #[test]
    fn hf_names_follow_transformers() {
        let k = |s: &str| match hf_source(s) {
            Some(HfSource::Key(k)) => k,
            other => panic!("{s}: {other:?}"),
        };
        assert_eq!(k("depth_head.scratch.refinenet4.resConfUnit2.conv1.weight"), "neck.fusion_stage.layers.0.residual_layer2.convolution1.weight");
        assert_eq!(k("depth_head.scratch.refinenet1.out_conv.bias"), "neck.fusion_stage.layers.3.projection.bias");
        assert_eq!(k("depth_head.scratch.layer3_rn.weight"), "neck.convs.2.weight");
        assert_eq!(k("pretrained.blocks.1.ls2.gamma"), "backbone.encoder.layer.1.layer_scale2.lambda1");
        assert_eq!(k("depth_head.scratch.output_conv2.2.weight"), "head.conv3.weight");
        assert!(matches!(hf_source("pretrained.blocks.0.attn.qkv.bias"), Some(HfSource::Concat(v)) if v.len() == 3));
        assert_eq!(hf_source("pretrained.bogus"), None);
    }

    #[test]
    fn extension_modes_freeze_the_foundation() {
        for m in [TrainMode::Extensions, TrainMode::ExtensionsDecoder] {
            assert!(!is_trainable("pretrained.blocks.0.attn.qkv.weight", m));
            assert!(is_trainable("pretrained.blocks.0.adapter_attn.up.weight", m));
            assert!(is_trainable("cdeb.2.pw.weight", m));
            assert!(is_trainable("depth_head.scratch.output_conv2.2.weight", m));
        }
        assert!(!is_trainable("depth_head.projects.0.weight", TrainMode::Extensions));
        assert!(!is_trainable("depth_head.scratch.output_conv2.0.weight", TrainMode::Extensions));
        assert!(is_trainable("depth_head.projects.0.weight", TrainMode::ExtensionsDecoder));
        assert!(!is_trainable("cdeb.2.pw.weight", TrainMode::HeadOnly));
    }

    #[test]
    fn the_old_adapt_mode_is_refused_with_its_new_names() {
        #[derive(Deserialize)]
        struct T {
            #[allow(dead_code)]
            mode: TrainMode,
        }
        let e = toml::from_str::<T>("mode = \"adapt\"").err().unwrap().to_string();
        assert!(e.contains("extensions_decoder") && e.contains("paper"), "{e}");
        let e = toml::from_str::<T>("mode = \"bogus\"").err().unwrap().to_string();
        assert!(e.contains("unknown mode `bogus`"), "{e}");
        for (i, n) in TrainMode::NAMES.iter().enumerate() {
            let t: T = toml::from_str(&format!("mode = \"{n}\"")).unwrap();
            assert_eq!(serde_json::to_value(t.mode).unwrap(), *n, "{i}");
        }
    }
}
