//! The firmware's `Observe` handler, run by the host's in-process firmware
//! (`firmware_sim::model_planner::RuntimeFirmware`) and by the Cortex-M firmware alike, so the
//! replies are the same bits on both.
//!
//! [`Model::plan`] on the clouds and the 9-token selection sentence, then the replies in
//! order: `Selection` (one logit per object sent), `Poses` (structure pose, then each query
//! object's contract §5 pose in decoding order), with [`Planning::Best`] a `Scores` reply (the
//! chosen sample and every sample's critic score), one `MoveBy` per query object, `Done`.
//! Everything is computed before the first reply is emitted: an error gives one `Error` reply
//! and nothing else.
//!
//! [`replan`] answers a closed-loop `Replan`: the query objects' poses decoded with the
//! structure frame and the placed objects' poses as the decoder's history, then `Poses` (every
//! query object), one `MoveBy` per object not yet placed, `Done`; no selection.

use crate::motion::move_by;
use crate::wire::{ArmCommand, Reply};
use heapless::Vec;
use structformer_runtime::{
    context_objects, into_slice, History, LoadError, Model, ObjectCloud, Planning, PoseOutput,
    PoseRequest, RunError, Sampling, Score, Table, MAX_OBJECTS,
};

/// Most samples one `Observe` may score ([`Planning::Best`]); the scores are kept for the
/// `Scores` reply (20 bytes each).
pub const MAX_SAMPLES: usize = 64;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ObserveError {
    /// The model file did not load.
    Model(LoadError),
    TooManyObjects(usize),
    Runtime(RunError),
    NoSample,
    QueryMismatch {
        query: usize,
        poses: usize,
    },
    NonFinite {
        object: u16,
    },
    TooManySamples(usize),
    /// A `Replan` names a query object that is not among the objects sent, or twice.
    UnknownQuery {
        object: u16,
    },
}

impl core::fmt::Display for ObserveError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ObserveError::Model(e) => write!(f, "model file: {e}"),
            ObserveError::TooManyObjects(n) => write!(
                f,
                "{n} objects observed, the firmware takes at most {MAX_OBJECTS}"
            ),
            ObserveError::Runtime(e) => write!(f, "runtime: {e}"),
            ObserveError::NoSample => f.write_str("runtime: no pose sample written"),
            ObserveError::QueryMismatch { query, poses } => {
                write!(f, "runtime: {query} query objects but {poses} poses")
            }
            ObserveError::NonFinite { object } => {
                write!(f, "runtime: non-finite placement for object {object}")
            }
            ObserveError::TooManySamples(n) => write!(
                f,
                "{n} samples asked, the firmware scores at most {MAX_SAMPLES}"
            ),
            ObserveError::UnknownQuery { object } => write!(
                f,
                "query object {object} is not among the objects sent, or named twice"
            ),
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
    /// With [`Planning::Best`]: the chosen sample and each sample's score as
    /// `[table, collision, support, structure, total]`; empty otherwise.
    pub best: u32,
    pub scores: Vec<[f32; 5], MAX_SAMPLES>,
    /// `false` for a `Replan`, which answers without a `Selection`.
    pub with_selection: bool,
}

impl Replies {
    /// The `MoveBy` of query object `k` of `p` (input id `id`): its centroid carried to
    /// `T_s t_k`, turned by the yaw part of `R_s R_k`; `NonFinite` if a number is not finite.
    fn push_move(&mut self, id: u16, p: &PoseOutput, k: usize) -> Result<(), ObserveError> {
        let (from, to, yaw) = move_by(&p.structure, &p.objects[k], p.centroids[k]);
        if !from.iter().chain(&to).chain(&[yaw]).all(|v| v.is_finite()) {
            return Err(ObserveError::NonFinite { object: id });
        }
        // capacity MAX_OBJECTS, checked by the callers and the runtime
        let _ = self.moves.push(ArmCommand::MoveBy {
            object: id,
            from,
            to,
            yaw,
        });
        Ok(())
    }

