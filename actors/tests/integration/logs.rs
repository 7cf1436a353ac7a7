//! What a run logs survives what can happen to it, through the `colonav`
//! binary: `kill -9` at any moment leaves an MCAP file the reference Python
//! reader opens (and `colonav log-recover` indexes), with every logged colour
//! frame lit and current even where the env actors render depth alone
//! (ground-truth depth); a crash and a resume
//! give the same `metrics.csv` and TensorBoard curves as an uninterrupted
//! run; TensorBoard's own `EventAccumulator` reads every metric back at the
//! right env steps; a full disk (`RLIMIT_FSIZE`) costs the logs but not the
//! run, and a checkpoint that cannot be written stops the run with one line
//! and keeps the last good one.



use crate::common::{colonav, colonav_cmd, scratch, stderr};

use std::collections::BTreeMap;
use std::fs;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};
use std::time::{Duration, Instant};

/// 4 envs of 32×32, horizon 16: an update every 64 env steps.
const TINY: &str = r#"
name = "tiny-logs"
seed = 7
[colon]
model = "c0"
[camera]
width = 32
height = 32
[train]
envs = 4
total_steps = 1000000
checkpoint_every = 4
[ppo]
horizon = 16
minibatch_size = 64
[reward]
horizon_steps = 40
[runtime]
env_actors = 2
log_frame_every = 1
"#;

fn tiny_config(d: &Path) -> PathBuf {
    crate::common::write_tiny_config(d, TINY)
}

fn train_args<'a>(cfg: &'a Path, out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["train", cfg.to_str().unwrap(), "--quiet", "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    args
}

fn train(cfg: &Path, out: &Path, extra: &[&str]) -> Output {
    let o = colonav(&train_args(cfg, out, extra));
    assert!(o.status.success(), "train {extra:?}: {}", stderr(&o));
    o
}

fn spawn_train(cfg: &Path, out: &Path, extra: &[&str]) -> Child {
    colonav_cmd(&train_args(cfg, out, extra)).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap()
}

/// Complete data rows of metrics.csv (a row torn by the kill is not counted).
fn csv_rows(out: &Path) -> Vec<Vec<String>> {
    let text = fs::read_to_string(out.join("metrics.csv")).unwrap_or_default();
    text.split_inclusive('\n')
        .skip(1)
        .filter(|l| l.ends_with('\n'))
        .map(|l| l.trim_end().split(',').map(str::to_string).collect())
        .collect()
}

fn csv_header(out: &Path) -> Vec<String> {
    fs::read_to_string(out.join("metrics.csv")).unwrap().lines().next().unwrap().split(',').map(str::to_string).collect()
}

fn wait_until(what: &str, secs: u64, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn latest_checkpoint(out: &Path) -> u64 {
    fs::read_dir(out.join("checkpoints"))
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| e.file_name().to_string_lossy().strip_prefix("ckpt-")?.strip_suffix(".cnav")?.parse().ok())
                .max()
                .unwrap_or(0)
        })
        .unwrap_or(0)
}

/// The test venv's Python (the reference readers are part of what is tested: no skipping).
fn python() -> PathBuf {
    crate::common::python_tools().unwrap_or_else(|why| panic!("the Python readers are needed: {why}"))
}

/// `read_mcap.py`'s report: topic → count, and the `updates` / `indexed` /
/// `scene` / `rgb` (frames, smallest lit fraction, distinct frames) lines.
#[allow(clippy::type_complexity)]
fn read_mcap(py: &Path, file: &Path, require_index: bool) -> (BTreeMap<String, u64>, Vec<u64>, bool, Vec<f64>, Vec<f64>) {
    let mut args = vec![file.to_str().unwrap()];
    if require_index {
        args.push("--require-index");
    }
    let report = crate::common::run_py(py, "read_mcap.py", &args);
    let mut counts = BTreeMap::new();
    let (mut updates, mut indexed, mut scene, mut rgb) = (Vec::new(), false, Vec::new(), Vec::new());
    for line in report.lines() {
        let w: Vec<&str> = line.split(' ').collect();
        match w[0] {
            "updates" => updates = w[1..].iter().map(|u| u.parse().unwrap()).collect(),
            "indexed" => indexed = w[1] == "yes",
            "scene" => scene = w[1..].iter().map(|u| u.parse().unwrap()).collect(),
            "rgb" => rgb = w[1..].iter().map(|u| u.parse().unwrap()).collect(),
            topic => {
                counts.insert(topic.to_string(), w[2].parse().unwrap());
            }
        }
    }
    (counts, updates, indexed, scene, rgb)
}

