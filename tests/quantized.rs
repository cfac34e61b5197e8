//! Quantised weights (f16, int8 with row scales; `docs/quantization.md`): accuracy bounds on
//! the golden suite, file sizes, exactness of f16 against the dequantised f32 twin, determinism, no
//! heap use, and clean errors for corrupted quantised files.
//!
//! `cargo test --release --test quantized -- --nocapture accuracy` prints the accuracy table.

use std::sync::OnceLock;

use structformer::{
    clouds, golden_case, golden_cases, golden_dir, load_and_run_selection,
    load_and_run_selection_in_place, model_dir_input, objects, original_config_model_bytes_quant,
    reseal, Rng,
};
use structformer_runtime::format::DType;
use structformer_runtime::{into_slice, PoseRequest};
use structformer_runtime::{Error, LoadError, Model, PoseOutput, Sampling};
use weights_tool::conform::run_case;
use weights_tool::convert::{
    convert_sections, convert_with, write_file, ConvertOptions, ModelDirInput,
};
use weights_tool::golden::GoldenCase;
use weights_tool::quant::{fake_quantize, Quant};
use weights_tool::sfw_writer::AlignedBytes;

// the shared per-thread counting allocator (tests in this binary run in parallel)
#[global_allocator]
static GLOBAL: structformer::alloc_count::Counting = structformer::alloc_count::Counting;
use structformer::alloc_count::calls as allocs;

const TYPES: [Quant; 3] = [Quant::F32, Quant::F16, Quant::Int8];

fn golden_inputs() -> [ModelDirInput; 2] {
    [
        model_dir_input(&golden_dir().join("selection")),
        model_dir_input(&golden_dir().join("pose")),
    ]
}

/// Both golden networks converted as `q`, once per process.
fn golden(q: Quant) -> &'static [u8] {
    static FILES: OnceLock<Vec<AlignedBytes>> = OnceLock::new();
    let files = FILES.get_or_init(|| {
        let dirs = golden_inputs();
        TYPES
            .iter()
            .map(|&q| {
                AlignedBytes::from_slice(
                    &convert_with(
                        &dirs,
                        ConvertOptions {
                            quant: q,
                            ..Default::default()
                        },
                    )
                    .expect("convert"),
                )
            })
            .collect()
    });
    files[TYPES.iter().position(|&t| t == q).expect("type")].as_bytes()
}

fn name(q: Quant) -> &'static str {
    match q {
        Quant::F32 => "f32",
        Quant::F16 => "f16",
        Quant::Int8 => "int8",
    }
}

/// Bounds this suite enforces per output: (largest, mean) absolute error. docs/quantization.md
/// explains each.
fn bounds(q: Quant) -> (f32, f32) {
    match q {
        Quant::F32 => (3e-5, 3e-5),
        Quant::F16 => (0.05, 0.01),
        // Int8 computes in int8 with quantised activations. On these random networks a change
        // of one quantisation step in one activation already moves the pose outputs by up to
        // 0.7 (tests/int8_scheme.rs measures that sensitivity), so the distance to the f32
        // reference says nothing about the arithmetic: that is checked exactly against the
        // reference's emulation of it (tests/int8_scheme.rs), and int8 accuracy on the trained
        // default (tests/default_model.rs). Here int8 keeps only the confident decisions.
        Quant::Int8 => (f32::INFINITY, f32::INFINITY),
    }
}

