//! Writes `.sfw` model files (see `runtime/FORMAT.md`): preamble, postcard header records,
//! 64-byte aligned little-endian tensor data in the runtime's canonical order, CRC-32.
//! Linear-layer matrices are stored as f32, f16 or int8 (`crate::quant`); everything else f32.

use std::collections::BTreeMap;

use structformer_runtime::format::{
    DType, FileHeader, NetworkConfig, Shape, TensorEntry, TypeDesc, TypeKind, FORMAT_VERSION,
    MAGIC, PREAMBLE_LEN, TENSOR_ALIGN,
};
use structformer_runtime::limits::MAX_INT8_SCALE;
use structformer_runtime::nets::for_each_tensor_role;
use structformer_runtime::weights::TensorRole;

use crate::quant::{f16_bits, int8_rows, storage, Quant};

/// One network's section: configuration and its tensors by full name (`pose/...`).
#[derive(Debug, Clone)]
pub struct NetworkSection {
    pub config: NetworkConfig,
    /// Full name -> (shape, data).
    pub tensors: BTreeMap<String, (Vec<u32>, Vec<f32>)>,
}

/// The vocabulary stored in the file.
#[derive(Debug, Clone, Default)]
pub struct VocabSection {
    pub comparator_as_mask: bool,
    pub comparators: Vec<String>,
    pub types: Vec<(String, TypeKind)>,
    pub tokens: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("{network:?} network: tensors missing for the runtime layout: {names:?}")]
    Missing {
        network: structformer_runtime::NetworkKind,
        names: Vec<String>,
    },
    #[error("{network:?} network: tensors not part of the runtime layout: {names:?}")]
    Unexpected {
        network: structformer_runtime::NetworkKind,
        names: Vec<String>,
    },
    #[error("{network:?} network: tensor {name} has shape {found:?} / {len} values, runtime expects {expected:?}")]
    Shape {
        network: structformer_runtime::NetworkKind,
        name: String,
        expected: Vec<u32>,
        found: Vec<u32>,
        len: usize,
    },
    #[error("invalid network configuration: {0}")]
    Config(structformer_runtime::LoadError),
    #[error("header encoding failed: {0}")]
    Encode(String),
    #[error("{name}: {msg}")]
    Quantise { name: String, msg: String },
    #[error("written file does not load: {0}")]
    Verify(structformer_runtime::LoadError),
}

fn align_up(v: u64) -> u64 {
    v.div_ceil(TENSOR_ALIGN) * TENSOR_ALIGN
}

struct Planned<'n> {
    name: &'n str,
    shape: Vec<u32>,
    data: &'n [f32],
    role: TensorRole,
}

/// One tensor's stored bytes: the data and, for int8, the row scales.
struct Payload {
    kind: Quant,
    data: Vec<u8>,
    scales: Vec<u8>,
}

fn encode_tensor(p: &Planned<'_>, quant: Quant) -> Result<Payload, WriteError> {
    let kind = storage(quant, p.role, p.name);
    let err = |msg: String| WriteError::Quantise {
        name: p.name.to_string(),
        msg,
    };
    let le = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    // Refused for every storage type: the runtime would refuse the file anyway, and a
    // named tensor and index say more than a failed verification.
    if let Some((i, v)) = p.data.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(err(format!("non-finite weight {v} at element {i}")));
    }
    Ok(match kind {
        Quant::F32 => Payload {
            kind,
            data: le(p.data),
            scales: vec![],
        },
        Quant::F16 => Payload {
            kind,
            data: f16_bits(p.data)
                .map_err(|e| err(e.to_string()))?
                .iter()
                .flat_map(|h| h.to_le_bytes())
                .collect(),
            scales: vec![],
        },
        Quant::Int8 => {
            let cols = p.shape.get(1).copied().unwrap_or(1) as usize;
            let (q, s) = int8_rows(p.data, cols).map_err(|e| err(e.to_string()))?;
            if let Some(big) = s.iter().find(|v| **v > MAX_INT8_SCALE) {
                return Err(err(format!(
                    "int8 row scale {big} exceeds the runtime's limit {MAX_INT8_SCALE} (weights beyond the f16 range)"
                )));
            }
            Payload {
                kind,
                data: q.iter().map(|v| *v as u8).collect(),
                scales: le(&s),
            }
        }
    })
}

/// Builds the file bytes. Tensors are laid out in the runtime's canonical order; every
/// network tensor must be present with the canonical shape and nothing else may be given.
pub fn write_sfw(
    producer: &str,
    networks: &[NetworkSection],
    vocab: &VocabSection,
) -> Result<Vec<u8>, WriteError> {
    write_sfw_quant(producer, networks, vocab, Quant::F32)
}

