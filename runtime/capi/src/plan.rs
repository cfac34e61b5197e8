//! Best of B seeded samples by the runtime's critic (`structformer_runtime::critic`).

use structformer_runtime::{Planning, PoseOutput, RunError, Score, Table};

use crate::model::SfModel;
use crate::ptr::{arena, get, objects, put, tokens};
use crate::status::{status_of, Fail, SfStatus};
use crate::types::{
    pose_out, rearrange_out, SfObject, SfPoseOutput, SfRearrangeOutput, SF_SELECTION_SENTENCE,
};

/// Physical costs (m) closer than this count as equal when a sample would displace the
/// deterministic plan (the runtime's `critic::MARGIN`).
pub const SF_CRITIC_MARGIN: f32 = 0.002;

/// The table in the clouds' frame, for the critic. `sf_table_default` gives the simulator's
/// table-top frame: surface `z` = 0, `x` 0..1 m, `y` -0.5..0.5 m.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct SfTable {
    pub z: f32,
    pub x_min: f32,
    pub x_max: f32,
    pub y_min: f32,
    pub y_max: f32,
}

/// One sample's critic costs (metres, lower is better) and their sum.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct SfScore {
    pub table: f32,
    pub collision: f32,
    pub support: f32,
    pub structure: f32,
    pub total: f32,
}

fn table_in(t: &SfTable) -> Table {
    Table {
        z: t.z,
        x: [t.x_min, t.x_max],
        y: [t.y_min, t.y_max],
    }
}

fn score_out(s: &Score) -> SfScore {
    SfScore {
        table: s.table,
        collision: s.collision,
        support: s.support,
        structure: s.structure,
        total: s.total,
    }
}

/// Writes the default table (the simulator's) to `*out`.
///
/// # Safety
/// `out` valid for one write.
#[no_mangle]
pub unsafe extern "C" fn sf_table_default(out: *mut SfTable) -> i32 {
    let t = Table::default();
    let v = SfTable {
        z: t.z,
        x_min: t.x[0],
        x_max: t.x[1],
        y_min: t.y[0],
        y_max: t.y[1],
    };
    // SAFETY: the function's contract.
    status_of(unsafe { put(out, v) })
}

/// The whole pipeline as `sf_rearrange` with `samples` candidates: candidate 0 is the
/// `SF_SAMPLING_DETERMINISTIC` plan, candidate `b` >= 1 has the bits sample `b` of
/// `SF_SAMPLING_SAMPLED` from `seed` gives. Each is scored by the critic on `table` (null:
/// `sf_table_default`); candidate 0 is kept unless another has physical costs
/// (`table + collision + support`) lower by more than `SF_CRITIC_MARGIN`, and among those the
/// physically best win, then the lowest `total`, the first on a tie. `scores[b]` receives candidate `b`'s score (`scores_len` >= `samples`, else
/// `SF_STATUS_OUTPUT_TOO_SMALL`), `best` the chosen prediction, `out` the selection and the
/// sample count, `*best_index` (if not null) the chosen candidate. The arena size is
/// `sf_model_arena_bytes` (the critic takes none).
///
/// # Safety
/// As `sf_rearrange`; `table` null or valid for one read, `scores` for `scores_len`
/// writes, `best` and `out` for one write each.
#[no_mangle]
pub unsafe extern "C" fn sf_rearrange_best(
    model: *const SfModel,
    arena: *mut u8,
    arena_len: usize,
    objects: *const SfObject,
    num_objects: usize,
    sentence: *const u32,
    seed: u64,
    samples: u32,
    table: *const SfTable,
    scores: *mut SfScore,
    scores_len: usize,
    best: *mut SfPoseOutput,
    out: *mut SfRearrangeOutput,
    best_index: *mut u32,
) -> i32 {
    status_of((|| {
        // SAFETY (all): the function's contract.
        let m = unsafe { get(model) }?;
        let a = unsafe { self::arena(arena, arena_len) }?;
        let objs = unsafe { self::objects(objects, num_objects) }?;
        let s = unsafe { tokens::<SF_SELECTION_SENTENCE>(sentence) }?;
        let t = if table.is_null() {
            Table::default()
        } else {
            table_in(unsafe { get(table) }?)
        };
        if scores.is_null() || best.is_null() || out.is_null() {
            return Err(SfStatus::NullPointer.into());
        }
        if scores_len < samples as usize {
            return Err(RunError::OutputTooSmall {
                needed: samples,
                given: u32::try_from(scores_len).unwrap_or(u32::MAX),
            }
            .into());
        }
        let mut chosen = PoseOutput::default();
        let mut write = |b: usize, sc: &Score| {
            if b >= scores_len {
                return Err(RunError::Internal);
            }
            // SAFETY: `b < scores_len` and `scores` is valid for `scores_len` writes.
            unsafe { scores.add(b).write(score_out(sc)) };
            Ok(())
        };
        let p = m.model.plan(
            a,
            &objs,
            &s,
            Planning::Best { seed, samples },
            &t,
            &mut write,
            &mut chosen,
        )?;
        let res = rearrange_out(&p.rearrange)?;
        unsafe { put(best, pose_out(&chosen)) }?;
        unsafe { put(out, res) }?;
        if !best_index.is_null() {
            unsafe {
                put(
                    best_index,
                    u32::try_from(p.best).map_err(|_| RunError::SizeOverflow)?,
                )
            }?;
        }
        Ok::<(), Fail>(())
    })())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_margin_is_the_runtime_s() {
        assert_eq!(
            super::SF_CRITIC_MARGIN.to_bits(),
            structformer_runtime::critic::MARGIN.to_bits()
        );
    }
}
