//! Stable integer codes of [`Error`] variants, for the C ABI and for firmware that reports
//! errors over a byte link. A code is never reused or renumbered; new variants get the next
//! free number. The match is exhaustive (no wildcard) on purpose: a new variant does not
//! compile until it has a code.

use crate::error::Error;

impl Error {
    /// The variant's stable code (1..; 0 is "no error" in the C ABI).
    pub const fn code(&self) -> u16 {
        match self {
            Error::BadMagic => 1,
            Error::UnsupportedVersion { .. } => 2,
            Error::Truncated { .. } => 3,
            Error::CrcMismatch { .. } => 4,
            Error::HeaderDecode => 5,
            Error::UnsupportedConfig { .. } => 6,
            Error::UnsupportedDtype => 7,
            Error::TensorMissing { .. } => 8,
            Error::TensorShape { .. } => 9,
            Error::TensorOutOfBounds { .. } => 10,
            Error::Misaligned { .. } => 11,
            Error::DuplicateNetwork => 12,
            Error::WrongNetwork { .. } => 13,
            Error::UnsupportedPlatform => 14,
            Error::NonFinitePoint { .. } => 15,
            Error::EmptyObject { .. } => 16,
            Error::PointCount { .. } => 17,
            Error::MissingRgb { .. } => 18,
            Error::TooManyObjects { .. } => 19,
            Error::TokenOutOfRange { .. } => 20,
            Error::EmptySequence => 21,
            Error::OutputTooSmall { .. } => 22,
            Error::UnknownToken => 23,
            Error::ValueOutOfRange => 24,
            Error::NoVocabulary => 25,
            Error::ArenaTooSmall { .. } => 26,
            Error::SizeOverflow => 27,
            Error::Internal => 28,
            Error::PointOutOfRange { .. } => 29,
            Error::NonFiniteWeight { .. } => 30,
            Error::ScaleOutOfRange { .. } => 31,
            Error::TensorOverlap { .. } => 32,
            Error::TooManySelected { .. } => 33,
            Error::TooManyUnselected { .. } => 34,
            Error::NonFiniteOutput => 35,
            Error::BadTable => 36,
            Error::BadPlan => 37,
        }
    }
}

/// Highest code [`Error::code`] returns.
pub const MAX_ERROR_CODE: u16 = 37;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::TensorName;
    use crate::format::NetworkKind;

    /// One value of every variant, in declaration order.
    pub(crate) fn every_variant() -> [Error; MAX_ERROR_CODE as usize] {
        let n = TensorName::new("x");
        let k = NetworkKind::Pose;
        [
            Error::BadMagic,
            Error::UnsupportedVersion { found: 0, supported: 1 },
            Error::Truncated { needed: 1, given: 0 },
            Error::CrcMismatch { stored: 0, computed: 1 },
            Error::HeaderDecode,
            Error::UnsupportedConfig { what: "x", value: 0 },
            Error::UnsupportedDtype,
            Error::TensorMissing { network: k, name: n },
            Error::TensorShape { network: k, name: n, expected: [0; 4], found: [1; 4] },
            Error::TensorOutOfBounds { offset: 0, len: 1, file_len: 0 },
            Error::Misaligned { offset: 1 },
            Error::DuplicateNetwork,
            Error::WrongNetwork { wanted: k },
            Error::UnsupportedPlatform,
            Error::NonFinitePoint { object: 0, point: 0 },
            Error::EmptyObject { object: 0 },
            Error::PointCount { object: 0, given: 1, expected: 2 },
            Error::MissingRgb { object: 0 },
            Error::TooManyObjects { given: 2, max: 1 },
            Error::TokenOutOfRange { id: 9, vocab: 1 },
            Error::EmptySequence,
            Error::OutputTooSmall { needed: 1, given: 0 },
            Error::UnknownToken,
            Error::ValueOutOfRange,
            Error::NoVocabulary,
            Error::ArenaTooSmall { needed: 1, given: 0 },
            Error::SizeOverflow,
            Error::Internal,
            Error::PointOutOfRange { object: 0, point: 0 },
            Error::NonFiniteWeight { network: k, name: n },
            Error::ScaleOutOfRange { network: k, name: n },
            Error::TensorOverlap { offset: 0 },
            Error::TooManySelected { selected: 6, max: 5 },
            Error::TooManyUnselected { unselected: 6, max: 5 },
            Error::NonFiniteOutput,
            Error::BadTable,
            Error::BadPlan,
        ]
    }

    #[test]
    fn codes_are_one_to_n_in_declaration_order() {
        for (i, e) in every_variant().iter().enumerate() {
            assert_eq!(e.code() as usize, i + 1, "{e:?}");
        }
    }
}
