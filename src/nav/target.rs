//! The paper's navigation target (Sec. "Observation Space"): "we uniformly
//! divide the depth values into 20 quantile levels and […] use the centroid of
//! the 8th-level depth contour as the navigation point".
//!
//! # Levels, and why they count from near to far
//!
//! Let `v_0 ≤ … ≤ v_{n−1}` be the `n` finite depths of the map (mm, z-depth,
//! larger = farther) and `q(j/L) = v_{min(⌊j·n/L⌋, n−1)}` the `j/L` quantile
//! ([`quantile_rank`]). Level `k ∈ 1..=L` is the band
//! `q((k−1)/L) ≤ depth < q(k/L)` (level `L` is closed above), so **level 1 is
//! the nearest 5 % of the pixels (wall right in front of the camera) and level
//! 20 the deepest 5 % (the far lumen)**. The k-th contour line is the iso-depth
//! line `depth = q((k−1)/L)` at the near edge of band k; it encloses levels
//! `k..=L`, the deep side.
//!
//! Why this orientation: the paper's 8th contour must sit *between* the wall
//! and the deep lumen, and following it must turn *less* than following the
//! lumen point (the deepest pixel), which turns too early in bends. Counted
//! near → far, the 8th contour encloses the deepest 65 % of the image: all of
//! the lumen plus the middle-distance wall around it. Its centroid is pulled
//! toward the lumen (the region is the deep side) but, because the region is
//! large, it stays much closer to the image centre than the lumen point. In
//! a bent tube the lumen sits on the inner side of the bend, right next to the
//! near inner wall; the deepest-65 % region also covers the far outer wall the
//! tube turns away from, so its centroid lags behind the lumen — exactly the
//! "no premature turning" behaviour. Counted far → near, the "8th" contour
//! would enclose only the deepest 35 % — a smaller blob hugging the lumen,
//! hence closer to the lumen-point heuristic the paper improves on.
//!
//! Region: the default [`LevelRegion::Enclosed`] takes every pixel enclosed
//! by the k-th contour (`depth ≥ q((k−1)/L)`), which is what the moments of a
//! contour (e.g. OpenCV's `moments` of the thresholded map) give. The band
//! alone ([`LevelRegion::Band`]) is a ring around the lumen that the image
//! border clips on the lumen side, so its centroid can even fall on the *wall*
//! side of the centre, and it jumps from side to side as the lumen moves. On
//! the radial test maps below (64 × 64, centre x = 32, deepest point at
//! x = 48 / 56): band 8's centroid is at x ≈ 33.9 / 24.8 (the latter on the
//! wall side), the enclosed region's at x ≈ 42.2 / 42.9 — between centre and
//! lumen and moving smoothly with it. The band is kept for experiments.
//!
//! The centroid is taken over all region pixels (no connected-component
//! selection): cheap, deterministic, and for the single lumen of a colon the
//! same thing.
//!
//! # Fallbacks
//!
//! - NaN / ±∞ pixels are ignored (counted in [`NavTarget::invalid_pixels`]).
//! - No finite pixel → image centre, [`TargetSource::NoValidPixels`].
//! - All finite depths equal within a relative `1e-6`
//!   (`max − min ≤ 1e-6·max(|min|, |max|)`) → image centre,
//!   [`TargetSource::DepthConstant`].
//! - Band region only: band k empty (its two quantiles tie) → the nearest
//!   non-empty band farther away, [`TargetSource::DepthFartherLevel`]; band
//!   `L` always holds the maximum, so the search ends there. (The enclosed
//!   region always holds the pixel at rank `⌊(k−1)n/L⌋`, so it is never empty.)
//!
//! # Cost
//!
//! Exact quantiles by `select_nth_unstable` (expected O(n)) on a copy of the
//! finite values, then one pass for the centroid; no sort, no allocation once
//! the scratch buffer has grown.

use super::{LevelRegion, NavScratch, NavTarget, TargetSource};

/// Relative tolerance under which a depth map counts as constant.
pub const CONSTANT_REL_TOL: f32 = 1e-6;

/// Rank (0-based, in the ascending order of `n` values) of the quantile
/// `q(j/L) = v_{min(⌊j·n/L⌋, n−1)}`; `n ≥ 1`, `j ≤ levels`.
pub fn quantile_rank(n: usize, j: usize, levels: usize) -> usize {
    ((j * n) / levels).min(n - 1)
}

