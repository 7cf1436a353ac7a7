//! Helpers shared by the runtime's integration tests.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;

pub mod split;

/// A `colonav` command (the binary this test build made) with `args`.
pub fn colonav_cmd(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_colonav"));
    c.args(args);
    c
}

/// Runs `colonav args…` to completion.
pub fn colonav(args: &[&str]) -> Output {
    colonav_cmd(args).output().expect("run colonav")
}

/// A fresh, empty scratch directory for one test, named after the test
/// binary, the test and this process (parallel test binaries never share one).
pub fn scratch(name: &str) -> PathBuf {
    // All modules' tests share one binary (and so one prefix): two tests
    // asking for the same name would share (and delete) a directory.
    static TAKEN: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let mut taken = TAKEN.lock().unwrap_or_else(|p| p.into_inner());
    assert!(!taken.iter().any(|t| t == name), "scratch({name:?}) is used by two tests: give each its own name");
    taken.push(name.to_owned());
    let d = std::env::temp_dir().join(format!("colonav-{}-{name}-{}", env!("CARGO_CRATE_NAME"), std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `dir/tiny.toml` holding the config `text`; its path.
pub fn write_tiny_config(dir: &Path, text: &str) -> PathBuf {
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, text).unwrap();
    cfg
}

/// A command's standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("actors/ is in the workspace").to_path_buf()
}

/// The Python of the project's test venv (`scripts/python-venv.sh`, made
/// or reused under this build's target directory; its requirements include
/// the reference MCAP reader and TensorBoard's `EventAccumulator`), or why not.
pub fn python_tools() -> Result<PathBuf, String> {
    // Tests of one binary run in parallel: one of them makes the venv.
    static LOCK: Mutex<()> = Mutex::new(());
    let _guard = LOCK.lock().unwrap_or_else(|p| p.into_inner());
    // This test binary is target/<profile>/deps/<name>-<hash>.
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let target = exe.ancestors().nth(3).ok_or("the test binary is not under target/<profile>/deps")?.to_path_buf();
    let o = Command::new("bash")
        .arg(repo().join("scripts/python-venv.sh"))
        .env("CARGO_TARGET_DIR", &target)
        .output()
        .map_err(|e| format!("cannot run scripts/python-venv.sh: {e}"))?;
    if !o.status.success() {
        return Err(format!("scripts/python-venv.sh failed: {}", String::from_utf8_lossy(&o.stderr)));
    }
    eprint!("{}", String::from_utf8_lossy(&o.stderr));
    let py = PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()).join("bin/python");
    let has = Command::new(&py)
        .args(["-c", "import mcap.reader, tensorboard.backend.event_processing.event_accumulator"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has {
        return Err(format!("{} lacks mcap or tensorboard", py.display()));
    }
    Ok(py)
}

/// A test script next to the tests.
pub fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/integration").join(name)
}

/// Runs a test script with the tools' Python; panics with its output on failure.
pub fn run_py(py: &Path, name: &str, args: &[&str]) -> String {
    let o = Command::new(py).arg(script(name)).args(args).output().unwrap();
    assert!(o.status.success(), "{name} {args:?}: {}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}
