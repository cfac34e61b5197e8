//! Which kernel implementation a call takes: a SIMD path the CPU has (x86-64 AVX2 + F16C,
//! detected at run time; aarch64 NEON, always present) or the portable one. Every path gives
//! the portable path's bits (tests compare them), so this only changes speed.

use core::sync::atomic::{AtomicBool, Ordering::Relaxed};

static PORTABLE: AtomicBool = AtomicBool::new(false);

/// Forces the portable kernels (`true`) or lets the kernels use the best SIMD path (`false`,
/// the default), for every thread. For tests and benchmarks: results are the same bits.
pub fn force_portable(on: bool) {
    PORTABLE.store(on, Relaxed);
}

/// The path the kernels take now: `"avx2"`, `"neon"`, `"neon+dotprod"` (NEON, and `sdot` for
/// int8) or `"portable"`.
pub fn simd_path() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    if avx2().is_some() {
        return "avx2";
    }
    #[cfg(target_arch = "aarch64")]
    if neon().is_some() {
        return if neon_dot().is_some() {
            "neon+dotprod"
        } else {
            "neon"
        };
    }
    "portable"
}

#[cfg(target_arch = "x86_64")]
#[inline]
pub(super) fn avx2() -> Option<super::x86::Avx2> {
    if PORTABLE.load(Relaxed) {
        None
    } else {
        super::x86::detect()
    }
}

#[cfg(target_arch = "aarch64")]
#[inline]
pub(super) fn neon() -> Option<super::arm::Neon> {
    if PORTABLE.load(Relaxed) {
        None
    } else {
        Some(super::arm::Neon::new())
    }
}

#[cfg(target_arch = "aarch64")]
#[inline]
pub(super) fn neon_dot() -> Option<super::arm::NeonDot> {
    if PORTABLE.load(Relaxed) {
        None
    } else {
        super::arm::detect_dotprod()
    }
}
