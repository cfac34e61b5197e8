//! The transposed-weight (outer-product) linear kernel and the transposes that feed it.

#![allow(unused_imports)]
use super::*;
use crate::KernelError;

/// Writes `wt[i][o] = w[o][i]` for a `[out][k]` weight block (rows `w_stride` apart).
#[inline]
pub fn transpose(
    wt: &mut [f32],
    w: &[f32],
    out: usize,
    k: usize,
    w_stride: usize,
) -> Result<(), KernelError> {
    transpose_w(wt, Wt::f32(w), out, k, w_stride)
}

/// [`transpose`] of any stored weight type, dequantising (exactly as the dot kernels do).
#[inline]
pub fn transpose_w(
    wt: &mut [f32],
    w: Wt<'_>,
    out: usize,
    k: usize,
    w_stride: usize,
) -> Result<(), KernelError> {
    #[cfg(target_arch = "x86_64")]
    if out.is_multiple_of(8) && k.is_multiple_of(8) {
        if let Some(t) = simd::avx2() {
            match w {
                Wt::Float(FloatWt::F32(w)) => {
                    return x86::transpose_avx2(t, wt, w, out, k, w_stride)
                }
                Wt::Float(FloatWt::F16(w)) => {
                    return x86::transpose_avx2(t, wt, w, out, k, w_stride)
                }
                _ => {}
            }
        }
    }
    match w {
        Wt::Float(FloatWt::F32(w)) => transpose_core(wt, w, |_| Some(DF32), out, k, w_stride),
        Wt::Float(FloatWt::F16(w)) => transpose_core(wt, w, |_| Some(DF16), out, k, w_stride),
        Wt::I8 { q, scales } | Wt::I8F32 { q, scales } => {
            transpose_core(wt, q, |o| scales.get(o).map(|&s| DI8(s)), out, k, w_stride)
        }
    }
}

pub(super) fn transpose_core<D: Deq, F: Fn(usize) -> Option<D>>(
    wt: &mut [f32],
    w: &[D::E],
    deq: F,
    out: usize,
    k: usize,
    w_stride: usize,
) -> Result<(), KernelError> {
    if wt.len() < mul_c(out, k)? || (out > 0 && w.len() < need(out, w_stride, k)?) || k > w_stride {
        return Err(KernelError::BadLayout);
    }
    for o in 0..out {
        let d = deq(o).ok_or(KernelError::BadLayout)?;
        let row = w
            .get(o * w_stride..o * w_stride + k)
            .ok_or(KernelError::Internal)?;
        for (i, v) in row.iter().enumerate() {
            *wt.get_mut(i * out + o).ok_or(KernelError::Internal)? = d.post(d.deq1(*v));
        }
    }
    Ok(())
}

/// `y[r][o] = (sum_i x[r][i] * wt[i][o]) + bias[o]` with the transposed weight `wt [k][out]`,
/// summed sequentially over `i` for every output (outer-product form; vectorises over
/// outputs, no horizontal reductions). Every output is computed with the same sequence of
/// operations whatever the grouping of rows and outputs.
#[inline]
pub fn linear_t(
    y: &mut [f32],
    x: &[f32],
    wt: &[f32],
    bias: Option<&[f32]>,
    rows: usize,
    k: usize,
    out: usize,
) -> Result<(), KernelError> {
    #[cfg(target_arch = "x86_64")]
    if let Some(t) = simd::avx2() {
        return x86::linear_t_avx2(t, y, x, wt, bias, rows, k, out);
    }
    #[cfg(all(target_arch = "arm", feature = "armv7em", target_abi = "eabihf"))]
    {
        cm::linear_t_vfp(y, x, wt, bias, rows, k, out)
    }
    #[cfg(not(all(target_arch = "arm", feature = "armv7em", target_abi = "eabihf")))]
    {
        linear_t_core(y, x, wt, bias, rows, k, out)
    }
}

/// Outputs per block of [`linear_t_core`]: two rows of `LT_BLOCK` accumulators stay in
/// registers. 16 fills four 256-bit registers on x86-64 (AVX2) and aarch64; the Cortex-M's
/// FPU has 32 single registers, which 2 x 16 accumulators would fill before the weights and
/// inputs, so it spills unless the block is 8 (`scripts/mcu_icount.sh`). Every output is a
/// sequential sum over `i` whatever the block, so the block never changes the bits.
#[cfg(not(target_arch = "arm"))]
pub(super) const LT_BLOCK: usize = 16;
#[cfg(target_arch = "arm")]
pub(super) const LT_BLOCK: usize = 8;

