//! The int8 arithmetic of docs/contract.md ("Int8 arithmetic") against the PyTorch
//! reference's emulation of it (`reference/structformer_ref/int8_scheme.py`), whose cases are
//! in `tests/golden/int8_cases/` (`python -m structformer_ref.int8_golden`):
//!
//! - single int8 matrix products (`linear_cases.safetensors`): bit for bit, on the SIMD path
//!   and the portable one;
//! - the golden networks converted with `--quant int8` (`weights-tool convert
//!   tests/golden/selection tests/golden/pose --quant int8`) on the golden cases' inputs:
//!   within [`EXACT_TOL`], the f32 rounding of the float layers between the int8 ones, where
//!   the reference finds the case insensitive to that rounding, and within
//!   [`SENSITIVE_FACTOR`] times the reference's own sensitivity where it does not.

use std::collections::BTreeMap;
use std::path::PathBuf;

use safetensors::SafeTensors;
use structformer::golden_dir;
use structformer_runtime::kernels::{force_portable, linear_w, Wt};
use structformer_runtime::Model;
use weights_tool::conform::run_case;
use weights_tool::convert::{convert_with, ConvertOptions};
use weights_tool::golden::read_case;
use weights_tool::quant::Quant;
use weights_tool::sfw_writer::AlignedBytes;

fn cases_dir() -> PathBuf {
    golden_dir().join("int8_cases")
}

fn f32s(st: &SafeTensors<'_>, name: &str) -> Option<Vec<f32>> {
    let t = st.tensor(name).ok()?;
    assert_eq!(t.dtype(), safetensors::Dtype::F32, "{name}");
    Some(
        t.data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
    )
}

fn i8s(st: &SafeTensors<'_>, name: &str) -> Vec<i8> {
    let t = st.tensor(name).expect(name);
    assert_eq!(t.dtype(), safetensors::Dtype::I64, "{name}");
    t.data()
        .chunks_exact(8)
        .map(|b| {
            i8::try_from(i64::from_le_bytes(b.try_into().expect("8 bytes"))).expect("int8 weight")
        })
        .collect()
}

#[test]
fn int8_products_equal_the_reference_bit_for_bit() {
    let bytes = std::fs::read(cases_dir().join("linear_cases.safetensors"))
        .expect("linear_cases.safetensors");
    let st = SafeTensors::deserialize(&bytes).expect("safetensors");
    let (_, header) = SafeTensors::read_metadata(&bytes).expect("metadata");
    let meta: BTreeMap<String, String> = header
        .metadata()
        .iter()
        .flatten()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let n: usize = meta["cases"].parse().expect("case count");
    assert!(n >= 10, "{n} cases");
    let mut compared = 0;
    for portable in [false, true] {
        force_portable(portable);
        for i in 0..n {
            let p = format!("c{i:02}_");
            let x = f32s(&st, &format!("{p}x")).expect("x");
            let q = i8s(&st, &format!("{p}q"));
            let sw = f32s(&st, &format!("{p}sw")).expect("sw");
            let bias = f32s(&st, &format!("{p}bias"));
            let want = f32s(&st, &format!("{p}y")).expect("y");
            let out = sw.len();
            let k = q.len() / out;
            let rows = x.len() / k;
            let mut y = vec![f32::NAN; rows * out];
            linear_w(
                &mut y,
                &x,
                Wt::I8 { q: &q, scales: &sw },
                bias.as_deref(),
                rows,
                k,
                out,
            )
            .expect("kernel");
            for (j, (g, w)) in y.iter().zip(&want).enumerate() {
                assert_eq!(
                    g.to_bits(),
                    w.to_bits(),
                    "case {i} ({rows}x{k}x{out}) value {j}: {g} against {w} (portable {portable})"
                );
            }
            compared += y.len();
        }
    }
    force_portable(false);
    assert!(compared > 1000, "{compared} values");
}

