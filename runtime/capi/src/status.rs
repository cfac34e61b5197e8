//! Status codes returned by every `sf_` function, and their messages.
//!
//! Codes 1..=38 are the runtime's `Error::code()` (stable, never renumbered); codes from 100
//! are errors of the C layer itself (null pointers, bad enum values, model storage).
//!
//! A new runtime `Error` variant: give it the next code in `runtime/src/error_code.rs`, add
//! the `SfStatus` variant and its message here, raise `SF_STATUS_LAST_RUNTIME`, add it to the
//! test below, and regenerate the header (`.ci/capi.sh` says how when it differs).

use core::ffi::c_char;

use structformer_runtime::Error;
#[cfg(test)]
use structformer_runtime::{LoadError, RunError, TokenizerError};

/// What an `sf_` function returns (as `int32_t`). `SF_STATUS_OK` is 0; every other value
/// names one failure and `sf_status_message` describes it. "Inference calls": sf_select,
/// sf_generate_poses, sf_generate_poses_placed, sf_rearrange, sf_rearrange_best, sf_encode_object; "tokenizer calls":
/// sf_vocab_size, sf_token_lookup, sf_token_bin, sf_token_id, sf_structure_sentence,
/// sf_selection_sentence.
#[repr(i32)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SfStatus {
    Ok = 0,
    /// sf_model_load: not a `.sfw` file.
    BadMagic = 1,
    /// sf_model_load: another format version.
    UnsupportedVersion = 2,
    /// sf_model_load: `len` shorter than the file says.
    Truncated = 3,
    /// sf_model_load: the file's CRC-32 does not match its bytes.
    CrcMismatch = 4,
    /// sf_model_load: the header does not decode.
    HeaderDecode = 5,
    /// sf_model_load: a configuration value outside the runtime's limits.
    UnsupportedConfig = 6,
    /// sf_model_load: a tensor stored in a type it cannot have.
    UnsupportedDtype = 7,
    /// sf_model_load: a tensor the network needs is absent.
    TensorMissing = 8,
    /// sf_model_load: a tensor has the wrong shape.
    TensorShape = 9,
    /// sf_model_load: tensor data outside the file.
    TensorOutOfBounds = 10,
    /// sf_model_load: model bytes (or a tensor in them) not 4-byte aligned.
    Misaligned = 11,
    /// sf_model_load: the same network twice.
    DuplicateNetwork = 12,
    /// sf_model_config and the inference calls: the file has no network of that kind.
    WrongNetwork = 13,
    /// sf_model_load: a big-endian target.
    UnsupportedPlatform = 14,
    /// Inference calls: a coordinate or colour is NaN or infinite.
    NonFinitePoint = 15,
    /// Inference calls: an object with no points.
    EmptyObject = 16,
    /// Inference calls: `num_points` differs from the network's `num_pts`.
    PointCount = 17,
    /// Inference calls: `rgb` null where the network reads colours.
    MissingRgb = 18,
    /// sf_select, sf_generate_poses(_placed), sf_rearrange, sf_rearrange_best: more objects than the network takes (or than `SF_MAX_OBJECTS`).
    TooManyObjects = 19,
    /// sf_select, sf_generate_poses(_placed), sf_rearrange, sf_rearrange_best: a token id not below the vocabulary size.
    TokenOutOfRange = 20,
    /// sf_generate_poses(_placed), sf_rearrange, sf_rearrange_best: no objects and an all-PAD sentence.
    EmptySequence = 21,
    /// sf_generate_poses(_placed), sf_rearrange (no output slot), sf_rearrange_best (`samples` 0 or `scores_len < samples`).
    OutputTooSmall = 22,
    /// Tokenizer calls: a type, value or comparator the vocabulary lacks.
    UnknownToken = 23,
    /// Tokenizer calls: a continuous value outside its type's range, or NaN.
    ValueOutOfRange = 24,
    /// Tokenizer calls: the file carries no vocabulary.
    NoVocabulary = 25,
    /// Inference calls: the arena is shorter than the call needs (`sf_model_arena_bytes` suffices).
    ArenaTooSmall = 26,
    /// sf_model_load and the inference calls: a size computation overflowed.
    SizeOverflow = 27,
    /// Any call: an internal consistency check failed (a bug).
    Internal = 28,
    /// Inference calls: a finite coordinate or colour beyond 1e4.
    PointOutOfRange = 29,
    /// sf_model_load: a weight is NaN or infinite.
    NonFiniteWeight = 30,
    /// sf_model_load: an int8 row scale NaN, negative or too large.
    ScaleOutOfRange = 31,
    /// sf_model_load: tensor data overlaps the header or another tensor.
    TensorOverlap = 32,
    /// sf_rearrange, sf_rearrange_best: more objects selected than the pose network's query limit.
    TooManySelected = 33,
    /// Reserved, returned by no call: the pipeline keeps the nearest unselected objects as context.
    TooManyUnselected = 34,
    /// Inference calls: a network produced a NaN or infinity.
    NonFiniteOutput = 35,
    /// sf_rearrange_best: the table is not finite or has an empty extent.
    BadTable = 36,
    /// sf_rearrange_best: a prediction the critic cannot score; sf_generate_poses_placed: more placed poses than query objects, or a value not finite or beyond 1e4.
    BadPlan = 37,
    /// Inference calls: kernel buffers inconsistent with their shape (a bug).
    BadLayout = 38,
    /// A required pointer argument is null.
    NullPointer = 100,
    /// An enum-like argument has an unknown value, an array pointer is not aligned for its
    /// element type, or a length's bytes exceed `PTRDIFF_MAX` (e.g. `num_points = SIZE_MAX`).
    InvalidArgument = 101,
    /// The model storage is smaller than `sf_model_storage_size()` or not aligned to
    /// `sf_model_storage_align()`.
    BadStorage = 102,
    /// A string argument is not valid UTF-8.
    InvalidUtf8 = 103,
}

