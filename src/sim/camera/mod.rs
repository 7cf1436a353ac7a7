//! The tip camera: a z-buffer triangle rasterizer with deferred shading that
//! renders what the endoscope sees (RGB8) and its ground-truth z-depth (mm)
//! straight into caller-supplied buffers (the runtime renders into shared
//! memory).
//!
//! One frame of [`Renderer::render`] runs four named stages:
//!
//! 1. **cull** — the mesh is split once per model into chunks of consecutive
//!    triangles (4 ring gaps ≈ 384 triangles) with bounding spheres; chunks
//!    outside the view frustum (near, far and the four side planes) are
//!    dropped. Culling by an arc-length window around the camera's centerline
//!    projection is deliberately *not* used: in a tight bend a ray of length ℓ
//!    can cross much more than ℓ of arc length near the inner wall, so such a
//!    window is not conservative, while the sphere test over the ~110 chunks of
//!    a model is exact-conservative and costs about a microsecond.
//!
//!    **level of detail** — a far wall chunk that is a verified block of ring
//!    gaps may be drawn from every 2nd or 4th of its rings (all vertices
//!    around, both border rings kept, so no T-junctions), where that ring step
//!    stays sub-pixel and the skipped vertices lie within 0.02 mm of the coarse
//!    surface (see [`chunks::ChunkLod`]); on folded walls this is rare by design, the
//!    depth must match the exact mesh.
//! 2. **transform / clip** — vertices of the visible chunks (of coarse chunks
//!    only their kept rings) go to camera space and are projected once (4 or
//!    16 at a time, from a structure-of-arrays copy built with the chunks);
//!    triangles crossing the near plane are clipped against it
//!    (Sutherland–Hodgman) when rasterized.
//! 3. **rasterize** — chunks front to back, each first tested against a coarse
//!    tile depth buffer (occlusion culling, conservative; only tiles under
//!    chunks drawn since the last refresh are refreshed); quads (on the ring
//!    grid of [`TubeMesh`], tested 2 per SSE2 step into a bit mask) and then
//!    triangles whose bounding box holds no pixel centre are rejected from
//!    per-vertex integer pixel spans, and in chunks whose sphere reaches the
//!    near plane the triangles entirely behind it (they draw nothing); the
//!    rest (a chunk's *candidates*, in order) get back-face rejection, edge
//!    functions with a watertight tie rule (shared edges and vertices are
//!    evaluated bit-identically and owned by exactly one triangle; four centres per SSE2 step; the one-centre
//!    triangles of the far wall 16 at a time), perspective-correct `1/z` and
//!    barycentrics, and a z-buffer of `(1/z, triangle id, weights)`.
//! 4. **shade** — once per covered pixel: the barycentrics (recomputed by a
//!    ray/triangle intersection for near-clipped triangles) give the
//!    interpolated normal and surface coordinates `(s, θ/2π)`, the albedo comes
//!    from the mucosa texture, lit by a point light at the camera
//!    (inverse-square fall-off, Lambert + Blinn–Phong with `h = l = v`), then
//!    vignetting, Reinhard tone mapping (on the brightest channel) and the sRGB
//!    transfer curve.
//!
//!    **The end cap is an opening, not a wall**: a model is a segment of a
//!    colon that goes on beyond `L_c`, closed by a flat cap only so that the
//!    contacts have a wall there. Pixels of the cap keep its depth (the
//!    ground-truth depth map is the geometry) but are drawn black: no light
//!    comes back from the lumen that continues past the segment. Lit head-on,
//!    the flat cap was the brightest surface in view within ~60 mm of the end,
//!    so the darkest region (the dark-lumen target) jumped to the walls around
//!    it, the gate closed and dark-lumen methods stalled at ~0.93 of `L_c`
//!    (issue 14; `baselines::follower` tests that a dark-lumen follower now
//!    reaches the end of C0, C1 and C2).
//!
//! Camera convention (shared with the robot): [`CameraPose::rotation`] maps
//! camera axes to world axes; the camera looks along its local +Z, local +X is
//! image-right and local +Y is image-down. The output is deterministic: the
//! same inputs give bitwise identical frames, whatever was rendered before.
//! The SIMD paths ([`SimdLevel`]: SSE2, the x86-64 baseline, and AVX2 /
//! AVX-512 detected at run time) perform the same IEEE operations in the same
//! order as their scalar references (no FMA), so every level gives bitwise
//! identical frames; the tests check this for every level the CPU runs.
//!
//! Files: [`view`] (pose, intrinsics, errors, the per-frame view),
//! [`chunks`] (per-model preparation), [`simd`] (the instruction-set
//! levels), then one file per stage: [`cull`], [`transform`], [`raster`],
//! [`shade`]. [`Renderer::render`] is the ordered list of the stages, each
//! timed ([`RenderTimes`]).

mod chunks;
mod cull;
mod raster;
mod shade;
mod simd;
mod transform;
mod view;
#[cfg(test)]
mod tests;

use std::time::{Duration, Instant};

pub use simd::SimdLevel;
pub use view::{CameraPose, Intrinsics, RenderError};

