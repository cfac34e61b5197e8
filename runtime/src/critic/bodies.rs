//! The objects of one plan where the plan leaves them: placed clouds moved by their world
//! motion, staying clouds as observed, each with its bounding box.

use crate::error::RunError;
use crate::limits::{within, MAX_ABS_COORD};
use crate::nets::pose::PoseOutput;
use crate::nets::ObjectCloud;
use crate::rotation::Transform;

use super::MAX_BODIES;

/// One object: its observed points and, if placed, the index of its motion.
#[derive(Clone, Copy, Debug)]
pub struct Body<'c> {
    pub xyz: &'c [[f32; 3]],
    /// `Some(k)`: moved by `pose.world[k]`.
    pub placed: Option<usize>,
    pub lo: [f32; 3],
    pub hi: [f32; 3],
}

/// Every object of a plan: the placed ones first (decoding order), then the staying ones.
#[derive(Debug)]
pub struct Bodies<'c, 'p> {
    pub list: heapless::Vec<Body<'c>, MAX_BODIES>,
    pub pose: &'p PoseOutput,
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

impl<'c, 'p> Bodies<'c, 'p> {
    pub fn new(query: &[ObjectCloud<'c>], others: &[ObjectCloud<'c>], pose: &'p PoseOutput) -> Result<Self, RunError> {
        let total = query.len() + others.len();
        if total > MAX_BODIES {
            return Err(RunError::TooManyObjects { given: u32::try_from(total).unwrap_or(u32::MAX), max: MAX_BODIES as u32 });
        }
        let mut list = heapless::Vec::new();
        for (i, c) in query.iter().chain(others.iter()).enumerate() {
            let object = u16::try_from(i).unwrap_or(u16::MAX);
            if c.xyz.is_empty() {
                return Err(RunError::EmptyObject { object });
            }
            if let Some(j) = c.xyz.iter().position(|p| !within(p, MAX_ABS_COORD)) {
                let point = u32::try_from(j).unwrap_or(u32::MAX);
                let finite = c.xyz.get(j).is_some_and(|p| p.iter().all(|v| v.is_finite()));
                return Err(if finite { RunError::PointOutOfRange { object, point } } else { RunError::NonFinitePoint { object, point } });
            }
            let placed = (i < query.len()).then_some(i);
            let mut b = Body { xyz: c.xyz, placed, lo: [f32::MAX; 3], hi: [f32::MIN; 3] };
            for j in 0..c.xyz.len() {
                let p = point(pose, &b, j);
                for ((lo, hi), v) in b.lo.iter_mut().zip(b.hi.iter_mut()).zip(p) {
                    *lo = lo.min(v);
                    *hi = hi.max(v);
                }
            }
            // capacity checked above
            list.push(b).map_err(|_| RunError::Internal)?;
        }
        Ok(Bodies { list, pose })
    }

    /// Point `j` of body `b` where the plan leaves it.
    pub fn point(&self, b: &Body<'_>, j: usize) -> [f32; 3] {
        point(self.pose, b, j)
    }

    /// Where the plan puts placed body `b`'s centroid (its mean for a staying one is not
    /// needed).
    pub fn centre(&self, b: &Body<'_>) -> Option<[f32; 3]> {
        let k = b.placed?;
        let t: &Transform = self.pose.world.get(k)?;
        Some(t.apply(self.pose.centroids.get(k)?))
    }
}

fn point(pose: &PoseOutput, b: &Body<'_>, j: usize) -> [f32; 3] {
    let p = b.xyz.get(j).copied().unwrap_or_default();
    match b.placed.and_then(|k| pose.world.get(k)) {
        Some(t) => t.apply(&p),
        None => p,
    }
}
