//! Deterministic randomness and generic byte mutations.

/// splitmix64: small, seedable, the same sequence everywhere.
#[derive(Clone, Debug)]
pub struct Rng(pub u64);

impl Rng {
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `0..n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 { 0 } else { (self.next() % n as u64) as usize }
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
            1 => *self.pick(&[u32::MAX, u32::MAX - 1, i32::MAX as u32, 1 << 20, 1 << 16, 65_535, 8192, 8193]),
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
            3 => *self.pick(&[f32::MAX, f32::MIN, f32::MIN_POSITIVE, -0.0, 1e30, 1e19, 1e4, -1e4, 65504.0]),
            4 => f32::from_bits(self.next() as u32),
            _ => (self.next() as u32 as f32 / u32::MAX as f32 - 0.5) * 4.0,
        }
    }
}

/// One to four generic mutations of `b`: bit flips, byte sets, interesting words,
/// insertions, deletions, duplicated ranges, truncation.
pub fn bytes(r: &mut Rng, b: &mut Vec<u8>, max_len: usize) {
    for _ in 0..1 + r.below(4) {
        let n = b.len();
        match r.below(9) {
            0 if n > 0 => {
                let i = r.below(n);
                b[i] ^= 1 << r.below(8);
            }
            1 if n > 0 => {
                let i = r.below(n);
                b[i] = r.next() as u8;
            }
            2 if n >= 4 => {
                let i = r.below(n - 3);
                let w = r.interesting_u32().to_le_bytes();
                b[i..i + 4].copy_from_slice(&w);
            }
            3 if n >= 4 => {
                let i = r.below(n - 3);
                b[i..i + 4].copy_from_slice(&r.interesting_f32().to_le_bytes());
            }
            4 => {
                let i = r.below(n + 1);
                let k = 1 + r.below(16);
                let ins: Vec<u8> = (0..k).map(|_| r.next() as u8).collect();
                b.splice(i..i, ins);
            }
            5 if n > 0 => {
                let i = r.below(n);
                let k = (1 + r.below(64)).min(n - i);
                b.drain(i..i + k);
            }
            6 if n > 0 => {
                // repeat a short range many times: runs, bombs, deep nesting
                let i = r.below(n);
                let k = (1 + r.below(4)).min(n - i);
                let most = if r.chance(8) { 200_000 } else { 64 };
                let times = 1 + r.below(most);
                let piece: Vec<u8> = b[i..i + k].to_vec();
                let rep: Vec<u8> = piece.iter().copied().cycle().take(k * times).collect();
                b.splice(i..i, rep);
            }
            7 if n > 0 => b.truncate(r.below(n)),
            _ if n > 1 => {
                let (i, j) = (r.below(n), r.below(n));
                b.swap(i, j);
            }
            _ => b.push(r.next() as u8),
        }
        if b.len() > max_len {
            b.truncate(max_len);
        }
    }
}
