//! Weight files: safetensors reading/writing, and loading Depth Anything V2
//! checkpoints with official (`pretrained.*`, `depth_head.*`) or Hugging Face
//! (`backbone.*`, `neck.*`, `head.*`) key names into [`DepthAnything`], with one
//! error that names every missing, unexpected or mis-shaped tensor.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use burn::tensor::Device;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde_json::Value;

use super::config::{DepthModelConfig, OutputKind, PosResize};
use super::error::DepthError;
use super::init::{map_params, visit_params};
use super::model::DepthAnything;
use super::paths::{HfSource, hf_source, is_extension, is_linear_weight};

/// safetensors metadata key holding our [`DepthModelConfig`] as JSON.
pub const CONFIG_META_KEY: &str = "colonav.depth.config";

/// Tensors by name: `(shape, row-major f32 values)`, PyTorch layout.
pub type Tensors = BTreeMap<String, (Vec<usize>, Vec<f32>)>;

/// The content of a safetensors file.
#[derive(Debug, Clone, Default)]
pub struct WeightFile {
    /// Tensors, converted to f32.
    pub tensors: Tensors,
    /// The `__metadata__` string map.
    pub metadata: HashMap<String, String>,
}

/// Key naming of a checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyScheme {
    /// Official Depth Anything V2 / ours: `pretrained.*`, `depth_head.*`.
    Official,
    /// Hugging Face `DepthAnythingForDepthEstimation`: `backbone.*`, `neck.*`, `head.*`.
    HuggingFace,
}

fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) as u32) << 31;
    let exp = ((h >> 10) & 0x1f) as u32;
    let frac = (h & 0x3ff) as u32;
    let bits = match (exp, frac) {
        (0, 0) => sign,
        (0, f) => {
            // Subnormal: normalise.
            let mut e = 127 - 15 + 1;
            let mut f = f;
            while f & 0x400 == 0 {
                f <<= 1;
                e -= 1;
            }
            sign | (e << 23) | ((f & 0x3ff) << 13)
        }
        (0x1f, f) => sign | 0x7f80_0000 | (f << 13),
        (e, f) => sign | ((e + 127 - 15) << 23) | (f << 13),
    };
    f32::from_bits(bits)
}

/// Reads a safetensors file (F32, F16, BF16 or F64 tensors, converted to f32).
pub fn read_safetensors(path: &Path) -> Result<WeightFile, DepthError> {
    let bytes = std::fs::read(path).map_err(|e| DepthError::io(path, e))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| DepthError::format(path, format!("not a safetensors file: {e}")))?;
    let (_, meta) = SafeTensors::read_metadata(&bytes)
        .map_err(|e| DepthError::format(path, format!("not a safetensors file: {e}")))?;
    let mut tensors = Tensors::new();
    for (name, view) in st.iter() {
        let d = view.data();
        let values: Vec<f32> = match view.dtype() {
            Dtype::F32 => d.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
            Dtype::F16 => d.chunks_exact(2).map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]]))).collect(),
            Dtype::BF16 => d.chunks_exact(2).map(|c| f32::from_bits((u16::from_le_bytes([c[0], c[1]]) as u32) << 16)).collect(),
            Dtype::F64 => d.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")) as f32).collect(),
            other => return Err(DepthError::format(path, format!("tensor `{name}`: unsupported dtype {other:?}"))),
        };
        tensors.insert(name.to_string(), (view.shape().to_vec(), values));
    }
    Ok(WeightFile { tensors, metadata: meta.metadata().clone().unwrap_or_default() })
}

/// Serialises tensors (as F32) and metadata to safetensors bytes.
pub fn encode_safetensors(tensors: &Tensors, metadata: &HashMap<String, String>) -> Vec<u8> {
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(k, (s, v))| (k.clone(), s.clone(), v.iter().flat_map(|x| x.to_le_bytes()).collect()))
        .collect();
    let views: Vec<(String, TensorView<'_>)> = bytes
        .iter()
        .map(|(k, s, b)| (k.clone(), TensorView::new(Dtype::F32, s.clone(), b).expect("consistent f32 view")))
        .collect();
    let meta = (!metadata.is_empty()).then(|| metadata.clone());
    safetensors::tensor::serialize(views, meta).expect("serialisable tensors")
}

