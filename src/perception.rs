//! Perception: the depth map the navigation target is extracted from
//! (`nav.depth_source`) — the renderer's ground truth, or DepthColNet's
//! prediction from the RGB frame (the paper's pipeline: RGB → DepthColNet →
//! depth → quantile target). Both engines and the evaluation go through here,
//! so a policy is trained and evaluated on the same perception.
//!
//! A network's output only has to order pixels by depth: the quantile levels
//! of [`crate::nav::depth_quantile_target`] are ranks, invariant to any
//! strictly increasing map of the depth (its unknown scale included; only
//! the constant-depth check is relative, so not shift-invariant). Disparity outputs (imported Depth
//! Anything weights) are turned into depth as `1/(max(d, 0) + ε)` first,
//! because disparity orders pixels the other way round.
//!
//! Every perceived frame also carries its *truth*: the depth-quantile target
//! of the ground-truth depth (the lumen as the paper's target defines it,
//! whatever `nav.target` and `nav.depth_source` are). Training may pay the
//! reward on it (`reward.target = "ground_truth"`: a privileged reward, as
//! simulators allow) and the evaluation reports `D_geo` on it as well, so a
//! perception error cannot pass for alignment.
//!
//! The model runs on the CPU with a fixed thread count, so its output — and
//! with it a run — is deterministic given the weights.

use std::path::PathBuf;

use crate::depth::engine::{DepthEngine, EngineOptions, Workspace};
use crate::depth::{DepthError, DepthModel, OutputKind};
use crate::nav::{
    DepthSource, NavConfig, NavError, NavScratch, NavTarget, TargetInput, TargetMethod, depth_quantile_target, extract_target,
};

pub use crate::depth::predict::{DISPARITY_EPS, disparity_to_depth};

/// The depth network named by `nav.depth_weights` could not be loaded.
#[derive(Debug, thiserror::Error)]
#[error("nav.depth_weights = {}: {source}", path.display())]
pub struct PerceptionError {
    /// The weight file.
    pub path: PathBuf,
    /// Why it did not load.
    #[source]
    pub source: DepthError,
}

/// What one frame gives a task: the target the agent perceives (from its
/// depth source and `nav.target`) and the truth, the depth-quantile target of
/// the ground-truth depth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perceived {
    /// The perceived navigation target `c_t` (observation, gate, reward by default).
    pub target: NavTarget,
    /// The depth-quantile target of the ground-truth depth.
    pub truth: NavTarget,
}

impl Perceived {
    /// A frame whose perceived target is the truth.
    pub fn exact(target: NavTarget) -> Self {
        Self { target, truth: target }
    }
}

/// The depth-quantile target (`nav.levels`, `nav.level`, `nav.region`) of a
/// `w × h` ground-truth depth map.
pub fn truth_target(nav: &NavConfig, w: usize, h: usize, depth: &[f32], scratch: &mut NavScratch) -> Result<NavTarget, NavError> {
    if w == 0 || h == 0 {
        return Err(NavError::EmptyImage { width: w, height: h });
    }
    if depth.len() != w * h {
        return Err(NavError::BadSize { what: "depth", got: depth.len(), expected: w * h, width: w, height: h });
    }
    Ok(depth_quantile_target(depth, w, h, nav.levels, nav.level, nav.region, scratch))
}

/// A frame perceived with ground-truth depth: the target by `nav.target`
/// (depth quantile or dark lumen) and its truth (the same target for the
/// depth quantile).
pub fn perceive_ground_truth(
    nav: &NavConfig,
    w: usize,
    h: usize,
    rgb: &[u8],
    depth: &[f32],
    scratch: &mut NavScratch,
) -> Result<Perceived, NavError> {
    let target = extract_target(nav, TargetInput { width: w, height: h, depth: Some(depth), rgb: Some(rgb) }, scratch)?;
    let truth = match nav.target {
        TargetMethod::DepthQuantile => target,
        TargetMethod::DarkLumen => truth_target(nav, w, h, depth, scratch)?,
    };
    Ok(Perceived { target, truth })
}

/// Checkpoint blob holding [`weights_digest`] of a learned-depth run.
pub const WEIGHTS_BLOB: &str = "depth_weights_fnv1a64";