/// Highest status code that names a runtime error (codes 1 to this); C-layer codes start at 100.
pub const SF_STATUS_LAST_RUNTIME: i32 = 38;

/// A failed call: a runtime error or a C-layer status.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Fail {
    Runtime(Error),
    Layer(SfStatus),
}

impl<E: Into<Error>> From<E> for Fail {
    fn from(e: E) -> Self {
        Fail::Runtime(e.into())
    }
}

impl From<SfStatus> for Fail {
    fn from(s: SfStatus) -> Self {
        Fail::Layer(s)
    }
}

/// The `int32_t` an `sf_` function returns for `r`.
pub(crate) fn status_of(r: Result<(), Fail>) -> i32 {
    match r {
        Ok(()) => SfStatus::Ok as i32,
        Err(Fail::Runtime(e)) => i32::from(e.code()),
        Err(Fail::Layer(s)) => s as i32,
    }
}

/// Static, NUL-terminated description of a status code (byte strings, not `c""`
/// literals: the Debian cbindgen that CI uses cannot parse those).
pub(crate) fn message(code: i32) -> &'static [u8] {
    match code {
        0 => b"ok\0",
        1 => b"not a .sfw model file (bad magic)\0",
        2 => b"unsupported .sfw format version\0",
        3 => b"model file truncated\0",
        4 => b"model file CRC-32 mismatch\0",
        5 => b"model header could not be decoded\0",
        6 => b"unsupported network configuration\0",
        7 => b"unsupported tensor dtype for this tensor (or invalid int8 scales)\0",
        8 => b"a tensor the network needs is missing\0",
        9 => b"a tensor has the wrong shape\0",
        10 => b"tensor data outside the file or inconsistent with its shape\0",
        11 => b"model bytes or tensor data not aligned for in-place use (bytes must be 4-byte aligned)\0",
        12 => b"the file holds the same network twice\0",
        13 => b"the model file has no network of the kind this call needs\0",
        14 => b"big-endian platforms are not supported\0",
        15 => b"a point coordinate or colour is not finite\0",
        16 => b"an object has no points\0",
        17 => b"an object's point count differs from the model's num_pts\0",
        18 => b"colours missing or colour count differs from point count\0",
        19 => b"more objects than the model supports\0",
        20 => b"token id out of range of the vocabulary\0",
        21 => b"no token to attend to (all words PAD and no objects)\0",
        22 => b"output buffer too small\0",
        23 => b"unknown type, value or comparator for this vocabulary\0",
        24 => b"continuous value outside the type's range\0",
        25 => b"the model file carries no vocabulary\0",
        26 => b"arena too small (see sf_model_arena_bytes)\0",
        27 => b"size computation overflowed\0",
        28 => b"internal consistency check failed\0",
        29 => b"a point coordinate or colour is finite but outside the supported range\0",
        30 => b"a weight tensor holds a NaN or infinity\0",
        31 => b"an int8 row scale is NaN, negative or above the supported maximum\0",
        32 => b"tensor data overlaps the header or another tensor\0",
        33 => b"more objects selected than the pose network takes as queries\0",
        34 => b"more objects left unselected than the pose network's context holds\0",
        35 => b"a network produced a NaN or infinity\0",
        36 => b"critic table geometry not finite or with an empty extent\0",
        37 => b"plan does not match its objects or is not finite\0",
        38 => b"kernel buffers shorter than, or strides inconsistent with, the stated shape\0",
        100 => b"a required pointer argument is null\0",
        101 => b"invalid argument (unknown enum value or misaligned float array)\0",
        102 => b"model storage too small or misaligned (see sf_model_storage_size/_align)\0",
        103 => b"string argument is not valid UTF-8\0",
        _ => b"unknown status code\0",
    }
}

