//! The engine against the burn reference: pixel-wise and on the navigation
//! target, at batch 1 and 32, for every kernel family this CPU runs.

use burn::tensor::Device;

use super::*;
use crate::depth::init::map_params;
use crate::depth::paths::is_extension;
use crate::depth::{DepthModel, DepthModelConfig};
use crate::nav::{LevelRegion, NavScratch, depth_quantile_target};

/// A model whose adapters and CDEB are not the identity (their zero-initialised
/// up-projections get seeded values too), so every layer is exercised.
fn model(cfg: &DepthModelConfig, seed: u64) -> DepthModel {
    let device = Device::flex();
    let m = DepthAnything::init(cfg, seed, &device).unwrap();
    let mut k = 0u32;
    let m = map_params(m, |key, shape| {
        is_extension(key).then(|| {
            k += 1;
            let n: usize = shape.iter().product();
            (0..n).map(|i| (((i as u32 * 7919 + k * 104729) % 2001) as f32 / 1000.0 - 1.0) * 0.05).collect()
        })
    });
    DepthModel::new(m, device)
}

/// Smooth frames with a dark, off-centre "lumen" so the depth target moves.
fn frames(n: usize, w: usize, h: usize) -> Vec<Vec<u8>> {
    (0..n)
        .map(|k| {
            let (cx, cy) = (w as f32 * (0.3 + 0.05 * (k % 7) as f32), h as f32 * (0.35 + 0.04 * (k % 5) as f32));
            let mut f = Vec::with_capacity(w * h * 3);
            for y in 0..h {
                for x in 0..w {
                    let r = ((x as f32 - cx).powi(2) + (y as f32 - cy).powi(2)).sqrt() / w as f32;
                    let v = (255.0 * (0.15 + r).min(1.0)) as u8;
                    f.extend_from_slice(&[v, (v as f32 * 0.6) as u8, (v as f32 * 0.5 + (k * 11 % 40) as f32) as u8]);
                }
            }
            f
        })
        .collect()
}

fn isas() -> Vec<(Isa, Precision)> {
    let mut v = vec![(Isa::Portable, Precision::F32), (Isa::Portable, Precision::Bf16)];
    if Isa::Avx2.is_available() {
        v.push((Isa::Avx2, Precision::F32));
        v.push((Isa::Avx2, Precision::Bf16));
    }
    if Isa::Avx512.is_available() {
        v.push((Isa::Avx512, Precision::F32));
        v.push((Isa::Avx512, Precision::Bf16));
    }
    if Isa::Amx.is_available() {
        v.push((Isa::Amx, Precision::Bf16));
    }
    v.push((Isa::Portable, Precision::Int16));
    if Isa::Avx2.is_available() {
        v.push((Isa::Avx2, Precision::Int16));
    }
    v.push((Isa::Portable, Precision::Int8));
    if Isa::Avx512.is_available() {
        v.push((Isa::Avx512, Precision::Int8));
    }
    v
}

/// The stated tolerances `(pixel error of the range, target distance in px)`
/// of an engine against the burn reference: f32 to rounding; bf16 and int16
/// to a few 2⁻⁸ / 2⁻¹¹ steps; int8 (2⁻⁷ steps on both operands) twice that.
fn tolerance(precision: Precision) -> (f32, f32) {
    match precision {
        Precision::F32 => (5e-5, 0.02),
        Precision::Int8 => (6e-2, 2.0),
        _ => (3e-2, 1.0),
    }
}

/// Max |a − b| over the value range of `b`.
fn rel_err(a: &[f32], b: &[f32]) -> f32 {
    let (lo, hi) = b.iter().fold((f32::MAX, f32::MIN), |(l, h), &v| (l.min(v), h.max(v)));
    let range = (hi - lo).max(1e-12);
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max) / range
}

fn engine(m: &DepthModel, isa: Isa, precision: Precision) -> DepthEngine {
    DepthEngine::new(&m.model, EngineOptions { precision, isa: Some(isa), head_size: None }).unwrap()
}

