//! Rust-only loops the Python tests and benchmarks compare against.
//!
//! * [`reference_rollout`]: one [`NavTask`] stepped with [`NavTask::step`] in a
//!   plain loop — the domain's own trajectory, which a Python env must equal
//!   bit for bit for the same seed and actions.
//! * [`bench_rust_loop`]: the env's own stepping ([`Core::step`] on plain
//!   buffers) timed without Python, the baseline of the binding's overhead.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use colonav::config::ExperimentConfig;
use colonav::nav::{DepthSource, OBS_DIM};
use colonav::sim::colon::ColonModel;
use colonav::sim::world::wall_shape;
use colonav::task::NavTask;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{read_f32, to_numpy};
use crate::core::{Core, OwnedOutputs, one_line, termination_code};
use crate::errors::{action_error, config_error, core_error};

/// The trajectory of one [`NavTask`] of config `config_toml` whose resets
/// are drawn from task seed `seed`, under `actions` `[T, 3]`, stepped by
/// [`NavTask::step`] (episodes end and reset inside, as in training). Returns
/// a dict of arrays: `obs0` `[4]`; per step `obs` (after any reset) and
/// `final_obs` `[T, 4]`, `reward` `[T]` f64, `terms` `[T, 7]` (r_dis, r_dir,
/// r_succ, r_step, r_penalty, r_rate, total), `terminated`, `truncated`,
/// `termination` (code) `[T]`, `tip_contact`, `body_contacts` `[T]`; per
/// finished episode `episode_return`, `episode_length`. Ground-truth depth only.
#[pyfunction]
pub fn reference_rollout<'py>(py: Python<'py>, config_toml: &str, seed: u64, actions: &Bound<'_, PyAny>) -> PyResult<Bound<'py, PyDict>> {
    let cfg = ExperimentConfig::from_toml_str(config_toml, Path::new("config")).map_err(|e| config_error(py, e.to_string()))?;
    if cfg.nav.depth_source != DepthSource::GroundTruth {
        return Err(config_error(py, "reference_rollout: ground-truth depth only (nav.depth_source)".into()));
    }
    let (flat, shape) = read_f32(actions)?;
    if shape.len() != 2 || shape[1] != 3 {
        return Err(action_error(py, format!("reference_rollout: actions must be [T, 3], got {shape:?}")));
    }
    let acts: Vec<[f32; 3]> = flat.chunks_exact(3).map(|r| [r[0], r[1], r[2]]).collect();
    let t = acts.len();
    let model = Arc::new(ColonModel::from_config(&cfg.colon, Path::new("")).map_err(|e| config_error(py, one_line(&e)))?);
    let wall = wall_shape(&model).map_err(|e| config_error(py, one_line(&e)))?;
    let mut task = NavTask::new(&cfg, model, wall, seed, true).map_err(|e| config_error(py, one_line(&e)))?;
    let obs0 = task.observation().to_vec();
    let (mut obs, mut final_obs, mut terms) = (Vec::with_capacity(t * OBS_DIM), Vec::with_capacity(t * OBS_DIM), Vec::with_capacity(t * 7));
    let (mut reward, mut terminated, mut truncated, mut code) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut tip, mut body, mut ep_ret, mut ep_len) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for a in &acts {
        let s = task.step(*a).map_err(|e| config_error(py, one_line(&e)))?;
        obs.extend_from_slice(&task.observation());
        final_obs.extend_from_slice(&s.final_obs);
        let r = s.reward;
        terms.extend_from_slice(&[r.dis, r.dir, r.succ, r.step, r.penalty, r.action_rate, r.total]);
        reward.push(r.total as f64);
        let trunc = s.termination.is_some_and(|x| task.bootstraps(x));
        truncated.push(trunc);
        terminated.push(s.termination.is_some() && !trunc);
        code.push(termination_code(s.termination));
        let env = task.last_env_step().expect("stepped");
        tip.push(env.robot.tip_contact);
        body.push(env.robot.body_contacts as i32);
        if let Some(ep) = s.episode {
            ep_ret.push(ep.episode_return);
            ep_len.push(ep.length as i64);
        }
    }
    let d = PyDict::new(py);
    d.set_item("obs0", to_numpy(py, &obs0, "float32", &[OBS_DIM])?)?;
    d.set_item("obs", to_numpy(py, &obs, "float32", &[t, OBS_DIM])?)?;
    d.set_item("final_obs", to_numpy(py, &final_obs, "float32", &[t, OBS_DIM])?)?;
    d.set_item("terms", to_numpy(py, &terms, "float32", &[t, 7])?)?;
    d.set_item("reward", to_numpy(py, &reward, "float64", &[t])?)?;
    d.set_item("terminated", to_numpy(py, &terminated, "bool", &[t])?)?;
    d.set_item("truncated", to_numpy(py, &truncated, "bool", &[t])?)?;
    d.set_item("termination", to_numpy(py, &code, "int32", &[t])?)?;
    d.set_item("tip_contact", to_numpy(py, &tip, "bool", &[t])?)?;
    d.set_item("body_contacts", to_numpy(py, &body, "int32", &[t])?)?;
    d.set_item("episode_return", to_numpy(py, &ep_ret, "float64", &[ep_ret.len()])?)?;
    d.set_item("episode_length", to_numpy(py, &ep_len, "int64", &[ep_len.len()])?)?;
    Ok(d)
}

/// Seconds the env's own stepping takes for `actions` `[T, n, 3]` — `n`
/// envs of `config_toml` on `threads` worker threads, each step checking
/// the actions and writing every output as `Batch.step` does, but into Rust
/// buffers and without Python. `frames`: also copy the frames (image
/// observations). The GIL is released while it runs.
#[pyfunction]
#[pyo3(signature = (config_toml, actions, threads, frames=false))]
pub fn bench_rust_loop(py: Python<'_>, config_toml: &str, actions: &Bound<'_, PyAny>, threads: usize, frames: bool) -> PyResult<f64> {
    let cfg = ExperimentConfig::from_toml_str(config_toml, Path::new("config")).map_err(|e| config_error(py, e.to_string()))?;
    let (flat, shape) = read_f32(actions)?;
    let &[t, n, 3] = &shape[..] else {
        return Err(action_error(py, format!("bench_rust_loop: actions must be [T, n, 3], got {shape:?}")));
    };
    let (w, h) = (cfg.camera.width as usize, cfg.camera.height as usize);
    let run = move || -> Result<f64, crate::core::CoreError> {
        let mut core = Core::new(cfg, n, threads)?;
        let mut bufs = OwnedOutputs::new(n, w, h, frames);
        let mut out = bufs.outputs();
        let start = Instant::now();
        for step in flat.chunks_exact(3 * n).take(t) {
            let acts = core.check_actions(step)?;
            core.step(&acts, &mut out)?;
        }
        Ok(start.elapsed().as_secs_f64())
    };
    py.detach(run).map_err(|e| core_error(py, e))
}