/// FNV-1a of the depth network's weight bytes for `nav.depth_source =
/// "model"` (`None` for ground truth): a checkpoint keeps it, because the
/// network is part of the MDP but the config only names its file.
pub fn weights_digest(nav: &NavConfig) -> Result<Option<String>, PerceptionError> {
    match (nav.depth_source, &nav.depth_weights) {
        (DepthSource::Model, Some(path)) => {
            let bytes = std::fs::read(path)
                .map_err(|e| PerceptionError { path: path.clone(), source: DepthError::io(path, e) })?;
            Ok(Some(format!("{:016x}", crate::ppo::codec::fnv1a64(&bytes))))
        }
        _ => Ok(None),
    }
}

/// Checks a checkpoint's [`WEIGHTS_BLOB`] against the digest of the
/// configured network; the message names `nav.depth_weights`.
pub fn check_weights_digest(want: Option<&str>, blob: Option<&[u8]>) -> Result<(), String> {
    match (want, blob) {
        (None, _) => Ok(()),
        (Some(w), Some(b)) if b == w.as_bytes() => Ok(()),
        (Some(w), Some(b)) => Err(format!(
            "nav.depth_weights: the network's weights (digest {w}) differ from those the checkpoint was trained with ({})",
            String::from_utf8_lossy(b)
        )),
        (Some(_), None) => Err("nav.depth_weights: the checkpoint does not record which depth weights it was trained with".into()),
    }
}

/// The depth network of a [`Perception::Model`]: DepthColNet packed for the
/// rollout loop ([`DepthEngine`], `nav.depth_precision`, `nav.depth_head_size`).
pub struct DepthNet {
    /// The packed forward pass.
    pub engine: DepthEngine,
    /// What the network's output means.
    pub output: OutputKind,
}

impl DepthNet {
    /// Packs `model` with the engine options of `nav`.
    pub fn new(model: &DepthModel, nav: &NavConfig) -> Result<Self, DepthError> {
        Ok(Self { engine: DepthEngine::new(&model.model, engine_options(nav))?, output: model.model.cfg.output })
    }
}

/// The engine options `nav` selects: `nav.depth_precision`, `nav.depth_head_size`,
/// the fastest kernels this CPU runs for that precision.
pub fn engine_options(nav: &NavConfig) -> EngineOptions {
    EngineOptions { precision: nav.depth_precision, isa: None, head_size: nav.depth_head_size }
}

/// The depth source of a set of tasks. See the module docs.
pub enum Perception {
    /// Ground-truth depth as rendered.
    GroundTruth,
    /// DepthColNet on the RGB frames, one forward pass per batch of frames.
    Model {
        /// The network.
        net: Box<DepthNet>,
        /// The engine's buffers.
        ws: Box<Workspace>,
        /// Predicted depth of the current batch, `[n, h, w]`.
        depth: Vec<f32>,
    },
}

impl Perception {
    /// The perception `nav.depth_source` selects; loads the weights for `model`.
    pub fn from_config(nav: &NavConfig) -> Result<Self, PerceptionError> {
        match nav.depth_source {
            DepthSource::GroundTruth => Ok(Perception::GroundTruth),
            DepthSource::Model => {
                // `NavConfig::validate` guarantees the path.
                let path = nav.depth_weights.clone().unwrap_or_default();
                let err = |source| PerceptionError { path: path.clone(), source };
                let model = DepthModel::load(&path).map_err(err)?;
                Ok(Perception::model(DepthNet::new(&model, nav).map_err(err)?))
            }
        }
    }

    /// A model perception around an already packed network.
    pub fn model(net: DepthNet) -> Self {
        Perception::Model { net: Box::new(net), ws: Box::default(), depth: Vec::new() }
    }

    /// `true` for ground-truth depth.
    pub fn is_ground_truth(&self) -> bool {
        matches!(self, Perception::GroundTruth)
    }

    /// The network of a model perception.
    pub fn net(&self) -> Option<&DepthNet> {
        match self {
            Perception::GroundTruth => None,
            Perception::Model { net, .. } => Some(net),
        }
    }