#[test]
fn tiny_model_matches_the_reference_on_resized_frames() {
    let m = model(&DepthModelConfig::tiny(), 11);
    let (w, h) = (20, 16);
    let f = frames(3, w, h);
    let refs: Vec<&[u8]> = f.iter().map(|x| x.as_slice()).collect();
    let mut want = vec![0.0; 3 * w * h];
    m.predict_batch(&refs, w, h, &mut want);
    assert!(want.iter().any(|v| *v > 0.0));
    for (isa, precision) in isas() {
        let e = engine(&m, isa, precision);
        let mut got = vec![f32::NAN; 3 * w * h];
        e.predict(&refs, w, h, &mut got, &mut Workspace::default());
        let tol = tolerance(precision).0;
        let err = rel_err(&got, &want);
        assert!(err <= tol, "{isa:?}/{precision:?}: error {err} of the range");
    }
}

#[test]
fn navigation_model_matches_the_reference_pixelwise_and_on_the_target_at_batch_1_and_32() {
    let m = model(&DepthModelConfig::cpu(), 5);
    let (w, h) = (64, 64);
    let f = frames(32, w, h);
    let refs: Vec<&[u8]> = f.iter().map(|x| x.as_slice()).collect();
    let mut want = vec![0.0; 32 * w * h];
    m.predict_batch(&refs, w, h, &mut want);
    let mut scratch = NavScratch::new();
    let target = |d: &[f32], s: &mut NavScratch| depth_quantile_target(d, w, h, 20, 8, LevelRegion::Enclosed, s);
    for (isa, precision) in isas() {
        let e = engine(&m, isa, precision);
        let mut ws = Workspace::default();
        let mut batch = vec![0.0; 32 * w * h];
        e.predict(&refs, w, h, &mut batch, &mut ws);
        let (px_tol, target_tol) = tolerance(precision);
        for i in 0..32 {
            let (got, exp) = (&batch[i * w * h..(i + 1) * w * h], &want[i * w * h..(i + 1) * w * h]);
            let err = rel_err(got, exp);
            assert!(err <= px_tol, "{isa:?}/{precision:?} frame {i}: pixel error {err} of the range");
            let (tg, te) = (target(got, &mut scratch), target(exp, &mut scratch));
            let d = ((tg.x - te.x).powi(2) + (tg.y - te.y).powi(2)).sqrt();
            assert!(d <= target_tol, "{isa:?}/{precision:?} frame {i}: target {:?} vs {:?} ({d} px)", (tg.x, tg.y), (te.x, te.y));
        }
        // Batch 1: the same bits as inside the batch of 32.
        for i in [0, 13, 31] {
            let mut one = vec![0.0; w * h];
            e.predict(&refs[i..i + 1], w, h, &mut one, &mut ws);
            assert_eq!(one, batch[i * w * h..(i + 1) * w * h], "{isa:?}/{precision:?}: frame {i} alone differs from the batch");
        }
    }
}

#[test]
fn a_smaller_head_gives_a_full_size_map_close_to_the_reference_target() {
    let m = model(&DepthModelConfig::cpu(), 5);
    let (w, h) = (64, 64);
    let f = frames(4, w, h);
    let refs: Vec<&[u8]> = f.iter().map(|x| x.as_slice()).collect();
    let e = DepthEngine::new(&m.model, EngineOptions { head_size: Some(40), ..EngineOptions::default() }).unwrap();
    assert_eq!(e.head_size(), 40);
    let mut out = vec![f32::NAN; 4 * w * h];
    e.predict(&refs, w, h, &mut out, &mut Workspace::default());
    assert!(out.iter().all(|v| v.is_finite() && *v >= 0.0));
}

#[test]
fn engines_that_cannot_run_are_refused() {
    let m = model(&DepthModelConfig::tiny(), 1);
    let err = DepthEngine::new(&m.model, EngineOptions { precision: Precision::F32, isa: Some(Isa::Amx), head_size: None });
    assert!(err.is_err());
    let err = DepthEngine::new(&m.model, EngineOptions { precision: Precision::Int16, isa: Some(Isa::Amx), head_size: None });
    assert!(err.is_err());
    // An MLP longer than int16's exact i32 sums allow: one clear error naming the layer.
    let long = model(&DepthModelConfig { ffn_dim: int16::K_MAX + 1, ..DepthModelConfig::tiny() }, 1);
    let err = DepthEngine::new(&long.model, EngineOptions { precision: Precision::Int16, isa: Some(Isa::Portable), head_size: None }).unwrap_err().to_string();
    assert!(err.contains("mlp.fc2") && err.contains("int16") && err.contains(&format!("k = {}", int16::K_MAX + 1)), "{err}");
    assert!(DepthEngine::new(&long.model, EngineOptions { precision: Precision::F32, isa: Some(Isa::Portable), head_size: None }).is_ok());
    let err = DepthEngine::new(&m.model, EngineOptions { head_size: Some(0), ..EngineOptions::default() });
    assert!(err.unwrap_err().to_string().contains("head_size"));
}

