//! Procedural colon models: a centerline, a wall radius `r(s, θ)` with haustral
//! folds, a triangulated wall mesh and a mucosa texture.
//!
//! The built-in models follow the paper (Fig. 4): `C0` is gently curved, `C1`
//! has sharp flexure-like bends and a varying radius with C0's texture, and
//! `C2` is C0's geometry with a different mucosa. All lengths are mm.

use std::f32::consts::{PI, TAU};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::{Quat, Vec3};

use crate::config::{ColonConfig, ColonModelName, ColonSource, ProceduralColon};
use crate::sim::centerline::{Centerline, Frame, Projection};
use crate::sim::mesh::TubeMesh;
use crate::sim::texture::{MucosaPreset, MucosaTexture};

/// The wall radius as a function of arc length `s` and polar angle `θ`:
///
/// `r(s, θ) = R(s) · (1 + a_lobe·cos(3θ + φ)) · (1 − d_fold · f(s) · (0.75 + 0.25·cos(3θ + φ)))`,
///
/// where `R(s)` interpolates the base-radius knots smoothly, `f(s) ∈ [0, 1]`
/// is a ridge every `fold_spacing_mm` (`((1 + cos 2π(s + j(s))/p) / 2)^k`,
/// with a small deterministic phase jitter `j`), and the `cos 3θ` terms give the
/// rounded-triangular cross-section of the colon (three taeniae coli).
#[derive(Debug, Clone, PartialEq)]
pub struct RadiusProfile {
    /// Base radius knots `(s, R)` in mm, increasing in `s`; clamped outside.
    pub base: Vec<(f32, f32)>,
    /// Distance between haustral folds, mm (> 0).
    pub fold_spacing_mm: f32,
    /// How far a fold reaches into the lumen, as a fraction of `R(s)`, in [0, 0.5].
    pub fold_depth: f32,
    /// Exponent `k` of the fold ridge: larger is a narrower fold, ≥ 1.
    pub fold_sharpness: f32,
    /// Amplitude `a_lobe` of the triangular cross-section, in [0, 0.2].
    pub lobe_amplitude: f32,
    /// Amplitude of the fold-position jitter, mm.
    pub fold_jitter_mm: f32,
    /// A measured wall radius (imported meshes). When present, `r(s, θ)` is
    /// this table and the analytic parameters above are ignored.
    pub table: Option<Arc<RadiusTable>>,
}

/// `r(s, θ)` sampled on a regular grid: `rings` stations `s_i = i · ds` and
/// `per_ring` angles `θ_j = 2π j / per_ring`; bilinear in between (periodic in
/// `θ`, clamped in `s`). The wall radius of a model imported from a mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct RadiusTable {
    /// Station spacing, mm (> 0).
    pub ds: f32,
    /// Angles per station (≥ 3).
    pub per_ring: usize,
    /// Radii, mm, station-major: `values[i * per_ring + j]`.
    pub values: Vec<f32>,
}

impl RadiusTable {
    /// Number of stations.
    pub fn rings(&self) -> usize {
        self.values.len() / self.per_ring
    }

    /// `r(s, θ)` by bilinear interpolation, mm.
    pub fn radius(&self, s: f32, theta: f32) -> f32 {
        let rings = self.rings();
        let x = (s / self.ds).clamp(0.0, (rings - 1) as f32);
        let i = (x.floor() as usize).min(rings.saturating_sub(2));
        let fs = (x - i as f32).clamp(0.0, 1.0);
        let u = theta.rem_euclid(TAU) / TAU * self.per_ring as f32;
        let j = (u.floor() as usize) % self.per_ring;
        let ft = u - u.floor();
        let j1 = (j + 1) % self.per_ring;
        let i1 = (i + 1).min(rings - 1);
        let at = |i: usize, j: usize| self.values[i * self.per_ring + j];
        let a = at(i, j) + (at(i, j1) - at(i, j)) * ft;
        let b = at(i1, j) + (at(i1, j1) - at(i1, j)) * ft;
        a + (b - a) * fs
    }
}

impl RadiusProfile {
    /// A plain cylinder of radius `r`: no folds, round cross-section.
    pub fn constant(r: f32) -> Self {
        Self { base: vec![(0.0, r)], fold_spacing_mm: 1.0, fold_depth: 0.0, fold_sharpness: 1.0, lobe_amplitude: 0.0, fold_jitter_mm: 0.0, table: None }
    }

