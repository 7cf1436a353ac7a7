//! `colonav sweep FILE.toml`: a grid of training runs — variants × seeds —
//! each trained with one engine and evaluated on the configured colon models.
//!
//! A sweep file names a base config, the seeds, the evaluation and a list of
//! `[[variant]]`s; a variant is a config preset (`config`), a reward-ablation
//! stage (`reward_stage`, see `RewardConfig::ablation_stage`), TOML
//! `overrides` merged into its config, or the scripted expert
//! (`method = "expert"`, evaluated, not trained).
//!
//! Layout of the output directory (`out`, relative to the sweep file):
//! `runs/<variant>/seed-<s>/` holds the run (config.toml, run.json,
//! checkpoints/, metrics.csv), `eval-<model>.json` per evaluation model (the
//! summary, per-episode metrics and the first episodes' trajectories) and
//! `done.json` once all are written; `centerlines/<model>.csv`; `results.csv`
//! with one row per cell (variant × seed × evaluation model); `sweep.json`
//! (the sweep file, commit, and the wall time of every invocation).
//! Finished runs are skipped; an interrupted run resumes from its newest
//! checkpoint (bitwise, with the sync engine). Every file is written atomically.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use colonav::baselines::expert::Expert;
use colonav::checkpoint::{Checkpoint, CheckpointDir, write_atomic};
use colonav::config::{ExperimentConfig, Override, overrides};
use colonav::eval::{EpisodeRecord, EvalSummary, MetricSummary, summarize};
use colonav::nav::DepthSource;
use colonav::ppo::Policy;
use colonav::reward::RewardConfig;
use colonav::sim::colon::ColonModel;
use colonav::sim::suite::{suite, suite_colon};
use colonav::train::{EvalRun, IterationStats, SyncTrainer, evaluate_controller, evaluate_policy};
use serde::{Deserialize, Serialize};

use super::colon::{ColonSpec, MeshOptions, colon_config};
use super::sweep_claim::{Claim, Shard, holder_of};

/// Arguments of `colonav sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Sweep file (TOML): base config, seeds, evaluation, `[[variant]]`s.
    file: PathBuf,
    /// Cells trained in parallel (threads), 1–64.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
    jobs: u64,
    /// Only these variants (comma-separated names).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// List the runs and their state, train nothing.
    #[arg(long)]
    list: bool,
    /// Run only every N-th cell, starting at the i-th (1-based, in sweep
    /// order over every variant and seed of the file): `--shard 1/2` on one
    /// machine and `--shard 2/2` on another finish one sweep in a shared
    /// directory. Without it every cell is a candidate; either way a cell
    /// another process holds (its `claim.lock`) is skipped.
    #[arg(long, value_name = "i/N")]
    shard: Option<Shard>,
    /// A cell's claim not refreshed for this long (s) belongs to a process
    /// or machine that went away, and is taken over (clocks of machines
    /// sharing the directory must agree to well within it).
    #[arg(long, default_value_t = 600, value_parser = clap::value_parser!(u64).range(5..=86_400))]
    stale_claim_s: u64,
    // Overrides of every cell's config, applied after the variant's own
    // (a changed config reruns a finished cell; `seed` and `name` belong to
    // the sweep).
    #[command(flatten)]
    sets: super::SetArgs,
}

/// Which trainer runs a cell. Cells run side by side with `--jobs`; within a
/// cell the synchronous trainer is bitwise reproducible, so a resumed sweep
/// gives the same rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Engine {
    /// The deterministic synchronous trainer (`colonav train --deterministic`).
    #[default]
    Sync,
}

/// What a variant is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// PPO (any preset: ours, L-PPO, C-PPO, HI-PPO): trained, then evaluated.
    #[default]
    Ppo,
    /// The scripted expert: evaluated only.
    Expert,
}

/// `[eval]` of a sweep file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSpec {
    /// Built-in colon models every run is evaluated on.
    pub models: Vec<String>,
    /// Deterministic episodes per model, 1–100000.
    pub episodes: usize,
    /// Seed of the evaluation episode starts.
    pub seed: u64,
    /// Episodes whose trajectories are kept for plots, 0–episodes.
    pub trajectories: usize,
    /// Colons of the procedural evaluation suite (`colonav::sim::suite`), 0–1000;
    /// 0: no suite. Evaluated as one more model, `suite`: every colon's episodes
    /// pooled, trajectories of the hardest (last) colon.
    pub suite: usize,
    /// Seed of the suite's colons.
    pub suite_seed: u64,
    /// Episodes per suite colon (default: `episodes`), 1–100000.
    pub suite_episodes: Option<usize>,
}

impl Default for EvalSpec {
    fn default() -> Self {
        Self { models: vec!["c1".into()], episodes: 10, seed: 1000, trajectories: 1, suite: 0, suite_seed: 0, suite_episodes: None }
    }
}

impl EvalSpec {
    /// Episodes per suite colon.
    pub fn episodes_per_suite_colon(&self) -> usize {
        self.suite_episodes.unwrap_or(self.episodes)
    }
}

/// One `[[variant]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    /// Name (directory and table row), `[A-Za-z0-9_.-]+`.
    pub name: String,
    /// Label in tables and plots (default: the name).
    #[serde(default)]
    pub label: Option<String>,
    /// PPO (default) or the scripted expert.
    #[serde(default)]
    pub method: Method,
    /// Config preset, relative to the sweep file (default: the sweep's `base`).
    #[serde(default)]
    pub config: Option<PathBuf>,
    /// Reward-ablation stage 1–5: sets `reward.use_*` as `RewardConfig::ablation_stage`.
    #[serde(default)]
    pub reward_stage: Option<usize>,
    /// TOML merged into the config (tables merge key by key, values replace).
    #[serde(default)]
    pub overrides: Option<toml::Table>,
    /// This variant's `train.total_steps` (overrides the sweep's `total_steps`).
    #[serde(default)]
    pub total_steps: Option<u64>,
}

/// A sweep file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// Sweep name.
    pub name: String,
    /// Base experiment config, relative to the sweep file.
    pub base: PathBuf,
    /// Output directory, relative to the sweep file.
    pub out: PathBuf,
    /// Seeds; every variant runs once per seed.
    pub seeds: Vec<u64>,
    /// Training engine.
    #[serde(default)]
    pub engine: Engine,
    /// Overrides `train.total_steps` of every variant.
    #[serde(default)]
    pub total_steps: Option<u64>,
    /// Evaluation.
    #[serde(default)]
    pub eval: EvalSpec,
    /// The variants.
    #[serde(rename = "variant")]
    pub variants: Vec<Variant>,
}

