//! Stage 2, **transform / clip**: camera-space position, projection and
//! pixel span of every vertex of the visible chunks (near-plane clipping
//! happens per triangle in the rasterizer, [`super::raster`]).

use glam::Vec3;

use super::chunks::{Chunk, VertexSoa};
use super::cull::VisibleChunk;
use super::simd::SimdLevel;
use super::view::View;
use crate::sim::mesh::TubeMesh;

/// A vertex in camera space with its projection (valid when `z ≥ near`).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct CamVertex {
    /// Camera-space position, mm.
    pub(super) p: Vec3,
    /// Screen x, pixels.
    pub(super) sx: f32,
    /// Screen y, pixels.
    pub(super) sy: f32,
    /// `1 / z`, 1/mm.
    pub(super) iz: f32,
}

impl CamVertex {
    #[inline(always)]
    pub(super) fn screen(&self) -> ScreenVertex {
        ScreenVertex { x: self.sx, y: self.sy, iz: self.iz }
    }
}

/// A vertex ready for rasterization: screen position and `1/z`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct ScreenVertex {
    pub(super) x: f32,
    pub(super) y: f32,
    pub(super) iz: f32,
}

/// Stage 2a, **transform**: camera-space position and projection of every
/// vertex used by a visible chunk (ranges of neighbouring chunks are merged so
/// each vertex is transformed once).
/// Coarse chunks only need their rings `first_ring + m·step`; the vertex
/// ranges are sorted and merged so each vertex is transformed at most once.
#[allow(clippy::too_many_arguments)]
#[inline(never)]
pub(super) fn transform(
    mesh: &TubeMesh,
    soa: &VertexSoa,
    chunks: &[Chunk],
    visible: &[VisibleChunk],
    view: &View,
    ranges: &mut Vec<(u32, u32)>,
    verts: &mut Vec<CamVertex>,
    spans: &mut Vec<PixelSpan>,
    level: SimdLevel,
) {
    if verts.len() < mesh.vertices.len() {
        verts.resize(mesh.vertices.len(), CamVertex::default());
        spans.resize(mesh.vertices.len(), PixelSpan::UNBOUNDED);
    }
    ranges.clear();
    let p = mesh.per_ring as u32;
    for v in visible {
        let ch = &chunks[v.index as usize];
        match ch.lod {
            Some(lod) if v.step > 1 => {
                for m in 0..=lod.gaps / v.step {
                    let ring = lod.first_ring + m * v.step;
                    ranges.push((ring * p, ring * p + p));
                }
            }
            _ => ranges.push((ch.vert_start, ch.vert_end)),
        }
    }
    ranges.sort_unstable();
    let mut pending: Option<(u32, u32)> = None;
    for &(lo, hi) in ranges.iter() {
        pending = match pending {
            Some((a, b)) if lo <= b => Some((a, b.max(hi))),
            Some(range) => {
                transform_range(soa, range, view, verts, spans, level);
                Some((lo, hi))
            }
            None => Some((lo, hi)),
        };
    }
    if let Some(range) = pending {
        transform_range(soa, range, view, verts, spans, level);
    }
}

/// Transforms and projects vertices `[lo, hi)` and records their pixel spans
/// on `level`: the scalar [`transform_vertex`] one by one, SSE2 four at a
/// time ([`sse2::transform_block`]), or AVX2 / AVX-512 as loops over blocks
/// of 16 vertices ([`transform_lanes`]; under AVX2 it runs fewer
/// instructions than the SSE2 block since its pixel spans use
/// [`centre_range_lanes`], callgrind 0.44 → 0.35 M per 64×64 frame). Every path performs the very same
/// IEEE operations in the same order as [`transform_vertex`] (no FMA), so all
/// give bitwise equal results.
pub(super) fn transform_range(soa: &VertexSoa, (lo, hi): (u32, u32), view: &View, verts: &mut [CamVertex], spans: &mut [PixelSpan], level: SimdLevel) {
    let (lo, hi) = (lo as usize, hi as usize);
    let lo = match level {
        SimdLevel::Scalar => lo,
        #[cfg(target_arch = "x86_64")]
        // SAFETY: a renderer only holds levels `SimdLevel::available` reported.
        SimdLevel::Avx512 => unsafe { transform_avx512(soa, lo, hi, view, verts, spans) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        SimdLevel::Avx2 => unsafe { transform_avx2(soa, lo, hi, view, verts, spans) },
        #[cfg(target_arch = "x86_64")]
        _ => lo + sse2::transform_block(soa, lo, hi, view, verts, spans),
        #[cfg(not(target_arch = "x86_64"))]
        _ => lo,
    };
    for k in lo..hi {
        (verts[k], spans[k]) = transform_vertex(soa.x[k], soa.y[k], soa.z[k], view);
    }
}

/// Vertices per block of [`transform_lanes`].
const TRANSFORM_BLOCK: usize = 16;

/// [`transform_lanes`] with AVX2 enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn transform_avx2(soa: &VertexSoa, lo: usize, hi: usize, view: &View, verts: &mut [CamVertex], spans: &mut [PixelSpan]) -> usize {
    transform_lanes(soa, lo, hi, view, verts, spans)
}

