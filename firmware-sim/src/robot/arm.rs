//! Arm skills on the simulated Panda: joint-space and Cartesian motions through IK (every
//! set point goes to the joint motors; nothing teleports), top-down grasp selection from a
//! point cloud, closing by force, and the pick-and-place protocol of the paper (place at the
//! target pose plus 3 cm and release), with a retreat.
//!
//! [`pick_and_place`] takes the scene camera's grasp only to get above the object; there a
//! downward wrist camera ([`wrist_view`]) images the object and its neighbours, and the grasp
//! is chosen among the object's narrow closing directions, slid along it and turned half a
//! turn, so that the open hand clears the neighbours at both ends and the wrist reaches
//! both ends; where none clears them, a flat object is also grasped at an angle across it.
//! An object whose turn would take the wrist near the end of its range is turned in two
//! goes, the first put down where its footprint is clear. The release still happens 3 cm
//! above the target; the grip force ramps down before the fingers open
//! ([`Controller::release`]).

use crate::kin;
use crate::sim::tag::ColliderTag;
use crate::sim::world::{World, DT};
use log::debug;
use rapier3d::math::{Pose, Rotation, Vector};

/// Grasp force per finger (N).
pub const GRASP_FORCE: f32 = 15.0;
/// Time over which the grip force ramps down at a release (s), and the force per finger it
/// ramps down to, still well above what holds the objects (N).
pub const RELEASE_TIME: f32 = 0.2;
pub const RELEASE_FORCE: f32 = 1.5;
/// Release height above the target (the paper's protocol).
pub const PLACE_CLEARANCE: f32 = 0.03;
/// Speed of free Cartesian motions (m/s) and of approach/descent.
pub const TRANSIT_SPEED: f64 = 0.35;
pub const APPROACH_SPEED: f64 = 0.12;

/// A top-down grasp: tool-centre point and tool yaw.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grasp {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub yaw: f32,
    /// Estimated width across the fingers (m).
    pub width: f32,
}

/// A grasp candidate is any closing direction at most this much wider than the narrowest (m).
pub const GRASP_WIDTH_SLACK: f32 = 0.003;
/// Half size of the square the wrist camera images below the hand (m) and its ray spacing
/// there (the object itself is then imaged at 1.5 mm).
pub const WRIST_VIEW_HALF: f32 = 0.12;
pub const WRIST_VIEW_STEP: f32 = 0.004;

/// Chooses a top-down grasp from an object's point cloud: the fingers close along the
/// planar direction in which the cloud is narrowest, centred on the cloud's extent along that axis,
/// at
/// a depth that keeps the palm above the object and the fingertips above the table.
pub fn grasp_from_cloud(pts: &[[f32; 3]]) -> Option<Grasp> {
    grasp_candidates(pts).into_iter().next()
}

/// Extents (min, max) of `pts` along the planar direction at angle `th`.
fn extent(pts: &[[f32; 3]], th: f64) -> (f64, f64) {
    let (c, s) = (th.cos(), th.sin());
    pts.iter().fold((f64::MAX, f64::MIN), |acc, p| {
        let t = p[0] as f64 * c + p[1] as f64 * s;
        (acc.0.min(t), acc.1.max(t))
    })
}

/// TCP height for a grasp of the points `pts` whose closing direction `(dx, dy)` spans
/// `lo..hi`: the palm 8 mm above the top (4.8 cm above the TCP), the fingertips 0.9 cm below
/// the TCP and no lower than 0.5 cm above the table. Where the part that sets the width is
/// lower than a narrower part above it (a bottle's body under its neck) and the pads would
/// only graze it, the grasp rises until the pads clear it and hold the part above: a long
/// necked bottle held by the top 4 mm of its body slips out in transit.
fn grip_z<'a>(
    pts: impl Iterator<Item = &'a [f32; 3]> + Clone,
    dx: f32,
    dy: f32,
    lo: f32,
    hi: f32,
) -> f32 {
    let top = pts.clone().map(|p| p[2]).fold(f32::MIN, f32::max);
    let z = (top - 0.04).max(0.014);
    let edge = pts.filter(|p| {
        let t = p[0] * dx + p[1] * dy;
        t < lo + 0.003 || t > hi - 0.003
    });
    let step = edge.map(|p| p[2]).fold(f32::MIN, f32::max);
    let graze = step - (z - 0.009);
    if top - step >= 0.025 && graze > 0.0 && graze < 0.015 {
        step + 0.013
    } else {
        z
    }
}

/// Whether the finger pads of a grasp with the TCP at height `z` hold the object where its
/// top-down cloud has the point `p`: the top there at least 2 mm above the fingertips (0.9 cm
/// below the TCP, and no lower than 0.5 cm above the table). A knife's blade or a fork's
/// neck and tines, 3-5 mm thick, pass under the pads: a grasp there closes on air.
fn holdable(p: &[f32; 3], z: f32) -> bool {
    p[2] >= z - 0.009 + 0.002
}

/// The grasp closing along the planar direction at angle `th`: centred on the cloud's
/// extent across and along, the palm above the cloud's top. Where fewer than a quarter of
/// the points within 8 mm of that centre line are high enough to hold ([`holdable`]: a
/// knife whose blade reaches past its middle), the grasp is centred along the object on the
/// extent of the points the pads can hold instead (the knife's handle).
fn grasp_across(pts: &[[f32; 3]], th: f64) -> Grasp {
    let (lo, hi) = extent(pts, th);
    let (lo_m, hi_m) = extent(pts, th + std::f64::consts::FRAC_PI_2);
    let width = (hi - lo) as f32;
    // palm 4.8 cm above the TCP, finger pads from 4.1 cm above it to 0.9 cm below it
    let z = grip_z(
        pts.iter(),
        th.cos() as f32,
        th.sin() as f32,
        lo as f32,
        hi as f32,
    );
    // centre: middle of the extent across, middle of the extent along the major axis
    let (cm, mut ca) = (0.5 * (lo + hi), 0.5 * (lo_m + hi_m));
    let along = |p: &[f32; 3]| -(p[0] as f64) * th.sin() + p[1] as f64 * th.cos();
    let (n, held) = pts
        .iter()
        .filter(|p| (along(p) - ca).abs() < 0.008)
        .fold((0usize, 0usize), |a, p| {
            (a.0 + 1, a.1 + holdable(p, z) as usize)
        });
    if 4 * held < n {
        let (l, h) = pts
            .iter()
            .filter(|p| holdable(p, z))
            .fold((f64::MAX, f64::MIN), |a, p| {
                (a.0.min(along(p)), a.1.max(along(p)))
            });
        if l <= h {
            ca = 0.5 * (l + h);
        }
    }
    let cx = cm * th.cos() - ca * th.sin();
    let cy = cm * th.sin() + ca * th.cos();
    // fingers close along the tool y axis = (sin yaw, -cos yaw): make it the closing direction
    let yaw = kin::wrap_grasp_yaw(th.cos().atan2(-th.sin())) as f32;
    Grasp {
        x: cx as f32,
        y: cy as f32,
        z,
        yaw,
        width,
    }
}

/// Top-down grasps of a cloud, the narrowest first: every closing direction at most
/// [`GRASP_WIDTH_SLACK`] wider than the narrowest (1 degree search over a half turn), 5
/// degrees apart. A box has one; a cylinder, or a mug away from its handle, has many, which
/// lets [`pick_and_place`] pick one the wrist can turn to at both ends and whose open
/// fingers clear the neighbours.
pub fn grasp_candidates(pts: &[[f32; 3]]) -> Vec<Grasp> {
    if pts.len() < 10 {
        return Vec::new();
    }
    let widths: Vec<f64> = (0..180)
        .map(|k| {
            let (lo, hi) = extent(pts, (k as f64).to_radians());
            hi - lo
        })
        .collect();
    let best = (0..180).fold(0, |b, k| if widths[k] < widths[b] - 1e-9 { k } else { b });
    let mut out = vec![grasp_across(pts, (best as f64).to_radians())];
    for d in (5..180).step_by(5) {
        let k = (best + d) % 180;
        if widths[k] <= widths[best] + GRASP_WIDTH_SLACK as f64 {
            out.push(grasp_across(pts, (k as f64).to_radians()));
        }
    }
    // and the other narrow directions the hand spans (a box's long side, if it fits)
    let max_w = 2.0 * kin::FINGER_MAX - 0.012;
    for k in 0..180 {
        let (a, b) = (widths[(k + 179) % 180], widths[(k + 1) % 180]);
        if widths[k] <= a
            && widths[k] < b
            && widths[k] > widths[best] + GRASP_WIDTH_SLACK as f64
            && widths[k] < max_w
        {
            out.push(grasp_across(pts, (k as f64).to_radians()));
        }
    }
    out
}

