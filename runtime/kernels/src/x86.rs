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

use super::int8::{dot_i8, DotI8, PortableI8, CH, NB, QB};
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

/// The four i32 lane sums of `a[0..4]` (exact integer adds, any order).
#[target_feature(enable = "avx2")]
#[inline]
fn hsum4v(a: &[__m256i; 4]) -> __m128i {
    let h = _mm256_hadd_epi32(_mm256_hadd_epi32(a[0], a[1]), _mm256_hadd_epi32(a[2], a[3]));
    _mm_add_epi32(_mm256_castsi256_si128(h), _mm256_extracti128_si256::<1>(h))
}

/// The int8 driver (`int8::linear_i8`) compiled for AVX2, so that [`i8_outputs`] inlines into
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
        // SAFETY: an `Avx2` exists only where `detect` found AVX2.
        unsafe {
            match g {
                1 => i8_outputs::<1>(y, q, xq, sx, n, c0, r, l),
                2 => i8_outputs::<2>(y, q, xq, sx, n, c0, r, l),
                3 => i8_outputs::<3>(y, q, xq, sx, n, c0, r, l),
                _ => i8_outputs::<4>(y, q, xq, sx, n, c0, r, l),
            }
        }
    }
    #[inline]
    fn dot4(self, w: &[i8], x: [&[i8]; 4]) -> [i32; 4] {
        // not reached by this path's driver (`outputs` replaces the tile loop)
        PortableI8.dot4(w, x)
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

/// [`linear_t`] on AVX2: blocks of 4 rows x 16 outputs in eight 256-bit accumulators (each
/// weight vector loaded once for 4 rows), every output still `0.0 + x0*w0 + x1*w1 + ...` in
/// order with a separate multiply and add, then `+ bias` (or `+ 0.0`): the portable bits. Rows
/// past the last full 4 and outputs past the last full 16 take the portable source compiled
/// for AVX2, which performs the same per-output operations.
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
    fn rest(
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
    if !check_t(y.len(), x.len(), wt.len(), bias, rows, k, out)? {
        return Ok(());
    }
    let full = rows / 4 * 4;
    let blocks = out / 16;
    for r in (0..full).step_by(4) {
        // SAFETY: AVX2 is proven by `t`; rows `r..r + 4` of `x` (`k` each) and of `y` (`out`
        // each), the weight's `k x out` and `bias[..out]` are in range by the checks above, and
        // every output block `o0..o0 + 16` lies below `out`.
        unsafe { t4x16(y, x, wt, bias, r, k, out, blocks) };
        tail_outputs(y, x, wt, bias, r..r + 4, k, out, blocks * 16)?;
    }
    if full < rows {
        let (xs, ys) = (x.get(full * k..), y.get_mut(full * out..));
        let (xs, ys) = xs.zip(ys).ok_or(KernelError::Internal)?;
        // SAFETY: `t` proves AVX2.
        return unsafe { rest(ys, xs, wt, bias, rows - full, k, out) };
    }
    Ok(())
}

/// Rows `r..r + 4`, outputs `0..16 * blocks` of [`linear_t_avx2`].
///
/// # Safety
/// AVX2 must be present; `x` must hold rows `r..r + 4` of `k` values, `y` rows `r..r + 4` of
/// `out`, `wt` `k * out` values, `bias` (when given) `out`, and `16 * blocks <= out`.
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn t4x16(
    y: &mut [f32],
    x: &[f32],
    wt: &[f32],
    bias: Option<&[f32]>,
    r: usize,
    k: usize,
    out: usize,
    blocks: usize,
) {
    // SAFETY: every pointer below stays inside the ranges the caller guarantees.
    unsafe {
        let xp = x.as_ptr().add(r * k);
        let yp = y.as_mut_ptr().add(r * out);
        for ob in 0..blocks {
            let o0 = ob * 16;
            let mut a = [_mm256_setzero_ps(); 8];
            for i in 0..k {
                let wp = wt.as_ptr().add(i * out + o0);
                let w0 = _mm256_loadu_ps(wp);
                let w1 = _mm256_loadu_ps(wp.add(8));
                for rr in 0..4 {
                    let v = _mm256_broadcast_ss(&*xp.add(rr * k + i));
                    a[2 * rr] = _mm256_add_ps(a[2 * rr], _mm256_mul_ps(v, w0));
                    a[2 * rr + 1] = _mm256_add_ps(a[2 * rr + 1], _mm256_mul_ps(v, w1));
                }
            }
            let (b0, b1) = match bias {
                Some(b) => (
                    _mm256_loadu_ps(b.as_ptr().add(o0)),
                    _mm256_loadu_ps(b.as_ptr().add(o0 + 8)),
                ),
                None => (_mm256_setzero_ps(), _mm256_setzero_ps()),
            };
            for rr in 0..4 {
                let d = yp.add(rr * out + o0);
                _mm256_storeu_ps(d, _mm256_add_ps(a[2 * rr], b0));
                _mm256_storeu_ps(d.add(8), _mm256_add_ps(a[2 * rr + 1], b1));
            }
        }
    }
}

/// [`transpose_w`] of f32 or f16 weights on AVX2 when `out` and `k` are multiples of 8:
/// 8 x 8 blocks, each row converted exactly (`load8`, as the dot kernels convert) and the block
/// transposed in registers. Element for element the portable transpose's values.
pub(super) fn transpose_avx2<E: AvxElem>(
    t: Avx2,
    wt: &mut [f32],
    w: &[E],
    out: usize,
    k: usize,
    w_stride: usize,
) -> Result<(), KernelError> {
    let _ = t;
    #[target_feature(enable = "avx2,f16c")]
    fn go<E: AvxElem>(
        wt: &mut [f32],
        w: &[E],
        out: usize,
        k: usize,
        w_stride: usize,
    ) -> Result<(), KernelError> {
        if !out.is_multiple_of(8)
            || !k.is_multiple_of(8)
            || wt.len() < mul_c(out, k)?
            || (out > 0 && w.len() < need(out, w_stride, k)?)
            || k > w_stride
        {
            return Err(KernelError::BadLayout);
        }
        for o0 in (0..out).step_by(8) {
            for i0 in (0..k).step_by(8) {
                let mut r = [_mm256_setzero_ps(); 8];
                for (j, rj) in r.iter_mut().enumerate() {
                    let s = (o0 + j) * w_stride + i0;
                    let src = w.get(s..s + 8).ok_or(KernelError::Internal)?;
                    *rj = load8(<&[E; 8]>::try_from(src).map_err(|_| KernelError::Internal)?);
                }
                let c = tr8(r);
                for (i, ci) in c.iter().enumerate() {
                    let d = (i0 + i) * out + o0;
                    let dst = wt.get_mut(d..d + 8).ok_or(KernelError::Internal)?;
                    // SAFETY: `dst` is 8 writable f32.
                    unsafe { _mm256_storeu_ps(dst.as_mut_ptr(), *ci) };
                }
            }
        }
        Ok(())
    }
    // SAFETY: `t` proves AVX2 and F16C.
    unsafe { go(wt, w, out, k, w_stride) }
}

/// The 8 x 8 transpose of rows `r`: lane `i` of output `j` is lane `j` of `r[i]`.
#[target_feature(enable = "avx2")]
#[inline]
fn tr8(r: [__m256; 8]) -> [__m256; 8] {
    let t0 = _mm256_unpacklo_ps(r[0], r[1]);
    let t1 = _mm256_unpackhi_ps(r[0], r[1]);
    let t2 = _mm256_unpacklo_ps(r[2], r[3]);
    let t3 = _mm256_unpackhi_ps(r[2], r[3]);
    let t4 = _mm256_unpacklo_ps(r[4], r[5]);
    let t5 = _mm256_unpackhi_ps(r[4], r[5]);
    let t6 = _mm256_unpacklo_ps(r[6], r[7]);
    let t7 = _mm256_unpackhi_ps(r[6], r[7]);
    let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
    let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
    let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
    let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
    let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
    let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
    let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
    let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
    [
        _mm256_permute2f128_ps::<0x20>(u0, u4),
        _mm256_permute2f128_ps::<0x20>(u1, u5),
        _mm256_permute2f128_ps::<0x20>(u2, u6),
        _mm256_permute2f128_ps::<0x20>(u3, u7),
        _mm256_permute2f128_ps::<0x31>(u0, u4),
        _mm256_permute2f128_ps::<0x31>(u1, u5),
        _mm256_permute2f128_ps::<0x31>(u2, u6),
        _mm256_permute2f128_ps::<0x31>(u3, u7),
    ]
}

/// `sign(x, w)` with the 32 weight bytes read from memory at `w + off` as the operand of
/// `vpsignb` itself: the weights' absolute values stay in registers across the input rows
/// and the weights are read again from L1 per row, so 16 vector registers suffice for four
/// weight rows (a plain load would be merged with the one the absolute values come from,
/// and its register spilled).
///
/// # Safety
/// AVX2 must be present; `w + off .. w + off + 32` must be readable.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn sign_mem(x: __m256i, w: *const i8, off: usize) -> __m256i {
    let r: __m256i;
    // SAFETY: the caller guarantees the 32 bytes; register-only otherwise.
    unsafe {
        core::arch::asm!(
            "vpsignb {r}, {x}, ymmword ptr [{w} + {off}]",
            r = lateout(ymm_reg) r,
            x = in(ymm_reg) x,
            w = in(reg) w,
            off = in(reg) off,
            options(pure, readonly, nostack, preserves_flags),
        );
    }
    r
}

