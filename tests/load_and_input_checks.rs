//! What the loader, the converter and the runtime refuse, on the golden checkpoints converted
//! by `weights-tool`: configurations beyond the runtime's limits, oversized or inconsistent
//! tensor tables, non-finite weights, inputs beyond the stated ranges and non-finite results;
//! and which unselected objects the pipeline keeps when there are more than fit. Header
//! edits go through `weights_tool::sfw_edit`, which recomputes the CRC, so each edit reaches
//! the check it targets.

use structformer::{clouds, golden_case, golden_dir, golden_model_bytes, model_dir_input, objects};
use structformer_runtime::format::{DType, NetworkKind};
use structformer_runtime::limits::*;
use structformer_runtime::{into_slice, PoseRequest};
use structformer_runtime::{LoadError, Model, PoseOutput, RunError, Sampling};
use weights_tool::convert::{convert_with, ConvertError, ConvertOptions};
use weights_tool::golden::GoldenCase;
use weights_tool::quant::Quant;
use weights_tool::sfw_edit::{Entry, SfwParts};
use weights_tool::sfw_writer::{AlignedBytes, WriteError};

fn load(b: &[u8]) -> Result<(), LoadError> {
    Model::load(AlignedBytes::from_slice(b).as_bytes()).map(|_| ())
}

fn parts() -> SfwParts {
    SfwParts::parse(golden_model_bytes()).expect("golden file parses")
}

/// One point list per object.
type Clouds = Vec<Vec<[f32; 3]>>;

/// Selection inputs with 11 objects, colours and the sentence.
fn selection_inputs() -> (Clouds, Clouds, [u32; 9]) {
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
    (
        clouds(xyzs),
        clouds(rgbs),
        core::array::from_fn(|i| sentence[i] as u32),
    )
}

fn tensor_mut<'p>(p: &'p mut SfwParts, name: &str) -> &'p mut Entry {
    p.tensors
        .iter_mut()
        .find(|t| t.name == name)
        .unwrap_or_else(|| panic!("{name}"))
}

/// Overwrites the 4-byte values of tensor `name` (f32 data) with `v`.
fn set_f32(p: &mut SfwParts, name: &str, v: f32) {
    let e = tensor_mut(p, name).clone();
    let at = p.data_index(e.offset).unwrap();
    for k in (0..e.len as usize).step_by(4) {
        p.data[at + k..at + k + 4].copy_from_slice(&v.to_le_bytes());
    }
}

#[test]
fn configuration_limits_are_checked_at_load() {
    assert!(load(&parts().build()).is_ok(), "rebuilding unchanged loads");
    type Edit = fn(&mut structformer_runtime::NetworkConfig);
    let cases: [(&str, Edit, u64); 8] = [
        ("num_pts", |c| c.num_pts = 1 << 20, 1 << 20),
        (
            "num_pts",
            |c| c.num_pts = MAX_NUM_PTS + 1,
            MAX_NUM_PTS as u64 + 1,
        ),
        (
            "ff_dim",
            |c| c.ff_dim = MAX_FF_DIM + 1,
            MAX_FF_DIM as u64 + 1,
        ),
        (
            "vocab_size",
            |c| c.vocab_size = MAX_VOCAB + 1,
            MAX_VOCAB as u64 + 1,
        ),
        (
            "position_rows",
            |c| c.position_rows = MAX_POSITION_ROWS + 1,
            MAX_POSITION_ROWS as u64 + 1,
        ),
        // a rate is reported as found: its f32 bit pattern
        (
            "structure_dropout (f32 bits)",
            |c| c.structure_dropout = 1.0,
            1.0f32.to_bits() as u64,
        ),
        (
            "object_dropout (f32 bits)",
            |c| c.object_dropout = -0.25,
            (-0.25f32).to_bits() as u64,
        ),
        (
            "encoder_dropout (f32 bits)",
            |c| c.encoder_dropout = f32::NAN,
            f32::NAN.to_bits() as u64,
        ),
    ];
    for (what, edit, value) in cases {
        for net in 0..2 {
            let mut p = parts();
            edit(&mut p.networks[net]);
            assert_eq!(
                load(&p.build()),
                Err(LoadError::UnsupportedConfig { what, value }),
                "{what}"
            );
        }
    }
    // the largest configuration the limits admit has a bounded arena (FORMAT.md states it)
    let mut sel = *Model::load(golden_model_bytes())
        .unwrap()
        .selection_config()
        .unwrap();
    let mut pose = *Model::load(golden_model_bytes())
        .unwrap()
        .pose_config()
        .unwrap();
    for c in [&mut sel, &mut pose] {
        c.num_pts = MAX_NUM_PTS;
        c.ff_dim = MAX_FF_DIM;
        c.num_layers = 12;
        c.pct_samples = [1024, 256];
        c.pct_neighbours = [128, 128];
        structformer_runtime::format::validate_config(c).unwrap_or_else(|e| panic!("{e}"));
    }
    sel.max_objects = 16;
    pose.max_objects = 16;
    pose.max_other_objects = 16;
    let floats = [
        structformer_runtime::nets::selection::arena_floats(&sel, 16).unwrap(),
        structformer_runtime::nets::pose::arena_floats(&pose, 7, 5).unwrap(),
    ];
    let bytes = floats.iter().max().unwrap() * 4 + 3;
    println!("largest arena under the limits: {bytes} bytes");
    assert!(bytes <= MAX_ARENA_BYTES, "{bytes}");
}

