//! Malformed model files give errors, never panics: a seeded property test over thousands of
//! truncations, byte flips and CRC-resealed header corruptions of a real converted file, and a
//! model that still loads after a corruption must also run without panicking.

use structformer::{clouds, golden_case, golden_dir, model_dir_input};
use structformer_runtime::{Error, Model};
use weights_tool::convert::{convert_with, ConvertOptions};
use weights_tool::golden::GoldenCase;
use weights_tool::sfw_writer::AlignedBytes;

/// SplitMix64: a seeded, dependency-free source of positions and bytes.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

fn selection_file() -> Vec<u8> {
    let dirs = [model_dir_input(&golden_dir().join("selection"))];
    convert_with(&dirs, ConvertOptions::default()).expect("convert")
}

/// Recomputes the CRC (IEEE, over bytes 32..file_len) so corruption reaches the header decoder.
fn reseal(b: &mut [u8]) {
    let len = u64::from_le_bytes(b[16..24].try_into().unwrap()).min(b.len() as u64) as usize;
    let mut crc = !0u32;
    for &x in &b[32..len] {
        crc ^= x as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
        }
    }
    b[24..28].copy_from_slice(&(!crc).to_le_bytes());
}

fn load(b: &[u8]) -> Result<(), Error> {
    let a = AlignedBytes::from_slice(b);
    let m = Model::load(a.as_bytes())?;
    // still-loadable corruptions (a changed dropout rate, a renamed token, ...) must run too
    let case = golden_case("sel_single_object");
    let GoldenCase::Selection { xyzs, rgbs, sentence, .. } = &case.case else { unreachable!() };
    let (x, c) = (clouds(xyzs), clouds(rgbs));
    let objs = structformer::objects(&x, Some(&c));
    let s: [u32; 9] = core::array::from_fn(|i| sentence[i] as u32);
    let mut arena = vec![0u8; m.arena_bytes().min(64 << 20)];
    m.select(&mut arena, &objs, &s).map(|_| ())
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
            matches!(e, Error::CrcMismatch { .. } | Error::BadMagic | Error::UnsupportedVersion { .. } | Error::Truncated { .. } | Error::HeaderDecode),
            "flip at {at}: {e:?}"
        );
    }
    let mut b = good.clone();
    b[..8].copy_from_slice(b"GGUFMODL");
    assert_eq!(load(&b).unwrap_err(), Error::BadMagic);
    let mut b = good.clone();
    b[8..12].copy_from_slice(&2u32.to_le_bytes());
    assert!(matches!(load(&b).unwrap_err(), Error::UnsupportedVersion { found: 2, .. }));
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
            b[at] = if rng.below(2) == 0 { b[at] ^ (1 << rng.below(8)) } else { rng.next() as u8 };
        }
        reseal(&mut b);
        match load(&b) {
            Ok(()) => oks += 1,
            Err(e) => {
                errs += 1;
                kinds.insert(format!("{e:?}").split([' ', '{', '(']).next().unwrap_or("").to_string());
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
        assert!(matches!(e, Error::TensorOutOfBounds { file_len, .. } if file_len == keep), "keep {keep}: {e:?}");
    }
}