    /// The measured profile `table` (its mean as the nominal base radius).
    pub fn sampled(table: RadiusTable) -> Self {
        let mean = table.values.iter().sum::<f32>() / table.values.len().max(1) as f32;
        Self { table: Some(Arc::new(table)), ..Self::constant(mean) }
    }

    /// `R(s)`: smooth-step interpolation of the base knots.
    pub fn base_radius(&self, s: f32) -> f32 {
        let k = &self.base;
        if s <= k[0].0 {
            return k[0].1;
        }
        for w in k.windows(2) {
            let (a, b) = (w[0], w[1]);
            if s <= b.0 {
                let t = (s - a.0) / (b.0 - a.0).max(1e-6);
                let t = t * t * (3.0 - 2.0 * t);
                return a.1 + (b.1 - a.1) * t;
            }
        }
        k[k.len() - 1].1
    }

    /// The fold ridge `f(s) ∈ [0, 1]` (1 on a fold's crest).
    pub fn fold(&self, s: f32) -> f32 {
        if self.fold_depth == 0.0 {
            return 0.0;
        }
        let jitter = self.fold_jitter_mm * ((s * 0.013).sin() + 0.5 * (s * 0.041 + 1.3).sin());
        let c = (TAU * (s + jitter) / self.fold_spacing_mm).cos();
        (0.5 * (1.0 + c)).powf(self.fold_sharpness)
    }

    /// Phase `φ(s)` of the triangular cross-section (the taeniae twist slowly).
    fn lobe_phase(s: f32) -> f32 {
        0.004 * s
    }

    /// `r(s, θ)`, mm.
    pub fn radius(&self, s: f32, theta: f32) -> f32 {
        if let Some(t) = &self.table {
            return t.radius(s, theta);
        }
        let lobe = (3.0 * theta + Self::lobe_phase(s)).cos();
        let fold = self.fold(s) * (0.75 + 0.25 * lobe);
        self.base_radius(s) * (1.0 + self.lobe_amplitude * lobe) * (1.0 - self.fold_depth * fold)
    }

    /// Mean of `r(s, θ)` over `θ` (the local radius `r_i` of D_geo), mm.
    pub fn mean_radius(&self, s: f32) -> f32 {
        const N: usize = 24;
        (0..N).map(|k| self.radius(s, k as f32 * TAU / N as f32)).sum::<f32>() / N as f32
    }

    /// Smallest `r(s, θ)` over `θ` at `s`, mm.
    pub fn min_radius(&self, s: f32) -> f32 {
        const N: usize = 48;
        (0..N).map(|k| self.radius(s, k as f32 * TAU / N as f32)).fold(f32::INFINITY, f32::min)
    }
}

/// One piece of a turtle-drawn centerline.
#[derive(Debug, Clone, Copy)]
pub enum PathPiece {
    /// Go straight for this many mm.
    Straight(f32),
    /// Roll the bending plane by `roll_deg` about the heading, then turn by
    /// `angle_deg` on a circle of `radius` mm.
    Arc { radius: f32, angle_deg: f32, roll_deg: f32 },
}

/// Control points every `step` mm along a turtle path that starts at the
/// origin heading +Z with its bending direction +X.
pub fn turtle_path(pieces: &[PathPiece], step: f32) -> Vec<Vec3> {
    let mut pos = Vec3::ZERO;
    let mut heading = Vec3::Z;
    let mut side = Vec3::X;
    let mut pts = vec![pos];
    for piece in pieces {
        match *piece {
            PathPiece::Straight(len) => {
                let n = (len / step).ceil().max(1.0) as usize;
                for _ in 0..n {
                    pos += heading * (len / n as f32);
                    pts.push(pos);
                }
            }
            PathPiece::Arc { radius, angle_deg, roll_deg } => {
                side = Quat::from_axis_angle(heading, roll_deg.to_radians()) * side;
                let angle = angle_deg.to_radians();
                let n = ((radius * angle.abs()) / step).ceil().max(1.0) as usize;
                let axis = heading.cross(side).normalize();
                let d = angle / n as f32;
                for _ in 0..n {
                    // Advance along the chord of a sub-arc, then rotate.
                    let rot = Quat::from_axis_angle(axis, -d);
                    let chord = 2.0 * radius * (d.abs() * 0.5).sin();
                    let mid_heading = Quat::from_axis_angle(axis, -d * 0.5) * heading;
                    pos += mid_heading * chord;
                    heading = (rot * heading).normalize();
                    side = (rot * side).normalize();
                    pts.push(pos);
                }
            }
        }
    }
    pts
}