/// Which naming a set of keys uses: Hugging Face iff any key starts with `backbone.`.
pub fn detect_scheme(tensors: &Tensors) -> KeyScheme {
    if tensors.keys().any(|k| k.starts_with("backbone.")) { KeyScheme::HuggingFace } else { KeyScheme::Official }
}

/// Every parameter of `model` under its official key, PyTorch layout (Linear
/// weights transposed back to `[out, in]`).
pub fn export_tensors(model: &DepthAnything) -> Tensors {
    let mut out = Tensors::new();
    visit_params(model, true, &mut |key, shape, _, values| {
        let v = values.expect("values requested");
        let (shape, v) = if is_linear_weight(key, shape.len()) {
            ([shape[1], shape[0]].to_vec(), transpose(&v, shape[0], shape[1]))
        } else {
            (shape.to_vec(), v)
        };
        out.insert(key.to_string(), (shape, v));
    });
    out
}

/// Row-major `[r, c]` → `[c, r]`.
fn transpose(v: &[f32], r: usize, c: usize) -> Vec<f32> {
    let mut o = vec![0.0; v.len()];
    for i in 0..r {
        for j in 0..c {
            o[j * r + i] = v[i * c + j];
        }
    }
    o
}

fn summarise<T: std::fmt::Display>(what: &str, items: &[T]) -> Option<String> {
    if items.is_empty() {
        return None;
    }
    let shown: Vec<String> = items.iter().take(8).map(|s| s.to_string()).collect();
    let more = if items.len() > 8 { format!(", … {} more", items.len() - 8) } else { String::new() };
    Some(format!("{} {what}: {}{more}", items.len(), shown.join(", ")))
}

/// Loads `tensors` (named by `scheme`) into `model`. Every model parameter must
/// be present with its shape, and every tensor must be used; the DepthColNet
/// extensions may be absent when `allow_missing_extensions` (base checkpoints),
/// and then keep their identity initialisation. `path` names the file in errors.
pub fn load_tensors(
    model: DepthAnything,
    tensors: &Tensors,
    scheme: KeyScheme,
    allow_missing_extensions: bool,
    path: &Path,
) -> Result<DepthAnything, DepthError> {
    let (model, m) = match_tensors(model, tensors, scheme, allow_missing_extensions);
    let unexpected: Vec<&String> = m.unused.iter().collect();
    let missing: Vec<&String> = m.missing.iter().map(|(_, file_key)| file_key).collect();
    let misshaped: Vec<String> = m.misshaped.iter().map(|(_, message, _)| message.clone()).collect();
    let parts: Vec<String> = [
        summarise("missing", &missing),
        summarise("unexpected", &unexpected),
        summarise("mis-shaped", &misshaped),
    ]
    .into_iter()
    .flatten()
    .collect();
    if parts.is_empty() {
        Ok(model)
    } else {
        Err(DepthError::WeightMismatch { path: path.to_path_buf(), summary: parts.join("; ") })
    }
}

/// What [`load_tensors_partial`] did, parameter by parameter (official keys).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PartialLoad {
    /// Model parameters copied from the file.
    pub loaded: Vec<String>,
    /// Model parameters left at their fresh initialisation, each with the
    /// reason: `not in the file` or `model [..], file [..]`.
    pub fresh: Vec<(String, String)>,
    /// File tensors that no model parameter took.
    pub ignored: Vec<String>,
}

impl PartialLoad {
    /// One line: counts, then the fresh parameters (all of them) and the ignored tensors.
    pub fn summary(&self) -> String {
        let fresh: Vec<String> = self.fresh.iter().map(|(k, why)| format!("{k} ({why})")).collect();
        let mut s = format!("{} tensors loaded, {} initialised fresh", self.loaded.len(), self.fresh.len());
        if !fresh.is_empty() {
            s += &format!(": {}", fresh.join(", "));
        }
        if !self.ignored.is_empty() {
            s += &format!("; {} file tensors ignored: {}", self.ignored.len(), self.ignored.join(", "));
        }
        s
    }
}

