//! Structure-level editing of `.sfw` files, for robustness tests and the fuzzer: decode the
//! header records into owned values, change any field, and write the file back with its
//! tensor data kept (shifted when the header grows) and the CRC recomputed, so that an edit
//! reaches the checks behind the CRC instead of stopping at it.

use structformer_runtime::format::{
    self, DType, FileHeader, NetworkConfig, Shape, TensorEntry, TypeDesc, TypeKind, PREAMBLE_LEN,
    TENSOR_ALIGN,
};

/// One tensor-table record, owned.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    pub name: String,
    pub dtype: DType,
    pub shape: Shape,
    pub offset: u64,
    pub len: u64,
}

/// Every header record of a file, owned, plus the bytes after the header.
#[derive(Debug, Clone)]
pub struct SfwParts {
    pub producer: String,
    pub comparator_as_mask: bool,
    pub networks: Vec<NetworkConfig>,
    pub comparators: Vec<String>,
    pub types: Vec<(String, TypeKind)>,
    pub tokens: Vec<String>,
    pub tensors: Vec<Entry>,
    /// `file[data_start..]`: padding and tensor data, offsets absolute in the file.
    pub data: Vec<u8>,
    pub data_start: u64,
}

impl SfwParts {
    /// Decodes a file that passes the runtime's header parse (CRC included).
    pub fn parse(bytes: &[u8]) -> Result<Self, structformer_runtime::LoadError> {
        let h = format::parse(bytes)?;
        let header_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap_or([0; 4])) as u64;
        let data_start = (PREAMBLE_LEN as u64 + header_len).div_ceil(TENSOR_ALIGN) * TENSOR_ALIGN;
        let data_start = data_start.min(h.bytes.len() as u64);
        Ok(SfwParts {
            producer: h.file.producer.to_string(),
            comparator_as_mask: h.file.comparator_as_mask,
            networks: h.networks.iter().flatten().copied().collect(),
            comparators: h.comparators().map(str::to_string).collect(),
            types: h.types().map(|t| (t.name.to_string(), t.kind)).collect(),
            tokens: h.tokens().map(str::to_string).collect(),
            tensors: h
                .tensors()
                .map(|t| Entry {
                    name: t.name.to_string(),
                    dtype: t.dtype,
                    shape: t.shape,
                    offset: t.offset,
                    len: t.len,
                })
                .collect(),
            data: h.bytes[data_start as usize..].to_vec(),
            data_start,
        })
    }

    /// Encodes the header records as they stand (counts from the vectors).
    fn header(&self, shift: u64) -> Vec<u8> {
        let mut h = Vec::new();
        let mut put = |r: Result<Vec<u8>, postcard::Error>| h.extend(r.unwrap_or_default());
        put(postcard::to_allocvec(&FileHeader {
            producer: &self.producer,
            comparator_as_mask: self.comparator_as_mask,
            n_networks: self.networks.len() as u32,
            n_comparators: self.comparators.len() as u32,
            n_types: self.types.len() as u32,
            n_tokens: self.tokens.len() as u32,
            n_tensors: self.tensors.len() as u32,
        }));
        for n in &self.networks {
            put(postcard::to_allocvec(n));
        }
        for c in &self.comparators {
            put(postcard::to_allocvec(&c.as_str()));
        }
        for (name, kind) in &self.types {
            put(postcard::to_allocvec(&TypeDesc { name, kind: *kind }));
        }
        for t in &self.tokens {
            put(postcard::to_allocvec(&t.as_str()));
        }
        for e in &self.tensors {
            let dtype = match e.dtype {
                DType::I8RowScaled { scales_offset } => DType::I8RowScaled {
                    scales_offset: scales_offset.wrapping_add(shift),
                },
                d => d,
            };
            put(postcard::to_allocvec(&TensorEntry {
                name: &e.name,
                dtype,
                shape: e.shape,
                offset: e.offset.wrapping_add(shift),
                len: e.len,
            }));
        }
        h
    }

    /// The file bytes: preamble, header, data (moved down by a multiple of 64 bytes, with
    /// every offset adjusted, when the header no longer fits before it), fresh CRC.
    pub fn build(&self) -> Vec<u8> {
        self.build_with(&self.data)
    }

    /// [`SfwParts::build`] with `data` in place of `self.data` (edit a header without
    /// copying the tensor data first).
    pub fn build_with(&self, data: &[u8]) -> Vec<u8> {
        let mut shift = 0u64;
        let header = loop {
            let h = self.header(shift);
            let end = PREAMBLE_LEN as u64 + h.len() as u64;
            if end <= self.data_start + shift {
                break h;
            }
            shift = (end - self.data_start).div_ceil(TENSOR_ALIGN) * TENSOR_ALIGN;
        };
        let start = (self.data_start + shift) as usize;
        let mut out = vec![0u8; start + data.len()];
        out[..8].copy_from_slice(&format::MAGIC);
        out[8..12].copy_from_slice(&format::FORMAT_VERSION.to_le_bytes());
        out[12..16].copy_from_slice(&(header.len() as u32).to_le_bytes());
        let file_len = out.len() as u64;
        out[16..24].copy_from_slice(&file_len.to_le_bytes());
        out[PREAMBLE_LEN..PREAMBLE_LEN + header.len()].copy_from_slice(&header);
        out[start..].copy_from_slice(data);
        reseal(&mut out);
        out
    }

    /// Index into `data` of absolute file offset `offset`, if it lies in the data region.
    pub fn data_index(&self, offset: u64) -> Option<usize> {
        offset
            .checked_sub(self.data_start)
            .map(|i| i as usize)
            .filter(|&i| i < self.data.len())
    }
}

/// Recomputes the CRC-32 of `b` after an edit, over what the loader checks: bytes
/// `PREAMBLE_LEN..file_len` (the preamble's length field, clamped to the buffer). A no-op
/// on a buffer shorter than the preamble. The one `reseal` of the workspace: the root
/// package's tests, the fuzzer and the runtime's tests use it.
pub fn reseal(b: &mut [u8]) {
    let Some(len) = b
        .get(16..24)
        .and_then(|f| f.try_into().ok())
        .map(u64::from_le_bytes)
    else {
        return;
    };
    let end = usize::try_from(len).unwrap_or(usize::MAX).min(b.len());
    let crc = structformer_runtime::crc32::crc32(b.get(PREAMBLE_LEN..end).unwrap_or(&[]));
    b[24..28].copy_from_slice(&crc.to_le_bytes());
}
