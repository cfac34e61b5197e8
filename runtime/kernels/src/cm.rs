//! 32-bit Arm (the Cortex-M firmware): the float linear kernel arranged for a core with 32
//! single FPU registers and no vector unit.
//!
//! - The portable kernels pass over one weight row with four input rows (or one input row
//!   with four weight rows), keeping 8 lane accumulators per row: 32 accumulators, which on a
//!   Cortex-M7 spill to the stack on every multiply-add. Here those passes take two rows
//!   (16 accumulators plus 8 weights or inputs: no spills).
//! - A stored f16 or int8 weight row is converted to f32 once per call, into a stack buffer,
//!   instead of once per pass: f16 conversion is integer code here (about 14 instructions a
//!   weight; the FPU's `vcvtb` would need the `sreg` asm class, which stable rustc allows only
//!   with the unstable `vfp2` feature on this target).
//!
//! Each output is still exactly `dot_g`'s arithmetic on the dequantised row (the same lanes,
//! tail and reduction tree, then the row's `post`), so the bits are the portable path's.
//!
//! With the feature `armv7em` (Cortex-M4/M7; stable `cfg` cannot see a 32-bit Arm core's
//! DSP extension, so the firmware opts in), int8 x int8 dot products use `smlad`.

use super::dot::dot_g;
#[cfg(not(feature = "armv7em"))]
use super::int8::{linear_i8, PortableI8};
use super::lanes::*;
use super::linear::{check_layout, linear_core, Kern};
use super::*;
use crate::KernelError;

/// Longest weight row converted into the stack buffer (2 KiB); longer rows take the
/// two-row passes on the stored weights.
const ROW: usize = 512;

/// `linear_ex_w` on 32-bit Arm: the weight type matched once, as `PerType` does on the other
/// paths. f32 weights need no conversion, so they take the two-row passes directly.
pub(super) fn linear(
    y: &mut [f32],
    x: &[f32],
    w: Wt<'_>,
    bias: Option<&[f32]>,
    l: Layout,
) -> Result<(), KernelError> {
    match w {
        Wt::Float(FloatWt::F32(w)) => linear_core(Cm, y, x, w, |_| Some(DF32), bias, l),
        Wt::Float(FloatWt::F16(w)) => linear_cm(y, x, w, |_| Some(DF16), bias, l),
        #[cfg(feature = "armv7em")]
        Wt::I8 { q, scales } => linear_i8_dsp(y, x, q, scales, bias, l),
        #[cfg(not(feature = "armv7em"))]
        Wt::I8 { q, scales } => linear_i8(PortableI8, y, x, q, scales, bias, l),
        Wt::I8F32 { q, scales } => linear_cm(y, x, q, |o| scales.get(o).map(|&s| DI8(s)), bias, l),
    }
}

/// `linear_ex_w` for f16 and dequantised-int8 weights on 32-bit Arm (see the module
/// comment); the same checks and results as `linear_core`.
pub(super) fn linear_cm<D: Deq, F: Fn(usize) -> Option<D>>(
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
    if l.rows < 2 || l.k > ROW {
        return linear_core(Cm, y, x, w, deq, bias, l);
    }
    if deq(l.out - 1).is_none() {
        return Err(KernelError::BadLayout);
    }
    // past the checks above, every index below is in range: `Internal` marks the unreachable
    let row = |r: usize| -> &[f32] { x.get(r * l.x_stride..r * l.x_stride + l.k).unwrap_or(&[]) };
    let mut buf = [0.0f32; ROW];
    let wf = buf.get_mut(..l.k).ok_or(KernelError::Internal)?;
    for o in 0..l.out {
        let d = deq(o).ok_or(KernelError::Internal)?;
        let wrow = w
            .get(o * l.w_stride..o * l.w_stride + l.k)
            .ok_or(KernelError::Internal)?;
        // the row's values as `dot_g` converts them (chunks of 8, then the tail)
        let (wc, wr) = (wrow.chunks_exact(8), wrow.chunks_exact(8).remainder());
        let (fc, fr) = wf
            .split_at_mut_checked(l.k - wr.len())
            .ok_or(KernelError::Internal)?;
        for (f8, w8) in fc.chunks_exact_mut(8).zip(wc) {
            if let (Ok(f8), Some(w8)) = (<&mut [f32; 8]>::try_from(f8), arr8g(w8)) {
                *f8 = d.deq8(w8);
            }
        }
        for (f, e) in fr.iter_mut().zip(wr) {
            *f = d.deq1(*e);
        }
        let wf: &[f32] = wf;
        let b = bias.and_then(|b| b.get(o).copied()).unwrap_or(0.0);
        let mut r = 0;
        while r < l.rows {
            let two = r + 1 < l.rows;
            let v = dot_x2(DF32, wf, row(r), row(if two { r + 1 } else { r }));
            for (i, v) in v.iter().enumerate().take(if two { 2 } else { 1 }) {
                let dst = y
                    .get_mut((r + i) * l.y_stride + o)
                    .ok_or(KernelError::Internal)?;
                *dst = d.post(*v) + b;
            }
            r += 2;
        }
    }
    Ok(())
}