type TbScalars = BTreeMap<String, Vec<(u64, f64)>>;

/// `read_tb.py`: every scalar tag with its (step, value) events, every image tag with (step, width, height).
fn read_tb(py: &Path, dir: &Path) -> (TbScalars, BTreeMap<String, Vec<(u64, u64, u64)>>) {
    let v: serde_json::Value = serde_json::from_str(&crate::common::run_py(py, "read_tb.py", &[dir.to_str().unwrap()])).unwrap();
    let scalars = v["scalars"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, e)| (k.clone(), e.as_array().unwrap().iter().map(|p| (p[0].as_u64().unwrap(), p[1].as_f64().unwrap())).collect()))
        .collect();
    let images = v["images"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, e)| {
            (k.clone(), e.as_array().unwrap().iter().map(|p| (p[0].as_u64().unwrap(), p[1].as_u64().unwrap(), p[2].as_u64().unwrap())).collect())
        })
        .collect();
    (scalars, images)
}

/// `/metrics/update` messages in the completed chunks of an MCAP file that
/// may still be written (read linearly, up to its provisional end).
fn mcap_updates_on_disk(file: &Path) -> u64 {
    let Ok(bytes) = fs::read(file) else { return 0 };
    let Ok(stream) = mcap::MessageStream::new(&bytes) else { return 0 };
    stream.map_while(Result::ok).filter(|m| m.channel.topic == "/metrics/update").count() as u64
}

/// Columns that measure wall time, which differ between any two runs.
const WALL_TIME_COLUMNS: &[&str] = &["steps_per_s", "rollout_s", "update_s"];