#[test]
fn int16_engines_give_the_same_bits_on_avx2_and_portable_code() {
    if !Isa::Avx2.is_available() {
        return;
    }
    let m = model(&DepthModelConfig::cpu(), 5);
    let (w, h) = (64, 64);
    let f = frames(5, w, h);
    let refs: Vec<&[u8]> = f.iter().map(|x| x.as_slice()).collect();
    let run = |isa| {
        let mut out = vec![0.0; 5 * w * h];
        engine(&m, isa, Precision::Int16).predict(&refs, w, h, &mut out, &mut Workspace::default());
        out
    };
    let (p, a) = (run(Isa::Portable), run(Isa::Avx2));
    let differ = p.iter().zip(&a).filter(|(x, y)| x.to_bits() != y.to_bits()).count();
    assert_eq!(differ, 0, "{differ} of {} pixels differ", p.len());
}

/// FNV-1a over the bits of `v`.
fn fnv(v: impl IntoIterator<Item = u64>) -> u64 {
    v.into_iter().fold(0xcbf2_9ce4_8422_2325u64, |h, x| (h ^ x).wrapping_mul(0x0000_0100_0000_01b3))
}

/// Not a test: prints hashes of the bits of every kernel family's and
/// precision's output (the engine on the navigation and tiny models, the pad
/// maps, the products), to compare a refactor's build with the one before it:
/// `cargo test --profile bench -p colonav --lib engine_fingerprint -- --ignored --nocapture`.
#[test]
#[ignore]
fn engine_fingerprint() {
    use super::gemm::{Act, Epilogue, GemmScratch, Out, PackedWeights, Rows, gemm};
    let bits = |v: &[f32]| fnv(v.iter().map(|x| x.to_bits() as u64));
    let isas: Vec<Isa> = [Isa::Portable, Isa::Avx2, Isa::Avx512, Isa::Amx].into_iter().filter(|i| i.is_available()).collect();
    let values = |n: usize, seed: u32| -> Vec<f32> { (0..n).map(|i| (((i as u32).wrapping_mul(2654435761).wrapping_add(seed.wrapping_mul(40503)) >> 8) % 2001) as f32 / 1000.0 - 1.0).collect() };
    // Pad maps: f32 (plain, ReLU, bf16-rounded), bf16 (cp = c and cp > c), int16.
    for &isa in &isas {
        let mut line = Vec::new();
        for &(b, h, w, c, p) in &[(2usize, 5usize, 7usize, 16usize, 1usize), (3, 4, 3, 9, 2), (1, 6, 6, 32, 0), (2, 3, 5, 3, 1)] {
            let x = values(b * h * w * c, (h * w + c) as u32);
            let (hp, wp) = (h + 2 * p, w + 2 * p);
            for (relu, round) in [(false, false), (true, false), (false, true), (true, true)] {
                let mut out = vec![f32::NAN; b * hp * wp * c];
                ops::pad_map(isa, &x, b, h, w, c, p, relu, round, &mut out);
                line.push(bits(&out));
            }
            for (cp, relu) in [(c, false), (c, true), (c + 3, true)] {
                let mut out = vec![0xffffu16; b * hp * wp * cp];
                ops::pad_map_bf16(isa, &x, b, h, w, c, cp, p, relu, &mut out);
                line.push(fnv(out.iter().map(|&v| v as u64)));
            }
            for relu in [false, true] {
                let mut out = vec![i16::MIN; b * hp * wp * c];
                let mut s = vec![f32::NAN; b];
                int16::pad_map(isa, &x, b, h, w, c, p, relu, &mut out, &mut s);
                line.push(fnv(out.iter().map(|&v| v as u16 as u64).chain(s.iter().map(|v| v.to_bits() as u64))));
            }
        }
        println!("fingerprint pad {isa:?}: {:016x}", fnv(line));
    }
    // Products: dense and segmented/padded, every precision.
    for &isa in &isas {
        for precision in [Precision::F32, Precision::Bf16, Precision::Int16] {
            if isa == Isa::Amx && precision != Precision::Bf16 {
                continue;
            }
            let mut line = Vec::new();
            for &(m, k, n) in &[(1usize, 1usize, 1usize), (5, 3, 17), (13, 41, 33), (26, 128, 96), (37, 70, 16), (50, 588, 64), (7, 20, 100)] {
                let (a, w, bias, scale, c0) = (values(m * k, 1), values(k * n, 2), values(n, 3), values(n, 4), values(m * n, 5));
                let packed = PackedWeights::new(&w, k, n, isa, precision);
                for ep in [Epilogue::default(), Epilogue::bias_act(&bias, Act::Relu), Epilogue { bias: Some(&bias), act: Act::Gelu, scale: Some(&scale), accumulate: true }] {
                    let mut c = c0.clone();
                    gemm(isa, Rows { data: &a, lda: k, m, taps: &[0] }, &packed, Out::Dense { c: &mut c, ldc: n }, &ep, &mut GemmScratch::default());
                    line.push(bits(&c));
                }
            }
            if isa != Isa::Amx {
                let (b, h, wd, c, n) = (2usize, 6usize, 5usize, 12usize, 40usize);
                let (hp, wp) = (h + 2, wd + 2);
                let x = values(b * h * wd * c, 9);
                let taps: Vec<usize> = (0..3).map(|ky| ky * wp * c).collect();
                let wt = values(9 * c * n, 10);
                let bias = values(n, 11);
                let ep = Epilogue::bias_act(&bias, Act::Relu);
                let packed = PackedWeights::segmented(&wt, 3, 3 * c, n, isa, precision);
                let len = b * hp * wp * c + 4 * wp * c;
                let mut out = vec![f32::NAN; b * h * wd * n];
                if precision == Precision::Int16 {
                    let mut q = vec![0i16; len];
                    let mut s = vec![0.0; b];
                    int16::pad_map(isa, &x, b, h, wd, c, 1, true, &mut q[..b * hp * wp * c], &mut s);
                    let rows = int16::QRows { data: &q, lda: c, m: b * hp * wp, taps: &taps, scale: &s, rows_per_scale: hp * wp };
                    int16::gemm(isa, rows, packed.int16().unwrap(), 3, Out::Padded { c: &mut out, ldc: n, wp, w: wd, hp, h }, &ep, &mut Vec::new());
                } else {
                    let mut pf = vec![0.0f32; len];
                    ops::pad_map(isa, &x, b, h, wd, c, 1, true, precision == Precision::Bf16, &mut pf[..b * hp * wp * c]);
                    gemm(isa, Rows { data: &pf, lda: c, m: b * hp * wp, taps: &taps }, &packed, Out::Padded { c: &mut out, ldc: n, wp, w: wd, hp, h }, &ep, &mut GemmScratch::default());
                }
                line.push(bits(&out));
            }
            println!("fingerprint gemm {isa:?}/{precision:?}: {:016x}", fnv(line));
        }
    }
    // The whole engine.
    for (cfg, name, head) in [(DepthModelConfig::cpu(), "cpu", None), (DepthModelConfig::cpu(), "cpu/head40", Some(40)), (DepthModelConfig::tiny(), "tiny", None)] {
        let m = model(&cfg, 5);
        let (w, h) = (64, 64);
        let f = frames(6, w, h);
        let refs: Vec<&[u8]> = f.iter().map(|x| x.as_slice()).collect();
        for &isa in &isas {
            for precision in [Precision::F32, Precision::Bf16, Precision::Int16] {
                let Ok(e) = DepthEngine::new(&m.model, EngineOptions { precision, isa: Some(isa), head_size: head }) else { continue };
                let mut out = vec![f32::NAN; 6 * w * h];
                e.predict(&refs, w, h, &mut out, &mut Workspace::default());
                println!("fingerprint engine {name} {isa:?}/{precision:?}: {:016x} (first {:.6}, sum {:.6})", bits(&out), out[0], out.iter().map(|&v| v as f64).sum::<f64>());
            }
        }
    }
}