/// The 32-bit Arm grouping of the float dot products (see the module comment).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Cm;

impl<D: Deq> Kern<D> for Cm {
    #[inline]
    fn one(self, d: D, w: &[D::E], x: &[f32]) -> f32 {
        dot_g(d, w, x)
    }
    #[inline]
    fn x4(self, d: D, w: &[D::E], x: [&[f32]; 4]) -> [f32; 4] {
        let a = dot_x2(d, w, x[0], x[1]);
        let b = dot_x2(d, w, x[2], x[3]);
        [a[0], a[1], b[0], b[1]]
    }
    #[inline]
    fn w4(self, x: &[f32], d: [D; 4], w: [&[D::E]; 4]) -> [f32; 4] {
        let a = dot_w2(x, [d[0], d[1]], [w[0], w[1]]);
        let b = dot_w2(x, [d[2], d[3]], [w[2], w[3]]);
        [a[0], a[1], b[0], b[1]]
    }
}

/// Two dot products of one weight row with two input rows (each of length `w.len()`), each
/// equal to `dot_g(d, w, x_r)` bit for bit.
#[inline(never)]
fn dot_x2<D: Deq>(d: D, w: &[D::E], x0: &[f32], x1: &[f32]) -> [f32; 2] {
    let mut a0 = [0.0f32; 8];
    let mut a1 = [0.0f32; 8];
    let wc = w.chunks_exact(8);
    let c0 = x0.chunks_exact(8);
    let c1 = x1.chunks_exact(8);
    let (wr, r0, r1) = (wc.remainder(), c0.remainder(), c1.remainder());
    for ((w8, v0), v1) in wc.zip(c0).zip(c1) {
        let Some(w8) = arr8g(w8) else { continue };
        let w8 = d.deq8(w8);
        lanes(&mut a0, &w8, arr8(v0));
        lanes(&mut a1, &w8, arr8(v1));
    }
    let (t, tn) = deq_tail(d, wr);
    let t = t.get(..tn).unwrap_or(&[]);
    tail(&mut a0, t, r0);
    tail(&mut a1, t, r1);
    [reduce(&a0), reduce(&a1)]
}

/// Two dot products of one input row with two weight rows (each with its own dequantiser),
/// each equal to `dot_g(d[i], w[i], x)` bit for bit.
#[inline(never)]
fn dot_w2<D: Deq>(x: &[f32], d: [D; 2], w: [&[D::E]; 2]) -> [f32; 2] {
    let mut a0 = [0.0f32; 8];
    let mut a1 = [0.0f32; 8];
    let xc = x.chunks_exact(8);
    let c0 = w[0].chunks_exact(8);
    let c1 = w[1].chunks_exact(8);
    let (xr, r0, r1) = (xc.remainder(), c0.remainder(), c1.remainder());
    for ((x8, v0), v1) in xc.zip(c0).zip(c1) {
        let x8 = arr8(x8);
        let (Some(v0), Some(v1)) = (arr8g(v0), arr8g(v1)) else {
            continue;
        };
        lanes(&mut a0, &d[0].deq8(v0), x8);
        lanes(&mut a1, &d[1].deq8(v1), x8);
    }
    for (a, (dd, r)) in [&mut a0, &mut a1]
        .into_iter()
        .zip(d.into_iter().zip([r0, r1]))
    {
        let (t, tn) = deq_tail(dd, r);
        tail(a, t.get(..tn).unwrap_or(&[]), xr);
    }
    [reduce(&a0), reduce(&a1)]
}

