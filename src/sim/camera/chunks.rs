//! Per-model preparation (once per mesh, cached by the renderer): culling
//! chunks of consecutive triangles with bounding spheres and coarse levels
//! of detail, the ring-grid check, and a structure-of-arrays copy of the
//! vertices for the SIMD transform.

use glam::Vec3;

use crate::sim::mesh::TubeMesh;

/// Ring gaps per culling chunk (4 gaps × 96 triangles on the built-in meshes).
pub(super) const RING_GAPS_PER_CHUNK: usize = 4;

/// Models whose culling chunks a renderer keeps.
pub(super) const MODEL_CACHE: usize = 4;
/// Coarse levels of detail of a wall chunk: rasterize every 2nd or every 4th
/// ring (all vertices around), index `0` ↔ step 2, `1` ↔ step 4.
pub(super) const LOD_STEPS: [usize; 2] = [2, 4];

/// A run of consecutive triangles with the vertex range they use and a
/// bounding sphere, the unit of frustum and occlusion culling.
#[derive(Debug, Clone, Copy)]
pub(super) struct Chunk {
    /// Triangle range `[tri_start, tri_end)` into `TubeMesh::indices`.
    pub(super) tri_start: u32,
    pub(super) tri_end: u32,
    /// Vertex range `[vert_start, vert_end)` covering every index used.
    pub(super) vert_start: u32,
    pub(super) vert_end: u32,
    /// Bounding sphere, world mm.
    pub(super) centre: Vec3,
    pub(super) radius: f32,
    /// Coarse levels of detail, if the chunk is a verified block of ring gaps.
    pub(super) lod: Option<ChunkLod>,
}

/// What a wall chunk that is a block of whole ring gaps needs for coarse
/// rendering: the coarse level with ring step `k` draws the quads between
/// rings `first_ring + m·k` and `first_ring + (m+1)·k`, split along the same
/// diagonal as the fine quads. Both border rings are kept at every level, so
/// neighbouring chunks at different levels share all their border vertices
/// (no T-junctions, no cracks), and the coarse surface lies inside the
/// chunk's bounding sphere (its vertices are a subset of the chunk's).
#[derive(Debug, Clone, Copy)]
pub(super) struct ChunkLod {
    /// First ring of the chunk.
    pub(super) first_ring: u32,
    /// Ring gaps in the chunk (a multiple of every step in [`LOD_STEPS`]).
    pub(super) gaps: u32,
    /// Largest distance between consecutive rings at equal θ, mm.
    pub(super) ring_step: f32,
    /// Per entry of [`LOD_STEPS`]: largest distance of a skipped vertex from
    /// the coarse edge through its θ (interpolated in arc length), mm.
    pub(super) deviation: [f32; 2],
}

/// Identity of a mesh allocation: models are immutable once built, so the
/// chunks derived from a mesh stay valid while its buffers live unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct MeshKey {
    pub(super) vertices: usize,
    pub(super) vertex_count: usize,
    pub(super) indices: usize,
    pub(super) index_count: usize,
    pub(super) cap_start: usize,
    pub(super) first_vertex: [u32; 3],
    pub(super) last_vertex: [u32; 3],
}

impl MeshKey {
    pub(super) fn of(mesh: &TubeMesh) -> Self {
        let bits = |v: Option<&Vec3>| v.map_or([0; 3], |v| [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()]);
        Self {
            vertices: mesh.vertices.as_ptr() as usize,
            vertex_count: mesh.vertices.len(),
            indices: mesh.indices.as_ptr() as usize,
            index_count: mesh.indices.len(),
            cap_start: mesh.cap_start,
            first_vertex: bits(mesh.vertices.first()),
            last_vertex: bits(mesh.vertices.last()),
        }
    }
}

/// The culling chunks of one mesh.
#[derive(Debug, Clone)]
pub(super) struct MeshChunks {
    pub(super) key: MeshKey,
    pub(super) chunks: Vec<Chunk>,
    /// The vertex positions as structure-of-arrays (for the SIMD transform).
    pub(super) soa: VertexSoa,
    /// `Some(per_ring)` if the wall is a verified ring grid (see [`ring_grid`]),
    /// enabling quad-level rejection.
    pub(super) grid: Option<usize>,
}

/// Vertex positions split by coordinate, world mm.
#[derive(Debug, Clone, Default)]
pub(super) struct VertexSoa {
    pub(super) x: Vec<f32>,
    pub(super) y: Vec<f32>,
    pub(super) z: Vec<f32>,
}

impl VertexSoa {
    pub(super) fn of(vertices: &[Vec3]) -> Self {
        Self { x: vertices.iter().map(|v| v.x).collect(), y: vertices.iter().map(|v| v.y).collect(), z: vertices.iter().map(|v| v.z).collect() }
    }
}

