//! aarch64 NEON versions of the f32 and int8 dot kernels (NEON is part of the aarch64
//! baseline, so no detection). f16 stays portable: the `float16x4_t` conversion intrinsics
//! need Rust's unstable `f16`.
//!
//! Float: the 8 lane accumulators of `lanes.rs` are two 4-lane registers (lanes 0-3, 4-7),
//! updated with a separate multiply and add (`fmul`, `fadd`; no `fmla`), so every lane sees
//! the portable path's operations in order; tails and the reduction tree are the portable
//! scalar code on the stored lanes. Int8: `smull` (i8 x i8 -> i16, exact) then `sadalp`
//! (pairwise add into i32 lanes): exact integer sums. Where the CPU has the dot-product
//! extension (FEAT_DotProd, Armv8.2 and later; detected at run time on Linux), `sdot` adds four
//! i8 x i8 products into each i32 lane in one instruction: the same exact sums. Its intrinsic
//! `vdotq_s32` is unstable in Rust, so it is one line of inline assembly.

#![allow(unsafe_code)]

use core::arch::aarch64::*;

use super::int8::{dot_i8, DotI8};
use super::lanes::{reduce, reduce4, tail};
use super::linear::Kern;
use super::*;

/// NEON is always present on aarch64 (the target's baseline features include it).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Neon(());

impl Neon {
    pub(crate) fn new() -> Self {
        Neon(())
    }
}

#[target_feature(enable = "neon")]
#[inline]
fn ld(p: &[f32; 8]) -> (float32x4_t, float32x4_t) {
    // SAFETY: `p` is 8 readable f32 (two 4-lane loads at offsets 0 and 4).
    unsafe { (vld1q_f32(p.as_ptr()), vld1q_f32(p.as_ptr().add(4))) }
}

#[derive(Clone, Copy)]
struct Acc(float32x4_t, float32x4_t);

impl Acc {
    #[target_feature(enable = "neon")]
    #[inline]
    fn zero() -> Self {
        Acc(vdupq_n_f32(0.0), vdupq_n_f32(0.0))
    }
    /// `acc[l] += w[l] * x[l]` for the 8 lanes.
    #[target_feature(enable = "neon")]
    #[inline]
    fn step(&mut self, w: (float32x4_t, float32x4_t), x: (float32x4_t, float32x4_t)) {
        self.0 = vaddq_f32(self.0, vmulq_f32(w.0, x.0));
        self.1 = vaddq_f32(self.1, vmulq_f32(w.1, x.1));
    }
    #[target_feature(enable = "neon")]
    #[inline]
    fn lanes(self) -> [f32; 8] {
        let mut a = [0.0f32; 8];
        // SAFETY: `a` is 8 writable f32.
        unsafe {
            vst1q_f32(a.as_mut_ptr(), self.0);
            vst1q_f32(a.as_mut_ptr().add(4), self.1);
        }
        a
    }
}

#[target_feature(enable = "neon")]
fn f_one(w: &[f32], x: &[f32]) -> f32 {
    let n = w.len().min(x.len());
    let (w, x) = (w.get(..n).unwrap_or(&[]), x.get(..n).unwrap_or(&[]));
    let ((wc, wr), (xc, xr)) = (w.as_chunks::<8>(), x.as_chunks::<8>());
    let mut a = Acc::zero();
    for (w8, x8) in wc.iter().zip(xc) {
        a.step(ld(w8), ld(x8));
    }
    let mut a = a.lanes();
    tail(&mut a, wr, xr);
    reduce(&a)
}

