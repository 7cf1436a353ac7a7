//! Stage 4, **shade**: deferred shading of every pixel from the z-buffer —
//! interpolated normal and surface coordinates, mucosa albedo, point light
//! at the tip, vignetting, tone mapping, sRGB — and the depth output.

use glam::Vec3;

use super::raster::{NO_TRIANGLE, coarse_triangle};
use super::simd::SimdLevel;
use super::transform::CamVertex;
use super::view::{Intrinsics, View};
use crate::config::CameraConfig;
use crate::sim::mesh::TubeMesh;
use crate::sim::texture::{LaneTexelValues, LaneTexels, MucosaTexture, prefetch, saturating_i32};

/// Distance at which the light gives nominal exposure, mm.
pub(super) const NOMINAL_DISTANCE_MM: f32 = 20.0;
/// Closest distance used in the inverse-square fall-off (avoids blow-up), mm.
pub(super) const MIN_LIGHT_DISTANCE_MM: f32 = 2.0;
/// Exposure `k` of the Reinhard tone map `k·x / (1 + k·x)`.
pub(super) const EXPOSURE: f32 = 2.0;
/// Entries of the tone-mapped-value → sRGB byte table.
pub(super) const SRGB_LUT: usize = 4096;
// `shade_block` masks table indices with `SRGB_LUT − 1`.
const _: () = assert!(SRGB_LUT.is_power_of_two());

/// The finished z-buffer, read by the shading stage.
pub(super) struct GBuffer<'a> {
    pub(super) inv_z: &'a [f32],
    pub(super) ids: &'a [u32],
    pub(super) weights: &'a [[f32; 2]],
}

/// Lighting and output constants of a frame.
pub(super) struct Shading<'a> {
    /// Light intensity scaled by the nominal distance²: radiance factor `gain / d²`.
    pub(super) gain: f32,
    pub(super) specular: f32,
    pub(super) shininess: f32,
    pub(super) vignetting: f32,
    /// Cosines below this give a specular term under `2⁻²⁴` (skipped).
    pub(super) spec_cut: f32,
    /// `1 / r_corner²`, 1/pixel².
    pub(super) inv_corner2: f32,
    pub(super) srgb: &'a [u8],
}

impl<'a> Shading<'a> {
    pub(super) fn new(cam: &CameraConfig, srgb: &'a [u8]) -> Self {
        let (cx, cy) = (cam.width as f32 * 0.5, cam.height as f32 * 0.5);
        Self {
            gain: cam.light_intensity.max(0.0) * NOMINAL_DISTANCE_MM * NOMINAL_DISTANCE_MM,
            specular: cam.specular.max(0.0),
            shininess: cam.shininess.max(0.0),
            vignetting: cam.vignetting.clamp(0.0, 1.0),
            spec_cut: if cam.shininess > 0.0 { (-24.0 / cam.shininess).exp2() } else { 0.0 },
            inv_corner2: 1.0 / (cx * cx + cy * cy),
            srgb,
        }
    }

    /// Tone-maps a linear RGB radiance to sRGB bytes: Reinhard on the
    /// brightest channel, `t = k·x / (1 + k·max(x))` (hue-preserving, one
    /// division), then the sRGB curve.
    #[inline(always)]
    pub(super) fn encode(&self, x: Vec3, out: &mut [u8]) {
        let k = (x * EXPOSURE).max(Vec3::ZERO);
        let scale = (SRGB_LUT - 1) as f32 / (1.0 + k.max_element());
        let byte = |v: f32| self.srgb[((v * scale + 0.5) as u32 as usize).min(SRGB_LUT - 1)];
        out[0] = byte(k.x);
        out[1] = byte(k.y);
        out[2] = byte(k.z);
    }
}

/// What the shading stage reads: the mesh, texture and transformed vertices,
/// the finished z-buffer, the frame's view, lighting and pixel table.
pub(super) struct ShadeInputs<'a> {
    pub(super) mesh: &'a TubeMesh,
    pub(super) texture: &'a MucosaTexture,
    pub(super) verts: &'a [CamVertex],
    pub(super) g: GBuffer<'a>,
    pub(super) view: &'a View,
    pub(super) sh: &'a Shading<'a>,
    pub(super) pixels: &'a PixelTable,
}

/// Pixels per shading block: one AVX-512 register of `f32` (AVX2 and SSE2
/// run the same lane loops two or four registers at a time).
pub(super) const BLOCK: usize = 16;

