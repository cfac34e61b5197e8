//! Each bad input gets its typed error (docs/runtime.md, "Errors"), never a panic.

use structformer::{clouds, golden_case, golden_model_bytes, objects};
use structformer_runtime::{into_slice, PoseRequest};
use structformer_runtime::{
    Model, ObjectCloud, PoseOutput, RunError, Sampling, StructureInstruction, TokenizerError, Word,
};
use weights_tool::golden::GoldenCase;

struct Inputs {
    x: Vec<Vec<[f32; 3]>>,
    c: Vec<Vec<[f32; 3]>>,
    sel: [u32; 9],
    pose: [u32; 5],
}

fn inputs() -> Inputs {
    let sel = golden_case("sel_max_objects_relational");
    let GoldenCase::Selection {
        xyzs,
        rgbs,
        sentence,
        ..
    } = &sel.case
    else {
        unreachable!()
    };
    let pose = golden_case("pose_max_objects");
    let GoldenCase::Pose { sentence: ps, .. } = &pose.case else {
        unreachable!()
    };
    Inputs {
        x: clouds(xyzs),
        c: clouds(rgbs),
        sel: core::array::from_fn(|i| sentence[i] as u32),
        pose: core::array::from_fn(|i| ps[i] as u32),
    }
}

fn model() -> Model<'static> {
    Model::load(golden_model_bytes()).expect("load")
}

#[test]
fn non_finite_points() {
    let (m, mut inp) = (model(), inputs());
    let mut arena = vec![0u8; m.arena_bytes()];
    for (obj, pt, v) in [
        (2usize, 17usize, f32::NAN),
        (0, 1023, f32::INFINITY),
        (10, 0, f32::NEG_INFINITY),
    ] {
        let keep = inp.x[obj][pt][1];
        inp.x[obj][pt][1] = v;
        let err = m
            .select(&mut arena, &objects(&inp.x, Some(&inp.c)), &inp.sel)
            .unwrap_err();
        assert_eq!(
            err,
            RunError::NonFinitePoint {
                object: obj as u16,
                point: pt as u32
            }
        );
        if obj < 7 {
            let err = test_support::poses_once(
                &m,
                &mut arena,
                &objects(&inp.x[..7], None),
                &[],
                &inp.pose,
            )
            .unwrap_err();
            assert_eq!(
                err,
                RunError::NonFinitePoint {
                    object: obj as u16,
                    point: pt as u32
                }
            );
            // as a context object it is caught too
            let err = test_support::poses_once(
                &m,
                &mut arena,
                &objects(&inp.x[7..8], None),
                &objects(&inp.x[..5], None),
                &inp.pose,
            );
            assert!(
                obj >= 5 || matches!(err, Err(RunError::NonFinitePoint { .. })),
                "{err:?}"
            );
        }
        inp.x[obj][pt][1] = keep;
    }
    // a non-finite colour is bad input too
    inp.c[4][9][0] = f32::NAN;
    let err = m
        .select(&mut arena, &objects(&inp.x, Some(&inp.c)), &inp.sel)
        .unwrap_err();
    assert!(
        matches!(err, RunError::NonFinitePoint { object: 4, .. }),
        "{err:?}"
    );
}

#[test]
fn empty_objects_and_wrong_point_counts() {
    let (m, inp) = (model(), inputs());
    let mut arena = vec![0u8; m.arena_bytes()];
    let mut objs = objects(&inp.x, Some(&inp.c));
    objs[3] = ObjectCloud {
        xyz: &[],
        rgb: Some(&[]),
    };
    assert_eq!(
        m.select(&mut arena, &objs, &inp.sel).unwrap_err(),
        RunError::EmptyObject { object: 3 }
    );
    let short = &inp.x[0][..1000];
    let q = [ObjectCloud {
        xyz: short,
        rgb: None,
    }];
    assert_eq!(
        test_support::poses_once(&m, &mut arena, &q, &[], &inp.pose).unwrap_err(),
        RunError::PointCount {
            object: 0,
            given: 1000,
            expected: 1024
        }
    );
    let no_rgb = objects(&inp.x[..2], None);
    assert!(matches!(
        m.select(&mut arena, &no_rgb, &inp.sel).unwrap_err(),
        RunError::MissingRgb { object: 0 }
    ));
}

