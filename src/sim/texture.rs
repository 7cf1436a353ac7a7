//! Procedural mucosa albedo, baked once per model into a texel grid over the
//! wall's surface coordinates `(s, θ/2π)` so the renderer's per-pixel cost is
//! one bilinear lookup.
//!
//! The pattern: a base colour with low-frequency mottling, a fine granular
//! grain, and a branching vessel network (ridged noise) in a darker red. The
//! two presets differ in palette and vessel density, as C0 and C2 do in the
//! paper (Fig. 4).

use std::f32::consts::TAU;

use glam::{Vec3, Vec4};
use serde::{Deserialize, Serialize};

/// Which mucosa look a model has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MucosaPreset {
    /// Healthy pink-orange mucosa with sparse fine vessels (C0, C1).
    Pink,
    /// Pale, yellowish mucosa with a dense, dark vessel network (C2).
    Pale,
}

/// A mucosa look: the colours (linear RGB in [0, 1]) and scales of the
/// pattern [`MucosaTexture::bake_palette`] draws. The presets are two of
/// these; `[colon.procedural.palette]` gives any other (a foundation set's
/// texture families draw them at random).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MucosaPalette {
    /// Base colour.
    pub base: [f32; 3],
    /// Colour of the low-frequency mottling.
    pub mottle: [f32; 3],
    /// Colour of the vessels.
    pub vessel: [f32; 3],
    /// Scale of the vessel network, mm, in [1, 100] (smaller: denser).
    pub vessel_scale_mm: f32,
    /// Width of a vessel ridge, in (0, 0.5].
    pub vessel_width: f32,
    /// How strongly vessels darken the wall, in [0, 1].
    pub vessel_strength: f32,
    /// Scale of the mottling, mm, in [1, 200].
    pub mottle_scale_mm: f32,
}

impl MucosaPalette {
    /// The first field out of its range, as (field, message), under `prefix`.
    pub fn check(&self, prefix: &str) -> Result<(), (String, String)> {
        for (name, c) in [("base", self.base), ("mottle", self.mottle), ("vessel", self.vessel)] {
            if !c.iter().all(|v| v.is_finite() && (0.0..=1.0).contains(v)) {
                return Err((format!("{prefix}.{name}"), format!("= {c:?}: each channel must be in [0, 1] (linear RGB)")));
            }
        }
        let range = |name: &str, v: f32, lo: f32, hi: f32, lo_incl: bool| {
            let ok = v.is_finite() && (if lo_incl { v >= lo } else { v > lo }) && v <= hi;
            if ok { Ok(()) } else { Err((format!("{prefix}.{name}"), format!("= {v} is outside {}{lo}, {hi}]", if lo_incl { '[' } else { '(' }))) }
        };
        range("vessel_scale_mm", self.vessel_scale_mm, 1.0, 100.0, true)?;
        range("vessel_width", self.vessel_width, 0.0, 0.5, false)?;
        range("vessel_strength", self.vessel_strength, 0.0, 1.0, true)?;
        range("mottle_scale_mm", self.mottle_scale_mm, 1.0, 200.0, true)
    }
}

impl MucosaPreset {
    /// The preset's palette.
    pub fn palette(self) -> MucosaPalette {
        match self {
            MucosaPreset::Pink => MucosaPalette {
                base: [0.80, 0.42, 0.36],
                mottle: [0.90, 0.55, 0.45],
                vessel: [0.55, 0.12, 0.12],
                vessel_scale_mm: 14.0,
                vessel_width: 0.05,
                vessel_strength: 0.55,
                mottle_scale_mm: 25.0,
            },
            MucosaPreset::Pale => MucosaPalette {
                base: [0.88, 0.76, 0.56],
                mottle: [0.80, 0.66, 0.44],
                vessel: [0.42, 0.08, 0.14],
                vessel_scale_mm: 7.0,
                vessel_width: 0.09,
                vessel_strength: 0.8,
                mottle_scale_mm: 9.0,
            },
        }
    }
}

