//! Numeric kernels with a fixed evaluation order.
//!
//! Every dot product is computed with 8 independent lane accumulators
//! (`acc[l] += w[i + l] * x[i + l]` over chunks of 8, then the `k % 8` tail into lanes
//! `0..k % 8`), reduced as `((a0+a4)+(a2+a6)) + ((a1+a5)+(a3+a7))`. The lane structure is
//! explicit in the source, so the compiler may vectorise it (SSE2 on x86_64 baseline, NEON,
//! ...) but cannot change the result: no fast-math, no FMA contraction (Rust never
//! contracts), no `mul_add`. Multi-row variants do exactly the per-row arithmetic of the
//! single-row one, so results do not depend on how rows are grouped.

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
    let n = w.len().min(x.len());
    let (w, x) = (w.get(..n).unwrap_or(&[]), x.get(..n).unwrap_or(&[]));
    let mut a = [0.0f32; 8];
    let wc = w.chunks_exact(8);
    let xc = x.chunks_exact(8);
    let (wr, xr) = (wc.remainder(), xc.remainder());
    for (w8, x8) in wc.zip(xc) {
        lanes(&mut a, arr8(w8), arr8(x8));
    }
    tail(&mut a, wr, xr);
    reduce(&a)
}

/// Four dot products of one weight row with four input rows (all of length `w.len()`).
#[inline(never)]
fn dot4(w: &[f32], x0: &[f32], x1: &[f32], x2: &[f32], x3: &[f32]) -> [f32; 4] {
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
        let w8 = arr8(w8);
        lanes(&mut a0, w8, arr8(v0));
        lanes(&mut a1, w8, arr8(v1));
        lanes(&mut a2, w8, arr8(v2));
        lanes(&mut a3, w8, arr8(v3));
    }
    tail(&mut a0, wr, r0);
    tail(&mut a1, wr, r1);
    tail(&mut a2, wr, r2);
    tail(&mut a3, wr, r3);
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

/// `y[r][o] = dot(w[o][..k], x[r][..k]) + bias[o]` with arbitrary row strides.
pub fn linear_ex(
    y: &mut [f32],
    x: &[f32],
    w: &[f32],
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
    {
        return Err(Error::Internal);
    }
    let row = |r: usize| -> &[f32] { x.get(r * l.x_stride..r * l.x_stride + l.k).unwrap_or(&[]) };
    let mut r = 0;
    while r + 4 <= l.rows {
        let (x0, x1, x2, x3) = (row(r), row(r + 1), row(r + 2), row(r + 3));
        for o in 0..l.out {
            let wrow = w
                .get(o * l.w_stride..o * l.w_stride + l.k)
                .ok_or(Error::Internal)?;
            let d = dot4(wrow, x0, x1, x2, x3);
            let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
            for (i, v) in d.iter().enumerate() {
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
            let wrow = w
                .get(o * l.w_stride..o * l.w_stride + l.k)
                .ok_or(Error::Internal)?;
            let d = dot4(wrow, x0, x1, x2, x2);
            let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
            for (i, v) in d.iter().enumerate().take(left) {
                let dst = y.get_mut((r + i) * l.y_stride + o).ok_or(Error::Internal)?;
                *dst = *v + b;
            }
        }
    } else if left == 1 {
        let x0 = row(r);
        let yr = y
            .get_mut(r * l.y_stride..r * l.y_stride + l.out)
            .ok_or(Error::Internal)?;
        let wr = |o: usize| {
            w.get(o * l.w_stride..o * l.w_stride + l.k)
                .ok_or(Error::Internal)
        };
        let mut o = 0;
        // four weight rows per pass over x; `dot4` computes `acc += x*w` lane by lane, and
        // multiplication commutes exactly, so each output equals `dot(w_o, x)` bit for bit
        while o + 4 <= l.out {
            let d = dot4(x0, wr(o)?, wr(o + 1)?, wr(o + 2)?, wr(o + 3)?);
            for (i, v) in d.iter().enumerate() {
                let b = bias.and_then(|b| b.get(o + i).copied()).unwrap_or(0.0);
                *yr.get_mut(o + i).ok_or(Error::Internal)? = *v + b;
            }
            o += 4;
        }
        while o < l.out {
            let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
            *yr.get_mut(o).ok_or(Error::Internal)? = dot(wr(o)?, x0) + b;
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
    linear_ex(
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
    if wt.len() < out * k || (out > 0 && w.len() < need(out, w_stride, k)?) || k > w_stride {
        return Err(Error::Internal);
    }
    for o in 0..out {
        let row = w
            .get(o * w_stride..o * w_stride + k)
            .ok_or(Error::Internal)?;
        for (i, v) in row.iter().enumerate() {
            *wt.get_mut(i * out + o).ok_or(Error::Internal)? = *v;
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