#[test]
fn too_many_objects() {
    let (m, inp) = (model(), inputs());
    let mut arena = vec![0u8; m.arena_bytes()];
    let mut x = inp.x.clone();
    x.push(inp.x[0].clone());
    let mut c = inp.c.clone();
    c.push(inp.c[0].clone());
    assert_eq!(
        m.select(&mut arena, &objects(&x, Some(&c)), &inp.sel)
            .unwrap_err(),
        RunError::TooManyObjects { given: 12, max: 11 }
    );
    let q = objects(&x[..8], None);
    assert_eq!(
        test_support::poses_once(&m, &mut arena, &q, &[], &inp.pose).unwrap_err(),
        RunError::TooManyObjects { given: 8, max: 7 }
    );
    let o = objects(&x[..6], None);
    assert_eq!(
        test_support::poses_once(&m, &mut arena, &q[..2], &o, &inp.pose).unwrap_err(),
        RunError::TooManyObjects { given: 6, max: 5 }
    );
}

#[test]
fn token_ids_beyond_the_vocabulary() {
    let (m, inp) = (model(), inputs());
    let mut arena = vec![0u8; m.arena_bytes()];
    let mut s = inp.sel;
    s[6] = 111;
    assert_eq!(
        m.select(&mut arena, &objects(&inp.x, Some(&inp.c)), &s)
            .unwrap_err(),
        RunError::TokenOutOfRange {
            id: 111,
            vocab: 111
        }
    );
    let mut p = inp.pose;
    p[0] = u32::MAX;
    let q = objects(&inp.x[..2], None);
    assert_eq!(
        test_support::poses_once(&m, &mut arena, &q, &[], &p).unwrap_err(),
        RunError::TokenOutOfRange {
            id: u32::MAX,
            vocab: 111
        }
    );
}

#[test]
fn unknown_tokens_and_out_of_range_values() {
    let m = model();
    let tok = m.tokenizer().expect("vocabulary");
    let ok = StructureInstruction {
        shape: "circle",
        rotation: 0.0,
        position_x: 0.5,
        position_y: 0.0,
        radius: Some(0.1),
    };
    assert_eq!(
        tok.structure_sentence(&StructureInstruction {
            shape: "hexagon",
            ..ok
        })
        .unwrap_err(),
        TokenizerError::UnknownToken
    );
    assert_eq!(
        tok.structure_sentence(&StructureInstruction {
            position_x: 1.5,
            ..ok
        })
        .unwrap_err(),
        TokenizerError::ValueOutOfRange
    );
    assert_eq!(
        tok.structure_sentence(&StructureInstruction {
            rotation: f64::NAN,
            ..ok
        })
        .unwrap_err(),
        TokenizerError::ValueOutOfRange
    );
    let purple = Word::Discrete {
        ty: "color",
        value: "purple",
    };
    assert_eq!(
        tok.selection_sentence(&ok, &purple, &[]).unwrap_err(),
        TokenizerError::UnknownToken
    );
    let weight = Word::Compare {
        ty: "weight",
        comparator: "less",
    };
    assert_eq!(
        tok.selection_sentence(&ok, &weight, &[]).unwrap_err(),
        TokenizerError::UnknownToken
    );
}

#[test]
fn too_small_an_arena_reports_the_size_needed() {
    let (m, inp) = (model(), inputs());
    let need = m.arena_bytes();
    let mut small = vec![0u8; 1024];
    match m.select(&mut small, &objects(&inp.x, Some(&inp.c)), &inp.sel) {
        Err(RunError::ArenaTooSmall { needed, given }) => {
            assert_eq!(given, 1024);
            assert!(
                needed > 1024 && needed <= need,
                "needed {needed}, arena_bytes {need}"
            );
            // the reported size is enough
            let mut exact = vec![0u8; needed + 64];
            m.select(&mut exact, &objects(&inp.x, Some(&inp.c)), &inp.sel)
                .expect("reported size suffices");
        }
        other => panic!("{other:?}"),
    }
    let q = objects(&inp.x[..7], None);
    let mut out = [PoseOutput::default()];
    let err = m
        .poses(
            &mut small,
            &PoseRequest::new(&q, &[], &inp.pose)
                .sampling(Sampling::Sampled { seed: 1 }, out.len()),
            &mut into_slice(&mut out),
        )
        .unwrap_err();
    assert!(
        matches!(err, RunError::ArenaTooSmall { given: 1024, .. }),
        "{err:?}"
    );
    let mut arena = vec![0u8; need];
    let err = m
        .poses(
            &mut arena,
            &PoseRequest::new(&q, &[], &inp.pose).sampling(Sampling::Sampled { seed: 1 }, 0),
            &mut into_slice::<PoseOutput>(&mut []),
        )
        .unwrap_err();
    assert!(matches!(err, RunError::OutputTooSmall { .. }), "{err:?}");
}
