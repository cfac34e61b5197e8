//! Numeric kernels with a fixed evaluation order.
//!
//! Every dot product is computed with 8 independent lane accumulators
//! (`acc[l] += w[i + l] * x[i + l]` over chunks of 8, then the `k % 8` tail into lanes
//! `0..k % 8`), reduced as `((a0+a4)+(a2+a6)) + ((a1+a5)+(a3+a7))`. The lane structure is
//! explicit in the source, so the compiler may vectorise it (SSE2 on x86_64 baseline, NEON,
//! ...) but cannot change the result: no fast-math, no FMA contraction (Rust never
//! contracts), no `mul_add`. Multi-row variants do exactly the per-row arithmetic of the
//! single-row one, so results do not depend on how rows are grouped.
//!
//! f16 and int8 weights ([`Wt`]) are dequantised 8 at a time inside the same loops, exactly
//! (f16 -> f32 is exact, int8 is `q as f32 * row_scale`), so every weight type runs the f32
//! arithmetic on its dequantised values: same order, same bits as an f32 copy of them.

mod deq;
mod dot;
mod lanes;
mod linear;
mod linear_t;
mod norms;
mod vec;

pub use deq::*;
pub use dot::*;
use lanes::*;
pub use linear::*;
pub use linear_t::*;
pub use norms::*;
pub use vec::*;

#[cfg(test)]
mod tests;