/// The wrist camera: a depth image straight down from above the hand, around (x, y), made
/// of rays on a [`WRIST_VIEW_STEP`] grid that see through the arm (it is mounted below the
/// palm, looking past the open fingers), segmented like the scene camera. Returns the
/// points of object `i` and those of every other object.
pub fn wrist_view(w: &World, i: usize, x: f32, y: f32) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let (own, others, _) = wrist_scan(w, i, x, y);
    (own, others)
}

/// [`wrist_view`], with the object each of the other points belongs to.
fn wrist_scan(w: &World, i: usize, x: f32, y: f32) -> (Vec<[f32; 3]>, Vec<[f32; 3]>, Vec<usize>) {
    let scan = |x0: f32,
                x1: f32,
                y0: f32,
                y1: f32,
                step: f32,
                own: &mut Vec<[f32; 3]>,
                others: &mut Vec<([f32; 3], usize)>| {
        let (na, nb) = (
            ((x1 - x0) / step).ceil() as i32,
            ((y1 - y0) / step).ceil() as i32,
        );
        for a in 0..=na {
            for b in 0..=nb {
                let (px, py) = (x0 + a as f32 * step, y0 + b as f32 * step);
                if let Some((k, z)) = w.cast_down(px, py, 1.0) {
                    if k == i {
                        own.push([px, py, z])
                    } else {
                        others.push(([px, py, z], k))
                    }
                }
            }
        }
    };
    let h = WRIST_VIEW_HALF;
    let (mut own, mut others) = (Vec::new(), Vec::new());
    scan(
        x - h,
        x + h,
        y - h,
        y + h,
        WRIST_VIEW_STEP,
        &mut own,
        &mut others,
    );
    let (others, ids) = others.into_iter().unzip();
    if own.is_empty() {
        return (own, others, ids);
    }
    // then the object alone at the full resolution of the camera (1.5 mm), over its box
    let (x0, x1, y0, y1) = own
        .iter()
        .fold((f32::MAX, f32::MIN, f32::MAX, f32::MIN), |b, p| {
            (b.0.min(p[0]), b.1.max(p[0]), b.2.min(p[1]), b.3.max(p[1]))
        });
    let m = WRIST_VIEW_STEP;
    let mut fine = Vec::new();
    scan(
        x0 - m,
        x1 + m,
        y0 - m,
        y1 + m,
        0.0015,
        &mut fine,
        &mut Vec::new(),
    );
    (fine, others, ids)
}

/// How far (m) any of the points `obst` rises into the space the hand sweeps at a top-down
/// tool pose: the finger pads opening from `inner` (half the gap between them) to fully
/// open, down to the fingertips 0.9 cm below the TCP, and the palm from 4.8 cm above the
/// TCP (0 or less: clear).
fn hand_intrusion(obst: &[[f32; 3]], x: f32, y: f32, z: f32, yaw: f32, inner: f32) -> f32 {
    // closing direction (sin yaw, -cos yaw); pads 2 cm wide, 1.2 cm thick; palm 20 x 5 cm
    let (s, c) = yaw.sin_cos();
    let m = 0.004;
    obst.iter().fold(f32::MIN, |worst, p| {
        let (dx, dy) = (p[0] - x, p[1] - y);
        let along = (dx * s - dy * c).abs();
        let across = (dx * c + dy * s).abs();
        let mut v = worst;
        if across < 0.01 + m && along > inner - m && along < kin::FINGER_MAX as f32 + 0.012 + m {
            v = v.max(p[2] - (z - 0.009) + 0.002);
        }
        if across < 0.025 + m && along < 0.1 + m {
            v = v.max(p[2] - (z + 0.048) + 0.002);
        }
        v
    })
}

fn tool_pose(x: f32, y: f32, z: f32, yaw: f32) -> Pose {
    Pose::from_parts(
        Vector::new(x, y, z),
        Rotation::from_rotation_z(yaw) * Rotation::from_rotation_x(std::f32::consts::PI),
    )
}

/// Whether object `i` put down at `at` would keep 1 cm from every other object the wrist
/// camera sees there (its planar bounding box against their points).
pub(crate) fn footprint_clear(w: &World, i: usize, at: &Pose) -> bool {
    let [ex, ey] = w.objects[i].spec.planar_half_extents();
    let inv = at.inverse();
    let (_, others) = wrist_view(w, i, at.translation.x, at.translation.y);
    others.iter().all(|p| {
        let l = inv * Vector::new(p[0], p[1], p[2]);
        l.x.abs() > ex + 0.01 || l.y.abs() > ey + 0.01
    })
}

/// The grasp whose fingers close at tool yaw `yaw` on the line through (x, y): centred on
/// the part of `own` between the pads (within 8 mm of the line), the palm above its top;
/// `None` where fewer than 20 points lie there, or fewer than 20 the pads can hold
/// ([`holdable`]: a knife's blade), since the pads would miss the object.
fn grasp_on_line(own: &[[f32; 3]], x: f32, y: f32, yaw: f32) -> Option<Grasp> {
    let (s, c) = yaw.sin_cos();
    let slice: Vec<&[f32; 3]> = own
        .iter()
        .filter(|p| ((p[0] - x) * c + (p[1] - y) * s).abs() < 0.008)
        .collect();
    if slice.len() < 20 {
        return None;
    }
    let (lo, hi) = slice.iter().fold((f32::MAX, f32::MIN), |a, p| {
        let t = (p[0] - x) * s - (p[1] - y) * c;
        (a.0.min(t), a.1.max(t))
    });
    // the closing direction is (s, -c); `t` above is measured from (x, y)
    let o = x * s - y * c;
    let z = grip_z(slice.iter().copied(), s, -c, o + lo, o + hi);
    if slice.iter().filter(|p| holdable(p, z)).count() < 20 {
        return None;
    }
    let m = 0.5 * (lo + hi);
    Some(Grasp {
        x: x + m * s,
        y: y - m * c,
        z,
        yaw,
        width: hi - lo,
    })
}

/// Turns of the closing direction (deg) tried when no grasp across the object clears its
/// neighbours. The palm is 20 cm long along the closing direction, so a flat object (a knife,
/// 1.8 cm tall, held with the palm 6 cm above the table) with a taller neighbour 10-13 cm
/// away on that line puts the palm on the neighbour: the arm stopped 1 cm high and the pads
/// rolled the knife onto its edge, or closed on air, or knocked the neighbour over. Turned,
/// the closing line passes beside the neighbour; the pads then meet the object's edges at an
/// angle and turn it flush as they close, and the in-hand pose measured after the lift
/// absorbs the turn. Only for a flat top: a lying cylinder rolls between angled pads instead
/// and is held askew.
const ANGLED_DEG: [f32; 8] = [15.0, -15.0, 30.0, -30.0, 45.0, -45.0, 60.0, -60.0];