impl SweepFile {
    /// Reads and checks a sweep file; errors name the file and field.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read sweep file", path.display()))?;
        let de = toml::Deserializer::parse(&text).map_err(|e| anyhow::anyhow!("{}: invalid TOML: {e}", path.display()))?;
        let s: Self = serde_path_to_error::deserialize(de)
            .map_err(|e| anyhow::anyhow!("{}: field `{}`: {}", path.display(), e.path(), e.inner()))?;
        let fail = |field: &str, msg: String| anyhow::anyhow!("{}: field `{field}`: {msg}", path.display());
        if s.seeds.is_empty() {
            return Err(fail("seeds", "is empty".into()));
        }
        if s.variants.is_empty() {
            return Err(fail("variant", "no [[variant]] given".into()));
        }
        if s.total_steps == Some(0) {
            return Err(fail("total_steps", "= 0 must be ≥ 1".into()));
        }
        if !(1..=100_000).contains(&s.eval.episodes) {
            return Err(fail("eval.episodes", format!("= {} is outside [1, 100000]", s.eval.episodes)));
        }
        if s.eval.trajectories > s.eval.episodes {
            return Err(fail("eval.trajectories", format!("= {} exceeds eval.episodes = {}", s.eval.trajectories, s.eval.episodes)));
        }
        let mut labels = std::collections::BTreeSet::new();
        for (i, m) in s.eval.models.iter().enumerate() {
            let spec: ColonSpec = m.parse().map_err(|e| fail(&format!("eval.models[{i}]"), e))?;
            let label = match &spec {
                ColonSpec::Builtin(n) => n.as_str().to_string(),
                ColonSpec::Config(p) | ColonSpec::Mesh(p) => p.file_stem().map_or(String::new(), |s| s.to_string_lossy().to_ascii_lowercase()),
            };
            if !labels.insert(label.clone()) {
                return Err(fail(&format!("eval.models[{i}]"), format!("`{m}` has the same name `{label}` as another model")));
            }
        }
        if s.eval.suite > 1000 {
            return Err(fail("eval.suite", format!("= {} is outside [0, 1000]", s.eval.suite)));
        }
        if let Some(k) = s.eval.suite_episodes.filter(|k| !(1..=100_000).contains(k)) {
            return Err(fail("eval.suite_episodes", format!("= {k} is outside [1, 100000]")));
        }
        if s.eval.suite > 0 && s.eval.trajectories > s.eval.episodes_per_suite_colon() {
            return Err(fail("eval.trajectories", format!("= {} exceeds eval.suite_episodes = {}", s.eval.trajectories, s.eval.episodes_per_suite_colon())));
        }
        let mut names = std::collections::BTreeSet::new();
        for (i, v) in s.variants.iter().enumerate() {
            if v.name.is_empty() || !v.name.chars().all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c)) {
                return Err(fail(&format!("variant[{i}].name"), format!("`{}` must be non-empty [A-Za-z0-9_.-]", v.name)));
            }
            if !names.insert(v.name.clone()) {
                return Err(fail(&format!("variant[{i}].name"), format!("`{}` is used twice", v.name)));
            }
            if v.total_steps == Some(0) {
                return Err(fail(&format!("variant[{i}].total_steps"), "= 0 must be ≥ 1".into()));
            }
            if let Some(k) = v.reward_stage.filter(|k| !(1..=5).contains(k)) {
                return Err(fail(&format!("variant[{i}].reward_stage"), format!("= {k} is outside [1, 5]")));
            }
        }
        Ok(s)
    }
}

/// Deep merge: tables merge key by key, other values replace; a key that is
/// an alternative spelling of another (`ppo.num_minibatches` for
/// `ppo.minibatch_size`, `colon.mesh` for `colon.model`) replaces it.
fn merge(into: &mut toml::Table, from: &toml::Table) {
    for (key, _) in overrides::leaves(from) {
        overrides::drop_alternatives(into, &key, &colonav::config::OVERRIDE_RULES);
    }
    deep_merge(into, from);
}

fn deep_merge(into: &mut toml::Table, from: &toml::Table) {
    for (k, v) in from {
        match (into.get_mut(k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => deep_merge(a, b),
            _ => {
                into.insert(k.clone(), v.clone());
            }
        }
    }
}

/// One training run of the sweep: a variant with a seed.
#[derive(Debug, Clone)]
struct Run {
    variant: Variant,
    seed: u64,
    cfg: ExperimentConfig,
    dir: PathBuf,
}

/// The resolved config of `variant` with `seed`: the preset (or base), the
/// variant's `overrides`, its reward stage and step budget, the seed and
/// name, then the command line's `--set`s.
fn resolve(sweep: &SweepFile, sweep_path: &Path, variant: &Variant, index: usize, seed: u64, sets: &[Override]) -> anyhow::Result<ExperimentConfig> {
    let dir = sweep_path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let file = dir.join(variant.config.as_ref().unwrap_or(&sweep.base));
    let text = std::fs::read_to_string(&file).with_context(|| {
        format!("{}: field `variant[{index}].config`: cannot read {}", sweep_path.display(), file.display())
    })?;
    let mut table: toml::Table = text.parse().map_err(|e| anyhow::anyhow!("{}: invalid TOML: {e}", file.display()))?;
    if let Some(o) = &variant.overrides {
        merge(&mut table, o);
    }
    let mut put = |key: &str, v: toml::Value| {
        overrides::set(&mut table, key, v, &colonav::config::OVERRIDE_RULES).map_err(|(f, m)| anyhow::anyhow!("{}: field `{f}`: {m}", file.display()))
    };
    if let Some(k) = variant.reward_stage {
        let st = RewardConfig::ablation_stage(k);
        for (key, on) in [("use_dis", st.use_dis), ("use_dir", st.use_dir), ("use_succ", st.use_succ), ("use_penalty", st.use_penalty), ("use_step", st.use_step)] {
            put(&format!("reward.{key}"), on.into())?;
        }
    }
    if let Some(t) = variant.total_steps.or(sweep.total_steps) {
        put("train.total_steps", toml::Value::Integer(t as i64))?;
    }
    put("seed", toml::Value::Integer(seed as i64))?;
    put("name", format!("{}-{}-s{seed}", sweep.name, variant.name).into())?;
    let merged = toml::to_string(&table).expect("a TOML table serialises");
    let mut cfg = ExperimentConfig::from_toml_str_with(&merged, &file, sets)
        .with_context(|| format!("{}: variant `{}` (config and overrides)", sweep_path.display(), variant.name))?;
    let cfg_dir = std::path::absolute(file.parent().unwrap_or(Path::new("."))).unwrap_or_default();
    cfg.colon.resolve_paths(&cfg_dir);
    cfg.nav.resolve_paths(&cfg_dir);
    Ok(cfg)
}

/// The `--set`s of a sweep, refusing the keys the sweep itself sets per cell.
fn sweep_sets(sets: &[Override]) -> anyhow::Result<&[Override]> {
    if let Some(o) = sets.iter().find(|o| o.key == "seed" || o.key == "name") {
        bail!("--set {}: the sweep sets `{}` of every cell (use the sweep file's `seeds` and `name`)", o.text, o.key);
    }
    Ok(sets)
}

/// The evaluation colons of a sweep: their file-name labels and specs
/// (config and mesh paths relative to the sweep file).
fn eval_models(sweep: &SweepFile, sweep_path: &Path) -> Vec<(String, ColonSpec)> {
    let dir = sweep_path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    sweep
        .eval
        .models
        .iter()
        .filter_map(|m| m.parse::<ColonSpec>().ok())
        .map(|spec| {
            let spec = super::colon::relative_to(spec, dir);
            let label = match &spec {
                ColonSpec::Builtin(n) => n.as_str().to_string(),
                ColonSpec::Config(p) | ColonSpec::Mesh(p) => p.file_stem().map_or(String::new(), |s| s.to_string_lossy().to_ascii_lowercase()),
            };
            (label, spec)
        })
        .collect()
}

/// What `eval-<model>.json` holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalFile {
    /// Evaluation model.
    pub model: String,
    /// Summary over the episodes.
    pub summary: EvalSummary,
    /// Per-episode metrics.
    pub episodes: Vec<colonav::eval::EpisodeMetrics>,
    /// Tip positions (mm) of the first episodes.
    pub trajectories: Vec<Vec<[f32; 3]>>,
    /// For the suite: each colon's name and summary (the pooled summary is `summary`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub colons: Vec<(String, EvalSummary)>,
}

