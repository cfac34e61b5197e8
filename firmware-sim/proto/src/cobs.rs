//! COBS framing on slices (no allocation), over the `cobs` crate. The frame delimiter is `0x00`.
//!
//! One difference from the crate is kept on purpose so the bytes on the wire stay those of the
//! link's original encoder (and of the firmware already deployed): when the data ends on a
//! full 254-byte block, or is empty, the frame closes with an extra empty block (`0x01`)
//! that the crate leaves out. Both forms decode to the same data.

/// Worst-case encoded length of `n` data bytes, delimiter included.
pub const fn max_encoded_len(n: usize) -> usize {
    n + n / 254 + 2
}

/// Whether the link's encoding of `data` ends with an empty block the crate omits: the data
/// is empty or its final run of non-zero bytes fills whole 254-byte blocks.
fn closes_with_empty_block(data: &[u8]) -> bool {
    let run = data.iter().rev().take_while(|&&b| b != 0).count();
    run % 254 == 0 && (run > 0 || data.is_empty())
}

/// Encodes `data` into `out` followed by the `0x00` delimiter; `None` if `out` is too short.
pub fn encode(data: &[u8], out: &mut [u8]) -> Option<usize> {
    let mut n = cobs::try_encode(data, out).ok()?;
    if closes_with_empty_block(data) {
        *out.get_mut(n)? = 0x01;
        n += 1;
    }
    *out.get_mut(n)? = 0;
    Some(n + 1)
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CobsError {
    /// A zero byte inside a frame (frames are split at zeros, so only a caller bug).
    ZeroInFrame,
    /// A block code points past the end of the frame.
    Truncated,
}

/// Decodes one frame (without its delimiter) in place; returns the decoded length.
pub fn decode_in_place(buf: &mut [u8]) -> Result<usize, CobsError> {
    if buf.is_empty() {
        return Ok(0);
    }
    // the crate stops at a zero; a frame here never holds one
    if buf.contains(&0) {
        return Err(CobsError::ZeroInFrame);
    }
    cobs::decode_in_place(buf).map_err(|_| CobsError::Truncated)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_vector_and_round_trips() {
        let mut out = [0u8; 16];
        let n = encode(&[0x11, 0x22, 0x00, 0x33], &mut out).unwrap();
        assert_eq!(&out[..n], &[0x03, 0x11, 0x22, 0x02, 0x33, 0x00]);
        let mut data = [0u8; 600];
        for (i, d) in data.iter_mut().enumerate() {
            *d = (i % 256) as u8;
        }
        for len in [0, 1, 253, 254, 255, 508, 600] {
            let mut enc = [0u8; max_encoded_len(600)];
            let n = encode(&data[..len], &mut enc).unwrap();
            assert_eq!(enc[n - 1], 0);
            assert!(!enc[..n - 1].contains(&0));
            let m = decode_in_place(&mut enc[..n - 1]).unwrap();
            assert_eq!(&enc[..m], &data[..len]);
        }
    }

    /// The link's encoding, kept where it differs from the crate's: an extra empty block
    /// after a final full block and for empty data.
    #[test]
    fn full_final_blocks_close_with_an_empty_block() {
        let mut out = [0u8; max_encoded_len(600)];
        assert_eq!(encode(&[], &mut out), Some(2));
        assert_eq!(&out[..2], &[0x01, 0x00]);
        let run: [u8; 254] = core::array::from_fn(|i| i as u8 + 1);
        let n = encode(&run, &mut out).unwrap();
        assert_eq!((n, out[0], out[255], out[256]), (257, 0xFF, 0x01, 0x00));
        let mut data = [7u8; 509];
        data[0] = 0;
        let n = encode(&data, &mut out).unwrap();
        assert_eq!(
            &out[n - 3..n],
            &[0x07, 0x01, 0x00],
            "a zero then 508 = 2 x 254 non-zero bytes"
        );
        let n = encode(&run[..253], &mut out).unwrap();
        assert_eq!((n, out[0]), (255, 0xFE), "no extra block after a short one");
        assert_eq!(
            encode(&run, &mut [0u8; 256]),
            None,
            "the extra block needs room too"
        );
    }

    #[test]
    fn short_output_and_bad_frames_are_errors() {
        let mut out = [0u8; 4];
        assert_eq!(encode(&[1, 2, 3, 4], &mut out), None);
        assert_eq!(encode(&[], &mut []), None);
        assert_eq!(
            decode_in_place(&mut [0x05, 0x11]),
            Err(CobsError::Truncated)
        );
        assert_eq!(
            decode_in_place(&mut [0x00, 0x01]),
            Err(CobsError::ZeroInFrame)
        );
    }
}
