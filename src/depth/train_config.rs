//! The depth-training experiment file (`configs/depth_*.toml`), validated once.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::config::DepthModelConfig;
use super::error::DepthError;
use super::paths::TrainMode;

/// Where the samples come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// Training sets (directories written by `colonav datagen`).
    pub train: Vec<PathBuf>,
    /// Held-out set evaluated after each epoch (optional).
    #[serde(default)]
    pub val: Option<PathBuf>,
}

/// Optimisation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainSection {
    /// Which parameters train (`full`; `extensions` = DepthColNet as the paper:
    /// adapters + CDEB + the output 1×1 conv; `extensions_decoder` = also the DPT
    /// decoder; `head_only` = the decoder alone).
    pub mode: TrainMode,
    /// Weights to start from (ours, official or a Hugging Face directory); random if absent.
    #[serde(default)]
    pub init_weights: Option<PathBuf>,
    /// Load from `init_weights` only the tensors whose names and shapes match
    /// the model, initialise the rest fresh (reported by `depth-train`), and
    /// ignore the file's other tensors — e.g. a narrower DPT decoder on the
    /// foundation's encoder. Off: every tensor must match (an error names the
    /// file and the tensors). Needs `init_weights`.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub init_partial: bool,
    /// Passes over the training sets.
    pub epochs: usize,
    /// Images per step (paper: 8).
    pub batch_size: usize,
    /// Peak AdamW learning rate (paper: 3e-5).
    pub lr: f64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f64,
    /// Linear warm-up steps (paper: 5000; scale down for small runs).
    pub warmup_steps: u64,
    /// SILog variance focus λ (paper: 0.85).
    pub silog_lambda: f32,
    /// Depth target unit: the network learns `depth_mm / depth_unit_mm`.
    pub depth_unit_mm: f32,
    /// Steps between checkpoints (`last.safetensors`), 0 = only at the end.
    pub checkpoint_every: u64,
    /// Random horizontal flips.
    pub hflip: bool,
    /// Output directory (checkpoints, log); relative to the config file.
    pub out_dir: PathBuf,
}

/// A depth-training experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthTrainConfig {
    /// Seed of initialisation, shuffling and augmentation.
    pub seed: u64,
    /// Architecture preset (`vits`, `cpu`, `tiny`); exclusive with `[model]`.
    #[serde(default)]
    pub model_preset: Option<String>,
    /// Explicit architecture; exclusive with `model_preset`.
    #[serde(default)]
    pub model: Option<DepthModelConfig>,
    /// Data sets.
    pub data: DataConfig,
    /// Optimisation.
    pub train: TrainSection,
}

/// The architecture part of a depth config (the rest of the file is not read).
#[derive(Deserialize)]
struct ModelSection {
    #[serde(default)]
    model_preset: Option<String>,
    #[serde(default)]
    model: Option<DepthModelConfig>,
}

/// The architecture `model_preset` or `[model]` names; exactly one of them
/// must be given (the error names `model_preset`).
fn resolve_model(preset: Option<&str>, model: Option<&DepthModelConfig>) -> Result<DepthModelConfig, DepthError> {
    match (preset, model) {
        (Some(_), Some(_)) => Err(DepthError::config("model_preset", "give either model_preset or [model], not both")),
        (None, None) => Err(DepthError::config("model_preset", "give model_preset or a [model] table")),
        (Some(p), None) => DepthModelConfig::preset(p).ok_or_else(|| DepthError::config("model_preset", format!("unknown preset {p:?} (vits, cpu, tiny)"))),
        (None, Some(m)) => Ok(m.clone()),
    }
}

/// The architecture a TOML file names: its `model_preset` or its `[model]`
/// table, validated — a depth-training config (the rest of it is not read or
/// checked) or a file holding only a `[model]` table. Errors name the file and
/// the field.
pub fn load_model_section(path: &Path) -> Result<DepthModelConfig, DepthError> {
    let text = std::fs::read_to_string(path).map_err(|e| DepthError::io(path, e))?;
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| DepthError::format(path, e.to_string().trim().replace('\n', " ")))?;
    let section: ModelSection = serde_path_to_error::deserialize(toml::Value::Table(table))
        .map_err(|e| DepthError::format(path, format!("field `{}`: {}", e.path(), e.inner().message())))?;
    let cfg = resolve_model(section.model_preset.as_deref(), section.model.as_ref()).map_err(|e| DepthError::format(path, e.to_string()))?;
    cfg.validate().map_err(|e| DepthError::format(path, e.to_string()))?;
    Ok(cfg)
}