    /// Hands the messages to `emit` in wire order.
    pub fn emit(&self, seq: u32, emit: &mut dyn FnMut(&Reply<'_>)) {
        if self.with_selection {
            emit(&Reply::Selection {
                seq,
                ids: &self.ids,
                logits: &self.logits,
            });
        }
        emit(&Reply::Poses {
            seq,
            structure: self.structure,
            objects: &self.poses,
        });
        if !self.scores.is_empty() {
            emit(&Reply::Scores {
                seq,
                best: self.best,
                scores: &self.scores,
            });
        }
        for &command in &self.moves {
            emit(&Reply::Arm { seq, command });
        }
        emit(&Reply::Done { seq });
    }
}

/// Runs the model on one observation (`ids[i]` names `clouds[i]`). `pose` receives the
/// plan carried out: the one prediction, or with [`Planning::Best`] the sample the critic
/// (on the default table, the simulator's frame) chooses ([`structformer_runtime::Choice`]).
pub fn observe(
    model: &Model<'_>,
    arena: &mut [u8],
    ids: &[u16],
    clouds: &[ObjectCloud<'_>],
    selection: &[u32; 9],
    planning: Planning,
    pose: &mut PoseOutput,
) -> Result<Replies, ObserveError> {
    if clouds.len() > MAX_OBJECTS || ids.len() != clouds.len() {
        return Err(ObserveError::TooManyObjects(clouds.len().max(ids.len())));
    }
    if planning.samples() > MAX_SAMPLES {
        return Err(ObserveError::TooManySamples(planning.samples()));
    }
    let mut scores: Vec<[f32; 5], MAX_SAMPLES> = Vec::new();
    let mut keep = |_: usize, s: &Score| {
        scores
            .push([s.table, s.collision, s.support, s.structure, s.total])
            .map_err(|_| RunError::Internal)
    };
    let out = model
        .plan(
            arena,
            clouds,
            selection,
            planning,
            &Table::default(),
            &mut keep,
            pose,
        )
        .map_err(ObserveError::Runtime)?;
    if out.rearrange.samples == 0 {
        return Err(ObserveError::NoSample);
    }
    let p = &*pose;
    let mut r = Replies {
        structure: p.structure,
        with_selection: true,
        ..Replies::default()
    };
    if matches!(planning, Planning::Best { .. }) {
        r.best = u32::try_from(out.best).unwrap_or(u32::MAX);
        r.scores = scores;
    }
    let out = out.rearrange;
    // capacities equal MAX_OBJECTS, checked above and by the runtime
    let _ = r.ids.extend_from_slice(ids);
    let _ = r.logits.extend_from_slice(&out.selection.logits);
    let n = out.query.len();
    if n != p.objects.len()
        || n != p.centroids.len()
        || out.query.iter().any(|&q| q as usize >= ids.len())
    {
        return Err(ObserveError::QueryMismatch {
            query: n,
            poses: p.objects.len(),
        });
    }
    for (k, &q) in out.query.iter().enumerate() {
        let id = ids[q as usize];
        let _ = r.poses.push((id, p.objects[k]));
        r.push_move(id, p, k)?;
    }
    Ok(r)
}

/// What a closed-loop `Replan` asks: the query objects by id in decoding order, the
/// structure sentence, the structure frame and the placed objects' poses.
#[derive(Clone, Copy, Debug)]
pub struct Replan<'r> {
    pub query: &'r [u16],
    pub structure: &'r [u32; 5],
    pub frame: [f32; 12],
    pub placed: &'r [[f32; 12]],
}

/// Runs a closed-loop `Replan` on one observation (`ids[i]` names `clouds[i]`): the pose
/// network on the query objects, every other object as context (the nearest
/// `max_other_objects` when more are sent, as the pipeline chooses them), with `frame` and
/// `placed` as the decoder's history. The sampling follows `planning` (`One(mode)`: that
/// mode, one prediction; best-of-B: its deterministic candidate). `pose` receives the
/// prediction.
pub fn replan(
    model: &Model<'_>,
    arena: &mut [u8],
    ids: &[u16],
    clouds: &[ObjectCloud<'_>],
    req: &Replan<'_>,
    planning: Planning,
    pose: &mut PoseOutput,
) -> Result<Replies, ObserveError> {
    if clouds.len() > MAX_OBJECTS || ids.len() != clouds.len() || req.query.len() > MAX_OBJECTS {
        return Err(ObserveError::TooManyObjects(clouds.len().max(ids.len())));
    }
    let empty = ObjectCloud {
        xyz: &[],
        rgb: None,
    };
    let mut query = [empty; MAX_OBJECTS];
    let mut is_query = [false; MAX_OBJECTS];
    for (slot, &id) in query.iter_mut().zip(req.query) {
        let i = ids
            .iter()
            .position(|&x| x == id)
            .filter(|&i| !is_query[i])
            .ok_or(ObserveError::UnknownQuery { object: id })?;
        is_query[i] = true;
        *slot = clouds[i];
    }
    let max_others = model
        .pose_config()
        .map_or(0, |c| c.max_other_objects as usize);
    let keep = context_objects(clouds, &is_query[..clouds.len()], max_others);
    let mut others = [empty; MAX_OBJECTS];
    let mut no = 0;
    for (i, c) in clouds.iter().enumerate() {
        if keep & (1 << i) != 0 {
            others[no] = *c;
            no += 1;
        }
    }
    let mode = match planning {
        Planning::One(mode) => mode,
        Planning::Best { .. } => Sampling::Deterministic,
    };
    let nq = req.query.len();
    let request = PoseRequest::new(&query[..nq], &others[..no], req.structure)
        .sampling(mode, 1)
        .placed(History {
            structure: req.frame,
            objects: req.placed,
        });
    let n = model
        .poses(
            arena,
            &request,
            &mut into_slice(core::slice::from_mut(pose)),
        )
        .map_err(ObserveError::Runtime)?;
    if n == 0 {
        return Err(ObserveError::NoSample);
    }
    let p = &*pose;
    if p.objects.len() != nq || p.centroids.len() != nq {
        return Err(ObserveError::QueryMismatch {
            query: nq,
            poses: p.objects.len(),
        });
    }
    let mut r = Replies {
        structure: p.structure,
        ..Replies::default()
    };
    for (k, &id) in req.query.iter().enumerate() {
        let _ = r.poses.push((id, p.objects[k]));
        if k >= req.placed.len() {
            r.push_move(id, p, k)?;
        }
    }
    Ok(r)
}
