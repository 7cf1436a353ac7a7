//! `colonav eval`: the paper's navigation metrics of a trained policy.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use colonav::checkpoint::Checkpoint;
use colonav::config::ExperimentConfig;
use colonav::nav::DepthSource;
use colonav::ppo::Policy;
use colonav::baselines::expert::Expert;
use colonav::train::{evaluate, evaluate_controller};

/// Arguments of `colonav eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Checkpoint file (`.cnav`), or a run directory (its newest checkpoint).
    /// Not used with `--expert`.
    #[arg(required_unless_present = "expert")]
    checkpoint: Option<PathBuf>,
    /// Evaluate the scripted centerline-following expert (`[baseline.expert]`
    /// of `--config`) instead of a trained policy.
    #[arg(long, conflicts_with = "checkpoint")]
    expert: bool,
    /// Experiment config of the expert evaluation (default: the built-in defaults).
    #[arg(long, requires = "expert")]
    config: Option<PathBuf>,
    // The colon to evaluate on (default: the training model).
    #[command(flatten)]
    colon: super::colon::ColonArgs,
    // Overrides of the run's config (or of `--config` with `--expert`).
    #[command(flatten)]
    sets: super::SetArgs,
    /// Evaluate with the navigation target from this DepthColNet weight file
    /// (sets `nav.depth_source = "model"`; e.g. a policy trained on
    /// ground-truth depth, deployed on predicted depth).
    #[arg(long, conflicts_with = "ground_truth_depth")]
    depth_weights: Option<PathBuf>,
    /// Evaluate with the navigation target from ground-truth depth, whatever
    /// the policy was trained with.
    #[arg(long)]
    ground_truth_depth: bool,
    /// Number of episodes.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    episodes: u64,
    /// Seed of the episode starts.
    #[arg(long, default_value_t = 1000)]
    seed: u64,
    /// Write a per-step trace of episode 0 into this directory: `trace.csv`
    /// (tip, centerline progress, contacts, the perceived target, its truth —
    /// the target of the ground-truth depth — and the action) and, every `--trace-every` steps, a
    /// PNG strip of RGB | ground-truth depth | predicted depth (with DepthColNet).
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Steps between the PNG strips of `--trace`.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    trace_every: u64,
    /// Write episode 0 as a video (`.gif`, or `.mp4` through the system
    /// ffmpeg): RGB | the depth the target came from | RGB with the gate,
    /// the perceived target and its truth; one frame per step.
    #[arg(long, value_name = "FILE", conflicts_with = "expert")]
    video: Option<PathBuf>,
    /// Also write per-episode metrics as JSON lines to this file.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs deterministic episodes and prints D_geo, S_nav, J, success and collisions.
pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    // A bad --video name is refused before any episode runs.
    if let Some(file) = &a.video {
        crate::video::VideoFormat::of(file)?;
    }
    let Some(checkpoint) = a.checkpoint.clone() else {
        return run_expert(&a);
    };
    let path = resolve_checkpoint(&checkpoint)?;
    let ckpt = Checkpoint::load(&path)?;
    // Overrides apply to the checkpoint's config; their errors stand alone.
    let mut cfg = match ExperimentConfig::from_toml_str_with(&ckpt.config_toml, &path, &a.sets.set) {
        Ok(c) => c,
        Err(e) if !a.sets.set.is_empty() && ExperimentConfig::from_toml_str(&ckpt.config_toml, &path).is_ok() => return Err(e.into()),
        Err(e) => return Err(e).with_context(|| format!("{}: the embedded config is not valid for this version", path.display())),
    };
    a.colon.apply(&mut cfg)?;
    if let Some(w) = &a.depth_weights {
        cfg.nav.depth_source = DepthSource::Model;
        cfg.nav.depth_weights = Some(std::path::absolute(w).unwrap_or_else(|_| w.clone()));
    }
    if a.ground_truth_depth {
        cfg.nav.depth_source = DepthSource::GroundTruth;
    }
    if let Err((field, msg)) = cfg.validate() {
        anyhow::bail!("{}: field `{field}`: {msg}", path.display());
    }
    let mut policy = Policy::new(colonav::ppo::PolicyWeights {
        version: ckpt.learner.updates,
        ..ckpt_weights(&ckpt, &cfg)
    })?;
    if let Some(dir) = &a.trace {
        trace_episode(&cfg, &mut policy, a.seed, dir, a.trace_every)?;
    }
    if let Some(file) = &a.video {
        crate::video::VideoFormat::of(file)?;
        let r = crate::video::record_episode(&cfg, &mut policy, a.seed, file)?;
        outln!("video of episode 0 ({} frames, {}): {}", r.frames, if r.success { "success" } else { "no success" }, file.display());
    }
    let (episodes, summary) = evaluate(&cfg, &mut policy, a.episodes as usize, a.seed)?;
    write_episodes(a.out.as_deref(), &episodes)?;
    let depth = match (&cfg.nav.depth_source, &cfg.nav.depth_weights) {
        (DepthSource::Model, Some(w)) => format!("DepthColNet depth {}", w.display()),
        _ => "ground-truth depth".to_string(),
    };
    super::write_stdout(&format!("evaluated {} episodes on {} with {depth} (policy version {})\n{summary}\n", a.episodes, cfg.colon.label(), ckpt.learner.updates))
}

