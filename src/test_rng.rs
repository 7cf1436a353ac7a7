//! A tiny deterministic generator for tests' random inputs.

/// Floats in `[0, 1)` from xorshift64 (shifts 13, 7, 17) seeded with `seed`
/// (non-zero): the top 24 bits of each state over `2²⁴`.
pub(crate) fn unit_floats(seed: u64) -> impl FnMut() -> f32 {
    let mut rng = seed;
    move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 40) as f32 / (1u64 << 24) as f32
    }
}
