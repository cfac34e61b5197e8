//! The firmware's `Observe` handler, run by the host's in-process firmware
//! (`firmware_sim::model_planner::RuntimeFirmware`) and by the Cortex-M firmware alike, so the
//! replies are the same bits on both.
//!
//! [`Model::rearrange`] on the clouds and the 9-token selection sentence, then the replies in
//! order: `Selection` (one logit per object sent), `Poses` (structure pose, then each query
//! object's SPEC 5 pose in decoding order), one `MoveBy` per query object, `Done`. Everything
//! is computed before the first reply is emitted: an error gives one `Error` reply and nothing
//! else.

use crate::motion::move_by;
use crate::wire::{ArmCommand, Reply};
use heapless::Vec;
use structformer_runtime::{Error, Model, ObjectCloud, PoseOutput, Sampling, MAX_OBJECTS};

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ObserveError {
    /// The model file did not load.
    Model(Error),
    TooManyObjects(usize),
    Runtime(Error),
    NoSample,
    QueryMismatch { query: usize, poses: usize },
    NonFinite { object: u16 },
}

impl core::fmt::Display for ObserveError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ObserveError::Model(e) => write!(f, "model file: {e}"),
            ObserveError::TooManyObjects(n) => write!(f, "{n} objects observed, the firmware takes at most {MAX_OBJECTS}"),
            ObserveError::Runtime(e) => write!(f, "runtime: {e}"),
            ObserveError::NoSample => f.write_str("runtime: no pose sample written"),
            ObserveError::QueryMismatch { query, poses } => write!(f, "runtime: {query} query objects but {poses} poses"),
            ObserveError::NonFinite { object } => write!(f, "runtime: non-finite placement for object {object}"),
        }
    }
}

/// The replies to one `Observe`, before they are sent.
#[derive(Clone, Debug, Default)]
pub struct Replies {
    pub ids: Vec<u16, MAX_OBJECTS>,
    pub logits: Vec<f32, MAX_OBJECTS>,
    pub structure: [f32; 12],
    pub poses: Vec<(u16, [f32; 12]), MAX_OBJECTS>,
    pub moves: Vec<ArmCommand, MAX_OBJECTS>,
}

impl Replies {
    /// Hands the messages to `emit` in wire order.
    pub fn emit(&self, seq: u32, emit: &mut dyn FnMut(&Reply<'_>)) {
        emit(&Reply::Selection { seq, ids: &self.ids, logits: &self.logits });
        emit(&Reply::Poses { seq, structure: self.structure, objects: &self.poses });
        for &command in &self.moves {
            emit(&Reply::Arm { seq, command });
        }
        emit(&Reply::Done { seq });
    }
}

/// Runs the model on one observation (`ids[i]` names `clouds[i]`). `pose` receives the
/// pose sample (one: deterministic or one seeded dropout sample).
pub fn observe(
    model: &Model<'_>,
    arena: &mut [u8],
    ids: &[u16],
    clouds: &[ObjectCloud<'_>],
    selection: &[u32; 9],
    sampling: Sampling,
    pose: &mut [PoseOutput; 1],
) -> Result<Replies, ObserveError> {
    if clouds.len() > MAX_OBJECTS || ids.len() != clouds.len() {
        return Err(ObserveError::TooManyObjects(clouds.len().max(ids.len())));
    }
    let out = model.rearrange(arena, clouds, selection, sampling, pose).map_err(ObserveError::Runtime)?;
    if out.samples == 0 {
        return Err(ObserveError::NoSample);
    }
    let p = &pose[0];
    let mut r = Replies { structure: p.structure, ..Replies::default() };
    // capacities equal MAX_OBJECTS, checked above and by the runtime
    let _ = r.ids.extend_from_slice(ids);
    let _ = r.logits.extend_from_slice(&out.selection.logits);
    let n = out.query.len();
    if n != p.objects.len() || n != p.centroids.len() || out.query.iter().any(|&q| q as usize >= ids.len()) {
        return Err(ObserveError::QueryMismatch { query: n, poses: p.objects.len() });
    }
    for (k, &q) in out.query.iter().enumerate() {
        let id = ids[q as usize];
        let (from, to, yaw) = move_by(&p.structure, &p.objects[k], p.centroids[k]);
        if !from.iter().chain(&to).chain(&[yaw]).all(|v| v.is_finite()) {
            return Err(ObserveError::NonFinite { object: id });
        }
        let _ = r.poses.push((id, p.objects[k]));
        let _ = r.moves.push(ArmCommand::MoveBy { object: id, from, to, yaw });
    }
    Ok(r)
}
