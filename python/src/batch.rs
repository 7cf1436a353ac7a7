//! `colonav._colonav.Batch`: a [`Core`] owned by Python, with the numpy
//! arrays it writes into.
//!
//! The arrays are allocated once, when the batch is built, and owned by it;
//! [`Batch::step`] borrows them, releases the GIL and lets the core (and its
//! worker threads) write every env's row in place. The Python layer
//! (`colonav.vector`, `colonav.env`) reads them — copies by default, as
//! gymnasium's vector envs return (`copy=True`), or the arrays themselves.

use std::path::Path;
use std::sync::Mutex;

use colonav::config::ExperimentConfig;
use colonav::nav::{DepthSource, OBS_DIM};
use numpy::{PyArray1, PyArray2, PyArray4, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::core::{Core, EPISODE, FrameOutputs, Outputs, STEP_F32, STEP_I32};
use crate::errors::{action_error, config_error, core_error};

/// A batch of envs stepped together in Rust; see the module docs.
#[pyclass(module = "colonav._colonav", name = "Batch")]
pub struct Batch {
    core: Mutex<Core>,
    config_toml: String,
    width: usize,
    height: usize,
    obs: Py<PyArray2<f32>>,
    final_obs: Py<PyArray2<f32>>,
    frames: Option<Frames>,
    reward: Py<PyArray1<f64>>,
    terminated: Py<PyArray1<bool>>,
    truncated: Py<PyArray1<bool>>,
    step_f32: Py<PyArray2<f32>>,
    step_i32: Py<PyArray2<i32>>,
    episode: Py<PyArray2<f64>>,
}

/// The frame arrays: RGB8 `[n, H, W, 3]`, depth in mm `[n, H, W, 1]`.
struct Frames {
    rgb: Py<PyArray4<u8>>,
    depth: Py<PyArray4<f32>>,
    final_rgb: Py<PyArray4<u8>>,
    final_depth: Py<PyArray4<f32>>,
}

/// A mutable slice of a borrowed numpy array (always C-contiguous here).
macro_rules! slice_of {
    ($guard:expr) => {
        $guard.as_slice_mut().map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?
    };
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
        let frames = frames.then(|| Frames {
            rgb: PyArray4::zeros(py, [n, h, w, 3], false).unbind(),
            depth: PyArray4::zeros(py, [n, h, w, 1], false).unbind(),
            final_rgb: PyArray4::zeros(py, [n, h, w, 3], false).unbind(),
            final_depth: PyArray4::zeros(py, [n, h, w, 1], false).unbind(),
        });
        let mut b = Self {
            core: Mutex::new(core),
            config_toml: config_toml.to_string(),
            width: w,
            height: h,
            obs: PyArray2::zeros(py, [n, OBS_DIM], false).unbind(),
            final_obs: PyArray2::zeros(py, [n, OBS_DIM], false).unbind(),
            frames,
            reward: PyArray1::zeros(py, n, false).unbind(),
            terminated: PyArray1::zeros(py, n, false).unbind(),
            truncated: PyArray1::zeros(py, n, false).unbind(),
            step_f32: PyArray2::zeros(py, [n, STEP_F32.len()], false).unbind(),
            step_i32: PyArray2::zeros(py, [n, STEP_I32.len()], false).unbind(),
            episode: PyArray2::from_vec2(py, &vec![vec![f64::NAN; EPISODE.len()]; n]).expect("rows of one length").unbind(),
        };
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

    /// Steps every env with `actions` `[n, 3]` float32 (`[3]` for one env); returns the
    /// number of episodes that ended. The GIL is released meanwhile.
    fn step(&mut self, py: Python<'_>, actions: PyReadonlyArrayDyn<'_, f32>) -> PyResult<usize> {
        let n = self.core.get_mut().expect("not poisoned").len();
        let shape = actions.shape();
        if shape != [n, 3] && !(n == 1 && shape == [3]) {
            let want = if n == 1 { "(3,)".to_string() } else { format!("({n}, 3)") };
            return Err(action_error(
                py,
                format!("action shape {} does not fit: expected {want} (pitch, yaw, axial per env)", shape_text(shape)),
            ));
        }
        let flat: Vec<f32> = match actions.as_slice() {
            Ok(s) => s.to_vec(),
            Err(_) => actions.as_array().iter().copied().collect(),
        };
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
    fn obs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        self.obs.bind(py).clone()
    }

    /// Observations of the states reached by the last step, before any reset `[n, 4]`.
    #[getter]
    fn final_obs<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        self.final_obs.bind(py).clone()
    }

    /// Current RGB8 frames `[n, H, W, 3]` (None without frames).
    #[getter]
    fn rgb<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray4<u8>>> {
        self.frames.as_ref().map(|f| f.rgb.bind(py).clone())
    }

    /// Current ground-truth depth, mm `[n, H, W, 1]` (None without frames).
    #[getter]
    fn depth<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray4<f32>>> {
        self.frames.as_ref().map(|f| f.depth.bind(py).clone())
    }

    /// RGB8 frames of the states the last step reached `[n, H, W, 3]`.
    #[getter]
    fn final_rgb<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray4<u8>>> {
        self.frames.as_ref().map(|f| f.final_rgb.bind(py).clone())
    }

    /// Depth of the states the last step reached, mm `[n, H, W, 1]`.
    #[getter]
    fn final_depth<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray4<f32>>> {
        self.frames.as_ref().map(|f| f.final_depth.bind(py).clone())
    }

    /// Rewards `r_t` `[n]` float64.
    #[getter]
    fn reward<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.reward.bind(py).clone()
    }

    /// Terminated flags `[n]`.
    #[getter]
    fn terminated<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        self.terminated.bind(py).clone()
    }

    /// Truncated flags `[n]`.
    #[getter]
    fn truncated<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        self.truncated.bind(py).clone()
    }

    /// Per-step float32 infos `[n, len(STEP_F32)]`.
    #[getter]
    fn step_f32<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f32>> {
        self.step_f32.bind(py).clone()
    }

    /// Per-step int32 infos `[n, len(STEP_I32)]`.
    #[getter]
    fn step_i32<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i32>> {
        self.step_i32.bind(py).clone()
    }

    /// Metrics of the episodes the last step ended `[n, len(EPISODE)]` float64.
    #[getter]
    fn episode<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.episode.bind(py).clone()
    }
}

