//! The experiment schema: one TOML file is one reproducible experiment.
//!
//! Every section has defaults, so a config names only what it changes. Unknown
//! fields are rejected (`deny_unknown_fields`), and [`ExperimentConfig::validate`]
//! checks every value against its allowed range once, at load time, so the rest
//! of the program can trust it. Every error a user can cause here names the file,
//! the dotted field path and the allowed range in one line.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub mod overrides;
mod runtime;
pub use overrides::Override;
pub use runtime::{ClusterConfig, Engine, Isolation, OnHostLoss, RuntimeConfig, TransportKind, check_tcp_endpoint};

/// What `--set` needs to know about the experiment schema: the spellings of
/// one setting that replace each other, and the keys that hold paths.
pub const OVERRIDE_RULES: overrides::OverrideRules<'static> = overrides::OverrideRules {
    alternatives: &[&["ppo.minibatch_size", "ppo.num_minibatches"], &["colon.model", "colon.procedural", "colon.mesh"]],
    paths: &["colon.mesh.path", "colon.mesh.centerline", "nav.depth_weights", "runtime.cluster.credentials"],
    defining: &["colon.mesh.path"],
};

/// A config that cannot be used, with the file and field it concerns.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// The file the config came from (`<inline>` when parsed from a string).
    pub file: PathBuf,
    /// Dotted path of the offending field, e.g. `camera.fov_deg`; empty for
    /// errors that concern the whole file (I/O, TOML syntax).
    pub field: String,
    /// What is wrong and what would be allowed.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.field.is_empty() {
            write!(f, "{}: {}", self.file.display(), self.message)
        } else {
            write!(f, "{}: field `{}`: {}", self.file.display(), self.field, self.message)
        }
    }
}

impl std::error::Error for ConfigError {}

/// Name of a built-in colon model (paper, Fig. 4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ColonModelName {
    /// Gently curved colon, pink mucosa: the training model.
    C0,
    /// C0's texture on a path with sharp, flexure-like bends and varying radius.
    C1,
    /// C0's geometry with a clearly different mucosa texture.
    C2,
}

impl ColonModelName {
    /// All built-in names, in order.
    pub const ALL: [ColonModelName; 3] = [ColonModelName::C0, ColonModelName::C1, ColonModelName::C2];

    /// The lowercase name used in configs and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            ColonModelName::C0 => "c0",
            ColonModelName::C1 => "c1",
            ColonModelName::C2 => "c2",
        }
    }
}

impl fmt::Display for ColonModelName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for ColonModelName {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "c0" => Ok(ColonModelName::C0),
            "c1" => Ok(ColonModelName::C1),
            "c2" => Ok(ColonModelName::C2),
            _ => Err(format!("unknown colon model `{s}`; expected one of c0, c1, c2")),
        }
    }
}

/// `[colon]`: which colon and its contact material.
///
/// The anatomy is given in one of three ways (at most one; none means `c0`):
///
/// * `model = "c0" | "c1" | "c2"`: a built-in model;
/// * `[colon.procedural]`: centerline control points, radius profile, folds,
///   texture and seed ([`ProceduralColon`]);
/// * `[colon.mesh]`: a mesh file (OBJ, STL or PLY) with its unit and an
///   optional centerline file ([`MeshColon`]).
///
/// Relative paths are relative to the config file's directory
/// ([`ExperimentConfig::load`] makes them absolute).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ColonConfig {
    /// Built-in model name: `c0`, `c1` or `c2` (`None`: see [`Self::source`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<ColonModelName>,
    /// A procedural model.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub procedural: Option<ProceduralColon>,
    /// A model imported from a mesh file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mesh: Option<MeshColon>,
    /// Coulomb friction coefficient of the mucosa against the robot, in [0, 2].
    pub friction: f32,
    /// Restitution coefficient of wall contacts, in [0, 1].
    pub restitution: f32,
}

impl Default for ColonConfig {
    fn default() -> Self {
        Self { model: None, procedural: None, mesh: None, friction: 0.3, restitution: 0.05 }
    }
}

/// Where a [`ColonConfig`]'s anatomy comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ColonSource<'a> {
    /// A built-in model.
    Builtin(ColonModelName),
    /// A procedural model.
    Procedural(&'a ProceduralColon),
    /// A mesh file.
    Mesh(&'a MeshColon),
}

impl ColonConfig {
    /// The anatomy this section selects (a validated config names at most one;
    /// none is the built-in `c0`).
    pub fn source(&self) -> ColonSource<'_> {
        match (&self.mesh, &self.procedural, self.model) {
            (Some(m), _, _) => ColonSource::Mesh(m),
            (None, Some(p), _) => ColonSource::Procedural(p),
            (None, None, m) => ColonSource::Builtin(m.unwrap_or(ColonModelName::C0)),
        }
    }

    /// Selects a built-in model, dropping any procedural or mesh model (the
    /// command-line `--model` override).
    pub fn set_builtin(&mut self, name: ColonModelName) {
        self.model = Some(name);
        self.procedural = None;
        self.mesh = None;
    }

    /// A short label of the selected model: the built-in name, the procedural
    /// `name`, or the mesh's `name` (default: the mesh file's stem).
    pub fn label(&self) -> String {
        match self.source() {
            ColonSource::Builtin(n) => n.as_str().to_string(),
            ColonSource::Procedural(p) => p.name.clone(),
            ColonSource::Mesh(m) => m.label(),
        }
    }

    /// Makes the mesh and centerline paths absolute by joining relative ones
    /// to `dir` (the config file's directory).
    pub fn resolve_paths(&mut self, dir: &Path) {
        if let Some(m) = &mut self.mesh {
            if m.path.is_relative() && !m.path.as_os_str().is_empty() {
                m.path = dir.join(&m.path);
            }
            if let Some(c) = &mut m.centerline
                && c.is_relative()
                && !c.as_os_str().is_empty()
            {
                *c = dir.join(&*c);
            }
        }
    }

    fn validate(&self) -> Result<(), (String, String)> {
        check_range("colon.friction", self.friction, 0.0, 2.0, true)?;
        check_range("colon.restitution", self.restitution, 0.0, 1.0, true)?;
        let given: Vec<&str> = [
            self.model.map(|_| "colon.model"),
            self.procedural.as_ref().map(|_| "[colon.procedural]"),
            self.mesh.as_ref().map(|_| "[colon.mesh]"),
        ]
        .into_iter()
        .flatten()
        .collect();
        if given.len() > 1 {
            return Err(("colon".into(), format!("gives {}: choose exactly one way to define the colon", given.join(" and "))));
        }
        if let Some(p) = &self.procedural {
            p.validate()?;
        }
        if let Some(m) = &self.mesh {
            m.validate()?;
        }
        Ok(())
    }
}

