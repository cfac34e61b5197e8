//! `y = x W^T + b` over stored weight matrices ([`Wt`]), with strided layouts.

#![allow(unused_imports)]
use super::*;
use crate::KernelError;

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

pub(super) fn need(n_rows: usize, stride: usize, width: usize) -> Result<usize, KernelError> {
    if n_rows == 0 {
        return Ok(0);
    }
    (n_rows - 1)
        .checked_mul(stride)
        .and_then(|v| v.checked_add(width))
        .ok_or(KernelError::SizeOverflow)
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
    /// Symmetric int8 with one f32 scale per row: `w[o][i] = q[o][i] as f32 * scales[o]`,
    /// computed in int8: activations quantised at run time, exact i32 sums (`int8.rs`).
    I8 { q: &'a [i8], scales: &'a [f32] },
    /// The same stored int8 weights, dequantised into the f32 kernel (f32 activations). The
    /// runtime computes every int8 matrix in int8; this form remains for the kernel
    /// benchmarks and tests that compare the two.
    I8F32 { q: &'a [i8], scales: &'a [f32] },
}

/// The unscaled weight types of [`Wt`].
#[derive(Clone, Copy, Debug)]
pub enum FloatWt<'a> {
    F32(&'a [f32]),
    /// IEEE binary16 bit patterns.
    F16(&'a [u16]),
}

impl<'a> Wt<'a> {
    #[inline]
    pub fn f32(w: &'a [f32]) -> Self {
        Wt::Float(FloatWt::F32(w))
    }
    #[inline]
    pub fn f16(w: &'a [u16]) -> Self {
        Wt::Float(FloatWt::F16(w))
    }
    /// Stored elements.
    #[inline]
    pub fn len(&self) -> usize {
        match self {
            Wt::Float(FloatWt::F32(w)) => w.len(),
            Wt::Float(FloatWt::F16(w)) => w.len(),
            Wt::I8 { q, .. } | Wt::I8F32 { q, .. } => q.len(),
        }
    }
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Rows `r0..r0 + n` of a matrix with `cols` columns.
    #[inline]
    pub fn rows(self, r0: usize, n: usize, cols: usize) -> Result<Wt<'a>, KernelError> {
        let (a, b) = (mul_c(r0, cols)?, mul_c(r0 + n, cols)?);
        Ok(match self {
            Wt::Float(FloatWt::F32(w)) => Wt::f32(w.get(a..b).ok_or(KernelError::BadLayout)?),
            Wt::Float(FloatWt::F16(w)) => Wt::f16(w.get(a..b).ok_or(KernelError::BadLayout)?),
            Wt::I8 { q, scales } => Wt::I8 {
                q: q.get(a..b).ok_or(KernelError::BadLayout)?,
                scales: scales.get(r0..r0 + n).ok_or(KernelError::BadLayout)?,
            },
            Wt::I8F32 { q, scales } => Wt::I8F32 {
                q: q.get(a..b).ok_or(KernelError::BadLayout)?,
                scales: scales.get(r0..r0 + n).ok_or(KernelError::BadLayout)?,
            },
        })
    }
    /// The view starting `c` columns into every row (for a column block of a wider matrix,
    /// used with the full row stride; `c` must be below the stride). Row scales stay indexed
    /// by row.
    #[inline]
    pub fn skip_cols(self, c: usize) -> Result<Wt<'a>, KernelError> {
        Ok(match self {
            Wt::Float(FloatWt::F32(w)) => Wt::f32(w.get(c..).ok_or(KernelError::BadLayout)?),
            Wt::Float(FloatWt::F16(w)) => Wt::f16(w.get(c..).ok_or(KernelError::BadLayout)?),
            Wt::I8 { q, scales } => Wt::I8 {
                q: q.get(c..).ok_or(KernelError::BadLayout)?,
                scales,
            },
            Wt::I8F32 { q, scales } => Wt::I8F32 {
                q: q.get(c..).ok_or(KernelError::BadLayout)?,
                scales,
            },
        })
    }
}

pub(super) fn mul_c(a: usize, b: usize) -> Result<usize, KernelError> {
    a.checked_mul(b).ok_or(KernelError::SizeOverflow)
}

/// `y[r][o] = dot(w[o][..k], x[r][..k]) + bias[o]` with arbitrary row strides.
#[inline]
pub fn linear_ex(
    y: &mut [f32],
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    l: Layout,
) -> Result<(), KernelError> {
    linear_ex_w(y, x, Wt::f32(w), bias, l)
}

