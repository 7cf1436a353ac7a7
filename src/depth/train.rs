//! Supervised depth training: AdamW with warm-up and polynomial decay, the SILog
//! loss, seeded shuffling and flips, crash-safe checkpoints and exact resume.
//!
//! A step is: 1. assemble the batch (decode, flip, resize, normalise);
//! 2. forward + SILog; 3. backward; 4. AdamW on the trainable parameters
//! (host-side, state keyed by parameter name, so it checkpoints as tensors).

use crate::nav::NavConfig;
use super::target_metrics::{TargetAccumulator, TargetAgreement};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Gradients, Tensor, TensorData};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::config::{DepthModelConfig, OutputKind};
use super::dataset::{DepthSet, resize_nearest};
use super::error::DepthError;
use super::loss::silog;
use super::metrics::{DepthMetrics, MetricsAccumulator};
use super::model::{DepthAnything, ParamCount};
use super::paths::official_key;
use super::predict::{normalise, predict_frames};
use super::resize::bilinear_half_pixel;
use super::train_config::DepthTrainConfig;
use super::weights::{self, CONFIG_META_KEY, Tensors, detect_scheme, load_tensors, read_safetensors};

/// safetensors metadata key of the [`TrainState`] JSON.
pub const STATE_META_KEY: &str = "colonav.depth.train_state";
/// AdamW β₁ (PyTorch default).
pub const BETA1: f64 = 0.9;
/// AdamW β₂ (PyTorch default).
pub const BETA2: f64 = 0.999;
/// AdamW ε (PyTorch default).
pub const ADAM_EPS: f32 = 1e-8;

/// Where training stands.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrainState {
    /// Optimiser steps taken.
    pub step: u64,
    /// Current epoch (0-based).
    pub epoch: usize,
    /// Batches of the current epoch already done.
    pub batch_in_epoch: usize,
}

/// What one step reports.
#[derive(Debug, Clone, Copy)]
pub struct StepStats {
    /// Step number after this step (1-based).
    pub step: u64,
    /// Epoch of the step.
    pub epoch: usize,
    /// SILog loss of the batch.
    pub loss: f32,
    /// Learning rate used.
    pub lr: f64,
}

/// Learning rate at step `t` (0-based): linear warm-up `lr·(t+1)/W` for `t < W`,
/// then polynomial decay `lr·(1 − (t−W)/(T−W))^0.9` to the last step `T`.
pub fn lr_at(lr: f64, warmup: u64, total: u64, t: u64) -> f64 {
    if t < warmup {
        return lr * (t + 1) as f64 / warmup as f64;
    }
    let span = total.saturating_sub(warmup).max(1) as f64;
    lr * (1.0 - ((t - warmup) as f64 / span).min(1.0)).powf(0.9)
}

/// Permutation of `0..n` for `epoch`: a ChaCha8 shuffle seeded by `(seed, epoch)`.
pub fn epoch_order(seed: u64, epoch: usize, n: usize) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_0f_de97);
    rng.set_stream(epoch as u64 + 1);
    let mut v: Vec<usize> = (0..n).collect();
    v.shuffle(&mut rng);
    v
}

/// Host-side AdamW moments of one parameter (burn layout, flattened).
#[derive(Debug, Clone)]
struct Moments {
    m: Vec<f32>,
    v: Vec<f32>,
}

struct AdamW<'a> {
    path: Vec<String>,
    grads: &'a Gradients,
    state: &'a mut BTreeMap<String, Moments>,
    t: u64,
    lr: f64,
    wd: f64,
}