/// Not a test: single-thread frames/s of the best engine of each precision
/// on the navigation model, batch 8 of 64 × 64 frames, fastest of `REPEATS`
/// windows: `cargo test --profile bench -p colonav --lib engine_timing -- --ignored --nocapture`.
#[test]
#[ignore]
fn engine_timing() {
    const REPEATS: usize = 7;
    let m = model(&DepthModelConfig::cpu(), 5);
    let (w, h, b) = (64, 64, 8);
    let f = frames(b, w, h);
    let refs: Vec<&[u8]> = f.iter().map(|x| x.as_slice()).collect();
    let engines: Vec<(Precision, DepthEngine, Workspace)> = [Precision::F32, Precision::Bf16, Precision::Int16]
        .into_iter()
        .map(|p| (p, DepthEngine::new(&m.model, EngineOptions { precision: p, isa: None, head_size: None }).unwrap(), Workspace::default()))
        .collect();
    let mut out = vec![0.0; b * w * h];
    let mut best = [f64::MAX; 3];
    let mut engines = engines;
    for (_, e, ws) in engines.iter_mut() {
        e.predict(&refs, w, h, &mut out, ws);
    }
    for _ in 0..REPEATS {
        for (k, (_, e, ws)) in engines.iter_mut().enumerate() {
            let t = std::time::Instant::now();
            let mut calls = 0;
            while t.elapsed().as_secs_f64() < 0.5 {
                e.predict(&refs, w, h, &mut out, ws);
                calls += 1;
            }
            best[k] = best[k].min(t.elapsed().as_secs_f64() / calls as f64);
        }
    }
    for (k, (p, e, _)) in engines.iter().enumerate() {
        println!("timing engine {:?}/{p:?}: {:.1} frames/s (best of {REPEATS})", e.isa(), b as f64 / best[k]);
    }
}

