//! A cloud resampled to the model's point count exactly as `firmware-sim plan` does it
//! (`firmware-sim/src/task/ply_scene.rs::resample` over the simulator's `rng.rs`), so the
//! package and the command give the same plan for the same files and seed: a random subset
//! without replacement when there are more points, draws with replacement when fewer, from a
//! stream fixed by (`seed`, object index). The generator is SplitMix64 seeding xoshiro256**.

fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

struct Rng {
    s: [u64; 4],
}

impl Rng {
    fn new(seed: u64) -> Self {
        let mut z = seed;
        let mut s = [0u64; 4];
        for v in &mut s {
            z = mix64(z);
            *v = z;
        }
        Rng { s }
    }

    fn derive(seed: u64, stream: u64) -> Self {
        Rng::new(mix64(
            seed ^ mix64(stream.wrapping_mul(0x2545_F491_4F6C_DD1D)),
        ))
    }

    fn next_u64(&mut self) -> u64 {
        let r = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        r
    }

    /// Uniform in `[0, n)`, `n > 0`.
    fn below(&mut self, n: usize) -> usize {
        (((self.next_u64() >> 11) as u128 * n as u128) >> 53) as usize
    }
}

/// The indices of the `n` source points (of `num_pts` chosen) for object `index`; empty for
/// an empty object (the runtime then reports it).
pub fn indices(n: usize, num_pts: usize, seed: u64, index: usize) -> Vec<usize> {
    let mut rng = Rng::derive(seed, 0x91e0_0000 + index as u64);
    if n == 0 {
        Vec::new()
    } else if n == num_pts {
        (0..n).collect()
    } else if n > num_pts {
        let mut ids: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = rng.below(i + 1);
            ids.swap(i, j);
        }
        ids.truncate(num_pts);
        ids
    } else {
        (0..num_pts).map(|_| rng.below(n)).collect()
    }
}