/// Baked albedo in linear RGB, `[0, 1]` per channel.
#[derive(Debug, Clone, PartialEq)]
pub struct MucosaTexture {
    preset: MucosaPreset,
    /// Texels around the circumference (wraps).
    width: usize,
    /// Texels along the centerline.
    height: usize,
    /// Arc length per texel row, mm.
    texel_s: f32,
    /// Texels as RGBA8 (alpha unused) so one 32-bit load fetches a texel.
    data: Vec<[u8; 4]>,
}

/// Nominal circumference used to scale the pattern around the wall, mm.
const CIRCUMFERENCE_MM: f32 = TAU * 25.0;
/// Texel size along both axes, mm.
const TEXEL_MM: f32 = 0.5;

impl MucosaTexture {
    /// Bakes the preset over a wall of `length` mm; `seed` shifts the pattern.
    pub fn bake(preset: MucosaPreset, length: f32, seed: u64) -> Self {
        Self::bake_palette(&preset.palette(), preset, length, seed)
    }

    /// Bakes `palette` over a wall of `length` mm; `preset` is the texture's
    /// family label (it salts the noise with `seed`, as [`Self::bake`]).
    pub fn bake_palette(palette: &MucosaPalette, preset: MucosaPreset, length: f32, seed: u64) -> Self {
        let v3 = |c: [f32; 3]| Vec3::from_array(c);
        let p = palette;
        let (base, mottle, vessel_c) = (v3(p.base), v3(p.mottle), v3(p.vessel));
        let width = (CIRCUMFERENCE_MM / TEXEL_MM).round() as usize;
        let height = (length / TEXEL_MM).ceil() as usize + 2;
        let salt = (seed as u32).wrapping_mul(0x9E37_79B9) ^ preset as u32;
        let mut data = Vec::with_capacity(width * height);
        for row in 0..height {
            let s = row as f32 * TEXEL_MM;
            for col in 0..width {
                let u = col as f32 / width as f32;
                // Periodic in u: sample noise on a circle of the right circumference.
                let x = u * CIRCUMFERENCE_MM;
                let m = fbm(x, s, p.mottle_scale_mm, width as f32 * TEXEL_MM, salt, 3);
                let grain = value_noise(x / 0.9, s / 0.9, (CIRCUMFERENCE_MM / 0.9).round() as i32, salt ^ 0x51ed);
                let v1 = ridge(fbm(x, s, p.vessel_scale_mm, width as f32 * TEXEL_MM, salt ^ 0xabc, 2), p.vessel_width);
                let v2 = ridge(fbm(x, s, p.vessel_scale_mm * 0.45, width as f32 * TEXEL_MM, salt ^ 0x777, 2), p.vessel_width * 0.6);
                let vessel = (v1 + 0.6 * v2).min(1.0) * p.vessel_strength;
                let mut c = base.lerp(mottle, m);
                c *= 0.92 + 0.16 * grain;
                c = c.lerp(vessel_c, vessel);
                let c = c.clamp(Vec3::ZERO, Vec3::ONE) * 255.0;
                data.push([c.x.round() as u8, c.y.round() as u8, c.z.round() as u8, 255]);
            }
        }
        Self { preset, width, height, texel_s: TEXEL_MM, data }
    }

    /// The preset this texture was baked from.
    pub fn preset(&self) -> MucosaPreset {
        self.preset
    }