/// [`write_sfw`] storing every linear-layer matrix as `quant`.
pub fn write_sfw_quant(
    producer: &str,
    networks: &[NetworkSection],
    vocab: &VocabSection,
    quant: Quant,
) -> Result<Vec<u8>, WriteError> {
    let mut plan: Vec<Planned<'_>> = Vec::new();
    for net in networks {
        structformer_runtime::format::validate_config(&net.config).map_err(WriteError::Config)?;
        let kind = net.config.kind;
        let mut missing = Vec::new();
        let mut shape_err = None;
        let mut seen = std::collections::BTreeSet::new();
        for_each_tensor_role(&net.config, &mut |name, shape, role| {
            match net.tensors.get(name) {
                None => missing.push(name.to_string()),
                Some((s, d)) => {
                    let n: usize = shape.iter().map(|&v| v as usize).product();
                    if s.as_slice() != shape || d.len() != n {
                        shape_err.get_or_insert(WriteError::Shape {
                            network: kind,
                            name: name.to_string(),
                            expected: shape.to_vec(),
                            found: s.clone(),
                            len: d.len(),
                        });
                    } else {
                        seen.insert(name.to_string());
                        plan.push(Planned {
                            name: net
                                .tensors
                                .get_key_value(name)
                                .map(|(k, _)| k.as_str())
                                .unwrap_or(""),
                            shape: shape.to_vec(),
                            data: d,
                            role,
                        });
                    }
                }
            }
            Ok(())
        })
        .map_err(WriteError::Config)?;
        if !missing.is_empty() {
            return Err(WriteError::Missing {
                network: kind,
                names: missing,
            });
        }
        if let Some(e) = shape_err {
            return Err(e);
        }
        let unexpected: Vec<String> = net
            .tensors
            .keys()
            .filter(|k| !seen.contains(*k))
            .cloned()
            .collect();
        if !unexpected.is_empty() {
            return Err(WriteError::Unexpected {
                network: kind,
                names: unexpected,
            });
        }
    }

    let payloads = plan
        .iter()
        .map(|p| encode_tensor(p, quant))
        .collect::<Result<Vec<_>, _>>()?;
    let configs: Vec<&NetworkConfig> = networks.iter().map(|n| &n.config).collect();
    let tensors: Vec<(&str, &[u32], Payload)> = plan
        .iter()
        .zip(payloads)
        .map(|(p, pl)| (p.name, p.shape.as_slice(), pl))
        .collect();
    let out = lay_out(producer, &configs, vocab, &tensors)?;
    // Verify with the runtime itself (from a 4-byte aligned copy).
    let aligned = AlignedBytes::from_slice(&out);
    structformer_runtime::Model::load(aligned.as_bytes()).map_err(WriteError::Verify)?;
    Ok(out)
}

