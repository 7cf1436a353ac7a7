//! Depth metrics with per-image median scaling (monodepth2 convention).

use serde::{Deserialize, Serialize};

/// Mean over images of the per-image metrics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct DepthMetrics {
    /// `mean |d̂ − d|/d`.
    pub abs_rel: f64,
    /// `mean (d̂ − d)²/d` (mm).
    pub sq_rel: f64,
    /// `√mean (d̂ − d)²` (mm).
    pub rmse: f64,
    /// `√mean (log d̂ − log d)²`.
    pub rmse_log: f64,
    /// Fraction with `max(d̂/d, d/d̂) < 1.25`.
    pub delta1: f64,
    /// … `< 1.25²`.
    pub delta2: f64,
    /// … `< 1.25³`.
    pub delta3: f64,
    /// Images averaged.
    pub images: usize,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// Metrics of one image over the pixels where `gt > 0` and finite and `pred` is
/// finite: `d̂ = s·pred` with `s = median(gt)/median(pred)`; `d̂` is floored at
/// `1e-3·median(gt)` so logs and ratios stay finite. `None` if no pixel is valid.
///
/// # Parameters
/// - `pred`: predicted depth (any scale), `[H·W]`;
/// - `gt`: ground-truth depth (mm), `[H·W]`.
pub fn image_metrics(pred: &[f32], gt: &[f32]) -> Option<DepthMetrics> {
    let pairs: Vec<(f64, f64)> = pred
        .iter()
        .zip(gt)
        .filter(|(p, g)| p.is_finite() && g.is_finite() && **g > 0.0)
        .map(|(&p, &g)| (p as f64, g as f64))
        .collect();
    if pairs.is_empty() {
        return None;
    }
    let mg = median(pairs.iter().map(|p| p.1).collect());
    let mp = median(pairs.iter().map(|p| p.0).collect());
    let s = if mp > 0.0 { mg / mp } else { 1.0 };
    let floor = 1e-3 * mg;
    let n = pairs.len() as f64;
    let mut m = DepthMetrics { images: 1, ..Default::default() };
    let (mut se, mut sel) = (0.0, 0.0);
    for &(p, g) in &pairs {
        let d = (p * s).max(floor);
        m.abs_rel += (d - g).abs() / g;
        m.sq_rel += (d - g) * (d - g) / g;
        se += (d - g) * (d - g);
        sel += (d.ln() - g.ln()).powi(2);
        let r = (d / g).max(g / d);
        m.delta1 += (r < 1.25) as u8 as f64;
        m.delta2 += (r < 1.25f64.powi(2)) as u8 as f64;
        m.delta3 += (r < 1.25f64.powi(3)) as u8 as f64;
    }
    m.abs_rel /= n;
    m.sq_rel /= n;
    m.rmse = (se / n).sqrt();
    m.rmse_log = (sel / n).sqrt();
    m.delta1 /= n;
    m.delta2 /= n;
    m.delta3 /= n;
    Some(m)
}

/// Running mean of [`image_metrics`] over images.
#[derive(Debug, Clone, Default)]
pub struct MetricsAccumulator {
    sum: DepthMetrics,
}

impl MetricsAccumulator {
    /// Adds one image (ignored when it has no valid pixel).
    pub fn add(&mut self, pred: &[f32], gt: &[f32]) {
        if let Some(m) = image_metrics(pred, gt) {
            let s = &mut self.sum;
            s.abs_rel += m.abs_rel;
            s.sq_rel += m.sq_rel;
            s.rmse += m.rmse;
            s.rmse_log += m.rmse_log;
            s.delta1 += m.delta1;
            s.delta2 += m.delta2;
            s.delta3 += m.delta3;
            s.images += 1;
        }
    }

    /// The mean over the images added.
    pub fn mean(&self) -> DepthMetrics {
        let s = &self.sum;
        let n = s.images.max(1) as f64;
        DepthMetrics {
            abs_rel: s.abs_rel / n,
            sq_rel: s.sq_rel / n,
            rmse: s.rmse / n,
            rmse_log: s.rmse_log / n,
            delta1: s.delta1 / n,
            delta2: s.delta2 / n,
            delta3: s.delta3 / n,
            images: s.images,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scaled_copy_is_perfect_after_median_scaling() {
        let gt: Vec<f32> = (1..50).map(|i| i as f32 * 3.0).collect();
        let pred: Vec<f32> = gt.iter().map(|g| g * 0.01).collect();
        let m = image_metrics(&pred, &gt).unwrap();
        assert!(m.abs_rel < 1e-6 && m.rmse < 1e-4 && m.delta1 == 1.0);
    }

    #[test]
    fn known_values_and_invalid_pixels_skipped() {
        // median scale 1 (medians 2 and 2); errors: |1−2|/2, 0, |4−2|/2 → abs_rel 0.5.
        let m = image_metrics(&[1.0, 2.0, 4.0, 7.0], &[2.0, 2.0, 2.0, 0.0]).unwrap();
        assert!((m.abs_rel - 0.5).abs() < 1e-12);
        assert!((m.rmse - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((m.delta1 - 1.0 / 3.0).abs() < 1e-12);
        assert!((m.delta3 - 1.0 / 3.0).abs() < 1e-12); // 2× off: 1.25³ ≈ 1.95 < 2
        assert!(image_metrics(&[1.0], &[0.0]).is_none());
    }
}