/// Chooses the grasp for `pp` among the candidates of the wrist view `own`, slid along the
/// object and turned by half a turn: by how far the open fingers and the palm would run
/// into the other objects at the pick (`others`) and at the release (`at_target`), then the
/// least slid, then the narrowest, then the least wrist strain, the first of those that
/// the arm reaches (IK) at the grasp and at the predicted placement. Where every such grasp
/// runs into a neighbour at the pick and the object has a flat top, grasps at an angle
/// across it ([`ANGLED_DEG`]) are scored too, after the straight ones at equal clearance.
fn choose_grasp(
    w: &World,
    pp: &PickPlace,
    own: &[[f32; 3]],
    others: &[[f32; 3]],
    at_target: &[[f32; 3]],
) -> Option<Choice> {
    let sym = w.objects[pp.object].spec.symmetry;
    let obj = w.object_pose(pp.object);
    let cands = grasp_candidates(own);
    let narrowest = cands.first()?.width;
    // how deep the hand would run into other objects, in 5 mm steps
    let steps = |v: f32| if v > 0.0 { 1 + (v / 0.005) as u8 } else { 0 };
    let score = |g0: Grasp, angled: u8, slid: u8| {
        [0.0, std::f32::consts::PI].map(|flip| {
            let g = Grasp {
                yaw: wrap(g0.yaw + flip),
                ..g0
            };
            let rel = tool_pose(g.x, g.y, g.z, g.yaw).inverse() * obj;
            let (tx, ty, tz, tyaw) = place_tool(&rel, pp, g.yaw, sym);
            let pick_hit = steps(hand_intrusion(
                others,
                g.x,
                g.y,
                g.z,
                g.yaw,
                kin::FINGER_MAX as f32,
            ));
            let place_hit = steps(hand_intrusion(at_target, tx, ty, tz, tyaw, 0.5 * g.width));
            let strain = wrist_strain(g.x, g.y, g.yaw).max(wrist_strain(tx, ty, tyaw));
            let wide = g.width > narrowest + GRASP_WIDTH_SLACK + 1e-4;
            (
                (pick_hit, place_hit, angled, slid, wide as u8, strain),
                g,
                (tx, ty, tz, tyaw),
            )
        })
    };
    let mut scored = Vec::new();
    for g0 in &cands {
        // each candidate also slid along the object's long axis (a knife can be held anywhere
        // on its handle), if the pads there still close on it: a shifted grasp clears what the
        // 20 cm long palm would hit beside the object
        for d in [0.0f32, 0.02, -0.02, 0.04, -0.04] {
            let (s, c) = g0.yaw.sin_cos();
            let g = if d == 0.0 {
                Some(*g0)
            } else {
                grasp_on_line(own, g0.x + d * c, g0.y + d * s, g0.yaw)
            };
            if let Some(g) = g {
                scored.extend(score(g, 0, (d.abs() * 50.0).round() as u8));
            }
        }
    }
    // only where the wrist camera sees a flat top (a box's face, not a lying cylinder, which
    // the angled pads roll and hold askew: traced on a marker and a pen), or, on an object
    // under 3 cm with parts too low to hold, where the part the pads close on at the
    // narrowest grasp is flat (the handle of a knife, fork or spoon)
    let top = own.iter().map(|p| p[2]).fold(f32::MIN, f32::max);
    let flat_top = |pts: &[&[f32; 3]]| {
        let t = pts.iter().map(|p| p[2]).fold(f32::MIN, f32::max);
        !pts.is_empty() && pts.iter().filter(|p| p[2] > t - 0.002).count() * 5 >= pts.len() * 4
    };
    let flat = flat_top(&own.iter().collect::<Vec<_>>())
        || (top < 0.03 && own.iter().any(|p| !holdable(p, cands[0].z)) && {
            let g = cands[0];
            let (s, c) = g.yaw.sin_cos();
            let held: Vec<&[f32; 3]> = own
                .iter()
                .filter(|p| ((p[0] - g.x) * c + (p[1] - g.y) * s).abs() < 0.008)
                .filter(|p| holdable(p, g.z))
                .collect();
            held.len() >= 20 && flat_top(&held)
        });
    if flat && scored.iter().all(|s| s.0 .0 > 0) {
        let max_w = 2.0 * kin::FINGER_MAX as f32 - 0.012;
        for g0 in &cands {
            for (k, deg) in ANGLED_DEG.iter().enumerate() {
                if let Some(g) = grasp_on_line(own, g0.x, g0.y, wrap(g0.yaw + deg.to_radians()))
                    .filter(|g| g.width < max_w)
                {
                    scored.extend(score(g, 1 + k as u8 / 2, 0));
                }
            }
        }
    }
    scored.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap_or(std::cmp::Ordering::Equal));
    let reach = |x: f32, y: f32, z: f32, yaw: f32| {
        kin::ik(
            &kin::top_down(x as f64, y as f64, z as f64, yaw as f64),
            &kin::Q_HOME,
        )
        .is_some()
    };
    let chosen = scored
        .iter()
        .take(12)
        .find(|(_, g, t)| reach(g.x, g.y, g.z, g.yaw) && reach(t.0, t.1, t.2, t.3))
        .or(scored.first());
    if let Some(c) = chosen {
        debug!("grasp chosen: clearance and order {:?}, {:?}", c.0, c.1);
    }
    chosen.map(|s| Choice {
        grasp: s.1,
        place_yaw: s.2 .3,
        strain: s.0 .5,
        pick_hit: s.0 .0,
    })
}

/// How deep (5 mm steps) the best grasp may run into a neighbour at the pick before the
/// host moves that neighbour out of the way first. The palm is 20 cm long, and beside a
/// taller neighbour a lying or low object has no grasp that clears it: the hand came down
/// on the neighbour and knocked it over (jars, cans, candles, bottles and mugs, run into
/// 3-6 cm deep).
pub const BLOCKED_STEPS: u8 = 2;

/// The neighbour that the grasp [`pick_and_place`] would choose for `pp` runs into most,
/// where it runs in [`BLOCKED_STEPS`] or more, as the wrist camera sees the scene.
pub fn blocking_neighbour(w: &World, pp: &PickPlace) -> Option<usize> {
    let g = pp.grasp;
    let (own, others, ids) = wrist_scan(w, pp.object, g.x, g.y);
    let (tx, ty) = (pp.target.translation.x, pp.target.translation.y);
    let ch = choose_grasp(w, pp, &own, &others, &wrist_view(w, pp.object, tx, ty).1)?;
    if ch.pick_hit < BLOCKED_STEPS {
        return None;
    }
    let c = ch.grasp;
    let mut worst: Option<(usize, f32)> = None;
    for j in (0..w.objects.len()).filter(|&j| j != pp.object) {
        let pts: Vec<[f32; 3]> = others
            .iter()
            .zip(&ids)
            .filter(|(_, &k)| k == j)
            .map(|(p, _)| *p)
            .collect();
        let hit = hand_intrusion(&pts, c.x, c.y, c.z, c.yaw, kin::FINGER_MAX as f32);
        if hit > 0.0 && worst.is_none_or(|(_, h)| hit > h) {
            worst = Some((j, hit));
        }
    }
    worst.map(|(j, _)| j)
}

/// A grasp chosen by [`choose_grasp`], with the tool yaw it predicts at the placement and
/// its wrist strain (the larger of the two ends).
struct Choice {
    grasp: Grasp,
    place_yaw: f32,
    strain: f32,
    /// How deep the hand runs into a neighbour at the pick, in 5 mm steps.
    pick_hit: u8,
}

/// Wrist strain (rad, see [`wrist_strain`]) above which an object is turned in two goes:
/// put down at the target turned only as far as [`SPLIT_TO`] from the middle of the wrist's
/// range, then grasped again there and turned the rest of the way. The straight descents
/// near the end of the range fail (traced: a knife to be turned by half a turn, 2.6 rad).
pub const SPLIT_STRAIN: f32 = 2.3;
pub const SPLIT_TO: f32 = 1.2;

/// Why a skill failed.
#[derive(Clone, Debug, PartialEq)]
pub enum SkillError {
    Unreachable(String),
    GraspMissed,
    Dropped,
    TooWide(f32),
}