/// [`transform_lanes`] with AVX-512 enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2")]
unsafe fn transform_avx512(soa: &VertexSoa, lo: usize, hi: usize, view: &View, verts: &mut [CamVertex], spans: &mut [PixelSpan]) -> usize {
    transform_lanes(soa, lo, hi, view, verts, spans)
}

/// [`transform_vertex`] over whole blocks of [`TRANSFORM_BLOCK`] vertices
/// from `lo` (branch-free, so the lane loop vectorizes); returns where the
/// blocks end (the rest is left to the caller).
#[inline(always)]
fn transform_lanes(soa: &VertexSoa, lo: usize, hi: usize, view: &View, verts: &mut [CamVertex], spans: &mut [PixelSpan]) -> usize {
    const N: usize = TRANSFORM_BLOCK;
    let mut k = lo;
    while k + N <= hi {
        let x: &[f32; N] = soa.x[k..k + N].try_into().expect("block in range");
        let y: &[f32; N] = soa.y[k..k + N].try_into().expect("block in range");
        let z: &[f32; N] = soa.z[k..k + N].try_into().expect("block in range");
        let v: &mut [CamVertex; N] = (&mut verts[k..k + N]).try_into().expect("block in range");
        let s: &mut [PixelSpan; N] = (&mut spans[k..k + N]).try_into().expect("block in range");
        for l in 0..N {
            (v[l], s[l]) = transform_vertex_select(x[l], y[l], z[l], view);
        }
        k += N;
    }
    k
}

/// [`transform_vertex`] with both outcomes computed and one selected (the
/// same operations, no branch).
#[inline(always)]
fn transform_vertex_select(x: f32, y: f32, z: f32, view: &View) -> (CamVertex, PixelSpan) {
    let m = &view.to_cam;
    let (dx, dy, dz) = (x - view.position.x, y - view.position.y, z - view.position.z);
    let p = Vec3::new(
        m.x_axis.x * dx + m.y_axis.x * dy + m.z_axis.x * dz,
        m.x_axis.y * dx + m.y_axis.y * dy + m.z_axis.y * dz,
        m.x_axis.z * dx + m.y_axis.z * dy + m.z_axis.z * dz,
    );
    let intr = &view.intr;
    let front = p.z >= view.near;
    let iz = 1.0 / p.z;
    let (sx, sy) = (intr.cx + intr.fx * p.x * iz, intr.cy + intr.fy * p.y * iz);
    let span = PixelSpan::of_lanes(sx, sy, intr.width, intr.height);
    let u = PixelSpan::UNBOUNDED;
    (
        CamVertex { p, sx: if front { sx } else { 0.0 }, sy: if front { sy } else { 0.0 }, iz: if front { iz } else { 0.0 } },
        PixelSpan {
            x_lo: if front { span.x_lo } else { u.x_lo },
            x_hi: if front { span.x_hi } else { u.x_hi },
            y_lo: if front { span.y_lo } else { u.y_lo },
            y_hi: if front { span.y_hi } else { u.y_hi },
        },
    )
}

/// Camera-space position, projection and pixel span of one world vertex (the
/// scalar reference of the transform).
#[inline(always)]
pub(super) fn transform_vertex(x: f32, y: f32, z: f32, view: &View) -> (CamVertex, PixelSpan) {
    let m = &view.to_cam;
    let (dx, dy, dz) = (x - view.position.x, y - view.position.y, z - view.position.z);
    let p = Vec3::new(
        m.x_axis.x * dx + m.y_axis.x * dy + m.z_axis.x * dz,
        m.x_axis.y * dx + m.y_axis.y * dy + m.z_axis.y * dz,
        m.x_axis.z * dx + m.y_axis.z * dy + m.z_axis.z * dz,
    );
    let intr = &view.intr;
    if p.z >= view.near {
        let iz = 1.0 / p.z;
        let (sx, sy) = (intr.cx + intr.fx * p.x * iz, intr.cy + intr.fy * p.y * iz);
        (CamVertex { p, sx, sy, iz }, PixelSpan::of(sx, sy, intr.width, intr.height))
    } else {
        (CamVertex { p, sx: 0.0, sy: 0.0, iz: 0.0 }, PixelSpan::UNBOUNDED)
    }
}

