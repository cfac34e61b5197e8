//! Kernel tests: the lane order, the linear kernels and the quantised paths.

use super::*;
use crate::KernelError;

mod basic {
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
            Err(KernelError::BadLayout)
        );
        // a stride shorter than the row, a short bias, weight rows past the end
        let l = Layout {
            rows: 1,
            k: 2,
            out: 2,
            x_stride: 1,
            w_stride: 2,
            y_stride: 2,
        };
        assert_eq!(
            linear_ex_w(&mut y, &[0.0; 4], Wt::f32(&[0.0; 4]), None, l),
            Err(KernelError::BadLayout)
        );
        assert_eq!(
            linear(&mut y, &[0.0; 2], &[0.0; 4], Some(&[0.0]), 1, 2, 2),
            Err(KernelError::BadLayout)
        );
        assert_eq!(
            Wt::f32(&[0.0; 4]).rows(1, 2, 2).map(|_| ()),
            Err(KernelError::BadLayout)
        );
        // nothing to compute is not an error
        assert_eq!(linear(&mut y, &[], &[], None, 0, 2, 2), Ok(()));
    }
}

mod quant {
    extern crate std;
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

    /// f16 gives the f32 kernel's bits on the converted matrix, and int8 with f32 activations
    /// those on `q as f32` times each row's scale, for every row grouping path (4-row, 2/3-row, 1-row x 4 outputs, 1-row tail) and a column view.
    #[test]
    fn quantised_kernels_equal_f32_on_converted_weights() {
        let mut r = rnd_state(99);
        for &(rows, k, out) in &[
            (1usize, 13usize, 7usize),
            (5, 64, 9),
            (7, 33, 4),
            (3, 8, 16),
            (1, 256, 13),
            (6, 20, 5),
        ] {
            let x: [f32; 7 * 256] = core::array::from_fn(|_| r() as f32 / 16777216.0 - 0.5);
            let q: [i8; 16 * 256] = core::array::from_fn(|_| (r() % 255) as i32 as i8 ^ 0x40);
            let h: [u16; 16 * 256] = core::array::from_fn(|_| (r() as u16 & 0x3fff) | 0x2000);
            let scales: [f32; 16] = core::array::from_fn(|_| r() as f32 / 1e9);
            let b: [f32; 16] = core::array::from_fn(|_| r() as f32 / 16777216.0);
            for wt in [
                Wt::I8 {
                    q: &q,
                    scales: &scales,
                },
                Wt::I8F32 {
                    q: &q,
                    scales: &scales,
                },
                Wt::f16(&h),
            ] {
                let is_i8 = matches!(wt, Wt::I8 { .. });
                let mut deq = [0.0f32; 16 * 256];
                for o in 0..out {
                    for i in 0..k {
                        deq[o * k + i] = match wt {
                            Wt::I8 { q, scales } | Wt::I8F32 { q, scales } => {
                                q[o * k + i] as f32 * scales[o]
                            }
                            Wt::Float(FloatWt::F16(h)) => {
                                half::f16::from_bits(h[o * k + i]).to_f32()
                            }
                            Wt::Float(FloatWt::F32(w)) => w[o * k + i],
                        };
                    }
                }
                let mut y = [0.0f32; 7 * 16];
                let mut e = [0.0f32; 7 * 16];
                linear_w(&mut y, &x, wt, Some(&b), rows, k, out).unwrap();
                if let Wt::I8F32 { q, scales } = wt {
                    // f32 lanes over `q as f32`, then each row's dot product times its scale
                    let raw: std::vec::Vec<f32> = q[..out * k].iter().map(|&v| v as f32).collect();
                    linear(&mut e, &x, &raw, None, rows, k, out).unwrap();
                    for r in 0..rows {
                        for o in 0..out {
                            e[r * out + o] = e[r * out + o] * scales[o] + b[o];
                        }
                    }
                } else {
                    linear(&mut e, &x, &deq, Some(&b), rows, k, out).unwrap();
                }
                // `I8` computes in int8 (tested against `int8_ref::reference` below)
                if !is_i8 {
                    assert!(
                        y.iter().zip(&e).all(|(a, b)| a.to_bits() == b.to_bits()),
                        "{rows} {k} {out}"
                    );
                }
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
        let x = [1.0f32, -2.0, 0.5, 3.0, 0.0, 1.5, -0.25, 2.0];
        let mut y = [0.0f32; 4];
        let l = Layout {
            rows: 1,
            k: 8,
            out: 4,
            x_stride: 8,
            w_stride: 16,
            y_stride: 4,
        };
        let w = Wt::I8 { q: &q, scales: &s }.skip_cols(8).unwrap();
        linear_ex_w(&mut y, &x, w, None, l).unwrap();
        let wq: std::vec::Vec<i8> = (0..4)
            .flat_map(|o| q[o * 16 + 8..o * 16 + 16].iter().copied())
            .collect();
        let want = int8_ref::reference(&x, &wq, &s, None, 1, 8, 4);
        assert_eq!(
            y.map(f32::to_bits).to_vec(),
            want.iter()
                .map(|v| v.to_bits())
                .collect::<std::vec::Vec<_>>()
        );
        // missing scales are an error, not a panic
        assert_eq!(
            linear_w(
                &mut y,
                &x,
                Wt::I8 {
                    q: &q,
                    scales: &s[..2]
                },
                None,
                1,
                8,
                4
            ),
            Err(KernelError::BadLayout)
        );
    }
}

/// The int8 kernel against its specification, written out independently: per row and block of
/// `QB` columns `s = max|x| / 127`, `q = rint(x * (127 / max|x|))` clamped to ±127 (zeros and
/// `s = 0` where `max|x| < 2^-120`); exact
/// integer sums; `y = (Σ_b acc_b as f32 * s_b) * sw + bias`.
mod int8_ref {
    extern crate std;
    use super::*;
    use std::vec::Vec;

    pub(super) fn reference(
        x: &[f32],
        q: &[i8],
        sw: &[f32],
        bias: Option<&[f32]>,
        rows: usize,
        k: usize,
        out: usize,
    ) -> Vec<f32> {
        let mut y = std::vec![0.0f32; rows * out];
        for r in 0..rows {
            let xr = &x[r * k..r * k + k];
            let blocks: Vec<(usize, f32, Vec<i8>)> = (0..k.div_ceil(QB))
                .map(|b| {
                    let xb = &xr[b * QB..(b * QB + QB).min(k)];
                    let m = xb.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                    if m < 2f32.powi(-120) {
                        return (b * QB, 0.0, std::vec![0; xb.len()]);
                    }
                    let inv = 127.0 / m;
                    (
                        b * QB,
                        m / 127.0,
                        xb.iter()
                            .map(|v| libm::rintf(v * inv).clamp(-127.0, 127.0) as i8)
                            .collect(),
                    )
                })
                .collect();
            for o in 0..out {
                let mut t = 0.0f32;
                for (bi, (c0, s, xq)) in blocks.iter().enumerate() {
                    let acc: i64 = xq
                        .iter()
                        .enumerate()
                        .map(|(i, &v)| v as i64 * q[o * k + c0 + i] as i64)
                        .sum();
                    let v = acc as i32 as f32 * s;
                    t = if bi == 0 { v } else { t + v };
                }
                y[r * out + o] = t * sw[o] + bias.map_or(0.0, |b| b[o]);
            }
        }
        y
    }

    pub(super) fn rnd_state(seed: u32) -> impl FnMut() -> u32 {
        let mut s = seed;
        move || {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            s >> 8
        }
    }

    /// Shapes covering every row grouping (1, 2, 3, 4, 4 + tail), SIMD tails (k around 8, 16,
    /// 32), short last blocks of every SIMD step (32, 16, scalar: k = 100, 122, 240) and several
    /// blocks (k > QB).
    pub(super) const SHAPES: [(usize, usize, usize); 14] = [
        (1, 1, 1),
        (1, 7, 5),
        (2, 8, 3),
        (3, 9, 4),
        (4, 31, 7),
        (5, 32, 9),
        (6, 33, 2),
        (9, 64, 5),
        (1, 100, 13),
        (2, 122, 5),
        (5, 240, 9),
        (7, 513, 3),
        (2, 1030, 6),
        (5, 1536, 2),
    ];

    #[test]
    fn int8_kernel_matches_its_specification() {
        let mut r = rnd_state(7);
        for &(rows, k, out) in &SHAPES {
            let x: Vec<f32> = (0..rows * k)
                .map(|i| {
                    if i % 97 == 5 {
                        0.0
                    } else {
                        r() as f32 / 4e6 - 2.0
                    }
                })
                .collect();
            let q: Vec<i8> = (0..out * k).map(|_| r() as u8 as i8).collect(); // includes -128
            let sw: Vec<f32> = (0..out).map(|_| r() as f32 / 1e9).collect();
            let b: Vec<f32> = (0..out).map(|_| r() as f32 / 1e7).collect();
            let mut y = std::vec![0.0f32; rows * out];
            linear_w(
                &mut y,
                &x,
                Wt::I8 { q: &q, scales: &sw },
                Some(&b),
                rows,
                k,
                out,
            )
            .unwrap();
            let want = reference(&x, &q, &sw, Some(&b), rows, k, out);
            for (i, (a, e)) in y.iter().zip(&want).enumerate() {
                assert_eq!(
                    a.to_bits(),
                    e.to_bits(),
                    "{rows} {k} {out} at {i}: {a} vs {e}"
                );
            }
            // an all-zero input gives exactly the bias
            let z = std::vec![0.0f32; rows * k];
            linear_w(
                &mut y,
                &z,
                Wt::I8 { q: &q, scales: &sw },
                Some(&b),
                rows,
                k,
                out,
            )
            .unwrap();
            assert!(y
                .chunks(out)
                .all(|row| row.iter().zip(&b).all(|(a, b)| a.to_bits() == b.to_bits())));
        }
    }
}

/// Every SIMD path this CPU has gives the portable path's bits, for every weight type, on
/// random shapes with tails and strides.
mod simd_paths {
    extern crate std;
    use super::int8_ref::{rnd_state, SHAPES};
    use super::*;
    use std::vec::Vec;

    fn check(run: impl Fn(&mut [f32], &[f32], Wt<'_>, Layout) -> Result<(), KernelError>) -> usize {
        let mut r = rnd_state(31);
        let mut n = 0;
        for &(rows, k, out) in &SHAPES {
            for pad in [0usize, 3] {
                let l = Layout {
                    rows,
                    k,
                    out,
                    x_stride: k + pad,
                    w_stride: k + 2 * pad,
                    y_stride: out + pad,
                };
                let x: Vec<f32> = (0..rows * l.x_stride)
                    .map(|_| r() as f32 / 4e6 - 2.0)
                    .collect();
                let w: Vec<f32> = (0..out * l.w_stride)
                    .map(|_| r() as f32 / 8e6 - 1.0)
                    .collect();
                let h: Vec<u16> = (0..out * l.w_stride)
                    .map(|_| (r() as u16 & 0x3fff) | 0x2000 | ((r() as u16 & 1) << 15))
                    .collect();
                let q: Vec<i8> = (0..out * l.w_stride).map(|_| r() as u8 as i8).collect();
                let sw: Vec<f32> = (0..out).map(|_| r() as f32 / 1e9).collect();
                for wt in [
                    Wt::f32(&w),
                    Wt::f16(&h),
                    Wt::I8 { q: &q, scales: &sw },
                    Wt::I8F32 { q: &q, scales: &sw },
                ] {
                    let mut a = std::vec![0.0f32; rows * l.y_stride];
                    let mut e = std::vec![0.0f32; rows * l.y_stride];
                    run(&mut a, &x, wt, l).unwrap();
                    linear_ex_w_portable(&mut e, &x, wt, None, l).unwrap();
                    assert!(
                        a.iter().zip(&e).all(|(a, e)| a.to_bits() == e.to_bits()),
                        "{wt:?} {l:?}"
                    );
                    n += 1;
                }
            }
        }
        n
    }

    #[test]
    fn every_path_equals_the_portable_one() {
        // the dispatching entry point, whatever it picks on this CPU
        assert!(check(|y, x, w, l| linear_ex_w(y, x, w, None, l)) > 0);
        #[cfg(target_arch = "x86_64")]
        if let Some(t) = x86::detect() {
            check(|y, x, w, l| match w {
                Wt::Float(FloatWt::F32(w)) => linear_core(t, y, x, w, |_| Some(DF32), None, l),
                Wt::Float(FloatWt::F16(w)) => linear_core(t, y, x, w, |_| Some(DF16), None, l),
                Wt::I8 { q, scales } => linear_i8(t, y, x, q, scales, None, l),
                Wt::I8F32 { q, scales } => {
                    linear_core(t, y, x, q, |o| scales.get(o).map(|&s| DI8(s)), None, l)
                }
            });
            // F16C converts every bit pattern as `f16_to_f32` does
            for h0 in (0..=u16::MAX).step_by(8) {
                let h: [u16; 8] = core::array::from_fn(|i| h0 + i as u16);
                let got = x86::f16x8(t, &h);
                for i in 0..8 {
                    assert_eq!(
                        got[i].to_bits(),
                        f16_to_f32(h[i]).to_bits(),
                        "{:#06x}",
                        h[i]
                    );
                }
            }
        } else {
            std::eprintln!("no AVX2/F16C on this CPU: only the portable path tested");
        }
        #[cfg(target_arch = "aarch64")]
        {
            let t = arm::Neon::new();
            check(|y, x, w, l| match w {
                Wt::Float(FloatWt::F32(w)) => linear_core(t, y, x, w, |_| Some(DF32), None, l),
                Wt::Float(FloatWt::F16(w)) => {
                    linear_core(Portable, y, x, w, |_| Some(DF16), None, l)
                }
                Wt::I8 { q, scales } => linear_i8(t, y, x, q, scales, None, l),
                Wt::I8F32 { q, scales } => linear_core(
                    Portable,
                    y,
                    x,
                    q,
                    |o| scales.get(o).map(|&s| DI8(s)),
                    None,
                    l,
                ),
            });
            match arm::detect_dotprod() {
                Some(d) => {
                    check(|y, x, w, l| match w {
                        Wt::I8 { q, scales } => linear_i8(d, y, x, q, scales, None, l),
                        _ => linear_ex_w_portable(y, x, w, None, l),
                    });
                }
                None => std::eprintln!("no FEAT_DotProd on this CPU: the sdot path not tested"),
            }
        }
    }

    /// `axpy` on the dispatching path against the portable loop, for rows on both sides of
    /// the SIMD threshold and unequal lengths.
    #[test]
    fn axpy_equals_the_portable_one() {
        let mut r = rnd_state(9);
        for (ny, nx) in [
            (7usize, 7usize),
            (16, 16),
            (30, 30),
            (64, 64),
            (65, 40),
            (33, 70),
        ] {
            let x: Vec<f32> = (0..nx).map(|_| r() as f32 / 4e6 - 2.0).collect();
            let y0: Vec<f32> = (0..ny).map(|_| r() as f32 / 4e6 - 2.0).collect();
            let a = r() as f32 / 8e6 - 1.0;
            let (mut got, mut want) = (y0.clone(), y0.clone());
            axpy(&mut got, a, &x);
            for (d, v) in want.iter_mut().zip(&x) {
                *d += a * *v;
            }
            assert!(got
                .iter()
                .zip(&want)
                .all(|(g, w)| g.to_bits() == w.to_bits()));
        }
    }

    /// The running maxima over gathered rows on the dispatching path against the portable
    /// select, with signed zeros, NaN and infinities among the values (their order decides
    /// which zero or NaN survives, so it must be the same select in the same order).
    #[test]
    fn max_rows_equals_the_portable_select() {
        let mut r = rnd_state(5);
        let specials = [
            0.0f32,
            -0.0,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            1.0,
            -1.0,
        ];
        let src: Vec<f32> = (0..40 * 64)
            .map(|_| {
                let v = r();
                if v.is_multiple_of(5) {
                    specials[(v as usize / 5) % specials.len()]
                } else {
                    v as f32 / 4e6 - 2.0
                }
            })
            .collect();
        for width in [64usize, 16, 3] {
            let n = src.len() / width;
            let rows: Vec<u32> = (0..32).map(|_| r() % n as u32).collect();
            for init in [f32::NEG_INFINITY, -0.0, 0.0, f32::NAN] {
                let mut got = std::vec![init; width];
                max_rows(&mut got, &src, &rows, width).unwrap();
                let mut want = std::vec![init; width];
                for &row in &rows {
                    for (c, o) in want.iter_mut().enumerate() {
                        let v = src[row as usize * width + c];
                        *o = if v > *o { v } else { *o };
                    }
                }
                assert!(
                    got.iter()
                        .zip(&want)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "width {width}, init {init}"
                );
            }
        }
        let mut o = [0.0f32; 64];
        assert_eq!(
            max_rows(&mut o, &src, &[40], 64),
            Err(KernelError::BadLayout)
        );
        assert_eq!(
            max_rows(&mut o[..8], &src, &[0], 64),
            Err(KernelError::BadLayout)
        );
    }

    /// The dispatching transpose (8 x 8 register blocks on AVX2 where the sizes allow) against
    /// the portable element loop, for f32 and f16 weights, packed and strided.
    #[test]
    fn transposes_equal_the_portable_one() {
        let mut r = rnd_state(47);
        for &(out, k, stride) in &[
            (8usize, 8usize, 8usize),
            (64, 64, 128),
            (16, 24, 24),
            (64, 6, 6),
            (12, 8, 8),
        ] {
            let w: Vec<f32> = (0..out * stride).map(|_| r() as f32 / 8e6 - 1.0).collect();
            let h: Vec<u16> = (0..out * stride).map(|_| r() as u16).collect();
            for wt in [Wt::f32(&w), Wt::f16(&h)] {
                let mut a = std::vec![0.0f32; out * k];
                let mut e = std::vec![0.0f32; out * k];
                transpose_w(&mut a, wt, out, k, stride).unwrap();
                match wt {
                    Wt::Float(FloatWt::F32(w)) => {
                        transpose_core(&mut e, w, |_| Some(DF32), out, k, stride)
                    }
                    Wt::Float(FloatWt::F16(w)) => {
                        transpose_core(&mut e, w, |_| Some(DF16), out, k, stride)
                    }
                    _ => unreachable!(),
                }
                .unwrap();
                assert!(
                    a.iter().zip(&e).all(|(a, e)| a.to_bits() == e.to_bits()),
                    "{wt:?} {out} {k} {stride}"
                );
            }
        }
    }

    #[test]
    fn force_portable_switches_the_path() {
        // (other tests may run meanwhile: every path gives the same bits, so they cannot tell)
        force_portable(true);
        assert_eq!(simd_path(), "portable");
        force_portable(false);
        if cfg!(target_arch = "aarch64") {
            assert!(simd_path().starts_with("neon"), "{}", simd_path());
        }
    }
}
