//! How close each inference benchmark comes to this machine's limits, measured in one run:
//! the multiply-accumulates and the weight and activation bytes each benchmark must move
//! (counted from the original configuration below), this core's peak for the kernels' own
//! instruction mix (f32: separate multiply and add, 8 lanes; int8: `vpmaddubsw`, `vpmaddwd`
//! and `vpaddd`, 32 multiply-accumulates), its copy bandwidth (a 64 MiB copy), and each
//! benchmark's median time (one thread). The floor of a benchmark is the larger of its
//! arithmetic at peak and its weight bytes at copy bandwidth; the table prints the fraction of
//! that floor each benchmark reaches.
//!
//! `cargo bench --bench roofline` (x86-64 with AVX2; elsewhere it says so and stops).

use std::hint::black_box;
use std::time::{Duration, Instant};

use structformer::{original_config_model_bytes_quant, pose_inputs, selection_inputs};
use structformer_runtime::format::{self, DType};
use structformer_runtime::{into_slice, PoseRequest};
use structformer_runtime::{Model, NetworkKind, PoseOutput, Sampling};
use weights_tool::quant::Quant;

/// Multiply-accumulates and activation bytes (f32 in and out) of the matrix products of one call.
#[derive(Clone, Copy, Default)]
struct Work {
    mac: f64,
    act: f64,
}

impl Work {
    fn mm(rows: usize, k: usize, out: usize) -> Work {
        let (r, k, o) = (rows as f64, k as f64, out as f64);
        Work {
            mac: r * k * o,
            act: 4.0 * r * (k + o),
        }
    }
    fn add(self, o: Work) -> Work {
        Work {
            mac: self.mac + o.mac,
            act: self.act + o.act,
        }
    }
    fn times(self, n: f64) -> Work {
        Work {
            mac: self.mac * n,
            act: self.act * n,
        }
    }
}

fn sum(v: &[Work]) -> Work {
    v.iter().fold(Work::default(), |a, &b| a.add(b))
}

/// One object through the point cloud transformer (1024 points, 128 / 32 centres, 32 / 16
/// neighbours; `c` input channels), in the runtime's decomposition (`layers/pct.rs`).
fn pct(c: usize) -> Work {
    let (n, s1, s2) = (1024, 128, 32);
    let sa = sum(&[
        Work::mm(s2, 64, 16),
        Work::mm(s2, 16, s2),
        Work::mm(s2, 64, 64),
        Work::mm(s2, s2, 64),
        Work::mm(s2, 64, 64),
    ]);
    sum(&[
        Work::mm(n, c, 64),
        Work::mm(s1, c, 64),
        Work::mm(n, 64, 64),
        Work::mm(s1, 64, 64),
        Work::mm(s1, 64, 64),
        Work::mm(s2, 64, 64),
        Work::mm(s2, 64, 64).times(2.0),
        sa.times(2.0),
        Work::mm(s2, 192, 256),
        Work::mm(1, 256, 256).times(2.0),
    ])
}

/// One transformer encoder layer on `t` rows (d = 256, feed-forward `ff`).
fn enc_layer(t: usize, ff: usize) -> Work {
    let attn = Work {
        mac: 2.0 * (t * t * 256) as f64,
        act: 0.0,
    };
    sum(&[
        Work::mm(t, 256, 768),
        attn,
        Work::mm(t, 256, 256),
        Work::mm(t, 256, ff),
        Work::mm(t, ff, 256),
    ])
}

fn selection() -> Work {
    let objs = 11.0;
    let mlp = sum(&[
        Work::mm(1, 256, 480),
        Work::mm(1, 480, 480),
        Work::mm(1, 480, 240),
    ]);
    let heads = sum(&[
        Work::mm(1, 256, 256),
        Work::mm(1, 256, 128),
        Work::mm(1, 128, 1),
    ]);
    sum(&[
        pct(6).times(objs),
        mlp.times(objs),
        enc_layer(20, 32).times(8.0),
        heads.times(objs),
    ])
}

/// The pose generator on 7 query + 5 other objects, `b` samples decoded together.
fn pose(b: usize) -> Work {
    let objs = 12.0;
    let mlp = sum(&[
        Work::mm(1, 3, 256),
        Work::mm(1, 256, 256),
        Work::mm(1, 512, 480),
        Work::mm(1, 480, 480),
        Work::mm(1, 480, 240),
    ]);
    let mut w = sum(&[
        pct(3).times(objs),
        mlp.times(objs),
        Work::mm(7, 240, 120),
        enc_layer(17, 512).times(8.0),
    ]);
    w = w.add(Work::mm(17, 256, 512).times(8.0)); // cross-attention keys and values, once
    for step in 0..8usize {
        let t = step + 1;
        let attn = Work {
            mac: 2.0 * ((t + 17) * 256) as f64,
            act: 0.0,
        };
        let layer = sum(&[
            Work::mm(1, 256, 768),
            Work::mm(1, 256, 256),
            Work::mm(1, 256, 256),
            Work::mm(1, 256, 256),
            Work::mm(1, 256, 512),
            Work::mm(1, 512, 256),
            attn,
        ]);
        let heads = sum(&[
            Work::mm(1, 256, 256).times(2.0),
            Work::mm(1, 256, 9),
            Work::mm(1, 12, 120),
        ]);
        w = w.add(layer.times(8.0).add(heads).times(b as f64));
    }
    w
}

