//! Which of the two networks a model-file section, tensor or error concerns; below both
//! `format` and `error`, so neither needs the other for it.

use serde::{Deserialize, Serialize};

/// Which network a section describes.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
pub enum NetworkKind {
    /// `object_selection_network` (`RearrangeObjectsPredictorPCT`); tensor prefix `selection/`.
    Selection,
    /// `structformer` (`PriorContinuousOutEncoderDecoderStructPCT6DDropoutAllObjects`); prefix `pose/`.
    Pose,
}

impl NetworkKind {
    /// Tensor-name prefix of this network's section, including the slash.
    pub fn prefix(self) -> &'static str {
        match self {
            NetworkKind::Selection => "selection/",
            NetworkKind::Pose => "pose/",
        }
    }
}
