//! The logger actor: everything observable about a run goes through it —
//! the MCAP file (sampled frames, poses, targets, the colon, metrics),
//! `metrics.csv` and TensorBoard ([`TrainLog`]) and the terminal progress
//! display (steps, steps/s, return, success, ETA).
//!
//! A log file that cannot be written (disk full, file size limit) is
//! dropped with one line on stderr; training goes on. The MCAP file is
//! then left as it was after its last complete chunk.

use std::time::Duration;

use colonav::ppo::codec::Reader;
use colonav::train::IterationStats;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Value, json};

use super::RunPlan;
use super::mcap_log::{McapLog, raw_image, stamp};
use super::train_log::{TrainLog, episode_scalars};
use super::transport::{Endpoint, Topic};
use super::wire::{Control, now_ns};

/// What the logger saw, for the run summary and `colonav bench`.
#[derive(Debug, Default, Clone)]
pub struct LoggerSummary {
    /// The last update's statistics.
    pub last: Option<IterationStats>,
    /// Steps per second at the last update.
    pub sps: f64,
    /// Learner's share of wall time at the last update.
    pub learner_share: f64,
    /// Largest policy lag seen (updates).
    pub max_policy_lag: u64,
    /// Round trips env → inference → env, µs.
    pub round_trip_us: Vec<u32>,
    /// One-way reply transport latency, µs.
    pub reply_transport_us: Vec<u32>,
    /// One-way frame-batch transport latency, µs.
    pub frames_transport_us: Vec<u32>,
    /// Env actors' busy time (step + render + bookkeeping), s.
    pub env_busy_s: f64,
    /// Env actors' time waiting for replies, s.
    pub env_wait_s: f64,
    /// Frame payload bytes copied on the way from the renderer to the
    /// inference actor (all env actors) and out of the transport by its
    /// perception (staged RGB, decoded unaligned depth; as of the inference
    /// actor's last once-a-second report).
    pub frame_bytes_copied: u64,
    /// Fragment payload bytes copied on the way from the env actors' rollout
    /// stores into the learner's batch (encode, loan, decode, assembly).
    pub fragment_bytes_copied: u64,
    /// Inference forward passes and rows (batch occupancy).
    pub inference_batches: u64,
    /// Rows over all forward passes.
    pub inference_rows: u64,
    /// Inference time perceiving frames, s.
    pub inference_perceive_s: f64,
    /// Inference time in the policy, s.
    pub inference_policy_s: f64,
    /// Episodes logged.
    pub episodes: u64,
    /// Frames logged to MCAP.
    pub frames_logged: u64,
    /// Fragment latency, env actor send → learner receive, µs: env actors of the learner's host.
    pub fragment_local_us: Vec<u32>,
    /// The same for env actors on rollout hosts (iceoryx2, Zenoh over TCP, iceoryx2).
    pub fragment_remote_us: Vec<u32>,
}

