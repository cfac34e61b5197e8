//! The tokenizer over the model file's vocabulary: structured words to token ids.

use core::ffi::c_char;

use structformer_runtime::{StructureInstruction, Tokenizer, TokenizerError, Word};

use crate::model::SfModel;
use crate::ptr::{get, put, slice, str};
use crate::status::{status_of, Fail, SfStatus};
use crate::types::{
    SfStr, SfStructureInstruction, SfWord, SF_COMPARATORS_AS_MASK, SF_COMPARATORS_EXPLICIT,
    SF_COMPARATORS_FILE, SF_SELECTION_SENTENCE, SF_STRUCTURE_SENTENCE, SF_WORD_COMPARE,
    SF_WORD_CONTINUOUS, SF_WORD_DISCRETE, SF_WORD_MASK, SF_WORD_PAD,
};

/// Most anchor words of a selection sentence.
const MAX_ANCHORS: usize = SF_SELECTION_SENTENCE - SF_STRUCTURE_SENTENCE - 1;

/// # Safety
/// `model` is null or from `sf_model_load`.
unsafe fn tokenizer<'a>(model: *const SfModel, comparators: u32) -> Result<Tokenizer<'a>, Fail> {
    // SAFETY: forwarded.
    let m = unsafe { get(model) }?;
    let t = m.model.tokenizer()?;
    match comparators {
        SF_COMPARATORS_FILE => Ok(t),
        SF_COMPARATORS_AS_MASK => Ok(t.comparator_as_mask(true)),
        SF_COMPARATORS_EXPLICIT => Ok(t.comparator_as_mask(false)),
        _ => Err(SfStatus::InvalidArgument.into()),
    }
}

/// # Safety
/// The word's strings are valid as `SfStr` says.
unsafe fn word<'a>(w: &SfWord) -> Result<Word<'a>, Fail> {
    // SAFETY (all): forwarded.
    Ok(match w.kind {
        SF_WORD_PAD => Word::Pad,
        SF_WORD_DISCRETE => Word::Discrete {
            ty: unsafe { str(w.ty) }?,
            value: unsafe { str(w.value) }?,
        },
        SF_WORD_CONTINUOUS => Word::Continuous {
            ty: unsafe { str(w.ty) }?,
            value: w.number,
        },
        SF_WORD_MASK => Word::Mask {
            ty: unsafe { str(w.ty) }?,
        },
        SF_WORD_COMPARE => Word::Compare {
            ty: unsafe { str(w.ty) }?,
            comparator: unsafe { str(w.value) }?,
        },
        _ => return Err(SfStatus::InvalidArgument.into()),
    })
}

/// # Safety
/// `s` valid for one read, its strings as `SfStr` says.
unsafe fn instruction<'a>(
    s: *const SfStructureInstruction,
) -> Result<StructureInstruction<'a>, Fail> {
    // SAFETY (all): forwarded.
    let s = unsafe { get(s) }?;
    Ok(StructureInstruction {
        shape: unsafe { str(s.shape) }?,
        rotation: s.rotation,
        position_x: s.position_x,
        position_y: s.position_y,
        radius: if s.has_radius != 0 {
            Some(s.radius)
        } else {
            None
        },
    })
}

fn write_ids<const N: usize>(out: *mut u32, ids: &[u32; N]) -> Result<(), Fail> {
    if out.is_null() {
        return Err(SfStatus::NullPointer.into());
    }
    for (i, v) in ids.iter().enumerate() {
        // SAFETY: `out` is non-null and valid for `N` writes by the caller's contract.
        unsafe { out.add(i).write(*v) };
    }
    Ok(())
}

/// Number of tokens in the model file's vocabulary (`SF_STATUS_NO_VOCABULARY` if none).
///
/// # Safety
/// `model` from `sf_model_load`, `out` valid for one write; either may be null.
#[no_mangle]
pub unsafe extern "C" fn sf_vocab_size(model: *const SfModel, out: *mut u32) -> i32 {
    // SAFETY (all): the function's contract.
    status_of((|| unsafe {
        put(out, tokenizer(model, SF_COMPARATORS_FILE)?.vocab_size())
    })())
}

