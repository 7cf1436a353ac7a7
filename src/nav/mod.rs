//! Navigation: the navigation target extracted from a depth map (paper,
//! "Observation Space": centroid of the 8th of 20 depth-quantile levels) or,
//! for the L-PPO baseline, from the darkest image region; the 4-D observation
//! and the forward-motion gate (paper, "Action Space").
//!
//! Image conventions used throughout: pixel `(x, y)` is stored at
//! `buf[y * width + x]`, x points right, y points down, and pixel `(x, y)`
//! covers `[x, x+1) × [y, y+1)`, so its centre is `(x + 0.5, y + 0.5)` and the
//! image centre is exactly `(W/2, H/2)`. Target coordinates are in pixels.
//!
//! Everything here is pure and deterministic; the only state is reusable
//! scratch memory ([`NavScratch`]) so that the hot path does not allocate.

pub mod dark_lumen;
pub mod observation;
pub mod target;

use serde::{Deserialize, Serialize};

use crate::config::{check_count, check_range};
use crate::depth::engine::Precision;

pub use dark_lumen::dark_lumen_target;
pub use observation::{
    ACTION_AXIAL, ACTION_PITCH, ACTION_YAW, GatedAction, OBS_DIM, centre_distance_ratio, delta_norm_centred,
    delta_norm_paper, forward_gate, gate_action, half_diagonal, normalized_target, observation,
    target_centre_distance,
};
pub use target::{depth_quantile_target, quantile_rank};

/// Which algorithm produces the navigation target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetMethod {
    /// The paper's method: centroid of a depth-quantile level
    /// ([`depth_quantile_target`]); needs a depth map.
    DepthQuantile,
    /// The classic dark-lumen heuristic of the L-PPO baseline
    /// ([`dark_lumen_target`]); needs the RGB image.
    DarkLumen,
}

/// Which pixels form "the region of level k" in [`depth_quantile_target`].
///
/// With `L` levels, the level-`k` band holds the pixels whose depth lies in
/// `[q((k−1)/L), q(k/L))` (the last band is closed above), levels counted from
/// near (1) to far (`L`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LevelRegion {
    /// The region enclosed by the k-th contour line `depth = q((k−1)/L)`:
    /// every pixel with `depth ≥ q((k−1)/L)`, i.e. levels `k..=L` (the
    /// superlevel set; what OpenCV's moments of the k-th contour give). The
    /// default: its centroid lies between the image centre and the lumen.
    Enclosed,
    /// Only the pixels of band `k` itself (a ring around the lumen, which the
    /// image border clips; its centroid can lie on the wall side — see
    /// [`target`]'s module docs).
    Band,
}

/// Where the depth map of the navigation target comes from (`nav.depth_source`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthSource {
    /// The renderer's ground-truth depth (the upper bound; default).
    #[default]
    GroundTruth,
    /// DepthColNet's prediction from the RGB frame (`nav.depth_weights`); see
    /// [`crate::perception::Perception`].
    Model,
}

