//! Every bound the runtime enforces on a model file and on call inputs, in one place.
//! `runtime/FORMAT.md` ("Limits") states the same numbers; a value outside them is refused
//! with a typed error before any work, so no accepted file or input can ask for unbounded
//! memory or time, and no `Ok` result holds a non-finite number.

/// Most points per object (`num_pts`; the original uses 1024). Bounds the encoder's
/// per-object time and the arena together with the other maxima.
pub const MAX_NUM_PTS: u32 = 8192;
/// Most feed-forward width (`ff_dim`; the original uses 32 and 512).
pub const MAX_FF_DIM: u32 = 8192;
/// Most vocabulary rows (`vocab_size`; the original has a few hundred tokens).
pub const MAX_VOCAB: u32 = 65_536;
/// Most position-embedding rows (`position_rows`; 11 and 7 in the original).
pub const MAX_POSITION_ROWS: u32 = 256;
/// Fixed transformer width of StructFormer (240 content + 8 position + 8 type).
pub const D_MODEL: usize = 256;
/// Selection sentence length (words).
pub const SELECTION_SENTENCE: usize = 9;
/// Structure (pose) sentence length (words).
pub const STRUCTURE_SENTENCE: usize = 5;
/// Most objects of any kind a call may pass (the configured maxima must not exceed this).
pub const MAX_OBJECTS: usize = 16;
/// Most encoder and decoder layers.
pub const MAX_LAYERS: usize = 12;
/// Most PCT sampling centres (`pct_samples[0]`).
pub const MAX_CENTRES: usize = 1024;
/// Largest kNN neighbourhood (`pct_neighbours`).
pub const MAX_NEIGHBOURS: usize = 128;
/// Longest transformer key sequence (the attention scores live on the stack).
pub const MAX_SEQ: usize = 64;
/// Most tensor-table entries (both networks need 449 in the original configuration, 617 at
/// 12 layers).
pub const MAX_TENSORS: u32 = 4096;
/// Largest int8 row scale: dequantised weights then stay within the f16 range (65504),
/// which f16 files are held to as well.
pub const MAX_INT8_SCALE: f32 = 65_504.0 / 127.0;
/// Largest coordinate magnitude accepted in an object's points (metres, any frame: a
/// table top spans about 1 m, so this is generous; it keeps every distance and activation
/// far from f32 overflow).
pub const MAX_ABS_COORD: f32 = 1.0e4;
/// Largest colour channel magnitude accepted (the original feeds colours in [0, 1]).
pub const MAX_ABS_COLOUR: f32 = 1.0e4;

/// `true` when all three values are finite and within `max` in magnitude.
pub(crate) fn within(p: &[f32; 3], max: f32) -> bool {
    p.iter().all(|v| v.abs() <= max) // false for NaN; inf > max
}

/// Bytes of arena that suffice for any file these limits admit (the largest configuration,
/// 12 layers, 8192 points, 16 objects; `tests/load_and_input_checks.rs` computes it). A firmware that
/// accepts arbitrary model files can size its memory from this.
pub const MAX_ARENA_BYTES: usize = 64 << 20;