/// Stage 4, **shade**: writes depth and colour of every pixel from the
/// z-buffer (deferred: each pixel is shaded once), with the scalar reference
/// ([`shade_scalar`]) or block by block ([`shade_blocks`], bitwise equal)
/// compiled for `level`.
#[inline(never)]
pub(super) fn shade(f: &ShadeInputs, level: SimdLevel, rgb: &mut [u8], depth: &mut [f32]) {
    match level {
        SimdLevel::Scalar => shade_scalar(f, rgb, depth),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: a renderer only holds levels `SimdLevel::available` reported.
        SimdLevel::Avx512 => unsafe { shade_avx512(f, rgb, depth) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        SimdLevel::Avx2 => unsafe { shade_avx2(f, rgb, depth) },
        _ => shade_blocks(f, rgb, depth),
    }
}

/// [`shade_blocks`] with AVX-512 enabled (16-lane loops, gathers).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2")]
unsafe fn shade_avx512(f: &ShadeInputs, rgb: &mut [u8], depth: &mut [f32]) {
    shade_blocks(f, rgb, depth)
}

/// [`shade_blocks`] with AVX2 enabled (8-lane loops, gathers).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn shade_avx2(f: &ShadeInputs, rgb: &mut [u8], depth: &mut [f32]) {
    shade_blocks(f, rgb, depth)
}

/// The scalar reference of [`shade`].
pub(super) fn shade_scalar(f: &ShadeInputs, rgb: &mut [u8], depth: &mut [f32]) {
    let n = f.view.intr.width * f.view.intr.height;
    for px in 0..n {
        shade_pixel(f, px, rgb, depth);
    }
}

/// Depth and colour of pixel `px` (the scalar reference, per pixel).
#[inline(always)]
fn shade_pixel(f: &ShadeInputs, px: usize, rgb: &mut [u8], depth: &mut [f32]) {
    let (view, g, pixels) = (f.view, &f.g, f.pixels);
    let out = &mut rgb[3 * px..3 * px + 3];
    let id = g.ids[px];
    if id == NO_TRIANGLE {
        depth[px] = view.far;
        out.fill(0);
        return;
    }
    let (dx, dy, len, vignette) = (pixels.dx[px], pixels.dy[px], pixels.len[px], pixels.vignette[px]);
    let d = Vec3::new(dx, dy, 1.0);
    let z = (1.0 / g.inv_z[px]).clamp(view.near, view.far);
    depth[px] = z;
    if id as usize >= f.mesh.cap_start {
        // The end cap is drawn as an opening (see `mod.rs`): no light returns.
        out.fill(0);
        return;
    }
    let (normal, albedo) = surface_sample(f.mesh, f.texture, f.verts, id, g.weights[px], d, z);
    let radiance = surface_radiance(normal, albedo, d, len, z, view, f.sh) * vignette;
    f.sh.encode(radiance, out);
}

/// Stage 4 block by block: for every pixel the operations of
/// [`shade_pixel`] in the same order, as loops over the [`BLOCK`] lanes of
/// a block (branch-free selects instead of branches), which vectorize at the
/// width the caller's target features allow:
///
/// 1. depth of every pixel (`1/z` clamped to the near and far planes, far
///    where no wall was drawn);
/// 2. per block: the triangle and barycentrics of each lane from the raster
///    weights; lanes of clipped or coarse triangles (rare) take the scalar
///    ray cast of [`surface_sample`];
/// 3. interpolated normal and surface coordinates (gathers), the albedo
///    ([`MucosaTexture::lane_texels`], [`MucosaTexture::fetch_lanes`],
///    [`MucosaTexture::blend_fetched`]), the lighting and tone mapping;
/// 4. the bytes of covered wall lanes, black elsewhere (the end cap is an
///    opening, see `mod.rs`).
///
/// Steps 2–4 are a software pipeline of four stages over the blocks, each a
/// block behind the one before: iteration `b` loads block `b`'s triangles
/// and corners ([`block_corners`]), interpolates block `b − 1`'s surface and
/// prefetches its texels ([`block_surface`],
/// [`MucosaTexture::prefetch_lanes`]), reads block `b − 2`'s texels
/// ([`MucosaTexture::fetch_lanes`]) and lights block `b − 3`
/// ([`shade_block`]); the triangles and corners are prefetched two and one
/// blocks ahead of their loads ([`prefetch_triangles`],
/// [`prefetch_corners`]). The loads are scalar (out of line) and their
/// results are read as vectors a stage later, not at once: a vector load of
/// values that scalar stores have only just written waits for those stores
/// (store-to-load forwarding does not combine them) — the largest stalls in
/// `perf annotate` of the schedule before. The stages' records live in
/// rings reused across blocks (no per-block zeroing or moves of ≈ 1 KB
/// records). Session 25 (`experiments/perf/results/shade_stages/`, the
/// same frames): the shading's samples per raster sample (the raster code
/// unchanged, so a measure within each run) fell from a median 0.318 to
/// 0.286 with these stages read at once and to 0.268 pipelined (−16 %) in
/// 4 alternating `perf record`s of `camera_probe`; the probe's own wall
/// times moved as much between rounds as between builds. The pixels after
/// the last whole block take [`shade_pixel`].
#[inline(always)]
fn shade_blocks(f: &ShadeInputs, rgb: &mut [u8], depth: &mut [f32]) {
    let n = f.view.intr.width * f.view.intr.height;
    write_depth(&f.g, f.view, depth);
    let blocks = n / BLOCK;
    let ids = &f.g.ids[..n];
    // Rings of the stages' outputs, indexed by block: a slot is rewritten
    // only after the stages that read it have run (corners: read one
    // iteration later; surfaces: one and two later, so a third slot is the
    // one written meanwhile; texels: one later).
    let mut corners = [BlockCorners::default(); 2];
    let mut surfaces = [BlockSurface::default(); 3];
    let mut texels = [LaneTexelValues::default(); 2];
    let stage = |b: usize, behind: usize| b.checked_sub(behind).filter(|&k| k < blocks);
    for b in 0..blocks + 3 {
        prefetch_triangles(f.mesh, ids, (b + 2) * BLOCK);
        prefetch_corners(f.mesh, ids, (b + 1) * BLOCK);
        if b < blocks {
            block_corners(f, b * BLOCK, depth, &mut corners[b % 2]);
        }
        if let Some(k) = stage(b, 1) {
            let surface = &mut surfaces[k % 3];
            block_surface(f, &corners[k % 2], surface);
            if surface.any_lit {
                f.texture.prefetch_lanes(&surface.texels);
            }
        }
        if let Some(k) = stage(b, 2) {
            let surface = &surfaces[k % 3];
            if surface.any_lit {
                f.texture.fetch_lanes(&surface.texels, &mut texels[k % 2]);
            }
        }
        if let Some(k) = stage(b, 3) {
            shade_block(f, k * BLOCK, &surfaces[k % 3], &texels[k % 2], rgb, depth);
        }
    }
    for px in blocks * BLOCK..n {
        shade_pixel(f, px, rgb, depth);
    }
}