/// Loads from `tensors` every parameter of `model` the file has with the same
/// shape, bit for bit, and leaves the others at `model`'s (fresh)
/// initialisation; file tensors the model does not take are ignored. The
/// report names all three groups. This is `train.init_partial`: a decoder of
/// another width starts fresh on the foundation's encoder.
pub fn load_tensors_partial(model: DepthAnything, tensors: &Tensors, scheme: KeyScheme) -> (DepthAnything, PartialLoad) {
    let (model, m) = match_tensors(model, tensors, scheme, false);
    let mut fresh: Vec<(String, String)> = m.missing.into_iter().map(|(k, _)| (k, "not in the file".to_string())).collect();
    fresh.extend(m.misshaped.into_iter().map(|(k, _, why)| (k, why)));
    fresh.sort();
    (model, PartialLoad { loaded: m.loaded, fresh, ignored: m.unused })
}

/// The outcome of matching a file's tensors to a model's parameters.
struct Matched {
    /// Model keys loaded.
    loaded: Vec<String>,
    /// `(model key, file key)` absent from the file.
    missing: Vec<(String, String)>,
    /// `(model key, "file key (model [..], file [..])", "model [..], file [..]")`.
    misshaped: Vec<(String, String, String)>,
    /// File keys no parameter used.
    unused: Vec<String>,
}

/// Copies every parameter of `model` that `tensors` holds with its shape; the
/// others keep their values and are reported (absent extensions are not, when
/// `allow_missing_extensions`).
fn match_tensors(model: DepthAnything, tensors: &Tensors, scheme: KeyScheme, allow_missing_extensions: bool) -> (DepthAnything, Matched) {
    let mut used = BTreeSet::<String>::new();
    let mut loaded = Vec::<String>::new();
    let mut missing = Vec::<(String, String)>::new();
    let mut misshaped = Vec::<(String, String, String)>::new();
    let model = map_params(model, |key, shape| {
        let linear = is_linear_weight(key, shape.len());
        let file_shape: Vec<usize> = if linear { vec![shape[1], shape[0]] } else { shape.to_vec() };
        let sources: Vec<String> = match scheme {
            KeyScheme::Official => vec![key.to_string()],
            KeyScheme::HuggingFace => match hf_source(key) {
                Some(HfSource::Key(k)) => vec![k],
                Some(HfSource::Concat(ks)) => ks,
                None => vec![key.to_string()],
            },
        };
        if sources.iter().all(|s| !tensors.contains_key(s)) && is_extension(key) && allow_missing_extensions {
            return None;
        }
        let mut got_shape: Vec<usize> = Vec::new();
        let mut values = Vec::new();
        for s in &sources {
            match tensors.get(s) {
                None => {
                    missing.push((key.to_string(), s.clone()));
                    return None;
                }
                Some((sh, v)) => {
                    used.insert(s.clone());
                    if got_shape.is_empty() {
                        got_shape = sh.clone();
                    } else if !sh.is_empty() && sh[1..] == got_shape[1..] {
                        got_shape[0] += sh[0];
                    } else {
                        let why = format!("cannot concatenate {sh:?} onto {got_shape:?}");
                        misshaped.push((key.to_string(), format!("{s} ({why})"), format!("{s}: {why}")));
                        return None;
                    }
                    values.extend_from_slice(v);
                }
            }
        }
        if got_shape != file_shape {
            let why = format!("model {file_shape:?}, file {got_shape:?}");
            misshaped.push((key.to_string(), format!("{} ({why})", sources.join("+")), why));
            return None;
        }
        loaded.push(key.to_string());
        Some(if linear { transpose(&values, file_shape[0], file_shape[1]) } else { values })
    });
    // Mis-shaped tensors count as used: they are reported as mis-shaped, not as unexpected.
    let unused: Vec<String> = tensors.keys().filter(|k| !used.contains(*k)).cloned().collect();
    (model, Matched { loaded, missing, misshaped, unused })
}

