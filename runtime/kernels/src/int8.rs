//! `y = x W^T + b` for int8 weights computed in int8: the activations are quantised at run
//! time (symmetric, one scale per row and block of [`QB`] = 64 columns), multiplied with the
//! int8 weights into exact i32 sums, then turned back to f32 in one fixed epilogue.
//!
//! Integer sums are exact, so any SIMD width, lane order or row grouping gives the same i32
//! and, through the fixed epilogue, the same f32 bits. Per output `(r, o)`:
//! `t = Σ_b (acc_b as f32 * sx[r][b])` over the blocks in order, then `y = t * sw[o] + bias[o]`.
//! `|acc_b| <= 128 * 127 * QB < 2^24`, so `acc_b as f32` is exact.
//!
//! The quantised activations live in a fixed stack buffer of 4 rows x [`CH`] = 512 columns
//! (2 KiB + 128 B of scales), so the kernel needs no arena and accepts any `k`: longer rows
//! are done chunk by chunk, the running sum `t` kept in `y`.

#![allow(unused_imports)]
use super::*;
use crate::KernelError;

/// Columns per activation scale. Finer than a row because it measurably helps the trained
/// selection logits (docs/quantization.md: worst 0.047 per row, 0.036 per 64, 0.028 per 32).
pub(crate) const QB: usize = 64;
/// Columns quantised at once (the stack buffer's width), a multiple of [`QB`].
pub(crate) const CH: usize = 512;
/// Scale blocks per chunk.
pub(crate) const NB: usize = CH / QB;

/// Round to nearest, ties to even, for `|v| < 2^22` (exact IEEE adds; vectorises, no libm).
#[inline(always)]
fn rint(v: f32) -> f32 {
    const M: f32 = 12_582_912.0; // 1.5 * 2^23
    (v + M) - M
}

/// Quantises `x` (at most [`QB`] values) into `q[..x.len()]` as `rint(x * (127 / max|x|))`;
/// returns the scale `max|x| / 127` (0 for an all-zero block, whose values quantise to 0).
pub(super) fn quantise(q: &mut [i8], x: &[f32]) -> f32 {
    let mut m = 0.0f32;
    for &v in x {
        let a = v.abs();
        m = if a > m { a } else { m }; // order-free: max is exact
    }
    if m == 0.0 {
        q.iter_mut().for_each(|v| *v = 0);
        return 0.0;
    }
    let inv = 127.0 / m;
    for (d, &v) in q.iter_mut().zip(x) {
        // |v * inv| <= 127 up to rounding; the clamp and the saturating cast keep it in range
        *d = rint(v * inv).clamp(-127.0, 127.0) as i8;
    }
    m / 127.0
}

/// Exact `Σ w[i] * x[i]` over the common length (portable; the reference for every SIMD path).
#[inline]
pub(super) fn dot_i8(w: &[i8], x: &[i8]) -> i32 {
    let mut a = 0i32;
    for (&w, &x) in w.iter().zip(x) {
        a = a.wrapping_add(w as i32 * x as i32);
    }
    a
}

/// Which i8 dot kernels a call uses (portable or a SIMD path with the same results).
pub(super) trait DotI8: Copy {
    fn dot1(self, w: &[i8], x: &[i8]) -> i32;
    /// One weight row with four input rows.
    fn dot4(self, w: &[i8], x: [&[i8]; 4]) -> [i32; 4];
    /// The sums of every [`QB`]-column block of a chunk (`w.len() <= CH`; rows past `g` are
    /// not needed): `acc[b][r] = Σ_{i in block b} w[i] * x[r][i]`.
    #[inline]
    fn blocks(self, w: &[i8], x: [&[i8]; 4], g: usize, acc: &mut [[i32; 4]; NB]) {
        // index loops, not `chunks(QB)`: its zip's size_hint divides at run time, and the
        // division's panic path must not reach firmware and C ABI builds
        for (b, a) in acc.iter_mut().enumerate() {
            let (c0, c1) = (b * QB, (b * QB + QB).min(w.len()));
            let Some(wb) = w.get(c0..c1).filter(|_| c0 < c1) else { break };
            let xb: [&[i8]; 4] = core::array::from_fn(|r| x[r].get(c0..c1).unwrap_or(&[]));
            *a = if g == 1 { [self.dot1(wb, xb[0]), 0, 0, 0] } else { self.dot4(wb, xb) };
        }
    }
}

