//! The inputs that found bugs, rebuilt as harness inputs: the eight findings of the first
//! external campaign (each fixed, and a regression test in `tests/load_and_input_checks.rs`, the
//! checkpoint reader's tests, the link's tests and `firmware-sim/tests/model_planner.rs`),
//! in the form each target replays, on the harness's small seeds instead of the 17 MB model.
//!
//! `fuzz --write-findings --corpus tests/fuzz_corpus` writes them as
//! `<target>/<hash>.bin`; `tests/replay.rs` checks that every one of them is committed there
//! and passes.

use structformer_runtime::format::{DType, NetworkKind};
use structformer_runtime::limits::{MAX_INT8_SCALE, MAX_TENSORS};
use weights_tool::quant::Quant;
use weights_tool::sfw_edit::SfwParts;

use crate::seeds;
use crate::targets::Target;

/// One rebuilt finding: its target, a short description and the input bytes.
pub struct Finding {
    pub target: Target,
    pub what: &'static str,
    pub input: Vec<u8>,
}

/// The smallest model file the loader accepts: the seed's selection network alone, int8,
/// every weight byte zero (1.4 MB, which git compresses to a few KB).
fn zero_selection() -> SfwParts {
    let full = SfwParts::parse(&seeds::small_model(Quant::Int8)).expect("seed parses");
    let mut p = seeds::single_network(&full, NetworkKind::Selection);
    p.data.fill(0);
    p
}

/// Sets tensor `name` to `v` everywhere: f32 data directly, int8 data as 127 with its row
/// scales at `v / 127` (clamped to the largest scale the loader accepts).
fn set_all(p: &mut SfwParts, name: &str, v: f32) {
    let Some(e) = p.tensors.iter().find(|t| t.name == name).cloned() else {
        panic!("no tensor {name} in the seed model");
    };
    if let DType::I8RowScaled { scales_offset } = e.dtype {
        let at = p.data_index(e.offset).expect("tensor data in the file");
        p.data[at..at + e.len as usize].fill(127);
        let s = (v / 127.0).min(MAX_INT8_SCALE);
        let at = p.data_index(scales_offset).expect("scales in the file");
        for k in 0..e.shape.dims[0] as usize {
            p.data[at + 4 * k..at + 4 * k + 4].copy_from_slice(&s.to_le_bytes());
        }
    } else {
        set_f32(p, name, v);
    }
}

/// Overwrites every 4-byte value of tensor `name` (f32 data) with `v`.
fn set_f32(p: &mut SfwParts, name: &str, v: f32) {
    let Some(e) = p.tensors.iter().find(|t| t.name == name).cloned() else {
        panic!("no tensor {name} in the seed model");
    };
    let at = p.data_index(e.offset).expect("tensor data in the file");
    for k in (0..e.len as usize).step_by(4) {
        p.data[at + k..at + k + 4].copy_from_slice(&v.to_le_bytes());
    }
}

/// An `inputs` description: `n` objects, every other byte from `fill`, with `edits` applied
/// (see `targets::run_all` and `targets::clouds` for what each byte means).
fn description(len: usize, fill: u8, edits: &[(usize, u8)]) -> Vec<u8> {
    let mut b = vec![fill; len];
    for &(i, v) in edits {
        b[i] = v;
    }
    b
}

