//! Reader for PyTorch zip-format `torch.save` checkpoints (`model.tar`, contract §1).
//!
//! Only the model state dict is materialised. Everything else in the pickle
//! (optimizer moments, scheduler state) is parsed into inert values and dropped;
//! its storages are never read, so they cost neither time nor memory.

mod pickle;
mod zip;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use pickle::{StorageDtype, TensorRef, Unpickled, Value};

#[derive(Debug, Clone, PartialEq)]
pub enum TensorData {
    F32(Vec<f32>),
    I64(Vec<i64>),
}

impl TensorData {
    pub fn len(&self) -> usize {
        match self {
            TensorData::F32(v) => v.len(),
            TensorData::I64(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A contiguous, row-major tensor. Float storages of any width arrive as f32
/// (f64 is rounded), integer and bool storages as i64.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: TensorData,
}

impl Tensor {
    pub fn numel(&self) -> usize {
        self.data.len()
    }
}

pub type StateDict = BTreeMap<String, Tensor>;

#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// `None` when the file is a bare state dict or `epoch` is not an integer.
    pub epoch: Option<i64>,
    pub state_dict: StateDict,
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("this is a legacy (pre-1.6, non-zip) torch.save file; re-save it with torch >= 1.6")]
    LegacyFormat,
    #[error("malformed zip archive: {0}")]
    Zip(String),
    #[error("zip entry {entry:?} is compressed (method {method}); torch.save writes stored entries only")]
    Compressed { entry: String, method: u16 },
    #[error("CRC mismatch in zip entry {0:?} (file corrupted)")]
    Crc(String),
    #[error("zip entry {0:?} is missing")]
    MissingEntry(String),
    #[error("archive has no */data.pkl: not a torch.save checkpoint")]
    NoPickle,
    #[error("archive has several */data.pkl entries: {0:?}")]
    AmbiguousPickle(Vec<String>),
    #[error("unsupported byte order {0:?}")]
    ByteOrder(String),
    #[error("malformed pickle at byte {offset}: {msg}")]
    Pickle { offset: usize, msg: String },
    #[error("pickle at byte {offset} needs more than its memory budget of {limit} bytes (values, containers, memo, strings, dict keys hashed)")]
    PickleBudget { offset: usize, limit: u64 },
    #[error("unsupported pickle opcode 0x{opcode:02x} at byte {offset}")]
    UnsupportedOpcode { opcode: u8, offset: usize },
    #[error("pickle references forbidden global {module}.{name}")]
    ForbiddenGlobal { module: String, name: String },
    #[error("unexpected checkpoint layout: {0}")]
    Layout(String),
    #[error("tensor {name:?}: {msg}")]
    Tensor { name: String, msg: String },
    #[error("tensors reference more data than the file can hold ({0} elements)")]
    TooLarge(u64),
}

pub fn read_checkpoint(path: &Path) -> Result<Checkpoint, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.display().to_string(),
        source,
    })?;
    read_checkpoint_bytes(&bytes)
}

pub fn read_checkpoint_bytes(bytes: &[u8]) -> Result<Checkpoint, CheckpointError> {
    if bytes.first() == Some(&0x80) {
        // Legacy files start with a bare pickle (the magic number) instead of "PK".
        return Err(CheckpointError::LegacyFormat);
    }
    let archive = zip::Archive::open(bytes)?;
    let prefix = pickle_prefix(&archive)?;
    let big_endian = byte_order(&archive, &prefix)?;
    let up = pickle::unpickle(archive.read(&format!("{prefix}/data.pkl"))?)?;
    let (epoch, sd) = split_top_level(&up)?;
    let mut loader = Loader {
        archive: &archive,
        prefix: &prefix,
        big_endian,
        storages: HashMap::new(),
        budget: 2 * bytes.len() as u64 + (1 << 20),
    };
    let mut state_dict = StateDict::new();
    for (k, v) in &sd.items {
        let Value::Str(name) = k else {
            return Err(CheckpointError::Layout(
                "state dict key is not a string".into(),
            ));
        };
        let Value::Tensor(t) = v else {
            return Err(CheckpointError::Tensor {
                name: name.to_string(),
                msg: "value is not a tensor".into(),
            });
        };
        let tensor = loader.materialise(t).map_err(|e| match e {
            LoadError::Checkpoint(e) => e,
            LoadError::Msg(msg) => CheckpointError::Tensor {
                name: name.to_string(),
                msg,
            },
        })?;
        state_dict.insert(name.to_string(), tensor);
    }
    Ok(Checkpoint { epoch, state_dict })
}

