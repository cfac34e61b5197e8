//! COBS framing on slices (no allocation). The encoder emits exactly what the host's
//! `link::cobs_encode` emits, including the extra `0x01` block after a 254-byte run that ends
//! the data; the frame delimiter is `0x00`.

/// Worst-case encoded length of `n` data bytes, delimiter included.
pub const fn max_encoded_len(n: usize) -> usize {
    n + n / 254 + 2
}

/// Encodes `data` into `out` followed by the `0x00` delimiter; `None` if `out` is too short.
pub fn encode(data: &[u8], out: &mut [u8]) -> Option<usize> {
    let mut code_idx = 0;
    let mut w = 1;
    let mut code = 1u8;
    if out.is_empty() {
        return None;
    }
    for &b in data {
        if b == 0 {
            *out.get_mut(code_idx)? = code;
            code_idx = w;
            *out.get_mut(w)? = 0;
            w += 1;
            code = 1;
        } else {
            *out.get_mut(w)? = b;
            w += 1;
            code += 1;
            if code == 0xFF {
                out[code_idx] = code;
                code_idx = w;
                *out.get_mut(w)? = 0;
                w += 1;
                code = 1;
            }
        }
    }
    out[code_idx] = code;
    *out.get_mut(w)? = 0;
    Some(w + 1)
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
    let (mut r, mut w) = (0, 0);
    while r < buf.len() {
        let code = buf[r] as usize;
        if code == 0 {
            return Err(CobsError::ZeroInFrame);
        }
        if r + code > buf.len() {
            return Err(CobsError::Truncated);
        }
        buf.copy_within(r + 1..r + code, w);
        w += code - 1;
        r += code;
        if code < 0xFF && r < buf.len() {
            buf[w] = 0;
            w += 1;
        }
    }
    Ok(w)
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

    #[test]
    fn short_output_and_bad_frames_are_errors() {
        let mut out = [0u8; 4];
        assert_eq!(encode(&[1, 2, 3, 4], &mut out), None);
        assert_eq!(encode(&[], &mut []), None);
        assert_eq!(decode_in_place(&mut [0x05, 0x11]), Err(CobsError::Truncated));
        assert_eq!(decode_in_place(&mut [0x00, 0x01]), Err(CobsError::ZeroInFrame));
    }
}
