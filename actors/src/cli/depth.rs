//! `colonav depth-predict`, `depth-train`, `depth-eval`: DepthColNet from the
//! command line. The work is in `colonav::depth`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use clap::Args;
use colonav::checkpoint::write_atomic;
use colonav::datagen::{decode_png, encode_rgb_png};
use colonav::depth::colormap::colorize;
use colonav::depth::dataset::DepthSet;
use colonav::depth::npy::encode_f32;
use colonav::depth::train::{DepthTrainer, evaluate_predictor};
use colonav::nav::NavConfig;
use colonav::depth::train_config::DepthTrainConfig;
use colonav::depth::{DepthModel, OutputKind};
use indicatif::{ProgressBar, ProgressStyle};

/// Arguments of `colonav depth-predict`.
#[derive(Debug, Args)]
pub struct PredictArgs {
    /// Weights: our checkpoint, an official Depth Anything V2 safetensors file,
    /// or a Hugging Face model directory (config.json + model.safetensors).
    #[arg(long)]
    weights: PathBuf,
    /// Input image (PNG: RGB, RGBA or grey, 8 or 16 bit).
    #[arg(long)]
    image: PathBuf,
    /// Output: the raw model output as float32 .npy, [H, W].
    #[arg(long)]
    out: PathBuf,
    /// Also write a false-colour PNG next to the .npy (same name, .png).
    #[arg(long)]
    png: bool,
    /// Feed the image as it is (sides must be multiples of the patch size),
    /// only scaled to [0, 1] and ImageNet-normalised; else it is resized to the
    /// model's input size and the output resized back.
    #[arg(long)]
    no_resize: bool,
}