/// `[nav]`: navigation target, observation and forward gate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NavConfig {
    /// Target algorithm: `depth_quantile` (paper) or `dark_lumen` (L-PPO).
    pub target: TargetMethod,
    /// Number of depth-quantile levels `L`, in [2, 1000]; the paper uses 20.
    pub levels: usize,
    /// The level `k` whose contour gives the target, 1-based and counted from
    /// near (1) to far (`levels`), in [1, levels]; the paper uses 8.
    pub level: usize,
    /// Which pixels form the level's region: `enclosed` (default) or `band`.
    pub region: LevelRegion,
    /// Forward-motion gate: forward motion is allowed only while
    /// `‖target − centre‖ / half-diagonal < gate_threshold`, in (0, 1]; the
    /// paper uses 0.35.
    pub gate_threshold: f32,
    /// `true` (default): `Δ_norm = 2(t − c)/W − 1` exactly as the paper
    /// prints it; `false`: the centred offset `2(t − c)/W`. See
    /// [`observation::observation`].
    pub literal_paper_delta: bool,
    /// Dark-lumen heuristic: box-blur radius in pixels (window `2r+1`), in [0, 64].
    pub dark_blur_radius: usize,
    /// Dark-lumen heuristic: fraction of the darkest (blurred) pixels that may
    /// form the lumen blob, in (0, 1].
    pub dark_percentile: f32,
    /// Depth for the depth-quantile target: `ground_truth` (default) or
    /// `model` (the paper's pipeline: RGB → DepthColNet → depth → target).
    /// Part of the MDP (rewards and observations follow it), so part of the
    /// config a checkpoint must match.
    pub depth_source: DepthSource,
    /// DepthColNet weights for `depth_source = "model"`: our checkpoint or an
    /// imported safetensors file; relative to the config file's directory.
    pub depth_weights: Option<std::path::PathBuf>,
    /// Operand precision of DepthColNet's matrix products for `depth_source =
    /// "model"`: `f32` (default; the reference's numbers to ≈ 1e-5), `bf16`
    /// (bf16 operands, f32 accumulation — AMX tiles where the CPU has them),
    /// `int16` (12-bit activations × 10-bit weights, exact i32 sums — `vpmaddwd`
    /// on AVX2) or `int8` (8-bit activations and weights, exact i32 sums —
    /// `vpdpbusd` with AVX-512 VNNI, a portable kernel elsewhere); see
    /// [`crate::depth::engine`]. Omitted from the resolved config while `f32`.
    #[serde(skip_serializing_if = "is_f32")]
    pub depth_precision: Precision,
    /// Side (pixels) of the square map DepthColNet's DPT head runs at, ≥ 8;
    /// unset (default): the model's input side, as Depth Anything. Omitted
    /// from the resolved config while unset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth_head_size: Option<usize>,
}

impl NavConfig {
    /// Whether the navigation pipeline reads the RGB frame: the dark-lumen
    /// target does, and so does DepthColNet (`depth_source = "model"`); the
    /// depth-quantile target of ground-truth depth reads depth alone, so its
    /// frames may be rendered without colour
    /// ([`crate::sim::camera::Renderer::render_depth`]).
    pub fn reads_rgb(&self) -> bool {
        self.target == TargetMethod::DarkLumen || self.depth_source == DepthSource::Model
    }
}

fn is_f32(p: &Precision) -> bool {
    *p == Precision::F32
}

impl Default for NavConfig {
    fn default() -> Self {
        Self {
            target: TargetMethod::DepthQuantile,
            levels: 20,
            level: 8,
            region: LevelRegion::Enclosed,
            gate_threshold: 0.35,
            literal_paper_delta: true,
            dark_blur_radius: 2,
            dark_percentile: 0.05,
            depth_source: DepthSource::GroundTruth,
            depth_weights: None,
            depth_precision: Precision::F32,
            depth_head_size: None,
        }
    }
}

impl NavConfig {
    /// Checks every value against its documented range; returns
    /// `(dotted field, message)` of the first violation.
    pub fn validate(&self) -> Result<(), (String, String)> {
        check_count("nav.levels", self.levels, 2, 1000)?;
        check_count("nav.level", self.level, 1, self.levels)?;
        check_range("nav.gate_threshold", self.gate_threshold, 0.0, 1.0, false)?;
        check_count("nav.dark_blur_radius", self.dark_blur_radius, 0, 64)?;
        check_range("nav.dark_percentile", self.dark_percentile, 0.0, 1.0, false)?;
        if let Some(s) = self.depth_head_size {
            check_count("nav.depth_head_size", s, 8, 4096)?;
        }
        if self.depth_source == DepthSource::Model {
            if self.depth_weights.is_none() {
                return Err(("nav.depth_weights".into(), "is required when nav.depth_source = \"model\"".into()));
            }
            if self.target == TargetMethod::DarkLumen {
                return Err((
                    "nav.depth_source".into(),
                    "= \"model\" has no effect with nav.target = \"dark_lumen\" (the dark-lumen target reads only RGB)".into(),
                ));
            }
        }
        Ok(())
    }

    /// Makes a relative `depth_weights` path relative to `dir` (the config file's directory).
    pub fn resolve_paths(&mut self, dir: &std::path::Path) {
        if let Some(p) = self.depth_weights.as_mut().filter(|p| p.is_relative()) {
            *p = dir.join(&*p);
        }
    }
}