/// What `done.json` holds: the run finished training and every evaluation.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DoneFile {
    /// Variant.
    pub variant: String,
    /// Label.
    pub label: String,
    /// Method.
    pub method: Method,
    /// Seed.
    pub seed: u64,
    /// Training colon.
    pub train_model: String,
    /// Env steps trained (0 for the expert).
    pub env_steps: u64,
    /// PPO updates (0 for the expert).
    pub updates: u64,
    /// Wall time of training in this and earlier invocations, s.
    pub train_wall_s: f64,
    /// Wall time of the evaluations, s.
    pub eval_wall_s: f64,
    /// FNV-1a hash of the resolved config.
    pub config_hash: String,
    /// Commit of the binary.
    pub commit: String,
}

/// FNV-1a of the resolved config text and, with `nav.depth_source = "model"`,
/// of the depth network's weight bytes instead of their path: retraining the
/// network reruns its cells, moving the checkout does not.
fn config_hash(cfg: &ExperimentConfig) -> String {
    let mut h = colonav::ppo::codec::Fnv1a64::new();
    let weights = cfg.nav.depth_weights.clone().filter(|_| cfg.nav.depth_source == DepthSource::Model);
    let mut located = cfg.clone();
    if weights.is_some() {
        located.nav.depth_weights = None;
    }
    h.write(located.to_toml_string().as_bytes());
    if let Some(w) = weights {
        // An unreadable file hashes as empty here; training then names it.
        h.write(&std::fs::read(w).unwrap_or_default());
    }
    format!("{:016x}", h.finish())
}