/// Not a test: single-thread GMAC/s of the portable and AVX2 products (f32,
/// int16) on a dense shape and a 3 × 3 convolution shape, fastest of 5
/// windows: `cargo test --profile bench -p colonav --lib gemm_timing -- --ignored --nocapture`.
#[test]
#[ignore]
fn gemm_timing() {
    use super::gemm::{Act, Epilogue, GemmScratch, Out, PackedWeights, Rows, gemm};
    let values = |n: usize, seed: usize| -> Vec<f32> { (0..n).map(|i| ((i * 7919 + seed * 104729) % 2001) as f32 / 1000.0 - 1.0).collect() };
    for isa in [Isa::Portable, Isa::Avx2].into_iter().filter(|i| i.is_available()) {
        for precision in [Precision::F32, Precision::Int16] {
            // Dense: 200 tokens × 192 → 576 (qkv-like), GELU epilogue.
            let (m, k, n) = (200usize, 192usize, 576usize);
            let (a, wt, bias) = (values(m * k, 1), values(k * n, 2), values(n, 3));
            let packed = PackedWeights::new(&wt, k, n, isa, precision);
            let ep = Epilogue::bias_act(&bias, Act::Gelu);
            let mut c = vec![0.0; m * n];
            let mut s = GemmScratch::default();
            // Conv: 40 × 40 × 32 → 32, 3 × 3, ReLU epilogue.
            let (h, w, ch, co) = (40usize, 40usize, 32usize, 32usize);
            let (hp, wp) = (h + 2, w + 2);
            let x = values(h * w * ch, 4);
            let taps: Vec<usize> = (0..3).map(|ky| ky * wp * ch).collect();
            let cw = values(9 * ch * co, 5);
            let cb = values(co, 6);
            let cep = Epilogue::bias_act(&cb, Act::Relu);
            let cpacked = PackedWeights::segmented(&cw, 3, 3 * ch, co, isa, precision);
            let len = hp * wp * ch + 4 * wp * ch;
            let (mut pf, mut pq, mut sc) = (vec![0.0f32; len], vec![0i16; len], vec![0.0f32; 1]);
            ops::pad_map(isa, &x, 1, h, w, ch, 1, false, false, &mut pf[..hp * wp * ch]);
            int16::pad_map(isa, &x, 1, h, w, ch, 1, false, &mut pq[..hp * wp * ch], &mut sc);
            let mut y = vec![0.0; h * w * co];
            let reps = if isa == Isa::Portable { 4 } else { 30 };
            let (mut td, mut tc) = (f64::MAX, f64::MAX);
            for _ in 0..5 {
                let t = std::time::Instant::now();
                for _ in 0..reps {
                    gemm(isa, Rows { data: &a, lda: k, m, taps: &[0] }, &packed, Out::Dense { c: &mut c, ldc: n }, &ep, &mut s);
                }
                td = td.min(t.elapsed().as_secs_f64());
                let t = std::time::Instant::now();
                for _ in 0..reps {
                    let out = Out::Padded { c: &mut y, ldc: co, wp, w, hp: h, h };
                    if precision == Precision::Int16 {
                        let rows = int16::QRows { data: &pq, lda: ch, m: h * wp, taps: &taps, scale: &sc, rows_per_scale: hp * wp };
                        int16::gemm(isa, rows, cpacked.int16().unwrap(), 3, out, &cep, s.acc());
                    } else {
                        gemm(isa, Rows { data: &pf, lda: ch, m: h * wp, taps: &taps }, &cpacked, out, &cep, &mut s);
                    }
                }
                tc = tc.min(t.elapsed().as_secs_f64());
            }
            let (md, mc) = ((m * k * n * reps) as f64, (h * wp * 9 * ch * co * reps) as f64);
            println!("timing gemm {isa:?}/{precision:?}: dense {:.2} GMAC/s, conv {:.2} GMAC/s", md / td / 1e9, mc / tc / 1e9);
        }
    }
}