/// `[colon.procedural]`: a colon built from a centerline and a radius profile
/// (the recipe of the built-in models; see `sim::colon::RadiusProfile`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProceduralColon {
    /// Label of the model (run logs, data-set headers).
    pub name: String,
    /// Centerline control points `[x, y, z]` in mm (centripetal Catmull–Rom
    /// through them); at least 2, consecutive points ≥ 1 mm apart. The colon's
    /// entry is the first point, its capped end the last.
    pub control_points: Vec<[f32; 3]>,
    /// Base radius knots `[s, R]` (arc length mm, radius mm), `s` increasing,
    /// `R` in [3, 100]; smooth-step interpolated, clamped outside.
    pub base_radius_mm: Vec<[f32; 2]>,
    /// Distance between haustral folds, mm, in (0, 500].
    pub fold_spacing_mm: f32,
    /// How far a fold reaches into the lumen, as a fraction of the radius, in [0, 0.5].
    pub fold_depth: f32,
    /// Fold ridge exponent (larger: narrower folds), in [1, 50].
    pub fold_sharpness: f32,
    /// Amplitude of the triangular cross-section, in [0, 0.2].
    pub lobe_amplitude: f32,
    /// Amplitude of the fold-position jitter, mm, in [0, 50].
    pub fold_jitter_mm: f32,
    /// Mucosa texture preset: `pink` or `pale`.
    pub texture: crate::sim::texture::MucosaPreset,
    /// A palette replacing the preset's colours and scales (optional,
    /// `[colon.procedural.palette]`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub palette: Option<crate::sim::texture::MucosaPalette>,
    /// Seed of the texture.
    pub seed: u64,
}

impl Default for ProceduralColon {
    fn default() -> Self {
        Self {
            name: "procedural".into(),
            control_points: vec![[0.0, 0.0, 0.0], [0.0, 0.0, 300.0]],
            base_radius_mm: vec![[0.0, 25.0]],
            fold_spacing_mm: 38.0,
            fold_depth: 0.16,
            fold_sharpness: 6.0,
            lobe_amplitude: 0.05,
            fold_jitter_mm: 3.0,
            texture: crate::sim::texture::MucosaPreset::Pink,
            palette: None,
            seed: 0,
        }
    }
}

impl ProceduralColon {
    /// The first invalid field of the spec, as (field, message).
    pub(crate) fn validate(&self) -> Result<(), (String, String)> {
        let f = |name: &str| format!("colon.procedural.{name}");
        let cp = &self.control_points;
        if cp.len() < 2 || cp.len() > 10_000 {
            return Err((f("control_points"), format!("has {} points; give between 2 and 10000", cp.len())));
        }
        for (i, p) in cp.iter().enumerate() {
            if !p.iter().all(|v| v.is_finite() && v.abs() <= 1e5) {
                return Err((f("control_points"), format!("point {i} = {p:?} must be finite with |coordinate| ≤ 1e5 mm")));
            }
        }
        for (i, w) in cp.windows(2).enumerate() {
            let d = w[0].iter().zip(&w[1]).map(|(a, b)| (a - b) * (a - b)).sum::<f32>().sqrt();
            if d < 1.0 {
                return Err((f("control_points"), format!("points {i} and {} are {d} mm apart; they must be ≥ 1 mm apart", i + 1)));
            }
        }
        let kn = &self.base_radius_mm;
        if kn.is_empty() || kn.len() > 10_000 {
            return Err((f("base_radius_mm"), format!("has {} knots; give between 1 and 10000 `[s, R]` pairs", kn.len())));
        }
        for (i, k) in kn.iter().enumerate() {
            let ok = k[0].is_finite() && k[0] >= 0.0 && k[1].is_finite() && (3.0..=100.0).contains(&k[1]);
            if !ok {
                return Err((f("base_radius_mm"), format!("knot {i} = {k:?} needs s ≥ 0 and R in [3, 100] mm")));
            }
            if i > 0 && k[0] <= kn[i - 1][0] {
                return Err((f("base_radius_mm"), format!("knot {i} has s = {} not above the previous knot's {}", k[0], kn[i - 1][0])));
            }
        }
        check_range(&f("fold_spacing_mm"), self.fold_spacing_mm, 0.0, 500.0, false)?;
        check_range(&f("fold_depth"), self.fold_depth, 0.0, 0.5, true)?;
        check_range(&f("fold_sharpness"), self.fold_sharpness, 1.0, 50.0, true)?;
        check_range(&f("lobe_amplitude"), self.lobe_amplitude, 0.0, 0.2, true)?;
        check_range(&f("fold_jitter_mm"), self.fold_jitter_mm, 0.0, 50.0, true)?;
        if let Some(p) = &self.palette {
            p.check(&f("palette"))?;
        }
        if self.name.trim().is_empty() {
            return Err((f("name"), "must not be empty".into()));
        }
        Ok(())
    }
}

/// `[colon.mesh]`: a colon imported from a mesh file of its wall.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshColon {
    /// The wall mesh: `.obj`, `.stl` (ASCII or binary) or `.ply` (ASCII or
    /// binary). It must be one open tube: one open end (the entry; the far end
    /// capped) or two (both ends open; the far one gets capped).
    pub path: PathBuf,
    /// Millimetres per file unit (1 for mm, 10 for cm, 1000 for m), in (0, 1e4].
    #[serde(default = "one")]
    pub unit_mm: f32,
    /// Optional centerline: a CSV file of `x,y,z` rows (same unit as the mesh,
    /// entry first; an optional header row). Computed from the mesh if absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centerline: Option<PathBuf>,
    /// With two open ends, start at the other one (default: the open end
    /// lowest on the mesh's principal axis). Ignored with one open end or a
    /// centerline file.
    #[serde(default)]
    pub reverse: bool,
    /// Label of the model (default: the mesh file's stem).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Mucosa texture preset: `pink` or `pale`.
    #[serde(default = "pink")]
    pub texture: crate::sim::texture::MucosaPreset,
    /// Seed of the texture.
    #[serde(default)]
    pub seed: u64,
}

fn one() -> f32 {
    1.0
}

fn pink() -> crate::sim::texture::MucosaPreset {
    crate::sim::texture::MucosaPreset::Pink
}

