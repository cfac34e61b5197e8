//! x86-64 AVX2 (+ F16C) versions of the dot kernels, chosen at run time ([`detect`]).
//!
//! Float: one 256-bit register is the 8 lane accumulators of `lanes.rs`, updated with a
//! separate multiply and add (`vmulps`, `vaddps`; no FMA), so every lane sees the portable
//! path's operations in the same order; the `k % 8` tail and the reduction tree are the
//! portable scalar code on the stored lanes. F16C's `vcvtph2ps` is exact, like `f16_to_f32`.
//! Int8: `vpmaddubsw(|w|, sign(x, w))` then `vpmaddwd(.., 1)` into i32 lanes; exact because
//! `|x| <= 127` (the quantiser's range), so a pair sum is at most 2 * 128 * 127 < 2^15.

#![allow(unsafe_code)]

use core::arch::x86_64::*;

use super::int8::{dot_i8, DotI8, NB, QB};
use super::lanes::{reduce, reduce4, tail};
use super::linear::Kern;
use super::*;
use crate::KernelError;

cpufeatures::new!(avx2_f16c, "avx2", "f16c");

/// Proof that the CPU has AVX2 and F16C; only [`detect`] makes one.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx2(());

/// `Some` when AVX2 and F16C are usable (cpuid and the OS's saved register state; cached).
#[inline]
pub(crate) fn detect() -> Option<Avx2> {
    avx2_f16c::get().then_some(Avx2(()))
}

/// Stored weight element types, with their exact conversion to 8 f32 lanes.
pub(crate) trait AvxElem: Copy {
    /// 0: `f32`; 1: IEEE binary16 bits (`u16`); 2: `i8`.
    const KIND: u8;
}
impl AvxElem for f32 {
    const KIND: u8 = 0;
}
impl AvxElem for u16 {
    const KIND: u8 = 1;
}
impl AvxElem for i8 {
    const KIND: u8 = 2;
}

/// The 8 elements as f32, as `Deq::deq8` computes them (exact conversions; int8's row scale
/// is applied to the whole dot product, `Deq::post`).
#[target_feature(enable = "avx2,f16c")]
#[inline]
fn load8<E: AvxElem>(w: &[E; 8]) -> __m256 {
    // SAFETY: `w` is 8 readable elements of the type `E::KIND` names (each impl sets its own
    // kind): 32 bytes of f32, 16 of u16 or 8 of i8; unaligned loads of exactly that many.
    unsafe {
        match E::KIND {
            0 => _mm256_loadu_ps(w.as_ptr().cast()),
            1 => _mm256_cvtph_ps(_mm_loadu_si128(w.as_ptr().cast())),
            _ => {
                let q = _mm_loadl_epi64(w.as_ptr().cast());
                _mm256_cvtepi32_ps(_mm256_cvtepi8_epi32(q))
            }
        }
    }
}

#[target_feature(enable = "avx2,f16c")]
#[inline]
fn lanes8(v: __m256) -> [f32; 8] {
    let mut a = [0.0f32; 8];
    // SAFETY: `a` is 32 writable bytes.
    unsafe { _mm256_storeu_ps(a.as_mut_ptr(), v) };
    a
}

#[target_feature(enable = "avx2,f16c")]
fn dot1_f<D: Deq>(d: D, w: &[D::E], x: &[f32]) -> f32
where
    D::E: AvxElem,
{
    let n = w.len().min(x.len());
    let (w, x) = (w.get(..n).unwrap_or(&[]), x.get(..n).unwrap_or(&[]));
    let mut a = _mm256_setzero_ps();
    let ((wc, wr), (xc, xr)) = (w.as_chunks::<8>(), x.as_chunks::<8>());
    for (w8, x8) in wc.iter().zip(xc) {
        a = _mm256_add_ps(a, _mm256_mul_ps(load8(w8), load8(x8)));
    }
    let mut a = lanes8(a);
    let (t, tn) = deq_tail(d, wr);
    tail(&mut a, t.get(..tn).unwrap_or(&[]), xr);
    reduce(&a)
}

