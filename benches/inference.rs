//! Criterion benchmarks on the original configuration (8 layers, 1024 points per object, f32,
//! one thread), with the inputs the PyTorch timer (`reference/bench_reference.py`) uses:
//! golden cases `sel_max_objects_relational` (11 objects) and `pose_max_objects` (7 + 5).

use criterion::{criterion_group, criterion_main, Criterion};
use structformer::{original_config_model_bytes, pose_inputs, selection_inputs};
use structformer_runtime::{Model, PoseOutput, Sampling};

fn benches(c: &mut Criterion) {
    let bytes = original_config_model_bytes();
    let model = Model::load(bytes.as_bytes()).expect("load");
    // room for the pose decoder's largest batch (B samples decoded together, 8 at most); the
    // minimum, `arena_bytes()`, decodes them one at a time with the same bits
    let mut arena = vec![0u8; model.arena_bytes_batched(structformer_runtime::pose::MAX_BATCH)];

    let sel = selection_inputs("sel_max_objects_relational");
    let (sel_objs, ss) = (sel.objects(), sel.sentence);
    let pose = pose_inputs("pose_max_objects");
    let (q, o, ps) = (pose.query_objects(), pose.other_objects(), pose.sentence);

    let mut g = c.benchmark_group("original_config_f32");
    g.sample_size(20);
    g.bench_function("pct_one_object", |b| {
        b.iter(|| model.encode_object(&mut arena, structformer_runtime::NetworkKind::Selection, &sel_objs[0]).expect("pct"))
    });
    g.bench_function("selection_11_objects", |b| b.iter(|| model.select(&mut arena, &sel_objs, &ss).expect("select")));
    let mut out1 = vec![PoseOutput::default(); 1];
    g.bench_function("pose_7q_5o_b1", |b| {
        b.iter(|| model.generate_poses_into(&mut arena, &q, &o, &ps, Sampling::Sampled { seed: 1 }, &mut out1).expect("pose"))
    });
    let mut out8 = vec![PoseOutput::default(); 8];
    g.bench_function("pose_7q_5o_b8", |b| {
        b.iter(|| model.generate_poses_into(&mut arena, &q, &o, &ps, Sampling::Sampled { seed: 1 }, &mut out8).expect("pose"))
    });
    // Full pipeline, as the PyTorch timer runs it: selection on the 11 objects, then pose
    // generation on the 7 + 5 objects of the pose case, one sample.
    g.bench_function("full_pipeline", |b| {
        b.iter(|| {
            model.select(&mut arena, &sel_objs, &ss).expect("select");
            model.generate_poses_into(&mut arena, &q, &o, &ps, Sampling::Sampled { seed: 1 }, &mut out1).expect("pose")
        })
    });
    g.finish();
}

criterion_group!(inference, benches);
criterion_main!(inference);