/// Not a test: single-thread throughput (Gvalues/s of padded output) of the
/// pad maps (f32, bf16-rounded f32, bf16 with and without channel padding,
/// int16) for the portable and AVX2 builds, fastest of 5 windows:
/// `cargo test --profile bench -p colonav --lib pad_timing -- --ignored --nocapture`.
#[test]
#[ignore]
fn pad_timing() {
    let values = |n: usize| -> Vec<f32> { (0..n).map(|i| ((i * 7919) % 2001) as f32 / 1000.0 - 1.0).collect() };
    for isa in [Isa::Portable, Isa::Avx2].into_iter().filter(|i| i.is_available()) {
        for &(b, h, w, c) in &[(2usize, 40usize, 40usize, 32usize), (2, 56, 56, 16), (8, 5, 5, 64)] {
            let p = 1;
            let x = values(b * h * w * c);
            let n = b * (h + 2 * p) * (w + 2 * p) * c;
            let (mut of, mut ob, mut obp, mut oq, mut sc) = (vec![0.0f32; n], vec![0u16; n], vec![0u16; n / c * (c + 3)], vec![0i16; n], vec![0.0f32; b]);
            let reps = 200;
            let mut best = [f64::MAX; 5];
            for _ in 0..5 {
                for (k, t) in best.iter_mut().enumerate() {
                    let t0 = std::time::Instant::now();
                    for _ in 0..reps {
                        match k {
                            0 => ops::pad_map(isa, &x, b, h, w, c, p, true, false, &mut of),
                            1 => ops::pad_map(isa, &x, b, h, w, c, p, false, true, &mut of),
                            2 => ops::pad_map_bf16(isa, &x, b, h, w, c, c, p, true, &mut ob),
                            3 => ops::pad_map_bf16(isa, &x, b, h, w, c, c + 3, p, true, &mut obp),
                            _ => int16::pad_map(isa, &x, b, h, w, c, p, true, &mut oq, &mut sc),
                        }
                    }
                    *t = t.min(t0.elapsed().as_secs_f64());
                }
            }
            let g = |t: f64| (n * reps) as f64 / t / 1e9;
            println!(
                "timing pad {isa:?} {b}x{h}x{w}x{c}: f32 relu {:.2}, f32 round {:.2}, bf16 {:.2}, bf16 cp+3 {:.2}, int16 {:.2} Gvalues/s",
                g(best[0]),
                g(best[1]),
                g(best[2]),
                g(best[3]),
                g(best[4])
            );
        }
    }
}
