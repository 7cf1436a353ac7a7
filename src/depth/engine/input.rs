//! The engine's first and last stages: RGB8 frames → normalised `S × S`
//! NHWC input, and the head's depth map → the frame size (both bilinear with
//! half-pixel centres, as [`crate::depth::predict::predict_frames`]).

use super::isa::Isa;
use super::ops::{self, bilinear_taps};
use crate::depth::predict::{IMAGENET_MEAN, IMAGENET_STD};

/// `rgb[i]` (`[h, w, 3]` bytes) → `img [n, s, s, 3]`: `x = v/(255σ_c) − μ_c/σ_c`,
/// then resized to `s × s` (skipped when `w = h = s`). `norm` is scratch
/// (the normalised frames before the resize).
///
/// # Panics
/// If a frame is not `w·h·3` bytes.
#[allow(clippy::too_many_arguments)]
pub fn frames_to_input(isa: Isa, rgb: &[&[u8]], w: usize, h: usize, s: usize, norm: &mut Vec<f32>, img: &mut Vec<f32>) {
    if (w, h) == (s, s) {
        normalise(rgb, w, h, img);
        return;
    }
    normalise(rgb, w, h, norm);
    img.resize(rgb.len() * s * s * 3, 0.0);
    let (ty, tx) = (bilinear_taps(h, s, false), bilinear_taps(w, s, false));
    ops::bilinear(isa, norm, rgb.len(), h, w, 3, &ty, &tx, img);
}

/// ImageNet normalisation of interleaved RGB8 into `[n, h, w, 3]` f32.
fn normalise(rgb: &[&[u8]], w: usize, h: usize, out: &mut Vec<f32>) {
    let px = w * h;
    let scale: [f32; 3] = std::array::from_fn(|c| 1.0 / (255.0 * IMAGENET_STD[c]));
    let shift: [f32; 3] = std::array::from_fn(|c| IMAGENET_MEAN[c] / IMAGENET_STD[c]);
    out.resize(rgb.len() * px * 3, 0.0);
    for (n, frame) in rgb.iter().enumerate() {
        assert_eq!(frame.len(), px * 3, "frame {n}: expected {w}x{h}x3 bytes");
        for (o, px3) in out[n * px * 3..(n + 1) * px * 3].chunks_exact_mut(3).zip(frame.chunks_exact(3)) {
            for c in 0..3 {
                o[c] = px3[c] as f32 * scale[c] - shift[c];
            }
        }
    }
}

/// `depth [n, s, s]` → `out [n, h, w]` (a copy when `w = h = s`).
pub fn resize_output(isa: Isa, depth: &[f32], n: usize, s: usize, w: usize, h: usize, out: &mut [f32]) {
    if (w, h) == (s, s) {
        out.copy_from_slice(&depth[..n * s * s]);
        return;
    }
    let (ty, tx) = (bilinear_taps(s, h, false), bilinear_taps(s, w, false));
    ops::bilinear(isa, depth, n, s, s, 1, &ty, &tx, out);
}