/// The exact sums of one input row's 64-column block (`x0`, `x1`, quantised) with four
/// weight rows (`wp[j] + c`, their absolute values `wa[j]`), as four i32 lanes.
///
/// # Safety
/// AVX2 must be present; each `wp[j] + c .. wp[j] + c + 64` must be readable.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn block4(
    wa: &[(__m256i, __m256i); 4],
    wp: &[*const i8; 4],
    c: usize,
    x0: __m256i,
    x1: __m256i,
) -> __m128i {
    let ones = _mm256_set1_epi16(1);
    let mut v = [_mm256_setzero_si256(); 4];
    for (vj, (&(a0, a1), &p)) in v.iter_mut().zip(wa.iter().zip(wp.iter())) {
        // SAFETY: the caller guarantees both 32-byte halves.
        let (s0, s1) = unsafe { (sign_mem(x0, p, c), sign_mem(x1, p, c + 32)) };
        let p0 = _mm256_maddubs_epi16(a0, s0);
        let p1 = _mm256_maddubs_epi16(a1, s1);
        *vj = _mm256_add_epi32(_mm256_madd_epi16(p0, ones), _mm256_madd_epi16(p1, ones));
    }
    hsum4v(&v)
}

/// The exact sums of one input row's last, partial block (`len < 64` columns at `xp`) with
/// four weight rows (`wp[j] + cb`): 32- and 16-column steps, then the scalar rest.
///
/// # Safety
/// AVX2 must be present; `xp .. xp + len` and each `wp[j] + cb .. wp[j] + cb + len` must be
/// readable.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn partial4(wp: &[*const i8; 4], cb: usize, xp: *const i8, len: usize) -> __m128i {
    let ones = _mm256_set1_epi16(1);
    let mut v = [_mm256_setzero_si256(); 4];
    let mut c = 0;
    if len >= 32 {
        // SAFETY: 32 bytes of the row and of each weight row (len >= 32).
        let x = unsafe { _mm256_loadu_si256(xp.cast()) };
        for (vj, &p) in v.iter_mut().zip(wp.iter()) {
            let w = unsafe { _mm256_loadu_si256(p.add(cb).cast()) };
            let pr = _mm256_maddubs_epi16(_mm256_abs_epi8(w), _mm256_sign_epi8(x, w));
            *vj = _mm256_madd_epi16(pr, ones);
        }
        c = 32;
    }
    let ones16 = _mm_set1_epi16(1);
    let mut h = hsum4v(&v);
    if len - c >= 16 {
        // SAFETY: 16 bytes of the row and of each weight row from column c (c + 16 <= len).
        let x = unsafe { _mm_loadu_si128(xp.add(c).cast()) };
        let mut u = [_mm_setzero_si128(); 4];
        for (uj, &p) in u.iter_mut().zip(wp.iter()) {
            let w = unsafe { _mm_loadu_si128(p.add(cb + c).cast()) };
            let pr = _mm_maddubs_epi16(_mm_abs_epi8(w), _mm_sign_epi8(x, w));
            *uj = _mm_madd_epi16(pr, ones16);
        }
        let s = _mm_hadd_epi32(_mm_hadd_epi32(u[0], u[1]), _mm_hadd_epi32(u[2], u[3]));
        h = _mm_add_epi32(h, s);
        c += 16;
    }
    if c < len {
        // SAFETY: columns c..len of the row and of each weight row (the caller's ranges).
        let (x, w) = unsafe {
            (
                core::slice::from_raw_parts(xp.add(c), len - c),
                wp.map(|p| core::slice::from_raw_parts(p.add(cb + c), len - c)),
            )
        };
        let t = [
            dot_i8(w[0], x),
            dot_i8(w[1], x),
            dot_i8(w[2], x),
            dot_i8(w[3], x),
        ];
        // SAFETY: `t` is 4 readable i32.
        h = _mm_add_epi32(h, unsafe { _mm_loadu_si128(t.as_ptr().cast()) });
    }
    h
}