/// Prefetches the vertex indices of the triangles of pixels `p0 .. p0 +
/// BLOCK` (nothing for a block past the image or a pixel without a triangle).
#[inline(always)]
fn prefetch_triangles(mesh: &TubeMesh, ids: &[u32], p0: usize) {
    let Some(block) = ids.get(p0..p0 + BLOCK) else { return };
    for &id in block {
        if let Some(t) = mesh.indices.get(id as usize) {
            prefetch(t);
        }
    }
}

/// Prefetches the normals and surface coordinates of the corners of the
/// triangles of pixels `p0 .. p0 + BLOCK` (as [`prefetch_triangles`]). With
/// both, the shading stage's median fell 218 → 199 µs per 64 × 64 frame in 8
/// alternating `camera_probe` rounds on a Zen 5
/// (`experiments/perf/results/shade_prefetch_bd87692/`); with the texels
/// prefetched too, 190 → 149 µs against no prefetch
/// (`experiments/perf/results/shade_pipeline_174c4e8/`).
#[inline(always)]
fn prefetch_corners(mesh: &TubeMesh, ids: &[u32], p0: usize) {
    let Some(block) = ids.get(p0..p0 + BLOCK) else { return };
    for &id in block {
        let Some(t) = mesh.indices.get(id as usize) else { continue };
        for &v in t {
            if let (Some(n), Some(uv)) = (mesh.normals.get(v as usize), mesh.surface_uv.get(v as usize)) {
                prefetch(n);
                prefetch(uv);
            }
        }
    }
}

/// The depth output of stage 4 alone (step 1 of [`shade_blocks`]): `1/z`
/// of the z-buffer inverted and clamped to `[near, far]`, `far` where no wall
/// was drawn — the same operations as [`shade_pixel`]'s depth, so a
/// depth-only frame ([`super::Renderer::render_depth`]) has bitwise the
/// depth of a full one.
#[inline(always)]
pub(super) fn write_depth(g: &GBuffer, view: &View, depth: &mut [f32]) {
    let n = view.intr.width * view.intr.height;
    let (inv_z, ids, depth) = (&g.inv_z[..n], &g.ids[..n], &mut depth[..n]);
    for ((d, &iz), &id) in depth.iter_mut().zip(inv_z).zip(ids) {
        let z = clamp(1.0 / iz, view.near, view.far);
        *d = if id == NO_TRIANGLE { view.far } else { z };
    }
}

/// [`write_depth`] compiled for `level` (it vectorizes at the width the
/// target features allow; every level gives the same bits).
#[inline(never)]
pub(super) fn depth_only(g: &GBuffer, view: &View, level: SimdLevel, depth: &mut [f32]) {
    match level {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: a renderer only holds levels `SimdLevel::available` reported.
        SimdLevel::Avx512 => unsafe { depth_only_avx512(g, view, depth) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        SimdLevel::Avx2 => unsafe { depth_only_avx2(g, view, depth) },
        _ => write_depth(g, view, depth),
    }
}

/// [`write_depth`] with AVX-512 enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2")]
unsafe fn depth_only_avx512(g: &GBuffer, view: &View, depth: &mut [f32]) {
    write_depth(g, view, depth)
}

/// [`write_depth`] with AVX2 enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn depth_only_avx2(g: &GBuffer, view: &View, depth: &mut [f32]) {
    write_depth(g, view, depth)
}