/// `Some(per_ring)` if the wall triangles form the ring grid documented on
/// [`TubeMesh`]: triangles `2q` and `2q + 1` of quad `q = i·P + j` use only
/// the vertices `(i, j)`, `(i, j+1 mod P)`, `(i+1, j)`, `(i+1, j+1 mod P)`,
/// and the wall chunks are whole ring gaps.
pub(super) fn ring_grid(mesh: &TubeMesh) -> Option<usize> {
    let p = mesh.per_ring;
    let rings = mesh.ring_s.len();
    if p == 0 || rings < 2 || mesh.cap_start != 2 * p * (rings - 1) || mesh.vertices.len() < rings * p || mesh.indices.len() < mesh.cap_start {
        return None;
    }
    let ok = mesh.indices[..mesh.cap_start].chunks(2).enumerate().all(|(q, pair)| {
        let (i, j) = (q / p, q % p);
        let quad = [i * p + j, i * p + (j + 1) % p, (i + 1) * p + j, (i + 1) * p + (j + 1) % p];
        pair.iter().flatten().all(|&v| quad.contains(&(v as usize)))
    });
    ok.then_some(p)
}

/// Splits the mesh into chunks of consecutive triangles (wall: 4 ring gaps;
/// cap: its own chunks) with vertex ranges and bounding spheres.
pub(super) fn build_chunks(mesh: &TubeMesh) -> Vec<Chunk> {
    // Whole ring gaps per chunk (at least 64 triangles), as `draw_grid_chunk` needs.
    let gap = 2 * mesh.per_ring;
    let per_chunk = if gap == 0 { 64 } else { gap * RING_GAPS_PER_CHUNK.max(64usize.div_ceil(gap)) };
    let cap_start = mesh.cap_start.min(mesh.indices.len());
    let mut chunks = Vec::with_capacity(mesh.indices.len() / per_chunk + 2);
    for (lo, hi) in [(0, cap_start), (cap_start, mesh.indices.len())] {
        let mut start = lo;
        while start < hi {
            let end = (start + per_chunk).min(hi);
            if let Some(chunk) = chunk_of(mesh, start, end) {
                chunks.push(chunk);
            }
            start = end;
        }
    }
    chunks
}

/// The chunk of triangles `[start, end)`, or `None` if it references no valid vertex.
pub(super) fn chunk_of(mesh: &TubeMesh, start: usize, end: usize) -> Option<Chunk> {
    let n = mesh.vertices.len() as u32;
    let used = mesh.indices[start..end].iter().flatten().copied().filter(|&v| v < n);
    let (lo, hi) = used.fold((u32::MAX, 0), |(lo, hi), v| (lo.min(v), hi.max(v + 1)));
    if lo >= hi {
        return None;
    }
    let pts = &mesh.vertices[lo as usize..hi as usize];
    let (mn, mx) = pts.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(a, b), &p| (a.min(p), b.max(p)));
    let centre = 0.5 * (mn + mx);
    let radius = pts.iter().map(|&p| p.distance(centre)).fold(0.0f32, f32::max) * (1.0 + 1e-5) + 1e-3;
    let lod = chunk_lod(mesh, start, end);
    Some(Chunk { tri_start: start as u32, tri_end: end as u32, vert_start: lo, vert_end: hi, centre, radius, lod })
}

/// The coarse levels of the wall triangles `[start, end)` if they are whole
/// ring gaps of the ring grid documented on [`TubeMesh`] (checked here, per
/// chunk, as [`ring_grid`] does for the whole mesh) and the gap count is a
/// multiple of every step in [`LOD_STEPS`].
pub(super) fn chunk_lod(mesh: &TubeMesh, start: usize, end: usize) -> Option<ChunkLod> {
    let p = mesh.per_ring;
    let gap = 2 * p;
    if p < 3 || end > mesh.cap_start || !start.is_multiple_of(gap) || !end.is_multiple_of(gap) || end <= start {
        return None;
    }
    let (first, gaps) = (start / gap, (end - start) / gap);
    if LOD_STEPS.iter().any(|&k| !gaps.is_multiple_of(k)) || (first + gaps + 1) * p > mesh.vertices.len() || first + gaps >= mesh.ring_s.len() {
        return None;
    }
    let grid = mesh.indices[start..end].chunks(2).enumerate().all(|(q, pair)| {
        let (i, j) = (first + q / p, q % p);
        let quad = [i * p + j, i * p + (j + 1) % p, (i + 1) * p + j, (i + 1) * p + (j + 1) % p];
        pair.iter().flatten().all(|&v| quad.contains(&(v as usize)))
    });
    if !grid {
        return None;
    }
    let v = |i: usize, j: usize| mesh.vertices[i * p + j];
    let mut ring_step = 0.0f32;
    for i in first..first + gaps {
        for j in 0..p {
            ring_step = ring_step.max(v(i, j).distance(v(i + 1, j)));
        }
    }
    let mut deviation = [0.0f32; 2];
    for (dev, &k) in deviation.iter_mut().zip(&LOD_STEPS) {
        for a in (first..first + gaps).step_by(k) {
            let b = a + k;
            let span = mesh.ring_s[b] - mesh.ring_s[a];
            for m in 1..k {
                let t = if span > 0.0 { (mesh.ring_s[a + m] - mesh.ring_s[a]) / span } else { 0.5 };
                for j in 0..p {
                    *dev = dev.max(v(a + m, j).distance(v(a, j).lerp(v(b, j), t)));
                }
            }
        }
    }
    if !(ring_step.is_finite() && deviation.iter().all(|d| d.is_finite())) {
        return None;
    }
    Some(ChunkLod { first_ring: first as u32, gaps: gaps as u32, ring_step, deviation })
}
