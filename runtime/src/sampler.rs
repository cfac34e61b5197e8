//! Contract §5: counter-based dropout masks and the `DropoutSampler` heads.

use crate::arena::Arena;
use crate::error::LoadError;
use crate::error::RunError;
use crate::kernels::{linear_w, relu};
use crate::weights::{name, Lin, Loader, TensorSource};

/// `DropoutSampler` as the original runs it: `linear` twice, `predict`.
#[derive(Clone, Copy, Debug)]
pub struct HeadW<'a> {
    pub linear: Lin<'a>,
    pub predict: Lin<'a>,
}

impl<'a> HeadW<'a> {
    /// The head `n` (`struct_dist` or `obj_dist`) reading `d`-wide decoder rows.
    pub(crate) fn load<S: TensorSource<'a>>(
        l: &mut Loader<'_, 'a, S>,
        n: &str,
        d: usize,
    ) -> Result<Self, LoadError> {
        Ok(HeadW {
            linear: l.lin(&name(&[n, ".linear"])?, 256, d, true)?,
            predict: l.lin(&name(&[n, ".predict"])?, 9, 256, true)?,
        })
    }
}

/// How the pose generator's dropout heads run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sampling {
    /// Dropout off (`p = 0`): one deterministic prediction.
    Deterministic,
    /// Dropout on with the counter-based masks of contract §5; sample `b` uses counter `b`.
    Sampled { seed: u64 },
}

/// The SplitMix64 finaliser of contract §5 (wrapping u64 arithmetic).
#[inline]
pub fn mix(mut z: u64) -> u64 {
    z ^= z >> 30;
    z = z.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z ^= z >> 27;
    z = z.wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Uniform in `[0, 1)` with 24 bits for sample `b`, step `s`, feature `j`.
#[inline]
pub fn uniform(seed: u64, b: u64, s: u64, j: u64) -> f32 {
    let c = (b << 40) | (s << 20) | j;
    (mix(seed ^ mix(c)) >> 40) as f32 / 16_777_216.0
}

/// Whether feature `j` survives dropout `p`: `u >= p`.
#[inline]
pub fn keep(seed: u64, b: u64, s: u64, j: u64, p: f32) -> bool {
    uniform(seed, b, s, j) >= p
}

/// Scratch of [`head`] per row.
pub const HEAD_SCRATCH: usize = 512;

/// Dropout applied in a head call: `(seed, sample, step, p)`.
#[derive(Clone, Copy, Debug)]
pub struct Mask {
    pub seed: u64,
    pub sample: u64,
    pub step: u64,
    pub p: f32,
}

/// `predict(relu(linear(dropout(relu(linear x)))))`: the original applies `linear` twice
/// and never `linear2`.
pub fn head(
    w: &HeadW<'_>,
    x: &[f32],
    mask: Option<Mask>,
    arena: &mut Arena<'_>,
) -> Result<[f32; 9], RunError> {
    let mut out = [[0.0f32; 9]; 1];
    head_rows(w, x, &mut out, |_| mask, arena)?;
    let [o] = out;
    Ok(o)
}

/// [`head`] of each row of `x [out.len()][256]`, row `r` with dropout `mask(r)`: each layer
/// takes every row at once (weights read once), with the per-row bits of [`head`].
/// Scratch: `HEAD_SCRATCH` per row.
pub fn head_rows(
    w: &HeadW<'_>,
    x: &[f32],
    out: &mut [[f32; 9]],
    mask: impl Fn(usize) -> Option<Mask>,
    arena: &mut Arena<'_>,
) -> Result<(), RunError> {
    let rows = out.len();
    let mut a = arena.scope();
    let h1 = a.take(256 * rows)?;
    let h2 = a.take(256 * rows)?;
    let l = &w.linear;
    linear_w(h1, x, l.w, l.b, rows, l.inp(), l.out())?;
    relu(h1);
    for (r, h) in h1.chunks_exact_mut(256).enumerate() {
        let Some(m) = mask(r) else { continue };
        if m.p > 0.0 {
            let scale = 1.0 / (1.0 - m.p);
            for (j, v) in h.iter_mut().enumerate() {
                if keep(m.seed, m.sample, m.step, j as u64, m.p) {
                    *v *= scale;
                } else {
                    *v = 0.0;
                }
            }
        }
    }
    linear_w(h2, h1, l.w, l.b, rows, l.inp(), l.out())?;
    relu(h2);
    let p = &w.predict;
    Ok(linear_w(
        out.as_flattened_mut(),
        h2,
        p.w,
        p.b,
        rows,
        p.inp(),
        p.out(),
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mix_known_values() {
        // SplitMix64 finaliser reference values (computed independently in Python).
        assert_eq!(mix(0), 0);
        assert_eq!(mix(1), 0x5692_161D_100B_05E5);
    }

    #[test]
    fn uniform_range_and_bits() {
        for j in 0..256 {
            let u = uniform(42, 3, 1, j);
            assert!((0.0..1.0).contains(&u));
            // exactly representable 24-bit fraction
            assert_eq!((u * 16_777_216.0).fract(), 0.0);
        }
        assert_eq!(
            uniform(7, 0, 0, 0),
            (mix(7 ^ mix(0)) >> 40) as f32 / 16_777_216.0
        );
    }
}