impl MeshColon {
    /// A mesh model of the file at `path`, in mm, with the default options.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self { path: path.into(), unit_mm: 1.0, centerline: None, reverse: false, name: None, texture: pink(), seed: 0 }
    }

    /// The model's label: `name`, else the mesh file's stem.
    pub fn label(&self) -> String {
        self.name.clone().unwrap_or_else(|| self.path.file_stem().map_or("mesh".into(), |s| s.to_string_lossy().into_owned()))
    }

    fn validate(&self) -> Result<(), (String, String)> {
        if self.path.as_os_str().is_empty() {
            return Err(("colon.mesh.path".into(), "must name a mesh file (.obj, .stl or .ply)".into()));
        }
        check_range("colon.mesh.unit_mm", self.unit_mm, 0.0, 1e4, false)?;
        if self.centerline.as_ref().is_some_and(|c| c.as_os_str().is_empty()) {
            return Err(("colon.mesh.centerline".into(), "must name a CSV file of x,y,z rows (or be left out)".into()));
        }
        if self.name.as_ref().is_some_and(|n| n.trim().is_empty()) {
            return Err(("colon.mesh.name".into(), "must not be empty".into()));
        }
        Ok(())
    }
}

/// `[robot]`: the follow-the-leader continuum robot and its control step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Control time step Δt in s, in (0, 1].
    pub dt_s: f32,
    /// Pitch rate at action component `a[0] = ±1`, in deg/s, in (0, 720].
    pub max_pitch_rate_deg_s: f32,
    /// Yaw rate at action component `a[1] = ±1`, in deg/s, in (0, 720].
    pub max_yaw_rate_deg_s: f32,
    /// Constant forward speed applied while the navigation gate is open, mm/s
    /// (the paper uses 1 mm/s of simulator time), in (0, 200].
    pub forward_speed_mm_s: f32,
    /// Axial speed added by action component `a[2] = ±1`, mm/s, in [0, 200].
    /// Positive (insertion) motion is only allowed while the gate is open;
    /// retraction is allowed unless `retract_while_gated = false`.
    pub axial_speed_mm_s: f32,
    /// Radius of the tip's collision sphere in mm, in (0, 15].
    pub tip_radius_mm: f32,
    /// Number of body segments following the tip, in [0, 200].
    pub segments: usize,
    /// Arc-length spacing between consecutive body segments in mm, in (0, 100].
    pub segment_spacing_mm: f32,
    /// Radius of each body segment's collision sphere in mm, in (0, 15].
    pub body_radius_mm: f32,
    /// Largest angle between the tip heading and the direction of the body
    /// just behind it, in deg, in (0, 180]: the continuum's bending limit.
    pub max_bend_deg: f32,
    /// Command filter `[α_pitch, α_yaw, α_axial]`, each in [0, 1): the robot
    /// executes `c_t = α ⊙ c_{t−1} + (1 − α) ⊙ a_t` (see
    /// `FtlRobot::filter_command`; not in the paper). All 0 (default): off,
    /// and left out of the resolved config.
    #[serde(skip_serializing_if = "is_zero3")]
    pub command_filter: [f32; 3],
    /// Whether the tip may retract (`a_z < 0`) while the navigation gate is
    /// closed. `true` (default; ours): retraction is always allowed. `false`
    /// (the paper: "otherwise, the translational component is suppressed"):
    /// no axial motion at all while the gate is closed. Left out of the
    /// resolved config while `true`.
    #[serde(skip_serializing_if = "is_true")]
    pub retract_while_gated: bool,
}

/// `true` (serde: an option left out of the resolved config at its default).
fn is_true(x: &bool) -> bool {
    *x
}

/// All three components 0 (serde: the command filter is left out of the
/// resolved config while off, so default configs hash as before).
fn is_zero3(x: &[f32; 3]) -> bool {
    *x == [0.0; 3]
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            dt_s: 0.1,
            max_pitch_rate_deg_s: 60.0,
            max_yaw_rate_deg_s: 60.0,
            forward_speed_mm_s: 15.0,
            axial_speed_mm_s: 5.0,
            tip_radius_mm: 5.0,
            segments: 12,
            segment_spacing_mm: 8.0,
            body_radius_mm: 5.0,
            max_bend_deg: 80.0,
            command_filter: [0.0; 3],
            retract_while_gated: true,
        }
    }
}

/// `[camera]`: the tip camera and its light.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Image width in pixels, in [8, 2048].
    pub width: u32,
    /// Image height in pixels, in [8, 2048].
    pub height: u32,
    /// Horizontal field of view in degrees, in (0, 180).
    pub fov_deg: f32,
    /// Point-light intensity at the camera (1 = nominal exposure at 20 mm), in (0, 100].
    pub light_intensity: f32,
    /// Near clipping distance in mm, in (0, 10].
    pub near_mm: f32,
    /// Far clipping distance in mm; also the depth of pixels that see no wall,
    /// in (near_mm, 5000].
    pub far_mm: f32,
    /// Vignetting strength: brightness falls by this fraction at the image
    /// corners, in [0, 1].
    pub vignetting: f32,
    /// Specular highlight strength of the wet mucosa, in [0, 4].
    pub specular: f32,
    /// Blinn–Phong exponent of the specular highlight, in [1, 1000].
    pub shininess: f32,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 64,
            height: 64,
            fov_deg: 100.0,
            light_intensity: 1.0,
            near_mm: 0.5,
            far_mm: 300.0,
            vignetting: 0.35,
            specular: 0.6,
            shininess: 40.0,
        }
    }
}

/// `[env]`: how episodes start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// Range of the start station's arc length, `[low, high]` mm, both ≥ 0
    /// (clamped to leave 50 mm before the end of the colon).
    pub start_s_mm: [f32; 2],
    /// Largest start offset from the centerline, as a fraction of the local radius, in [0, 0.6].
    pub start_offset_frac: f32,
    /// Largest start angle between the heading and the centerline tangent, deg, in [0, 60].
    pub start_tilt_deg: f32,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self { start_s_mm: [20.0, 40.0], start_offset_frac: 0.15, start_tilt_deg: 10.0 }
    }
}

