//! Success against the instruction: was the structure the instruction names built?
//!
//! The instruction fixes a structure only to its tokens' bins (position_x and position_y in
//! thirds of the table, rotation in quarter turns, radius in 10 cm steps), so a learned planner
//! cannot be asked to hit the generator's exact goals (`eval`'s goal criteria, used for the
//! oracle). These checks look only at the final poses of the query objects, in decoding
//! order, and at the instruction's tokens:
//!
//! - every structure: its centre (circle, line: mean of the objects; tower: the bottom object;
//!   dinner: the plate) inside the position bins, widened by [`BIN_SLACK`];
//! - circle: every object within [`SHAPE_TOL`] of the mean radius; mean radius in the radius
//!   bin (+- [`BIN_SLACK`]); angular gaps between neighbours within 0.5 to 1.5 of `2 pi / n`;
//!   objects tangent to the circle (yaw = angle + pi/2) within [`YAW_TOL`]. The rotation token
//!   only says where decoding starts on a circle and is not checked;
//! - line: every object within [`SHAPE_TOL`] of the best-fit line; half length in the radius
//!   bin (+- [`BIN_SLACK`]); gaps within 0.5 to 1.5 of their mean; line direction (modulo a
//!   half turn) in the rotation bin (+- [`ROT_SLACK`]); objects turned like the line
//!   (yaw = line direction - pi/2, either way round) within [`YAW_TOL`];
//! - tower: each object within [`TOWER_XY_TOL`] of the one below and resting on it (height
//!   within [`TOWER_Z_TOL`] of the top of the one below; the bottom one on the table);
//! - dinner (table setting): the frame angle fitted to the other objects around the plate in
//!   the rotation bin (+- [`ROT_SLACK`]); each object within [`DINNER_TOL`] of its place in the
//!   setting ([`dinner_offset`]) and turned with the frame within [`YAW_TOL`].
//!
//! Yaw checks respect an object's symmetry (none for round objects, a half turn for two-fold).

use crate::sim::body::ObjectSpec;
use crate::sim::world::yaw_of;
use crate::task::scene::StructureKind;
use crate::task::vocab::Vocab;
use rapier3d::math::Pose;
use std::f32::consts::{PI, TAU};

pub const BIN_SLACK: f32 = 0.03;
pub const ROT_SLACK: f32 = 15.0 * PI / 180.0;
pub const SHAPE_TOL: f32 = 0.02;
pub const YAW_TOL: f32 = 20.0 * PI / 180.0;
pub const TOWER_XY_TOL: f32 = 0.025;
pub const TOWER_Z_TOL: f32 = 0.015;
pub const DINNER_TOL: f32 = 0.03;

/// Place of a table-setting member relative to the plate (structure frame, x forward), for a
/// plate of footprint radius `rp`: the fork on the left, the knife and then the spoon on the
/// right, each along x (head forward) beside the plate, the cup (`_`) beyond the knife's
/// tip. Shared with the scene generator (`scene::goal_layout`), whose footprint check keeps
/// the members 8 mm apart: the knife-spoon gap is 1.0 cm or more for the widest blade and bowl,
/// and the cup's nearest edge is 1.05 cm or more beyond the longest knife's tip (11.35 cm ahead
/// of its middle).
pub fn dinner_offset(class: &str, rp: f32) -> (f32, f32) {
    match class {
        "Plate" => (0.0, 0.0),
        "Fork" => (0.0, rp + 0.04),
        "Knife" => (0.0, -(rp + 0.04)),
        "Spoon" => (0.0, -(rp + 0.085)),
        _ => (rp + 0.125, -(rp + 0.04)),
    }
}

/// The value range a continuous structure token's bin stands for (`"position_x:1"`).
fn bin_range(v: &Vocab, token: &str) -> Option<(f32, f32)> {
    let (ty, b) = token.split_once(':')?;
    let b: usize = b.parse().ok()?;
    let c = v.continuous(ty)?;
    let w = (c.max - c.min) / c.bins as f64;
    Some((
        (c.min + w * b as f64) as f32,
        (c.min + w * (b + 1) as f64) as f32,
    ))
}

fn within(x: f32, (lo, hi): (f32, f32), slack: f32) -> bool {
    x >= lo - slack && x <= hi + slack
}

/// Smallest angle between `a` and `b` modulo `period`.
fn angle_diff(a: f32, b: f32, period: f32) -> f32 {
    let d = (a - b).rem_euclid(period);
    d.min(period - d)
}

