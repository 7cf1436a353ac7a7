//! `colonav train`: a PPO training run of an experiment config.
//!
//! Every run directory holds the resolved config (`config.toml`), the seed and
//! commit (`run.json`), `checkpoints/` and `metrics.csv`; the actor engine
//! (default) also writes `run.mcap`. `--deterministic` runs the synchronous
//! single-threaded trainer instead: bitwise reproducible given config and seed.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use colonav::checkpoint::{Checkpoint, CheckpointDir};
use colonav::config::ExperimentConfig;
use colonav::config::{Engine, Isolation, TransportKind};
use colonav::datagen::write_atomic;
use colonav::nav::OBS_DIM;
use colonav::ppo::PpoLearner;
use colonav::train::{ACT_DIM, IterationStats, SyncTrainer, derive_seed};
use indicatif::{ProgressBar, ProgressStyle};

use crate::runtime::metrics_csv::MetricsCsv;
use crate::runtime::supervisor::{self, Fault, RunStart, SupervisorOptions};
use crate::runtime::{RunPlan, learner};

/// Arguments of `colonav train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Experiment config (TOML).
    config: PathBuf,
    /// Run the synchronous single-threaded trainer (bitwise reproducible)
    /// instead of the actor runtime.
    #[arg(long)]
    deterministic: bool,
    /// Env actors (overrides runtime.env_actors; train.envs becomes
    /// env-actors × envs-per-actor).
    #[arg(long)]
    env_actors: Option<usize>,
    /// Envs per env actor (with --env-actors, or with the config's runtime.env_actors).
    #[arg(long)]
    envs_per_actor: Option<usize>,
    /// Run env actors as threads or as child processes (overrides runtime.isolation).
    #[arg(long, value_parser = ["thread", "process"])]
    isolation: Option<String>,
    /// Channel implementation (overrides runtime.transport).
    #[arg(long, value_parser = ["iceoryx2", "crossbeam"])]
    transport: Option<String>,
    /// Fault injection: kill env actor K when it reaches rollout R, once (`K@R`).
    /// The supervisor restarts it; training goes on.
    #[arg(long, value_name = "K@R")]
    fault_kill_env_actor: Option<String>,
    /// Stop once the run has done this many PPO updates in total
    /// (counting updates before a resume); default: until train.total_steps.
    #[arg(long)]
    max_updates: Option<u64>,
    /// Continue from a checkpoint: a path, a run or checkpoint directory, or
    /// `latest` / `best` (in this run's checkpoints/).
    #[arg(long)]
    resume: Option<String>,
    /// Seed (overrides the config's seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Run directory (default: runs/<config name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Parallel environments (overrides train.envs).
    #[arg(long)]
    envs: Option<usize>,
    /// No progress bar (for logs and CI).
    #[arg(long)]
    quiet: bool,
}

/// The commit the binary runs from (`git rev-parse HEAD` in the working
/// directory), or `unknown`.
pub fn current_commit() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