    /// The perceived frames of a batch of `width × height` frames: `rgb[i]`
    /// RGB8 bytes, `depth[i]` the ground-truth depth in mm; with
    /// [`Perception::Model`] one forward pass predicts every frame's depth from
    /// its RGB first, and the ground truth only gives the truth.
    pub fn perceive(
        &mut self,
        nav: &NavConfig,
        width: usize,
        height: usize,
        rgb: &[&[u8]],
        depth: &[&[f32]],
        scratch: &mut NavScratch,
    ) -> Result<Vec<Perceived>, NavError> {
        assert_eq!(rgb.len(), depth.len(), "one depth map per frame");
        match self {
            Perception::GroundTruth => {
                rgb.iter().zip(depth).map(|(r, d)| perceive_ground_truth(nav, width, height, r, d, scratch)).collect()
            }
            Perception::Model { net, ws, depth: pred } => {
                check_rgb(rgb, width, height)?;
                pred.resize(rgb.len() * width * height, 0.0);
                net.engine.predict(rgb, width, height, pred, ws);
                let targets = predicted_targets(nav, width, height, rgb, net.output, pred, scratch)?;
                targets
                    .into_iter()
                    .zip(depth)
                    .map(|(target, gt)| Ok(Perceived { target, truth: truth_target(nav, width, height, gt, scratch)? }))
                    .collect()
            }
        }
    }
}

/// Every frame is `3·width·height` bytes.
pub fn check_rgb(rgb: &[&[u8]], width: usize, height: usize) -> Result<(), NavError> {
    let px = width * height;
    match rgb.iter().find(|r| r.len() != 3 * px) {
        Some(bad) => Err(NavError::BadSize { what: "rgb", got: bad.len(), expected: 3 * px, width, height }),
        None => Ok(()),
    }
}

