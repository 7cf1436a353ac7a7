//! From the Python arguments `(model, config, overrides)` to one validated
//! [`ExperimentConfig`], with the CLI's error messages.
//!
//! 1. `config` (a TOML file) is loaded by [`ExperimentConfig::load`], as
//!    `colonav train CONFIG` loads it: the same checks, the same one-line
//!    errors naming the file and field, relative paths against the file's
//!    directory.
//! 2. `overrides` (a nested dict, the TOML tables as dicts) are merged into
//!    that config's resolved TOML and the result is parsed and validated
//!    again; errors name the field and the source `overrides`; relative paths
//!    in it are relative to the working directory.
//! 3. `model` selects a built-in colon (`c0`, `c1`, `c2`, as the CLI's
//!    `--model`, dropping any procedural or mesh colon of the config) or, for
//!    a path ending in `.obj`, `.stl` or `.ply`, imports that mesh in mm with
//!    the defaults of `[colon.mesh]` (other units and options: give
//!    `colon.mesh` in `overrides`).

use std::path::{Path, PathBuf};

use colonav::config::{ColonModelName, ConfigError, ExperimentConfig, MeshColon};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

/// Source label of errors in `overrides` (the file name of a [`ConfigError`]).
pub const OVERRIDES: &str = "overrides";

/// Why the arguments do not give a usable config: one line, as the CLI prints it (without `error: `).
#[derive(Debug)]
pub struct ArgError(pub String);

impl From<ConfigError> for ArgError {
    fn from(e: ConfigError) -> Self {
        ArgError(e.to_string())
    }
}

/// The config of `(model, config, overrides)`; see the module docs.
pub fn resolve(model: Option<&str>, config: Option<&Path>, overrides: Option<toml::Table>) -> Result<ExperimentConfig, ArgError> {
    let mut cfg = match config {
        Some(p) => ExperimentConfig::load(p)?,
        None => ExperimentConfig::default(),
    };
    if let Some(ov) = overrides {
        let mut table: toml::Table = cfg.to_toml_string().parse().expect("a resolved config is valid TOML");
        merge(&mut table, ov);
        let text = toml::to_string(&table).map_err(|e| ArgError(format!("{OVERRIDES}: {e}")))?;
        cfg = ExperimentConfig::from_toml_str(&text, Path::new(OVERRIDES))?;
        let cwd = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."));
        cfg.colon.resolve_paths(&cwd);
        cfg.nav.resolve_paths(&cwd);
    }
    if let Some(m) = model {
        select_model(&mut cfg, m)?;
    }
    Ok(cfg)
}

/// Applies the `model` argument: a built-in name or a mesh file.
fn select_model(cfg: &mut ExperimentConfig, model: &str) -> Result<(), ArgError> {
    let path = Path::new(model);
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    if matches!(ext.as_str(), "obj" | "stl" | "ply") {
        let path = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
        cfg.colon.model = None;
        cfg.colon.procedural = None;
        cfg.colon.mesh = Some(MeshColon::new(path));
    } else {
        let name: ColonModelName = model.parse().map_err(ArgError)?;
        cfg.colon.set_builtin(name);
    }
    cfg.validate().map_err(|(field, msg)| ArgError(format!("model `{model}`: field `{field}`: {msg}")))
}

/// Deep merge: tables merge key by key, any other value replaces.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// A Python dict of overrides as a TOML table (keys may be dotted paths'
/// parts only as nested dicts: `{"camera": {"width": 32}}`).
pub fn table_of(dict: &Bound<'_, PyDict>) -> Result<toml::Table, ArgError> {
    let mut t = toml::Table::new();
    for (k, v) in dict.iter() {
        let key: String = k.extract().map_err(|_| ArgError(format!("{OVERRIDES}: key {k} is not a string")))?;
        t.insert(key.clone(), value_of(&v, &key)?);
    }
    Ok(t)
}

/// One Python value as TOML: dict, list/tuple, bool, int, float, str or path-like.
fn value_of(v: &Bound<'_, PyAny>, field: &str) -> Result<toml::Value, ArgError> {
    let bad = |what: String| ArgError(format!("{OVERRIDES}: field `{field}`: {what}"));
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, x) in d.iter() {
            let key: String = k.extract().map_err(|_| bad(format!("key {k} is not a string")))?;
            let sub = format!("{field}.{key}");
            t.insert(key, value_of(&x, &sub)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract().expect("a bool")));
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v.extract().map_err(|_| bad(format!("{v} does not fit a 64-bit integer")))?;
        return Ok(toml::Value::Integer(i));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract().expect("a float")));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract().expect("a str")));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items = v.try_iter().map_err(|e| bad(e.to_string()))?;
        let mut out = Vec::new();
        for (i, x) in items.enumerate() {
            let x = x.map_err(|e| bad(e.to_string()))?;
            out.push(value_of(&x, &format!("{field}[{i}]"))?);
        }
        return Ok(toml::Value::Array(out));
    }
    // Path-like (os.PathLike), then numpy scalars (`__index__` / `__float__`).
    let py = v.py();
    if let Ok(p) = py.import("os").and_then(|os| os.call_method1("fspath", (v,))) {
        if let Ok(s) = p.extract::<String>() {
            return Ok(toml::Value::String(s));
        }
    }
    if let Ok(i) = v.call_method0("__index__").and_then(|i| i.extract::<i64>()) {
        return Ok(toml::Value::Integer(i));
    }
    if let Ok(f) = v.call_method0("__float__").and_then(|f| f.extract::<f64>()) {
        return Ok(toml::Value::Float(f));
    }
    let ty = v.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into());
    Err(bad(format!("a value of type {ty} is not a TOML value (give a dict, list, bool, int, float or str)")))
}