/// Whether the working tree has uncommitted changes to tracked files
/// (`git status --porcelain --untracked-files=no` non-empty); `None` outside git.
pub fn tree_dirty() -> Option<bool> {
    std::process::Command::new("git")
        .args(["status", "--porcelain", "--untracked-files=no"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| !o.stdout.is_empty())
}

fn resolved_config(a: &TrainArgs) -> anyhow::Result<ExperimentConfig> {
    let mut cfg = ExperimentConfig::load(&a.config)?;
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if let Some(n) = a.envs {
        cfg.train.envs = n;
    }
    if a.env_actors.is_some() || a.envs_per_actor.is_some() {
        let k = a.env_actors.unwrap_or(cfg.runtime.env_actors);
        let m = a.envs_per_actor.unwrap_or_else(|| cfg.train.envs / cfg.runtime.env_actors.max(1));
        cfg.runtime.env_actors = k;
        cfg.train.envs = k * m;
    }
    match a.isolation.as_deref() {
        Some("process") => cfg.runtime.isolation = Isolation::Process,
        Some("thread") => cfg.runtime.isolation = Isolation::Thread,
        _ => {}
    }
    match a.transport.as_deref() {
        Some("iceoryx2") => cfg.runtime.transport = TransportKind::Iceoryx2,
        Some("crossbeam") => cfg.runtime.transport = TransportKind::Crossbeam,
        _ => {}
    }
    if a.deterministic {
        cfg.runtime.engine = Engine::Sync;
    }
    cfg.validate().map_err(|(field, msg)| anyhow::anyhow!("command-line override: field `{field}`: {msg}"))?;
    Ok(cfg)
}

/// Runs (or resumes) training until `max_updates`, `train.total_steps` or Ctrl-C,
/// checkpointing every `train.checkpoint_every` updates and at the end.
pub fn run(a: TrainArgs) -> anyhow::Result<()> {
    let cfg = resolved_config(&a)?;
    match cfg.runtime.engine {
        Engine::Sync => run_sync(a, cfg),
        Engine::Actors => run_actors(a, cfg),
    }
}

/// Parses `K@R`.
fn parse_fault(s: &str) -> anyhow::Result<Fault> {
    let (k, r) = s.split_once('@').with_context(|| format!("--fault-kill-env-actor `{s}`: expected ACTOR@ROLLOUT, e.g. 0@2"))?;
    let actor = k.trim().parse().with_context(|| format!("--fault-kill-env-actor `{s}`: actor `{k}` is not a number"))?;
    let rollout = r.trim().parse().with_context(|| format!("--fault-kill-env-actor `{s}`: rollout `{r}` is not a number"))?;
    Ok(Fault { actor, rollout })
}

/// Whether two config texts differ outside `[runtime]` (which may change on resume).
fn differs_beyond_runtime(ckpt_toml: &str, cfg: &ExperimentConfig) -> anyhow::Result<Option<String>> {
    let mut old = ExperimentConfig::from_toml_str(ckpt_toml, Path::new("checkpoint config"))?;
    old.runtime = cfg.runtime.clone();
    let (a, b) = (old.to_toml_string(), cfg.to_toml_string());
    Ok((a != b).then(|| colonav::train::config_differences(&a, &b)))
}

/// The actor runtime (default engine).
fn run_actors(a: TrainArgs, cfg: ExperimentConfig) -> anyhow::Result<()> {
    let fault = a.fault_kill_env_actor.as_deref().map(parse_fault).transpose()?;
    if let Some(f) = fault.filter(|f| f.actor as usize >= cfg.runtime.env_actors) {
        bail!("--fault-kill-env-actor: env actor {} does not exist (runtime.env_actors = {})", f.actor, cfg.runtime.env_actors);
    }
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(&cfg.name));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create run directory {}", out.display()))?;
    let out = std::path::absolute(&out).unwrap_or(out);
    let ckpts = CheckpointDir::new(out.join("checkpoints"), cfg.train.keep_checkpoints)?;
    let n = cfg.train.envs;
    let start = match &a.resume {
        Some(r) => {
            let path = ckpts.resolve(r)?;
            let ckpt = Checkpoint::load(&path)?;
            if let Some(diff) = differs_beyond_runtime(&ckpt.config_toml, &cfg)? {
                bail!("cannot resume from {}: the config differs from the checkpoint's; changed: {diff}", path.display());
            }
            let plan = RunPlan::new(cfg.clone(), out.clone(), 0, 0);
            let (learner, counters, snaps) =
                learner::restore(&plan, &ckpt).with_context(|| format!("cannot resume from {}", path.display()))?;
            eprintln!("resumed {} at update {} ({} env steps)", path.display(), learner.updates(), counters.env_steps);
            RunStart { learner, counters, snapshots: Some(snaps) }
        }
        None => {
            if ckpts.latest()?.is_some() {
                bail!(
                    "{} already holds checkpoints; pass --resume latest to continue it or --out to start a new run",
                    ckpts.path().display()
                );
            }
            let learner = PpoLearner::new(&cfg.ppo, OBS_DIM, ACT_DIM, n, derive_seed(cfg.seed, "learner", 0))?;
            RunStart { learner, counters: Default::default(), snapshots: None }
        }
    };
    write_run_files(&out, &cfg, "actors")?;
    let per_update = (n * cfg.ppo.horizon) as u64;
    let total_updates = a.max_updates.unwrap_or(cfg.train.total_steps.div_ceil(per_update));
    let start_updates = start.learner.updates();
    if start_updates >= total_updates {
        println!("the run is already at update {start_updates} of {total_updates}; nothing to do");
        return Ok(());
    }
    let plan = RunPlan::new(cfg, out, start_updates, total_updates);
    let s = supervisor::run(plan, start, ckpts, SupervisorOptions { quiet: a.quiet, fault, ..Default::default() })?;
    if s.outcome.interrupted {
        eprintln!("interrupted: checkpoint written; continue with --resume latest");
    }
    let w = s.outcome.window;
    println!(
        "{} updates, {} env steps in {:.1} s ({:.0} steps/s); last {} episodes: return {:.2}, success {:.0}%, progress {:.0}%; restarts {}; checkpoint {}",
        s.outcome.updates,
        s.outcome.counters.env_steps,
        s.wall_s,
        s.log.sps,
        w.n,
        w.mean_return,
        100.0 * w.success_rate,
        100.0 * w.mean_progress,
        s.restarts,
        s.outcome.last_checkpoint.as_ref().map_or("none".into(), |p| p.display().to_string())
    );
    Ok(())
}