/// Where a projected vertex sits among the pixel centres: per axis the index
/// of the first centre at or after it (`lo = ⌈v − ½⌉`) and of the last centre at
/// or before it (`hi = ⌊v − ½⌋`), clamped to `[−1, n]`. A triangle's bounding
/// box holds a centre column iff `max(min lo, 0) ≤ min(max hi, W − 1)`, so most
/// sub-pixel triangles are rejected from these integers alone. Vertices behind
/// the near plane get an unbounded span (never rejected here).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[repr(C)]
pub(super) struct PixelSpan {
    pub(super) x_lo: i16,
    pub(super) x_hi: i16,
    pub(super) y_lo: i16,
    pub(super) y_hi: i16,
}

impl PixelSpan {
    const UNBOUNDED: Self = Self { x_lo: i16::MIN, x_hi: i16::MAX, y_lo: i16::MIN, y_hi: i16::MAX };

    #[inline(always)]
    pub(super) fn of(sx: f32, sy: f32, w: usize, h: usize) -> Self {
        let (x_lo, x_hi) = centre_range(sx - 0.5, w);
        let (y_lo, y_hi) = centre_range(sy - 0.5, h);
        Self { x_lo, x_hi, y_lo, y_hi }
    }

    /// [`PixelSpan::of`] with [`centre_range_lanes`] (bitwise the same).
    #[inline(always)]
    fn of_lanes(sx: f32, sy: f32, w: usize, h: usize) -> Self {
        let (x_lo, x_hi) = centre_range_lanes(sx - 0.5, w);
        let (y_lo, y_hi) = centre_range_lanes(sy - 0.5, h);
        Self { x_lo, x_hi, y_lo, y_hi }
    }

    /// The pixel centres `[x0, x1] × [y0, y1]` in the bounding box of three
    /// vertices, clamped to a `w × h` image (the whole image if a vertex is
    /// unbounded); `None` if it holds none.
    #[inline(always)]
    pub(super) fn bounds(s: [PixelSpan; 3], w: usize, h: usize) -> Option<[usize; 4]> {
        let x_lo = s[0].x_lo.min(s[1].x_lo).min(s[2].x_lo).max(0);
        let x_hi = s[0].x_hi.max(s[1].x_hi).max(s[2].x_hi).min(w as i16 - 1);
        let y_lo = s[0].y_lo.min(s[1].y_lo).min(s[2].y_lo).max(0);
        let y_hi = s[0].y_hi.max(s[1].y_hi).max(s[2].y_hi).min(h as i16 - 1);
        (x_lo <= x_hi && y_lo <= y_hi).then_some([x_lo as usize, y_lo as usize, x_hi as usize, y_hi as usize])
    }
}

impl PixelSpan {
    /// [`PixelSpan::bounds`] as `u32`s, with SSE2 on x86-64 when `simd`
    /// (exact integer operations, so the same result).
    #[inline(always)]
    pub(super) fn bounds_u32(s: [PixelSpan; 3], w: usize, h: usize, simd: bool) -> Option<[u32; 4]> {
        #[cfg(target_arch = "x86_64")]
        if simd {
            return sse2::bounds(s, w, h);
        }
        let _ = simd;
        Self::bounds(s, w, h).map(|b| b.map(|v| v as u32))
    }

    /// The span of the bounding box of both spans.
    #[inline(always)]
    pub(super) fn union(self, o: PixelSpan) -> PixelSpan {
        PixelSpan { x_lo: self.x_lo.min(o.x_lo), x_hi: self.x_hi.max(o.x_hi), y_lo: self.y_lo.min(o.y_lo), y_hi: self.y_hi.max(o.y_hi) }
    }

    /// True if the span holds a pixel centre of a `w × h` image.
    #[inline(always)]
    pub(super) fn hits(self, w: usize, h: usize) -> bool {
        (self.x_lo.max(0) <= self.x_hi.min(w as i16 - 1)) & (self.y_lo.max(0) <= self.y_hi.min(h as i16 - 1))
    }
}

