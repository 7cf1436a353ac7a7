//! Stage 3, **rasterize**: chunks front to back with occlusion culling,
//! sub-pixel quad and triangle rejection, near-plane clipping, watertight
//! edge functions and the z-buffer of `(1/z, triangle id, weights)`.

use super::chunks::{Chunk, ChunkLod};
use super::cull::VisibleChunk;
use super::simd::SimdLevel;
use super::transform::{CamVertex, PixelSpan, ScreenVertex};
use super::view::View;
use crate::sim::mesh::TubeMesh;

/// Sentinel triangle id of a pixel that sees no wall.
pub(super) const NO_TRIANGLE: u32 = u32::MAX;

/// Side of a square occlusion tile, pixels.
pub(super) const TILE: usize = 8;
/// Chunks rasterized between refreshes of the occlusion tiles.
pub(super) const TILE_REFRESH_CHUNKS: usize = 3;

/// The z-buffer: per pixel the largest `1/z` seen so far, its triangle and
/// the perspective weights `λ₁/z, λ₂/z` of the triangle's second and third
/// vertices (NaN for clipped triangles, whose barycentrics are recomputed when
/// shading), plus coarse tiles holding the smallest `1/z` of their pixels (for
/// conservative occlusion tests).
pub(super) struct ZBuffer<'a> {
    pub(super) inv_z: &'a mut [f32],
    pub(super) ids: &'a mut [u32],
    pub(super) weights: &'a mut [[f32; 2]],
    pub(super) tiles: &'a mut [f32],
    pub(super) width: usize,
    pub(super) height: usize,
    pub(super) tiles_x: usize,
}

impl<'a> ZBuffer<'a> {
    /// Clears the buffers to "nothing nearer than the far plane".
    pub(super) fn reset(inv_z: &'a mut Vec<f32>, ids: &'a mut Vec<u32>, weights: &'a mut Vec<[f32; 2]>, tiles: &'a mut Vec<f32>, view: &View) -> Self {
        let (w, h) = (view.intr.width, view.intr.height);
        let (tx, ty) = (w.div_ceil(TILE), h.div_ceil(TILE));
        let far = 1.0 / view.far;
        inv_z.clear();
        inv_z.resize(w * h, far);
        ids.clear();
        ids.resize(w * h, NO_TRIANGLE);
        weights.clear();
        weights.resize(w * h, [f32::NAN; 2]);
        tiles.clear();
        tiles.resize(tx * ty, far);
        Self { inv_z, ids, weights, tiles, width: w, height: h, tiles_x: tx }
    }

    /// Recomputes the smallest `1/z` of the tiles meeting the pixel rectangle
    /// `[x0, x1] × [y0, y1]` (inclusive) from the pixels. The z-buffer never
    /// holds NaN (it starts at `1/far` and only `iz > old` is written), so a
    /// plain compare-select minimum (vectorizable) is exact.
    pub(super) fn refresh_tiles(&mut self, [x0, y0, x1, y1]: [usize; 4]) {
        for ty in y0 / TILE..(y1 / TILE + 1).min(self.height.div_ceil(TILE)) {
            for tx in x0 / TILE..(x1 / TILE + 1).min(self.tiles_x) {
                let (px0, px1) = (tx * TILE, ((tx + 1) * TILE).min(self.width));
                let mut m = f32::INFINITY;
                for y in ty * TILE..((ty + 1) * TILE).min(self.height) {
                    m = self.inv_z[y * self.width + px0..y * self.width + px1].iter().fold(m, |m, &v| if v < m { v } else { m });
                }
                self.tiles[ty * self.tiles_x + tx] = m;
            }
        }
    }

    /// True if every pixel in the rectangle `[x0, x1] × [y0, y1]` already holds
    /// a surface nearer than `1/z = iz_max`, i.e. nothing at `1/z ≤ iz_max`
    /// inside it can be visible.
    pub(super) fn occluded(&self, [x0, y0, x1, y1]: [usize; 4], iz_max: f32) -> bool {
        for ty in y0 / TILE..y1 / TILE + 1 {
            for tx in x0 / TILE..x1 / TILE + 1 {
                if self.tiles[ty * self.tiles_x + tx] <= iz_max {
                    return false;
                }
            }
        }
        true
    }

    /// Depth test and write of one pixel.
    #[inline(always)]
    pub(super) fn plot(&mut self, pixel: usize, iz: f32, id: u32, weights: [f32; 2]) {
        if iz > self.inv_z[pixel] {
            self.inv_z[pixel] = iz;
            self.weights[pixel] = weights;
            self.ids[pixel] = id;
        }
    }
}