/// Runs the logger until `Stop`; the MCAP file is complete when it returns.
pub fn run(plan: &RunPlan, ep: &dyn Endpoint, quiet: bool, on_ready: &mut dyn FnMut()) -> anyhow::Result<LoggerSummary> {
    let cfg = &plan.cfg;
    let mut stats = ep.subscriber(Topic::Stats, 256)?;
    let mut samples = ep.subscriber(Topic::Samples, 16)?;
    let mut control = ep.subscriber(Topic::Control, 16)?;
    let mut waiter = ep.waiter()?;
    on_ready();
    let mut log = Mcap(match McapLog::create(&mcap_path(&plan.run_dir)) {
        Ok(l) => Some(l),
        Err(e) => {
            eprintln!("warning: {e:#}; no MCAP log is written (training goes on)");
            None
        }
    });
    let start_steps = plan.start_updates * (cfg.train.envs * cfg.ppo.horizon) as u64;
    let resume_row = plan.resume_row.as_deref().and_then(|b| {
        let v: Value = serde_json::from_slice(b).ok()?;
        Some((serde_json::from_value::<IterationStats>(v["it"].clone()).ok()?, v["sps"].as_f64().unwrap_or(0.0)))
    });
    let mut train_log = TrainLog::open(&plan.run_dir, plan.start_updates, start_steps, resume_row);
    log.write_scene(cfg);
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(plan.total_updates) };
    bar.set_style(
        ProgressStyle::with_template("{spinner} train {pos}/{len} updates [{bar:30}] eta {eta} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_position(plan.start_updates);
    let mut sum = LoggerSummary::default();
    let mut inference_last = (0u64, 0u64, 0.0f64, 0.0f64);
    let mut inference_bytes_copied = 0u64;

    let mut stop = false;
    loop {
        let mut got = false;
        while let Some(msg) = stats.recv_bytes()? {
            got = true;
            let v: Value = match serde_json::from_slice(&msg) {
                Ok(v) => v,
                Err(_) => continue,
            };
            let ns = now_ns();
            match v["kind"].as_str() {
                Some("update") => {
                    let it: IterationStats = serde_json::from_value(v["it"].clone())?;
                    let sps = v["sps"].as_f64().unwrap_or(0.0);
                    train_log.update(&it, sps);
                    sum.sps = sps;
                    sum.learner_share = v["learner_share"].as_f64().unwrap_or(0.0);
                    sum.fragment_bytes_copied += v["fragment_bytes_copied"].as_u64().unwrap_or(0);
                    sum.max_policy_lag = sum.max_policy_lag.max(v["max_policy_lag"].as_u64().unwrap_or(0));
                    extend_u32(&mut sum.fragment_local_us, &v["fragment_local_us"]);
                    extend_u32(&mut sum.fragment_remote_us, &v["fragment_remote_us"]);
                    bar.set_position(it.updates);
                    let w = it.window;
                    bar.set_message(format!(
                        "{:.0} steps/s | return {:.1} | success {:.0}% | progress {:.0}%",
                        sps,
                        w.mean_return,
                        100.0 * w.success_rate,
                        100.0 * w.mean_progress
                    ));
                    if quiet {
                        eprintln!(
                            "update {} steps {} sps {:.0} return {:.2} success {:.2} progress {:.2} kl {:.4} lr {:.2e}",
                            it.updates, it.env_steps, sps, w.mean_return, w.success_rate, w.mean_progress, it.update.kl, it.update.lr
                        );
                    }
                    log.write("/metrics/update", ns, &json!({"timestamp": stamp(ns), "sps": sps, "it": v["it"], "learner_share": v["learner_share"], "max_policy_lag": v["max_policy_lag"]}));
                    sum.last = Some(it);
                }
                Some("episode") => {
                    sum.episodes += 1;
                    if let (Some(step), Ok(m)) = (v["env_steps"].as_u64(), serde_json::from_value(v["metrics"].clone())) {
                        let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
                        train_log.episode(step, episode_scalars(f("return"), f("length"), v["success"].as_bool().unwrap_or(false), f("progress"), &m));
                    }
                    let mut e = v.clone();
                    e["timestamp"] = stamp(ns);
                    log.write("/metrics/episode", ns, &e);
                }
                Some("env_timing") => {
                    sum.env_busy_s += v["busy_s"].as_f64().unwrap_or(0.0);
                    sum.env_wait_s += v["wait_s"].as_f64().unwrap_or(0.0);
                    sum.frame_bytes_copied += v["frames_bytes_copied"].as_u64().unwrap_or(0);
                    sum.fragment_bytes_copied += v["fragment_bytes_copied"].as_u64().unwrap_or(0);
                    extend_u32(&mut sum.round_trip_us, &v["round_trip_us"]);
                    extend_u32(&mut sum.reply_transport_us, &v["reply_transport_us"]);
                    let mut r = v.clone();
                    r["timestamp"] = stamp(ns);
                    r.as_object_mut().map(|o| {
                        o.remove("round_trip_us");
                        o.remove("reply_transport_us")
                    });
                    log.write("/metrics/runtime", ns, &r);
                }
                Some("inference") => {
                    // Cumulative counters: keep the newest.
                    inference_last = (
                        v["batches"].as_u64().unwrap_or(0),
                        v["rows"].as_u64().unwrap_or(0),
                        v["perceive_s"].as_f64().unwrap_or(0.0),
                        v["policy_s"].as_f64().unwrap_or(0.0),
                    );
                    inference_bytes_copied = v["frames_bytes_copied"].as_u64().unwrap_or(0);
                    extend_u32(&mut sum.frames_transport_us, &v["frames_transport_us"]);
                    let mut r = v.clone();
                    r["timestamp"] = stamp(ns);
                    r.as_object_mut().map(|o| o.remove("frames_transport_us"));
                    log.write("/metrics/runtime", ns, &r);
                }
                Some("note") => {
                    // The supervisor's word on the run's hosts (lost, back, rolled back).
                    let text = v["text"].as_str().unwrap_or_default().to_string();
                    if quiet {
                        eprintln!("{text}");
                    } else {
                        bar.println(&text);
                        bar.set_message(text.split(';').next().unwrap_or_default().to_string());
                    }
                    log.write("/metrics/runtime", ns, &json!({"timestamp": stamp(ns), "kind": "note", "text": text}));
                }
                Some("checkpoint") => {
                    if quiet {
                        eprintln!("checkpoint {}", v["path"]);
                    }
                }
                _ => {}
            }
        }
        while let Some(msg) = samples.recv_bytes()? {
            got = true;
            let sample = Sample::decode(&msg)?;
            log.sample(&sample);
            if train_log.image_due() {
                let strip = super::tensorboard::frame_strip(sample.width as usize, sample.height as usize, sample.rgb, &sample.depth, sample.target);
                train_log.image("frames/rgb_depth_target", 3 * sample.width, sample.height, &strip);
            }
            sum.frames_logged += 1;
        }
        log.tick();
        if stop {
            break;
        }
        while let Some(msg) = control.recv_bytes()? {
            if Control::from_bytes(&msg) == Some(Control::Stop) {
                // One more pass: what was sent before Stop is queued already.
                stop = true;
            }
        }
        if !got && !stop {
            waiter.wait(Duration::from_millis(200))?;
        }
    }
    (sum.inference_batches, sum.inference_rows, sum.inference_perceive_s, sum.inference_policy_s) = inference_last;
    // Env actors report their frame copies as deltas; the inference actor's
    // (perception reading frames out of the transport) are cumulative.
    sum.frame_bytes_copied += inference_bytes_copied;
    bar.finish_and_clear();
    train_log.finish();
    log.finish();
    Ok(sum)
}

/// `run.mcap` for a run's first start, `run.2.mcap`, `run.3.mcap`, … for each resume.
pub fn mcap_path(run_dir: &std::path::Path) -> std::path::PathBuf {
    let first = run_dir.join("run.mcap");
    if !first.exists() {
        return first;
    }
    (2..).map(|i| run_dir.join(format!("run.{i}.mcap"))).find(|p| !p.exists()).expect("a free name")
}

/// Latency samples kept per kind: enough for p99 of a bench run, and memory
/// stays flat over a long run.
const MAX_SAMPLES: usize = 100_000;

fn extend_u32(dst: &mut Vec<u32>, v: &Value) {
    if let Some(a) = v.as_array() {
        let room = MAX_SAMPLES.saturating_sub(dst.len());
        dst.extend(a.iter().filter_map(|x| x.as_u64()).map(|x| x as u32).take(room));
    }
}

/// One sampled frame of env 0 as the env actor sends it.
struct Sample<'a> {
    meta: Value,
    width: u32,
    height: u32,
    rgb: &'a [u8],
    /// z-depth, mm.
    depth: Vec<f32>,
    /// Navigation target, pixels.
    target: (f32, f32),
    /// The raw depth bytes (f32 LE), for the MCAP image.
    depth_bytes: &'a [u8],
}

