use super::*;

use serde_json::Value as Json;

use crate::test_fixtures::fixture;

fn expected() -> Json {
    let text = std::fs::read_to_string(fixture("expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// Compares a loaded checkpoint with what PyTorch reported when writing it.
fn check_against_python(ck: &Checkpoint, exp: &Json) {
    assert_eq!(ck.epoch, exp["epoch"].as_i64());
    let tensors = exp["tensors"].as_object().unwrap();
    let got: Vec<&String> = ck.state_dict.keys().collect();
    let mut want: Vec<&String> = tensors.keys().collect();
    want.sort();
    assert_eq!(got, want);
    for (name, e) in tensors {
        let t = &ck.state_dict[name];
        let shape: Vec<usize> = e["shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(t.shape, shape, "{name}");
        let data = e["data"].as_array().unwrap();
        match (&t.data, e["dtype"].as_str().unwrap()) {
            (TensorData::F32(v), "f32") => {
                let want: Vec<f32> = data.iter().map(|x| x.as_f64().unwrap() as f32).collect();
                assert_eq!(
                    v.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    want.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    "{name}"
                );
            }
            (TensorData::I64(v), "i64") => {
                let want: Vec<i64> = data.iter().map(|x| x.as_i64().unwrap()).collect();
                assert_eq!(v, &want, "{name}");
            }
            (d, k) => panic!("{name}: got {d:?}, python says {k}"),
        }
    }
}

#[test]
fn full_checkpoint_matches_pytorch() {
    let ck = read_checkpoint(&fixture("model.tar")).unwrap();
    check_against_python(&ck, &expected()["model.tar"]);
    // The shared-storage pair really is shared in the file and equal here.
    assert_eq!(
        ck.state_dict["q_conv.weight"],
        ck.state_dict["k_conv.weight"]
    );
    assert_eq!(
        ck.state_dict["bn.num_batches_tracked"].data,
        TensorData::I64(vec![1])
    );
    assert!(ck.state_dict["bn.num_batches_tracked"].shape.is_empty());
}

#[test]
fn bare_state_dict_with_other_dtypes_and_folder_name() {
    let ck = read_checkpoint(&fixture("plain_state_dict.pt")).unwrap();
    check_against_python(&ck, &expected()["plain_state_dict.pt"]);
}

#[test]
fn legacy_format_is_named() {
    let e = read_checkpoint(&fixture("legacy.pt")).unwrap_err();
    assert!(matches!(e, CheckpointError::LegacyFormat), "{e}");
}

#[test]
fn missing_file_is_io_error() {
    let e = read_checkpoint(&fixture("does-not-exist.tar")).unwrap_err();
    assert!(matches!(e, CheckpointError::Io { .. }), "{e}");
}

#[test]
fn every_truncation_is_an_error() {
    let bytes = std::fs::read(fixture("model.tar")).unwrap();
    for n in 0..bytes.len() {
        assert!(
            read_checkpoint_bytes(&bytes[..n]).is_err(),
            "truncated to {n} bytes parsed"
        );
    }
}

/// A flipped byte anywhere either fails cleanly or (in fields nobody needs, such as
/// timestamps or optimizer storages) yields exactly the original state dict.
#[test]
fn byte_flips_fail_cleanly_or_change_nothing() {
    for name in ["model.tar", "plain_state_dict.pt"] {
        let bytes = std::fs::read(fixture(name)).unwrap();
        let good = read_checkpoint_bytes(&bytes).unwrap();
        // Byte range of the pickle inside the file: flips there must all be caught (CRC).
        let archive = zip::Archive::open(&bytes).unwrap();
        let stem = name.split('.').next().unwrap();
        let pkl = archive.read(&format!("{stem}/data.pkl")).unwrap();
        let start = pkl.as_ptr() as usize - bytes.as_ptr() as usize;
        let pkl_range = start..start + pkl.len();
        let mut errors = 0;
        for pos in 0..bytes.len() {
            // One flip per byte, rotating through low bit, high bit and all bits.
            let mask = [0x01u8, 0x80, 0xFF][pos % 3];
            let mut b = bytes.clone();
            b[pos] ^= mask;
            match read_checkpoint_bytes(&b) {
                Ok(ck) => {
                    assert!(
                        !pkl_range.contains(&pos),
                        "{name}: flip in the pickle at {pos} went unnoticed"
                    );
                    assert_eq!(
                        ck, good,
                        "{name}: flip {mask:#x} at {pos} changed the result"
                    );
                }
                Err(_) => errors += 1,
            }
        }
        // Zip alignment padding, timestamps and optimizer storages may flip unnoticed.
        assert!(
            errors > bytes.len() / 3,
            "{name}: only {errors} of {} flips detected",
            bytes.len()
        );
    }
}

// ---- hand-built archives and pickles ---------------------------------------

// a classic (non-zip64) archive of the given entries; `method` 0 is stored
use test_support::stored_zip as build_zip;

fn unicode(s: &str) -> Vec<u8> {
    let mut v = vec![b'X'];
    v.extend((s.len() as u32).to_le_bytes());
    v.extend(s.as_bytes());
    v
}

fn int(i: u32) -> Vec<u8> {
    let mut v = vec![b'J'];
    v.extend(i.to_le_bytes());
    v
}

fn int_tuple(xs: &[u32]) -> Vec<u8> {
    let mut v = vec![b'('];
    for &x in xs {
        v.extend(int(x));
    }
    v.push(b't');
    v
}

struct View<'a> {
    name: &'a str,
    class: &'a str,
    key: &'a str,
    numel: u32,
    offset: u32,
    size: &'a [u32],
    stride: &'a [u32],
}

/// `OrderedDict` of `_rebuild_tensor_v2` calls, as torch writes it (minus memo ops).
fn state_dict_pickle(views: &[View<'_>]) -> Vec<u8> {
    let mut p = b"\x80\x02ccollections\nOrderedDict\n)R(".to_vec();
    for v in views {
        p.extend(unicode(v.name));
        p.extend(b"ctorch._utils\n_rebuild_tensor_v2\n((");
        p.extend(unicode("storage"));
        p.extend(format!("ctorch\n{}\n", v.class).as_bytes());
        p.extend(unicode(v.key));
        p.extend(unicode("cpu"));
        p.extend(int(v.numel));
        p.extend(b"tQ");
        p.extend(int(v.offset));
        p.extend(int_tuple(v.size));
        p.extend(int_tuple(v.stride));
        p.extend(b"\x89ccollections\nOrderedDict\n)RtR");
    }
    p.extend(b"u.");
    p
}

fn archive(pkl: &[u8], extra: &[(&str, &[u8])]) -> Vec<u8> {
    let mut entries: Vec<(&str, &[u8])> = vec![("archive/data.pkl", pkl)];
    entries.extend_from_slice(extra);
    build_zip(&entries, 0)
}

fn one_view<'a>(size: &'a [u32], stride: &'a [u32], offset: u32, numel: u32) -> View<'a> {
    View {
        name: "w",
        class: "FloatStorage",
        key: "0",
        numel,
        offset,
        size,
        stride,
    }
}

#[test]
fn hand_built_archive_reads() {
    let data: Vec<u8> = (0..6).flat_map(|i| (i as f32).to_le_bytes()).collect();
    let pkl = state_dict_pickle(&[one_view(&[2, 2], &[1, 3], 1, 6)]);
    let ck = read_checkpoint_bytes(&archive(&pkl, &[("archive/data/0", &data)])).unwrap();
    // Storage 0..6, offset 1, strides (1, 3): [[1, 4], [2, 5]].
    assert_eq!(
        ck.state_dict["w"].data,
        TensorData::F32(vec![1.0, 4.0, 2.0, 5.0])
    );
    assert_eq!(ck.epoch, None);
}

#[test]
fn big_endian_storages_are_swapped() {
    let data: Vec<u8> = [1.5f32, -2.0]
        .iter()
        .flat_map(|x| x.to_be_bytes())
        .collect();
    let pkl = state_dict_pickle(&[one_view(&[2], &[1], 0, 2)]);
    let bytes = archive(
        &pkl,
        &[("archive/byteorder", b"big"), ("archive/data/0", &data)],
    );
    let ck = read_checkpoint_bytes(&bytes).unwrap();
    assert_eq!(ck.state_dict["w"].data, TensorData::F32(vec![1.5, -2.0]));
    let bytes = archive(
        &pkl,
        &[("archive/byteorder", b"middle"), ("archive/data/0", &data)],
    );
    assert!(matches!(
        read_checkpoint_bytes(&bytes),
        Err(CheckpointError::ByteOrder(_))
    ));
}

#[test]
fn view_past_storage_end_is_rejected() {
    let data = [0u8; 16];
    for (size, stride, offset) in [
        (&[5u32][..], &[1u32][..], 0),
        (&[2, 2][..], &[2, 1][..], 1),
        (&[1][..], &[1][..], 4),
    ] {
        let pkl = state_dict_pickle(&[one_view(size, stride, offset, 4)]);
        let e = read_checkpoint_bytes(&archive(&pkl, &[("archive/data/0", &data)])).unwrap_err();
        assert!(matches!(e, CheckpointError::Tensor { .. }), "{e}");
    }
    // Storage size disagreeing with the entry length.
    let pkl = state_dict_pickle(&[one_view(&[4], &[1], 0, 5)]);
    let e = read_checkpoint_bytes(&archive(&pkl, &[("archive/data/0", &data)])).unwrap_err();
    assert!(matches!(e, CheckpointError::Tensor { .. }), "{e}");
    // Missing storage entry.
    let e = read_checkpoint_bytes(&archive(&pkl, &[])).unwrap_err();
    assert!(matches!(e, CheckpointError::MissingEntry(_)), "{e}");
}

#[test]
fn stride_zero_blowup_is_bounded() {
    // One float broadcast to 2^31 elements: must be refused, not allocated.
    let pkl = state_dict_pickle(&[one_view(&[1 << 16, 1 << 15], &[0, 0], 0, 1)]);
    let e = read_checkpoint_bytes(&archive(&pkl, &[("archive/data/0", &[0u8; 4])])).unwrap_err();
    assert!(matches!(e, CheckpointError::TooLarge(_)), "{e}");
}

#[test]
fn forbidden_globals_are_refused() {
    let classic = b"\x80\x02cos\nsystem\nX\x02\x00\x00\x00ls\x85R.".to_vec();
    let stack = b"\x80\x04\x8c\x08builtins\x8c\x04eval\x93X\x01\x00\x00\x001\x85R.".to_vec();
    let storage_call = b"\x80\x02ctorch\nFloatStorage\n)R.".to_vec();
    for (pkl, module, name) in [(classic, "os", "system"), (stack, "builtins", "eval")] {
        match read_checkpoint_bytes(&archive(&pkl, &[])) {
            Err(CheckpointError::ForbiddenGlobal { module: m, name: n }) => {
                assert_eq!((m.as_str(), n.as_str()), (module, name))
            }
            other => panic!("expected ForbiddenGlobal, got {other:?}"),
        }
    }
    // Even an allowed class may not be called.
    let e = read_checkpoint_bytes(&archive(&storage_call, &[])).unwrap_err();
    assert!(matches!(e, CheckpointError::Pickle { .. }), "{e}");
    // A forbidden global inside the optimizer part rejects the file too.
    let nested = b"\x80\x02}(X\x10\x00\x00\x00model_state_dict}X\x14\x00\x00\x00optimizer_state_dictcposix\nsystem\nu.".to_vec();
    assert!(matches!(
        read_checkpoint_bytes(&archive(&nested, &[])),
        Err(CheckpointError::ForbiddenGlobal { .. })
    ));
}

#[test]
fn unsupported_opcode_and_layouts() {
    // INST (protocol 0 object creation) is not supported.
    let e = read_checkpoint_bytes(&archive(b"\x80\x02ios\nsystem\n.", &[])).unwrap_err();
    assert!(
        matches!(e, CheckpointError::UnsupportedOpcode { opcode: b'i', .. }),
        "{e}"
    );
    // A list at top level, a dict with non-tensor values and no model_state_dict.
    for pkl in [&b"\x80\x02]."[..], b"\x80\x02}X\x01\x00\x00\x00aK\x01s."] {
        let e = read_checkpoint_bytes(&archive(pkl, &[])).unwrap_err();
        assert!(matches!(e, CheckpointError::Layout(_)), "{e}");
    }
    // Wrapper dict with epoch and an empty state dict.
    let pkl = b"\x80\x02}(X\x05\x00\x00\x00epochK\x05X\x10\x00\x00\x00model_state_dict}u.";
    let ck = read_checkpoint_bytes(&archive(pkl, &[])).unwrap();
    assert_eq!((ck.epoch, ck.state_dict.len()), (Some(5), 0));
}

#[test]
fn archive_level_errors() {
    let pkl = b"\x80\x02}.";
    // Compressed entries.
    let e = read_checkpoint_bytes(&build_zip(&[("archive/data.pkl", pkl)], 8)).unwrap_err();
    assert!(
        matches!(e, CheckpointError::Compressed { method: 8, .. }),
        "{e}"
    );
    // No data.pkl, or two of them.
    let e = read_checkpoint_bytes(&build_zip(&[("archive/other", pkl)], 0)).unwrap_err();
    assert!(matches!(e, CheckpointError::NoPickle), "{e}");
    let e = read_checkpoint_bytes(&build_zip(&[("a/data.pkl", pkl), ("b/data.pkl", pkl)], 0))
        .unwrap_err();
    assert!(matches!(e, CheckpointError::AmbiguousPickle(_)), "{e}");
    let e = read_checkpoint_bytes(&build_zip(&[("a/data.pkl", pkl), ("a/data.pkl", pkl)], 0))
        .unwrap_err();
    assert!(matches!(e, CheckpointError::Zip(_)), "{e}");
    // Not a zip at all.
    assert!(matches!(
        read_checkpoint_bytes(b"hello world, this is not a zip file"),
        Err(CheckpointError::Zip(_))
    ));
}

#[test]
fn f16_conversion_is_exact() {
    for (bits, want) in [
        (0x3c00u16, 1.0f32),
        (0xc000, -2.0),
        (0x7bff, 65504.0),
        (0x0001, 5.960_464_5e-8),
        (0x03ff, 6.097_555e-5),
        (0x8000, -0.0),
        (0x7c00, f32::INFINITY),
    ] {
        assert_eq!(f16_to_f32(bits).to_bits(), want.to_bits(), "{bits:#x}");
    }
    assert!(f16_to_f32(0x7e00).is_nan());
}

/// The CRC hides pickle corruption from the flip test above, so here the real
/// pickle is corrupted and re-archived with a valid CRC: the unpickler and the
/// tensor loader themselves must cope.
#[test]
fn corrupted_pickles_in_valid_archives_never_panic() {
    let bytes = std::fs::read(fixture("model.tar")).unwrap();
    let archive = zip::Archive::open(&bytes).unwrap();
    let entries: Vec<(String, Vec<u8>)> = archive
        .names()
        .iter()
        .map(|n| (n.clone(), archive.read(n).unwrap().to_vec()))
        .collect();
    let pkl_index = entries
        .iter()
        .position(|(n, _)| n == "model/data.pkl")
        .unwrap();
    let rebuild = |pkl: &[u8]| {
        let list: Vec<(&str, &[u8])> = entries
            .iter()
            .enumerate()
            .map(|(i, (n, d))| (n.as_str(), if i == pkl_index { pkl } else { d.as_slice() }))
            .collect();
        build_zip(&list, 0)
    };
    let good = read_checkpoint_bytes(&bytes).unwrap();
    assert_eq!(
        read_checkpoint_bytes(&rebuild(&entries[pkl_index].1)).unwrap(),
        good
    );
    let pkl = &entries[pkl_index].1;
    for n in 0..pkl.len() {
        assert!(
            read_checkpoint_bytes(&rebuild(&pkl[..n])).is_err(),
            "pickle truncated to {n} parsed"
        );
    }
    // Deterministic xorshift: flips, random bytes and deletions at every position.
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut rand = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut outcomes = [0usize; 2];
    for pos in 0..pkl.len() {
        let mut p = pkl.clone();
        match pos % 3 {
            0 => p[pos] ^= 1 << (rand() % 8),
            1 => p[pos] = rand() as u8,
            _ => {
                p.remove(pos);
            }
        }
        outcomes[read_checkpoint_bytes(&rebuild(&p)).is_ok() as usize] += 1;
    }
    // Random garbage straight into the unpickler.
    for len in 0..2000 {
        let junk: Vec<u8> = (0..len % 97).map(|_| rand() as u8).collect();
        let _ = pickle::unpickle(&junk);
    }
    assert!(outcomes[0] > 0 && outcomes[1] > 0, "{outcomes:?}");
}

/// Runs `f` on a thread with a 256 KiB stack: a recursive drop of a deep value
/// would overflow it (and abort the whole test binary, not just fail).
fn on_small_stack<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    std::thread::Builder::new()
        .stack_size(256 << 10)
        .spawn(f)
        .unwrap()
        .join()
        .unwrap()
}

/// Deeply nested tuples (a million levels would overflow the stack in a recursive drop) are
/// freed without recursion, and past the memory budget they are an error, not an abort.
#[test]
fn deeply_nested_tuples_drop_without_overflow() {
    // N, then TUPLE1 n times, then STOP: ((((None,),),)...)
    let nested = |n: usize| {
        let mut p = vec![0x80, 2, b'N'];
        p.extend(std::iter::repeat_n(0x85u8, n));
        p.push(b'.');
        on_small_stack(move || pickle::unpickle(&p).map(|u| u.as_dict(&u.root).is_some()))
    };
    assert!(!nested(600_000).unwrap(), "the root is a tuple, not a dict");
    // a million: over the memory budget, and still no abort
    assert!(matches!(
        nested(1_000_000),
        Err(CheckpointError::PickleBudget { .. })
    ));
    // the same through MARK ... TUPLE, inside a state dict position: a clean layout error
    let mut p = vec![0x80, 2];
    p.extend(std::iter::repeat_n(b'(', 500_000));
    p.push(b'N');
    p.extend(std::iter::repeat_n(b't', 500_000));
    p.push(b'.');
    let ok = on_small_stack(move || pickle::unpickle(&p).is_ok());
    assert!(ok);
    // and a deep tuple kept in a memo slot and in a list, dropped with the arena
    let mut p = vec![0x80, 2, b']', b'N'];
    p.extend(std::iter::repeat_n(0x85u8, 300_000));
    p.extend([0x94, b'a', b'h', 0, b'a', b'.']);
    let ok = on_small_stack(move || pickle::unpickle(&p).is_ok());
    assert!(ok);
}

/// Found by the fuzzer's `checkpoint` target (tests/fuzz_corpus/checkpoint/acf9e6de4b70511a.bin,
/// 16 s of CPU): DUPs of one long string key, then SETITEMS, hashed the whole key at every
/// insertion. The bytes hashed are charged to the budget now.
#[test]
fn reinserting_a_long_key_is_budgeted() {
    let mut p = vec![0x80, 2, b'}', b'('];
    p.push(b'X');
    p.extend((64u32 << 10).to_le_bytes());
    p.extend(std::iter::repeat_n(b'k', 64 << 10));
    p.extend(std::iter::repeat_n(b'2', 2 * 1100 - 1));
    p.extend([b'u', b'.']);
    let t = std::time::Instant::now();
    assert!(matches!(
        pickle::unpickle(&p),
        Err(CheckpointError::PickleBudget { .. })
    ));
    println!("refused in {:?}", t.elapsed());
    // short keys, as in a real state dict, are nowhere near it
    let mut p = vec![
        0x80, 2, b'}', b'(', b'X', 4, 0, 0, 0, b'k', b'e', b'y', b's',
    ];
    p.extend(std::iter::repeat_n(b'2', 2 * 1100 - 1));
    p.extend([b'u', b'.']);
    assert!(pickle::unpickle(&p).is_ok());
}

/// Opcodes that allocate (20 MB of EMPTY_LIST would grow to gigabytes) are charged to the
/// reader's memory budget and stop with an error at its limit.
#[test]
fn pickle_allocations_are_budgeted() {
    let limit = pickle::MEMORY_BUDGET;
    let bomb = |op: &[u8], times: usize| {
        let mut p = vec![0x80, 2];
        for _ in 0..times {
            p.extend_from_slice(op);
        }
        p.push(b'.');
        pickle::unpickle(&p)
    };
    for (what, op) in [
        ("EMPTY_LIST", &b"]"[..]),
        ("EMPTY_DICT", b"}"),
        ("MARK", b"("),
        ("NONE", b"N"),
        ("MEMOIZE", b"N\x94"),
    ] {
        match bomb(op, 20_000_000 / op.len()) {
            Err(CheckpointError::PickleBudget { limit: l, .. }) => assert_eq!(l, limit),
            other => panic!("{what}: {other:?}"),
        }
    }
    // DUP, and list growth with APPEND
    let mut p = vec![0x80, 2, b'N'];
    p.extend(std::iter::repeat_n(b'2', 20_000_000));
    p.push(b'.');
    assert!(matches!(
        pickle::unpickle(&p),
        Err(CheckpointError::PickleBudget { .. })
    ));
    let mut p = vec![0x80, 2, b']'];
    p.extend(std::iter::repeat_n(b"2a".as_slice(), 10_000_000).flatten());
    p.push(b'.');
    assert!(matches!(
        pickle::unpickle(&p),
        Err(CheckpointError::PickleBudget { .. })
    ));
    let msg = bomb(b"]", 20_000_000).unwrap_err().to_string();
    assert!(msg.contains(&limit.to_string()), "{msg}");
}