#[target_feature(enable = "avx2,f16c")]
fn x4_f<D: Deq>(d: D, w: &[D::E], x: [&[f32]; 4]) -> [f32; 4]
where
    D::E: AvxElem,
{
    let mut a = [_mm256_setzero_ps(); 4];
    let (wc, wr) = w.as_chunks::<8>();
    let c = x.map(|r| r.as_chunks::<8>());
    let rr = c.map(|c| c.1);
    for ((((w8, v0), v1), v2), v3) in wc.iter().zip(c[0].0).zip(c[1].0).zip(c[2].0).zip(c[3].0) {
        let w8 = load8(w8);
        a[0] = _mm256_add_ps(a[0], _mm256_mul_ps(w8, load8(v0)));
        a[1] = _mm256_add_ps(a[1], _mm256_mul_ps(w8, load8(v1)));
        a[2] = _mm256_add_ps(a[2], _mm256_mul_ps(w8, load8(v2)));
        a[3] = _mm256_add_ps(a[3], _mm256_mul_ps(w8, load8(v3)));
    }
    let mut s = [lanes8(a[0]), lanes8(a[1]), lanes8(a[2]), lanes8(a[3])];
    let (t, tn) = deq_tail(d, wr);
    let t = t.get(..tn).unwrap_or(&[]);
    for (s, r) in s.iter_mut().zip(rr) {
        tail(s, t, r);
    }
    reduce4(&s[0], &s[1], &s[2], &s[3])
}

#[target_feature(enable = "avx2,f16c")]
fn w4_f<D: Deq>(x: &[f32], d: [D; 4], w: [&[D::E]; 4]) -> [f32; 4]
where
    D::E: AvxElem,
{
    let mut a = [_mm256_setzero_ps(); 4];
    let (xc, xr) = x.as_chunks::<8>();
    let c = w.map(|r| r.as_chunks::<8>());
    let rr = c.map(|c| c.1);
    for ((((x8, v0), v1), v2), v3) in xc.iter().zip(c[0].0).zip(c[1].0).zip(c[2].0).zip(c[3].0) {
        let x8 = load8(x8);
        a[0] = _mm256_add_ps(a[0], _mm256_mul_ps(load8(v0), x8));
        a[1] = _mm256_add_ps(a[1], _mm256_mul_ps(load8(v1), x8));
        a[2] = _mm256_add_ps(a[2], _mm256_mul_ps(load8(v2), x8));
        a[3] = _mm256_add_ps(a[3], _mm256_mul_ps(load8(v3), x8));
    }
    let mut s = [lanes8(a[0]), lanes8(a[1]), lanes8(a[2]), lanes8(a[3])];
    for ((s, dd), r) in s.iter_mut().zip(d).zip(rr) {
        let (t, tn) = deq_tail(dd, r);
        tail(s, t.get(..tn).unwrap_or(&[]), xr);
    }
    reduce4(&s[0], &s[1], &s[2], &s[3])
}

// The float kernels for the three weight types (`load8` computes `deq8` in hardware).
macro_rules! float_kern {
    ($d:ty) => {
        impl Kern<$d> for Avx2 {
            #[inline]
            fn one(self, d: $d, w: &[<$d as Deq>::E], x: &[f32]) -> f32 {
                // SAFETY: an `Avx2` exists only where `detect` found AVX2 and F16C.
                unsafe { dot1_f(d, w, x) }
            }
            #[inline]
            fn x4(self, d: $d, w: &[<$d as Deq>::E], x: [&[f32]; 4]) -> [f32; 4] {
                // SAFETY: as above.
                unsafe { x4_f(d, w, x) }
            }
            #[inline]
            fn w4(self, x: &[f32], d: [$d; 4], w: [&[<$d as Deq>::E]; 4]) -> [f32; 4] {
                // SAFETY: as above.
                unsafe { w4_f(x, d, w) }
            }
        }
    };
}
float_kern!(DF32);
float_kern!(DF16);
float_kern!(DI8);

#[target_feature(enable = "avx2")]
#[inline]
fn load32(p: &[i8; 32]) -> __m256i {
    // SAFETY: `p` is 32 readable bytes.
    unsafe { _mm256_loadu_si256(p.as_ptr().cast()) }
}

#[target_feature(enable = "avx2")]
#[inline]
fn hsum(v: __m256i) -> i32 {
    let mut a = [0i32; 8];
    // SAFETY: `a` is 32 writable bytes.
    unsafe { _mm256_storeu_si256(a.as_mut_ptr().cast(), v) };
    a.iter().fold(0i32, |s, v| s.wrapping_add(*v))
}

/// `w * x` for 32 bytes, pair-summed into 8 i32 lanes (exact for `|x| <= 127`).
#[target_feature(enable = "avx2")]
#[inline]
fn madd(wabs: __m256i, w: __m256i, x: __m256i) -> __m256i {
    let p = _mm256_maddubs_epi16(wabs, _mm256_sign_epi8(x, w));
    _mm256_madd_epi16(p, _mm256_set1_epi16(1))
}

#[target_feature(enable = "avx2")]
fn i8_dot1(w: &[i8], x: &[i8]) -> i32 {
    let n = w.len().min(x.len());
    let (w, x) = (w.get(..n).unwrap_or(&[]), x.get(..n).unwrap_or(&[]));
    let ((wc, wr), (xc, xr)) = (w.as_chunks::<32>(), x.as_chunks::<32>());
    let mut a = _mm256_setzero_si256();
    for (w32, x32) in wc.iter().zip(xc) {
        let wv = load32(w32);
        a = _mm256_add_epi32(a, madd(_mm256_abs_epi8(wv), wv, load32(x32)));
    }
    hsum(a).wrapping_add(dot_i8(wr, xr))
}

