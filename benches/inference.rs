//! Criterion benchmarks on the original configuration (8 layers, 1024 points per object, one
//! thread), with the inputs the Python timers (`reference/bench_reference.py`,
//! `reference/bench_original.py`) use: golden cases `sel_max_objects_relational` (11 objects)
//! and `pose_max_objects` (7 + 5). Three groups, one per weight type of the same model
//! (`original_config_f32`, `original_config_f16`, `original_config_int8`), each with the same
//! benchmark names; the f16 and int8 files are converted from the same synthetic checkpoint at
//! setup, as `examples/golden_digest.rs` does for the golden models.
//!
//! `cargo bench --bench inference -- --noplot` (or `scripts/bench_compare.sh` for the table).

use criterion::{criterion_group, criterion_main, Criterion};
use structformer::{original_config_model_bytes_quant, pose_inputs, selection_inputs};
use structformer_runtime::{into_slice, PoseRequest};
use structformer_runtime::{Model, NetworkKind, PoseOutput, Sampling};
use weights_tool::quant::Quant;

fn benches(c: &mut Criterion) {
    let sel = selection_inputs("sel_max_objects_relational");
    let (sel_objs, ss) = (sel.objects(), sel.sentence);
    let pose = pose_inputs("pose_max_objects");
    let (q, o, ps) = (pose.query_objects(), pose.other_objects(), pose.sentence);

    for (quant, label) in [
        (Quant::F32, "f32"),
        (Quant::F16, "f16"),
        (Quant::Int8, "int8"),
    ] {
        let bytes = original_config_model_bytes_quant(quant);
        let model = Model::load(bytes.as_bytes()).expect("load");
        // room for the pose decoder's largest batch (B samples decoded together, 8 at most);
        // the minimum, `arena_bytes()`, decodes them one at a time with the same bits
        let mut arena =
            vec![0u8; model.arena_bytes_batched(structformer_runtime::nets::pose::MAX_BATCH)];

        let mut g = c.benchmark_group(format!("original_config_{label}"));
        g.sample_size(20);
        g.bench_function("pct_one_object", |b| {
            b.iter(|| {
                model
                    .encode_object(&mut arena, NetworkKind::Selection, &sel_objs[0])
                    .expect("pct")
            })
        });
        g.bench_function("selection_11_objects", |b| {
            b.iter(|| model.select(&mut arena, &sel_objs, &ss).expect("select"))
        });
        let mut out1 = vec![PoseOutput::default(); 1];
        g.bench_function("pose_7q_5o_b1", |b| {
            b.iter(|| {
                model
                    .poses(
                        &mut arena,
                        &PoseRequest::new(&q, &o, &ps)
                            .sampling(Sampling::Sampled { seed: 1 }, out1.len()),
                        &mut into_slice(&mut out1),
                    )
                    .expect("pose")
            })
        });
        let mut out8 = vec![PoseOutput::default(); 8];
        g.bench_function("pose_7q_5o_b8", |b| {
            b.iter(|| {
                model
                    .poses(
                        &mut arena,
                        &PoseRequest::new(&q, &o, &ps)
                            .sampling(Sampling::Sampled { seed: 1 }, out8.len()),
                        &mut into_slice(&mut out8),
                    )
                    .expect("pose")
            })
        });
        // Full pipeline, as the Python timers run it: selection on the 11 objects, then pose
        // generation on the 7 + 5 objects of the pose case, one sample.
        g.bench_function("full_pipeline", |b| {
            b.iter(|| {
                model.select(&mut arena, &sel_objs, &ss).expect("select");
                model
                    .poses(
                        &mut arena,
                        &PoseRequest::new(&q, &o, &ps)
                            .sampling(Sampling::Sampled { seed: 1 }, out1.len()),
                        &mut into_slice(&mut out1),
                    )
                    .expect("pose")
            })
        });
        g.finish();
    }
}

criterion_group!(inference, benches);
criterion_main!(inference);
