//! The logger actor: everything observable about a run goes through it —
//! the MCAP file (sampled frames, poses, targets, metrics), `metrics.csv`
//! and the terminal progress display (steps, steps/s, return, success, ETA).

use std::time::Duration;

use colonav::ppo::codec::Reader;
use colonav::train::IterationStats;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{Value, json};

use super::RunPlan;
use super::mcap_log::{McapLog, raw_image, stamp};
use super::metrics_csv::MetricsCsv;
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
    /// inference actor (all env actors).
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
}

/// Runs the logger until `Stop`; the MCAP file is complete when it returns.
pub fn run(plan: &RunPlan, ep: &dyn Endpoint, quiet: bool, on_ready: &mut dyn FnMut()) -> anyhow::Result<LoggerSummary> {
    let cfg = &plan.cfg;
    let mut stats = ep.subscriber(Topic::Stats, 256)?;
    let mut samples = ep.subscriber(Topic::Samples, 16)?;
    let mut control = ep.subscriber(Topic::Control, 16)?;
    let mut waiter = ep.waiter()?;
    on_ready();
    let mut log = McapLog::create(&mcap_path(&plan.run_dir))?;
    let mut csv = MetricsCsv::open(&plan.run_dir.join("metrics.csv"))?;
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(plan.total_updates) };
    bar.set_style(
        ProgressStyle::with_template("{spinner} train {pos}/{len} updates [{bar:30}] eta {eta} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_position(plan.start_updates);
    let mut sum = LoggerSummary::default();
    let mut inference_last = (0u64, 0u64, 0.0f64, 0.0f64);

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
                    csv.write(&it, sps)?;
                    sum.sps = sps;
                    sum.learner_share = v["learner_share"].as_f64().unwrap_or(0.0);
                    sum.fragment_bytes_copied += v["fragment_bytes_copied"].as_u64().unwrap_or(0);
                    sum.max_policy_lag = sum.max_policy_lag.max(v["max_policy_lag"].as_u64().unwrap_or(0));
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
                    log.write("/metrics/update", ns, &json!({"timestamp": stamp(ns), "sps": sps, "it": v["it"], "learner_share": v["learner_share"], "max_policy_lag": v["max_policy_lag"]}))?;
                    sum.last = Some(it);
                }
                Some("episode") => {
                    sum.episodes += 1;
                    let mut e = v.clone();
                    e["timestamp"] = stamp(ns);
                    log.write("/metrics/episode", ns, &e)?;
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
                    log.write("/metrics/runtime", ns, &r)?;
                }
                Some("inference") => {
                    // Cumulative counters: keep the newest.
                    inference_last = (
                        v["batches"].as_u64().unwrap_or(0),
                        v["rows"].as_u64().unwrap_or(0),
                        v["perceive_s"].as_f64().unwrap_or(0.0),
                        v["policy_s"].as_f64().unwrap_or(0.0),
                    );
                    extend_u32(&mut sum.frames_transport_us, &v["frames_transport_us"]);
                    let mut r = v.clone();
                    r["timestamp"] = stamp(ns);
                    r.as_object_mut().map(|o| o.remove("frames_transport_us"));
                    log.write("/metrics/runtime", ns, &r)?;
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
            log_sample(&mut log, &msg)?;
            sum.frames_logged += 1;
        }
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
    bar.finish_and_clear();
    log.finish()?;
    let _ = cfg;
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

/// Writes one sampled frame: RGB and depth images, target annotation, tip and body poses.
fn log_sample(log: &mut McapLog, msg: &[u8]) -> anyhow::Result<()> {
    let mut r = Reader::new(msg);
    let meta = r.string("sample meta").map_err(|e| anyhow::anyhow!("sample: {}", e.0))?;
    let rgb = r.bytes("sample rgb").map_err(|e| anyhow::anyhow!("sample: {}", e.0))?;
    let depth = r.bytes("sample depth").map_err(|e| anyhow::anyhow!("sample: {}", e.0))?;
    let meta: Value = serde_json::from_str(&meta)?;
    let (w, h) = (meta["width"].as_u64().unwrap_or(0) as u32, meta["height"].as_u64().unwrap_or(0) as u32);
    let ns = now_ns();
    log.write("/camera/rgb", ns, &raw_image(ns, "camera", w, h, "rgb8", 3 * w, rgb))?;
    log.write("/camera/depth", ns, &raw_image(ns, "camera", w, h, "32FC1", 4 * w, depth))?;
    let t = &meta["target"];
    log.write(
        "/camera/target",
        ns,
        &json!({"points": [{
            "timestamp": stamp(ns), "type": 1,
            "points": [{"x": t[0], "y": t[1]}],
            "outline_color": {"r": 0.1, "g": 1.0, "b": 0.2, "a": 1.0}, "thickness": 3.0
        }]}),
    )?;
    let p = &meta["tip"];
    let q = &meta["rotation"];
    log.write(
        "/robot/tip",
        ns,
        &json!({"timestamp": stamp(ns), "frame_id": "colon",
            "pose": {"position": {"x": p[0], "y": p[1], "z": p[2]}, "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]}}}),
    )?;
    let poses: Vec<Value> = meta["body"]
        .as_array()
        .map(|b| {
            b.iter()
                .map(|p| json!({"position": {"x": p[0], "y": p[1], "z": p[2]}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}))
                .collect()
        })
        .unwrap_or_default();
    log.write("/robot/body", ns, &json!({"timestamp": stamp(ns), "frame_id": "colon", "poses": poses}))?;
    Ok(())
}
