//! Fixtures the workspace's tests, benchmarks and fuzzer share, written once:
//!
//! - [`Rng`] (SplitMix64) and [`Lcg`]: the two seeded generators the tests draw inputs and
//!   synthetic weights from; each keeps the exact sequence its users were written against;
//! - [`stored_zip`]: an uncompressed zip archive, as `torch.save` writes checkpoints;
//! - [`vocab`]: the 12-token vocabulary of the small synthetic models.
//!
//! Not published; nothing in a shipped crate depends on it.

pub mod vocab;

/// SplitMix64: a seeded, dependency-free source of positions and bytes for property tests
/// and the fuzzer; the same sequence everywhere.
#[derive(Clone, Debug)]
pub struct Rng(pub u64);

impl Rng {
    /// The next 64 bits (an endless generator, not an `Iterator`: it has no end to signal).
    #[allow(clippy::should_implement_trait)]
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
    pub fn chance(&mut self, one_in: usize) -> bool {
        self.below(one_in) == 0
    }
    pub fn pick<'a, T>(&mut self, xs: &'a [T]) -> &'a T {
        &xs[self.below(xs.len())]
    }
    /// A u32 biased to boundary values.
    pub fn interesting_u32(&mut self) -> u32 {
        match self.below(8) {
            0 => *self.pick(&[0, 1, 2, 3, 7, 8, 16, 63, 64, 255, 256, 1024]),
            1 => *self.pick(&[
                u32::MAX,
                u32::MAX - 1,
                i32::MAX as u32,
                1 << 20,
                1 << 16,
                65_535,
                8192,
                8193,
            ]),
            2 => 1u32 << self.below(32),
            3 => (1u32 << self.below(32)).wrapping_sub(1),
            _ => self.next() as u32 % 4096,
        }
    }
    /// An f32 biased to special and extreme values.
    pub fn interesting_f32(&mut self) -> f32 {
        match self.below(10) {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => f32::NEG_INFINITY,
            3 => *self.pick(&[
                f32::MAX,
                f32::MIN,
                f32::MIN_POSITIVE,
                -0.0,
                1e30,
                1e19,
                1e4,
                -1e4,
                65504.0,
            ]),
            4 => f32::from_bits(self.next() as u32),
            _ => (self.next() as u32 as f32 / u32::MAX as f32 - 0.5) * 4.0,
        }
    }
}

/// Knuth's 64-bit linear congruential generator (MMIX constants): the synthetic weights and
/// point clouds of the runtime's tests and of the original-configuration benchmark model.
#[derive(Clone, Debug)]
pub struct Lcg(pub u64);

impl Lcg {
    /// Steps the state and returns it.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0
    }
    /// The state's high 31 bits.
    pub fn next_u32(&mut self) -> u32 {
        (self.next_u64() >> 33) as u32
    }
    /// Uniform in [-1, 1).
    pub fn uni(&mut self) -> f32 {
        (self.next_u32() as f32 / 1073741824.0) - 1.0
    }
    /// Uniform in [-0.5, 0.5), from the state's high 24 bits.
    pub fn centred(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / 16_777_216.0 - 0.5
    }
}

/// A classic (non-zip64) zip archive of `entries`, with `method` as each entry's compression
/// method (0: stored, which is what `torch.save` writes; the data is stored either way, so
/// another method tests the reader's refusal) and no extra fields or comments.
pub fn stored_zip(entries: &[(&str, &[u8])], method: u16) -> Vec<u8> {
    let mut out = Vec::new();
    let mut central = Vec::new();
    for (name, data) in entries {
        let offset = out.len() as u32;
        let crc = crc32fast::hash(data);
        // the fields the local and the central header share, from "version needed" on
        let mut common = Vec::new();
        common.extend(20u16.to_le_bytes()); // version needed
        common.extend(0u16.to_le_bytes()); // flags
        common.extend(method.to_le_bytes());
        common.extend([0u8; 4]); // time, date
        common.extend(crc.to_le_bytes());
        common.extend((data.len() as u32).to_le_bytes()); // compressed size
        common.extend((data.len() as u32).to_le_bytes()); // size
        common.extend((name.len() as u16).to_le_bytes());
        out.extend(0x0403_4b50u32.to_le_bytes());
        out.extend(&common);
        out.extend(0u16.to_le_bytes()); // extra field length
        out.extend(name.as_bytes());
        out.extend(*data);
        central.extend(0x0201_4b50u32.to_le_bytes());
        central.extend(20u16.to_le_bytes()); // version made by
        central.extend(&common);
        // extra, comment, disk (2 bytes each), internal (2) and external (4) attributes
        central.extend([0u8; 12]);
        central.extend(offset.to_le_bytes());
        central.extend(name.as_bytes());
    }
    let cd_offset = out.len() as u32;
    out.extend(&central);
    out.extend(0x0605_4b50u32.to_le_bytes());
    out.extend([0u8; 4]); // disk numbers
    out.extend((entries.len() as u16).to_le_bytes());
    out.extend((entries.len() as u16).to_le_bytes());
    out.extend((central.len() as u32).to_le_bytes());
    out.extend(cd_offset.to_le_bytes());
    out.extend(0u16.to_le_bytes()); // comment length
    out
}

/// One deterministic pose prediction (dropout off), the common case of the tests.
pub fn poses_once(
    model: &structformer_runtime::Model<'_>,
    arena: &mut [u8],
    query: &[structformer_runtime::ObjectCloud<'_>],
    others: &[structformer_runtime::ObjectCloud<'_>],
    sentence: &[u32; structformer_runtime::limits::STRUCTURE_SENTENCE],
) -> Result<structformer_runtime::PoseOutput, structformer_runtime::RunError> {
    let mut out = [structformer_runtime::PoseOutput::default()];
    let req = structformer_runtime::PoseRequest::new(query, others, sentence);
    model.poses(arena, &req, &mut structformer_runtime::into_slice(&mut out))?;
    let [o] = out;
    Ok(o)
}
