//! Deterministic embedded runtime for StructFormer (Liu et al., ICRA 2022): the object
//! selection network and the autoregressive pose generator.
//!
//! * `#![no_std]`, never allocates: weights are used in place from the model bytes
//!   (`&[u8]`, e.g. flash or mmap), all working memory comes from one caller-supplied
//!   `&mut [u8]` arena whose size [`Model::arena_bytes`] computes from the header. Every
//!   buffer whose size depends on the configuration (activations, caches, the PCT's centre
//!   index lists) is taken from the arena; the stack holds only fixed-size locals, the
//!   largest being the PCT's radix-sort buckets (2 KiB), its kNN heap (1 KiB) and
//!   neighbour list (512 B), and the 1 KiB object feature (the Cortex-M firmware measures
//!   its whole stack high-water mark, `docs/firmware.md`).
//! * Bit-reproducible: fixed summation orders, no FMA, software `libm`, counter-based
//!   dropout masks; the same inputs give the same bits on every platform and run.
//! * Every bad input or file returns a typed [`Error`]; nothing panics on input.
//!
//! ```ignore
//! let model = Model::load(bytes)?;
//! let mut arena = [0u8; 600 * 1024]; // or model.arena_bytes()
//! let sel = model.select(&mut arena, &objects, &sentence9)?;
//! let req = PoseRequest::new(&query, &others, &sentence5);
//! model.poses(&mut arena, &req, &mut |_, poses| Ok(println!("{:?}", poses.world)))?;
//! ```
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_debug_implementations)]

// Layers, each using only those below it: `model` (every `Model` method) -> `pipeline`,
// `tokenizer`, `critic` -> `nets` (selection, pose: weights, forward pass and arena size of each
// network; the canonical tensor list) -> `layers` (pct, transformer, mlp, embeddings: each
// block's weights, loading, forward pass and scratch size) -> `sampler` (the pose heads and
// dropout masks), `arena` -> `weights` (tensor views and the loader) -> `format` -> `error` ->
// `network_kind`, `limits`; below them all, the `kernels` crate, which uses none of them.
// The API a user reads: the root's re-exports below, and the modules `critic`, `format`,
// `language`, `limits`, `rotation` and `crc32`. The blocks under it (`layers`, `nets`,
// `sampler`, `arena`, `weights`, the kernels) stay public for the workspace's tests,
// benchmarks and tools but are hidden from the documentation: they are not a stable API.
#[doc(hidden)]
pub mod arena;
pub mod crc32;
pub mod critic;
mod digits;
mod error;
mod error_code;
pub mod format;
/// The numeric kernels (their own crate, `runtime/kernels`: the only place with `unsafe`, for
/// the SIMD intrinsics).
#[doc(hidden)]
pub use structformer_kernels as kernels;
pub mod language;
#[doc(hidden)]
pub mod layers;
pub mod limits;
mod model;
#[doc(hidden)]
pub mod nets;
mod network_kind;
mod pipeline;
pub mod rotation;
#[doc(hidden)]
pub mod sampler;
mod tensor_table;
mod tokenizer;
#[doc(hidden)]
pub mod weights;

pub use critic::{Choice, Score, Table};
pub use error::{Error, LoadError, RunError, TensorName, TokenizerError};
pub use error_code::MAX_ERROR_CODE;
pub use format::{NetworkConfig, NetworkKind};
pub use model::{Model, ObjectCloud, MAX_OBJECTS};
pub use nets::pose::{History, PoseOutput, PoseRequest, PoseSink};
pub use nets::selection::SelectionOutput;
pub use pipeline::{context_objects, into_slice, PlanOutput, Planning, RearrangeOutput};
pub use rotation::{Pose12, Transform};
pub use sampler::Sampling;
pub use tokenizer::{StructureInstruction, Tokenizer, Word};