impl ModuleMapper for AdamW<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    /// PyTorch `AdamW`: `θ ← θ(1 − lr·wd)`; `m ← β₁m + (1−β₁)g`; `v ← β₂v + (1−β₂)g²`;
    /// `θ ← θ − (lr/(1−β₁ᵗ))·m/(√v/√(1−β₂ᵗ) + ε)`.
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if !param.is_require_grad() {
            return param;
        }
        let val = param.val();
        let Some(g) = val.grad(self.grads) else { return param };
        let key = official_key(&self.path.join("."));
        let shape = val.shape();
        let g = g.into_data().try_into_vec::<f32>().expect("f32 gradient");
        let mut p = val.inner().into_data().try_into_vec::<f32>().expect("f32 parameter");
        let st = self.state.entry(key).or_insert_with(|| Moments { m: vec![0.0; p.len()], v: vec![0.0; p.len()] });
        let t = self.t as i32;
        let bc1 = 1.0 - BETA1.powi(t);
        let bc2_sqrt = (1.0 - BETA2.powi(t)).sqrt() as f32;
        let step = (self.lr / bc1) as f32;
        let decay = (1.0 - self.lr * self.wd) as f32;
        let (b1, b2) = (BETA1 as f32, BETA2 as f32);
        for i in 0..p.len() {
            st.m[i] = b1 * st.m[i] + (1.0 - b1) * g[i];
            st.v[i] = b2 * st.v[i] + (1.0 - b2) * g[i] * g[i];
            p[i] = p[i] * decay - step * st.m[i] / (st.v[i].sqrt() / bc2_sqrt + ADAM_EPS);
        }
        let device = param.lazy_device();
        let t = Tensor::<D>::from_data(TensorData::new(p, shape), &device).require_grad();
        Param::initialized(param.id, t)
    }
}

/// The depth trainer: model, optimiser state and data position.
pub struct DepthTrainer {
    /// The experiment.
    pub cfg: DepthTrainConfig,
    model_cfg: DepthModelConfig,
    /// Always `Some` between steps (taken while the optimiser rebuilds it).
    model: Option<DepthAnything>,
    moments: BTreeMap<String, Moments>,
    /// Where training stands.
    pub state: TrainState,
    sets: Vec<DepthSet>,
    /// `(set, sample)` of every training sample.
    index: Vec<(usize, usize)>,
    device: Device,
    /// What `train.init_partial` loaded and initialised fresh (`None` when
    /// the run resumed from its checkpoint or loads strictly).
    pub init_report: Option<weights::PartialLoad>,
}

impl DepthTrainer {
    /// Builds the model (random, or `train.init_weights`), opens the data, and
    /// resumes from `out_dir/last.safetensors` when it exists.
    pub fn new(cfg: DepthTrainConfig) -> Result<Self, DepthError> {
        cfg.validate()?;
        let model_cfg = cfg.model_config()?;
        let device = Device::flex().autodiff();
        let sets: Vec<DepthSet> = cfg.data.train.iter().map(|d| DepthSet::open(d)).collect::<Result<_, _>>()?;
        let index = sets.iter().enumerate().flat_map(|(s, set)| (0..set.len()).map(move |i| (s, i))).collect();
        let mut model = DepthAnything::init(&model_cfg, cfg.seed, &device)?;
        let mut moments = BTreeMap::new();
        let mut state = TrainState::default();
        let mut init_report = None;
        let last = cfg.train.out_dir.join("last.safetensors");
        if last.exists() {
            let w = read_safetensors(&last)?;
            let saved: DepthModelConfig = w
                .metadata
                .get(CONFIG_META_KEY)
                .and_then(|j| serde_json::from_str(j).ok())
                .ok_or_else(|| DepthError::format(&last, format!("metadata `{CONFIG_META_KEY}` missing or invalid")))?;
            if saved != model_cfg {
                return Err(DepthError::format(&last, "checkpoint architecture differs from the config's model; use another out_dir"));
            }
            state = w
                .metadata
                .get(STATE_META_KEY)
                .and_then(|j| serde_json::from_str(j).ok())
                .ok_or_else(|| DepthError::format(&last, format!("metadata `{STATE_META_KEY}` missing or invalid")))?;
            let (weights_t, optim): (Tensors, Tensors) = w.tensors.into_iter().partition(|(k, _)| !k.starts_with("optim."));
            model = load_tensors(model, &weights_t, detect_scheme(&weights_t), false, &last)?;
            for (k, (_, v)) in &optim {
                if let Some(key) = k.strip_prefix("optim.m.") {
                    let vv = optim
                        .get(&format!("optim.v.{key}"))
                        .ok_or_else(|| DepthError::format(&last, format!("tensor optim.v.{key} missing")))?;
                    moments.insert(key.to_string(), Moments { m: v.clone(), v: vv.1.clone() });
                }
            }
        } else if let Some(init) = &cfg.train.init_weights {
            let (file, _, w) = weights::resolve(init)?;
            let t: Tensors = w.tensors.into_iter().filter(|(k, _)| !k.starts_with("optim.")).collect();
            if cfg.train.init_partial {
                let (m, report) = weights::load_tensors_partial(model, &t, detect_scheme(&t));
                model = m;
                init_report = Some(report);
            } else {
                model = load_tensors(model, &t, detect_scheme(&t), true, &file)?;
            }
        }
        let model = model.with_train_mode(cfg.train.mode);
        Ok(Self { cfg, model_cfg, model: Some(model), moments, state, sets, index, device, init_report })
    }