/// A colon model: everything the simulator, camera and metrics need to know
/// about the anatomy. Immutable once built; share it behind an `Arc`.
#[derive(Debug, Clone)]
pub struct ColonModel {
    /// Model name, e.g. `c0`.
    pub name: String,
    /// The centerline (arc length `L_c`, frames, projection).
    pub centerline: Centerline,
    /// The wall radius `r(s, θ)`.
    pub radius: RadiusProfile,
    /// The triangulated wall (open at `s = 0`, capped at `s = L_c`).
    pub mesh: TubeMesh,
    /// The mucosa albedo over the wall's `(s, θ)` coordinates.
    pub texture: MucosaTexture,
}

/// Spacing between centerline stations, mm.
pub(crate) const STATION_DS: f32 = 0.5;
/// Spacing between mesh rings, mm.
pub(crate) const RING_DS: f32 = 1.5;
/// Vertices per mesh ring.
pub(crate) const RING_VERTICES: usize = 48;

/// A colon model that could not be built from its config.
#[derive(Debug, Clone, PartialEq)]
pub enum ColonModelError {
    /// A mesh or centerline file is unusable.
    File {
        /// The offending file.
        file: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A `[colon.procedural]` model is geometrically impossible.
    Procedural {
        /// The model's name.
        name: String,
        /// What is wrong with it.
        message: String,
    },
}

impl ColonModelError {
    /// An error about `file`.
    pub fn file(file: &Path, message: impl Into<String>) -> Self {
        Self::File { file: file.to_path_buf(), message: message.into() }
    }
}

impl std::fmt::Display for ColonModelError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::File { file, message } => write!(f, "{}: {message}", file.display()),
            Self::Procedural { name, message } => write!(f, "[colon.procedural] model `{name}`: {message}"),
        }
    }
}

impl std::error::Error for ColonModelError {}

impl ColonModel {
    /// Builds a model from its parts; the mesh and texture are derived.
    pub fn new(name: &str, control_points: &[Vec3], radius: RadiusProfile, texture: MucosaPreset, seed: u64) -> Self {
        let centerline = Centerline::from_control_points(control_points, STATION_DS);
        let mesh = TubeMesh::build(&centerline, &radius, RING_DS, RING_VERTICES);
        let texture = MucosaTexture::bake(texture, centerline.length(), seed);
        Self { name: name.to_string(), centerline, radius, mesh, texture }
    }

    /// A straight cylinder of `length` × `radius` mm along +Z, starting at the
    /// origin: the analytic test case.
    pub fn straight_tube(length: f32, radius: f32) -> Self {
        Self::new("straight", &[Vec3::ZERO, Vec3::new(0.0, 0.0, length)], RadiusProfile::constant(radius), MucosaPreset::Pink, 0)
    }

    /// One of the paper's built-in models.
    pub fn builtin(name: ColonModelName) -> Self {
        match name {
            ColonModelName::C0 => Self::new("c0", &c0_path(), c0_radius(), MucosaPreset::Pink, 0),
            ColonModelName::C1 => Self::new("c1", &c1_path(), c1_radius(), MucosaPreset::Pink, 0),
            ColonModelName::C2 => Self::new("c2", &c0_path(), c0_radius(), MucosaPreset::Pale, 2),
        }
    }

    /// The model a `[colon]` section selects: a built-in, a procedural or an
    /// imported one. Relative file paths are joined to `config_dir` (paths of
    /// a config read by `ExperimentConfig::load` are already absolute).
    pub fn from_config(cfg: &ColonConfig, config_dir: &Path) -> Result<Self, ColonModelError> {
        match cfg.source() {
            ColonSource::Builtin(name) => Ok(Self::builtin(name)),
            ColonSource::Procedural(p) => Self::procedural(p),
            ColonSource::Mesh(m) => Ok(crate::sim::import::import_model(m, config_dir)?.0),
        }
    }

