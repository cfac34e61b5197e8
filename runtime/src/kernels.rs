//! Numeric kernels with a fixed evaluation order.
//!
//! Every dot product is computed with 8 independent lane accumulators
//! (`acc[l] += w[i + l] * x[i + l]` over chunks of 8, then the `k % 8` tail into lanes
//! `0..k % 8`), reduced as `((a0+a4)+(a2+a6)) + ((a1+a5)+(a3+a7))`. The lane structure is
//! explicit in the source, so the compiler may vectorise it (SSE2 on x86_64 baseline, NEON,
//! ...) but cannot change the result: no fast-math, no FMA contraction (Rust never
//! contracts), no `mul_add`. Multi-row variants do exactly the per-row arithmetic of the
//! single-row one, so results do not depend on how rows are grouped.
//!
//! f16 and int8 weights ([`Wt`]) are dequantised 8 at a time inside the same loops, exactly
//! (f16 -> f32 is exact, int8 is `q as f32 * row_scale`), so every weight type runs the f32
//! arithmetic on its dequantised values: same order, same bits as an f32 copy of them.

use crate::error::Error;

const ZERO8: [f32; 8] = [0.0; 8];

#[inline(always)]
fn arr8(s: &[f32]) -> &[f32; 8] {
    // chunks_exact(8) guarantees the length; the fallback is unreachable and optimised out.
    <&[f32; 8]>::try_from(s).unwrap_or(&ZERO8)
}

#[inline(always)]
fn lanes(acc: &mut [f32; 8], w: &[f32; 8], x: &[f32; 8]) {
    for l in 0..8 {
        acc[l] += w[l] * x[l];
    }
}

#[inline(always)]
fn tail(acc: &mut [f32; 8], w: &[f32], x: &[f32]) {
    for ((a, w), x) in acc.iter_mut().zip(w.iter()).zip(x.iter()) {
        *a += *w * *x;
    }
}

#[inline(always)]
fn reduce(a: &[f32; 8]) -> f32 {
    let s0 = a[0] + a[4];
    let s1 = a[1] + a[5];
    let s2 = a[2] + a[6];
    let s3 = a[3] + a[7];
    (s0 + s2) + (s1 + s3)
}

/// Dot product of equal-length slices (extra elements of the longer one are ignored).
#[inline]
pub fn dot(w: &[f32], x: &[f32]) -> f32 {
    dot_g(DF32, w, x)
}

/// Exact conversion of stored weights to f32 (one weight type of [`Wt`]).
pub(crate) trait Deq: Copy {
    type E: Copy;
    fn deq8(self, w: &[Self::E; 8]) -> [f32; 8];
    fn deq1(self, w: Self::E) -> f32;
}

#[derive(Clone, Copy)]
struct DF32;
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
struct DF16;
impl Deq for DF16 {
    type E = u16;
    #[inline(always)]
    fn deq8(self, w: &[u16; 8]) -> [f32; 8] {
        core::array::from_fn(|l| f16_to_f32(w[l]))
    }
    #[inline(always)]
    fn deq1(self, w: u16) -> f32 {
        f16_to_f32(w)
    }
}

/// One row of int8 weights with its scale: `w = q as f32 * scale` (one f32 multiply).
#[derive(Clone, Copy)]
struct DI8(f32);
impl Deq for DI8 {
    type E = i8;
    #[inline(always)]
    fn deq8(self, w: &[i8; 8]) -> [f32; 8] {
        core::array::from_fn(|l| w[l] as f32 * self.0)
    }
    #[inline(always)]
    fn deq1(self, w: i8) -> f32 {
        w as f32 * self.0
    }
}