/// The int8 dot products by the Armv7E-M DSP extension (feature `armv7em`): `sxtb16` unpacks
/// bytes 0 and 2 (or, rotated, 1 and 3) of a word into two signed halfwords, and `smlad` adds
/// both halfword products to an i32. The sums are exact integers, so they equal the portable
/// `dot_i8` whatever the order (the firmware's golden digests check it on the board).
#[cfg(feature = "armv7em")]
mod dsp {
    #![allow(unsafe_code)]

    /// Bytes 0 and 2 of `v`, sign-extended into the two halfwords.
    #[inline(always)]
    pub(super) fn sxtb16(v: u32) -> u32 {
        let r: u32;
        // SAFETY: one register-only DSP instruction (no memory, stack or flags); every
        // Armv7E-M core has it, which the `armv7em` feature promises.
        unsafe {
            core::arch::asm!("sxtb16 {r}, {v}", r = lateout(reg) r, v = in(reg) v, options(pure, nomem, nostack, preserves_flags))
        };
        r
    }

    /// Bytes 1 and 3 of `v`, sign-extended into the two halfwords.
    #[inline(always)]
    pub(super) fn sxtb16_ror8(v: u32) -> u32 {
        let r: u32;
        // SAFETY: as in `sxtb16`.
        unsafe {
            core::arch::asm!("sxtb16 {r}, {v}, ror #8", r = lateout(reg) r, v = in(reg) v, options(pure, nomem, nostack, preserves_flags))
        };
        r
    }

