//! Kernel tests: the lane order, the linear kernels and the quantised paths.

use super::*;
use crate::error::Error;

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
            Err(Error::Internal)
        );
    }
}

mod quant {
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

    /// Every weight type gives the f32 kernel's bits on the dequantised matrix, for every
    /// row grouping path (4-row, 2/3-row, 1-row x 4 outputs, 1-row tail) and a column view.
    #[test]
    fn quantised_kernels_equal_f32_on_dequantised_weights() {
        let mut r = rnd_state(99);
        for &(rows, k, out) in &[(1usize, 13usize, 7usize), (5, 64, 9), (7, 33, 4), (3, 8, 16), (1, 256, 13), (6, 20, 5)] {
            let x: [f32; 7 * 256] = core::array::from_fn(|_| r() as f32 / 16777216.0 - 0.5);
            let q: [i8; 16 * 256] = core::array::from_fn(|_| (r() % 255) as i32 as i8 ^ 0x40);
            let h: [u16; 16 * 256] = core::array::from_fn(|_| (r() as u16 & 0x3fff) | 0x2000);
            let scales: [f32; 16] = core::array::from_fn(|_| r() as f32 / 1e9);
            let b: [f32; 16] = core::array::from_fn(|_| r() as f32 / 16777216.0);
            for wt in [Wt::I8 { q: &q, scales: &scales }, Wt::f16(&h)] {
                let mut deq = [0.0f32; 16 * 256];
                for o in 0..out {
                    for i in 0..k {
                        deq[o * k + i] = match wt {
                            Wt::I8 { q, scales } => q[o * k + i] as f32 * scales[o],
                            Wt::Float(FloatWt::F16(h)) => half::f16::from_bits(h[o * k + i]).to_f32(),
                            Wt::Float(FloatWt::F32(w)) => w[o * k + i],
                        };
                    }
                }
                let mut y = [0.0f32; 7 * 16];
                let mut e = [0.0f32; 7 * 16];
                linear_w(&mut y, &x, wt, Some(&b), rows, k, out).unwrap();
                linear(&mut e, &x, &deq, Some(&b), rows, k, out).unwrap();
                assert!(y.iter().zip(&e).all(|(a, b)| a.to_bits() == b.to_bits()), "{rows} {k} {out}");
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
        let x = [1.0f32; 8];
        let mut y = [0.0f32; 4];
        let l = Layout { rows: 1, k: 8, out: 4, x_stride: 8, w_stride: 16, y_stride: 4 };
        let w = Wt::I8 { q: &q, scales: &s }.skip_cols(8).unwrap();
        linear_ex_w(&mut y, &x, w, None, l).unwrap();
        for o in 0..4 {
            let want: f32 = (0..8).map(|i| q[o * 16 + 8 + i] as f32 * s[o]).sum();
            assert_eq!(y[o], want);
        }
        // missing scales are an error, not a panic
        assert_eq!(
            linear_w(&mut y, &x, Wt::I8 { q: &q, scales: &s[..2] }, None, 1, 8, 4),
            Err(Error::Internal)
        );
    }
}
