//! The runtime's errors, one type per phase: [`LoadError`] (the model file),
//! [`RunError`] (a call's inputs, memory and outputs) and [`TokenizerError`] (words to
//! token ids). [`Error`] holds any of the three, for calls that span phases and for the C
//! ABI. Every bad input, bad file or too-small buffer comes back as one of these; the
//! runtime never panics on input. Each variant has a stable code (`error_code.rs`).

use core::fmt;

/// Which network a tensor, configuration or call refers to.
pub use crate::network_kind::NetworkKind;

/// A model file (`.sfw`) that cannot be used: returned by [`crate::Model::load`] and the
/// format and weight-table functions.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum LoadError {
    /// The file does not start with the `.sfw` magic bytes.
    BadMagic,
    /// The file's format version is not one this runtime reads.
    UnsupportedVersion { found: u32, supported: u32 },
    /// The file (or a section of it) ends before its declared length.
    Truncated { needed: u64, given: u64 },
    /// CRC-32 of the file does not match the stored checksum.
    CrcMismatch { stored: u32, computed: u32 },
    /// The postcard-encoded header could not be decoded.
    HeaderDecode,
    /// A header value is outside what this runtime supports (layer count, sizes, ...): `what`
    /// names the field, `value` is the value found (for a dropout rate its `f32::to_bits`,
    /// which `what` says).
    UnsupportedConfig { what: &'static str, value: u64 },
    /// A tensor's dtype is not allowed for that tensor (embeddings, norms and biases must be
    /// `F32`; int8 needs a rank-2 shape and finite, non-negative row scales).
    UnsupportedDtype,
    /// A tensor the network needs is absent from the tensor table.
    TensorMissing {
        network: NetworkKind,
        name: TensorName,
    },
    /// A tensor has a shape other than the one the configuration implies.
    TensorShape {
        network: NetworkKind,
        name: TensorName,
        expected: [u32; 4],
        found: [u32; 4],
    },
    /// A tensor's byte range lies outside the file or disagrees with its shape.
    TensorOutOfBounds {
        offset: u64,
        len: u64,
        file_len: u64,
    },
    /// A tensor's data is not aligned for in-place use (the buffer must be 4-byte aligned,
    /// tensor offsets 64-byte aligned); the runtime never copies weights.
    Misaligned { offset: u64 },
    /// The file bundles the same network twice.
    DuplicateNetwork,
    /// This platform is big-endian; tensor data is little-endian and used in place.
    UnsupportedPlatform,
    /// A size computed from the header overflowed `usize`.
    SizeOverflow,
    /// A tensor's data holds a NaN or infinity (checked once at load).
    NonFiniteWeight {
        network: NetworkKind,
        name: TensorName,
    },
    /// An int8 row scale is NaN, negative or above `limits::MAX_INT8_SCALE`.
    ScaleOutOfRange {
        network: NetworkKind,
        name: TensorName,
    },
    /// A tensor's bytes overlap the header or the previous tensor in table order
    /// (tensor data must be laid out in table order without overlap).
    TensorOverlap { offset: u64 },
}

/// A call on a loaded model that cannot run: bad inputs, too little memory, too small an
/// output, or a network output that is not finite.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum RunError {
    /// The model file does not contain the network this call needs.
    WrongNetwork { wanted: NetworkKind },
    /// A point coordinate (or colour) of an object is NaN or infinite.
    NonFinitePoint { object: u16, point: u32 },
    /// A point coordinate or colour is finite but beyond `limits::MAX_ABS_COORD` /
    /// `limits::MAX_ABS_COLOUR`.
    PointOutOfRange { object: u16, point: u32 },
    /// An object has no points.
    EmptyObject { object: u16 },
    /// An object's point count differs from the configured `num_pts` (no resampling is done).
    PointCount {
        object: u16,
        given: u32,
        expected: u32,
    },
    /// The network needs colours and this object has none, or a colour count differs from the point count.
    MissingRgb { object: u16 },
    /// More objects than the configured maxima.
    TooManyObjects { given: u32, max: u32 },
    /// A token id is not below the vocabulary size.
    TokenOutOfRange { id: u32, vocab: u32 },
    /// A sentence has no non-PAD token and there is no object: nothing to attend to.
    EmptySequence,
    /// The caller's output buffer is too small (e.g. no slot for sampled poses).
    OutputTooSmall { needed: u32, given: u32 },
    /// The caller's arena is smaller than this call needs (bytes).
    ArenaTooSmall { needed: usize, given: usize },
    /// A size computation overflowed `usize`.
    SizeOverflow,
    /// `rearrange`: more objects were selected than the pose network takes as queries.
    TooManySelected { selected: u32, max: u32 },
    /// More objects were left unselected than the pose network's context
    /// (`max_other_objects`) holds. Reserved (code 34): `rearrange` and `plan` keep the
    /// context objects `context_objects` chooses instead, and `poses` reports too
    /// many context objects as `TooManyObjects`.
    TooManyUnselected { unselected: u32, max: u32 },
    /// A network produced a NaN or infinity (reported instead of a poisoned result).
    NonFiniteOutput,
    /// The critic's table geometry is not finite or has an empty extent.
    BadTable,
    /// A plan handed to the critic does not match its objects (pose count) or holds a NaN
    /// or infinity; or a closed-loop history (`PoseRequest::placed`) has more poses than
    /// query objects or a value that is not finite or beyond `limits::MAX_ABS_COORD`.
    BadPlan,
    /// A kernel was given buffers shorter than, or strides inconsistent with, the shape it
    /// was told (the kernels are public; inside the runtime the shapes come from the
    /// validated configuration).
    BadLayout,
    /// A consistency check that the runtime's own layout guarantees failed: a slice of the
    /// arena shorter than the layout made it, or a bounded list fuller than its earlier
    /// check allows. Unreachable unless the runtime has a bug; reported instead of panicking.
    Internal,
}

