//! C ABI of the StructFormer runtime (`libstructformer.a`, header `include/structformer.h`).
//!
//! * `no_std`, no allocator, `panic = "abort"`; the release library links no formatting or
//!   panic machinery (checked by `.ci/capi.sh` on the symbol table).
//! * Every function returns an `int32_t` status (`SF_STATUS_OK` = 0, otherwise an
//!   `SfStatus`; `sf_status_message` describes it) and writes results only through the
//!   caller's pointers. Only a successful call's outputs are meaningful (a failing sampled
//!   call may have written some of its pose outputs).
//! * The caller owns all memory: the model bytes (4-byte aligned, alive as long as the
//!   model is used), the model storage (`sf_model_storage_size`/`_align`), the arena
//!   (`sf_model_arena_bytes`) and every output.
//! * Functions are reentrant; calls on one model may run concurrently with separate arenas.
#![cfg_attr(not(test), no_std)]
#![deny(unsafe_op_in_unsafe_fn)]

mod infer;
mod model;
mod plan;
mod ptr;
mod status;
mod tokens;
mod types;
mod version;

pub use infer::*;
pub use model::*;
pub use plan::*;
pub use status::*;
pub use tokens::*;
pub use types::*;
pub use version::*;

/// Unreachable in the release library: it links no panic path (the symbol check fails the
/// build otherwise). Kept because `no_std` requires one.
#[cfg(not(test))]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    loop {}
}
