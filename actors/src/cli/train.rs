//! `colonav train`: a PPO training run of an experiment config.
//!
//! Every run directory holds the resolved config (`config.toml`), the seed and
//! commit (`run.json`), `checkpoints/`, `metrics.csv` and TensorBoard event
//! files in `tb/`; the actor engine (default) also writes `run.mcap`.
//! `--deterministic` runs the synchronous single-threaded trainer instead:
//! bitwise reproducible given config and seed.
//!
//! A resumed run continues the logs where its checkpoint was: `metrics.csv`
//! and `tb/` are cut back to the checkpoint's update (a run killed after
//! its last checkpoint had logged further), unfinished MCAP files are
//! rewritten into indexed ones ([`mcap_log::recover_run_dir`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use colonav::checkpoint::{Checkpoint, CheckpointDir};
use colonav::config::ExperimentConfig;
use colonav::config::Engine;
use colonav::datagen::write_atomic;
use colonav::nav::OBS_DIM;
use colonav::ppo::PpoLearner;
use colonav::train::{ACT_DIM, IterationStats, SyncTrainer, derive_seed};
use indicatif::{ProgressBar, ProgressStyle};

use crate::runtime::mcap_log;
use crate::runtime::supervisor::{self, Fault, RunStart, SupervisorOptions};
use crate::runtime::train_log::{TrainLog, episode_scalars};
use crate::runtime::{RunPlan, learner};

/// Arguments of `colonav train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Experiment config (TOML).
    config: PathBuf,
    // The colon to train on (overrides the config's [colon], after `--set`).
    #[command(flatten)]
    colon: super::colon::ColonArgs,
    /// Run the synchronous single-threaded trainer (bitwise reproducible)
    /// instead of the actor runtime.
    #[arg(long)]
    deterministic: bool,
    /// Env actors (overrides runtime.env_actors). train.envs becomes
    /// env-actors × envs-per-actor, where envs-per-actor is the flag's, else
    /// the config's; with --envs, the envs are shared out among the actors.
    #[arg(long)]
    env_actors: Option<usize>,
    /// Envs per env actor (with --env-actors, or with the config's runtime.env_actors).
    #[arg(long, conflicts_with = "envs")]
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
    #[arg(long, conflicts_with = "init_from")]
    resume: Option<String>,
    /// Start a new run from a checkpoint's policy weights and normalisers
    /// (a `.cnav` file, or a run or checkpoint directory: its newest);
    /// optimiser, counters and envs start fresh, any config with the same
    /// network shape is allowed. `run.json` records the source.
    #[arg(long, value_name = "CHECKPOINT")]
    init_from: Option<PathBuf>,
    #[command(flatten)]
    sets: super::SetArgs,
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
    /// Accept rollout hosts on this Zenoh endpoint, `tcp/HOST:PORT`
    /// (overrides runtime.cluster.listen); needs --local-env-actors or
    /// runtime.cluster.local_env_actors.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Option<String>,
    /// Env actors on this host when rollout hosts run the rest of
    /// runtime.env_actors (overrides runtime.cluster.local_env_actors).
    #[arg(long, value_name = "N")]
    local_env_actors: Option<usize>,
    /// Only rollout hosts that authenticate with a `user:password` line of
    /// this file get in (overrides runtime.cluster.credentials; with --listen).
    #[arg(long, value_name = "FILE")]
    credentials: Option<PathBuf>,
}

