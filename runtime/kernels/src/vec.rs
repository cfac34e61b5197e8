//! Element-wise vector helpers and the panic-free slice copy.

#![allow(unused_imports)]
use super::*;
use crate::KernelError;

/// `copy_from_slice` that returns `Internal` on a length mismatch instead of panicking (the
/// panic path would pull `core::fmt` into firmware images).
pub trait CopyChecked {
    fn copy_checked(&mut self, src: &[f32]) -> Result<(), KernelError>;
}

impl CopyChecked for [f32] {
    #[inline]
    fn copy_checked(&mut self, src: &[f32]) -> Result<(), KernelError> {
        if self.len() != src.len() {
            return Err(KernelError::BadLayout);
        }
        self.copy_from_slice(src);
        Ok(())
    }
}

/// `y += x` element-wise.
#[inline]
pub fn add_assign(y: &mut [f32], x: &[f32]) {
    for (a, b) in y.iter_mut().zip(x.iter()) {
        *a += *b;
    }
}

/// `y += a * x` element-wise (separate multiply and add, no FMA), over the common length.
/// Rows of 16 or more take AVX2 where the CPU has it: the same two operations per element.
#[inline]
pub fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if y.len() >= 16 {
        if let Some(t) = simd::avx2() {
            return x86::axpy(t, y, a, x);
        }
    }
    axpy_portable(y, a, x);
}

#[inline(always)]
pub(crate) fn axpy_portable(y: &mut [f32], a: f32, x: &[f32]) {
    for (d, v) in y.iter_mut().zip(x.iter()) {
        *d += a * *v;
    }
}

/// `out[c] = if v > out[c] { v } else { out[c] }` with `v = src[r * width + c]`, for every row
/// `r` of `rows` in order, `c < width` (the running maximum over gathered rows, as the point
/// cloud encoder's grouping takes it over a centre's neighbours). The select is exactly
/// x86's `maxps(v, out)`, so the AVX2 path (a 64-wide row's running maxima in eight registers
/// across all rows) gives the same bits, signed zeros and NaN included. `BadLayout` if a row
/// lies outside `src` (`out` is then unspecified) or `out` is shorter than `width`.
pub fn max_rows(
    out: &mut [f32],
    src: &[f32],
    rows: &[u32],
    width: usize,
) -> Result<(), KernelError> {
    let out = out.get_mut(..width).ok_or(KernelError::BadLayout)?;
    #[cfg(target_arch = "x86_64")]
    if width == 64 {
        if let Some(t) = simd::avx2() {
            return x86::max_rows64(t, out, src, rows);
        }
    }
    for &r in rows {
        let s = r as usize * width;
        let row = src.get(s..s + width).ok_or(KernelError::BadLayout)?;
        for (o, &v) in out.iter_mut().zip(row) {
            *o = if v > *o { v } else { *o };
        }
    }
    Ok(())
}
