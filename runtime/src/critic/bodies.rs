//! The objects of one plan where its execution leaves them: placed clouds moved as a
//! top-down arm moves them ([`Placement`]), staying clouds as observed, each with its
//! bounding box.

use crate::error::RunError;
use crate::limits::{within, MAX_ABS_COORD};
use crate::nets::pose::PoseOutput;
use crate::nets::ObjectCloud;

use super::{Table, CLEARANCE, MAX_BODIES};

/// A placed object's motion as it is executed. The firmware commands relative motions
/// (contract §5, `ArmCommand::MoveBy` in firmware-sim): turn by the heading of `R_s R_k`'s x axis
/// about the observed centroid `c_k`, and carry `c_k` to `T_s t_k`. A top-down grasp cannot
/// tilt an object, and the host never places an object's frame below the table. So the
/// critic scores this motion, not the predicted 6-DoF one: a plan's predicted tilt or a
/// centroid predicted inside the table is never executed (docs/critic.md, "Scoring the plan
/// as the arm executes it"). Nor is a stack placed low: the arm stops lowering an object on
/// the one it is put on ([`Bodies::new`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Cosine and sine of the turn.
    pub cos: f32,
    pub sin: f32,
    /// The observed centroid `c_k`.
    pub from: [f32; 3],
    /// Where `c_k` goes: `T_s t_k`, raised as far as its cloud would otherwise reach below
    /// the table.
    pub to: [f32; 3],
}

impl Placement {
    /// The placement of world motion `k` for a cloud whose lowest observed point is `bottom`.
    fn of(pose: &PoseOutput, k: usize, bottom: f32, table: &Table) -> Option<Self> {
        let (t, from) = (pose.world.get(k)?, *pose.centroids.get(k)?);
        let r = &t.rotation;
        let n = libm::sqrtf(r[0][0] * r[0][0] + r[1][0] * r[1][0]);
        // an x axis turned (near) vertical has no heading: no turn
        let (cos, sin) = if n > 1e-3 {
            (r[0][0] / n, r[1][0] / n)
        } else {
            (1.0, 0.0)
        };
        let mut to = t.apply(&from);
        // the host clamps the object's frame at the table; its lowest observed point stands in
        // for the frame, which the firmware does not see
        let low = bottom - from[2] + to[2];
        if low < table.z {
            to[2] += table.z - low;
        }
        Some(Placement { cos, sin, from, to })
    }

    /// Where point `p` of the object goes.
    pub fn apply(&self, p: &[f32; 3]) -> [f32; 3] {
        let (dx, dy) = (p[0] - self.from[0], p[1] - self.from[1]);
        [
            (self.cos * dx - self.sin * dy) + self.to[0],
            (self.sin * dx + self.cos * dy) + self.to[1],
            (p[2] - self.from[2]) + self.to[2],
        ]
    }
}

/// A placed object's bottom more than this (m) above the table is put on another object, a
/// stack, as the host reads a place (firmware-sim's `ON_TABLE_Z`: it shifts only places below
/// it clear of their neighbours). Below it, a place that enters another object collides.
pub const STACKED: f32 = 0.01;

/// One object: its observed points and, if placed, its motion.
#[derive(Clone, Copy, Debug)]
pub struct Body<'c> {
    pub xyz: &'c [[f32; 3]],
    /// `Some`: placed by this motion (index `k` of the plan); `None`: stays.
    pub placed: Option<Placement>,
    pub lo: [f32; 3],
    pub hi: [f32; 3],
}

/// Every object of a plan: the placed ones first (decoding order), then the staying ones.
#[derive(Debug)]
pub struct Bodies<'c> {
    pub list: heapless::Vec<Body<'c>, MAX_BODIES>,
}

/// Points visited per object when one point of another object probes it (`INNER`) and
/// points of an object that probe (`OUTER`): strides bound the cost of a pair at
/// `OUTER * INNER` distance tests whatever the cloud size.
pub const OUTER: usize = 64;
pub const INNER: usize = 512;

/// The stride visiting at most `k` of `n` points.
pub fn stride(n: usize, k: usize) -> usize {
    n.div_ceil(k).max(1)
}

