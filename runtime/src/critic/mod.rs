//! A deterministic critic of one plan, from the clouds alone: the placed objects'
//! observed clouds moved as the arm executes the plan's motions (`bodies::Placement`: the
//! yaw of each predicted rotation about the observed centroid, the centroid carried to its
//! predicted place, never below the table), the objects that stay where they were seen.
//! Four costs, each in metres, 0 for a plan that satisfies the check:
//!
//! * `table` ([`terms::table`]): how far a placed object reaches outside the table's extents;
//! * `collision` ([`terms::collision`]): interpenetration of a placed object with any other
//!   object (placed or staying), a point-in-column test with [`CLEARANCE`];
//! * `support` ([`terms::support`]): a placed object whose bottom is off the table must rest
//!   on points of other objects within [`CONTACT`] of its bottom, under its mean;
//! * `structure` ([`structure::consistency`]): the predicted positions in the structure frame
//!   form their own shape (equal radii and spacing on a circle, evenly spaced on a line,
//!   one column for a tower).
//!
//! Memory: no arena. Everything lives in fixed-size locals bounded by [`MAX_OBJECTS`]
//! (per body a slice, its executed motion and a bounding box: under 3 KiB for 32 bodies), so the
//! critic can run inside a pose sink while the pose network holds the arena.
//! Bits: f32 arithmetic in fixed loop order and `libm`, so the same plan scores the same bits
//! on every target. A plan that moves anything beyond `limits::MAX_ABS_COORD` scores `f32::MAX` in every
//! term, which keeps every product below overflow; a term that still is not finite scores
//! `f32::MAX` too.

mod bodies;
pub mod structure;
pub mod terms;

use crate::error::RunError;
use crate::language::Shape;
use crate::limits::{within, MAX_ABS_COORD};
use crate::nets::pose::PoseOutput;
use crate::nets::{ObjectCloud, MAX_OBJECTS};

pub use bodies::Bodies;

/// Horizontal radius within which a point counts as over another object's surface, and the
/// depth tolerance of the interpenetration test (m). Below the 8 mm gap the scene generator
/// keeps between footprints, so its own layouts score 0.
pub const CLEARANCE: f32 = 0.006;
/// Vertical band (m) in which an object's bottom counts as resting on the table or on
/// another object's points (depth noise and the unseen underside of a partial view).
pub const CONTACT: f32 = 0.02;

/// The table in the frame of the clouds. The defaults are the simulator's table-top frame
/// (`firmware_sim::frames`, contract §6): surface at z = 0, usable top x 0..1 m forward of the
/// robot base, y -0.5..0.5 m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Table {
    /// Height of the surface.
    pub z: f32,
    /// Forward extent `[min, max]`.
    pub x: [f32; 2],
    /// Lateral extent `[min, max]`.
    pub y: [f32; 2],
}

impl Default for Table {
    fn default() -> Self {
        Table {
            z: 0.0,
            x: [0.0, 1.0],
            y: [-0.5, 0.5],
        }
    }
}

impl Table {
    /// Finite, with non-empty extents, or `BadTable`.
    pub fn check(&self) -> Result<(), RunError> {
        let ok = [self.z, self.x[0], self.x[1], self.y[0], self.y[1]]
            .iter()
            .all(|v| v.is_finite())
            && self.x[0] < self.x[1]
            && self.y[0] < self.y[1];
        if ok {
            Ok(())
        } else {
            Err(RunError::BadTable)
        }
    }
}

/// One plan's costs (m; lower is better) and their sum.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Score {
    pub table: f32,
    pub collision: f32,
    pub support: f32,
    pub structure: f32,
    /// `table + collision + support + structure`.
    pub total: f32,
}

/// A finite cost: overflow (only from absurd but finite inputs) becomes the worst score.
fn finite(v: f32) -> f32 {
    if v.is_finite() {
        v
    } else {
        f32::MAX
    }
}