    /// `a[i] += Σ_g Σ_k w[g][k] * x_ik` over the groups `g` both hold, where `x[g]` holds
    /// input row `i`'s four quantised values of group `g` sign-extended as
    /// `[2i] = (v0, v2), [2i + 1] = (v1, v3)`: per group one weight word loaded and
    /// extended, four `ldrd` and eight `smlad`, two groups per iteration (32 instructions
    /// with the loop's, for 32 multiply-accumulates; an odd last group alone). Written as
    /// assembly because the compiler's allocation of this loop kept 4 of its 11 live values
    /// on the stack (32 instructions a group).
    #[inline(always)]
    pub(super) fn dot_groups(w: &[[i8; 4]], x: &[[u32; 8]], a: &mut [i32; 4]) {
        let n = w.len().min(x.len());
        if n == 0 {
            return;
        }
        let [mut a0, mut a1, mut a2, mut a3] = *a;
        let pairs = n / 2;
        let (mut wp, mut xp) = (w.as_ptr(), x.as_ptr());
        if pairs > 0 {
            let end = wp.wrapping_add(2 * pairs);
            // SAFETY: as below, for the first `2 * pairs <= n` groups; the pointers come out
            // at group `2 * pairs`.
            unsafe {
                core::arch::asm!(
                    "2:",
                    "ldr {wo}, [{wp}], #4",
                    "sxtb16 {we}, {wo}",
                    "sxtb16 {wo}, {wo}, ror #8",
                    "ldrd {t0}, {t1}, [{xp}], #8",
                    "smlad {a0}, {we}, {t0}, {a0}",
                    "smlad {a0}, {wo}, {t1}, {a0}",
                    "ldrd {t0}, {t1}, [{xp}], #8",
                    "smlad {a1}, {we}, {t0}, {a1}",
                    "smlad {a1}, {wo}, {t1}, {a1}",
                    "ldrd {t0}, {t1}, [{xp}], #8",
                    "smlad {a2}, {we}, {t0}, {a2}",
                    "smlad {a2}, {wo}, {t1}, {a2}",
                    "ldrd {t0}, {t1}, [{xp}], #8",
                    "smlad {a3}, {we}, {t0}, {a3}",
                    "smlad {a3}, {wo}, {t1}, {a3}",
                    "ldr {wo}, [{wp}], #4",
                    "sxtb16 {we}, {wo}",
                    "sxtb16 {wo}, {wo}, ror #8",
                    "ldrd {t0}, {t1}, [{xp}], #8",
                    "smlad {a0}, {we}, {t0}, {a0}",
                    "smlad {a0}, {wo}, {t1}, {a0}",
                    "ldrd {t0}, {t1}, [{xp}], #8",
                    "smlad {a1}, {we}, {t0}, {a1}",
                    "smlad {a1}, {wo}, {t1}, {a1}",
                    "ldrd {t0}, {t1}, [{xp}], #8",
                    "smlad {a2}, {we}, {t0}, {a2}",
                    "smlad {a2}, {wo}, {t1}, {a2}",
                    "ldrd {t0}, {t1}, [{xp}], #8",
                    "smlad {a3}, {we}, {t0}, {a3}",
                    "smlad {a3}, {wo}, {t1}, {a3}",
                    "cmp {wp}, {end}",
                    "bne 2b",
                    wp = inout(reg) wp,
                    xp = inout(reg) xp,
                    end = in(reg) end,
                    a0 = inout(reg) a0,
                    a1 = inout(reg) a1,
                    a2 = inout(reg) a2,
                    a3 = inout(reg) a3,
                    we = out(reg) _,
                    wo = out(reg) _,
                    t0 = out(reg) _,
                    t1 = out(reg) _,
                    options(readonly, nostack),
                );
            }
        }
        // an odd last group: the same loop body once (written in Rust with `smlad` calls it
        // cost the firmware 11 M more instructions per scene, through the register
        // allocation of the pair loop above)
        if n % 2 == 1 {
            let end = wp.wrapping_add(1);
            // SAFETY: the loop reads the last word of `w` (4-byte loads, which Armv7-M
            // performs unaligned) and the last group of 32 bytes of `x` (word-aligned `ldrd`),
            // and writes only registers; `smlad` may set the sticky Q flag, which nothing
            // reads (sums < 2^24).
            unsafe {
                core::arch::asm!(
                    "2:",
                    "ldr {wo}, [{wp}], #4",
                    "sxtb16 {we}, {wo}",
                    "sxtb16 {wo}, {wo}, ror #8",
                    "ldrd {t0}, {t1}, [{xp}], #8",
                    "smlad {a0}, {we}, {t0}, {a0}",
                    "smlad {a0}, {wo}, {t1}, {a0}",
                    "ldrd {t0}, {t1}, [{xp}], #8",
                    "smlad {a1}, {we}, {t0}, {a1}",
                    "smlad {a1}, {wo}, {t1}, {a1}",
                    "ldrd {t0}, {t1}, [{xp}], #8",
                    "smlad {a2}, {we}, {t0}, {a2}",
                    "smlad {a2}, {wo}, {t1}, {a2}",
                    "ldrd {t0}, {t1}, [{xp}], #8",
                    "smlad {a3}, {we}, {t0}, {a3}",
                    "smlad {a3}, {wo}, {t1}, {a3}",
                    "cmp {wp}, {end}",
                    "bne 2b",
                    wp = inout(reg) wp => _,
                    xp = inout(reg) xp => _,
                    end = in(reg) end,
                    a0 = inout(reg) a0,
                    a1 = inout(reg) a1,
                    a2 = inout(reg) a2,
                    a3 = inout(reg) a3,
                    we = out(reg) _,
                    wo = out(reg) _,
                    t0 = out(reg) _,
                    t1 = out(reg) _,
                    options(readonly, nostack),
                );
            }
        }
        *a = [a0, a1, a2, a3];
    }

    /// [`dot_groups`] for input row 0 alone (a group of one row: a decoder step at B = 1):
    /// two groups per iteration, each one weight word loaded and extended, one `ldrd` of the
    /// row's two extended words and two `smlad` (14 instructions for 8 multiply-accumulates,
    /// where the four-row loop spends 17 on 4 useful ones); an odd last group in Rust.
    #[inline(always)]
    pub(super) fn dot_groups1(w: &[[i8; 4]], x: &[[u32; 8]], a: &mut i32) {
        let n = w.len().min(x.len());
        let pairs = n / 2;
        let mut a0 = *a;
        if pairs > 0 {
            let (wp, xp) = (w.as_ptr(), x.as_ptr());
            let end = wp.wrapping_add(2 * pairs);
            // SAFETY: the loop reads `2 * pairs <= n` words from `w` (4-byte `ldr`, which
            // Armv7-M performs unaligned) and the first 8 bytes of as many 32-byte groups of
            // `x` (word-aligned `ldrd`), and writes only registers; Q as in `dot_groups`.
            unsafe {
                core::arch::asm!(
                    "2:",
                    "ldr {w0}, [{wp}], #4",
                    "ldr {w1}, [{wp}], #4",
                    "sxtb16 {e0}, {w0}",
                    "sxtb16 {w0}, {w0}, ror #8",
                    "sxtb16 {e1}, {w1}",
                    "sxtb16 {w1}, {w1}, ror #8",
                    "ldrd {t0}, {t1}, [{xp}], #32",
                    "smlad {a0}, {e0}, {t0}, {a0}",
                    "smlad {a0}, {w0}, {t1}, {a0}",
                    "ldrd {t0}, {t1}, [{xp}], #32",
                    "smlad {a0}, {e1}, {t0}, {a0}",
                    "smlad {a0}, {w1}, {t1}, {a0}",
                    "cmp {wp}, {end}",
                    "bne 2b",
                    wp = inout(reg) wp => _,
                    xp = inout(reg) xp => _,
                    end = in(reg) end,
                    a0 = inout(reg) a0,
                    w0 = out(reg) _,
                    w1 = out(reg) _,
                    e0 = out(reg) _,
                    e1 = out(reg) _,
                    t0 = out(reg) _,
                    t1 = out(reg) _,
                    options(readonly, nostack),
                );
            }
        }
        if let (true, Some(wl), Some(xl)) = (n % 2 == 1, w.get(n - 1), x.get(n - 1)) {
            let ww = super::word(wl);
            a0 = smlad(sxtb16_ror8(ww), xl[1], smlad(sxtb16(ww), xl[0], a0));
        }
        *a = a0;
    }