#[target_feature(enable = "avx2")]
fn i8_dot4(w: &[i8], x: [&[i8]; 4]) -> [i32; 4] {
    let n = w.len();
    let (Some(x0), Some(x1), Some(x2), Some(x3)) =
        (x[0].get(..n), x[1].get(..n), x[2].get(..n), x[3].get(..n))
    else {
        return [0; 4]; // callers pass rows of w's length
    };
    let full = n / 32 * 32;
    let mut a = [_mm256_setzero_si256(); 4];
    let (wc, _) = w.as_chunks::<32>();
    let c = [x0, x1, x2, x3].map(|r| r.as_chunks::<32>().0);
    for ((((w32, v0), v1), v2), v3) in wc.iter().zip(c[0]).zip(c[1]).zip(c[2]).zip(c[3]) {
        let wv = load32(w32);
        let wa = _mm256_abs_epi8(wv);
        a[0] = _mm256_add_epi32(a[0], madd(wa, wv, load32(v0)));
        a[1] = _mm256_add_epi32(a[1], madd(wa, wv, load32(v1)));
        a[2] = _mm256_add_epi32(a[2], madd(wa, wv, load32(v2)));
        a[3] = _mm256_add_epi32(a[3], madd(wa, wv, load32(v3)));
    }
    let wr = w.get(full..).unwrap_or(&[]);
    let xs = [x0, x1, x2, x3];
    core::array::from_fn(|i| hsum(a[i]).wrapping_add(dot_i8(wr, xs[i].get(full..).unwrap_or(&[]))))
}

/// The four i32 lane sums of `a[0..4]` (exact integer adds, any order).
#[target_feature(enable = "avx2")]
#[inline]
fn hsum4v(a: &[__m256i; 4]) -> __m128i {
    let h = _mm256_hadd_epi32(_mm256_hadd_epi32(a[0], a[1]), _mm256_hadd_epi32(a[2], a[3]));
    _mm_add_epi32(_mm256_castsi256_si128(h), _mm256_extracti128_si256::<1>(h))
}

/// [`DotI8::tile`]: for every full [`QB`]-column block, the four weight rows' halves are
/// loaded once and their absolute values kept in registers for all `g` input rows; per input
/// row, `sign(x, w) * |w|` pair-summed (exact), the four block sums reduced together, and the
/// epilogue's `t + acc * sx` run on the four outputs in one 128-bit register (per lane the
/// scalar operations, in the same order). A last partial block by [`i8_dot1`].
#[target_feature(enable = "avx2")]
#[inline]
fn i8_tile(
    w: [&[i8]; 4],
    x: [&[i8]; 4],
    g: usize,
    sx: &[[f32; NB]; 4],
    t: &mut [[f32; 4]; 4],
    first: bool,
) {
    let g = g.min(4);
    let n = x[0].len().min(NB * QB);
    if w.iter().any(|r| r.len() < n) || x.iter().take(g).any(|r| r.len() < n) {
        return; // callers pass rows of one length
    }
    let full = n / QB;
    let mut tv = [_mm_setzero_ps(); 4];
    for (tvi, ti) in tv.iter_mut().zip(t.iter()).take(g) {
        // SAFETY: `ti` is 4 readable floats.
        *tvi = unsafe { _mm_loadu_ps(ti.as_ptr()) };
    }
    let ones = _mm256_set1_epi16(1);
    for b in 0..full {
        let c = b * QB;
        // SAFETY: `c + 64 <= n` and every weight row holds at least `n` bytes (checked above):
        // each load reads 32 bytes inside its slice.
        let wv: [(__m256i, __m256i); 4] = unsafe {
            let ld = |r: &[i8]| {
                (
                    _mm256_loadu_si256(r.as_ptr().add(c).cast()),
                    _mm256_loadu_si256(r.as_ptr().add(c + 32).cast()),
                )
            };
            [ld(w[0]), ld(w[1]), ld(w[2]), ld(w[3])]
        };
        let wa = wv.map(|(w0, w1)| (_mm256_abs_epi8(w0), _mm256_abs_epi8(w1)));
        for ((xi, sxi), tvi) in x.iter().zip(sx.iter()).zip(tv.iter_mut()).take(g) {
            // SAFETY: every input row `i < g` holds at least `n` bytes (checked above).
            let (x0, x1) = unsafe {
                let p = xi.as_ptr().add(c);
                (
                    _mm256_loadu_si256(p.cast()),
                    _mm256_loadu_si256(p.add(32).cast()),
                )
            };
            let mut v = [_mm256_setzero_si256(); 4];
            for (vj, (&(w0, w1), &(a0, a1))) in v.iter_mut().zip(wv.iter().zip(wa.iter())) {
                let p0 = _mm256_maddubs_epi16(a0, _mm256_sign_epi8(x0, w0));
                let p1 = _mm256_maddubs_epi16(a1, _mm256_sign_epi8(x1, w1));
                *vj = _mm256_add_epi32(_mm256_madd_epi16(p0, ones), _mm256_madd_epi16(p1, ones));
            }
            let acc = _mm_mul_ps(
                _mm_cvtepi32_ps(hsum4v(&v)),
                _mm_set1_ps(sxi.get(b).copied().unwrap_or(0.0)),
            );
            *tvi = if first && b == 0 {
                acc
            } else {
                _mm_add_ps(*tvi, acc)
            };
        }
    }
    if full * QB < n {
        let c0 = full * QB;
        let wb: [&[i8]; 4] = core::array::from_fn(|j| w[j].get(c0..n).unwrap_or(&[]));
        for ((xi, sxi), tvi) in x.iter().zip(sx.iter()).zip(tv.iter_mut()).take(g) {
            // weights first: `|w|` is the unsigned operand, exact for a stored -128 as well
            let xi = xi.get(c0..n).unwrap_or(&[]);
            let a = [
                i8_dot1(wb[0], xi),
                i8_dot1(wb[1], xi),
                i8_dot1(wb[2], xi),
                i8_dot1(wb[3], xi),
            ];
            // SAFETY: `a` is 4 readable i32.
            let a = unsafe { _mm_loadu_si128(a.as_ptr().cast()) };
            let acc = _mm_mul_ps(
                _mm_cvtepi32_ps(a),
                _mm_set1_ps(sxi.get(full).copied().unwrap_or(0.0)),
            );
            *tvi = if first && full == 0 {
                acc
            } else {
                _mm_add_ps(*tvi, acc)
            };
        }
    }
    for (tvi, ti) in tv.iter().zip(t.iter_mut()).take(g) {
        // SAFETY: `ti` is 4 writable floats.
        unsafe { _mm_storeu_ps(ti.as_mut_ptr(), *tvi) };
    }
}

