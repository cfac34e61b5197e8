//! Criterion benchmarks of the weight types side by side on the original configuration
//! (8 layers, 1024 points per object, one thread): selection on 11 objects
//! (`sel_max_objects_relational`) and pose generation for 7 query + 5 other objects, one
//! sample (`pose_max_objects`), with f32, f16 and int8 weights (int8 activations in the
//! selection network's MLP and transformer layers, f32 elsewhere: docs/quantization.md).
//! `STRUCTFORMER_PORTABLE=1` times the portable kernels instead of the CPU's SIMD path.

use criterion::{criterion_group, criterion_main, Criterion};
use structformer::{original_config_model_bytes_quant, pose_inputs, selection_inputs};
use structformer_runtime::{into_slice, PoseRequest};
use structformer_runtime::{Model, PoseOutput, Sampling};
use weights_tool::quant::Quant;

fn benches(c: &mut Criterion) {
    structformer_runtime::kernels::force_portable(
        std::env::var_os("STRUCTFORMER_PORTABLE").is_some_and(|v| v == "1"),
    );
    eprintln!("kernels: {}", structformer_runtime::kernels::simd_path());
    let sel = selection_inputs("sel_max_objects_relational");
    let (sel_objs, ss) = (sel.objects(), sel.sentence);
    let pose = pose_inputs("pose_max_objects");
    let (q, o, ps) = (pose.query_objects(), pose.other_objects(), pose.sentence);

    let mut g = c.benchmark_group("original_config_weights");
    g.sample_size(10);
    for (name, quant) in [
        ("f32", Quant::F32),
        ("f16", Quant::F16),
        ("int8", Quant::Int8),
    ] {
        let bytes = original_config_model_bytes_quant(quant);
        let model = Model::load(bytes.as_bytes()).expect("load");
        let mut arena = vec![0u8; model.arena_bytes()];
        g.bench_function(format!("selection_11_objects/{name}"), |b| {
            b.iter(|| model.select(&mut arena, &sel_objs, &ss).expect("select"))
        });
        let mut out1 = vec![PoseOutput::default(); 1];
        g.bench_function(format!("pose_7q_5o_b1/{name}"), |b| {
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
    }
    g.finish();
}

criterion_group!(quant, benches);
criterion_main!(quant);
