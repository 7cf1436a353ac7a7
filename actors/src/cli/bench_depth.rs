//! `colonav bench-depth`: DepthColNet inference throughput on this machine —
//! the burn reference against the engine (`colonav::depth::engine`, f32 and
//! bf16, int16, int8), for the architectures the navigation and the PyTorch side-by-side
//! use, on 64×64 RGB frames, with a batch split over `--threads` threads.
//!
//! Timing: after one warm-up call, repeated `predict` calls of the whole
//! batch until `--seconds` have passed; the figure is the median over
//! `--repeats` such windows, in frames/s. Each repeat is one batch of frames
//! to depth maps at the frame size (normalise, resize, forward, resize back),
//! exactly what the inference actor calls per batch, so it is comparable with
//! `experiments/perf/bench_depth_torch.py`, which times the same steps.
//!
//! A model is a named architecture, a weight file, or a TOML file whose
//! `[model]` table (or `model_preset`) gives the shape — a depth-training
//! config or a file with only that table — built with random weights (seed 0):
//! the engine's speed depends on the shape, not on the values.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use colonav::depth::engine::{DepthEngine, EngineOptions, Isa, Precision};
use colonav::depth::{DepthModel, DepthModelConfig};
use serde::Serialize;

use crate::runtime::depth_pool::DepthPool;