    /// Batches per epoch (the last partial batch is dropped).
    pub fn steps_per_epoch(&self) -> usize {
        (self.index.len() / self.cfg.train.batch_size).max(1)
    }

    /// Steps of the whole run.
    pub fn total_steps(&self) -> u64 {
        (self.steps_per_epoch() * self.cfg.train.epochs) as u64
    }

    /// Parameter counts in the configured mode.
    pub fn param_count(&self) -> ParamCount {
        self.model().param_count(self.cfg.train.mode)
    }

    /// The model (on the autodiff device).
    pub fn model(&self) -> &DepthAnything {
        self.model.as_ref().expect("model present between steps")
    }

    /// Whether every epoch is done.
    pub fn done(&self) -> bool {
        self.state.epoch >= self.cfg.train.epochs
    }

    /// Input `[B, 3, S, S]`, target `[B, S, S]` and mask of the samples `ids`
    /// (positions in `index`), flipped when the per-sample coin says so.
    fn batch(&self, ids: &[usize]) -> Result<(Tensor<4>, Tensor<3>, Tensor<3>), DepthError> {
        let s = self.model_cfg.input_size;
        let unit = self.cfg.train.depth_unit_mm;
        let mut inputs = Vec::with_capacity(ids.len());
        let (mut target, mut mask) = (Vec::with_capacity(ids.len() * s * s), Vec::with_capacity(ids.len() * s * s));
        for &id in ids {
            let (si, i) = self.index[id];
            let set = &self.sets[si];
            let (w, h) = set.size();
            let mut sample = set.load(i)?;
            let mut rng = ChaCha8Rng::seed_from_u64(self.cfg.seed ^ 0xf11b);
            rng.set_stream((self.state.epoch as u64) << 32 | id as u64);
            if self.cfg.train.hflip && rng.random::<bool>() {
                flip_rows(&mut sample.rgb, w, h, 3);
                flip_rows(&mut sample.depth_mm, w, h, 1);
            }
            let x = bilinear_half_pixel(normalise(&[&sample.rgb], w, h, &self.device), s, s);
            inputs.push(x);
            for d in resize_nearest(&sample.depth_mm, w, h, s, s) {
                let valid = d > 0.0 && d.is_finite();
                mask.push(valid as u8 as f32);
                let y = if valid { d / unit } else { 1.0 };
                target.push(match self.model_cfg.output {
                    OutputKind::Depth => y,
                    OutputKind::Disparity => 1.0 / y,
                });
            }
        }
        let b = ids.len();
        let t = |v: Vec<f32>| Tensor::<3>::from_data(TensorData::new(v, [b, s, s]), &self.device);
        Ok((Tensor::cat(inputs, 0), t(target), t(mask)))
    }