/// The commit the binary runs from (`git rev-parse HEAD` in the working
/// directory), with `-dirty` appended when `src/`, `actors/`, `configs/` or
/// the Cargo files differ from it; `unknown` outside a git checkout.
pub fn current_commit() -> String {
    let head = std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    let Some(head) = head else { return "unknown".into() };
    // Uncommitted changes to what defines a run (code, configs) are marked:
    // such a result names a commit it was not made from.
    let clean = std::process::Command::new("git")
        .args(["diff", "--quiet", "HEAD", "--", "src", "actors", "configs", "Cargo.toml", "Cargo.lock"])
        .status()
        .map_or(true, |s| s.success());
    if clean { head } else { format!("{head}-dirty") }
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

/// The config file with the `--set`s and then the layout and engine flags
/// applied as overrides of the same kind (so one validation sees the final
/// layout, and an error names the flag that caused it).
fn resolved_config(a: &TrainArgs) -> anyhow::Result<ExperimentConfig> {
    use colonav::config::{Override, overrides};
    let mut sets = a.sets.set.clone();
    let flag = |key: &str, value: toml::Value, text: String| Override { key: key.into(), value, text };
    if let Some(s) = a.seed {
        sets.push(flag("seed", toml::Value::Integer(s as i64), format!("--seed {s}")));
    }
    if let Some(n) = a.envs {
        sets.push(flag("train.envs", toml::Value::Integer(n as i64), format!("--envs {n}")));
    }
    if let (Some(n), Some(k), None) = (a.envs, a.env_actors, a.envs_per_actor) {
        // `--envs N --env-actors K`: N envs over K actors (K must divide N).
        sets.push(flag("runtime.env_actors", toml::Value::Integer(k as i64), format!("--envs {n} --env-actors {k}")));
    } else if a.env_actors.is_some() || a.envs_per_actor.is_some() {
        // The layout so far: the file with the overrides before these flags.
        let text = std::fs::read_to_string(&a.config).with_context(|| format!("{}: cannot read config file", a.config.display()))?;
        let mut table: toml::Table = text.parse().unwrap_or_default();
        let _ = overrides::apply_overrides(&mut table, &sets, &colonav::config::OVERRIDE_RULES, Path::new(""));
        let defaults = ExperimentConfig::default();
        let int = |key: &str, default: usize| overrides::get(&table, key).and_then(|v| v.as_integer()).map_or(default, |v| v.max(0) as usize);
        let k_now = int("runtime.env_actors", defaults.runtime.env_actors).max(1);
        let k = a.env_actors.unwrap_or(k_now);
        let m = a.envs_per_actor.unwrap_or_else(|| int("train.envs", defaults.train.envs) / k_now);
        let text = match (a.env_actors, a.envs_per_actor) {
            (Some(k), Some(m)) => format!("--env-actors {k} --envs-per-actor {m}"),
            (Some(k), None) => format!("--env-actors {k}"),
            _ => format!("--envs-per-actor {m}"),
        };
        sets.push(flag("runtime.env_actors", toml::Value::Integer(k as i64), text.clone()));
        let envs = k.checked_mul(m).and_then(|n| i64::try_from(n).ok()).with_context(|| format!("{text}: {k} × {m} envs is too many"))?;
        sets.push(flag("train.envs", toml::Value::Integer(envs), text));
    }
    if let Some(i) = &a.isolation {
        sets.push(flag("runtime.isolation", i.clone().into(), format!("--isolation {i}")));
    }
    if let Some(t) = &a.transport {
        sets.push(flag("runtime.transport", t.clone().into(), format!("--transport {t}")));
    }
    if a.deterministic {
        sets.push(flag("runtime.engine", "sync".into(), "--deterministic".into()));
    }
    let mut cfg = ExperimentConfig::load_with(&a.config, &sets)?;
    a.colon.apply(&mut cfg)?;
    if a.listen.is_some() || a.local_env_actors.is_some() || a.credentials.is_some() {
        // runtime.cluster is a launch setting, not part of the resolved config: set it here.
        if let Some(l) = &a.listen {
            cfg.runtime.cluster.listen = Some(l.clone());
        }
        if let Some(k) = a.local_env_actors {
            cfg.runtime.cluster.local_env_actors = Some(k);
        }
        if let Some(c) = &a.credentials {
            cfg.runtime.cluster.credentials = Some(c.clone());
        }
        cfg.validate().map_err(|(field, msg)| {
            let flag = match field.as_str() {
                "runtime.cluster.listen" => " (from --listen)",
                "runtime.cluster.local_env_actors" => " (from --local-env-actors)",
                "runtime.cluster.credentials" => " (from --credentials)",
                _ => "",
            };
            anyhow::anyhow!("{}: field `{field}`: {msg}{flag}", a.config.display())
        })?;
    }
    if cfg.runtime.cluster.credentials.is_some() && cfg.runtime.cluster.listen.is_none() {
        bail!(
            "{}: field `runtime.cluster.credentials`: is set but runtime.cluster.listen is not (credentials are for rollout hosts joining a run){}",
            a.config.display(),
            if a.credentials.is_some() { " (from --credentials)" } else { "" }
        );
    }
    if a.colon.model.is_some() {
        cfg.validate().map_err(|(field, msg)| anyhow::anyhow!("{}: field `{field}`: {msg} (from --model)", a.config.display()))?;
    }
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

/// Whether two config texts differ outside `[runtime]` and `train.video_every`
/// (which may change on resume: neither changes what is trained).
fn differs_beyond_runtime(ckpt_toml: &str, cfg: &ExperimentConfig) -> anyhow::Result<Option<String>> {
    let mut old = ExperimentConfig::from_toml_str(ckpt_toml, Path::new("checkpoint config"))?;
    old.runtime = cfg.runtime.clone();
    old.train.video_every = cfg.train.video_every;
    let (a, b) = (old.to_toml_string(), cfg.to_toml_string());
    Ok((a != b).then(|| colonav::train::config_differences(&a, &b)))
}

/// Rewrites the run's unfinished MCAP logs ([`mcap_log::recover_run_dir`]);
/// a log that cannot be recovered costs a warning, never the run.
fn recover_logs(out: &Path) {
    if let Err(e) = mcap_log::recover_run_dir(out) {
        eprintln!("warning: {e:#}; the run goes on (`colonav log-recover` can be retried later)");
    }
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
    let init = a.init_from.as_deref().map(InitSource::load).transpose()?;
    let start = match &a.resume {
        Some(r) => {
            let path = ckpts.resolve(r)?;
            let ckpt = Checkpoint::load(&path)?;
            if let Some(diff) = differs_beyond_runtime(&ckpt.config_toml, &cfg)? {
                bail!("cannot resume from {}: the config differs from the checkpoint's; changed: {diff}", path.display());
            }
            let s = resume_start(&cfg, &out, &path, &ckpt)?;
            eprintln!("resumed {} at update {} ({} env steps)", path.display(), s.0.learner.updates(), s.0.counters.env_steps);
            s
        }
        None => {
            refuse_existing(&ckpts)?;
            (fresh_start(&cfg, init.as_ref())?, None)
        }
    };
    // Rollout hosts: one Zenoh session for the whole process (a rollback keeps it).
    let mut link = match &cfg.runtime.cluster.listen {
        Some(listen) => {
            use crate::runtime::cluster::auth;
            let field = if a.credentials.is_some() { "--credentials" } else { "runtime.cluster.credentials" };
            let auth = match &cfg.runtime.cluster.credentials {
                Some(p) => auth::accept(p, field)?,
                None => auth::Auth::None,
            };
            if let auth::Auth::Accept { dictionary, entries } = &auth {
                eprintln!("rollout hosts must authenticate: {entries} user(s) of {}", dictionary.display());
            }
            Some(crate::runtime::cluster::gateway::ClusterLink::listen(listen, &auth)?)
        }
        None => None,
    };
    recover_logs(&out);
    write_run_files(&out, &cfg, "actors", init.as_ref(), a.resume.is_some())?;
    let per_update = (n * cfg.ppo.horizon) as u64;
    let total_updates = a.max_updates.unwrap_or(cfg.train.total_steps.div_ceil(per_update));
    let (mut start, mut resume_row) = start;
    let mut rollbacks = 0u32;
    let s = loop {
        let start_updates = start.learner.updates();
        if start_updates >= total_updates {
            outln!("the run is already at update {start_updates} of {total_updates}; nothing to do");
            if let Some(l) = link {
                l.close();
            }
            return Ok(());
        }
        let mut plan = RunPlan::new(cfg.clone(), out.clone(), start_updates, total_updates);
        plan.resume_row = resume_row.take();
        let opts = SupervisorOptions { quiet: a.quiet, fault, cluster: link.clone(), ..Default::default() };
        let s = supervisor::run(plan, start, CheckpointDir::new(out.join("checkpoints"), cfg.train.keep_checkpoints)?, opts);
        let s = match s {
            Ok(s) => s,
            Err(e) => {
                if let Some(l) = link {
                    l.close();
                }
                return Err(e);
            }
        };
        let Some(_) = &s.host_lost else { break s };
        // `on_host_loss = "wait"`: the run goes on from its last checkpoint, as `--resume latest` would.
        rollbacks += 1;
        if let Some(l) = link.as_mut() {
            l.epoch += 1;
        }
        let latest = ckpts.latest()?;
        (start, resume_row) = match &latest {
            Some(path) => {
                let ckpt = Checkpoint::load(path)?;
                let s = resume_start(&cfg, &out, path, &ckpt)?;
                eprintln!("rolled back to {} (update {}); waiting for rollout hosts (rollback {rollbacks})", path.display(), s.0.learner.updates());
                s
            }
            None => {
                eprintln!("no checkpoint yet: starting the run again from its beginning; waiting for rollout hosts (rollback {rollbacks})");
                (fresh_start(&cfg, init.as_ref())?, None)
            }
        };
        recover_logs(&out);
    };
    if let Some(l) = link {
        l.close();
    }
    if s.outcome.interrupted {
        eprintln!("interrupted: checkpoint written; continue with --resume latest");
    }
    let w = s.outcome.window;
    outln!(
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

/// A new run's start: a fresh learner from the seed, or warm-started from `init`.
fn fresh_start(cfg: &ExperimentConfig, init: Option<&InitSource>) -> anyhow::Result<RunStart> {
    let n = cfg.train.envs;
    let mut learner = PpoLearner::new(&cfg.ppo, OBS_DIM, ACT_DIM, n, derive_seed(cfg.seed, "learner", 0))?;
    if let Some(src) = init {
        let state = colonav::ppo::warm_start(learner.state(), &src.ckpt.learner).map_err(|e| src.error(e))?;
        learner = PpoLearner::from_state(&cfg.ppo, n, state)?;
    }
    Ok(RunStart { learner, counters: Default::default(), recent: Default::default(), snapshots: None })
}

/// The start of a run resumed from the checkpoint `ckpt` (read from `path`),
/// and its update row.
fn resume_start(cfg: &ExperimentConfig, out: &Path, path: &Path, ckpt: &Checkpoint) -> anyhow::Result<(RunStart, Option<Vec<u8>>)> {
    let plan = RunPlan::new(cfg.clone(), out.to_path_buf(), 0, 0);
    let (learner, counters, recent, snaps) = learner::restore(&plan, ckpt).with_context(|| format!("cannot resume from {}", path.display()))?;
    let row = ckpt.blob(learner::UPDATE_ROW_BLOB).map(<[u8]>::to_vec);
    Ok((RunStart { learner, counters, recent, snapshots: Some(snaps) }, row))
}

/// The synchronous trainer (`--deterministic`).
fn run_sync(a: TrainArgs, cfg: ExperimentConfig) -> anyhow::Result<()> {
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("runs").join(&cfg.name));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create run directory {}", out.display()))?;
    let ckpts = CheckpointDir::new(out.join("checkpoints"), cfg.train.keep_checkpoints)?;
    let init = a.init_from.as_deref().map(InitSource::load).transpose()?;

    let mut trainer = match &a.resume {
        Some(r) => {
            let path = ckpts.resolve(r)?;
            let ckpt = Checkpoint::load(&path)?;
            if ckpt.blob(learner::ENGINE_BLOB).is_some() {
                bail!("cannot resume from {}: it was written by the actor runtime; resume it without --deterministic", path.display());
            }
            // `train.video_every` may change on resume: compare under the checkpoint's.
            let mut same = cfg.clone();
            if let Ok(theirs) = ExperimentConfig::from_toml_str(&ckpt.config_toml, &path) {
                same.train.video_every = theirs.train.video_every;
            }
            let t = SyncTrainer::resume(&same, ckpt).with_context(|| format!("cannot resume from {}", path.display()))?;
            eprintln!("resumed {} at update {} ({} env steps)", path.display(), t.updates(), t.counters().env_steps);
            t
        }
        None => {
            refuse_existing(&ckpts)?;
            match &init {
                Some(src) => SyncTrainer::warm_start(&cfg, &src.ckpt.learner).map_err(|e| src.error(e))?,
                None => SyncTrainer::new(&cfg)?,
            }
        }
    };
    write_run_files(&out, &cfg, "sync", init.as_ref(), a.resume.is_some())?;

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
    // The synchronous engine writes each row before its checkpoint: no row to restore.
    let mut log = TrainLog::open(&out, trainer.updates(), trainer.counters().env_steps, None);
    let started = Instant::now();
    let start_steps = trainer.counters().env_steps;
    let mut best = f64::NEG_INFINITY;
    let mut last: Option<IterationStats> = None;
    let videos = VideoThread::start(&cfg, &out);
    while trainer.updates() < total_updates && !stop.load(Ordering::SeqCst) {
        let it = trainer.iteration()?;
        if let Some(v) = &videos {
            v.offer(&trainer, it.updates);
        }
        let sps = (it.env_steps - start_steps) as f64 / started.elapsed().as_secs_f64();
        for e in trainer.last_episodes() {
            log.episode(e.env_steps, episode_scalars(e.episode_return, e.length as f64, e.success, e.progress, &e.metrics));
        }
        log.update(&it, sps);
        if log.image_due() {
            // Env 0's current frame.
            let task = &trainer.tasks()[0];
            let cam = task.env().camera();
            let (w, h) = (cam.width as usize, cam.height as usize);
            let t = *task.target();
            let (rgb, depth) = trainer.frame_with_rgb(0)?;
            let strip = crate::runtime::tensorboard::frame_strip(w, h, rgb, depth, (t.x, t.y));
            log.image("frames/rgb_depth_target", 3 * w as u32, h as u32, &strip);
        }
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
    if let Some(v) = videos {
        v.finish();
    }
    log.finish();
    bar.finish_and_clear();
    if stop.load(Ordering::SeqCst) {
        eprintln!("interrupted: checkpoint written; continue with --resume latest");
    }
    let w = last.map(|l| l.window).unwrap_or_default();
    outln!(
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

/// `train.video_every` for the synchronous trainer: a background thread
/// records the offered policies (one at a time; an offer while it is busy is
/// skipped), so training is neither slowed by nor dependent on it.
struct VideoThread {
    tx: std::sync::mpsc::SyncSender<(u64, colonav::ppo::PolicyWeights)>,
    handle: std::thread::JoinHandle<()>,
    every: u64,
}

impl VideoThread {
    fn start(cfg: &ExperimentConfig, run_dir: &Path) -> Option<Self> {
        if cfg.train.video_every == 0 {
            return None;
        }
        let (tx, rx) = std::sync::mpsc::sync_channel::<(u64, colonav::ppo::PolicyWeights)>(1);
        let every = cfg.train.video_every;
        let (cfg, dir) = (cfg.clone(), run_dir.to_path_buf());
        let handle = std::thread::Builder::new()
            .name("video".into())
            .spawn(move || {
                for (updates, w) in rx {
                    let path = crate::video::update_video_path(&dir, updates);
                    let r = colonav::ppo::Policy::new(w)
                        .map_err(anyhow::Error::from)
                        .and_then(|mut p| crate::video::record_episode(&cfg, &mut p, crate::video::training_video_seed(&cfg), &path));
                    if let Err(e) = r {
                        eprintln!("video of update {updates} failed, no more videos in this run: {e:#}");
                        break;
                    }
                }
            })
            .ok()?;
        Some(Self { tx, handle, every })
    }

    fn offer(&self, trainer: &SyncTrainer, updates: u64) {
        if updates % self.every == 0 {
            let _ = self.tx.try_send((updates, trainer.learner().policy_weights()));
        }
    }

    /// Waits for the video in progress (and a queued one).
    fn finish(self) {
        drop(self.tx);
        let _ = self.handle.join();
    }
}

/// A new run refuses a directory that already holds checkpoints.
fn refuse_existing(ckpts: &CheckpointDir) -> anyhow::Result<()> {
    if ckpts.latest()?.is_some() {
        bail!("{} already holds checkpoints; pass --resume latest to continue it or --out to start a new run", ckpts.path().display());
    }
    Ok(())
}

/// The checkpoint a warm start (`--init-from`) takes its policy from.
struct InitSource {
    path: PathBuf,
    ckpt: Checkpoint,
}

impl InitSource {
    fn load(given: &Path) -> anyhow::Result<Self> {
        let path = super::eval::resolve_checkpoint(given).with_context(|| format!("--init-from {}", given.display()))?;
        let ckpt = Checkpoint::load(&path)?;
        Ok(Self { path: std::path::absolute(&path).unwrap_or(path), ckpt })
    }

    /// One line: which source does not fit, and why.
    fn error(&self, e: impl std::fmt::Display) -> anyhow::Error {
        let e = e.to_string();
        let e = e.strip_prefix("checkpoint does not fit this run: ").unwrap_or(&e).to_string();
        anyhow::anyhow!("cannot initialise from {}: {e}", self.path.display())
    }

    /// What `run.json` records of it.
    fn record(&self) -> serde_json::Value {
        let bytes = std::fs::metadata(&self.path).map_or(0, |m| m.len());
        let s = self.ckpt.summary(&self.path, bytes);
        serde_json::json!({
            "checkpoint": self.path,
            "config_hash": format!("{:016x}", s.config_hash),
            "updates": s.updates,
            "env_steps": s.env_steps,
            "weights_hash": format!("{:016x}", s.weights_hash),
            "normalizer_hash": format!("{:016x}", s.normalizer_hash),
        })
    }
}

/// `config.toml` (resolved) and `run.json` (seed, commit, config hash, and the
/// warm-start source: given now, or kept from the run's earlier `run.json`
/// when it resumes).
fn write_run_files(out: &Path, cfg: &ExperimentConfig, engine: &str, init: Option<&InitSource>, resumed: bool) -> anyhow::Result<()> {
    let toml = cfg.to_toml_string();
    write_atomic(&out.join("config.toml"), toml.as_bytes())?;
    let init_from = match init {
        Some(src) => src.record(),
        None if resumed => std::fs::read_to_string(out.join("run.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v.get("init_from").cloned())
            .unwrap_or(serde_json::Value::Null),
        None => serde_json::Value::Null,
    };
    let mut run = serde_json::json!({
        "name": cfg.name,
        "seed": cfg.seed,
        "commit": current_commit(),
        "config_hash": format!("{:016x}", colonav::ppo::codec::fnv1a64(toml.as_bytes())),
        "engine": engine,
        "env_actors": cfg.runtime.env_actors,
        "isolation": cfg.runtime.isolation,
    });
    if !init_from.is_null() {
        run["init_from"] = init_from;
    }
    write_atomic(&out.join("run.json"), serde_json::to_string_pretty(&run)?.as_bytes())?;
    Ok(())
}
