//! `colonav bench`: measures the runtime end to end on this machine — the
//! bare simulator loop, the synchronous trainer, and the actor pipeline with
//! 1 and 2 env actors as threads and as processes (and over crossbeam) —
//! and reports steps/s, transport latency p50/p99 per message type, bytes
//! copied per frame, inference batch occupancy and the learner's share of
//! wall time, as a markdown table (and JSON with `--json`).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use colonav::checkpoint::CheckpointDir;
use colonav::config::{ExperimentConfig, Isolation, TransportKind};
use colonav::nav::OBS_DIM;
use colonav::ppo::PpoLearner;
use colonav::sim::StageTimes;
use colonav::sim::colon::ColonModel;
use colonav::sim::world::wall_shape;
use colonav::task::NavTask;
use colonav::train::{ACT_DIM, SyncTrainer, derive_seed};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::runtime::RunPlan;
use crate::runtime::transport::ice::IceTransport;
use crate::runtime::transport::local::LocalTransport;
use crate::runtime::transport::{ActorId, Topic, Transport};
use crate::runtime::supervisor::{self, RunStart, RunSummary, SupervisorOptions};

/// Arguments of `colonav bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Experiment config (default: configs/quickstart.toml's settings are a good start).
    config: PathBuf,
    /// PPO updates per actor-pipeline variant.
    #[arg(long, default_value_t = 20)]
    updates: u64,
    /// Envs per env actor.
    #[arg(long, default_value_t = 8)]
    envs_per_actor: usize,
    /// Also write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Only these variants (comma-separated: bare, sync, t1, t2, p1, p2, x2,
    /// h2 = the t2 layout on one host, then split over a rollout host on
    /// 127.0.0.1, back to back), or
    /// `ppo` alone: the PPO update and policy forward of the config's network
    /// (`experiments/perf/bench_ppo_torch.py` is its PyTorch side).
    #[arg(long)]
    only: Option<String>,
    /// Seconds per case of `--only ppo`.
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
    /// Instead: a soak run of this many minutes (2 env actor processes),
    /// with faults, logging memory every 10 s to memory.csv in --soak-dir
    /// (see `colonav::cli::soak`).
    #[arg(long)]
    soak_minutes: Option<f64>,
    /// Run directory of the soak run.
    #[arg(long, default_value = "runs/soak")]
    soak_dir: PathBuf,
    /// Soak: SIGKILL one env actor process (in turn) this often, s (0: never).
    #[arg(long, default_value_t = 300.0)]
    soak_kill_every_s: f64,
    /// Soak: SIGUSR1 (a checkpoint) to the run this often, s (0: never).
    #[arg(long, default_value_t = 60.0)]
    soak_checkpoint_every_s: f64,
    /// Also run the `sync` and actor variants with learned depth from these
    /// DepthColNet weights (`nav.depth_source = "model"`), in the same
    /// invocation; repeatable: every weights file × every precision is a row
    /// set, so models are compared back to back.
    #[arg(long)]
    depth_weights: Vec<PathBuf>,
    /// `nav.depth_precision` of the learned-depth rows (comma-separated:
    /// each one is a row set per weights file).
    #[arg(long, default_value = "bf16", value_delimiter = ',')]
    depth_precision: Vec<String>,
    /// `nav.depth_head_size` of the learned-depth rows (default: the model's input side).
    #[arg(long)]
    depth_head_size: Option<usize>,
    /// Run the selected `sync` / actor rows (ground truth and every learned-depth
    /// row set) this many times, interleaved (round 1 of every row set, then
    /// round 2, …), so slow drift of the machine shows in every row set alike.
    #[arg(long, default_value_t = 1)]
    rounds: usize,
}

