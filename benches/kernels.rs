//! Criterion benchmarks of the linear kernels (`kernels::linear`, `linear_t`, and `linear_w`
//! with f16 weights) for the shapes the networks use; throughput in multiply-accumulates.
//! (Replaces the ad-hoc `runtime/examples/kernel_bench.rs` timer.)

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use structformer_runtime::kernels::{linear, linear_t, linear_w, Wt};

const SHAPES: [(usize, usize, usize); 6] =
    [(1024, 64, 64), (1024, 6, 64), (32, 192, 256), (20, 256, 768), (17, 512, 256), (1, 256, 768)];

fn benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("linear");
    g.sample_size(20);
    for &(rows, k, out) in &SHAPES {
        let x: Vec<f32> = (0..rows * k).map(|i| (i % 7) as f32 * 0.1).collect();
        let w: Vec<f32> = (0..out * k).map(|i| (i % 5) as f32 * 0.01).collect();
        let w16: Vec<u16> = w.iter().map(|v| half::f16::from_f32(*v).to_bits()).collect();
        let b = vec![0.1f32; out];
        let mut y = vec![0.0f32; rows * out];
        let id = format!("{rows}x{k}x{out}");
        g.throughput(Throughput::Elements((rows * k * out) as u64));
        g.bench_function(BenchmarkId::new("f32", &id), |bn| {
            bn.iter(|| linear(&mut y, black_box(&x), &w, Some(&b), rows, k, out).unwrap())
        });
        g.bench_function(BenchmarkId::new("f32_transposed", &id), |bn| {
            bn.iter(|| linear_t(&mut y, black_box(&x), &w, Some(&b), rows, k, out).unwrap())
        });
        g.bench_function(BenchmarkId::new("f16", &id), |bn| {
            bn.iter(|| linear_w(&mut y, black_box(&x), Wt::f16(&w16), Some(&b), rows, k, out).unwrap())
        });
    }
    g.finish();
}

criterion_group!(kernel_benches, benches);
criterion_main!(kernel_benches);