impl<'c> Bodies<'c> {
    /// `pose` must hold one motion per query cloud (checked by the caller). Placed objects
    /// go down in decoding order; one whose bottom is placed more than `STACKED` above the
    /// table is put on something, and where it enters an object already there (staying, or
    /// placed before it) it rests on that object's top instead (`Body::stack_lift`): the arm
    /// lowers it from above and the place stops on contact.
    pub fn new(
        table: &Table,
        query: &[ObjectCloud<'c>],
        others: &[ObjectCloud<'c>],
        pose: &PoseOutput,
    ) -> Result<Self, RunError> {
        let total = query.len() + others.len();
        if total > MAX_BODIES {
            return Err(RunError::TooManyObjects {
                given: u32::try_from(total).unwrap_or(u32::MAX),
                max: MAX_BODIES as u32,
            });
        }
        for (i, c) in query.iter().chain(others.iter()).enumerate() {
            let object = u16::try_from(i).unwrap_or(u16::MAX);
            if c.xyz.is_empty() {
                return Err(RunError::EmptyObject { object });
            }
            if let Some(j) = c.xyz.iter().position(|p| !within(p, MAX_ABS_COORD)) {
                let point = u32::try_from(j).unwrap_or(u32::MAX);
                let finite = c
                    .xyz
                    .get(j)
                    .is_some_and(|p| p.iter().all(|v| v.is_finite()));
                return Err(if finite {
                    RunError::PointOutOfRange { object, point }
                } else {
                    RunError::NonFinitePoint { object, point }
                });
            }
        }
        // the staying objects first, so that placed ones can rest on them; listed last
        let mut stay: heapless::Vec<Body<'c>, MAX_BODIES> = heapless::Vec::new();
        let mut list: heapless::Vec<Body<'c>, MAX_BODIES> = heapless::Vec::new();
        let order = others
            .iter()
            .enumerate()
            .map(|(j, c)| (query.len() + j, c))
            .chain(query.iter().enumerate());
        for (i, c) in order {
            let placed = if i < query.len() {
                let bottom = c.xyz.iter().fold(f32::MAX, |m, p| m.min(p[2]));
                Some(Placement::of(pose, i, bottom, table).ok_or(RunError::BadPlan)?)
            } else {
                None
            };
            let mut b = Body {
                xyz: c.xyz,
                placed,
                lo: [f32::MAX; 3],
                hi: [f32::MIN; 3],
            };
            b.bound();
            let lift = if b.placed.is_some() {
                stay.iter()
                    .chain(list.iter())
                    .fold(0.0f32, |l, under| l.max(b.stack_lift(under, table)))
            } else {
                0.0
            };
            if let Some(m) = b.placed.as_mut().filter(|_| lift > 0.0) {
                m.to[2] += lift;
                b.bound();
            }
            // capacity checked above
            if b.placed.is_some() {
                list.push(b)
            } else {
                stay.push(b)
            }
            .map_err(|_| RunError::Internal)?;
        }
        for b in stay {
            // capacity checked above (heapless's `extend` would panic instead)
            list.push(b).map_err(|_| RunError::Internal)?;
        }
        Ok(Bodies { list })
    }
}

impl Body<'_> {
    fn bound(&mut self) {
        (self.lo, self.hi) = ([f32::MAX; 3], [f32::MIN; 3]);
        for j in 0..self.xyz.len() {
            let p = self.point(j);
            for ((lo, hi), v) in self.lo.iter_mut().zip(self.hi.iter_mut()).zip(p) {
                *lo = lo.min(v);
                *hi = hi.max(v);
            }
        }
    }

    /// Highest point of this body within `r` of `p` horizontally, if any (strided to
    /// [`INNER`] points).
    pub fn top_near(&self, p: &[f32; 3], r: f32) -> Option<f32> {
        let mut top = None;
        let (mut j, s) = (0, stride(self.xyz.len(), INNER));
        while j < self.xyz.len() {
            let q = self.point(j);
            let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
            if dx * dx + dy * dy <= r * r {
                top = Some(top.map_or(q[2], |t: f32| t.max(q[2])));
            }
            j += s;
        }
        top
    }

    /// How far this body must rise to rest on `under`: 0 unless its bottom lies more than
    /// [`STACKED`] above the table and below `under`'s top, and some of its [`OUTER`] probe
    /// points lie below `under`'s top within [`CLEARANCE`] of them.
    fn stack_lift(&self, under: &Body<'_>, table: &Table) -> f32 {
        if !self.boxes_meet_horizontally(under, CLEARANCE)
            || self.lo[2] <= table.z + STACKED
            || self.lo[2] > under.hi[2]
        {
            return 0.0;
        }
        let mut lift = 0.0f32;
        let (mut j, s) = (0, stride(self.xyz.len(), OUTER));
        while j < self.xyz.len() {
            let p = self.point(j);
            if let Some(top) = under.top_near(&p, CLEARANCE) {
                lift = lift.max(top - p[2]);
            }
            j += s;
        }
        lift
    }

    /// Whether the horizontal extents of `self` and `other`, each grown by `m`, overlap.
    pub fn boxes_meet_horizontally(&self, other: &Body<'_>, m: f32) -> bool {
        self.lo[0] <= other.hi[0] + m
            && other.lo[0] <= self.hi[0] + m
            && self.lo[1] <= other.hi[1] + m
            && other.lo[1] <= self.hi[1] + m
    }

    /// Point `j` where the plan leaves it.
    pub fn point(&self, j: usize) -> [f32; 3] {
        let p = self.xyz.get(j).copied().unwrap_or_default();
        match &self.placed {
            Some(m) => m.apply(&p),
            None => p,
        }
    }

    /// Where a placed body's centroid goes (a staying one's is not needed).
    pub fn centre(&self) -> Option<[f32; 3]> {
        self.placed.map(|m| m.to)
    }
}