impl<'a> Sample<'a> {
    fn decode(msg: &'a [u8]) -> anyhow::Result<Self> {
        let mut r = Reader::new(msg);
        let meta = r.string("sample meta").map_err(|e| anyhow::anyhow!("sample: {}", e.0))?;
        let rgb = r.bytes("sample rgb").map_err(|e| anyhow::anyhow!("sample: {}", e.0))?;
        let depth_bytes = r.bytes("sample depth").map_err(|e| anyhow::anyhow!("sample: {}", e.0))?;
        let meta: Value = serde_json::from_str(&meta)?;
        let (width, height) = (meta["width"].as_u64().unwrap_or(0) as u32, meta["height"].as_u64().unwrap_or(0) as u32);
        let n = (width * height) as usize;
        anyhow::ensure!(rgb.len() == 3 * n && depth_bytes.len() == 4 * n, "sample: {width}×{height} frame with {} RGB and {} depth bytes", rgb.len(), depth_bytes.len());
        let depth = depth_bytes.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes"))).collect();
        let t = &meta["target"];
        let target = (t[0].as_f64().unwrap_or(0.0) as f32, t[1].as_f64().unwrap_or(0.0) as f32);
        Ok(Self { meta, width, height, rgb, depth, target, depth_bytes })
    }
}