#[derive(Clone, Copy)]
pub(super) struct PortableI8;
impl DotI8 for PortableI8 {
    #[inline]
    fn dot1(self, w: &[i8], x: &[i8]) -> i32 {
        dot_i8(w, x)
    }
    #[inline]
    fn dot4(self, w: &[i8], x: [&[i8]; 4]) -> [i32; 4] {
        let n = w.len();
        let (Some(x0), Some(x1), Some(x2), Some(x3)) = (x[0].get(..n), x[1].get(..n), x[2].get(..n), x[3].get(..n))
        else {
            return [0; 4]; // callers pass rows of w's length
        };
        let mut a = [0i32; 4];
        for ((((&w, &v0), &v1), &v2), &v3) in w.iter().zip(x0).zip(x1).zip(x2).zip(x3) {
            let w = w as i32;
            a[0] = a[0].wrapping_add(w * v0 as i32);
            a[1] = a[1].wrapping_add(w * v1 as i32);
            a[2] = a[2].wrapping_add(w * v2 as i32);
            a[3] = a[3].wrapping_add(w * v3 as i32);
        }
        a
    }
}

/// [`linear_ex_w`] for `Wt::I8` (validation as in the float kernel).
pub(super) fn linear_i8<K: DotI8>(
    kern: K,
    y: &mut [f32],
    x: &[f32],
    q: &[i8],
    scales: &[f32],
    bias: Option<&[f32]>,
    l: Layout,
) -> Result<(), KernelError> {
    if !check_layout(&l, x.len(), q.len(), y.len(), bias)? {
        return Ok(());
    }
    if scales.len() < l.out {
        return Err(KernelError::BadLayout);
    }
    // past the checks above, every index below is in range: `Internal` marks the unreachable
    let mut xq = [[0i8; CH]; 4];
    let mut sx = [[0.0f32; NB]; 4];
    let mut acc = [[0i32; 4]; NB];
    let mut r = 0;
    while r < l.rows {
        let g = (l.rows - r).min(4);
        let mut c0 = 0;
        while c0 < l.k || (c0 == 0 && l.k == 0) {
            let n = (l.k - c0).min(CH);
            for i in 0..g {
                let s = (r + i) * l.x_stride + c0;
                let xr = x.get(s..s + n).ok_or(KernelError::Internal)?;
                for (b, sb) in sx[i].iter_mut().enumerate().take(n.div_ceil(QB)) {
                    let (b0, b1) = (b * QB, (b * QB + QB).min(n));
                    let (Some(qb), Some(xb)) = (xq[i].get_mut(b0..b1), xr.get(b0..b1)) else { break };
                    *sb = quantise(qb, xb);
                }
            }
            let xs: [&[i8]; 4] = core::array::from_fn(|i| xq[i].get(..n).unwrap_or(&[]));
            let nb = n.div_ceil(QB);
            for o in 0..l.out {
                let s = o * l.w_stride + c0;
                let w = q.get(s..s + n).ok_or(KernelError::Internal)?;
                kern.blocks(w, xs, g, &mut acc);
                for i in 0..g {
                    let d = y.get_mut((r + i) * l.y_stride + o).ok_or(KernelError::Internal)?;
                    // t = Σ_b acc_b * sx_b, blocks in column order
                    let mut t = if c0 == 0 { 0.0 } else { *d };
                    for (b, a) in acc.iter().enumerate().take(nb) {
                        let v = a[i] as f32 * sx[i][b];
                        t = if c0 == 0 && b == 0 { v } else { t + v };
                    }
                    *d = t;
                }
            }
            c0 += CH;
        }
        for i in 0..g {
            let yr = y
                .get_mut((r + i) * l.y_stride..(r + i) * l.y_stride + l.out)
                .ok_or(KernelError::Internal)?;
            for (o, d) in yr.iter_mut().enumerate() {
                let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
                *d = *d * scales.get(o).copied().unwrap_or(0.0) + b;
            }
        }
        r += g;
    }
    Ok(())
}