/// Weight bytes of a file's tensors whose names start with `prefix` (int8 rows with their scales).
fn weight_bytes(file: &[u8], prefix: &str) -> f64 {
    let h = format::parse(file).expect("parse");
    h.tensors()
        .filter(|t| t.name.starts_with(prefix))
        .map(|t| {
            t.len as f64
                + if matches!(t.dtype, DType::I8RowScaled { .. }) {
                    4.0 * t.shape.dims[0] as f64
                } else {
                    0.0
                }
        })
        .sum()
}

#[cfg(target_arch = "x86_64")]
mod peak {
    use std::arch::x86_64::*;

    /// 12 independent chains (enough to hide the multiply's and add's latency) of 8-lane multiply
    /// then add (the kernels' f32 mix), `iters` times: 96 multiply-accumulates an iteration.
    #[target_feature(enable = "avx2")]
    pub unsafe fn f32_loop(iters: u64) -> f32 {
        let (m, c) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
        let mut a = [_mm256_set1_ps(1.0); 12];
        for _ in 0..iters {
            for v in a.iter_mut() {
                *v = _mm256_add_ps(_mm256_mul_ps(*v, m), c);
            }
        }
        let mut s = [0.0f32; 8];
        let t = a
            .iter()
            .fold(_mm256_setzero_ps(), |x, y| _mm256_add_ps(x, *y));
        // SAFETY: `s` holds the 8 f32 lanes the store writes.
        unsafe { _mm256_storeu_ps(s.as_mut_ptr(), t) };
        s.iter().sum()
    }

    /// 12 independent chains of the kernels' int8 step on 32 bytes (`vpmaddubsw`, `vpmaddwd`,
    /// `vpaddd`), `iters` times: 384 multiply-accumulates an iteration.
    #[target_feature(enable = "avx2")]
    pub unsafe fn i8_loop(iters: u64) -> i32 {
        let (w, x, ones) = (
            _mm256_set1_epi8(3),
            _mm256_set1_epi8(-5),
            _mm256_set1_epi16(1),
        );
        let mut a = [_mm256_setzero_si256(); 12];
        for i in 0..iters {
            let x = _mm256_add_epi8(x, _mm256_set1_epi8(i as i8 & 1));
            for v in a.iter_mut() {
                *v = _mm256_add_epi32(*v, _mm256_madd_epi16(_mm256_maddubs_epi16(w, x), ones));
            }
        }
        let mut s = [0i32; 8];
        let t = a
            .iter()
            .fold(_mm256_setzero_si256(), |x, y| _mm256_add_epi32(x, *y));
        // SAFETY: `s` holds the 8 i32 lanes the store writes (unaligned store).
        unsafe { _mm256_storeu_si256(s.as_mut_ptr().cast(), t) };
        s.iter().fold(0i32, |p, q| p.wrapping_add(*q))
    }
}