    /// Bilinear albedo at arc length `s` (mm) and `u = θ/2π` (wraps), linear RGB in [0, 1].
    #[inline]
    pub fn sample(&self, s: f32, u: f32) -> Vec3 {
        // NaN coordinates clamp to the first texel (`as usize` saturates).
        let y = (s / self.texel_s).clamp(0.0, (self.height - 1) as f32 - 1e-3);
        let x = (u - floor(u)) * self.width as f32;
        let (x0, y0) = (floor(x), floor(y));
        let (fx, fy) = (x - x0, y - y0);
        // `u − ⌊u⌋` can round up to exactly 1: wrap without an integer division.
        let x0 = (x0 as u32 as usize).min(self.width);
        let x0 = if x0 == self.width { 0 } else { x0 };
        let y0 = (y0 as u32 as usize).min(self.height - 1);
        let x1 = if x0 + 1 == self.width { 0 } else { x0 + 1 };
        let y1 = (y0 + 1).min(self.height - 1);
        let t = |xx: usize, yy: usize| texel(self.data[yy * self.width + xx]);
        let lerp = |a: Vec4, b: Vec4, f: f32| a + (b - a) * f;
        let top = lerp(t(x0, y0), t(x1, y0), fx);
        let bottom = lerp(t(x0, y1), t(x1, y1), fx);
        (lerp(top, bottom, fy) * (1.0 / 255.0)).truncate()
    }
}

impl MucosaTexture {
    /// [`Self::sample`] of `N` points `(s[l], u[l])` at once: the same
    /// operations per lane in the same order (bitwise equal results), written
    /// as branch-free loops over the lanes so that they vectorize. Channel `c`
    /// of lane `l` goes to `out[c][l]`. The same as [`Self::lane_texels`]
    /// then [`Self::blend_lanes`] (what a caller that prefetches in between
    /// uses).
    #[inline(always)]
    pub fn sample_lanes<const N: usize>(&self, s: &[f32; N], u: &[f32; N], out: &mut [[f32; N]; 3]) {
        self.blend_lanes(&self.lane_texels(s, u), out);
    }

    /// The bilinear albedo of the points `texels` locates (`texels` from
    /// this texture's [`Self::lane_texels`]; panics for another size):
    /// [`Self::fetch_lanes`] then [`Self::blend_fetched`].
    #[inline(always)]
    pub fn blend_lanes<const N: usize>(&self, texels: &LaneTexels<N>, out: &mut [[f32; N]; 3]) {
        let mut values = LaneTexelValues::default();
        self.fetch_lanes(texels, &mut values);
        self.blend_fetched(texels, &values, out);
    }

    /// The four texels of every lane of `texels` (from this texture's
    /// [`Self::lane_texels`]; panics for another size), read for
    /// [`Self::blend_fetched`] — apart, so that a caller can read them a
    /// while before it blends them (a vector load of bytes that scalar
    /// stores have only just written waits for those stores).
    #[inline(always)]
    pub fn fetch_lanes<const N: usize>(&self, texels: &LaneTexels<N>, out: &mut LaneTexelValues<N>) {
        assert_eq!(texels.len, self.data.len(), "texel indices of another texture");
        // SAFETY: `lane_texels` gives indices below `len`, which is `data.len()`.
        unsafe { fetch_texels(&self.data, &texels.at, &mut out.0) };
    }

    /// The bilinear albedo (channel `c` of lane `l` in `out[c][l]`) of the
    /// texels `values` that [`Self::fetch_lanes`] read for `texels`.
    #[inline(always)]
    pub fn blend_fetched<const N: usize>(&self, texels: &LaneTexels<N>, values: &LaneTexelValues<N>, out: &mut [[f32; N]; 3]) {
        let LaneTexels { fx, fy, .. } = texels;
        let t = &values.0;
        for l in 0..N {
            let (t00, t10, t01, t11) = (t[0][l], t[1][l], t[2][l], t[3][l]);
            for c in 0..3 {
                let (a, b, cc, d) = (t00[c] as f32, t10[c] as f32, t01[c] as f32, t11[c] as f32);
                let top = a + (b - a) * fx[l];
                let bottom = cc + (d - cc) * fx[l];
                out[c][l] = (top + (bottom - top) * fy[l]) * (1.0 / 255.0);
            }
        }
    }