#[test]
fn tensor_table_is_bounded_and_resolved_in_one_pass() {
    // junk entries between every real one (zero-length, so no byte overlap) still load
    let mut p = parts();
    let real = std::mem::take(&mut p.tensors);
    println!("{} tensors in the golden file", real.len());
    let junk = (MAX_TENSORS as usize - real.len()) / real.len();
    for e in real {
        for j in 0..junk {
            p.tensors.push(Entry {
                name: format!("junk/{j}"),
                dtype: DType::F32,
                shape: e.shape_zero(),
                offset: e.offset,
                len: 0,
            });
        }
        p.tensors.push(e);
    }
    assert!(p.tensors.len() <= MAX_TENSORS as usize);
    let padded = AlignedBytes::from_slice(&p.build());
    let t = std::time::Instant::now();
    assert!(Model::load(padded.as_bytes()).is_ok());
    let junk_load = t.elapsed();
    let t = std::time::Instant::now();
    assert!(Model::load(golden_model_bytes()).is_ok());
    println!(
        "{} table entries: load {junk_load:?}, plain file {:?} (printed, not asserted)",
        p.tensors.len(),
        t.elapsed()
    );
    // a million junk entries are refused by count before any lookup
    let e = p.tensors[0].clone();
    p.tensors.resize(MAX_TENSORS as usize + 1, e);
    assert_eq!(
        load(&p.build()),
        Err(LoadError::UnsupportedConfig {
            what: "n_tensors",
            value: MAX_TENSORS as u64 + 1
        })
    );
}

trait ZeroShape {
    fn shape_zero(&self) -> structformer_runtime::format::Shape;
}
impl ZeroShape for Entry {
    fn shape_zero(&self) -> structformer_runtime::format::Shape {
        structformer_runtime::format::Shape::new(&[0]).unwrap()
    }
}

#[test]
fn weights_are_checked_once_at_load() {
    let name = "selection/encoder.layers.0.linear1.weight";
    for v in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut p = parts();
        set_f32(&mut p, name, v);
        assert!(
            matches!(load(&p.build()), Err(LoadError::NonFiniteWeight { network: NetworkKind::Selection, name: n }) if n.as_str() == name)
        );
    }
    // a bias (always f32) too
    let mut p = parts();
    set_f32(&mut p, "pose/obj_dist.predict.bias", f32::NAN);
    assert!(matches!(
        load(&p.build()),
        Err(LoadError::NonFiniteWeight {
            network: NetworkKind::Pose,
            ..
        })
    ));
    // f16 and int8 files
    let dirs = [model_dir_input(&golden_dir().join("selection"))];
    for quant in [Quant::F16, Quant::Int8] {
        let good = convert_with(
            &dirs,
            ConvertOptions {
                quant,
                ..Default::default()
            },
        )
        .unwrap();
        let base = SfwParts::parse(&good).unwrap();
        let f16 = base
            .tensors
            .iter()
            .find(|t| t.dtype == DType::F16)
            .unwrap()
            .clone();
        for bits in [0x7c00u16, 0xfc00, 0x7e00] {
            let mut p = base.clone();
            let at = p.data_index(f16.offset).unwrap() + 2 * 7;
            p.data[at..at + 2].copy_from_slice(&bits.to_le_bytes());
            assert!(
                matches!(load(&p.build()), Err(LoadError::NonFiniteWeight { .. })),
                "{quant:?} {bits:#x}"
            );
        }
        if quant == Quant::Int8 {
            let (e, so) = base
                .tensors
                .iter()
                .find_map(|t| match t.dtype {
                    DType::I8RowScaled { scales_offset } => Some((t.clone(), scales_offset)),
                    _ => None,
                })
                .unwrap();
            for s in [
                1e30f32,
                MAX_INT8_SCALE * 1.001,
                -1.0,
                f32::NAN,
                f32::INFINITY,
            ] {
                let mut p = base.clone();
                let at = p.data_index(so).unwrap();
                p.data[at..at + 4].copy_from_slice(&s.to_le_bytes());
                assert!(
                    matches!(load(&p.build()), Err(LoadError::ScaleOutOfRange { name, .. }) if name.as_str() == e.name),
                    "scale {s}"
                );
            }
            let mut p = base.clone();
            let at = p.data_index(so).unwrap();
            p.data[at..at + 4].copy_from_slice(&MAX_INT8_SCALE.to_le_bytes());
            assert_eq!(load(&p.build()), Ok(()), "the stated maximum is accepted");
        }
    }
    // overlapping byte ranges: a tensor aliasing its predecessor, and one aliasing the header
    let mut p = parts();
    let prev = p.tensors[10].offset;
    p.tensors[11].offset = prev;
    assert_eq!(
        load(&p.build()),
        Err(LoadError::TensorOverlap { offset: prev })
    );
    let mut p = parts();
    p.tensors[0].offset = 0;
    assert_eq!(
        load(&p.build()),
        Err(LoadError::TensorOverlap { offset: 0 })
    );
}