/// How a [`NavTarget`] was obtained: the regular path or which fallback.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetSource {
    /// Centroid of the configured depth level's region (regular path).
    DepthLevel,
    /// The configured band was empty (ties in depth); centroid of the nearest
    /// non-empty band farther away, `level` (1-based, near → far).
    DepthFartherLevel {
        /// The level actually used.
        level: u16,
    },
    /// All valid depths are equal (within a relative 1e-6): image centre.
    DepthConstant,
    /// Centroid of the darkest blob of the blurred luminance (regular path).
    DarkLumen,
    /// The blurred luminance is uniform (no darker region): image centre.
    DarkUniform,
    /// No valid (finite) pixel at all: image centre.
    NoValidPixels,
}

impl TargetSource {
    /// `true` when the target is the image centre because nothing usable was
    /// seen (constant, uniform or all-invalid input).
    pub fn is_centre_fallback(self) -> bool {
        matches!(self, TargetSource::DepthConstant | TargetSource::DarkUniform | TargetSource::NoValidPixels)
    }

    /// `true` for any fallback (anything but the regular path).
    pub fn is_fallback(self) -> bool {
        !matches!(self, TargetSource::DepthLevel | TargetSource::DarkLumen)
    }
}

/// The navigation target `(t_x, t_y)` in pixel coordinates of a
/// `width × height` image (x right, y down, pixel centres at `i + 0.5`, so
/// `0 ≤ x ≤ W`, `0 ≤ y ≤ H` and the image centre is `(W/2, H/2)`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NavTarget {
    /// `t_x` in pixels.
    pub x: f32,
    /// `t_y` in pixels.
    pub y: f32,
    /// Image width `W` in pixels.
    pub width: u32,
    /// Image height `H` in pixels.
    pub height: u32,
    /// How the target was obtained.
    pub source: TargetSource,
    /// Number of pixels ignored because their value was NaN or infinite.
    pub invalid_pixels: u32,
}

impl NavTarget {
    /// The target at the image centre `(W/2, H/2)` with the given source.
    pub fn centre(width: u32, height: u32, source: TargetSource, invalid_pixels: u32) -> Self {
        Self { x: width as f32 * 0.5, y: height as f32 * 0.5, width, height, source, invalid_pixels }
    }
}

/// Reusable scratch memory for target extraction (no allocation per frame
/// once warmed up). One per thread / env batch.
#[derive(Debug, Default, Clone)]
pub struct NavScratch {
    pub(crate) values: Vec<f32>,
    pub(crate) image: Vec<f32>,
    pub(crate) tmp: Vec<f32>,
    pub(crate) stack: Vec<u32>,
    pub(crate) mask: Vec<u8>,
}

impl NavScratch {
    /// Empty scratch; buffers grow on first use.
    pub fn new() -> Self {
        Self::default()
    }
}

/// The input frame of [`extract_target`]: whichever of depth / RGB the
/// pipeline has.
#[derive(Debug, Clone, Copy)]
pub struct TargetInput<'a> {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Row-major z-depth in mm (larger = farther), `width * height` values.
    pub depth: Option<&'a [f32]>,
    /// Row-major interleaved RGB8, `3 * width * height` bytes.
    pub rgb: Option<&'a [u8]>,
}

/// Why [`extract_target`] could not run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NavError {
    /// The configured method needs an input the frame does not carry.
    #[error("navigation target method `{method:?}` needs a {needs} image, which the frame does not carry")]
    MissingInput {
        /// The configured method.
        method: TargetMethod,
        /// `"depth"` or `"rgb"`.
        needs: &'static str,
    },
    /// A buffer's length does not match the image size.
    #[error("{what} buffer has {got} values, expected {expected} for a {width}×{height} image")]
    BadSize {
        /// Which buffer.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The expected length.
        expected: usize,
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
    },
    /// Zero width or height.
    #[error("image size {width}×{height} is empty")]
    EmptyImage {
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
    },
}

