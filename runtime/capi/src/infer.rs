//! Inference calls: selection, pose generation (deterministic or B seeded samples), the
//! whole rearrangement pipeline, and one object's encoding.

use structformer_runtime::{History, PoseOutput, PoseRequest, RunError, Sampling};

use crate::model::{kind, SfModel};
use crate::ptr::{arena, get, objects, put, tokens};
use crate::status::{status_of, Fail, SfStatus};
use crate::types::{
    pose_out, rearrange_out, selection_out, SfEncoded, SfHistory, SfObject, SfPoseOutput,
    SfRearrangeOutput, SF_SAMPLING_DETERMINISTIC, SF_SAMPLING_SAMPLED, SF_SELECTION_SENTENCE,
    SF_STRUCTURE_SENTENCE,
};

fn sampling(mode: u32, seed: u64) -> Result<Sampling, Fail> {
    match mode {
        SF_SAMPLING_DETERMINISTIC => Ok(Sampling::Deterministic),
        SF_SAMPLING_SAMPLED => Ok(Sampling::Sampled { seed }),
        _ => Err(SfStatus::InvalidArgument.into()),
    }
}

/// A sink writing prediction `b` to `out[b]` (`out` valid for `len` writes).
fn writer(
    out: *mut SfPoseOutput,
    len: usize,
) -> impl FnMut(usize, &PoseOutput) -> Result<(), RunError> {
    move |b, p| {
        if b >= len {
            return Err(RunError::Internal);
        }
        // SAFETY: `b < len` and `out` is valid for `len` writes (checked non-null by the
        // caller of `writer`).
        unsafe { out.add(b).write(pose_out(p)) };
        Ok(())
    }
}

/// Selection network: which of the `num_objects` objects the 9-token `sentence` refers to.
///
/// # Safety
/// `model` from `sf_model_load`; `arena` valid for `arena_len` bytes (not shared with a
/// concurrent call); `objects` valid for `num_objects` elements (each as `SfObject` says);
/// `sentence` for 9 reads; `out` for one write.
#[no_mangle]
pub unsafe extern "C" fn sf_select(
    model: *const SfModel,
    arena: *mut u8,
    arena_len: usize,
    objects: *const SfObject,
    num_objects: usize,
    sentence: *const u32,
    out: *mut crate::types::SfSelectionOutput,
) -> i32 {
    status_of((|| {
        // SAFETY (all): the function's contract.
        let m = unsafe { get(model) }?;
        let a = unsafe { self::arena(arena, arena_len) }?;
        let objs = unsafe { self::objects(objects, num_objects) }?;
        let s = unsafe { tokens::<SF_SELECTION_SENTENCE>(sentence) }?;
        if out.is_null() {
            return Err(SfStatus::NullPointer.into());
        }
        let r = m.model.select(a, &objs, &s)?;
        unsafe { put(out, selection_out(&r)) }
    })())
}

/// Pose generator for `num_query` query objects (decoding order) with `num_others` context
/// objects and the 5-token structure `sentence`. `mode` `SF_SAMPLING_DETERMINISTIC` writes
/// `out[0]` (`out_len` >= 1); `SF_SAMPLING_SAMPLED` writes `out_len` samples from `seed`
/// (memory does not depend on `out_len`). `*written` (if not null) receives the count.
///
/// # Safety
/// As `sf_select`; `query`/`others` valid for their counts (`others` may be null when
/// `num_others` is 0), `sentence` for 5 reads, `out` for `out_len` writes.
#[no_mangle]
pub unsafe extern "C" fn sf_generate_poses(
    model: *const SfModel,
    arena: *mut u8,
    arena_len: usize,
    query: *const SfObject,
    num_query: usize,
    others: *const SfObject,
    num_others: usize,
    sentence: *const u32,
    mode: u32,
    seed: u64,
    out: *mut SfPoseOutput,
    out_len: usize,
    written: *mut usize,
) -> i32 {
    let call = PoseCall {
        model,
        arena,
        arena_len,
        query,
        num_query,
        others,
        num_others,
        sentence,
        mode,
        seed,
        out,
        out_len,
        written,
    };
    // SAFETY: the function's contract is the call's
    status_of(unsafe { call.run(None) })
}

/// Closed-loop pose generation: `sf_generate_poses` with the structure frame and the first
/// `history->num_placed` query objects' poses given (where those objects now are) instead of
/// predicted; the decoder takes them as its history and predicts the remaining objects,
/// each output repeating the given poses. With `num_placed` 0 and the structure of an earlier
/// deterministic output, the result is that output's bits. `SF_STATUS_BAD_PLAN` when
/// `num_placed` exceeds `num_query` or a given value is not finite or beyond 1e4.
///
/// # Safety
/// As `sf_generate_poses`; `history` valid for one read.
#[no_mangle]
pub unsafe extern "C" fn sf_generate_poses_placed(
    model: *const SfModel,
    arena: *mut u8,
    arena_len: usize,
    query: *const SfObject,
    num_query: usize,
    others: *const SfObject,
    num_others: usize,
    sentence: *const u32,
    mode: u32,
    seed: u64,
    history: *const SfHistory,
    out: *mut SfPoseOutput,
    out_len: usize,
    written: *mut usize,
) -> i32 {
    let call = PoseCall {
        model,
        arena,
        arena_len,
        query,
        num_query,
        others,
        num_others,
        sentence,
        mode,
        seed,
        out,
        out_len,
        written,
    };
    // SAFETY: the function's contract is the call's, and `history`'s
    status_of(unsafe { call.run(Some(history)) })
}

