//! The fixed 8-lane accumulation pattern every kernel shares: chunking, lane updates,
//! tails and the fixed reduction tree.

#![allow(unused_imports)]
use super::*;
use crate::KernelError;

pub(super) const ZERO8: [f32; 8] = [0.0; 8];

#[inline(always)]
pub(super) fn arr8(s: &[f32]) -> &[f32; 8] {
    // chunks_exact(8) guarantees the length; the fallback is unreachable and optimised out.
    <&[f32; 8]>::try_from(s).unwrap_or(&ZERO8)
}

#[inline(always)]
pub(super) fn lanes(acc: &mut [f32; 8], w: &[f32; 8], x: &[f32; 8]) {
    for l in 0..8 {
        acc[l] += w[l] * x[l];
    }
}

#[inline(always)]
pub(super) fn tail(acc: &mut [f32; 8], w: &[f32], x: &[f32]) {
    for ((a, w), x) in acc.iter_mut().zip(w.iter()).zip(x.iter()) {
        *a += *w * *x;
    }
}

#[inline(always)]
pub(super) fn reduce(a: &[f32; 8]) -> f32 {
    let s0 = a[0] + a[4];
    let s1 = a[1] + a[5];
    let s2 = a[2] + a[6];
    let s3 = a[3] + a[7];
    (s0 + s2) + (s1 + s3)
}

#[inline(always)]
pub(super) fn arr8g<E>(s: &[E]) -> Option<&[E; 8]> {
    <&[E; 8]>::try_from(s).ok()
}

/// Dequantised tail (fewer than 8 elements) of a row.
#[inline(always)]
pub(super) fn deq_tail<D: Deq>(d: D, w: &[D::E]) -> ([f32; 8], usize) {
    let mut t = [0.0f32; 8];
    for (o, e) in t.iter_mut().zip(w.iter()) {
        *o = d.deq1(*e);
    }
    (t, w.len().min(8))
}

/// [`reduce`] of four accumulators, written lane-parallel (same arithmetic per row).
#[inline(always)]
pub(super) fn reduce4(a0: &[f32; 8], a1: &[f32; 8], a2: &[f32; 8], a3: &[f32; 8]) -> [f32; 4] {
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
