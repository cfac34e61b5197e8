//! Goal arrangements for circle, line, tower and table setting, validated in the physics
//! engine.

#[allow(unused_imports)]
use super::*;

/// Ranges an instructed scene's structure parameters must fall in (the bins its sentence
/// names); `None`: the generator's own range. Unbounded, the draws are exactly the generator's.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LayoutBounds {
    pub rotation: Option<(f32, f32)>,
    pub x: Option<(f32, f32)>,
    pub y: Option<(f32, f32)>,
    pub radius: Option<(f32, f32)>,
}

/// A draw in `bound`, else in `[lo, hi)`.
pub(super) fn draw_in(r: &mut Rng, bound: Option<(f32, f32)>, lo: f32, hi: f32) -> f32 {
    let (lo, hi) = bound.unwrap_or((lo, hi));
    r.uniform_f32(lo, hi)
}

/// Goal poses (object frames) for the structure, before physical validation.
pub(crate) fn goal_layout(
    kind: StructureKind,
    objs: &[&ObjectSpec],
    r: &mut Rng,
    b: &LayoutBounds,
) -> Result<(StructureParams, Vec<Pose>), Reject> {
    let rot = draw_in(r, b.rotation, -PI, PI);
    let n = objs.len();
    let fp: Vec<f32> = objs.iter().map(|o| o.footprint_radius()).collect();
    let (cs, sn) = (rot.cos(), rot.sin());
    let frame = |x: f32, y: f32, lx: f32, ly: f32| (x + cs * lx - sn * ly, y + sn * lx + cs * ly);
    let (cx, cy) = (draw_in(r, b.x, 0.4, 0.62), draw_in(r, b.y, -0.22, 0.22));
    let mut poses = Vec::new();
    let radius = match kind {
        StructureKind::Circle => {
            // chord between neighbours must clear their footprints
            let need = (0..n).map(|k| fp[k] + fp[(k + 1) % n]).fold(0.0, f32::max) + 0.02;
            let rmin = (need / (2.0 * (PI / n as f32).sin())).max(0.08);
            if rmin > 0.2 {
                return Err(Reject("circle too large"));
            }
            let rad = match b.radius {
                None => r.uniform_f32(rmin, (rmin * 1.3).min(0.22)),
                Some((lo, hi)) => {
                    let (lo, hi) = (lo.max(rmin), hi.min(0.22));
                    if lo >= hi {
                        return Err(Reject("circle does not fit the size"));
                    }
                    r.uniform_f32(lo, hi)
                }
            };
            for k in 0..n {
                let th = rot + TAU * k as f32 / n as f32;
                let (x, y) = (cx + rad * th.cos(), cy + rad * th.sin());
                poses.push(pose_xyz_yaw(x, y, 0.0, wrap_pi(th + PI / 2.0)));
            }
            Some(rad)
        }
        StructureKind::Line => {
            // objects across the line direction, spaced to clear each other
            let spacing = (0..n - 1)
                .map(|k| objs[k].planar_half_extents()[1] + objs[k + 1].planar_half_extents()[1])
                .fold(0.0, f32::max)
                + 0.035;
            let need = spacing * (n - 1) as f32 / 2.0;
            let half = match b.radius {
                None => need * r.uniform_f32(1.0, 1.25),
                Some((lo, hi)) => {
                    let (lo, hi) = (lo.max(need), hi.min(0.24));
                    if lo >= hi {
                        return Err(Reject("line does not fit the size"));
                    }
                    r.uniform_f32(lo, hi)
                }
            };
            if half > 0.24 {
                return Err(Reject("line too long"));
            }
            for k in 0..n {
                let t = -half + 2.0 * half * k as f32 / (n - 1) as f32;
                let (x, y) = frame(cx, cy, 0.0, t);
                poses.push(pose_xyz_yaw(x, y, 0.0, rot));
            }
            Some(half)
        }
        StructureKind::Tower => {
            let mut z = 0.0;
            for o in objs {
                if !o.flat_top {
                    return Err(Reject("tower member without a flat top"));
                }
                poses.push(pose_xyz_yaw(cx, cy, z, rot));
                z += o.height;
            }
            None
        }
        StructureKind::Dinner => {
            // the plate's footprint sets the layout (query objects come in scene-index order)
            let rp = objs
                .iter()
                .find(|o| o.class == "Plate")
                .ok_or(Reject("table setting without a plate"))?
                .footprint_radius();
            for o in objs {
                let (lx, ly) = crate::task::criteria::dinner_offset(&o.class, rp);
                let (x, y) = frame(cx, cy, lx, ly);
                poses.push(pose_xyz_yaw(x, y, 0.0, rot));
            }
            None
        }
    };
    // footprints inside the work area and (except the tower) apart from each other
    let boxes: Vec<Obb> = objs
        .iter()
        .zip(&poses)
        .map(|(o, p)| {
            obb(
                o,
                p.translation.x,
                p.translation.y,
                crate::sim::world::yaw_of(p),
            )
        })
        .collect();
    if !boxes.iter().all(obb_in_area) {
        return Err(Reject("structure leaves the work area"));
    }
    if kind != StructureKind::Tower {
        for i in 0..n {
            for j in i + 1..n {
                if obb_overlap(&boxes[i], &boxes[j], 0.008) {
                    return Err(Reject("structure members overlap"));
                }
            }
        }
    }
    Ok((
        StructureParams {
            kind,
            rotation: rot,
            x: cx,
            y: cy,
            radius,
        },
        poses,
    ))
}

/// Settles objects at `poses` in a fresh world; returns the settled poses or rejects if
/// anything moved, tipped or interpenetrates.
pub fn settle(objs: &[&ObjectSpec], poses: &[Pose], secs: f32) -> Result<Vec<Pose>, Reject> {
    let mut w = World::new(&kin::Q_HOME);
    for (o, p) in objs.iter().zip(poses) {
        let mut p = *p;
        p.translation.z += 0.001;
        w.add_object(o, p);
    }
    w.run((secs / crate::sim::world::DT) as usize);
    let mut out = Vec::new();
    for (i, p) in poses.iter().enumerate() {
        let q = w.object_pose(i);
        let (v, av) = w.object_speed(i);
        if (q.translation - p.translation).length() > 0.006 || tilt_of(&q) > 0.05 {
            return Err(Reject("unstable: moved while settling"));
        }
        if v > 0.01 || av > 0.1 {
            return Err(Reject("unstable: still moving"));
        }
        if w.max_penetration(i) > 0.003 {
            return Err(Reject("interpenetration"));
        }
        out.push(q);
    }
    Ok(out)
}