/// Runs the sweep.
pub fn run(a: SweepArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let sweep = SweepFile::load(&a.file)?;
    let base_dir = a.file.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let out = base_dir.join(&sweep.out);
    for n in &a.only {
        if !sweep.variants.iter().any(|v| &v.name == n) {
            bail!("--only: no variant `{n}` in {}", a.file.display());
        }
    }
    let mut runs = Vec::new();
    let mut cell = 0usize; // index over every variant × seed of the file: what --shard splits
    for (i, v) in sweep.variants.iter().enumerate() {
        let seeds: &[u64] = if v.method == Method::Expert { &sweep.seeds[..1] } else { &sweep.seeds };
        for &seed in seeds {
            let k = cell;
            cell += 1;
            if (!a.only.is_empty() && !a.only.contains(&v.name)) || a.shard.is_some_and(|s| !s.owns(k)) {
                continue;
            }
            let cfg = resolve(&sweep, &a.file, v, i, seed, sweep_sets(&a.sets.set)?)?;
            let dir = out.join("runs").join(&v.name).join(format!("seed-{seed}"));
            runs.push(Run { variant: v.clone(), seed, cfg, dir });
        }
    }
    // results.csv holds every finished cell of the sweep file, not only the
    // variants this invocation trains (`--only` must not drop the others' rows).
    let every: Vec<PathBuf> = sweep
        .variants
        .iter()
        .flat_map(|v| {
            let seeds: &[u64] = if v.method == Method::Expert { &sweep.seeds[..1] } else { &sweep.seeds };
            seeds.iter().map(|s| out.join("runs").join(&v.name).join(format!("seed-{s}"))).collect::<Vec<_>>()
        })
        .collect();
    let pending: Vec<&Run> = runs.iter().filter(|r| !is_done(r)).collect();
    let shard = a.shard.map(|s| format!(", shard {}/{}", s.index, s.count)).unwrap_or_default();
    let header = format!("sweep {}: {} runs, {} done, {} to do ({:?} engine, {} job(s){shard}) → {}", sweep.name, runs.len(), runs.len() - pending.len(), pending.len(), sweep.engine, a.jobs, out.display());
    if a.list {
        // The listing is written in one go, and a reader that stops early
        // (`| head`) ends it quietly (a print macro would panic on the closed pipe).
        use std::fmt::Write as _;
        let mut text = format!("{header}\n");
        for r in &runs {
            let state = if is_done(r) {
                "done".to_owned()
            } else if let Some(h) = holder_of(&r.dir.join(CLAIM_FILE)) {
                format!("running ({h})")
            } else {
                "to do".to_owned()
            };
            let _ = writeln!(text, "  {:<24} seed {:<6} {state}", r.variant.name, r.seed);
        }
        // The evaluation colons: length, tightest bend, range of the mean radius.
        let describe = |text: &mut String, name: &str, m: &ColonModel| {
            let l = m.length();
            let (lo, hi) = (0..=200).map(|i| m.local_radius(l * i as f32 / 200.0)).fold((f32::INFINITY, 0.0f32), |(a, b), r| (a.min(r), b.max(r)));
            let _ = writeln!(text, "  {name:<14} L_c {l:>5.0} mm  tightest bend {:>5.0} mm  mean radius {lo:.1}-{hi:.1} mm  {:?}", m.centerline.min_curvature_radius(), m.texture.preset());
        };
        let _ = writeln!(text, "training colon c0, then the evaluation colons ({} episodes each from seed {}):", sweep.eval.episodes, sweep.eval.seed);
        describe(&mut text, "c0", &ColonModel::builtin(colonav::config::ColonModelName::C0));
        for (name, spec) in eval_models(&sweep, &a.file) {
            let colon = colon_config(&spec, &MeshOptions::default(), None)?;
            describe(&mut text, &name, &ColonModel::from_config(&colon, Path::new(""))?);
        }
        if sweep.eval.suite > 0 {
            let _ = writeln!(text, "evaluation suite (seed {}, {} episodes per colon):", sweep.eval.suite_seed, sweep.eval.episodes_per_suite_colon());
            for spec in suite(sweep.eval.suite_seed, sweep.eval.suite) {
                describe(&mut text, &spec.name, &ColonModel::procedural(&spec)?);
            }
        }
        super::write_stdout(&text)?;
        return Ok(());
    }
    outln!("{header}");
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let models = eval_models(&sweep, &a.file);
    write_centerlines(&out, &models, &sweep.eval)?;

    let next = AtomicUsize::new(0);
    let ran = AtomicUsize::new(0);
    let stale = std::time::Duration::from_secs(a.stale_claim_s);
    let failed = AtomicBool::new(false);
    let errors = Mutex::new(Vec::<String>::new());
    let results_lock = Mutex::new(());
    let jobs = (a.jobs as usize).min(pending.len()).max(1);
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                loop {
                    if failed.load(Ordering::SeqCst) {
                        break;
                    }
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(r) = pending.get(i) else { break };
                    // Another process (this machine or one sharing the
                    // directory) may run or have finished the cell.
                    let claim = match Claim::try_take(&r.dir.join(CLAIM_FILE), stale) {
                        Ok(Some(c)) if !is_done(r) => c,
                        Ok(Some(_)) => continue,
                        Ok(None) => {
                            // A progress line: a stdout error must not stop the other cells.
                            let line = format!("{} seed {}: running elsewhere ({}), skipped\n", r.variant.name, r.seed, holder_of(&r.dir.join(CLAIM_FILE)).unwrap_or_default());
                            super::write_stdout(&line).ok();
                            continue;
                        }
                        Err(e) => {
                            errors.lock().expect("errors lock").push(format!("{} seed {}: {e:#}", r.variant.name, r.seed));
                            failed.store(true, Ordering::SeqCst);
                            continue;
                        }
                    };
                    let result = run_cell(&sweep, &models, r);
                    drop(claim);
                    match result {
                        Ok(()) => {
                            ran.fetch_add(1, Ordering::SeqCst);
                            let _g = results_lock.lock().expect("results lock");
                            if let Err(e) = write_results_locked(&out, &every, stale) {
                                errors.lock().expect("errors lock").push(format!("{e:#}"));
                                failed.store(true, Ordering::SeqCst);
                            }
                        }
                        Err(e) => {
                            errors.lock().expect("errors lock").push(format!("{} seed {}: {e:#}", r.variant.name, r.seed));
                            failed.store(true, Ordering::SeqCst);
                        }
                    }
                }
            });
        }
    });
    write_results_locked(&out, &every, stale)?;
    {
        let _dir = Claim::take_waiting(&out.join(DIR_LOCK_FILE), stale, DIR_LOCK_WAIT)?;
        record_invocation(&out, &a, &sweep, started.elapsed().as_secs_f64(), ran.load(Ordering::SeqCst))?;
    }
    let errors = errors.into_inner().expect("errors lock");
    if let Some(first) = errors.first() {
        bail!("{first}");
    }
    outln!("sweep {} finished in {:.1} s; results in {}", sweep.name, started.elapsed().as_secs_f64(), out.join("results.csv").display());
    Ok(())
}

/// A cell's claim file (in its run directory) while a process runs it.
const CLAIM_FILE: &str = "claim.lock";
/// The output directory's lock, held while `results.csv` or `sweep.json`
/// is rewritten (processes sharing the directory take turns).
const DIR_LOCK_FILE: &str = ".sweep.lock";
/// How long a process waits for the directory lock before giving up.
const DIR_LOCK_WAIT: std::time::Duration = std::time::Duration::from_secs(300);

/// `write_results` under the output directory's lock: with several
/// processes, the last writer's file holds every cell finished by then.
fn write_results_locked(out: &Path, dirs: &[PathBuf], stale: std::time::Duration) -> anyhow::Result<()> {
    let _dir = Claim::take_waiting(&out.join(DIR_LOCK_FILE), stale, DIR_LOCK_WAIT)?;
    write_results(out, dirs)
}

fn is_done(r: &Run) -> bool {
    let Ok(text) = std::fs::read_to_string(r.dir.join("done.json")) else { return false };
    serde_json::from_str::<DoneFile>(&text).is_ok_and(|d| d.config_hash == config_hash(&r.cfg))
}

/// Trains (unless the expert) and evaluates one run, then writes `done.json`.
fn run_cell(sweep: &SweepFile, models: &[(String, ColonSpec)], r: &Run) -> anyhow::Result<()> {
    std::fs::create_dir_all(&r.dir).with_context(|| format!("cannot create {}", r.dir.display()))?;
    let toml = r.cfg.to_toml_string();
    write_atomic(&r.dir.join("config.toml"), toml.as_bytes())?;
    let commit = super::train::current_commit();
    let (policy, env_steps, updates, train_wall_s) = match r.variant.method {
        Method::Expert => (None, 0, 0, 0.0),
        Method::Ppo => {
            let (p, steps, ups, wall) = match sweep.engine {
                Engine::Sync => train_sync(r, &commit)?,
            };
            (Some(p), steps, ups, wall)
        }
    };
    let t_eval = Instant::now();
    let mut policy = policy;
    for (m, spec) in models {
        let mut cfg = r.cfg.clone();
        cfg.colon = colon_config(spec, &MeshOptions::default(), Some(&r.cfg.colon))?;
        let (e, k) = (&sweep.eval, sweep.eval.trajectories);
        let run: EvalRun = match &mut policy {
            Some(p) => evaluate_policy(&cfg, p, e.episodes, e.seed, k)?,
            None => {
                let mut expert = Expert::new(&cfg.baseline.expert, &cfg.robot, e.seed);
                evaluate_controller(&cfg, &mut expert, e.episodes, e.seed, k)?
            }
        };
        let file = EvalFile {
            model: m.clone(),
            summary: run.summary,
            episodes: run.metrics,
            trajectories: run.records.iter().map(trajectory).collect(),
            colons: Vec::new(),
        };
        write_eval(r, &file)?;
    }
    if sweep.eval.suite > 0 {
        let file = evaluate_suite(&sweep.eval, r, policy.as_mut())?;
        write_eval(r, &file)?;
    }
    let done = DoneFile {
        variant: r.variant.name.clone(),
        label: r.variant.label.clone().unwrap_or_else(|| r.variant.name.clone()),
        method: r.variant.method,
        seed: r.seed,
        train_model: r.cfg.colon.label(),
        env_steps,
        updates,
        train_wall_s,
        eval_wall_s: t_eval.elapsed().as_secs_f64(),
        config_hash: config_hash(&r.cfg),
        commit,
    };
    write_atomic(&r.dir.join("done.json"), serde_json::to_string_pretty(&done)?.as_bytes())?;
    Ok(())
}

