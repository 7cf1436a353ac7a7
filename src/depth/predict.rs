//! Batched inference for the actors: RGB frames in, relative depth maps written
//! into the caller's buffer.

use std::path::Path;

use burn::tensor::{Device, Tensor, TensorData};

use super::error::DepthError;
use super::model::DepthAnything;
use super::resize::bilinear_half_pixel;
use super::weights::load_model;

/// ImageNet channel means (what Depth Anything normalises with).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations.
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Interleaved RGB8 frames, each `[h, w, 3]`, → `[n, 3, h, w]` with
/// `x = (v/255 − mean_c)/std_c`.
///
/// # Panics
/// If a frame is not `w·h·3` bytes.
pub fn normalise(rgb: &[&[u8]], w: usize, h: usize, device: &Device) -> Tensor<4> {
    let hw = w * h;
    let mut v = vec![0.0f32; rgb.len() * 3 * hw];
    for (n, frame) in rgb.iter().enumerate() {
        assert_eq!(frame.len(), hw * 3, "frame {n}: expected {w}x{h}x3 bytes");
        let base = n * 3 * hw;
        for c in 0..3 {
            let (scale, shift) = (1.0 / (255.0 * IMAGENET_STD[c]), IMAGENET_MEAN[c] / IMAGENET_STD[c]);
            let plane = &mut v[base + c * hw..base + (c + 1) * hw];
            for (p, px) in plane.iter_mut().zip(frame.chunks_exact(3)) {
                *p = px[c] as f32 * scale - shift;
            }
        }
    }
    Tensor::from_data(TensorData::new(v, [rgb.len(), 3, h, w]), device)
}

/// [`DepthModel::predict_batch`] for any model and device.
///
/// # Panics
/// If a frame is not `w·h·3` bytes or `out` is not `n·w·h` floats.
pub fn predict_frames(model: &DepthAnything, device: &Device, rgb: &[&[u8]], w: usize, h: usize, out: &mut [f32]) {
    assert_eq!(out.len(), rgb.len() * w * h, "output buffer: expected n·w·h floats");
    if rgb.is_empty() {
        return;
    }
    let s = model.cfg.input_size;
    let x = bilinear_half_pixel(normalise(rgb, w, h, device), s, s);
    let y = model.forward(x).unsqueeze_dim::<4>(1);
    let y = bilinear_half_pixel(y, h, w);
    let data = y.into_data();
    out.copy_from_slice(data.as_slice::<f32>().expect("f32 output"));
}

/// `ε` of the disparity → depth conversion [`disparity_to_depth`].
pub const DISPARITY_EPS: f32 = 1e-6;

/// Depth (up to scale) of a disparity output: `1/(max(d, 0) + ε)` — the one
/// conversion used for imported Depth Anything weights, by the evaluation
/// and by the navigation perception alike (disparity orders pixels the
/// other way round, and the quantile target needs depth order).
pub fn disparity_to_depth(d: f32) -> f32 {
    1.0 / (d.max(0.0) + DISPARITY_EPS)
}

/// A model ready for inference on one device.
#[derive(Debug)]
pub struct DepthModel {
    /// The network.
    pub model: DepthAnything,
    /// Where it runs.
    pub device: Device,
}

impl DepthModel {
    /// Wraps a built model.
    pub fn new(model: DepthAnything, device: Device) -> Self {
        Self { model, device }
    }

    /// A model of `cfg` with seeded random weights ([`DepthAnything::init`]) on
    /// the flex CPU backend (benchmarks and tests).
    pub fn random(cfg: &super::DepthModelConfig, seed: u64) -> Result<Self, DepthError> {
        let device = Device::flex();
        Ok(Self { model: DepthAnything::init(cfg, seed, &device)?, device })
    }

    /// Loads any weight file [`super::weights::resolve`] understands, on the flex CPU backend.
    pub fn load(path: &Path) -> Result<Self, DepthError> {
        let device = Device::flex();
        Ok(Self { model: load_model(path, &device)?, device })
    }

    /// Side of the square network input (pixels).
    pub fn input_size(&self) -> usize {
        self.model.cfg.input_size
    }

    /// Relative depth of a batch of `w×h` RGB8 frames into `out` (`[n, h, w]`,
    /// row-major, `n = rgb.len()`):
    /// 1. normalise ([`normalise`]); 2. bilinear-resize to `S×S`, `S = input_size`
    ///    (skipped when `w = h = S`); 3. one forward pass over the whole batch;
    /// 4. bilinear-resize the depth back to `w×h`.
    ///
    /// # Panics
    /// If a frame is not `w·h·3` bytes or `out` is not `n·w·h` floats.
    pub fn predict_batch(&self, rgb: &[&[u8]], w: usize, h: usize, out: &mut [f32]) {
        predict_frames(&self.model, &self.device, rgb, w, h, out)
    }

    /// The raw network output `[h, w]` for one frame whose sides are multiples
    /// of the patch size, without any resizing (comparable pixel for pixel with
    /// the reference implementation on the same normalised input).
    pub fn predict_raw(&self, rgb: &[u8], w: usize, h: usize) -> Result<Vec<f32>, DepthError> {
        let p = self.model.cfg.patch_size;
        if w % p != 0 || h % p != 0 {
            return Err(DepthError::Input { message: format!("{w}x{h}: sides must be multiples of the patch size {p}") });
        }
        let y = self.model.forward(normalise(&[rgb], w, h, &self.device));
        Ok(y.into_data().try_into_vec::<f32>().expect("f32 output"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::depth::DepthModelConfig;

    #[test]
    fn batch_equals_frame_by_frame_and_fills_the_buffer() {
        let device = Device::flex();
        let m = DepthModel::new(DepthAnything::init(&DepthModelConfig::tiny(), 7, &device).unwrap(), device);
        let (w, h) = (20, 16);
        let frames: Vec<Vec<u8>> = (0..3).map(|k| (0..w * h * 3).map(|i| ((i * (k + 3)) % 251) as u8).collect()).collect();
        let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
        let mut out = vec![f32::NAN; 3 * w * h];
        m.predict_batch(&refs, w, h, &mut out);
        assert!(out.iter().all(|v| v.is_finite() && *v >= 0.0));
        for (k, f) in refs.iter().enumerate() {
            let mut one = vec![0.0; w * h];
            m.predict_batch(&[f], w, h, &mut one);
            for (a, b) in one.iter().zip(&out[k * w * h..(k + 1) * w * h]) {
                assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()), "{a} vs {b}");
            }
        }
    }

    #[test]
    fn the_model_can_move_to_an_actor_thread() {
        fn send_sync<T: Send + Sync>() {}
        send_sync::<DepthModel>();
    }

    #[test]
    fn normalisation_is_imagenet() {
        let device = Device::flex();
        let t = normalise(&[&[255, 0, 128]], 1, 1, &device).into_data().try_into_vec::<f32>().unwrap();
        assert!((t[0] - (1.0 - 0.485) / 0.229).abs() < 1e-5);
        assert!((t[1] + 0.456 / 0.224).abs() < 1e-5);
        assert!((t[2] - (128.0 / 255.0 - 0.406) / 0.225).abs() < 1e-5);
    }
}