/// Millimetres (the simulator) to metres (Foxglove's 3D panel).
const M_PER_MM: f64 = 1e-3;

fn point_m(p: &Value) -> Value {
    let c = |i: usize| p[i].as_f64().unwrap_or(0.0) * M_PER_MM;
    json!({"x": c(0), "y": c(1), "z": c(2)})
}

/// The run's MCAP file while it can be written; a failed write drops it
/// with one line on stderr (the file keeps its last complete chunk).
struct Mcap(Option<McapLog>);

impl Mcap {
    fn write(&mut self, topic: &str, ns: u64, msg: &Value) {
        self.with(|log| log.write(topic, ns, msg));
    }

    fn tick(&mut self) {
        self.with(McapLog::tick);
    }

    fn with(&mut self, f: impl FnOnce(&mut McapLog) -> anyhow::Result<()>) {
        if let Some(log) = &mut self.0 {
            if let Err(e) = f(log) {
                eprintln!("warning: {e:#}; no more frames or metrics go to the MCAP log, which keeps what it holds (training goes on)");
                // After a failed write nothing more reaches the file: it stays as
                // it was after its last good chunk.
                self.0 = None;
            }
        }
    }

    fn finish(&mut self) {
        if let Some(log) = self.0.take() {
            let path = log.path().to_path_buf();
            if let Err(e) = log.finish() {
                eprintln!("warning: {e:#}; {} holds every chunk written before (`colonav log-recover` indexes it)", path.display());
            }
        }
    }