/// Stage 3, **rasterize**: draws the visible chunks front to back, skipping
/// chunks hidden behind what is already drawn.
#[inline(never)]
pub(super) fn rasterize(geo: &Geometry, visible: &[VisibleChunk], view: &View, zb: &mut ZBuffer, cands: &mut Vec<Candidate>) {
    let whole = [0, 0, zb.width - 1, zb.height - 1];
    // Pixels drawn since the last tile refresh lie in this rectangle.
    let mut dirty: Option<[usize; 4]> = None;
    for (k, v) in visible.iter().enumerate() {
        if k > 0
            && k % TILE_REFRESH_CHUNKS == 0
            && let Some(rect) = dirty.take()
        {
            zb.refresh_tiles(rect);
        }
        let footprint = sphere_footprint(v, view);
        if let Some((rect, iz_max)) = footprint
            && zb.occluded(rect, iz_max)
        {
            continue;
        }
        // A chunk only covers pixels inside its sphere's footprint.
        let rect = footprint.map_or(whole, |(r, _)| r);
        dirty = Some(dirty.map_or(rect, |d| [d[0].min(rect[0]), d[1].min(rect[1]), d[2].max(rect[2]), d[3].max(rect[3])]));
        let ch = &geo.chunks[v.index as usize];
        // A sphere reaching the near plane (no footprint) may hold triangles
        // entirely behind it, which draw nothing: those are not made
        // candidates. Any other chunk has none (the test is skipped there).
        let behind = footprint.is_none().then_some(view.near);
        cands.clear();
        let marker = match (ch.lod, geo.grid) {
            (Some(lod), _) if v.step > 1 => {
                draw_coarse_chunk(geo, &lod, v.step as usize, behind, zb, cands);
                Some(coarse_weights(v.step as usize))
            }
            (_, Some(p)) if (ch.tri_end as usize) <= geo.mesh.cap_start => {
                draw_grid_chunk(geo, ch, p, behind, zb, cands);
                None
            }
            _ => {
                draw_triangles(geo, ch.tri_start..ch.tri_end, behind, zb, cands);
                None
            }
        };
        flush(geo, cands, marker, view, zb);
    }
}

/// A triangle of the chunk being drawn that passed the sub-pixel rejection:
/// its vertices, id and pixel-centre bounds, in draw order.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Candidate {
    pub(super) tri: [u32; 3],
    pub(super) id: u32,
    pub(super) bounds: [u32; 4],
}

/// Draws a chunk's candidates in order: the scalar and SSE2 levels one by
/// one ([`draw_triangle`]), AVX2 / AVX-512 in blocks ([`flush_lanes`]), which
/// give the same z-buffer bit for bit. `marker` replaces the raster weights
/// (coarse chunks, see [`coarse_weights`]).
#[inline(always)]
fn flush(geo: &Geometry, cands: &[Candidate], marker: Option<[f32; 2]>, view: &View, zb: &mut ZBuffer) {
    match geo.level {
        // Under SSE2 the 16-lane loop (no gathers) measured more instructions
        // than one triangle at a time (callgrind), so SSE2 keeps that path.
        SimdLevel::Scalar | SimdLevel::Sse2 => {
            for c in cands {
                draw_triangle(c.tri, c.id, c.bounds.map(|b| b as usize), marker, geo.verts, view, geo.simd, zb);
            }
        }
        #[cfg(target_arch = "x86_64")]
        // SAFETY: a renderer only holds levels `SimdLevel::available` reported.
        SimdLevel::Avx512 => unsafe { flush_avx512(cands, geo.verts, marker, view, zb) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        SimdLevel::Avx2 => unsafe { flush_avx2(cands, geo.verts, marker, view, zb) },
        #[cfg(not(target_arch = "x86_64"))]
        _ => flush_lanes::<CANDIDATE_BLOCK_AVX2>(cands, geo.verts, marker, view, zb),
    }
}

/// [`flush_lanes`] with AVX-512 enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2")]
unsafe fn flush_avx512(cands: &[Candidate], verts: &[CamVertex], marker: Option<[f32; 2]>, view: &View, zb: &mut ZBuffer) {
    flush_lanes::<CANDIDATE_BLOCK_AVX512>(cands, verts, marker, view, zb)
}

/// [`flush_lanes`] with AVX2 enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn flush_avx2(cands: &[Candidate], verts: &[CamVertex], marker: Option<[f32; 2]>, view: &View, zb: &mut ZBuffer) {
    flush_lanes::<CANDIDATE_BLOCK_AVX2>(cands, verts, marker, view, zb)
}

/// Candidates per block of [`flush_lanes`]: one register of `f32` lanes
/// (a chunk's last block is padded, so wider blocks waste more lanes).
const CANDIDATE_BLOCK_AVX512: usize = 16;
const CANDIDATE_BLOCK_AVX2: usize = 8;