/// The arguments of `sf_generate_poses` and `sf_generate_poses_placed`.
struct PoseCall {
    model: *const SfModel,
    arena: *mut u8,
    arena_len: usize,
    query: *const SfObject,
    num_query: usize,
    others: *const SfObject,
    num_others: usize,
    sentence: *const u32,
    mode: u32,
    seed: u64,
    out: *mut SfPoseOutput,
    out_len: usize,
    written: *mut usize,
}

impl PoseCall {
    /// Runs the pose network, with `history` (null: `NullPointer`) in the closed loop.
    ///
    /// # Safety
    /// As `sf_generate_poses`; `history`, when given, valid for one read.
    unsafe fn run(&self, history: Option<*const SfHistory>) -> Result<(), Fail> {
        // SAFETY (all): the caller's contract.
        let m = unsafe { get(self.model) }?;
        let a = unsafe { arena(self.arena, self.arena_len) }?;
        let q = unsafe { objects(self.query, self.num_query) }?;
        let o = unsafe { objects(self.others, self.num_others) }?;
        let s = unsafe { tokens::<SF_STRUCTURE_SENTENCE>(self.sentence) }?;
        let mode = sampling(self.mode, self.seed)?;
        if self.out.is_null() {
            return Err(SfStatus::NullPointer.into());
        }
        let mut req = PoseRequest::new(&q, &o, &s).sampling(mode, self.out_len);
        if let Some(h) = history {
            let h = unsafe { get(h) }?;
            let placed = h
                .objects
                .get(..h.num_placed as usize)
                .ok_or(RunError::BadPlan)?;
            req = req.placed(History {
                structure: h.structure,
                objects: placed,
            });
        }
        let n = m
            .model
            .poses(a, &req, &mut writer(self.out, self.out_len))?;
        if !self.written.is_null() {
            unsafe { put(self.written, n) }?;
        }
        Ok(())
    }
}

/// The whole pipeline: selection on all objects with the 9-token `sentence`, then pose
/// generation for the selected objects (input order) with the others as context and the
/// sentence's first 5 tokens. Pose predictions go to `poses` as in `sf_generate_poses`;
/// `out` receives the selection, the query indices and the number of predictions.
///
/// # Safety
/// As `sf_select` and `sf_generate_poses`.
#[no_mangle]
pub unsafe extern "C" fn sf_rearrange(
    model: *const SfModel,
    arena: *mut u8,
    arena_len: usize,
    objects: *const SfObject,
    num_objects: usize,
    sentence: *const u32,
    mode: u32,
    seed: u64,
    poses: *mut SfPoseOutput,
    poses_len: usize,
    out: *mut SfRearrangeOutput,
) -> i32 {
    status_of((|| {
        // SAFETY (all): the function's contract.
        let m = unsafe { get(model) }?;
        let a = unsafe { self::arena(arena, arena_len) }?;
        let objs = unsafe { self::objects(objects, num_objects) }?;
        let s = unsafe { tokens::<SF_SELECTION_SENTENCE>(sentence) }?;
        let mode = sampling(mode, seed)?;
        if poses.is_null() || out.is_null() {
            return Err(SfStatus::NullPointer.into());
        }
        let r = m
            .model
            .rearrange(a, &objs, &s, mode, poses_len, &mut writer(poses, poses_len))?;
        unsafe { put(out, rearrange_out(&r)?) }
    })())
}

/// One network's point cloud transformer on one object: its centre and 256-d feature
/// (what the pipeline computes once per object).
///
/// # Safety
/// As `sf_select`; `object` valid for one read, `out` for one write.
#[no_mangle]
pub unsafe extern "C" fn sf_encode_object(
    model: *const SfModel,
    arena: *mut u8,
    arena_len: usize,
    kind: u32,
    object: *const SfObject,
    out: *mut SfEncoded,
) -> i32 {
    status_of((|| {
        // SAFETY (all): the function's contract.
        let m = unsafe { get(model) }?;
        let a = unsafe { self::arena(arena, arena_len) }?;
        let k = self::kind(kind)?;
        let o = unsafe { crate::ptr::object(get(object)?) }?;
        if out.is_null() {
            return Err(SfStatus::NullPointer.into());
        }
        let e = m.model.encode_object(a, k, &o)?;
        unsafe {
            put(
                out,
                SfEncoded {
                    center: e.center,
                    feature: e.feature,
                },
            )
        }
    })())
}
