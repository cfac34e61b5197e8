//! Token embeddings: word, position and type tables into `[content(240), position(8),
//! type(8)]` rows of the transformer input.

use crate::error::RunError;
use crate::kernels::CopyChecked;

/// Token id of PAD.
pub const PAD: u32 = 0;

/// Every token id is below the vocabulary size.
pub(crate) fn check_tokens(sentence: &[u32], vocab: u32) -> Result<(), RunError> {
    for &id in sentence {
        if id >= vocab {
            return Err(RunError::TokenOutOfRange { id, vocab });
        }
    }
    Ok(())
}

/// Row `row` of a `width`-wide embedding table.
pub(crate) fn embedding_row(table: &[f32], row: usize, width: usize) -> Result<&[f32], RunError> {
    table
        .get(row * width..row * width + width)
        .ok_or(RunError::Internal)
}

/// Width of a token's content part: the word embedding, or an object's embedding.
pub(crate) const TOKEN_CONTENT: usize = 240;
/// Width of a token's position embedding, after the content.
pub(crate) const TOKEN_POSITION: usize = 8;
/// Width of a token's type embedding, last.
pub(crate) const TOKEN_TYPE: usize = 8;

/// Writes `[content(240), position(8), type(8)]`.
pub(crate) fn token_tail(
    dst: &mut [f32],
    pos_table: &[f32],
    pos: usize,
    type_table: &[f32],
    ty: usize,
) -> Result<(), RunError> {
    let p = embedding_row(pos_table, pos, TOKEN_POSITION)?;
    let t = embedding_row(type_table, ty, TOKEN_TYPE)?;
    let type_at = TOKEN_CONTENT + TOKEN_POSITION;
    dst.get_mut(TOKEN_CONTENT..type_at)
        .ok_or(RunError::Internal)?
        .copy_checked(p)?;
    dst.get_mut(type_at..type_at + TOKEN_TYPE)
        .ok_or(RunError::Internal)?
        .copy_checked(t)?;
    Ok(())
}
