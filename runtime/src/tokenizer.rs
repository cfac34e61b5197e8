//! Contract §6: structured instruction -> token ids, using the vocabulary stored in the model file.
//!
//! Token strings are `"type:value"`; ids are their index in the file's token list
//! (`PAD = 0`, `CLS = 1`, ...). Continuous values are binned as the original:
//! `min(floor((v - min) / ((max - min) / bins)), bins - 1)`, computed in f64; values outside
//! `[min, max]` are errors. Type names ending in `_c` / `_d` are accepted as the original does.

use crate::digits::fmt_u32;
use crate::error::TokenizerError;
use crate::format::{Header, TypeKind};
use crate::nets::{SELECTION_SENTENCE, STRUCTURE_SENTENCE};

/// One word of a structured instruction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Word<'s> {
    /// Padding (absent word); id 0.
    Pad,
    /// A discrete value, e.g. `color` = `red` -> `color:red`.
    Discrete { ty: &'s str, value: &'s str },
    /// A continuous value, binned, e.g. `radius` = 0.12 -> `radius:2`.
    Continuous { ty: &'s str, value: f64 },
    /// `type:MASK` ("the same `type` as the anchor").
    Mask { ty: &'s str },
    /// A relation on a continuous property (`less`, `equal`, `greater`, ...): `type:<comparator>`,
    /// or `type:MASK` under the original quirk (see [`Tokenizer::comparator_as_mask`]).
    Compare { ty: &'s str, comparator: &'s str },
}

/// The parameters of a structure (the 5-token structure sentence).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StructureInstruction<'s> {
    /// `shape` value: `circle`, `line`, `tower`, `dinner` (table setting), ...
    pub shape: &'s str,
    /// `rotation` (yaw, radians).
    pub rotation: f64,
    /// `position_x` (m).
    pub position_x: f64,
    /// `position_y` (m).
    pub position_y: f64,
    /// `radius` (circle radius, half the length of a line); `None` -> PAD (tower, dinner).
    pub radius: Option<f64>,
}

/// Maps structured words to ids with one file's vocabulary.
#[derive(Clone, Copy)]
pub struct Tokenizer<'a> {
    header: Header<'a>,
    comparator_as_mask: bool,
}

fn strip_suffix(ty: &str) -> &str {
    ty.strip_suffix("_c")
        .or_else(|| ty.strip_suffix("_d"))
        .unwrap_or(ty)
}

impl core::fmt::Debug for Tokenizer<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Tokenizer")
            .field("tokens", &self.header.file.n_tokens)
            .field("comparator_as_mask", &self.comparator_as_mask)
            .finish()
    }
}

impl<'a> Tokenizer<'a> {
    /// A tokenizer over the file's vocabulary, with the file's compatibility flag.
    pub fn new(header: Header<'a>) -> Result<Self, TokenizerError> {
        if header.file.n_tokens == 0 {
            return Err(TokenizerError::NoVocabulary);
        }
        Ok(Tokenizer {
            comparator_as_mask: header.file.comparator_as_mask,
            header,
        })
    }

    /// Overrides the comparator quirk: `true` = original behaviour (`type:MASK`),
    /// `false` = explicit `type:<comparator>` tokens (models trained here).
    pub fn comparator_as_mask(mut self, yes: bool) -> Self {
        self.comparator_as_mask = yes;
        self
    }

    /// Number of tokens.
    pub fn vocab_size(&self) -> u32 {
        self.header.file.n_tokens
    }

    /// Id of the token `"{ty}:{value}"`.
    pub fn lookup(&self, ty: &str, value: &str) -> Result<u32, TokenizerError> {
        let n = ty.len() + 1 + value.len();
        for (i, tok) in self.header.tokens().enumerate() {
            if tok.len() == n
                && tok.starts_with(ty)
                && tok.ends_with(value)
                && tok.as_bytes().get(ty.len()) == Some(&b':')
            {
                // an index past u32 cannot be a token id
                return u32::try_from(i).map_err(|_| TokenizerError::UnknownToken);
            }
        }
        Err(TokenizerError::UnknownToken)
    }

    fn type_kind(&self, ty: &str) -> Result<TypeKind, TokenizerError> {
        self.header
            .types()
            .find(|t| t.name == ty)
            .map(|t| t.kind)
            .ok_or(TokenizerError::UnknownToken)
    }