/// Arguments of `colonav bench-depth`.
#[derive(Debug, Args)]
pub struct BenchDepthArgs {
    /// Threads (the batch is split evenly; the burn reference gets
    /// RAYON_NUM_THREADS, which must be set to the same number).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Batch sizes (comma-separated).
    #[arg(long, default_value = "1,8,32")]
    batches: String,
    /// Architectures (comma-separated): cpu_base, cpu, design_192x12_112, a
    /// weight file, or a `.toml` file with a `[model]` table or `model_preset`
    /// (random weights).
    #[arg(long, default_value = "cpu_base,cpu,design_192x12_112")]
    models: String,
    /// Implementations (comma-separated): burn, f32, bf16, int16, int8.
    #[arg(long, default_value = "burn,f32,bf16")]
    impls: String,
    /// Measuring window per repeat, s.
    #[arg(long, default_value_t = 2.0)]
    seconds: f64,
    /// Repeats (the median is reported).
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Rounds: every row measured once per round, the rows of all models in
    /// turn, so load that comes and goes during the invocation hits every
    /// model alike; the summary gives each row's median, min and max.
    #[arg(long, default_value_t = 1)]
    rounds: usize,
    /// Kernel families of the engine rows (comma-separated): best (the
    /// engine's own choice), portable, avx2, avx512, amx; families this CPU
    /// cannot run are skipped with a note.
    #[arg(long, default_value = "best")]
    isas: String,
    /// Head sizes of the engine rows (comma-separated; default: the input size).
    #[arg(long)]
    head_size: Option<String>,
    /// Also write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// One measured row.
#[derive(Debug, Serialize)]
struct Row {
    model: String,
    implementation: String,
    kernels: String,
    /// The engine's head size (`None`: the burn reference, at the input size).
    head_size: Option<usize>,
    /// Multiply-adds per frame at that head size ([`DepthModelConfig::multiply_adds`]).
    multiply_adds: u64,
    batch: usize,
    threads: usize,
    /// Median over the rounds.
    frames_per_s: f64,
    /// Each round's figure.
    rounds: Vec<f64>,
    /// Engine stage times of the first thread's workspace (s, summed over the calls of the last round).
    stages: Option<colonav::depth::engine::StageTimes>,
}

/// The DESIGN's budget row: 192 dim, 12 blocks, 3 heads, DPT features 32, 112 px.
pub fn design_row() -> DepthModelConfig {
    let mut c = DepthModelConfig::cpu();
    c.embed_dim = 192;
    c.depth = 12;
    c.num_heads = 3;
    c.ffn_dim = 768;
    c.pos_grid = 8;
    c.intermediate_layers = [2, 5, 8, 11];
    c.features = 32;
    c.out_channels = [24, 48, 96, 192];
    c.head_hidden = 16;
    c.input_size = 112;
    c.adapter_bottleneck = 0;
    c.cdeb = false;
    c
}

/// The CPU config without adapters and CDEB (what transformers can build).
pub fn cpu_base() -> DepthModelConfig {
    let mut c = DepthModelConfig::cpu();
    c.adapter_bottleneck = 0;
    c.cdeb = false;
    c
}

fn model(name: &str) -> anyhow::Result<DepthModel> {
    let cfg = match name {
        "cpu_base" => cpu_base(),
        "cpu" => DepthModelConfig::cpu(),
        "design_192x12_112" => design_row(),
        path if path.ends_with(".toml") => colonav::depth::train_config::load_model_section(std::path::Path::new(path)).with_context(|| format!("--models: {path}"))?,
        path => return DepthModel::load(std::path::Path::new(path)).with_context(|| format!("--models: {path}")),
    };
    Ok(DepthModel::random(&cfg, 0)?)
}

/// Median frames/s of `f` (one call = `frames` frames).
fn measure(frames: usize, seconds: f64, repeats: usize, f: &mut dyn FnMut()) -> f64 {
    f();
    let mut rates: Vec<f64> = (0..repeats.max(1))
        .map(|_| {
            let t0 = Instant::now();
            let mut calls = 0u64;
            while t0.elapsed() < Duration::from_secs_f64(seconds) {
                f();
                calls += 1;
            }
            calls as f64 * frames as f64 / t0.elapsed().as_secs_f64()
        })
        .collect();
    rates.sort_by(f64::total_cmp);
    rates[rates.len() / 2]
}

/// One row to measure in every round: a model, an implementation, its engine.
struct Case {
    model: usize,
    name: String,
    implementation: String,
    /// `None`: the burn reference.
    engine: Option<DepthEngine>,
    kernels: String,
    head_size: Option<usize>,
    multiply_adds: u64,
}

/// Runs `colonav bench-depth`.
pub fn run(a: BenchDepthArgs) -> anyhow::Result<()> {
    let rayon = std::env::var("RAYON_NUM_THREADS").ok();
    if rayon.as_deref() != Some(&a.threads.to_string()) {
        eprintln!("bench-depth: RAYON_NUM_THREADS is {rayon:?}; the burn rows use rayon, so set it to --threads = {}", a.threads);
    }
    anyhow::ensure!(a.rounds >= 1, "--rounds: must be ≥ 1");
    outln!("load average: {}", crate::cli::load_average());
    let batches: Vec<usize> = a.batches.split(',').map(|s| s.trim().parse()).collect::<Result<_, _>>().context("--batches")?;
    let (w, h) = (64usize, 64usize);
    let max_b = batches.iter().copied().max().unwrap_or(1);
    let frames: Vec<Vec<u8>> = (0..max_b).map(|k| (0..w * h * 3).map(|i| ((i * 7 + k * 13) % 251) as u8).collect()).collect();
    let head_sizes: Vec<Option<usize>> = match &a.head_size {
        None => vec![None],
        Some(s) => s.split(',').map(|v| v.trim().parse().map(Some)).collect::<Result<_, _>>().context("--head-size: comma-separated sizes")?,
    };
    let isas: Vec<Option<Isa>> = a
        .isas
        .split(',')
        .map(|s| match s.trim() {
            "best" => Ok(None),
            "portable" => Ok(Some(Isa::Portable)),
            "avx2" => Ok(Some(Isa::Avx2)),
            "avx512" => Ok(Some(Isa::Avx512)),
            "amx" => Ok(Some(Isa::Amx)),
            other => Err(anyhow::anyhow!("--isas: unknown kernel family {other:?} (best, portable, avx2, avx512, amx)")),
        })
        .collect::<anyhow::Result<_>>()?;
    // Every model and engine is built first, so the rounds only measure.
    let mut models = Vec::new();
    let mut cases = Vec::new();
    let mut skipped = Vec::new();
    for name in a.models.split(',').map(str::trim) {
        let m = model(name)?;
        let runs: Vec<(&str, Option<Isa>, Option<usize>)> = a.impls.split(',').map(str::trim).flat_map(|imp| {
            let isas: Vec<Option<Isa>> = if imp == "burn" { vec![None] } else { isas.clone() };
            let heads: Vec<Option<usize>> = if imp == "burn" { vec![None] } else { head_sizes.clone() };
            isas.into_iter().flat_map(move |i| heads.clone().into_iter().map(move |h| (imp, i, h)))
        }).collect();
        for (imp, isa, head_size) in runs {
            if let Some(i) = isa.filter(|i| !i.is_available() || (*i == Isa::Amx && imp != "bf16")) {
                skipped.push(format!("| {name} | {imp} | {} | – | – | {} | – | not run: not available on this CPU{} |", i.name(), a.threads, if i == Isa::Amx && imp != "bf16" { " (AMX is bf16 only)" } else { "" }));
                continue;
            }
            let engine = match imp {
                "burn" => None,
                "f32" | "bf16" | "int16" | "int8" => {
                    let precision = match imp {
                        "f32" => Precision::F32,
                        "int16" => Precision::Int16,
                        "int8" => Precision::Int8,
                        _ => Precision::Bf16,
                    };
                    Some(DepthEngine::new(&m.model, EngineOptions { precision, isa, head_size })?)
                }
                other => anyhow::bail!("--impls: unknown implementation {other:?} (burn, f32, bf16, int16, int8)"),
            };
            let head = engine.as_ref().map_or(m.model.cfg.input_size, |e| e.head_size());
            cases.push(Case {
                model: models.len(),
                name: name.to_string(),
                implementation: imp.to_string(),
                kernels: engine.as_ref().map_or("burn-flex".to_string(), |e| e.isa().name().to_string()),
                head_size: engine.as_ref().map(|e| e.head_size()),
                multiply_adds: m.model.cfg.multiply_adds(head),
                engine,
            });
        }
        models.push(m);
    }
    // rates[case][batch][round]
    let mut rates = vec![vec![Vec::with_capacity(a.rounds); batches.len()]; cases.len()];
    let mut stages = vec![vec![None; batches.len()]; cases.len()];
    let header = |round: Option<usize>| {
        if let Some(r) = round {
            outln!("\nround {} of {}", r + 1, a.rounds);
        }
        outln!("| model | implementation | kernels | head | batch | threads | MMAC/frame | frames/s |");
        outln!("|---|---|---|---|---|---|---|---|");
        anyhow::Ok(())
    };
    for round in 0..a.rounds {
        header((a.rounds > 1).then_some(round))?;
        if round == 0 {
            for l in &skipped {
                outln!("{l}");
            }
        }
        for (ci, c) in cases.iter().enumerate() {
            let m = &models[c.model];
            for (bi, &b) in batches.iter().enumerate() {
                let refs: Vec<&[u8]> = frames[..b].iter().map(|f| f.as_slice()).collect();
                let mut out = vec![0.0f32; b * w * h];
                let rate = match &c.engine {
                    None => measure(b, a.seconds, a.repeats, &mut || m.predict_batch(&refs, w, h, &mut out)),
                    Some(e) => {
                        let mut pool = DepthPool::new(a.threads)?;
                        let rate = measure(b, a.seconds, a.repeats, &mut || pool.predict(e, &refs, w, h, &mut out));
                        stages[ci][bi] = Some(pool.first_worker_times());
                        rate
                    }
                };
                let head = c.head_size.map_or("–".to_string(), |h| h.to_string());
                outln!("| {} | {} | {} | {head} | {b} | {} | {:.2} | {rate:.1} |", c.name, c.implementation, c.kernels, a.threads, c.multiply_adds as f64 / 1e6);
                rates[ci][bi].push(rate);
            }
        }
    }
    let median = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        if v.len() % 2 == 1 { v[v.len() / 2] } else { (v[v.len() / 2 - 1] + v[v.len() / 2]) / 2.0 }
    };
    if a.rounds > 1 {
        outln!("\nover the {} rounds (each model's rows interleaved with the others'):", a.rounds);
        outln!("| model | implementation | kernels | head | batch | threads | MMAC/frame | median frames/s | min | max |");
        outln!("|---|---|---|---|---|---|---|---|---|---|");
    }
    let mut rows = Vec::new();
    for (ci, c) in cases.iter().enumerate() {
        for (bi, &b) in batches.iter().enumerate() {
            let r = &rates[ci][bi];
            let med = median(r);
            if a.rounds > 1 {
                let (lo, hi) = (r.iter().copied().fold(f64::INFINITY, f64::min), r.iter().copied().fold(0.0, f64::max));
                let head = c.head_size.map_or("–".to_string(), |h| h.to_string());
                outln!("| {} | {} | {} | {head} | {b} | {} | {:.2} | {med:.1} | {lo:.1} | {hi:.1} |", c.name, c.implementation, c.kernels, a.threads, c.multiply_adds as f64 / 1e6);
            }
            rows.push(Row {
                model: c.name.clone(),
                implementation: c.implementation.clone(),
                kernels: c.kernels.clone(),
                head_size: c.head_size,
                multiply_adds: c.multiply_adds,
                batch: b,
                threads: a.threads,
                frames_per_s: med,
                rounds: r.clone(),
                stages: stages[ci][bi],
            });
        }
    }
    outln!("\nwhere the engine's time goes (first thread, share of its time):");
    outln!("| model | impl | head | batch | frames | embed | attention | mlp | cdeb | reassemble | fusion | head | output |");
    outln!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in rows.iter().filter(|r| r.stages.is_some()) {
        let t = r.stages.expect("filtered");
        let total = t.frames + t.encoder + t.decoder + t.output;
        let p = |v: f64| format!("{:.1} %", 100.0 * v / total);
        outln!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.model, r.implementation, r.head_size.map_or("–".to_string(), |h| h.to_string()), r.batch, p(t.frames), p(t.enc_embed), p(t.enc_attention), p(t.enc_mlp),
            p(t.dec_cdeb), p(t.dec_reassemble), p(t.dec_fusion), p(t.dec_head), p(t.output)
        );
    }
    outln!("load average: {}", crate::cli::load_average());
    if let Some(path) = &a.json {
        let doc = serde_json::json!({
            "commit": super::train::current_commit(),
            "uncommitted_changes": super::train::tree_dirty(),
            "load_average_end": crate::cli::load_average(),
            "threads": a.threads,
            "isa_available": { "avx2": Isa::Avx2.is_available(), "avx512": Isa::Avx512.is_available(), "amx": Isa::Amx.is_available() },
            "rows": rows,
        });
        colonav::checkpoint::write_atomic(path, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    }
    Ok(())
}