impl Batch {
    /// Borrows every output array, releases the GIL and runs `f` on the core
    /// and the arrays' memory.
    fn with_outputs<R: Send>(&mut self, py: Python<'_>, f: impl FnOnce(&mut Core, &mut Outputs<'_>) -> R + Send) -> PyResult<R> {
        let busy = |e: numpy::BorrowError| pyo3::exceptions::PyRuntimeError::new_err(format!("env outputs are in use: {e}"));
        let mut obs = self.obs.bind(py).try_readwrite().map_err(busy)?;
        let mut final_obs = self.final_obs.bind(py).try_readwrite().map_err(busy)?;
        let mut reward = self.reward.bind(py).try_readwrite().map_err(busy)?;
        let mut terminated = self.terminated.bind(py).try_readwrite().map_err(busy)?;
        let mut truncated = self.truncated.bind(py).try_readwrite().map_err(busy)?;
        let mut step_f32 = self.step_f32.bind(py).try_readwrite().map_err(busy)?;
        let mut step_i32 = self.step_i32.bind(py).try_readwrite().map_err(busy)?;
        let mut episode = self.episode.bind(py).try_readwrite().map_err(busy)?;
        let mut frame_guards = match &self.frames {
            Some(f) => Some((
                f.rgb.bind(py).try_readwrite().map_err(busy)?,
                f.depth.bind(py).try_readwrite().map_err(busy)?,
                f.final_rgb.bind(py).try_readwrite().map_err(busy)?,
                f.final_depth.bind(py).try_readwrite().map_err(busy)?,
            )),
            None => None,
        };
        let frames = match &mut frame_guards {
            Some((rgb, depth, final_rgb, final_depth)) => Some(FrameOutputs {
                rgb: slice_of!(rgb),
                depth: slice_of!(depth),
                final_rgb: slice_of!(final_rgb),
                final_depth: slice_of!(final_depth),
            }),
            None => None,
        };
        let mut out = Outputs {
            obs: slice_of!(obs),
            final_obs: slice_of!(final_obs),
            frames,
            reward: slice_of!(reward),
            terminated: slice_of!(terminated),
            truncated: slice_of!(truncated),
            step_f32: slice_of!(step_f32),
            step_i32: slice_of!(step_i32),
            episode: slice_of!(episode),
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
