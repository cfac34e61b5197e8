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

/// `rint(v).clamp(-127, 127) as i8` (round to nearest, ties to even) for `|v| <= 128` (here `|v| <= 127` up to rounding): the
/// sum `v + 1.5 * 2^23` lies in `[2^23, 2^24)`, where f32 steps by 1, so its bits are those
/// of `1.5 * 2^23` plus the rounded integer; read in integers, it vectorises without the
/// float-to-int cast's saturation code.
#[inline(always)]
fn rint_i8(v: f32) -> i8 {
    const M: f32 = 12_582_912.0; // 1.5 * 2^23
    let k = (v + M).to_bits() as i32 - M.to_bits() as i32;
    k.clamp(-127, 127) as i8
}

/// Below this `max|x|` a block quantises to zeros with scale 0 (so `127 / max|x|` is always
/// finite: values this small contribute nothing an f32 result could hold next to normal ones).
pub(crate) const TINY_BLOCK: f32 = f32::from_bits(0x0380_0000); // 2^-120

/// Quantises `x` (at most [`QB`] values) into `q[..x.len()]` as `rint(x * (127 / max|x|))`;
/// returns the scale `max|x| / 127` (0 for a block whose `max|x|` is below [`TINY_BLOCK`],
/// zero among them, whose values quantise to 0).
///
/// Inlined on vector units, so that it is compiled for the SIMD driver's target features;
/// the Cortex-M driver keeps it a call (smaller, and fewer instructions there).
#[cfg_attr(not(target_arch = "arm"), inline(always))]
pub(super) fn quantise(q: &mut [i8], x: &[f32]) -> f32 {
    let m = max_abs(x);
    // written negated so that a NaN maximum takes this branch too
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(m >= TINY_BLOCK) {
        q.iter_mut().for_each(|v| *v = 0);
        return 0.0;
    }
    let inv = 127.0 / m;
    for (d, &v) in q.iter_mut().zip(x) {
        *d = rint_i8(v * inv);
    }
    m / 127.0
}

/// `max(0, max |x[i]|)` over the values that are not NaN (`a > m` never takes a NaN). On
/// vector units in 8 lanes, then the lanes: the maximum is exact and order-free, so the lanes
/// give the plain loop's value, and the lane loop vectorises where the plain one (a float
/// reduction) cannot. On 32-bit Arm (scalar FPU) the plain loop, which needs fewer registers.
#[inline(always)]
fn max_abs(x: &[f32]) -> f32 {
    let pick = |m: f32, a: f32| if a > m { a } else { m };
    let mut m = 0.0f32;
    #[cfg(not(target_arch = "arm"))]
    let x = {
        let (c8, rest) = x.as_chunks::<8>();
        let mut l = [0.0f32; 8];
        for c in c8 {
            for (m, &v) in l.iter_mut().zip(c) {
                *m = pick(*m, v.abs());
            }
        }
        m = l.iter().fold(m, |m, &a| pick(m, a));
        rest
    };
    for &v in x {
        m = pick(m, v.abs());
    }
    m
}