    /// A model from a `[colon.procedural]` spec (validated by the config);
    /// refuses bends tighter than the wall radius (the wall would fold over).
    pub fn procedural(p: &ProceduralColon) -> Result<Self, ColonModelError> {
        let points: Vec<Vec3> = p.control_points.iter().map(|&c| Vec3::from_array(c)).collect();
        let radius = RadiusProfile {
            base: p.base_radius_mm.iter().map(|k| (k[0], k[1])).collect(),
            fold_spacing_mm: p.fold_spacing_mm,
            fold_depth: p.fold_depth,
            fold_sharpness: p.fold_sharpness,
            lobe_amplitude: p.lobe_amplitude,
            fold_jitter_mm: p.fold_jitter_mm,
            table: None,
        };
        let centerline = Centerline::from_control_points(&points, STATION_DS);
        let rmax = max_radius(&radius, centerline.length());
        let rc = centerline.min_curvature_radius();
        if rc <= 1.05 * rmax {
            return Err(ColonModelError::Procedural {
                name: p.name.clone(),
                message: format!(
                    "the tightest bend of the centerline has radius {rc:.1} mm, not above the largest wall radius {rmax:.1} mm: the wall would fold over itself; spread the control points or reduce base_radius_mm"
                ),
            });
        }
        let texture = match &p.palette {
            Some(pal) => MucosaTexture::bake_palette(pal, p.texture, centerline.length(), p.seed),
            None => MucosaTexture::bake(p.texture, centerline.length(), p.seed),
        };
        let mesh = TubeMesh::build(&centerline, &radius, RING_DS, RING_VERTICES);
        Ok(Self { name: p.name.clone(), centerline, radius, mesh, texture })
    }

    /// A model from a centerline and a wall radius that are already known
    /// (an imported mesh's); builds the ring mesh and bakes the texture.
    pub fn from_parts(name: &str, centerline: Centerline, radius: RadiusProfile, texture: MucosaPreset, seed: u64) -> Self {
        let mesh = TubeMesh::build(&centerline, &radius, RING_DS, RING_VERTICES);
        let texture = MucosaTexture::bake(texture, centerline.length(), seed);
        Self { name: name.to_string(), centerline, radius, mesh, texture }
    }

    /// Arc length `L_c` of the centerline, mm.
    pub fn length(&self) -> f32 {
        self.centerline.length()
    }

    /// Local (θ-averaged) radius at arc length `s`, mm.
    pub fn local_radius(&self, s: f32) -> f32 {
        self.radius.mean_radius(s)
    }

    /// Projection of `p` onto the centerline.
    pub fn project(&self, p: Vec3) -> Projection {
        self.centerline.project(p)
    }

    /// Signed clearance of a point from the wall, mm: `r(s, θ) − ‖p − p̂‖`,
    /// positive inside the lumen. `s_hint` speeds up the projection when the
    /// point's arc length is roughly known.
    pub fn wall_clearance(&self, p: Vec3, s_hint: Option<f32>) -> f32 {
        let pr = match s_hint {
            Some(s) => self.centerline.project_near(p, s, 60.0),
            None => self.centerline.project(p),
        };
        self.radius.radius(pr.s, pr.theta) - pr.distance
    }

    /// Frame of the centerline at arc length `s`.
    pub fn frame_at(&self, s: f32) -> Frame {
        self.centerline.frame_at(s)
    }
}

/// C0: a gently curved colon, L_c ≈ 716 mm.
fn c0_path() -> Vec<Vec3> {
    use PathPiece::*;
    turtle_path(
        &[
            Straight(70.0),
            Arc { radius: 260.0, angle_deg: 25.0, roll_deg: 0.0 },
            Straight(50.0),
            Arc { radius: 240.0, angle_deg: 30.0, roll_deg: 120.0 },
            Straight(40.0),
            Arc { radius: 280.0, angle_deg: 25.0, roll_deg: -150.0 },
            Straight(60.0),
            Arc { radius: 300.0, angle_deg: 20.0, roll_deg: 90.0 },
            Straight(30.0),
        ],
        10.0,
    )
}

fn c0_radius() -> RadiusProfile {
    RadiusProfile {
        base: vec![(0.0, 24.0), (200.0, 26.0), (400.0, 25.0), (600.0, 27.0)],
        fold_spacing_mm: 38.0,
        fold_depth: 0.16,
        fold_sharpness: 6.0,
        lobe_amplitude: 0.05,
        fold_jitter_mm: 3.0,
        table: None,
    }
}

/// C1: sharp, flexure-like bends in three dimensions, L_c ≈ 723 mm.
fn c1_path() -> Vec<Vec3> {
    use PathPiece::*;
    turtle_path(
        &[
            Straight(50.0),
            Arc { radius: 52.0, angle_deg: 90.0, roll_deg: 0.0 },
            Straight(60.0),
            Arc { radius: 60.0, angle_deg: 60.0, roll_deg: 90.0 },
            Straight(40.0),
            Arc { radius: 50.0, angle_deg: 120.0, roll_deg: 180.0 },
            Straight(60.0),
            Arc { radius: 55.0, angle_deg: 75.0, roll_deg: -90.0 },
            Straight(50.0),
            Arc { radius: 52.0, angle_deg: 90.0, roll_deg: 60.0 },
            Straight(60.0),
        ],
        10.0,
    )
}