impl std::fmt::Display for SkillError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            SkillError::Unreachable(s) => write!(f, "unreachable: {s}"),
            SkillError::GraspMissed => write!(f, "grasp missed"),
            SkillError::Dropped => write!(f, "object dropped in transit"),
            SkillError::TooWide(w) => write!(f, "object too wide for the hand ({w:.3} m)"),
        }
    }
}

/// Motion executor holding the commanded joint state.
pub struct Controller {
    /// The last commanded configuration (IK warm start and trajectory origin).
    pub q_cmd: [f64; 7],
}

fn smooth(s: f64) -> (f64, f64) {
    // minimum-jerk time scaling and its derivative
    let p = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
    let v = 30.0 * s * s * (1.0 - s) * (1.0 - s);
    (p, v)
}

impl Controller {
    pub fn new(world: &World) -> Self {
        Controller {
            q_cmd: world.arm_q(),
        }
    }

    /// Joint-space motion to `q`, within the joint speed limits.
    pub fn move_joints(&mut self, w: &mut World, q: &[f64; 7]) {
        let q0 = self.q_cmd;
        // min-jerk peak speed is 1.875 x mean: keep it under half the limit
        let t = (0..7)
            .map(|k| 1.875 * (q[k] - q0[k]).abs() / (0.5 * kin::QD_MAX[k]))
            .fold(0.3, f64::max);
        let n = (t / DT as f64).ceil() as usize;
        for i in 1..=n {
            let (p, v) = smooth(i as f64 / n as f64);
            let qi: [f64; 7] = std::array::from_fn(|k| q0[k] + (q[k] - q0[k]) * p);
            let qd: [f64; 7] = std::array::from_fn(|k| (q[k] - q0[k]) * v / t);
            w.command_arm(&qi, &qd);
            w.step();
        }
        self.q_cmd = *q;
        w.command_arm(q, &[0.0; 7]);
        self.settle(w, 0.15);
    }

    /// Lets the joint servos converge.
    pub fn settle(&mut self, w: &mut World, secs: f32) {
        w.run((secs / DT) as usize);
    }

    /// Joint path of a straight-line Cartesian motion of the TCP to a top-down pose (IK at
    /// every step, warm-started), turning the tool by `dyaw`.
    fn plan_linear(
        &self,
        x: f32,
        y: f32,
        z: f32,
        yaw0: f64,
        dyaw: f64,
        speed: f64,
    ) -> Option<Vec<[f64; 7]>> {
        self.plan_linear_with(x, y, z, yaw0, dyaw, speed, false)
    }

    /// [`Controller::plan_linear`]; with `rate_limit`, a step that would exceed a joint's
    /// speed limit is scaled down to it (and kept if the tool stays on the line) instead of
    /// failing the plan. The IK's pull towards the home posture moves the arm along its
    /// redundancy by a fixed fraction per step, whatever the speed: from a configuration
    /// far from home that alone exceeds the limits (traced: a spoon's release 4 cm above
    /// the table with the wrist turned 1.9 rad, unreachable by every other plan).
    #[allow(clippy::too_many_arguments)]
    fn plan_linear_with(
        &self,
        x: f32,
        y: f32,
        z: f32,
        yaw0: f64,
        dyaw: f64,
        speed: f64,
        rate_limit: bool,
    ) -> Option<Vec<[f64; 7]>> {
        let p0 = kin::pos(&kin::fk_tcp(&self.q_cmd));
        let d =
            ((x as f64 - p0[0]).powi(2) + (y as f64 - p0[1]).powi(2) + (z as f64 - p0[2]).powi(2))
                .sqrt();
        let t = (1.875 * d / speed).max(1.875 * dyaw.abs() / 0.8).max(0.2);
        let n = (t / DT as f64).ceil() as usize;
        let mut q = self.q_cmd;
        let mut path = Vec::with_capacity(n);
        for i in 1..=n {
            let (s, _) = smooth(i as f64 / n as f64);
            let g = kin::top_down(
                p0[0] + (x as f64 - p0[0]) * s,
                p0[1] + (y as f64 - p0[1]) * s,
                p0[2] + (z as f64 - p0[2]) * s,
                yaw0 + dyaw * s,
            );
            let mut sol = kin::ik_dls(&g, &q, 30);
            if sol.pos_err > 2e-3 || sol.rot_err > 2e-2 {
                return None;
            }
            // respect the joint speed limits
            let over = (0..7)
                .map(|k| (sol.q[k] - q[k]).abs() / (kin::QD_MAX[k] * DT as f64))
                .fold(0.0, f64::max);
            if over > 1.0 {
                if !rate_limit {
                    return None;
                }
                sol.q = std::array::from_fn(|k| q[k] + (sol.q[k] - q[k]) / over);
                let e = kin::pose_error(&kin::fk_tcp(&sol.q), &g);
                if e[..3].iter().map(|v| v * v).sum::<f64>().sqrt() > 2e-3
                    || e[3..].iter().map(|v| v * v).sum::<f64>().sqrt() > 2e-2
                {
                    return None;
                }
            }
            q = sol.q;
            path.push(q);
        }
        Some(path)
    }

    /// Straight-line Cartesian motion of the TCP to a top-down pose. The tool turns the short
    /// way round unless the wrist limits require the long way.
    pub fn move_linear(
        &mut self,
        w: &mut World,
        x: f32,
        y: f32,
        z: f32,
        yaw: f32,
        speed: f64,
    ) -> Result<(), SkillError> {
        let start = kin::fk_tcp(&self.q_cmd);
        let yaw0 = start[1][0].atan2(start[0][0]);
        let mut dyaw = yaw as f64 - yaw0;
        while dyaw > std::f64::consts::PI {
            dyaw -= std::f64::consts::TAU;
        }
        while dyaw < -std::f64::consts::PI {
            dyaw += std::f64::consts::TAU;
        }
        let long = dyaw - std::f64::consts::TAU * dyaw.signum();
        let plan = |c: &Self| {
            [1.0, 0.5].iter().find_map(|&f| {
                c.plan_linear(x, y, z, yaw0, dyaw, speed * f)
                    .or_else(|| c.plan_linear(x, y, z, yaw0, long, speed * f))
            })
        };
        let path = match plan(self) {
            Some(p) => p,
            None => {
                // reconfigure the arm in place (same tool pose, joints nearer the middle of
                // their ranges, found from the goal's IK) and try again
                let cur = kin::fk_tcp(&self.q_cmd);
                let goal = kin::top_down(x as f64, y as f64, z as f64, yaw as f64);
                let seed = kin::ik(&goal, &kin::Q_HOME)
                    .map(|s| s.q)
                    .unwrap_or(kin::Q_HOME);
                let unreachable =
                    || SkillError::Unreachable(format!("({x:.3}, {y:.3}, {z:.3}) yaw {yaw:.2}"));
                let p0 = kin::pos(&cur);
                if p0[2] >= 0.15 && z >= 0.15 {
                    // free space above everything: a joint-space move will do
                    let sol = kin::ik(&goal, &seed).ok_or_else(unreachable)?;
                    self.move_joints(w, &sol.q);
                    return Ok(());
                }
                let re = kin::ik(&cur, &seed).ok_or_else(unreachable)?;
                self.move_joints(w, &re.q);
                match plan(self) {
                    Some(p) => p,
                    None => {
                        // plan it backwards, from the goal's IK solution up to here, and
                        // run it in reverse after turning the arm into the configuration
                        // that path starts from: a descent warm-started from above can
                        // drift along the arm's redundancy into a joint limit (traced: a
                        // knife picked with the wrist 2.6 rad from the middle of its range)
                        let sol = kin::ik(&goal, &seed).ok_or_else(unreachable)?;
                        let back = Controller { q_cmd: sol.q };
                        let (bx, by, bz) = (p0[0] as f32, p0[1] as f32, p0[2] as f32);
                        let path = [1.0, 0.5].iter().find_map(|&f| {
                            back.plan_linear(bx, by, bz, yaw as f64, -dyaw, speed * f)
                                .or_else(|| {
                                    back.plan_linear(bx, by, bz, yaw as f64, -long, speed * f)
                                })
                        });
                        let Some(path) = path else {
                            // last resort: the forward plan, its redundancy drift rate-limited
                            let path = self
                                .plan_linear_with(x, y, z, yaw0, dyaw, 0.5 * speed, true)
                                .ok_or_else(unreachable)?;
                            return {
                                self.follow(w, &path);
                                Ok(())
                            };
                        };
                        self.move_joints(w, path.last().expect("a path has steps"));
                        path.iter()
                            .rev()
                            .skip(1)
                            .copied()
                            .chain(std::iter::once(sol.q))
                            .collect()
                    }
                }
            }
        };
        self.follow(w, &path);
        Ok(())
    }

