//! Profiling helper: runs only the selection network (11 objects) many times.
#[path = "../tests/common/mod.rs"]
mod common;
use common::*;
use structformer_runtime::{Model, ObjectCloud};

fn main() {
    let iters: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(20);
    let cfg = config(structformer_runtime::NetworkKind::Selection, 1, 32, 1024);
    let bytes = build(&[cfg], 1);
    let buf = Aligned::new(&bytes);
    let model = Model::load(buf.bytes()).unwrap();
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut rng = Rng(7);
    let objs: Vec<_> = (0..11)
        .map(|i| object(&mut rng, 1024, [0.3 + 0.05 * i as f32, -0.2, 0.05], 0.04))
        .collect();
    let clouds: Vec<ObjectCloud<'_>> = objs
        .iter()
        .map(|(x, c)| ObjectCloud {
            xyz: x,
            rgb: Some(c),
        })
        .collect();
    let t = std::time::Instant::now();
    for _ in 0..iters {
        std::hint::black_box(
            model
                .select(&mut arena, &clouds, &[3, 0, 0, 0, 0, 0, 0, 0, 0])
                .unwrap(),
        );
    }
    println!(
        "{:.3} ms per object",
        t.elapsed().as_secs_f64() * 1e3 / (iters * 11) as f64
    );
}
