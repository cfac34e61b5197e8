//! The two networks, each one block: its loaded weights, forward pass and arena size
//! together. They use `layers` (PCT, transformer, MLP, embeddings) and never `model`.

use crate::error::RunError;

pub mod pose;
pub mod selection;

/// `n` objects where at most `max` may be given, or `TooManyObjects`.
pub(crate) fn check_count(n: usize, max: u32) -> Result<(), RunError> {
    if n > max as usize {
        return Err(RunError::TooManyObjects {
            given: u32::try_from(n).unwrap_or(u32::MAX),
            max,
        });
    }
    Ok(())
}

/// Most objects of any kind a call may pass (the configured maxima must not exceed this).
pub const MAX_OBJECTS: usize = 16;
/// Fixed transformer width of StructFormer (240 content + 8 position + 8 type).
pub const D_MODEL: usize = 256;
/// Selection sentence length.
pub const SELECTION_SENTENCE: usize = 9;
/// Structure (pose) sentence length.
pub const STRUCTURE_SENTENCE: usize = 5;

/// One object's point cloud. `xyz.len()` must equal the model's `num_pts`; `rgb`, when the
/// network uses colour, must have the same length.
#[derive(Clone, Copy, Debug)]
pub struct ObjectCloud<'a> {
    pub xyz: &'a [[f32; 3]],
    pub rgb: Option<&'a [[f32; 3]]>,
}