/// The paper's navigation target: centroid (pixels, centres at `i + 0.5`) of
/// the region of depth level `level` (1-based, counted near → far) out of
/// `levels` quantile levels of `depth` (row-major `depth[y*width + x]`, mm).
///
/// `region` chooses the contour's enclosed region `depth ≥ q((level−1)/levels)`
/// or the band `q((level−1)/levels) ≤ depth < q(level/levels)`; see the module
/// docs for the level convention and the fallbacks. `level` is clamped into
/// `1..=levels`. Panics if `depth.len() != width * height` or `levels == 0`.
pub fn depth_quantile_target(
    depth: &[f32],
    width: usize,
    height: usize,
    levels: usize,
    level: usize,
    region: LevelRegion,
    scratch: &mut NavScratch,
) -> NavTarget {
    assert_eq!(depth.len(), width * height, "depth buffer does not match {width}×{height}");
    assert!(levels > 0, "levels must be ≥ 1");
    let (wu, hu) = (width as u32, height as u32);

    let (n, lo_v, hi_v) = finite_min_max(depth);
    let vals = &mut scratch.values;
    vals.clear();
    if n == depth.len() {
        vals.extend_from_slice(depth);
    } else {
        vals.extend(depth.iter().copied().filter(|d| d.is_finite()));
    }
    let invalid = (depth.len() - n) as u32;
    if n == 0 {
        return NavTarget::centre(wu, hu, TargetSource::NoValidPixels, invalid);
    }
    if hi_v - lo_v <= CONSTANT_REL_TOL * lo_v.abs().max(hi_v.abs()) {
        return NavTarget::centre(wu, hu, TargetSource::DepthConstant, invalid);
    }
    let k = level.clamp(1, levels);
    let mk = |x: f32, y: f32, source| NavTarget { x, y, width: wu, height: hu, source, invalid_pixels: invalid };

    match region {
        LevelRegion::Enclosed => {
            let r = quantile_rank(n, k - 1, levels);
            let lo = *vals.select_nth_unstable_by(r, f32::total_cmp).1;
            // `d <= hi_v` rejects NaN and +∞ (hi_v is finite).
            let (x, y) = centroid(depth, width, |d| d >= lo && d <= hi_v).expect("pixel at rank r is in the region");
            mk(x, y, TargetSource::DepthLevel)
        }
        LevelRegion::Band => {
            for kk in k..=levels {
                let r_lo = quantile_rank(n, kk - 1, levels);
                let lo = *vals.select_nth_unstable_by(r_lo, f32::total_cmp).1;
                let found = if kk == levels {
                    centroid(depth, width, |d| d >= lo && d <= hi_v)
                } else {
                    let r_hi = quantile_rank(n, kk, levels);
                    let hi = if r_hi > r_lo {
                        *vals[r_lo + 1..].select_nth_unstable_by(r_hi - r_lo - 1, f32::total_cmp).1
                    } else {
                        lo
                    };
                    if hi > lo { centroid(depth, width, |d| d >= lo && d < hi) } else { None }
                };
                if let Some((x, y)) = found {
                    let source =
                        if kk == k { TargetSource::DepthLevel } else { TargetSource::DepthFartherLevel { level: kk as u16 } };
                    return mk(x, y, source);
                }
            }
            unreachable!("band `levels` always contains the maximum depth")
        }
    }
}

/// `(number of finite values, their min, their max)`; `(0, +∞, −∞)` if none.
/// Written over 8 independent lanes without branches so that it vectorises.
pub(crate) fn finite_min_max(buf: &[f32]) -> (usize, f32, f32) {
    const L: usize = 8;
    let (mut lo, mut hi, mut cnt) = ([f32::INFINITY; L], [f32::NEG_INFINITY; L], [0u32; L]);
    let mut chunks = buf.chunks_exact(L);
    for c in &mut chunks {
        for j in 0..L {
            let x = c[j];
            let ok = x.abs() < f32::INFINITY; // false for NaN and ±∞
            lo[j] = if ok && x < lo[j] { x } else { lo[j] };
            hi[j] = if ok && x > hi[j] { x } else { hi[j] };
            cnt[j] += ok as u32;
        }
    }
    let (mut l, mut h, mut n) = (f32::INFINITY, f32::NEG_INFINITY, 0usize);
    for j in 0..L {
        l = if lo[j] < l { lo[j] } else { l };
        h = if hi[j] > h { hi[j] } else { h };
        n += cnt[j] as usize;
    }
    for &x in chunks.remainder() {
        if x.is_finite() {
            l = if x < l { x } else { l };
            h = if x > h { x } else { h };
            n += 1;
        }
    }
    (n, l, h)
}

