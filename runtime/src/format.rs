//! The `.sfw` model file: fixed preamble, postcard-encoded header records, 64-byte aligned
//! little-endian tensor data, CRC-32. See `runtime/FORMAT.md` for the byte-level description.
//!
//! Everything here decodes without allocation: the header is a sequence of postcard records
//! read one at a time with `postcard::take_from_bytes`, strings are borrowed from the file.

use serde::{Deserialize, Serialize};

use crate::crc32::crc32;
use crate::error::LoadError;
use crate::limits::MAX_TENSORS;

/// First 8 bytes of every model file.
pub const MAGIC: [u8; 8] = *b"SFWMODEL";
/// The format version this runtime reads and `weights-tool` writes.
pub const FORMAT_VERSION: u32 = 1;
/// Bytes of the fixed preamble before the header records.
pub const PREAMBLE_LEN: usize = 32;
/// Every tensor's data starts at a multiple of this (absolute file offset).
pub const TENSOR_ALIGN: u64 = 64;

pub use crate::network_kind::NetworkKind;

mod validate;
pub use validate::validate_config;

/// First header record.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct FileHeader<'a> {
    /// Free text naming the producer (e.g. `weights-tool 0.1.0`).
    #[serde(borrow)]
    pub producer: &'a str,
    /// Tokenizer compatibility: `true` reproduces the original quirk that maps every
    /// comparator to `type:MASK`; `false` emits explicit `type:<comparator>` tokens.
    pub comparator_as_mask: bool,
    /// Number of `NetworkConfig` records that follow (1 or 2).
    pub n_networks: u32,
    /// Number of comparator strings (vocabulary).
    pub n_comparators: u32,
    /// Number of `TypeDesc` records (vocabulary).
    pub n_types: u32,
    /// Number of token strings; token id = index.
    pub n_tokens: u32,
    /// Number of `TensorEntry` records.
    pub n_tensors: u32,
}

/// Per-network configuration record.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct NetworkConfig {
    pub kind: NetworkKind,
    /// `encoder_num_layers` (encoder and, for the pose network, decoder).
    pub num_layers: u32,
    /// `num_attention_heads` (8 in the original).
    pub num_heads: u32,
    /// Transformer width (256; fixed by the architecture: 240 + 8 + 8).
    pub d_model: u32,
    /// Feed-forward width, `encoder_hidden_dim` (32 selection / 512 pose in the original).
    pub ff_dim: u32,
    /// `encoder_dropout` (informational: the transformer's dropout is off at inference).
    pub encoder_dropout: f32,
    /// `structure_dropout` (pose network; 0 for selection).
    pub structure_dropout: f32,
    /// `object_dropout` (pose network; 0 for selection).
    pub object_dropout: f32,
    /// Points per object (`num_pts`); inputs must have exactly this many.
    pub num_pts: u32,
    /// Whether the object encoder takes `[xyz, rgb]` (6 channels) or `xyz` only (3).
    pub use_rgb: bool,
    /// FPS sample counts of the two grouping stages (128, 32).
    pub pct_samples: [u32; 2],
    /// kNN neighbourhood sizes of the two grouping stages (32, 16).
    pub pct_neighbours: [u32; 2],
    /// Selection: `max_num_all_objects` (11). Pose: `max_num_objects` (query objects, 7).
    pub max_objects: u32,
    /// Pose: `max_num_other_objects` (5). Selection: 0.
    pub max_other_objects: u32,
    /// Sentence length in tokens: 9 (selection) or 5 (pose).
    pub sentence_len: u32,
    /// Rows of `word_embeddings`.
    pub vocab_size: u32,
    /// Rows of `position_embeddings` (11 selection / 7 pose in the original).
    pub position_rows: u32,
}

impl NetworkConfig {
    /// Input channels of the object encoder's first conv.
    pub fn in_channels(&self) -> usize {
        if self.use_rgb {
            6
        } else {
            3
        }
    }
}

