//! Which CPU kernels the engine may use: AVX-512 (f32 FMA), AMX-BF16 tiles,
//! AVX2 (f32 FMA, for x86-64 CPUs without AVX-512) or the portable scalar
//! code, detected once per process.
//!
//! AMX needs both the CPU (CPUID leaf 7: `AMX-TILE`, `AMX-BF16`) and the
//! operating system: Linux hands out the 8 KiB tile state only to processes
//! that ask for it (`arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`),
//! which [`amx_available`] does once.

use std::sync::OnceLock;

/// The kernel family of one engine, fixed when it is built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Isa {
    /// Plain Rust loops (any CPU); the reference the SIMD kernels are tested against.
    Portable,
    /// x86-64 AVX2 with FMA, f32 throughout: the matrix products in ymm
    /// registers ([`super::avx2`]), everything else the portable code
    /// compiled for AVX2.
    Avx2,
    /// x86-64 AVX-512F (+ BW, VL, DQ) with FMA, f32 throughout.
    Avx512,
    /// AVX-512 for everything but the matrix products, which run on AMX-BF16
    /// tiles (bf16 inputs, f32 accumulation).
    Amx,
}

/// Whether this CPU runs the [`Isa::Avx512`] kernels.
pub fn avx512_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512bw")
            && std::is_x86_feature_detected!("avx512vl")
            && std::is_x86_feature_detected!("avx512dq")
            && std::is_x86_feature_detected!("avx512bf16")
            && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether this CPU runs the [`Isa::Avx2`] kernels (AVX2 and FMA).
pub fn avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether this CPU and OS run the [`Isa::Amx`] kernels (requests the tile
/// permission on the first call; later calls return the cached answer).
pub fn amx_available() -> bool {
    static AMX: OnceLock<bool> = OnceLock::new();
    *AMX.get_or_init(|| avx512_available() && amx_cpuid() && request_tile_permission())
}

/// CPUID.(EAX = 7, ECX = 0):EDX bit 22 (AMX-BF16) and bit 24 (AMX-TILE).
#[cfg(target_arch = "x86_64")]
fn amx_cpuid() -> bool {
    let leaf7 = std::arch::x86_64::__cpuid_count(7, 0);
    leaf7.edx & (1 << 22) != 0 && leaf7.edx & (1 << 24) != 0
}

#[cfg(not(target_arch = "x86_64"))]
fn amx_cpuid() -> bool {
    false
}

/// `arch_prctl(ARCH_REQ_XCOMP_PERM = 0x1023, XFEATURE_XTILEDATA = 18)`; 0 on success.
#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn request_tile_permission() -> bool {
    const SYS_ARCH_PRCTL: i64 = 158;
    const ARCH_REQ_XCOMP_PERM: i64 = 0x1023;
    const XFEATURE_XTILEDATA: i64 = 18;
    let ret: i64;
    // SAFETY: a plain Linux system call with integer arguments; it only changes
    // which extended state this process may use.
    unsafe {
        std::arch::asm!(
            "syscall",
            inlateout("rax") SYS_ARCH_PRCTL => ret,
            in("rdi") ARCH_REQ_XCOMP_PERM,
            in("rsi") XFEATURE_XTILEDATA,
            lateout("rcx") _,
            lateout("r11") _,
            options(nostack),
        );
    }
    ret == 0
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn request_tile_permission() -> bool {
    false
}

/// The fastest family for `precision`: AMX for bf16 when present, AVX-512
/// when present, AVX2 when present, else portable code.
pub fn best(precision: super::Precision) -> Isa {
    match precision {
        super::Precision::Bf16 if amx_available() => Isa::Amx,
        _ if avx512_available() => Isa::Avx512,
        _ if avx2_available() => Isa::Avx2,
        _ => Isa::Portable,
    }
}

impl Isa {
    /// Whether this family runs here.
    pub fn is_available(self) -> bool {
        match self {
            Isa::Portable => true,
            Isa::Avx2 => avx2_available(),
            Isa::Avx512 => avx512_available(),
            Isa::Amx => amx_available(),
        }
    }

    /// Short name for logs and benchmarks (`portable`, `avx2`, `avx512`, `amx`).
    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
            Isa::Amx => "amx",
        }
    }

    /// Whether this family runs the AVX-512 code outside the matrix
    /// products (the hand-vectorised ops of [`super::simd`]).
    pub fn avx512(self) -> bool {
        matches!(self, Isa::Avx512 | Isa::Amx)
    }
}