/// `[datagen]`: randomisation ranges of the synthetic depth data set
/// (the paper's Replicator set: start pose, lighting, field of view).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatagenConfig {
    /// Range of the light intensity, `[low, high]`, each in (0, 100].
    pub light_range: [f32; 2],
    /// Range of the horizontal FOV in degrees, `[low, high]`, each in (0, 180).
    pub fov_range_deg: [f32; 2],
    /// Largest offset of the camera from the centerline, as a fraction of the
    /// local radius, in [0, 0.9].
    pub max_offset_frac: f32,
    /// Largest angle between the view direction and the centerline tangent, deg, in [0, 90].
    pub max_tilt_deg: f32,
    /// Margin at both ends of the colon kept free of samples, mm, ≥ 0.
    pub end_margin_mm: f32,
}

impl Default for DatagenConfig {
    fn default() -> Self {
        Self {
            light_range: [0.4, 2.5],
            fov_range_deg: [80.0, 120.0],
            max_offset_frac: 0.5,
            max_tilt_deg: 35.0,
            end_margin_mm: 20.0,
        }
    }
}

/// `[train]`: the training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Parallel environments stepped in lock-step by the synchronous trainer
    /// (the PPO batch is `envs × ppo.horizon`), in [1, 4096].
    pub envs: usize,
    /// Stop after this many env steps (summed over envs), ≥ 1.
    pub total_steps: u64,
    /// Write a checkpoint every this many PPO updates, in [1, 1e6].
    pub checkpoint_every: u64,
    /// How many recent checkpoints to keep (plus the best), in [1, 1000].
    pub keep_checkpoints: usize,
    /// Record one deterministic evaluation episode as a video every this many
    /// PPO updates (`videos/update-<u>.gif` in the run directory; off the env
    /// actors' hot path, on its own thread). 0 = never (default, and then left
    /// out of the resolved config). Like `[runtime]`, it may change on resume.
    /// In [0, 1e6].
    #[serde(skip_serializing_if = "is_zero_u64")]
    pub video_every: u64,
}

/// `0` (serde: an unused option is left out of the resolved config, so
/// configs without it hash as before).
fn is_zero_u64(x: &u64) -> bool {
    *x == 0
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self { envs: 16, total_steps: 200_000, checkpoint_every: 10, keep_checkpoints: 3, video_every: 0 }
    }
}

/// One experiment: the whole schema. Sections not given take their defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExperimentConfig {
    /// Human-readable experiment name (used for run directories).
    pub name: String,
    /// Master seed; every random stream of the run is derived from it.
    pub seed: u64,
    /// Colon model and contact material.
    pub colon: ColonConfig,
    /// The FTL robot.
    pub robot: RobotConfig,
    /// The tip camera.
    pub camera: CameraConfig,
    /// Episode starts.
    pub env: EnvConfig,
    /// Synthetic data randomisation.
    pub datagen: DatagenConfig,
    /// Navigation target, observation and gate.
    pub nav: crate::nav::NavConfig,
    /// Reward terms and episode termination.
    pub reward: crate::reward::RewardConfig,
    /// PPO hyper-parameters.
    pub ppo: crate::ppo::PpoConfig,
    /// Metric variants.
    pub eval: crate::eval::EvalConfig,
    /// The training run.
    pub train: TrainConfig,
    /// The actor runtime's layout.
    pub runtime: RuntimeConfig,
    /// Baseline methods (expert, C-PPO, HI-PPO); omitted from the resolved
    /// config while at its defaults.
    #[serde(skip_serializing_if = "crate::baselines::BaselineConfig::is_default")]
    pub baseline: crate::baselines::BaselineConfig,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        Self {
            name: "default".into(),
            seed: 0,
            colon: ColonConfig::default(),
            robot: RobotConfig::default(),
            camera: CameraConfig::default(),
            env: EnvConfig::default(),
            datagen: DatagenConfig::default(),
            nav: Default::default(),
            reward: Default::default(),
            ppo: Default::default(),
            eval: Default::default(),
            train: TrainConfig::default(),
            runtime: RuntimeConfig::default(),
            baseline: Default::default(),
        }
    }
}

