//! `colonav._colonav`: the Rust core of the Python package `colonav` — a
//! thin layer over the domain's [`colonav::task::NavTask`] and
//! [`colonav::task::BatchStepper`]. The gymnasium `Env` / `VectorEnv` and the
//! Stable-Baselines3 adapter are Python (`python/colonav/`) on top of
//! [`batch::Batch`].

mod arrays;
mod batch;
mod config;
mod core;
mod errors;
mod reference;

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The resolved config (TOML text) of `model` (a built-in name or a mesh
/// file), `config` (a TOML file) and `overrides` (a nested dict); see
/// `config.rs`. Raises `colonav.ConfigError` with the CLI's one-line message.
#[pyfunction]
#[pyo3(signature = (model=None, config=None, overrides=None))]
fn resolve_config(py: Python<'_>, model: Option<&str>, config: Option<PathBuf>, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<String> {
    let table = overrides.map(config::table_of).transpose().map_err(|e| errors::config_error(py, e.0))?;
    let cfg = config::resolve(model, config.as_deref(), table).map_err(|e| errors::config_error(py, e.0))?;
    Ok(cfg.to_toml_string())
}

/// `derive_seed(seed, tag, index)`: the seed of stream `tag`/`index` derived
/// from a master seed (FNV-1a), as the trainer derives env `i`'s task seed
/// (`"env"`, `i`).
#[pyfunction]
fn derive_seed(seed: u64, tag: &str, index: u64) -> u64 {
    colonav::train::derive_seed(seed, tag, index)
}

#[pymodule]
fn _colonav(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<batch::Batch>()?;
    m.add_function(wrap_pyfunction!(resolve_config, m)?)?;
    m.add_function(wrap_pyfunction!(derive_seed, m)?)?;
    m.add_function(wrap_pyfunction!(reference::reference_rollout, m)?)?;
    m.add_function(wrap_pyfunction!(reference::bench_rust_loop, m)?)?;
    m.add("STEP_F32", core::STEP_F32.to_vec())?;
    m.add("STEP_I32", core::STEP_I32.to_vec())?;
    m.add("EPISODE", core::EPISODE.to_vec())?;
    m.add("TERMINATIONS", core::TERMINATIONS.to_vec())?;
    m.add("OBS_DIM", colonav::nav::OBS_DIM)?;
    Ok(())
}
