//! Exact dequantisation of the stored weight types (f32, f16, int8 with row scales).

#![allow(unused_imports)]
use super::*;
use crate::KernelError;

/// Exact conversion of stored weights to f32 (one weight type of [`Wt`]), in two steps:
/// `deq8`/`deq1` convert the stored elements (f16 -> f32, int8 -> `q as f32`), and `post`
/// applies what is common to the whole row (int8's row scale), once per dot product instead
/// of once per weight: a row's value is `post(dot(deq(w), x))`, and a weight's is
/// `post(deq1(w))`.
pub(crate) trait Deq: Copy {
    type E: Copy;
    fn deq8(self, w: &[Self::E; 8]) -> [f32; 8];
    fn deq1(self, w: Self::E) -> f32;
    /// The row's factor applied to a dot product or a converted weight (identity for
    /// unscaled types: no operation, so their bits are those of plain f32 arithmetic).
    #[inline(always)]
    fn post(self, v: f32) -> f32 {
        v
    }
}

#[derive(Clone, Copy)]
pub(super) struct DF32;
impl Deq for DF32 {
    type E = f32;
    #[inline(always)]
    fn deq8(self, w: &[f32; 8]) -> [f32; 8] {
        *w
    }
    #[inline(always)]
    fn deq1(self, w: f32) -> f32 {
        w
    }
}

#[derive(Clone, Copy)]
pub(super) struct DF16;
impl Deq for DF16 {
    type E = u16;
    #[inline(always)]
    fn deq8(self, w: &[u16; 8]) -> [f32; 8] {
        // written out: `array::from_fn` is not always inlined on thumbv7em
        [
            f16_to_f32(w[0]),
            f16_to_f32(w[1]),
            f16_to_f32(w[2]),
            f16_to_f32(w[3]),
            f16_to_f32(w[4]),
            f16_to_f32(w[5]),
            f16_to_f32(w[6]),
            f16_to_f32(w[7]),
        ]
    }
    #[inline(always)]
    fn deq1(self, w: u16) -> f32 {
        f16_to_f32(w)
    }
}

/// One row of int8 weights with its scale: the lanes sum `q as f32 * x` (exact conversion,
/// one rounding per product as for f32 weights), and the row's dot product is then multiplied
/// by `scale` once; a single weight is `q as f32 * scale`.
#[derive(Clone, Copy)]
pub(super) struct DI8(pub(super) f32);
impl Deq for DI8 {
    type E = i8;
    #[inline(always)]
    fn deq8(self, w: &[i8; 8]) -> [f32; 8] {
        let f = |l: usize| w[l] as f32;
        [f(0), f(1), f(2), f(3), f(4), f(5), f(6), f(7)]
    }
    #[inline(always)]
    fn deq1(self, w: i8) -> f32 {
        w as f32
    }
    #[inline(always)]
    fn post(self, v: f32) -> f32 {
        v * self.0
    }
}

/// IEEE binary16 bits to f32, exactly (same bits as `half::f16::to_f32`, NaNs quieted; checked
/// for all 65536 inputs in the tests). Per target:
/// - hosts with vector units (x86-64, aarch64): [`f16_to_f32_reference`]'s branch-free form.
///   Its selects let the dequantising loops vectorise, where `half` without the F16C/FP16
///   target features falls back to a branchy scalar path that halves the f16 kernels' speed
///   (`benches/kernels.rs`: 1.5-2.0 vs 0.8-1.4 G MAC/s on x86_64);
/// - 32-bit Arm (the Cortex-M firmware): `half`'s branchy form, cheaper than the branch-free
///   one on a core with no vector unit (3% fewer instructions for a whole plan on the
///   Cortex-M7); the firmware checks it against the reference for all 65536 patterns.
#[inline(always)]
pub fn f16_to_f32(h: u16) -> f32 {
    #[cfg(target_arch = "arm")]
    return half::f16::from_bits(h).to_f32();
    #[cfg(not(target_arch = "arm"))]
    f16_to_f32_reference(h)
}

/// The branch-free binary16 -> f32 conversion, on every target (the reference the other
/// forms are checked against). Subnormals go through an exact int->float conversion and a
/// power-of-two multiply whose operands and result are normal f32 (no denormal-mode
/// dependence).
#[inline(always)]
pub fn f16_to_f32_reference(h: u16) -> f32 {
    let a = (h & 0x7fff) as u32;
    let sign = ((h & 0x8000) as u32) << 16;
    let normal = (a << 13) + (112 << 23);
    let sub = (a as f32 * (1.0 / 16_777_216.0)).to_bits();
    let man = (a & 0x3ff) << 13;
    let special = 0x7f80_0000 | man | if man != 0 { 0x0040_0000 } else { 0 };
    let bits = if a < 0x400 {
        sub
    } else if a >= 0x7c00 {
        special
    } else {
        normal
    };
    f32::from_bits(bits | sign)
}
