//! One object through the point cloud transformer of the original configuration (1024 points,
//! the benchmark's `pct_one_object` input), for instruction-count profiles; the model is
//! converted once and cached under `target/`:
//!
//! `valgrind --tool=callgrind --toggle-collect='*encode_object*' target/release/examples/profile_pct`
//! then `callgrind_annotate --inclusive=yes callgrind.out.<pid>`.

use structformer::{original_config_model_bytes, selection_inputs};
use structformer_runtime::{Model, NetworkKind};
use weights_tool::sfw_writer::AlignedBytes;

fn main() {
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
    let mut arena = vec![0u8; model.arena_bytes()];
    let sel = selection_inputs("sel_max_objects_relational");
    let objs = sel.objects();
    let e = model.encode_object(&mut arena, NetworkKind::Selection, &objs[0]).expect("pct");
    let bits = e.feature.iter().fold(0u32, |h, v| h.rotate_left(5) ^ v.to_bits());
    println!("feature hash {bits:08x}");
}