/// The synchronous trainer (`--deterministic`).
fn run_sync(a: TrainArgs, cfg: ExperimentConfig) -> anyhow::Result<()> {
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(&cfg.name));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create run directory {}", out.display()))?;
    let ckpts = CheckpointDir::new(out.join("checkpoints"), cfg.train.keep_checkpoints)?;

    let mut trainer = match &a.resume {
        Some(r) => {
            let path = ckpts.resolve(r)?;
            let ckpt = Checkpoint::load(&path)?;
            if ckpt.blob(learner::ENGINE_BLOB).is_some() {
                bail!("cannot resume from {}: it was written by the actor runtime; resume it without --deterministic", path.display());
            }
            let t = SyncTrainer::resume(&cfg, ckpt).with_context(|| format!("cannot resume from {}", path.display()))?;
            eprintln!("resumed {} at update {} ({} env steps)", path.display(), t.updates(), t.counters().env_steps);
            t
        }
        None => {
            if ckpts.latest()?.is_some() {
                bail!(
                    "{} already holds checkpoints; pass --resume latest to continue it or --out to start a new run",
                    ckpts.path().display()
                );
            }
            SyncTrainer::new(&cfg)?
        }
    };
    write_run_files(&out, &cfg, "sync")?;

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)).context("cannot install the Ctrl-C handler")?;
    }
    let per_update = (cfg.train.envs * cfg.ppo.horizon) as u64;
    let total_updates = a.max_updates.unwrap_or(cfg.train.total_steps.div_ceil(per_update));
    let bar = if a.quiet { ProgressBar::hidden() } else { ProgressBar::new(total_updates) };
    bar.set_style(
        ProgressStyle::with_template("{spinner} train {pos}/{len} updates [{bar:30}] eta {eta} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_position(trainer.updates());
    let mut csv = MetricsCsv::open(&out.join("metrics.csv"))?;
    let started = Instant::now();
    let start_steps = trainer.counters().env_steps;
    let mut best = f64::NEG_INFINITY;
    let mut last: Option<IterationStats> = None;
    while trainer.updates() < total_updates && !stop.load(Ordering::SeqCst) {
        let it = trainer.iteration()?;
        let sps = (it.env_steps - start_steps) as f64 / started.elapsed().as_secs_f64();
        csv.write(&it, sps)?;
        bar.set_position(it.updates);
        bar.set_message(format!(
            "{:.0} steps/s | return {:.1} | success {:.0}% | progress {:.0}%",
            sps,
            it.window.mean_return,
            100.0 * it.window.success_rate,
            100.0 * it.window.mean_progress
        ));
        if a.quiet {
            eprintln!(
                "update {} steps {} sps {:.0} return {:.2} success {:.2} progress {:.2} kl {:.4} lr {:.2e}",
                it.updates, it.env_steps, sps, it.window.mean_return, it.window.success_rate, it.window.mean_progress, it.update.kl, it.update.lr
            );
        }
        if it.updates % cfg.train.checkpoint_every == 0 {
            // `best.cnav`: the checkpoint with the highest recent mean return so far in this process.
            let is_best = it.window.n > 0 && it.window.mean_return > best;
            if is_best {
                best = it.window.mean_return;
            }
            ckpts.save(&trainer.checkpoint(), is_best)?;
        }
        last = Some(it);
    }
    let path = ckpts.save(&trainer.checkpoint(), false)?;
    bar.finish_and_clear();
    if stop.load(Ordering::SeqCst) {
        eprintln!("interrupted: checkpoint written; continue with --resume latest");
    }
    let w = last.map(|l| l.window).unwrap_or_default();
    println!(
        "{} updates, {} env steps in {:.1} s; last {} episodes: return {:.2}, success {:.0}%, progress {:.0}%; checkpoint {}",
        trainer.updates(),
        trainer.counters().env_steps,
        started.elapsed().as_secs_f64(),
        w.n,
        w.mean_return,
        100.0 * w.success_rate,
        100.0 * w.mean_progress,
        path.display()
    );
    Ok(())
}

/// `config.toml` (resolved) and `run.json` (seed, commit, config hash).
fn write_run_files(out: &Path, cfg: &ExperimentConfig, engine: &str) -> anyhow::Result<()> {
    let toml = cfg.to_toml_string();
    write_atomic(&out.join("config.toml"), toml.as_bytes())?;
    let run = serde_json::json!({
        "name": cfg.name,
        "seed": cfg.seed,
        "commit": current_commit(),
        "config_hash": format!("{:016x}", colonav::ppo::codec::fnv1a64(toml.as_bytes())),
        "engine": engine,
        "env_actors": cfg.runtime.env_actors,
        "isolation": cfg.runtime.isolation,
    });
    write_atomic(&out.join("run.json"), serde_json::to_string_pretty(&run)?.as_bytes())?;
    Ok(())
}

