//! Weight quantisation for `.sfw` files (FORMAT.md, "Quantised weights").
//!
//! Only linear-layer matrices (`TensorRole::Weight`) are quantised; embeddings, norms and
//! biases stay f32: they are a small share of the bytes and feed every token directly.
//! * f16: round-to-nearest-even through `half`; a finite weight beyond the f16 range is an
//!   error rather than a silent infinity.
//! * int8: symmetric, one f32 scale per output row, `scale = max|w_row| / 127`,
//!   `q = round(w / scale)` in [-127, 127]. Per-row scales also absorb the BatchNorm folds,
//!   which scale whole rows. Per-block scales were measured and not worth their bytes
//!   (`docs/quantization.md`); [`int8_blocks`] remains for that measurement. Every matrix
//!   of an int8 file is int8 and computes with int8 activations, except those
//!   [`f16_in_int8_file`] names, which stay f16 with f32 activations.
//!
//! The runtime converts f16 exactly as `half` does, so an f16 file gives the same bits as an
//! f32 file holding the converted weights ([`fake_quantize`]); int8 rows are scaled once per
//! dot product, so an int8 file matches [`dequant_int8`]'s weights to rounding.

use structformer_runtime::nets::for_each_tensor_role;
use structformer_runtime::weights::TensorRole;

use crate::sfw_writer::NetworkSection;

/// Why a tensor cannot be stored under a scheme.
#[derive(Debug, thiserror::Error)]
pub enum QuantError {
    #[error("weight {0} is outside the f16 range")]
    OutsideF16(f32),
    #[error("int8: {len} values do not split into rows of {cols} / blocks of {block}")]
    Shape {
        len: usize,
        cols: usize,
        block: usize,
    },
    #[error("int8: non-finite weight {0}")]
    NonFinite(f32),
    #[error("{0} missing")]
    Missing(String),
    #[error("{0}")]
    Layout(String),
}

/// Weight type of a converted file.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Quant {
    #[default]
    F32,
    F16,
    Int8,
}

/// How a tensor is stored in a file of weight type `quant` ([`storage`]).
pub fn storage(quant: Quant, role: TensorRole, name: &str) -> Quant {
    match (role, quant) {
        (TensorRole::F32Only, _) => Quant::F32,
        (TensorRole::Weight, Quant::Int8) if f16_in_int8_file(name) => Quant::F16,
        (TensorRole::Weight, q) => q,
    }
}

/// The matrices an int8 file keeps in f16 (computed with f32 activations), measured on the
/// trained default's real scenes (docs/quantization.md, "Int8: where it computes in int8"):
/// the selection network's encoder stages before its last pooling, that is its grouping
/// convs and its attention stack `pt_last` (with them in int8 the logits moved by up to
/// 0.100, against 0.039 with them in f16: their features are max-pooled, so their rounding
/// does not average out), and both encoders' first conv (raw coordinates in). Everything
/// else, the selection encoder's `conv_fuse` (two thirds of its multiply-accumulates) and
/// its linear layers among it, is int8 and computes in int8.
pub fn f16_in_int8_file(name: &str) -> bool {
    let sel = |part: &str| name.contains(&format!("selection/object_encoder.{part}"));
    sel("gather_local_") || sel("pt_last.") || name.ends_with("/object_encoder.conv1.weight")
}

/// A quantisation scheme for measurements ([`fake_quantize`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheme {
    F16,
    /// One scale per output row (what `--quant int8` writes).
    Int8Rows,
    /// One scale per `block` consecutive elements of a row (measurement only).
    Int8Blocks(usize),
}

/// f32 -> f16 bit patterns (round to nearest even).
pub fn f16_bits(data: &[f32]) -> Result<Vec<u16>, QuantError> {
    data.iter()
        .map(|&v| {
            let h = half::f16::from_f32(v);
            if v.is_finite() && !h.is_finite() {
                Err(QuantError::OutsideF16(v))
            } else {
                Ok(h.to_bits())
            }
        })
        .collect()
}