use crate::config::CameraConfig;
use crate::sim::colon::ColonModel;
use crate::sim::mesh::TubeMesh;
use chunks::{MODEL_CACHE, MeshChunks, MeshKey, VertexSoa, build_chunks, ring_grid};
use cull::VisibleChunk;
use raster::{Candidate, Geometry, TILE, ZBuffer};
use shade::{GBuffer, PixelTable, ShadeInputs, Shading, srgb_table};
use transform::{CamVertex, PixelSpan};
use view::{View, validate};

/// Time spent in each stage of [`Renderer::render`] since the renderer was
/// built (diagnostics for `colonav bench` and the benches; never read by
/// the rendering itself, so frames do not depend on it).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RenderTimes {
    /// Frames rendered.
    pub frames: u64,
    /// Looking up (or, on first use, building) the model's chunks.
    pub prepare: Duration,
    /// Stage 1: frustum culling, level of detail, front-to-back order.
    pub cull: Duration,
    /// Stage 2: vertex transform and projection.
    pub transform: Duration,
    /// Stage 3: rasterization into the z-buffer (incl. its reset).
    pub raster: Duration,
    /// Stage 4: shading and depth output.
    pub shade: Duration,
}

impl RenderTimes {
    /// Adds what `now` holds beyond `before` (two readings of one renderer).
    pub fn add_since(&mut self, now: &RenderTimes, before: &RenderTimes) {
        self.frames += now.frames - before.frames;
        self.prepare += now.prepare - before.prepare;
        self.cull += now.cull - before.cull;
        self.transform += now.transform - before.transform;
        self.raster += now.raster - before.raster;
        self.shade += now.shade - before.shade;
    }

    /// Sum of the stage times.
    pub fn total(&self) -> Duration {
        self.prepare + self.cull + self.transform + self.raster + self.shade
    }
}

/// Adds the time since the last lap to a stage's counter.
struct StageClock(Instant);

impl StageClock {
    fn lap(&mut self, stage: &mut Duration) {
        let now = Instant::now();
        *stage += now - self.0;
        self.0 = now;
    }
}

/// The tip-camera renderer. It owns every scratch buffer (camera-space
/// vertices, z-buffer, triangle ids, occlusion tiles, per-model culling
/// chunks), so rendering allocates nothing once warmed up for a model and an
/// image size. One renderer per thread; it is cheap to create.
#[derive(Debug, Clone)]
pub struct Renderer {
    models: Vec<MeshChunks>,
    verts: Vec<CamVertex>,
    spans: Vec<PixelSpan>,
    visible: Vec<VisibleChunk>,
    ranges: Vec<(u32, u32)>,
    cands: Vec<Candidate>,
    pixels: PixelTable,
    inv_z: Vec<f32>,
    ids: Vec<u32>,
    weights: Vec<[f32; 2]>,
    tiles: Vec<f32>,
    srgb: Vec<u8>,
    simd: SimdLevel,
    times: RenderTimes,
}

impl Default for Renderer {
    fn default() -> Self {
        Self::new()
    }
}

impl Renderer {
    /// An empty renderer; buffers grow on the first frame.
    pub fn new() -> Self {
        Self::with_capacity(0, 0)
    }

    /// A renderer with pixel buffers pre-sized for `width × height` images.
    pub fn with_capacity(width: usize, height: usize) -> Self {
        let n = width * height;
        Self {
            models: Vec::with_capacity(MODEL_CACHE),
            verts: Vec::new(),
            spans: Vec::new(),
            visible: Vec::new(),
            ranges: Vec::new(),
            cands: Vec::new(),
            pixels: PixelTable::default(),
            inv_z: Vec::with_capacity(n),
            ids: Vec::with_capacity(n),
            weights: Vec::with_capacity(n),
            tiles: Vec::with_capacity(n.div_ceil(TILE * TILE) + width + height),
            srgb: srgb_table(),
            simd: SimdLevel::detect(),
            times: RenderTimes::default(),
        }
    }

    /// Renders `model` seen from `pose` with camera `cam`.
    ///
    /// * `rgb`: row-major RGB8, `3 · W · H` bytes, pixel `(i, j)` at
    ///   `3 · (j · W + i)`;
    /// * `depth`: row-major z-depth along the optical axis (not ray length),
    ///   mm, `W · H` values.
    ///
    /// Pixels that see no wall nearer than `far_mm` get depth `far_mm` and
    /// black. Wrong buffer sizes or an unusable camera/pose give an error and
    /// leave the buffers untouched.
    pub fn render(&mut self, model: &ColonModel, pose: &CameraPose, cam: &CameraConfig, rgb: &mut [u8], depth: &mut [f32]) -> Result<(), RenderError> {
        let view = validate(pose, cam, rgb.len(), depth.len())?;
        let (mut clock, mut times) = self.z_buffer(model, &view);
        self.shade(model, cam, &view, rgb, depth);
        clock.lap(&mut times.shade);
        times.frames += 1;
        self.times = times;
        Ok(())
    }