/// `(⌈v⌉, ⌊v⌋)` clamped to `[−1, n]` (NaN gives an empty span), without libm.
#[inline(always)]
pub(super) fn centre_range(v: f32, n: usize) -> (i16, i16) {
    let v = v.clamp(-1.0, n as f32);
    let t = v as i32; // truncation toward zero
    let tf = t as f32;
    let floor = t - i32::from(tf > v);
    let ceil = t + i32::from(tf < v);
    if v.is_nan() { (n as i16, -1) } else { (ceil as i16, floor as i16) }
}

/// [`centre_range`] for lane loops: the same result for every `f32`, with
/// the NaN case selected before an in-range conversion (the saturating
/// `as i32` is done one lane at a time on x86-64).
#[inline(always)]
pub(super) fn centre_range_lanes(v: f32, n: usize) -> (i16, i16) {
    let v = v.clamp(-1.0, n as f32);
    let nan = v.is_nan();
    let safe = if nan { 0.0 } else { v };
    // SAFETY: `safe ∈ [−1, n]` and image sizes are far below 2³¹.
    let t = unsafe { safe.to_int_unchecked::<i32>() };
    let tf = t as f32;
    let floor = t - i32::from(tf > safe);
    let ceil = t + i32::from(tf < safe);
    (if nan { n as i16 } else { ceil as i16 }, if nan { -1 } else { floor as i16 })
}

#[cfg(target_arch = "x86_64")]
mod sse2 {
    use std::arch::x86_64::*;

    use glam::Vec3;
    
    use super::{CamVertex, PixelSpan};
    use crate::sim::camera::chunks::VertexSoa;
    use crate::sim::camera::view::View;

    /// [`PixelSpan::bounds`] of three spans in one register: per-lane
    /// minimum (`lo` lanes) or maximum (`hi` lanes), clamped to the image.
    #[inline(always)]
    pub(super) fn bounds(s: [PixelSpan; 3], w: usize, h: usize) -> Option<[u32; 4]> {
        // SAFETY: SSE2 is part of the x86-64 baseline. `PixelSpan` is
        // `repr(C)` of four `i16` (8 bytes): each load reads one span.
        unsafe {
            let load = |p: &PixelSpan| _mm_loadl_epi64((p as *const PixelSpan).cast());
            let (a, b, c) = (load(&s[0]), load(&s[1]), load(&s[2]));
            let (mn, mx) = (_mm_min_epi16(_mm_min_epi16(a, b), c), _mm_max_epi16(_mm_max_epi16(a, b), c));
            // Lanes (x_lo, x_hi, y_lo, y_hi): the minimum of `lo`, the maximum of `hi`.
            let lo_lanes = _mm_set_epi16(0, 0, 0, 0, 0, -1, 0, -1);
            let u = _mm_or_si128(_mm_and_si128(lo_lanes, mn), _mm_andnot_si128(lo_lanes, mx));
            let floor = _mm_set_epi16(0, 0, 0, 0, i16::MIN, 0, i16::MIN, 0);
            let ceil = _mm_set_epi16(0, 0, 0, 0, h as i16 - 1, i16::MAX, w as i16 - 1, i16::MAX);
            let q = _mm_min_epi16(_mm_max_epi16(u, floor), ceil);
            // Lanes 0 / 2: lo > hi means no centre on that axis.
            let miss = _mm_movemask_epi8(_mm_cmpgt_epi16(q, _mm_srli_epi64(q, 16))) & 0x0011;
            if miss != 0 {
                return None;
            }
            let v = _mm_cvtsi128_si64(q) as u64;
            let lane = |k: u32| u32::from((v >> (16 * k)) as u16);
            // Lanes of a hit are within [0, w) / [0, h), non-negative.
            Some([lane(0), lane(2), lane(1), lane(3)])
        }
    }

    /// `(⌈v⌉, ⌊v⌋)` of four lanes clamped to `[−1, n]`, NaN giving `(n, −1)`:
    /// the lane-wise twin of [`super::centre_range`].
    #[inline(always)]
    unsafe fn centre_range4(v: __m128, n: f32) -> ([i32; 4], [i32; 4]) {
        // SAFETY: SSE2 is part of the x86-64 baseline; register-only intrinsics.
        unsafe {
            let nan = _mm_cmpunord_ps(v, v);
            let c = _mm_min_ps(_mm_max_ps(v, _mm_set1_ps(-1.0)), _mm_set1_ps(n));
            let t = _mm_cvttps_epi32(c);
            let tf = _mm_cvtepi32_ps(t);
            // Comparison masks are −1 where true.
            let floor = _mm_add_epi32(t, _mm_castps_si128(_mm_cmpgt_ps(tf, c)));
            let ceil = _mm_sub_epi32(t, _mm_castps_si128(_mm_cmplt_ps(tf, c)));
            let nan = _mm_castps_si128(nan);
            let sel = |a: __m128i, b: __m128i| _mm_or_si128(_mm_and_si128(nan, b), _mm_andnot_si128(nan, a));
            let (ceil, floor) = (sel(ceil, _mm_set1_epi32(n as i32)), sel(floor, _mm_set1_epi32(-1)));
            let (mut lo, mut hi) = ([0i32; 4], [0i32; 4]);
            _mm_storeu_si128(lo.as_mut_ptr().cast(), ceil);
            _mm_storeu_si128(hi.as_mut_ptr().cast(), floor);
            (lo, hi)
        }
    }


