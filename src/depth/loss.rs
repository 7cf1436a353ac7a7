//! The scale-invariant log loss (Eigen et al. 2014; BTS's `silog`, λ = 0.85 in the paper).

use burn::tensor::Tensor;

/// Floor added to predictions before the log (the output is a ReLU, ≥ 0).
pub const LOG_EPS: f32 = 1e-3;

/// `L = √( mean(g²) − λ·mean(g)² + 1e-8 )`, `g = log(ŷ + ε) − log(y)` over the
/// valid pixels of the whole batch (`mask = 1`).
///
/// # Parameters
/// - `pred`: `[B, H, W]` network output (≥ 0);
/// - `target`: `[B, H, W]`, > 0 where valid (any positive value elsewhere);
/// - `mask`: `[B, H, W]`, 1 for valid pixels, 0 otherwise;
/// - `lambda`: variance focus λ ∈ [0, 1].
pub fn silog(pred: Tensor<3>, target: Tensor<3>, mask: Tensor<3>, lambda: f32) -> Tensor<1> {
    let n = mask.clone().sum().clamp_min(1.0);
    let g = ((pred + LOG_EPS).log() - target.log()) * mask;
    let mean_g2 = g.clone().square().sum() / n.clone();
    let mean_g = g.sum() / n;
    (mean_g2 - mean_g.square() * lambda + 1e-8).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    fn t(v: Vec<f32>) -> Tensor<3> {
        let n = v.len();
        Tensor::from_data(TensorData::new(v, [1, 1, n]), &Device::flex())
    }

    #[test]
    fn matches_the_formula_and_ignores_masked_pixels() {
        let (p, y) = (vec![1.0f32, 2.0, 4.0, 100.0], vec![2.0f32, 2.0, 2.0, 1.0]);
        let l = silog(t(p.clone()), t(y.clone()), t(vec![1.0, 1.0, 1.0, 0.0]), 0.85).into_scalar::<f32>();
        let g: Vec<f64> = (0..3).map(|i| ((p[i] + LOG_EPS) as f64).ln() - (y[i] as f64).ln()).collect();
        let m2 = g.iter().map(|x| x * x).sum::<f64>() / 3.0;
        let m = g.iter().sum::<f64>() / 3.0;
        assert!((l as f64 - (m2 - 0.85 * m * m + 1e-8).sqrt()).abs() < 1e-5);
    }

    #[test]
    fn with_lambda_one_a_global_scale_costs_nothing() {
        let y = vec![1.0f32, 2.0, 3.0, 5.0];
        let p: Vec<f32> = y.iter().map(|v| 3.0 * v - LOG_EPS).collect();
        let l = silog(t(p), t(y), t(vec![1.0; 4]), 1.0).into_scalar::<f32>();
        assert!(l < 1e-3, "{l}");
    }
}
