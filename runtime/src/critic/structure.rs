//! Whether a plan agrees with its own structure: the predicted centroid positions `t_k` in
//! the structure frame (whose origin is the structure's centre, contract §5 labels) must form the
//! shape the sentence names. Costs in metres. No indexing that could panic: the C ABI links
//! no panic path.

use core::f32::consts::TAU;

use heapless::Vec;

use crate::language::Shape;
use crate::nets::pose::PoseOutput;
use crate::nets::MAX_OBJECTS;

type Values = Vec<f32, MAX_OBJECTS>;

/// Ascending insertion sort (at most 16 finite values).
fn sort(v: &mut [f32]) {
    for i in 1..v.len() {
        let mut j = i;
        while j > 0 {
            match v.get_mut(j - 1..=j) {
                Some([a, b]) if *a > *b => core::mem::swap(a, b),
                _ => break,
            }
            j -= 1;
        }
    }
}

fn hypot(x: f32, y: f32) -> f32 {
    libm::sqrtf(x * x + y * y)
}

/// The consistency cost of `pose` for `shape` (0 with fewer than 2 objects, for a table
/// setting, or an unknown shape).
pub fn consistency(shape: Option<Shape>, pose: &PoseOutput) -> f32 {
    let mut p: Vec<[f32; 2], MAX_OBJECTS> = Vec::new();
    for o in pose.objects.iter() {
        // capacities are equal
        let _ = p.push([o[0], o[1]]);
    }
    if p.len() < 2 {
        return 0.0;
    }
    match shape {
        Some(Shape::Circle) => circle(&p),
        Some(Shape::Line) => line(&p),
        Some(Shape::Tower) => tower(&p),
        Some(Shape::Dinner) | None => 0.0,
    }
}

/// Spread of the radii about their mean, plus how far the angular gaps between neighbours
/// stray from `2 pi / n` (as arc length on the mean radius).
fn circle(p: &[[f32; 2]]) -> f32 {
    let n = p.len() as f32;
    let mut th = Values::new();
    let mut mean = 0.0f32;
    for q in p {
        mean += hypot(q[0], q[1]);
        let _ = th.push(libm::atan2f(q[1], q[0]));
    }
    mean /= n;
    let spread = p
        .iter()
        .fold(0.0f32, |m, q| m.max((hypot(q[0], q[1]) - mean).abs()));
    sort(&mut th);
    let even = TAU / n;
    let (Some(&first), Some(&last)) = (th.first(), th.last()) else {
        return 0.0;
    };
    let mut gap_dev = (first + TAU - last - even).abs();
    for w in th.windows(2) {
        if let [a, b] = w {
            gap_dev = gap_dev.max((b - a - even).abs());
        }
    }
    spread + gap_dev * mean
}

/// Along the direction between the two farthest objects: the largest distance off that
/// line plus the largest departure of the sorted positions from even spacing.
fn line(p: &[[f32; 2]]) -> f32 {
    let Some(&p0) = p.first() else { return 0.0 };
    let (mut a, mut b, mut far) = (p0, p0, -1.0f32);
    for (i, qi) in p.iter().enumerate() {
        for qj in p.iter().skip(i + 1) {
            let (dx, dy) = (qj[0] - qi[0], qj[1] - qi[1]);
            let d = dx * dx + dy * dy;
            if d > far {
                (a, b, far) = (*qi, *qj, d);
            }
        }
    }
    let len = libm::sqrtf(far);
    if len <= 0.0 {
        return 0.0;
    }
    let d = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
    let mut s = Values::new();
    let mut off = 0.0f32;
    for q in p {
        let (x, y) = (q[0] - a[0], q[1] - a[1]);
        let _ = s.push(x * d[0] + y * d[1]);
        off = off.max((x * d[1] - y * d[0]).abs());
    }
    sort(&mut s);
    let (Some(&lo), Some(&hi)) = (s.first(), s.last()) else {
        return 0.0;
    };
    let steps = (s.len() - 1) as f32;
    let mut uneven = 0.0f32;
    for (k, v) in s.iter().enumerate() {
        let ideal = lo + (hi - lo) * k as f32 / steps;
        uneven = uneven.max((v - ideal).abs());
    }
    off + uneven
}

/// Largest horizontal distance of an object from the column through their mean.
fn tower(p: &[[f32; 2]]) -> f32 {
    let n = p.len() as f32;
    let (mut mx, mut my) = (0.0f32, 0.0f32);
    for q in p {
        mx += q[0];
        my += q[1];
    }
    (mx, my) = (mx / n, my / n);
    p.iter()
        .fold(0.0f32, |m, q| m.max(hypot(q[0] - mx, q[1] - my)))
}