/// Id of the token `"{ty}:{value}"` (strings as pointer + length).
///
/// # Safety
/// `ty`/`value` valid for their lengths (may be null when the length is 0), `id` for one write.
#[no_mangle]
pub unsafe extern "C" fn sf_token_lookup(
    model: *const SfModel,
    ty: *const c_char,
    ty_len: usize,
    value: *const c_char,
    value_len: usize,
    id: *mut u32,
) -> i32 {
    status_of((|| {
        // SAFETY (all): the function's contract.
        let t = unsafe { tokenizer(model, SF_COMPARATORS_FILE) }?;
        let ty = unsafe {
            str(SfStr {
                ptr: ty,
                len: ty_len,
            })
        }?;
        let value = unsafe {
            str(SfStr {
                ptr: value,
                len: value_len,
            })
        }?;
        unsafe { put(id, t.lookup(ty, value)?) }
    })())
}

/// Bin index of the continuous value `value` for type `ty`.
///
/// # Safety
/// As `sf_token_lookup`.
#[no_mangle]
pub unsafe extern "C" fn sf_token_bin(
    model: *const SfModel,
    ty: *const c_char,
    ty_len: usize,
    value: f64,
    bin: *mut u32,
) -> i32 {
    status_of((|| {
        // SAFETY (all): the function's contract.
        let t = unsafe { tokenizer(model, SF_COMPARATORS_FILE) }?;
        let ty = unsafe {
            str(SfStr {
                ptr: ty,
                len: ty_len,
            })
        }?;
        unsafe { put(bin, t.bin(ty, value)?) }
    })())
}

/// Id of one word; `comparators` is one of `SF_COMPARATORS_*`.
///
/// # Safety
/// `word` valid for one read (its strings as `SfStr` says), `id` for one write.
#[no_mangle]
pub unsafe extern "C" fn sf_token_id(
    model: *const SfModel,
    comparators: u32,
    word: *const SfWord,
    id: *mut u32,
) -> i32 {
    status_of((|| {
        // SAFETY (all): the function's contract.
        let t = unsafe { tokenizer(model, comparators) }?;
        let w = unsafe { self::word(get(word)?) }?;
        unsafe { put(id, t.token_id(&w)?) }
    })())
}

/// The 5-token structure sentence (`shape`, `rotation`, `position_x`, `position_y`, `radius`).
///
/// # Safety
/// `instruction` valid for one read, `out` for 5 writes.
#[no_mangle]
pub unsafe extern "C" fn sf_structure_sentence(
    model: *const SfModel,
    instruction: *const SfStructureInstruction,
    out: *mut u32,
) -> i32 {
    status_of((|| {
        // SAFETY (all): the function's contract.
        let t = unsafe { tokenizer(model, SF_COMPARATORS_FILE) }?;
        let s = unsafe { self::instruction(instruction) }?;
        write_ids(out, &t.structure_sentence(&s)?)
    })())
}

/// The 9-token selection sentence: the structure, the query feature `query`, and up to
/// three anchor features (`anchors`, `num_anchors`; absent ones are PAD).
///
/// # Safety
/// `instruction`, `query` valid for one read, `anchors` for `num_anchors` (may be null when
/// 0), `out` for 9 writes.
#[no_mangle]
pub unsafe extern "C" fn sf_selection_sentence(
    model: *const SfModel,
    comparators: u32,
    instruction: *const SfStructureInstruction,
    query: *const SfWord,
    anchors: *const SfWord,
    num_anchors: usize,
    out: *mut u32,
) -> i32 {
    status_of((|| {
        // SAFETY (all): the function's contract.
        let t = unsafe { tokenizer(model, comparators) }?;
        let s = unsafe { self::instruction(instruction) }?;
        let q = unsafe { self::word(get(query)?) }?;
        let src = unsafe { slice(anchors, num_anchors) }?;
        if src.len() > MAX_ANCHORS {
            return Err(TokenizerError::UnknownToken.into());
        }
        let mut a = [Word::Pad; MAX_ANCHORS];
        for (d, w) in a.iter_mut().zip(src) {
            *d = unsafe { self::word(w) }?;
        }
        let n = src.len().min(MAX_ANCHORS);
        write_ids(
            out,
            &t.selection_sentence(&s, &q, a.get(..n).unwrap_or(&[]))?,
        )
    })())
}