#[test]
fn accuracy_table_and_bounds() {
    let cases = golden_cases();
    println!("| case | output | f32 max | f32 mean | f16 max | f16 mean | int8 max | int8 mean |");
    println!("|---|---|---|---|---|---|---|---|");
    type Row = (String, &'static str, Vec<(f32, f32)>); // case, output, (max, mean) per type
    let mut rows: Vec<Row> = Vec::new();
    let mut failures = Vec::new();
    for (ti, &q) in TYPES.iter().enumerate() {
        let model = Model::load(golden(q)).expect("load");
        let mut arena = vec![0u8; model.arena_bytes()];
        for case in &cases {
            let r = run_case(&model, &mut arena, case).expect("case");
            for ((out, err, _), mean) in r.errors.iter().zip(&r.mean) {
                let idx = rows
                    .iter()
                    .position(|x| x.0 == r.name && x.1 == *out)
                    .unwrap_or_else(|| {
                        rows.push((r.name.clone(), out, vec![(0.0, 0.0); 3]));
                        rows.len() - 1
                    });
                rows[idx].2[ti] = (*err, *mean);
                let (max_b, mean_b) = bounds(q);
                if !(*err <= max_b && *mean <= mean_b) {
                    failures.push(format!(
                        "{} {} {out}: max {err} (bound {max_b}), mean {mean} (bound {mean_b})",
                        name(q),
                        r.name
                    ));
                }
            }
            // f32: every decision; quantised: every decision the reference is confident about
            if r.flipped_confident > 0 || (q == Quant::F32 && r.flipped > 0) {
                failures.push(format!(
                    "{} {}: {} selection decisions differ",
                    name(q),
                    r.name,
                    r.flipped
                ));
            }
        }
    }
    for (case, out, v) in &rows {
        let cells: Vec<String> = v
            .iter()
            .map(|(m, a)| format!("{m:.2e} | {a:.2e}"))
            .collect();
        println!("| {case} | {out} | {} |", cells.join(" | "));
    }
    for (ti, &q) in TYPES.iter().enumerate() {
        for out in ["logits", "struct_pose", "obj_poses"] {
            let sel: Vec<(f32, f32)> = rows
                .iter()
                .filter(|r| r.1 == out)
                .map(|r| r.2[ti])
                .collect();
            let worst = sel.iter().map(|e| e.0).fold(0.0, f32::max);
            let mean = sel.iter().map(|e| e.1).sum::<f32>() / sel.len().max(1) as f32;
            println!(
                "{:>5} {out:<12} worst max {worst:.3e}, average mean {mean:.3e}",
                name(q)
            );
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// An f16 file runs to exactly the bits of an f32 file holding its dequantised weights: the
/// kernels dequantise exactly and keep the f32 evaluation order. (Int8 files compute in int8
/// with quantised activations, so their twin differs; the kernel's own tests check it against
/// its specification, and `accuracy_table_and_bounds` measures it against the reference.)
#[test]
fn f16_files_equal_their_dequantised_f32_twin() {
    let dirs = golden_inputs();
    for q in [Quant::F16] {
        let (mut secs, vocab) =
            convert_sections(&dirs, ConvertOptions::default()).expect("sections");
        fake_quantize(&mut secs, q).expect("fake quantise");
        let twin = AlignedBytes::from_slice(&write_file(&secs, &vocab, Quant::F32).expect("write"));
        for case in [
            "sel_max_objects_relational",
            "pose_sampled_max_objects",
            "pose_max_objects",
        ] {
            let a = outputs(golden(q), case);
            let b = outputs(twin.as_bytes(), case);
            assert!(
                a.len() > 10 && a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
                "{} {case}",
                name(q)
            );
        }
    }
}

/// Every output value of one case (logits, or every sample's structure and object poses).
fn outputs(bytes: &[u8], case: &str) -> Vec<f32> {
    let model = Model::load(bytes).expect("load");
    let mut arena = vec![0u8; model.arena_bytes()];
    let c = golden_case(case);
    match &c.case {
        GoldenCase::Selection {
            xyzs,
            rgbs,
            sentence,
            ..
        } => {
            let (x, cl) = (clouds(xyzs), clouds(rgbs));
            let s: [u32; 9] = core::array::from_fn(|i| sentence[i] as u32);
            model
                .select(&mut arena, &objects(&x, Some(&cl)), &s)
                .expect("select")
                .logits
                .to_vec()
        }
        GoldenCase::Pose {
            xyzs,
            other_xyzs,
            sentence,
            ..
        } => {
            let (qx, ox) = (clouds(xyzs), clouds(other_xyzs));
            let s: [u32; 5] = core::array::from_fn(|i| sentence[i] as u32);
            let mut outs = vec![PoseOutput::default(); 4];
            model
                .poses(
                    &mut arena,
                    &PoseRequest::new(&objects(&qx, None), &objects(&ox, None), &s)
                        .sampling(Sampling::Sampled { seed: 9 }, outs.len()),
                    &mut into_slice(&mut outs),
                )
                .expect("poses");
            outs.iter()
                .flat_map(|o| {
                    o.structure
                        .iter()
                        .copied()
                        .chain(o.objects.iter().flatten().copied())
                })
                .collect()
        }
    }
}

#[test]
fn two_runs_are_bit_identical_per_type() {
    for q in TYPES {
        for case in ["sel_tiny_and_large", "pose_sampled_circle"] {
            let a = outputs(golden(q), case);
            // a second, independent copy of the file at another address
            let copy = AlignedBytes::from_slice(golden(q));
            let b = outputs(copy.as_bytes(), case);
            assert!(
                a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
                "{} {case}",
                name(q)
            );
        }
    }
}

/// Pose samples decoded together (an arena with room for the batch) have the bits of samples
/// decoded one at a time (`arena_bytes()`), for every weight type: the kernels' per-row
/// arithmetic does not depend on how many rows a call takes.
#[test]
fn batched_samples_equal_one_at_a_time_per_type() {
    let c = golden_case("pose_sampled_max_objects");
    let GoldenCase::Pose {
        xyzs,
        other_xyzs,
        sentence,
        ..
    } = &c.case
    else {
        unreachable!()
    };
    let (qx, ox) = (clouds(xyzs), clouds(other_xyzs));
    let s: [u32; 5] = core::array::from_fn(|i| sentence[i] as u32);
    let bits = |o: &[PoseOutput]| -> Vec<u32> {
        o.iter()
            .flat_map(|o| {
                o.structure
                    .iter()
                    .chain(o.objects.iter().flatten())
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    for q in TYPES {
        let model = Model::load(golden(q)).expect("load");
        let run = |bytes: usize| {
            let mut arena = vec![0u8; bytes];
            let mut outs = vec![PoseOutput::default(); 11];
            model
                .poses(
                    &mut arena,
                    &PoseRequest::new(&objects(&qx, None), &objects(&ox, None), &s)
                        .sampling(Sampling::Sampled { seed: 4 }, outs.len()),
                    &mut into_slice(&mut outs),
                )
                .expect("poses");
            bits(&outs)
        };
        let one = run(model.arena_bytes());
        assert!(model.arena_bytes_batched(8) > model.arena_bytes());
        assert!(run(model.arena_bytes_batched(8)) == one, "{}", name(q));
        assert!(run(model.arena_bytes_batched(3)) == one, "{}", name(q));
    }
}

fn dtype_bytes(bytes: &[u8]) -> std::collections::BTreeMap<&'static str, u64> {
    let m = Model::load(bytes).expect("load");
    let mut by = std::collections::BTreeMap::new();
    for t in m.header().tensors() {
        let k = match t.dtype {
            DType::F32 => "f32",
            DType::F16 => "f16",
            DType::I8RowScaled { .. } => "i8",
        };
        *by.entry(k).or_insert(0) += t.len
            + if k == "i8" {
                t.shape.dims[0] as u64 * 4
            } else {
                0
            };
    }
    by
}

#[test]
fn file_sizes_within_limits() {
    let golden_f32 = golden(Quant::F32).len() as f64;
    let orig: Vec<AlignedBytes> = TYPES
        .iter()
        .map(|&q| original_config_model_bytes_quant(q))
        .collect();
    let orig_f32 = orig[0].as_bytes().len() as f64;
    for (i, &q) in TYPES.iter().enumerate() {
        let g = golden(q).len() as f64;
        let o = orig[i].as_bytes().len() as f64;
        println!(
            "{:>5}: golden {:>10} bytes ({:5.1}%), original config {:>10} bytes ({:5.1}%); golden by dtype {:?}",
            name(q),
            g,
            100.0 * g / golden_f32,
            o,
            100.0 * o / orig_f32,
            dtype_bytes(golden(q))
        );
        let limit = match q {
            Quant::F32 => 1.0,
            Quant::F16 => 0.55,
            Quant::Int8 => 0.30,
        };
        assert!(
            g <= limit * golden_f32 && o <= limit * orig_f32,
            "{}: over {limit}",
            name(q)
        );
    }
    // the quantised original configuration still runs in the f32 arena bound
    let m = Model::load(orig[2].as_bytes()).expect("load");
    assert!(m.arena_bytes() <= 512 * 1024);
}

#[test]
fn quantised_inference_allocates_nothing() {
    let sel = golden_case("sel_max_objects_relational");
    let pose = golden_case("pose_sampled_max_objects");
    let GoldenCase::Selection {
        xyzs,
        rgbs,
        sentence,
        ..
    } = &sel.case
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
    } = &pose.case
    else {
        unreachable!()
    };
    let (qx, ox) = (clouds(xyzs), clouds(other_xyzs));
    let ps: [u32; 5] = core::array::from_fn(|i| sentence[i] as u32);
    let sel_objs = objects(&sx, Some(&sc));
    let (qo, oo) = (objects(&qx, None), objects(&ox, None));
    let mut out = vec![PoseOutput::default(); 4];
    let mut arena = vec![0u8; 1 << 20];
    for q in [Quant::F16, Quant::Int8] {
        let bytes = golden(q);
        let before = allocs();
        let model = Model::load(bytes).expect("load");
        let s = model.select(&mut arena, &sel_objs, &ss).expect("select");
        let n = model
            .poses(
                &mut arena,
                &PoseRequest::new(&qo, &oo, &ps).sampling(Sampling::Sampled { seed: 3 }, out.len()),
                &mut into_slice(&mut out),
            )
            .expect("sampled");
        let d = test_support::poses_once(&model, &mut arena, &qo, &oo, &ps).expect("deterministic");
        let after = allocs();
        assert_eq!(
            after - before,
            0,
            "{}: the runtime allocated {} times",
            name(q),
            after - before
        );
        assert!(s.logits.len() == 11 && n == 4 && d.objects.len() == qo.len());
    }
    let boxed = std::hint::black_box(Box::new([0u8; 64]));
    assert!(allocs() > 0 && boxed[0] == 0, "the counter counts");
}

// ---- corrupted quantised files ----

#[test]
fn corrupted_quantised_files_error_cleanly() {
    // each corruption is made in place in one aligned working copy and put back after its check
    let load = load_and_run_selection_in_place;
    // under emulation (.ci/cross-aarch64.sh sets STRUCTFORMER_TEST_EMULATED) a quarter of the
    // corruptions, the first of the same sequence: the checks are the target's integer code,
    // and the full set runs natively
    let share = if std::env::var_os("STRUCTFORMER_TEST_EMULATED").is_some() {
        4
    } else {
        1
    };
    for q in [Quant::F16, Quant::Int8] {
        let file = AlignedBytes::from_slice(
            &convert_with(
                &[model_dir_input(&golden_dir().join("selection"))],
                ConvertOptions {
                    quant: q,
                    ..Default::default()
                },
            )
            .expect("convert"),
        );
        let good = file.as_bytes();
        assert!(load(good).is_ok());
        let hlen = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
        let mut rng = Rng(11);
        for cut in (0..32 + hlen + 64)
            .step_by(7)
            .chain((0..100 / share).map(|_| rng.below(good.len())))
        {
            assert!(
                load(&good[..cut]).is_err(),
                "{} truncated at {cut} loads",
                name(q)
            );
        }
        let mut work = file.clone();
        for _ in 0..200 / share {
            let at = rng.below(good.len());
            let bit = 1 << rng.below(8);
            work.as_bytes_mut()[at] ^= bit;
            let loads = load(work.as_bytes()).is_ok();
            work.as_bytes_mut()[at] ^= bit;
            assert!(!loads, "{} flip at {at} loads", name(q));
        }
        let head = &good[..32 + hlen];
        let (mut errs, mut kinds) = (0, std::collections::BTreeSet::new());
        for _ in 0..800 / share {
            let b = work.as_bytes_mut();
            for _ in 0..1 + rng.below(3) {
                let at = 32 + rng.below(hlen);
                b[at] = if rng.below(2) == 0 {
                    b[at] ^ (1 << rng.below(8))
                } else {
                    rng.next() as u8
                };
            }
            reseal(b);
            if let Err(e) = load(work.as_bytes()) {
                errs += 1;
                kinds.insert(structformer::error_kind(&e));
            }
            work.as_bytes_mut()[..head.len()].copy_from_slice(head);
        }
        assert_eq!(work.as_bytes(), good, "every corruption was put back");
        println!(
            "{}: {} resealed header corruptions, {errs} errors {kinds:?}",
            name(q),
            800 / share
        );
        assert!(errs > 500 / share && kinds.len() >= 4, "{errs} {kinds:?}");
    }
    // a non-finite int8 row scale (CRC resealed) is refused at load
    let good = convert_with(
        &[model_dir_input(&golden_dir().join("selection"))],
        ConvertOptions {
            quant: Quant::Int8,
            ..Default::default()
        },
    )
    .expect("convert");
    let m = Model::load(AlignedBytes::from_slice(&good).as_bytes()).map(|m| {
        m.header().tensors().find_map(|t| match t.dtype {
            DType::I8RowScaled { scales_offset } => Some(scales_offset as usize),
            _ => None,
        })
    });
    let at = m.expect("load").expect("an int8 tensor");
    let mut b = good.clone();
    b[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    reseal(&mut b);
    assert!(matches!(
        load_and_run_selection(&b).unwrap_err(),
        Error::Load(LoadError::ScaleOutOfRange { .. })
    ));
}