/// Kind of a vocabulary type.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub enum TypeKind {
    /// Values are the `type:value` tokens of the token list.
    Discrete,
    /// A continuous type binned into `bins` tokens `type:0 .. type:(bins-1)` over `[min, max]`.
    Continuous { min: f64, max: f64, bins: u32 },
}

/// One vocabulary type (file key order).
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct TypeDesc<'a> {
    #[serde(borrow)]
    pub name: &'a str,
    pub kind: TypeKind,
}

/// Element type of a tensor. Embeddings, norms and biases are always `F32`; a linear
/// layer's `[out][in]` matrix may be any of the three (FORMAT.md, "Quantised weights").
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    /// Little-endian IEEE f32.
    F32,
    /// Little-endian IEEE binary16 (`len` = elements * 2).
    F16,
    /// Symmetric signed 8-bit, `w[r][c] = q[r][c] as f32 * scale[r]`, with one f32 scale per
    /// row (`dims[0]` rows; rank 2) stored at `scales_offset` (`len` = elements).
    I8RowScaled { scales_offset: u64 },
}

impl DType {
    /// Bytes per stored element.
    pub fn elem_bytes(&self) -> u64 {
        match self {
            DType::F32 => 4,
            DType::F16 => 2,
            DType::I8RowScaled { .. } => 1,
        }
    }
}

/// Tensor shape: `rank` used entries of `dims`, rest zero.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    pub rank: u8,
    pub dims: [u32; 4],
}

impl Shape {
    pub fn new(dims: &[u32]) -> Option<Shape> {
        if dims.len() > 4 {
            return None;
        }
        let mut d = [0u32; 4];
        for (a, b) in d.iter_mut().zip(dims.iter()) {
            *a = *b;
        }
        Some(Shape {
            rank: dims.len() as u8,
            dims: d,
        })
    }
    /// Number of elements (checked).
    pub fn elements(&self) -> Option<u64> {
        let r = (self.rank as usize).min(4);
        let mut n: u64 = 1;
        for &d in self.dims.get(..r)? {
            n = n.checked_mul(d as u64)?;
        }
        Some(n)
    }
}

/// One tensor-table record.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct TensorEntry<'a> {
    /// Full name including the network prefix, e.g. `pose/encoder.decoder.norm.weight`.
    #[serde(borrow)]
    pub name: &'a str,
    pub dtype: DType,
    pub shape: Shape,
    /// Absolute byte offset in the file; multiple of [`TENSOR_ALIGN`].
    pub offset: u64,
    /// Byte length of the data (`elements * 4` for `F32`).
    pub len: u64,
}

/// Iterator over `n` consecutive postcard records of type `T`.
#[derive(Clone, Copy)]
pub struct Records<'a, T> {
    rest: &'a [u8],
    left: u32,
    _t: core::marker::PhantomData<T>,
}

impl<T> core::fmt::Debug for Records<'_, T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Records").field("left", &self.left).finish()
    }
}

impl<'a, T: Deserialize<'a>> Records<'a, T> {
    fn new(rest: &'a [u8], n: u32) -> Self {
        Records {
            rest,
            left: n,
            _t: core::marker::PhantomData,
        }
    }
    /// Skips all records, returning the bytes after them (validating that they decode).
    fn skip_all(mut self) -> Result<&'a [u8], LoadError> {
        while self.left > 0 {
            let (_, rest) =
                postcard::take_from_bytes::<T>(self.rest).map_err(|_| LoadError::HeaderDecode)?;
            self.rest = rest;
            self.left -= 1;
        }
        Ok(self.rest)
    }
}

impl<'a, T: Deserialize<'a>> Iterator for Records<'a, T> {
    type Item = T;
    fn next(&mut self) -> Option<T> {
        if self.left == 0 {
            return None;
        }
        match postcard::take_from_bytes::<T>(self.rest) {
            Ok((v, rest)) => {
                self.rest = rest;
                self.left -= 1;
                Some(v)
            }
            Err(_) => {
                self.left = 0;
                None
            }
        }
    }
}

