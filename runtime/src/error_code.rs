//! Stable integer codes of the runtime's errors, for the C ABI and for firmware that reports
//! errors over a byte link. A code is never reused or renumbered; new variants get the next
//! free number. Codes are unique across the phases, except `SizeOverflow` (27), which can
//! arise while loading and while running and means the same in both. The matches are
//! exhaustive (no wildcard) on purpose: a new variant does not compile until it has a code.

use crate::error::{Error, LoadError, RunError, TokenizerError};

impl Error {
    /// The stable code of the error inside (1..; 0 is "no error" in the C ABI).
    pub const fn code(&self) -> u16 {
        match self {
            Error::Load(e) => e.code(),
            Error::Run(e) => e.code(),
            Error::Tokenizer(e) => e.code(),
        }
    }
}

impl LoadError {
    /// The variant's stable code.
    pub const fn code(&self) -> u16 {
        match self {
            LoadError::BadMagic => 1,
            LoadError::UnsupportedVersion { .. } => 2,
            LoadError::Truncated { .. } => 3,
            LoadError::CrcMismatch { .. } => 4,
            LoadError::HeaderDecode => 5,
            LoadError::UnsupportedConfig { .. } => 6,
            LoadError::UnsupportedDtype => 7,
            LoadError::TensorMissing { .. } => 8,
            LoadError::TensorShape { .. } => 9,
            LoadError::TensorOutOfBounds { .. } => 10,
            LoadError::Misaligned { .. } => 11,
            LoadError::DuplicateNetwork => 12,
            LoadError::UnsupportedPlatform => 14,
            LoadError::SizeOverflow => 27,
            LoadError::NonFiniteWeight { .. } => 30,
            LoadError::ScaleOutOfRange { .. } => 31,
            LoadError::TensorOverlap { .. } => 32,
        }
    }
}

impl RunError {
    /// The variant's stable code.
    pub const fn code(&self) -> u16 {
        match self {
            RunError::WrongNetwork { .. } => 13,
            RunError::NonFinitePoint { .. } => 15,
            RunError::PointOutOfRange { .. } => 29,
            RunError::EmptyObject { .. } => 16,
            RunError::PointCount { .. } => 17,
            RunError::MissingRgb { .. } => 18,
            RunError::TooManyObjects { .. } => 19,
            RunError::TokenOutOfRange { .. } => 20,
            RunError::EmptySequence => 21,
            RunError::OutputTooSmall { .. } => 22,
            RunError::ArenaTooSmall { .. } => 26,
            RunError::SizeOverflow => 27,
            RunError::TooManySelected { .. } => 33,
            RunError::TooManyUnselected { .. } => 34,
            RunError::NonFiniteOutput => 35,
            RunError::BadTable => 36,
            RunError::BadPlan => 37,
            RunError::BadLayout => 38,
            RunError::Internal => 28,
        }
    }
}

impl TokenizerError {
    /// The variant's stable code.
    pub const fn code(&self) -> u16 {
        match self {
            TokenizerError::UnknownToken => 23,
            TokenizerError::ValueOutOfRange => 24,
            TokenizerError::NoVocabulary => 25,
        }
    }
}

/// Highest code [`Error::code`] returns.
pub const MAX_ERROR_CODE: u16 = 38;

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::error::TensorName;
    use crate::format::NetworkKind;

    /// One value of every variant of every phase.
    pub(crate) fn every_variant() -> impl Iterator<Item = Error> {
        let n = TensorName::new("x");
        let k = NetworkKind::Pose;
        [
            LoadError::BadMagic,
            LoadError::UnsupportedVersion {
                found: 0,
                supported: 1,
            },
            LoadError::Truncated {
                needed: 1,
                given: 0,
            },
            LoadError::CrcMismatch {
                stored: 0,
                computed: 1,
            },
            LoadError::HeaderDecode,
            LoadError::UnsupportedConfig {
                what: "x",
                value: 0,
            },
            LoadError::UnsupportedDtype,
            LoadError::TensorMissing {
                network: k,
                name: n,
            },
            LoadError::TensorShape {
                network: k,
                name: n,
                expected: [0; 4],
                found: [1; 4],
            },
            LoadError::TensorOutOfBounds {
                offset: 0,
                len: 1,
                file_len: 0,
            },
            LoadError::Misaligned { offset: 1 },
            LoadError::DuplicateNetwork,
            LoadError::UnsupportedPlatform,
            LoadError::SizeOverflow,
            LoadError::NonFiniteWeight {
                network: k,
                name: n,
            },
            LoadError::ScaleOutOfRange {
                network: k,
                name: n,
            },
            LoadError::TensorOverlap { offset: 0 },
        ]
        .map(Error::Load)
        .into_iter()
        .chain(
            [
                RunError::WrongNetwork { wanted: k },
                RunError::NonFinitePoint {
                    object: 0,
                    point: 0,
                },
                RunError::PointOutOfRange {
                    object: 0,
                    point: 0,
                },
                RunError::EmptyObject { object: 0 },
                RunError::PointCount {
                    object: 0,
                    given: 1,
                    expected: 2,
                },
                RunError::MissingRgb { object: 0 },
                RunError::TooManyObjects { given: 2, max: 1 },
                RunError::TokenOutOfRange { id: 9, vocab: 1 },
                RunError::EmptySequence,
                RunError::OutputTooSmall {
                    needed: 1,
                    given: 0,
                },
                RunError::ArenaTooSmall {
                    needed: 1,
                    given: 0,
                },
                RunError::SizeOverflow,
                RunError::TooManySelected {
                    selected: 6,
                    max: 5,
                },
                RunError::TooManyUnselected {
                    unselected: 6,
                    max: 5,
                },
                RunError::NonFiniteOutput,
                RunError::BadTable,
                RunError::BadPlan,
                RunError::BadLayout,
                RunError::Internal,
            ]
            .map(Error::Run),
        )
        .chain(
            [
                TokenizerError::UnknownToken,
                TokenizerError::ValueOutOfRange,
                TokenizerError::NoVocabulary,
            ]
            .map(Error::Tokenizer),
        )
    }

    #[test]
    fn every_code_from_one_to_max_names_one_variant_per_phase() {
        let mut seen = [0u8; MAX_ERROR_CODE as usize + 1];
        for e in every_variant() {
            let c = e.code() as usize;
            assert!((1..=MAX_ERROR_CODE as usize).contains(&c), "{e:?}");
            seen[c] += 1;
        }
        for (c, &n) in seen.iter().enumerate().skip(1) {
            // SizeOverflow (27) is the one code two phases share
            assert_eq!(n, if c == 27 { 2 } else { 1 }, "code {c}");
        }
    }
}
