//! Timing of the full pipeline on a synthetic model in the original configuration
//! (8 layers, ff 32 / 512, 1024 points; selection on 11 objects, pose on 7 query + 5 others).
//! Run: `cargo run --release -p structformer-runtime --example bench`
#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use common::*;
use structformer_runtime::{Model, ObjectCloud, PoseOutput, Sampling};

fn main() {
    let iters: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(5);
    let bytes = build(&original_configs(), 1);
    let buf = Aligned::new(&bytes);
    let t = Instant::now();
    let model = Model::load(buf.bytes()).expect("load");
    println!(
        "Model::load (CRC + header + tensor resolution): {:.1} ms",
        t.elapsed().as_secs_f64() * 1e3
    );
    let arena_bytes = model.arena_bytes();
    println!(
        "model file: {} bytes; arena_bytes(): {} ({:.1} KiB)",
        bytes.len(),
        arena_bytes,
        arena_bytes as f64 / 1024.0
    );
    let mut arena = vec![0u8; arena_bytes];
    let mut rng = Rng(7);
    let objs: Vec<_> = (0..12)
        .map(|i| {
            object(
                &mut rng,
                1024,
                [0.3 + 0.05 * i as f32, -0.2 + 0.03 * i as f32, 0.05],
                0.04,
            )
        })
        .collect();
    let clouds: Vec<ObjectCloud<'_>> = objs
        .iter()
        .map(|(x, c)| ObjectCloud {
            xyz: x,
            rgb: Some(c),
        })
        .collect();
    let sentence9 = [3, 8, 0, 0, 9, 11, 0, 0, 0];
    let sentence5 = [3, 8, 0, 0, 9];
    let mut best = [f64::MAX; 4];
    for _ in 0..iters {
        let t0 = Instant::now();
        let sel = model
            .select(&mut arena, &clouds[..11], &sentence9)
            .expect("select");
        let t1 = Instant::now();
        let pose = model
            .generate_poses(&mut arena, &clouds[..7], &clouds[7..12], &sentence5)
            .expect("pose");
        let t2 = Instant::now();
        let mut outs = vec![PoseOutput::default(); 4];
        model
            .generate_poses_into(
                &mut arena,
                &clouds[..7],
                &clouds[7..12],
                &sentence5,
                Sampling::Sampled { seed: 3 },
                &mut outs,
            )
            .expect("sampled");
        let t3 = Instant::now();
        std::hint::black_box((&sel, &pose, &outs));
        let d = [
            (t1 - t0).as_secs_f64(),
            (t2 - t1).as_secs_f64(),
            (t3 - t2).as_secs_f64(),
            (t2 - t0).as_secs_f64(),
        ];
        for (b, v) in best.iter_mut().zip(d) {
            *b = b.min(v);
        }
    }
    println!("best of {iters}: selection (11 objects) {:.1} ms, pose deterministic (7+5) {:.1} ms, full pipeline {:.1} ms, pose sampled B=4 {:.1} ms",
        best[0] * 1e3, best[1] * 1e3, best[3] * 1e3, best[2] * 1e3);
}