#[test]
fn converter_refuses_non_finite_weights_for_every_type() {
    for quant in [Quant::F32, Quant::F16, Quant::Int8] {
        for (name, v) in [
            ("encoder.layers.1.linear2.weight", f32::NAN),
            ("rearrange_object_fier.0.bias", f32::INFINITY),
        ] {
            let mut d = model_dir_input(&golden_dir().join("selection"));
            let t = d.state_dict.get_mut(name).unwrap();
            let weights_tool::checkpoint::TensorData::F32(data) = &mut t.data else {
                panic!()
            };
            data[3] = v;
            match convert_with(
                &[d],
                ConvertOptions {
                    quant,
                    ..Default::default()
                },
            ) {
                Err(ConvertError::Write(WriteError::Quantise { name: n, msg })) => {
                    assert!(
                        n.ends_with(name) && msg.contains("non-finite"),
                        "{n}: {msg}"
                    )
                }
                other => panic!("{quant:?} {name}: {:?}", other.map(|b| b.len())),
            }
        }
    }
}

#[test]
fn inputs_beyond_the_stated_ranges_are_errors() {
    let m = Model::load(golden_model_bytes()).unwrap();
    let mut arena = vec![0u8; m.arena_bytes()];
    let (mut x, mut c, sel) = selection_inputs();
    x[3][5][0] = 1e19;
    assert_eq!(
        m.select(&mut arena, &objects(&x, Some(&c)), &sel),
        Err(RunError::PointOutOfRange {
            object: 3,
            point: 5
        })
    );
    let q = objects(&x[..4], None);
    let pose_sentence = [sel[0], sel[1], sel[2], sel[3], sel[4]];
    assert_eq!(
        test_support::poses_once(&m, &mut arena, &q, &[], &pose_sentence),
        Err(RunError::PointOutOfRange {
            object: 3,
            point: 5
        })
    );
    x[3][5][0] = -MAX_ABS_COORD * 1.0001;
    assert_eq!(
        m.select(&mut arena, &objects(&x, Some(&c)), &sel),
        Err(RunError::PointOutOfRange {
            object: 3,
            point: 5
        })
    );
    let (x0, _, _) = selection_inputs();
    x = x0;
    for p in c[7].iter_mut() {
        *p = [1e30; 3];
    }
    assert_eq!(
        m.select(&mut arena, &objects(&x, Some(&c)), &sel),
        Err(RunError::PointOutOfRange {
            object: 7,
            point: 0
        })
    );
    // at the stated bounds everything is finite: one object far out, colours at the limit
    for p in c[7].iter_mut() {
        *p = [MAX_ABS_COLOUR, -MAX_ABS_COLOUR, MAX_ABS_COLOUR];
    }
    for p in x[2].iter_mut() {
        p[0] += MAX_ABS_COORD - 2.0;
    }
    x[4][0] = [-MAX_ABS_COORD; 3];
    let out = m
        .select(&mut arena, &objects(&x, Some(&c)), &sel)
        .expect("in range");
    assert!(out.logits.iter().all(|l| l.is_finite()));
    let mut poses = [PoseOutput::default()];
    let r = m.poses(
        &mut arena,
        &PoseRequest::new(
            &objects(&x[..5], None),
            &objects(&x[5..10], None),
            &pose_sentence,
        )
        .sampling(Sampling::Deterministic, poses.len()),
        &mut into_slice(&mut poses),
    );
    assert_eq!(r, Ok(1));
}