    /// Commands a joint path step by step, with its velocities as feed-forward.
    fn follow(&mut self, w: &mut World, path: &[[f64; 7]]) {
        let mut prev = self.q_cmd;
        for q in path {
            let qd: [f64; 7] = std::array::from_fn(|k| (q[k] - prev[k]) / DT as f64);
            w.command_arm(q, &qd);
            w.step();
            prev = *q;
        }
        self.q_cmd = prev;
        w.command_arm(&prev, &[0.0; 7]);
    }

    /// Opens at the hand's speed (set point ramping open at 5 cm/s per finger).
    pub fn open(&mut self, w: &mut World) {
        let mut set = w.fingers()[0].min(w.fingers()[1]).max(0.0);
        while set < kin::FINGER_MAX as f32 {
            set = (set + 0.05 * DT).min(kin::FINGER_MAX as f32);
            w.command_gripper(set, 20.0);
            w.step();
        }
        self.settle(w, 0.1);
    }

    /// Lets go of a held object: the grip force ramps down to [`RELEASE_FORCE`] over
    /// [`RELEASE_TIME`], then the fingers open ([`Controller::open`]). Opening from the full
    /// squeeze lets the pads' contacts go unevenly: a pen spun off them at 2 rad/s and
    /// landed rolled 11 degrees. Ramping the force to nothing is worse: the object slides
    /// out between the pads and their contacts throw it (a pen at 11 rad/s).
    pub fn release(&mut self, w: &mut World) {
        let n = ((RELEASE_TIME / DT) as usize).max(1);
        for k in 1..=n {
            let f = k as f32 / n as f32;
            w.command_gripper(-0.02, GRASP_FORCE + (RELEASE_FORCE - GRASP_FORCE) * f);
            w.step();
        }
        self.open(w);
    }

    /// Closes by force: the finger set point ramps shut at the hand's speed (5 cm/s per
    /// finger) and the motor force is capped at [`GRASP_FORCE`]; returns the finger
    /// positions once they stopped.
    pub fn close(&mut self, w: &mut World) -> [f32; 2] {
        let mut set = w.fingers()[0].max(w.fingers()[1]);
        let mut last = w.fingers();
        let mut still = 0;
        for _ in 0..(1.5 / DT) as usize {
            set = (set - 0.05 * DT).max(-0.01);
            w.command_gripper(set, GRASP_FORCE);
            w.step();
            let f = w.fingers();
            if (f[0] - last[0]).abs() < 2e-6 && (f[1] - last[1]).abs() < 2e-6 {
                still += 1;
                if still > 12 {
                    break;
                }
            } else {
                still = 0;
            }
            last = f;
        }
        // squeeze: set point well inside the object, force-limited
        w.command_gripper(-0.02, GRASP_FORCE);
        self.settle(w, 0.15);
        w.fingers()
    }
}

/// Parameters of one pick-and-place.
#[derive(Clone, Copy, Debug)]
pub struct PickPlace {
    pub object: usize,
    pub grasp: Grasp,
    /// Target pose of the object frame (world).
    pub target: Pose,
    /// TCP height for transit.
    pub safe_z: f32,
}

/// Picks `object` with `grasp` and places it at `target` (+3 cm, released), then retreats.
/// The object's pose in the hand is read once it is lifted (perfect in-hand estimation).
pub fn pick_and_place(c: &mut Controller, w: &mut World, pp: &PickPlace) -> Result<(), SkillError> {
    let r = pick_and_place_inner(c, w, pp, 0);
    if r.is_err() {
        // let go and back off, so a failure does not carry the object around
        c.open(w);
        let tcp = kin::pos(&kin::fk_tcp(&c.q_cmd));
        let yaw = {
            let t = kin::fk_tcp(&c.q_cmd);
            t[1][0].atan2(t[0][0]) as f32
        };
        let _ = c.move_linear(
            w,
            tcp[0] as f32,
            tcp[1] as f32,
            pp.safe_z.max(tcp[2] as f32),
            yaw,
            APPROACH_SPEED,
        );
    }
    r
}

/// How far a top-down tool yaw at (x, y) is from the middle of the wrist's range: the tool
/// yaw is about `q1 - (q7 - pi/4)`, q1 about `atan2(y, x)`, q7 within +-2.8973, so the
/// range is centred on `atan2(y, x) + pi/4` with a dead zone half a turn away.
pub fn wrist_strain(x: f32, y: f32, yaw: f32) -> f32 {
    wrap(yaw - (y.atan2(x) + std::f32::consts::FRAC_PI_4)).abs()
}

fn wrap(a: f32) -> f32 {
    a.sin().atan2(a.cos())
}

/// Expected tool yaw at the placement for a grasp at tool yaw `gy`.
fn place_yaw(gy: f32, cur_yaw: f32, target_yaw: f32, symmetry: u32) -> f32 {
    let t = wrap(target_yaw + gy - cur_yaw);
    match symmetry {
        0 => gy,
        2 if wrap(t + std::f32::consts::PI - gy).abs() < wrap(t - gy).abs() => {
            wrap(t + std::f32::consts::PI)
        }
        _ => t,
    }
}

/// How far (m, rad) a held object may be from its target, planar position and yaw, at the
/// release height before the hand corrects it there.
pub const RELEASE_TOL: (f32, f32) = (0.003, 3.0 * std::f32::consts::PI / 180.0);

/// Most the release may be raised above [`PLACE_CLEARANCE`] to keep the hand clear (m).
pub const MAX_RELEASE_LIFT: f32 = 0.08;

/// How much higher than planned (m, up to [`MAX_RELEASE_LIFT`]) the tool must release
/// object `i`, held `width` wide, at tool pose (x, y, z, yaw) so that the hand clears
/// the objects already there, as the wrist camera sees them. The palm is 20 cm long
/// across the object: lowered beside a taller neighbour in a line it lands on it, and
/// the arm, stopped there, let go centimetres off the goal (traced: a bag beside a
/// bottle, a knife beside a lamp).
fn release_lift(w: &World, i: usize, x: f32, y: f32, z: f32, yaw: f32, width: f32) -> f32 {
    let (_, others) = wrist_view(w, i, x, y);
    let hit = hand_intrusion(&others, x, y, z, yaw, 0.5 * width);
    if hit <= 0.0 {
        return 0.0;
    }
    (hit + 0.003).min(MAX_RELEASE_LIFT)
}

/// Tool pose (x, y, z, yaw) that puts the held object (pose `rel` in the tool frame) at the
/// target plus the release clearance, the tool yaw chosen near `near` where the object's
/// symmetry allows.
fn place_tool(rel: &Pose, pp: &PickPlace, near: f32, symmetry: u32) -> (f32, f32, f32, f32) {
    let want = pp.target * rel.inverse();
    let x_axis = want.rotation * Vector::X;
    let mut tyaw = x_axis.y.atan2(x_axis.x);
    match symmetry {
        // any yaw will do: keep the tool's
        0 => tyaw = near,
        // a half turn of the object is the same placement
        2 => {
            let alt = wrap(tyaw + std::f32::consts::PI);
            if wrap(alt - near).abs() < wrap(tyaw - near).abs() {
                tyaw = alt;
            }
        }
        _ => {}
    }
    let tool = Rotation::from_rotation_z(tyaw) * Rotation::from_rotation_x(std::f32::consts::PI);
    let off = tool * rel.translation;
    let tx = pp.target.translation.x - off.x;
    let ty = pp.target.translation.y - off.y;
    let tz = pp.target.translation.z - off.z + PLACE_CLEARANCE;
    (tx, ty, tz, tyaw)
}

