//! Parity of the burn DepthColNet with transformers' `DepthAnythingForDepthEstimation`.
//!
//! The fixture (`experiments/depth/parity/fixture`, committed, ~0.6 MB) is a tiny
//! random-initialised model saved by `experiments/depth/parity/run.sh`, with two
//! RGB inputs and the reference outputs. When it is absent the test regenerates
//! it with that script (its own venv); it skips, with the reason printed, only
//! when the script reports that the Python packages cannot be installed (exit 3).

use std::path::{Path, PathBuf};
use std::process::Command;

use burn::tensor::{Device, Tensor, TensorData};
use colonav::depth::PosResize;
use colonav::depth::npy::read_f32;
use colonav::depth::resize::resize_pos_embed;
use colonav::depth::weights::{self, KeyScheme};
use colonav::depth::DepthModel;

fn fixture() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = root.join("experiments/depth/parity/fixture");
    if dir.join("model.safetensors").exists() && dir.join("depth_b.npy").exists() && dir.join("pos_offset_5x7.npy").exists() {
        return Some(dir);
    }
    let script = root.join("experiments/depth/parity/run.sh");
    match Command::new("bash").arg(&script).arg(&dir).status() {
        Ok(s) if s.success() => Some(dir),
        Ok(s) if s.code() == Some(3) => {
            eprintln!("SKIP depth parity: {} could not install its Python packages", script.display());
            None
        }
        Ok(s) => panic!("{} failed: {s}", script.display()),
        Err(e) => {
            eprintln!("SKIP depth parity: cannot run bash for {}: {e}", script.display());
            None
        }
    }
}

/// ‖a − b‖∞ / ‖b‖∞.
fn rel_err(a: &[f32], b: &[f32]) -> f32 {
    let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    a.iter().zip(b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs())) / scale
}

#[test]
fn burn_matches_transformers_to_1e_4_relative() {
    let Some(dir) = fixture() else { return };
    let (file, cfg, w) = weights::resolve(&dir).unwrap();
    assert_eq!(weights::detect_scheme(&w.tensors), KeyScheme::HuggingFace);
    let model = DepthModel::load(&dir).unwrap();
    assert_eq!(model.model.cfg, cfg, "{}", file.display());
    for tag in ["a", "b"] {
        let (ishape, img) = read_f32(&dir.join(format!("image_{tag}.npy"))).unwrap();
        let (dshape, want) = read_f32(&dir.join(format!("depth_{tag}.npy"))).unwrap();
        let (h, w) = (ishape[0], ishape[1]);
        assert_eq!(dshape, vec![h, w]);
        let rgb: Vec<u8> = img.iter().map(|&v| v as u8).collect();
        let got = model.predict_raw(&rgb, w, h).unwrap();
        let e = rel_err(&got, &want);
        eprintln!("depth parity {tag} ({h}x{w}): max rel err {e:.2e}");
        assert!(e <= 1e-4, "input {tag} ({h}x{w}): max relative error {e:.3e} > 1e-4");
    }
}

#[test]
fn official_offset_pos_embed_resize_matches_pytorch() {
    let Some(dir) = fixture() else { return };
    let w = weights::read_safetensors(&dir.join("model.safetensors")).unwrap();
    let (shape, pe) = &w.tensors["backbone.embeddings.position_embeddings"];
    let (n, d) = (shape[1] - 1, shape[2]);
    let m = (n as f64).sqrt() as usize;
    let device = Device::flex();
    let patch = Tensor::<3>::from_data(TensorData::new(pe[d..].to_vec(), [1, n, d]), &device);
    for (h, wd) in [(3, 4), (5, 7)] {
        let (_, want) = read_f32(&dir.join(format!("pos_offset_{h}x{wd}.npy"))).unwrap();
        let got = resize_pos_embed(patch.clone(), m, h, wd, PosResize::Offset).into_data().try_into_vec::<f32>().unwrap();
        let e = rel_err(&got, &want);
        eprintln!("offset pos-embed {h}x{wd}: max rel err {e:.2e}");
        assert!(e <= 1e-5, "{h}x{wd}: {e:.3e}");
    }
}