impl DepthTrainConfig {
    /// Parses and validates `path`; relative paths become relative to its directory.
    pub fn load(path: &Path) -> Result<Self, DepthError> {
        Self::load_with(path, &[])
    }

    /// [`Self::load`] with `--set` overrides applied to the file's table
    /// before validation (relative override paths are taken from the working
    /// directory; `model_preset` and `[model]` replace each other).
    pub fn load_with(path: &Path, sets: &[crate::config::Override]) -> Result<Self, DepthError> {
        use crate::config::overrides;
        const RULES: overrides::OverrideRules<'static> = overrides::OverrideRules {
            alternatives: &[&["model_preset", "model"]],
            paths: &["data.train", "data.val", "train.init_weights", "train.out_dir"],
            defining: &[],
        };
        let blamed = |field: &str, message: String| match overrides::blame(sets, field) {
            Some(o) => format!("{message} (from {})", o.text),
            None => message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| DepthError::io(path, e))?;
        let field_error = |e: serde_path_to_error::Error<toml::de::Error>| {
            let field = e.path().to_string();
            DepthError::format(path, format!("field `{field}`: {}", blamed(&field, e.inner().message().to_string())))
        };
        let mut cfg: Self = if sets.is_empty() {
            let de = toml::Deserializer::parse(&text).map_err(|e| DepthError::format(path, e.to_string()))?;
            serde_path_to_error::deserialize(de).map_err(field_error)?
        } else {
            let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| DepthError::format(path, e.to_string()))?;
            let cwd = std::env::current_dir().unwrap_or_default();
            overrides::apply_overrides(&mut table, sets, &RULES, &cwd)
                .map_err(|(f, m)| DepthError::format(path, format!("field `{f}`: {}", blamed(&f, m))))?;
            serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(field_error)?
        };
        let base = path.parent().unwrap_or(Path::new("."));
        let abs = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        cfg.data.train.iter_mut().for_each(abs);
        cfg.data.val.as_mut().map(abs);
        cfg.train.init_weights.as_mut().map(abs);
        abs(&mut cfg.train.out_dir);
        cfg.validate().map_err(|e| {
            let field = match &e {
                DepthError::InvalidConfig { field, .. } => *field,
                _ => "",
            };
            DepthError::format(path, blamed(field, e.to_string()))
        })?;
        Ok(cfg)
    }

    /// The architecture (preset or explicit).
    pub fn model_config(&self) -> Result<DepthModelConfig, DepthError> {
        resolve_model(self.model_preset.as_deref(), self.model.as_ref())
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), DepthError> {
        self.model_config()?.validate()?;
        let t = &self.train;
        if self.data.train.is_empty() {
            return Err(DepthError::config("data.train", "needs at least one data set"));
        }
        if t.init_partial && t.init_weights.is_none() {
            return Err(DepthError::config("train.init_partial", "needs train.init_weights (the file to load the matching tensors from)"));
        }
        if t.epochs == 0 {
            return Err(DepthError::config("train.epochs", "must be > 0"));
        }
        if t.batch_size == 0 {
            return Err(DepthError::config("train.batch_size", "must be > 0"));
        }
        if !(t.lr > 0.0 && t.lr < 1.0) {
            return Err(DepthError::config("train.lr", format!("must be in (0, 1), got {}", t.lr)));
        }
        if !(0.0..1.0).contains(&t.weight_decay) {
            return Err(DepthError::config("train.weight_decay", format!("must be in [0, 1), got {}", t.weight_decay)));
        }
        if !(0.0..=1.0).contains(&t.silog_lambda) {
            return Err(DepthError::config("train.silog_lambda", format!("must be in [0, 1], got {}", t.silog_lambda)));
        }
        if !(t.depth_unit_mm > 0.0 && t.depth_unit_mm.is_finite()) {
            return Err(DepthError::config("train.depth_unit_mm", "must be > 0"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
seed = 1
model_preset = "tiny"
[data]
train = ["a"]
[train]
mode = "extensions"
epochs = 1
batch_size = 2
lr = 3e-5
weight_decay = 0.01
warmup_steps = 10
silog_lambda = 0.85
depth_unit_mm = 50.0
checkpoint_every = 0
hflip = true
out_dir = "out"
"#;

    fn write(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("colonav-dtc-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn loads_and_resolves_paths() {
        let p = write("good.toml", GOOD);
        let c = DepthTrainConfig::load(&p).unwrap();
        assert_eq!(c.data.train[0], p.parent().unwrap().join("a"));
        assert_eq!(c.model_config().unwrap(), DepthModelConfig::tiny());
    }

    #[test]
    fn set_overrides_apply_before_validation() {
        let p = write("set.toml", GOOD);
        let sets: Vec<crate::config::Override> = ["train.epochs=3", "train.lr=1e-4"].iter().map(|s| s.parse().unwrap()).collect();
        let c = DepthTrainConfig::load_with(&p, &sets).unwrap();
        assert_eq!((c.train.epochs, c.train.lr), (3, 1e-4));
        let bad: Vec<crate::config::Override> = vec!["train.lr=3.0".parse().unwrap()];
        let e = DepthTrainConfig::load_with(&p, &bad).unwrap_err().to_string();
        assert!(e.contains("set.toml") && e.contains("train.lr") && e.contains("--set train.lr=3.0"), "{e}");
        assert!(!e.contains('\n'), "{e}");
        let bad: Vec<crate::config::Override> = vec!["train.lrr=3.0".parse().unwrap()];
        let e = DepthTrainConfig::load_with(&p, &bad).unwrap_err().to_string();
        assert!(e.contains("lrr") && e.contains("--set train.lrr=3.0"), "{e}");
    }

    #[test]
    fn model_section_of_a_train_config_or_a_model_file() {
        let p = write("ms_train.toml", GOOD);
        assert_eq!(load_model_section(&p).unwrap(), DepthModelConfig::tiny());
        let mut t = DepthModelConfig::tiny();
        t.features = 6;
        let p = write("ms_model.toml", &format!("[model]\n{}", toml::to_string(&t).unwrap()));
        assert_eq!(load_model_section(&p).unwrap(), t);
        let p = write("ms_bad.toml", &format!("[model]\n{}", toml::to_string(&t).unwrap().replace("features = 6", "features = 0")));
        let e = load_model_section(&p).unwrap_err().to_string();
        assert!(e.contains("ms_bad.toml") && e.contains("model.features") && !e.contains('\n'), "{e}");
        let p = write("ms_typo.toml", &format!("[model]\n{}\nfeaturez = 3\n", toml::to_string(&t).unwrap()));
        let e = load_model_section(&p).unwrap_err().to_string();
        assert!(e.contains("ms_typo.toml") && e.contains("featurez") && !e.contains('\n'), "{e}");
        let p = write("ms_none.toml", "seed = 1\n");
        let e = load_model_section(&p).unwrap_err().to_string();
        assert!(e.contains("ms_none.toml") && e.contains("[model]"), "{e}");
    }

    #[test]
    fn errors_name_file_and_field() {
        let p = write("bad_lr.toml", &GOOD.replace("lr = 3e-5", "lr = 3.0"));
        let e = DepthTrainConfig::load(&p).unwrap_err().to_string();
        assert!(e.contains("bad_lr.toml") && e.contains("train.lr"), "{e}");
        let p = write("typo.toml", &GOOD.replace("hflip", "hflipp"));
        let e = DepthTrainConfig::load(&p).unwrap_err().to_string();
        assert!(e.contains("typo.toml") && e.contains("hflipp"), "{e}");
        let p = write("preset.toml", &GOOD.replace("\"tiny\"", "\"huge\""));
        let e = DepthTrainConfig::load(&p).unwrap_err().to_string();
        assert!(e.contains("model_preset"), "{e}");
    }
}