/// [`DotI8::outputs`] for `G` input rows: the portable loop's values (per output the tile's
/// `t + acc_b * sx_b` over the blocks in order), with the four weight rows' pointers stepped
/// along the outputs and the running sums of the `G` rows held apart from `y` until the
/// group of four outputs is done, so the loop costs no slice set-up or bounds checks per
/// group. Per 64-column block the four weight rows' absolute values are taken once, in eight
/// registers, for all `G` rows ([`block4`]); a last, shorter block takes [`partial4`].
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn i8_outputs<const G: usize>(
    y: &mut [f32],
    q: &[i8],
    xq: &[[i8; CH]; 4],
    sx: &[[f32; NB]; 4],
    n: usize,
    c0: usize,
    r: usize,
    l: &Layout,
) -> Result<(), KernelError> {
    let g = G.min(4);
    if l.out == 0 || g == 0 {
        return Ok(());
    }
    // every weight row `o < out` holds columns `c0..c0 + n`, every output row `r + i < r + g`
    // holds `out` values: checked once here, so the pointer reads below stay in range
    if n > CH
        || q.len() < need(l.out, l.w_stride, c0 + n)?
        || y.len() < need(r + g, l.y_stride, l.out)?
    {
        return Err(KernelError::Internal);
    }
    let full = n / QB;
    let first = c0 == 0;
    let ws = l.w_stride;
    let mut o = 0;
    while o < l.out {
        let m = (l.out - o).min(4);
        // SAFETY: rows `o + min(j, m - 1) < out`, their chunks in range (checked above); a
        // last group of fewer than 4 outputs repeats its last row (results unused).
        let wp: [*const i8; 4] = unsafe {
            let p0 = q.as_ptr().add(o * ws + c0);
            if m == 4 {
                [p0, p0.add(ws), p0.add(2 * ws), p0.add(3 * ws)]
            } else {
                let last = (m - 1) * ws;
                [
                    p0,
                    p0.add(ws.min(last)),
                    p0.add((2 * ws).min(last)),
                    p0.add(last),
                ]
            }
        };
        let mut tv = [_mm_setzero_ps(); G];
        if !first {
            for (i, tvi) in tv.iter_mut().enumerate() {
                // SAFETY: outputs `o..o + m` of row `r + i < r + g` are in `y` (checked above).
                unsafe {
                    let src = y.as_ptr().add((r + i) * l.y_stride + o);
                    if m == 4 {
                        *tvi = _mm_loadu_ps(src);
                    } else {
                        let mut t4 = [0.0f32; 4];
                        core::ptr::copy_nonoverlapping(src, t4.as_mut_ptr(), m);
                        *tvi = _mm_loadu_ps(t4.as_ptr());
                    }
                }
            }
        }
        for b in 0..full {
            let c = b * QB;
            // SAFETY: `c + 64 <= n`: each load reads 32 bytes of a weight row's chunk.
            let wa: [(__m256i, __m256i); 4] = unsafe {
                wp.map(|p| {
                    (
                        _mm256_abs_epi8(_mm256_loadu_si256(p.add(c).cast())),
                        _mm256_abs_epi8(_mm256_loadu_si256(p.add(c + 32).cast())),
                    )
                })
            };
            for (i, tvi) in tv.iter_mut().enumerate() {
                // (`i < G <= 4`: both always there)
                let (Some(xi), Some(sxi)) = (xq.get(i), sx.get(i)) else {
                    continue;
                };
                // SAFETY: `c + 64 <= n <= CH`: two 32-byte loads inside the row, and the
                // weight rows' blocks as above.
                let s = unsafe {
                    let p = xi.as_ptr().add(c);
                    let (x0, x1) = (
                        _mm256_loadu_si256(p.cast()),
                        _mm256_loadu_si256(p.add(32).cast()),
                    );
                    block4(&wa, &wp, c, x0, x1)
                };
                let sb = sxi.get(b).copied().unwrap_or(0.0);
                let acc = _mm_mul_ps(_mm_cvtepi32_ps(s), _mm_set1_ps(sb));
                *tvi = if first && b == 0 {
                    acc
                } else {
                    _mm_add_ps(*tvi, acc)
                };
            }
        }
        if full * QB < n {
            let cb = full * QB;
            let len = n - cb;
            for ((tvi, xi), sxi) in tv.iter_mut().zip(xq.iter()).zip(sx.iter()) {
                // weights first: `|w|` is the unsigned operand, exact for a stored -128 as well
                // SAFETY: columns `cb..n` of the row (n <= CH) and of each weight row's chunk
                // (checked above).
                let a = unsafe { partial4(&wp, cb, xi.as_ptr().add(cb), len) };
                let sb = sxi.get(full).copied().unwrap_or(0.0);
                let acc = _mm_mul_ps(_mm_cvtepi32_ps(a), _mm_set1_ps(sb));
                *tvi = if first && full == 0 {
                    acc
                } else {
                    _mm_add_ps(*tvi, acc)
                };
            }
        }
        for (i, tvi) in tv.iter().enumerate() {
            // SAFETY: outputs `o..o + m` of row `r + i < r + g` are in `y` (checked above).
            unsafe {
                let d = y.as_mut_ptr().add((r + i) * l.y_stride + o);
                if m == 4 {
                    _mm_storeu_ps(d, *tvi);
                } else {
                    let mut t4 = [0.0f32; 4];
                    _mm_storeu_ps(t4.as_mut_ptr(), *tvi);
                    core::ptr::copy_nonoverlapping(t4.as_ptr(), d, m);
                }
            }
        }
        o += 4;
    }
    Ok(())
}

