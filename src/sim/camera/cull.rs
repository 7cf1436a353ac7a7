//! Stage 1, **cull**: frustum culling of the chunks by their bounding
//! spheres, the level-of-detail choice, and the front-to-back order.

use super::chunks::{Chunk, LOD_STEPS};
use super::view::View;
use glam::Vec3;

/// A coarse level is used only where its ring step projects to at most this
/// many pixels (`step · Δs · f / distance`), so its quads stay sub-pixel.
pub(super) const LOD_MAX_PIXELS: f32 = 1.0;
/// …and where the skipped vertices lie at most this far from the coarse
/// surface, mm (absolute: near grazing walls the depth error is about
/// `deviation / distance-to-facet-plane`, and that distance is the lumen
/// radius scale, ~20 mm, wherever the wall is seen; 0.02 mm keeps it ≈ 0.1 %).
pub(super) const LOD_MAX_DEVIATION_MM: f32 = 0.02;
/// …and at most this fraction of the chunk's distance (silhouette shift
/// `deviation · f / distance` far below a pixel).
pub(super) const LOD_MAX_RELATIVE_DEVIATION: f32 = 0.002;

/// A chunk that survived frustum culling, with its camera-space sphere and
/// the ring step it is drawn with (1: full detail, else an entry of
/// [`LOD_STEPS`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct VisibleChunk {
    pub(super) index: u32,
    pub(super) centre: Vec3,
    pub(super) radius: f32,
    pub(super) step: u32,
}

/// Stage 1, **cull**: keeps the chunks whose bounding sphere meets the view
/// frustum (between the near and far planes, inside the four side planes).
#[inline(never)]
pub(super) fn cull(chunks: &[Chunk], view: &View, visible: &mut Vec<VisibleChunk>) {
    visible.clear();
    let tx = view.intr.cx / view.intr.fx;
    let ty = view.intr.cy / view.intr.fy;
    let (nx, ny) = (1.0 / (1.0 + tx * tx).sqrt(), 1.0 / (1.0 + ty * ty).sqrt());
    for (i, ch) in chunks.iter().enumerate() {
        let c = view.to_cam * (ch.centre - view.position);
        let r = ch.radius;
        let outside = c.z + r < view.near
            || c.z - r > view.far
            || (c.x - tx * c.z) * nx > r
            || (-c.x - tx * c.z) * nx > r
            || (c.y - ty * c.z) * ny > r
            || (-c.y - ty * c.z) * ny > r;
        if !outside {
            visible.push(VisibleChunk { index: i as u32, centre: c, radius: r, step: 1 });
        }
    }
}

/// Stage 1b, **level of detail**: draws a visible wall chunk with the
/// coarsest ring step of [`LOD_STEPS`] whose ring spacing projects to at most
/// [`LOD_MAX_PIXELS`] and whose deviation from the exact mesh is within
/// [`LOD_MAX_DEVIATION_MM`] and [`LOD_MAX_RELATIVE_DEVIATION`] of the chunk's
/// nearest possible distance. Only a function of the chunk and the camera-space
/// sphere, so the choice is deterministic.
#[inline(never)]
pub(super) fn choose_lod(chunks: &[Chunk], view: &View, per_ring: usize, visible: &mut [VisibleChunk]) {
    let f = view.intr.fx.max(view.intr.fy);
    for v in visible.iter_mut() {
        let Some(lod) = chunks[v.index as usize].lod else { continue };
        let d = v.centre.length() - v.radius;
        if d.is_nan() || d <= 0.0 || per_ring == 0 {
            continue;
        }
        for (li, &k) in LOD_STEPS.iter().enumerate().rev() {
            let dev = lod.deviation[li];
            if k as f32 * lod.ring_step * f <= LOD_MAX_PIXELS * d && dev <= LOD_MAX_DEVIATION_MM && dev <= LOD_MAX_RELATIVE_DEVIATION * d {
                v.step = k as u32;
                break;
            }
        }
    }
}

/// Orders visible chunks by the nearest distance their sphere can have, so
/// near walls fill the z-buffer first (early rejection, occlusion culling).
pub(super) fn sort_front_to_back(visible: &mut [VisibleChunk]) {
    visible.sort_unstable_by(|a, b| {
        let ka = a.centre.length() - a.radius;
        let kb = b.centre.length() - b.radius;
        ka.total_cmp(&kb).then(a.index.cmp(&b.index))
    });
}