    /// Transforms the largest multiple of four vertices from `lo` below `hi`;
    /// returns how many it did.
    pub(super) fn transform_block(soa: &VertexSoa, lo: usize, hi: usize, view: &View, verts: &mut [CamVertex], spans: &mut [PixelSpan]) -> usize {
        let n = (hi - lo) / 4 * 4;
        let (xs, ys, zs) = (&soa.x[lo..lo + n], &soa.y[lo..lo + n], &soa.z[lo..lo + n]);
        let (verts, spans) = (&mut verts[lo..lo + n], &mut spans[lo..lo + n]);
        let m = &view.to_cam;
        let intr = &view.intr;
        // SAFETY: SSE2 is part of the x86-64 baseline; the loads and stores go
        // through slices of at least four elements at offset `k`.
        unsafe {
            let s = _mm_set1_ps;
            let (px, py, pz) = (s(view.position.x), s(view.position.y), s(view.position.z));
            let row = |a: f32, b: f32, c: f32| (s(a), s(b), s(c));
            let r0 = row(m.x_axis.x, m.y_axis.x, m.z_axis.x);
            let r1 = row(m.x_axis.y, m.y_axis.y, m.z_axis.y);
            let r2 = row(m.x_axis.z, m.y_axis.z, m.z_axis.z);
            let (cx, cy, fx, fy) = (s(intr.cx), s(intr.cy), s(intr.fx), s(intr.fy));
            let (half, near) = (s(0.5), view.near);
            for k in (0..n).step_by(4) {
                let dx = _mm_sub_ps(_mm_loadu_ps(xs[k..k + 4].as_ptr()), px);
                let dy = _mm_sub_ps(_mm_loadu_ps(ys[k..k + 4].as_ptr()), py);
                let dz = _mm_sub_ps(_mm_loadu_ps(zs[k..k + 4].as_ptr()), pz);
                let dot = |r: (__m128, __m128, __m128)| _mm_add_ps(_mm_add_ps(_mm_mul_ps(r.0, dx), _mm_mul_ps(r.1, dy)), _mm_mul_ps(r.2, dz));
                let (cxv, cyv, czv) = (dot(r0), dot(r1), dot(r2));
                let iz = _mm_div_ps(s(1.0), czv);
                let sx = _mm_add_ps(cx, _mm_mul_ps(_mm_mul_ps(fx, cxv), iz));
                let sy = _mm_add_ps(cy, _mm_mul_ps(_mm_mul_ps(fy, cyv), iz));
                let (x_lo, x_hi) = centre_range4(_mm_sub_ps(sx, half), intr.width as f32);
                let (y_lo, y_hi) = centre_range4(_mm_sub_ps(sy, half), intr.height as f32);
                let lanes = |v: __m128| {
                    let mut a = [0f32; 4];
                    _mm_storeu_ps(a.as_mut_ptr(), v);
                    a
                };
                let (ax, ay, az, aiz, asx, asy) = (lanes(cxv), lanes(cyv), lanes(czv), lanes(iz), lanes(sx), lanes(sy));
                for l in 0..4 {
                    let p = Vec3::new(ax[l], ay[l], az[l]);
                    if p.z >= near {
                        verts[k + l] = CamVertex { p, sx: asx[l], sy: asy[l], iz: aiz[l] };
                        spans[k + l] = PixelSpan { x_lo: x_lo[l] as i16, x_hi: x_hi[l] as i16, y_lo: y_lo[l] as i16, y_hi: y_hi[l] as i16 };
                    } else {
                        verts[k + l] = CamVertex { p, sx: 0.0, sy: 0.0, iz: 0.0 };
                        spans[k + l] = PixelSpan::UNBOUNDED;
                    }
                }
            }
        }
        n
    }
}