/// [`linear_ex`] for any stored weight type (dispatch once per call, not per element).
/// Float weights run the f32 arithmetic on the exactly dequantised values; int8 weights run
/// in int8 with run-time quantised activations (`int8.rs`). The SIMD path, where the CPU has
/// one, gives the portable path's bits ([`simd_path`]).
#[inline]
pub fn linear_ex_w(
    y: &mut [f32],
    x: &[f32],
    w: Wt<'_>,
    bias: Option<&[f32]>,
    l: Layout,
) -> Result<(), KernelError> {
    #[cfg(target_arch = "x86_64")]
    if let Some(t) = simd::avx2() {
        return PerType {
            f32: t,
            f16: t,
            i8: t,
            i8f32: t,
        }
        .linear(y, x, w, bias, l);
    }
    // NEON has no f16 kernel of its own, and dequantised int8 goes through the f32 lanes
    #[cfg(target_arch = "aarch64")]
    if let Some(t) = simd::neon() {
        if let Some(d) = simd::neon_dot() {
            return PerType {
                f32: t,
                f16: Portable,
                i8: d,
                i8f32: Portable,
            }
            .linear(y, x, w, bias, l);
        }
        return PerType {
            f32: t,
            f16: Portable,
            i8: t,
            i8f32: Portable,
        }
        .linear(y, x, w, bias, l);
    }
    // 32-bit Arm: the float kernel arranged for the Cortex-M's FPU (`cm.rs`), same bits
    #[cfg(target_arch = "arm")]
    return cm::linear(y, x, w, bias, l);
    #[cfg(not(target_arch = "arm"))]
    linear_ex_w_portable(y, x, w, bias, l)
}

/// [`linear_ex_w`] on the portable kernels (the reference the SIMD paths are tested against).
#[cfg_attr(target_arch = "arm", allow(dead_code))]
pub(super) fn linear_ex_w_portable(
    y: &mut [f32],
    x: &[f32],
    w: Wt<'_>,
    bias: Option<&[f32]>,
    l: Layout,
) -> Result<(), KernelError> {
    PerType {
        f32: Portable,
        f16: Portable,
        i8: PortableI8,
        i8f32: Portable,
    }
    .linear(y, x, w, bias, l)
}

/// The kernel each weight type runs on, for one SIMD path: the weight type is matched here
/// once, whatever the path.
#[derive(Clone, Copy)]
struct PerType<A, B, C, E> {
    f32: A,
    f16: B,
    i8: C,
    i8f32: E,
}

impl<A: Kern<DF32>, B: Kern<DF16>, C: DotI8, E: Kern<DI8>> PerType<A, B, C, E> {
    fn linear(
        self,
        y: &mut [f32],
        x: &[f32],
        w: Wt<'_>,
        bias: Option<&[f32]>,
        l: Layout,
    ) -> Result<(), KernelError> {
        match w {
            Wt::Float(FloatWt::F32(w)) => linear_core(self.f32, y, x, w, |_| Some(DF32), bias, l),
            Wt::Float(FloatWt::F16(w)) => linear_core(self.f16, y, x, w, |_| Some(DF16), bias, l),
            Wt::I8 { q, scales } => self.i8.linear(y, x, q, scales, bias, l),
            Wt::I8F32 { q, scales } => linear_core(
                self.i8f32,
                y,
                x,
                q,
                |o| scales.get(o).map(|&s| DI8(s)),
                bias,
                l,
            ),
        }
    }
}

/// The three dot-product shapes [`linear_core`] uses, for one weight type: portable, or a
/// SIMD implementation with the same bits.
pub(super) trait Kern<D: Deq>: Copy {
    fn one(self, d: D, w: &[D::E], x: &[f32]) -> f32;
    /// One weight row with four input rows.
    fn x4(self, d: D, w: &[D::E], x: [&[f32]; 4]) -> [f32; 4];
    /// One input row with four weight rows.
    fn w4(self, x: &[f32], d: [D; 4], w: [&[D::E]; 4]) -> [f32; 4];
}

/// The portable kernels of `dot.rs`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Portable;
impl<D: Deq> Kern<D> for Portable {
    #[inline]
    fn one(self, d: D, w: &[D::E], x: &[f32]) -> f32 {
        dot_g(d, w, x)
    }
    #[inline]
    fn x4(self, d: D, w: &[D::E], x: [&[f32]; 4]) -> [f32; 4] {
        dot_x4(d, w, x[0], x[1], x[2], x[3])
    }
    #[inline]
    fn w4(self, x: &[f32], d: [D; 4], w: [&[D::E]; 4]) -> [f32; 4] {
        dot_w4(x, d, w)
    }
}