fn c1_radius() -> RadiusProfile {
    RadiusProfile {
        base: vec![(0.0, 25.0), (120.0, 29.0), (260.0, 21.0), (380.0, 27.0), (520.0, 22.0), (680.0, 28.0)],
        fold_spacing_mm: 34.0,
        fold_depth: 0.18,
        fold_sharpness: 6.0,
        lobe_amplitude: 0.05,
        fold_jitter_mm: 4.0,
        table: None,
    }
}

/// For a "simple" tube, the largest factor by which centerline arc length can
/// exceed the distance between the wall points it spans: `R_c / (R_c − r_max)`
/// on the inside of the tightest bend (radius `R_c`). `None` unless every bend
/// is wider than `1.05·r_max` and centerline points more than `π·r_max` apart
/// along the centerline are more than `2·r_max + 2` mm apart in space
/// (separate limbs never approach each other's walls). The analytic contact
/// bound of `ContactWorld::with_analytic_bound` needs both.
pub fn simple_tube_arc_factor(model: &ColonModel) -> Option<f32> {
    let rmax = max_radius(&model.radius, model.length());
    let rc = model.centerline.min_curvature_radius();
    if rc <= 1.05 * rmax {
        return None;
    }
    let f = model.centerline.frames();
    let reach = std::f32::consts::PI * rmax;
    let min_gap = 2.0 * rmax + 2.0;
    let separated = f.iter().enumerate().step_by(4).all(|(i, a)| {
        f[i..].iter().step_by(4).filter(|b| b.s - a.s > reach).all(|b| (a.pos - b.pos).length() > min_gap)
    });
    separated.then(|| if rc.is_finite() { rc / (rc - rmax) } else { 1.0 })
}