    /// One optimiser step; `None` when training is complete.
    pub fn step(&mut self) -> Result<Option<StepStats>, DepthError> {
        if self.done() {
            return Ok(None);
        }
        let bs = self.cfg.train.batch_size;
        let order = epoch_order(self.cfg.seed, self.state.epoch, self.index.len());
        let start = self.state.batch_in_epoch * bs;
        let ids: Vec<usize> = order[start..(start + bs).min(order.len())].to_vec();
        let (x, target, mask) = self.batch(&ids)?;
        let pred = self.model().forward(x);
        let loss = silog(pred, target, mask, self.cfg.train.silog_lambda);
        let grads = loss.backward();
        let loss_v = loss.into_scalar::<f32>();
        let t = self.cfg.train.clone();
        let lr = lr_at(t.lr, t.warmup_steps, self.total_steps(), self.state.step);
        let model = self.model.take().expect("model present between steps");
        let mut opt = AdamW { path: Vec::new(), grads: &grads, state: &mut self.moments, t: self.state.step + 1, lr, wd: t.weight_decay };
        self.model = Some(model.map(&mut opt));
        self.state.step += 1;
        self.state.batch_in_epoch += 1;
        let epoch = self.state.epoch;
        if self.state.batch_in_epoch >= self.steps_per_epoch() {
            self.state.epoch += 1;
            self.state.batch_in_epoch = 0;
        }
        Ok(Some(StepStats { step: self.state.step, epoch, loss: loss_v, lr }))
    }

    /// safetensors bytes of the model, the optimiser moments (`optim.m.*`,
    /// `optim.v.*`, flattened) and the [`TrainState`].
    pub fn checkpoint_bytes(&self) -> Vec<u8> {
        let mut extra = Tensors::new();
        for (k, m) in &self.moments {
            extra.insert(format!("optim.m.{k}"), (vec![m.m.len()], m.m.clone()));
            extra.insert(format!("optim.v.{k}"), (vec![m.v.len()], m.v.clone()));
        }
        let mut meta = HashMap::new();
        meta.insert(STATE_META_KEY.to_string(), serde_json::to_string(&self.state).expect("state serialises"));
        weights::encode_model(&self.model().valid(), extra, meta)
    }

    /// Writes `out_dir/last.safetensors` atomically; returns its path.
    pub fn save(&self) -> Result<PathBuf, DepthError> {
        let dir = &self.cfg.train.out_dir;
        std::fs::create_dir_all(dir).map_err(|e| DepthError::io(dir, e))?;
        let p = dir.join("last.safetensors");
        crate::checkpoint::write_atomic(&p, &self.checkpoint_bytes())?;
        Ok(p)
    }

    /// Metrics of the current model on `set` (at most `max` images).
    pub fn evaluate(&self, set: &DepthSet, max: Option<usize>) -> Result<DepthMetrics, DepthError> {
        evaluate(&self.model().valid(), &Device::flex(), set, max, self.cfg.train.batch_size)
    }
}

/// Mirrors each row of an interleaved `[h, w, c]` image in place.
fn flip_rows<T: Copy>(v: &mut [T], w: usize, h: usize, c: usize) {
    for y in 0..h {
        let row = &mut v[y * w * c..(y + 1) * w * c];
        for x in 0..w / 2 {
            for k in 0..c {
                row.swap(x * c + k, (w - 1 - x) * c + k);
            }
        }
    }
}

/// Depth metrics ([`MetricsAccumulator`]) of `model` on `set`: each image is
/// predicted at the model's input size and resized back; disparity outputs are
/// inverted ([`super::predict::disparity_to_depth`]) before median scaling.
pub fn evaluate(model: &DepthAnything, device: &Device, set: &DepthSet, max: Option<usize>, batch: usize) -> Result<DepthMetrics, DepthError> {
    Ok(evaluate_with_targets(model, device, set, max, batch, None)?.0)
}

/// [`evaluate`] that also compares the navigation targets of the predicted
/// and the ground-truth depth under `nav` ([`TargetAgreement`]; `None`
/// skips it).
pub fn evaluate_with_targets(
    model: &DepthAnything,
    device: &Device,
    set: &DepthSet,
    max: Option<usize>,
    batch: usize,
    nav: Option<&NavConfig>,
) -> Result<(DepthMetrics, Option<TargetAgreement>), DepthError> {
    let mut predict = |rgb: &[&[u8]], w: usize, h: usize, out: &mut [f32]| predict_frames(model, device, rgb, w, h, out);
    evaluate_predictor(model.cfg.output, set, max, batch, nav, &mut predict)
}