/// A parsed, checked header; borrows the file bytes.
#[derive(Clone, Copy)]
pub struct Header<'a> {
    pub file: FileHeader<'a>,
    pub networks: [Option<NetworkConfig>; 2],
    comparators: &'a [u8],
    types: &'a [u8],
    tokens: &'a [u8],
    tensors: &'a [u8],
    /// The whole file (`file_len` bytes).
    pub bytes: &'a [u8],
}

impl core::fmt::Debug for Header<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Header")
            .field("file", &self.file)
            .field("networks", &self.networks)
            .field("len", &self.bytes.len())
            .finish()
    }
}

impl<'a> Header<'a> {
    pub fn comparators(&self) -> Records<'a, &'a str> {
        Records::new(self.comparators, self.file.n_comparators)
    }
    pub fn types(&self) -> Records<'a, TypeDesc<'a>> {
        Records::new(self.types, self.file.n_types)
    }
    pub fn tokens(&self) -> Records<'a, &'a str> {
        Records::new(self.tokens, self.file.n_tokens)
    }
    pub fn tensors(&self) -> Records<'a, TensorEntry<'a>> {
        Records::new(self.tensors, self.file.n_tensors)
    }
    pub fn network(&self, kind: NetworkKind) -> Option<&NetworkConfig> {
        self.networks.iter().flatten().find(|n| n.kind == kind)
    }
}

fn u32_at(b: &[u8], at: usize) -> Result<u32, LoadError> {
    let s = b.get(at..at + 4).ok_or(LoadError::Truncated {
        needed: (at + 4) as u64,
        given: b.len() as u64,
    })?;
    let mut a = [0u8; 4];
    a.copy_from_slice(s);
    Ok(u32::from_le_bytes(a))
}

fn u64_at(b: &[u8], at: usize) -> Result<u64, LoadError> {
    let s = b.get(at..at + 8).ok_or(LoadError::Truncated {
        needed: (at + 8) as u64,
        given: b.len() as u64,
    })?;
    let mut a = [0u8; 8];
    a.copy_from_slice(s);
    Ok(u64::from_le_bytes(a))
}

