//! Criterion benchmarks of the linear kernels (`kernels::linear`, `linear_t`, and `linear_w`
//! with f16 weights, int8 weights computed in int8, and int8 weights with f32 activations) for
//! the shapes the networks use; throughput in multiply-accumulates.
//! `STRUCTFORMER_PORTABLE=1` times the portable kernels instead of the CPU's SIMD path.
//! (Replaces the ad-hoc `runtime/examples/kernel_bench.rs` timer.)

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use structformer_runtime::kernels::{force_portable, linear, linear_t, linear_w, simd_path, Wt};

const SHAPES: [(usize, usize, usize); 6] = [
    (1024, 64, 64),
    (1024, 6, 64),
    (32, 192, 256),
    (20, 256, 768),
    (17, 512, 256),
    (1, 256, 768),
];

fn benches(c: &mut Criterion) {
    force_portable(std::env::var_os("STRUCTFORMER_PORTABLE").is_some_and(|v| v == "1"));
    eprintln!("kernels: {}", simd_path());
    let mut g = c.benchmark_group("linear");
    g.sample_size(20);
    for &(rows, k, out) in &SHAPES {
        let x: Vec<f32> = (0..rows * k).map(|i| (i % 7) as f32 * 0.1).collect();
        let w: Vec<f32> = (0..out * k).map(|i| (i % 5) as f32 * 0.01).collect();
        let w16: Vec<u16> = w
            .iter()
            .map(|v| half::f16::from_f32(*v).to_bits())
            .collect();
        let q: Vec<i8> = (0..out * k).map(|i| (i % 11) as i8 - 5).collect();
        let sc = vec![0.01f32; out];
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
            bn.iter(|| {
                linear_w(&mut y, black_box(&x), Wt::f16(&w16), Some(&b), rows, k, out).unwrap()
            })
        });
        g.bench_function(BenchmarkId::new("int8", &id), |bn| {
            bn.iter(|| {
                linear_w(
                    &mut y,
                    black_box(&x),
                    Wt::I8 { q: &q, scales: &sc },
                    Some(&b),
                    rows,
                    k,
                    out,
                )
                .unwrap()
            })
        });
        g.bench_function(BenchmarkId::new("int8_f32_activations", &id), |bn| {
            bn.iter(|| {
                linear_w(
                    &mut y,
                    black_box(&x),
                    Wt::I8F32 { q: &q, scales: &sc },
                    Some(&b),
                    rows,
                    k,
                    out,
                )
                .unwrap()
            })
        });
    }
    g.finish();
}

criterion_group!(kernel_benches, benches);
criterion_main!(kernel_benches);