/// IEEE binary16 bits to f32, exactly (same bits as `half::f16::to_f32`, NaNs quieted; checked
/// for all 65536 inputs in the tests). Kept instead of `half`'s conversion because its
/// branch-free selects let the dequantising loops vectorise: without the F16C/FP16 target
/// features `half` falls back to a branchy scalar path that halves the f16 kernels' speed
/// (`benches/kernels.rs`: 1.5-2.0 vs 0.8-1.4 G MAC/s on x86_64). Subnormals go through an
/// exact int->float conversion and a power-of-two multiply whose operands and result are
/// normal f32 (no denormal-mode dependence).
#[inline(always)]
pub fn f16_to_f32(h: u16) -> f32 {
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

#[inline(always)]
fn arr8g<E>(s: &[E]) -> Option<&[E; 8]> {
    <&[E; 8]>::try_from(s).ok()
}

/// Dequantised tail (fewer than 8 elements) of a row.
#[inline(always)]
fn deq_tail<D: Deq>(d: D, w: &[D::E]) -> ([f32; 8], usize) {
    let mut t = [0.0f32; 8];
    for (o, e) in t.iter_mut().zip(w.iter()) {
        *o = d.deq1(*e);
    }
    (t, w.len().min(8))
}

/// [`dot`] of a stored weight row (dequantised chunk by chunk) with `x`: the arithmetic of
/// `dot(dequantised w, x)`, bit for bit.
#[inline]
fn dot_g<D: Deq>(d: D, w: &[D::E], x: &[f32]) -> f32 {
    let n = w.len().min(x.len());
    let (w, x) = (w.get(..n).unwrap_or(&[]), x.get(..n).unwrap_or(&[]));
    let mut a = [0.0f32; 8];
    let wc = w.chunks_exact(8);
    let xc = x.chunks_exact(8);
    let (wr, xr) = (wc.remainder(), xc.remainder());
    for (w8, x8) in wc.zip(xc) {
        let Some(w8) = arr8g(w8) else { continue };
        lanes(&mut a, &d.deq8(w8), arr8(x8));
    }
    let (t, tn) = deq_tail(d, wr);
    tail(&mut a, t.get(..tn).unwrap_or(&[]), xr);
    reduce(&a)
}

/// Four dot products of one weight row with four input rows (all of length `w.len()`).
#[inline(never)]
fn dot_x4<D: Deq>(d: D, w: &[D::E], x0: &[f32], x1: &[f32], x2: &[f32], x3: &[f32]) -> [f32; 4] {
    let mut a0 = [0.0f32; 8];
    let mut a1 = [0.0f32; 8];
    let mut a2 = [0.0f32; 8];
    let mut a3 = [0.0f32; 8];
    let wc = w.chunks_exact(8);
    let c0 = x0.chunks_exact(8);
    let c1 = x1.chunks_exact(8);
    let c2 = x2.chunks_exact(8);
    let c3 = x3.chunks_exact(8);
    let (wr, r0, r1, r2, r3) = (
        wc.remainder(),
        c0.remainder(),
        c1.remainder(),
        c2.remainder(),
        c3.remainder(),
    );
    for ((((w8, v0), v1), v2), v3) in wc.zip(c0).zip(c1).zip(c2).zip(c3) {
        let Some(w8) = arr8g(w8) else { continue };
        let w8 = d.deq8(w8);
        lanes(&mut a0, &w8, arr8(v0));
        lanes(&mut a1, &w8, arr8(v1));
        lanes(&mut a2, &w8, arr8(v2));
        lanes(&mut a3, &w8, arr8(v3));
    }
    let (t, tn) = deq_tail(d, wr);
    let t = t.get(..tn).unwrap_or(&[]);
    tail(&mut a0, t, r0);
    tail(&mut a1, t, r1);
    tail(&mut a2, t, r2);
    tail(&mut a3, t, r3);
    reduce4(&a0, &a1, &a2, &a3)
}

/// Four dot products of one input row with four weight rows (each with its own
/// dequantiser). Products commute exactly, so each equals `dot_g(d[i], w[i], x)` bit for bit.
#[inline(never)]
fn dot_w4<D: Deq>(x: &[f32], d: [D; 4], w: [&[D::E]; 4]) -> [f32; 4] {
    let mut a0 = [0.0f32; 8];
    let mut a1 = [0.0f32; 8];
    let mut a2 = [0.0f32; 8];
    let mut a3 = [0.0f32; 8];
    let xc = x.chunks_exact(8);
    let c0 = w[0].chunks_exact(8);
    let c1 = w[1].chunks_exact(8);
    let c2 = w[2].chunks_exact(8);
    let c3 = w[3].chunks_exact(8);
    let (xr, r0, r1, r2, r3) = (
        xc.remainder(),
        c0.remainder(),
        c1.remainder(),
        c2.remainder(),
        c3.remainder(),
    );
    for ((((x8, v0), v1), v2), v3) in xc.zip(c0).zip(c1).zip(c2).zip(c3) {
        let x8 = arr8(x8);
        let (Some(v0), Some(v1), Some(v2), Some(v3)) = (arr8g(v0), arr8g(v1), arr8g(v2), arr8g(v3))
        else {
            continue;
        };
        lanes(&mut a0, &d[0].deq8(v0), x8);
        lanes(&mut a1, &d[1].deq8(v1), x8);
        lanes(&mut a2, &d[2].deq8(v2), x8);
        lanes(&mut a3, &d[3].deq8(v3), x8);
    }
    for (a, (dd, r)) in [&mut a0, &mut a1, &mut a2, &mut a3]
        .into_iter()
        .zip(d.into_iter().zip([r0, r1, r2, r3]))
    {
        let (t, tn) = deq_tail(dd, r);
        tail(a, t.get(..tn).unwrap_or(&[]), xr);
    }
    reduce4(&a0, &a1, &a2, &a3)
}

/// [`reduce`] of four accumulators, written lane-parallel (same arithmetic per row).
#[inline(always)]
fn reduce4(a0: &[f32; 8], a1: &[f32; 8], a2: &[f32; 8], a3: &[f32; 8]) -> [f32; 4] {
    let mut s = [[0.0f32; 4]; 4]; // s[i][r] = a_r[i] + a_r[i + 4]
    for i in 0..4 {
        s[i] = [
            a0[i] + a0[i + 4],
            a1[i] + a1[i + 4],
            a2[i] + a2[i + 4],
            a3[i] + a3[i + 4],
        ];
    }
    let mut out = [0.0f32; 4];
    for r in 0..4 {
        out[r] = (s[0][r] + s[2][r]) + (s[1][r] + s[3][r]);
    }
    out
}

/// Strided matrix view description for [`linear_ex`].
#[derive(Clone, Copy, Debug)]
pub struct Layout {
    /// Input rows.
    pub rows: usize,
    /// Inner dimension (input features used).
    pub k: usize,
    /// Output features.
    pub out: usize,
    /// Distance between input rows in `x`.
    pub x_stride: usize,
    /// Distance between weight rows in `w` (PyTorch `[out][in]` layout).
    pub w_stride: usize,
    /// Distance between output rows in `y`.
    pub y_stride: usize,
}

fn need(n_rows: usize, stride: usize, width: usize) -> Result<usize, Error> {
    if n_rows == 0 {
        return Ok(0);
    }
    (n_rows - 1)
        .checked_mul(stride)
        .and_then(|v| v.checked_add(width))
        .ok_or(Error::SizeOverflow)
}

/// A weight matrix as stored in the model file, `[rows][cols]` row-major (PyTorch
/// `[out][in]`), used in place. Every kernel computes exactly what the f32 kernel computes on
/// the dequantised matrix (dequantisation is exact for f16 and one f32 multiply for int8),
/// so a weight type changes the values, never the evaluation order.
/// (Nested so that `Wt` is two words smaller: `Lin` appears ~200 times in `Model`.)
#[derive(Clone, Copy, Debug)]
pub enum Wt<'a> {
    /// Unscaled f32 or f16 values.
    Float(FloatWt<'a>),
    /// Symmetric int8 with one f32 scale per row: `w[o][i] = q[o][i] as f32 * scales[o]`.
    I8 { q: &'a [i8], scales: &'a [f32] },
}

/// The unscaled weight types of [`Wt`].
#[derive(Clone, Copy, Debug)]
pub enum FloatWt<'a> {
    F32(&'a [f32]),
    /// IEEE binary16 bit patterns.
    F16(&'a [u16]),
}

impl<'a> Wt<'a> {
    pub fn f32(w: &'a [f32]) -> Self {
        Wt::Float(FloatWt::F32(w))
    }
    pub fn f16(w: &'a [u16]) -> Self {
        Wt::Float(FloatWt::F16(w))
    }
    /// Stored elements.
    pub fn len(&self) -> usize {
        match self {
            Wt::Float(FloatWt::F32(w)) => w.len(),
            Wt::Float(FloatWt::F16(w)) => w.len(),
            Wt::I8 { q, .. } => q.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Rows `r0..r0 + n` of a matrix with `cols` columns.
    pub fn rows(self, r0: usize, n: usize, cols: usize) -> Result<Wt<'a>, Error> {
        let (a, b) = (mul_c(r0, cols)?, mul_c(r0 + n, cols)?);
        Ok(match self {
            Wt::Float(FloatWt::F32(w)) => Wt::f32(w.get(a..b).ok_or(Error::Internal)?),
            Wt::Float(FloatWt::F16(w)) => Wt::f16(w.get(a..b).ok_or(Error::Internal)?),
            Wt::I8 { q, scales } => Wt::I8 {
                q: q.get(a..b).ok_or(Error::Internal)?,
                scales: scales.get(r0..r0 + n).ok_or(Error::Internal)?,
            },
        })
    }
    /// The view starting `c` columns into every row (for a column block of a wider matrix,
    /// used with the full row stride; `c` must be below the stride). Row scales stay indexed
    /// by row.
    pub fn skip_cols(self, c: usize) -> Result<Wt<'a>, Error> {
        Ok(match self {
            Wt::Float(FloatWt::F32(w)) => Wt::f32(w.get(c..).ok_or(Error::Internal)?),
            Wt::Float(FloatWt::F16(w)) => Wt::f16(w.get(c..).ok_or(Error::Internal)?),
            Wt::I8 { q, scales } => Wt::I8 {
                q: q.get(c..).ok_or(Error::Internal)?,
                scales,
            },
        })
    }
}

fn mul_c(a: usize, b: usize) -> Result<usize, Error> {
    a.checked_mul(b).ok_or(Error::SizeOverflow)
}

/// `y[r][o] = dot(w[o][..k], x[r][..k]) + bias[o]` with arbitrary row strides.
pub fn linear_ex(
    y: &mut [f32],
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    l: Layout,
) -> Result<(), Error> {
    linear_ex_w(y, x, Wt::f32(w), bias, l)
}

/// [`linear_ex`] for any stored weight type (dispatch once per call, not per element).
pub fn linear_ex_w(
    y: &mut [f32],
    x: &[f32],
    w: Wt<'_>,
    bias: Option<&[f32]>,
    l: Layout,
) -> Result<(), Error> {
    match w {
        Wt::Float(FloatWt::F32(w)) => linear_core(y, x, w, |_| Some(DF32), bias, l),
        Wt::Float(FloatWt::F16(w)) => linear_core(y, x, w, |_| Some(DF16), bias, l),
        Wt::I8 { q, scales } => {
            linear_core(y, x, q, |o| scales.get(o).map(|&s| DI8(s)), bias, l)
        }
    }
}

fn linear_core<D: Deq, F: Fn(usize) -> Option<D>>(
    y: &mut [f32],
    x: &[f32],
    w: &[D::E],
    deq: F,
    bias: Option<&[f32]>,
    l: Layout,
) -> Result<(), Error> {
    if l.rows == 0 || l.out == 0 {
        return Ok(());
    }
    if l.k > l.x_stride || l.k > l.w_stride || l.out > l.y_stride {
        return Err(Error::Internal);
    }
    if x.len() < need(l.rows, l.x_stride, l.k)?
        || w.len() < need(l.out, l.w_stride, l.k)?
        || y.len() < need(l.rows, l.y_stride, l.out)?
        || bias.is_some_and(|b| b.len() < l.out)
        || deq(l.out - 1).is_none()
    {
        return Err(Error::Internal);
    }
    let row = |r: usize| -> &[f32] { x.get(r * l.x_stride..r * l.x_stride + l.k).unwrap_or(&[]) };
    let wr = |o: usize| -> Result<(D, &[D::E]), Error> {
        let d = deq(o).ok_or(Error::Internal)?;
        let s = w
            .get(o * l.w_stride..o * l.w_stride + l.k)
            .ok_or(Error::Internal)?;
        Ok((d, s))
    };
    let mut r = 0;
    while r + 4 <= l.rows {
        let (x0, x1, x2, x3) = (row(r), row(r + 1), row(r + 2), row(r + 3));
        for o in 0..l.out {
            let (d, wrow) = wr(o)?;
            let v = dot_x4(d, wrow, x0, x1, x2, x3);
            let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
            for (i, v) in v.iter().enumerate() {
                let dst = y.get_mut((r + i) * l.y_stride + o).ok_or(Error::Internal)?;
                *dst = *v + b;
            }
        }
        r += 4;
    }
    let left = l.rows - r;
    if left > 1 {
        // 2 or 3 rows left: one more 4-row pass (rows repeated), so the weights are streamed
        // once; per-row arithmetic is identical to the single-row path.
        let x0 = row(r);
        let x1 = row(r + 1);
        let x2 = if left > 2 { row(r + 2) } else { x1 };
        for o in 0..l.out {
            let (d, wrow) = wr(o)?;
            let v = dot_x4(d, wrow, x0, x1, x2, x2);
            let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
            for (i, v) in v.iter().enumerate().take(left) {
                let dst = y.get_mut((r + i) * l.y_stride + o).ok_or(Error::Internal)?;
                *dst = *v + b;
            }
        }
    } else if left == 1 {
        let x0 = row(r);
        let yr = y
            .get_mut(r * l.y_stride..r * l.y_stride + l.out)
            .ok_or(Error::Internal)?;
        let mut o = 0;
        // four weight rows per pass over x; each output equals `dot_g(w_o, x)` bit for bit
        while o + 4 <= l.out {
            let (d0, w0) = wr(o)?;
            let (d1, w1) = wr(o + 1)?;
            let (d2, w2) = wr(o + 2)?;
            let (d3, w3) = wr(o + 3)?;
            let v = dot_w4(x0, [d0, d1, d2, d3], [w0, w1, w2, w3]);
            for (i, v) in v.iter().enumerate() {
                let b = bias.and_then(|b| b.get(o + i).copied()).unwrap_or(0.0);
                *yr.get_mut(o + i).ok_or(Error::Internal)? = *v + b;
            }
            o += 4;
        }
        while o < l.out {
            let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
            let (d, wrow) = wr(o)?;
            *yr.get_mut(o).ok_or(Error::Internal)? = dot_g(d, wrow, x0) + b;
            o += 1;
        }
    }
    Ok(())
}

/// Dense `y[rows][out] = x[rows][k] W^T + b` with `W` in PyTorch `[out][k]` layout.
pub fn linear(
    y: &mut [f32],
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    rows: usize,
    k: usize,
    out: usize,
) -> Result<(), Error> {
    linear_w(y, x, Wt::f32(w), bias, rows, k, out)
}

/// [`linear`] for any stored weight type.
pub fn linear_w(
    y: &mut [f32],
    x: &[f32],
    w: Wt<'_>,
    bias: Option<&[f32]>,
    rows: usize,
    k: usize,
    out: usize,
) -> Result<(), Error> {
    linear_ex_w(
        y,
        x,
        w,
        bias,
        Layout {
            rows,
            k,
            out,
            x_stride: k,
            w_stride: k,
            y_stride: out,
        },
    )
}

/// In-place ReLU.
#[inline]
pub fn relu(x: &mut [f32]) {
    for v in x.iter_mut() {
        // branch-free select (vectorises); -0.0 and NaN pass through unchanged
        *v = if *v < 0.0 { 0.0 } else { *v };
    }
}

/// LeakyReLU with negative slope `slope` of one value.
#[inline]
pub fn leaky(v: f32, slope: f32) -> f32 {
    if v < 0.0 {
        v * slope
    } else {
        v
    }
}

/// Sum in 8 lanes, reduced in the fixed tree.
#[inline]
fn lane_sum(x: &[f32]) -> f32 {
    let mut a = [0.0f32; 8];
    let c = x.chunks_exact(8);
    let r = c.remainder();
    for x8 in c {
        let x8 = arr8(x8);
        for l in 0..8 {
            a[l] += x8[l];
        }
    }
    for (a, v) in a.iter_mut().zip(r.iter()) {
        *a += *v;
    }
    reduce(&a)
}

/// Sum of squared deviations from `mean`, in 8 lanes.
#[inline]
fn lane_sq_dev(x: &[f32], mean: f32) -> f32 {
    let mut a = [0.0f32; 8];
    let c = x.chunks_exact(8);
    let r = c.remainder();
    for x8 in c {
        let x8 = arr8(x8);
        for l in 0..8 {
            let d = x8[l] - mean;
            a[l] += d * d;
        }
    }
    for (a, v) in a.iter_mut().zip(r.iter()) {
        let d = *v - mean;
        *a += d * d;
    }
    reduce(&a)
}

/// LayerNorm epsilon used everywhere in StructFormer.
pub const LN_EPS: f32 = 1e-5;

/// In-place LayerNorm of one row: `(x - mean) / sqrt(var + 1e-5) * g + b` (biased variance).
pub fn layer_norm(x: &mut [f32], g: &[f32], b: &[f32]) {
    let n = x.len();
    if n == 0 {
        return;
    }
    let nf = n as f32;
    let mean = lane_sum(x) / nf;
    let var = lane_sq_dev(x, mean) / nf;
    let rstd = 1.0 / libm::sqrtf(var + LN_EPS);
    for ((v, g), b) in x.iter_mut().zip(g.iter()).zip(b.iter()) {
        *v = (*v - mean) * rstd * *g + *b;
    }
}

/// LayerNorm applied to each of `rows` rows of width `width`.
pub fn layer_norm_rows(x: &mut [f32], width: usize, g: &[f32], b: &[f32]) {
    if width == 0 {
        return;
    }
    for row in x.chunks_exact_mut(width) {
        layer_norm(row, g, b);
    }
}

/// In-place softmax (max-subtracted, `libm::expf`, sequential sum).
pub fn softmax(x: &mut [f32]) {
    let mut m = f32::NEG_INFINITY;
    for &v in x.iter() {
        if v > m {
            m = v;
        }
    }
    let mut s = 0.0f32;
    for v in x.iter_mut() {
        *v = libm::expf(*v - m);
        s += *v;
    }
    for v in x.iter_mut() {
        *v /= s;
    }
}

/// `copy_from_slice` that returns `Internal` on a length mismatch instead of panicking (the
/// panic path would pull `core::fmt` into firmware images).
pub trait CopyChecked {
    fn copy_checked(&mut self, src: &[f32]) -> Result<(), Error>;
}

impl CopyChecked for [f32] {
    #[inline]
    fn copy_checked(&mut self, src: &[f32]) -> Result<(), Error> {
        if self.len() != src.len() {
            return Err(Error::Internal);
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

/// `y += a * x` element-wise (separate multiply and add, no FMA).
#[inline]
pub fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (d, v) in y.iter_mut().zip(x.iter()) {
        *d += a * *v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive_lanes(w: &[f32], x: &[f32]) -> f32 {
        let mut a = [0.0f32; 8];
        for i in 0..w.len() {
            a[i % 8] += w[i] * x[i];
        }
        ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]))
    }

    #[test]
    fn grouping_does_not_change_bits() {
        // Deterministic pseudo-random values.
        let mut s = 12345u32;
        let mut rnd = || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / 16777216.0 - 0.5
        };
        for &(rows, k, out) in &[
            (1usize, 3usize, 5usize),
            (5, 13, 7),
            (9, 64, 16),
            (4, 256, 3),
            (6, 20, 9),
            (7, 33, 4),
            (3, 8, 16),
            (2, 1, 1),
            (1, 256, 13),
        ] {
            let x: [f32; 9 * 256] = core::array::from_fn(|_| rnd());
            let w: [f32; 16 * 256] = core::array::from_fn(|_| rnd());
            let b: [f32; 16] = core::array::from_fn(|_| rnd());
            let mut y = [0.0f32; 9 * 16];
            linear(&mut y, &x, &w, Some(&b), rows, k, out).unwrap();
            for r in 0..rows {
                for o in 0..out {
                    let e = naive_lanes(&w[o * k..o * k + k], &x[r * k..r * k + k]) + b[o];
                    assert_eq!(
                        y[r * out + o].to_bits(),
                        e.to_bits(),
                        "rows {rows} k {k} r {r} o {o}"
                    );
                }
            }
        }
    }

    #[test]
    fn layer_norm_basic() {
        let mut x = [1.0f32, 2.0, 3.0, 4.0];
        layer_norm(&mut x, &[1.0; 4], &[0.0; 4]);
        let expect = [-1.3416355, -0.4472118, 0.4472118, 1.3416355];
        for (a, b) in x.iter().zip(expect.iter()) {
            assert!((a - b).abs() < 1e-5, "{a} {b}");
        }
    }

    #[test]
    fn softmax_basic() {
        let mut x = [0.0f32, 1.0, 2.0];
        softmax(&mut x);
        let s: f32 = x.iter().sum();
        assert!((s - 1.0).abs() < 1e-6);
        assert!((x[2] - 0.66524094).abs() < 1e-6);
    }

    #[test]
    fn bad_sizes_are_errors() {
        let mut y = [0.0f32; 4];
        assert_eq!(
            linear(&mut y, &[0.0; 3], &[0.0; 4], None, 2, 2, 2),
            Err(Error::Internal)
        );
    }
}

/// Writes `wt[i][o] = w[o][i]` for a `[out][k]` weight block (rows `w_stride` apart).
pub fn transpose(
    wt: &mut [f32],
    w: &[f32],
    out: usize,
    k: usize,
    w_stride: usize,
) -> Result<(), Error> {
    transpose_w(wt, Wt::f32(w), out, k, w_stride)
}

/// [`transpose`] of any stored weight type, dequantising (exactly as the dot kernels do).
pub fn transpose_w(
    wt: &mut [f32],
    w: Wt<'_>,
    out: usize,
    k: usize,
    w_stride: usize,
) -> Result<(), Error> {
    match w {
        Wt::Float(FloatWt::F32(w)) => transpose_core(wt, w, |_| Some(DF32), out, k, w_stride),
        Wt::Float(FloatWt::F16(w)) => transpose_core(wt, w, |_| Some(DF16), out, k, w_stride),
        Wt::I8 { q, scales } => {
            transpose_core(wt, q, |o| scales.get(o).map(|&s| DI8(s)), out, k, w_stride)
        }
    }
}

fn transpose_core<D: Deq, F: Fn(usize) -> Option<D>>(
    wt: &mut [f32],
    w: &[D::E],
    deq: F,
    out: usize,
    k: usize,
    w_stride: usize,
) -> Result<(), Error> {
    if wt.len() < out * k || (out > 0 && w.len() < need(out, w_stride, k)?) || k > w_stride {
        return Err(Error::Internal);
    }
    for o in 0..out {
        let d = deq(o).ok_or(Error::Internal)?;
        let row = w
            .get(o * w_stride..o * w_stride + k)
            .ok_or(Error::Internal)?;
        for (i, v) in row.iter().enumerate() {
            *wt.get_mut(i * out + o).ok_or(Error::Internal)? = d.deq1(*v);
        }
    }
    Ok(())
}

const ZERO16: [f32; 16] = [0.0; 16];

#[inline(always)]
fn arr16(s: &[f32]) -> &[f32; 16] {
    <&[f32; 16]>::try_from(s).unwrap_or(&ZERO16)
}

/// `y[r][o] = (sum_i x[r][i] * wt[i][o]) + bias[o]` with the transposed weight `wt [k][out]`,
/// summed sequentially over `i` for every output (outer-product form; vectorises over
/// outputs, no horizontal reductions). Every output is computed with the same sequence of
/// operations whatever the grouping of rows and outputs.
pub fn linear_t(
    y: &mut [f32],
    x: &[f32],
    wt: &[f32],
    bias: Option<&[f32]>,
    rows: usize,
    k: usize,
    out: usize,
) -> Result<(), Error> {
    if rows == 0 || out == 0 {
        return Ok(());
    }
    if x.len() < rows * k
        || wt.len() < k * out
        || y.len() < rows * out
        || bias.is_some_and(|b| b.len() < out)
    {
        return Err(Error::Internal);
    }
    let wt = wt.get(..k * out).ok_or(Error::Internal)?;
    let blocks = out / 16;
    let mut r = 0;
    while r < rows {
        let two = r + 1 < rows;
        let x0 = x.get(r * k..r * k + k).ok_or(Error::Internal)?;
        let x1 = if two {
            x.get((r + 1) * k..(r + 2) * k).ok_or(Error::Internal)?
        } else {
            x0
        };
        for ob in 0..blocks {
            let o0 = ob * 16;
            let mut a0 = [0.0f32; 16];
            let mut a1 = [0.0f32; 16];
            for ((wr, &v0), &v1) in wt.chunks_exact(out).zip(x0.iter()).zip(x1.iter()) {
                let w16 = arr16(wr.get(o0..o0 + 16).unwrap_or(&ZERO16));
                for l in 0..16 {
                    a0[l] += v0 * w16[l];
                    a1[l] += v1 * w16[l];
                }
            }
            let b16 = bias.and_then(|b| b.get(o0..o0 + 16));
            let y0 = y
                .get_mut(r * out + o0..r * out + o0 + 16)
                .ok_or(Error::Internal)?;
            for (l, d) in y0.iter_mut().enumerate() {
                *d = a0[l] + b16.map(|b| b[l]).unwrap_or(0.0);
            }
            if two {
                let y1 = y
                    .get_mut((r + 1) * out + o0..(r + 1) * out + o0 + 16)
                    .ok_or(Error::Internal)?;
                for (l, d) in y1.iter_mut().enumerate() {
                    *d = a1[l] + b16.map(|b| b[l]).unwrap_or(0.0);
                }
            }
        }
        // remaining outputs: same per-output arithmetic
        for o in blocks * 16..out {
            for (rr, xr) in [(r, x0), (r + 1, x1)]
                .into_iter()
                .take(if two { 2 } else { 1 })
            {
                let mut acc = 0.0f32;
                for (wr, &v) in wt.chunks_exact(out).zip(xr.iter()) {
                    acc += v * wr.get(o).copied().unwrap_or(0.0);
                }
                let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
                *y.get_mut(rr * out + o).ok_or(Error::Internal)? = acc + b;
            }
        }
        r += 2;
    }
    Ok(())
}

#[cfg(test)]
mod tests_t {
    use super::*;

    #[test]
    fn linear_t_matches_sequential_sum_bits() {
        let mut s = 99u32;
        let mut rnd = || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / 16777216.0 - 0.5
        };
        for &(rows, k, out) in &[
            (1usize, 3usize, 64usize),
            (5, 6, 20),
            (3, 64, 16),
            (4, 13, 35),
        ] {
            let x: [f32; 5 * 64] = core::array::from_fn(|_| rnd());
            let w: [f32; 64 * 64] = core::array::from_fn(|_| rnd());
            let b: [f32; 64] = core::array::from_fn(|_| rnd());
            let mut wt = [0.0f32; 64 * 64];
            transpose(&mut wt, &w, out, k, k).unwrap();
            let mut y = [0.0f32; 5 * 64];
            linear_t(&mut y, &x, &wt, Some(&b), rows, k, out).unwrap();
            for r in 0..rows {
                for o in 0..out {
                    let mut acc = 0.0f32;
                    for i in 0..k {
                        acc += x[r * k + i] * w[o * k + i];
                    }
                    assert_eq!(y[r * out + o].to_bits(), (acc + b[o]).to_bits());
                }
            }
        }
    }
}

