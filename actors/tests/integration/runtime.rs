//! The actor runtime end to end, through the `colonav` binary: the result of
//! a run does not depend on how it is laid out (actor counts, threads vs
//! processes, transport), resume is bitwise, a killed env actor is restarted
//! without losing learner state, Ctrl-C leaves a resumable checkpoint and a
//! valid MCAP file that the Python `mcap` reader understands.



use crate::common::{colonav, scratch, stderr};

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// 4 envs of 32×32, horizon 16: an update every 64 steps.
const TINY: &str = r#"
name = "tiny-actors"
seed = 5
[colon]
model = "c0"
[camera]
width = 32
height = 32
[train]
envs = 4
total_steps = 100000
checkpoint_every = 2
[ppo]
horizon = 16
minibatch_size = 64
[runtime]
env_actors = 2
log_frame_every = 4
"#;

fn tiny_config(d: &Path) -> PathBuf {
    crate::common::write_tiny_config(d, TINY)
}

fn train(cfg: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["train", cfg.to_str().unwrap(), "--quiet", "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = colonav(&args);
    assert!(o.status.success(), "train {extra:?}: {}", stderr(&o));
    o
}

/// `weights hash` and `optimizer hash` lines of `colonav inspect`.
fn hashes(ckpt: &Path) -> String {
    let o = colonav(&["inspect", ckpt.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter(|l| l.starts_with("weights hash") || l.starts_with("optimizer hash") || l.starts_with("normalizer hash") || l.starts_with("env steps"))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn a_run_is_the_same_whatever_its_layout() {
    let d = scratch("layout-16-envs");
    let cfg = tiny_config(&d);
    let layouts: [(&str, &[&str]); 4] = [
        ("one-actor", &["--env-actors", "1", "--envs-per-actor", "4"]),
        ("two-threads", &[]),
        ("crossbeam", &["--transport", "crossbeam"]),
        ("two-processes", &["--isolation", "process"]),
    ];
    let mut reference = None;
    for (name, extra) in layouts {
        let out = d.join(name);
        let mut args = vec!["--max-updates", "3"];
        args.extend_from_slice(extra);
        train(&cfg, &out, &args);
        let h = hashes(&out.join("checkpoints/ckpt-0000000003.cnav"));
        match &reference {
            None => reference = Some(h),
            Some(r) => assert_eq!(&h, r, "{name} differs from one-actor"),
        }
        for f in ["config.toml", "run.json", "metrics.csv", "run.mcap"] {
            assert!(out.join(f).is_file(), "{name}: {f} missing");
        }
    }
}

/// The README's claim at its own scale: 16 envs as 1×16, 2×8 and 4×4 env
/// actors, as threads and as processes (and 2×8 over crossbeam), give
/// bitwise the same checkpoint after two updates.
#[test]
fn sixteen_envs_give_the_same_run_as_1x16_2x8_4x4_threads_and_processes() {
    let d = scratch("layout16");
    let cfg = d.join("sixteen.toml");
    fs::write(&cfg, TINY.replace("envs = 4", "envs = 16").replace("horizon = 16", "horizon = 8").replace("minibatch_size = 64", "minibatch_size = 128")).unwrap();
    let layouts: [(&str, &[&str]); 6] = [
        ("1x16", &["--env-actors", "1", "--envs-per-actor", "16"]),
        ("2x8", &["--env-actors", "2", "--envs-per-actor", "8"]),
        ("4x4", &["--env-actors", "4", "--envs-per-actor", "4"]),
        ("2x8-processes", &["--env-actors", "2", "--envs-per-actor", "8", "--isolation", "process"]),
        ("4x4-processes", &["--env-actors", "4", "--envs-per-actor", "4", "--isolation", "process"]),
        ("2x8-crossbeam", &["--env-actors", "2", "--envs-per-actor", "8", "--transport", "crossbeam"]),
    ];
    let mut reference = None;
    for (name, extra) in layouts {
        let out = d.join(name);
        let mut args = vec!["--max-updates", "2"];
        args.extend_from_slice(extra);
        train(&cfg, &out, &args);
        let h = hashes(&out.join("checkpoints/ckpt-0000000002.cnav"));
        assert!(h.contains("env steps") && h.contains("256"), "{name}: {h}");
        match &reference {
            None => reference = Some(h),
            Some(r) => assert_eq!(&h, r, "{name} differs from 1x16"),
        }
    }
}

#[test]
fn resume_continues_bitwise_and_refuses_another_config() {
    let d = scratch("resume");
    let cfg = tiny_config(&d);
    let straight = d.join("straight");
    train(&cfg, &straight, &["--max-updates", "4"]);
    let split = d.join("split");
    train(&cfg, &split, &["--max-updates", "2"]);
    // Actor layout may change on resume; the maths may not.
    train(&cfg, &split, &["--max-updates", "4", "--resume", "latest", "--env-actors", "1", "--envs-per-actor", "4"]);
    assert_eq!(hashes(&straight.join("checkpoints/ckpt-0000000004.cnav")), hashes(&split.join("checkpoints/ckpt-0000000004.cnav")));
    let o = colonav(&["train", cfg.to_str().unwrap(), "--quiet", "--seed", "9", "--resume", "latest", "--out", split.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("seed (5 → 9)"), "{}", stderr(&o));
    // A checkpoint of one engine is not resumed by the other.
    let o = colonav(&["train", cfg.to_str().unwrap(), "--quiet", "--deterministic", "--resume", "latest", "--out", split.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("actor runtime"), "{}", stderr(&o));
}

#[test]
fn a_killed_env_actor_is_restarted_and_training_goes_on() {
    let d = scratch("fault");
    let cfg = tiny_config(&d);
    for isolation in ["thread", "process"] {
        let out = d.join(isolation);
        let o = train(&cfg, &out, &["--max-updates", "5", "--isolation", isolation, "--fault-kill-env-actor", "1@2"]);
        let e = stderr(&o);
        assert!(e.contains("env actor 1 died") && e.contains("restarting it at rollout 2"), "{isolation}: {e}");
        let s = String::from_utf8_lossy(&o.stdout);
        assert!(s.contains("5 updates") && s.contains("restarts 1"), "{isolation}: {s}");
        // The learner's counters went on: 5 updates × 64 steps.
        assert!(hashes(&out.join("checkpoints/ckpt-0000000005.cnav")).contains("env steps       320"), "{isolation}");
    }
}

#[test]
fn bad_runtime_settings_name_the_field() {
    let d = scratch("badrt");
    let cfg = d.join("bad.toml");
    fs::write(&cfg, TINY.replace("env_actors = 2", "env_actors = 3")).unwrap();
    let o = colonav(&["train", cfg.to_str().unwrap(), "--quiet", "--out", d.join("r").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("bad.toml") && e.contains("runtime.env_actors") && e.contains("divide train.envs"), "{e}");
    let o = colonav(&["train", d.join("../nonexistent.toml").to_str().unwrap(), "--fault-kill-env-actor", "x"]);
    assert_eq!(o.status.code(), Some(1));
    let good = tiny_config(&d);
    let o = colonav(&["train", good.to_str().unwrap(), "--quiet", "--fault-kill-env-actor", "7@1", "--out", d.join("r2").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("env actor 7 does not exist"), "{}", stderr(&o));
}

#[test]
fn ctrl_c_leaves_a_resumable_checkpoint_and_a_valid_mcap_file() {
    let d = scratch("sigint");
    let cfg = tiny_config(&d);
    let out = d.join("run");
    let mut child = Command::new(env!("CARGO_BIN_EXE_colonav"))
        .args(["train", cfg.to_str().unwrap(), "--quiet", "--out", out.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for a few updates, then interrupt.
    let deadline = Instant::now() + Duration::from_secs(120);
    while fs::read_to_string(out.join("metrics.csv")).map_or(0, |s| s.lines().count()) < 4 {
        assert!(Instant::now() < deadline, "no progress");
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(t0.elapsed() < Duration::from_secs(60), "did not stop after Ctrl-C");
        std::thread::sleep(Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("interrupted: checkpoint written"), "{}", stderr(&o));
    let o = colonav(&["train", cfg.to_str().unwrap(), "--quiet", "--resume", "latest", "--out", out.to_str().unwrap(), "--max-updates", "12"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("resumed"), "{}", stderr(&o));

    let py = crate::common::python_tools().unwrap_or_else(|why| panic!("the Python mcap reader is needed: {why}"));
    // The interrupted start's log, and the resumed start's in its own file,
    // both finished (indexed).
    assert!(out.join("run.2.mcap").is_file());
    for log in ["run.mcap", "run.2.mcap"] {
    let report = crate::common::run_py(&py, "read_mcap.py", &[out.join(log).to_str().unwrap(), "--require-index"]);
    for (topic, schema) in [
        ("/camera/rgb", "foxglove.RawImage"),
        ("/camera/depth", "foxglove.RawImage"),
        ("/camera/target", "foxglove.ImageAnnotations"),
        ("/robot/tip", "foxglove.PoseInFrame"),
        ("/robot/body", "foxglove.PosesInFrame"),
        ("/colon/scene", "foxglove.SceneUpdate"),
        ("/metrics/update", "colonav.UpdateMetrics"),
        ("/metrics/episode", "colonav.Episode"),
        ("/metrics/runtime", "colonav.RuntimeStats"),
    ] {
        let line = report.lines().find(|l| l.starts_with(&format!("{topic} {schema} "))).unwrap_or_else(|| panic!("{log} {topic}: {report}"));
        let count: u64 = line.rsplit(' ').next().unwrap().parse().unwrap();
        // Episodes may not end in a few updates; everything else is logged from the start.
        assert!(count > 0 || topic == "/metrics/episode", "{log}: no messages on {topic}");
    }
    }
}

#[test]
fn the_inference_actor_can_take_depth_from_a_network() {
    use colonav::depth::{DepthAnything, DepthModelConfig};
    let d = scratch("depthnet");
    let device = burn::tensor::Device::flex();
    let model = DepthAnything::init(&DepthModelConfig::tiny(), 3, &device).unwrap();
    let weights = d.join("tiny-depth.safetensors");
    fs::write(&weights, colonav::depth::weights::encode_model(&model, Default::default(), Default::default())).unwrap();
    let cfg = d.join("net.toml");
    for precision in ["f32", "bf16", "int16", "int8"] {
        fs::write(
            &cfg,
            format!("{TINY}[nav]\ndepth_source = \"model\"\ndepth_weights = \"{}\"\ndepth_precision = \"{precision}\"\n", weights.display()),
        )
        .unwrap();
        // The engine gives every frame the same depth whatever its batch or
        // thread, so a learned-depth run does not depend on the layout either.
        let layouts: [(&str, &[&str]); 3] = [
            ("one-actor", &["--env-actors", "1", "--envs-per-actor", "4"]),
            ("two-threads", &[]),
            ("two-processes", &["--isolation", "process"]),
        ];
        let mut reference = None;
        for (name, extra) in layouts {
            let out = d.join(format!("{precision}-{name}"));
            let mut args = vec!["--max-updates", "2"];
            args.extend_from_slice(extra);
            let o = train(&cfg, &out, &args);
            assert!(String::from_utf8_lossy(&o.stdout).contains("2 updates"), "{}", stderr(&o));
            let h = hashes(&out.join("checkpoints/ckpt-0000000002.cnav"));
            match &reference {
                None => reference = Some(h),
                Some(r) => assert_eq!(&h, r, "{precision}: {name} differs from one-actor"),
            }
        }
    }
    // Without weights the config is rejected with the field named.
    fs::write(&cfg, format!("{TINY}[nav]\ndepth_source = \"model\"\n")).unwrap();
    let o = colonav(&["train", cfg.to_str().unwrap(), "--quiet", "--out", d.join("r2").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("nav.depth_weights"), "{}", stderr(&o));
    // A precision the engine does not have: the field and the choices named.
    fs::write(&cfg, format!("{TINY}[nav]\ndepth_source = \"model\"\ndepth_weights = \"{}\"\ndepth_precision = \"int4\"\n", weights.display())).unwrap();
    let o = colonav(&["train", cfg.to_str().unwrap(), "--quiet", "--out", d.join("r3").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("nav.depth_precision") && stderr(&o).contains("int8"), "{}", stderr(&o));
}

#[test]
fn kill_9_of_the_whole_run_then_resume_latest_continues() {
    let d = scratch("kill9-whole-run");
    let cfg = tiny_config(&d);
    let out = d.join("run");
    let mut child = Command::new(env!("CARGO_BIN_EXE_colonav"))
        .args(["train", cfg.to_str().unwrap(), "--quiet", "--isolation", "process", "--out", out.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // checkpoint_every = 2: wait for the second checkpoint, then kill without warning.
    let deadline = Instant::now() + Duration::from_secs(120);
    while !out.join("checkpoints/ckpt-0000000004.cnav").exists() {
        assert!(Instant::now() < deadline, "no checkpoint");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let o = colonav(&["train", cfg.to_str().unwrap(), "--quiet", "--isolation", "process", "--resume", "latest", "--out", out.to_str().unwrap(), "--max-updates", "8"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("resumed") && e.contains("at update"), "{e}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("8 updates"));
    // Every checkpoint left behind is intact.
    for entry in fs::read_dir(out.join("checkpoints")).unwrap() {
        let p = entry.unwrap().path();
        let o = colonav(&["inspect", p.to_str().unwrap()]);
        assert!(o.status.success(), "{}: {}", p.display(), stderr(&o));
    }
}