/// Writes `eval-<model>.json` of a run and prints its headline.
fn write_eval(r: &Run, file: &EvalFile) -> anyhow::Result<()> {
    write_atomic(&r.dir.join(format!("eval-{}.json", file.model)), serde_json::to_string(file)?.as_bytes())?;
    eprintln!(
        "{} seed {} on {}: success {:.2} D_geo {} S_nav (paper) {} J {}",
        r.variant.name, r.seed, file.model, file.summary.success_rate.mean, file.summary.d_geo, file.summary.s_nav_literal, file.summary.jerk_mm_s3
    );
    Ok(())
}

/// The run's policy (or the expert, when `policy` is `None`) on every colon of
/// the evaluation suite, `suite_episodes` episodes each from the evaluation
/// seed; the summary pools all of them, `colons` holds each colon's.
fn evaluate_suite(spec: &EvalSpec, r: &Run, mut policy: Option<&mut Policy>) -> anyhow::Result<EvalFile> {
    let (mut metrics, mut colons, mut trajectories) = (Vec::new(), Vec::new(), Vec::new());
    for (k, colon) in suite(spec.suite_seed, spec.suite).into_iter().enumerate() {
        let mut cfg = r.cfg.clone();
        cfg.colon.model = None;
        cfg.colon.mesh = None;
        cfg.colon.procedural = Some(colon.clone());
        let keep = if k + 1 == spec.suite { spec.trajectories } else { 0 };
        let episodes = spec.episodes_per_suite_colon();
        let run: EvalRun = match policy.as_deref_mut() {
            Some(p) => evaluate_policy(&cfg, p, episodes, spec.seed, keep)?,
            None => {
                let mut expert = Expert::new(&cfg.baseline.expert, &cfg.robot, spec.seed);
                evaluate_controller(&cfg, &mut expert, episodes, spec.seed, keep)?
            }
        };
        trajectories.extend(run.records.iter().map(trajectory));
        colons.push((colon.name, run.summary));
        metrics.extend(run.metrics);
    }
    Ok(EvalFile { model: SUITE_MODEL.into(), summary: summarize(&metrics), episodes: metrics, trajectories, colons })
}

/// The evaluation-model name of the procedural suite in results and plots.
pub const SUITE_MODEL: &str = "suite";

fn trajectory(rec: &EpisodeRecord) -> Vec<[f32; 3]> {
    rec.steps.iter().map(|s| s.tip_mm.to_array()).collect()
}

/// Header of a run's `metrics.csv`.
const METRICS_HEADER: &str = "update,env_steps,episodes,mean_return,success_rate,progress,mean_length,mean_reward,kl,lambda,episode_cost,bc_loss,wall_s,lr,entropy,v_loss,explained_variance,clip_frac";