/// Draws candidates block by block. The lane loop also keeps every lane's
/// [`raster_triangle`] set-up (edges, `1/z` weights, facing), so a triangle
/// in front of the near plane that is not on the fast path goes straight to
/// the row loop `raster_triangle` would run, with the same values. Most
/// far-wall triangles lie in front of the near plane and have a bounding box
/// of at most 2×2 pixel centres: for those the lane loop runs [`raster_triangle`]'s operations (back-face
/// test, edge functions, tie rule, `1/z` and weights — the same operations
/// as [`raster_rows`], branch-free) at the box's (up to) four centres, for
/// all lanes at once, as well as [`draw_triangle`]'s first exit (triangles
/// entirely behind the near plane). Then, in candidate order, each lane
/// either plots its covered centres (row-major, as [`raster_rows`] does),
/// is skipped, or goes through [`draw_triangle`]. The z-buffer therefore
/// sees the very same writes in the same order as drawing the candidates one
/// by one.
#[inline(always)]
fn flush_lanes<const N: usize>(cands: &[Candidate], verts: &[CamVertex], marker: Option<[f32; 2]>, view: &View, zb: &mut ZBuffer) {
    let near = view.near;
    let w = zb.width;
    // Clamping in `u32` (the index type) vectorizes; `last` saturates, so the
    // clamp is a no-op for any buffer of more than `u32::MAX` vertices.
    let last = verts.len().saturating_sub(1).min(u32::MAX as usize) as u32;
    if cands.is_empty() || verts.is_empty() {
        return;
    }
    for block in cands.chunks(N) {
        let m = block.len();
        // Per lane: bit 0..4 = centre (x0, y0), (x0+1, y0), (x0, y0+1), (x0+1, y0+1) covered.
        let (mut fast, mut skip, mut hit) = ([false; N], [false; N], [0u8; N]);
        let mut pixel = [0u32; N];
        let (mut izs, mut q1s, mut q2s) = ([[0f32; N]; 4], [[0f32; N]; 4], [[0f32; N]; 4]);
        // Per lane, the set-up `raster_triangle` would compute again for a
        // triangle in front of the near plane that is not on the fast path.
        let (mut front_l, mut facing_l) = ([false; N], [false; N]);
        let (mut e_ox, mut e_oy, mut e_dx, mut e_dy, mut e_sign) = ([[0f32; N]; 3], [[0f32; N]; 3], [[0f32; N]; 3], [[0f32; N]; 3], [[0f32; N]; 3]);
        let mut e_ties = [[false; N]; 3];
        let mut wts = [[0f32; N]; 3];
        for l in 0..N {
            // Lanes past the block's end repeat its first candidate (never applied).
            let c = if l < m { block[l] } else { block[0] };
            // SAFETY: indices clamped to `last < verts.len()` (a no-op for valid meshes).
            let vx = |k: usize| unsafe { *verts.get_unchecked(c.tri[k].min(last) as usize) };
            let (c0, c1, c2) = (vx(0), vx(1), vx(2));
            let front = (c0.p.z >= near) & (c1.p.z >= near) & (c2.p.z >= near);
            // `draw_triangle`'s first exit: entirely behind the near plane.
            skip[l] = (c0.p.z < near) & (c1.p.z < near) & (c2.p.z < near);
            let [x0, y0, x1, y1] = c.bounds;
            let (wide, tall) = (x1 > x0, y1 > y0);
            fast[l] = front & (x1 <= x0 + 1) & (y1 <= y0 + 1);
            let v = [c0.screen(), c1.screen(), c2.screen()];
            let area = (v[1].x - v[0].x) * (v[2].y - v[0].y) - (v[1].y - v[0].y) * (v[2].x - v[0].x);
            let facing = area < 0.0;
            let (a, b, cc) = (v[0], v[2], v[1]);
            let area = -area;
            let (ea, eb, ec) = (Edge::new(b, cc), Edge::new(cc, a), Edge::new(a, b));
            let inv_area = 1.0 / area;
            let (wa, wb, wc) = (a.iz * inv_area, b.iz * inv_area, cc.iz * inv_area);
            front_l[l] = front;
            facing_l[l] = facing;
            for (k, e) in [ea, eb, ec].iter().enumerate() {
                (e_ox[k][l], e_oy[k][l], e_dx[k][l], e_dy[k][l], e_sign[k][l], e_ties[k][l]) = (e.ox, e.oy, e.dx, e.dy, e.sign, e.owns_ties);
            }
            (wts[0][l], wts[1][l], wts[2][l]) = (wa, wb, wc);
            let (px0, px1) = (x0 as usize as f32 + 0.5, (x0 + 1) as usize as f32 + 0.5);
            let (py0, py1) = (y0 as usize as f32 + 0.5, (y0 + 1) as usize as f32 + 0.5);
            let rows = [(ea.row(py0), eb.row(py0), ec.row(py0)), (ea.row(py1), eb.row(py1), ec.row(py1))];
            let mut bits = 0u8;
            for k in 0..4 {
                let (ra, rb, rc) = rows[k >> 1];
                let px = if k & 1 == 0 { px0 } else { px1 };
                let (fa, fb, fc) = (ea.eval(ra, px), eb.eval(rb, px), ec.eval(rc, px));
                let inside = ea.inside(fa) & eb.inside(fb) & ec.inside(fc);
                let in_box = (k & 1 == 0 || wide) & (k & 2 == 0 || tall);
                let (qa, qb, qc) = (fa * wa, fb * wb, fc * wc);
                bits |= u8::from(facing & inside & in_box) << k;
                izs[k][l] = qa + qb + qc;
                (q1s[k][l], q2s[k][l]) = (qc, qb);
            }
            hit[l] = bits;
            pixel[l] = y0 * w as u32 + x0;
        }
        for l in 0..m {
            let c = block[l];
            if skip[l] {
                // Entirely behind the near plane: `draw_triangle` draws nothing.
                continue;
            }
            if !fast[l] && front_l[l] {
                // `draw_triangle` → `raster_triangle` with the lane's set-up: a
                // back face draws nothing, a box of one centre is on the fast path.
                if facing_l[l] {
                    let edge = |k: usize| Edge { ox: e_ox[k][l], oy: e_oy[k][l], dx: e_dx[k][l], dy: e_dy[k][l], sign: e_sign[k][l], owns_ties: e_ties[k][l] };
                    let mut plot = |px: usize, iz: f32, q: [f32; 2]| zb.plot(px, iz, c.id, marker.unwrap_or(q));
                    let weights = [wts[0][l], wts[1][l], wts[2][l]];
                    raster_box([edge(0), edge(1), edge(2)], weights, c.bounds.map(|b| b as usize), w, true, &mut plot);
                }
                continue;
            }
            if !fast[l] {
                draw_triangle(c.tri, c.id, c.bounds.map(|b| b as usize), marker, verts, view, true, zb);
                continue;
            }
            let mut bits = hit[l];
            while bits != 0 {
                let k = bits.trailing_zeros() as usize;
                let px = pixel[l] as usize + (k & 1) + (k >> 1) * w;
                zb.plot(px, izs[k][l], c.id, marker.unwrap_or([q1s[k][l], q2s[k][l]]));
                bits &= bits - 1;
            }
        }
    }
}