fn shape_of<'a>(t: &'a Tensors, key: &str, path: &Path) -> Result<&'a [usize], DepthError> {
    t.get(key)
        .map(|(s, _)| s.as_slice())
        .ok_or_else(|| DepthError::WeightMismatch { path: path.to_path_buf(), summary: format!("1 missing: {key}") })
}

/// The architecture of an official Depth Anything V2 checkpoint, read from its
/// tensor shapes: `D` from `cls_token`, blocks counted, heads `= D/64` (every
/// DINOv2 size), intermediate layers by depth (12: [2, 5, 8, 11]; 24: [4, 11, 17, 23];
/// 40: [9, 19, 29, 39]); no adapters, no CDEB.
pub fn infer_official_config(t: &Tensors, path: &Path) -> Result<DepthModelConfig, DepthError> {
    let d = *shape_of(t, "pretrained.cls_token", path)?.last().unwrap_or(&0);
    let depth = (0..).take_while(|i| t.contains_key(&format!("pretrained.blocks.{i}.norm1.weight"))).count();
    let ffn = shape_of(t, "pretrained.blocks.0.mlp.fc1.weight", path)?[0];
    let patch = shape_of(t, "pretrained.patch_embed.proj.weight", path)?[2];
    let n_pos = shape_of(t, "pretrained.pos_embed", path)?[1];
    let grid = ((n_pos - 1) as f64).sqrt().round() as usize;
    let layers = match depth {
        12 => [2, 5, 8, 11],
        24 => [4, 11, 17, 23],
        40 => [9, 19, 29, 39],
        n => {
            return Err(DepthError::format(
                path,
                format!("{n} blocks: no standard intermediate layers; use a checkpoint with `{CONFIG_META_KEY}` metadata"),
            ));
        }
    };
    let mut out_channels = [0; 4];
    for (i, c) in out_channels.iter_mut().enumerate() {
        *c = shape_of(t, &format!("depth_head.projects.{i}.weight"), path)?[0];
    }
    let cfg = DepthModelConfig {
        embed_dim: d,
        depth,
        num_heads: (d / 64).max(1),
        ffn_dim: ffn,
        patch_size: patch,
        pos_grid: grid,
        pos_resize: PosResize::Offset,
        ln_eps: 1e-6,
        layer_scale_init: 1.0,
        intermediate_layers: layers,
        features: shape_of(t, "depth_head.scratch.layer1_rn.weight", path)?[0],
        out_channels,
        head_hidden: shape_of(t, "depth_head.scratch.output_conv2.0.weight", path)?[0],
        adapter_bottleneck: 0,
        cdeb: false,
        cdeb_reduction: 16,
        input_size: grid * patch,
        output: OutputKind::Disparity,
    };
    cfg.validate()?;
    Ok(cfg)
}