#[cfg(test)]
mod tests_quant {
    use super::*;

    #[test]
    fn f16_conversion_matches_half_for_every_pattern() {
        for h in 0..=u16::MAX {
            let want = half::f16::from_bits(h).to_f32();
            let got = f16_to_f32(h);
            assert_eq!(got.to_bits(), want.to_bits(), "{h:#06x}");
        }
    }

    fn rnd_state(seed: u32) -> impl FnMut() -> u32 {
        let mut s = seed;
        move || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            s >> 8
        }
    }

    /// Every weight type gives the f32 kernel's bits on the dequantised matrix, for every
    /// row grouping path (4-row, 2/3-row, 1-row x 4 outputs, 1-row tail) and a column view.
    #[test]
    fn quantised_kernels_equal_f32_on_dequantised_weights() {
        let mut r = rnd_state(99);
        for &(rows, k, out) in &[(1usize, 13usize, 7usize), (5, 64, 9), (7, 33, 4), (3, 8, 16), (1, 256, 13), (6, 20, 5)] {
            let x: [f32; 7 * 256] = core::array::from_fn(|_| r() as f32 / 16777216.0 - 0.5);
            let q: [i8; 16 * 256] = core::array::from_fn(|_| (r() % 255) as i32 as i8 ^ 0x40);
            let h: [u16; 16 * 256] = core::array::from_fn(|_| (r() as u16 & 0x3fff) | 0x2000);
            let scales: [f32; 16] = core::array::from_fn(|_| r() as f32 / 1e9);
            let b: [f32; 16] = core::array::from_fn(|_| r() as f32 / 16777216.0);
            for wt in [Wt::I8 { q: &q, scales: &scales }, Wt::f16(&h)] {
                let mut deq = [0.0f32; 16 * 256];
                for o in 0..out {
                    for i in 0..k {
                        deq[o * k + i] = match wt {
                            Wt::I8 { q, scales } => q[o * k + i] as f32 * scales[o],
                            Wt::Float(FloatWt::F16(h)) => half::f16::from_bits(h[o * k + i]).to_f32(),
                            Wt::Float(FloatWt::F32(w)) => w[o * k + i],
                        };
                    }
                }
                let mut y = [0.0f32; 7 * 16];
                let mut e = [0.0f32; 7 * 16];
                linear_w(&mut y, &x, wt, Some(&b), rows, k, out).unwrap();
                linear(&mut e, &x, &deq, Some(&b), rows, k, out).unwrap();
                assert!(y.iter().zip(&e).all(|(a, b)| a.to_bits() == b.to_bits()), "{rows} {k} {out}");
                let mut t = [0.0f32; 16 * 256];
                let mut te = [0.0f32; 16 * 256];
                transpose_w(&mut t, wt, out, k, k).unwrap();
                transpose(&mut te, &deq, out, k, k).unwrap();
                assert!(t.iter().zip(&te).all(|(a, b)| a.to_bits() == b.to_bits()));
            }
        }
        // a column block of a wider matrix keeps each row's scale
        let q: [i8; 4 * 16] = core::array::from_fn(|i| (i as i8).wrapping_mul(7));
        let s = [0.5f32, 0.25, 2.0, 1.0];
        let x = [1.0f32; 8];
        let mut y = [0.0f32; 4];
        let l = Layout { rows: 1, k: 8, out: 4, x_stride: 8, w_stride: 16, y_stride: 4 };
        let w = Wt::I8 { q: &q, scales: &s }.skip_cols(8).unwrap();
        linear_ex_w(&mut y, &x, w, None, l).unwrap();
        for o in 0..4 {
            let want: f32 = (0..8).map(|i| q[o * 16 + 8 + i] as f32 * s[o]).sum();
            assert_eq!(y[o], want);
        }
        // missing scales are an error, not a panic
        assert_eq!(
            linear_w(&mut y, &x, Wt::I8 { q: &q, scales: &s[..2] }, None, 1, 8, 4),
            Err(Error::Internal)
        );
    }
}