/// The perceived targets of a batch whose depth the network has predicted
/// (`pred [n, height, width]`, the raw output: disparity outputs are turned
/// into depth here, in place); `rgb` serves `nav.target`s that read colour.
pub fn predicted_targets(
    nav: &NavConfig,
    width: usize,
    height: usize,
    rgb: &[&[u8]],
    output: OutputKind,
    pred: &mut [f32],
    scratch: &mut NavScratch,
) -> Result<Vec<NavTarget>, NavError> {
    let px = width * height;
    assert_eq!(pred.len(), rgb.len() * px, "one predicted map per frame");
    if output == OutputKind::Disparity {
        for d in pred.iter_mut() {
            *d = disparity_to_depth(*d);
        }
    }
    rgb.iter()
        .enumerate()
        .map(|(i, r)| {
            let d = &pred[i * px..(i + 1) * px];
            extract_target(nav, TargetInput { width, height, depth: Some(d), rgb: Some(r) }, scratch)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::depth::{DepthAnything, DepthModelConfig};
    use burn::tensor::Device;
    use crate::nav::{TargetMethod, depth_quantile_target};

    fn tiny_model(output: OutputKind) -> DepthNet {
        let device = Device::flex();
        let mut cfg = DepthModelConfig::tiny();
        cfg.output = output;
        DepthNet::new(&DepthModel::new(DepthAnything::init(&cfg, 3, &device).unwrap(), device), &NavConfig::default()).unwrap()
    }

    /// The network's raw prediction of a batch.
    fn predict(net: &DepthNet, r: &[&[u8]], w: usize, h: usize) -> Vec<f32> {
        let mut pred = vec![0.0; r.len() * w * h];
        net.engine.predict(r, w, h, &mut pred, &mut Workspace::default());
        pred
    }

    fn frame(w: usize, h: usize, k: usize) -> Vec<u8> {
        (0..w * h * 3).map(|i| ((i * (k + 5) + 17 * k) % 251) as u8).collect()
    }

    #[test]
    fn ground_truth_targets_equal_extract_target_frame_by_frame() {
        let nav = NavConfig::default();
        let (w, h) = (12, 10);
        let depths: Vec<Vec<f32>> = (0..3).map(|k| (0..w * h).map(|i| ((i * (k + 2)) % 37) as f32 + 1.0).collect()).collect();
        let rgbs: Vec<Vec<u8>> = (0..3).map(|k| frame(w, h, k)).collect();
        let mut p = Perception::GroundTruth;
        let mut scratch = NavScratch::new();
        let r: Vec<&[u8]> = rgbs.iter().map(Vec::as_slice).collect();
        let d: Vec<&[f32]> = depths.iter().map(Vec::as_slice).collect();
        let got = p.perceive(&nav, w, h, &r, &d, &mut scratch).unwrap();
        for (k, t) in got.iter().enumerate() {
            let want = depth_quantile_target(&depths[k], w, h, nav.levels, nav.level, nav.region, &mut scratch);
            assert_eq!(*t, Perceived::exact(want));
        }
    }

    #[test]
    fn model_targets_come_from_the_predicted_depth_not_the_ground_truth() {
        let nav = NavConfig::default();
        let (w, h) = (20, 16);
        let model = tiny_model(OutputKind::Depth);
        let rgbs: Vec<Vec<u8>> = (0..2).map(|k| frame(w, h, k)).collect();
        let r: Vec<&[u8]> = rgbs.iter().map(Vec::as_slice).collect();
        let pred = predict(&model, &r, w, h);
        let mut scratch = NavScratch::new();
        let want: Vec<NavTarget> = (0..2)
            .map(|k| depth_quantile_target(&pred[k * w * h..(k + 1) * w * h], w, h, nav.levels, nav.level, nav.region, &mut scratch))
            .collect();
        // Ground truth that would give a different answer: ignored by the model path.
        let gt: Vec<Vec<f32>> = (0..2).map(|_| (0..w * h).map(|i| (i % w) as f32 + 1.0).collect()).collect();
        let d: Vec<&[f32]> = gt.iter().map(Vec::as_slice).collect();
        let truth: Vec<NavTarget> =
            gt.iter().map(|g| depth_quantile_target(g, w, h, nav.levels, nav.level, nav.region, &mut scratch)).collect();
        let mut p = Perception::model(model);
        assert!(!p.is_ground_truth());
        let got = p.perceive(&nav, w, h, &r, &d, &mut scratch).unwrap();
        assert_eq!(got.iter().map(|s| s.target).collect::<Vec<_>>(), want);
        assert_eq!(got.iter().map(|s| s.truth).collect::<Vec<_>>(), truth, "the truth comes from the ground truth");
        assert_ne!(want, truth);
    }

    #[test]
    fn disparity_output_is_inverted_before_the_quantiles() {
        let nav = NavConfig::default();
        let (w, h) = (20, 16);
        let model = tiny_model(OutputKind::Disparity);
        let rgb = frame(w, h, 1);
        let disp = predict(&model, &[&rgb], w, h);
        let depth: Vec<f32> = disp.iter().map(|d| 1.0 / (d.max(0.0) + 1e-6)).collect();
        let mut scratch = NavScratch::new();
        let want = depth_quantile_target(&depth, w, h, nav.levels, nav.level, nav.region, &mut scratch);
        let mut p = Perception::model(model);
        let gt = vec![1.0f32; w * h];
        let got = p.perceive(&nav, w, h, &[&rgb], &[&gt], &mut scratch).unwrap();
        assert_eq!(got[0].target, want);
    }

    #[test]
    fn a_wrongly_sized_frame_is_an_error_not_a_panic() {
        let mut p = Perception::model(tiny_model(OutputKind::Depth));
        let nav = NavConfig { target: TargetMethod::DepthQuantile, ..NavConfig::default() };
        let err = p.perceive(&nav, 8, 8, &[&[0u8; 10]], &[&[]], &mut NavScratch::new()).unwrap_err();
        assert!(matches!(err, NavError::BadSize { what: "rgb", got: 10, expected: 192, .. }), "{err:?}");
    }

    #[test]
    fn the_truth_of_a_dark_lumen_frame_is_the_depth_quantile_target() {
        let nav = NavConfig { target: TargetMethod::DarkLumen, ..NavConfig::default() };
        let (w, h) = (12, 10);
        let depth: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 + 1.0).collect(); // far at the right
        let rgb = frame(w, h, 2);
        let mut scratch = NavScratch::new();
        let s = perceive_ground_truth(&nav, w, h, &rgb, &depth, &mut scratch).unwrap();
        assert_eq!(s.truth, depth_quantile_target(&depth, w, h, nav.levels, nav.level, nav.region, &mut scratch));
        assert_eq!(s.target.source, crate::nav::TargetSource::DarkLumen);
        assert!(s.truth.x > 0.5 * w as f32, "the truth lies toward the far side");
    }

    #[test]
    fn a_missing_weight_file_names_the_field_and_the_path() {
        let nav = NavConfig {
            depth_source: DepthSource::Model,
            depth_weights: Some("/nonexistent/weights.safetensors".into()),
            ..NavConfig::default()
        };
        let err = Perception::from_config(&nav).err().expect("missing file");
        let msg = err.to_string();
        assert!(msg.starts_with("nav.depth_weights = /nonexistent/weights.safetensors: "), "{msg}");
    }
}