/// Debug log of the objects other than `held` that moved since `start` (more than 3 mm or
/// 3 degrees of tilt), to tell which phase of a pick and place disturbed a neighbour.
fn log_disturbed(w: &World, held: usize, start: &[Pose], phase: &str) {
    if !log::log_enabled!(log::Level::Debug) {
        return;
    }
    for (i, p0) in start.iter().enumerate() {
        if i == held {
            continue;
        }
        let p = w.object_pose(i);
        let d = p.translation.distance(p0.translation);
        let t = crate::sim::world::tilt_of(&p).to_degrees();
        let t0 = crate::sim::world::tilt_of(p0).to_degrees();
        if d > 0.003 || (t - t0).abs() > 3.0 {
            debug!(
                "disturbed in {phase}: object {i} ({}) moved {d:.4} m, tilt {t0:.1} -> {t:.1} deg",
                w.objects[i].spec.class
            );
        }
    }
}

fn pick_and_place_inner(
    c: &mut Controller,
    w: &mut World,
    pp: &PickPlace,
    depth: u32,
) -> Result<(), SkillError> {
    let mut g = pp.grasp;
    let start: Vec<Pose> = if log::log_enabled!(log::Level::Debug) {
        (0..w.objects.len()).map(|i| w.object_pose(i)).collect()
    } else {
        Vec::new()
    };
    // the hand is symmetric under a half turn: of the two equivalent grasps take the one
    // whose placement keeps the wrist nearest its middle
    let sym = w.objects[pp.object].spec.symmetry;
    let cur_yaw = crate::sim::world::yaw_of(&w.object_pose(pp.object));
    let target_yaw = crate::sim::world::yaw_of(&pp.target);
    let (gx, gyy) = (g.x, g.y);
    let (px, py) = (pp.target.translation.x, pp.target.translation.y);
    let cost = |gy: f32| {
        wrist_strain(gx, gyy, gy).max(wrist_strain(
            px,
            py,
            place_yaw(gy, cur_yaw, target_yaw, sym),
        ))
    };
    let alt = wrap(g.yaw + std::f32::consts::PI);
    if cost(alt) < cost(g.yaw) {
        g.yaw = alt;
    }
    // the approach only needs to be reachable: the grasp is chosen again from the wrist
    let approach_yaw = if wrist_strain(gx, gyy, g.yaw) > 2.6 {
        wrap(g.yaw + std::f32::consts::PI)
    } else {
        g.yaw
    };
    debug!(
        "pick and place of object {} ({}) at {:?} tilt {:.3}",
        pp.object,
        w.objects[pp.object].spec.class,
        w.object_pose(pp.object).translation,
        crate::sim::world::tilt_of(&w.object_pose(pp.object))
    );
    c.open(w);
    let mut above = pp.safe_z.max(g.z + 0.12);
    c.move_linear(w, g.x, g.y, above, approach_yaw, TRANSIT_SPEED)?;
    // look down from the wrist, then grasp what it sees: the scene camera's cloud is often
    // partial (the arm or other objects in the way), and a grasp off by a centimetre lands
    // a finger on the rim of a cup and knocks it over
    let (own, others) = wrist_view(w, pp.object, g.x, g.y);
    let (tx0, ty0) = (pp.target.translation.x, pp.target.translation.y);
    if let Some(ch) = choose_grasp(w, pp, &own, &others, &wrist_view(w, pp.object, tx0, ty0).1) {
        if ch.strain > SPLIT_STRAIN && sym != 0 && depth == 0 {
            // turn it in two goes: first to the target turned only part of the way
            let centre = ty0.atan2(tx0) + std::f32::consts::FRAC_PI_4;
            // with the grasp the wrist takes comfortably (the hand's half turn if need be)
            let flip = if wrist_strain(ch.grasp.x, ch.grasp.y, ch.grasp.yaw) > SPLIT_STRAIN {
                std::f32::consts::PI
            } else {
                0.0
            };
            let d = wrap(ch.place_yaw + flip - centre);
            let turn = if d.abs() > SPLIT_TO {
                wrap(centre + SPLIT_TO * d.signum() - ch.place_yaw - flip)
            } else {
                0.0
            };
            // put down at the target, or where it is if turned there it would lie on a
            // neighbour, or failing both at a free spot 6 or 10 cm from the target within
            // the arm's easy reach (traced: a knife turned part of the way at its place beside
            // a plate landed on the plate, tilted, and was then picked up onto its edge)
            let rot = Rotation::from_rotation_z(turn) * pp.target.rotation;
            let t0 = pp.target.translation;
            let near = [0.06f32, 0.1].into_iter().flat_map(|r| {
                (0..8).map(move |k| {
                    let a = k as f32 * std::f32::consts::FRAC_PI_4;
                    Vector::new(t0.x + r * a.cos(), t0.y + r * a.sin(), t0.z)
                })
            });
            let easy = |t: &Vector| {
                (0.3..0.7).contains(&t.x.hypot(t.y)) && crate::frames::over_table(t.x, t.y)
            };
            let spots = [t0, w.object_pose(pp.object).translation]
                .into_iter()
                .chain(near.filter(easy));
            let mid = spots
                .into_iter()
                .find(|&t| footprint_clear(w, pp.object, &Pose::from_parts(t, rot)))
                .unwrap_or(t0);
            debug!("turned in two goes, the first put down at {mid:?} (target {t0:?})");
            pick_and_place_inner(
                c,
                w,
                &PickPlace {
                    target: Pose::from_parts(mid, rot),
                    ..*pp
                },
                depth + 1,
            )?;
            let g2 = grasp_from_cloud(&wrist_view(w, pp.object, mid.x, mid.y).0)
                .ok_or(SkillError::GraspMissed)?;
            return pick_and_place_inner(c, w, &PickPlace { grasp: g2, ..*pp }, depth + 1);
        }
        g = ch.grasp;
        above = above.max(g.z + 0.12);
        c.move_linear(w, g.x, g.y, above, g.yaw, APPROACH_SPEED)?;
    }
    if g.width > 2.0 * kin::FINGER_MAX as f32 - 0.006 {
        return Err(SkillError::TooWide(g.width));
    }
    c.move_linear(w, g.x, g.y, g.z, g.yaw, APPROACH_SPEED)?;
    c.settle(w, 0.1);
    log_disturbed(w, pp.object, &start, "descend");
    if log::log_enabled!(log::Level::Debug) {
        // a hand short of its set point is resting on something: the arm's contacts say what
        debug!(
            "before close: tcp {:?} set point ({:.4}, {:.4}, {:.4}); object at {:?} tilt {:.3}; \
                arm contacts {:?}",
            w.tcp_pose().translation,
            g.x,
            g.y,
            g.z,
            w.object_pose(pp.object).translation,
            crate::sim::world::tilt_of(&w.object_pose(pp.object)),
            w.arm_contacts()
        );
    }
    let f = c.close(w);
    log_disturbed(w, pp.object, &start, "close");
    if log::log_enabled!(log::Level::Debug) {
        let o = w.object_pose(pp.object);
        debug!(
            "closed: fingers {f:?} grasp {g:?} object at {:?} touch {} tcp {:?} finger bodies \
            {:?} {:?} obj h {}",
            o.translation,
            w.fingers_touch(pp.object),
            w.tcp_pose().translation,
            w.link_pose(9).translation,
            w.link_pose(10).translation,
            w.objects[pp.object].spec.height
        );
        for (tag, depth, pos) in w.contacts_of(pp.object) {
            debug!("  contact with {tag:?} depth {depth:.4} pos {pos:?}");
        }
    }
    if f[0] + f[1] < 0.003 {
        return Err(SkillError::GraspMissed);
    }
    let z0 = w.object_pose(pp.object).translation.z;
    c.move_linear(w, g.x, g.y, above, g.yaw, APPROACH_SPEED)?;
    c.settle(w, 0.1);
    log_disturbed(w, pp.object, &start, "lift");
    // held: the object came up with the hand
    if w.object_pose(pp.object).translation.z - z0 < 0.5 * (above - g.z) {
        return Err(SkillError::GraspMissed);
    }
    let rel_lift = w.tcp_pose().inverse() * w.object_pose(pp.object);
    let held = |w: &World| {
        (w.tcp_pose().inverse() * w.object_pose(pp.object))
            .translation
            .distance(rel_lift.translation)
            < 0.03
    };
    // transit above the target with the tool computed from the in-hand pose measured after
    // the lift, then re-measure (in-hand slip in transit) and correct before descending
    let mut rel = w.tcp_pose().inverse() * w.object_pose(pp.object);
    let (mut tx, mut ty, mut tz, mut tyaw) =
        place_tool(&rel, pp, g.yaw, w.objects[pp.object].spec.symmetry);
    c.move_linear(w, tx, ty, above, tyaw, TRANSIT_SPEED)?;
    for _ in 0..2 {
        c.settle(w, 0.1);
        if !held(w) {
            return Err(SkillError::Dropped);
        }
        rel = w.tcp_pose().inverse() * w.object_pose(pp.object);
        (tx, ty, tz, tyaw) = place_tool(&rel, pp, tyaw, w.objects[pp.object].spec.symmetry);
        c.move_linear(w, tx, ty, above, tyaw, APPROACH_SPEED)?;
    }
    log_disturbed(w, pp.object, &start, "transit");
    let lift = release_lift(w, pp.object, tx, ty, tz, tyaw, g.width);
    c.move_linear(w, tx, ty, tz + lift, tyaw, APPROACH_SPEED)?;
    c.settle(w, 0.15);
    // the descent can shift an object held off its centre or askew (traced: a fork, a spoon
    // and two flashlights slid 5-8 mm in the hand and turned as it came down, and were put
    // down 15-49 degrees off): where the object is off its release pose by more than
    // RELEASE_TOL there, measure it in the hand again and correct at that height. Not where it
    // rests on another object (a contact within 45 degrees of vertical): on a tower it is off
    // because it already rests on the object below (the model predicts stacked heights 2-3 cm
    // low), and correcting it would drag the tower apart. A neighbour touched sideways does
    // not stop the object, so it does not skip the correction (skipping it left markers and
    // spoons turned by up to 48 degrees)
    for _ in 0..2 {
        if !w.stacked_contacts(pp.object).is_empty() {
            break;
        }
        let o = w.object_pose(pp.object);
        let off = (o.translation.x - pp.target.translation.x)
            .hypot(o.translation.y - pp.target.translation.y);
        let turn = crate::sim::world::yaw_error(
            crate::sim::world::yaw_of(&o),
            crate::sim::world::yaw_of(&pp.target),
            sym,
        );
        if off < RELEASE_TOL.0 && turn < RELEASE_TOL.1 {
            break;
        }
        debug!(
            "off at the release: {off:.4} m, {:.1} deg: corrected",
            turn.to_degrees()
        );
        rel = w.tcp_pose().inverse() * o;
        (tx, ty, tz, tyaw) = place_tool(&rel, pp, tyaw, sym);
        c.move_linear(w, tx, ty, tz + lift, tyaw, APPROACH_SPEED)?;
        c.settle(w, 0.15);
    }
    log_disturbed(w, pp.object, &start, "place-descend");
    if log::log_enabled!(log::Level::Debug) {
        let o = w.object_pose(pp.object);
        let rel2 = w.tcp_pose().inverse() * o;
        debug!(
            "tcp {:?} yaw {:.3} commanded ({tx:.4}, {ty:.4}, {tz:.4}) yaw {tyaw:.3}; fk(q_cmd) \
            {:?}; rel t {:?} at lift {:?}",
            w.tcp_pose().translation,
            crate::sim::world::yaw_of(&w.tcp_pose()),
            kin::pos(&kin::fk_tcp(&c.q_cmd)),
            rel2.translation,
            rel.translation
        );
        debug!(
            "before release: obj yaw {:.3} target {:.3}; rel yaw at lift {:.3} now {:.3}; pos \
            {:?} target {:?}",
            crate::sim::world::yaw_of(&o),
            crate::sim::world::yaw_of(&pp.target),
            crate::sim::world::yaw_of(&rel),
            crate::sim::world::yaw_of(&rel2),
            o.translation,
            pp.target.translation
        );
    }
    c.release(w);
    log_disturbed(w, pp.object, &start, "release");
    if log::log_enabled!(log::Level::Debug) {
        let o = w.object_pose(pp.object);
        debug!(
            "after release: obj yaw {:.3} pos {:?}",
            crate::sim::world::yaw_of(&o),
            o.translation
        );
    }
    c.move_linear(w, tx, ty, above, tyaw, APPROACH_SPEED)?;
    log_disturbed(w, pp.object, &start, "retreat");
    Ok(())
}

