//! Where the inference actor's depth comes from: the renderer's ground truth
//! read in place from the frame batch, or DepthColNet's prediction from the
//! RGB frame (`runtime.depth_source`). The navigation target is then the
//! domain's `extract_target` (depth quantile, or dark lumen by `nav`).

use colonav::config::{DepthSource, ExperimentConfig};
use colonav::nav::{NavConfig, NavScratch, NavTarget, TargetInput, extract_target};

/// The depth source of one inference actor.
pub enum Perception {
    /// Ground-truth depth from the frame batch.
    GroundTruth {
        /// Used when a depth slot is not `f32`-aligned (never with iceoryx2).
        scratch: Vec<f32>,
    },
}

impl Perception {
    /// The perception `cfg.runtime.depth_source` selects.
    pub fn new(cfg: &ExperimentConfig) -> anyhow::Result<Self> {
        match cfg.runtime.depth_source {
            DepthSource::GroundTruth => Ok(Perception::GroundTruth { scratch: Vec::new() }),
            DepthSource::Model => anyhow::bail!(
                "runtime.depth_source = \"model\": the depth network is not wired into the inference actor yet; use \"ground_truth\""
            ),
        }
    }

    /// The navigation target of one frame (`rgb`: RGB8 bytes, `depth`: `f32` mm as bytes).
    pub fn target(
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
        }
    }
}