/// Exact `Σ w[i] * x[i]` over the common length (portable; the reference for every SIMD path).
#[cfg_attr(feature = "armv7em", allow(dead_code))] // the DSP driver has its own loop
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
    /// [`linear_i8`] on these kernels (a SIMD path may compile the whole driver for its
    /// target features, so that its kernels inline into it).
    #[inline]
    fn linear(
        self,
        y: &mut [f32],
        x: &[f32],
        q: &[i8],
        scales: &[f32],
        bias: Option<&[f32]>,
        l: Layout,
    ) -> Result<(), KernelError> {
        linear_i8(self, y, x, q, scales, bias, l)
    }
    /// The outputs of input rows `r..r + g` for one chunk (columns `c0..c0 + n`, quantised in
    /// `xq` with block scales `sx`): four outputs at a time take the block sums of each row
    /// with their four weight rows ([`DotI8::tile`]), the running sums `t` kept in `y` across
    /// chunks. A SIMD path may replace the loop with its own, computing the same values.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn outputs(
        self,
        y: &mut [f32],
        q: &[i8],
        xq: &[[i8; CH]; 4],
        sx: &[[f32; NB]; 4],
        g: usize,
        n: usize,
        c0: usize,
        r: usize,
        l: &Layout,
    ) -> Result<(), KernelError> {
        let mut o = 0;
        while o < l.out {
            let m = (l.out - o).min(4);
            // a last group of fewer than 4 outputs repeats its last row (results unused)
            let mut w: [&[i8]; 4] = [&[]; 4];
            for (j, wj) in w.iter_mut().enumerate() {
                let s = (o + j.min(m - 1)) * l.w_stride + c0;
                *wj = q.get(s..s + n).ok_or(KernelError::Internal)?;
            }
            // t = Σ_b acc_b * sx_b, blocks in column order, continued across chunks
            let mut t = [[0.0f32; 4]; 4];
            if c0 > 0 {
                for (i, ti) in t.iter_mut().enumerate().take(g) {
                    let d0 = (r + i) * l.y_stride + o;
                    let d = y.get(d0..d0 + m).ok_or(KernelError::Internal)?;
                    copy4(ti, d);
                }
            }
            let xs: [&[i8]; 4] = core::array::from_fn(|i| xq[i].get(..n).unwrap_or(&[]));
            self.tile(w, xs, g, sx, &mut t, c0 == 0);
            for (i, ti) in t.iter().enumerate().take(g) {
                let d0 = (r + i) * l.y_stride + o;
                let d = y.get_mut(d0..d0 + m).ok_or(KernelError::Internal)?;
                copy4(d, ti);
            }
            o += 4;
        }
        Ok(())
    }
    /// One row with four others: `[w . x[0], w . x[1], w . x[2], w . x[3]]` over `w.len()`.
    fn dot4(self, w: &[i8], x: [&[i8]; 4]) -> [i32; 4];
    /// The sums of every [`QB`]-column block of one quantised input row `x` (at most [`CH`]
    /// columns) with four weight rows: `acc[b][j] = Σ_{i in block b} w[j][i] * x[i]`. The
    /// input's block is loaded once for the four rows (a dot product is symmetric, so this
    /// is [`DotI8::dot4`] with the input row first).
    #[inline]
    fn quad(self, w: [&[i8]; 4], x: &[i8], acc: &mut [[i32; 4]; NB]) {
        // index loops, not `chunks(QB)`: its zip's size_hint divides at run time, and the
        // division's panic path must not reach firmware and C ABI builds
        for (b, a) in acc.iter_mut().enumerate() {
            let (c0, c1) = (b * QB, (b * QB + QB).min(x.len()));
            let Some(xb) = x.get(c0..c1).filter(|_| c0 < c1) else {
                break;
            };
            let wb: [&[i8]; 4] = core::array::from_fn(|j| w[j].get(c0..c1).unwrap_or(&[]));
            *a = self.dot4(xb, wb);
        }
    }
    /// The epilogue's running sums for up to four quantised input rows `x[..g]` (their block
    /// scales `sx`) and four weight rows, over one chunk: with `acc` the block sums of
    /// [`DotI8::quad`], `t[i][j] = acc[0][j] * sx[i][0]` (or `t[i][j] + acc[0][j] * sx[i][0]`
    /// when the rows continue an earlier chunk, `first == false`), then
    /// `t[i][j] = t[i][j] + acc[b][j] * sx[i][b]` for each further block in order: each
    /// product and sum one f32 rounding.
    #[inline]
    fn tile(
        self,
        w: [&[i8]; 4],
        x: [&[i8]; 4],
        g: usize,
        sx: &[[f32; NB]; 4],
        t: &mut [[f32; 4]; 4],
        first: bool,
    ) {
        for ((xi, sxi), ti) in x.iter().zip(sx).zip(t.iter_mut()).take(g) {
            let mut acc = [[0i32; 4]; NB];
            self.quad(w, xi, &mut acc);
            let nb = xi.len().div_ceil(QB);
            for (b, (a, &s)) in acc.iter().zip(sxi.iter()).take(nb).enumerate() {
                for (tj, &aj) in ti.iter_mut().zip(a.iter()) {
                    let v = aj as f32 * s;
                    *tj = if first && b == 0 { v } else { *tj + v };
                }
            }
        }
    }
}