#[test]
fn kill_9_leaves_an_mcap_file_the_reference_reader_opens_and_log_recover_indexes() {
    let d = scratch("kill9");
    let cfg = tiny_config(&d);
    let out = d.join("run");
    let mut child = spawn_train(&cfg, &out, &[]);
    wait_until("4 updates", 300, || csv_rows(&out).len() >= 4);
    // Kill once the file holds at least 4 updates in completed chunks (read
    // here with the crate's linear reader): the reference reader must see them all.
    let mcap = out.join("run.mcap");
    wait_until("4 updates in the MCAP file", 300, || mcap_updates_on_disk(&mcap) >= 4);
    let logged_before = mcap_updates_on_disk(&mcap);
    child.kill().unwrap();
    child.wait().unwrap();
    let py = python();
    let (counts, updates, indexed, scene, rgb) = read_mcap(&py, &mcap, false);
    assert!(!indexed, "a killed run's log has no summary");
    // Ground-truth depth: the env actors render depth alone, except env 0's
    // frame when it is the logger's sample — which must be the current
    // colour frame (the wall lit), not the stale bytes of an unrendered slot.
    println!("logged RGB frames: {rgb:?}");
    assert!(rgb.len() == 3 && rgb[0] >= 2.0, "rgb {rgb:?}");
    assert!(rgb[1] > 0.5, "a logged RGB frame is mostly black: {rgb:?}");
    assert!(rgb[2] >= 2.0, "every logged RGB frame is the same: {rgb:?}");
    assert!(updates.len() as u64 >= logged_before, "{} updates in the MCAP, {logged_before} on disk before the kill", updates.len());
    assert_eq!(updates, (1..=updates.len() as u64).collect::<Vec<_>>(), "every update once, in order");
    assert!(counts["/camera/rgb"] > 0 && counts["/robot/tip"] > 0, "{counts:?}");
    assert_eq!(counts["/colon/scene"], 1);
    // The centerline of C0 (≈ 0.72 m) in metres, and one ring every 20 mm.
    assert!(scene[0] > 30.0 && scene[1] > 300.0 && scene[2] > 0.1 && scene[2] < 2.0, "scene {scene:?}");

    // The recovered file is indexed and holds the same messages.
    let o = colonav(&["log-recover", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let total: u64 = counts.values().sum();
    assert!(String::from_utf8_lossy(&o.stdout).contains(&format!("recovered {total} messages")), "{}", String::from_utf8_lossy(&o.stdout));
    let (counts2, updates2, indexed, _, _) = read_mcap(&py, &mcap, true);
    assert!(indexed);
    assert_eq!((counts2, updates2), (counts, updates));
    let o = colonav(&["log-recover", mcap.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("complete"), "a complete file is left alone");
}

#[test]
fn crash_and_resume_give_the_metrics_and_curves_of_an_uninterrupted_run() {
    let d = scratch("resume-metrics");
    let cfg = tiny_config(&d);
    let straight = d.join("straight");
    train(&cfg, &straight, &["--deterministic", "--max-updates", "10"]);

    // kill -9 after the checkpoint at update 4 once updates past it are logged.
    let crashed = d.join("crashed");
    let mut child = spawn_train(&cfg, &crashed, &["--deterministic"]);
    // Stopped (SIGSTOP) while rows are counted, so the kill lands when rows
    // past the newest checkpoint exist, whatever the machine's speed.
    let pid = child.id() as libc::pid_t;
    let (at_kill, ckpt) = loop {
        wait_until("an update after the checkpoint at 4", 300, || latest_checkpoint(&crashed) >= 4 && csv_rows(&crashed).len() >= 5);
        // SAFETY: signals to our own child process.
        unsafe { libc::kill(pid, libc::SIGSTOP) };
        let (rows, ckpt) = (csv_rows(&crashed).len() as u64, latest_checkpoint(&crashed));
        if rows > ckpt && ckpt < 10 {
            break (rows, ckpt);
        }
        assert!(ckpt < 10, "the run reached update 10 before a kill between checkpoints");
        unsafe { libc::kill(pid, libc::SIGCONT) };
        std::thread::sleep(Duration::from_millis(20));
    };
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(at_kill > ckpt, "the dead run logged updates {}..={at_kill} after its checkpoint {ckpt}", ckpt + 1);
    let o = train(&cfg, &crashed, &["--deterministic", "--resume", "latest", "--max-updates", "10"]);
    assert!(stderr(&o).contains(&format!("at update {ckpt}")), "{}", stderr(&o));

    let header = csv_header(&straight);
    assert_eq!(csv_header(&crashed), header);
    let keep: Vec<usize> = (0..header.len()).filter(|&i| !WALL_TIME_COLUMNS.contains(&header[i].as_str())).collect();
    let strip = |rows: Vec<Vec<String>>| rows.into_iter().map(|r| keep.iter().map(|&i| r[i].clone()).collect::<Vec<_>>()).collect::<Vec<_>>();
    let (a, b) = (strip(csv_rows(&straight)), strip(csv_rows(&crashed)));
    assert_eq!(a.len(), 10);
    for (ra, rb) in a.iter().zip(&b) {
        assert_eq!(ra, rb, "metrics.csv row differs (columns {:?})", keep.iter().map(|&i| &header[i]).collect::<Vec<_>>());
    }
    assert_eq!(a.len(), b.len());
    // The window was restored: episodes had ended before the checkpoint, so the
    // first resumed row does not fall back to an empty window.
    let n_col = header.iter().position(|h| h == "episodes").unwrap();
    assert!(b[ckpt as usize][keep.iter().position(|&i| i == n_col).unwrap()] != "0", "episodes had ended by update {ckpt}");

    // TensorBoard: the same curves, each step once.
    let py = python();
    let (ta, _) = read_tb(&py, &straight.join("tb"));
    let (tb, _) = read_tb(&py, &crashed.join("tb"));
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    for (tag, ea) in &ta {
        let eb = &tb[tag];
        let steps = |e: &Vec<(u64, f64)>| e.iter().map(|p| p.0).collect::<Vec<_>>();
        assert_eq!(steps(ea), steps(eb), "{tag}: steps differ after the resume");
        if !WALL_TIME_COLUMNS.iter().any(|c| tag == &format!("train/{c}")) {
            assert_eq!(ea, eb, "{tag}: values differ after the resume");
        }
    }
}

#[test]
fn a_row_lost_after_the_actor_engines_checkpoint_is_written_again_on_resume() {
    let d = scratch("row-restore");
    let cfg = tiny_config(&d);
    let out = d.join("run");
    train(&cfg, &out, &["--transport", "crossbeam", "--max-updates", "8"]);
    let rows = csv_rows(&out);
    assert_eq!(rows.len(), 8);
    // What a kill between checkpoint 8 and the logger's row 8 leaves (the
    // logger writes rows on its own thread, after the learner checkpoints).
    let text = fs::read_to_string(out.join("metrics.csv")).unwrap();
    fs::write(out.join("metrics.csv"), text.split_inclusive('\n').take(8).collect::<String>()).unwrap();
    assert_eq!(csv_rows(&out).len(), 7);
    let o = train(&cfg, &out, &["--transport", "crossbeam", "--resume", "latest", "--max-updates", "10"]);
    assert!(stderr(&o).contains("wrote the row of update 8 from the checkpoint"), "{}", stderr(&o));
    let after = csv_rows(&out);
    let updates: Vec<u64> = after.iter().map(|r| r[0].parse().unwrap()).collect();
    assert_eq!(updates, (1..=10).collect::<Vec<_>>(), "every update once");
    assert_eq!(after[7], rows[7], "row 8 as the uninterrupted run logged it");
}

#[test]
fn tensorboard_reads_back_every_metric_at_its_env_steps() {
    let d = scratch("tb");
    let cfg = tiny_config(&d);
    let out = d.join("run");
    train(&cfg, &out, &["--max-updates", "12"]);
    let py = python();
    let (scalars, images) = read_tb(&py, &out.join("tb"));
    let header = csv_header(&out);
    let rows = csv_rows(&out);
    assert_eq!(rows.len(), 12);
    let steps: Vec<u64> = rows.iter().map(|r| r[1].parse().unwrap()).collect();
    assert_eq!(steps, (1..=12).map(|u| u * 64).collect::<Vec<_>>());
    for (i, col) in header.iter().enumerate().skip(2) {
        let ev = scalars.get(&format!("train/{col}")).unwrap_or_else(|| panic!("no train/{col}: {:?}", scalars.keys()));
        assert_eq!(ev.iter().map(|e| e.0).collect::<Vec<_>>(), steps, "train/{col}: steps");
        for (e, r) in ev.iter().zip(&rows) {
            let csv: f64 = r[i].parse().unwrap();
            // The CSV rounds (to 4 digits or 3 significant ones), TensorBoard stores f32.
            let tol = 1e-3 * csv.abs().max(1.0) + 6e-4;
            assert!((e.1 - csv).abs() <= tol, "train/{col} at step {}: TensorBoard {} vs metrics.csv {csv}", e.0, e.1);
        }
    }
    // Episode scalars at the env step each episode ended; as many as metrics.csv counts.
    let episodes: u64 = rows.last().unwrap()[2].parse().unwrap();
    assert!(episodes > 0, "episodes end within 12 updates");
    for tag in ["episode/return", "episode/length", "episode/success", "episode/progress", "episode/s_nav"] {
        let ev = &scalars[tag];
        assert!(ev.len() as u64 >= episodes, "{tag}: {} events for {episodes} episodes", ev.len());
        assert!(ev.windows(2).all(|w| w[0].0 <= w[1].0), "{tag}: steps in order");
        assert!(ev.iter().all(|e| e.0 >= 1 && e.0 <= 13 * 64), "{tag}: steps within the run");
    }
    let img = &images["frames/rgb_depth_target"];
    assert!(img.len() >= 2, "an image at the first update and every 10: {img:?}");
    assert!(img.iter().all(|&(_, w, h)| w == 3 * 32 && h == 32), "{img:?}");
}

/// `colonav` with a file-size limit of `bytes` (RLIMIT_FSIZE: a write past it
/// fails with EFBIG instead of killing the process).
fn colonav_limited(args: &[&str], bytes: u64) -> Output {
    let mut c = colonav_cmd(args);
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        c.pre_exec(move || {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            let lim = libc::rlimit { rlim_cur: bytes, rlim_max: bytes };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    c.output().expect("run colonav")
}

fn checkpoint_size(out: &Path) -> u64 {
    fs::read_dir(out.join("checkpoints")).unwrap().filter_map(|e| e.ok()).map(|e| e.metadata().unwrap().len()).max().unwrap()
}

fn inspect_all(out: &Path) {
    for e in fs::read_dir(out.join("checkpoints")).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        assert!(!name.starts_with('.'), "temporary file left behind: {name}");
        let o = colonav(&["inspect", p.to_str().unwrap()]);
        assert!(o.status.success(), "{}: {}", p.display(), stderr(&o));
    }
}

#[test]
fn a_full_disk_costs_the_logs_but_not_the_run() {
    let d = scratch("full-logs");
    let cfg = tiny_config(&d);
    // The size of a checkpoint of this run.
    let probe = d.join("probe");
    train(&cfg, &probe, &["--transport", "crossbeam", "--max-updates", "4"]);
    // RLIMIT_FSIZE limits each file: room for any one checkpoint (they vary
    // by ~25 % with the envs' trails), far less than the frames the MCAP log gets.
    let limit = checkpoint_size(&probe) * 2;
    let out = d.join("run");
    // Frames fill the MCAP log past the limit long before the last update.
    let o = colonav_limited(&train_args(&cfg, &out, &["--transport", "crossbeam", "--max-updates", "48"]), limit);
    let e = stderr(&o);
    assert!(o.status.success(), "the run goes on without its log: {e}");
    let warn: Vec<&str> = e.lines().filter(|l| l.contains("run.mcap")).collect();
    assert_eq!(warn.len(), 1, "one line about the MCAP file: {e}");
    // Chunks are written whole at least once a second: a run that takes
    // longer (48 updates: ~3 s idle) meets the limit while training, one
    // that finishes within the first second with the file's closing write. Either
    // way one line says so and the run is not affected.
    let mid_run = warn[0].contains("training goes on");
    let at_close = warn[0].contains("cannot finish the MCAP file");
    assert!(warn[0].contains("File too large") && (mid_run || at_close), "{e}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("48 updates"));
    assert_eq!(csv_rows(&out).len(), 48, "metrics.csv is small and complete");
    inspect_all(&out);
    let py = python();
    let (counts, updates, indexed, _, _) = read_mcap(&py, &out.join("run.mcap"), false);
    // What it holds depends on how much a chunk (≤ 1 s) gathered before the
    // limit: the file must open and hold its updates in order, whatever that was.
    assert!(!indexed, "the log keeps what it held, unfinished: {counts:?}");
    assert!(counts.get("/colon/scene").copied().unwrap_or(0) <= 1, "{counts:?}");
    assert_eq!(updates, (1..=updates.len() as u64).collect::<Vec<_>>());
    assert!(fs::metadata(out.join("run.mcap")).unwrap().len() <= limit);
}

#[test]
fn a_checkpoint_that_cannot_be_written_stops_the_run_and_keeps_the_last_one() {
    let d = scratch("full-ckpt");
    let cfg = tiny_config(&d);
    for engine in ["actors", "sync"] {
        let out = d.join(engine);
        let mut extra = vec!["--transport", "crossbeam"];
        if engine == "sync" {
            extra = vec!["--deterministic"];
        }
        let mut first = extra.clone();
        first.extend(["--max-updates", "4"]);
        train(&cfg, &out, &first);
        let good = fs::read(out.join("checkpoints/ckpt-0000000004.cnav")).unwrap();
        // Far below a checkpoint's size (they vary by ~25 % with the envs'
        // trails): the next one cannot be written.
        let limit = good.len() as u64 / 2;
        let mut resume = extra.clone();
        resume.extend(["--resume", "latest", "--max-updates", "8"]);
        let o = colonav_limited(&train_args(&cfg, &out, &resume), limit);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{engine}: {e}");
        let last = e.lines().last().unwrap_or_default();
        assert!(last.starts_with("error: ") && last.contains("ckpt-0000000008.cnav") && last.contains("File too large"), "{engine}: {e}");
        assert_eq!(fs::read(out.join("checkpoints/ckpt-0000000004.cnav")).unwrap(), good, "{engine}: the last good checkpoint is intact");
        inspect_all(&out);
        // With room again the run goes on from it.
        let o = train(&cfg, &out, &resume);
        assert!(stderr(&o).contains("at update 4"), "{engine}: {}", stderr(&o));
        assert!(String::from_utf8_lossy(&o.stdout).contains("8 updates"));
        let updates: Vec<u64> = csv_rows(&out).iter().map(|r| r[0].parse().unwrap()).collect();
        assert_eq!(updates, (1..=8).collect::<Vec<_>>(), "{engine}: every update once");
    }
}

#[test]
fn datagen_on_a_full_disk_stops_with_one_line_and_resumes() {
    let d = scratch("full-datagen");
    let out = d.join("set");
    let args = ["datagen", "--model", "c0", "--count", "40", "--width", "32", "--height", "32", "--jobs", "2", "--out", out.to_str().unwrap()];
    // The manifest outgrows 4 kB after about 15 samples.
    let o = colonav_limited(&args, 4096);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert_eq!(e.lines().count(), 1, "one line: {e}");
    assert!(e.contains("File too large") && e.contains("rerun the same command to resume"), "{e}");
    let o = colonav(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let manifest = fs::read_to_string(out.join("manifest.jsonl")).unwrap();
    let idx: Vec<u64> = manifest.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["index"].as_u64().unwrap()).collect();
    assert_eq!(idx, (0..40).collect::<Vec<_>>());
}