    /// [`dot_groups`] for input rows 0 and 1 (a group of two rows): per group one weight word
    /// loaded and extended, two `ldrd` and four `smlad` (12 instructions for 8
    /// multiply-accumulates, where the four-row loop spends 17).
    #[inline(always)]
    pub(super) fn dot_groups2(w: &[[i8; 4]], x: &[[u32; 8]], a: &mut [i32; 4]) {
        let n = w.len().min(x.len());
        if n == 0 {
            return;
        }
        let (wp, xp) = (w.as_ptr(), x.as_ptr());
        let end = wp.wrapping_add(n);
        let [mut a0, mut a1, _, _] = *a;
        // SAFETY: the loop reads `n` words from `w` (unaligned `ldr`) and the first 16 bytes
        // of `n` 32-byte groups of `x` (word-aligned `ldrd`), and writes only registers.
        unsafe {
            core::arch::asm!(
                "2:",
                "ldr {wo}, [{wp}], #4",
                "sxtb16 {we}, {wo}",
                "sxtb16 {wo}, {wo}, ror #8",
                "ldrd {t0}, {t1}, [{xp}]",
                "smlad {a0}, {we}, {t0}, {a0}",
                "smlad {a0}, {wo}, {t1}, {a0}",
                "ldrd {t0}, {t1}, [{xp}, #8]",
                "smlad {a1}, {we}, {t0}, {a1}",
                "smlad {a1}, {wo}, {t1}, {a1}",
                "add {xp}, {xp}, #32",
                "cmp {wp}, {end}",
                "bne 2b",
                wp = inout(reg) wp => _,
                xp = inout(reg) xp => _,
                end = in(reg) end,
                a0 = inout(reg) a0,
                a1 = inout(reg) a1,
                we = out(reg) _,
                wo = out(reg) _,
                t0 = out(reg) _,
                t1 = out(reg) _,
                options(readonly, nostack),
            );
        }
        a[0] = a0;
        a[1] = a1;
    }

    /// `acc + a.lo * b.lo + a.hi * b.hi` (signed halfwords). It sets the Q flag on signed
    /// overflow, which these sums (`< 2^24`) never reach; nothing reads Q.
    #[inline(always)]
    pub(super) fn smlad(a: u32, b: u32, acc: i32) -> i32 {
        let r: i32;
        // SAFETY: as in `sxtb16`; Q is a sticky status bit no code here depends on.
        unsafe {
            core::arch::asm!("smlad {r}, {a}, {b}, {c}", r = lateout(reg) r, a = in(reg) a, b = in(reg) b, c = in(reg) acc, options(pure, nomem, nostack))
        };
        r
    }
}

#[cfg(feature = "armv7em")]
#[inline(always)]
fn word(b: &[i8; 4]) -> u32 {
    u32::from_le_bytes([b[0] as u8, b[1] as u8, b[2] as u8, b[3] as u8])
}