    /// Hints the cache to fetch the texels [`Self::blend_lanes`] will read
    /// for `texels` (the lines of both texel rows; no effect on any value).
    #[inline(always)]
    pub fn prefetch_lanes<const N: usize>(&self, texels: &LaneTexels<N>) {
        for row in [&texels.at[0], &texels.at[2]] {
            for &i in row {
                if let Some(t) = self.data.get(i as usize) {
                    prefetch(t);
                }
            }
        }
    }

    /// The texel indices and bilinear fractions of lanes `(s[l], u[l])`
    /// (the first half of [`Self::sample_lanes`]).
    #[inline(always)]
    pub fn lane_texels<const N: usize>(&self, s: &[f32; N], u: &[f32; N]) -> LaneTexels<N> {
        let (w, h) = (self.width, self.height);
        debug_assert_eq!(self.data.len(), w * h);
        let y_max = (h - 1) as f32 - 1e-3;
        let mut t = LaneTexels { at: [[0u32; N]; 4], fx: [0f32; N], fy: [0f32; N], len: self.data.len() };
        for l in 0..N {
            let y = s[l] / self.texel_s;
            let y = if y < 0.0 { 0.0 } else { y };
            let y = if y > y_max { y_max } else { y };
            let x = (u[l] - floor_lanes(u[l])) * w as f32;
            let (x0, y0) = (floor_lanes(x), floor_lanes(y));
            (t.fx[l], t.fy[l]) = (x - x0, y - y0);
            let x0 = index_lanes(x0, w);
            let x0 = if x0 == w { 0 } else { x0 };
            let y0 = index_lanes(y0, h - 1);
            let x1 = if x0 + 1 == w { 0 } else { x0 + 1 };
            let y1 = (y0 + 1).min(h - 1);
            t.at[0][l] = (y0 * w + x0) as u32;
            t.at[1][l] = (y0 * w + x1) as u32;
            t.at[2][l] = (y1 * w + x0) as u32;
            t.at[3][l] = (y1 * w + x1) as u32;
        }
        t
    }
}

/// Where `N` bilinear lookups of one texture fall: per lane the texel indices
/// `at[k][l]` of (x0, y0), (x1, y0), (x0, y1), (x1, y1) and the fractions.
/// Invariant (only [`MucosaTexture::lane_texels`] makes one): every index is
/// below `len`, the texel count of the texture that made it.
#[derive(Debug, Clone, Copy)]
pub struct LaneTexels<const N: usize> {
    at: [[u32; N]; 4],
    fx: [f32; N],
    fy: [f32; N],
    len: usize,
}

impl<const N: usize> Default for LaneTexels<N> {
    /// No lookup: every index 0 of an empty texture (so
    /// [`MucosaTexture::blend_lanes`] refuses it).
    fn default() -> Self {
        Self { at: [[0; N]; 4], fx: [0.0; N], fy: [0.0; N], len: 0 }
    }
}

/// The texels of `N` bilinear lookups ([`MucosaTexture::fetch_lanes`]):
/// per lane the RGBA bytes of (x0, y0), (x1, y0), (x0, y1), (x1, y1).
#[derive(Debug, Clone, Copy)]
pub struct LaneTexelValues<const N: usize>([[[u8; 4]; N]; 4]);

impl<const N: usize> Default for LaneTexelValues<N> {
    /// All texels zero.
    fn default() -> Self {
        Self([[[0; 4]; N]; 4])
    }
}

/// Hints the cache to fetch the line holding `x` (no effect on any value; a
/// no-op off x86-64).
#[inline(always)]
pub(crate) fn prefetch<T>(x: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE is part of the x86-64 baseline; a prefetch reads nothing
    // the program sees and never faults.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>((x as *const T).cast())
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = x;
}