/// A static, NUL-terminated English description of `status` (any value; unknown codes give
/// "unknown status code"). Never null; the caller must not free it.
#[no_mangle]
pub extern "C" fn sf_status_message(status: i32) -> *const c_char {
    message(status).as_ptr().cast::<c_char>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use structformer_runtime::{NetworkKind, TensorName, MAX_ERROR_CODE};

    #[test]
    fn runtime_codes_match_the_c_enum_and_have_messages() {
        let n = TensorName::new("x");
        let k = NetworkKind::Pose;
        let pairs = [
            (Error::Load(LoadError::BadMagic), SfStatus::BadMagic),
            (
                Error::Load(LoadError::UnsupportedVersion {
                    found: 0,
                    supported: 1,
                }),
                SfStatus::UnsupportedVersion,
            ),
            (
                Error::Load(LoadError::Truncated {
                    needed: 1,
                    given: 0,
                }),
                SfStatus::Truncated,
            ),
            (
                Error::Load(LoadError::CrcMismatch {
                    stored: 0,
                    computed: 1,
                }),
                SfStatus::CrcMismatch,
            ),
            (Error::Load(LoadError::HeaderDecode), SfStatus::HeaderDecode),
            (
                Error::Load(LoadError::UnsupportedConfig {
                    what: "x",
                    value: 0,
                }),
                SfStatus::UnsupportedConfig,
            ),
            (
                Error::Load(LoadError::UnsupportedDtype),
                SfStatus::UnsupportedDtype,
            ),
            (
                Error::Load(LoadError::TensorMissing {
                    network: k,
                    name: n,
                }),
                SfStatus::TensorMissing,
            ),
            (
                Error::Load(LoadError::TensorShape {
                    network: k,
                    name: n,
                    expected: [0; 4],
                    found: [1; 4],
                }),
                SfStatus::TensorShape,
            ),
            (
                Error::Load(LoadError::TensorOutOfBounds {
                    offset: 0,
                    len: 1,
                    file_len: 0,
                }),
                SfStatus::TensorOutOfBounds,
            ),
            (
                Error::Load(LoadError::Misaligned { offset: 1 }),
                SfStatus::Misaligned,
            ),
            (
                Error::Load(LoadError::DuplicateNetwork),
                SfStatus::DuplicateNetwork,
            ),
            (
                Error::Run(RunError::WrongNetwork { wanted: k }),
                SfStatus::WrongNetwork,
            ),
            (
                Error::Load(LoadError::UnsupportedPlatform),
                SfStatus::UnsupportedPlatform,
            ),
            (
                Error::Run(RunError::NonFinitePoint {
                    object: 0,
                    point: 0,
                }),
                SfStatus::NonFinitePoint,
            ),
            (
                Error::Run(RunError::EmptyObject { object: 0 }),
                SfStatus::EmptyObject,
            ),
            (
                Error::Run(RunError::PointCount {
                    object: 0,
                    given: 1,
                    expected: 2,
                }),
                SfStatus::PointCount,
            ),
            (
                Error::Run(RunError::MissingRgb { object: 0 }),
                SfStatus::MissingRgb,
            ),
            (
                Error::Run(RunError::TooManyObjects { given: 2, max: 1 }),
                SfStatus::TooManyObjects,
            ),
            (
                Error::Run(RunError::TokenOutOfRange { id: 9, vocab: 1 }),
                SfStatus::TokenOutOfRange,
            ),
            (Error::Run(RunError::EmptySequence), SfStatus::EmptySequence),
            (
                Error::Run(RunError::OutputTooSmall {
                    needed: 1,
                    given: 0,
                }),
                SfStatus::OutputTooSmall,
            ),
            (
                Error::Tokenizer(TokenizerError::UnknownToken),
                SfStatus::UnknownToken,
            ),
            (
                Error::Tokenizer(TokenizerError::ValueOutOfRange),
                SfStatus::ValueOutOfRange,
            ),
            (
                Error::Tokenizer(TokenizerError::NoVocabulary),
                SfStatus::NoVocabulary,
            ),
            (
                Error::Run(RunError::ArenaTooSmall {
                    needed: 1,
                    given: 0,
                }),
                SfStatus::ArenaTooSmall,
            ),
            (Error::Run(RunError::SizeOverflow), SfStatus::SizeOverflow),
            (Error::Run(RunError::Internal), SfStatus::Internal),
            (
                Error::Run(RunError::PointOutOfRange {
                    object: 0,
                    point: 0,
                }),
                SfStatus::PointOutOfRange,
            ),
            (
                Error::Load(LoadError::NonFiniteWeight {
                    network: k,
                    name: n,
                }),
                SfStatus::NonFiniteWeight,
            ),
            (
                Error::Load(LoadError::ScaleOutOfRange {
                    network: k,
                    name: n,
                }),
                SfStatus::ScaleOutOfRange,
            ),
            (
                Error::Load(LoadError::TensorOverlap { offset: 0 }),
                SfStatus::TensorOverlap,
            ),
            (
                Error::Run(RunError::TooManySelected {
                    selected: 6,
                    max: 5,
                }),
                SfStatus::TooManySelected,
            ),
            (
                Error::Run(RunError::TooManyUnselected {
                    unselected: 6,
                    max: 5,
                }),
                SfStatus::TooManyUnselected,
            ),
            (
                Error::Run(RunError::NonFiniteOutput),
                SfStatus::NonFiniteOutput,
            ),
            (Error::Run(RunError::BadTable), SfStatus::BadTable),
            (Error::Run(RunError::BadPlan), SfStatus::BadPlan),
            (Error::Run(RunError::BadLayout), SfStatus::BadLayout),
            (Error::Load(LoadError::SizeOverflow), SfStatus::SizeOverflow),
        ];
        // every code once, and SizeOverflow from both phases
        assert_eq!(
            pairs.len(),
            MAX_ERROR_CODE as usize + 1,
            "a runtime error has no SfStatus"
        );
        assert_eq!(SF_STATUS_LAST_RUNTIME, i32::from(MAX_ERROR_CODE));
        let unknown = message(-1);
        for (e, s) in pairs {
            assert_eq!(i32::from(e.code()), s as i32, "{e:?}");
            assert_eq!(status_of(Err(Fail::Runtime(e))), s as i32);
            assert_ne!(message(s as i32), unknown, "{s:?} has no message");
        }
        for s in [
            SfStatus::NullPointer,
            SfStatus::InvalidArgument,
            SfStatus::BadStorage,
            SfStatus::InvalidUtf8,
        ] {
            assert_ne!(message(s as i32), unknown, "{s:?} has no message");
            assert!(s as i32 > i32::from(MAX_ERROR_CODE));
        }
    }
}
