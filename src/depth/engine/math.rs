//! Branch-free scalar maths the compiler vectorises inside the engine's
//! loops: `exp`, `erf`, GELU, sigmoid and bf16 rounding.

/// `eˣ` (Cephes `expf`: range reduction by `ln 2` in two parts, degree-6
/// polynomial, `2ⁿ` from the exponent bits); relative error ≤ 2·10⁻⁷,
/// inputs clamped to `[−87, 88]`. `n = round(x·log₂e)` comes from the
/// 1.5·2²³ rounding trick, so there is no float → int conversion and the
/// function vectorises.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    const MAGIC: f32 = 12_582_912.0; // 1.5·2²³
    let x = x.clamp(-87.0, 88.0);
    let t = x * LOG2E + MAGIC;
    let n = t - MAGIC;
    let ni = t.to_bits().wrapping_sub(MAGIC.to_bits());
    let r = x - n * C1 - n * C2;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 5.000_000_1e-1;
    let y = p * r * r + r + 1.0;
    y * f32::from_bits(ni.wrapping_add(127) << 23)
}

/// `erf(x)` (Abramowitz & Stegun 7.1.26), absolute error ≤ 1.5·10⁻⁷.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let mut p = 1.061_405_4f32;
    p = p * t - 1.453_152;
    p = p * t + 1.421_413_7;
    p = p * t - 0.284_496_72;
    p = p * t + 0.254_829_6;
    let y = 1.0 - p * t * exp(-a * a);
    y.copysign(x)
}

/// Exact GELU `½x(1 + erf(x/√2))` (PyTorch's default `nn.GELU`).
#[inline(always)]
pub fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// `1/(1 + e⁻ˣ)`.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// The bf16 bit pattern of `x`, rounded to nearest even (NaN stays NaN,
/// quieted). The NaN test is an integer compare feeding a select, so loops
/// over it vectorise.
#[inline(always)]
pub fn to_bf16_bits(x: f32) -> u16 {
    let b = x.to_bits();
    let rounded = b.wrapping_add(0x7fff + ((b >> 16) & 1)) >> 16;
    let quiet = (b >> 16) | 0x40;
    let nan = (b & 0x7fff_ffff) > 0x7f80_0000;
    (if nan { quiet } else { rounded }) as u16
}

/// [`to_bf16_bits`] without the NaN check (branch-free, so it vectorises);
/// a NaN input may come out as ±∞ or another NaN.
#[inline(always)]
pub fn to_bf16_bits_finite(x: f32) -> u16 {
    let b = x.to_bits();
    (b.wrapping_add(0x7fff + ((b >> 16) & 1)) >> 16) as u16
}

/// `x` rounded to the nearest bf16 value, as f32.
#[inline(always)]
pub fn bf16_round(x: f32) -> f32 {
    f32::from_bits((to_bf16_bits(x) as u32) << 16)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_erf_gelu_sigmoid_against_std() {
        let mut worst = (0.0f64, 0.0f64);
        for i in -4000..=4000 {
            let x = i as f32 / 100.0;
            let e = exp(x) as f64;
            let want = (x as f64).exp();
            worst.0 = worst.0.max(((e - want) / want).abs());
            // erf from its series-free identity: compare with a high-accuracy f64 erf.
            worst.1 = worst.1.max((erf(x) as f64 - erf64(x as f64)).abs());
        }
        assert!(worst.0 < 3e-7, "exp relative error {}", worst.0);
        assert!(worst.1 < 3e-7, "erf absolute error {}", worst.1);
        assert_eq!(gelu(0.0), 0.0);
        assert!((gelu(1.0) - 0.841_344_7).abs() < 1e-6);
        assert!((gelu(-1.0) + 0.158_655_26).abs() < 1e-6);
        assert!((sigmoid(0.0) - 0.5).abs() < 1e-7 && (sigmoid(2.0) - 0.880_797_1).abs() < 1e-6);
        assert_eq!(exp(-1000.0), exp(-87.0));
        assert!(exp(1000.0).is_finite());
    }

    /// erf by its Taylor series (|x| ≤ 3) or continued fraction, in f64.
    fn erf64(x: f64) -> f64 {
        if x.abs() > 3.0 {
            // erfc(x) ≈ e^{-x²}/(x√π)·(1 − 1/(2x²) + 3/(4x⁴)); ≤ 1e-6 off at |x| > 3.
            let a = x.abs();
            let c = (-a * a).exp() / (a * std::f64::consts::PI.sqrt()) * (1.0 - 0.5 / (a * a) + 0.75 / a.powi(4));
            return (1.0 - c).copysign(x);
        }
        let mut sum = 0.0;
        let mut term = x;
        let mut n = 0.0;
        while term.abs() > 1e-17 {
            sum += term / (2.0 * n + 1.0);
            n += 1.0;
            term *= -x * x / n;
        }
        sum * 2.0 / std::f64::consts::PI.sqrt()
    }

    #[test]
    fn branch_free_bf16_bits_equal_the_nan_checked_rule() {
        let reference = |x: f32| {
            let b = x.to_bits();
            if x.is_nan() { ((b >> 16) | 0x40) as u16 } else { (b.wrapping_add(0x7fff + ((b >> 16) & 1)) >> 16) as u16 }
        };
        // Every 65,537th bit pattern plus the edges: signalling and quiet NaNs
        // whose payload lies in the low bits, infinities, the largest finite.
        let edges = [0x7f80_0001u32, 0xff80_0001, 0x7fc0_0000, 0x7fff_ffff, 0x7f80_0000, 0xff80_0000, 0x7f7f_ffff, 0x0000_0001, 0x8000_0000];
        for b in (0..=u32::MAX).step_by(65_537).chain(edges) {
            let x = f32::from_bits(b);
            assert_eq!(to_bf16_bits(x), reference(x), "bits {b:#010x}");
        }
        assert_eq!(to_bf16_bits(f32::from_bits(0x7f80_0001)), 0x7fc0, "a NaN whose payload would round away stays NaN");
    }

    #[test]
    fn bf16_rounds_to_nearest_even() {
        assert_eq!(to_bf16_bits(1.0), 0x3f80);
        assert_eq!(to_bf16_bits(1.5), 0x3fc0);
        // 1 + 2⁻⁸ lies halfway between 1 and 1 + 2⁻⁷: ties to even (1.0).
        assert_eq!(to_bf16_bits(1.0 + 1.0 / 256.0), 0x3f80);
        // 1 + 3·2⁻⁸ is halfway between 1 + 2⁻⁷ and 1 + 2·2⁻⁷: ties to even (the latter).
        assert_eq!(to_bf16_bits(1.0 + 3.0 / 256.0), 0x3f82);
        assert_eq!(bf16_round(-2.0), -2.0);
        assert!(bf16_round(f32::NAN).is_nan());
        assert_eq!(bf16_round(f32::INFINITY), f32::INFINITY);
    }
}