/// [`evaluate_with_targets`] of any predictor of `[n, h, w]` maps from RGB8
/// frames (the burn reference, or the inference engine at some precision and
/// head size), whose output means `output`.
pub fn evaluate_predictor(
    output: OutputKind,
    set: &DepthSet,
    max: Option<usize>,
    batch: usize,
    nav: Option<&NavConfig>,
    predict: &mut dyn FnMut(&[&[u8]], usize, usize, &mut [f32]),
) -> Result<(DepthMetrics, Option<TargetAgreement>), DepthError> {
    let n = max.map_or(set.len(), |m| m.min(set.len()));
    let (w, h) = set.size();
    let mut acc = MetricsAccumulator::default();
    let mut targets = TargetAccumulator::default();
    let mut start = 0;
    while start < n {
        let end = (start + batch.max(1)).min(n);
        let samples: Vec<_> = (start..end).map(|i| set.load(i)).collect::<Result<_, _>>()?;
        let rgb: Vec<&[u8]> = samples.iter().map(|s| s.rgb.as_slice()).collect();
        let mut out = vec![0.0f32; rgb.len() * w * h];
        predict(&rgb, w, h, &mut out);
        for (k, s) in samples.iter().enumerate() {
            let mut p = out[k * w * h..(k + 1) * w * h].to_vec();
            if output == OutputKind::Disparity {
                p.iter_mut().for_each(|v| *v = super::predict::disparity_to_depth(*v));
            }
            acc.add(&p, &s.depth_mm);
            if let Some(nav) = nav {
                targets.add(nav, w, h, &p, &s.depth_mm)?;
            }
        }
        start = end;
    }
    Ok((acc.mean(), nav.map(|_| targets.summary())))
}

