//! Runs the Python package's tests (`python/tests/*.py`, pytest) on the
//! extension module that this same `cargo test` invocation built:
//!
//! 1. stages the package — `python/colonav/*.py` and the cdylib as
//!    `colonav/_colonav.abi3.so` — in `target/<profile>/python-stage`
//!    (`scripts/python-stage.sh`; nothing is written into the source tree);
//! 2. makes (or reuses) the venv of `scripts/python-venv.sh` (gymnasium,
//!    Stable-Baselines3, torch, pytest from PyPI);
//! 3. runs pytest with the `colonav` CLI of the same build (`$COLONAV_CLI`),
//!    whose error messages the tests compare with the package's.
//!
//! Extra pytest arguments: `PYTEST_ADDOPTS`. `scripts/test-python.sh` runs
//! only this test, with pytest's output shown.

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("python/ is in the workspace").to_path_buf()
}

/// `target/<profile>` (this test binary is `target/<profile>/deps/python-<hash>`).
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary's path");
    exe.parent().and_then(Path::parent).expect("target/<profile>/deps").to_path_buf()
}

/// Runs `bash scripts/<script>` with `CARGO_TARGET_DIR` and `args`; returns its stdout line.
fn script(script: &str, target: &Path, args: &[&Path]) -> String {
    let out = Command::new("bash")
        .arg(repo().join("scripts").join(script))
        .args(args)
        .env("CARGO_TARGET_DIR", target)
        .output()
        .unwrap_or_else(|e| panic!("run scripts/{script}: {e}"));
    assert!(out.status.success(), "scripts/{script} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    eprint!("{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

#[test]
fn python_package_tests() {
    let profile = profile_dir();
    let target = profile.parent().expect("target/").to_path_buf();
    let path = script("python-stage.sh", &target, &[&profile]);
    let venv = PathBuf::from(script("python-venv.sh", &target, &[]));
    let mut pytest = Command::new(venv.join("bin/python"));
    pytest
        .args(["-m", "pytest", "python/tests", "-q", "-p", "no:cacheprovider"])
        .current_dir(repo())
        .env("PYTHONPATH", &path)
        .env("RAYON_NUM_THREADS", std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "2".into()))
        .env("PYTHONDONTWRITEBYTECODE", "1");
    let cli = profile.join("colonav");
    if cli.exists() {
        pytest.env("COLONAV_CLI", &cli);
    } else if std::env::var_os("COLONAV_REQUIRE_CLI").is_some() {
        // scripts/test.sh (whole workspace) builds the CLI and scripts/run_tests.py starts
        // this test only after it: without it pytest would skip the tests that compare the
        // package's error messages with the CLI's.
        panic!("the colonav CLI {} is missing, so the Python tests that compare messages with it would be skipped", cli.display());
    }
    let out = pytest.output().expect("run pytest");
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprint!("{stdout}");
    assert!(out.status.success(), "pytest failed ({}):\n{stdout}\n{}", out.status, String::from_utf8_lossy(&out.stderr));
}