/// [`max_rows`] for 64-wide rows on AVX2: the 64 running maxima stay in eight registers
/// while the rows stream through `vmaxps(v, out)`, which is `if v > out { v } else { out }`
/// lane by lane.
pub(super) fn max_rows64(
    t: Avx2,
    out: &mut [f32],
    src: &[f32],
    rows: &[u32],
) -> Result<(), KernelError> {
    let _ = t;
    #[target_feature(enable = "avx2")]
    fn go(out: &mut [f32; 64], src: &[f32], rows: &[u32]) -> Result<(), KernelError> {
        let mut m: [__m256; 8] = core::array::from_fn(|i| {
            // SAFETY: `out` is 64 readable f32; lanes 8 i .. 8 i + 8.
            unsafe { _mm256_loadu_ps(out.as_ptr().add(8 * i)) }
        });
        for &r in rows {
            let s = r as usize * 64;
            let row = src.get(s..s + 64).ok_or(KernelError::BadLayout)?;
            for (i, mi) in m.iter_mut().enumerate() {
                // SAFETY: `row` is 64 readable f32; lanes 8 i .. 8 i + 8.
                let v = unsafe { _mm256_loadu_ps(row.as_ptr().add(8 * i)) };
                *mi = _mm256_max_ps(v, *mi);
            }
        }
        for (i, mi) in m.iter().enumerate() {
            // SAFETY: `out` is 64 writable f32.
            unsafe { _mm256_storeu_ps(out.as_mut_ptr().add(8 * i), *mi) };
        }
        Ok(())
    }
    let out: &mut [f32; 64] = out.try_into().map_err(|_| KernelError::BadLayout)?;
    // SAFETY: an `Avx2` exists only where `detect` found AVX2.
    unsafe { go(out, src, rows) }
}

/// [`axpy`] on AVX2: [`axpy_portable`]'s loop compiled for 8 lanes (the same multiply and add
/// per element).
pub(super) fn axpy(t: Avx2, y: &mut [f32], a: f32, x: &[f32]) {
    let _ = t;
    #[target_feature(enable = "avx2")]
    fn go(y: &mut [f32], a: f32, x: &[f32]) {
        axpy_portable(y, a, x);
    }
    // SAFETY: an `Avx2` exists only where `detect` found AVX2.
    unsafe { go(y, a, x) }
}
