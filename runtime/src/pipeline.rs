//! Instruction + all objects -> selection -> pose generation on the selected objects
//! (in the given order, the rest as context) -> world motion of each selected object.

use crate::nets::selection::SelectionOutput;
use crate::nets::MAX_OBJECTS;

/// Result of [`Model::rearrange`](crate::Model::rearrange).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct RearrangeOutput {
    pub selection: SelectionOutput,
    /// Indices (into the input objects) of the query objects, in decoding order;
    /// `PoseOutput::objects[k]` / `world[k]` belong to `objects[query[k]]`.
    pub query: heapless::Vec<u8, MAX_OBJECTS>,
    /// Number of `PoseOutput`s written.
    pub samples: usize,
}