#[test]
fn non_finite_results_are_errors_not_ok() {
    // finite but absurd weights overflow: reported, never returned as a NaN logit
    let mut p = parts();
    set_f32(&mut p, "selection/rearrange_object_fier.4.bias", 1e30);
    set_f32(&mut p, "selection/rearrange_object_fier.6.weight", 1e10);
    let b = AlignedBytes::from_slice(&p.build());
    let m = Model::load(b.as_bytes()).unwrap();
    let mut arena = vec![0u8; m.arena_bytes()];
    let (x, c, sel) = selection_inputs();
    assert_eq!(
        m.select(&mut arena, &objects(&x, Some(&c)), &sel),
        Err(RunError::NonFiniteOutput)
    );
    let mut p = parts();
    set_f32(&mut p, "pose/obj_dist.predict.bias", 3e38);
    set_f32(&mut p, "pose/obj_dist.predict.weight", 3e38);
    let b = AlignedBytes::from_slice(&p.build());
    let m = Model::load(b.as_bytes()).unwrap();
    let q = objects(&x[..3], None);
    assert_eq!(
        test_support::poses_once(
            &m,
            &mut arena,
            &q,
            &[],
            &[sel[0], sel[1], sel[2], sel[3], sel[4]]
        ),
        Err(RunError::NonFiniteOutput)
    );
}

/// The unselected objects `context_objects` should keep, computed independently (f64,
/// a sort): nearest centres to the selected objects' mean centre, ties to the lower index.
fn nearest_context(x: &[Vec<[f32; 3]>], selected: &[bool], max: usize) -> Vec<u8> {
    let centre = |o: &Vec<[f32; 3]>| -> [f64; 3] {
        let n = o.len() as f64;
        core::array::from_fn(|k| o.iter().map(|p| p[k] as f64).sum::<f64>() / n)
    };
    let sel: Vec<[f64; 3]> = (0..x.len())
        .filter(|&i| selected[i])
        .map(|i| centre(&x[i]))
        .collect();
    let r: [f64; 3] =
        core::array::from_fn(|k| sel.iter().map(|c| c[k]).sum::<f64>() / sel.len() as f64);
    let mut cand: Vec<(f64, usize)> = (0..x.len())
        .filter(|&i| !selected[i])
        .map(|i| {
            let c = centre(&x[i]);
            ((0..3).map(|k| (c[k] - r[k]) * (c[k] - r[k])).sum(), i)
        })
        .collect();
    cand.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut keep: Vec<u8> = cand.iter().take(max).map(|c| c.1 as u8).collect();
    keep.sort();
    keep
}

#[test]
fn unselected_objects_beyond_the_context_limit_are_chosen_by_the_documented_rule() {
    let m = Model::load(golden_model_bytes()).unwrap();
    let mut arena = vec![0u8; m.arena_bytes()];
    let (x, c, sel) = selection_inputs();
    let objs = objects(&x, Some(&c));
    let s = m.select(&mut arena, &objs, &sel).unwrap();
    let unselected = s.selected.iter().filter(|v| !**v).count();
    assert!(unselected > 5, "the case leaves {unselected} unselected");
    let mut out = [PoseOutput::default()];
    let r = m
        .rearrange(
            &mut arena,
            &objs,
            &sel,
            Sampling::Deterministic,
            out.len(),
            &mut into_slice(&mut out),
        )
        .expect("rearrange with 11 objects");
    let want = nearest_context(&x, &s.selected, 5);
    assert_eq!(r.context.as_slice(), want.as_slice());
    assert_eq!(
        structformer_runtime::context_objects(&objs, &s.selected, 5).count_ones(),
        5
    );
    // the same bits as the pose call with those context objects
    let query: Vec<_> = r.query.iter().map(|&i| objs[i as usize]).collect();
    let others: Vec<_> = r.context.iter().map(|&i| objs[i as usize]).collect();
    let ps: [u32; 5] = core::array::from_fn(|i| sel[i]);
    let direct = test_support::poses_once(&m, &mut arena, &query, &others, &ps).unwrap();
    assert_eq!(out[0], direct);

    // plan() takes the same context; the score it reports for its choice is the critic's
    // against every unselected object (on this scene the object left out of the context
    // changes no cost, so this does not tell the two obstacle sets apart)
    let mut scores = [structformer_runtime::Score::default(); 2];
    let mut best = PoseOutput::default();
    let table = structformer_runtime::Table::default();
    let p = m
        .plan(
            &mut arena,
            &objs,
            &sel,
            structformer_runtime::Planning::Best {
                seed: 3,
                samples: 2,
            },
            &table,
            &mut into_slice(&mut scores),
            &mut best,
        )
        .expect("plan with 11 objects");
    assert_eq!(p.rearrange.context, r.context);
    let all: Vec<_> = (0..objs.len())
        .filter(|&i| !s.selected[i])
        .map(|i| objs[i])
        .collect();
    let rescored =
        structformer_runtime::critic::score(&table, &query, &all, &best, m.shape_of(&ps)).unwrap();
    assert_eq!(rescored, scores[p.best]);
    // all unselected objects at once exceed the pose network's context: a typed error
    assert_eq!(
        test_support::poses_once(&m, &mut arena, &query, &all, &ps),
        Err(RunError::TooManyObjects {
            given: unselected as u32,
            max: 5
        })
    );
}
