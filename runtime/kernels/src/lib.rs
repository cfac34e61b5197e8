//! Numeric kernels of the StructFormer runtime, with a fixed evaluation order. A crate of
//! their own, as tract-linalg keeps its kernels apart: the SIMD paths need `unsafe`
//! (intrinsics), and keeping them here lets the runtime itself `forbid(unsafe_code)`.
//!
//! Every dot product is computed with 8 independent lane accumulators
//! (`acc[l] += w[i + l] * x[i + l]` over chunks of 8, then the `k % 8` tail into lanes
//! `0..k % 8`), reduced as `((a0+a4)+(a2+a6)) + ((a1+a5)+(a3+a7))`. The lane structure is
//! explicit in the source, so the compiler may vectorise it (SSE2 on x86_64 baseline, NEON,
//! ...) but cannot change the result: no fast-math, no FMA contraction (Rust never
//! contracts), no `mul_add`. Multi-row variants do exactly the per-row arithmetic of the
//! single-row one, so results do not depend on how rows are grouped.
//!
//! f16 weights are converted 8 at a time inside the same loops, exactly, so they run the f32
//! arithmetic on their converted values: same order, same bits as an f32 copy of them. Int8
//! weights with f32 activations ([`Wt::I8F32`]) run the same lanes on `q as f32` and multiply
//! each row's dot product by its scale once (`Deq::post`). Int8 weights [`Wt::I8`] compute in
//! int8 (`int8.rs`): activations quantised at run time, exact i32 sums, one fixed float
//! epilogue.
//!
//! SIMD (`simd.rs`): x86-64 AVX2 + F16C (`x86.rs`, detected at run time) and aarch64 NEON
//! (`arm.rs`) implement the same dot products with the same per-lane operations (float) or
//! exact integer sums (int8), so every path gives the portable path's bits; the tests compare
//! them, and [`force_portable`] selects the portable path. On 32-bit Arm (`cm.rs`, the
//! Cortex-M firmware) the float kernel is arranged for the FPU's 32 registers, in safe code.
//! Unsafe code is allowed only in `x86.rs` and `arm.rs` (intrinsics' loads and stores, and
//! calls into `target_feature` functions).

#![no_std]
#![deny(unsafe_code)]
#![warn(missing_debug_implementations)]

#[cfg(target_arch = "aarch64")]
mod arm;
#[cfg(target_arch = "arm")]
mod cm;
mod deq;
mod dot;
mod int8;
mod lanes;
mod linear;
mod linear_t;
mod norms;
mod simd;
mod vec;
#[cfg(target_arch = "x86_64")]
mod x86;

pub use deq::*;
pub use dot::*;
use int8::*;
use lanes::*;
pub use linear::*;
pub use linear_t::*;
pub use norms::*;
pub use simd::{force_portable, simd_path};
pub use vec::*;

/// What a kernel returns for buffers that do not match the shape it is told. The runtime
/// turns it into its `RunError` variant of the same name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KernelError {
    /// Buffers shorter than, or strides inconsistent with, the stated shape.
    BadLayout,
    /// A size computation overflowed `usize`.
    SizeOverflow,
    /// An index that the checks before it make unreachable (reported instead of panicking).
    Internal,
}

#[cfg(test)]
mod tests;
