//! The ordered, box-pruned searches against plain ones in original order, on clouds full of
//! ties and degenerate shapes.

use super::*;
use core::cell::Cell;

const N: usize = 203;

/// FPS as the contract states it: scalar running minimum in original order, first index of
/// the largest.
fn fps_plain(p: &Soa<'_>, s: usize, out: &mut [u32]) {
    let n = p.len();
    let mut d = [f32::INFINITY; N];
    let mut far = 0usize;
    for got in out.iter_mut().take(s) {
        *got = far as u32;
        let c = p.get(far).unwrap();
        for (j, dj) in d[..n].iter_mut().enumerate() {
            *dj = dj.min(dist2(&p.get(j).unwrap(), &c));
        }
        let mut best = 0;
        for j in 1..n {
            if d[j] > d[best] {
                best = j;
            }
        }
        far = best;
    }
}

/// The k nearest by sorting every key `(distance bits, index)`, sorted by index.
fn knn_plain(p: &Soa<'_>, c: &[f32; 3], k: usize, want: &mut [u32]) {
    let n = p.len();
    let mut keys = [0u64; N];
    for (j, kk) in keys[..n].iter_mut().enumerate() {
        *kk = ((dist2(&p.get(j).unwrap(), c).to_bits() as u64) << 32) | j as u64;
    }
    keys[..n].sort_unstable();
    for (w, kk) in want.iter_mut().zip(keys.iter()).take(k) {
        *w = *kk as u32;
    }
    want[..k].sort_unstable();
}

/// Every kind of cloud the study of worst cases uses, `n` points in `flat` (x, y, z thirds).
fn cloud(kind: usize, n: usize, flat: &mut [f32; 3 * N]) {
    let mut st = 11u32 + kind as u32;
    let mut rnd = || {
        st = st.wrapping_mul(1664525).wrapping_add(1013904223);
        st >> 8
    };
    for j in 0..n {
        let v: [f32; 3] = match kind {
            // coarse values: many exact duplicates and distance ties
            0 => core::array::from_fn(|_| (rnd() % 7) as f32 * 0.5 - 1.0),
            // smooth random
            1 => core::array::from_fn(|_| (rnd() % 100_000) as f32 * 1e-5 - 0.5),
            // all points equal
            2 => [0.25, -0.5, 1.0],
            // collinear
            3 => {
                let t = (rnd() % 1000) as f32 * 1e-3;
                [t, 2.0 * t, -t]
            }
            // 3 distinct points resampled
            4 => [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 2.0]][rnd() as usize % 3],
            // a 1 cm lattice
            5 => [
                (j % 6) as f32 * 0.01,
                ((j / 6) % 6) as f32 * 0.01,
                (j / 36) as f32 * 0.01,
            ],
            // extreme legal coordinates
            _ => core::array::from_fn(|_| if rnd() % 2 == 0 { 1e4 } else { -1e4 }),
        };
        for a in 0..3 {
            flat[a * n + j] = v[a];
        }
    }
}

#[test]
fn ordered_fps_and_knn_equal_the_plain_searches() {
    for kind in 0..7 {
        for n in [1usize, 7, 8, 9, 64, N] {
            let mut flat = [0.0f32; 3 * N];
            cloud(kind, n, &mut flat);
            let p = Soa::from_flat(&flat[..3 * n], n).unwrap();
            let mut storage = [0.0f32; 12 * N];
            let peak = Cell::new(0);
            let mut a = Arena::new(&mut storage, &peak);
            assert!(order_floats(n).unwrap() + n + fps_scratch_floats(n).unwrap() <= 12 * N);
            let ord = order_points(&p, &mut a).unwrap();
            let s = n.min(40);
            let (mut got, mut want) = ([0u32; 40], [0u32; 40]);
            let mut dist = [0.0f32; N];
            let mut scratch = [0.0f32; 2 * N];
            fps(&ord, &mut dist, &mut scratch, &mut got[..s]).unwrap();
            fps_plain(&p, s, &mut want);
            assert_eq!(got[..s], want[..s], "fps: kind {kind} n {n}");
            for ci in 0..n {
                let c = p.get(ci).unwrap();
                for k in [1usize, 7, 16, 32] {
                    let k = k.min(n);
                    let mut out = [0u32; MAX_NEIGHBOURS];
                    let start = ord.pos_of[ci].to_bits() as usize;
                    let cnt = knn(&ord, start, &c, k, &mut out, &mut scratch).unwrap();
                    assert_eq!(cnt, k);
                    out[..k].sort_unstable();
                    let mut want = [0u32; 32];
                    knn_plain(&p, &c, k, &mut want);
                    assert_eq!(
                        out[..k],
                        want[..k],
                        "knn: kind {kind} n {n} centre {ci} k {k}"
                    );
                }
            }
        }
    }
}

#[test]
fn fps_ties_and_order() {
    // points on a line: 0, 1, 2, 3 ; FPS from 0 picks 3 (farthest), then 1 or 2 tie (d=1 each) -> 1
    let flat = [0.0, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let pts = Soa::from_flat(&flat, 4).unwrap();
    let mut storage = [0.0f32; 64];
    let peak = Cell::new(0);
    let mut a = Arena::new(&mut storage, &peak);
    let ord = order_points(&pts, &mut a).unwrap();
    let mut dist = [0.0f32; 4];
    let mut scratch = [0.0f32; 2];
    let mut out = [0u32; 3];
    fps(&ord, &mut dist, &mut scratch, &mut out).unwrap();
    assert_eq!(out, [0, 3, 1]);
}

#[test]
fn knn_ties_lower_index() {
    // centre at 0; points at distances 1,1,0,2,1
    let flat = [
        1.0, -1.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    ];
    let pts = Soa::from_flat(&flat, 5).unwrap();
    let mut storage = [0.0f32; 64];
    let peak = Cell::new(0);
    let mut a = Arena::new(&mut storage, &peak);
    let ord = order_points(&pts, &mut a).unwrap();
    let mut out = [0u32; MAX_NEIGHBOURS];
    let mut s = [0.0f32; 1];
    for (k, want) in [(3usize, &[0u32, 1, 2][..]), (4, &[0, 1, 2, 4][..])] {
        let start = ord.pos_of[2].to_bits() as usize;
        let n = knn(&ord, start, &[0.0, 0.0, 0.0], k, &mut out, &mut s).unwrap();
        assert_eq!(n, k);
        out[..k].sort_unstable();
        assert_eq!(&out[..k], want);
    }
}

#[test]
fn center_is_f64_mean() {
    let xyz = [[1.0f32, 2.0, 3.0], [2.0, 4.0, 6.0], [0.1, 0.2, 0.3]];
    let c = center(&xyz);
    let e = ((1.0f64 + 2.0 + 0.1f32 as f64) / 3.0) as f32;
    assert_eq!(c[0].to_bits(), e.to_bits());
}