/// Trains one run with the synchronous trainer to `train.total_steps`, resuming
/// from its newest checkpoint; returns the final policy, env steps, updates and
/// the training wall time summed over invocations.
fn train_sync(r: &Run, commit: &str) -> anyhow::Result<(Policy, u64, u64, f64)> {
    let cfg = &r.cfg;
    let ckpts = CheckpointDir::new(r.dir.join("checkpoints"), cfg.train.keep_checkpoints)?;
    let metrics_path = r.dir.join("metrics.csv");
    let wall_path = r.dir.join("train_wall_s.txt");
    // A cell trained under another config hash (e.g. retrained depth
    // weights) starts over: its checkpoints belong to another run.
    let stale = std::fs::read_to_string(r.dir.join("run.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.get("config_hash").and_then(|h| h.as_str()).map(str::to_string))
        .is_some_and(|h| h != config_hash(cfg));
    if stale {
        eprintln!("{} seed {}: trained under another config; starting over", r.variant.name, r.seed);
        let _ = std::fs::remove_dir_all(ckpts.path());
        let _ = std::fs::remove_file(&metrics_path);
        let _ = std::fs::remove_file(&wall_path);
    }
    let ckpts = CheckpointDir::new(r.dir.join("checkpoints"), cfg.train.keep_checkpoints)?;
    let (mut trainer, mut rows, mut wall_before) = match ckpts.latest()? {
        Some(path) => {
            let ckpt = Checkpoint::load(&path)?;
            let t = SyncTrainer::resume(cfg, ckpt).with_context(|| format!("cannot resume {}", path.display()))?;
            let upto = t.updates();
            let rows: Vec<String> = std::fs::read_to_string(&metrics_path)
                .unwrap_or_default()
                .lines()
                .skip(1)
                .filter(|l| l.split(',').next().and_then(|u| u.parse::<u64>().ok()).is_some_and(|u| u <= upto))
                .map(str::to_string)
                .collect();
            let wall: f64 = std::fs::read_to_string(&wall_path).ok().and_then(|s| s.trim().parse().ok()).unwrap_or(0.0);
            eprintln!("{} seed {}: resuming at update {upto}", r.variant.name, r.seed);
            (t, rows, wall)
        }
        None => (SyncTrainer::new(cfg)?, Vec::new(), 0.0),
    };
    let run = serde_json::json!({
        "name": cfg.name, "seed": cfg.seed, "commit": commit, "engine": "sync",
        "config_hash": config_hash(cfg), "variant": r.variant.name,
    });
    write_atomic(&r.dir.join("run.json"), serde_json::to_string_pretty(&run)?.as_bytes())?;
    let per_update = (cfg.train.envs * cfg.ppo.horizon) as u64;
    let total = cfg.train.total_steps.div_ceil(per_update);
    let started = Instant::now();
    let save = |trainer: &SyncTrainer, rows: &[String], wall: f64| -> anyhow::Result<()> {
        let mut text = String::from(METRICS_HEADER);
        text.push('\n');
        for row in rows {
            text.push_str(row);
            text.push('\n');
        }
        write_atomic(&metrics_path, text.as_bytes())?;
        write_atomic(&wall_path, format!("{wall:.3}\n").as_bytes())?;
        ckpts.save(&trainer.checkpoint(), false)?;
        Ok(())
    };
    while trainer.updates() < total {
        let it: IterationStats = trainer.iteration()?;
        let (lambda, cost, bc) = match trainer.baseline() {
            Some(b) => (b.lambda(), b.last_episode_cost(), trainer.learner().extra_stats().bc_loss),
            None => (0.0, 0.0, 0.0),
        };
        let w = &it.window;
        rows.push(format!(
            "{},{},{},{:.4},{:.4},{:.4},{:.1},{:.5},{:.5},{:.4},{:.4},{:.5},{:.2},{:.3e},{:.4},{:.5},{:.4},{:.4}",
            it.updates, it.env_steps, it.episodes, w.mean_return, w.success_rate, w.mean_progress, w.mean_length,
            it.rollout.mean_reward, it.update.kl, lambda, cost, bc, wall_before + started.elapsed().as_secs_f64(),
            it.update.lr, it.update.entropy, it.update.v_loss, it.update.explained_variance, it.update.clip_frac
        ));
        if it.updates.is_multiple_of(cfg.train.checkpoint_every) {
            save(&trainer, &rows, wall_before + started.elapsed().as_secs_f64())?;
        }
    }
    wall_before += started.elapsed().as_secs_f64();
    save(&trainer, &rows, wall_before)?;
    let policy = Policy::new(trainer.learner().policy_weights())?;
    Ok((policy, trainer.counters().env_steps, trainer.updates(), wall_before))
}

/// `centerlines/<model>.csv`: `x,y,z` of every centerline station (for
/// trajectory plots); `suite.csv` is the suite's hardest (last) colon.
fn write_centerlines(out: &Path, models: &[(String, ColonSpec)], spec: &EvalSpec) -> anyhow::Result<()> {
    let dir = out.join("centerlines");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut built = Vec::new();
    for (m, s) in models {
        let colon = colon_config(s, &MeshOptions::default(), None)?;
        built.push((m.clone(), ColonModel::from_config(&colon, Path::new(""))?));
    }
    if spec.suite > 0 {
        let hardest = suite_colon(spec.suite_seed, spec.suite - 1, spec.suite);
        built.push((SUITE_MODEL.into(), ColonModel::procedural(&hardest)?));
    }
    for (m, model) in built {
        let mut text = String::from("x,y,z\n");
        for f in model.centerline.frames() {
            text.push_str(&format!("{:.3},{:.3},{:.3}\n", f.pos.x, f.pos.y, f.pos.z));
        }
        write_atomic(&dir.join(format!("{m}.csv")), text.as_bytes())?;
    }
    Ok(())
}

/// Header of `results.csv`.
pub const RESULTS_HEADER: &str = "variant,label,method,seed,train_model,eval_model,env_steps,updates,train_wall_s,episodes,success,d_geo,d_geo_std,s_nav,s_nav_std,s_nav_literal,jerk,jerk_std,collisions,collisions_std,progress,progress_std,path_mm,d_geo_true,d_geo_true_std,commit,s_nav_literal_std,s_nav_excess,s_nav_excess_std";

/// `results.csv`: one row per finished cell (run × evaluation model), in sweep order.
fn write_results(out: &Path, dirs: &[PathBuf]) -> anyhow::Result<()> {
    let mut text = String::from(RESULTS_HEADER);
    text.push('\n');
    let f = |m: &MetricSummary| if m.mean.is_finite() { format!("{:.5}", m.mean) } else { String::new() };
    let s = |m: &MetricSummary| if m.std.is_finite() { format!("{:.5}", m.std) } else { String::new() };
    for dir in dirs {
        let Ok(done) = std::fs::read_to_string(dir.join("done.json")) else { continue };
        let Ok(done) = serde_json::from_str::<DoneFile>(&done) else { continue };
        let mut evals: Vec<PathBuf> = std::fs::read_dir(dir)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("eval-") && n.ends_with(".json")))
            .collect();
        evals.sort();
        for p in evals {
            let e: EvalFile = serde_json::from_str(&std::fs::read_to_string(&p)?).with_context(|| format!("{}: corrupt", p.display()))?;
            let m = &e.summary;
            text.push_str(&format!(
                "{},{},{},{},{},{},{},{},{:.1},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                done.variant,
                done.label.replace(',', ";"),
                serde_json::to_value(done.method)?.as_str().unwrap_or("ppo"),
                done.seed,
                done.train_model,
                e.model,
                done.env_steps,
                done.updates,
                done.train_wall_s,
                m.episodes,
                f(&m.success_rate),
                f(&m.d_geo),
                s(&m.d_geo),
                f(&m.s_nav),
                s(&m.s_nav),
                f(&m.s_nav_literal),
                f(&m.jerk_mm_s3),
                s(&m.jerk_mm_s3),
                f(&m.collision_steps),
                s(&m.collision_steps),
                f(&m.progress),
                s(&m.progress),
                f(&m.path_length_mm),
                f(&m.d_geo_true),
                s(&m.d_geo_true),
                done.commit,
                s(&m.s_nav_literal),
                f(&m.s_nav_excess),
                s(&m.s_nav_excess),
            ));
        }
    }
    write_atomic(&out.join("results.csv"), text.as_bytes())?;
    Ok(())
}