/// [`linear_t`]'s portable body. Its lanes are independent element-wise operations, so any
/// build of the same source (SSE2's 4 lanes, or AVX2's 8 for the rows `x86::linear_t_avx2`
/// leaves to it) performs the same operations per output: same bits (no reassociation, no
/// FMA contraction in Rust). The blocked forms (`x86::t4x16`, `cm::linear_t_vfp`) keep
/// those operations per output.
#[inline(always)]
pub(super) fn linear_t_core(
    y: &mut [f32],
    x: &[f32],
    wt: &[f32],
    bias: Option<&[f32]>,
    rows: usize,
    k: usize,
    out: usize,
) -> Result<(), KernelError> {
    if !check_t(y.len(), x.len(), wt.len(), bias, rows, k, out)? {
        return Ok(());
    }
    const B: usize = LT_BLOCK;
    // past the check above, every index below is in range: `Internal` marks the unreachable
    let wt = wt.get(..k * out).ok_or(KernelError::Internal)?;
    let blocks = out / B;
    let zero = [0.0f32; B];
    let mut r = 0;
    while r < rows {
        let two = r + 1 < rows;
        let x0 = x.get(r * k..r * k + k).ok_or(KernelError::Internal)?;
        let x1 = if two {
            x.get((r + 1) * k..(r + 2) * k)
                .ok_or(KernelError::Internal)?
        } else {
            x0
        };
        for ob in 0..blocks {
            let o0 = ob * B;
            let mut a0 = [0.0f32; B];
            let mut a1 = [0.0f32; B];
            for ((wr, &v0), &v1) in wt.chunks_exact(out).zip(x0.iter()).zip(x1.iter()) {
                let wb = wr
                    .get(o0..o0 + B)
                    .and_then(|s| <&[f32; B]>::try_from(s).ok())
                    .unwrap_or(&zero);
                for l in 0..B {
                    a0[l] += v0 * wb[l];
                    a1[l] += v1 * wb[l];
                }
            }
            let bb = bias.and_then(|b| b.get(o0..o0 + B));
            let y0 = y
                .get_mut(r * out + o0..r * out + o0 + B)
                .ok_or(KernelError::Internal)?;
            for (l, d) in y0.iter_mut().enumerate() {
                *d = a0[l] + bb.and_then(|b| b.get(l).copied()).unwrap_or(0.0);
            }
            if two {
                let y1 = y
                    .get_mut((r + 1) * out + o0..(r + 1) * out + o0 + B)
                    .ok_or(KernelError::Internal)?;
                for (l, d) in y1.iter_mut().enumerate() {
                    *d = a1[l] + bb.and_then(|b| b.get(l).copied()).unwrap_or(0.0);
                }
            }
        }
        // remaining outputs: same per-output arithmetic
        let rr = if two { r..r + 2 } else { r..r + 1 };
        tail_outputs(y, x, wt, bias, rr, k, out, blocks * B)?;
        r += 2;
    }
    Ok(())
}

/// [`linear_t`]'s layout check on the buffers' lengths: `Ok(false)` when there is nothing to
/// compute, `BadLayout` when a buffer is too short for the shape.
pub(super) fn check_t(
    y: usize,
    x: usize,
    wt: usize,
    bias: Option<&[f32]>,
    rows: usize,
    k: usize,
    out: usize,
) -> Result<bool, KernelError> {
    if rows == 0 || out == 0 {
        return Ok(false);
    }
    if x < mul_c(rows, k)?
        || wt < mul_c(k, out)?
        || y < mul_c(rows, out)?
        || bias.is_some_and(|b| b.len() < out)
    {
        return Err(KernelError::BadLayout);
    }
    Ok(true)
}

/// Outputs `o_from..out` of the rows `rows`, one at a time: `0.0 + x[r][0] * wt[0][o] + ...`
/// in order of the columns, then `+ bias[o]` (or `+ 0.0`). The per-output arithmetic of every
/// blocked form, for the outputs past its last block. Layout checked by [`check_t`].
#[allow(clippy::too_many_arguments)]
#[inline]
pub(super) fn tail_outputs(
    y: &mut [f32],
    x: &[f32],
    wt: &[f32],
    bias: Option<&[f32]>,
    rows: core::ops::Range<usize>,
    k: usize,
    out: usize,
    o_from: usize,
) -> Result<(), KernelError> {
    for r in rows {
        let xr = x.get(r * k..r * k + k).ok_or(KernelError::Internal)?;
        for o in o_from..out {
            let mut acc = 0.0f32;
            for (wr, &v) in wt.chunks_exact(out).zip(xr.iter()) {
                acc += v * wr.get(o).copied().unwrap_or(0.0);
            }
            let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
            *y.get_mut(r * out + o).ok_or(KernelError::Internal)? = acc + b;
        }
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
            (5, 64, 64),
        ] {
            let x: [f32; 5 * 64] = core::array::from_fn(|_| rnd());
            let w: [f32; 64 * 64] = core::array::from_fn(|_| rnd());
            let b: [f32; 64] = core::array::from_fn(|_| rnd());
            let mut wt = [0.0f32; 64 * 64];
            transpose(&mut wt, &w, out, k, k).unwrap();
            let mut y = [0.0f32; 5 * 64];
            linear_t(&mut y, &x, &wt, Some(&b), rows, k, out).unwrap();
            let mut yp = [0.0f32; 5 * 64];
            linear_t_core(&mut yp, &x, &wt, Some(&b), rows, k, out).unwrap();
            assert!(
                y.iter().zip(&yp).all(|(a, b)| a.to_bits() == b.to_bits()),
                "SIMD path differs"
            );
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