/// The architecture of a Hugging Face `DepthAnythingForDepthEstimation` from its
/// `config.json` (relative depth, reassemble factors [4, 2, 1, 0.5]); position
/// embeddings resized as transformers does ([`PosResize::Exact`]).
pub fn hf_config(path: &Path) -> Result<DepthModelConfig, DepthError> {
    let text = std::fs::read_to_string(path).map_err(|e| DepthError::io(path, e))?;
    let v: Value = serde_json::from_str(&text).map_err(|e| DepthError::format(path, format!("invalid JSON: {e}")))?;
    let bad = |field: &str, m: &str| DepthError::format(path, format!("`{field}`: {m}"));
    let b = v.get("backbone_config").ok_or_else(|| bad("backbone_config", "missing"))?;
    let uint = |o: &Value, field: &str, default: Option<usize>| -> Result<usize, DepthError> {
        match o.get(field) {
            Some(x) => x.as_u64().map(|x| x as usize).ok_or_else(|| bad(field, "must be a non-negative integer")),
            None => default.ok_or_else(|| bad(field, "missing")),
        }
    };
    let d = uint(b, "hidden_size", Some(768))?;
    let depth = uint(b, "num_hidden_layers", Some(12))?;
    let heads = uint(b, "num_attention_heads", Some(12))?;
    let mlp_ratio = b.get("mlp_ratio").and_then(Value::as_f64).unwrap_or(4.0);
    let patch = uint(b, "patch_size", Some(14))?;
    if patch == 0 {
        return Err(bad("backbone_config.patch_size", "must be > 0"));
    }
    let image = uint(b, "image_size", Some(518))?;
    let eps = b.get("layer_norm_eps").and_then(Value::as_f64).unwrap_or(1e-6);
    if b.get("use_swiglu_ffn").and_then(Value::as_bool).unwrap_or(false) {
        return Err(bad("backbone_config.use_swiglu_ffn", "SwiGLU FFNs are not supported"));
    }
    let out_indices: Vec<usize> = match b.get("out_indices").and_then(Value::as_array) {
        Some(a) => a.iter().filter_map(Value::as_u64).map(|x| x as usize).collect(),
        None => b
            .get("out_features")
            .and_then(Value::as_array)
            .ok_or_else(|| bad("backbone_config.out_indices", "missing"))?
            .iter()
            .filter_map(|s| s.as_str()?.strip_prefix("stage")?.parse().ok())
            .collect(),
    };
    if out_indices.len() != 4 || out_indices.contains(&0) {
        return Err(bad("backbone_config.out_indices", &format!("need four stages ≥ 1, got {out_indices:?}")));
    }
    let arr4 = |field: &str| -> Result<[usize; 4], DepthError> {
        let a = v.get(field).and_then(Value::as_array).ok_or_else(|| bad(field, "missing"))?;
        let xs: Vec<usize> = a.iter().filter_map(Value::as_u64).map(|x| x as usize).collect();
        xs.try_into().map_err(|_| bad(field, "must be four integers"))
    };
    if let Some(f) = v.get("reassemble_factors").and_then(Value::as_array) {
        let f: Vec<f64> = f.iter().filter_map(Value::as_f64).collect();
        if f != [4.0, 2.0, 1.0, 0.5] {
            return Err(bad("reassemble_factors", &format!("only [4, 2, 1, 0.5] is supported, got {f:?}")));
        }
    }
    if let Some(t) = v.get("depth_estimation_type").and_then(Value::as_str)
        && t != "relative"
    {
        return Err(bad("depth_estimation_type", &format!("only \"relative\" is supported, got {t:?}")));
    }
    let cfg = DepthModelConfig {
        embed_dim: d,
        depth,
        num_heads: heads,
        ffn_dim: (d as f64 * mlp_ratio).round() as usize,
        patch_size: patch,
        pos_grid: image / patch,
        pos_resize: PosResize::Exact,
        ln_eps: eps,
        layer_scale_init: 1.0,
        intermediate_layers: [out_indices[0] - 1, out_indices[1] - 1, out_indices[2] - 1, out_indices[3] - 1],
        features: uint(&v, "fusion_hidden_size", Some(64))?,
        out_channels: arr4("neck_hidden_sizes")?,
        head_hidden: uint(&v, "head_hidden_size", Some(32))?,
        adapter_bottleneck: 0,
        cdeb: false,
        cdeb_reduction: 16,
        input_size: (image / patch) * patch,
        output: OutputKind::Disparity,
    };
    // Name the file: the checks are the model config's, the fields this file's.
    cfg.validate().map_err(|e| DepthError::format(path, e.to_string()))?;
    Ok(cfg)
}