/// Appends this invocation (command, commit, cells it ran, wall time) to
/// `sweep.json` (call it holding the directory lock).
fn record_invocation(out: &Path, a: &SweepArgs, sweep: &SweepFile, wall_s: f64, runs: usize) -> anyhow::Result<()> {
    let path = out.join("sweep.json");
    let mut doc: serde_json::Value = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_else(|| serde_json::json!({ "invocations": [] }));
    doc["sweep"] = serde_json::to_value(sweep)?;
    let cmd: Vec<String> = std::env::args().collect();
    let inv = serde_json::json!({
        "command": cmd.join(" "),
        "commit": super::train::current_commit(),
        "jobs": a.jobs,
        "runs_done": runs,
        "wall_s": (wall_s * 10.0).round() / 10.0,
    });
    if let Some(list) = doc["invocations"].as_array_mut() {
        list.push(inv);
    }
    write_atomic(&path, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    Ok(())
}

#[cfg(test)]
#[path = "../../../tests/integration/mutate/mod.rs"]
mod mutate;

#[cfg(test)]
mod tests {
    use super::*;

    /// Hostile sweep files (issue 15): mutated copies of `experiments/*.toml`
    /// — structure-aware, token and byte edits, fixed seed, a fixed number
    /// of cases (2,000, or `COLONAV_FUZZ_CASES`) — end in an error naming the
    /// sweep file or the preset it points to, never a panic.
    #[test]
    fn fuzz_sweep_files() {
        use rand::SeedableRng;
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let exp = root.join("experiments");
        let seeds: Vec<Vec<u8>> = ["baselines.toml", "reward_ablation.toml", "smoothness.toml", "learned_depth.toml"]
            .iter()
            .map(|f| std::fs::read(exp.join(f)).unwrap())
            .collect();
        let max_cases = std::env::var("COLONAV_FUZZ_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(2_000usize);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(81);
        // Next to the real ones, so relative `base` / `config` paths resolve.
        let file = exp.join(format!(".fuzz-{}.toml", std::process::id()));
        let parse = |p: &Path| -> anyhow::Result<()> {
            let s = SweepFile::load(p)?;
            for (i, v) in s.variants.iter().enumerate() {
                for &seed in &s.seeds {
                    resolve(&s, p, v, i, seed, &[])?;
                }
            }
            Ok(())
        };
        let (mut cases, mut rejected, mut failures) = (0usize, 0usize, Vec::new());
        let t0 = std::time::Instant::now();
        for s in &seeds {
            std::fs::write(&file, s).unwrap();
            parse(&file).expect("the shipped sweep files are valid");
        }
        let kinds = [mutate::Mutation::Toml, mutate::Mutation::Text, mutate::Mutation::Bytes];
        while cases < max_cases {
            let bytes = kinds[cases % 3].apply(&mut rng, &seeds[cases % seeds.len()]);
            std::fs::write(&file, &bytes).unwrap();
            cases += 1;
            match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| parse(&file))) {
                Err(_) => failures.push(format!("panic on {}", String::from_utf8_lossy(&bytes))),
                Ok(Err(e)) => {
                    rejected += 1;
                    let msg = format!("{e:#}");
                    if !msg.contains(".fuzz-") && !msg.contains("configs/") {
                        failures.push(format!("error names no file: {msg}"));
                    }
                }
                Ok(Ok(())) => {}
            }
            if failures.len() >= 3 {
                break;
            }
        }
        let _ = std::fs::remove_file(&file);
        eprintln!("fuzz sweep files: {cases} cases in {:.1} s ({rejected} rejected)", t0.elapsed().as_secs_f64());
        assert!(failures.is_empty(), "{}", failures.join("\n"));
    }

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn variants_resolve_presets_stages_and_overrides_and_errors_name_the_field() {
        let dir = std::env::temp_dir().join(format!("colonav-sweep-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write(&dir, "base.toml", "name = \"b\"\n[reward]\nhorizon_steps = 77\n[ppo]\nminibatch_size = 64\n");
        let sweep = write(
            &dir,
            "s.toml",
            "name = \"t\"\nbase = \"base.toml\"\nout = \"o\"\nseeds = [3]\ntotal_steps = 512\n\
             [[variant]]\nname = \"stage2\"\nreward_stage = 2\n\
             [[variant]]\nname = \"ov\"\ntotal_steps = 2048\noverrides = { ppo = { horizon = 32 }, reward = { w_dir = 0.5 } }\n\
             [[variant]]\nname = \"nm\"\noverrides = { ppo = { num_minibatches = 2 } }\n",
        );
        let s = SweepFile::load(&sweep).unwrap();
        let c = resolve(&s, &sweep, &s.variants[0], 0, 3, &[]).unwrap();
        assert!(c.reward.use_dis && c.reward.use_dir && !c.reward.use_succ && !c.reward.use_step && !c.reward.use_penalty);
        assert_eq!((c.seed, c.train.total_steps, c.reward.horizon_steps), (3, 512, 77));
        let c = resolve(&s, &sweep, &s.variants[1], 1, 3, &[]).unwrap();
        assert_eq!((c.ppo.horizon, c.reward.w_dir, c.reward.horizon_steps, c.train.total_steps), (32, 0.5, 77, 2048));
        // An override in the other spelling replaces the preset's minibatch size.
        let c = resolve(&s, &sweep, &s.variants[2], 2, 3, &[]).unwrap();
        assert_eq!(c.ppo.minibatch_size, 128);
        // `--set` applies after the variant's own settings, and wins.
        let sets: Vec<Override> = ["ppo.gamma=0.97", "train.total_steps=4096", "reward.use_succ=true"].iter().map(|x| x.parse().unwrap()).collect();
        let c = resolve(&s, &sweep, &s.variants[0], 0, 3, &sets).unwrap();
        assert_eq!((c.ppo.gamma, c.train.total_steps, c.reward.use_succ, c.reward.use_step), (0.97, 4096, true, false));
        let bad: Vec<Override> = vec!["ppo.gamma=7".parse().unwrap()];
        let e = format!("{:#}", resolve(&s, &sweep, &s.variants[0], 0, 3, &bad).unwrap_err());
        assert!(e.contains("ppo.gamma") && e.contains("--set ppo.gamma=7") && !e.contains('\n'), "{e}");
        let e = sweep_sets(&["seed=2".parse().unwrap()]).unwrap_err().to_string();
        assert!(e.contains("seeds"), "{e}");

        let bad = write(&dir, "bad.toml", "name = \"t\"\nbase = \"base.toml\"\nout = \"o\"\nseeds = [1]\n[[variant]]\nname = \"x\"\nreward_stage = 9\n");
        let e = SweepFile::load(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("variant[0].reward_stage"), "{e}");
        let bad = write(&dir, "bad2.toml", "name = \"t\"\nbase = \"base.toml\"\nout = \"o\"\nseeds = [1]\n[[variant]]\nname = \"x\"\noverrides = { ppo = { gamma = 2.0 } }\n");
        let s = SweepFile::load(&bad).unwrap();
        let e = format!("{:#}", resolve(&s, &bad, &s.variants[0], 0, 1, &[]).unwrap_err());
        assert!(e.contains("ppo.gamma") && e.contains("variant `x`"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn eval_models_take_every_colon_form_relative_to_the_sweep_file() {
        let dir = std::env::temp_dir().join(format!("colonav-sweep-models-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let head = "name = \"t\"\nbase = \"base.toml\"\nout = \"o\"\nseeds = [1]\n[[variant]]\nname = \"a\"\n";
        let file = write(&dir, "s.toml", &format!("{head}[eval]\nmodels = [\"C2\", \"colons/bent.toml\", \"meshes/wall.ply\"]\n"));
        let s = SweepFile::load(&file).unwrap();
        let m = eval_models(&s, &file);
        let labels: Vec<&str> = m.iter().map(|(l, _)| l.as_str()).collect();
        assert_eq!(labels, ["c2", "bent", "wall"]);
        assert_eq!(m[1].1, ColonSpec::Config(dir.join("colons/bent.toml")));
        assert_eq!(m[2].1, ColonSpec::Mesh(dir.join("meshes/wall.ply")));
        let bad = write(&dir, "bad.toml", &format!("{head}[eval]\nmodels = [\"c1\", \"wall.obj\", \"x/wall.stl\"]\n"));
        let e = SweepFile::load(&bad).unwrap_err().to_string();
        assert!(e.contains("eval.models[2]") && e.contains("same name `wall`"), "{e}");
        let bad = write(&dir, "bad2.toml", &format!("{head}[eval]\nmodels = [\"c9\"]\n"));
        let e = SweepFile::load(&bad).unwrap_err().to_string();
        assert!(e.contains("eval.models[0]") && e.contains("c0, c1, c2"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_config_hash_follows_the_weight_bytes_not_their_path() {
        let dir = std::env::temp_dir().join(format!("colonav-sweep-hash-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (a, b) = (dir.join("a.safetensors"), dir.join("b.safetensors"));
        std::fs::write(&a, b"weights").unwrap();
        std::fs::write(&b, b"weights").unwrap();
        let mut cfg = ExperimentConfig::default();
        cfg.nav.depth_source = DepthSource::Model;
        cfg.nav.depth_weights = Some(a.clone());
        let ha = config_hash(&cfg);
        cfg.nav.depth_weights = Some(b.clone());
        assert_eq!(config_hash(&cfg), ha, "same bytes elsewhere: same cell");
        std::fs::write(&b, b"retrained").unwrap();
        assert_ne!(config_hash(&cfg), ha, "new bytes: the cell reruns");
        assert_eq!(config_hash(&ExperimentConfig::default()).len(), 16);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn sweep_is_resumable_and_a_resumed_run_gives_the_same_row() {
        let dir = std::env::temp_dir().join(format!("colonav-sweep-run-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        write(
            &dir,
            "base.toml",
            "name = \"b\"\n[camera]\nwidth = 16\nheight = 16\n[train]\nenvs = 2\ncheckpoint_every = 1\n\
             [ppo]\nhorizon = 16\nminibatch_size = 32\n[reward]\nhorizon_steps = 30\n",
        );
        let file = write(
            &dir,
            "s.toml",
            "name = \"t\"\nbase = \"base.toml\"\nout = \"o\"\nseeds = [1]\ntotal_steps = 64\n\
             [eval]\nmodels = [\"c1\"]\nepisodes = 1\nsuite = 2\nsuite_seed = 5\n\
             [[variant]]\nname = \"a\"\nreward_stage = 2\n[[variant]]\nname = \"e\"\nmethod = \"expert\"\n",
        );
        let args = || SweepArgs { file: file.clone(), jobs: 2, only: vec![], list: false, shard: None, stale_claim_s: 600, sets: Default::default() };
        run(args()).unwrap();
        let results = dir.join("o/results.csv");
        let first = std::fs::read_to_string(&results).unwrap();
        // Two runs × (C1 + the suite), the header.
        assert_eq!(first.lines().count(), 5, "{first}");
        let suite: EvalFile = serde_json::from_str(&std::fs::read_to_string(dir.join("o/runs/a/seed-1/eval-suite.json")).unwrap()).unwrap();
        let names: Vec<&str> = suite.colons.iter().map(|c| c.0.as_str()).collect();
        assert_eq!(names, ["suite-5-0", "suite-5-1"], "one summary per suite colon");
        assert_eq!((suite.episodes.len(), suite.trajectories.len()), (2, 1), "episodes pooled; trajectories of the last colon");
        assert!(dir.join("o/centerlines/suite.csv").exists());
        // Everything done: nothing is rerun, the file is the same.
        run(args()).unwrap();
        assert_eq!(std::fs::read_to_string(&results).unwrap(), first);
        // `--only` one variant still writes every finished cell's rows.
        run(SweepArgs { only: vec!["e".into()], ..args() }).unwrap();
        assert_eq!(std::fs::read_to_string(&results).unwrap(), first, "--only e kept variant a's rows");
        // Interrupted after training: resume from the newest checkpoint, same row.
        let run_dir = dir.join("o/runs/a/seed-1");
        std::fs::remove_file(run_dir.join("done.json")).unwrap();
        std::fs::remove_file(run_dir.join("checkpoints").join(
            std::fs::read_dir(run_dir.join("checkpoints")).unwrap().filter_map(|e| e.ok()).map(|e| e.file_name()).max().unwrap(),
        ))
        .unwrap();
        run(args()).unwrap();
        let strip = |t: &str| t.lines().map(|l| l.split(',').enumerate().filter(|(i, _)| *i != 8).map(|(_, x)| x).collect::<Vec<_>>().join(",")).collect::<Vec<_>>();
        assert_eq!(strip(&std::fs::read_to_string(&results).unwrap()), strip(&first), "only the wall time may differ");
        // Trained under another config (stale run.json hash): its checkpoints
        // (here made unreadable) are not resumed; the cell starts over.
        std::fs::remove_file(run_dir.join("done.json")).unwrap();
        for e in std::fs::read_dir(run_dir.join("checkpoints")).unwrap().filter_map(|e| e.ok()) {
            std::fs::write(e.path(), b"not a checkpoint").unwrap();
        }
        let run_json = std::fs::read_to_string(run_dir.join("run.json")).unwrap();
        let mut v: serde_json::Value = serde_json::from_str(&run_json).unwrap();
        v["config_hash"] = "0000000000000000".into();
        std::fs::write(run_dir.join("run.json"), v.to_string()).unwrap();
        run(args()).unwrap();
        assert_eq!(strip(&std::fs::read_to_string(&results).unwrap()), strip(&first), "started over, same row");
        // The report of the sweep: tables and every plot, the 3-D trajectories included.
        super::super::report::run(super::super::report::ReportArgs { dir: dir.join("o"), font: None }).unwrap();
        let md = std::fs::read_to_string(dir.join("o/report.md")).unwrap();
        assert!(md.contains("## Evaluation on C1") && md.contains("## Evaluation on SUITE") && md.contains("| a |"), "{md}");
        for plot in ["bars_c1", "trajectories_c1", "trajectories3d_c1", "bars_suite", "learning_success"] {
            let len = std::fs::metadata(dir.join(format!("o/plots/{plot}.png"))).map(|m| m.len()).unwrap_or(0);
            assert!(len > 1000, "{plot}.png: {len} bytes");
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
