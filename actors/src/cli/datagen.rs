//! `colonav datagen`: the synthetic depth data set (the paper's Replicator set).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use clap::Args;
use colonav::datagen::{DATASET_FORMAT, DEPTH_SCALE_MM, DatasetHeader, DatasetWriter, render_sample};
use colonav::sim::camera::Renderer;
use colonav::sim::colon::ColonModel;
use indicatif::{ProgressBar, ProgressStyle};

/// Arguments of `colonav datagen`.
#[derive(Debug, Args)]
pub struct DatagenArgs {
    // The colon (overrides the config's [colon]).
    #[command(flatten)]
    colon: super::colon::ColonArgs,
    /// Number of samples in the set (the paper's set has 5,068).
    #[arg(long, default_value_t = 5068, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    count: u64,
    /// Output directory; an interrupted run in the same directory resumes.
    #[arg(long)]
    out: PathBuf,
    /// Seed of the randomisation (overrides the config's seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Experiment config (camera and [datagen] ranges); defaults if omitted.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Image width in pixels (overrides camera.width).
    #[arg(long)]
    width: Option<u32>,
    /// Image height in pixels (overrides camera.height).
    #[arg(long)]
    height: Option<u32>,
    #[command(flatten)]
    sets: super::SetArgs,
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    jobs: Option<u64>,
    /// Instead of one colon: `--colons` procedural colons of this family
    /// (`foundation`: broad pretraining set; `foreign`: another texture
    /// family, for evaluation), `--count` samples in all, one data set per
    /// colon in `OUT/colon-KKK` and the specs in `OUT/family.json`.
    #[arg(long, conflicts_with = "model")]
    family: Option<colonav::sim::family::ColonFamily>,
    /// Colons of `--family`.
    #[arg(long, default_value_t = 40, requires = "family", value_parser = clap::value_parser!(u64).range(1..=10_000))]
    colons: u64,
}

/// Renders the pending samples on `jobs` threads; the main thread appends the
/// manifest and drives the progress bar.
pub fn run(a: DatagenArgs) -> anyhow::Result<()> {
    let mut cfg = super::load_config(a.config.as_deref(), &a.sets.set)?;
    super::override_resolution(&mut cfg, a.width, a.height)?;
    a.colon.apply(&mut cfg)?;
    let seed = a.seed.unwrap_or(cfg.seed);
    let jobs = a.jobs.map(|j| j as usize).unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let Some(family) = a.family else {
        return generate(&cfg, a.count as usize, seed, &a.out, jobs);
    };
    // A family: colon k gets count/colons samples (the first count % colons one
    // more) and its own view seed; the specs go to family.json first, so an
    // interrupted run resumes with the same colons.
    let n = a.colons as usize;
    let total = a.count as usize;
    if total < n {
        anyhow::bail!("datagen: --count {total} is below --colons {n} (every colon needs a sample)");
    }
    let specs: Vec<_> = (0..n).map(|k| colonav::sim::family::family_colon(family, seed, k)).collect();
    std::fs::create_dir_all(&a.out).with_context(|| format!("cannot create {}", a.out.display()))?;
    let manifest = serde_json::json!({
        "family": family, "seed": seed, "colons": n, "count": total,
        "camera": cfg.camera, "datagen": cfg.datagen, "specs": specs,
    });
    let path = a.out.join("family.json");
    let bytes = serde_json::to_vec_pretty(&manifest)?;
    // Compared as bytes: the serialisation is deterministic, while parsing the
    // f32 fields back would not always give the same bits.
    if let Ok(old) = std::fs::read(&path) {
        if old != bytes {
            anyhow::bail!("{}: another family set (family, seed, colons, count, camera or ranges differ); use another --out", path.display());
        }
    } else {
        let tmp = a.out.join("family.json.tmp");
        std::fs::write(&tmp, &bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
        std::fs::rename(&tmp, &path).with_context(|| format!("cannot write {}", path.display()))?;
    }
    for (k, spec) in specs.into_iter().enumerate() {
        let count = total / n + usize::from(k < total % n);
        (cfg.colon.model, cfg.colon.mesh, cfg.colon.procedural) = (None, None, Some(spec));
        generate(&cfg, count, colonav::train::derive_seed(seed, "family-views", k as u64), &a.out.join(format!("colon-{k:03}")), jobs)?;
    }
    Ok(())
}

/// One data set of `count` samples of `cfg`'s colon in `out`.
fn generate(cfg: &colonav::config::ExperimentConfig, count: usize, seed: u64, out: &Path, jobs: usize) -> anyhow::Result<()> {
    let model_name = cfg.colon.label();
    // Mesh paths were made absolute by `load_config`.
    let model = Arc::new(ColonModel::from_config(&cfg.colon, Path::new(""))?);
    let header = DatasetHeader {
        format: DATASET_FORMAT,
        model: model_name.clone(),
        count,
        seed,
        width: cfg.camera.width,
        height: cfg.camera.height,
        depth_scale_mm: DEPTH_SCALE_MM,
        camera: cfg.camera.clone(),
        datagen: cfg.datagen.clone(),
    };
    let mut writer = DatasetWriter::open(out, header.clone())?;
    let pending = writer.pending();

    let bar = ProgressBar::new(header.count as u64);
    bar.set_style(
        ProgressStyle::with_template("{spinner} datagen {pos}/{len} [{bar:40}] {per_sec} eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_position((header.count - pending.len()) as u64);
    let failed = AtomicBool::new(false);
    let (tx, rx) = crossbeam_channel::bounded(64);
    let chunks: Vec<Vec<usize>> = (0..jobs).map(|w| pending.iter().copied().skip(w).step_by(jobs).collect()).collect();
    let dir = out.to_path_buf();
    std::thread::scope(|scope| -> anyhow::Result<()> {
        for chunk in chunks {
            let tx = tx.clone();
            let (model, header, dir, failed) = (Arc::clone(&model), &header, &dir, &failed);
            scope.spawn(move || {
                let mut renderer = Renderer::new();
                let n = (header.width * header.height) as usize;
                let (mut rgb, mut depth) = (vec![0u8; 3 * n], vec![0f32; n]);
                for i in chunk {
                    if failed.load(Ordering::Relaxed) {
                        break;
                    }
                    let res = render_sample(&model, &header.model, header, &mut renderer, i, &mut rgb, &mut depth)
                        .and_then(|rec| DatasetWriter::write_images(dir, header, &rec, &rgb, &depth).map(|()| rec));
                    if tx.send(res).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for res in rx {
            match res.and_then(|rec| writer.append(&rec)) {
                Ok(()) => bar.inc(1),
                Err(e) => {
                    failed.store(true, Ordering::Relaxed);
                    return Err(e).context("datagen stopped; rerun the same command to resume");
                }
            }
        }
        Ok(())
    })?;
    writer.finish()?;
    bar.finish_and_clear();
    outln!(
        "wrote {} samples of {} ({}×{}, seed {}) to {}",
        header.count,
        model_name,
        header.width,
        header.height,
        seed,
        out.display()
    );
    Ok(())
}