/// Every finding, rebuilt.
pub fn all() -> Vec<Finding> {
    let mut out = Vec::new();
    let mut push = |target, what, input| {
        out.push(Finding {
            target,
            what,
            input,
        })
    };

    // 1. checkpoint: a million nested tuples aborted the process (recursive drop)
    let mut p = vec![0x80, 2, b'N'];
    p.extend(std::iter::repeat_n(0x85u8, 1_000_000));
    p.push(b'.');
    let st = seeds::small_checkpoint().1;
    push(
        Target::Checkpoint,
        "finding 1: a million nested TUPLE1",
        seeds::checkpoint_archive(&p, &st),
    );
    // 2. checkpoint: container bombs grew without bound (20 MB of EMPTY_LIST -> 1.66 GB);
    // smaller copies of the same bombs, each of which the reader now charges to its budget
    for (what, op) in [
        ("finding 2: EMPTY_LIST bomb", &b"]"[..]),
        ("finding 2: MEMOIZE bomb", b"N\x94"),
        ("finding 2: DUP bomb", b"N2"),
    ] {
        let mut p = vec![0x80, 2];
        for _ in 0..(128 << 10) / op.len() {
            p.extend_from_slice(op);
        }
        p.push(b'.');
        push(Target::Checkpoint, what, seeds::checkpoint_archive(&p, &st));
    }

    // 3. inputs: coordinates beyond the stated range (1e19, NaN) were accepted
    for (what, bits) in [
        ("finding 3: a coordinate of 1e19", 1e19f32.to_bits()),
        ("finding 3: a NaN coordinate", f32::NAN.to_bits()),
        ("finding 3: an infinite coordinate", f32::INFINITY.to_bits()),
    ] {
        let b = bits.to_le_bytes();
        push(
            Target::Inputs,
            what,
            // 4 objects (byte 0), sampled poses off (byte 2 even), object 0 gets one value
            // (byte 80 % 4 = 1) made from the bits at bytes 120..124 (byte 100 % 6 = 4)
            description(
                256,
                0x41,
                &[
                    (0, 4),
                    (2, 0),
                    (80, 1),
                    (100, 4),
                    (120, b[0]),
                    (121, b[1]),
                    (122, b[2]),
                    (123, b[3]),
                ],
            ),
        );
    }
    // 8. inputs: more unselected objects than the pose network's context took the wrong
    // error (and, once fixed, an undocumented choice); 11 and 13 objects, poses of 8
    for n in [11u8, 13] {
        push(
            Target::Inputs,
            "finding 8: more unselected objects than the context limit",
            description(256, 0x43, &[(0, n), (2, 0), (6, 8)]),
        );
    }

    // 4. loader: configuration limits were not checked (a 2^20-point header asked for a
    // 300 MiB arena)
    let mut p = zero_selection();
    p.networks[0].num_pts = 1 << 20;
    push(Target::Loader, "finding 4: num_pts = 2^20", p.build());
    // 5. loader: the tensor table was searched from the start for every miss (quadratic):
    // junk entries before every tensor, more entries than the limit
    let mut p = zero_selection();
    let real = std::mem::take(&mut p.tensors);
    let junk = (MAX_TENSORS as usize + 1).div_ceil(real.len());
    for e in real {
        for j in 0..junk {
            let mut f = e.clone();
            f.name = format!("junk/{j}");
            f.len = 0;
            f.shape = structformer_runtime::format::Shape::new(&[0]).expect("a shape");
            p.tensors.push(f);
        }
        p.tensors.push(e);
    }
    push(
        Target::Loader,
        "finding 5: more tensor entries than the limit, junk before every tensor",
        p.build(),
    );
    // 6. loader: non-finite weights were accepted
    let mut p = zero_selection();
    set_f32(&mut p, "selection/rearrange_object_fier.4.bias", f32::NAN);
    push(Target::Loader, "finding 6: a NaN bias", p.build());
    // model-run (finding 6's other half): finite but absurd weights overflowed to NaN
    // logits returned as Ok; now NonFiniteOutput
    let mut p = zero_selection();
    set_all(&mut p, "selection/rearrange_object_fier.4.bias", 3e38);
    set_all(&mut p, "selection/rearrange_object_fier.6.weight", 1e10);
    push(
        Target::ModelRun,
        "finding 6: weights whose results overflow",
        p.build(),
    );

    // 7. link: a stream without a delimiter was buffered whole (64 MiB then); 1 MiB of it,
    // alone and after a valid frame
    let mut s = vec![0u8];
    s.extend(std::iter::repeat_n(7u8, 1 << 20));
    push(Target::Link, "finding 7: 1 MiB without a delimiter", s);
    let mut s = vec![0u8];
    s.extend(crate::targets::ping_stream(7));
    s.extend(std::iter::repeat_n(0xffu8, 64 << 10));
    s.extend(crate::targets::ping_stream(8));
    push(
        Target::Link,
        "finding 7: a valid frame, 64 KiB without a delimiter, a valid frame",
        s,
    );
    out
}
