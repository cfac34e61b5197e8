//! Micro-benchmark of `pct::knn` (1024 random points, k = 32).
#[path = "../tests/common/mod.rs"]
mod common;
use structformer_runtime::pct::{knn, Soa, MAX_NEIGHBOURS};
fn main() {
    let mut rng = common::Rng(3);
    let n = 1024;
    let flat: Vec<f32> = (0..3 * n).map(|_| rng.uni() * 0.04).collect();
    let pts = Soa::from_flat(&flat, n).unwrap();
    let mut out = [0u32; MAX_NEIGHBOURS];
    let mut s = vec![0.0f32; n];
    let reps = 20000;
    let t = std::time::Instant::now();
    let mut acc = 0u64;
    for r in 0..reps {
        let c = pts.get(r % n).unwrap();
        let k = knn(&pts, &c, 32, &mut out, &mut s);
        acc += out[..k].iter().map(|&v| v as u64).sum::<u64>();
    }
    println!(
        "{:.2} us per knn ({acc})",
        t.elapsed().as_secs_f64() * 1e6 / reps as f64
    );
}