/// What the rasterizer reads: the mesh, its chunks and the transformed vertices.
pub(super) struct Geometry<'a> {
    pub(super) mesh: &'a TubeMesh,
    pub(super) chunks: &'a [Chunk],
    pub(super) grid: Option<usize>,
    pub(super) verts: &'a [CamVertex],
    pub(super) spans: &'a [PixelSpan],
    /// Use the SSE2 paths (else the scalar references).
    pub(super) simd: bool,
    /// The instruction-set level of the candidate batches ([`flush`]).
    pub(super) level: SimdLevel,
}

/// Draws a range of triangles, each first tested by its vertices' pixel spans
/// and, with `behind = Some(near)`, dropped if it lies entirely behind the
/// near plane ([`entirely_behind`]: it would draw nothing).
#[inline(always)]
pub(super) fn draw_triangles(geo: &Geometry, tris: std::ops::Range<u32>, behind: Option<f32>, zb: &ZBuffer, cands: &mut Vec<Candidate>) {
    let (w, h) = (zb.width, zb.height);
    let spans = geo.spans;
    for t in tris {
        let tri = geo.mesh.indices[t as usize];
        if let Some(near) = behind
            && entirely_behind(tri, geo.verts, near)
        {
            continue;
        }
        if let Some(bounds) = PixelSpan::bounds_u32([spans[tri[0] as usize], spans[tri[1] as usize], spans[tri[2] as usize]], w, h, geo.simd) {
            cands.push(Candidate { tri, id: t, bounds });
        }
    }
}

/// Draws a wall chunk at the coarse level with ring step `k` (see
/// [`ChunkLod`]), quad by quad with the same sub-pixel rejection as
/// [`draw_grid_chunk`]. Pixels get the id of the fine triangle the coarse one
/// was derived from and [`coarse_weights`]`(k)`.
pub(super) fn draw_coarse_chunk(geo: &Geometry, lod: &ChunkLod, k: usize, behind: Option<f32>, zb: &ZBuffer, cands: &mut Vec<Candidate>) {
    let (w, h) = (zb.width, zb.height);
    let p = geo.mesh.per_ring;
    let spans = geo.spans;
    let first = lod.first_ring as usize;
    for i in (first..first + lod.gaps as usize).step_by(k) {
        let (row_a, row_b) = (&spans[i * p..(i + 1) * p], &spans[(i + k) * p..(i + k + 1) * p]);
        for_each_hit_quad(row_a, row_b, w, h, geo.simd, |j| {
            for t in 2 * (i * p + j)..2 * (i * p + j) + 2 {
                let tri = coarse_triangle(geo.mesh.indices[t], i, k, p);
                if let Some(near) = behind
                    && entirely_behind(tri, geo.verts, near)
                {
                    continue;
                }
                if let Some(bounds) = PixelSpan::bounds_u32([spans[tri[0] as usize], spans[tri[1] as usize], spans[tri[2] as usize]], w, h, geo.simd) {
                    cands.push(Candidate { tri, id: t as u32, bounds });
                }
            }
        });
    }
}

/// Whether all three vertices of `tri` lie behind the near plane (`z <
/// near`): the very test of [`draw_triangle`]'s first exit and of
/// [`flush_lanes`]' skipped lanes, so dropping such a triangle before it
/// becomes a candidate leaves the z-buffer unchanged.
#[inline(always)]
pub(super) fn entirely_behind(tri: [u32; 3], verts: &[CamVertex], near: f32) -> bool {
    (verts[tri[0] as usize].p.z < near) & (verts[tri[1] as usize].p.z < near) & (verts[tri[2] as usize].p.z < near)
}

/// The coarse triangle with ring step `k` derived from a fine wall triangle
/// of the ring gap `i → i+1`: its ring-`i+1` vertices move to ring `i+k`
/// (same θ, same winding and diagonal).
#[inline(always)]
pub(super) fn coarse_triangle(tri: [u32; 3], i: usize, k: usize, p: usize) -> [u32; 3] {
    let next = ((i + 1) * p) as u32;
    let shift = ((k - 1) * p) as u32;
    tri.map(|v| if v >= next { v + shift } else { v })
}

/// The z-buffer weights of a pixel drawn by a coarse triangle with ring step
/// `k`: NaN (no raster weights of the fine triangle `id`: the barycentrics
/// are recomputed by a ray cast when shading, as for clipped triangles) and
/// the step.
#[inline(always)]
pub(super) fn coarse_weights(k: usize) -> [f32; 2] {
    [f32::NAN, k as f32]
}

