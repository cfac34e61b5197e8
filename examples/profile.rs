//! One call of the original configuration (the benchmark's inputs), for instruction-count
//! profiles: `pct` (one 1024-point object through the point cloud transformer, as
//! `pct_one_object`) or `pose <B>` (7 query + 5 other objects, B samples, seed 1, as
//! `pose_7q_5o_b1` / `_b8`, in an arena with room for the batch). The model is converted once
//! and cached under `target/`:
//!
//! `valgrind --tool=callgrind --toggle-collect='*encode_object*' target/release/examples/profile pct`
//! `valgrind --tool=callgrind --toggle-collect='*generate_poses_into*' target/release/examples/profile pose 8`
//! then `callgrind_annotate --inclusive=yes callgrind.out.<pid>`.

use structformer::{original_config_model_bytes, pose_inputs, selection_inputs};
use structformer_runtime::{pose::MAX_BATCH, Model, NetworkKind, PoseOutput, Sampling};
use weights_tool::sfw_writer::AlignedBytes;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let cache = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/original_config_f32.sfw");
    let bytes = match std::fs::read(&cache) {
        Ok(b) => AlignedBytes::from_slice(&b),
        Err(_) => {
            let b = original_config_model_bytes();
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
    match args.first().map(String::as_str) {
        Some("pose") => {
            let b: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1);
            let p = pose_inputs("pose_max_objects");
            let mut out = vec![PoseOutput::default(); b];
            model
                .generate_poses_into(&mut arena, &p.query_objects(), &p.other_objects(), &p.sentence, Sampling::Sampled { seed: 1 }, &mut out)
                .expect("pose");
            for o in &out {
                mix(&o.structure);
                o.objects.iter().for_each(|x| mix(x));
            }
        }
        _ => {
            let sel = selection_inputs("sel_max_objects_relational");
            let e = model.encode_object(&mut arena, NetworkKind::Selection, &sel.objects()[0]).expect("pct");
            mix(&e.feature);
        }
    }
    println!("output hash {hash:08x}");
}
