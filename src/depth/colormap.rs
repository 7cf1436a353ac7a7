//! False colour for looking at depth maps: Google's Turbo (polynomial fit).

/// Turbo colour of `t ∈ [0, 1]` (clamped), from the 6th-order polynomial fit
/// published with the colormap (A. Mikhailov, 2019).
pub fn turbo(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0) as f64;
    let poly = |c: [f64; 6]| c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
    let r = poly([0.13572138, 4.61539260, -42.66032258, 132.13108234, -152.94239396, 59.28637943]);
    let g = poly([0.09140261, 2.19418839, 4.84296658, -14.18503333, 4.27729857, 2.82956604]);
    let b = poly([0.10667330, 12.64194608, -60.58204836, 110.36276771, -89.90310912, 27.34824973]);
    [r, g, b].map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// Interleaved RGB8 of a depth map: min..max of the finite values → Turbo, with
/// near = red and far = blue when `near_is_small` (depth), reversed for disparity.
pub fn colorize(v: &[f32], near_is_small: bool) -> Vec<u8> {
    let (lo, hi) = v.iter().filter(|x| x.is_finite()).fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    let span = if hi > lo { hi - lo } else { 1.0 };
    v.iter()
        .flat_map(|&x| {
            let t = if x.is_finite() { (x - lo) / span } else { 0.0 };
            turbo(if near_is_small { 1.0 - t } else { t })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn low_end_is_blue_high_end_is_red() {
        let [r0, _, b0] = turbo(0.1);
        let [r1, _, b1] = turbo(0.95);
        assert!(b0 > r0 && r1 > b1, "{:?} {:?}", turbo(0.1), turbo(0.95));
        let c = colorize(&[1.0, 2.0, f32::NAN], true);
        assert_eq!(c.len(), 9);
        assert_eq!(&c[0..3], &turbo(1.0)); // nearest = red end
    }
}