/// What step 2 and the corner loads of step 3a ([`block_corners`]) give
/// [`block_surface`] for one block.
#[derive(Clone, Copy, Default)]
struct BlockCorners {
    lit: [bool; BLOCK],
    any_lit: bool,
    cap: [bool; BLOCK],
    /// Barycentrics `λ₀, λ₁, λ₂` of every lane.
    l: [[f32; BLOCK]; 3],
    /// Per corner k (a, b, c): normal components `n[k][component][lane]`.
    n: [[[f32; BLOCK]; 3]; 3],
    /// Per corner k: surface coordinates `uv[k][coordinate][lane]`.
    uv: [[[f32; BLOCK]; 2]; 3],
}

/// What steps 2–3a of [`shade_blocks`] give the rest for one block: which
/// lanes are lit and, where any is, their interpolated normals and where
/// their surface coordinates fall in the texture.
#[derive(Clone, Copy, Default)]
struct BlockSurface {
    lit: [bool; BLOCK],
    any_lit: bool,
    n: [[f32; BLOCK]; 3],
    texels: LaneTexels<BLOCK>,
}

/// Step 2 and the corner loads of step 3a of [`shade_blocks`] for pixels
/// `p0 .. p0 + BLOCK` (all inside the image) whose depth is already written
/// (nothing but the flags where no lane is lit).
#[inline(always)]
fn block_corners(f: &ShadeInputs, p0: usize, depth: &[f32], out: &mut BlockCorners) {
    const N: usize = BLOCK;
    let mesh = f.mesh;
    let lanes = |v: &[f32]| -> [f32; N] { v[p0..p0 + N].try_into().expect("block inside the image") };
    let ids: [u32; N] = f.g.ids[p0..p0 + N].try_into().expect("block inside the image");
    let q: &[[f32; 2]; N] = f.g.weights[p0..p0 + N].try_into().expect("block inside the image");
    let (z, dx, dy) = (lanes(depth), lanes(&f.pixels.dx), lanes(&f.pixels.dy));
    // Indices are clamped into range (a no-op on valid meshes) so the
    // loads below are in bounds whatever the mesh holds.
    let (last_tri, last_vert) = (mesh.indices.len() - 1, mesh.vertices.len().min(mesh.normals.len()).min(mesh.surface_uv.len()) - 1);

    // 2. Triangle, cap flag and barycentrics per lane (integer and float
    // loops apart, so both vectorize). Meshes have fewer than `u32::MAX`
    // triangles and vertices (ids are `u32`), so the clamps can be done in `u32`.
    let (last_tri, last_vert) = (last_tri.min(u32::MAX as usize) as u32, last_vert.min(u32::MAX as usize) as u32);
    let cap_start = mesh.cap_start.min(u32::MAX as usize) as u32;
    let mut covered = [false; N];
    let (mut ia, mut ib, mut ic) = ([0u32; N], [0u32; N], [0u32; N]);
    let mut tri_ids = [0u32; N];
    for l in 0..N {
        let c = ids[l] != NO_TRIANGLE;
        covered[l] = c;
        let id = if c { ids[l].min(last_tri) } else { 0 };
        tri_ids[l] = id;
        out.cap[l] = id >= cap_start;
    }
    // SAFETY: every `tri_ids[l] ≤ last_tri < indices.len()`.
    unsafe { fetch_triangles(&mesh.indices, &tri_ids, last_vert, [&mut ia, &mut ib, &mut ic]) };
    let [l0, l1, l2] = &mut out.l;
    for l in 0..N {
        // `interpolation_weights(q1·z, q2·z)`; NaN weights (ray-cast lanes) read as 0 here.
        let nan = q[l][0].is_nan();
        let (q1, q2) = (if nan { 0.0 } else { q[l][0] }, if nan { 0.0 } else { q[l][1] });
        let a = clamp(q1 * z[l], 0.0, 1.0);
        let b = clamp(q2 * z[l], 0.0, 1.0 - a);
        (l0[l], l1[l], l2[l]) = (1.0 - a - b, a, b);
    }
    let mut cast = [false; N];
    for l in 0..N {
        out.lit[l] = covered[l] & !out.cap[l];
        cast[l] = covered[l] & q[l][0].is_nan();
    }
    out.any_lit = out.lit.iter().any(|&x| x);
    if !out.any_lit {
        // Only background and end-cap pixels (all black: step 4's result).
        return;
    }
    if cast.iter().any(|&x| x) {
        for l in 0..N {
            if cast[l] {
                // Clipped or coarse triangle: the scalar ray cast.
                let (tri, w) = surface_triangle(mesh, f.verts, ids[l], q[l], Vec3::new(dx[l], dy[l], 1.0), z[l]);
                let v = |k: u32| k.min(last_vert);
                (ia[l], ib[l], ic[l]) = (v(tri[0]), v(tri[1]), v(tri[2]));
                (l0[l], l1[l], l2[l]) = (w[0], w[1], w[2]);
            }
        }
    }
    // 3a. The corners' normals and surface coordinates.
    // SAFETY: `ia, ib, ic ≤ last_vert`, within the normals and surface coordinates.
    unsafe { fetch_corners(mesh, [&ia, &ib, &ic], &mut out.n, &mut out.uv) };
}

