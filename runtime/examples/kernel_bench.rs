//! Micro-benchmark of `kernels::linear` for the shapes the networks use.
use std::time::Instant;
use structformer_runtime::kernels::{linear, linear_t};

fn main() {
    for &(rows, k, out) in &[
        (1024usize, 64usize, 64usize),
        (32, 64, 64),
        (1024, 6, 64),
        (1024, 3, 64),
        (32, 192, 256),
        (20, 256, 768),
        (17, 256, 768),
        (17, 512, 256),
        (1, 256, 768),
        (1, 512, 256),
    ] {
        let x: Vec<f32> = (0..rows * k).map(|i| (i % 7) as f32 * 0.1).collect();
        let w: Vec<f32> = (0..out * k).map(|i| (i % 5) as f32 * 0.01).collect();
        let b = vec![0.1f32; out];
        let mut y = vec![0.0f32; rows * out];
        let reps = (200_000_000 / (rows * k * out)).max(1);
        let t = Instant::now();
        for _ in 0..reps {
            linear(&mut y, std::hint::black_box(&x), &w, Some(&b), rows, k, out).unwrap();
        }
        let s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        for _ in 0..reps {
            linear_t(&mut y, std::hint::black_box(&x), &w, Some(&b), rows, k, out).unwrap();
        }
        let s2 = t.elapsed().as_secs_f64();
        println!(
            "rows {rows:5} k {k:4} out {out:4}: {:.2} GMAC/s  (transposed form {:.2})",
            (reps * rows * k * out) as f64 / s / 1e9,
            (reps * rows * k * out) as f64 / s2 / 1e9
        );
    }
}
