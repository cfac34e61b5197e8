//! How the host executes a plan: the order of its moves, and a clear place for each.
//!
//! StructFormer decodes the objects in its own order, and a placement in that order can land
//! on an object that has not been moved yet (traced in the line episodes: a can placed where
//! another can still stood, a bowl onto a bowl; both tipped). The host therefore executes
//! a move only once the place it goes to is clear of the objects still waiting to move,
//! without ever changing the order of two moves whose places overlap, which is how a
//! tower is stacked ([`execution_order`]). A place on the table that still touches an object
//! (two predicted places that overlap: a mouse put on the end of a fork) is shifted by the
//! least that clears it, at most [`MAX_SHIFT`] ([`clear_shift`]). Footprints are the planar
//! points of the planner's own observations (where an object stands, and the same points
//! carried by its move), so none of this needs anything a real host lacks.

/// Two footprints overlap, for the ordering, when some pair of their points is closer than
/// this (m). Partial clouds see the near side of an object only, so the margin is generous.
pub const FOOTPRINT_MARGIN: f32 = 0.012;
/// Points of two footprints closer than this (m) touch, when a place is checked before a
/// placement (tighter than the ordering's margin: a shift moves the structure).
pub const TOUCH_MARGIN: f32 = 0.005;
/// Largest shift of a place (m), the step of the search, and the directions tried per step.
pub const MAX_SHIFT: f32 = 0.04;
pub const SHIFT_STEP: f32 = 0.005;
pub const SHIFT_DIRECTIONS: usize = 16;
/// Only places whose object frame is below this height (m) are shifted: a place above the
/// table is on another object by design (a tower).
pub const ON_TABLE_Z: f32 = 0.01;
/// Cell of the occupancy grids (m): fine against the margins, and dense clouds (a few mm
/// between points) leave no holes once dilated.
pub const CELL: f32 = 0.0025;
/// Grids are cut at this many cells a side (4 m at [`CELL`]): clouds lie over a 1 m table.
const MAX_CELLS: usize = 1600;

/// Planar points dilated by a margin, on a grid: whether a point comes within the margin of
/// any of them is one lookup (to within a cell's half diagonal).
pub struct Occupancy {
    x0: f32,
    y0: f32,
    nx: usize,
    ny: usize,
    cells: Vec<bool>,
}

impl Occupancy {
    pub fn new(points: &[[f32; 2]], margin: f32) -> Self {
        let finite = || {
            points
                .iter()
                .filter(|p| p[0].is_finite() && p[1].is_finite())
        };
        let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
        for p in finite() {
            lo = [lo[0].min(p[0]), lo[1].min(p[1])];
            hi = [hi[0].max(p[0]), hi[1].max(p[1])];
        }
        if lo[0] > hi[0] {
            return Occupancy {
                x0: 0.0,
                y0: 0.0,
                nx: 0,
                ny: 0,
                cells: Vec::new(),
            };
        }
        let pad = margin + CELL;
        let (x0, y0) = (lo[0] - pad, lo[1] - pad);
        let size =
            |a: f32, b: f32| ((((b - a) + 2.0 * pad) / CELL).ceil() as usize + 1).min(MAX_CELLS);
        let (nx, ny) = (size(lo[0], hi[0]), size(lo[1], hi[1]));
        let mut cells = vec![false; nx * ny];
        let r = (margin / CELL).ceil() as i64;
        for p in finite() {
            let (ci, cj) = (((p[0] - x0) / CELL) as i64, ((p[1] - y0) / CELL) as i64);
            for i in (ci - r).max(0)..=(ci + r).min(nx as i64 - 1) {
                for j in (cj - r).max(0)..=(cj + r).min(ny as i64 - 1) {
                    let (cx, cy) = (x0 + (i as f32 + 0.5) * CELL, y0 + (j as f32 + 0.5) * CELL);
                    if (cx - p[0]).powi(2) + (cy - p[1]).powi(2) < margin * margin {
                        cells[i as usize * ny + j as usize] = true;
                    }
                }
            }
        }
        Occupancy {
            x0,
            y0,
            nx,
            ny,
            cells,
        }
    }

    /// Whether `p` is within the margin of the points (its cell's centre is).
    pub fn contains(&self, p: [f32; 2]) -> bool {
        let (fi, fj) = ((p[0] - self.x0) / CELL, (p[1] - self.y0) / CELL);
        if !(fi >= 0.0 && fj >= 0.0) {
            return false;
        }
        let (i, j) = (fi as usize, fj as usize);
        i < self.nx && j < self.ny && self.cells[i * self.ny + j]
    }
}