/// Parses the preamble, checks magic, version, length and CRC, and decodes the header records.
/// Tensor entries are checked for bounds, alignment and dtype; network configurations are
/// checked by the model loader.
pub fn parse(bytes: &[u8]) -> Result<Header<'_>, LoadError> {
    if bytes.len() < 8 || bytes.get(..8) != Some(&MAGIC[..]) {
        return Err(LoadError::BadMagic);
    }
    if bytes.len() < PREAMBLE_LEN {
        return Err(LoadError::Truncated {
            needed: PREAMBLE_LEN as u64,
            given: bytes.len() as u64,
        });
    }
    let version = u32_at(bytes, 8)?;
    if version != FORMAT_VERSION {
        return Err(LoadError::UnsupportedVersion {
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let header_len = u32_at(bytes, 12)? as u64;
    let file_len = u64_at(bytes, 16)?;
    let stored_crc = u32_at(bytes, 24)?;
    if u32_at(bytes, 28)? != 0 {
        return Err(LoadError::HeaderDecode); // reserved field must be zero
    }
    if file_len > bytes.len() as u64 {
        return Err(LoadError::Truncated {
            needed: file_len,
            given: bytes.len() as u64,
        });
    }
    let file_len_us = usize::try_from(file_len).map_err(|_| LoadError::SizeOverflow)?;
    let header_end = (PREAMBLE_LEN as u64)
        .checked_add(header_len)
        .ok_or(LoadError::SizeOverflow)?;
    if header_end > file_len {
        return Err(LoadError::Truncated {
            needed: header_end,
            given: file_len,
        });
    }
    // file_len <= bytes.len() and PREAMBLE_LEN <= header_end <= file_len were checked above
    let truncated = LoadError::Truncated {
        needed: header_end,
        given: bytes.len() as u64,
    };
    let file = bytes.get(..file_len_us).ok_or(truncated)?;
    let covered = file.get(PREAMBLE_LEN..).ok_or(truncated)?;
    let computed = crc32(covered);
    if computed != stored_crc {
        return Err(LoadError::CrcMismatch {
            stored: stored_crc,
            computed,
        });
    }
    let hdr = file
        .get(PREAMBLE_LEN..header_end as usize)
        .ok_or(truncated)?;

    let (fh, mut rest) =
        postcard::take_from_bytes::<FileHeader<'_>>(hdr).map_err(|_| LoadError::HeaderDecode)?;
    if fh.n_networks == 0 || fh.n_networks > 2 {
        return Err(LoadError::UnsupportedConfig {
            what: "network count",
            value: fh.n_networks as u64,
        });
    }
    let mut networks = [None, None];
    for slot in networks.iter_mut().take(fh.n_networks as usize) {
        let (cfg, r) = postcard::take_from_bytes::<NetworkConfig>(rest)
            .map_err(|_| LoadError::HeaderDecode)?;
        *slot = Some(cfg);
        rest = r;
    }
    if let [Some(a), Some(b)] = &networks {
        if a.kind == b.kind {
            return Err(LoadError::DuplicateNetwork);
        }
    }
    let comparators = rest;
    rest = Records::<&str>::new(rest, fh.n_comparators).skip_all()?;
    let types = rest;
    rest = Records::<TypeDesc<'_>>::new(rest, fh.n_types).skip_all()?;
    let tokens = rest;
    rest = Records::<&str>::new(rest, fh.n_tokens).skip_all()?;
    let tensors = rest;
    let after = Records::<TensorEntry<'_>>::new(rest, fh.n_tensors).skip_all()?;
    if !after.is_empty() {
        return Err(LoadError::HeaderDecode);
    }
    let header = Header {
        file: fh,
        networks,
        comparators,
        types,
        tokens,
        tensors,
        bytes: file,
    };
    if fh.n_tensors > MAX_TENSORS {
        return Err(LoadError::UnsupportedConfig {
            what: "n_tensors",
            value: fh.n_tensors as u64,
        });
    }
    // Tensor bytes follow the header in table order without overlap: one linear pass
    // proves that no two tensors (or int8 scales) share bytes and none aliases the header.
    let mut free_from = header_end;
    for t in header.tensors() {
        check_entry(&t, file_len)?;
        if t.offset < free_from {
            return Err(LoadError::TensorOverlap { offset: t.offset });
        }
        free_from = t.offset + t.len; // no overflow: check_entry bounded it by file_len
        if let DType::I8RowScaled { scales_offset } = t.dtype {
            if scales_offset < free_from {
                return Err(LoadError::TensorOverlap {
                    offset: scales_offset,
                });
            }
            free_from = scales_offset + (t.shape.dims[0] as u64) * 4;
        }
    }
    for t in header.types() {
        if let TypeKind::Continuous { min, max, bins } = t.kind {
            if !(min.is_finite() && max.is_finite() && finite_gt(max, min) && bins > 0) {
                return Err(LoadError::UnsupportedConfig {
                    what: "continuous vocabulary type range",
                    value: bins as u64,
                });
            }
        }
    }
    Ok(header)
}

fn check_entry(t: &TensorEntry<'_>, file_len: u64) -> Result<(), LoadError> {
    if t.shape.rank > 4 {
        return Err(LoadError::HeaderDecode);
    }
    let oob = LoadError::TensorOutOfBounds {
        offset: t.offset,
        len: t.len,
        file_len,
    };
    let elems = t.shape.elements().ok_or(oob)?;
    if elems.checked_mul(t.dtype.elem_bytes()) != Some(t.len) {
        return Err(oob);
    }
    let end = t.offset.checked_add(t.len).ok_or(oob)?;
    if end > file_len {
        return Err(oob);
    }
    if !t.offset.is_multiple_of(TENSOR_ALIGN) {
        return Err(LoadError::Misaligned { offset: t.offset });
    }
    if let DType::I8RowScaled { scales_offset } = t.dtype {
        if t.shape.rank != 2 {
            return Err(LoadError::UnsupportedDtype);
        }
        let len = (t.shape.dims[0] as u64) * 4;
        let oob = LoadError::TensorOutOfBounds {
            offset: scales_offset,
            len,
            file_len,
        };
        let end = scales_offset.checked_add(len).ok_or(oob)?;
        if end > file_len {
            return Err(oob);
        }
        if scales_offset % TENSOR_ALIGN != 0 {
            return Err(LoadError::Misaligned {
                offset: scales_offset,
            });
        }
    }
    Ok(())
}

/// `a > b` for finite (non-NaN) `a` and `b`, on their bits: integer instructions only, so
/// loading a model calls no soft-double helper on a single-precision FPU (Cortex-M4F/M7).
fn finite_gt(a: f64, b: f64) -> bool {
    // sign-magnitude to two's complement: order-preserving, and -0.0 equals +0.0 as in `>`
    let key = |x: f64| {
        let bits = x.to_bits() as i64;
        if bits < 0 {
            -(bits & i64::MAX)
        } else {
            bits
        }
    };
    key(a) > key(b)
}

/// Views `len` bytes at `offset` of `bytes` as f32 values, in place.
/// Fails with `Misaligned` when the address is not 4-byte aligned (the runtime never copies).
pub(crate) fn f32_view(bytes: &[u8], offset: u64, len: u64) -> Result<&[f32], LoadError> {
    let sub = sub_aligned::<f32>(bytes, offset, len)?;
    // alignment and length were checked by `sub_aligned`
    bytemuck::try_cast_slice(sub).map_err(|_| LoadError::Misaligned { offset })
}

/// Bytes `offset..offset + len` of `bytes`, aligned for `T` (the runtime never copies).
fn sub_aligned<T>(bytes: &[u8], offset: u64, len: u64) -> Result<&[u8], LoadError> {
    if cfg!(target_endian = "big") {
        return Err(LoadError::UnsupportedPlatform);
    }
    let oob = LoadError::TensorOutOfBounds {
        offset,
        len,
        file_len: bytes.len() as u64,
    };
    let start = usize::try_from(offset).map_err(|_| oob)?;
    let n = usize::try_from(len).map_err(|_| oob)?;
    let end = start.checked_add(n).ok_or(oob)?;
    let sub = bytes.get(start..end).ok_or(oob)?;
    if n % size_of::<T>() != 0 {
        return Err(oob);
    }
    if !(sub.as_ptr() as usize).is_multiple_of(align_of::<T>()) {
        return Err(LoadError::Misaligned { offset });
    }
    Ok(sub)
}

/// Views `len` bytes at `offset` as binary16 bit patterns, in place.
pub(crate) fn u16_view(bytes: &[u8], offset: u64, len: u64) -> Result<&[u16], LoadError> {
    let sub = sub_aligned::<u16>(bytes, offset, len)?;
    // alignment and length were checked by `sub_aligned`
    bytemuck::try_cast_slice(sub).map_err(|_| LoadError::Misaligned { offset })
}

/// Views `len` bytes at `offset` as i8 values, in place.
pub(crate) fn i8_view(bytes: &[u8], offset: u64, len: u64) -> Result<&[i8], LoadError> {
    let sub = sub_aligned::<i8>(bytes, offset, len)?;
    // alignment and length were checked by `sub_aligned`
    bytemuck::try_cast_slice(sub).map_err(|_| LoadError::Misaligned { offset })
}

#[cfg(test)]
mod tests {
    #[test]
    fn finite_gt_is_greater_than_on_finite_values() {
        let v = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            -0.5,
            f64::MIN,
            f64::MAX,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            5e-324,
            -5e-324,
            3.25,
            1e300,
            -1e-300,
        ];
        for a in v {
            for b in v {
                assert_eq!(super::finite_gt(a, b), a > b, "{a} > {b}");
            }
        }
    }
}