/// Lays out a file: preamble, header records, each tensor's payload 64-byte aligned in the
/// given order, CRC. Checks nothing about the tensors (the callers do, or mean not to).
fn lay_out(
    producer: &str,
    configs: &[&NetworkConfig],
    vocab: &VocabSection,
    tensors: &[(&str, &[u32], Payload)],
) -> Result<Vec<u8>, WriteError> {
    // (data offset, scales offset) of every tensor, given where the data region starts
    let place = |data_start: u64| -> Vec<(u64, u64)> {
        let mut off = data_start;
        tensors
            .iter()
            .map(|(_, _, pl)| {
                let d = align_up(off);
                let s = align_up(d + pl.data.len() as u64);
                off = if pl.scales.is_empty() {
                    d + pl.data.len() as u64
                } else {
                    s + pl.scales.len() as u64
                };
                (d, s)
            })
            .collect()
    };
    type Encoded = (Vec<u8>, Vec<(u64, u64)>);
    let encode = |data_start: u64| -> Result<Encoded, WriteError> {
        let enc = |e: postcard::Error| WriteError::Encode(e.to_string());
        let mut h = Vec::new();
        let fh = FileHeader {
            producer,
            comparator_as_mask: vocab.comparator_as_mask,
            n_networks: configs.len() as u32,
            n_comparators: vocab.comparators.len() as u32,
            n_types: vocab.types.len() as u32,
            n_tokens: vocab.tokens.len() as u32,
            n_tensors: tensors.len() as u32,
        };
        h.extend(postcard::to_allocvec(&fh).map_err(enc)?);
        for n in configs {
            h.extend(postcard::to_allocvec(*n).map_err(enc)?);
        }
        for c in &vocab.comparators {
            h.extend(postcard::to_allocvec(&c.as_str()).map_err(enc)?);
        }
        for (name, kind) in &vocab.types {
            h.extend(postcard::to_allocvec(&TypeDesc { name, kind: *kind }).map_err(enc)?);
        }
        for t in &vocab.tokens {
            h.extend(postcard::to_allocvec(&t.as_str()).map_err(enc)?);
        }
        let offsets = place(data_start);
        for (&(name, shape, ref pl), &(off, scales_offset)) in tensors.iter().zip(&offsets) {
            let shape =
                Shape::new(shape).ok_or_else(|| WriteError::Encode(format!("rank of {name}")))?;
            let dtype = match pl.kind {
                Quant::F32 => DType::F32,
                Quant::F16 => DType::F16,
                Quant::Int8 => DType::I8RowScaled { scales_offset },
            };
            let e = TensorEntry {
                name,
                dtype,
                shape,
                offset: off,
                len: pl.data.len() as u64,
            };
            h.extend(postcard::to_allocvec(&e).map_err(enc)?);
        }
        Ok((h, offsets))
    };
    let mut start = align_up(PREAMBLE_LEN as u64);
    let (header, offsets) = loop {
        let (h, offs) = encode(start)?;
        let need = align_up(PREAMBLE_LEN as u64 + h.len() as u64);
        if need == start {
            break (h, offs);
        }
        start = need;
    };
    let end = tensors
        .iter()
        .zip(&offsets)
        .map(|((_, _, pl), &(d, s))| {
            if pl.scales.is_empty() {
                d + pl.data.len() as u64
            } else {
                s + pl.scales.len() as u64
            }
        })
        .max()
        .unwrap_or(start)
        .max(start);
    let mut out = vec![0u8; end as usize];
    out[..8].copy_from_slice(&MAGIC);
    out[8..12].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
    out[12..16].copy_from_slice(&(header.len() as u32).to_le_bytes());
    out[16..24].copy_from_slice(&end.to_le_bytes());
    out[PREAMBLE_LEN..PREAMBLE_LEN + header.len()].copy_from_slice(&header);
    for ((_, _, pl), &(d, s)) in tensors.iter().zip(&offsets) {
        out[d as usize..d as usize + pl.data.len()].copy_from_slice(&pl.data);
        if !pl.scales.is_empty() {
            out[s as usize..s as usize + pl.scales.len()].copy_from_slice(&pl.scales);
        }
    }
    crate::sfw_edit::reseal(&mut out);
    Ok(out)
}

/// Writes f32 `tensors` (name, shape, data) in the given order, with no check against the
/// runtime's layout and no verification: for tests that need files the loader must refuse
/// (missing, misshapen or reordered tensors, no vocabulary). Otherwise use [`write_sfw`].
pub fn write_sfw_unchecked(
    producer: &str,
    configs: &[NetworkConfig],
    vocab: &VocabSection,
    tensors: &[(String, Vec<u32>, Vec<f32>)],
) -> Result<Vec<u8>, WriteError> {
    let configs: Vec<&NetworkConfig> = configs.iter().collect();
    let tensors: Vec<(&str, &[u32], Payload)> = tensors
        .iter()
        .map(|(n, s, d)| {
            let data = d.iter().flat_map(|x| x.to_le_bytes()).collect();
            (
                n.as_str(),
                s.as_slice(),
                Payload {
                    kind: Quant::F32,
                    data,
                    scales: vec![],
                },
            )
        })
        .collect();
    lay_out(producer, &configs, vocab, &tensors)
}

/// A byte buffer with 64-byte alignment (for loading `.sfw` bytes in place), or a chosen
/// offset from it (to test misalignment). The workspace's one aligned-buffer type.
#[derive(Debug, Clone)]
pub struct AlignedBytes {
    words: Vec<[u64; 8]>,
    shift: usize,
    len: usize,
}

impl AlignedBytes {
    pub fn from_slice(b: &[u8]) -> Self {
        Self::with_shift(b, 0)
    }
    /// Places the bytes `shift` bytes after a 64-byte boundary.
    pub fn with_shift(b: &[u8], shift: usize) -> Self {
        let mut a = AlignedBytes {
            words: vec![[0u64; 8]; (b.len() + shift).div_ceil(64)],
            shift,
            len: b.len(),
        };
        bytemuck::cast_slice_mut::<[u64; 8], u8>(&mut a.words)[shift..shift + b.len()]
            .copy_from_slice(b);
        a
    }
    pub fn as_bytes(&self) -> &[u8] {
        &bytemuck::cast_slice::<[u64; 8], u8>(&self.words)[self.shift..self.shift + self.len]
    }
    /// The bytes, to edit in place (a test's corruption, put back after the check).
    pub fn as_bytes_mut(&mut self) -> &mut [u8] {
        &mut bytemuck::cast_slice_mut::<[u64; 8], u8>(&mut self.words)
            [self.shift..self.shift + self.len]
    }
}