/// The planar (x, y) points of a cloud.
pub fn planar(xyz: &[[f32; 3]]) -> impl Iterator<Item = [f32; 2]> + '_ {
    xyz.iter().map(|p| [p[0], p[1]])
}

/// Whether two planar point sets come within `margin` of each other.
pub fn footprints_overlap(a: &[[f32; 2]], b: &[[f32; 2]], margin: f32) -> bool {
    let occ = Occupancy::new(b, margin);
    a.iter().any(|&p| occ.contains(p))
}

/// The least planar shift of footprint `goal` (searched in steps of [`SHIFT_STEP`] up to
/// [`MAX_SHIFT`], over [`SHIFT_DIRECTIONS`] directions, those pointing away from where it
/// touches first) after which it comes within [`TOUCH_MARGIN`] of none of `others`:
/// `Some([0, 0])` when it touches nothing, `None` when no shift in range clears it.
pub fn clear_shift(goal: &[[f32; 2]], others: &[[f32; 2]]) -> Option<[f32; 2]> {
    let occ = Occupancy::new(others, TOUCH_MARGIN);
    let touching: Vec<[f32; 2]> = goal.iter().copied().filter(|&p| occ.contains(p)).collect();
    if touching.is_empty() {
        return Some([0.0, 0.0]);
    }
    let mean = |ps: &[[f32; 2]]| {
        let n = ps.len() as f32;
        ps.iter()
            .fold([0.0f32; 2], |c, p| [c[0] + p[0] / n, c[1] + p[1] / n])
    };
    let (centre, hit) = (mean(goal), mean(&touching));
    let away = (centre[1] - hit[1]).atan2(centre[0] - hit[0]);
    let mut dirs: Vec<f32> = (0..SHIFT_DIRECTIONS)
        .map(|k| away + std::f32::consts::TAU * k as f32 / SHIFT_DIRECTIONS as f32)
        .collect();
    dirs.sort_by(|a, b| (1.0 - (a - away).cos()).total_cmp(&(1.0 - (b - away).cos())));
    let steps = (MAX_SHIFT / SHIFT_STEP).round() as usize;
    for s in 1..=steps {
        let r = SHIFT_STEP * s as f32;
        for &d in &dirs {
            let shift = [r * d.cos(), r * d.sin()];
            if !goal
                .iter()
                .any(|p| occ.contains([p[0] + shift[0], p[1] + shift[1]]))
            {
                return Some(shift);
            }
        }
    }
    None
}

/// Execution order (indices into the moves) for moves whose objects now cover `now[k]` and
/// after their move cover `goal[k]`. Move `j` goes before move `i` when `i`'s place
/// overlaps where `j` now stands; moves whose places overlap keep their decoding order.
/// Among the moves free to go the first decoded goes first; where the constraints form a
/// cycle, the first decoded move whose overlapping predecessors are done goes anyway.
pub fn execution_order(now: &[Vec<[f32; 2]>], goal: &[Vec<[f32; 2]>]) -> Vec<usize> {
    let n = now.len().min(goal.len());
    // stack[i][j]: i's place overlaps j's (j decoded first), so j goes first, always;
    // clear[i][j]: i's place overlaps where j stands now, so j goes first where it can
    let mut stack = vec![vec![false; n]; n];
    let mut clear = vec![vec![false; n]; n];
    for i in 0..n {
        for j in 0..n {
            if i == j {
                continue;
            }
            if j < i && footprints_overlap(&goal[i], &goal[j], FOOTPRINT_MARGIN) {
                stack[i][j] = true;
            }
            if footprints_overlap(&goal[i], &now[j], FOOTPRINT_MARGIN) {
                clear[i][j] = true;
            }
        }
    }
    let mut done = vec![false; n];
    let mut order = Vec::with_capacity(n);
    let ready = |i: usize, done: &[bool], with_clear: bool| {
        (0..n).all(|j| done[j] || !(stack[i][j] || with_clear && clear[i][j]))
    };
    while order.len() < n {
        let pending = || (0..n).filter(|&i| !done[i]);
        let next = pending()
            .find(|&i| ready(i, &done, true))
            .or_else(|| pending().find(|&i| ready(i, &done, false)))
            .or_else(|| pending().next());
        let Some(k) = next else { break };
        done[k] = true;
        order.push(k);
    }
    order
}