/// Step 3a of [`shade_blocks`] for a block from its [`block_corners`]:
/// interpolated normal and surface coordinates (`surface_sample`,
/// `surface_coords`) and where they fall in the texture.
#[inline(always)]
fn block_surface(f: &ShadeInputs, c: &BlockCorners, out: &mut BlockSurface) {
    const N: usize = BLOCK;
    (out.lit, out.any_lit) = (c.lit, c.any_lit);
    if !c.any_lit {
        return;
    }
    let ([na, nb, nc], [ua, ub, uc], [l0, l1, l2], cap) = (&c.n, &c.uv, &c.l, &c.cap);
    let (mut nx, mut ny, mut nz) = ([0f32; N], [0f32; N], [0f32; N]);
    let (mut s, mut u) = ([0f32; N], [0f32; N]);
    for l in 0..N {
        nx[l] = na[0][l] * l0[l] + nb[0][l] * l1[l] + nc[0][l] * l2[l];
        ny[l] = na[1][l] * l0[l] + nb[1][l] * l1[l] + nc[1][l] * l2[l];
        nz[l] = na[2][l] * l0[l] + nb[2][l] * l1[l] + nc[2][l] * l2[l];
        let ub1 = unwrap_turn(ub[1][l], ua[1][l]);
        let uc1 = if cap[l] { 0.5 * (ua[1][l] + ub1) } else { unwrap_turn(uc[1][l], ua[1][l]) };
        s[l] = ua[0][l] * l0[l] + ub[0][l] * l1[l] + uc[0][l] * l2[l];
        u[l] = ua[1][l] * l0[l] + ub1 * l1[l] + uc1 * l2[l];
    }
    out.n = [nx, ny, nz];
    out.texels = f.texture.lane_texels(&s, &u);
}

/// Steps 3a (the albedo) to 4 of [`shade_blocks`] for pixels `p0 .. p0 +
/// BLOCK` from their [`block_surface`] and the texels
/// [`MucosaTexture::fetch_lanes`] read for it.
#[inline(always)]
fn shade_block(f: &ShadeInputs, p0: usize, surface: &BlockSurface, values: &LaneTexelValues<BLOCK>, rgb: &mut [u8], depth: &[f32]) {
    const N: usize = BLOCK;
    let (view, sh) = (f.view, f.sh);
    let BlockSurface { lit, any_lit, n: [nx, ny, nz], texels } = surface;
    let (lit, any_lit) = (*lit, *any_lit);
    if !any_lit {
        // Only background and end-cap pixels: all black (step 4's result).
        rgb[3 * p0..3 * (p0 + N)].fill(0);
        return;
    }
    let lanes = |v: &[f32]| -> [f32; N] { v[p0..p0 + N].try_into().expect("block inside the image") };
    let (z, dx, dy, len, vig) = (lanes(depth), lanes(&f.pixels.dx), lanes(&f.pixels.dy), lanes(&f.pixels.len), lanes(&f.pixels.vignette));
    let mut albedo = [[0f32; N]; 3];
    f.texture.blend_fetched(texels, values, &mut albedo);

    // 3b. Lighting (`surface_radiance`), vignetting and tone mapping (`Shading::encode`).
    let w = &view.to_world;
    let mut idx = [[0u32; N]; 3];
    for l in 0..N {
        let rx = w.x_axis.x * dx[l] + w.y_axis.x * dy[l] + w.z_axis.x * 1.0;
        let ry = w.x_axis.y * dx[l] + w.y_axis.y * dy[l] + w.z_axis.y * 1.0;
        let rz = w.x_axis.z * dx[l] + w.y_axis.z * dy[l] + w.z_axis.z * 1.0;
        let dot = nx[l] * rx + ny[l] * ry + nz[l] * rz;
        let nlen = (nx[l] * nx[l] + ny[l] * ny[l] + nz[l] * nz[l]).sqrt();
        let cos = (-dot / (nlen * len[l]).max(1e-12)).max(0.0);
        let dist = (z[l] * len[l]).max(MIN_LIGHT_DISTANCE_MM);
        let irradiance = sh.gain / (dist * dist);
        // `fast_pow` for `x > 0` (lanes with `cos ≤ spec_cut ≥ 0` are not lit),
        // computed for every lane and selected, so the loop has no branch.
        let lit_spec = sh.specular * fast_exp2_wrapping((sh.shininess * fast_log2(cos)).max(-126.0));
        let spec = if cos > sh.spec_cut { lit_spec } else { 0.0 };
        let k = |a: f32| {
            let x = (a * cos + spec) * irradiance * vig[l] * EXPOSURE;
            if x > 0.0 { x } else { 0.0 }
        };
        let (kr, kg, kb) = (k(albedo[0][l]), k(albedo[1][l]), k(albedo[2][l]));
        let top = greater(kr, greater(kg, kb));
        let scale = (SRGB_LUT - 1) as f32 / (1.0 + top);
        let t = |x: f32| table_index(x * scale + 0.5);
        idx[0][l] = t(kr);
        idx[1][l] = t(kg);
        idx[2][l] = t(kb);
    }
    // Unlit lanes read entry 0, which is black (checked below).
    for c in 0..3 {
        for l in 0..N {
            idx[c][l] = if lit[l] { idx[c][l] } else { 0 };
        }
    }

    // 4. Bytes (wall lanes lit; the end cap and lanes without a triangle black).
    let out = &mut rgb[3 * p0..3 * (p0 + N)];
    let srgb: &[u8; SRGB_LUT] = sh.srgb.try_into().expect("sRGB table of SRGB_LUT entries");
    if srgb[0] == 0 {
        for l in 0..N {
            for c in 0..3 {
                // `idx ≤ SRGB_LUT − 1` (`table_index`).
                out[3 * l + c] = srgb[idx[c][l] as usize & (SRGB_LUT - 1)];
            }
        }
    } else {
        for l in 0..N {
            for c in 0..3 {
                out[3 * l + c] = if lit[l] { srgb[idx[c][l] as usize & (SRGB_LUT - 1)] } else { 0 };
            }
        }
    }
}