    /// Continuous bin index of `v` for `ty`.
    pub fn bin(&self, ty: &str, v: f64) -> Result<u32, TokenizerError> {
        match self.type_kind(strip_suffix(ty))? {
            TypeKind::Continuous { min, max, bins } => {
                if !v.is_finite() || v < min || v > max {
                    return Err(TokenizerError::ValueOutOfRange);
                }
                let q = libm::floor((v - min) / ((max - min) / bins as f64));
                let b = if q < 0.0 {
                    0
                } else if q >= bins as f64 {
                    bins - 1
                } else {
                    q as u32
                };
                Ok(b.min(bins.saturating_sub(1)))
            }
            TypeKind::Discrete => Err(TokenizerError::UnknownToken),
        }
    }

    /// Id of one word.
    pub fn token_id(&self, w: &Word<'_>) -> Result<u32, TokenizerError> {
        match *w {
            Word::Pad => Ok(0),
            Word::Discrete { ty, value } => {
                let ty = strip_suffix(ty);
                match self.type_kind(ty)? {
                    TypeKind::Discrete => self.lookup(ty, value),
                    TypeKind::Continuous { .. } => Err(TokenizerError::UnknownToken),
                }
            }
            Word::Continuous { ty, value } => {
                let ty = strip_suffix(ty);
                let b = self.bin(ty, value)?;
                let mut buf = [0u8; 10];
                self.lookup(ty, fmt_u32(b, &mut buf))
            }
            Word::Mask { ty } => {
                let ty = strip_suffix(ty);
                self.type_kind(ty)?;
                self.lookup(ty, "MASK")
            }
            Word::Compare { ty, comparator } => {
                let ty = strip_suffix(ty);
                if !matches!(self.type_kind(ty)?, TypeKind::Continuous { .. }) {
                    return Err(TokenizerError::UnknownToken);
                }
                if !self.header.comparators().any(|c| c == comparator) {
                    return Err(TokenizerError::UnknownToken);
                }
                if self.comparator_as_mask {
                    self.lookup(ty, "MASK")
                } else {
                    self.lookup(ty, comparator)
                }
            }
        }
    }

    /// Ids of `N` words.
    pub fn encode<const N: usize>(
        &self,
        words: &[Word<'_>; N],
    ) -> Result<[u32; N], TokenizerError> {
        let mut out = [0u32; N];
        for (o, w) in out.iter_mut().zip(words.iter()) {
            *o = self.token_id(w)?;
        }
        Ok(out)
    }

    /// The 5 structure words: `shape`, `rotation`, `position_x`, `position_y`, `radius`.
    pub fn structure_words<'s>(s: &StructureInstruction<'s>) -> [Word<'s>; STRUCTURE_SENTENCE] {
        [
            Word::Discrete {
                ty: "shape",
                value: s.shape,
            },
            Word::Continuous {
                ty: "rotation",
                value: s.rotation,
            },
            Word::Continuous {
                ty: "position_x",
                value: s.position_x,
            },
            Word::Continuous {
                ty: "position_y",
                value: s.position_y,
            },
            match s.radius {
                Some(r) => Word::Continuous {
                    ty: "radius",
                    value: r,
                },
                None => Word::Pad,
            },
        ]
    }

    /// The 5-token structure sentence.
    pub fn structure_sentence(
        &self,
        s: &StructureInstruction<'_>,
    ) -> Result<[u32; STRUCTURE_SENTENCE], TokenizerError> {
        self.encode(&Self::structure_words(s))
    }

    /// The 9-token selection sentence: structure, query feature, up to three anchor features.
    pub fn selection_sentence(
        &self,
        s: &StructureInstruction<'_>,
        query: &Word<'_>,
        anchors: &[Word<'_>],
    ) -> Result<[u32; SELECTION_SENTENCE], TokenizerError> {
        if anchors.len() > 3 {
            return Err(TokenizerError::UnknownToken);
        }
        let mut out = [0u32; SELECTION_SENTENCE];
        let st = self.structure_sentence(s)?;
        for (o, v) in out.iter_mut().zip(st.iter()) {
            *o = *v;
        }
        if let Some(o) = out.get_mut(5) {
            *o = self.token_id(query)?;
        }
        for (o, a) in out.iter_mut().skip(6).zip(anchors.iter()) {
            *o = self.token_id(a)?;
        }
        Ok(out)
    }
}
