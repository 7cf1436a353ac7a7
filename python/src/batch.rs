//! `colonav._colonav.Batch`: a [`Core`] owned by Python, with the numpy
//! arrays it writes into.
//!
//! The arrays are allocated once (by numpy), when the batch is built, and
//! owned by it ([`OutArray`]); [`Batch::step`] releases the GIL and lets the
//! core (and its worker threads) write every env's row in place. The Python layer
//! (`colonav.vector`, `colonav.env`) reads them — copies by default, as
//! gymnasium's vector envs return (`copy=True`), or the arrays themselves.

use std::path::Path;
use std::sync::Mutex;

use colonav::config::ExperimentConfig;
use colonav::nav::{DepthSource, OBS_DIM};
use pyo3::prelude::*;

use crate::arrays::{OutArray, read_f32};
use crate::core::{Core, EPISODE, FrameOutputs, Outputs, STEP_F32, STEP_I32};
use crate::errors::{action_error, config_error, core_error};

/// A batch of envs stepped together in Rust; see the module docs.
#[pyclass(module = "colonav._colonav", name = "Batch")]
pub struct Batch {
    core: Mutex<Core>,
    config_toml: String,
    width: usize,
    height: usize,
    obs: OutArray<f32>,
    final_obs: OutArray<f32>,
    frames: Option<Frames>,
    reward: OutArray<f64>,
    terminated: OutArray<u8>,
    truncated: OutArray<u8>,
    step_f32: OutArray<f32>,
    step_i32: OutArray<i32>,
    episode: OutArray<f64>,
}

/// The frame arrays: RGB8 `[n, H, W, 3]`, depth in mm `[n, H, W, 1]`.
struct Frames {
    rgb: OutArray<u8>,
    depth: OutArray<f32>,
    final_rgb: OutArray<u8>,
    final_depth: OutArray<f32>,
}

#[pymethods]
impl Batch {
    /// `num_envs` envs of the resolved config `config_toml` (from
    /// `resolve_config`), env `i` seeded `derive_seed(seed, "env", i)`;
    /// `frames`: keep RGB and depth frames (image observations, rendering);
    /// `threads`: worker threads for ground-truth steps.
    #[new]
    #[pyo3(signature = (config_toml, num_envs, frames, threads))]
    fn new(py: Python<'_>, config_toml: &str, num_envs: usize, frames: bool, threads: usize) -> PyResult<Self> {
        let cfg = ExperimentConfig::from_toml_str(config_toml, Path::new("config")).map_err(|e| config_error(py, e.to_string()))?;
        let (w, h) = (cfg.camera.width as usize, cfg.camera.height as usize);
        let core = py.detach(|| Core::new(cfg, num_envs, threads)).map_err(|e| core_error(py, e))?;
        let n = num_envs;
        let frames = if frames {
            Some(Frames {
                rgb: OutArray::new(py, &[n, h, w, 3], "uint8", None)?,
                depth: OutArray::new(py, &[n, h, w, 1], "float32", None)?,
                final_rgb: OutArray::new(py, &[n, h, w, 3], "uint8", None)?,
                final_depth: OutArray::new(py, &[n, h, w, 1], "float32", None)?,
            })
        } else {
            None
        };
        let mut b = Self {
            core: Mutex::new(core),
            config_toml: config_toml.to_string(),
            width: w,
            height: h,
            obs: OutArray::new(py, &[n, OBS_DIM], "float32", None)?,
            final_obs: OutArray::new(py, &[n, OBS_DIM], "float32", None)?,
            frames,
            reward: OutArray::new(py, &[n], "float64", None)?,
            terminated: OutArray::new(py, &[n], "uint8", Some("bool"))?,
            truncated: OutArray::new(py, &[n], "uint8", Some("bool"))?,
            step_f32: OutArray::new(py, &[n, STEP_F32.len()], "float32", None)?,
            step_i32: OutArray::new(py, &[n, STEP_I32.len()], "int32", None)?,
            episode: OutArray::new(py, &[n, EPISODE.len()], "float64", None)?,
        };
        b.episode.slice().fill(f64::NAN);
        b.reset(py, vec![None; n])?;
        Ok(b)
    }

    /// Starts a new episode in every env: `seeds[i]` a task seed (rebuilds
    /// env `i`'s reset stream) or `None` (its next start, kept if it has not
    /// stepped since); fills `obs` (and the frames).
    fn reset(&mut self, py: Python<'_>, seeds: Vec<Option<u64>>) -> PyResult<()> {
        let n = self.core.get_mut().expect("not poisoned").len();
        if seeds.len() != n {
            return Err(config_error(py, format!("reset: {} seeds for {n} envs", seeds.len())));
        }
        self.with_outputs(py, |core, out| core.reset(&seeds, out))?.map_err(|e| core_error(py, e))
    }

    /// Steps every env with `actions` `[n, 3]` (a float32 buffer, e.g. a numpy
    /// array; `[3]` for one env); returns the
    /// number of episodes that ended. The GIL is released meanwhile.
    fn step(&mut self, py: Python<'_>, actions: &Bound<'_, PyAny>) -> PyResult<usize> {
        let n = self.core.get_mut().expect("not poisoned").len();
        let (flat, shape) = read_f32(actions)?;
        if shape != [n, 3] && !(n == 1 && shape == [3]) {
            let want = if n == 1 { "(3,)".to_string() } else { format!("({n}, 3)") };
            return Err(action_error(
                py,
                format!("action shape {} does not fit: expected {want} (pitch, yaw, axial per env)", shape_text(&shape)),
            ));
        }
        let acts = self.core.get_mut().expect("not poisoned").check_actions(&flat).map_err(|e| core_error(py, e))?;
        self.with_outputs(py, |core, out| core.step(&acts, out))?.map_err(|e| core_error(py, e))
    }