/// Draws a wall chunk of a ring-grid mesh quad by quad: a quad whose four
/// vertices' bounding box holds no pixel centre skips both its triangles
/// (most far-away quads), the others go through [`draw_triangles`].
pub(super) fn draw_grid_chunk(geo: &Geometry, ch: &Chunk, p: usize, behind: Option<f32>, zb: &ZBuffer, cands: &mut Vec<Candidate>) {
    let (w, h) = (zb.width, zb.height);
    let gaps = ch.tri_start as usize / (2 * p)..ch.tri_end as usize / (2 * p);
    for i in gaps {
        let (row_a, row_b) = (&geo.spans[i * p..(i + 1) * p], &geo.spans[(i + 1) * p..(i + 2) * p]);
        for_each_hit_quad(row_a, row_b, w, h, geo.simd, |j| {
            let t = (2 * (i * p + j)) as u32;
            draw_triangles(geo, t..t + 2, behind, zb, cands);
        });
    }
}

/// Calls `draw(j)`, in increasing `j`, for every quad `j` between two rings
/// (spans `row_a`, `row_b` of equal length `P`; quad `j` uses vertices `j` and
/// `(j + 1) mod P` of both) whose bounding box holds a pixel centre of a
/// `w × h` image. The tests are done 64 quads at a time into a bit mask
/// ([`quad_hit_mask`]), so only hits branch.
#[inline(always)]
pub(super) fn for_each_hit_quad(row_a: &[PixelSpan], row_b: &[PixelSpan], w: usize, h: usize, simd: bool, mut draw: impl FnMut(usize)) {
    let p = row_a.len().min(row_b.len());
    for j0 in (0..p).step_by(64) {
        let mut mask = quad_hit_mask(row_a, row_b, j0, (j0 + 64).min(p), w, h, simd);
        while mask != 0 {
            draw(j0 + mask.trailing_zeros() as usize);
            mask &= mask - 1;
        }
    }
}