fn median(mut f: impl FnMut(), reps: usize) -> Duration {
    f();
    let mut t: Vec<Duration> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed()
        })
        .collect();
    t.sort();
    t[reps / 2]
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return; // `cargo bench --bench roofline -- --list` (criterion-style listing): nothing to list
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        eprintln!("roofline: the peak loops are written for x86-64 AVX2");
        return;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if !std::is_x86_feature_detected!("avx2") {
            eprintln!("roofline: this CPU has no AVX2");
            return;
        }
        let iters = 20_000_000u64;
        // SAFETY: AVX2 was detected above.
        let tf = median(
            || {
                black_box(unsafe { peak::f32_loop(black_box(iters)) });
            },
            5,
        );
        let ti = median(
            || {
                black_box(unsafe { peak::i8_loop(black_box(iters)) });
            },
            5,
        );
        let peak_f32 = 96.0 * iters as f64 / tf.as_secs_f64();
        let peak_i8 = 384.0 * iters as f64 / ti.as_secs_f64();
        let (src, mut dst) = (vec![1u8; 64 << 20], vec![0u8; 64 << 20]);
        let tc = median(|| dst.copy_from_slice(black_box(&src)), 7);
        let bw = 2.0 * src.len() as f64 / tc.as_secs_f64(); // bytes read + written
        println!("peak f32 (mul + add, 8 lanes): {:.1} G MAC/s; int8 (maddubs + madd): {:.1} G MAC/s; copy: {:.1} GB/s (read + write)", peak_f32 / 1e9, peak_i8 / 1e9, bw / 1e9);

        let sel = selection_inputs("sel_max_objects_relational");
        let (sel_objs, ss) = (sel.objects(), sel.sentence);
        let p = pose_inputs("pose_max_objects");
        let (q, o, ps) = (p.query_objects(), p.other_objects(), p.sentence);
        println!();
        println!("| benchmark | type | G MAC | weight MB | activation MB | floor (ms) | bound by | measured (ms) | of floor |");
        println!("|---|---|---:|---:|---:|---:|---|---:|---:|");
        for (quant, label) in [(Quant::F32, "f32"), (Quant::Int8, "int8")] {
            let bytes = original_config_model_bytes_quant(quant);
            let file = bytes.as_bytes();
            let model = Model::load(file).expect("load");
            let mut arena =
                vec![0u8; model.arena_bytes_batched(structformer_runtime::nets::pose::MAX_BATCH)];
            let dec = weight_bytes(file, "pose/encoder.decoder.");
            let pose_w = weight_bytes(file, "pose/") + 7.0 * dec; // decoder weights once per step
            let sel_w = weight_bytes(file, "selection/");
            let pct_w = weight_bytes(file, "selection/object_encoder.");
            // the int8 file's selection encoder is f16 (f32 arithmetic)
            let peak = |int8_share: f64| {
                1.0 / ((1.0 - int8_share) / peak_f32
                    + int8_share
                        / if quant == Quant::Int8 {
                            peak_i8
                        } else {
                            peak_f32
                        })
            };
            let pct_share = |w: Work, pcts: f64| {
                if quant == Quant::Int8 {
                    1.0 - pcts * pct(6).mac / w.mac
                } else {
                    0.0
                }
            };
            let mut out1 = vec![PoseOutput::default(); 1];
            let mut out8 = vec![PoseOutput::default(); 8];
            let rows: Vec<(&str, Work, f64, f64, Duration)> = vec![
                (
                    "pct_one_object",
                    pct(6),
                    pct_w,
                    0.0,
                    median(
                        || {
                            black_box(
                                model
                                    .encode_object(&mut arena, NetworkKind::Selection, &sel_objs[0])
                                    .expect("pct"),
                            );
                        },
                        21,
                    ),
                ),
                (
                    "selection_11_objects",
                    selection(),
                    sel_w,
                    pct_share(selection(), 11.0),
                    median(
                        || {
                            black_box(model.select(&mut arena, &sel_objs, &ss).expect("select"));
                        },
                        11,
                    ),
                ),
                (
                    "pose_7q_5o_b1",
                    pose(1),
                    pose_w,
                    if quant == Quant::Int8 { 1.0 } else { 0.0 },
                    median(
                        || {
                            black_box(
                                model
                                    .poses(
                                        &mut arena,
                                        &PoseRequest::new(&q, &o, &ps)
                                            .sampling(Sampling::Sampled { seed: 1 }, out1.len()),
                                        &mut into_slice(&mut out1),
                                    )
                                    .expect("pose"),
                            );
                        },
                        11,
                    ),
                ),
                (
                    "pose_7q_5o_b8",
                    pose(8),
                    pose_w,
                    if quant == Quant::Int8 { 1.0 } else { 0.0 },
                    median(
                        || {
                            black_box(
                                model
                                    .poses(
                                        &mut arena,
                                        &PoseRequest::new(&q, &o, &ps)
                                            .sampling(Sampling::Sampled { seed: 1 }, out8.len()),
                                        &mut into_slice(&mut out8),
                                    )
                                    .expect("pose"),
                            );
                        },
                        7,
                    ),
                ),
            ];
            let full_w = selection().add(pose(1));
            let full_share = if quant == Quant::Int8 {
                1.0 - 11.0 * pct(6).mac / full_w.mac
            } else {
                0.0
            };
            let full_t = median(
                || {
                    model.select(&mut arena, &sel_objs, &ss).expect("select");
                    model
                        .poses(
                            &mut arena,
                            &PoseRequest::new(&q, &o, &ps)
                                .sampling(Sampling::Sampled { seed: 1 }, out1.len()),
                            &mut into_slice(&mut out1),
                        )
                        .expect("pose");
                },
                7,
            );
            let all = rows.into_iter().chain(std::iter::once((
                "full_pipeline",
                full_w,
                sel_w + pose_w,
                full_share,
                full_t,
            )));
            for (name, w, wb, share, t) in all {
                let (tc, tm) = (w.mac / peak(share), wb / (bw / 2.0));
                let floor = tc.max(tm);
                let ms = t.as_secs_f64() * 1e3;
                println!(
                    "| {name} | {label} | {:.3} | {:.1} | {:.1} | {:.2} | {} | {ms:.2} | {:.0}% |",
                    w.mac / 1e9,
                    wb / 1e6,
                    w.act / 1e6,
                    floor * 1e3,
                    if tc >= tm {
                        "arithmetic"
                    } else {
                        "weight bytes"
                    },
                    100.0 * floor * 1e3 / ms
                );
            }
        }
    }
}
