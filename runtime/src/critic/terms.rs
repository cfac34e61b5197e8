//! The physical terms: on the table, no interpenetration, supported.

use super::bodies::{stride, Bodies, Body, INNER, OUTER};
use super::{Table, CLEARANCE, CONTACT};

/// Per placed object: how far its farthest point lies outside the table's extents. (Below
/// the table it cannot go: its placement is raised onto the table, as the host does.)
pub fn table(t: &Table, bodies: &Bodies<'_>) -> f32 {
    let mut cost = 0.0f32;
    for b in bodies.list.iter().filter(|b| b.placed.is_some()) {
        cost += (t.x[0] - b.lo[0])
            .max(b.hi[0] - t.x[1])
            .max(t.y[0] - b.lo[1])
            .max(b.hi[1] - t.y[1])
            .max(0.0);
    }
    cost
}

/// Boxes (grown by `m` horizontally) overlap.
fn boxes_meet(a: &Body<'_>, b: &Body<'_>, m: f32) -> bool {
    a.boxes_meet_horizontally(b, m) && a.lo[2] <= b.hi[2] && b.lo[2] <= a.hi[2]
}

/// How deep point `p` lies inside body `b`, seen as the solid column between `b`'s bottom
/// and its highest point within [`CLEARANCE`] of `p` horizontally (a partial view shows tops
/// and sides, not undersides). 0 when no point of `b` is that close.
fn depth_in(b: &Body<'_>, p: &[f32; 3]) -> f32 {
    match b.top_near(p, CLEARANCE) {
        Some(top) => (top - p[2]).min(p[2] - b.lo[2]).max(0.0),
        None => 0.0,
    }
}

/// Sum over ordered pairs (placed object `a`, any other object `b`) of the mean, over
/// `a`'s probe points, of how deep each lies inside `b` beyond [`CLEARANCE`].
pub fn collision(bodies: &Bodies<'_>) -> f32 {
    let mut cost = 0.0f32;
    for (ia, a) in bodies
        .list
        .iter()
        .enumerate()
        .filter(|(_, b)| b.placed.is_some())
    {
        let s = stride(a.xyz.len(), OUTER);
        for (ib, b) in bodies.list.iter().enumerate() {
            if ia == ib || !boxes_meet(a, b, CLEARANCE) {
                continue;
            }
            let (mut sum, mut probes) = (0.0f32, 0.0f32);
            let mut j = 0;
            while j < a.xyz.len() {
                let p = a.point(j);
                sum += (depth_in(b, &p) - CLEARANCE).max(0.0);
                probes += 1.0;
                j += s;
            }
            // probes >= 1: clouds are not empty
            cost += sum / probes.max(1.0);
        }
    }
    cost
}

/// Distance from `(x, y)` to the rectangle `[lo, hi]` (0 inside).
fn to_rect(x: f32, y: f32, lo: [f32; 2], hi: [f32; 2]) -> f32 {
    let dx = (lo[0] - x).max(x - hi[0]).max(0.0);
    let dy = (lo[1] - y).max(y - hi[1]).max(0.0);
    libm::sqrtf(dx * dx + dy * dy)
}

/// Per placed object whose bottom is more than [`CONTACT`] above the table: the points of
/// other objects under its footprint within [`CONTACT`] of its bottom are its support; the
/// cost is the horizontal distance from its centroid to their extent, or with no support the
/// drop to the highest surface below it.
pub fn support(t: &Table, bodies: &Bodies<'_>) -> f32 {
    let mut cost = 0.0f32;
    for (io, o) in bodies.list.iter().enumerate() {
        let Some(c) = o.centre() else { continue };
        let bottom = o.lo[2];
        if bottom <= t.z + CONTACT {
            continue;
        }
        let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
        let mut below = t.z;
        for (ib, b) in bodies.list.iter().enumerate() {
            if ib == io {
                continue;
            }
            let s = stride(b.xyz.len(), INNER);
            let mut j = 0;
            while j < b.xyz.len() {
                let q = b.point(j);
                j += s;
                let under =
                    q[0] >= o.lo[0] && q[0] <= o.hi[0] && q[1] >= o.lo[1] && q[1] <= o.hi[1];
                if !under {
                    continue;
                }
                if (q[2] - bottom).abs() <= CONTACT {
                    for ((l, h), v) in lo.iter_mut().zip(hi.iter_mut()).zip(q) {
                        *l = l.min(v);
                        *h = h.max(v);
                    }
                } else if q[2] < bottom {
                    below = below.max(q[2]);
                }
            }
        }
        cost += if lo[0] <= hi[0] {
            to_rect(c[0], c[1], lo, hi)
        } else {
            bottom - below
        };
    }
    cost
}