/// Bit `j − j0` set iff quad `j ∈ [j0, j1)` (see [`for_each_hit_quad`]) holds
/// a pixel centre; SSE2 on x86-64 (exact integer operations, so equal to the
/// scalar [`quad_hits`]).
#[inline(always)]
pub(super) fn quad_hit_mask(row_a: &[PixelSpan], row_b: &[PixelSpan], j0: usize, j1: usize, w: usize, h: usize, simd: bool) -> u64 {
    #[cfg(target_arch = "x86_64")]
    let (mut mask, mut j) = {
        // Two quads per step while their spans exist without wrapping.
        let n = if simd { j1.min(row_a.len().saturating_sub(2)).saturating_sub(j0) / 2 * 2 } else { 0 };
        (sse2::quad_hit_pairs(&row_a[j0..j0 + n + 1], &row_b[j0..j0 + n + 1], n, w, h), j0 + n)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let (mut mask, mut j) = (0u64, j0);
    while j < j1 {
        mask |= u64::from(quad_hits(row_a, row_b, j, w, h)) << (j - j0);
        j += 1;
    }
    mask
}

/// Whether quad `j` (see [`for_each_hit_quad`]) holds a pixel centre.
#[inline(always)]
pub(super) fn quad_hits(row_a: &[PixelSpan], row_b: &[PixelSpan], j: usize, w: usize, h: usize) -> bool {
    let k = if j + 1 < row_a.len() { j + 1 } else { 0 };
    row_a[j].union(row_b[j]).union(row_a[k].union(row_b[k])).hits(w, h)
}

/// Conservative screen rectangle (pixel indices, inclusive) and largest `1/z`
/// of a camera-space sphere entirely in front of the near plane; `None` if it
/// reaches the near plane (then it may cover anything).
pub(super) fn sphere_footprint(v: &VisibleChunk, view: &View) -> Option<([usize; 4], f32)> {
    let (c, r) = (v.centre, v.radius);
    let (z0, z1) = (c.z - r, c.z + r);
    if z0 <= view.near.max(1e-3) {
        return None;
    }
    // Extremes of X/Z over the box [c − r, c + r] (Z > 0): conservative.
    let lo = |a: f32| if a < 0.0 { a / z0 } else { a / z1 };
    let hi = |a: f32| if a > 0.0 { a / z0 } else { a / z1 };
    let intr = &view.intr;
    let x0 = intr.cx + intr.fx * lo(c.x - r) - 1.0;
    let x1 = intr.cx + intr.fx * hi(c.x + r) + 1.0;
    let y0 = intr.cy + intr.fy * lo(c.y - r) - 1.0;
    let y1 = intr.cy + intr.fy * hi(c.y + r) + 1.0;
    let (w, h) = ((intr.width - 1) as f32, (intr.height - 1) as f32);
    let clamp = |v: f32, m: f32| v.clamp(0.0, m) as u32 as usize;
    Some(([clamp(x0, w), clamp(y0, h), clamp(x1, w), clamp(y1, h)], 1.0 / z0))
}

/// Stage 2b + 3 for one triangle whose pixel-centre bounds are `bounds`:
/// near-plane classification, clipping when needed, then rasterization of
/// the resulting triangle(s). `marker`, if given, replaces the weights
/// written to the z-buffer (coarse triangles, see [`coarse_weights`]).
#[inline]
#[allow(clippy::too_many_arguments)]
pub(super) fn draw_triangle(tri: [u32; 3], id: u32, bounds: [usize; 4], marker: Option<[f32; 2]>, verts: &[CamVertex], view: &View, simd: bool, zb: &mut ZBuffer) {
    let cv = [verts[tri[0] as usize], verts[tri[1] as usize], verts[tri[2] as usize]];
    let near = view.near;
    let inside = [cv[0].p.z >= near, cv[1].p.z >= near, cv[2].p.z >= near];
    let (w, h) = (zb.width, zb.height);
    if inside[0] && inside[1] && inside[2] {
        let sv = [cv[0].screen(), cv[1].screen(), cv[2].screen()];
        raster_triangle(sv, Some(bounds), w, h, simd, &mut |px, iz, q| zb.plot(px, iz, id, marker.unwrap_or(q)));
        return;
    }
    if !(inside[0] || inside[1] || inside[2]) {
        return;
    }
    // Facing test in 3D (the camera is at the origin): skip back faces before clipping.
    let n = (cv[1].p - cv[0].p).cross(cv[2].p - cv[0].p);
    if n.dot(cv[0].p) >= 0.0 {
        return;
    }
    let (poly, count) = clip_near(tri, &cv, &inside, view);
    for k in 1..count.saturating_sub(1) {
        raster_triangle([poly[0], poly[k], poly[k + 1]], None, w, h, simd, &mut |px, iz, _| zb.plot(px, iz, id, marker.unwrap_or([f32::NAN; 2])));
    }
}

/// Sutherland–Hodgman clipping of a triangle against `z = near`; returns the
/// projected polygon (3 or 4 vertices). Intersection points are computed from
/// the lower-indexed endpoint of their edge, so the two triangles sharing an
/// edge get bit-identical points (no cracks).
pub(super) fn clip_near(tri: [u32; 3], cv: &[CamVertex; 3], inside: &[bool; 3], view: &View) -> ([ScreenVertex; 4], usize) {
    let intr = &view.intr;
    let near = view.near;
    let mut out = [ScreenVertex { x: 0.0, y: 0.0, iz: 0.0 }; 4];
    let mut n = 0;
    for k in 0..3 {
        let j = (k + 1) % 3;
        if inside[k] {
            out[n] = cv[k].screen();
            n += 1;
        }
        if inside[k] != inside[j] {
            let (a, b) = if tri[k] < tri[j] { (cv[k].p, cv[j].p) } else { (cv[j].p, cv[k].p) };
            let t = (near - a.z) / (b.z - a.z);
            let p = a + (b - a) * t;
            let iz = 1.0 / near;
            out[n] = ScreenVertex { x: intr.cx + intr.fx * p.x * iz, y: intr.cy + intr.fy * p.y * iz, iz };
            n += 1;
        }
    }
    (out, n)
}

/// One edge of a triangle being rasterized. The edge function is evaluated
/// from the lexicographically smaller endpoint and negated when the triangle
/// runs the edge the other way, so both triangles sharing an edge compute
/// exactly opposite values at every pixel centre.
#[derive(Debug, Clone, Copy)]
pub(super) struct Edge {
    pub(super) ox: f32,
    pub(super) oy: f32,
    pub(super) dx: f32,
    pub(super) dy: f32,
    pub(super) sign: f32,
    /// Whether a pixel centre exactly on the edge belongs to this triangle.
    pub(super) owns_ties: bool,
}

impl Edge {
    /// The edge `p → q` of a triangle with positive signed area (inside is
    /// where the edge function is positive).
    #[inline(always)]
    pub(super) fn new(p: ScreenVertex, q: ScreenVertex) -> Self {
        let forward = p.x < q.x || (p.x == q.x && p.y <= q.y);
        let (o, e, sign) = if forward { (p, q, 1.0) } else { (q, p, -1.0) };
        let (ddx, ddy) = (q.x - p.x, q.y - p.y);
        // Tie rule: a centre on the edge is inside iff nudging it by (ε², ε) makes
        // it inside — consistent on shared edges and at shared vertices.
        let owns_ties = ddx > 0.0 || (ddx == 0.0 && ddy < 0.0);
        Self { ox: o.x, oy: o.y, dx: e.x - o.x, dy: e.y - o.y, sign, owns_ties }
    }

    /// Part of the edge function constant along a pixel row at `py`.
    #[inline(always)]
    pub(super) fn row(&self, py: f32) -> f32 {
        self.dx * (py - self.oy)
    }

    /// The edge function at `(px, py)` given its row term.
    #[inline(always)]
    pub(super) fn eval(&self, row: f32, px: f32) -> f32 {
        self.sign * (row - self.dy * (px - self.ox))
    }

    #[inline(always)]
    pub(super) fn inside(&self, e: f32) -> bool {
        (e > 0.0) | ((e == 0.0) & self.owns_ties)
    }
}

/// Rasterizes a front-facing triangle over the pixel centres of a `w × h`
/// image, calling `plot(pixel index, 1/z, [λ₁/z, λ₂/z])` for each covered
/// centre with the perspective-correct `1/z` and the perspective weights of
/// the second and third vertices (`λᵢ = weightᵢ · z`). Back-facing and degenerate triangles (screen
/// area ≥ 0 with image y pointing down) draw nothing. `bounds`, when known,
/// are the pixel centres of the bounding box (see [`PixelSpan::bounds`]).
#[inline(always)]
pub(super) fn raster_triangle<F: FnMut(usize, f32, [f32; 2])>(v: [ScreenVertex; 3], bounds: Option<[usize; 4]>, w: usize, h: usize, simd: bool, plot: &mut F) {
    let area = (v[1].x - v[0].x) * (v[2].y - v[0].y) - (v[1].y - v[0].y) * (v[2].x - v[0].x);
    if !(area < 0.0) {
        return;
    }
    // Reorder to positive area: inside is where all edge functions are ≥ 0.
    let (a, b, c) = (v[0], v[2], v[1]);
    let area = -area;
    let Some([x0, y0, x1, y1]) = bounds.or_else(|| pixel_bounds(&[a, b, c], w, h)) else { return };
    let (ea, eb, ec) = (Edge::new(b, c), Edge::new(c, a), Edge::new(a, b));
    if x0 == x1 && y0 == y1 {
        // One centre (most tiny triangles): the operations of `raster_rows`,
        // with the division only once the centre is known to be covered.
        let (px, py) = (x0 as f32 + 0.5, y0 as f32 + 0.5);
        let (fa, fb, fc) = (ea.eval(ea.row(py), px), eb.eval(eb.row(py), px), ec.eval(ec.row(py), px));
        if ea.inside(fa) & eb.inside(fb) & ec.inside(fc) {
            let inv_area = 1.0 / area;
            let (qa, qb, qc) = (fa * (a.iz * inv_area), fb * (b.iz * inv_area), fc * (c.iz * inv_area));
            plot(y0 * w + x0, qa + qb + qc, [qc, qb]);
        }
        return;
    }
    let inv_area = 1.0 / area;
    let (wa, wb, wc) = (a.iz * inv_area, b.iz * inv_area, c.iz * inv_area);
    raster_box([ea, eb, ec], [wa, wb, wc], [x0, y0, x1, y1], w, simd, plot);
}

/// The pixel loop of a set-up triangle (edges, vertex weights, pixel-centre
/// bounds; see [`raster_rows`]): four centres at a time with `simd` on boxes
/// wider than one centre, else the scalar reference — the same plots.
#[inline(always)]
pub(super) fn raster_box<F: FnMut(usize, f32, [f32; 2])>(e: [Edge; 3], wt: [f32; 3], bounds: [usize; 4], w: usize, simd: bool, plot: &mut F) {
    #[cfg(target_arch = "x86_64")]
    if simd && bounds[2] > bounds[0] {
        sse2::raster_rows(e, wt, bounds, w, plot);
        return;
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = simd;
    raster_rows(e, wt, bounds, w, plot);
}

/// The pixel loop of [`raster_triangle`] (scalar reference): edge functions
/// `e` (inside where all are positive, ties per [`Edge::inside`]), vertex
/// weights `1/(z·area)` of `(a, b, c)`, pixel-centre bounds, image width.
#[inline(always)]
pub(super) fn raster_rows<F: FnMut(usize, f32, [f32; 2])>([ea, eb, ec]: [Edge; 3], [wa, wb, wc]: [f32; 3], [x0, y0, x1, y1]: [usize; 4], w: usize, plot: &mut F) {
    for y in y0..y1 + 1 {
        let py = y as f32 + 0.5;
        let (ra, rb, rc) = (ea.row(py), eb.row(py), ec.row(py));
        let base = y * w;
        for x in x0..x1 + 1 {
            let px = x as f32 + 0.5;
            let (fa, fb, fc) = (ea.eval(ra, px), eb.eval(rb, px), ec.eval(rc, px));
            if ea.inside(fa) & eb.inside(fb) & ec.inside(fc) {
                let (qa, qb, qc) = (fa * wa, fb * wb, fc * wc);
                // (a, b, c) is (v0, v2, v1): report v1's and v2's weights.
                plot(base + x, qa + qb + qc, [qc, qb]);
            }
        }
    }
}

/// Pixel index range `[x0, x1] × [y0, y1]` of the centres inside the bounding
/// box of a triangle, clamped to the image; `None` if it holds no centre.
#[inline(always)]
pub(super) fn pixel_bounds(v: &[ScreenVertex; 3], w: usize, h: usize) -> Option<[usize; 4]> {
    let min_x = v[0].x.min(v[1].x).min(v[2].x);
    let max_x = v[0].x.max(v[1].x).max(v[2].x);
    let min_y = v[0].y.min(v[1].y).min(v[2].y);
    let max_y = v[0].y.max(v[1].y).max(v[2].y);
    let (x1, y1) = (max_x - 0.5, max_y - 0.5);
    if !(x1 >= 0.0 && y1 >= 0.0) {
        return None;
    }
    let (x0, y0) = (ceil_index(min_x - 0.5, w), ceil_index(min_y - 0.5, h));
    let (x1, y1) = (x1.min((w - 1) as f32) as u32 as usize, y1.min((h - 1) as f32) as u32 as usize);
    (x0 <= x1 && y0 <= y1).then_some([x0, y0, x1, y1])
}

/// `⌈v⌉` clamped to `[0, n]` (NaN gives 0), without a libm call.
#[inline(always)]
pub(super) fn ceil_index(v: f32, n: usize) -> usize {
    let v = v.clamp(0.0, n as f32);
    let t = v as u32;
    (t + u32::from((t as f32) < v)) as usize
}

#[cfg(target_arch = "x86_64")]
mod sse2 {
    use std::arch::x86_64::*;

    use super::Edge;
    use crate::sim::camera::transform::PixelSpan;

    /// Hit bits of the `n` (even) quads `0..n` between rings `a` and `b`
    /// (spans `0..=n` of each are read): bit `j` set iff the bounding box of
    /// spans `a[j], a[j+1], b[j], b[j+1]` holds a pixel centre of a `w × h`
    /// image, as [`PixelSpan::hits`] decides.
    #[inline(always)]
    pub(super) fn quad_hit_pairs(a: &[PixelSpan], b: &[PixelSpan], n: usize, w: usize, h: usize) -> u64 {
        assert!(n.is_multiple_of(2) && n <= 64 && (n == 0 || (a.len() > n && b.len() > n)));
        let mut mask = 0u64;
        // SAFETY: SSE2 is part of the x86-64 baseline. `PixelSpan` is
        // `repr(C)` of four `i16` (8 bytes), so a 16-byte unaligned load at
        // span `j` reads spans `j` and `j + 1`; the assert keeps `j + 2 ≤ n <
        // len` for every load below.
        unsafe {
            // Lanes per span: (x_lo, x_hi, y_lo, y_hi), twice per register.
            let lo_lanes = _mm_set_epi16(0, -1, 0, -1, 0, -1, 0, -1);
            let union = |x: __m128i, y: __m128i| {
                let (mn, mx) = (_mm_min_epi16(x, y), _mm_max_epi16(x, y));
                _mm_or_si128(_mm_and_si128(lo_lanes, mn), _mm_andnot_si128(lo_lanes, mx))
            };
            let (wm, hm) = (w as i16 - 1, h as i16 - 1);
            let floor = _mm_set_epi16(i16::MIN, 0, i16::MIN, 0, i16::MIN, 0, i16::MIN, 0);
            let ceil = _mm_set_epi16(hm, i16::MAX, wm, i16::MAX, hm, i16::MAX, wm, i16::MAX);
            let load = |s: &[PixelSpan], j: usize| _mm_loadu_si128(s.as_ptr().add(j).cast());
            for j in (0..n).step_by(2) {
                let u0 = union(load(a, j), load(b, j));
                let u1 = union(load(a, j + 1), load(b, j + 1));
                let q = union(u0, u1);
                let c = _mm_min_epi16(_mm_max_epi16(q, floor), ceil);
                // Lane 0/2 of each quad: lo > hi means no centre on that axis.
                let miss = _mm_movemask_epi8(_mm_cmpgt_epi16(c, _mm_srli_epi64(c, 16))) as u32;
                let hit0 = miss & 0x0011 == 0;
                let hit1 = miss & 0x1100 == 0;
                mask |= (u64::from(hit0) | u64::from(hit1) << 1) << j;
            }
        }
        mask
    }

    /// The pixel loop of [`super::raster_triangle`] four centres at a time:
    /// each lane evaluates the edge functions, tie rule and weights with the
    /// very same operations as the scalar loop, so coverage and values are
    /// bitwise identical; covered centres are plotted in increasing `x`.
    #[inline(always)]
    pub(super) fn raster_rows<F: FnMut(usize, f32, [f32; 2])>(e: [Edge; 3], wt: [f32; 3], [x0, y0, x1, y1]: [usize; 4], w: usize, plot: &mut F) {
        // SAFETY: SSE2 is part of the x86-64 baseline; register-only
        // intrinsics plus stores into local arrays of four lanes.
        unsafe {
            let s = _mm_set1_ps;
            let zero = _mm_setzero_ps();
            let ties = |e: &Edge| _mm_castsi128_ps(_mm_set1_epi32(if e.owns_ties { -1 } else { 0 }));
            let (ox, dy, sign, own) = (e.map(|e| s(e.ox)), e.map(|e| s(e.dy)), e.map(|e| s(e.sign)), [ties(&e[0]), ties(&e[1]), ties(&e[2])]);
            let wv = wt.map(|v| s(v));
            let lanes = |v: __m128| {
                let mut a = [0f32; 4];
                _mm_storeu_ps(a.as_mut_ptr(), v);
                a
            };
            for y in y0..y1 + 1 {
                let py = y as f32 + 0.5;
                let row = [s(e[0].row(py)), s(e[1].row(py)), s(e[2].row(py))];
                let base = y * w;
                let mut x = x0;
                while x <= x1 {
                    let xi = x as i32;
                    let px = _mm_add_ps(_mm_cvtepi32_ps(_mm_set_epi32(xi + 3, xi + 2, xi + 1, xi)), s(0.5));
                    let f = [0, 1, 2].map(|k| _mm_mul_ps(sign[k], _mm_sub_ps(row[k], _mm_mul_ps(dy[k], _mm_sub_ps(px, ox[k])))));
                    let inside = |k: usize| _mm_or_ps(_mm_cmpgt_ps(f[k], zero), _mm_and_ps(_mm_cmpeq_ps(f[k], zero), own[k]));
                    let all = _mm_and_ps(_mm_and_ps(inside(0), inside(1)), inside(2));
                    let valid = (1u32 << (x1 + 1 - x).min(4)) - 1;
                    let mut bits = _mm_movemask_ps(all) as u32 & valid;
                    if bits != 0 {
                        let (qa, qb, qc) = (_mm_mul_ps(f[0], wv[0]), _mm_mul_ps(f[1], wv[1]), _mm_mul_ps(f[2], wv[2]));
                        let iz = lanes(_mm_add_ps(_mm_add_ps(qa, qb), qc));
                        let (qb, qc) = (lanes(qb), lanes(qc));
                        while bits != 0 {
                            let l = bits.trailing_zeros() as usize;
                            // (a, b, c) is (v0, v2, v1): report v1's and v2's weights.
                            plot(base + x + l, iz[l], [qc[l], qb[l]]);
                            bits &= bits - 1;
                        }
                    }
                    x += 4;
                }
            }
        }
    }
}