/// The first `b.len()` (at most 4) bytes of `b` as a word, zero above.
#[cfg(feature = "armv7em")]
#[inline(always)]
fn tail_word(b: &[i8]) -> u32 {
    let mut w = [0i8; 4];
    for (d, &v) in w.iter_mut().zip(b) {
        *d = v;
    }
    word(&w)
}

/// Column groups (4 columns each) in one chunk of the activation buffer.
#[cfg(feature = "armv7em")]
const GROUPS: usize = CH / 4;

/// `linear_i8` arranged for the DSP extension, with the same quantisation, exact sums and
/// epilogue (so the same bits): up to four input rows are quantised a chunk at a time and
/// stored already sign-extended for `smlad`, interleaved by column group, so that the inner
/// loop over one weight row loads each weight word once, extends it (two `sxtb16`) and
/// multiplies it with the four rows' extended words (four `ldrd`, eight `smlad`): 15
/// instructions for 16 multiply-accumulates, 11 registers live, where four weight rows
/// against one input row needed 23 and spilled.
#[cfg(feature = "armv7em")]
fn linear_i8_dsp(
    y: &mut [f32],
    x: &[f32],
    q: &[i8],
    scales: &[f32],
    bias: Option<&[f32]>,
    l: Layout,
) -> Result<(), KernelError> {
    use super::int8::{quantise, scale_rows, CH, NB, QB};
    if !check_layout(&l, x.len(), q.len(), y.len(), bias)? {
        return Ok(());
    }
    if scales.len() < l.out {
        return Err(KernelError::BadLayout);
    }
    // xe[c / 4] = [row 0 bytes 0, 2; row 0 bytes 1, 3; row 1 ...; row 3 bytes 1, 3] of the
    // quantised columns c..c + 4 (rows past the group's last hold stale values, unused)
    let mut xe = [[0u32; 8]; GROUPS];
    let mut qb = [0i8; QB];
    let mut sx = [[0.0f32; NB]; 4];
    let mut r = 0;
    while r < l.rows {
        let g = (l.rows - r).min(4);
        let mut c0 = 0;
        while c0 < l.k || (c0 == 0 && l.k == 0) {
            let n = (l.k - c0).min(CH);
            let nb = n.div_ceil(QB);
            for i in 0..g {
                let s = (r + i) * l.x_stride + c0;
                let xr = x.get(s..s + n).ok_or(KernelError::Internal)?;
                for (b, sb) in sx[i].iter_mut().enumerate().take(nb) {
                    let (b0, b1) = (b * QB, (b * QB + QB).min(n));
                    let (Some(qv), Some(xb)) = (qb.get_mut(..b1 - b0), xr.get(b0..b1)) else {
                        break;
                    };
                    *sb = quantise(qv, xb);
                    for (q4, e) in qv.chunks(4).zip(xe.iter_mut().skip(b0 / 4)) {
                        let w = tail_word(q4);
                        e[2 * i] = dsp::sxtb16(w);
                        e[2 * i + 1] = dsp::sxtb16_ror8(w);
                    }
                }
            }
            for o in 0..l.out {
                let s = o * l.w_stride + c0;
                let wr = q.get(s..s + n).ok_or(KernelError::Internal)?;
                // t = Σ_b acc_b * sx_b, blocks in column order, continued across chunks
                let mut t = [0.0f32; 4];
                if c0 > 0 {
                    for (i, ti) in t.iter_mut().enumerate().take(g) {
                        *ti = *y
                            .get((r + i) * l.y_stride + o)
                            .ok_or(KernelError::Internal)?;
                    }
                }
                for b in 0..nb {
                    let (b0, b1) = (b * QB, (b * QB + QB).min(n));
                    let (Some(wb), Some(xb)) = (wr.get(b0..b1), xe.get(b0 / 4..b1.div_ceil(4)))
                    else {
                        break;
                    };
                    let acc = dot_block(wb, xb, g);
                    for ((ti, &a), sxi) in t.iter_mut().zip(&acc).zip(&sx) {
                        let v = a as f32 * sxi[b];
                        *ti = if c0 == 0 && b == 0 { v } else { *ti + v };
                    }
                }
                for (i, ti) in t.iter().enumerate().take(g) {
                    *y.get_mut((r + i) * l.y_stride + o)
                        .ok_or(KernelError::Internal)? = *ti;
                }
            }
            c0 += CH;
        }
        scale_rows(y, &l, r..r + g, scales, bias)?;
        r += g;
    }
    Ok(())
}

