//! What one call of the pose network decodes: the objects, the sentence, the sampling mode
//! and count, and (closed loop) the poses already realised on the table.

use crate::error::RunError;
use crate::limits::MAX_ABS_COORD;
use crate::nets::{ObjectCloud, STRUCTURE_SENTENCE};
use crate::rotation::Pose12;
use crate::sampler::Sampling;

use super::MAX_BATCH;

/// One call of [`Model::poses`](crate::Model::poses): the query objects (in decoding order),
/// the context objects, the structure sentence, and how to decode. Built with
/// [`PoseRequest::new`] (one deterministic prediction) and the methods below.
///
/// ```ignore
/// let req = PoseRequest::new(&query, &others, &sentence).sampling(Sampling::Sampled { seed: 7 }, 8);
/// let n = model.poses(&mut arena, &req, &mut |b, p| { /* sample b */ Ok(()) })?;
/// ```
#[derive(Clone, Copy, Debug)]
pub struct PoseRequest<'r, 'o> {
    pub(crate) query: &'r [ObjectCloud<'o>],
    pub(crate) others: &'r [ObjectCloud<'o>],
    pub(crate) sentence: &'r [u32; STRUCTURE_SENTENCE],
    pub(crate) mode: Sampling,
    pub(crate) samples: usize,
    pub(crate) history: Option<History<'r>>,
    pub(crate) max_batch: usize,
    /// Sample 0 decoded with dropout off whatever the mode (best-of-B planning's candidate 0).
    pub(crate) anchor: bool,
}

/// Closed-loop history: the structure frame of the plan being built and the poses, in that
/// frame, of the first `objects.len()` query objects as they are now on the table. The
/// decoder takes them as its own earlier outputs (they are the inputs of the following
/// slots, as in the original's teacher forcing) and predicts only the remaining objects;
/// each output repeats them in its first entries.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct History<'r> {
    /// `T_s`, `[x, y, z, R row-major]`, as [`PoseOutput::structure`](super::PoseOutput).
    pub structure: Pose12,
    /// Per placed query object (decoding order), as [`PoseOutput::objects`](super::PoseOutput).
    pub objects: &'r [Pose12],
}

impl<'r, 'o> PoseRequest<'r, 'o> {
    /// One deterministic (dropout off) prediction of every query object's pose.
    pub fn new(
        query: &'r [ObjectCloud<'o>],
        others: &'r [ObjectCloud<'o>],
        sentence: &'r [u32; STRUCTURE_SENTENCE],
    ) -> Self {
        PoseRequest {
            query,
            others,
            sentence,
            mode: Sampling::Deterministic,
            samples: 1,
            history: None,
            max_batch: MAX_BATCH,
            anchor: false,
        }
    }

    /// Decode `samples` predictions in `mode` (`Deterministic` makes one whatever `samples`
    /// says; 0 is `OutputTooSmall`).
    pub fn sampling(mut self, mode: Sampling, samples: usize) -> Self {
        self.mode = mode;
        self.samples = samples;
        self
    }

    /// Closed loop: decode the objects after `history.objects` with the placed ones as the
    /// decoder's history (more placed poses than query objects, or a non-finite or
    /// out-of-range value, is `BadPlan`).
    pub fn placed(mut self, history: History<'r>) -> Self {
        self.history = Some(history);
        self
    }

    /// Decode at most `batch` samples together (clamped to `1..=MAX_BATCH`; fewer where the
    /// arena holds fewer). The results are the same bits whatever the batch; it trades arena
    /// for speed.
    pub fn max_batch(mut self, batch: usize) -> Self {
        self.max_batch = batch.clamp(1, MAX_BATCH);
        self
    }

    /// Sample 0 without dropout (best-of-B planning's deterministic candidate).
    pub(crate) fn anchored(mut self) -> Self {
        self.anchor = true;
        self
    }

    /// Predictions this request makes.
    pub fn predictions(&self) -> usize {
        match self.mode {
            Sampling::Deterministic => 1,
            Sampling::Sampled { .. } => self.samples,
        }
    }

    /// The history's consistency with the query: at most one pose per query object, every
    /// value finite and within [`MAX_ABS_COORD`].
    pub(crate) fn check_history(&self) -> Result<(), RunError> {
        let Some(h) = self.history else {
            return Ok(());
        };
        // false for NaN; infinity exceeds the bound
        let ok = |p: &Pose12| p.iter().all(|v| v.abs() <= MAX_ABS_COORD);
        if h.objects.len() > self.query.len() || !ok(&h.structure) || !h.objects.iter().all(ok) {
            return Err(RunError::BadPlan);
        }
        Ok(())
    }
}
