//! Zero heap allocations during inference: a counting global allocator wraps the system one,
//! and every runtime call between the two readings must leave the count unchanged.

use structformer::alloc_count::{calls, Counting};
use structformer::{clouds, golden_case, golden_model_bytes, objects};
use structformer_runtime::{into_slice, PoseRequest};
use structformer_runtime::{Model, PoseOutput, Sampling, StructureInstruction, Word};
use weights_tool::golden::GoldenCase;

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn inference_allocates_nothing() {
    // Everything the test itself needs is prepared before the first reading.
    let bytes = golden_model_bytes();
    let sel_case = golden_case("sel_max_objects_relational");
    let pose_case = golden_case("pose_sampled_max_objects");
    let GoldenCase::Selection {
        xyzs,
        rgbs,
        sentence,
        ..
    } = &sel_case.case
    else {
        unreachable!()
    };
    let (sx, sc) = (clouds(xyzs), clouds(rgbs));
    let ss: [u32; 9] = core::array::from_fn(|i| sentence[i] as u32);
    let GoldenCase::Pose {
        xyzs,
        other_xyzs,
        sentence,
        ..
    } = &pose_case.case
    else {
        unreachable!()
    };
    let (qx, ox) = (clouds(xyzs), clouds(other_xyzs));
    let ps: [u32; 5] = core::array::from_fn(|i| sentence[i] as u32);
    let sel_objs = objects(&sx, Some(&sc));
    let (q, o) = (objects(&qx, None), objects(&ox, None));
    let mut out = vec![PoseOutput::default(); 8];
    let mut arena = vec![0u8; 1 << 20];

    let before = calls();
    let model = Model::load(bytes).expect("load");
    let sel = model.select(&mut arena, &sel_objs, &ss).expect("select");
    let det = test_support::poses_once(&model, &mut arena, &q, &o, &ps).expect("poses");
    let n = model
        .poses(
            &mut arena,
            &PoseRequest::new(&q, &o, &ps).sampling(Sampling::Sampled { seed: 3 }, out.len()),
            &mut into_slice(&mut out),
        )
        .expect("sampled");
    let tok = model.tokenizer().expect("tokenizer");
    let s = StructureInstruction {
        shape: "circle",
        rotation: 0.5,
        position_x: 0.5,
        position_y: 0.0,
        radius: Some(0.1),
    };
    let structure = tok.structure_sentence(&s).expect("tokenize");
    let words = tok
        .selection_sentence(
            &s,
            &Word::Discrete {
                ty: "color",
                value: "red",
            },
            &[],
        )
        .expect("tokenize");
    let bad = model.select(&mut arena[..16], &sel_objs, &ss);
    let after = calls();

    assert_eq!(
        after - before,
        0,
        "the runtime allocated {} times",
        after - before
    );
    // and the counter does count
    let boxed = std::hint::black_box(Box::new([0u8; 64]));
    assert!(calls() > after && boxed[0] == 0);
    assert_eq!(sel.logits.len(), 11);
    assert_eq!(det.objects.len(), 7);
    assert_eq!(n, 8);
    assert!(structure[0] != 0 && words[5] != 0 && bad.is_err());
}