impl ExperimentConfig {
    /// Reads, parses and validates a config file. Relative mesh and
    /// centerline paths of `[colon.mesh]` are made absolute against the
    /// file's directory.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::load_with(path, &[])
    }

    /// [`Self::load`] with `--set` overrides applied to the file's table
    /// before it is deserialised and validated (see [`overrides`]); an error
    /// caused by an override says so.
    pub fn load_with(path: &Path, sets: &[Override]) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.to_path_buf(),
            field: String::new(),
            message: format!("cannot read config file: {e}"),
        })?;
        let mut cfg = Self::from_toml_str_with(&text, path, sets)?;
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let dir = std::path::absolute(dir).unwrap_or_else(|_| dir.to_path_buf());
        cfg.colon.resolve_paths(&dir);
        cfg.nav.resolve_paths(&dir);
        Ok(cfg)
    }

    /// Parses and validates TOML text; `file` is only used in error messages.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Self, ConfigError> {
        Self::from_toml_str_with(text, file, &[])
    }

    /// [`Self::from_toml_str`] with `--set` overrides (relative override
    /// paths are taken from the working directory).
    pub fn from_toml_str_with(text: &str, file: &Path, sets: &[Override]) -> Result<Self, ConfigError> {
        let fail = |field: String, message: String| {
            let message = match overrides::blame(sets, &field) {
                Some(o) => format!("{message} (from {})", o.text),
                None => message,
            };
            ConfigError { file: file.to_path_buf(), field, message }
        };
        let syntax = |e: toml::de::Error| ConfigError {
            file: file.to_path_buf(),
            field: String::new(),
            message: format!("invalid TOML: {}", toml_message(&e.to_string())),
        };
        let serde_fail = |path: String, message: String| fail(if path == "." { String::new() } else { path }, toml_message(&message));
        let (mut cfg, table): (Self, Option<toml::Table>) = if sets.is_empty() {
            // Straight from the text, so type errors keep their line and column.
            let de = toml::Deserializer::parse(text).map_err(syntax)?;
            let cfg = serde_path_to_error::deserialize(de).map_err(|e| serde_fail(e.path().to_string(), e.into_inner().to_string()))?;
            (cfg, None)
        } else {
            let mut table: toml::Table = text.parse().map_err(syntax)?;
            let cwd = std::env::current_dir().unwrap_or_default();
            overrides::apply_overrides(&mut table, sets, &OVERRIDE_RULES, &cwd).map_err(|(f, m)| fail(f, m))?;
            let cfg = serde_path_to_error::deserialize(toml::Value::Table(table.clone()))
                .map_err(|e| serde_fail(e.path().to_string(), e.into_inner().to_string()))?;
            (cfg, Some(table))
        };
        if cfg.ppo.num_minibatches.is_some() {
            let table = match table {
                Some(t) => t,
                None => text.parse().map_err(syntax)?,
            };
            if overrides::contains(&table, "ppo.minibatch_size") {
                return Err(fail(
                    "ppo.num_minibatches".into(),
                    "is given together with ppo.minibatch_size: give one (a count of minibatches per epoch, or their size)".into(),
                ));
            }
        }
        cfg.resolve_minibatch();
        cfg.validate().map_err(|(field, message)| fail(field, message))?;
        Ok(cfg)
    }

    /// With `ppo.num_minibatches = k`, sets `ppo.minibatch_size` to the rollout
    /// batch `train.envs × ppo.horizon` divided by `k` (when `k` divides it;
    /// [`Self::validate`] reports it otherwise). Call it after changing
    /// `train.envs` or `ppo.horizon` of a loaded config; loading calls it.
    pub fn resolve_minibatch(&mut self) {
        if let Some(k) = self.ppo.num_minibatches {
            // Unvalidated values may be huge: an overflow leaves the size to `validate`.
            let batch = self.train.envs.checked_mul(self.ppo.horizon).unwrap_or(0);
            if k > 0 && batch > 0 && batch % k == 0 {
                self.ppo.minibatch_size = batch / k;
            }
        }
    }

    /// Checks every value against its documented range.
    ///
    /// Returns `(dotted field, message)` of the first violation.
    pub fn validate(&self) -> Result<(), (String, String)> {
        self.colon.validate()?;

        let r = &self.robot;
        check_range("robot.dt_s", r.dt_s, 0.0, 1.0, false)?;
        check_range("robot.max_pitch_rate_deg_s", r.max_pitch_rate_deg_s, 0.0, 720.0, false)?;
        check_range("robot.max_yaw_rate_deg_s", r.max_yaw_rate_deg_s, 0.0, 720.0, false)?;
        check_range("robot.forward_speed_mm_s", r.forward_speed_mm_s, 0.0, 200.0, false)?;
        check_range("robot.axial_speed_mm_s", r.axial_speed_mm_s, 0.0, 200.0, true)?;
        check_range("robot.tip_radius_mm", r.tip_radius_mm, 0.0, 15.0, false)?;
        check_count("robot.segments", r.segments, 0, 200)?;
        check_range("robot.segment_spacing_mm", r.segment_spacing_mm, 0.0, 100.0, false)?;
        check_range("robot.body_radius_mm", r.body_radius_mm, 0.0, 15.0, false)?;
        check_range("robot.max_bend_deg", r.max_bend_deg, 0.0, 180.0, false)?;
        for (k, &a) in r.command_filter.iter().enumerate() {
            if !(a.is_finite() && (0.0..1.0).contains(&a)) {
                return Err((format!("robot.command_filter[{k}]"), format!("= {a} is outside [0, 1)")));
            }
        }
        if r.max_bend_deg == 0.0 {
            return Err(("robot.max_bend_deg".into(), "must be > 0".into()));
        }

        let k = &self.camera;
        check_count("camera.width", k.width as usize, 8, 2048)?;
        check_count("camera.height", k.height as usize, 8, 2048)?;
        check_open("camera.fov_deg", k.fov_deg, 0.0, 180.0)?;
        check_range("camera.light_intensity", k.light_intensity, 0.0, 100.0, false)?;
        check_range("camera.near_mm", k.near_mm, 0.0, 10.0, false)?;
        if !(k.far_mm > k.near_mm && k.far_mm <= 5000.0) {
            return Err((
                "camera.far_mm".into(),
                format!("= {} is outside (camera.near_mm = {}, 5000]", k.far_mm, k.near_mm),
            ));
        }
        check_range("camera.vignetting", k.vignetting, 0.0, 1.0, true)?;
        check_range("camera.specular", k.specular, 0.0, 4.0, true)?;
        check_range("camera.shininess", k.shininess, 1.0, 1000.0, true)?;

        let e = &self.env;
        check_pair("env.start_s_mm", e.start_s_mm, |v| {
            if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(("env.start_s_mm".into(), format!("= {v} must be a finite value ≥ 0"))) }
        })?;
        check_range("env.start_offset_frac", e.start_offset_frac, 0.0, 0.6, true)?;
        check_range("env.start_tilt_deg", e.start_tilt_deg, 0.0, 60.0, true)?;

        let d = &self.datagen;
        check_pair("datagen.light_range", d.light_range, |v| check_range("datagen.light_range", v, 0.0, 100.0, false))?;
        check_pair("datagen.fov_range_deg", d.fov_range_deg, |v| check_open("datagen.fov_range_deg", v, 0.0, 180.0))?;
        check_range("datagen.max_offset_frac", d.max_offset_frac, 0.0, 0.9, true)?;
        check_range("datagen.max_tilt_deg", d.max_tilt_deg, 0.0, 90.0, true)?;
        if !(d.end_margin_mm >= 0.0 && d.end_margin_mm.is_finite()) {
            return Err(("datagen.end_margin_mm".into(), format!("= {} must be a finite value ≥ 0", d.end_margin_mm)));
        }
        self.nav.validate()?;
        self.reward.validate()?;
        self.ppo.validate()?;
        self.eval.validate()?;
        self.baseline.validate()?;

        let t = &self.train;
        check_count("train.envs", t.envs, 1, 4096)?;
        if t.total_steps == 0 {
            return Err(("train.total_steps".into(), "= 0 must be ≥ 1".into()));
        }
        check_count("train.checkpoint_every", t.checkpoint_every as usize, 1, 1_000_000)?;
        check_count("train.keep_checkpoints", t.keep_checkpoints, 1, 1000)?;
        check_count("train.video_every", t.video_every as usize, 0, 1_000_000)?;
        let batch = t.envs * self.ppo.horizon;
        if let Some(k) = self.ppo.num_minibatches {
            if batch % k != 0 {
                return Err((
                    "ppo.num_minibatches".into(),
                    format!("= {k} must divide the rollout batch train.envs × ppo.horizon = {} × {} = {batch}", t.envs, self.ppo.horizon),
                ));
            }
            if self.ppo.minibatch_size * k != batch {
                // A layout changed after loading without `resolve_minibatch`.
                return Err((
                    "ppo.minibatch_size".into(),
                    format!("= {} is not the batch {batch} / ppo.num_minibatches {k}", self.ppo.minibatch_size),
                ));
            }
        } else if batch % self.ppo.minibatch_size != 0 {
            return Err((
                "ppo.minibatch_size".into(),
                format!(
                    "= {} must divide the rollout batch train.envs × ppo.horizon = {} × {} = {batch} \
                     (or give ppo.num_minibatches instead, which scales with the env count)",
                    self.ppo.minibatch_size, t.envs, self.ppo.horizon
                ),
            ));
        }
        self.runtime.validate(t.envs)?;
        self.check_host_loss_layout()?;
        Ok(())
    }

    /// With `runtime.cluster.on_host_loss = "continue"` an update after a
    /// host loss trains on the envs left, in the same number of minibatches
    /// `k = train.envs × ppo.horizon / ppo.minibatch_size`: `k` must divide one
    /// env actor's share `envs_per_actor × ppo.horizon`, so that the batch of
    /// any number of remaining env actors splits into `k` equal minibatches.
    fn check_host_loss_layout(&self) -> Result<(), (String, String)> {
        let c = &self.runtime.cluster;
        if c.listen.is_none() || c.on_host_loss != OnHostLoss::Continue || self.ppo.minibatch_size == 0 {
            return Ok(());
        }
        let k = self.train.envs * self.ppo.horizon / self.ppo.minibatch_size;
        let share = self.runtime.envs_per_actor(self.train.envs) * self.ppo.horizon;
        if k == 0 || share % k != 0 {
            return Err((
                "runtime.cluster.on_host_loss".into(),
                format!(
                    "= \"continue\" trains on fewer envs after a host loss, in the same {k} minibatches; {k} must divide one env actor's \
                     share of the batch (envs per actor × ppo.horizon = {share}); choose ppo.num_minibatches dividing {share}, or \"wait\""
                ),
            ));
        }
        Ok(())
    }

    /// The config as TOML text (for run directories: the resolved config).
    pub fn to_toml_string(&self) -> String {
        toml::to_string_pretty(self).expect("config serialises to TOML")
    }
}