/// Centroid `(Σx/N + 0.5, Σy/N + 0.5)` in pixels of the pixels whose value
/// satisfies `inside`; `None` if there are none. Integer sums: exact.
pub(crate) fn centroid(buf: &[f32], width: usize, inside: impl Fn(f32) -> bool) -> Option<(f32, f32)> {
    let (mut sx, mut sy, mut cnt) = (0u64, 0u64, 0u64);
    for (y, row) in buf.chunks_exact(width).enumerate() {
        let (mut rx, mut rc) = (0u64, 0u64);
        for (x, &d) in row.iter().enumerate() {
            let m = inside(d) as u64;
            rx += m * x as u64;
            rc += m;
        }
        sx += rx;
        sy += rc * y as u64;
        cnt += rc;
    }
    (cnt > 0).then(|| ((sx as f64 / cnt as f64 + 0.5) as f32, (sy as f64 / cnt as f64 + 0.5) as f32))
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 64;
    const H: usize = 64;

    /// Radial depth whose deepest point is `(px, py)`: 100 mm there, falling
    /// by 1 mm per pixel of distance.
    fn radial(px: f32, py: f32) -> Vec<f32> {
        let mut d = vec![0.0; W * H];
        for y in 0..H {
            for x in 0..W {
                let (dx, dy) = (x as f32 + 0.5 - px, y as f32 + 0.5 - py);
                d[y * W + x] = 100.0 - (dx * dx + dy * dy).sqrt();
            }
        }
        d
    }

    fn target(d: &[f32], levels: usize, level: usize, region: LevelRegion) -> NavTarget {
        depth_quantile_target(d, W, H, levels, level, region, &mut NavScratch::new())
    }

    #[test]
    fn quantile_ranks() {
        assert_eq!(quantile_rank(4096, 7, 20), 1433);
        assert_eq!(quantile_rank(4096, 0, 20), 0);
        assert_eq!(quantile_rank(4096, 20, 20), 4095);
        assert_eq!(quantile_rank(10, 3, 20), 1);
    }

    #[test]
    fn level_8_centroid_lies_between_centre_and_offset_lumen() {
        let d = radial(48.0, 32.0);
        let t = target(&d, 20, 8, LevelRegion::Enclosed);
        assert_eq!(t.source, TargetSource::DepthLevel);
        assert_eq!(t.invalid_pixels, 0);
        // Toward the deep side, but short of the lumen: no premature turning.
        assert!(t.x > 40.0 && t.x < 44.0, "x = {}", t.x);
        assert!((t.y - 32.0).abs() < 1e-3, "y = {}", t.y);
        // The deepest level hugs the lumen; the shallower the level, the
        // closer to the centre (monotone in k).
        let t20 = target(&d, 20, 20, LevelRegion::Enclosed);
        assert!((t20.x - 48.0).abs() < 0.5, "{}", t20.x);
        let t1 = target(&d, 20, 1, LevelRegion::Enclosed);
        assert!((t1.x - 32.0).abs() < 1e-3, "level 1 encloses everything: {}", t1.x);
        let xs: Vec<f32> = (1..=20).map(|k| target(&d, 20, k, LevelRegion::Enclosed).x).collect();
        assert!(xs.windows(2).all(|w| w[1] >= w[0]), "{xs:?}");
    }

    #[test]
    fn band_8_alone_can_fall_on_the_wall_side() {
        // Documented in the module docs: why `Enclosed` is the default.
        let d = radial(56.0, 32.0);
        let band = target(&d, 20, 8, LevelRegion::Band);
        assert_eq!(band.source, TargetSource::DepthLevel);
        assert!(band.x < 28.0, "band x = {}", band.x);
        let enc = target(&d, 20, 8, LevelRegion::Enclosed);
        assert!(enc.x > 40.0 && enc.x < 46.0, "enclosed x = {}", enc.x);
    }

    #[test]
    fn hand_computed_centroid_on_a_tiny_map() {
        // 4×2 map, 4 levels; values 1..8 row-major. n = 8, q(1/4) = v_2 = 3.
        let d: Vec<f32> = (1..=8).map(|v| v as f32).collect();
        let mut s = NavScratch::new();
        // Level 2 enclosed: depth ≥ 3 → pixels (2,0),(3,0),(0..4,1).
        let t = depth_quantile_target(&d, 4, 2, 4, 2, LevelRegion::Enclosed, &mut s);
        let ex = (2.0 + 3.0 + 0.0 + 1.0 + 2.0 + 3.0) / 6.0 + 0.5;
        let ey = 4.0 / 6.0 + 0.5;
        assert!((t.x - ex).abs() < 1e-6 && (t.y - ey).abs() < 1e-6, "{t:?}");
        // Level 2 band: 3 ≤ depth < q(2/4) = v_4 = 5 → pixels (2,0),(3,0).
        let t = depth_quantile_target(&d, 4, 2, 4, 2, LevelRegion::Band, &mut s);
        assert_eq!((t.x, t.y), (3.0, 0.5));
    }

    #[test]
    fn finite_min_max_skips_nan_and_inf() {
        let mut v: Vec<f32> = (0..37).map(|i| i as f32 - 10.0).collect();
        v[3] = f32::NAN;
        v[20] = f32::INFINITY;
        v[36] = f32::NEG_INFINITY; // in the remainder
        v[0] = f32::NAN;
        assert_eq!(finite_min_max(&v), (33, -9.0, 25.0));
        assert_eq!(finite_min_max(&[f32::NAN; 9]), (0, f32::INFINITY, f32::NEG_INFINITY));
    }

    #[test]
    fn constant_map_falls_back_to_centre() {
        let t = target(&vec![42.0; W * H], 20, 8, LevelRegion::Enclosed);
        assert_eq!((t.x, t.y, t.source), (32.0, 32.0, TargetSource::DepthConstant));
        assert!(t.source.is_centre_fallback());
    }

    #[test]
    fn nan_and_inf_pixels_are_ignored_all_invalid_falls_back() {
        let t = target(&vec![f32::NAN; W * H], 20, 8, LevelRegion::Enclosed);
        assert_eq!((t.x, t.y, t.source), (32.0, 32.0, TargetSource::NoValidPixels));
        assert_eq!(t.invalid_pixels, (W * H) as u32);

        let mut d = radial(48.0, 32.0);
        // Poison column x = 0 with NaN and x = 1 with +inf: they are skipped
        // and counted, and the target stays on the deep side.
        for y in 0..H {
            d[y * W] = f32::NAN;
            d[y * W + 1] = f32::INFINITY;
        }
        let t = target(&d, 20, 8, LevelRegion::Enclosed);
        assert_eq!(t.invalid_pixels, 2 * H as u32);
        assert_eq!(t.source, TargetSource::DepthLevel);
        assert!(t.x.is_finite() && t.x > 36.0, "{t:?}");
    }

    #[test]
    fn empty_band_takes_nearest_farther_level() {
        // Rows 0..32 at 10 mm, rows 32..48 at 20, rows 48..64 at 30; 4 levels.
        // q(0) = q(1/4) = v_1024 = 10, q(2/4) = v_2048 = 20, q(3/4) = 30.
        // Band 1 = [10, 10) is empty → band 2 = [10, 20) = rows 0..32.
        let mut d = vec![10.0f32; W * H];
        for (i, v) in d.iter_mut().enumerate() {
            let y = i / W;
            if y >= 48 {
                *v = 30.0;
            } else if y >= 32 {
                *v = 20.0;
            }
        }
        let t = target(&d, 4, 1, LevelRegion::Band);
        assert_eq!(t.source, TargetSource::DepthFartherLevel { level: 2 });
        assert_eq!((t.x, t.y), (32.0, 16.0));
        // Band 3 = [q(2/4), q(3/4)) = [20, 30) → rows 32..48, centre y = 40.
        let t = target(&d, 4, 3, LevelRegion::Band);
        assert_eq!((t.y, t.source), (40.0, TargetSource::DepthLevel));
    }
}
