//! The configuration check every network passes at load: each size against what this
//! runtime supports (`limits`), before any tensor is read.

use crate::error::LoadError;
use crate::limits::{
    D_MODEL, MAX_CENTRES, MAX_FF_DIM, MAX_LAYERS, MAX_NEIGHBOURS, MAX_NUM_PTS, MAX_OBJECTS,
    MAX_POSITION_ROWS, MAX_SEQ, MAX_VOCAB, SELECTION_SENTENCE, STRUCTURE_SENTENCE,
};

use super::{NetworkConfig, NetworkKind};

fn unsupported(what: &'static str, value: u32) -> LoadError {
    LoadError::UnsupportedConfig {
        what,
        value: value as u64,
    }
}

/// Checks a network configuration against what this runtime supports.
pub fn validate_config(c: &NetworkConfig) -> Result<(), LoadError> {
    if c.d_model as usize != D_MODEL {
        return Err(unsupported("d_model", c.d_model));
    }
    if c.num_heads == 0 || !c.d_model.is_multiple_of(c.num_heads) {
        return Err(unsupported("num_heads", c.num_heads));
    }
    if c.num_layers == 0 || c.num_layers as usize > MAX_LAYERS {
        return Err(unsupported("num_layers", c.num_layers));
    }
    if c.ff_dim == 0 || c.ff_dim > MAX_FF_DIM {
        return Err(unsupported("ff_dim", c.ff_dim));
    }
    let n = c.num_pts as usize;
    if n == 0 || n > MAX_NUM_PTS as usize {
        return Err(unsupported("num_pts", c.num_pts));
    }
    let [s1, s2] = c.pct_samples;
    let [k1, k2] = c.pct_neighbours;
    if s1 == 0 || s1 as usize > MAX_CENTRES || s1 > c.num_pts {
        return Err(unsupported("pct_samples[0]", s1));
    }
    if s2 == 0 || s2 > s1 || s2 as usize > MAX_SEQ.max(MAX_CENTRES) {
        return Err(unsupported("pct_samples[1]", s2));
    }
    if k1 == 0 || k1 as usize > MAX_NEIGHBOURS || k1 > c.num_pts {
        return Err(unsupported("pct_neighbours[0]", k1));
    }
    if k2 == 0 || k2 as usize > MAX_NEIGHBOURS || k2 > s1 {
        return Err(unsupported("pct_neighbours[1]", k2));
    }
    for (what, p) in [
        ("structure_dropout (f32 bits)", c.structure_dropout),
        ("object_dropout (f32 bits)", c.object_dropout),
        ("encoder_dropout (f32 bits)", c.encoder_dropout),
    ] {
        if !(0.0..1.0).contains(&p) {
            // the rate as found, NaN and sign included: its bit pattern
            return Err(unsupported(what, p.to_bits()));
        }
    }
    if c.vocab_size == 0 || c.vocab_size > MAX_VOCAB {
        return Err(unsupported("vocab_size", c.vocab_size));
    }
    if c.max_objects == 0 || c.max_objects as usize > MAX_OBJECTS {
        return Err(unsupported("max_objects", c.max_objects));
    }
    if c.max_other_objects as usize > MAX_OBJECTS {
        return Err(unsupported("max_other_objects", c.max_other_objects));
    }
    if c.position_rows > MAX_POSITION_ROWS {
        return Err(unsupported("position_rows", c.position_rows));
    }
    match c.kind {
        NetworkKind::Selection => {
            if c.sentence_len as usize != SELECTION_SENTENCE {
                return Err(unsupported("sentence_len", c.sentence_len));
            }
            if c.position_rows < c.max_objects.max(c.sentence_len) {
                return Err(unsupported("position_rows", c.position_rows));
            }
        }
        NetworkKind::Pose => {
            if c.sentence_len as usize != STRUCTURE_SENTENCE {
                return Err(unsupported("sentence_len", c.sentence_len));
            }
            if c.position_rows < c.max_objects.max(c.sentence_len).max(c.max_other_objects) {
                return Err(unsupported("position_rows", c.position_rows));
            }
            let src = c.sentence_len + c.max_objects + c.max_other_objects;
            if src as usize > MAX_SEQ {
                return Err(unsupported("source length", src));
            }
        }
    }
    Ok(())
}