/// Where `--weights` points: a Hugging Face directory (`config.json` +
/// `model.safetensors`), or a safetensors file (ours, with the config in its
/// metadata, or an official checkpoint, whose config is inferred).
pub fn resolve(path: &Path) -> Result<(PathBuf, DepthModelConfig, WeightFile), DepthError> {
    if path.is_dir() {
        let cfg = hf_config(&path.join("config.json"))?;
        let file = path.join("model.safetensors");
        let w = read_safetensors(&file)?;
        return Ok((file, cfg, w));
    }
    let w = read_safetensors(path)?;
    let cfg = match w.metadata.get(CONFIG_META_KEY) {
        Some(json) => serde_json::from_str::<DepthModelConfig>(json)
            .map_err(|e| DepthError::format(path, format!("metadata `{CONFIG_META_KEY}`: {e}")))?,
        None if detect_scheme(&w.tensors) == KeyScheme::HuggingFace => {
            let c = path.with_file_name("config.json");
            hf_config(&c)?
        }
        None => infer_official_config(&w.tensors, path)?,
    };
    cfg.validate()?;
    Ok((path.to_path_buf(), cfg, w))
}

/// Builds the model a weight file describes ([`resolve`]) and loads it; tensors
/// whose names start with `optim.` (training state) are ignored.
pub fn load_model(path: &Path, device: &Device) -> Result<DepthAnything, DepthError> {
    let (file, cfg, w) = resolve(path)?;
    load_model_with(&file, &cfg, &w, device)
}

/// Builds `cfg` and loads `w` (from `file`) into it. Missing extensions are allowed
/// only for files without our config metadata (base checkpoints).
pub fn load_model_with(file: &Path, cfg: &DepthModelConfig, w: &WeightFile, device: &Device) -> Result<DepthAnything, DepthError> {
    let model = DepthAnything::init(cfg, 0, device)?;
    let tensors: Tensors = w.tensors.iter().filter(|(k, _)| !k.starts_with("optim.")).map(|(k, v)| (k.clone(), v.clone())).collect();
    let ours = w.metadata.contains_key(CONFIG_META_KEY);
    load_tensors(model, &tensors, detect_scheme(&tensors), !ours, file)
}