/// Condenses toml's multi-line report into one line: from text,
/// `TOML parse error at line L, column C`, a source excerpt, then the reason
/// → `reason (line L, column C)`; from a table (a config with `--set`
/// overrides, which has no source position), the reason then `in `key``
/// → `reason` (the caller names the field).
fn toml_message(s: &str) -> String {
    let lines: Vec<&str> = s.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    match lines.first().and_then(|l| l.strip_prefix("TOML parse error at ")) {
        Some(at) if lines.len() > 1 => format!("{} ({at})", lines[lines.len() - 1]),
        _ => lines.iter().take_while(|l| !(l.starts_with("in `") && l.ends_with('`'))).copied().collect::<Vec<_>>().join(" "),
    }
}

/// `lo < v <= hi` (or `lo <= v <= hi` when `lo_inclusive`).
pub(crate) fn check_range(field: &str, v: f32, lo: f32, hi: f32, lo_inclusive: bool) -> Result<(), (String, String)> {
    let ok = v.is_finite() && (if lo_inclusive { v >= lo } else { v > lo }) && v <= hi;
    if ok {
        Ok(())
    } else {
        let open = if lo_inclusive { '[' } else { '(' };
        Err((field.to_string(), format!("= {v} is outside {open}{lo}, {hi}]")))
    }
}

/// `lo < v < hi`.
pub(crate) fn check_open(field: &str, v: f32, lo: f32, hi: f32) -> Result<(), (String, String)> {
    if v.is_finite() && v > lo && v < hi {
        Ok(())
    } else {
        Err((field.to_string(), format!("= {v} is outside ({lo}, {hi})")))
    }
}

/// `lo <= v <= hi` for counts and sizes.
pub(crate) fn check_count(field: &str, v: usize, lo: usize, hi: usize) -> Result<(), (String, String)> {
    if v >= lo && v <= hi {
        Ok(())
    } else {
        Err((field.to_string(), format!("= {v} is outside [{lo}, {hi}]")))
    }
}

