//! The inference actor's perception: the domain's [`Perception`]
//! (`nav.depth_source`: ground truth or DepthColNet) over frames read in
//! place from a frame batch. Ground-truth depth slots are `f32` mm as bytes,
//! viewed in place when aligned (always with iceoryx2's loans) and decoded
//! into scratch otherwise; they give the target (ground truth) or only its
//! truth (DepthColNet).

use anyhow::Context;
use colonav::config::ExperimentConfig;
use colonav::nav::{NavConfig, NavScratch};
use colonav::perception::{Perceived, Perception};

/// The depth source of one inference actor.
pub struct FramePerception {
    inner: Perception,
    /// Decoded depth of unaligned slots.
    unaligned: Vec<Vec<f32>>,
}

impl FramePerception {
    /// The perception `cfg.nav.depth_source` selects (loads DepthColNet for `model`).
    pub fn new(cfg: &ExperimentConfig) -> anyhow::Result<Self> {
        let inner = Perception::from_config(&cfg.nav).context("inference actor")?;
        Ok(Self { inner, unaligned: Vec::new() })
    }

    /// The perceived frames of a batch (`rgb[i]`: RGB8 bytes, `depth[i]`:
    /// ground-truth `f32` mm as little-endian bytes).
    pub fn perceive(
        &mut self,
        rgb: &[&[u8]],
        depth: &[&[u8]],
        width: usize,
        height: usize,
        nav: &NavConfig,
        scratch: &mut NavScratch,
    ) -> anyhow::Result<Vec<Perceived>> {
        self.unaligned.clear();
        for d in depth.iter().filter(|d| bytemuck::try_cast_slice::<u8, f32>(d).is_err()) {
            self.unaligned.push(d.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect());
        }
        let mut decoded = self.unaligned.iter();
        let views: Vec<&[f32]> = depth
            .iter()
            .map(|d| match bytemuck::try_cast_slice::<u8, f32>(d) {
                Ok(v) => v,
                Err(_) => decoded.next().expect("decoded above").as_slice(),
            })
            .collect();
        Ok(self.inner.perceive(nav, width, height, rgb, &views, scratch)?)
    }
}