/// Percentile `q` in [0, 1] of `xs` (µs), 0 if empty.
fn percentile(xs: &[u32], q: f64) -> u32 {
    if xs.is_empty() {
        return 0;
    }
    let mut v = xs.to_vec();
    v.sort_unstable();
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// One measured variant.
#[derive(Debug, Clone, serde::Serialize)]
struct Row {
    variant: String,
    /// The layout key (`bare`, `sync`, `t1`, …) and the perception of the row
    /// (`ground truth`, or the learned-depth row set), for the ratio column.
    layout: String,
    depth: String,
    /// 1-based round of `--rounds`.
    round: usize,
    /// The 1-, 5- and 15-minute load averages when the row started.
    load_average: String,
    env_actors: usize,
    envs: usize,
    steps_per_s: f64,
    round_trip_p50_us: u32,
    round_trip_p99_us: u32,
    frames_transport_p50_us: u32,
    frames_transport_p99_us: u32,
    reply_transport_p50_us: u32,
    reply_transport_p99_us: u32,
    transport_share: f64,
    frame_bytes_copied_per_frame: f64,
    fragment_bytes_copied_per_step: f64,
    env_busy_share: f64,
    perceive_us_per_frame: f64,
    policy_us_per_step: f64,
    batch_occupancy: f64,
    learner_share: f64,
}

/// Runs the benchmark; see the module docs.
pub fn run(a: BenchArgs) -> anyhow::Result<()> {
    let base = ExperimentConfig::load(&a.config)?;
    if let Some(minutes) = a.soak_minutes {
        if !(minutes.is_finite() && minutes > 0.0) {
            anyhow::bail!("--soak-minutes {minutes}: must be a positive number of minutes");
        }
        for (flag, v) in [("--soak-kill-every-s", a.soak_kill_every_s), ("--soak-checkpoint-every-s", a.soak_checkpoint_every_s)] {
            if !v.is_finite() || v < 0.0 {
                anyhow::bail!("{flag} {v}: must be a number of seconds ≥ 0 (0: never)");
            }
        }
        let secs = |s: f64| (s > 0.0).then(|| std::time::Duration::from_secs_f64(s));
        return super::soak::run(
            &base,
            &super::soak::SoakOptions {
                minutes,
                dir: a.soak_dir.clone(),
                envs_per_actor: a.envs_per_actor,
                kill_every: secs(a.soak_kill_every_s),
                checkpoint_every: secs(a.soak_checkpoint_every_s),
            },
        );
    }
    let want = |v: &str| wanted(a.only.as_deref(), v);
    if a.only.as_deref().is_some_and(|o| o.split(',').any(|x| x.trim() == "ppo")) {
        anyhow::ensure!(a.only.as_deref().map(str::trim) == Some("ppo"), "--only ppo runs alone (got --only {})", a.only.unwrap_or_default());
        let start_load = crate::cli::load_average();
        let rows = super::bench_ppo::run(&base.ppo, a.seconds)?;
        outln!("load average: {start_load}\n\n{}\nload average: {}", super::bench_ppo::markdown(&rows), crate::cli::load_average());
        if let Some(p) = &a.json {
            let doc = serde_json::json!({
                "commit": super::train::current_commit(),
                "uncommitted_changes": super::train::tree_dirty(),
                "load_average_start": start_load,
                "load_average_end": crate::cli::load_average(),
                "config": a.config,
                "threads": rayon::current_num_threads(),
                "rows": rows,
            });
            colonav::checkpoint::write_atomic(p, serde_json::to_string_pretty(&doc)?.as_bytes())?;
        }
        return Ok(());
    }
    let mut rows = Vec::new();
    let m = a.envs_per_actor;
    let horizon = base.ppo.horizon;

    // Transport latency first: the pipeline rows use it for the transport share.
    let (lat_text, ice_rtt, xb_rtt) = latency_table(&base, m)?;
    let mut split_text = String::new();
    if want("bare") {
        let (steps, split) = bare_loop(&base, m, (a.updates as usize * horizon).max(200))?;
        rows.push(Row { variant: "bare simulator loop, 1 thread".into(), layout: "bare".into(), env_actors: 0, envs: m, steps_per_s: steps, ..empty_row() });
        split_text = split;
    }
    anyhow::ensure!(a.rounds >= 1, "--rounds {}: must be at least 1", a.rounds);
    let mut bases = vec![(String::new(), "ground truth".to_string(), base.clone())];
    for w in &a.depth_weights {
        for p in &a.depth_precision {
            let mut cfg = base.clone();
            cfg.nav.depth_source = colonav::nav::DepthSource::Model;
            cfg.nav.depth_weights = Some(w.clone());
            cfg.nav.depth_precision = match p.trim() {
                "f32" => colonav::depth::engine::Precision::F32,
                "bf16" => colonav::depth::engine::Precision::Bf16,
                "int16" => colonav::depth::engine::Precision::Int16,
                "int8" => colonav::depth::engine::Precision::Int8,
                other => anyhow::bail!("--depth-precision: {other:?} is not f32, bf16, int16 or int8"),
            };
            cfg.nav.depth_head_size = a.depth_head_size;
            cfg.validate().map_err(|(f, msg)| anyhow::anyhow!("--depth-* ({}): field `{f}`: {msg}", w.display()))?;
            let head = a.depth_head_size.map_or(String::new(), |h| format!(", head {h}"));
            let name = w.file_name().map_or_else(|| w.display().to_string(), |n| n.to_string_lossy().into_owned());
            let label = if a.depth_weights.len() > 1 { format!("{name}, {}{head}", p.trim()) } else { format!("{}{head}", p.trim()) };
            bases.push((format!(" + DepthColNet ({label})"), label, cfg));
        }
    }
    for round in 1..=a.rounds {
        for (suffix, depth, base) in &bases {
            let suffix = if a.rounds > 1 { format!("{suffix}, round {round}") } else { suffix.clone() };
            let from = rows.len();
            variant_rows(&a, base, &suffix, m, ice_rtt, xb_rtt, &mut rows)?;
            for r in &mut rows[from..] {
                r.depth = depth.clone();
                r.round = round;
            }
        }
    }
    let (two_host_text, two_host_json) = if want("h2") { two_host(&base, m, a.updates)? } else { (String::new(), serde_json::Value::Null) };

    let mut text = format!("load average: {}\n", crate::cli::load_average());
    text.push_str(&markdown(&rows, &base, a.updates));
    text.push_str(&split_text);
    text.push_str(&two_host_text);
    text.push_str(&lat_text);
    outln!("{text}");
    if let Some(p) = &a.json {
        let doc = serde_json::json!({
            "commit": super::train::current_commit(),
            "uncommitted_changes": super::train::tree_dirty(),
            "load_average_end": crate::cli::load_average(),
            "config": a.config,
            "updates": a.updates,
            "rows": rows,
            "two_host": two_host_json,
        });
        colonav::checkpoint::write_atomic(p, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    }
    Ok(())
}

/// Whether `--only` (comma-separated variant keys; none = all) selects `v`.
fn wanted(only: Option<&str>, v: &str) -> bool {
    only.is_none_or(|o| o.split(',').any(|x| x.trim() == v))
}

/// The `sync` and actor-pipeline rows of `base` (labels end in `suffix`).
#[allow(clippy::too_many_arguments)]
fn variant_rows(a: &BenchArgs, base: &ExperimentConfig, suffix: &str, m: usize, ice_rtt: u32, xb_rtt: u32, rows: &mut Vec<Row>) -> anyhow::Result<()> {
    let want = |v: &str| wanted(a.only.as_deref(), v);
    if want("sync") {
        let mut cfg = base.clone();
        cfg.train.envs = m;
        fix_minibatch(&mut cfg);
        let load_average = crate::cli::load_average();
        let mut t = SyncTrainer::new(&cfg)?;
        let t0 = Instant::now();
        for _ in 0..a.updates {
            t.iteration()?;
        }
        let sps = t.counters().env_steps as f64 / t0.elapsed().as_secs_f64();
        rows.push(Row {
            variant: format!("synchronous trainer, 1 thread{suffix}"),
            layout: "sync".into(),
            load_average,
            env_actors: 0,
            envs: m,
            steps_per_s: sps,
            ..empty_row()
        });
    }
    let variants: [(&str, &str, usize, Isolation, TransportKind); 5] = [
        ("t1", "actors: 1 env actor (thread), iceoryx2", 1, Isolation::Thread, TransportKind::Iceoryx2),
        ("t2", "actors: 2 env actors (threads), iceoryx2", 2, Isolation::Thread, TransportKind::Iceoryx2),
        ("p1", "actors: 1 env actor (process), iceoryx2", 1, Isolation::Process, TransportKind::Iceoryx2),
        ("p2", "actors: 2 env actors (processes), iceoryx2", 2, Isolation::Process, TransportKind::Iceoryx2),
        ("x2", "actors: 2 env actors (threads), crossbeam", 2, Isolation::Thread, TransportKind::Crossbeam),
    ];
    for (key, name, k, iso, tr) in variants {
        if !want(key) {
            continue;
        }
        let mut cfg = base.clone();
        cfg.runtime.env_actors = k;
        cfg.runtime.isolation = iso;
        cfg.runtime.transport = tr;
        cfg.train.envs = k * m;
        cfg.train.checkpoint_every = 1_000_000;
        fix_minibatch(&mut cfg);
        cfg.validate().map_err(|(f, msg)| anyhow::anyhow!("bench config: field `{f}`: {msg}"))?;
        let load_average = crate::cli::load_average();
        let s = actors_run(&cfg, a.updates)?;
        let rtt = if tr == TransportKind::Iceoryx2 { ice_rtt } else { xb_rtt };
        rows.push(Row { layout: key.into(), load_average, ..row_of(&format!("{name}{suffix}"), &cfg, &s, rtt) });
        eprintln!("{name}{suffix}: {:.0} steps/s", s.log.sps);
    }

    Ok(())
}

fn empty_row() -> Row {
    Row {
        variant: String::new(),
        layout: String::new(),
        depth: "ground truth".into(),
        round: 1,
        load_average: crate::cli::load_average(),
        env_actors: 0,
        envs: 0,
        steps_per_s: 0.0,
        round_trip_p50_us: 0,
        round_trip_p99_us: 0,
        frames_transport_p50_us: 0,
        frames_transport_p99_us: 0,
        reply_transport_p50_us: 0,
        reply_transport_p99_us: 0,
        transport_share: 0.0,
        frame_bytes_copied_per_frame: 0.0,
        fragment_bytes_copied_per_step: 0.0,
        env_busy_share: 0.0,
        perceive_us_per_frame: 0.0,
        policy_us_per_step: 0.0,
        batch_occupancy: 0.0,
        learner_share: 0.0,
    }
}

/// Keeps `ppo.minibatch_size` a divisor of the batch when the env count
/// changes: the size as loaded (a `ppo.num_minibatches` config's derived size
/// is taken as explicit, so every bench layout updates as before), else its
/// largest divisor below.
pub(super) fn fix_minibatch(cfg: &mut ExperimentConfig) {
    cfg.ppo.num_minibatches = None;
    let batch = cfg.train.envs * cfg.ppo.horizon;
    if batch % cfg.ppo.minibatch_size != 0 {
        cfg.ppo.minibatch_size = (1..=batch).rev().find(|d| batch % d == 0 && *d <= cfg.ppo.minibatch_size).unwrap_or(batch);
    }
}

/// Steps/s of `m` tasks stepped with random actions, render + target + physics,
/// one thread, rendering colour only where the navigation reads it (as the
/// trainer and the env actors do, see `NavConfig::reads_rgb`); and a markdown table of where a step's time goes (the envs'
/// stage timers; the navigation target timed separately on the final frames).
fn bare_loop(cfg: &ExperimentConfig, m: usize, steps_per_env: usize) -> anyhow::Result<(f64, String)> {
    let model = Arc::new(ColonModel::from_config(&cfg.colon, std::path::Path::new(""))?);
    let wall = wall_shape(&model)?;
    let mut tasks = (0..m)
        .map(|i| NavTask::new(cfg, Arc::clone(&model), wall.clone(), derive_seed(cfg.seed, "env", i as u64), true))
        .collect::<Result<Vec<_>, _>>()?;
    for t in &mut tasks {
        t.set_render_rgb(cfg.nav.reads_rgb());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let before: Vec<StageTimes> = tasks.iter().map(|t| t.env().stage_times()).collect();
    let t0 = Instant::now();
    for _ in 0..steps_per_env {
        for t in &mut tasks {
            let a = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-0.2..1.0)];
            t.step(a)?;
        }
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let steps = (m * steps_per_env) as f64;
    // The target of the final frames, timed alone (the loop computes it once or twice per step).
    let (w, h) = (cfg.camera.width as usize, cfg.camera.height as usize);
    let mut scratch = colonav::nav::NavScratch::new();
    let reps = 200;
    let t1 = Instant::now();
    for _ in 0..reps {
        for t in &tasks {
            let (rgb, depth) = t.frame();
            std::hint::black_box(NavTask::target_of(&cfg.nav, w, h, rgb, depth, &mut scratch)?);
        }
    }
    let target_us = t1.elapsed().as_secs_f64() * 1e6 / (reps * m) as f64;
    let mut sum = StageSum::default();
    for (t, b) in tasks.iter().zip(&before) {
        sum.add(&t.env().stage_times(), b);
    }
    let us = |d: std::time::Duration| d.as_secs_f64() * 1e6 / steps;
    let per = |n: u64| n as f64 / steps;
    let total_us = wall_s * 1e6 / steps;
    let known = us(sum.robot) + us(sum.locate) + us(sum.render);
    let mut s = format!(
        "\nWhere a bare-loop env step goes (µs per step, wall time, {} steps; renderer SIMD level {:?}):\n\n",
        steps as u64,
        colonav::sim::SimdLevel::detect()
    );
    s.push_str("| step | robot + contacts | rapier shape casts | rapier point queries | analytic bound | tip tracking | camera | cull | transform | raster | shade | target (one frame) | target, reward, bookkeeping (rest) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    s.push_str(&format!(
        "| {total_us:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {target_us:.1} | {:.1} |\n",
        us(sum.robot),
        us(sum.contacts.sweep_time),
        us(sum.contacts.touch_time),
        us(sum.contacts.bound_time),
        us(sum.locate),
        us(sum.render),
        us(sum.render_stages.cull),
        us(sum.render_stages.transform),
        us(sum.render_stages.raster),
        us(sum.render_stages.shade),
        total_us - known,
    ));
    s.push_str(&format!(
        "\nContact queries per step: {:.2} shape casts ({:.2} skipped by the analytic bound), {:.2} point queries ({:.2} skipped); frames per step: {:.2}.\n",
        per(sum.contacts.sweeps_exact),
        per(sum.contacts.sweeps_skipped),
        per(sum.contacts.touches_exact),
        per(sum.contacts.touches_skipped),
        sum.render_stages.frames as f64 / steps,
    ));
    Ok((steps / wall_s, s))
}

/// Stage times summed over envs (differences from a start).
#[derive(Default)]
struct StageSum {
    robot: std::time::Duration,
    locate: std::time::Duration,
    render: std::time::Duration,
    render_stages: colonav::sim::RenderTimes,
    contacts: colonav::sim::ContactStats,
}

impl StageSum {
    fn add(&mut self, t: &StageTimes, b: &StageTimes) {
        self.robot += t.robot - b.robot;
        self.locate += t.locate - b.locate;
        self.render += t.render - b.render;
        self.render_stages.add_since(&t.render_stages, &b.render_stages);
        let (c, cb) = (&t.contacts, &b.contacts);
        self.contacts.sweeps_exact += c.sweeps_exact - cb.sweeps_exact;
        self.contacts.sweeps_skipped += c.sweeps_skipped - cb.sweeps_skipped;
        self.contacts.touches_exact += c.touches_exact - cb.touches_exact;
        self.contacts.touches_skipped += c.touches_skipped - cb.touches_skipped;
        self.contacts.sweep_time += c.sweep_time - cb.sweep_time;
        self.contacts.touch_time += c.touch_time - cb.touch_time;
        self.contacts.bound_time += c.bound_time - cb.bound_time;
    }
}

/// `h2`: the layout of `t2` (2 env actor threads of `m` envs, iceoryx2) on
/// one host, then the same envs split over the learner's host (env actor 0)
/// and a rollout host (env actor 1: a thread of this process with its own
/// iceoryx2 services, its own inference actor and its own Zenoh session)
/// joined over Zenoh on 127.0.0.1 — back to back, so both see the same
/// machine load. Reports steps/s of both, fragment latency (env actor send
/// → learner receive) p50/p99 of each host's env actors, and the payload
/// bytes the rollout host sent per env step of its envs (Zenoh's own framing
/// not counted).
fn two_host(base: &ExperimentConfig, m: usize, updates: u64) -> anyhow::Result<(String, serde_json::Value)> {
    use crate::runtime::cluster::host::{self, HostOptions};
    let mut cfg = base.clone();
    cfg.runtime.env_actors = 2;
    cfg.runtime.isolation = Isolation::Thread;
    cfg.runtime.transport = TransportKind::Iceoryx2;
    cfg.train.envs = 2 * m;
    cfg.train.checkpoint_every = 1_000_000;
    fix_minibatch(&mut cfg);
    cfg.validate().map_err(|(f, msg)| anyhow::anyhow!("bench config: field `{f}`: {msg}"))?;
    let one = actors_run(&cfg, updates)?;
    eprintln!("h2, one host: {:.0} steps/s", one.log.sps);
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let mut split = cfg.clone();
    split.runtime.cluster.listen = Some(listen.clone());
    split.runtime.cluster.local_env_actors = Some(1);
    let opts = HostOptions {
        connect: listen,
        env_actors: 1,
        envs_per_actor: m,
        run_id: None,
        config_hash: None,
        work_dir: std::env::temp_dir().join(format!("colonav-bench-host-{}", std::process::id())),
        join_timeout: std::time::Duration::from_secs(120),
        rejoin_timeout: std::time::Duration::from_secs(10),
        auth: crate::runtime::cluster::auth::Auth::None,
    };
    let work = opts.work_dir.clone();
    let host = std::thread::Builder::new().name("bench-host".into()).spawn(move || host::run(&opts))?;
    let two = actors_run(&split, updates);
    let hs = host.join().map_err(|_| anyhow::anyhow!("the bench's rollout host panicked"))?;
    let _ = std::fs::remove_dir_all(&work);
    let (two, hs) = (two?, hs.context("the bench's rollout host")?);
    eprintln!("h2, two hosts: {:.0} steps/s", two.log.sps);
    let host_steps = (two.outcome.counters.env_steps / 2).max(1) as f64;
    let cost = 1.0 - two.log.sps / one.log.sps.max(1e-9);
    let p = |xs: &[u32], q| percentile(xs, q);
    let (l1, l2, r2) = (&one.log.fragment_local_us, &two.log.fragment_local_us, &two.log.fragment_remote_us);
    let json = serde_json::json!({
        "envs": 2 * m, "updates": updates,
        "one_host_steps_per_s": one.log.sps, "two_host_steps_per_s": two.log.sps, "network_cost": cost,
        "fragment_latency_one_host_us": [p(l1, 0.5), p(l1, 0.99)],
        "fragment_latency_learner_host_us": [p(l2, 0.5), p(l2, 0.99)],
        "fragment_latency_rollout_host_us": [p(r2, 0.5), p(r2, 0.99)],
        "host_sent_bytes_per_env_step": hs.sent.1 as f64 / host_steps,
        "host_fragment_bytes_per_env_step": hs.sent_fragment_bytes as f64 / host_steps,
        "learner_sent_bytes_per_update": hs.received.1 as f64 / updates as f64,
    });
    let text = format!(
        "\nTwo hosts over loopback (`h2`: {} envs as 2 env actor threads, {updates} updates; the same layout on one host first, back to back):\n\n\
         | layout | steps/s | fragment latency p50 / p99, µs | bytes sent per env step of the rollout host (all / fragments) | learner → host bytes per update |\n|---|---|---|---|---|\n\
         | one host, iceoryx2 | {:.0} | {} / {} | – | – |\n\
         | learner's host + rollout host, Zenoh on 127.0.0.1 | {:.0} ({:+.1} %) | learner's host {} / {}; rollout host {} / {} | {:.0} / {:.0} | {:.0} |\n",
        2 * m,
        one.log.sps,
        p(l1, 0.5),
        p(l1, 0.99),
        two.log.sps,
        -100.0 * cost,
        p(l2, 0.5),
        p(l2, 0.99),
        p(r2, 0.5),
        p(r2, 0.99),
        hs.sent.1 as f64 / host_steps,
        hs.sent_fragment_bytes as f64 / host_steps,
        hs.received.1 as f64 / updates as f64,
    );
    Ok((text, json))
}

fn actors_run(cfg: &ExperimentConfig, updates: u64) -> anyhow::Result<RunSummary> {
    let dir = std::env::temp_dir().join(format!("colonav-bench-{}-{}", std::process::id(), crate::runtime::wire::now_ns() % 1_000_000_000));
    std::fs::create_dir_all(&dir)?;
    colonav::checkpoint::write_atomic(&dir.join("config.toml"), cfg.to_toml_string().as_bytes())?;
    let ckpts = CheckpointDir::new(dir.join("checkpoints"), 1)?;
    let learner = PpoLearner::new(&cfg.ppo, OBS_DIM, ACT_DIM, cfg.train.envs, derive_seed(cfg.seed, "learner", 0))?;
    let plan = RunPlan::new(cfg.clone(), dir.clone(), 0, updates);
    let s = supervisor::run(plan, RunStart { learner, counters: Default::default(), recent: Default::default(), snapshots: None }, ckpts, SupervisorOptions {
        quiet: true,
        ..Default::default()
    })
    .context("bench run")?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(s)
}

/// `rtt_us`: the transport's round trip for one frame batch and its reply
/// (ping-pong, no queueing); the transport share is that over the time an env
/// actor spends per half batch.
fn row_of(name: &str, cfg: &ExperimentConfig, s: &RunSummary, rtt_us: u32) -> Row {
    let l = &s.log;
    let frames = (s.outcome.counters.env_steps as f64).max(1.0);
    // Each env actor sends two half batches per step of its envs.
    let steps_per_actor_s = s.log.sps / cfg.runtime.env_actors as f64;
    let period_us = 1e6 / (2.0 * steps_per_actor_s / plan_envs_per_actor(cfg) as f64).max(1e-9);
    let per_round_trip_us = rtt_us as f64;
    let max_rows = cfg.train.envs as f64;
    Row {
        variant: name.into(),
        env_actors: cfg.runtime.env_actors,
        envs: cfg.train.envs,
        steps_per_s: l.sps,
        round_trip_p50_us: percentile(&l.round_trip_us, 0.5),
        round_trip_p99_us: percentile(&l.round_trip_us, 0.99),
        frames_transport_p50_us: percentile(&l.frames_transport_us, 0.5),
        frames_transport_p99_us: percentile(&l.frames_transport_us, 0.99),
        reply_transport_p50_us: percentile(&l.reply_transport_us, 0.5),
        reply_transport_p99_us: percentile(&l.reply_transport_us, 0.99),
        transport_share: per_round_trip_us / period_us,
        frame_bytes_copied_per_frame: l.frame_bytes_copied as f64 / frames,
        fragment_bytes_copied_per_step: l.fragment_bytes_copied as f64 / frames,
        env_busy_share: l.env_busy_s / (l.env_busy_s + l.env_wait_s).max(1e-9),
        perceive_us_per_frame: l.inference_perceive_s * 1e6 / frames,
        policy_us_per_step: l.inference_policy_s * 1e6 / frames,
        batch_occupancy: if l.inference_batches > 0 { l.inference_rows as f64 / l.inference_batches as f64 / max_rows } else { 0.0 },
        learner_share: l.learner_share,
        ..empty_row()
    }
}

fn plan_envs_per_actor(cfg: &ExperimentConfig) -> usize {
    cfg.runtime.envs_per_actor(cfg.train.envs)
}

/// Steps/s of a learned-depth row over the ground-truth row of the same
/// layout and round (`None` for ground-truth rows and rows without one).
fn ratio_to_ground_truth(rows: &[Row], r: &Row) -> Option<f64> {
    if r.depth == "ground truth" {
        return None;
    }
    rows.iter()
        .find(|g| g.depth == "ground truth" && g.layout == r.layout && g.round == r.round && g.steps_per_s > 0.0)
        .map(|g| r.steps_per_s / g.steps_per_s)
}

fn markdown(rows: &[Row], cfg: &ExperimentConfig, updates: u64) -> String {
    let mut s = format!(
        "camera {}×{}, colon {}, horizon {}, {updates} updates per actor variant\n\n",
        cfg.camera.width,
        cfg.camera.height,
        cfg.colon.label(),
        cfg.ppo.horizon
    );
    s.push_str("Round trip: env actor's frame batch sent → its reply received (includes the other half's stepping: double buffering). \
Frames / reply: send → taken off the queue (includes waiting for a busy receiver). \
Transport share: ping-pong round trip of a frame batch (table below) over the env actor's time per half batch. \
Batch occupancy: rows per policy forward pass over all envs (one half of every actor is in flight at a time, so 50 % is full). \
Bytes copied: frame payload (RGB + depth) copied between buffers from the renderer to the inference actor, per frame; \
fragment payload copied from the env actors' rollout stores into the learner's batch (encode, copy into the loan, decode, batch assembly), per env step. \
Env busy: the env actors' share of time stepping (not waiting for replies). Perceive / policy: the inference actor's time per step.\n\n");
    s.push_str("× GT: steps/s over the ground-truth row of the same layout and round. Load: the 1-, 5- and 15-minute load averages when the row started.\n\n");
    s.push_str("| variant | envs | steps/s | × GT | load | round trip p50/p99 µs | frames p50/p99 µs | reply p50/p99 µs | transport share | frame bytes copied/frame | fragment bytes copied/step | env busy | perceive µs/step | policy µs/step | batch occupancy | learner share |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let ratio = ratio_to_ground_truth(rows, r).map_or("–".to_string(), |x| format!("{x:.2}"));
        if r.env_actors == 0 {
            s.push_str(&format!(
                "| {} | {} | {:.0} | {ratio} | {} | – | – | – | – | – | – | – | – | – | – | – |\n",
                r.variant, r.envs, r.steps_per_s, r.load_average
            ));
        } else {
            s.push_str(&format!(
                "| {} | {} | {:.0} | {ratio} | {} | {}/{} | {}/{} | {}/{} | {:.2} % | {:.0} | {:.0} | {:.0} % | {:.1} | {:.1} | {:.0} % | {:.1} % |\n",
                r.variant,
                r.envs,
                r.steps_per_s,
                r.load_average,
                r.round_trip_p50_us,
                r.round_trip_p99_us,
                r.frames_transport_p50_us,
                r.frames_transport_p99_us,
                r.reply_transport_p50_us,
                r.reply_transport_p99_us,
                100.0 * r.transport_share,
                r.frame_bytes_copied_per_frame,
                r.fragment_bytes_copied_per_step,
                100.0 * r.env_busy_share,
                r.perceive_us_per_frame,
                r.policy_us_per_step,
                100.0 * r.batch_occupancy,
                100.0 * r.learner_share
            ));
        }
    }
    s
}

/// Round trips of `bytes` out and a 64-byte answer back between two threads,
/// each woken by the transport's waiter (no spinning): `(p50, p99)` µs.
fn ping_pong(transport: Arc<dyn Transport>, bytes: usize, rounds: usize) -> anyhow::Result<(u32, u32)> {
    let t = Arc::clone(&transport);
    let echo = std::thread::spawn(move || -> anyhow::Result<()> {
        let ep = t.endpoint(ActorId::Inference)?;
        let mut sub = ep.subscriber(Topic::Frames, 4)?;
        let mut publ = ep.publisher(Topic::Replies(0), 64)?;
        let mut waiter = ep.waiter()?;
        let mut seen = 0;
        while seen < rounds + 1 {
            let mut got = false;
            while sub.recv_with(&mut |_| got = true)? {
                seen += 1;
                publ.send_with(64, &mut |b| b[0] = 1)?;
            }
            if !got {
                waiter.wait(std::time::Duration::from_millis(100))?;
            }
        }
        Ok(())
    });
    let ep = transport.endpoint(ActorId::Env(0))?;
    let mut publ = ep.publisher(Topic::Frames, bytes)?;
    let mut sub = ep.subscriber(Topic::Replies(0), 4)?;
    let mut waiter = ep.waiter()?;
    // The echo thread's ports must exist before the first send.
    std::thread::sleep(std::time::Duration::from_millis(200));
    let mut rtt = Vec::with_capacity(rounds);
    for i in 0..=rounds {
        let t0 = Instant::now();
        publ.send_with(bytes, &mut |b| b[0] = 1)?;
        while !sub.recv_with(&mut |_| {})? {
            waiter.wait(std::time::Duration::from_millis(100))?;
        }
        if i > 0 {
            rtt.push(t0.elapsed().as_micros() as u32);
        }
    }
    echo.join().map_err(|_| anyhow::anyhow!("echo thread panicked"))??;
    Ok((percentile(&rtt, 0.5), percentile(&rtt, 0.99)))
}

/// Ping-pong round trips at the sizes of the runtime's message types.
fn latency_table(cfg: &ExperimentConfig, m: usize) -> anyhow::Result<(String, u32, u32)> {
    use crate::runtime::wire::{FrameLayout, reply_len};
    let half = m.div_ceil(2);
    let frame = FrameLayout::new(half, cfg.camera.width, cfg.camera.height).len();
    let weights = colonav::ppo::PpoLearner::new(&cfg.ppo, OBS_DIM, ACT_DIM, cfg.train.envs, 0)?.policy_weights().to_bytes().len() + 8;
    let fragment = cfg.ppo.horizon * m * (OBS_DIM + 3 * ACT_DIM + 6) * 4;
    let sizes = [("frame batch (half of an actor's envs)", frame), ("reply", reply_len(half)), ("rollout fragment", fragment), ("policy weights", weights)];
    let (mut ice_frame, mut xb_frame) = (0, 0);
    let mut s = String::from("\nTransport round trip (message out, 64 B back; both sides woken by events, no spinning), 2000 rounds:\n\n| message | bytes | iceoryx2 p50/p99 µs | crossbeam p50/p99 µs |\n|---|---|---|---|\n");
    for (name, bytes) in sizes {
        let prefix = format!("bench-{}-{}", std::process::id(), crate::runtime::wire::now_ns() % 1_000_000_000);
        let (i50, i99) = ping_pong(Arc::new(IceTransport::new(&prefix, 1)), bytes, 2000)?;
        let (c50, c99) = ping_pong(Arc::new(LocalTransport::new(1)), bytes, 2000)?;
        s.push_str(&format!("| {name} | {bytes} | {i50}/{i99} | {c50}/{c99} |\n"));
        if bytes == frame {
            (ice_frame, xb_frame) = (i50, c50);
        }
    }
    Ok((s, ice_frame, xb_frame))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(layout: &str, depth: &str, round: usize, sps: f64) -> Row {
        Row { layout: layout.into(), depth: depth.into(), round, steps_per_s: sps, ..empty_row() }
    }

    #[test]
    fn a_learned_depth_row_is_compared_with_ground_truth_of_its_own_layout_and_round() {
        let rows = vec![
            row("sync", "ground truth", 1, 1000.0),
            row("t2", "ground truth", 1, 2000.0),
            row("t2", "fast, int16", 1, 500.0),
            row("t2", "ground truth", 2, 2500.0),
            row("t2", "fast, int16", 2, 1000.0),
            row("t1", "fast, int16", 1, 300.0),
        ];
        assert_eq!(ratio_to_ground_truth(&rows, &rows[2]), Some(0.25));
        assert_eq!(ratio_to_ground_truth(&rows, &rows[4]), Some(0.4));
        // Ground-truth rows have no ratio, nor do rows without a ground-truth row of their layout.
        assert_eq!(ratio_to_ground_truth(&rows, &rows[1]), None);
        assert_eq!(ratio_to_ground_truth(&rows, &rows[5]), None);
    }

    #[test]
    fn minibatch_is_kept_a_divisor_of_the_batch() {
        let mut cfg = ExperimentConfig::default();
        cfg.train.envs = 12;
        cfg.ppo.horizon = 32;
        cfg.ppo.minibatch_size = 512;
        fix_minibatch(&mut cfg);
        // 12 × 32 = 384: the largest divisor ≤ 512 is 384 itself.
        assert_eq!(cfg.ppo.minibatch_size, 384);
        cfg.train.envs = 16;
        cfg.ppo.minibatch_size = 100;
        fix_minibatch(&mut cfg);
        // 512's largest divisor ≤ 100 is 64.
        assert_eq!(cfg.ppo.minibatch_size, 64);
    }
}
