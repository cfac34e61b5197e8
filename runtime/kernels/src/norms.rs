//! Activations and normalisations: ReLU, LeakyReLU, LayerNorm, softmax.

#![allow(unused_imports)]
use super::*;
use crate::KernelError;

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
pub(super) fn lane_sum(x: &[f32]) -> f32 {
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
pub(super) fn lane_sq_dev(x: &[f32], mean: f32) -> f32 {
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
#[inline]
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
#[inline]
pub fn layer_norm_rows(x: &mut [f32], width: usize, g: &[f32], b: &[f32]) {
    if width == 0 {
        return;
    }
    for row in x.chunks_exact_mut(width) {
        layer_norm(row, g, b);
    }
}

/// In-place softmax (max-subtracted, `libm::expf`, sequential sum).
#[inline]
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