/// Words that cannot be turned into token ids with the model's vocabulary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum TokenizerError {
    /// The vocabulary has no such type, value or comparator.
    UnknownToken,
    /// A continuous value lies outside the type's `[min, max]` (or is not finite).
    ValueOutOfRange,
    /// The model file carries no vocabulary.
    NoVocabulary,
}

/// Any of the runtime's errors, by phase. Calls that span phases (tokenise then run) and
/// the C ABI use this; `?` converts each phase's error into it.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Error {
    Load(LoadError),
    Run(RunError),
    Tokenizer(TokenizerError),
}

impl From<LoadError> for Error {
    fn from(e: LoadError) -> Self {
        Error::Load(e)
    }
}

impl From<RunError> for Error {
    fn from(e: RunError) -> Self {
        Error::Run(e)
    }
}

impl From<crate::kernels::KernelError> for RunError {
    fn from(e: crate::kernels::KernelError) -> Self {
        use crate::kernels::KernelError as K;
        match e {
            K::BadLayout => RunError::BadLayout,
            K::SizeOverflow => RunError::SizeOverflow,
            K::Internal => RunError::Internal,
        }
    }
}

impl From<TokenizerError> for Error {
    fn from(e: TokenizerError) -> Self {
        Error::Tokenizer(e)
    }
}

/// A tensor name small enough to carry inside an error without allocating
/// (the name is truncated to 63 bytes if longer).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct TensorName {
    len: u8,
    bytes: [u8; 63],
}

impl TensorName {
    /// Copies (and truncates at a char boundary) `s`.
    pub fn new(s: &str) -> Self {
        let mut bytes = [0u8; 63];
        let mut len = s.len().min(63);
        while len > 0 && !s.is_char_boundary(len) {
            len -= 1;
        }
        let src = s.as_bytes().get(..len).unwrap_or(&[]);
        for (d, s) in bytes.iter_mut().zip(src.iter()) {
            *d = *s;
        }
        TensorName {
            len: len as u8,
            bytes,
        }
    }
    /// The (possibly truncated) name.
    pub fn as_str(&self) -> &str {
        let b = self.bytes.get(..self.len as usize).unwrap_or(&[]);
        core::str::from_utf8(b).unwrap_or("?")
    }
}

impl fmt::Debug for TensorName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

