//! One call of the original configuration (the benchmark's inputs), for instruction-count
//! profiles: `profile [f32|f16|int8] WHAT`, WHAT one of `pct` (one 1024-point object through the
//! point cloud transformer, as `pct_one_object`), `select` (11 objects, as
//! `selection_11_objects`), `pose <B>` (7 query + 5 other objects, B samples, seed 1, as
//! `pose_7q_5o_b1` / `_b8`, in an arena with room for the batch) or `full` (select, then poses
//! with B = 1, as `full_pipeline`). The model (default f32) is converted once and cached under
//! `target/`:
//!
//! `valgrind --tool=callgrind --toggle-collect='*encode_object*' target/release/examples/profile int8 pct`
//! `valgrind --tool=callgrind --toggle-collect='*Model*poses*' target/release/examples/profile pose 8`
//! then `callgrind_annotate --inclusive=yes callgrind.out.<pid>`.

use structformer::{original_config_model_bytes_quant, pose_inputs, selection_inputs};
use structformer_runtime::{into_slice, PoseRequest};
use structformer_runtime::{nets::pose::MAX_BATCH, Model, NetworkKind, PoseOutput, Sampling};
use weights_tool::quant::Quant;
use weights_tool::sfw_writer::AlignedBytes;

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let quant = match args.first().map(String::as_str) {
        Some("f32") => Some(Quant::F32),
        Some("f16") => Some(Quant::F16),
        Some("int8") => Some(Quant::Int8),
        _ => None,
    };
    let (quant, label) = match quant {
        Some(q) => (q, args.remove(0)),
        None => (Quant::F32, "f32".to_string()),
    };
    let cache = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("target/original_config_{label}.sfw"));
    let bytes = match std::fs::read(&cache) {
        Ok(b) => AlignedBytes::from_slice(&b),
        Err(_) => {
            let b = original_config_model_bytes_quant(quant);
            std::fs::write(&cache, b.as_bytes()).expect("cache the model");
            b
        }
    };
    let model = Model::load(bytes.as_bytes()).expect("load");
    let mut arena = vec![0u8; model.arena_bytes_batched(MAX_BATCH)];
    let mut hash = 0u32;
    let mut mix = |v: &[f32]| {
        for x in v {
            hash = hash.rotate_left(5) ^ x.to_bits();
        }
    };
    let sel = selection_inputs("sel_max_objects_relational");
    let p = pose_inputs("pose_max_objects");
    let what = args.first().map(String::as_str).unwrap_or("pct");
    if what == "select" || what == "full" {
        let out = model
            .select(&mut arena, &sel.objects(), &sel.sentence)
            .expect("select");
        mix(&out.logits);
    }
    if what == "pose" || what == "full" {
        let b: usize = if what == "full" {
            1
        } else {
            args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1)
        };
        let mut out = vec![PoseOutput::default(); b];
        model
            .poses(
                &mut arena,
                &PoseRequest::new(&p.query_objects(), &p.other_objects(), &p.sentence)
                    .sampling(Sampling::Sampled { seed: 1 }, out.len()),
                &mut into_slice(&mut out),
            )
            .expect("pose");
        for o in &out {
            mix(&o.structure);
            o.objects.iter().for_each(|x| mix(x));
        }
    }
    if what == "pct" {
        let e = model
            .encode_object(&mut arena, NetworkKind::Selection, &sel.objects()[0])
            .expect("pct");
        mix(&e.feature);
    }
    println!("output hash {hash:08x}");
}
