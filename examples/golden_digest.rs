//! Prints one CRC-32 per weight type over the bits of every output of every golden case
//! (`tests/golden/cases/`): `digest f32 <hex>`, `digest f16 <hex>`, `digest int8 <hex>`.
//! `.ci/cross-aarch64.sh` runs it on x86-64 and under qemu-aarch64 and requires equal
//! lines: the runtime promises the same bits on every target.
//!
//! `cargo run --release --example golden_digest` (`STRUCTFORMER_PORTABLE=1` forces the portable
//! kernels instead of the CPU's SIMD path; the digests must not change).
//!
//! Digested, per case in name order, little-endian f32 bits: selection logits; pose:
//! per sample the structure pose (12) then every object pose (12 each). The C ABI test
//! (`runtime/capi/tests/golden.c`) prints its f32 digest in the same order.

use structformer::{clouds, golden_cases, golden_dir, model_dir_input, objects};
use structformer_runtime::crc32::Crc32;
use structformer_runtime::{into_slice, PoseRequest};
use structformer_runtime::{Model, PoseOutput, Sampling};
use weights_tool::convert::{convert_with, ConvertOptions};
use weights_tool::golden::{Dropout, GoldenCase};
use weights_tool::quant::Quant;
use weights_tool::sfw_writer::AlignedBytes;

fn feed(crc: &mut Crc32, v: &[f32]) {
    for x in v {
        crc.update(&x.to_le_bytes());
    }
}

fn ids<const N: usize>(v: &[i64]) -> [u32; N] {
    core::array::from_fn(|i| {
        v.get(i)
            .map_or(u32::MAX, |&x| u32::try_from(x).unwrap_or(u32::MAX))
    })
}

fn main() {
    if std::env::args().nth(1).is_some() {
        eprintln!("usage: golden_digest (no arguments)\n\nPrints `digest <type> <crc32>` over every golden case's outputs for f32, f16 and int8 weights.");
        std::process::exit(2);
    }
    if std::env::var_os("STRUCTFORMER_PORTABLE").is_some_and(|v| v == "1") {
        structformer_runtime::kernels::force_portable(true);
    }
    eprintln!("kernels: {}", structformer_runtime::kernels::simd_path());
    let dirs = [
        model_dir_input(&golden_dir().join("selection")),
        model_dir_input(&golden_dir().join("pose")),
    ];
    let cases = golden_cases();
    for (q, label) in [
        (Quant::F32, "f32"),
        (Quant::F16, "f16"),
        (Quant::Int8, "int8"),
    ] {
        let bytes = AlignedBytes::from_slice(
            &convert_with(
                &dirs,
                ConvertOptions {
                    quant: q,
                    ..Default::default()
                },
            )
            .expect("convert golden checkpoints"),
        );
        let model = Model::load(bytes.as_bytes()).expect("load");
        // room for the largest pose batch: the digests then cover the batched decoder (the
        // minimum arena decodes one sample at a time, with the same bits: tests/quantized.rs)
        let mut arena =
            vec![0u8; model.arena_bytes_batched(structformer_runtime::nets::pose::MAX_BATCH)];
        let mut crc = Crc32::new();
        for c in &cases {
            match &c.case {
                GoldenCase::Selection {
                    xyzs,
                    rgbs,
                    sentence,
                    ..
                } => {
                    let (x, col) = (clouds(xyzs), clouds(rgbs));
                    let out = model
                        .select(&mut arena, &objects(&x, Some(&col)), &ids::<9>(sentence))
                        .unwrap_or_else(|e| panic!("{}: {e}", c.name));
                    feed(&mut crc, &out.logits);
                }
                GoldenCase::Pose {
                    xyzs,
                    rgbs,
                    other_xyzs,
                    other_rgbs,
                    sentence,
                    dropout,
                    ..
                } => {
                    let (qx, ox) = (clouds(xyzs), clouds(other_xyzs));
                    let (qc, oc) = (rgbs.as_ref().map(clouds), other_rgbs.as_ref().map(clouds));
                    let (mode, b) = match dropout {
                        Dropout::Off => (Sampling::Deterministic, 1),
                        Dropout::Sampled { seed, samples } => {
                            (Sampling::Sampled { seed: *seed }, *samples)
                        }
                    };
                    let mut outs = vec![PoseOutput::default(); b];
                    model
                        .poses(
                            &mut arena,
                            &PoseRequest::new(
                                &objects(&qx, qc.as_deref()),
                                &objects(&ox, oc.as_deref()),
                                &ids::<5>(sentence),
                            )
                            .sampling(mode, outs.len()),
                            &mut into_slice(&mut outs),
                        )
                        .unwrap_or_else(|e| panic!("{}: {e}", c.name));
                    for o in &outs {
                        feed(&mut crc, &o.structure);
                        for p in &o.objects {
                            feed(&mut crc, p);
                        }
                    }
                }
            }
        }
        println!("digest {label} {:08x}", crc.finish());
    }
}