/// Arguments of `colonav depth-train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Depth experiment config (configs/depth_*.toml); resumes from its out_dir.
    #[arg(long)]
    config: PathBuf,
    /// Stop after this many steps in this invocation (the run can be resumed).
    #[arg(long)]
    max_steps: Option<u64>,
    // Overrides of the depth config (e.g. `--set train.epochs=3`).
    #[command(flatten)]
    sets: super::SetArgs,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Arguments of `colonav depth-eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Weights (as for depth-predict).
    #[arg(long)]
    weights: PathBuf,
    /// Held-out data sets written by `colonav datagen` (repeatable).
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// Evaluate at most this many images per set.
    #[arg(long)]
    max_images: Option<usize>,
    /// Images per forward pass.
    #[arg(long, default_value_t = 8)]
    batch: usize,
    /// Also write the metrics as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Which forward pass: the burn reference, or the inference engine the
    /// rollout loop runs (`f32`, `bf16`, `int16` or `int8`, as `nav.depth_precision`).
    #[arg(long, default_value = "reference")]
    engine: EvalEngine,
    /// The engine's head size (as `nav.depth_head_size`; needs `--engine f32|bf16|int16|int8`).
    #[arg(long)]
    head_size: Option<usize>,
}

/// Forward pass of `colonav depth-eval`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EvalEngine {
    /// The burn model (training's forward pass).
    Reference,
    /// The engine, f32.
    F32,
    /// The engine, bf16 operands.
    Bf16,
    /// The engine, int16 operands (quantized, exact i32 sums).
    Int16,
    /// The engine, int8 operands (quantized, exact i32 sums).
    Int8,
}

/// RGB8 of a PNG file: alpha dropped, grey replicated, 16-bit reduced to 8.
fn read_rgb(path: &Path) -> anyhow::Result<(usize, usize, Vec<u8>)> {
    let (w, h, c, v) = decode_png(path)?;
    let max = v.iter().copied().max().unwrap_or(0);
    let to8 = |x: u16| if max > 255 { (x >> 8) as u8 } else { x as u8 };
    let rgb: Vec<u8> = match c {
        1 => v.iter().flat_map(|&g| [to8(g); 3]).collect(),
        2 => v.chunks_exact(2).flat_map(|p| [to8(p[0]); 3]).collect(),
        3 => v.iter().map(|&x| to8(x)).collect(),
        4 => v.chunks_exact(4).flat_map(|p| [to8(p[0]), to8(p[1]), to8(p[2])]).collect(),
        n => bail!("{}: {n} channels are not supported", path.display()),
    };
    Ok((w as usize, h as usize, rgb))
}

/// Runs one image through a model and writes the .npy (and PNG).
pub fn predict(a: PredictArgs) -> anyhow::Result<()> {
    let model = DepthModel::load(&a.weights)?;
    let (w, h, rgb) = read_rgb(&a.image)?;
    let depth = if a.no_resize {
        model.predict_raw(&rgb, w, h).with_context(|| a.image.display().to_string())?
    } else {
        let mut out = vec![0.0; w * h];
        model.predict_batch(&[&rgb], w, h, &mut out);
        out
    };
    let out = super::ensure_parent(&a.out)?;
    write_atomic(&out, &encode_f32(&[h, w], &depth))?;
    outln!("wrote {} ({w}x{h}, {:?} output)", out.display(), model.model.cfg.output);
    if a.png {
        let png = out.with_extension("png");
        let colours = colorize(&depth, model.model.cfg.output == OutputKind::Depth);
        write_atomic(&png, &encode_rgb_png(w as u32, h as u32, &colours))?;
        outln!("wrote {}", png.display());
    }
    Ok(())
}

/// Trains (or resumes) the run of a depth config, checkpointing on schedule,
/// at the end and on Ctrl-C.
pub fn train(a: TrainArgs) -> anyhow::Result<()> {
    let cfg = DepthTrainConfig::load_with(&a.config, &a.sets.set)?;
    let out_dir = cfg.train.out_dir.clone();
    std::fs::create_dir_all(&out_dir).with_context(|| format!("cannot create {}", out_dir.display()))?;
    let text = toml::to_string(&cfg).context("config serialises")?;
    refuse_changed_resume(&out_dir, &text)?;
    write_atomic(&out_dir.join("config.toml"), text.as_bytes())?;
    let val = cfg.data.val.as_ref().map(|v| DepthSet::open(v)).transpose()?;
    let mut tr = DepthTrainer::new(cfg)?;
    let pc = tr.param_count();
    outln!(
        "depth-train: {} mode, {} of {} parameters trainable ({:.2} %), {} steps/epoch, {} epochs",
        serde_json::to_string(&tr.cfg.train.mode)?.trim_matches('"'),
        pc.trainable,
        pc.total,
        100.0 * pc.trainable as f64 / pc.total as f64,
        tr.steps_per_epoch(),
        tr.cfg.train.epochs
    );
    if let (Some(r), Some(init)) = (&tr.init_report, &tr.cfg.train.init_weights) {
        let line = format!("depth-train: train.init_partial from {}: {}", init.display(), r.summary());
        outln!("{line}");
        write_atomic(&out_dir.join("init_partial.txt"), format!("{line}\n").as_bytes())?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)).context("cannot install the Ctrl-C handler")?;
    }
    let bar = if a.quiet { ProgressBar::hidden() } else { ProgressBar::new(tr.total_steps()) };
    bar.set_style(
        ProgressStyle::with_template("{spinner} depth-train {pos}/{len} [{bar:40}] {per_sec} eta {eta} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_position(tr.state.step);
    let log_path = out_dir.join("log.csv");
    let new_log = !log_path.exists();
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("cannot open {}", log_path.display()))?;
    if new_log {
        writeln!(log, "step,epoch,loss,lr,val_abs_rel,val_delta1")?;
    }
    let every = tr.cfg.train.checkpoint_every;
    let mut taken = 0u64;
    while !stop.load(Ordering::SeqCst) && a.max_steps.is_none_or(|m| taken < m) {
        let epoch_before = tr.state.epoch;
        let Some(s) = tr.step()? else { break };
        taken += 1;
        bar.set_position(s.step);
        bar.set_message(format!("loss {:.4} lr {:.2e}", s.loss, s.lr));
        let mut val_cols = String::from(",");
        if tr.state.epoch != epoch_before
            && let Some(v) = &val
        {
            let m = tr.evaluate(v, None)?;
            bar.println(format!("epoch {epoch_before}: val Abs.Rel {:.4} δ1 {:.4}", m.abs_rel, m.delta1));
            val_cols = format!("{},{}", m.abs_rel, m.delta1);
        }
        writeln!(log, "{},{},{},{},{val_cols}", s.step, s.epoch, s.loss, s.lr)?;
        if every > 0 && s.step % every == 0 {
            tr.save()?;
        }
    }
    let p = tr.save()?;
    bar.finish_and_clear();
    outln!("step {} of {}: checkpoint {}", tr.state.step, tr.total_steps(), p.display());
    Ok(())
}

/// A run in `out_dir` resumes only under the config it was started with
/// (`--set` included), except for `train.epochs` (to extend it) and
/// `train.checkpoint_every`; anything else is refused, naming the keys.
fn refuse_changed_resume(out_dir: &Path, text: &str) -> anyhow::Result<()> {
    let Ok(old) = std::fs::read_to_string(out_dir.join("config.toml")) else { return Ok(()) };
    if !out_dir.join("last.safetensors").exists() {
        return Ok(());
    }
    let strip = |t: &str| -> String {
        let mut table: toml::Table = t.parse().unwrap_or_default();
        if let Some(toml::Value::Table(train)) = table.get_mut("train") {
            train.remove("epochs");
            train.remove("checkpoint_every");
        }
        toml::to_string(&table).unwrap_or_default()
    };
    let (a, b) = (strip(&old), strip(text));
    if a != b {
        bail!(
            "{}: holds a run of another config; changed: {} (use another train.out_dir, or the run's config)",
            out_dir.display(),
            colonav::train::config_differences(&a, &b)
        );
    }
    Ok(())
}

/// Evaluates a model on held-out sets: pixel metrics (per-image median
/// scaling) and the agreement of the navigation targets (default `[nav]`).
pub fn eval(a: EvalArgs) -> anyhow::Result<()> {
    use colonav::depth::engine::{DepthEngine, EngineOptions, Precision, Workspace};
    let model = DepthModel::load(&a.weights)?;
    let nav = NavConfig::default();
    let engine = match a.engine {
        EvalEngine::Reference => {
            anyhow::ensure!(a.head_size.is_none(), "--head-size: needs --engine f32, bf16, int16 or int8");
            None
        }
        e => {
            let precision = match e {
                EvalEngine::F32 => Precision::F32,
                EvalEngine::Int16 => Precision::Int16,
                EvalEngine::Int8 => Precision::Int8,
                _ => Precision::Bf16,
            };
            Some(DepthEngine::new(&model.model, EngineOptions { precision, isa: None, head_size: a.head_size })?)
        }
    };
    let mut ws = Workspace::default();
    let mut predict = |rgb: &[&[u8]], w: usize, h: usize, out: &mut [f32]| match &engine {
        Some(e) => e.predict(rgb, w, h, out, &mut ws),
        None => model.predict_batch(rgb, w, h, out),
    };
    outln!(
        "{:<28} {:>6} {:>8} {:>8} {:>9} {:>9} {:>7} {:>7} {:>7} {:>8} {:>8} {:>6}",
        "set", "images", "AbsRel", "SqRel", "RMSE(mm)", "RMSElog", "d1", "d2", "d3", "tgt_err", "tgt_p90", "gate"
    );
    let mut rows = Vec::new();
    for dir in &a.data {
        let set = DepthSet::open(dir)?;
        let (m, t) = evaluate_predictor(model.model.cfg.output, &set, a.max_images, a.batch, Some(&nav), &mut predict)?;
        let t = t.expect("asked for target agreement");
        outln!(
            "{:<28} {:>6} {:>8.4} {:>8.4} {:>9.3} {:>9.4} {:>7.4} {:>7.4} {:>7.4} {:>8.4} {:>8.4} {:>6.3}",
            dir.display().to_string(),
            m.images,
            m.abs_rel,
            m.sq_rel,
            m.rmse,
            m.rmse_log,
            m.delta1,
            m.delta2,
            m.delta3,
            t.mean_error,
            t.p90_error,
            t.gate_agreement
        );
        rows.push(serde_json::json!({ "set": dir, "metrics": m, "target": t }));
    }
    if let Some(p) = &a.json {
        let kernels = engine.as_ref().map(|e| e.isa().name());
        let doc = serde_json::json!({
            "commit": super::train::current_commit(),
            "uncommitted_changes": super::train::tree_dirty(),
            "weights": a.weights,
            "engine": format!("{:?}", a.engine).to_lowercase(),
            "kernels": kernels,
            "head_size": engine.as_ref().map(|e| e.head_size()),
            "commit": super::train::current_commit(),
            "results": rows,
        });
        write_atomic(&super::ensure_parent(p)?, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    }
    Ok(())
}