/// The texels `data[at[k][l]]` into `out[k][l]`, by one scalar load each:
/// kept out of line, so it is compiled for the baseline target and not
/// turned into gathers (see `sim::camera::shade`'s corner fetch).
///
/// # Safety
/// Every `at[k][l] < data.len()`.
#[inline(never)]
unsafe fn fetch_texels<const N: usize>(data: &[[u8; 4]], at: &[[u32; N]; 4], out: &mut [[[u8; 4]; N]; 4]) {
    for k in 0..4 {
        for l in 0..N {
            // SAFETY: the caller's.
            out[k][l] = unsafe { *data.get_unchecked(at[k][l] as usize) };
        }
    }
}

/// A texel's channels as floats in `[0, 255]` (SSE2 unpack on x86-64; the
/// conversion is exact, so both paths give identical values).
#[inline(always)]
fn texel(d: [u8; 4]) -> Vec4 {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_cvtepi32_ps, _mm_cvtsi32_si128, _mm_setzero_si128, _mm_unpacklo_epi8, _mm_unpacklo_epi16};
        // SAFETY: SSE2 is part of the x86-64 baseline, so these intrinsics
        // are always available; they only operate on registers.
        unsafe {
            let zero = _mm_setzero_si128();
            let v = _mm_cvtsi32_si128(i32::from_le_bytes(d));
            let v = _mm_unpacklo_epi16(_mm_unpacklo_epi8(v, zero), zero);
            Vec4::from(_mm_cvtepi32_ps(v))
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        Vec4::new(d[0] as f32, d[1] as f32, d[2] as f32, d[3] as f32)
    }
}

/// `⌊v⌋` for `|v| < 2³¹` without a libm call (baseline x86-64 has no
/// rounding instruction); NaN gives 0.
#[inline(always)]
pub(crate) fn floor(v: f32) -> f32 {
    let t = v as i32 as f32;
    if t > v { t - 1.0 } else { t }
}

/// `v as i32` (saturating, NaN → 0) for every `f32`, from selects and an
/// in-range conversion, so lane loops vectorize it (the saturating
/// conversion itself is done one lane at a time on x86-64).
#[inline(always)]
pub(crate) fn saturating_i32(v: f32) -> i32 {
    const LIM: f32 = 2_147_483_648.0; // 2³¹
    let in_range = v.abs() < LIM; // false for NaN
    let safe = if in_range { v } else { 0.0 };
    // SAFETY: `|safe| < 2³¹`, so its truncation fits an `i32`.
    let t = unsafe { safe.to_int_unchecked::<i32>() };
    if in_range {
        t
    } else if v >= LIM {
        i32::MAX
    } else if v <= -LIM {
        i32::MIN
    } else {
        0
    }
}

/// [`floor`] (bitwise the same for every `f32`) for lane loops.
#[inline(always)]
pub(crate) fn floor_lanes(v: f32) -> f32 {
    let t = saturating_i32(v) as f32;
    if t > v { t - 1.0 } else { t }
}

/// `(v as u32 as usize).min(max)` for every `f32` `v` and `max < 2²⁴`
/// (texture sizes), without the saturating conversion: NaN and negatives
/// give 0 as `as u32` does.
#[inline(always)]
pub(crate) fn index_lanes(v: f32, max: usize) -> usize {
    debug_assert!(max < 1 << 24);
    let top = max as f32; // exact
    let v = if v > 0.0 { v } else { 0.0 };
    let v = if v < top { v } else { top };
    // SAFETY: `v ∈ [0, max]`, so its truncation fits an `i32`.
    (unsafe { v.to_int_unchecked::<i32>() }) as usize
}

/// Thin lines where the noise `n ∈ [0, 1]` crosses 0.5: `1` on the line.
fn ridge(n: f32, width: f32) -> f32 {
    let d = (n - 0.5).abs();
    (1.0 - d / width).clamp(0.0, 1.0).powi(2)
}

/// Fractal value noise in `[0, 1]`, periodic in `x` with period `period_x` mm.
fn fbm(x: f32, y: f32, scale: f32, period_x: f32, salt: u32, octaves: u32) -> f32 {
    let mut sum = 0.0;
    let mut amp = 0.5;
    let mut norm = 0.0;
    let mut f = 1.0 / scale;
    for o in 0..octaves {
        let period = (period_x * f).round().max(1.0) as i32;
        sum += amp * value_noise(x * period as f32 / period_x, y * f, period, salt.wrapping_add(o * 1013));
        norm += amp;
        amp *= 0.5;
        f *= 2.0;
    }
    sum / norm
}