/// One block's exact sums of a weight row `w` with the first `g` of the four extended input
/// rows `x` (one entry per 4 columns; a last partial group's missing weights count as zero).
#[cfg(feature = "armv7em")]
#[inline(always)]
fn dot_block(w: &[i8], x: &[[u32; 8]], g: usize) -> [i32; 4] {
    let (wc, wt) = w.as_chunks::<4>();
    let mut a = [0i32; 4];
    // rows past the group's last are not read back (their sums may be left at zero)
    match g {
        1 => dsp::dot_groups1(wc, x, &mut a[0]),
        2 => dsp::dot_groups2(wc, x, &mut a),
        _ => dsp::dot_groups(wc, x, &mut a),
    }
    if let (false, Some(e)) = (wt.is_empty(), x.get(wc.len())) {
        let ww = tail_word(wt);
        let (we, wo) = (dsp::sxtb16(ww), dsp::sxtb16_ror8(ww));
        for (i, ai) in a.iter_mut().enumerate() {
            *ai = dsp::smlad(wo, e[2 * i + 1], dsp::smlad(we, e[2 * i], *ai));
        }
    }
    a
}

/// [`linear_t`] on a Cortex-M4F/M7 FPU (feature `armv7em`, hard-float ABI): blocks of 4 rows
/// x 4 outputs in 16 FPU registers, per column one `vldm` of the 4 rows' inputs (transposed
/// once per row block into a stack buffer), one `vldm` of the 4 weights and 16 `vmla`, two
/// columns per loop iteration (38 instructions for 32 multiply-accumulates; the compiled
/// 2 x 8 block takes about 58). `vmla` rounds the product before the add, as Rust's
/// `acc + x * w` does, and each output starts at `0.0` and sums its columns in order, then
/// `+ bias` (or `+ 0.0`): the portable bits. Rows past the last 4, outputs past the last 4
/// and `k > 64` take the portable source.
#[cfg(all(feature = "armv7em", target_abi = "eabihf"))]
pub(super) fn linear_t_vfp(
    y: &mut [f32],
    x: &[f32],
    wt: &[f32],
    bias: Option<&[f32]>,
    rows: usize,
    k: usize,
    out: usize,
) -> Result<(), KernelError> {
    use super::linear_t::{check_t, linear_t_core, tail_outputs};
    const KMAX: usize = 64;
    if rows < 4 || out < 4 || k == 0 || k > KMAX {
        return linear_t_core(y, x, wt, bias, rows, k, out);
    }
    if !check_t(y.len(), x.len(), wt.len(), bias, rows, k, out)? {
        return Ok(());
    }
    let full = rows / 4 * 4;
    let blocks = out / 4;
    let zeros = [0.0f32; 16];
    let mut xt = [0.0f32; 4 * KMAX];
    for r0 in (0..full).step_by(4) {
        for r in 0..4 {
            let xr = x
                .get((r0 + r) * k..(r0 + r + 1) * k)
                .ok_or(KernelError::Internal)?;
            for (i, &v) in xr.iter().enumerate() {
                *xt.get_mut(i * 4 + r).ok_or(KernelError::Internal)? = v;
            }
        }
        for ob in 0..blocks {
            let o0 = ob * 4;
            let mut t = [0.0f32; 16];
            vfp::block4x4(
                &xt,
                wt.get(o0..).ok_or(KernelError::Internal)?,
                k,
                out,
                &zeros,
                &mut t,
            );
            for r in 0..4 {
                let d0 = (r0 + r) * out + o0;
                let d = y.get_mut(d0..d0 + 4).ok_or(KernelError::Internal)?;
                let tr = t.get(r * 4..r * 4 + 4).ok_or(KernelError::Internal)?;
                for (j, (dv, &tv)) in d.iter_mut().zip(tr).enumerate() {
                    let b = bias.and_then(|b| b.get(o0 + j).copied()).unwrap_or(0.0);
                    *dv = tv + b;
                }
            }
        }
        tail_outputs(y, x, wt, bias, r0..r0 + 4, k, out, blocks * 4)?;
    }
    if full < rows {
        let (xs, ys) = (x.get(full * k..), y.get_mut(full * out..));
        let (xs, ys) = xs.zip(ys).ok_or(KernelError::Internal)?;
        return linear_t_core(ys, xs, wt, bias, rows - full, k, out);
    }
    Ok(())
}