    /// The depth map of [`Renderer::render`] alone: stages 1–3 as there and
    /// of stage 4 only the depth output, bitwise the `depth` that
    /// [`Renderer::render`] writes for the same inputs (no colour: for
    /// callers whose frames are read only as depth, e.g. ground-truth
    /// depth-quantile targets; the shading is ≈ 30 % of a 64×64 frame).
    /// Errors as [`Renderer::render`]'s, leaving `depth` untouched.
    pub fn render_depth(&mut self, model: &ColonModel, pose: &CameraPose, cam: &CameraConfig, depth: &mut [f32]) -> Result<(), RenderError> {
        let rgb_len = 3 * cam.width as usize * cam.height as usize;
        let view = validate(pose, cam, rgb_len, depth.len())?;
        let (mut clock, mut times) = self.z_buffer(model, &view);
        let g = GBuffer { inv_z: &self.inv_z, ids: &self.ids, weights: &self.weights };
        shade::depth_only(&g, &view, self.simd, depth);
        clock.lap(&mut times.shade);
        times.frames += 1;
        self.times = times;
        Ok(())
    }

    /// Stages 1–3 of a frame (prepare, cull, transform, rasterize) into the
    /// z-buffer, each timed; returns the clock and the times so far for the
    /// caller's stage 4.
    fn z_buffer(&mut self, model: &ColonModel, view: &View) -> (StageClock, RenderTimes) {
        let mut clock = StageClock(Instant::now());
        let mut times = self.times;
        let slot = self.chunks_for(&model.mesh);
        clock.lap(&mut times.prepare);
        self.cull(slot, view, model.mesh.per_ring);
        clock.lap(&mut times.cull);
        self.transform(slot, &model.mesh, view);
        clock.lap(&mut times.transform);
        self.rasterize(slot, &model.mesh, view);
        clock.lap(&mut times.raster);
        (clock, times)
    }

    /// The instruction-set level the stages run on (the widest this CPU
    /// runs, unless set); every level renders bitwise the same frames.
    pub fn simd(&self) -> SimdLevel {
        self.simd
    }

    /// Runs the stages on `level` from now on (e.g. the scalar reference);
    /// returns `false`, changing nothing, if this CPU does not run it.
    pub fn set_simd(&mut self, level: SimdLevel) -> bool {
        let ok = level.is_available();
        if ok {
            self.simd = level;
        }
        ok
    }

    /// Time spent per stage so far.
    pub fn stage_times(&self) -> RenderTimes {
        self.times
    }

    /// Stage 1: the visible chunks of model `slot`, their level of detail,
    /// front to back (the transform does not depend on the order).
    fn cull(&mut self, slot: usize, view: &View, per_ring: usize) {
        let chunks = &self.models[slot].chunks;
        cull::cull(chunks, view, &mut self.visible);
        cull::choose_lod(chunks, view, per_ring, &mut self.visible);
    }

    /// Stage 2: camera-space vertices and pixel spans of the visible chunks.
    fn transform(&mut self, slot: usize, mesh: &TubeMesh, view: &View) {
        let m = &self.models[slot];
        transform::transform(mesh, &m.soa, &m.chunks, &self.visible, view, &mut self.ranges, &mut self.verts, &mut self.spans, self.simd);
        cull::sort_front_to_back(&mut self.visible);
    }

    /// Stage 3: the z-buffer of the visible chunks.
    fn rasterize(&mut self, slot: usize, mesh: &TubeMesh, view: &View) {
        let m = &self.models[slot];
        let mut target = ZBuffer::reset(&mut self.inv_z, &mut self.ids, &mut self.weights, &mut self.tiles, view);
        let geometry = Geometry { mesh, chunks: &m.chunks, grid: m.grid, verts: &self.verts, spans: &self.spans, simd: self.simd != SimdLevel::Scalar, level: self.simd };
        raster::rasterize(&geometry, &self.visible, view, &mut target, &mut self.cands);
    }

    /// Stage 4: colour and depth of every pixel from the z-buffer.
    fn shade(&mut self, model: &ColonModel, cam: &CameraConfig, view: &View, rgb: &mut [u8], depth: &mut [f32]) {
        let shading = Shading::new(cam, &self.srgb);
        self.pixels.update(&view.intr, shading.vignetting, shading.inv_corner2);
        let g = GBuffer { inv_z: &self.inv_z, ids: &self.ids, weights: &self.weights };
        let inputs = ShadeInputs { mesh: &model.mesh, texture: &model.texture, verts: &self.verts, g, view, sh: &shading, pixels: &self.pixels };
        shade::shade(&inputs, self.simd, rgb, depth);
    }

    /// Index into `self.models` of the chunks of `mesh`, built on first use.
    fn chunks_for(&mut self, mesh: &TubeMesh) -> usize {
        let key = MeshKey::of(mesh);
        if let Some(i) = self.models.iter().position(|m| m.key == key) {
            return i;
        }
        if self.models.len() == MODEL_CACHE {
            self.models.remove(0);
        }
        self.models.push(MeshChunks { key, chunks: build_chunks(mesh), soa: VertexSoa::of(&mesh.vertices), grid: ring_grid(mesh) });
        self.models.len() - 1
    }
}