impl fmt::Display for TensorName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Display for LoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LoadError::BadMagic => write!(f, "not a .sfw model file (bad magic)"),
            LoadError::UnsupportedVersion { found, supported } => {
                write!(
                    f,
                    "unsupported .sfw format version {found} (this runtime reads {supported})"
                )
            }
            LoadError::Truncated { needed, given } => {
                write!(f, "file truncated: needs {needed} bytes, has {given}")
            }
            LoadError::CrcMismatch { stored, computed } => {
                write!(
                    f,
                    "CRC-32 mismatch: stored {stored:#010x}, computed {computed:#010x}"
                )
            }
            LoadError::HeaderDecode => write!(f, "model header could not be decoded"),
            LoadError::UnsupportedConfig { what, value } => {
                write!(f, "unsupported configuration: {what} = {value}")
            }
            LoadError::UnsupportedDtype => {
                write!(f, "unsupported tensor dtype for this tensor (or invalid int8 scales)")
            }
            LoadError::TensorMissing { network, name } => {
                write!(f, "{network:?} network: tensor {name} missing")
            }
            LoadError::TensorShape {
                network,
                name,
                expected,
                found,
            } => write!(
                f,
                "{network:?} network: tensor {name} has shape {found:?}, expected {expected:?}"
            ),
            LoadError::TensorOutOfBounds {
                offset,
                len,
                file_len,
            } => {
                write!(f, "tensor data [{offset}, +{len}) outside the file ({file_len} bytes) or inconsistent with its shape")
            }
            LoadError::Misaligned { offset } => write!(
                f,
                "tensor data at offset {offset} is not aligned for in-place f32 use"
            ),
            LoadError::DuplicateNetwork => write!(f, "the file holds the same network twice"),
            LoadError::UnsupportedPlatform => write!(f, "big-endian platforms are not supported"),
            LoadError::SizeOverflow => write!(f, "size computation overflowed"),
            LoadError::NonFiniteWeight { network, name } => {
                write!(f, "{network:?} network: tensor {name} holds a NaN or infinity")
            }
            LoadError::ScaleOutOfRange { network, name } => write!(
                f,
                "{network:?} network: tensor {name} has an int8 row scale that is NaN, negative or too large"
            ),
            LoadError::TensorOverlap { offset } => write!(
                f,
                "tensor data at offset {offset} overlaps the header or the previous tensor"
            ),
        }
    }
}

impl fmt::Display for RunError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunError::WrongNetwork { wanted } => write!(f, "the model file has no {wanted:?} network"),
            RunError::NonFinitePoint { object, point } => {
                write!(f, "object {object}: point {point} is not finite")
            }
            RunError::PointOutOfRange { object, point } => write!(
                f,
                "object {object}: point {point} has a coordinate or colour beyond the supported range"
            ),
            RunError::EmptyObject { object } => write!(f, "object {object} has no points"),
            RunError::PointCount {
                object,
                given,
                expected,
            } => {
                write!(
                    f,
                    "object {object} has {given} points, the model needs exactly {expected}"
                )
            }
            RunError::MissingRgb { object } => write!(
                f,
                "object {object}: colours missing or count differs from points"
            ),
            RunError::TooManyObjects { given, max } => {
                write!(f, "{given} objects given, at most {max} supported")
            }
            RunError::TokenOutOfRange { id, vocab } => {
                write!(f, "token id {id} out of range (vocabulary has {vocab})")
            }
            RunError::EmptySequence => {
                write!(f, "no token to attend to (all words PAD and no objects)")
            }
            RunError::OutputTooSmall { needed, given } => {
                write!(f, "output buffer too small: need {needed}, given {given}")
            }
            RunError::ArenaTooSmall { needed, given } => {
                write!(f, "arena too small: need {needed} bytes, given {given}")
            }
            RunError::SizeOverflow => write!(f, "size computation overflowed"),
            RunError::TooManySelected { selected, max } => write!(
                f,
                "{selected} objects selected, the pose network takes at most {max} query objects"
            ),
            RunError::TooManyUnselected { unselected, max } => write!(
                f,
                "{unselected} objects not selected, the pose network's context holds at most {max}"
            ),
            RunError::NonFiniteOutput => write!(f, "the network produced a non-finite value"),
            RunError::BadTable => write!(f, "table geometry not finite or with an empty extent"),
            RunError::BadPlan => write!(f, "plan does not match its objects or is not finite"),
            RunError::BadLayout => write!(f, "kernel buffers shorter than, or strides inconsistent with, the stated shape"),
            RunError::Internal => write!(f, "internal consistency check failed"),
        }
    }
}

impl fmt::Display for TokenizerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TokenizerError::UnknownToken => {
                write!(f, "unknown type, value or comparator for this vocabulary")
            }
            TokenizerError::ValueOutOfRange => {
                write!(f, "continuous value outside the type's range")
            }
            TokenizerError::NoVocabulary => write!(f, "the model file carries no vocabulary"),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Load(e) => e.fmt(f),
            Error::Run(e) => e.fmt(f),
            Error::Tokenizer(e) => e.fmt(f),
        }
    }
}

#[cfg(feature = "std")]
extern crate std;

#[cfg(feature = "std")]
impl std::error::Error for Error {}
#[cfg(feature = "std")]
impl std::error::Error for LoadError {}
#[cfg(feature = "std")]
impl std::error::Error for RunError {}
#[cfg(feature = "std")]
impl std::error::Error for TokenizerError {}