/// The vertex indices of triangles `ids`, each at most `last_vert`, into
/// `out` (corner k of lane l in `out[k][l]`), by one scalar load per lane:
/// kept out of line, so it is compiled for the baseline target and not
/// turned into gathers. With this
/// and [`fetch_corners`] and the texture's texel fetch, `shade_avx512` went
/// from 45 gather instructions to 1 and the shading stage's median time fell
/// ≈ 4 % on a Zen 5, within one round's noise
/// (`experiments/perf/results/shade_fetch_04693e1/`); the frames are the
/// same bits (the loads read the same values, the arithmetic is unchanged).
///
/// # Safety
/// Every `ids[l] < indices.len()`.
#[inline(never)]
unsafe fn fetch_triangles<const N: usize>(indices: &[[u32; 3]], ids: &[u32; N], last_vert: u32, out: [&mut [u32; N]; 3]) {
    let [a, b, c] = out;
    for l in 0..N {
        // SAFETY: the caller's.
        let t = unsafe { *indices.get_unchecked(ids[l] as usize) };
        (a[l], b[l], c[l]) = (t[0].min(last_vert), t[1].min(last_vert), t[2].min(last_vert));
    }
}

/// The normals and surface coordinates of the corners `corners[k][l]`
/// (structure of arrays: `n[k][component][l]`, `uv[k][coordinate][l]`), by
/// scalar loads out of line like [`fetch_triangles`].
///
/// # Safety
/// Every index `< mesh.normals.len()` and `< mesh.surface_uv.len()`.
#[inline(never)]
unsafe fn fetch_corners<const N: usize>(mesh: &TubeMesh, corners: [&[u32; N]; 3], n: &mut [[[f32; N]; 3]; 3], uv: &mut [[[f32; N]; 2]; 3]) {
    for l in 0..N {
        for k in 0..3 {
            let i = corners[k][l] as usize;
            // SAFETY: the caller's.
            let (v, t) = unsafe { (*mesh.normals.get_unchecked(i), *mesh.surface_uv.get_unchecked(i)) };
            (n[k][0][l], n[k][1][l], n[k][2][l]) = (v.x, v.y, v.z);
            (uv[k][0][l], uv[k][1][l]) = (t[0], t[1]);
        }
    }
}

/// `(v as u32).min(SRGB_LUT − 1)` (what [`Shading::encode`] computes) for
/// every `f32`, including NaN and negatives (both 0), clamped in `f32` first
/// so the conversion needs no saturation (which AVX2 lacks for `u32`).
#[inline(always)]
pub(super) fn table_index(v: f32) -> u32 {
    const TOP: f32 = (SRGB_LUT - 1) as f32;
    let v = if v > 0.0 { v } else { 0.0 };
    let v = if v < TOP { v } else { TOP };
    // SAFETY: `v ∈ [0, SRGB_LUT − 1]`, so its truncation fits an `i32`.
    (unsafe { v.to_int_unchecked::<i32>() }) as u32
}