/// Scores `pose` as a plan for the `query` clouds (decoding order, `pose.world[k]` moves
/// `query[k]`) with `others` staying put, as the structure `shape` (`None`: unknown, no
/// consistency term). Fails with `BadTable`, `BadPlan` (the pose does
/// not match the query count, or holds a non-finite number), `TooManyObjects`,
/// `EmptyObject`, `NonFinitePoint` or `PointOutOfRange` (as the networks).
pub fn score(
    table: &Table,
    query: &[ObjectCloud<'_>],
    others: &[ObjectCloud<'_>],
    pose: &PoseOutput,
    shape: Option<Shape>,
) -> Result<Score, RunError> {
    table.check()?;
    let n = query.len();
    if n != pose.world.len() || n != pose.objects.len() || n != pose.centroids.len() {
        return Err(RunError::BadPlan);
    }
    let fin = |v: &[f32]| v.iter().all(|x| x.is_finite());
    let pose_ok = fin(&pose.structure)
        && pose.objects.iter().all(|p| fin(p))
        && pose.centroids.iter().all(|c| fin(c))
        && pose
            .world
            .iter()
            .all(|t| fin(&t.translation) && t.rotation.iter().all(|r| fin(r)));
    if !pose_ok {
        return Err(RunError::BadPlan);
    }
    // Beyond these the plan is off any table; bounding them keeps every product below
    // overflow (points are bounded the same way in `Bodies::new`).
    let rot_ok = |r: &[f32; 3]| within(r, 1.001);
    let in_range = pose
        .world
        .iter()
        .all(|t| within(&t.translation, MAX_ABS_COORD) && t.rotation.iter().all(rot_ok))
        && pose
            .objects
            .iter()
            .all(|o| within(&[o[0], o[1], o[2]], MAX_ABS_COORD))
        && pose.centroids.iter().all(|c| within(c, MAX_ABS_COORD));
    let bodies = Bodies::new(table, query, others, pose)?;
    if !in_range {
        let w = f32::MAX;
        return Ok(Score {
            table: w,
            collision: w,
            support: w,
            structure: w,
            total: w,
        });
    }
    let table_cost = finite(terms::table(table, &bodies));
    let collision = finite(terms::collision(&bodies));
    let support = finite(terms::support(table, &bodies));
    let structure = finite(structure::consistency(shape, pose));
    let total = finite(((table_cost + collision) + support) + structure);
    Ok(Score {
        table: table_cost,
        collision,
        support,
        structure,
        total,
    })
}

impl Score {
    /// The physical costs, `table + collision + support`: what the critic can judge
    /// (the structure term cannot see an object's yaw, see [`Choice`]).
    pub fn physical(&self) -> f32 {
        finite((self.table + self.collision) + self.support)
    }
}

/// Physical costs (m) closer than this count as equal when a sample would displace the
/// deterministic plan: differences below the clouds' resolution (the simulated depth camera's
/// noise alone is 0.5 mm + 1 mm x depth^2, 1.0-1.5 mm over the table) are not evidence.
pub const MARGIN: f32 = 0.002;

/// Best-of-B's choice among candidates offered in order, candidate 0 the deterministic
/// plan. A later candidate displaces candidate 0 only with physical costs lower by more
/// than [`MARGIN`]; among those the lowest physical costs win, then the lowest total, the
/// first on a tie. So a plan is never traded for a dropout sample on the structure term
/// alone, nor on noise: the samples' yaw noise, which no term sees, cost more episodes than
/// a lower structure term gained (docs/critic.md).
#[derive(Clone, Copy, Debug, Default)]
pub struct Choice {
    best: Option<(usize, f32, f32)>,
    /// Candidate 0's physical costs less [`MARGIN`]: what a sample must beat.
    bar: f32,
}

impl Choice {
    /// Offers candidate `index` (offered in increasing order, 0 first); true if it is now
    /// the choice.
    pub fn offer(&mut self, index: usize, s: &Score) -> bool {
        let (p, t) = (s.physical(), s.total);
        let take = match self.best {
            None => {
                self.bar = p - MARGIN;
                true
            }
            Some((b, bp, bt)) => p < self.bar && (b == 0 || p < bp || (p == bp && t < bt)),
        };
        if take {
            self.best = Some((index, p, t));
        }
        take
    }

    /// The chosen index, `None` before any offer.
    pub fn index(&self) -> Option<usize> {
        self.best.map(|(i, _, _)| i)
    }
}

/// [`Choice`] over `scores` (index 0 the deterministic plan), `None` if empty.
pub fn best(scores: &[Score]) -> Option<usize> {
    let mut c = Choice::default();
    for (i, s) in scores.iter().enumerate() {
        c.offer(i, s);
    }
    c.index()
}

/// Most objects (placed plus staying) one critic call sees.
pub const MAX_BODIES: usize = 2 * MAX_OBJECTS;

#[cfg(test)]
mod tests;