/// Path of the checkpoint a run directory holds.
pub fn last_checkpoint(out_dir: &Path) -> PathBuf {
    out_dir.join("last.safetensors")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{CameraConfig, DatagenConfig};
    use crate::datagen::{DATASET_FORMAT, DatasetHeader, DatasetWriter, SampleRecord};
    use crate::depth::paths::TrainMode;
    use crate::depth::train_config::{DataConfig, TrainSection};

    /// A set of `n` 24×20 images whose depth is a smooth function of the image
    /// (brighter = nearer), so a model can learn it.
    pub(crate) fn synthetic_set(dir: &Path, n: usize, seed: u64) -> DepthSet {
        let (w, h) = (24u32, 20u32);
        let header = DatasetHeader {
            format: DATASET_FORMAT,
            model: "synthetic".into(),
            count: n,
            seed,
            width: w,
            height: h,
            depth_scale_mm: crate::datagen::DEPTH_SCALE_MM,
            camera: CameraConfig::default(),
            datagen: DatagenConfig::default(),
        };
        let mut wr = DatasetWriter::open(dir, header.clone()).unwrap();
        for index in 0..n {
            let mut rng = ChaCha8Rng::seed_from_u64(seed * 1000 + index as u64);
            let (cx, cy) = (rng.random_range(4.0..20.0f32), rng.random_range(4.0..16.0f32));
            let mut rgb = Vec::new();
            let mut depth = Vec::new();
            for y in 0..h {
                for x in 0..w {
                    let r = ((x as f32 - cx).powi(2) + (y as f32 - cy).powi(2)).sqrt();
                    let d = 20.0 + 4.0 * r; // mm: far at the lumen centre (cx, cy)? near there
                    let b = (255.0 * (1.0 - r / 30.0)).clamp(0.0, 255.0) as u8;
                    rgb.extend_from_slice(&[b, b / 2, b / 3]);
                    depth.push(d);
                }
            }
            let rec = SampleRecord {
                index,
                seed,
                model: "synthetic".into(),
                s_mm: 0.0,
                position: [0.0; 3],
                rotation: [0.0, 0.0, 0.0, 1.0],
                light_intensity: 1.0,
                fov_deg: 90.0,
                rgb: format!("rgb/{index:06}.png"),
                depth: format!("depth/{index:06}.png"),
            };
            DatasetWriter::write_images(dir, &header, &rec, &rgb, &depth).unwrap();
            wr.append(&rec).unwrap();
        }
        wr.finish().unwrap();
        DepthSet::open(dir).unwrap()
    }

    fn cfg(dir: &Path, mode: TrainMode, epochs: usize) -> DepthTrainConfig {
        DepthTrainConfig {
            seed: 3,
            model_preset: Some("tiny".into()),
            model: None,
            data: DataConfig { train: vec![dir.join("set")], val: None },
            train: TrainSection {
                mode,
                init_weights: None,
                init_partial: false,
                epochs,
                batch_size: 4,
                lr: 3e-3,
                weight_decay: 0.01,
                warmup_steps: 2,
                silog_lambda: 0.85,
                depth_unit_mm: 50.0,
                checkpoint_every: 0,
                hflip: true,
                out_dir: dir.join("out"),
            },
        }
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("colonav-dtrain-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn warmup_then_poly_decay() {
        assert!((lr_at(1.0, 4, 10, 0) - 0.25).abs() < 1e-12);
        assert!((lr_at(1.0, 4, 10, 3) - 1.0).abs() < 1e-12);
        assert!((lr_at(1.0, 4, 10, 4) - 1.0).abs() < 1e-12);
        assert!(lr_at(1.0, 4, 10, 9) < lr_at(1.0, 4, 10, 5));
        assert_eq!(lr_at(1.0, 4, 10, 10), 0.0);
    }

    #[test]
    fn loss_falls_and_frozen_backbone_stays_put() {
        let dir = tmp("fall");
        synthetic_set(&dir.join("set"), 8, 1);
        let mut tr = DepthTrainer::new(cfg(&dir, TrainMode::Extensions, 6)).unwrap();
        let before = weights::export_tensors(&tr.model().valid());
        let mut losses = Vec::new();
        while let Some(s) = tr.step().unwrap() {
            losses.push(s.loss);
        }
        assert_eq!(losses.len(), 12);
        let first = (losses[0] + losses[1]) / 2.0;
        let last = (losses[10] + losses[11]) / 2.0;
        assert!(last < first, "loss did not fall: {losses:?}");
        let after = weights::export_tensors(&tr.model().valid());
        for (k, (_, v)) in &before {
            let moved = after[k].1 != *v;
            let trains = crate::depth::paths::is_trainable(k, TrainMode::Extensions);
            assert!(!moved || trains, "{k} is frozen but moved");
            if k.contains("adapter_attn.up.weight") || k == "depth_head.scratch.output_conv2.2.weight" {
                assert!(moved, "{k} trains but did not move");
            }
            if k == "depth_head.projects.0.weight" {
                assert!(!moved, "the paper's DepthColNet freezes the decoder: {k} moved");
            }
        }
    }

    #[test]
    fn resume_continues_exactly() {
        let dir = tmp("resume");
        synthetic_set(&dir.join("set"), 8, 2);
        let c = cfg(&dir, TrainMode::Full, 2);
        // Straight through: 4 steps.
        let mut a = DepthTrainer::new(c.clone()).unwrap();
        while a.step().unwrap().is_some() {}
        let straight = weights::export_tensors(&a.model().valid());
        // Two steps, checkpoint, new trainer resumes, two more.
        let mut b = DepthTrainer::new(c.clone()).unwrap();
        b.step().unwrap();
        b.step().unwrap();
        b.save().unwrap();
        drop(b);
        let mut r = DepthTrainer::new(c).unwrap();
        assert_eq!(r.state, TrainState { step: 2, epoch: 1, batch_in_epoch: 0 });
        while r.step().unwrap().is_some() {}
        let resumed = weights::export_tensors(&r.model().valid());
        assert_eq!(straight, resumed);
    }

    /// `train.init_partial`: a narrower decoder on a file's encoder.
    #[test]
    fn partial_init_loads_matching_tensors_bit_for_bit_and_lists_the_fresh_ones() {
        let dir = tmp("partial");
        synthetic_set(&dir.join("set"), 8, 4);
        // The "foundation": the tiny base model (no adapters, no CDEB), random weights.
        let mut base_cfg = DepthModelConfig::tiny();
        base_cfg.adapter_bottleneck = 0;
        base_cfg.cdeb = false;
        let device = Device::flex();
        let base = DepthAnything::init(&base_cfg, 77, &device).unwrap();
        let file = dir.join("foundation.safetensors");
        // Plus a block the candidate does not have (as a 12-block foundation under an 11-block model).
        let extra: Tensors = [("pretrained.blocks.4.norm1.weight".to_string(), (vec![32], vec![1.0; 32]))].into_iter().collect();
        std::fs::write(&file, weights::encode_model(&base, extra, HashMap::new())).unwrap();
        let file_t = weights::export_tensors(&base);
        // The candidate: DepthColNet with a narrower decoder.
        let mut small = DepthModelConfig::tiny();
        small.features = 4;
        small.out_channels = [4, 8, 8, 8];
        small.head_hidden = 4;
        let mut c = cfg(&dir, TrainMode::ExtensionsDecoder, 1);
        c.model_preset = None;
        c.model = Some(small.clone());
        c.train.init_weights = Some(file.clone());
        // Without the opt-in: today's error, one line naming the file and a tensor.
        let e = DepthTrainer::new(c.clone()).err().expect("strict load refuses a narrower decoder").to_string();
        assert!(e.contains("foundation.safetensors") && e.contains("depth_head.projects.0.weight"), "{e}");
        assert!(!e.contains('\n'), "{e}");
        // With it: matching tensors bit for bit, the others fresh and listed.
        c.train.init_partial = true;
        let tr = DepthTrainer::new(c.clone()).unwrap();
        let report = tr.init_report.clone().expect("a partial load reports");
        let got = weights::export_tensors(&tr.model().valid());
        let fresh_model = weights::export_tensors(&DepthAnything::init(&small, c.seed, &device).unwrap());
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
        let fresh_keys: Vec<&String> = report.fresh.iter().map(|(k, _)| k).collect();
        for (k, (shape, v)) in &got {
            match file_t.get(k) {
                Some((fs, fv)) if fs == shape => {
                    assert_eq!(bits(v), bits(fv), "{k}: not loaded bit for bit");
                    assert!(report.loaded.contains(k) && !fresh_keys.contains(&k), "{k}");
                }
                _ => {
                    assert_eq!(bits(v), bits(&fresh_model[k].1), "{k}: not the fresh initialisation");
                    assert!(fresh_keys.contains(&k) && !report.loaded.contains(k), "{k} not listed as fresh");
                }
            }
        }
        assert!(report.loaded.iter().any(|k| k == "pretrained.blocks.0.attn.qkv.weight"));
        assert!(!report.loaded.iter().any(|k| k == "depth_head.projects.0.bias"));
        // A decoder tensor whose shape happens to match is loaded too (projects.1: D → 8 in both).
        assert!(report.loaded.iter().any(|k| k == "depth_head.projects.1.weight"));
        let why = |k: &str| report.fresh.iter().find(|(f, _)| f == k).map(|(_, w)| w.clone()).unwrap_or_default();
        assert!(why("depth_head.scratch.layer2_rn.weight").contains("model [4, 8, 3, 3], file [8, 8, 3, 3]"), "{report:?}");
        assert_eq!(why("pretrained.blocks.0.adapter_attn.down.weight"), "not in the file");
        assert_eq!(report.ignored, ["pretrained.blocks.4.norm1.weight"], "{report:?}");
        assert_eq!(report.loaded.len() + report.fresh.len(), got.len());
        let line = report.summary();
        assert!(line.contains("initialised fresh") && line.contains("depth_head.scratch.layer1_rn.weight") && !line.contains('\n'), "{line}");
        // The opt-in without a file to load is a config error naming the field.
        c.train.init_weights = None;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("train.init_partial"), "{e}");
    }
}