/// Checks the kernels' contract: `x`, `w` and `y` (their lengths given) and `bias` hold
/// the rows and strides `l` states. `Ok(false)` means there is nothing to compute.
pub(super) fn check_layout(
    l: &Layout,
    x: usize,
    w: usize,
    y: usize,
    bias: Option<&[f32]>,
) -> Result<bool, KernelError> {
    if l.rows == 0 || l.out == 0 {
        return Ok(false);
    }
    if l.k > l.x_stride
        || l.k > l.w_stride
        || l.out > l.y_stride
        || x < need(l.rows, l.x_stride, l.k)?
        || w < need(l.out, l.w_stride, l.k)?
        || y < need(l.rows, l.y_stride, l.out)?
        || bias.is_some_and(|b| b.len() < l.out)
    {
        return Err(KernelError::BadLayout);
    }
    Ok(true)
}

pub(super) fn linear_core<D: Deq, K: Kern<D>, F: Fn(usize) -> Option<D>>(
    kern: K,
    y: &mut [f32],
    x: &[f32],
    w: &[D::E],
    deq: F,
    bias: Option<&[f32]>,
    l: Layout,
) -> Result<(), KernelError> {
    if !check_layout(&l, x.len(), w.len(), y.len(), bias)? {
        return Ok(());
    }
    if deq(l.out - 1).is_none() {
        return Err(KernelError::BadLayout);
    }
    // past the checks above, every index below is in range: `Internal` marks the unreachable
    let row = |r: usize| -> &[f32] { x.get(r * l.x_stride..r * l.x_stride + l.k).unwrap_or(&[]) };
    let wr = |o: usize| -> Result<(D, &[D::E]), KernelError> {
        let d = deq(o).ok_or(KernelError::Internal)?;
        let s = w
            .get(o * l.w_stride..o * l.w_stride + l.k)
            .ok_or(KernelError::Internal)?;
        Ok((d, s))
    };
    let mut r = 0;
    while r + 4 <= l.rows {
        let (x0, x1, x2, x3) = (row(r), row(r + 1), row(r + 2), row(r + 3));
        for o in 0..l.out {
            let (d, wrow) = wr(o)?;
            let v = kern.x4(d, wrow, [x0, x1, x2, x3]);
            let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
            for (i, v) in v.iter().enumerate() {
                let dst = y
                    .get_mut((r + i) * l.y_stride + o)
                    .ok_or(KernelError::Internal)?;
                *dst = d.post(*v) + b;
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
            let v = kern.x4(d, wrow, [x0, x1, x2, x2]);
            let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
            for (i, v) in v.iter().enumerate().take(left) {
                let dst = y
                    .get_mut((r + i) * l.y_stride + o)
                    .ok_or(KernelError::Internal)?;
                *dst = d.post(*v) + b;
            }
        }
    } else if left == 1 {
        let x0 = row(r);
        let yr = y
            .get_mut(r * l.y_stride..r * l.y_stride + l.out)
            .ok_or(KernelError::Internal)?;
        let mut o = 0;
        // four weight rows per pass over x; each output equals `dot_g(w_o, x)` bit for bit
        while o + 4 <= l.out {
            let (d0, w0) = wr(o)?;
            let (d1, w1) = wr(o + 1)?;
            let (d2, w2) = wr(o + 2)?;
            let (d3, w3) = wr(o + 3)?;
            let v = kern.w4(x0, [d0, d1, d2, d3], [w0, w1, w2, w3]);
            for (i, (v, d)) in v.iter().zip([d0, d1, d2, d3]).enumerate() {
                let b = bias.and_then(|b| b.get(o + i).copied()).unwrap_or(0.0);
                *yr.get_mut(o + i).ok_or(KernelError::Internal)? = d.post(*v) + b;
            }
            o += 4;
        }
        while o < l.out {
            let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
            let (d, wrow) = wr(o)?;
            *yr.get_mut(o).ok_or(KernelError::Internal)? = d.post(kern.one(d, wrow, x0)) + b;
            o += 1;
        }
    }
    Ok(())
}

/// Dense `y[rows][out] = x[rows][k] W^T + b` with `W` in PyTorch `[out][k]` layout.
#[inline]
pub fn linear(
    y: &mut [f32],
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    rows: usize,
    k: usize,
    out: usize,
) -> Result<(), KernelError> {
    linear_w(y, x, Wt::f32(w), bias, rows, k, out)
}

/// [`linear`] for any stored weight type.
#[inline]
pub fn linear_w(
    y: &mut [f32],
    x: &[f32],
    w: Wt<'_>,
    bias: Option<&[f32]>,
    rows: usize,
    k: usize,
    out: usize,
) -> Result<(), KernelError> {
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
