//! CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320, init and xorout 0xFFFFFFFF),
//! the same checksum as zlib's `crc32`, from the `crc32fast` crate (no_std, no features).
//!
//! [`Crc32`] is a thin wrapper that keeps the runtime's `new`/`update`/`finish` names for
//! its callers (the simulator's case digests, the golden digest).

/// Incremental CRC-32 state.
#[derive(Clone, Debug, Default)]
pub struct Crc32(crc32fast::Hasher);

impl Crc32 {
    pub fn new() -> Self {
        Crc32(crc32fast::Hasher::new())
    }
    pub fn update(&mut self, data: &[u8]) {
        self.0.update(data);
    }
    pub fn finish(self) -> u32 {
        self.0.finalize()
    }
}

/// CRC-32 of `data` in one call.
pub fn crc32(data: &[u8]) -> u32 {
    crc32fast::hash(data)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn known_vectors() {
        assert_eq!(crc32(b""), 0);
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(
            crc32(b"The quick brown fox jumps over the lazy dog"),
            0x414F_A339
        );
        let mut c = Crc32::new();
        c.update(b"1234");
        c.update(b"56789");
        assert_eq!(c.finish(), 0xCBF4_3926);
        let data: [u8; 1000] = core::array::from_fn(|i| (i * 7 + 3) as u8);
        let whole = crc32(&data);
        let mut c = Crc32::new();
        c.update(&data[..13]);
        c.update(&data[13..500]);
        c.update(&data[500..]);
        assert_eq!(c.finish(), whole);
        assert_eq!(whole, 0x17BC_2A46); // Python zlib.crc32 of the same bytes
    }
}
