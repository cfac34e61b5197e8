//! Malformed model files give errors, never panics: a seeded property test over thousands of
//! truncations, byte flips and CRC-resealed header corruptions of a real converted file, and a
//! model that still loads after a corruption must also run without panicking.

use structformer::{golden_dir, load_and_run_selection as load, model_dir_input, reseal, Rng};
use structformer_runtime::{Error, LoadError};
use weights_tool::convert::{convert_with, ConvertOptions};

fn selection_file() -> Vec<u8> {
    let dirs = [model_dir_input(&golden_dir().join("selection"))];
    convert_with(&dirs, ConvertOptions::default()).expect("convert")
}

#[test]
fn truncations_and_flips_are_errors() {
    let good = selection_file();
    assert!(load(&good).is_ok());
    let hlen = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let mut rng = Rng(1);
    // every length of the preamble and header, then lengths spread over the data
    let mut cuts: Vec<usize> = (0..32 + hlen + 64).collect();
    cuts.extend((0..200).map(|_| rng.below(good.len())));
    for cut in cuts {
        assert!(load(&good[..cut]).is_err(), "truncated at {cut} loads");
    }
    // flips anywhere without resealing: the CRC (or the preamble checks) must catch them
    for _ in 0..300 {
        let mut b = good.clone();
        let at = rng.below(b.len());
        b[at] ^= 1 << rng.below(8);
        let e = load(&b).unwrap_err();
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
    let mut b = good.clone();
    b[..8].copy_from_slice(b"GGUFMODL");
    assert_eq!(load(&b).unwrap_err(), Error::Load(LoadError::BadMagic));
    let mut b = good.clone();
    b[8..12].copy_from_slice(&2u32.to_le_bytes());
    assert!(matches!(
        load(&b).unwrap_err(),
        Error::Load(LoadError::UnsupportedVersion { found: 2, .. })
    ));
}

#[test]
fn resealed_header_corruptions_never_panic() {
    let good = selection_file();
    let hlen = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let mut rng = Rng(7);
    let (mut errs, mut oks) = (0, 0);
    let mut kinds = std::collections::BTreeSet::new();
    for _ in 0..1500 {
        let mut b = good.clone();
        for _ in 0..1 + rng.below(3) {
            let at = 32 + rng.below(hlen);
            b[at] = if rng.below(2) == 0 {
                b[at] ^ (1 << rng.below(8))
            } else {
                rng.next() as u8
            };
        }
        reseal(&mut b);
        match load(&b) {
            Ok(()) => oks += 1,
            Err(e) => {
                errs += 1;
                kinds.insert(structformer::error_kind(&e));
            }
        }
    }
    println!("1500 resealed header corruptions: {errs} errors, {oks} still load and run; variants {kinds:?}");
    assert!(errs > 1000, "{errs} errors");
    assert!(kinds.len() >= 4, "{kinds:?}");
}

#[test]
fn out_of_range_tensor_data_is_refused() {
    // Shorten the declared file (and the buffer) so the last tensors lie past its end.
    let good = selection_file();
    let hlen = u32::from_le_bytes(good[12..16].try_into().unwrap()) as u64;
    for keep in [good.len() as u64 - 4, good.len() as u64 / 2, 32 + hlen] {
        let mut b = good[..keep as usize].to_vec();
        b[16..24].copy_from_slice(&keep.to_le_bytes());
        reseal(&mut b);
        let e = load(&b).unwrap_err();
        assert!(
            matches!(e, Error::Load(LoadError::TensorOutOfBounds { file_len, .. }) if file_len == keep),
            "keep {keep}: {e:?}"
        );
    }
}