/// `--expert`: the scripted expert through the same task and metrics.
fn run_expert(a: &EvalArgs) -> anyhow::Result<()> {
    let mut cfg = super::load_config(a.config.as_deref(), &a.sets.set)?;
    a.colon.apply(&mut cfg)?;
    let mut expert = Expert::new(&cfg.baseline.expert, &cfg.robot, a.seed);
    let run = evaluate_controller(&cfg, &mut expert, a.episodes as usize, a.seed, 0)?;
    write_episodes(a.out.as_deref(), &run.metrics)?;
    let e = &cfg.baseline.expert;
    super::write_stdout(&format!(
        "evaluated {} episodes of the scripted expert on {} (delay {} steps, noise σ {}, look-ahead {} mm, gain {})\n{}\n",
        a.episodes,
        cfg.colon.label(),
        e.delay_steps,
        e.noise_std,
        e.lookahead_mm,
        e.gain,
        run.summary
    ))
}

/// `--trace`: episode 0 step by step (see [`EvalArgs::trace`]).
fn trace_episode(cfg: &ExperimentConfig, policy: &mut Policy, seed: u64, dir: &std::path::Path, every: u64) -> anyhow::Result<()> {
    use colonav::depth::DepthModel;
    use colonav::depth::colormap::colorize;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let net = match (cfg.nav.depth_source, &cfg.nav.depth_weights) {
        (DepthSource::Model, Some(w)) => Some(colonav::perception::DepthNet::new(&DepthModel::load(w)?, &cfg.nav)?),
        _ => None,
    };
    let mut ws = colonav::depth::engine::Workspace::default();
    let (w, h) = (cfg.camera.width as usize, cfg.camera.height as usize);
    let mut csv = String::from("step,x_mm,y_mm,z_mm,s_mm,tip_contact,body_contacts,target_x,target_y,true_target_x,true_target_y,a_pitch,a_yaw,a_axial\n");
    let mut out = colonav::ppo::ActOut::default();
    let mut step = 0u64;
    let mut frames = Vec::new();
    colonav::train::evaluate_with(cfg, 1, seed, 0, &mut |task, _| {
        let (rgb, depth) = task.frame();
        let gt = *task.truth();
        policy.act_deterministic(&task.observation(), &mut out)?;
        let act = [out.actions[0], out.actions[1], out.actions[2]];
        let tip = task.env().robot().tip_position();
        let (s_mm, tc, bc) = task.last_env_step().map_or((0.0, false, 0), |e| (e.tip.s, e.robot.tip_contact, e.robot.body_contacts));
        let t = task.target();
        csv.push_str(&format!(
            "{step},{:.3},{:.3},{:.3},{s_mm:.2},{},{bc},{:.2},{:.2},{:.2},{:.2},{:.4},{:.4},{:.4}\n",
            tip.x, tip.y, tip.z, tc as u8, t.x, t.y, gt.x, gt.y, act[0], act[1], act[2]
        ));
        if step % every == 0 {
            let mut strip = vec![0u8; 3 * 3 * w * h];
            let mut panels = vec![rgb.to_vec(), colorize(depth, true)];
            if let Some(net) = &net {
                let mut pred = vec![0.0; w * h];
                net.engine.predict(&[rgb], w, h, &mut pred, &mut ws);
                panels.push(colorize(&pred, true));
            }
            for (k, p) in panels.iter().enumerate() {
                for y in 0..h {
                    let row = &p[3 * y * w..3 * (y + 1) * w];
                    strip[3 * (y * 3 * w + k * w)..3 * (y * 3 * w + (k + 1) * w)].copy_from_slice(row);
                }
            }
            let png = colonav::datagen::encode_rgb_png(3 * w as u32, h as u32, &strip);
            frames.push((dir.join(format!("step-{step:05}.png")), png));
        }
        step += 1;
        Ok(act)
    })?;
    for (path, png) in frames {
        colonav::datagen::write_atomic(&path, &png)?;
    }
    colonav::datagen::write_atomic(&dir.join("trace.csv"), csv.as_bytes())?;
    outln!("trace of episode 0 ({step} steps): {}", dir.display());
    Ok(())
}

/// Per-episode metrics as JSON lines (atomically), if `--out` was given.
fn write_episodes(out: Option<&std::path::Path>, episodes: &[colonav::eval::EpisodeMetrics]) -> anyhow::Result<()> {
    if let Some(path) = out {
        let mut text = String::new();
        for m in episodes {
            text.push_str(&serde_json::to_string(m)?);
            text.push('\n');
        }
        colonav::datagen::write_atomic(path, text.as_bytes())?;
    }
    Ok(())
}

/// A checkpoint file as given, or the newest checkpoint of a run directory
/// (`DIR/checkpoints/`) or checkpoint directory.
pub fn resolve_checkpoint(path: &std::path::Path) -> anyhow::Result<PathBuf> {
    if !path.is_dir() {
        return Ok(path.to_path_buf());
    }
    let dir = if path.join("checkpoints").is_dir() { path.join("checkpoints") } else { path.to_path_buf() };
    Ok(colonav::checkpoint::CheckpointDir::new(&dir, 1)?.resolve("latest")?)
}

/// The acting-policy snapshot of a checkpoint's learner state.
pub(crate) fn ckpt_weights(ckpt: &Checkpoint, cfg: &ExperimentConfig) -> colonav::ppo::PolicyWeights {
    let l = &ckpt.learner;
    colonav::ppo::PolicyWeights {
        version: l.updates,
        shape: l.shape.clone(),
        params: l.params.clone(),
        normalize_input: cfg.ppo.normalize_input,
        obs_clip: cfg.ppo.obs_clip,
        obs_rms: l.obs_rms.clone(),
        normalize_value: cfg.ppo.normalize_value,
        value_rms: l.value_rms.clone(),
    }
}
