//! How good a depth map is *for navigation*: the depth-quantile target
//! ([`crate::nav::extract_target`]) of the predicted depth against the
//! target of the ground-truth depth, per image.
//!
//! - target error `e = ‖t_pred − t_gt‖ / d_max` (`d_max` the half-diagonal,
//!   so `e ∈ [0, 2]`, and `e = 0.35` is the gate's whole radius);
//! - gate agreement: the fraction of images on which the forward gate
//!   `‖t − c‖/d_max < gate_threshold` opens for both or for neither.
//!
//! Pixel metrics (Abs.Rel, δ1) can be good while the target is wrong: the
//! target only depends on the ordering of the far 65 % of pixels.

use serde::Serialize;

use crate::nav::{NavConfig, NavScratch, TargetInput, centre_distance_ratio, extract_target, half_diagonal};

use super::DepthError;

/// Target agreement over a set of images. See the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TargetAgreement {
    /// Images compared.
    pub images: usize,
    /// Mean target error `e`.
    pub mean_error: f64,
    /// Median target error.
    pub median_error: f64,
    /// 90th percentile of the target error.
    pub p90_error: f64,
    /// Fraction of images whose gate decision matches.
    pub gate_agreement: f64,
}

/// Accumulates [`TargetAgreement`] image by image.
#[derive(Debug, Clone, Default)]
pub struct TargetAccumulator {
    errors: Vec<f64>,
    gate_same: usize,
    scratch: NavScratch,
}

impl TargetAccumulator {
    /// Adds one `w × h` image: predicted depth (any positive scale, larger =
    /// farther) and ground-truth depth, both row-major.
    pub fn add(&mut self, nav: &NavConfig, w: usize, h: usize, pred: &[f32], gt: &[f32]) -> Result<(), DepthError> {
        let target = |d: &[f32], s: &mut NavScratch| {
            extract_target(nav, TargetInput { width: w, height: h, depth: Some(d), rgb: None }, s)
                .map_err(|e| DepthError::Input { message: e.to_string() })
        };
        let tp = target(pred, &mut self.scratch)?;
        let tg = target(gt, &mut self.scratch)?;
        let dmax = half_diagonal(w as u32, h as u32) as f64;
        self.errors.push(((tp.x - tg.x) as f64).hypot((tp.y - tg.y) as f64) / dmax);
        let open = |t| centre_distance_ratio(t) < nav.gate_threshold;
        self.gate_same += (open(&tp) == open(&tg)) as usize;
        Ok(())
    }

    /// The summary of every image added so far.
    pub fn summary(&self) -> TargetAgreement {
        let n = self.errors.len();
        if n == 0 {
            return TargetAgreement::default();
        }
        let mut e = self.errors.clone();
        e.sort_by(f64::total_cmp);
        let pct = |q: f64| e[((q * (n - 1) as f64).round() as usize).min(n - 1)];
        TargetAgreement {
            images: n,
            mean_error: e.iter().sum::<f64>() / n as f64,
            median_error: pct(0.5),
            p90_error: pct(0.9),
            gate_agreement: self.gate_same as f64 / n as f64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A radial depth field, farthest at `(cx, cy)`.
    fn field(w: usize, h: usize, cx: f32, cy: f32) -> Vec<f32> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32 + 0.5, (i / w) as f32 + 0.5);
                100.0 - (x - cx).hypot(y - cy)
            })
            .collect()
    }

    #[test]
    fn a_rescaled_prediction_has_zero_error_and_full_gate_agreement() {
        let (w, h) = (32, 24);
        let gt = field(w, h, 10.0, 8.0);
        let pred: Vec<f32> = gt.iter().map(|d| 0.01 * d + 3.0).collect();
        let mut acc = TargetAccumulator::default();
        acc.add(&NavConfig::default(), w, h, &pred, &gt).unwrap();
        let s = acc.summary();
        assert_eq!((s.images, s.mean_error, s.gate_agreement), (1, 0.0, 1.0));
    }

    #[test]
    fn a_shifted_lumen_gives_its_distance_over_the_half_diagonal() {
        let (w, h) = (40, 30); // half-diagonal 25
        let nav = NavConfig::default();
        let gt = field(w, h, 20.0, 15.0); // centred: target at the centre, gate open
        let pred = field(w, h, 36.0, 15.0); // lumen far right
        let mut s = NavScratch::new();
        let t = |d: &[f32], s: &mut NavScratch| {
            extract_target(&nav, TargetInput { width: w, height: h, depth: Some(d), rgb: None }, s).unwrap()
        };
        let (tp, tg) = (t(&pred, &mut s), t(&gt, &mut s));
        let want = ((tp.x - tg.x) as f64).hypot((tp.y - tg.y) as f64) / 25.0;
        let mut acc = TargetAccumulator::default();
        acc.add(&nav, w, h, &pred, &gt).unwrap();
        acc.add(&nav, w, h, &gt, &gt).unwrap();
        let sum = acc.summary();
        assert!(want > 0.1, "{want}");
        assert!((sum.mean_error - want / 2.0).abs() < 1e-12);
        assert_eq!(sum.p90_error, want);
        let gate_pred_open = centre_distance_ratio(&tp) < nav.gate_threshold;
        assert_eq!(sum.gate_agreement, if gate_pred_open { 1.0 } else { 0.5 });
    }
}
