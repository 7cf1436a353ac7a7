//! The inference actor's perception: the domain's [`Perception`]
//! (`nav.depth_source`: ground truth or DepthColNet) over frames read in
//! place from a frame batch. Ground-truth depth slots are `f32` mm as bytes,
//! viewed in place when aligned (always with iceoryx2's loans) and decoded
//! into scratch otherwise; they give the target (ground truth) or only its
//! truth (DepthColNet).
//!
//! With DepthColNet the frames of every queued request are *staged* (RGB
//! copied out of the transport, truth computed in place), then predicted in
//! one batch split over `runtime.inference_threads` threads ([`FramePerception::flush`]).
//! The engine gives every frame the same bits whatever its batch or thread,
//! so batching across env actors does not change a run.

use anyhow::Context;
use colonav::config::ExperimentConfig;
use colonav::nav::{NavConfig, NavScratch, NavTarget};
use colonav::perception::{self, Perceived, Perception, truth_target};

use super::depth_pool::DepthPool;

/// The depth source of one inference actor.
pub struct FramePerception {
    inner: Perception,
    /// Decoded depth of unaligned slots.
    unaligned: Vec<Vec<f32>>,
    /// Staged RGB frames, `[n][w·h·3]`, and their size.
    staged: Vec<u8>,
    staged_n: usize,
    staged_size: (usize, usize),
    /// Predicted depth of the staged frames.
    pred: Vec<f32>,
    /// Worker threads of the batched network pass.
    pool: Option<DepthPool>,
    /// Bytes copied out of the transport (staged RGB, decoded depth).
    pub bytes_copied: u64,
}

impl FramePerception {
    /// The perception `cfg.nav.depth_source` selects (loads DepthColNet for
    /// `model`, with `runtime.inference_threads` workspaces).
    pub fn new(cfg: &ExperimentConfig) -> anyhow::Result<Self> {
        let inner = Perception::from_config(&cfg.nav).context("inference actor")?;
        let pool = if inner.is_ground_truth() { None } else { Some(DepthPool::new(cfg.runtime.depth_threads())?) };
        Ok(Self {
            inner,
            unaligned: Vec::new(),
            staged: Vec::new(),
            staged_n: 0,
            staged_size: (0, 0),
            pred: Vec::new(),
            pool,
            bytes_copied: 0,
        })
    }

    /// Whether frames are staged for a batched network pass ([`Self::stage`])
    /// rather than perceived at once ([`Self::perceive`]).
    pub fn batches(&self) -> bool {
        !self.inner.is_ground_truth()
    }

    /// The perceived frames of a batch (`rgb[i]`: RGB8 bytes, `depth[i]`:
    /// ground-truth `f32` mm as little-endian bytes), perceived now.
    pub fn perceive(
        &mut self,
        rgb: &[&[u8]],
        depth: &[&[u8]],
        width: usize,
        height: usize,
        nav: &NavConfig,
        scratch: &mut NavScratch,
    ) -> anyhow::Result<Vec<Perceived>> {
        let views = depth_views(depth, &mut self.unaligned, &mut self.bytes_copied);
        Ok(self.inner.perceive(nav, width, height, rgb, &views, scratch)?)
    }

    /// Stages a request's frames for the next [`Self::flush`] and returns
    /// their truths (the depth-quantile targets of the ground truth).
    pub fn stage(
        &mut self,
        rgb: &[&[u8]],
        depth: &[&[u8]],
        width: usize,
        height: usize,
        nav: &NavConfig,
        scratch: &mut NavScratch,
    ) -> anyhow::Result<Vec<NavTarget>> {
        perception::check_rgb(rgb, width, height)?;
        if self.staged_n > 0 && self.staged_size != (width, height) {
            anyhow::bail!("inference: frames of {width}x{height} after {}x{}", self.staged_size.0, self.staged_size.1);
        }
        self.staged_size = (width, height);
        let views = depth_views(depth, &mut self.unaligned, &mut self.bytes_copied);
        let truths = views.iter().map(|d| truth_target(nav, width, height, d, scratch)).collect::<Result<Vec<_>, _>>()?;
        for r in rgb {
            self.staged.extend_from_slice(r);
            self.bytes_copied += r.len() as u64;
        }
        self.staged_n += rgb.len();
        Ok(truths)
    }

    /// Frames staged since the last flush.
    pub fn staged(&self) -> usize {
        self.staged_n
    }

    /// Predicts every staged frame in one batch split over the workspaces'
    /// threads and returns their perceived targets in staging order.
    pub fn flush(&mut self, nav: &NavConfig, scratch: &mut NavScratch) -> anyhow::Result<Vec<NavTarget>> {
        let n = self.staged_n;
        if n == 0 {
            return Ok(Vec::new());
        }
        let (w, h) = self.staged_size;
        let (px, fb) = (w * h, 3 * w * h);
        let net = self.inner.net().expect("staging needs a network");
        let frames: Vec<&[u8]> = self.staged.chunks_exact(fb).collect();
        self.pred.resize(n * px, 0.0);
        self.pool.as_mut().expect("a network has a pool").predict(&net.engine, &frames, w, h, &mut self.pred);
        let targets = perception::predicted_targets(nav, w, h, &frames, net.output, &mut self.pred, scratch)?;
        self.staged.clear();
        self.staged_n = 0;
        Ok(targets)
    }
}

/// Ground-truth depth slots as `f32` views, decoding unaligned ones into
/// `unaligned` (and counting those bytes).
fn depth_views<'a>(depth: &[&'a [u8]], unaligned: &'a mut Vec<Vec<f32>>, copied: &mut u64) -> Vec<&'a [f32]> {
    unaligned.clear();
    for d in depth.iter().filter(|d| bytemuck::try_cast_slice::<u8, f32>(d).is_err()) {
        *copied += d.len() as u64;
        unaligned.push(d.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect());
    }
    let mut decoded = unaligned.iter();
    depth
        .iter()
        .map(|d| match bytemuck::try_cast_slice::<u8, f32>(d) {
            Ok(v) => v,
            Err(_) => decoded.next().expect("decoded above").as_slice(),
        })
        .collect()
}