/// Largest `r(s, θ)` along the model, for checks of self-intersection.
pub fn max_radius(radius: &RadiusProfile, length: f32) -> f32 {
    let mut m = 0.0f32;
    let mut s = 0.0;
    while s <= length {
        for k in 0..24 {
            m = m.max(radius.radius(s, k as f32 * PI / 12.0));
        }
        s += 1.0;
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_models_have_realistic_scale() {
        for name in ColonModelName::ALL {
            let m = ColonModel::builtin(name);
            let l = m.length();
            assert!((400.0..900.0).contains(&l), "{name}: length {l}");
            let rmax = max_radius(&m.radius, l);
            let mut rmin = f32::INFINITY;
            let mut s = 0.0;
            while s < l {
                rmin = rmin.min(m.radius.min_radius(s));
                s += 1.0;
            }
            assert!(rmin > 15.0 && rmax < 33.0, "{name}: radius range {rmin}..{rmax}");
            // The wall never folds over itself: bends are wider than the tube.
            let rc = m.centerline.min_curvature_radius();
            assert!(rc > 1.15 * rmax, "{name}: bend radius {rc} vs wall radius {rmax}");
        }
    }

    #[test]
    fn builtin_models_are_simple_tubes() {
        // The contact bound of `ContactWorld::with_analytic_bound` relies on it.
        for name in ColonModelName::ALL {
            let f = simple_tube_arc_factor(&ColonModel::builtin(name));
            assert!(f.is_some_and(|f| f < 4.0), "{name}: {f:?}");
        }
        // A loop that comes back next to its own start is not (nor is a
        // bend tighter than the wall radius).
        use PathPiece::*;
        let pts = turtle_path(&[Straight(30.0), Arc { radius: 30.0, angle_deg: 330.0, roll_deg: 0.0 }, Straight(30.0)], 5.0);
        let m = ColonModel::new("loop", &pts, RadiusProfile::constant(12.0), MucosaPreset::Pink, 0);
        assert!(simple_tube_arc_factor(&m).is_none());
        let pts = turtle_path(&[Straight(60.0), Arc { radius: 21.0, angle_deg: 90.0, roll_deg: 0.0 }, Straight(60.0)], 5.0);
        let m = ColonModel::new("hairpin", &pts, RadiusProfile::constant(20.0), MucosaPreset::Pink, 0);
        assert!(simple_tube_arc_factor(&m).is_none());
    }

    #[test]
    fn c1_bends_are_sharper_than_c0() {
        let c0 = ColonModel::builtin(ColonModelName::C0).centerline.min_curvature_radius();
        let c1 = ColonModel::builtin(ColonModelName::C1).centerline.min_curvature_radius();
        assert!(c1 < 60.0 && c0 > 150.0, "c0 {c0} c1 {c1}");
    }

    #[test]
    fn c2_shares_c0_geometry_but_not_texture() {
        let c0 = ColonModel::builtin(ColonModelName::C0);
        let c2 = ColonModel::builtin(ColonModelName::C2);
        assert_eq!(c0.length(), c2.length());
        assert_eq!(c0.mesh.vertices, c2.mesh.vertices);
        assert_ne!(c0.texture.preset(), c2.texture.preset());
    }

    #[test]
    fn folds_repeat_at_their_spacing() {
        let r = c0_radius();
        let crest = |s0: f32| (0..400).map(|i| s0 + i as f32 * 0.1).max_by(|a, b| r.fold(*a).total_cmp(&r.fold(*b))).unwrap();
        let a = crest(100.0);
        let b = crest(a + 19.0);
        assert!(((b - a) - r.fold_spacing_mm).abs() < 6.0, "{a} {b}");
        assert!(r.radius(a, 0.0) < r.radius(a + 19.0, 0.0));
    }

    #[test]
    fn clearance_is_positive_on_centerline_and_negative_outside() {
        let m = ColonModel::builtin(ColonModelName::C1);
        for s in [10.0, 150.0, 333.0, 600.0] {
            let f = m.frame_at(s);
            assert!(m.wall_clearance(f.pos, None) > 15.0);
            let outside = f.point_at(m.radius.radius(s, 0.7) + 2.0, 0.7);
            let c = m.wall_clearance(outside, Some(s));
            assert!(c < -1.0 && c > -3.0, "s {s}: {c}");
        }
    }

    #[test]
    fn procedural_models_build_and_refuse_bends_that_fold_the_wall() {
        let m = ColonModel::procedural(&ProceduralColon::default()).unwrap();
        assert!((m.length() - 300.0).abs() < 1.0, "{}", m.length());
        assert_eq!(m.name, "procedural");
        let tight = ProceduralColon {
            control_points: vec![[0.0, 0.0, 0.0], [0.0, 0.0, 60.0], [15.0, 0.0, 70.0], [30.0, 0.0, 60.0], [30.0, 0.0, 0.0]],
            ..ProceduralColon::default()
        };
        let e = ColonModel::procedural(&tight).unwrap_err().to_string();
        assert!(e.starts_with("[colon.procedural] model `procedural`") && e.contains("fold over itself"), "{e}");
    }

    #[test]
    fn a_palette_replaces_the_presets_colours_and_the_preset_palette_changes_nothing() {
        let base = ProceduralColon { texture: MucosaPreset::Pale, seed: 3, ..ProceduralColon::default() };
        let plain = ColonModel::procedural(&base).unwrap();
        let same = ColonModel::procedural(&ProceduralColon { palette: Some(MucosaPreset::Pale.palette()), ..base.clone() }).unwrap();
        assert_eq!(plain.texture, same.texture);
        assert_eq!(plain.mesh.vertices, same.mesh.vertices);
        let blue = crate::sim::texture::MucosaPalette { base: [0.3, 0.4, 0.8], mottle: [0.25, 0.35, 0.75], ..MucosaPreset::Pale.palette() };
        let other = ColonModel::procedural(&ProceduralColon { palette: Some(blue), ..base.clone() }).unwrap();
        let (a, b) = (plain.texture.sample(100.0, 0.3), other.texture.sample(100.0, 0.3));
        assert!(b.z > b.x && a.x > a.z, "pale {a:?} vs blue {b:?}");
        // Out-of-range palette fields are named.
        let bad = ProceduralColon { palette: Some(crate::sim::texture::MucosaPalette { vessel_width: 0.0, ..blue }), ..base };
        let e = bad.validate().unwrap_err();
        assert_eq!(e.0, "colon.procedural.palette.vessel_width", "{e:?}");
    }

    #[test]
    fn from_config_keeps_builtin_models() {
        let cfg = ColonConfig { model: Some(ColonModelName::C2), ..ColonConfig::default() };
        let m = ColonModel::from_config(&cfg, Path::new("")).unwrap();
        assert_eq!(m.mesh.vertices, ColonModel::builtin(ColonModelName::C2).mesh.vertices);
    }
}