/// The navigation target of one frame by the configured method
/// (`cfg.target`): [`depth_quantile_target`] or [`dark_lumen_target`].
pub fn extract_target(cfg: &NavConfig, input: TargetInput<'_>, scratch: &mut NavScratch) -> Result<NavTarget, NavError> {
    let (w, h) = (input.width, input.height);
    if w == 0 || h == 0 {
        return Err(NavError::EmptyImage { width: w, height: h });
    }
    match cfg.target {
        TargetMethod::DepthQuantile => {
            let d = input.depth.ok_or(NavError::MissingInput { method: cfg.target, needs: "depth" })?;
            if d.len() != w * h {
                return Err(NavError::BadSize { what: "depth", got: d.len(), expected: w * h, width: w, height: h });
            }
            Ok(depth_quantile_target(d, w, h, cfg.levels, cfg.level, cfg.region, scratch))
        }
        TargetMethod::DarkLumen => {
            let rgb = input.rgb.ok_or(NavError::MissingInput { method: cfg.target, needs: "rgb" })?;
            if rgb.len() != 3 * w * h {
                return Err(NavError::BadSize { what: "rgb", got: rgb.len(), expected: 3 * w * h, width: w, height: h });
            }
            Ok(dark_lumen_target(rgb, w, h, cfg.dark_blur_radius, cfg.dark_percentile, scratch))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_is_valid_and_matches_paper() {
        let c = NavConfig::default();
        c.validate().unwrap();
        assert_eq!((c.levels, c.level, c.gate_threshold), (20, 8, 0.35));
    }

    #[test]
    fn model_depth_needs_weights_and_a_depth_target() {
        let c = NavConfig { depth_source: DepthSource::Model, ..NavConfig::default() };
        assert_eq!(c.validate().unwrap_err().0, "nav.depth_weights");
        let c = NavConfig { depth_weights: Some("w.safetensors".into()), target: TargetMethod::DarkLumen, ..c };
        assert_eq!(c.validate().unwrap_err().0, "nav.depth_source");
        let mut c = NavConfig { target: TargetMethod::DepthQuantile, ..c };
        c.validate().unwrap();
        c.resolve_paths(std::path::Path::new("/cfg"));
        assert_eq!(c.depth_weights.as_deref(), Some(std::path::Path::new("/cfg/w.safetensors")));
    }

    #[test]
    fn level_above_levels_is_rejected() {
        let c = NavConfig { level: 21, ..NavConfig::default() };
        let (field, msg) = c.validate().unwrap_err();
        assert_eq!(field, "nav.level");
        assert!(msg.contains("[1, 20]"), "{msg}");
        let c = NavConfig { gate_threshold: 0.0, ..NavConfig::default() };
        assert_eq!(c.validate().unwrap_err().0, "nav.gate_threshold");
    }

    #[test]
    fn config_round_trips_through_json() {
        let c = NavConfig { target: TargetMethod::DarkLumen, region: LevelRegion::Band, ..NavConfig::default() };
        let s = serde_json::to_string(&c).unwrap();
        assert!(s.contains("\"dark_lumen\"") && s.contains("\"band\""), "{s}");
        assert_eq!(serde_json::from_str::<NavConfig>(&s).unwrap(), c);
        assert!(serde_json::from_str::<NavConfig>("{\"lvl\": 3}").is_err());
        assert_eq!(serde_json::from_str::<NavConfig>("{}").unwrap(), NavConfig::default());
    }

    #[test]
    fn extract_target_reports_missing_and_misfit_inputs() {
        let mut s = NavScratch::new();
        let cfg = NavConfig::default();
        let e = extract_target(&cfg, TargetInput { width: 4, height: 4, depth: None, rgb: None }, &mut s).unwrap_err();
        assert!(matches!(e, NavError::MissingInput { needs: "depth", .. }), "{e}");
        let d = [1.0f32; 15];
        let e = extract_target(&cfg, TargetInput { width: 4, height: 4, depth: Some(&d), rgb: None }, &mut s).unwrap_err();
        assert!(e.to_string().contains("expected 16"), "{e}");
        let d = [1.0f32; 16];
        let t = extract_target(&cfg, TargetInput { width: 4, height: 4, depth: Some(&d), rgb: None }, &mut s).unwrap();
        assert_eq!(t.source, TargetSource::DepthConstant);
    }
}
