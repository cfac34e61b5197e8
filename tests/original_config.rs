//! The original configuration (8 layers, 1024 points, 11 / 7 + 5 objects, f32) runs in at
//! most 512 KiB of arena, with the maxima, through both networks and the pipeline.

use structformer::{original_config_model_bytes, selection_inputs};
use structformer_runtime::{into_slice, PoseRequest};
use structformer_runtime::{Model, PoseOutput, Sampling};

#[test]
fn original_configuration_fits_512_kib_of_arena() {
    let bytes = original_config_model_bytes();
    let model = Model::load(bytes.as_bytes()).expect("load");
    let (sel, pose) = (
        model.selection_config().expect("selection"),
        model.pose_config().expect("pose"),
    );
    assert_eq!(
        (sel.num_layers, sel.ff_dim, pose.num_layers, pose.ff_dim),
        (8, 32, 8, 512)
    );
    let need = model.arena_bytes();
    println!(
        "original configuration: arena {need} bytes ({:.1} KiB), file {} bytes",
        need as f64 / 1024.0,
        bytes.as_bytes().len()
    );
    assert!(need <= 512 * 1024, "arena {need} bytes > 512 KiB");
    // decoding pose samples together costs per sample one self-attention cache (8 layers x
    // 8 slots x 256 x 2 floats = 128 KiB) and its rows of step scratch (8.4 KiB); the minimum
    // above decodes them one at a time
    let batched: Vec<usize> = (1..=8).map(|b| model.arena_bytes_batched(b)).collect();
    println!("arena with b pose samples decoded together, b = 1..=8: {batched:?}");
    assert_eq!(batched[0], need);
    assert!(
        batched
            .windows(2)
            .all(|w| w[1] - w[0] == (8 * 8 * 256 * 2 + 256 + 8 * 12 + 6 * 256 + 512) * 4),
        "{batched:?}"
    );

    let inp = selection_inputs("sel_max_objects_relational");
    let (objs, s) = (inp.objects(), inp.sentence);
    let mut arena = vec![0u8; need];
    let out = model
        .select(&mut arena, &objs, &s)
        .expect("11 objects in arena_bytes()");
    assert!(out.logits.iter().all(|l| l.is_finite()));
    let mut poses = vec![PoseOutput::default(); 2];
    model
        .poses(
            &mut arena,
            &PoseRequest::new(&objs[..7], &objs[7..], &[s[0], s[1], s[2], s[3], s[4]])
                .sampling(Sampling::Sampled { seed: 5 }, poses.len()),
            &mut into_slice(&mut poses),
        )
        .expect("7 query + 4 others");
    assert!(poses
        .iter()
        .all(|p| p.structure.iter().all(|v| v.is_finite())));
}
