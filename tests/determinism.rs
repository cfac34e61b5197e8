//! Bit-identical outputs over repeated runs, whatever the arena held before, and padding
//! (a larger arena, the maxima, other calls in between) never changes a result.

use structformer::{golden_model_bytes, pose_inputs, selection_inputs};
use structformer_runtime::{into_slice, PoseRequest};
use structformer_runtime::{Model, PoseOutput, Sampling, SelectionOutput};

fn selection(model: &Model<'_>, arena: &mut [u8]) -> SelectionOutput {
    let inp = selection_inputs("sel_max_objects_relational");
    model
        .select(arena, &inp.objects(), &inp.sentence)
        .expect("select")
}

fn sampled(model: &Model<'_>, arena: &mut [u8], seed: u64) -> Vec<PoseOutput> {
    let inp = pose_inputs("pose_sampled_max_objects");
    let mut out = vec![PoseOutput::default(); 3];
    model
        .poses(
            arena,
            &PoseRequest::new(&inp.query_objects(), &inp.other_objects(), &inp.sentence)
                .sampling(Sampling::Sampled { seed }, out.len()),
            &mut into_slice(&mut out),
        )
        .expect("poses");
    out
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|f| f.to_bits()).collect()
}

fn pose_bits(p: &[PoseOutput]) -> Vec<u32> {
    p.iter()
        .flat_map(|o| {
            bits(&o.structure)
                .into_iter()
                .chain(o.objects.iter().flat_map(|x| bits(x)))
        })
        .collect()
}

#[test]
fn repeated_runs_are_bit_identical() {
    let model = Model::load(golden_model_bytes()).expect("load");
    let n = model.arena_bytes();
    let mut arena = vec![0u8; n];
    let first_sel = bits(&selection(&model, &mut arena).logits);
    let first_pose = pose_bits(&sampled(&model, &mut arena, 11));
    for fill in [0x00u8, 0xFF, 0x7F, 0xA5] {
        // stale data (NaN patterns included) in the arena must not leak into results
        let mut dirty = vec![fill; n + 4096];
        assert_eq!(bits(&selection(&model, &mut dirty).logits), first_sel);
        assert_eq!(pose_bits(&sampled(&model, &mut dirty, 11)), first_pose);
    }
    // a fresh load of the same bytes gives the same bits
    let again = Model::load(golden_model_bytes()).expect("load");
    assert_eq!(pose_bits(&sampled(&again, &mut arena, 11)), first_pose);
}

#[test]
fn seeds_and_samples_differ() {
    let model = Model::load(golden_model_bytes()).expect("load");
    let mut arena = vec![0u8; model.arena_bytes()];
    let a = sampled(&model, &mut arena, 11);
    let b = sampled(&model, &mut arena, 12);
    assert_ne!(pose_bits(&a), pose_bits(&b));
    assert_ne!(bits(&a[0].structure), bits(&a[1].structure));
}

#[test]
fn object_subsets_do_not_depend_on_call_history() {
    // The selection of the first 5 objects is the same whether or not an 11-object call ran
    // before with the same arena (no state survives a call).
    let model = Model::load(golden_model_bytes()).expect("load");
    let mut arena = vec![0u8; model.arena_bytes()];
    let inp = selection_inputs("sel_max_objects_relational");
    let (objs, s) = (inp.objects(), inp.sentence);
    let alone = model
        .select(&mut vec![0u8; model.arena_bytes()], &objs[..5], &s)
        .expect("select");
    let _ = model.select(&mut arena, &objs, &s).expect("select");
    let after = model.select(&mut arena, &objs[..5], &s).expect("select");
    assert_eq!(bits(&alone.logits), bits(&after.logits));
}

#[test]
fn per_sample_sinks_give_the_output_slice_bits() {
    // per-sample callbacks (what the C ABI uses) against `into_slice` arrays
    let model = Model::load(golden_model_bytes()).expect("load");
    let mut arena = vec![0u8; model.arena_bytes()];
    let want = sampled(&model, &mut arena, 11);
    let inp = pose_inputs("pose_sampled_max_objects");
    let mut got = Vec::new();
    let n = model
        .poses(
            &mut arena,
            &PoseRequest::new(&inp.query_objects(), &inp.other_objects(), &inp.sentence)
                .sampling(Sampling::Sampled { seed: 11 }, 3),
            &mut |b, p| {
                assert_eq!(b, got.len());
                got.push(p.clone());
                Ok(())
            },
        )
        .expect("poses");
    assert_eq!(n, 3);
    assert_eq!(pose_bits(&got), pose_bits(&want));

    let sel = selection_inputs("sel_duplicate_points");
    let mut slice_out = vec![PoseOutput::default(); 2];
    let r1 = model
        .rearrange(
            &mut arena,
            &sel.objects(),
            &sel.sentence,
            Sampling::Sampled { seed: 5 },
            slice_out.len(),
            &mut into_slice(&mut slice_out),
        )
        .expect("rearrange");
    let mut sink_out = Vec::new();
    let r2 = model
        .rearrange(
            &mut arena,
            &sel.objects(),
            &sel.sentence,
            Sampling::Sampled { seed: 5 },
            2,
            &mut |_, p| {
                sink_out.push(p.clone());
                Ok(())
            },
        )
        .expect("rearrange with a sink");
    assert_eq!(r1, r2);
    assert_eq!(pose_bits(&slice_out), pose_bits(&sink_out));
}

#[test]
fn a_sink_error_stops_the_call() {
    let model = Model::load(golden_model_bytes()).expect("load");
    let mut arena = vec![0u8; model.arena_bytes()];
    let inp = pose_inputs("pose_sampled_circle");
    let mut calls = 0;
    let stop = structformer_runtime::RunError::OutputTooSmall {
        needed: 2,
        given: 1,
    };
    let r = model.poses(
        &mut arena,
        &PoseRequest::new(&inp.query_objects(), &inp.other_objects(), &inp.sentence)
            .sampling(Sampling::Sampled { seed: 7 }, 4),
        &mut |b, _| {
            calls += 1;
            if b == 1 {
                Err(stop)
            } else {
                Ok(())
            }
        },
    );
    assert_eq!(r, Err(stop));
    assert_eq!(calls, 2);
    let none = model.poses(
        &mut arena,
        &PoseRequest::new(&inp.query_objects(), &inp.other_objects(), &inp.sentence)
            .sampling(Sampling::Sampled { seed: 7 }, 0),
        &mut |_, _| Ok(()),
    );
    assert!(matches!(
        none,
        Err(structformer_runtime::RunError::OutputTooSmall {
            needed: 1,
            given: 0
        })
    ));
}