/// `if a > b { a } else { b }`: glam's `Vec3::max` / `max_element` per component.
#[inline(always)]
fn greater(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// `x.clamp(lo, hi)` without the `lo ≤ hi` assertion (same comparisons, so
/// bitwise the same result wherever `clamp` does not panic).
#[inline(always)]
pub(super) fn clamp(x: f32, lo: f32, hi: f32) -> f32 {
    let x = if x < lo { lo } else { x };
    if x > hi { hi } else { x }
}

/// `u` unwrapped to within half a turn of `u_ref` (the seam rule of [`surface_coords`]).
#[inline(always)]
fn unwrap_turn(u: f32, u_ref: f32) -> f32 {
    let d = u - u_ref;
    if d > 0.5 {
        u - 1.0
    } else if d < -0.5 {
        u + 1.0
    } else {
        u
    }
}

/// The triangle and barycentrics a pixel of triangle `id` with z-buffer
/// weights `weights` shows along the ray `d` at z-depth `z`: the fine
/// triangle with the raster weights, or for clipped / coarse triangles (NaN
/// first weight) the drawn triangle with the ray-cast barycentrics.
#[inline(always)]
fn surface_triangle(mesh: &TubeMesh, verts: &[CamVertex], id: u32, weights: [f32; 2], d: Vec3, z: f32) -> ([u32; 3], [f32; 3]) {
    let fine = mesh.indices[id as usize];
    match weights {
        [q1, q2] if !q1.is_nan() => (fine, interpolation_weights(q1 * z, q2 * z)),
        [_, step] => {
            // Clipped (step NaN) or coarse (step = ring step) triangle: cast the ray.
            let tri = if step > 1.0 {
                let p = mesh.per_ring;
                coarse_triangle(fine, id as usize / (2 * p), step as usize, p)
            } else {
                fine
            };
            let [a, b, c] = tri;
            (tri, barycentrics(verts[a as usize].p, verts[b as usize].p, verts[c as usize].p, d))
        }
    }
}

/// The interpolated (unnormalized) normal and the albedo of the point of
/// triangle `id` seen through a pixel with z-buffer weights `weights` along
/// the camera-space ray `d` (`d.z = 1`) at z-depth `z`.
#[inline(always)]
pub(super) fn surface_sample(mesh: &TubeMesh, texture: &MucosaTexture, verts: &[CamVertex], id: u32, weights: [f32; 2], d: Vec3, z: f32) -> (Vec3, Vec3) {
    let (tri, [la, lb, lc]) = surface_triangle(mesh, verts, id, weights, d, z);
    let cap = id as usize >= mesh.cap_start;
    let [ia, ib, ic] = [tri[0] as usize, tri[1] as usize, tri[2] as usize];
    let n = mesh.normals[ia] * la + mesh.normals[ib] * lb + mesh.normals[ic] * lc;
    let (s, u) = surface_coords(mesh, tri, cap, [la, lb, lc]);
    (n, texture.sample(s, u))
}

/// The pose-independent constants of every pixel for shading (structure of
/// arrays, row-major), rebuilt only when the intrinsics or the vignetting change.
#[derive(Debug, Clone, Default)]
pub(super) struct PixelTable {
    pub(super) key: Option<(Intrinsics, u32, u32)>,
    /// Camera-space ray `(dx, dy, 1)` through the pixel centre.
    pub(super) dx: Vec<f32>,
    pub(super) dy: Vec<f32>,
    /// `‖(dx, dy, 1)‖`.
    pub(super) len: Vec<f32>,
    /// Vignetting factor.
    pub(super) vignette: Vec<f32>,
}

impl PixelTable {
    pub(super) fn update(&mut self, intr: &Intrinsics, vignetting: f32, inv_corner2: f32) {
        let key = Some((*intr, vignetting.to_bits(), inv_corner2.to_bits()));
        if self.key == key {
            return;
        }
        self.key = key;
        for v in [&mut self.dx, &mut self.dy, &mut self.len, &mut self.vignette] {
            v.clear();
        }
        for j in 0..intr.height {
            let dy = (j as f32 + 0.5 - intr.cy) / intr.fy;
            let ry = j as f32 + 0.5 - intr.cy;
            for i in 0..intr.width {
                let dx = (i as f32 + 0.5 - intr.cx) / intr.fx;
                let rx = i as f32 + 0.5 - intr.cx;
                self.dx.push(dx);
                self.dy.push(dy);
                self.len.push(Vec3::new(dx, dy, 1.0).length());
                self.vignette.push(1.0 - vignetting * (rx * rx + ry * ry) * inv_corner2);
            }
        }
    }
}

/// Barycentrics `[λ₀, λ₁, λ₂]` from `λ₁, λ₂`, clamped to the triangle.
#[inline(always)]
pub(super) fn interpolation_weights(l1: f32, l2: f32) -> [f32; 3] {
    let l1 = l1.clamp(0.0, 1.0);
    let l2 = l2.clamp(0.0, 1.0 - l1);
    [1.0 - l1 - l2, l1, l2]
}

/// Linear radiance reaching the camera from a surface point with
/// (unnormalized) normal `n` and albedo `albedo`, seen along the camera-space
/// ray `d` (with `d.z = 1`, length `ray_len`) at z-depth `z` (mm). The scalar
/// reference of the lighting in [`shade_block`].
#[inline(always)]
pub(super) fn surface_radiance(n: Vec3, albedo: Vec3, d: Vec3, ray_len: f32, z: f32, view: &View, sh: &Shading) -> Vec3 {
    let ray_world = view.to_world * d;
    let cos = (-n.dot(ray_world) / (n.length() * ray_len).max(1e-12)).max(0.0);
    let dist = (z * ray_len).max(MIN_LIGHT_DISTANCE_MM);
    let irradiance = sh.gain / (dist * dist);
    let spec = if cos > sh.spec_cut { sh.specular * fast_pow(cos, sh.shininess) } else { 0.0 };
    (albedo * cos + Vec3::splat(spec)) * irradiance
}

/// Barycentric weights of the point where the camera ray `d` (from the
/// origin) meets the plane of camera-space triangle `(a, b, c)`, clamped to
/// the triangle (Möller–Trumbore without the range tests).
#[inline(always)]
pub(super) fn barycentrics(a: Vec3, b: Vec3, c: Vec3, d: Vec3) -> [f32; 3] {
    let (e1, e2) = (b - a, c - a);
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-20 {
        return [1.0 / 3.0; 3];
    }
    let inv = 1.0 / det;
    let t = -a;
    let u = (t.dot(p) * inv).clamp(0.0, 1.0);
    let v = (d.dot(t.cross(e1)) * inv).clamp(0.0, 1.0 - u);
    [1.0 - u - v, u, v]
}

/// Interpolated surface coordinates `(s mm, θ/2π)` of a point of triangle
/// `tri` (`cap`: an end-cap triangle) with barycentrics `l`. `θ/2π` is unwrapped relative to the first
/// vertex across the 0/1 seam; the cap centre (which has no angle) takes the
/// mean angle of its two rim vertices.
#[inline(always)]
pub(super) fn surface_coords(mesh: &TubeMesh, tri: [u32; 3], cap: bool, l: [f32; 3]) -> (f32, f32) {
    let uv = &mesh.surface_uv;
    let [ua, ub, uc] = [uv[tri[0] as usize], uv[tri[1] as usize], uv[tri[2] as usize]];
    let unwrap = |u: f32| {
        let d = u - ua[1];
        if d > 0.5 {
            u - 1.0
        } else if d < -0.5 {
            u + 1.0
        } else {
            u
        }
    };
    let ub1 = unwrap(ub[1]);
    let uc1 = if cap { 0.5 * (ua[1] + ub1) } else { unwrap(uc[1]) };
    let s = ua[0] * l[0] + ub[0] * l[1] + uc[0] * l[2];
    let u = ua[1] * l[0] + ub1 * l[1] + uc1 * l[2];
    (s, u)
}

/// The table from a tone-mapped value `t ∈ [0, 1]` (index `t · (N−1)`) to an
/// sRGB-encoded byte.
pub(super) fn srgb_table() -> Vec<u8> {
    (0..SRGB_LUT)
        .map(|k| {
            let t = k as f32 / (SRGB_LUT - 1) as f32;
            let e = if t <= 0.003_130_8 { 12.92 * t } else { 1.055 * t.powf(1.0 / 2.4) - 0.055 };
            (e * 255.0 + 0.5).clamp(0.0, 255.0) as u8
        })
        .collect()
}

/// `x^y` for `x ∈ [0, 1]`, `y ≥ 0`, accurate to ~1e-4 relative: `2^(y·log2 x)`
/// with polynomial `log2`/`exp2` (the specular term needs no more, and
/// `powf` per pixel would cost a third of the frame).
#[inline(always)]
pub(super) fn fast_pow(x: f32, y: f32) -> f32 {
    if x <= 0.0 {
        return if y == 0.0 { 1.0 } else { 0.0 };
    }
    fast_exp2((y * fast_log2(x)).max(-126.0))
}

/// `log2 x` for finite `x > 0`: exponent bits plus an atanh series for the mantissa.
#[inline(always)]
pub(super) fn fast_log2(x: f32) -> f32 {
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 127;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let t = (m - 1.0) / (m + 1.0);
    let t2 = t * t;
    let ln_m = 2.0 * t * (1.0 + t2 * (1.0 / 3.0 + t2 * (1.0 / 5.0 + t2 * (1.0 / 7.0 + t2 * (1.0 / 9.0)))));
    e as f32 + ln_m * std::f32::consts::LOG2_E
}

/// [`fast_exp2`] with a wrapping exponent add (the same value wherever
/// `fast_exp2` does not overflow; no overflow check for the lanes of
/// [`shade_block`] whose result is discarded, computed branch-free) and the
/// saturating conversions written as selects ([`saturating_i32`]), so the
/// lane loop vectorizes.
#[inline(always)]
fn fast_exp2_wrapping(x: f32) -> f32 {
    let i = saturating_i32(x) as f32;
    let i = if i > x { i - 1.0 } else { i };
    let f = (x - i) * std::f32::consts::LN_2;
    let p = 1.0 + f * (1.0 + f * (0.5 + f * (1.0 / 6.0 + f * (1.0 / 24.0 + f * (1.0 / 120.0 + f * (1.0 / 720.0))))));
    p * f32::from_bits((saturating_i32(i).wrapping_add(127) as u32) << 23)
}

/// `2^x` for `x ∈ [−126, 0]`: integer part in the exponent bits, a degree-6
/// polynomial for the fraction.
#[inline(always)]
pub(super) fn fast_exp2(x: f32) -> f32 {
    let i = x as i32 as f32; // x ≤ 0: truncation rounds up
    let i = if i > x { i - 1.0 } else { i };
    let f = (x - i) * std::f32::consts::LN_2;
    let p = 1.0 + f * (1.0 + f * (0.5 + f * (1.0 / 6.0 + f * (1.0 / 24.0 + f * (1.0 / 120.0 + f * (1.0 / 720.0))))));
    p * f32::from_bits((((i as i32) + 127) as u32) << 23)
}
