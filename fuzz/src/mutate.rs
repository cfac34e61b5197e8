//! Deterministic randomness and generic byte mutations.

/// The workspace's one seeded test RNG (splitmix64), shared with the integration tests.
pub use structformer::Rng;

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