/// The int8 driver (`int8::linear_i8`) compiled for AVX2, so that [`i8_quad_t`] inlines into
/// it and its quantisation loops vectorise 8-wide (the same operations per value).
#[target_feature(enable = "avx2")]
fn linear_i8_avx2(
    t: Avx2,
    y: &mut [f32],
    x: &[f32],
    q: &[i8],
    scales: &[f32],
    bias: Option<&[f32]>,
    l: Layout,
) -> Result<(), KernelError> {
    linear_i8(t, y, x, q, scales, bias, l)
}

impl DotI8 for Avx2 {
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
        // SAFETY: an `Avx2` exists only where `detect` found AVX2.
        unsafe { linear_i8_avx2(self, y, x, q, scales, bias, l) }
    }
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
        // SAFETY: an `Avx2` exists only where `detect` found AVX2.
        unsafe { i8_tile(w, x, g, sx, t, first) }
    }
    #[inline]
    fn dot4(self, w: &[i8], x: [&[i8]; 4]) -> [i32; 4] {
        // SAFETY: as above.
        unsafe { i8_dot4(w, x) }
    }
}

/// [`f16_to_f32`] of 8 values by F16C (for the exhaustive equality test).
#[cfg(test)]
pub(super) fn f16x8(t: Avx2, h: &[u16; 8]) -> [f32; 8] {
    let _ = t;
    #[target_feature(enable = "avx2,f16c")]
    fn go(h: &[u16; 8]) -> [f32; 8] {
        lanes8(load8(h))
    }
    // SAFETY: `t` proves F16C.
    unsafe { go(h) }
}

/// [`linear_t`] compiled for AVX2: the portable source, vectorised 8-wide (same bits).
#[allow(clippy::too_many_arguments)]
pub(super) fn linear_t_avx2(
    t: Avx2,
    y: &mut [f32],
    x: &[f32],
    wt: &[f32],
    bias: Option<&[f32]>,
    rows: usize,
    k: usize,
    out: usize,
) -> Result<(), KernelError> {
    let _ = t;
    #[target_feature(enable = "avx2")]
    fn go(
        y: &mut [f32],
        x: &[f32],
        wt: &[f32],
        bias: Option<&[f32]>,
        rows: usize,
        k: usize,
        out: usize,
    ) -> Result<(), KernelError> {
        linear_t_core(y, x, wt, bias, rows, k, out)
    }
    // SAFETY: `t` proves AVX2.
    unsafe { go(y, x, wt, bias, rows, k, out) }
}