/// Symmetric int8 with one scale per `block` elements (`block` divides `cols`; `block ==
/// cols` is per row). Returns `(q, scales)`, scales in row-major block order.
pub fn int8_blocks(
    data: &[f32],
    cols: usize,
    block: usize,
) -> Result<(Vec<i8>, Vec<f32>), QuantError> {
    if cols == 0 || block == 0 || !cols.is_multiple_of(block) || !data.len().is_multiple_of(cols) {
        return Err(QuantError::Shape {
            len: data.len(),
            cols,
            block,
        });
    }
    if let Some(v) = data.iter().find(|v| !v.is_finite()) {
        return Err(QuantError::NonFinite(*v));
    }
    let mut q = Vec::with_capacity(data.len());
    let mut scales = Vec::with_capacity(data.len() / block);
    for blk in data.chunks_exact(block) {
        let m = blk.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let s = m / 127.0;
        scales.push(s);
        for &v in blk {
            let r = if s > 0.0 {
                (v as f64 / s as f64).round_ties_even().clamp(-127.0, 127.0)
            } else {
                0.0
            };
            q.push(r as i8);
        }
    }
    Ok((q, scales))
}

/// [`int8_blocks`] with one scale per row.
pub fn int8_rows(data: &[f32], cols: usize) -> Result<(Vec<i8>, Vec<f32>), QuantError> {
    int8_blocks(data, cols, cols)
}

/// `q * scale` in f32, as the runtime's kernels compute it.
pub fn dequant_int8(q: &[i8], scales: &[f32], block: usize) -> Vec<f32> {
    q.iter()
        .enumerate()
        .map(|(i, &v)| v as f32 * scales[i / block])
        .collect()
}

/// One `[rows][cols]` matrix quantised under `scheme` and dequantised again (as the runtime
/// sees it).
pub fn fake_quant_tensor(
    data: &[f32],
    cols: usize,
    scheme: Scheme,
) -> Result<Vec<f32>, QuantError> {
    Ok(match scheme {
        Scheme::F16 => f16_bits(data)?
            .into_iter()
            .map(|h| half::f16::from_bits(h).to_f32())
            .collect(),
        Scheme::Int8Rows => {
            let (q, s) = int8_rows(data, cols)?;
            dequant_int8(&q, &s, cols)
        }
        Scheme::Int8Blocks(b) => {
            // rows whose width the block does not divide fall back to one scale per row
            let b = if cols.is_multiple_of(b) { b } else { cols };
            let (q, s) = int8_blocks(data, cols, b)?;
            dequant_int8(&q, &s, b)
        }
    })
}

/// Replaces every tensor of `sections` by its dequantised value as a `quant` file stores it
/// (an f32 file the runtime must run to the same bits as the `quant` file).
pub fn fake_quantize(sections: &mut [NetworkSection], quant: Quant) -> Result<(), QuantError> {
    fake_quantize_with(sections, &|name, role| match storage(quant, role, name) {
        Quant::F32 => None,
        Quant::F16 => Some(Scheme::F16),
        Quant::Int8 => Some(Scheme::Int8Rows),
    })
}

/// [`fake_quantize`] with any scheme per tensor (`None`: keep f32). For measurements.
pub fn fake_quantize_with(
    sections: &mut [NetworkSection],
    pick: &dyn Fn(&str, TensorRole) -> Option<Scheme>,
) -> Result<(), QuantError> {
    for sec in sections.iter_mut() {
        let mut todo = Vec::new();
        for_each_tensor_role(&sec.config, &mut |name, shape, role| {
            if let Some(s) = pick(name, role) {
                todo.push((
                    name.to_string(),
                    shape.get(1).copied().unwrap_or(1) as usize,
                    s,
                ));
            }
            Ok(())
        })
        .map_err(|e| QuantError::Layout(e.to_string()))?;
        for (name, cols, scheme) in todo {
            let (_, data) = sec
                .tensors
                .get_mut(&name)
                .ok_or_else(|| QuantError::Missing(name.clone()))?;
            *data = fake_quant_tensor(data, cols, scheme)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn int8_rows_round_trip_within_half_a_step() {
        let w: Vec<f32> = (0..64)
            .map(|i| ((i * 37 % 23) as f32 - 11.0) * 0.013)
            .collect();
        let (q, s) = int8_rows(&w, 16).unwrap();
        assert_eq!(s.len(), 4);
        let d = dequant_int8(&q, &s, 16);
        for (i, (a, b)) in w.iter().zip(&d).enumerate() {
            assert!((a - b).abs() <= s[i / 16] * 0.5 + 1e-7, "{a} {b}");
        }
        // the row maximum is exact up to the scale's rounding, zero rows stay zero
        let (q, s) = int8_rows(&[0.0; 8], 8).unwrap();
        assert!(q.iter().all(|&v| v == 0) && s == [0.0]);
    }

    #[test]
    fn bad_values_are_errors() {
        assert!(f16_bits(&[1e6]).is_err());
        assert!(int8_rows(&[f32::NAN, 1.0], 2).is_err());
        assert!(int8_blocks(&[1.0; 6], 3, 2).is_err());
    }
}