#[target_feature(enable = "neon")]
fn f_x4(w: &[f32], x: [&[f32]; 4]) -> [f32; 4] {
    let (wc, wr) = w.as_chunks::<8>();
    let c = x.map(|r| r.as_chunks::<8>());
    let mut a = [Acc::zero(); 4];
    for ((((w8, v0), v1), v2), v3) in wc.iter().zip(c[0].0).zip(c[1].0).zip(c[2].0).zip(c[3].0) {
        let w8 = ld(w8);
        a[0].step(w8, ld(v0));
        a[1].step(w8, ld(v1));
        a[2].step(w8, ld(v2));
        a[3].step(w8, ld(v3));
    }
    let mut s = [a[0].lanes(), a[1].lanes(), a[2].lanes(), a[3].lanes()];
    for (s, c) in s.iter_mut().zip(c) {
        tail(s, wr, c.1);
    }
    reduce4(&s[0], &s[1], &s[2], &s[3])
}

#[target_feature(enable = "neon")]
fn f_w4(x: &[f32], w: [&[f32]; 4]) -> [f32; 4] {
    let (xc, xr) = x.as_chunks::<8>();
    let c = w.map(|r| r.as_chunks::<8>());
    let mut a = [Acc::zero(); 4];
    for ((((x8, v0), v1), v2), v3) in xc.iter().zip(c[0].0).zip(c[1].0).zip(c[2].0).zip(c[3].0) {
        let x8 = ld(x8);
        a[0].step(ld(v0), x8);
        a[1].step(ld(v1), x8);
        a[2].step(ld(v2), x8);
        a[3].step(ld(v3), x8);
    }
    let mut s = [a[0].lanes(), a[1].lanes(), a[2].lanes(), a[3].lanes()];
    for (s, c) in s.iter_mut().zip(c) {
        tail(s, c.1, xr);
    }
    reduce4(&s[0], &s[1], &s[2], &s[3])
}

// SAFETY (every `unsafe` call below): NEON is in the aarch64 baseline, so the
// `target_feature(enable = "neon")` functions run on every aarch64 CPU.
impl Kern<DF32> for Neon {
    #[inline]
    fn one(self, _d: DF32, w: &[f32], x: &[f32]) -> f32 {
        unsafe { f_one(w, x) }
    }
    #[inline]
    fn x4(self, _d: DF32, w: &[f32], x: [&[f32]; 4]) -> [f32; 4] {
        unsafe { f_x4(w, x) }
    }
    #[inline]
    fn w4(self, x: &[f32], _d: [DF32; 4], w: [&[f32]; 4]) -> [f32; 4] {
        unsafe { f_w4(x, w) }
    }
}

#[target_feature(enable = "neon")]
#[inline]
fn ld16(p: &[i8; 16]) -> int8x16_t {
    // SAFETY: `p` is 16 readable bytes.
    unsafe { vld1q_s8(p.as_ptr()) }
}

/// `acc += w * x` for 16 bytes: exact i16 products, pair-summed into the 4 i32 lanes.
#[target_feature(enable = "neon")]
#[inline]
fn mac16(acc: int32x4_t, w: int8x16_t, x: int8x16_t) -> int32x4_t {
    let lo = vmull_s8(vget_low_s8(w), vget_low_s8(x));
    let hi = vmull_high_s8(w, x);
    vpadalq_s16(vpadalq_s16(acc, lo), hi)
}

/// One row with four others, written once for both multiply-accumulates (`mac16`, `sdot16`);
/// the closure carries its caller's target features.
#[target_feature(enable = "neon")]
#[inline]
fn dot4_by(
    mac: impl Fn(int32x4_t, int8x16_t, int8x16_t) -> int32x4_t,
    w: &[i8],
    x: [&[i8]; 4],
) -> [i32; 4] {
    let n = w.len();
    let (Some(x0), Some(x1), Some(x2), Some(x3)) =
        (x[0].get(..n), x[1].get(..n), x[2].get(..n), x[3].get(..n))
    else {
        return [0; 4]; // callers pass rows of w's length
    };
    let (wc, wr) = w.as_chunks::<16>();
    let c = [x0, x1, x2, x3].map(|r| r.as_chunks::<16>());
    let mut a = [vdupq_n_s32(0); 4];
    for ((((w16, v0), v1), v2), v3) in wc.iter().zip(c[0].0).zip(c[1].0).zip(c[2].0).zip(c[3].0) {
        let w16 = ld16(w16);
        a[0] = mac(a[0], w16, ld16(v0));
        a[1] = mac(a[1], w16, ld16(v1));
        a[2] = mac(a[2], w16, ld16(v2));
        a[3] = mac(a[3], w16, ld16(v3));
    }
    core::array::from_fn(|i| vaddvq_s32(a[i]).wrapping_add(dot_i8(wr, c[i].1)))
}