/// Object surface points (ground truth) for tests and the oracle's bookkeeping.
pub fn top_points(w: &World, i: usize) -> Vec<[f32; 3]> {
    // a dense grid of rays straight down over the object's footprint
    let p = w.object_pose(i);
    let r = w.objects[i].spec.footprint_radius() + 0.01;
    let mut out = Vec::new();
    let rays = w.rays();
    let steps = 24;
    for a in 0..=steps {
        for b in 0..=steps {
            let x = p.translation.x - r + 2.0 * r * a as f32 / steps as f32;
            let y = p.translation.y - r + 2.0 * r * b as f32 / steps as f32;
            let ray =
                rapier3d::prelude::Ray::new(Vector::new(x, y, 1.0), Vector::new(0.0, 0.0, -1.0));
            if let Some((Some(ColliderTag::Object(hit)), t)) = rays.cast(&ray, 2.0) {
                if hit == i {
                    out.push([x, y, 1.0 - t]);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::sim::world::{pose_xyz_yaw, tilt_of, yaw_of};

    #[test]
    fn grasp_axis_is_across_the_short_side() {
        // points of a 10 x 4 cm box rotated 30 degrees
        let th = 0.5f32;
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..16 {
                let (a, b) = (
                    -0.05 + 0.1 * i as f32 / 39.0,
                    -0.02 + 0.04 * j as f32 / 15.0,
                );
                pts.push([
                    0.5 + a * th.cos() - b * th.sin(),
                    0.1 + a * th.sin() + b * th.cos(),
                    0.03,
                ]);
            }
        }
        let g = grasp_from_cloud(&pts).unwrap();
        assert!((g.width - 0.04).abs() < 2e-3, "{g:?}");
        assert!((g.x - 0.5).abs() < 1e-3 && (g.y - 0.1).abs() < 1e-3);
        // closing direction (sin yaw, -cos yaw) is perpendicular to the long side
        let close = (g.yaw.sin(), -g.yaw.cos());
        assert!(
            (close.0 * th.cos() + close.1 * th.sin()).abs() < 1e-2,
            "{g:?}"
        );
        assert!((g.z - 0.014).abs() < 1e-6);
    }

    /// Top-down points of an upright cylinder (radius `r`, top at `z0..z1` seen from above:
    /// a disc at `z1` inside `r_in`, a ring at `z0` out to `r`).
    fn stepped_disc(r_in: f32, z1: f32, r: f32, z0: f32) -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        for i in -40..=40 {
            for j in -40..=40 {
                let (x, y) = (i as f32 * 0.0015, j as f32 * 0.0015);
                let d = x.hypot(y);
                if d <= r {
                    pts.push([0.5 + x, 0.1 + y, if d <= r_in { z1 } else { z0 }]);
                }
            }
        }
        pts
    }

    #[test]
    fn a_long_necked_bottle_is_held_by_its_neck_and_a_short_necked_one_by_its_body() {
        // body 5.6 cm wide up to 11.8 cm, neck 2.4 cm wide: 4.5 cm of neck leaves the pads
        // (4.9 cm below the palm's 8 mm clearance) 4 mm of body; they rise to clear it
        let long = grasp_from_cloud(&stepped_disc(0.012, 0.163, 0.028, 0.118)).unwrap();
        assert!((long.z - (0.118 + 0.013)).abs() < 1e-4, "{long:?}");
        // a 3 cm neck leaves them 1.9 cm of body: the usual height, top - 4 cm
        let short = grasp_from_cloud(&stepped_disc(0.012, 0.148, 0.028, 0.118)).unwrap();
        assert!((short.z - (0.148 - 0.04)).abs() < 1e-4, "{short:?}");
        // a plain cylinder: top - 4 cm
        let can = grasp_from_cloud(&stepped_disc(0.028, 0.1, 0.028, 0.1)).unwrap();
        assert!((can.z - 0.06).abs() < 1e-4, "{can:?}");
    }

    #[test]
    fn a_pen_beside_a_bottle_is_blocked_by_it_and_one_farther_away_is_not() {
        let mut r = Rng::new(3);
        let pen = crate::task::objects::make("Pen", "red", "plastic", &mut r);
        let bottle = crate::task::objects::make("Bottle", "blue", "glass", &mut r);
        let blocked = |dy: f32| {
            let mut w = World::new(&kin::Q_HOME);
            // a lying pen along x: the hand closes along y, the palm reaching 10 cm either way
            let i = w.add_object(&pen, pose_xyz_yaw(0.5, 0.0, 0.0, 0.0));
            let b = w.add_object(&bottle, pose_xyz_yaw(0.5, dy, 0.0, 0.0));
            w.run(60);
            let g = grasp_from_cloud(&top_points(&w, i)).unwrap();
            let pp = PickPlace {
                object: i,
                grasp: g,
                target: pose_xyz_yaw(0.4, -0.2, 0.0, 0.3),
                safe_z: 0.3,
            };
            (blocking_neighbour(&w, &pp), b)
        };
        let (near, b) = blocked(0.075);
        assert_eq!(near, Some(b));
        assert_eq!(blocked(0.2).0, None);
    }

    #[test]
    fn a_knife_between_two_bottles_is_picked_at_an_angle_and_placed() {
        let mut w = World::new(&kin::Q_HOME);
        let mut r = Rng::new(8);
        let knife = crate::task::objects::make("Knife", "red", "metal", &mut r);
        let bottle = crate::task::objects::make("Bottle", "blue", "glass", &mut r);
        // long axis along x: the hand closes along y, its palm reaching 10 cm either way
        let i = w.add_object(&knife, pose_xyz_yaw(0.55, -0.18, 0.0, 0.0));
        let a = w.add_object(&bottle, pose_xyz_yaw(0.55, -0.065, 0.0, 0.0));
        let b = w.add_object(&bottle, pose_xyz_yaw(0.55, -0.295, 0.0, 0.0));
        w.run(60);
        let (pa, pb) = (w.object_pose(a), w.object_pose(b));
        let mut c = Controller::new(&w);
        let g = grasp_from_cloud(&top_points(&w, i)).unwrap();
        let target = pose_xyz_yaw(0.45, 0.15, 0.0, 0.5);
        let pp = PickPlace {
            object: i,
            grasp: g,
            target,
            safe_z: 0.25,
        };
        let (own, others) = wrist_view(&w, i, g.x, g.y);
        let ch = choose_grasp(&w, &pp, &own, &others, &wrist_view(&w, i, 0.45, 0.15).1).unwrap();
        let close = (ch.grasp.yaw.sin(), -ch.grasp.yaw.cos());
        assert!(
            close.1.abs() < 0.97,
            "the hand still closes along y: {:?}",
            ch.grasp
        );
        pick_and_place(&mut c, &mut w, &pp).unwrap();
        w.run(120);
        let p = w.object_pose(i);
        let d = (p.translation - target.translation).length();
        assert!(
            d < 0.005 && tilt_of(&p) < 0.05,
            "knife at {:?}, tilt {}",
            p.translation,
            tilt_of(&p)
        );
        for (k, p0) in [(a, pa), (b, pb)] {
            let p1 = w.object_pose(k);
            assert!(
                (p1.translation - p0.translation).length() < 0.005 && tilt_of(&p1) < 0.05,
                "bottle {k} moved"
            );
        }
    }

    #[test]
    fn fork_knife_and_spoon_are_held_by_their_handles_and_placed_the_right_way_round() {
        use crate::task::objects::{make_in, DimBand};
        let mut r = Rng::new(40);
        for (k, class) in ["Fork", "Knife", "Spoon"].into_iter().enumerate() {
            let band = [DimBand::Test, DimBand::Train, DimBand::Test][k];
            let o = make_in(class, "blue", "metal", &mut r, band);
            let mut w = World::new(&kin::Q_HOME);
            let i = w.add_object(&o, pose_xyz_yaw(0.5, -0.15, 0.0, 0.3));
            w.run(60);
            let mut c = Controller::new(&w);
            let g = grasp_from_cloud(&top_points(&w, i)).unwrap();
            // turned by most of a half turn: the wrong way round would be 150 degrees off
            let target = pose_xyz_yaw(0.45, 0.15, 0.0, -0.9);
            let pp = PickPlace {
                object: i,
                grasp: g,
                target,
                safe_z: 0.25,
            };
            let (own, others) = wrist_view(&w, i, g.x, g.y);
            let ch =
                choose_grasp(&w, &pp, &own, &others, &wrist_view(&w, i, 0.45, 0.15).1).unwrap();
            // the grasp's centre lies on the handle (part 0), not on the tines, blade or bowl
            let l = w.object_pose(i).inverse() * Vector::new(ch.grasp.x, ch.grasp.y, 0.0);
            let h = o.parts[0];
            assert!(
                (l.x - h.offset[0]).abs() < h.half_extents()[0] && l.y.abs() < 0.01,
                "{class} held at {l:?}"
            );
            pick_and_place(&mut c, &mut w, &pp).unwrap();
            w.run(120);
            let p = w.object_pose(i);
            let d = (p.translation - target.translation).length();
            let dyaw = crate::sim::world::yaw_error(yaw_of(&p), yaw_of(&target), o.symmetry);
            assert!(
                d < 0.005 && dyaw < 0.05 && tilt_of(&p) < 0.05,
                "{class} at {:?}, {d:.4} m and {dyaw:.3} rad off, tilt {}",
                p.translation,
                tilt_of(&p)
            );
        }
    }

    #[test]
    fn pick_and_place_moves_a_box_to_its_target() {
        let mut w = World::new(&kin::Q_HOME);
        let b = crate::task::objects::make("Box", "red", "plastic", &mut Rng::new(4));
        let i = w.add_object(&b, pose_xyz_yaw(0.45, 0.2, 0.0, 0.4));
        w.run(60);
        let mut c = Controller::new(&w);
        let g = grasp_from_cloud(&top_points(&w, i)).unwrap();
        let target = pose_xyz_yaw(0.6, -0.15, 0.0, -0.3);
        let t0 = w.time;
        pick_and_place(
            &mut c,
            &mut w,
            &PickPlace {
                object: i,
                grasp: g,
                target,
                safe_z: 0.2,
            },
        )
        .unwrap();
        w.run(120);
        let p = w.object_pose(i);
        let d = (p.translation - target.translation).length();
        let dyaw = (yaw_of(&p) - yaw_of(&target)).rem_euclid(std::f32::consts::PI);
        let dyaw = dyaw.min(std::f32::consts::PI - dyaw);
        eprintln!(
            "placed within {d:.4} m, yaw {dyaw:.3}, sim {:.2} s",
            w.time - t0
        );
        assert!(d < 0.005, "position error {d}");
        assert!(dyaw < 0.035, "yaw error {dyaw}");
        assert!(tilt_of(&p) < 0.05);
    }
}