/// The archive's top folder: "archive" in recent torch, the file stem in others.
fn pickle_prefix(archive: &zip::Archive<'_>) -> Result<String, CheckpointError> {
    let found: Vec<&String> = archive
        .names()
        .iter()
        .filter(|n| {
            n.strip_suffix("/data.pkl")
                .is_some_and(|p| !p.is_empty() && !p.contains('/'))
        })
        .collect();
    match found.as_slice() {
        [one] => Ok(one.trim_end_matches("/data.pkl").to_owned()),
        [] => Err(CheckpointError::NoPickle),
        many => Err(CheckpointError::AmbiguousPickle(
            many.iter().map(|s| s.to_string()).collect(),
        )),
    }
}

fn byte_order(archive: &zip::Archive<'_>, prefix: &str) -> Result<bool, CheckpointError> {
    let name = format!("{prefix}/byteorder");
    if !archive.contains(&name) {
        return Ok(false); // written before torch recorded it: little endian
    }
    match archive.read(&name)? {
        b"little" => Ok(false),
        b"big" => Ok(true),
        other => Err(CheckpointError::ByteOrder(
            String::from_utf8_lossy(other).into_owned(),
        )),
    }
}

/// Picks the state dict out of `{"epoch", "model_state_dict", ...}`, or takes a
/// bare state dict as is.
fn split_top_level(up: &Unpickled) -> Result<(Option<i64>, &pickle::Dict), CheckpointError> {
    let top = up
        .as_dict(&up.root)
        .ok_or_else(|| CheckpointError::Layout("top-level object is not a dict".into()))?;
    if let Some(sd) = top.get("model_state_dict") {
        let sd = up
            .as_dict(sd)
            .ok_or_else(|| CheckpointError::Layout("model_state_dict is not a dict".into()))?;
        let epoch = match top.get("epoch") {
            Some(Value::Int(e)) => Some(*e),
            _ => None,
        };
        return Ok((epoch, sd));
    }
    if top
        .items
        .iter()
        .all(|(k, v)| matches!((k, v), (Value::Str(_), Value::Tensor(_))))
    {
        return Ok((None, top));
    }
    Err(CheckpointError::Layout(
        "no model_state_dict, and the top-level dict is not a state dict".into(),
    ))
}

enum LoadError {
    Checkpoint(CheckpointError),
    Msg(String),
}

impl From<CheckpointError> for LoadError {
    fn from(e: CheckpointError) -> Self {
        LoadError::Checkpoint(e)
    }
}

struct Loader<'a, 'b> {
    archive: &'b zip::Archive<'a>,
    prefix: &'b str,
    big_endian: bool,
    /// Storages already read (and CRC-checked), by key.
    storages: HashMap<String, (StorageDtype, u64, &'a [u8])>,
    /// Elements we may still allocate: bounds the output by the file size even
    /// when many tensors view one storage.
    budget: u64,
}

impl<'a> Loader<'a, '_> {
    fn storage(&mut self, t: &TensorRef) -> Result<&'a [u8], LoadError> {
        let s = &t.storage;
        if let Some(&(dtype, numel, bytes)) = self.storages.get(&s.key) {
            if dtype != s.dtype || numel != s.numel {
                return Err(LoadError::Msg(format!(
                    "storage {} is declared with two different types or sizes",
                    s.key
                )));
            }
            return Ok(bytes);
        }
        let bytes = self
            .archive
            .read(&format!("{}/data/{}", self.prefix, s.key))?;
        let expected = s.numel.checked_mul(s.dtype.size() as u64);
        if expected != Some(bytes.len() as u64) {
            return Err(LoadError::Msg(format!(
                "storage {} holds {} bytes, expected {} elements of {} bytes",
                s.key,
                bytes.len(),
                s.numel,
                s.dtype.size()
            )));
        }
        self.storages
            .insert(s.key.clone(), (s.dtype, s.numel, bytes));
        Ok(bytes)
    }

    fn materialise(&mut self, t: &TensorRef) -> Result<Tensor, LoadError> {
        let bytes = self.storage(t)?;
        let numel = t
            .size
            .iter()
            .try_fold(1u64, |acc, &d| acc.checked_mul(d))
            .ok_or_else(|| LoadError::Msg("element count overflows".into()))?;
        if numel > 0 {
            // Highest storage index touched: offset + sum((size - 1) * stride).
            let last = t
                .size
                .iter()
                .zip(&t.stride)
                .try_fold(t.offset, |acc, (&d, &s)| {
                    (d - 1).checked_mul(s).and_then(|x| acc.checked_add(x))
                });
            match last {
                Some(last) if last < t.storage.numel => {}
                _ => {
                    return Err(LoadError::Msg(
                        "view reaches past the end of its storage".into(),
                    ))
                }
            }
        }
        if numel > self.budget {
            return Err(CheckpointError::TooLarge(numel).into());
        }
        self.budget -= numel;
        let shape: Vec<usize> = t
            .size
            .iter()
            .map(|&d| usize::try_from(d))
            .collect::<Result<_, _>>()
            .map_err(|_| LoadError::Msg("dimension does not fit in memory".into()))?;
        let indices = StridedIter::new(t);
        let n = numel as usize; // <= budget, which is bounded by the file length
        let dtype = t.storage.dtype;
        let el = |i: u64| -> &[u8] {
            let at = i as usize * dtype.size();
            &bytes[at..at + dtype.size()] // in bounds: checked against numel above
        };
        let data = if dtype.is_float() {
            let mut out = Vec::with_capacity(n);
            out.extend(
                indices
                    .take(n)
                    .map(|i| to_f32(dtype, el(i), self.big_endian)),
            );
            TensorData::F32(out)
        } else {
            let mut out = Vec::with_capacity(n);
            out.extend(
                indices
                    .take(n)
                    .map(|i| to_i64(dtype, el(i), self.big_endian)),
            );
            TensorData::I64(out)
        };
        Ok(Tensor { shape, data })
    }
}