/// Whether `a` lies in the angle range (`lo`..`hi`), widened by `slack`, modulo `period`.
fn angle_in(a: f32, (lo, hi): (f32, f32), slack: f32, period: f32) -> bool {
    let mid = 0.5 * (lo + hi);
    angle_diff(a, mid, period) <= 0.5 * (hi - lo) + slack
}

/// Yaw error modulo the object's symmetry (0: round, any yaw is right).
fn yaw_err(spec: &ObjectSpec, yaw: f32, want: f32) -> f32 {
    if spec.symmetry == 0 {
        return 0.0;
    }
    angle_diff(yaw, want, TAU / spec.symmetry as f32)
}

/// Checks the final poses `placed` (query objects in decoding order) against the structure
/// tokens `tokens` (`shape, rotation, position_x, position_y, radius`). Returns the reasons the
/// structure is not the one instructed; empty when it is.
pub fn instruction_failures(
    kind: StructureKind,
    tokens: &[String; 5],
    v: &Vocab,
    placed: &[(&ObjectSpec, Pose)],
) -> Vec<String> {
    let mut f = Vec::new();
    let n = placed.len();
    if n == 0 {
        return vec!["no object placed".into()];
    }
    let (Some(rot), Some(px), Some(py)) = (
        bin_range(v, &tokens[1]),
        bin_range(v, &tokens[2]),
        bin_range(v, &tokens[3]),
    ) else {
        return vec![format!("instruction tokens not understood: {tokens:?}")];
    };
    let xy: Vec<[f32; 2]> = placed
        .iter()
        .map(|(_, p)| [p.translation.x, p.translation.y])
        .collect();
    let mean = [
        xy.iter().map(|p| p[0]).sum::<f32>() / n as f32,
        xy.iter().map(|p| p[1]).sum::<f32>() / n as f32,
    ];
    let centre_in_bins = |c: [f32; 2], what: &str, f: &mut Vec<String>| {
        if !within(c[0], px, BIN_SLACK) || !within(c[1], py, BIN_SLACK) {
            f.push(format!(
                "{what} at ({:.3}, {:.3}) outside the instructed position x {px:.2?} y {py:.2?}",
                c[0], c[1]
            ));
        }
    };
    match kind {
        StructureKind::Circle => {
            centre_in_bins(mean, "circle centre", &mut f);
            let radius = bin_range(v, &tokens[4]);
            let r: Vec<f32> = xy
                .iter()
                .map(|p| (p[0] - mean[0]).hypot(p[1] - mean[1]))
                .collect();
            let rm = r.iter().sum::<f32>() / n as f32;
            if let Some(rb) = radius {
                if !within(rm, rb, BIN_SLACK) {
                    f.push(format!(
                        "circle radius {rm:.3} m outside the instructed {rb:.2?}"
                    ));
                }
            } else {
                f.push(format!("circle without a radius token: {}", tokens[4]));
            }
            if let Some(k) = (0..n).find(|&k| (r[k] - rm).abs() > SHAPE_TOL) {
                f.push(format!(
                    "object {k} off the circle by {:.3} m",
                    (r[k] - rm).abs()
                ));
            }
            if n >= 2 {
                let mut ang: Vec<f32> = xy
                    .iter()
                    .map(|p| (p[1] - mean[1]).atan2(p[0] - mean[0]))
                    .collect();
                ang.sort_by(f32::total_cmp);
                let even = TAU / n as f32;
                for k in 0..n {
                    let gap = if k + 1 < n {
                        ang[k + 1] - ang[k]
                    } else {
                        ang[0] + TAU - ang[k]
                    };
                    if gap < 0.5 * even || gap > 1.5 * even {
                        f.push(format!(
                            "uneven circle: a gap of {:.0} deg (even: {:.0})",
                            gap.to_degrees(),
                            even.to_degrees()
                        ));
                        break;
                    }
                }
            }
            for (k, ((spec, p), c)) in placed.iter().zip(&xy).enumerate() {
                let tangent = (c[1] - mean[1]).atan2(c[0] - mean[0]) + PI / 2.0;
                let e = yaw_err(spec, yaw_of(p), tangent);
                if e > YAW_TOL {
                    f.push(format!(
                        "object {k} ({}) not tangent to the circle: {:.0} deg off",
                        spec.class,
                        e.to_degrees()
                    ));
                }
            }
        }
        StructureKind::Line => {
            centre_in_bins(mean, "line centre", &mut f);
            // principal axis of the positions
            let (mut sxx, mut sxy, mut syy) = (0.0f32, 0.0f32, 0.0f32);
            for p in &xy {
                let (dx, dy) = (p[0] - mean[0], p[1] - mean[1]);
                sxx += dx * dx;
                sxy += dx * dy;
                syy += dy * dy;
            }
            let phi = 0.5 * (2.0 * sxy).atan2(sxx - syy);
            let d = [phi.cos(), phi.sin()];
            let mut along: Vec<f32> = xy
                .iter()
                .map(|p| (p[0] - mean[0]) * d[0] + (p[1] - mean[1]) * d[1])
                .collect();
            for (k, p) in xy.iter().enumerate() {
                let across = (-(p[0] - mean[0]) * d[1] + (p[1] - mean[1]) * d[0]).abs();
                if across > SHAPE_TOL {
                    f.push(format!("object {k} off the line by {across:.3} m"));
                }
            }
            along.sort_by(f32::total_cmp);
            let half = 0.5 * (along[n - 1] - along[0]);
            match bin_range(v, &tokens[4]) {
                Some(rb) if !within(half, rb, BIN_SLACK) => f.push(format!(
                    "line half length {half:.3} m outside the instructed {rb:.2?}"
                )),
                None => f.push(format!("line without a length token: {}", tokens[4])),
                _ => {}
            }
            if n >= 3 {
                let gap_mean = (along[n - 1] - along[0]) / (n - 1) as f32;
                if along
                    .windows(2)
                    .any(|w| w[1] - w[0] < 0.5 * gap_mean || w[1] - w[0] > 1.5 * gap_mean)
                {
                    f.push("unevenly spaced line".into());
                }
            }
            // the generator lays objects along the frame's y axis: direction = rotation + pi/2
            let frame_rot = phi - PI / 2.0;
            if !angle_in(frame_rot, rot, ROT_SLACK, PI) {
                f.push(format!(
                    "line direction {:.0} deg outside the instructed rotation {:.0?} deg",
                    frame_rot.to_degrees(),
                    [rot.0.to_degrees(), rot.1.to_degrees()]
                ));
            }
            for (k, (spec, p)) in placed.iter().enumerate() {
                let e = yaw_err(spec, yaw_of(p), frame_rot).min(yaw_err(
                    spec,
                    yaw_of(p),
                    frame_rot + PI,
                ));
                if e > YAW_TOL {
                    f.push(format!(
                        "object {k} ({}) not turned with the line: {:.0} deg off",
                        spec.class,
                        e.to_degrees()
                    ));
                }
            }
        }
        StructureKind::Tower => {
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_by(|&a, &b| {
                placed[a]
                    .1
                    .translation
                    .z
                    .total_cmp(&placed[b].1.translation.z)
            });
            let base = &placed[order[0]];
            centre_in_bins(xy[order[0]], "tower base", &mut f);
            if base.1.translation.z.abs() > TOWER_Z_TOL {
                f.push(format!(
                    "tower base {:.3} m above the table",
                    base.1.translation.z
                ));
            }
            for w in order.windows(2) {
                let (lo, hi) = (&placed[w[0]], &placed[w[1]]);
                let dxy = (hi.1.translation.truncate() - lo.1.translation.truncate()).length();
                let dz = hi.1.translation.z - (lo.1.translation.z + lo.0.height);
                if dxy > TOWER_XY_TOL || dz.abs() > TOWER_Z_TOL {
                    f.push(format!(
                        "object {} not stacked on object {}: {dxy:.3} m aside, {dz:.3} \
                        m above its top",
                        w[1], w[0]
                    ));
                }
            }
        }
        StructureKind::Dinner => {
            let Some(pi) = placed.iter().position(|(s, _)| s.class == "Plate") else {
                return vec!["table setting without a plate".into()];
            };
            let plate = xy[pi];
            centre_in_bins(plate, "plate", &mut f);
            let rp = placed[pi].0.footprint_radius();
            // frame angle: circular mean of observed minus template directions
            let (mut s, mut c) = (0.0f32, 0.0f32);
            for (k, (spec, _)) in placed.iter().enumerate() {
                let (lx, ly) = dinner_offset(&spec.class, rp);
                if k == pi || lx.hypot(ly) < 1e-6 {
                    continue;
                }
                let a = (xy[k][1] - plate[1]).atan2(xy[k][0] - plate[0]) - ly.atan2(lx);
                s += a.sin();
                c += a.cos();
            }
            let theta = if s == 0.0 && c == 0.0 {
                yaw_of(&placed[pi].1)
            } else {
                s.atan2(c)
            };
            if !angle_in(theta, rot, ROT_SLACK, TAU) {
                f.push(format!(
                    "table setting turned {:.0} deg, outside the instructed rotation {:.0?} deg",
                    theta.to_degrees(),
                    [rot.0.to_degrees(), rot.1.to_degrees()]
                ));
            }
            let (cs, sn) = (theta.cos(), theta.sin());
            for (k, (spec, p)) in placed.iter().enumerate() {
                let (lx, ly) = dinner_offset(&spec.class, rp);
                let want = [plate[0] + cs * lx - sn * ly, plate[1] + sn * lx + cs * ly];
                let d = (xy[k][0] - want[0]).hypot(xy[k][1] - want[1]);
                if d > DINNER_TOL {
                    f.push(format!(
                        "object {k} ({}) {d:.3} m from its place in the setting",
                        spec.class
                    ));
                }
                let e = yaw_err(spec, yaw_of(p), theta);
                if e > YAW_TOL {
                    f.push(format!(
                        "object {k} ({}) not turned with the setting: {:.0} deg off",
                        spec.class,
                        e.to_degrees()
                    ));
                }
            }
        }
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::world::pose_xyz_yaw;
    use crate::task::scene::generate;

    fn goals(kind: StructureKind, seed: u64) -> (crate::task::scene::Scenario, Vec<Pose>) {
        let s = generate(kind, seed, &Vocab::project(), false);
        let g = s.goals.clone();
        (s, g)
    }

    fn check(s: &crate::task::scene::Scenario, poses: &[Pose]) -> Vec<String> {
        let placed: Vec<(&ObjectSpec, Pose)> = s
            .query
            .iter()
            .zip(poses)
            .map(|(&i, p)| (&s.objects[i], *p))
            .collect();
        instruction_failures(
            s.instruction.structure.kind,
            &s.structured.structure,
            &Vocab::project(),
            &placed,
        )
    }

    fn moved(p: &Pose, dx: f32, dy: f32, dyaw: f32) -> Pose {
        pose_xyz_yaw(
            p.translation.x + dx,
            p.translation.y + dy,
            p.translation.z,
            yaw_of(p) + dyaw,
        )
    }

    #[test]
    fn generated_goals_satisfy_their_instruction() {
        for kind in StructureKind::ALL {
            for seed in 0..6 {
                let (s, g) = goals(kind, seed);
                let f = check(&s, &g);
                assert!(f.is_empty(), "{kind:?} seed {seed} ({}): {f:?}", s.text);
            }
        }
    }

    #[test]
    fn broken_structures_fail() {
        for kind in StructureKind::ALL {
            for seed in 0..3 {
                let (s, g) = goals(kind, seed);
                // one object 8 cm out of place: outwards on a circle, across a line, aside
                // elsewhere (sliding along a circle or line only makes it uneven)
                let mut a = g.clone();
                let last = a.len() - 1;
                let st = &s.instruction.structure;
                let dir = match kind {
                    StructureKind::Circle => {
                        (a[last].translation.y - st.y).atan2(a[last].translation.x - st.x)
                    }
                    _ => st.rotation,
                };
                a[last] = moved(&a[last], 0.08 * dir.cos(), 0.08 * dir.sin(), 0.0);
                assert!(
                    !check(&s, &a).is_empty(),
                    "{kind:?} {seed}: displaced object accepted"
                );
                // the whole structure 40 cm away: outside the position bins
                let b: Vec<Pose> = g
                    .iter()
                    .map(|p| moved(p, 0.0, if p.translation.y > 0.0 { -0.4 } else { 0.4 }, 0.0))
                    .collect();
                assert!(
                    !check(&s, &b).is_empty(),
                    "{kind:?} {seed}: shifted structure accepted"
                );
            }
        }
        // a line turned a quarter about its centre (objects kept apart) is the wrong rotation
        let (s, g) = goals(StructureKind::Line, 1);
        let c = g.iter().fold([0.0f32; 2], |a, p| {
            [
                a[0] + p.translation.x / g.len() as f32,
                a[1] + p.translation.y / g.len() as f32,
            ]
        });
        let t: Vec<Pose> = g
            .iter()
            .map(|p| {
                let (dx, dy) = (p.translation.x - c[0], p.translation.y - c[1]);
                pose_xyz_yaw(c[0] - dy, c[1] + dx, p.translation.z, yaw_of(p) + PI / 2.0)
            })
            .collect();
        assert!(
            check(&s, &t).iter().any(|m| m.contains("rotation")),
            "{:?}",
            check(&s, &t)
        );
        // a tower taken apart: the top object on the table beside the others
        let (s, g) = goals(StructureKind::Tower, 2);
        let mut t = g.clone();
        let top = t.len() - 1;
        t[top] = pose_xyz_yaw(
            g[0].translation.x + 0.1,
            g[0].translation.y,
            0.0,
            yaw_of(&g[top]),
        );
        assert!(!check(&s, &t).is_empty());
    }
}