#[derive(Clone, Copy)]
pub(super) struct PortableI8;
impl DotI8 for PortableI8 {
    #[inline]
    fn dot4(self, w: &[i8], x: [&[i8]; 4]) -> [i32; 4] {
        let n = w.len();
        let (Some(x0), Some(x1), Some(x2), Some(x3)) =
            (x[0].get(..n), x[1].get(..n), x[2].get(..n), x[3].get(..n))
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

/// [`linear_ex_w`] for `Wt::I8` (validation as in the float kernel). Up to 4 input rows are
/// quantised at a time (a chunk of [`CH`] columns each); then four outputs at a time take the
/// block sums of each row with their four weight rows ([`DotI8::quad`]) and run the epilogue
/// for those four outputs together.
#[inline(always)]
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
                    let (Some(qb), Some(xb)) = (xq[i].get_mut(b0..b1), xr.get(b0..b1)) else {
                        break;
                    };
                    *sb = quantise(qb, xb);
                }
            }
            kern.outputs(y, q, &xq, &sx, g, n, c0, r, &l)?;
            c0 += CH;
        }
        scale_rows(y, &l, r..r + g, scales, bias)?;
        r += g;
    }
    Ok(())
}

/// `dst[..] = src[..]` over the shorter length (at most 4): a fixed 4-float move in the
/// common case, so the driver's output loop makes no library call per group of outputs.
#[inline(always)]
fn copy4(dst: &mut [f32], src: &[f32]) {
    match (
        <&mut [f32; 4]>::try_from(&mut *dst),
        <&[f32; 4]>::try_from(src),
    ) {
        (Ok(d), Ok(s)) => *d = *s,
        _ => {
            for (d, s) in dst.iter_mut().zip(src) {
                *d = *s;
            }
        }
    }
}

/// The epilogue's last step for the finished rows `rows` of `y`: `y = t * sw[o] + bias[o]`
/// (the running sums `t` already in `y`). Shared by every int8 driver, so they round alike.
/// Inlined on vector units, so that it vectorises with the SIMD driver's target features.
#[cfg_attr(not(target_arch = "arm"), inline(always))]
pub(super) fn scale_rows(
    y: &mut [f32],
    l: &Layout,
    rows: core::ops::Range<usize>,
    scales: &[f32],
    bias: Option<&[f32]>,
) -> Result<(), KernelError> {
    let sw = scales.get(..l.out).ok_or(KernelError::Internal)?;
    let b = match bias {
        Some(b) => Some(b.get(..l.out).ok_or(KernelError::Internal)?),
        None => None,
    };
    for r in rows {
        let yr = y
            .get_mut(r * l.y_stride..r * l.y_stride + l.out)
            .ok_or(KernelError::Internal)?;
        // slices of one length, no per-element lookups, so both loops vectorise; without a
        // bias the `+ 0.0` stays (it turns a `-0.0` product into `+0.0`, as with a zero bias)
        match b {
            Some(b) => {
                for ((d, &s), &bo) in yr.iter_mut().zip(sw).zip(b) {
                    *d = *d * s + bo;
                }
            }
            None => {
                for (d, &s) in yr.iter_mut().zip(sw) {
                    *d = *d * s + 0.0;
                }
            }
        }
    }
    Ok(())
}
