//! Where objects may stand: the work area, planar boxes that must not overlap, and the
//! random collision-free initial scene (the paper's time reversal).

#[allow(unused_imports)]
use super::*;

/// Reachable, visible work area for object placements (robot base at the origin).
pub fn in_work_area(x: f32, y: f32, margin: f32) -> bool {
    let r = x.hypot(y);
    r > 0.33 + margin
        && r < 0.7 - margin
        && y.abs() < 0.38 - margin
        && x > 0.25 + margin
        && x < 0.75 - margin
}

/// Oriented planar box of an object at a pose (centre, half extents, yaw).
#[derive(Clone, Copy, Debug)]
pub(super) struct Obb {
    c: [f32; 2],
    h: [f32; 2],
    yaw: f32,
}

pub(super) fn obb(o: &ObjectSpec, x: f32, y: f32, yaw: f32) -> Obb {
    // planar bounding box in the object frame, centred on its (possibly offset) middle
    let mut lo = [f32::MAX; 2];
    let mut hi = [f32::MIN; 2];
    for p in &o.parts {
        let e = p.half_extents();
        let (s, c) = p.yaw.sin_cos();
        let ex = (c * e[0]).abs() + (s * e[1]).abs();
        let ey = (s * e[0]).abs() + (c * e[1]).abs();
        lo[0] = lo[0].min(p.offset[0] - ex);
        hi[0] = hi[0].max(p.offset[0] + ex);
        lo[1] = lo[1].min(p.offset[1] - ey);
        hi[1] = hi[1].max(p.offset[1] + ey);
    }
    let m = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let (s, c) = yaw.sin_cos();
    Obb {
        c: [x + c * m[0] - s * m[1], y + s * m[0] + c * m[1]],
        h: [(hi[0] - lo[0]) / 2.0, (hi[1] - lo[1]) / 2.0],
        yaw,
    }
}

pub(super) fn obb_overlap(a: &Obb, b: &Obb, margin: f32) -> bool {
    let axes = |o: &Obb| {
        let (s, c) = o.yaw.sin_cos();
        [[c, s], [-s, c]]
    };
    let d = [b.c[0] - a.c[0], b.c[1] - a.c[1]];
    let (aa, ba) = (axes(a), axes(b));
    for ax in aa.iter().chain(ba.iter()) {
        let ra: f32 = (0..2)
            .map(|k| a.h[k] * (aa[k][0] * ax[0] + aa[k][1] * ax[1]).abs())
            .sum();
        let rb: f32 = (0..2)
            .map(|k| b.h[k] * (ba[k][0] * ax[0] + ba[k][1] * ax[1]).abs())
            .sum();
        if (d[0] * ax[0] + d[1] * ax[1]).abs() > ra + rb + margin {
            return false;
        }
    }
    true
}

pub(super) fn obb_in_area(b: &Obb) -> bool {
    let (s, c) = b.yaw.sin_cos();
    [[-1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, 1.0]]
        .iter()
        .all(|k: &[f32; 2]| {
            let (lx, ly) = (k[0] * b.h[0], k[1] * b.h[1]);
            in_work_area(b.c[0] + c * lx - s * ly, b.c[1] + s * lx + c * ly, 0.0)
        })
}

pub(super) fn wrap_pi(a: f32) -> f32 {
    let mut a = a.rem_euclid(TAU);
    if a > PI {
        a -= TAU;
    }
    a
}

/// Random collision-free initial poses for all objects, clear of the goal footprints.
pub(crate) fn initial_layout(
    objs: &[ObjectSpec],
    query: &[usize],
    goals: &[Pose],
    r: &mut Rng,
) -> Result<Vec<Pose>, Reject> {
    let goal_boxes: Vec<Obb> = query
        .iter()
        .zip(goals)
        .map(|(&i, p)| {
            obb(
                &objs[i],
                p.translation.x,
                p.translation.y,
                crate::sim::world::yaw_of(p),
            )
        })
        .collect();
    let mut placed: Vec<Obb> = Vec::new();
    let mut poses = Vec::new();
    for o in objs {
        let mut ok = None;
        for _ in 0..300 {
            let (x, y, yaw) = (
                r.uniform_f32(0.25, 0.75),
                r.uniform_f32(-0.38, 0.38),
                r.uniform_f32(-PI, PI),
            );
            let b = obb(o, x, y, yaw);
            // room for the fingers around every object, and the goals left free
            if obb_in_area(&b)
                && !placed.iter().any(|p| obb_overlap(p, &b, 0.045))
                && !goal_boxes.iter().any(|g| obb_overlap(g, &b, 0.03))
            {
                ok = Some((b, pose_xyz_yaw(x, y, 0.0, yaw)));
                break;
            }
        }
        let (b, p) = ok.ok_or(Reject("no room for the initial scene"))?;
        placed.push(b);
        poses.push(p);
    }
    Ok(poses)
}
