//! Malformed model files give errors, never panics: a seeded property test over thousands of
//! truncations, byte flips and CRC-resealed header corruptions of a real converted file, and a
//! model that still loads after a corruption must also run without panicking. The file is
//! converted once per process; each corruption is made in place in one working copy and put
//! back after its check.

use std::sync::OnceLock;
use structformer::{
    golden_dir, load_and_run_selection_in_place as load, model_dir_input, reseal, Rng,
};
use structformer_runtime::{Error, LoadError};
use weights_tool::convert::{convert_with, ConvertOptions};
use weights_tool::sfw_writer::AlignedBytes;

/// The golden selection checkpoint converted (aligned for the loader), once per process.
fn selection_file() -> &'static AlignedBytes {
    static FILE: OnceLock<AlignedBytes> = OnceLock::new();
    FILE.get_or_init(|| {
        let dirs = [model_dir_input(&golden_dir().join("selection"))];
        AlignedBytes::from_slice(&convert_with(&dirs, ConvertOptions::default()).expect("convert"))
    })
}

/// Header length (bytes 12..16 of the preamble).
fn header_len(b: &[u8]) -> usize {
    u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize
}

#[test]
fn truncations_and_flips_are_errors() {
    let good = selection_file().as_bytes();
    assert!(load(good).is_ok());
    let hlen = header_len(good);
    let mut rng = Rng(1);
    // every length of the preamble and header, then lengths spread over the data
    let mut cuts: Vec<usize> = (0..32 + hlen + 64).collect();
    cuts.extend((0..200).map(|_| rng.below(good.len())));
    for cut in cuts {
        assert!(load(&good[..cut]).is_err(), "truncated at {cut} loads");
    }
    // flips anywhere without resealing: the CRC (or the preamble checks) must catch them
    let mut work = selection_file().clone();
    for _ in 0..300 {
        let at = rng.below(good.len());
        let bit = 1 << rng.below(8);
        work.as_bytes_mut()[at] ^= bit;
        let e = load(work.as_bytes()).unwrap_err();
        work.as_bytes_mut()[at] ^= bit;
        assert!(
            matches!(
                e,
                Error::Load(LoadError::CrcMismatch { .. })
                    | Error::Load(LoadError::BadMagic)
                    | Error::Load(LoadError::UnsupportedVersion { .. })
                    | Error::Load(LoadError::Truncated { .. })
                    | Error::Load(LoadError::HeaderDecode)
            ),
            "flip at {at}: {e:?}"
        );
    }
    assert_eq!(work.as_bytes(), good, "every flip was put back");
    work.as_bytes_mut()[..8].copy_from_slice(b"GGUFMODL");
    assert_eq!(
        load(work.as_bytes()).unwrap_err(),
        Error::Load(LoadError::BadMagic)
    );
    work.as_bytes_mut()[..8].copy_from_slice(&good[..8]);
    work.as_bytes_mut()[8..12].copy_from_slice(&2u32.to_le_bytes());
    assert!(matches!(
        load(work.as_bytes()).unwrap_err(),
        Error::Load(LoadError::UnsupportedVersion { found: 2, .. })
    ));
}

#[test]
fn resealed_header_corruptions_never_panic() {
    let good = selection_file().as_bytes();
    let hlen = header_len(good);
    // preamble (with the CRC) and header: all a corruption below touches
    let head = &good[..32 + hlen];
    let mut work = selection_file().clone();
    let mut rng = Rng(7);
    let (mut errs, mut oks) = (0, 0);
    let mut kinds = std::collections::BTreeSet::new();
    for _ in 0..1500 {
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
        match load(work.as_bytes()) {
            Ok(()) => oks += 1,
            Err(e) => {
                errs += 1;
                kinds.insert(structformer::error_kind(&e));
            }
        }
        work.as_bytes_mut()[..head.len()].copy_from_slice(head);
    }
    assert_eq!(work.as_bytes(), good, "every corruption was put back");
    println!("1500 resealed header corruptions: {errs} errors, {oks} still load and run; variants {kinds:?}");
    assert!(errs > 1000, "{errs} errors");
    assert!(kinds.len() >= 4, "{kinds:?}");
}

#[test]
fn out_of_range_tensor_data_is_refused() {
    // Shorten the declared file (and the buffer) so the last tensors lie past its end.
    let good = selection_file().as_bytes();
    let hlen = header_len(good) as u64;
    for keep in [good.len() as u64 - 4, good.len() as u64 / 2, 32 + hlen] {
        let mut b = AlignedBytes::from_slice(&good[..keep as usize]);
        b.as_bytes_mut()[16..24].copy_from_slice(&keep.to_le_bytes());
        reseal(b.as_bytes_mut());
        let e = load(b.as_bytes()).unwrap_err();
        assert!(
            matches!(e, Error::Load(LoadError::TensorOutOfBounds { file_len, .. }) if file_len == keep),
            "keep {keep}: {e:?}"
        );
    }
}