fn check_pair(
    field: &str,
    pair: [f32; 2],
    each: impl Fn(f32) -> Result<(), (String, String)>,
) -> Result<(), (String, String)> {
    each(pair[0])?;
    each(pair[1])?;
    if pair[0] > pair[1] {
        return Err((field.to_string(), format!("= [{}, {}] has low > high", pair[0], pair[1])));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ExperimentConfig, ConfigError> {
        ExperimentConfig::from_toml_str(text, Path::new("configs/test.toml"))
    }

    #[test]
    fn empty_config_is_all_defaults() {
        assert_eq!(parse("").unwrap(), ExperimentConfig::default());
    }

    #[test]
    fn defaults_round_trip_through_toml() {
        let cfg = ExperimentConfig::default();
        assert_eq!(parse(&cfg.to_toml_string()).unwrap(), cfg);
    }

    #[test]
    fn unknown_colon_model_names_field_and_choices() {
        let e = parse("[colon]\nmodel = \"c7\"\n").unwrap_err();
        assert_eq!(e.field, "colon.model");
        assert!(e.message.contains("c0") && e.message.contains("c2"), "{e}");
        assert!(e.to_string().starts_with("configs/test.toml: field `colon.model`"), "{e}");
    }

    #[test]
    fn zero_resolution_is_rejected() {
        let e = parse("[camera]\nwidth = 0\n").unwrap_err();
        assert_eq!(e.field, "camera.width");
        assert!(e.message.contains("[8, 2048]"), "{e}");
    }

    #[test]
    fn negative_radius_is_rejected() {
        let e = parse("[robot]\ntip_radius_mm = -2.0\n").unwrap_err();
        assert_eq!(e.field, "robot.tip_radius_mm");
        assert!(e.message.contains("(0, 15]"), "{e}");
    }

    #[test]
    fn fov_outside_open_interval_is_rejected() {
        for bad in ["180.0", "0.0", "-5.0", "nan"] {
            let e = parse(&format!("[camera]\nfov_deg = {bad}\n")).unwrap_err();
            assert_eq!(e.field, "camera.fov_deg", "{bad}: {e}");
            assert!(e.message.contains("(0, 180)"), "{e}");
        }
        assert!(parse("[camera]\nfov_deg = 179.0\n").is_ok());
    }

    #[test]
    fn unknown_field_is_rejected_with_its_section() {
        let e = parse("[camera]\nfov = 90.0\n").unwrap_err();
        assert!(e.field.starts_with("camera"), "{e}");
        assert!(e.message.contains("unknown field `fov`"), "{e}");
    }

    #[test]
    fn runtime_cluster_is_checked_and_never_written() {
        let base = "[train]\nenvs = 4\n[ppo]\nminibatch_size = 64\n[runtime]\nenv_actors = 2\n";
        let split = parse(&format!("{base}[runtime.cluster]\nlisten = \"tcp/0.0.0.0:7447\"\nlocal_env_actors = 1\n")).unwrap();
        assert_eq!(split.runtime.cluster.local_actors(2), 1);
        // A launch setting: the resolved config (and so checkpoints) of a split run is the one-host run's.
        assert_eq!(split.to_toml_string(), parse(base).unwrap().to_toml_string());
        assert!(!split.to_toml_string().contains("cluster"));
        for (table, field) in [
            ("listen = \"udp/0.0.0.0:7447\"\nlocal_env_actors = 1", "runtime.cluster.listen"),
            ("listen = \"tcp/host\"\nlocal_env_actors = 1", "runtime.cluster.listen"),
            ("listen = \"tcp/0.0.0.0:7447\"", "runtime.cluster.local_env_actors"),
            ("listen = \"tcp/0.0.0.0:7447\"\nlocal_env_actors = 2", "runtime.cluster.local_env_actors"),
            ("local_env_actors = 1", "runtime.cluster.local_env_actors"),
        ] {
            let e = parse(&format!("{base}[runtime.cluster]\n{table}\n")).unwrap_err();
            assert_eq!(e.field, field, "{table}: {e}");
        }
        // Credentials and the loss policy are launch settings too.
        let with = parse(&format!(
            "{base}[runtime.cluster]\nlisten = \"tcp/0.0.0.0:7447\"\nlocal_env_actors = 1\ncredentials = \"c.txt\"\non_host_loss = \"continue\"\n"
        ))
        .unwrap();
        assert_eq!(with.runtime.cluster.on_host_loss, OnHostLoss::Continue);
        assert_eq!(with.to_toml_string(), parse(base).unwrap().to_toml_string());
    }

    #[test]
    fn on_host_loss_continue_needs_minibatches_that_divide_one_env_actors_share() {
        // 4 envs × horizon 16 = 64 steps; 4 env actors of 1 env: a share of 16 steps.
        let cfg = |mb: usize| {
            parse(&format!(
                "[train]\nenvs = 4\n[ppo]\nhorizon = 16\nminibatch_size = {mb}\n[runtime]\nenv_actors = 4\n[runtime.cluster]\nlisten = \"tcp/0.0.0.0:7447\"\nlocal_env_actors = 1\non_host_loss = \"continue\"\n"
            ))
        };
        for ok in [64, 16, 4] {
            assert!(cfg(ok).is_ok(), "minibatch {ok}: {:?}", cfg(ok).err());
        }
        // 64 / 2 = 32 minibatches do not divide 16 steps.
        let e = cfg(2).unwrap_err();
        assert_eq!(e.field, "runtime.cluster.on_host_loss", "{e}");
        assert!(e.message.contains("32 minibatches") && e.message.contains("= 16"), "{e}");
    }

    #[test]
    fn the_old_runtime_depth_source_loads_or_points_to_nav() {
        // Older checkpoints hold `runtime.depth_source = "ground_truth"`: it loads, and is not written.
        let old = parse("[runtime]\ndepth_source = \"ground_truth\"\n").unwrap();
        assert!(!old.to_toml_string().contains("[runtime]\ndepth_source"), "never written");
        assert_eq!(parse(&old.to_toml_string()).unwrap().to_toml_string(), ExperimentConfig::default().to_toml_string());
        let e = parse("[runtime]\ndepth_source = \"model\"\n").unwrap_err();
        assert_eq!(e.field, "runtime.depth_source");
        assert!(e.message.starts_with("moved to [nav]"), "{e}");
        let c = parse("[nav]\ndepth_source = \"model\"\ndepth_weights = \"w.safetensors\"\n").unwrap();
        assert_eq!(c.nav.depth_source, crate::nav::DepthSource::Model);
    }

    #[test]
    fn wrong_type_names_field() {
        let e = parse("[robot]\nsegments = \"many\"\n").unwrap_err();
        assert_eq!(e.field, "robot.segments");
    }

    #[test]
    fn syntax_error_names_file() {
        let e = parse("[camera\nwidth = 3").unwrap_err();
        assert!(e.to_string().starts_with("configs/test.toml: invalid TOML"), "{e}");
    }

    #[test]
    fn far_must_exceed_near() {
        let e = parse("[camera]\nnear_mm = 5.0\nfar_mm = 4.0\n").unwrap_err();
        assert_eq!(e.field, "camera.far_mm");
    }

    #[test]
    fn inverted_range_is_rejected() {
        let e = parse("[datagen]\nfov_range_deg = [120.0, 80.0]\n").unwrap_err();
        assert_eq!(e.field, "datagen.fov_range_deg");
    }

    #[test]
    fn missing_file_names_the_file() {
        let e = ExperimentConfig::load(Path::new("/nonexistent/x.toml")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/x.toml"), "{e}");
    }

    #[test]
    fn colon_is_builtin_procedural_or_mesh_but_only_one() {
        assert_eq!(parse("[colon]\nmodel = \"c1\"\n").unwrap().colon.label(), "c1");
        assert_eq!(parse("").unwrap().colon.source(), ColonSource::Builtin(ColonModelName::C0));
        let p = parse("[colon.procedural]\nname = \"s\"\ncontrol_points = [[0.0, 0.0, 0.0], [0.0, 0.0, 200.0]]\n").unwrap();
        assert!(matches!(p.colon.source(), ColonSource::Procedural(x) if x.name == "s"));
        let m = parse("[colon.mesh]\npath = \"meshes/a.stl\"\nunit_mm = 10.0\n").unwrap();
        assert!(matches!(m.colon.source(), ColonSource::Mesh(x) if x.unit_mm == 10.0 && x.label() == "a"));
        let e = parse("[colon]\nmodel = \"c1\"\n[colon.mesh]\npath = \"a.obj\"\n").unwrap_err();
        assert_eq!(e.field, "colon");
        assert!(e.message.contains("colon.model and [colon.mesh]"), "{e}");
        let e = parse("[colon.mesh]\npath = \"a.obj\"\nunit = 1.0\n").unwrap_err();
        assert!(e.field.starts_with("colon.mesh") && e.message.contains("unknown field `unit`"), "{e}");
        let e = parse("[colon.mesh]\npath = \"a.obj\"\nunit_mm = 0.0\n").unwrap_err();
        assert_eq!(e.field, "colon.mesh.unit_mm");
        let e = parse("[colon.procedural]\nbase_radius_mm = [[0.0, 1.0]]\n").unwrap_err();
        assert_eq!(e.field, "colon.procedural.base_radius_mm");
        assert!(e.message.contains("[3, 100]"), "{e}");
        let e = parse("[colon.procedural]\ncontrol_points = [[0.0, 0.0, 0.0]]\n").unwrap_err();
        assert_eq!(e.field, "colon.procedural.control_points");
        // Round trip of a non-default colon.
        assert_eq!(parse(&m.to_toml_string()).unwrap(), m);
    }

    fn sets(list: &[&str]) -> Vec<Override> {
        list.iter().map(|s| s.parse().unwrap()).collect()
    }

    #[test]
    fn set_overrides_apply_before_validation_and_errors_name_the_field() {
        let base = "[ppo]\ngamma = 0.9\n[colon]\nmodel = \"c0\"\n";
        let file = Path::new("configs/test.toml");
        let c = ExperimentConfig::from_toml_str_with(base, file, &sets(&["ppo.gamma=0.95", "seed=4", "colon.model=c1", "camera.width=32"])).unwrap();
        assert_eq!((c.ppo.gamma, c.seed, c.colon.label(), c.camera.width), (0.95, 4, "c1".to_string(), 32));
        // The resolved config shows the result.
        let text = c.to_toml_string();
        assert!(text.contains("gamma = 0.95") && text.contains("seed = 4") && text.contains("model = \"c1\""), "{text}");
        let e = ExperimentConfig::from_toml_str_with(base, file, &sets(&["ppo.gamma=2"])).unwrap_err();
        assert_eq!(e.field, "ppo.gamma");
        assert_eq!(e.to_string(), "configs/test.toml: field `ppo.gamma`: = 2 is outside [0, 1] (from --set ppo.gamma=2)");
        // The same field and reason as the same mistake in the file, plus the --set.
        let in_file = ExperimentConfig::from_toml_str("[ppo]\ngama = 0.5\n", file).unwrap_err();
        let e = ExperimentConfig::from_toml_str_with(base, file, &sets(&["ppo.gama=0.5"])).unwrap_err();
        assert_eq!(e.field, in_file.field);
        assert!(e.field == "ppo.gama" && e.message.starts_with("unknown field `gama`, expected one of") && e.message.ends_with("(from --set ppo.gama=0.5)"), "{e}");
        let e = ExperimentConfig::from_toml_str_with(base, file, &sets(&["robot.segments=many"])).unwrap_err();
        assert_eq!(e.field, "robot.segments");
        assert!(e.message.starts_with("invalid type: string \"many\", expected") && e.message.ends_with("(from --set robot.segments=many)"), "{e}");
        assert!(!e.to_string().contains('\n'), "one line: {e}");
        let e = ExperimentConfig::from_toml_str_with(base, file, &sets(&["seed.x=1"])).unwrap_err();
        assert_eq!(e.field, "seed");
        // A mesh replaces the built-in model instead of clashing with it.
        let c = ExperimentConfig::from_toml_str_with(base, file, &sets(&["colon.mesh.path=/m/a.obj"])).unwrap();
        assert!(matches!(c.colon.source(), ColonSource::Mesh(m) if m.path == Path::new("/m/a.obj")));
    }

    #[test]
    fn num_minibatches_follows_the_env_count_and_hashes_like_the_explicit_size() {
        let explicit = parse("[train]\nenvs = 16\n[ppo]\nhorizon = 32\nminibatch_size = 512\n").unwrap();
        let counted = parse("[train]\nenvs = 16\n[ppo]\nhorizon = 32\nnum_minibatches = 1\n").unwrap();
        assert_eq!(counted.ppo.minibatch_size, 512);
        assert_eq!(counted.to_toml_string(), explicit.to_toml_string(), "same run, same resolved config and hash");
        // Any env count works; the size follows.
        for (envs, want) in [(8, 256), (6, 192), (1, 32)] {
            let c = ExperimentConfig::from_toml_str_with(
                "[ppo]\nhorizon = 32\nnum_minibatches = 1\n",
                Path::new("q.toml"),
                &sets(&[&format!("train.envs={envs}")]),
            )
            .unwrap();
            assert_eq!(c.ppo.minibatch_size, want);
        }
        let mut c = counted.clone();
        c.train.envs = 4;
        c.resolve_minibatch();
        assert_eq!(c.ppo.minibatch_size, 128);
        c.validate().unwrap();
        let e = parse("[train]\nenvs = 3\n[ppo]\nhorizon = 5\nnum_minibatches = 2\n").unwrap_err();
        assert_eq!(e.field, "ppo.num_minibatches");
        assert!(e.message.contains("3 × 5 = 15"), "{e}");
        let e = parse("[ppo]\nminibatch_size = 64\nnum_minibatches = 2\n").unwrap_err();
        assert_eq!(e.field, "ppo.num_minibatches");
        assert!(e.message.contains("give one"), "{e}");
        // `--set` of one spelling replaces the other.
        let c = ExperimentConfig::from_toml_str_with("[ppo]\nminibatch_size = 64\n", Path::new("q.toml"), &sets(&["ppo.num_minibatches=8"])).unwrap();
        let batch = c.train.envs * c.ppo.horizon;
        assert_eq!((c.ppo.num_minibatches, c.ppo.minibatch_size), (Some(8), batch / 8));
        assert_ne!(batch / 8, 64, "the count, not the file's size, decides");
        let e = parse("[train]\nenvs = 8\n[ppo]\nhorizon = 32\nminibatch_size = 512\n").unwrap_err();
        assert!(e.field == "ppo.minibatch_size" && e.message.contains("ppo.num_minibatches"), "{e}");
    }

    #[test]
    fn mesh_paths_are_relative_to_the_config_file() {
        let dir = std::env::temp_dir().join(format!("colonav-cfg-paths-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("x.toml");
        std::fs::write(&f, "[colon.mesh]\npath = \"m/a.ply\"\ncenterline = \"/abs/c.csv\"\n").unwrap();
        let cfg = ExperimentConfig::load(&f).unwrap();
        let m = cfg.colon.mesh.unwrap();
        assert_eq!(m.path, dir.join("m/a.ply"));
        assert_eq!(m.centerline.unwrap(), PathBuf::from("/abs/c.csv"));
    }
}