/// safetensors bytes of `model` (official names, our config in the metadata) plus
/// `extra` tensors (e.g. optimiser state under `optim.*`) and metadata.
pub fn encode_model(model: &DepthAnything, extra: Tensors, mut metadata: HashMap<String, String>) -> Vec<u8> {
    let mut t = export_tensors(model);
    t.extend(extra);
    metadata.insert(CONFIG_META_KEY.into(), serde_json::to_string(&model.cfg).expect("config serialises"));
    encode_safetensors(&t, &metadata)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hostile_hugging_face_configs_are_errors_naming_the_file() {
        let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/depth/parity/fixture/config.json");
        let good: serde_json::Value = serde_json::from_slice(&std::fs::read(&fixture).unwrap()).unwrap();
        assert!(hf_config(&fixture).is_ok());
        let dir = std::env::temp_dir().join(format!("colonav-hfcfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("config.json");
        // A zero patch size used to divide by zero; a zero depth passed the
        // parser and failed the model check without naming the file.
        for (key, value) in [("patch_size", 0), ("num_hidden_layers", 0)] {
            let mut v = good.clone();
            v["backbone_config"][key] = value.into();
            std::fs::write(&path, serde_json::to_vec(&v).unwrap()).unwrap();
            let e = hf_config(&path).unwrap_err().to_string();
            assert!(e.contains("config.json"), "{key}: {e}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }
    use burn::tensor::{Tensor, TensorData};

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("colonav-depth-w-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    fn out(m: &DepthAnything, device: &Device) -> Vec<f32> {
        let v: Vec<f32> = (0..3 * 28 * 42).map(|i| ((i * 31 % 97) as f32 / 48.0) - 1.0).collect();
        m.forward(Tensor::from_data(TensorData::new(v, [1, 3, 28, 42]), device)).into_data().try_into_vec::<f32>().unwrap()
    }

    #[test]
    fn save_load_round_trip_is_exact() {
        let device = Device::flex();
        let cfg = DepthModelConfig::tiny();
        let a = DepthAnything::init(&cfg, 11, &device).unwrap();
        let p = tmp("rt.safetensors");
        std::fs::write(&p, encode_model(&a, Tensors::new(), HashMap::new())).unwrap();
        let b = load_model(&p, &device).unwrap();
        assert_eq!(b.cfg, cfg);
        assert_eq!(out(&a, &device), out(&b, &device));
    }

    #[test]
    fn errors_name_missing_unexpected_and_misshaped_tensors() {
        let device = Device::flex();
        let cfg = DepthModelConfig::tiny();
        let a = DepthAnything::init(&cfg, 1, &device).unwrap();
        let mut t = export_tensors(&a);
        t.remove("depth_head.scratch.layer2_rn.weight");
        t.insert("depth_head.bogus".into(), (vec![1], vec![0.0]));
        t.get_mut("pretrained.blocks.1.mlp.fc1.weight").unwrap().0 = vec![32, 64];
        let e = load_tensors(DepthAnything::init(&cfg, 1, &device).unwrap(), &t, KeyScheme::Official, false, Path::new("x.safetensors"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.safetensors"), "{e}");
        assert!(e.contains("1 missing: depth_head.scratch.layer2_rn.weight"), "{e}");
        assert!(e.contains("1 unexpected: depth_head.bogus"), "{e}");
        assert!(e.contains("pretrained.blocks.1.mlp.fc1.weight (model [64, 32], file [32, 64])"), "{e}");
    }

    #[test]
    fn base_checkpoints_may_lack_extensions_ours_may_not() {
        let device = Device::flex();
        let mut base = DepthModelConfig::tiny();
        base.adapter_bottleneck = 0;
        base.cdeb = false;
        let a = DepthAnything::init(&base, 2, &device).unwrap();
        let t = export_tensors(&a);
        let ext = DepthModelConfig::tiny();
        let b = load_tensors(DepthAnything::init(&ext, 9, &device).unwrap(), &t, KeyScheme::Official, true, Path::new("b")).unwrap();
        assert_eq!(out(&a, &device), out(&b, &device));
        let e = load_tensors(DepthAnything::init(&ext, 9, &device).unwrap(), &t, KeyScheme::Official, false, Path::new("b"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("adapter_attn.down.weight"), "{e}");
    }

    #[test]
    fn hugging_face_names_load_like_official_ones() {
        let device = Device::flex();
        let mut cfg = DepthModelConfig::tiny();
        cfg.adapter_bottleneck = 0;
        cfg.cdeb = false;
        let a = DepthAnything::init(&cfg, 4, &device).unwrap();
        let mut hf = Tensors::new();
        for (k, (s, v)) in export_tensors(&a) {
            match hf_source(&k).unwrap() {
                HfSource::Key(h) => {
                    hf.insert(h, (s, v));
                }
                HfSource::Concat(hs) => {
                    let n = s[0] / 3;
                    let per: usize = v.len() / 3;
                    for (i, h) in hs.into_iter().enumerate() {
                        let mut s2 = s.clone();
                        s2[0] = n;
                        hf.insert(h, (s2, v[i * per..(i + 1) * per].to_vec()));
                    }
                }
            }
        }
        assert_eq!(detect_scheme(&hf), KeyScheme::HuggingFace);
        let b = load_tensors(DepthAnything::init(&cfg, 8, &device).unwrap(), &hf, KeyScheme::HuggingFace, true, Path::new("hf")).unwrap();
        assert_eq!(out(&a, &device), out(&b, &device));
    }

    #[test]
    fn official_config_is_inferred_from_shapes() {
        let device = Device::flex();
        let mut cfg = DepthModelConfig::vits();
        cfg.adapter_bottleneck = 0;
        cfg.cdeb = false;
        cfg.output = OutputKind::Disparity;
        // Shapes only: a zero-valued ViT-S exported without running it.
        let m = DepthAnything::init(&cfg, 0, &device).unwrap();
        let t = export_tensors(&m);
        let got = infer_official_config(&t, Path::new("vits.safetensors")).unwrap();
        assert_eq!(got, cfg);
    }

    #[test]
    fn half_precision_converts() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x0001), 5.960464477539063e-8);
    }
}
