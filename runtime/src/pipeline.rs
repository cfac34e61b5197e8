//! Instruction + all objects -> selection -> pose generation on the selected objects
//! (in the given order, the rest as context) -> world motion of each selected object.

use crate::nets::selection::SelectionOutput;
use crate::nets::{ObjectCloud, MAX_OBJECTS, STRUCTURE_SENTENCE};
use crate::sampler::Sampling;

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

/// How [`Model::plan`](crate::Model::plan) chooses its plan. (A separate type rather than a
/// third `Sampling` variant: the pose network decodes in a `Sampling` mode and knows nothing
/// of the critic.)
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Planning {
    /// One prediction in this mode, scored.
    One(Sampling),
    /// `samples` candidates, each scored by the critic: the deterministic plan, then dropout
    /// samples `1..samples` from `seed`; [`critic::Choice`](crate::critic::Choice) keeps one.
    Best { seed: u64, samples: u32 },
}

impl Planning {
    /// Predictions this mode makes (and scores).
    pub fn samples(&self) -> usize {
        match *self {
            Planning::One(_) => 1,
            Planning::Best { samples, .. } => samples as usize,
        }
    }
}

impl From<Sampling> for Planning {
    fn from(s: Sampling) -> Self {
        Planning::One(s)
    }
}

/// Result of [`Model::plan`](crate::Model::plan).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct PlanOutput {
    /// Selection, query indices and the number of predictions scored.
    pub rearrange: RearrangeOutput,
    /// Index of the chosen prediction (its score is `scores[best]`).
    pub best: usize,
}

/// The selection's split of the objects into the pose network's inputs.
pub(crate) struct Split<'o> {
    pub selection: SelectionOutput,
    pub query: heapless::Vec<ObjectCloud<'o>, MAX_OBJECTS>,
    pub others: heapless::Vec<ObjectCloud<'o>, MAX_OBJECTS>,
    pub indices: heapless::Vec<u8, MAX_OBJECTS>,
    pub sentence: [u32; STRUCTURE_SENTENCE],
}