    /// The colon as a `foxglove.SceneUpdate`: its centerline and a wall ring
    /// every 20 mm (metres, frame `colon`), written once at the start.
    fn write_scene(&mut self, cfg: &colonav::config::ExperimentConfig) {
        let model = match colonav::sim::colon::ColonModel::from_config(&cfg.colon, std::path::Path::new("")) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("warning: the MCAP log gets no colon scene: {e}");
                return;
            }
        };
        let ns = now_ns();
        self.write("/colon/scene", ns, &colon_scene(&model, ns));
    }

    /// Writes one sampled frame: RGB and depth images, target annotation, tip and body poses.
    fn sample(&mut self, s: &Sample<'_>) {
        let (w, h) = (s.width, s.height);
        let ns = now_ns();
        self.write("/camera/rgb", ns, &raw_image(ns, "camera", w, h, "rgb8", 3 * w, s.rgb));
        self.write("/camera/depth", ns, &raw_image(ns, "camera", w, h, "32FC1", 4 * w, s.depth_bytes));
        self.write(
            "/camera/target",
            ns,
            &json!({"points": [{
                "timestamp": stamp(ns), "type": 1,
                "points": [{"x": s.target.0, "y": s.target.1}],
                "outline_color": {"r": 0.1, "g": 1.0, "b": 0.2, "a": 1.0}, "thickness": 3.0
            }]}),
        );
        let q = &s.meta["rotation"];
        self.write(
            "/robot/tip",
            ns,
            &json!({"timestamp": stamp(ns), "frame_id": "colon",
                "pose": {"position": point_m(&s.meta["tip"]), "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}}}),
        );
        let poses: Vec<Value> = s.meta["body"]
            .as_array()
            .map(|b| b.iter().map(|p| json!({"position": point_m(p), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})).collect())
            .unwrap_or_default();
        self.write("/robot/body", ns, &json!({"timestamp": stamp(ns), "frame_id": "colon", "poses": poses}));
    }
}

/// Spacing of the centerline points of the scene, mm.
const SCENE_CENTERLINE_MM: f32 = 2.0;
/// Spacing of the wall rings of the scene, mm.
const SCENE_RING_MM: f32 = 20.0;
/// Points per wall ring.
const SCENE_RING_POINTS: usize = 24;

/// A `foxglove.SceneUpdate` of `model`: one entity `colon` with the
/// centerline as a line strip and the mean-radius wall rings as line loops.
pub fn colon_scene(model: &colonav::sim::colon::ColonModel, ns: u64) -> Value {
    let length = model.length();
    let p = |v: glam::Vec3| json!({"x": v.x as f64 * M_PER_MM, "y": v.y as f64 * M_PER_MM, "z": v.z as f64 * M_PER_MM});
    let identity = json!({"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});
    let line = |kind: u8, points: Vec<Value>, thickness: f64, color: Value| {
        json!({"type": kind, "pose": identity, "thickness": thickness, "scale_invariant": true,
               "points": points, "color": color, "colors": [], "indices": []})
    };
    let n = (length / SCENE_CENTERLINE_MM).ceil() as usize;
    let centerline: Vec<Value> = (0..=n).map(|i| p(model.frame_at((i as f32 * SCENE_CENTERLINE_MM).min(length)).pos)).collect();
    let mut lines = vec![line(0, centerline, 3.0, json!({"r": 1.0, "g": 0.85, "b": 0.1, "a": 1.0}))];
    let rings = (length / SCENE_RING_MM).floor() as usize;
    for k in 0..=rings {
        let s = (k as f32 * SCENE_RING_MM).min(length);
        let (f, r) = (model.frame_at(s), model.local_radius(s));
        let pts = (0..SCENE_RING_POINTS)
            .map(|j| p(f.point_at(r, j as f32 * std::f32::consts::TAU / SCENE_RING_POINTS as f32)))
            .collect();
        // LINE_LOOP
        lines.push(line(1, pts, 1.0, json!({"r": 0.9, "g": 0.45, "b": 0.45, "a": 0.6})));
    }
    json!({
        "deletions": [],
        "entities": [{
            "timestamp": stamp(ns), "frame_id": "colon", "id": "colon",
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": [],
            "arrows": [], "cubes": [], "spheres": [], "cylinders": [],
            "lines": lines, "triangles": [], "texts": [], "models": []
        }]
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use colonav::train::{EpisodeWindow, RolloutStats};

    /// Every string of the layout at the key `key`, and every key of the objects at `map_key`.
    fn collect(v: &Value, out: &mut Vec<String>) {
        match v {
            Value::Object(o) => {
                for (k, x) in o {
                    match (k.as_str(), x) {
                        ("imageTopic" | "value", Value::String(s)) => out.push(s.clone()),
                        ("topics" | "annotations", Value::Object(m)) => out.extend(m.keys().cloned()),
                        _ => {}
                    }
                    collect(x, out);
                }
            }
            Value::Array(a) => a.iter().for_each(|x| collect(x, out)),
            _ => {}
        }
    }

    #[test]
    fn the_foxglove_layout_names_only_logged_topics_and_fields() {
        let layout: Value = serde_json::from_str(include_str!("../../../foxglove/colonav.json")).expect("valid JSON");
        let mut refs = Vec::new();
        collect(&layout, &mut refs);
        assert!(refs.len() >= 10, "{refs:?}");
        // The messages the logger writes on the plotted topics.
        let it = IterationStats {
            rollout: RolloutStats::default(),
            update: Default::default(),
            env_steps: 64,
            episodes: 1,
            updates: 1,
            window: EpisodeWindow::default(),
        };
        let update = json!({"timestamp": stamp(0), "sps": 1.0, "it": it, "learner_share": 0.1, "max_policy_lag": 0});
        let metrics = serde_json::to_value(colonav::eval::EpisodeMetrics {
            steps: 1, duration_s: 0.1, success: false, d_geo: Some(0.1), d_geo_true: Some(0.1), s_nav: 0.5, s_nav_literal: 0.1,
            s_nav_excess: 0.5, jerk_mm_s3: None, collision_steps: 0, collision_events: 0, path_length_mm: 1.0,
            centerline_covered_mm: 1.0, progress: 0.1,
        })
        .unwrap();
        let episode = json!({"kind": "episode", "env": 0, "env_steps": 64, "return": 1.0, "length": 10, "success": false,
                             "termination": "Horizon", "progress": 0.1, "metrics": metrics});
        for r in &refs {
            let (topic, path) = r.split_once('.').unwrap_or((r, ""));
            assert!(super::super::mcap_log::CHANNELS.iter().any(|c| c.0 == topic), "{r}: not a topic of the MCAP log");
            if path.is_empty() {
                continue;
            }
            let msg = match topic {
                "/metrics/update" => &update,
                "/metrics/episode" => &episode,
                other => panic!("{r}: a plot of {other}"),
            };
            let leaf = path.split('.').try_fold(msg, |v, k| v.get(k));
            assert!(leaf.is_some_and(Value::is_number), "{r}: no numeric field {path} in {msg}");
        }
    }

    #[test]
    fn the_colon_scene_holds_the_centerline_and_rings_in_metres() {
        let model = colonav::sim::colon::ColonModel::builtin(colonav::config::ColonModelName::C0);
        let s = colon_scene(&model, 5);
        let lines = s["entities"][0]["lines"].as_array().unwrap();
        let centerline = lines[0]["points"].as_array().unwrap();
        assert_eq!(lines[0]["type"], 0, "a line strip");
        // C0 is ≈ 716 mm long: one point every 2 mm, one ring every 20 mm.
        assert!((350..=400).contains(&centerline.len()), "{}", centerline.len());
        assert!((30..=45).contains(&(lines.len() - 1)), "{}", lines.len());
        let first = model.frame_at(0.0).pos;
        assert!((centerline[0]["x"].as_f64().unwrap() - first.x as f64 / 1000.0).abs() < 1e-9);
        let ring = lines[1]["points"].as_array().unwrap();
        assert_eq!(lines[1]["type"], 1, "a closed loop");
        let c = glam::DVec3::new(first.x as f64, first.y as f64, first.z as f64) / 1000.0;
        let p = glam::DVec3::new(ring[0]["x"].as_f64().unwrap(), ring[0]["y"].as_f64().unwrap(), ring[0]["z"].as_f64().unwrap());
        let r = (p - c).length() * 1000.0;
        assert!((r - model.local_radius(0.0) as f64).abs() < 1e-3, "ring radius {r} mm");
    }
}