/// Distance (m) that a neighbour moved out of the way keeps from the places still to be
/// filled and from the object it blocked: the palm's half length (10 cm) and a margin, so
/// that it blocks neither that pick nor a later place.
pub const ASIDE_CLEARANCE: f32 = 0.11;
/// Distance (m) it keeps from the other objects where it is put down.
pub const ASIDE_GAP: f32 = 0.01;
/// Radii (m) and directions of the spots tried for it, the nearest first.
pub const ASIDE_RADII: [f32; 6] = [0.1, 0.14, 0.18, 0.22, 0.26, 0.3];
pub const ASIDE_DIRECTIONS: usize = 16;

/// Where to move a neighbour that blocks a pick, as an offset of its footprint `fp`: the
/// nearest spot on [`ASIDE_RADII`] where the moved footprint keeps [`ASIDE_CLEARANCE`] from
/// `keep_clear`, [`ASIDE_GAP`] from `occupied`, and where `allowed` holds for the offset
/// (the caller's test that the object's frame moved by it is on the table and in the arm's
/// easy reach). `None` where no spot qualifies.
pub fn aside_offset(
    fp: &[[f32; 2]],
    keep_clear: &[[f32; 2]],
    occupied: &[[f32; 2]],
    allowed: impl Fn([f32; 2]) -> bool,
) -> Option<[f32; 2]> {
    if fp.is_empty() {
        return None;
    }
    let keep = Occupancy::new(keep_clear, ASIDE_CLEARANCE);
    let taken = Occupancy::new(occupied, ASIDE_GAP);
    for r in ASIDE_RADII {
        for k in 0..ASIDE_DIRECTIONS {
            let a = k as f32 * std::f32::consts::TAU / ASIDE_DIRECTIONS as f32;
            let d = [r * a.cos(), r * a.sin()];
            if allowed(d)
                && fp.iter().all(|p| {
                    let q = [p[0] + d[0], p[1] + d[1]];
                    !keep.contains(q) && !taken.contains(q)
                })
            {
                return Some(d);
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4 cm square of points 2 mm apart (a cloud's density) centred at (x, y).
    fn square(x: f32, y: f32) -> Vec<[f32; 2]> {
        (0..441)
            .map(|k| {
                [
                    x - 0.02 + 0.002 * (k % 21) as f32,
                    y - 0.02 + 0.002 * (k / 21) as f32,
                ]
            })
            .collect()
    }

    #[test]
    fn overlap_is_decided_by_the_margin() {
        // squares 4 cm wide: centres 5 cm apart leave a 1 cm gap (< margin), 6.5 cm a 2.5 cm gap
        let m = FOOTPRINT_MARGIN;
        assert!(footprints_overlap(&square(0.0, 0.0), &square(0.05, 0.0), m));
        assert!(!footprints_overlap(
            &square(0.0, 0.0),
            &square(0.065, 0.0),
            m
        ));
        assert!(!footprints_overlap(&square(0.0, 0.0), &[], m));
        // offset grids (points of one between points of the other) overlap all the same
        assert!(footprints_overlap(
            &square(0.001, 0.001),
            &square(0.0, 0.0),
            TOUCH_MARGIN
        ));
        // non-finite points are ignored
        assert!(!footprints_overlap(
            &square(0.0, 0.0),
            &[[f32::NAN, 0.0], [0.5, f32::INFINITY]],
            m
        ));
    }

    #[test]
    fn a_move_waits_for_the_object_standing_on_its_place() {
        // move 0 goes where object 1 stands; object 1 goes elsewhere
        let now = vec![square(0.0, 0.0), square(0.3, 0.0), square(0.0, 0.3)];
        let goal = vec![square(0.3, 0.01), square(0.5, 0.2), square(0.6, -0.2)];
        assert_eq!(execution_order(&now, &goal), vec![1, 0, 2]);
        // the chain 0 -> 1's place, 1 -> 2's place: 2 first, then 1, then 0
        let goal = vec![square(0.3, 0.0), square(0.0, 0.3), square(0.6, -0.2)];
        assert_eq!(execution_order(&now, &goal), vec![2, 1, 0]);
    }

    #[test]
    fn nothing_in_the_way_keeps_the_decoding_order() {
        let now = vec![square(0.0, 0.0), square(0.3, 0.0), square(0.0, 0.3)];
        let goal = vec![square(0.5, 0.0), square(0.6, 0.1), square(0.5, 0.25)];
        assert_eq!(execution_order(&now, &goal), vec![0, 1, 2]);
        // an object whose place overlaps where it stands itself is not in its own way
        let goal = vec![square(0.01, 0.0), square(0.6, 0.1), square(0.5, 0.25)];
        assert_eq!(execution_order(&now, &goal), vec![0, 1, 2]);
    }

    #[test]
    fn a_place_touching_an_object_is_shifted_away_from_it_by_the_least_that_clears() {
        let cat = |v: &[Vec<[f32; 2]>]| v.concat();
        let touches = |g: &[[f32; 2]], s: [f32; 2], o: &[[f32; 2]]| {
            footprints_overlap(
                &g.iter()
                    .map(|p| [p[0] + s[0], p[1] + s[1]])
                    .collect::<Vec<_>>(),
                o,
                TOUCH_MARGIN,
            )
        };
        // 4 cm squares, centres 4 cm apart: they touch; it moves right, away, by one or two steps
        let others = cat(&[square(0.0, 0.0), square(0.3, 0.3)]);
        let s = clear_shift(&square(0.04, 0.0), &others).unwrap();
        assert!(
            s[0] > 0.0 && s[0].hypot(s[1]) <= 2.0 * SHIFT_STEP + 1e-6,
            "{s:?}"
        );
        assert!(!touches(&square(0.04, 0.0), s, &others));
        // a clear place is left alone; one on top of an object cannot be cleared in range
        assert_eq!(
            clear_shift(&square(0.1, 0.0), &square(0.0, 0.0)),
            Some([0.0, 0.0])
        );
        assert_eq!(clear_shift(&square(0.0, 0.0), &square(0.0, 0.0)), None);
        // wedged between two neighbours, no shift along the row clears it, and across the
        // row it would have to go 4.5 cm: the place is left as predicted
        assert_eq!(
            clear_shift(
                &square(0.04, 0.0),
                &cat(&[square(0.0, 0.0), square(0.08, 0.0)])
            ),
            None
        );
        // with a 1.4 cm gap on the right it goes right, 0.5 to 0.9 cm, in at most two steps
        let others = cat(&[square(0.0, 0.0), square(0.094, 0.0)]);
        let s = clear_shift(&square(0.04, 0.0), &others).unwrap();
        assert!(
            s[0] > 0.0045 && s[0] < 0.0095 && s[0].hypot(s[1]) < 0.0101,
            "{s:?}"
        );
        assert!(!touches(&square(0.04, 0.0), s, &others));
    }

    #[test]
    fn a_stack_keeps_its_order_even_when_the_base_goes_where_the_top_stands() {
        // tower: 0 at the bottom, placed where 1 stands now; 1 goes on top of 0
        let now = vec![square(0.0, 0.0), square(0.3, 0.0)];
        let goal = vec![square(0.3, 0.0), square(0.3, 0.0)];
        assert_eq!(execution_order(&now, &goal), vec![0, 1]);
        // a swap of places is a cycle: decoding order
        let goal = vec![square(0.3, 0.0), square(0.0, 0.0)];
        assert_eq!(execution_order(&now, &goal), vec![0, 1]);
    }

    #[test]
    fn a_neighbour_goes_aside_clear_of_the_places_and_the_others() {
        // blocker at the origin; the place still to fill 12 cm to its east, the picked
        // object just west of it, another object 10 cm to its north
        let fp = square(0.0, 0.0);
        let keep: Vec<[f32; 2]> = square(0.12, 0.0)
            .into_iter()
            .chain(square(-0.07, 0.0))
            .collect();
        let occupied = square(0.0, 0.1);
        let d = aside_offset(&fp, &keep, &occupied, |_| true).expect("a spot");
        let moved: Vec<[f32; 2]> = fp.iter().map(|p| [p[0] + d[0], p[1] + d[1]]).collect();
        let dist = |a: &[[f32; 2]], b: &[[f32; 2]]| {
            a.iter()
                .flat_map(|p| b.iter().map(move |q| (p[0] - q[0]).hypot(p[1] - q[1])))
                .fold(f32::MAX, f32::min)
        };
        assert!(dist(&moved, &keep) >= ASIDE_CLEARANCE - CELL, "{d:?}");
        assert!(dist(&moved, &occupied) >= ASIDE_GAP - CELL, "{d:?}");
        // a spot on one of the rings
        let r = d[0].hypot(d[1]);
        assert!(ASIDE_RADII.iter().any(|&x| (x - r).abs() < 1e-4), "{r}");
        // nothing allowed: no spot
        assert_eq!(aside_offset(&fp, &keep, &occupied, |_| false), None);
        assert_eq!(aside_offset(&[], &keep, &occupied, |_| true), None);
    }
}