/// Smooth value noise in `[0, 1]` on an integer lattice, periodic in `x` with `period`.
fn value_noise(x: f32, y: f32, period: i32, salt: u32) -> f32 {
    let (xf, yf) = (x.floor(), y.floor());
    let (tx, ty) = (x - xf, y - yf);
    let (xi, yi) = (xf as i32, yf as i32);
    let h = |a: i32, b: i32| hash(a.rem_euclid(period.max(1)) as u32, b as u32, salt);
    let sx = tx * tx * (3.0 - 2.0 * tx);
    let sy = ty * ty * (3.0 - 2.0 * ty);
    let top = h(xi, yi) + (h(xi + 1, yi) - h(xi, yi)) * sx;
    let bottom = h(xi, yi + 1) + (h(xi + 1, yi + 1) - h(xi, yi + 1)) * sx;
    top + (bottom - top) * sy
}

/// Integer hash to `[0, 1]`.
fn hash(x: u32, y: u32, salt: u32) -> f32 {
    let mut h = x.wrapping_mul(0x8da6_b343) ^ y.wrapping_mul(0xd816_3841) ^ salt.wrapping_mul(0xcb1a_b31f);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0x00ff_ffff) as f32 / 0x00ff_ffff as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn texture_wraps_around_the_circumference() {
        let t = MucosaTexture::bake(MucosaPreset::Pink, 100.0, 0);
        let a = t.sample(50.0, 0.0);
        let b = t.sample(50.0, 1.0);
        assert!((a - b).length() < 1e-5);
        let c = t.sample(50.0, 0.9999);
        assert!((a - c).length() < 0.05, "{a} {c}");
    }

    #[test]
    fn texel_unpacking_is_exact() {
        for d in [[0u8, 0, 0, 0], [1, 2, 3, 255], [255, 128, 7, 9]] {
            assert_eq!(texel(d), Vec4::new(d[0] as f32, d[1] as f32, d[2] as f32, d[3] as f32));
        }
    }

    #[test]
    fn lane_sampling_equals_sample_bitwise() {
        let t = MucosaTexture::bake(MucosaPreset::Pale, 120.0, 3);
        let mut next = crate::test_rng::unit_floats(0x9e37_79b9_7f4a_7c15u64);
        for _ in 0..200 {
            // Inside, at and beyond both ends of the wall, around the seam.
            let s: [f32; 16] = std::array::from_fn(|_| next() * 140.0 - 10.0);
            let mut u: [f32; 16] = std::array::from_fn(|_| next() * 3.0 - 1.0);
            u[0] = 1.0;
            u[1] = -0.0;
            u[2] = 0.999_999_9;
            let mut out = [[0f32; 16]; 3];
            t.sample_lanes(&s, &u, &mut out);
            for l in 0..16 {
                let v = t.sample(s[l], u[l]);
                assert_eq!([out[0][l], out[1][l], out[2][l]].map(f32::to_bits), [v.x, v.y, v.z].map(f32::to_bits), "s {} u {}", s[l], u[l]);
            }
        }
    }

    #[test]
    fn presets_differ_in_mean_colour() {
        let mean = |p| {
            let t = MucosaTexture::bake(p, 200.0, 0);
            let mut m = Vec3::ZERO;
            for i in 0..1000 {
                m += t.sample(i as f32 * 0.19, i as f32 * 0.0137);
            }
            m / 1000.0
        };
        let (pink, pale) = (mean(MucosaPreset::Pink), mean(MucosaPreset::Pale));
        assert!(pale.y / pale.x > pink.y / pink.x + 0.15, "pink {pink} pale {pale}");
    }
}
