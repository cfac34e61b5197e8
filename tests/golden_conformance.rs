//! Every golden case (PyTorch reference, tests/golden/) within 1e-3 at f32, deterministic and
//! sampled, through the converter and the runtime exactly as `weights-tool conform` runs them.

use structformer::{golden_cases, golden_model_bytes};
use structformer_runtime::Model;
use weights_tool::conform::run_case;
use weights_tool::golden::GoldenCase;

const TOL: f32 = 1e-3;

#[test]
fn every_golden_case_conforms_at_f32() {
    let model = Model::load(golden_model_bytes()).expect("load");
    let mut arena = vec![0u8; model.arena_bytes()];
    let cases = golden_cases();
    let (mut selection, mut det, mut sampled) = (0, 0, 0);
    for case in &cases {
        match &case.case {
            GoldenCase::Selection { .. } => selection += 1,
            GoldenCase::Pose {
                dropout: weights_tool::golden::Dropout::Off,
                ..
            } => det += 1,
            GoldenCase::Pose { .. } => sampled += 1,
        }
        let r = run_case(&model, &mut arena, case).unwrap_or_else(|e| panic!("{e}"));
        for (out, err, n) in &r.errors {
            assert!(*n > 0, "{}: {out}: nothing compared", r.name);
            assert!(
                *err <= TOL,
                "{}: {out}: max |err| {err:e} > {TOL:e}",
                r.name
            );
        }
        assert_eq!(r.flipped, 0, "{}: selection decisions differ", r.name);
    }
    assert!(
        selection >= 6 && det >= 6 && sampled >= 2,
        "golden suite incomplete: {selection}/{det}/{sampled}"
    );
}

#[test]
fn a_wrong_reference_fails_conformance() {
    // The check itself must be able to fail: perturb one expected logit by 2e-3.
    let model = Model::load(golden_model_bytes()).expect("load");
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut case = structformer::golden_case("sel_single_object");
    if let GoldenCase::Selection { logits, .. } = &mut case.case {
        logits.data[0] += 2e-3;
    }
    let r = run_case(&model, &mut arena, &case).expect("run");
    assert!(r.worst() > TOL);
}