/// Storage indices of a strided view, in row-major order.
struct StridedIter {
    size: Vec<u64>,
    stride: Vec<u64>,
    counter: Vec<u64>,
    next: Option<u64>,
}

impl StridedIter {
    fn new(t: &TensorRef) -> Self {
        let empty = t.size.contains(&0);
        StridedIter {
            size: t.size.clone(),
            stride: t.stride.clone(),
            counter: vec![0; t.size.len()],
            next: if empty { None } else { Some(t.offset) },
        }
    }
}

impl Iterator for StridedIter {
    type Item = u64;
    fn next(&mut self) -> Option<u64> {
        let cur = self.next?;
        // Odometer increment from the last dimension; offsets stay within the
        // bound checked before iterating, so no arithmetic here can overflow.
        let mut pos = cur;
        let mut dim = self.size.len();
        loop {
            if dim == 0 {
                self.next = None;
                break;
            }
            dim -= 1;
            if self.counter[dim] + 1 < self.size[dim] {
                self.counter[dim] += 1;
                pos += self.stride[dim];
                self.next = Some(pos);
                break;
            }
            pos -= self.counter[dim] * self.stride[dim];
            self.counter[dim] = 0;
        }
        Some(cur)
    }
}

fn word<const N: usize>(b: &[u8], big_endian: bool) -> [u8; N] {
    let mut a = [0u8; N];
    a.copy_from_slice(b);
    if big_endian {
        a.reverse();
    }
    a
}

fn to_f32(dtype: StorageDtype, b: &[u8], be: bool) -> f32 {
    match dtype {
        StorageDtype::F32 => f32::from_le_bytes(word(b, be)),
        StorageDtype::F64 => f64::from_le_bytes(word(b, be)) as f32,
        StorageDtype::F16 => f16_to_f32(u16::from_le_bytes(word(b, be))),
        StorageDtype::BF16 => f32::from_bits((u16::from_le_bytes(word(b, be)) as u32) << 16),
        _ => unreachable!("integer storage routed to to_f32"),
    }
}

fn to_i64(dtype: StorageDtype, b: &[u8], be: bool) -> i64 {
    match dtype {
        StorageDtype::I64 => i64::from_le_bytes(word(b, be)),
        StorageDtype::I32 => i32::from_le_bytes(word(b, be)).into(),
        StorageDtype::I16 => i16::from_le_bytes(word(b, be)).into(),
        StorageDtype::I8 => (b[0] as i8).into(),
        StorageDtype::U8 => b[0].into(),
        StorageDtype::Bool => (b[0] != 0).into(),
        _ => unreachable!("float storage routed to to_i64"),
    }
}

/// IEEE binary16 to binary32; exact for every input, NaN payloads kept.
fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h & 0x8000) as u32) << 16;
    let exp = ((h >> 10) & 0x1f) as u32;
    let man = (h & 0x3ff) as u32;
    let bits = match (exp, man) {
        (0, 0) => sign,
        (0, _) => {
            // Subnormal: value = man * 2^-24, exactly representable in f32.
            let v = man as f32 * f32::from_bits(0x3380_0000); // 2^-24
            return if sign != 0 { -v } else { v };
        }
        (0x1f, _) => sign | 0x7f80_0000 | (man << 13),
        _ => sign | ((exp + 127 - 15) << 23) | (man << 13),
    };
    f32::from_bits(bits)
}

#[cfg(test)]
mod tests;