#[target_feature(enable = "neon")]
fn i_dot4(w: &[i8], x: [&[i8]; 4]) -> [i32; 4] {
    dot4_by(|a, w, x| mac16(a, w, x), w, x)
}

/// Proof that the CPU has the dot-product extension (`sdot`); only [`detect_dotprod`] makes
/// one.
#[derive(Clone, Copy, Debug)]
pub(crate) struct NeonDot(());

/// `Some` where the CPU has FEAT_DotProd: Linux's `AT_HWCAP` bit `HWCAP_ASIMDDP`, read once
/// and cached. Elsewhere (bare metal, other systems) `None`: the `smull` path.
pub(crate) fn detect_dotprod() -> Option<NeonDot> {
    use core::sync::atomic::{AtomicU8, Ordering::Relaxed};
    static HAS: AtomicU8 = AtomicU8::new(0); // 0 unknown, 1 no, 2 yes
    let v = match HAS.load(Relaxed) {
        0 => {
            let v = if hwcap_asimddp() { 2 } else { 1 };
            HAS.store(v, Relaxed);
            v
        }
        v => v,
    };
    (v == 2).then_some(NeonDot(()))
}

#[cfg(any(target_os = "linux", target_os = "android"))]
fn hwcap_asimddp() -> bool {
    const AT_HWCAP: core::ffi::c_ulong = 16;
    const HWCAP_ASIMDDP: core::ffi::c_ulong = 1 << 20;
    extern "C" {
        fn getauxval(kind: core::ffi::c_ulong) -> core::ffi::c_ulong;
    }
    // SAFETY: libc's `getauxval` only reads the process's auxiliary vector.
    unsafe { getauxval(AT_HWCAP) & HWCAP_ASIMDDP != 0 }
}

#[cfg(not(any(target_os = "linux", target_os = "android")))]
fn hwcap_asimddp() -> bool {
    false
}

/// `acc[l] += w[4l..4l+4] . x[4l..4l+4]` for the 4 i32 lanes (exact).
#[target_feature(enable = "neon,dotprod")]
#[inline]
fn sdot16(acc: int32x4_t, w: int8x16_t, x: int8x16_t) -> int32x4_t {
    let mut a = acc;
    // SAFETY: one register-only instruction of FEAT_DotProd, which this function's target
    // features require (callers hold a `NeonDot`).
    unsafe {
        core::arch::asm!(
            "sdot {a:v}.4s, {w:v}.16b, {x:v}.16b",
            a = inout(vreg) a,
            w = in(vreg) w,
            x = in(vreg) x,
            options(pure, nomem, nostack, preserves_flags),
        );
    }
    a
}

#[target_feature(enable = "neon,dotprod")]
fn d_dot4(w: &[i8], x: [&[i8]; 4]) -> [i32; 4] {
    dot4_by(|a, w, x| sdot16(a, w, x), w, x)
}

impl DotI8 for NeonDot {
    #[inline]
    fn dot4(self, w: &[i8], x: [&[i8]; 4]) -> [i32; 4] {
        // SAFETY: a `NeonDot` exists only where the CPU has NEON and FEAT_DotProd.
        unsafe { d_dot4(w, x) }
    }
}

impl DotI8 for Neon {
    #[inline]
    fn dot4(self, w: &[i8], x: [&[i8]; 4]) -> [i32; 4] {
        // SAFETY: NEON is in the aarch64 baseline.
        unsafe { i_dot4(w, x) }
    }
}