/// Largest absolute difference between the runtime and the reference's emulation on a whole
/// network where no activation lands near a rounding boundary of its int8 quantisation: the
/// integer sums are exact, and what is left is the f32 rounding of the float layers between
/// them (attention, norms, softmax), which the two evaluate in other orders.
const EXACT_TOL: f32 = 1e-5;

/// Where the float layers' last bits do move an activation across a rounding boundary, that
/// activation moves by one quantisation step, and a random network amplifies it. The reference
/// measures how far its own outputs move when the object embeddings change in their last bits
/// (`sensitivity_<output>`, 8 draws of a 1e-6 relative change); there the runtime must lie
/// within this many times that (docs/quantization.md, "Conformance of int8").
const SENSITIVE_FACTOR: f32 = 4.0;

/// Runs every `sel_`/`pose_` case of `dir` on `file` against [`EXACT_TOL`] and the cases' own
/// sensitivity; returns (exact outputs, outputs).
fn networks_match(file: &[u8], dir: &std::path::Path) -> (usize, usize) {
    let crc = format!(
        "{:08x}",
        u32::from_le_bytes(file[24..28].try_into().expect("crc"))
    );
    let model = Model::load(file).expect("load");
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("cases")
        .map(|e| e.expect("entry").path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("sel_") || n.starts_with("pose_"))
        })
        .collect();
    paths.sort();
    let (mut failures, mut exact, mut outputs) = (Vec::new(), 0, 0);
    for p in &paths {
        let case = read_case(p).expect("case");
        assert_eq!(
            case.metadata.get("model_crc32"),
            Some(&crc),
            "{}: made for another int8 file: regenerate {}",
            case.name,
            dir.display()
        );
        let r = run_case(&model, &mut arena, &case).expect("run");
        for (out, err, _) in &r.errors {
            let sens: f32 = case
                .metadata
                .get(&format!("sensitivity_{out}"))
                .and_then(|v| v.parse().ok())
                .expect("sensitivity");
            let bound = EXACT_TOL.max(SENSITIVE_FACTOR * sens);
            println!("{:<36} {out:<12} {err:.3e} (reference's own sensitivity {sens:.1e}, bound {bound:.1e})", r.name);
            if *err <= EXACT_TOL {
                exact += 1;
            }
            // negated so that a NaN error fails too
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            if !(*err <= bound) {
                failures.push(format!("{} {out}: {err} (bound {bound})", r.name));
            }
            outputs += 1;
        }
        if r.flipped > 0 {
            failures.push(format!(
                "{}: {} selection decisions differ from the emulation",
                r.name, r.flipped
            ));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
    println!("{exact} of {outputs} outputs within {EXACT_TOL:e}");
    (exact, outputs)
}

#[test]
fn int8_golden_networks_match_the_reference_emulation() {
    let dirs = [
        structformer::model_dir_input(&golden_dir().join("selection")),
        structformer::model_dir_input(&golden_dir().join("pose")),
    ];
    let file = AlignedBytes::from_slice(
        &convert_with(
            &dirs,
            ConvertOptions {
                quant: Quant::Int8,
                ..Default::default()
            },
        )
        .expect("convert"),
    );
    let (exact, outputs) = networks_match(file.as_bytes(), &cases_dir());
    assert!(outputs >= 22, "{outputs} outputs");
    // the insensitive outputs are what tests the arithmetic end to end: there must be many
    assert!(
        exact * 2 >= outputs,
        "only {exact} of {outputs} outputs exact"
    );
}

#[test]
fn the_default_model_matches_the_reference_emulation() {
    let bytes =
        std::fs::read(golden_dir().join("../../models/default.sfw")).expect("models/default.sfw");
    let file = AlignedBytes::from_slice(&bytes);
    let (exact, outputs) =
        networks_match(file.as_bytes(), &golden_dir().join("default_int8_cases"));
    assert!(outputs >= 24, "{outputs} outputs");
    assert!(
        exact * 2 >= outputs,
        "only {exact} of {outputs} outputs exact"
    );
}
