//! Where the inference actor's depth comes from: the renderer's ground truth
//! read in place from the frame batch, or DepthColNet's prediction from the
//! RGB frame (`runtime.depth_source`). The navigation target is then the
//! domain's `extract_target` (depth quantile, or dark lumen by `nav`).
//!
//! A network's output only has to order pixels by depth: the quantile
//! levels are invariant to its (unknown) scale. Disparity outputs (imported
//! Depth Anything weights) are turned into depth as `1/(d + ε)` first.

use anyhow::Context;
use colonav::config::{DepthSource, ExperimentConfig};
use colonav::depth::{DepthModel, OutputKind};
use colonav::nav::{NavConfig, NavScratch, NavTarget, TargetInput, extract_target};

/// The depth source of one inference actor.
pub enum Perception {
    /// Ground-truth depth from the frame batch.
    GroundTruth {
        /// Used when a depth slot is not `f32`-aligned (never with iceoryx2).
        scratch: Vec<f32>,
    },
    /// DepthColNet on the RGB frames, one forward pass per frame batch.
    Model {
        /// The network.
        model: Box<DepthModel>,
        /// Predicted depth of the current batch, `[n, h, w]`.
        depth: Vec<f32>,
    },
}

/// `ε` of the disparity → depth conversion.
const DISPARITY_EPS: f32 = 1e-6;

impl Perception {
    /// The perception `cfg.runtime.depth_source` selects.
    pub fn new(cfg: &ExperimentConfig) -> anyhow::Result<Self> {
        match cfg.runtime.depth_source {
            DepthSource::GroundTruth => Ok(Perception::GroundTruth { scratch: Vec::new() }),
            DepthSource::Model => {
                let path = cfg.runtime.depth_weights.as_ref().context("runtime.depth_weights is required with depth_source = \"model\"")?;
                let model = DepthModel::load(path).with_context(|| format!("runtime.depth_weights = {}", path.display()))?;
                Ok(Perception::Model { model: Box::new(model), depth: Vec::new() })
            }
        }
    }

    /// The navigation targets of a batch of frames (`rgb[i]`: RGB8 bytes,
    /// `depth[i]`: ground-truth `f32` mm as bytes, read only by `GroundTruth`).
    pub fn targets(
        &mut self,
        rgb: &[&[u8]],
        depth: &[&[u8]],
        width: usize,
        height: usize,
        nav: &NavConfig,
        scratch: &mut NavScratch,
    ) -> anyhow::Result<Vec<NavTarget>> {
        match self {
            Perception::GroundTruth { .. } => {
                rgb.iter().zip(depth).map(|(r, d)| self.target(r, d, width, height, nav, scratch)).collect()
            }
            Perception::Model { model, depth: pred } => {
                let px = width * height;
                pred.resize(rgb.len() * px, 0.0);
                model.predict_batch(rgb, width, height, pred);
                if model.model.cfg.output == OutputKind::Disparity {
                    for d in pred.iter_mut() {
                        *d = 1.0 / (d.max(0.0) + DISPARITY_EPS);
                    }
                }
                rgb.iter()
                    .enumerate()
                    .map(|(i, r)| {
                        let input = TargetInput { width, height, depth: Some(&pred[i * px..(i + 1) * px]), rgb: Some(r) };
                        Ok(extract_target(nav, input, scratch)?)
                    })
                    .collect()
            }
        }
    }

    /// The navigation target of one frame from its ground-truth depth.
    fn target(
        &mut self,
        rgb: &[u8],
        depth: &[u8],
        width: usize,
        height: usize,
        nav: &NavConfig,
        scratch: &mut NavScratch,
    ) -> anyhow::Result<NavTarget> {
        match self {
            Perception::GroundTruth { scratch: tmp } => {
                let depth: &[f32] = match bytemuck::try_cast_slice(depth) {
                    Ok(d) => d,
                    Err(_) => {
                        tmp.clear();
                        tmp.extend(depth.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))));
                        tmp
                    }
                };
                let input = TargetInput { width, height, depth: Some(depth), rgb: Some(rgb) };
                Ok(extract_target(nav, input, scratch)?)
            }
            Perception::Model { .. } => unreachable!("model targets come in batches"),
        }
    }
}
