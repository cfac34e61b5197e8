//! Writes the golden cases (`tests/golden/cases/`) as one flat little-endian file that the C
//! ABI test (`runtime/capi/tests/golden.c`) reads without a safetensors parser. Inputs and
//! expected outputs are copied from the PyTorch reference's files; nothing is computed.
//!
//! `cargo run --release --example capi_cases -- OUT.bin`
//!
//! `capi_cases --scene CASE.safetensors OUT.bin` instead writes one selection case's scene
//! for the firmware example (`runtime/capi/examples/firmware.c`): objects n, points p, xyz
//! `[n][p][3]`, rgb `[n][p][3]`, and prints the case's sentence as `sentence ID ...`.
//!
//! Layout (all integers u32 unless noted, floats f32): magic `SFCASES1`, case count, then per
//! case: name length + bytes, kind (0 selection, 1 pose),
//! selection: objects n, points p, xyz `[n][p][3]`, rgb `[n][p][3]`, sentence `[9]`, logits `[n]`;
//! pose: query nq, others no, points p, has query rgb, has other rgb, xyz `[nq][p][3]`,
//! other xyz `[no][p][3]`, [query rgb], [other rgb], sentence `[5]`, sampled (0/1), seed (u64),
//! samples B, struct poses `[B][12]`, object poses `[B][nq][12]`.

use std::io::Write;

use structformer::golden_cases;
use weights_tool::golden::{Array, Dropout, GoldenCase};

fn u32s(out: &mut Vec<u8>, v: &[u32]) {
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

fn f32s(out: &mut Vec<u8>, a: &Array<f32>) {
    for x in &a.data {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

fn ids(v: &[i64]) -> Vec<u32> {
    v.iter()
        .map(|&i| u32::try_from(i).expect("token id"))
        .collect()
}

fn dim(a: &Array<f32>, i: usize) -> u32 {
    a.shape.get(i).copied().unwrap_or(0) as u32
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let [flag, case, out_path] = args.as_slice() {
        if flag == "--scene" {
            return scene(case, out_path);
        }
    }
    let [out_path] = args.as_slice() else {
        eprintln!("usage: capi_cases OUT.bin | capi_cases --scene CASE.safetensors OUT.bin\n\nWrites tests/golden/cases/*.safetensors as the flat file runtime/capi/tests/golden.c reads,\nor one selection case's objects for runtime/capi/examples/firmware.c.");
        std::process::exit(2);
    };
    let cases = golden_cases();
    let mut out = b"SFCASES1".to_vec();
    u32s(&mut out, &[cases.len() as u32]);
    for c in &cases {
        u32s(&mut out, &[c.name.len() as u32]);
        out.extend_from_slice(c.name.as_bytes());
        match &c.case {
            GoldenCase::Selection {
                xyzs,
                rgbs,
                sentence,
                logits,
            } => {
                u32s(&mut out, &[0, dim(xyzs, 0), dim(xyzs, 1)]);
                f32s(&mut out, xyzs);
                f32s(&mut out, rgbs);
                u32s(&mut out, &ids(sentence));
                f32s(&mut out, logits);
            }
            GoldenCase::Pose {
                xyzs,
                rgbs,
                other_xyzs,
                other_rgbs,
                sentence,
                dropout,
                struct_pose,
                obj_poses,
            } => {
                let p = dim(xyzs, 1).max(dim(other_xyzs, 1));
                u32s(
                    &mut out,
                    &[
                        1,
                        dim(xyzs, 0),
                        dim(other_xyzs, 0),
                        p,
                        rgbs.is_some() as u32,
                        other_rgbs.is_some() as u32,
                    ],
                );
                f32s(&mut out, xyzs);
                f32s(&mut out, other_xyzs);
                for a in [rgbs, other_rgbs].into_iter().flatten() {
                    f32s(&mut out, a);
                }
                u32s(&mut out, &ids(sentence));
                let (sampled, seed, b) = match dropout {
                    Dropout::Off => (0, 0u64, 1usize),
                    Dropout::Sampled { seed, samples } => (1, *seed, *samples),
                };
                u32s(&mut out, &[sampled]);
                out.extend_from_slice(&seed.to_le_bytes());
                u32s(&mut out, &[b as u32]);
                f32s(&mut out, struct_pose);
                f32s(&mut out, obj_poses);
            }
        }
    }
    std::fs::File::create(out_path)
        .and_then(|mut f| f.write_all(&out))
        .unwrap_or_else(|e| {
            eprintln!("cannot write {out_path}: {e}");
            std::process::exit(1);
        });
    eprintln!(
        "wrote {} cases ({} bytes) to {out_path}",
        cases.len(),
        out.len()
    );
}

fn scene(case: &str, out_path: &str) {
    let c = weights_tool::golden::read_case(std::path::Path::new(case)).unwrap_or_else(|e| {
        eprintln!("{case}: {e}");
        std::process::exit(1);
    });
    let GoldenCase::Selection {
        xyzs,
        rgbs,
        sentence,
        ..
    } = &c.case
    else {
        eprintln!("{case}: not a selection case");
        std::process::exit(1);
    };
    let mut out = Vec::new();
    u32s(&mut out, &[dim(xyzs, 0), dim(xyzs, 1)]);
    f32s(&mut out, xyzs);
    f32s(&mut out, rgbs);
    std::fs::write(out_path, &out).unwrap_or_else(|e| {
        eprintln!("cannot write {out_path}: {e}");
        std::process::exit(1);
    });
    let ids: Vec<String> = ids(sentence).iter().map(|i| i.to_string()).collect();
    println!("sentence {}", ids.join(" "));
}
