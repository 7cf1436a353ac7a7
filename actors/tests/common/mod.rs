//! Helpers shared by the runtime's integration tests.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

/// The Python packages the tests read our files with (PyPI): the reference
/// MCAP reader and TensorBoard's `EventAccumulator`.
pub const PY_PACKAGES: &[&str] = &["mcap==1.*", "tensorboard==2.*"];

/// A Python with [`PY_PACKAGES`], in a venv under `target/` (created by the
/// first test that needs it, once per test binary), or why not.
pub fn python_tools() -> Result<PathBuf, String> {
    static LOCK: Mutex<()> = Mutex::new(());
    let _guard = LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/py-tools");
    let py = venv.join("bin/python");
    let has = |py: &Path| {
        Command::new(py)
            .args(["-c", "import mcap.reader, tensorboard.backend.event_processing.event_accumulator"])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if has(&py) {
        return Ok(py);
    }
    if !py.exists() {
        let o = Command::new("python3").args(["-m", "venv", venv.to_str().unwrap()]).output().map_err(|e| format!("no python3: {e}"))?;
        if !o.status.success() {
            return Err(format!("python3 -m venv failed: {}", String::from_utf8_lossy(&o.stderr)));
        }
    }
    let o = Command::new(&py).args(["-m", "pip", "install", "--quiet"]).args(PY_PACKAGES).output().map_err(|e| e.to_string())?;
    if !o.status.success() || !has(&py) {
        return Err(format!("pip install {PY_PACKAGES:?} failed: {}", String::from_utf8_lossy(&o.stderr)));
    }
    Ok(py)
}

/// A test script next to the tests.
pub fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join(name)
}

/// Runs a test script with the tools' Python; panics with its output on failure.
pub fn run_py(py: &Path, name: &str, args: &[&str]) -> String {
    let o = Command::new(py).arg(script(name)).args(args).output().unwrap();
    assert!(o.status.success(), "{name} {args:?}: {}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}