#[cfg(all(feature = "armv7em", target_abi = "eabihf"))]
mod vfp {
    #![allow(unsafe_code)]

    /// `t[4 r + j] = 0.0 + Σ_i xt[4 i + r] * w[i * out + j]` (in order of `i`, each product
    /// rounded before its add) for `r, j < 4`: one 4 x 4 block of [`super::linear_t_vfp`].
    /// Two columns per loop iteration (an odd first one alone, entering the loop's second
    /// half). The FPU registers it uses (s0-s31) are saved and restored inside the block,
    /// since stable Rust cannot name them as operands on this target.
    #[inline(always)]
    pub(super) fn block4x4(
        xt: &[f32],
        w: &[f32],
        k: usize,
        out: usize,
        zeros: &[f32; 16],
        t: &mut [f32; 16],
    ) {
        // the reads below: `4 k` inputs and, per column `i`, weights `i * out .. + 4`
        if k == 0 || xt.len() < 4 * k || out < 4 || w.len() < (k - 1) * out + 4 {
            return;
        }
        let ws = out * 4;
        // SAFETY: the loop reads `4 k` floats from `xt` and 4 floats at `w + i * out` for
        // `i < k` (checked above), 16 from `zeros`, writes 16 to `t`, and restores every FPU
        // register it touches; the stack is used only by the balanced vpush / vpop.
        unsafe {
            core::arch::asm!(
                "vpush {{d0-d15}}",
                "vldmia {zp}, {{s0-s15}}",
                // an odd first column alone: loaded as the second of a pair
                "cmp {odd}, #0",
                "beq 2f",
                "vldmia {xp}!, {{s28-s31}}",
                "vldmia {wp}, {{s24-s27}}",
                "add {wp}, {wp}, {ws}",
                "b 3f",
                // two columns per iteration: column i into s20-s23 / s16-s19, i + 1 into
                // s28-s31 / s24-s27, each output's adds still in the order of i
                "2:",
                "vldmia {xp}!, {{s20-s23}}",
                "vldmia {wp}, {{s16-s19}}",
                "add {wp}, {wp}, {ws}",
                "vldmia {xp}!, {{s28-s31}}",
                "vldmia {wp}, {{s24-s27}}",
                "add {wp}, {wp}, {ws}",
                "vmla.f32 s0, s20, s16",
                "vmla.f32 s1, s20, s17",
                "vmla.f32 s2, s20, s18",
                "vmla.f32 s3, s20, s19",
                "vmla.f32 s4, s21, s16",
                "vmla.f32 s5, s21, s17",
                "vmla.f32 s6, s21, s18",
                "vmla.f32 s7, s21, s19",
                "vmla.f32 s8, s22, s16",
                "vmla.f32 s9, s22, s17",
                "vmla.f32 s10, s22, s18",
                "vmla.f32 s11, s22, s19",
                "vmla.f32 s12, s23, s16",
                "vmla.f32 s13, s23, s17",
                "vmla.f32 s14, s23, s18",
                "vmla.f32 s15, s23, s19",
                "3:",
                "vmla.f32 s0, s28, s24",
                "vmla.f32 s1, s28, s25",
                "vmla.f32 s2, s28, s26",
                "vmla.f32 s3, s28, s27",
                "vmla.f32 s4, s29, s24",
                "vmla.f32 s5, s29, s25",
                "vmla.f32 s6, s29, s26",
                "vmla.f32 s7, s29, s27",
                "vmla.f32 s8, s30, s24",
                "vmla.f32 s9, s30, s25",
                "vmla.f32 s10, s30, s26",
                "vmla.f32 s11, s30, s27",
                "vmla.f32 s12, s31, s24",
                "vmla.f32 s13, s31, s25",
                "vmla.f32 s14, s31, s26",
                "vmla.f32 s15, s31, s27",
                "subs {n}, {n}, #1",
                "bne 2b",
                "vstmia {tp}, {{s0-s15}}",
                "vpop {{d0-d15}}",
                xp = inout(reg) xt.as_ptr() => _,
                wp = inout(reg) w.as_ptr() => _,
                ws = in(reg) ws,
                n = inout(reg) k.div_ceil(2) => _,
                odd = in(reg) k % 2,
                zp = in(reg) zeros.as_ptr(),
                tp = in(reg) t.as_mut_ptr(),
            );
        }
    }
}