    /// The resolved config (TOML) the envs run.
    #[getter]
    fn config_toml(&self) -> &str {
        &self.config_toml
    }

    /// Number of envs.
    #[getter]
    fn num_envs(&mut self) -> usize {
        self.core.get_mut().expect("not poisoned").len()
    }

    /// Frame width, pixels.
    #[getter]
    fn width(&self) -> usize {
        self.width
    }

    /// Frame height, pixels.
    #[getter]
    fn height(&self) -> usize {
        self.height
    }

    /// Far clipping distance (the depth of pixels that see no wall), mm.
    #[getter]
    fn far_mm(&mut self) -> f32 {
        self.core.get_mut().expect("not poisoned").config().camera.far_mm
    }

    /// `nav.literal_paper_delta`: the observation's `Δ` is in [−2, 0] (else [−1, 1]).
    #[getter]
    fn literal_paper_delta(&mut self) -> bool {
        self.core.get_mut().expect("not poisoned").config().nav.literal_paper_delta
    }

    /// `nav.depth_source`: `ground_truth` or `model`.
    #[getter]
    fn depth_source(&mut self) -> &'static str {
        match self.core.get_mut().expect("not poisoned").config().nav.depth_source {
            DepthSource::GroundTruth => "ground_truth",
            DepthSource::Model => "model",
        }
    }

    /// The colon model's name.
    #[getter]
    fn colon_name(&mut self) -> String {
        self.core.get_mut().expect("not poisoned").model().name.clone()
    }

    /// The colon's centerline length `L_c`, mm.
    #[getter]
    fn colon_length_mm(&mut self) -> f32 {
        self.core.get_mut().expect("not poisoned").model().length()
    }

    /// Observations `[n, 4]` float32.
    #[getter]
    fn obs<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.obs.array(py)
    }

    /// Observations of the states reached by the last step, before any reset `[n, 4]`.
    #[getter]
    fn final_obs<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.final_obs.array(py)
    }

    /// Current RGB8 frames `[n, H, W, 3]` (None without frames).
    #[getter]
    fn rgb<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyAny>> {
        self.frames.as_ref().map(|f| f.rgb.array(py))
    }

    /// Current ground-truth depth, mm `[n, H, W, 1]` (None without frames).
    #[getter]
    fn depth<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyAny>> {
        self.frames.as_ref().map(|f| f.depth.array(py))
    }

    /// RGB8 frames of the states the last step reached `[n, H, W, 3]`.
    #[getter]
    fn final_rgb<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyAny>> {
        self.frames.as_ref().map(|f| f.final_rgb.array(py))
    }

    /// Depth of the states the last step reached, mm `[n, H, W, 1]`.
    #[getter]
    fn final_depth<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyAny>> {
        self.frames.as_ref().map(|f| f.final_depth.array(py))
    }

    /// Rewards `r_t` `[n]` float64.
    #[getter]
    fn reward<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.reward.array(py)
    }

    /// Terminated flags `[n]` bool.
    #[getter]
    fn terminated<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.terminated.array(py)
    }

    /// Truncated flags `[n]` bool.
    #[getter]
    fn truncated<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.truncated.array(py)
    }

    /// Per-step float32 infos `[n, len(STEP_F32)]`.
    #[getter]
    fn step_f32<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.step_f32.array(py)
    }

    /// Per-step int32 infos `[n, len(STEP_I32)]`.
    #[getter]
    fn step_i32<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.step_i32.array(py)
    }

    /// Metrics of the episodes the last step ended `[n, len(EPISODE)]` float64.
    #[getter]
    fn episode<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.episode.array(py)
    }
}

impl Batch {
    /// Releases the GIL and runs `f` on the core and the output arrays' memory.
    fn with_outputs<R: Send>(&mut self, py: Python<'_>, f: impl FnOnce(&mut Core, &mut Outputs<'_>) -> R + Send) -> PyResult<R> {
        let frames = self.frames.as_mut().map(|f| FrameOutputs {
            rgb: f.rgb.slice(),
            depth: f.depth.slice(),
            final_rgb: f.final_rgb.slice(),
            final_depth: f.final_depth.slice(),
        });
        let mut out = Outputs {
            obs: self.obs.slice(),
            final_obs: self.final_obs.slice(),
            frames,
            reward: self.reward.slice(),
            terminated: self.terminated.slice(),
            truncated: self.truncated.slice(),
            step_f32: self.step_f32.slice(),
            step_i32: self.step_i32.slice(),
            episode: self.episode.slice(),
        };
        let core = self.core.get_mut().expect("not poisoned");
        Ok(py.detach(move || f(core, &mut out)))
    }
}

/// `(a, b)` for a numpy shape.
fn shape_text(shape: &[usize]) -> String {
    match shape {
        [a] => format!("({a},)"),
        s => format!("({})", s.iter().map(usize::to_string).collect::<Vec<_>>().join(", ")),
    }
}
