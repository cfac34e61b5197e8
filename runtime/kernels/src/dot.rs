//! Dot products: one row, and the 4-row groupings the linear kernels use (same bits).

#![allow(unused_imports)]
use super::*;
use crate::KernelError;

/// Dot product of equal-length slices (extra elements of the longer one are ignored).
#[inline]
pub fn dot(w: &[f32], x: &[f32]) -> f32 {
    dot_g(DF32, w, x)
}

/// [`dot`] of a stored weight row (dequantised chunk by chunk) with `x`: the arithmetic of
/// `dot(dequantised w, x)`, bit for bit.
#[inline]
pub(super) fn dot_g<D: Deq>(d: D, w: &[D::E], x: &[f32]) -> f32 {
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
pub(super) fn dot_x4<D: Deq>(
    d: D,
    w: &[D::E],
    x0: &[f32],
    x1: &[f32],
    x2: &[f32],
    x3: &[f32],
) -> [f32; 4] {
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
pub(super) fn dot_w4<D: Deq>(x: &[f32], d: [D; 4], w: [&[D::E]; 4]) -> [f32; 4] {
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
