//! End-to-end checks of the `colonav` binary: bad input gives one clear line
//! and a documented exit code; datagen is deterministic and resumable.



use crate::common::{colonav, colonav_cmd, scratch, stderr};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

#[test]
fn unknown_model_is_a_usage_error_listing_the_choices() {
    let o = colonav(&["datagen", "--model", "c9", "--out", "/tmp/never", "--count", "1"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("c0, c1, c2"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn out_of_range_fraction_is_a_usage_error() {
    let o = colonav(&["render", "--at", "1.5", "--out", "/tmp/never.png"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("outside [0, 1]"), "{}", stderr(&o));
}

#[test]
fn invalid_config_names_file_and_field() {
    let d = scratch("badcfg");
    let cfg = d.join("bad.toml");
    fs::write(&cfg, "[camera]\nfov_deg = 200.0\n").unwrap();
    let o = colonav(&["datagen", "--config", cfg.to_str().unwrap(), "--out", d.join("set").to_str().unwrap(), "--count", "1"]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("bad.toml") && e.contains("camera.fov_deg") && e.contains("(0, 180)"), "{e}");
    assert_eq!(e.trim().lines().count(), 1, "one line: {e}");
}

#[test]
fn missing_config_file_is_one_clear_line() {
    let o = colonav(&["datagen", "--config", "/nonexistent/cfg.toml", "--out", "/tmp/never", "--count", "1"]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("/nonexistent/cfg.toml") && e.contains("cannot read"), "{e}");
}

#[test]
fn zero_resolution_override_is_rejected() {
    let o = colonav(&["render", "--width", "0", "--out", "/tmp/never.png"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("camera.width"), "{}", stderr(&o));
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for sub in ["rgb", "depth"] {
        let mut names: Vec<_> = fs::read_dir(dir.join(sub)).unwrap().map(|e| e.unwrap().path()).collect();
        names.sort();
        for p in names {
            out.push((format!("{sub}/{}", p.file_name().unwrap().to_string_lossy()), fs::read(&p).unwrap()));
        }
    }
    out.push(("manifest.jsonl".into(), fs::read(dir.join("manifest.jsonl")).unwrap()));
    out
}

#[test]
fn datagen_is_deterministic_and_resumes_after_interruption() {
    let d = scratch("datagen");
    let run = |out: &Path, count: &str, seed: &str| {
        let o = colonav(&[
            "datagen", "--model", "c1", "--count", count, "--seed", seed, "--width", "32", "--height", "32", "--jobs", "2", "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    };
    let (a, b, c) = (d.join("a"), d.join("b"), d.join("c"));
    run(&a, "8", "11");
    run(&b, "8", "11");
    let fa = files(&a);
    assert_eq!(fa.len(), 17);
    assert_eq!(fa, files(&b), "same seed, same files");
    run(&c, "8", "12");
    assert_ne!(fa[0].1, files(&c)[0].1, "different seed, different frames");

    // Simulate a crash: a torn manifest line, a missing image, a stray temp file.
    let manifest = fs::read_to_string(b.join("manifest.jsonl")).unwrap();
    let lines: Vec<&str> = manifest.lines().collect();
    let torn = format!("{}\n{}", lines[..5].join("\n"), &lines[5][..20]);
    fs::write(b.join("manifest.jsonl"), torn).unwrap();
    fs::remove_file(b.join("rgb/000002.png")).unwrap();
    fs::write(b.join("rgb/000007.png.tmp"), b"partial").unwrap();
    run(&b, "8", "11");
    let _ = fs::remove_file(b.join("rgb/000007.png.tmp"));
    assert_eq!(fa, files(&b), "resumed set equals the uninterrupted one");

    // Resuming into a directory that holds a different set is refused.
    let o = colonav(&["datagen", "--model", "c0", "--count", "8", "--seed", "11", "--width", "32", "--height", "32", "--out", b.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("different data set"), "{}", stderr(&o));
}

#[test]
fn family_datagen_writes_one_set_per_colon_and_opens_as_one() {
    let d = scratch("family");
    let out = d.join("f");
    let run = |colons: &str| {
        colonav(&[
            "datagen", "--family", "foundation", "--colons", colons, "--count", "5", "--seed", "3", "--width", "24", "--height", "24", "--jobs",
            "2", "--out", out.to_str().unwrap(),
        ])
    };
    let o = run("2");
    assert!(o.status.success(), "{}", stderr(&o));
    let fam: serde_json::Value = serde_json::from_slice(&fs::read(out.join("family.json")).unwrap()).unwrap();
    assert_eq!(fam["specs"].as_array().unwrap().len(), 2);
    assert_eq!(fam["specs"][0]["name"], "foundation-3-0");
    let set = colonav::depth::dataset::DepthSet::open(&out).unwrap();
    assert_eq!(set.len(), 5, "3 + 2 samples");
    assert_eq!(colonav::depth::dataset::DepthSet::open(&out.join("colon-001")).unwrap().len(), 2);
    let s = set.load(4).unwrap();
    assert_eq!(s.rgb.len(), 24 * 24 * 3);
    // The same command resumes (nothing to do); another family into it is refused.
    let before = files(&out.join("colon-000"));
    assert!(run("2").status.success());
    assert_eq!(before, files(&out.join("colon-000")));
    let o = run("3");
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("family.json: another family set"), "{}", stderr(&o));
    let o = colonav(&["datagen", "--family", "bogus", "--out", out.to_str().unwrap()]);
    assert!(stderr(&o).contains("unknown colon family `bogus`"), "{}", stderr(&o));
}

#[test]
fn render_writes_rgb_and_depth_side_by_side() {
    let d = scratch("render");
    let out = d.join("frame.png");
    let o = colonav(&["render", "--model", "c1", "--at", "0.3", "--width", "48", "--height", "40", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let dec = png::Decoder::new(std::io::BufReader::new(fs::File::open(&out).unwrap()));
    let info = dec.read_info().unwrap().info().clone();
    assert_eq!((info.width, info.height), (96, 40));
}

const TINY_TRAIN: &str = r#"
name = "tiny"
seed = 3
[camera]
width = 24
height = 24
[train]
envs = 4
checkpoint_every = 1
[ppo]
horizon = 16
minibatch_size = 32
[reward]
horizon_steps = 40
"#;

fn weights_hash(ckpt: &Path) -> String {
    let o = colonav(&["inspect", ckpt.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(text.contains("format version") && text.contains("config hash"), "{text}");
    // A reader gone before the listing is written (`| head`) ends it quietly.
    let mut child = colonav_cmd(&["inspect", ckpt.to_str().unwrap()]).stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    drop(child.stdout.take());
    let closed = child.wait_with_output().unwrap();
    assert!(closed.status.success() && !stderr(&closed).contains("panicked"), "inspect into a closed pipe: {:?}: {}", closed.status, stderr(&closed));
    text.lines().find(|l| l.starts_with("weights hash")).expect("weights hash line").to_string()
}

/// `dir/tiny.toml` holding [`TINY_TRAIN`].
fn tiny_config(dir: &Path) -> PathBuf {
    crate::common::write_tiny_config(dir, TINY_TRAIN)
}

/// `dir/name`: a synchronous (`--deterministic`) run of [`TINY_TRAIN`] for
/// `updates` updates; the test fails with colonav's stderr if training does.
fn tiny_run(dir: &Path, name: &str, updates: u32) -> PathBuf {
    let cfg = tiny_config(dir);
    let out = dir.join(name);
    let n = updates.to_string();
    let o = colonav(&["train", cfg.to_str().unwrap(), "--deterministic", "--quiet", "--max-updates", &n, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    out
}

#[test]
fn train_resume_in_a_fresh_process_matches_an_uninterrupted_run() {
    let d = scratch("train");
    let cfg = tiny_config(&d);
    let train = |out: &str, extra: &[&str]| {
        let out = d.join(out);
        let mut args = vec!["train", cfg.to_str().unwrap(), "--deterministic", "--quiet", "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        let o = colonav(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        out
    };
    let straight = train("straight", &["--max-updates", "4"]);
    let split = train("split", &["--max-updates", "2"]);
    // Starting again without --resume must not silently overwrite the run.
    let o = colonav(&["train", cfg.to_str().unwrap(), "--deterministic", "--quiet", "--max-updates", "4", "--out", split.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--resume latest"), "{}", stderr(&o));
    train("split", &["--max-updates", "4", "--resume", "latest"]);
    let a = weights_hash(&straight.join("checkpoints/ckpt-0000000004.cnav"));
    let b = weights_hash(&split.join("checkpoints/ckpt-0000000004.cnav"));
    assert_eq!(a, b);
    for f in ["config.toml", "run.json", "metrics.csv"] {
        assert!(split.join(f).is_file(), "{f} missing");
    }
    let rows = fs::read_to_string(split.join("metrics.csv")).unwrap().lines().count();
    assert_eq!(rows, 5, "header + one row per update across the resume");
}

#[test]
fn corrupt_or_truncated_checkpoint_is_one_clear_error() {
    let d = scratch("badckpt");
    let out = tiny_run(&d, "run", 1);
    let cfg = d.join("tiny.toml");
    let good = out.join("checkpoints/ckpt-0000000001.cnav");
    let bytes = fs::read(&good).unwrap();
    let truncated = d.join("truncated.cnav");
    fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let mut flipped = bytes.clone();
    let k = flipped.len() - 10;
    flipped[k] ^= 0xff;
    let corrupt = d.join("corrupt.cnav");
    fs::write(&corrupt, &flipped).unwrap();
    for (p, what) in [(&truncated, "truncated"), (&corrupt, "checksum")] {
        let o = colonav(&["inspect", p.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(1));
        let e = stderr(&o);
        assert!(e.contains(p.to_str().unwrap()) && e.to_lowercase().contains(what), "{what}: {e}");
        assert_eq!(e.trim().lines().count(), 1, "{e}");
        // Resuming from it fails the same way and leaves the run untouched.
        let o = colonav(&["train", cfg.to_str().unwrap(), "--deterministic", "--quiet", "--resume", p.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(1));
        assert_eq!(fs::read(&good).unwrap(), bytes);
    }
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs")
}

#[test]
fn inspect_model_understands_every_example_config() {
    let d = scratch("inspect-model");
    for (cfg, label, kind) in [
        ("colon_builtin.toml", "c1", "built-in"),
        ("colon_procedural.toml", "s_bend", "procedural"),
        ("colon_mesh.toml", "c1_mesh", "imported mesh"),
    ] {
        let png = d.join(format!("{label}.png"));
        let path = configs_dir().join(cfg);
        let o = colonav(&["inspect-model", path.to_str().unwrap(), "--png", png.to_str().unwrap(), "--size", "200"]);
        assert!(o.status.success(), "{cfg}: {}", stderr(&o));
        let out = stdout(&o);
        assert!(out.contains(&format!("model {label} ({kind})")), "{out}");
        for key in ["centerline length L_c", "lumen radius", "triangles", "bounding box", "top-down view"] {
            assert!(out.contains(key), "{cfg}: no `{key}` in {out}");
        }
        let img = png::Decoder::new(std::io::BufReader::new(fs::File::open(&png).unwrap())).read_info().unwrap();
        assert_eq!(img.info().width.max(img.info().height), 200);
    }
}

#[test]
fn exported_mesh_drives_datagen_through_a_config_with_a_relative_path() {
    let d = scratch("mesh-datagen");
    let o = colonav(&["export-model", "c0", "--out", d.join("meshes/c0.stl").to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let cfg = d.join("mesh.toml");
    fs::write(&cfg, "[colon.mesh]\npath = \"meshes/c0.stl\"\n").unwrap();
    let set = d.join("set");
    let o = colonav(&["datagen", "--config", cfg.to_str().unwrap(), "--count", "2", "--width", "16", "--height", "16", "--out", set.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let head = fs::read_to_string(set.join("dataset.json")).unwrap();
    assert!(head.contains("\"model\": \"c0\""), "{head}");
    // Training and evaluation run on it with no code change.
    let tcfg = d.join("mesh-train.toml");
    fs::write(
        &tcfg,
        "[colon.mesh]\npath = \"meshes/c0.stl\"\n[camera]\nwidth = 24\nheight = 24\n[train]\nenvs = 4\n[ppo]\nhorizon = 16\nminibatch_size = 64\n[reward]\nhorizon_steps = 30\n",
    )
    .unwrap();
    let run = d.join("run");
    let o = colonav(&["train", tcfg.to_str().unwrap(), "--deterministic", "--quiet", "--max-updates", "2", "--out", run.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = colonav(&["eval", run.to_str().unwrap(), "--episodes", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("D_geo"), "{}", stdout(&o));
    // Bare mesh files work too, with their computed centerline.
    let o = colonav(&["inspect-model", d.join("meshes/c0.stl").to_str().unwrap(), "--png", d.join("c0.png").to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("computed from the mesh"), "{}", stdout(&o));
}

#[test]
fn bad_mesh_is_one_clear_line_naming_the_file() {
    let d = scratch("bad-mesh");
    let mesh = d.join("wall.obj");
    fs::write(&mesh, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let o = colonav(&["inspect-model", mesh.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("wall.obj") && e.contains("implausible colon lumen"), "{e}");
    assert_eq!(e.trim().lines().count(), 1, "one line: {e}");
    // A name that is no model, config or mesh is a usage error, as for `--model`.
    let o = colonav(&["inspect-model", "c7"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("unknown colon model `c7`; expected one of c0, c1, c2"), "{}", stderr(&o));
}

fn hash_line(ckpt: &Path, key: &str) -> String {
    let o = colonav(&["inspect", ckpt.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    text.lines().find(|l| l.starts_with(key)).unwrap_or_else(|| panic!("no `{key}` in {text}")).to_string()
}

#[test]
fn set_overrides_reach_the_resolved_config_and_their_errors_are_one_line() {
    let d = scratch("set");
    let cfg = tiny_config(&d);
    let c = cfg.to_str().unwrap();
    let run = d.join("run");
    let o = colonav(&["train", c, "--deterministic", "--quiet", "--max-updates", "1", "--out", run.to_str().unwrap(), "--set", "ppo.gamma=0.97", "--set", "reward.horizon_steps=35"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let resolved = fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(resolved.contains("gamma = 0.97") && resolved.contains("horizon_steps = 35"), "{resolved}");
    // A bad key or value: the same one line as in the file, naming the --set.
    for (set, field, why) in [
        ("ppo.gamma=1.5", "field `ppo.gamma`", "is outside [0, 1]"),
        ("ppo.gama=0.5", "field `ppo.gama`", "unknown field `gama`"),
        ("camera.width=wide", "field `camera.width`", "invalid type: string \"wide\""),
        ("seed.x=1", "field `seed`", "not a table"),
    ] {
        let o = colonav(&["train", c, "--deterministic", "--quiet", "--out", d.join("never").to_str().unwrap(), "--set", set]);
        assert_eq!(o.status.code(), Some(1), "{set}");
        let e = stderr(&o);
        assert!(e.contains("tiny.toml") && e.contains(field) && e.contains(why) && e.contains(&format!("(from --set {set})")), "{set}: {e}");
        assert_eq!(e.trim().lines().count(), 1, "one line: {e}");
    }
    let o = colonav(&["train", c, "--set", "gamma"]);
    assert_eq!(o.status.code(), Some(2), "KEY=VALUE is checked as usage: {}", stderr(&o));
    // Resuming with another --set is a config change like any other.
    let o = colonav(&["train", c, "--deterministic", "--quiet", "--max-updates", "2", "--resume", "latest", "--out", run.to_str().unwrap(), "--set", "ppo.gamma=0.9", "--set", "reward.horizon_steps=35"]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("ppo.gamma (0.97 → 0.9)"), "{e}");
    // The same --set resumes; train.video_every may change on resume.
    let o = colonav(&["train", c, "--deterministic", "--quiet", "--max-updates", "2", "--resume", "latest", "--out", run.to_str().unwrap(), "--set", "ppo.gamma=0.97", "--set", "reward.horizon_steps=35", "--set", "train.video_every=2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    // datagen and eval take --set too.
    let o = colonav(&["datagen", "--set", "camera.fov_deg=200", "--out", d.join("set").to_str().unwrap(), "--count", "1"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("camera.fov_deg") && stderr(&o).contains("--set camera.fov_deg=200"), "{}", stderr(&o));
    let o = colonav(&["eval", run.to_str().unwrap(), "--episodes", "1", "--set", "reward.horizon_steps=12", "--out", d.join("ep.jsonl").to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ep: serde_json::Value = serde_json::from_str(fs::read_to_string(d.join("ep.jsonl")).unwrap().lines().next().unwrap()).unwrap();
    assert!(ep["steps"].as_u64().unwrap() <= 12, "the override shortened the episode: {ep}");
}

#[test]
fn any_env_layout_works_with_a_minibatch_count_and_a_bad_one_is_one_line() {
    let d = scratch("layout");
    let cfg = tiny_config(&d);
    let c = cfg.to_str().unwrap();
    // An explicit minibatch size that does not divide the new batch: one line, pointing to the count.
    let o = colonav(&["train", c, "--deterministic", "--quiet", "--envs", "3", "--out", d.join("a").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("ppo.minibatch_size") && e.contains("ppo.num_minibatches") && e.trim().lines().count() == 1, "{e}");
    // As a count, the minibatch follows the layout: 3 env actors of 1 env, actor engine.
    let out = d.join("b");
    let o = colonav(&[
        "train", c, "--quiet", "--transport", "crossbeam", "--env-actors", "3", "--envs-per-actor", "1", "--max-updates", "1",
        "--set", "ppo.num_minibatches=2", "--out", out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let resolved = fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(resolved.contains("minibatch_size = 24") && resolved.contains("envs = 3"), "{resolved}");
    // A count that cannot divide the batch (3 envs × 16 steps = 48) is one line naming it.
    let o = colonav(&["train", c, "--deterministic", "--quiet", "--envs", "3", "--set", "ppo.num_minibatches=5", "--out", d.join("c").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("ppo.num_minibatches") && e.contains("= 5") && e.contains("48"), "{e}");
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    // `--envs N --env-actors K` shares N envs out among K actors; K must divide N.
    let out = d.join("shared");
    let o = colonav(&["train", c, "--envs", "8", "--env-actors", "2", "--set", "ppo.num_minibatches=1", "--max-updates", "0", "--quiet", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let resolved = fs::read_to_string(out.join("config.toml")).unwrap();
    assert!(resolved.contains("envs = 8") && resolved.contains("env_actors = 2") && resolved.contains("minibatch_size = 128"), "{resolved}");
    let never = d.join("never");
    for (args, want) in [
        (&["--envs", "5", "--env-actors", "2"][..], "field `runtime.env_actors`: = 2 must divide train.envs = 5"),
        (&["--env-actors", "0"][..], "(from --env-actors 0)"),
        (&["--env-actors", "65", "--envs-per-actor", "1"][..], "field `runtime.env_actors`: = 65 is outside [1, 64]"),
    ] {
        let mut argv = vec!["train", c, "--set", "ppo.num_minibatches=1", "--quiet", "--out", never.to_str().unwrap()];
        argv.extend_from_slice(args);
        let o = colonav(&argv);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let e = stderr(&o);
        assert!(e.contains(want) && !e.contains("minibatch") && e.trim().lines().count() == 1, "{args:?}: {e}");
    }
    // The shipped quickstart scales without editing: 2 × 4 resolves.
    let o = colonav(&["train", configs_dir().join("quickstart.toml").to_str().unwrap(), "--env-actors", "2", "--envs-per-actor", "4", "--max-updates", "0", "--quiet", "--out", d.join("q").to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(fs::read_to_string(d.join("q/config.toml")).unwrap().contains("minibatch_size = 256"));
}

#[test]
fn init_from_takes_weights_and_normalisers_and_refuses_another_network() {
    let d = scratch("init-from");
    let cfg = tiny_config(&d);
    let c = cfg.to_str().unwrap();
    let src = d.join("src");
    let o = colonav(&["train", c, "--deterministic", "--quiet", "--max-updates", "2", "--out", src.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let src_ckpt = src.join("checkpoints/ckpt-0000000002.cnav");
    // A new run with another config (reward, seed) from the trained policy; no update yet.
    let dst = d.join("dst");
    let o = colonav(&[
        "train", c, "--deterministic", "--quiet", "--max-updates", "0", "--init-from", src.to_str().unwrap(), "--seed", "9",
        "--set", "reward.horizon_steps=60", "--out", dst.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let start = dst.join("checkpoints/ckpt-0000000000.cnav");
    for key in ["weights hash", "normalizer hash"] {
        assert_eq!(hash_line(&start, key), hash_line(&src_ckpt, key), "{key} carried over");
    }
    assert_eq!(hash_line(&start, "env steps"), "env steps       0");
    assert!(hash_line(&start, "optimizer       ").contains("step 0"), "fresh optimizer");
    assert_ne!(hash_line(&start, "config hash"), hash_line(&src_ckpt, "config hash"));
    let run: serde_json::Value = serde_json::from_str(&fs::read_to_string(dst.join("run.json")).unwrap()).unwrap();
    let init = &run["init_from"];
    assert!(init["checkpoint"].as_str().unwrap().ends_with("ckpt-0000000002.cnav"), "{run}");
    assert_eq!(init["updates"], 2);
    assert!(hash_line(&src_ckpt, "weights hash").ends_with(init["weights_hash"].as_str().unwrap()), "{run}");
    // It trains on (actor engine too), and a resume keeps the record.
    let o = colonav(&["train", c, "--deterministic", "--quiet", "--max-updates", "1", "--resume", "latest", "--seed", "9", "--set", "reward.horizon_steps=60", "--out", dst.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let run: serde_json::Value = serde_json::from_str(&fs::read_to_string(dst.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["init_from"]["updates"], 2, "{run}");
    let o = colonav(&["train", c, "--quiet", "--transport", "crossbeam", "--max-updates", "1", "--init-from", src_ckpt.to_str().unwrap(), "--out", d.join("actors").to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Another network: one line naming the field and the source.
    let o = colonav(&["train", c, "--deterministic", "--quiet", "--init-from", src_ckpt.to_str().unwrap(), "--set", "ppo.hidden=[32, 32]", "--out", d.join("bad").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("cannot initialise from") && e.contains("ckpt-0000000002.cnav") && e.contains("ppo.hidden ([128, 64] → [32, 32])"), "{e}");
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    let o = colonav(&["train", c, "--init-from", src_ckpt.to_str().unwrap(), "--resume", "latest"]);
    assert_eq!(o.status.code(), Some(2), "--init-from and --resume exclude each other");
}

/// Frames of a GIF file.
fn gif_frames(path: &Path) -> (usize, (u16, u16)) {
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts.read_info(fs::File::open(path).unwrap()).unwrap();
    let mut n = 0;
    let mut size = (0, 0);
    while let Some(f) = dec.read_next_frame().unwrap() {
        size = (f.width, f.height);
        n += 1;
    }
    (n, size)
}

#[test]
fn eval_video_has_one_frame_per_step_as_gif_and_mp4() {
    let d = scratch("video");
    let run = tiny_run(&d, "run", 1);
    let jsonl = d.join("ep.jsonl");
    let gif = d.join("v/episode.gif");
    let o = colonav(&["eval", run.to_str().unwrap(), "--episodes", "1", "--video", gif.to_str().unwrap(), "--out", jsonl.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let ep: serde_json::Value = serde_json::from_str(fs::read_to_string(&jsonl).unwrap().lines().next().unwrap()).unwrap();
    let steps = ep["steps"].as_u64().unwrap() as usize;
    let (frames, size) = gif_frames(&gif);
    assert_eq!(frames, steps, "one frame per step of episode 0");
    // 24×24 camera, panels scaled ×10: RGB | depth | overlay.
    assert_eq!(size, (3 * 240, 240));
    // An independent decoder (ffmpeg's) reads both files whole: codec, size, frame count, rate (1 / robot.dt_s).
    let probe = |file: &Path| {
        let o = Command::new("ffprobe")
            .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
            .args(["-show_entries", "stream=codec_name,width,height,nb_read_frames,avg_frame_rate", "-of", "csv=p=0"])
            .arg(file)
            .output()
            .expect("ffprobe (scripts/setup.sh installs ffmpeg)");
        assert!(o.status.success() && o.stderr.is_empty(), "ffprobe {}: {}", file.display(), String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).trim().to_string()
    };
    assert_eq!(probe(&gif), format!("gif,720,240,10/1,{steps}"), "codec,width,height,rate,frames of {}", gif.display());
    let mp4 = d.join("v/episode.mp4");
    let o = colonav(&["eval", run.to_str().unwrap(), "--episodes", "1", "--video", mp4.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(probe(&mp4), format!("h264,720,240,10/1,{steps}"), "codec,width,height,rate,frames of {}", mp4.display());
    let o = colonav(&["eval", run.to_str().unwrap(), "--episodes", "1", "--video", d.join("v.avi").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains(".gif or .mp4"), "{}", stderr(&o));
}

#[test]
fn video_every_records_training_episodes_into_the_run_directory() {
    let d = scratch("video-every");
    let cfg = tiny_config(&d);
    for (engine, extra) in [("sync", vec!["--deterministic"]), ("actors", vec!["--transport", "crossbeam"])] {
        let run = d.join(engine);
        let mut args = vec!["train", cfg.to_str().unwrap(), "--quiet", "--max-updates", "2", "--set", "train.video_every=1", "--out", run.to_str().unwrap()];
        args.extend(extra);
        let o = colonav(&args);
        assert!(o.status.success(), "{engine}: {}", stderr(&o));
        // The last version is always recorded; the sync trainer records each.
        let last = run.join("videos/update-0000002.gif");
        assert!(gif_frames(&last).0 > 0, "{engine}: {}", last.display());
        if engine == "sync" {
            assert!(gif_frames(&run.join("videos/update-0000001.gif")).0 > 0);
        }
        let resolved = fs::read_to_string(run.join("config.toml")).unwrap();
        assert!(resolved.contains("video_every = 1"), "{engine}: the resolved config shows the --set: {resolved}");
    }
}

#[test]
fn every_command_names_a_colon_the_same_way() {
    let d = scratch("colon-forms");
    let mesh = d.join("c1.stl");
    let o = colonav(&["export-model", "c1", "--out", mesh.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let builtin_cfg = configs_dir().join("colon_builtin.toml");
    let tiny = tiny_config(&d);
    // Directories by index: two of the paths may have the same length (it depends on the checkout's path).
    for (i, model) in ["c1", builtin_cfg.to_str().unwrap(), mesh.to_str().unwrap()].into_iter().enumerate() {
        let png = d.join("r.png");
        let o = colonav(&["render", "--model", model, "--width", "16", "--height", "16", "--out", png.to_str().unwrap()]);
        assert!(o.status.success(), "render {model}: {}", stderr(&o));
        let o = colonav(&["inspect-model", model, "--png", png.to_str().unwrap(), "--size", "100"]);
        assert!(o.status.success(), "inspect-model {model}: {}", stderr(&o));
        let o = colonav(&["datagen", "--model", model, "--count", "1", "--width", "16", "--height", "16", "--out", d.join(format!("set-{i}")).to_str().unwrap()]);
        assert!(o.status.success(), "datagen {model}: {}", stderr(&o));
        let run = d.join(format!("run-{i}"));
        let o = colonav(&["train", tiny.to_str().unwrap(), "--model", model, "--deterministic", "--quiet", "--max-updates", "0", "--out", run.to_str().unwrap()]);
        assert!(o.status.success(), "train {model}: {}", stderr(&o));
        let resolved = fs::read_to_string(run.join("config.toml")).unwrap();
        let want = if model.ends_with(".stl") { format!("path = \"{model}\"") } else { "model = \"c1\"".to_string() };
        assert!(resolved.contains(&want), "train --model {model}: {resolved}");
    }
    let o = colonav(&["render", "--model", "c1", "--unit-mm", "10", "--out", d.join("x.png").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--unit-mm") && stderr(&o).contains("mesh file"), "{}", stderr(&o));
    let o = colonav(&["eval", "--expert", "--model", "c9"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("c0, c1, c2") && stderr(&o).contains(".stl"), "{}", stderr(&o));
    let o = colonav(&["render", "--model", d.join("missing.obj").to_str().unwrap(), "--out", d.join("x.png").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("missing.obj") && stderr(&o).trim().lines().count() == 1, "{}", stderr(&o));
}

/// A sweep file `name.toml` in `dir` over a tiny base config: reward stages
/// 1–4 × seeds 1–2 (8 cells of `steps` env steps), evaluated on one C1
/// episode, output in `dir/name/`.
fn tiny_sweep(dir: &Path, name: &str, steps: u32) -> PathBuf {
    fs::write(
        dir.join("sweep_base.toml"),
        "name = \"b\"\n[camera]\nwidth = 16\nheight = 16\n[train]\nenvs = 2\ncheckpoint_every = 1\n\
         [ppo]\nhorizon = 16\nminibatch_size = 32\n[reward]\nhorizon_steps = 30\n",
    )
    .unwrap();
    let mut text = format!(
        "name = \"{name}\"\nbase = \"sweep_base.toml\"\nout = \"{name}\"\nseeds = [1, 2]\ntotal_steps = {steps}\n\
         [eval]\nmodels = [\"c1\"]\nepisodes = 1\n"
    );
    for k in 1..=4 {
        text.push_str(&format!("[[variant]]\nname = \"s{k}\"\nreward_stage = {k}\n"));
    }
    let file = dir.join(format!("{name}.toml"));
    fs::write(&file, text).unwrap();
    file
}

/// `colonav sweep --list` lists every cell and the evaluation colons, and a
/// reader that goes away before reading it (`| head`) ends it quietly:
/// exit 0, no panic on the closed pipe.
#[test]
fn sweep_list_shows_every_cell_and_a_closed_pipe_is_not_a_panic() {
    let d = scratch("sweep_list");
    let file = tiny_sweep(&d, "listed", 64);
    let o = colonav(&["sweep", file.to_str().unwrap(), "--list"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.starts_with("sweep listed: 8 runs, 0 done, 8 to do"), "{text}");
    assert_eq!(text.lines().filter(|l| l.contains(" to do")).count(), 9, "{text}");
    assert!(text.contains("training colon c0") && text.contains("  c1 "), "{text}");
    // The read end closed before the listing is written.
    let mut child = colonav_cmd(&["sweep", file.to_str().unwrap(), "--list"]).stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success() && !stderr(&o).contains("panicked"), "{:?}: {}", o.status, stderr(&o));
    assert!(!d.join("listed").exists(), "--list trains nothing");
}

/// `colonav sweep` processes started together on one sweep file; waits for all.
fn sweeps_together(file: &Path, extra: &[&[&str]]) {
    let children: Vec<_> = extra
        .iter()
        .map(|x| {
            let mut args = vec!["sweep", file.to_str().unwrap(), "--jobs", "1"];
            args.extend_from_slice(x);
            colonav_cmd(&args).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped()).spawn().unwrap()
        })
        .collect();
    for c in children {
        let o = c.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
    }
}

/// The cells each invocation recorded in `sweep.json` as run by it.
fn cells_run(out: &Path) -> Vec<u64> {
    let doc: serde_json::Value = serde_json::from_str(&fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    doc["invocations"].as_array().unwrap().iter().map(|i| i["runs_done"].as_u64().unwrap()).collect()
}

/// results.csv without the wall-time column (the only one runs may differ in).
fn results_without_wall_time(out: &Path) -> Vec<String> {
    let text = fs::read_to_string(out.join("results.csv")).unwrap();
    let wall = text.lines().next().unwrap().split(',').position(|h| h == "train_wall_s").unwrap();
    text.lines().map(|l| l.split(',').enumerate().filter(|(i, _)| *i != wall).map(|(_, x)| x).collect::<Vec<_>>().join(",")).collect()
}

/// Files named like a claim anywhere under `dir`.
fn claim_files(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).unwrap().filter_map(|e| e.ok()) {
            let (p, name) = (e.path(), e.file_name().to_string_lossy().into_owned());
            if p.is_dir() {
                stack.push(p);
            } else if name.contains("claim.lock") || name.starts_with(".sweep.lock") {
                found.push(p);
            }
        }
    }
    found
}

#[test]
fn sweep_processes_sharing_a_directory_run_every_cell_once_and_shards_merge_to_one_table() {
    let d = scratch("sweep_share");
    // Reference: one process, every cell.
    let one = tiny_sweep(&d, "one", 64);
    sweeps_together(&one, &[&[]]);
    let reference = results_without_wall_time(&d.join("one"));
    assert_eq!(reference.len(), 1 + 8, "header + 8 cells × C1");
    // Two processes on the same directory, no shards: claims share the work out.
    let two = tiny_sweep(&d, "two", 64);
    sweeps_together(&two, &[&[], &[]]);
    let ran = cells_run(&d.join("two"));
    assert_eq!((ran.len(), ran.iter().sum::<u64>()), (2, 8), "each cell ran once: {ran:?}");
    assert_eq!(results_without_wall_time(&d.join("two")), reference, "the same table as one process");
    // Two machines' shards (here two processes): 4 cells each, one table.
    let sharded = tiny_sweep(&d, "sharded", 64);
    sweeps_together(&sharded, &[&["--shard", "1/2"], &["--shard", "2/2"]]);
    assert_eq!(cells_run(&d.join("sharded")), [4, 4]);
    assert_eq!(results_without_wall_time(&d.join("sharded")), reference, "merged shards: the same table");
    assert!(claim_files(&d).is_empty(), "claims are removed: {:?}", claim_files(&d));
    let o = colonav(&["report", d.join("sharded").to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = colonav(&["sweep", sharded.to_str().unwrap(), "--shard", "3/2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--shard") && stderr(&o).contains("expected i/N"), "{}", stderr(&o));
}

#[test]
fn a_killed_sweep_process_leaves_a_claim_that_goes_stale_and_its_cell_is_finished_elsewhere() {
    let d = scratch("sweep_stale");
    let file = tiny_sweep(&d, "s", 4096);
    let out = d.join("s");
    let first_claim = out.join("runs/s1/seed-1/claim.lock");
    let mut victim = colonav_cmd(&["sweep", file.to_str().unwrap(), "--jobs", "1"]).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap();
    let t0 = std::time::Instant::now();
    while !(first_claim.exists() && out.join("runs/s1/seed-1/checkpoints").read_dir().is_ok_and(|mut r| r.next().is_some())) {
        assert!(t0.elapsed().as_secs() < 120, "the first cell never started");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    victim.kill().unwrap(); // SIGKILL: no clean-up, the claim stays
    victim.wait().unwrap();
    assert!(first_claim.exists());
    // A live-looking claim is left alone…
    let o = colonav(&["sweep", file.to_str().unwrap(), "--only", "s1", "--stale-claim-s", "600"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("running elsewhere"), "{}", String::from_utf8_lossy(&o.stdout));
    assert!(!out.join("runs/s1/seed-1/done.json").exists());
    // …and taken over once it has not been refreshed for the limit: the cell
    // resumes from the killed process's checkpoint and finishes.
    std::thread::sleep(std::time::Duration::from_secs(6));
    let o = colonav(&["sweep", file.to_str().unwrap(), "--only", "s1", "--stale-claim-s", "5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("took over the stale claim"), "{}", stderr(&o));
    assert!(out.join("runs/s1/seed-1/done.json").exists() && out.join("runs/s1/seed-2/done.json").exists());
    assert!(claim_files(&d).is_empty(), "{:?}", claim_files(&d));
}

/// The committed navigation weights (models/, SHA-256 in models/SHA256SUMS)
/// are working depth models in the rollout setting (the navigation model in
/// bf16 at head 56, the fast one in int16 and int8 at head 56, the d9_in42
/// one in int16 at head 42): on 16 held-out C0 views (the first of the validation
/// set's seed, never trained on) the quantile target lands near the true one
/// and the gate agrees (committed figures on 200 views: 1.7–2.0 % error,
/// agreement 1.000).
#[test]
fn the_committed_navigation_weights_predict_the_target_on_held_out_c0_views() {
    let d = scratch("committed_weights");
    let set = d.join("c0_val16");
    let o = colonav(&["datagen", "--model", "c0", "--count", "16", "--seed", "22", "--out", set.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    for (file, engine, head) in [("depth_c0_depthcolnet_nav", "bf16", "56"), ("depth_c0_depthcolnet_fast", "int16", "56"), ("depth_c0_depthcolnet_fast", "int8", "56"), ("depth_c0_depthcolnet_d9_in42", "int16", "42")] {
        let weights = configs_dir().parent().unwrap().join(format!("models/{file}.safetensors"));
        assert!(weights.exists(), "{} is committed", weights.display());
        let json = d.join(format!("eval-{file}-{engine}.json"));
        let o = colonav(&["depth-eval", "--weights", weights.to_str().unwrap(), "--data", set.to_str().unwrap(), "--engine", engine, "--head-size", head, "--json", json.to_str().unwrap()]);
        assert!(o.status.success(), "{file} {engine}: {}", stderr(&o));
        let v: serde_json::Value = serde_json::from_str(&fs::read_to_string(&json).unwrap()).unwrap();
        let r = &v["results"][0];
        let (abs_rel, err, gate) = (r["metrics"]["abs_rel"].as_f64().unwrap(), r["target"]["mean_error"].as_f64().unwrap(), r["target"]["gate_agreement"].as_f64().unwrap());
        assert!(abs_rel < 0.12 && err < 0.04 && gate >= 0.9, "{file} {engine}: Abs.Rel {abs_rel}, target error {err}, gate agreement {gate}");
    }
}

/// `scripts/install_models.sh` (run on a copy of the repository layout with
/// small stand-in weight files): installs what `models/SHA256SUMS` lists,
/// is idempotent, refuses to overwrite other weights without `--force`, and
/// refuses a models/ directory whose files do not match their sums.
#[test]
fn install_models_checks_sums_and_never_overwrites_other_weights_silently() {
    let d = scratch("install_models");
    let repo = configs_dir().parent().unwrap().to_path_buf();
    fs::create_dir_all(d.join("scripts")).unwrap();
    fs::create_dir_all(d.join("models")).unwrap();
    fs::copy(repo.join("scripts/install_models.sh"), d.join("scripts/install_models.sh")).unwrap();
    fs::write(d.join("models/tiny_a.safetensors"), b"weights a").unwrap();
    fs::write(d.join("models/tiny_b.safetensors"), b"weights b").unwrap();
    let sums = Command::new("sha256sum").args(["tiny_a.safetensors", "tiny_b.safetensors"]).current_dir(d.join("models")).output().unwrap();
    assert!(sums.status.success());
    fs::write(d.join("models/SHA256SUMS"), &sums.stdout).unwrap();
    let install = |extra: &[&str]| Command::new("bash").arg(d.join("scripts/install_models.sh")).args(extra).output().unwrap();
    let o = install(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let a = d.join("runs/depth/tiny_a/last.safetensors");
    assert_eq!(fs::read(&a).unwrap(), b"weights a");
    assert_eq!(fs::read(d.join("runs/depth/tiny_b/last.safetensors")).unwrap(), b"weights b");
    let o = install(&[]);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("already"), "{}", String::from_utf8_lossy(&o.stdout));
    // Weights the user rebuilt are not replaced silently.
    fs::write(&a, b"my own weights").unwrap();
    let o = install(&[]);
    assert!(!o.status.success() && stderr(&o).contains("--force"), "{}", stderr(&o));
    assert_eq!(fs::read(&a).unwrap(), b"my own weights");
    let o = install(&["--force"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(fs::read(&a).unwrap(), b"weights a");
    // A damaged models/ file is refused before anything is copied.
    fs::write(d.join("models/tiny_b.safetensors"), b"damaged").unwrap();
    fs::remove_dir_all(d.join("runs")).unwrap();
    let o = install(&[]);
    assert!(!o.status.success() && stderr(&o).contains("SHA256SUMS"), "{}", stderr(&o));
    assert!(!d.join("runs").exists(), "nothing installed from a damaged models/");
}

/// `scripts/run_tests.py` (what `scripts/test.sh` pipes cargo's messages
/// into) holds an integration test until the workspace's binaries are built:
/// cargo may report an integration test before it links the `colonav` binary
/// the test runs (on a cold build the binary is its last artifact; CI once
/// failed with every test's `run colonav: NotFound`). Stand-in executables
/// record whether the binary's marker existed when they ran; a test-mode
/// binary (kind `bin`) is not held.
#[test]
fn the_test_runner_starts_integration_tests_only_after_the_binaries_are_built() {
    use std::io::Write;
    let d = scratch("run_tests_order");
    let repo = configs_dir().parent().unwrap().to_path_buf();
    let marker = d.join("colonav-linked");
    let fake = |name: &str| {
        let p = d.join(name);
        let script = format!(
            "#!/usr/bin/env bash\nif [ -e '{m}' ]; then echo after >> '{log}'; else echo before >> '{log}'; fi\necho 'test result: ok. 1 passed'\n",
            m = marker.display(),
            log = d.join(format!("{name}.log")).display()
        );
        fs::write(&p, script).unwrap();
        Command::new("chmod").arg("+x").arg(&p).status().unwrap();
        p
    };
    let (integ, unit) = (fake("integration"), fake("unit"));
    let pkg = format!("path+file://{}#colonav-actors@0.1.0", repo.join("actors").display());
    let manifest = repo.join("actors/Cargo.toml");
    let artifact = |kind: &str, name: &str, test: bool, exe: &Path| {
        serde_json::json!({"reason": "compiler-artifact", "package_id": pkg, "manifest_path": manifest, "target": {"kind": [kind], "name": name, "src_path": "x.rs"}, "profile": {"test": test}, "executable": exe, "fresh": false}).to_string() + "\n"
    };
    let mut runner = Command::new("python3")
        .arg(repo.join("scripts/run_tests.py"))
        .args(["--logs".as_ref(), d.join("logs").as_os_str()])
        .current_dir(&repo)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run scripts/run_tests.py");
    let mut stdin = runner.stdin.take().unwrap();
    stdin.write_all(artifact("test", "integration", true, &integ).as_bytes()).unwrap();
    stdin.write_all(artifact("bin", "colonav", true, &unit).as_bytes()).unwrap();
    stdin.flush().unwrap();
    // The test-mode binary runs now; the integration test must not.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while !d.join("unit.log").exists() {
        assert!(std::time::Instant::now() < deadline, "the test-mode binary was not started");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    fs::write(&marker, b"").unwrap();
    stdin.write_all(artifact("bin", "colonav", false, &d.join("colonav")).as_bytes()).unwrap();
    stdin.write_all(b"{\"reason\": \"cargo-exit\", \"status\": 0}\n").unwrap();
    drop(stdin);
    let o = runner.wait_with_output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}\n{}", stderr(&o));
    assert_eq!(fs::read_to_string(d.join("integration.log")).unwrap(), "after\n", "the integration test ran before the binary was built:\n{out}");
    assert_eq!(fs::read_to_string(d.join("unit.log")).unwrap(), "before\n");
    assert!(out.contains("waiting for colonav") && out.contains("2 test binaries"), "{out}");
}

/// `colonav bench-depth` prints its tables as it measures; a reader that has
/// gone (`| head`) ends it quietly — exit 0, no panic (before `outln!`, the
/// first table row panicked on the closed pipe, exit 101).
#[test]
fn bench_depth_into_a_closed_pipe_is_not_a_panic() {
    let args = ["bench-depth", "--threads", "1", "--models", "cpu_base", "--impls", "int16", "--batches", "1", "--seconds", "0.02", "--repeats", "1"];
    let o = colonav_cmd(&args).env("RAYON_NUM_THREADS", "1").output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.starts_with("load average:") && text.contains("| cpu_base | int16 |"), "{text}");
    let mut child = colonav_cmd(&args).env("RAYON_NUM_THREADS", "1").stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    drop(child.stdout.take());
    let closed = child.wait_with_output().unwrap();
    assert!(closed.status.success() && !stderr(&closed).contains("panicked"), "bench-depth into a closed pipe: {:?}: {}", closed.status, stderr(&closed));
}
