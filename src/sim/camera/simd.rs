//! Which instruction set the stages run on, chosen once per renderer at run
//! time.
//!
//! Every level performs the very same IEEE operations per pixel (or vertex,
//! or triangle) in the same order as the scalar reference — no FMA, no
//! reassociation, no approximate reciprocals — so every level renders bitwise
//! the same frames; `tests.rs` checks this for every level the machine runs.
//! The wide levels compile the stages' lane loops (blocks of 16 values) inside
//! functions with the level's target features (`#[target_feature]`
//! wrappers in each stage's file), which lets the compiler vectorize them
//! (AVX2: 8 lanes, AVX-512: 16 lanes, with gathers for the mesh and texture
//! lookups); SSE2 is the x86-64 baseline and needs no detection.

/// An instruction-set level of the renderer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SimdLevel {
    /// The scalar reference of every stage (one value at a time).
    Scalar,
    /// SSE2 (4 × f32; the x86-64 baseline, the lane loops at baseline features).
    Sse2,
    /// AVX2 (8 × f32), detected at run time.
    Avx2,
    /// AVX-512 F/BW/DQ/VL (16 × f32), detected at run time.
    Avx512,
}

impl SimdLevel {
    /// The widest level this CPU runs.
    pub fn detect() -> Self {
        Self::available().into_iter().max().unwrap_or(SimdLevel::Scalar)
    }

    /// Every level this CPU runs, narrowest first (always starts with `Scalar`).
    pub fn available() -> Vec<SimdLevel> {
        let mut v = vec![SimdLevel::Scalar];
        #[cfg(target_arch = "x86_64")]
        {
            v.push(SimdLevel::Sse2);
            if std::arch::is_x86_feature_detected!("avx2") {
                v.push(SimdLevel::Avx2);
            }
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512bw")
                && std::arch::is_x86_feature_detected!("avx512dq")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("avx2")
            {
                v.push(SimdLevel::Avx512);
            }
        }
        v
    }

    /// Whether this CPU runs the level.
    pub fn is_available(self) -> bool {
        Self::available().contains(&self)
    }
}
