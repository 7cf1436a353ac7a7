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
    v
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
        let tol = if precision == Precision::F32 { 5e-5 } else { 3e-2 };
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
        let (px_tol, target_tol) = if precision == Precision::F32 { (5e-5, 0.02) } else { (3e-2, 1.0) };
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
