//! Errors as Python exceptions of `colonav.errors` (defined in Python, so
//! that `ConfigError` and `ActionError` are also `ValueError`s and
//! `SimulationError` a `RuntimeError`); the message is the one line the CLI
//! prints after `error: `.

use pyo3::prelude::*;

use crate::core::CoreError;

/// An instance of `colonav.errors.<class>` with `msg`.
fn raise(py: Python<'_>, class: &str, msg: String) -> PyErr {
    match py.import("colonav.errors").and_then(|m| m.getattr(class)).and_then(|c| c.call1((msg.clone(),))) {
        Ok(e) => PyErr::from_value(e),
        // The package is always there when the extension is imported through it.
        Err(_) => pyo3::exceptions::PyValueError::new_err(msg),
    }
}

/// `colonav.ConfigError`: the config, colon model or depth weights are unusable.
pub fn config_error(py: Python<'_>, msg: String) -> PyErr {
    raise(py, "ConfigError", msg)
}

/// `colonav.ActionError`: an action of the wrong shape or not a finite number.
pub fn action_error(py: Python<'_>, msg: String) -> PyErr {
    raise(py, "ActionError", msg)
}

/// The exception of a [`CoreError`].
pub fn core_error(py: Python<'_>, e: CoreError) -> PyErr {
    match e {
        CoreError::Config(m) => raise(py, "ConfigError", m),
        CoreError::Action(m) => raise(py, "ActionError", m),
        CoreError::Simulation(m) => raise(py, "SimulationError", m),
    }
}
