//! Hand-built boxes whose expected verdict follows from the geometry.

// small literal arrays of clones read more plainly here than slice::from_ref
#![allow(clippy::cloned_ref_to_slice_refs)]

extern crate std;
use std::vec::Vec;

use super::*;
use crate::language::Shape;
use crate::rotation::Transform;

/// The visible surface (top and four sides) of an upright box with its bottom at `z0`,
/// centred at `(cx, cy)`, half extents `hx`, `hy`, height `h`; 5 mm grid.
fn boxed(cx: f32, cy: f32, z0: f32, hx: f32, hy: f32, h: f32) -> Vec<[f32; 3]> {
    let mut v = Vec::new();
    let steps = |half: f32| (2.0 * half / 0.005) as i32;
    let (nx, ny, nz) = (steps(hx), steps(hy), (h / 0.005) as i32);
    for i in 0..=nx {
        for j in 0..=ny {
            v.push([
                cx - hx + 0.005 * i as f32,
                cy - hy + 0.005 * j as f32,
                z0 + h,
            ]);
        }
    }
    for k in 0..nz {
        let z = z0 + 0.005 * k as f32;
        for i in 0..=nx {
            let x = cx - hx + 0.005 * i as f32;
            v.push([x, cy - hy, z]);
            v.push([x, cy + hy, z]);
        }
        for j in 0..=ny {
            let y = cy - hy + 0.005 * j as f32;
            v.push([cx - hx, y, z]);
            v.push([cx + hx, y, z]);
        }
    }
    v
}

fn mean(c: &[[f32; 3]]) -> [f32; 3] {
    let n = c.len() as f32;
    let s = c
        .iter()
        .fold([0.0f32; 3], |a, p| [a[0] + p[0], a[1] + p[1], a[2] + p[2]]);
    [s[0] / n, s[1] / n, s[2] / n]
}

const I3: [[f32; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// A plan moving query cloud `k` by `moves[k]` (no turn), with structure-frame positions
/// `at[k]` (the structure frame at the origin).
fn plan(query: &[Vec<[f32; 3]>], moves: &[[f32; 3]], at: &[[f32; 2]]) -> PoseOutput {
    let mut p = PoseOutput {
        structure: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        ..PoseOutput::default()
    };
    for ((c, m), a) in query.iter().zip(moves).zip(at) {
        p.world
            .push(Transform {
                rotation: I3,
                translation: *m,
            })
            .unwrap();
        p.objects
            .push([a[0], a[1], 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
            .unwrap();
        p.centroids.push(mean(c)).unwrap();
    }
    p
}

fn clouds(v: &[Vec<[f32; 3]>]) -> Vec<ObjectCloud<'_>> {
    v.iter()
        .map(|c| ObjectCloud { xyz: c, rgb: None })
        .collect()
}

fn run(query: &[Vec<[f32; 3]>], others: &[Vec<[f32; 3]>], moves: &[[f32; 3]]) -> Score {
    let at: Vec<[f32; 2]> = moves.iter().map(|_| [0.0, 0.0]).collect();
    score(
        &Table::default(),
        &clouds(query),
        &clouds(others),
        &plan(query, moves, &at),
        None,
    )
    .unwrap()
}

/// A 6 x 6 x 5 cm box on the table at (0.5, 0).
fn cube() -> Vec<[f32; 3]> {
    boxed(0.5, 0.0, 0.0, 0.03, 0.03, 0.05)
}

#[test]
fn a_box_left_on_the_table_costs_nothing() {
    let s = run(&[cube()], &[], &[[0.0, 0.1, 0.0]]);
    assert_eq!(s, Score::default());
}

#[test]
fn table_term_measures_the_overhang() {
    // moved to x = 0.98: its far side at 1.01, 1 cm past the table's end
    let s = run(&[cube()], &[], &[[0.48, 0.0, 0.0]]);
    assert!((s.table - 0.01).abs() < 1e-4, "{s:?}");
    assert_eq!(s.collision + s.support, 0.0);
}

/// A plan with `rotation` as every object's world rotation, the centroid carried by `shift`.
fn turned(query: &[Vec<[f32; 3]>], rotation: [[f32; 3]; 3], shift: [f32; 3]) -> PoseOutput {
    let mut p = plan(query, &[[0.0; 3]], &[[0.0; 2]]);
    // translation t with R c + t = c + shift: the centroid goes where `shift` says
    let c = p.centroids[0];
    let rc = Transform {
        rotation,
        translation: [0.0; 3],
    }
    .apply(&c);
    p.world[0] = Transform {
        rotation,
        translation: [
            c[0] + shift[0] - rc[0],
            c[1] + shift[1] - rc[1],
            c[2] + shift[2] - rc[2],
        ],
    };
    p
}

#[test]
fn the_plan_is_scored_as_executed_upright_turned_and_on_the_table() {
    let q = [cube()];
    let t = Table::default();
    // pushed 4 cm into the table: the host puts it on the table instead
    let sunk = score(
        &t,
        &clouds(&q),
        &[],
        &turned(&q, I3, [0.0, 0.0, -0.04]),
        None,
    )
    .unwrap();
    assert_eq!(sunk, Score::default());
    // tipped a quarter turn about y (its points would reach 2.5 cm below the table): a
    // top-down grasp cannot tilt it, so it stands where it was
    let tipped = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]];
    let s = score(&t, &clouds(&q), &[], &turned(&q, tipped, [0.0; 3]), None).unwrap();
    assert_eq!(s, Score::default());
    // the yaw is executed: a 20 cm long bar at the table's end, turned a quarter turn about
    // z, goes from lying across the table to sticking 5 cm past its end
    let bar = [boxed(0.95, 0.0, 0.0, 0.01, 0.1, 0.02)];
    let quarter = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
    let across = score(&t, &clouds(&bar), &[], &turned(&bar, I3, [0.0; 3]), None).unwrap();
    assert_eq!(across, Score::default());
    let along = score(
        &t,
        &clouds(&bar),
        &[],
        &turned(&bar, quarter, [0.0; 3]),
        None,
    )
    .unwrap();
    assert!((along.table - 0.05).abs() < 1e-4, "{along:?}");
    // and the same turn tilted 30 degrees about its new long axis still executes the turn alone
    // 30 degrees to four digits, as the expected values were computed
    #[allow(clippy::approx_constant)]
    let (c, s30) = (libm::cosf(0.5236), libm::sinf(0.5236));
    let tilt = [[1.0, 0.0, 0.0], [0.0, c, -s30], [0.0, s30, c]];
    let mut both = [[0.0f32; 3]; 3];
    for (i, row) in both.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (tilt[i][0] * quarter[0][j] + tilt[i][1] * quarter[1][j])
                + tilt[i][2] * quarter[2][j];
        }
    }
    let tilted = score(&t, &clouds(&bar), &[], &turned(&bar, both, [0.0; 3]), None).unwrap();
    assert!(
        (tilted.table - along.table).abs() < 1e-5 && tilted.support == 0.0,
        "{tilted:?} vs {along:?}"
    );
}

#[test]
fn two_boxes_in_one_place_collide_and_apart_do_not() {
    let (a, b) = (cube(), boxed(0.3, 0.2, 0.0, 0.03, 0.03, 0.05));
    // b carried onto a's place: they coincide
    let same = run(
        &[a.clone(), b.clone()],
        &[],
        &[[0.0, 0.0, 0.0], [0.2, -0.2, 0.0]],
    );
    assert!(same.collision > 0.005, "{same:?}");
    // b carried to 1 cm beside a (gap above the 6 mm clearance)
    let apart = run(
        &[a.clone(), b.clone()],
        &[],
        &[[0.0, 0.0, 0.0], [0.2 + 0.07, -0.2, 0.0]],
    );
    assert_eq!(apart.collision, 0.0, "{apart:?}");
    // half overlapping is between the two
    let half = run(&[a, b], &[], &[[0.0, 0.0, 0.0], [0.2 + 0.03, -0.2, 0.0]]);
    assert!(
        half.collision > 0.0 && half.collision < same.collision,
        "{half:?} {same:?}"
    );
}

#[test]
fn a_placed_box_may_not_enter_one_that_stays() {
    let stays = cube();
    let moved = boxed(0.3, 0.2, 0.0, 0.03, 0.03, 0.05);
    let into = run(&[moved.clone()], &[stays.clone()], &[[0.2, -0.2, 0.0]]);
    assert!(into.collision > 0.005, "{into:?}");
    let beside = run(&[moved], &[stays], &[[0.2, -0.12, 0.0]]);
    assert_eq!(beside.collision, 0.0);
}

#[test]
fn a_box_in_the_air_is_unsupported_by_its_drop() {
    let s = run(&[cube()], &[], &[[0.0, 0.0, 0.10]]);
    assert!((s.support - 0.10).abs() < 1e-4, "{s:?}");
    assert_eq!(s.table + s.collision, 0.0);
}

#[test]
fn a_box_stacked_on_another_is_supported_and_overhanging_is_not() {
    let base = cube(); // top at 5 cm
    let top = boxed(0.3, 0.2, 0.0, 0.02, 0.02, 0.04);
    // centred on the base, bottom on its top
    let on = run(&[top.clone()], &[base.clone()], &[[0.2, -0.2, 0.05]]);
    assert_eq!(on, Score::default(), "{on:?}");
    // centre 4 cm off the base's centre, 1 cm beyond its edge: 1 cm of overlap, and the
    // supporting points end 1 cm short of its centroid
    let off = run(&[top.clone()], &[base.clone()], &[[0.2 + 0.04, -0.2, 0.05]]);
    assert!((off.support - 0.01).abs() < 1e-3, "{off:?}");
    // 3 cm above the base: falls 3 cm
    let high = run(&[top], &[base], &[[0.2, -0.2, 0.08]]);
    assert!((high.support - 0.03).abs() < 1e-3, "{high:?}");
}

fn structure_of(shape: Option<Shape>, at: &[[f32; 2]]) -> f32 {
    let q: Vec<Vec<[f32; 3]>> = at.iter().map(|_| cube()).collect();
    let moves: Vec<[f32; 3]> = at.iter().map(|_| [0.0; 3]).collect();
    structure::consistency(shape, &plan(&q, &moves, at))
}

#[test]
fn an_even_circle_is_consistent_and_a_bunched_one_is_not() {
    let ring = |th: &[f32]| -> Vec<[f32; 2]> {
        th.iter()
            .map(|t| [0.1 * libm::cosf(*t), 0.1 * libm::sinf(*t)])
            .collect()
    };
    let q = core::f32::consts::FRAC_PI_2;
    let even = structure_of(
        Some(Shape::Circle),
        &ring(&[0.3, 0.3 + q, 0.3 + 2.0 * q, 0.3 + 3.0 * q]),
    );
    assert!(even < 1e-5, "{even}");
    // two neighbours a quarter turn apart each side of a half turn: gap error pi/2 on r = 0.1
    let bunched = structure_of(Some(Shape::Circle), &ring(&[0.0, q, 2.0 * q]));
    assert!(bunched > 0.03, "{bunched}");
    // one object at radius 0.15 instead of 0.1
    let mut r = ring(&[0.0, q, 2.0 * q, 3.0 * q]);
    r[1] = [0.0, 0.15];
    assert!(structure_of(Some(Shape::Circle), &r) > 0.03);
}

#[test]
fn an_even_line_is_consistent_and_a_bent_or_uneven_one_is_not() {
    let even = structure_of(
        Some(Shape::Line),
        &[[0.0, -0.1], [0.0, 0.0], [0.0, 0.1], [0.0, 0.2]],
    );
    assert!(even < 1e-5, "{even}");
    let bent = structure_of(Some(Shape::Line), &[[0.0, -0.1], [0.05, 0.0], [0.0, 0.1]]);
    assert!((bent - 0.05).abs() < 1e-4, "{bent}");
    let uneven = structure_of(Some(Shape::Line), &[[0.0, -0.1], [0.0, 0.06], [0.0, 0.1]]);
    assert!((uneven - 0.06).abs() < 1e-4, "{uneven}");
    // a tower's column and a table setting have their own tests or none
    assert!(structure_of(Some(Shape::Tower), &[[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]) == 0.0);
    assert!((structure_of(Some(Shape::Tower), &[[0.0, 0.0], [0.04, 0.0]]) - 0.02).abs() < 1e-6);
    assert_eq!(structure_of(None, &[[0.0, 0.0], [0.3, 0.1]]), 0.0);
    assert_eq!(
        structure_of(Some(Shape::Dinner), &[[0.0, 0.0], [0.3, 0.1]]),
        0.0
    );
}

#[test]
fn bad_inputs_are_typed_errors() {
    let q = [cube()];
    let c = clouds(&q);
    let p = plan(&q, &[[0.0; 3]], &[[0.0; 2]]);
    for t in [
        Table {
            z: f32::NAN,
            ..Table::default()
        },
        Table {
            x: [1.0, 0.0],
            ..Table::default()
        },
        Table {
            y: [0.2, 0.2],
            ..Table::default()
        },
    ] {
        assert_eq!(score(&t, &c, &[], &p, None), Err(RunError::BadTable));
    }
    let t = Table::default();
    assert_eq!(score(&t, &[], &[], &p, None), Err(RunError::BadPlan));
    let mut nan = p.clone();
    nan.world[0].translation[1] = f32::INFINITY;
    assert_eq!(score(&t, &c, &[], &nan, None), Err(RunError::BadPlan));
    assert_eq!(
        score(
            &t,
            &[ObjectCloud {
                xyz: &[],
                rgb: None
            }],
            &[],
            &p,
            None
        ),
        Err(RunError::EmptyObject { object: 0 })
    );
    let mut bad = cube();
    bad[3][2] = f32::NAN;
    let b = [bad];
    assert_eq!(
        score(&t, &c, &clouds(&b), &p, None),
        Err(RunError::NonFinitePoint {
            object: 1,
            point: 3
        })
    );
    let many: Vec<ObjectCloud<'_>> = (0..33).map(|_| c[0]).collect();
    assert!(matches!(
        score(&t, &c, &many[1..], &p, None),
        Err(RunError::TooManyObjects { given: 33, .. })
    ));
    let mut big = cube();
    big[2][0] = 2e4;
    let b = [big];
    assert_eq!(
        score(&t, &clouds(&b), &[], &p, None),
        Err(RunError::PointOutOfRange {
            object: 0,
            point: 2
        })
    );
    // absurd but finite plans: the worst finite score, never infinity or NaN
    let q2 = [cube(), cube()];
    for (moves, at) in [
        ([[0.0; 3], [3e38, 0.0, 0.0]], [[0.0; 2]; 2]),
        ([[0.0; 3]; 2], [[-3e38, 0.0], [3e38, 0.0]]),
    ] {
        let s = score(
            &t,
            &clouds(&q2),
            &[],
            &plan(&q2, &moves, &at),
            Some(Shape::Line),
        )
        .unwrap();
        assert!(s.structure == f32::MAX && s.total == f32::MAX, "{s:?}");
    }
}

#[test]
fn same_plan_same_bits_and_the_first_best_wins_ties() {
    let q = [cube(), boxed(0.3, 0.2, 0.0, 0.03, 0.03, 0.05)];
    let moves = [[0.0, 0.0, 0.0], [0.21, -0.19, 0.005]];
    let a = run(&q, &[], &moves);
    let b = run(&q, &[], &moves);
    assert_eq!(a.total.to_bits(), b.total.to_bits());
    assert!(a.total > 0.0);
    let z = Score::default();
    assert_eq!(best(&[a, z, z]), Some(1));
    assert_eq!(best(&[]), None);
}

fn sc(table: f32, collision: f32, support: f32, structure: f32) -> Score {
    Score {
        table,
        collision,
        support,
        structure,
        total: ((table + collision) + support) + structure,
    }
}

/// The deterministic plan (index 0) stays unless a sample is physically better by more than
/// the margin; then the physically best, the lowest total among them, the first on a tie.
#[test]
fn choice_keeps_the_deterministic_plan_unless_physically_beaten() {
    assert_eq!(best(&[]), None);
    // a sample with a lower total from the structure term alone does not displace it
    assert_eq!(
        best(&[sc(0.0, 0.0, 0.0, 0.05), sc(0.0, 0.0, 0.0, 0.01)]),
        Some(0)
    );
    // nor does one with equal physical costs and a lower total
    assert_eq!(
        best(&[sc(0.0, 0.02, 0.0, 0.05), sc(0.0, 0.02, 0.0, 0.0)]),
        Some(0)
    );
    // nor one physically better by less than the margin
    assert_eq!(
        best(&[
            sc(0.0, 0.02, 0.0, 0.0),
            sc(0.0, 0.02 - 0.9 * MARGIN, 0.0, 0.0)
        ]),
        Some(0)
    );
    // lower physical costs by more than the margin do, even with a higher total
    assert_eq!(
        best(&[sc(0.0, 0.02, 0.0, 0.0), sc(0.0, 0.01, 0.0, 0.5)]),
        Some(1)
    );
    // among the physically best samples, the lowest total, then the first
    let s = [
        sc(0.03, 0.0, 0.0, 0.0),
        sc(0.0, 0.0, 0.01, 0.2),
        sc(0.0, 0.01, 0.0, 0.15),
        sc(0.0, 0.0, 0.01, 0.1),
        sc(0.01, 0.0, 0.0, 0.1),
    ];
    assert_eq!(best(&s), Some(3));
    // a later sample with lower physical costs still wins after a tie was kept
    assert_eq!(
        best(&[
            sc(0.0, 0.02, 0.0, 0.0),
            sc(0.0, 0.02, 0.0, 0.0),
            sc(0.0, 0.0, 0.0, 0.9)
        ]),
        Some(2)
    );
    // a sample within the margin of the chosen one but past the bar still ranks by cost
    assert_eq!(
        best(&[
            sc(0.0, 0.02, 0.0, 0.0),
            sc(0.0, 0.01, 0.0, 0.3),
            sc(0.0, 0.0095, 0.0, 0.4)
        ]),
        Some(2)
    );
    // offer reports whether the candidate became the choice
    let mut c = Choice::default();
    assert!(c.offer(0, &sc(0.0, 0.01, 0.0, 0.0)));
    assert!(!c.offer(1, &sc(0.0, 0.01, 0.0, 0.0)));
    assert!(c.offer(2, &sc(0.0, 0.0, 0.0, 0.3)));
    assert_eq!(c.index(), Some(2));
    // the worst score (out of range, f32::MAX everywhere) never overflows into a win
    let w = f32::MAX;
    assert_eq!(sc(w, w, w, w).physical(), f32::MAX);
    assert_eq!(
        best(&[
            Score {
                table: w,
                collision: w,
                support: w,
                structure: w,
                total: w
            },
            sc(0.0, 0.0, 0.0, 1.0)
        ]),
        Some(1)
    );
}

/// The module's stated stack bound: every body of a full plan in under 3 KiB.
#[test]
fn the_bodies_of_a_full_plan_fit_in_3_kib() {
    assert!(
        size_of::<Bodies<'static>>() < 3 * 1024,
        "{}",
        size_of::<Bodies<'static>>()
    );
}

#[test]
fn a_stack_placed_low_rests_on_its_base_and_a_place_on_the_table_collides() {
    let base = cube(); // 0.5, 0: bottom 0, top 5 cm
    let top = boxed(0.3, 0.2, 0.0, 0.02, 0.02, 0.04);
    // its bottom 3 cm into the base (2 cm above the table): the arm stops on the base's top
    let low = run(&[top.clone()], &[base.clone()], &[[0.2, -0.2, 0.02]]);
    assert_eq!(low, Score::default(), "{low:?}");
    // the base placed first in the same plan serves as well
    let both = run(
        &[base.clone(), top.clone()],
        &[],
        &[[0.0, 0.1, 0.0], [0.2, -0.1, 0.02]],
    );
    assert_eq!(both, Score::default(), "{both:?}");
    // half on the base's edge: it rests there, tilting off it (support, not collision)
    let edge = run(&[top.clone()], &[base.clone()], &[[0.2 + 0.04, -0.2, 0.02]]);
    assert!(edge.collision == 0.0 && edge.support > 0.005, "{edge:?}");
    // its bottom 5 mm above the table: a place on the table, into the base
    let through = run(&[top], &[base], &[[0.2, -0.2, 0.005]]);
    assert!(through.collision > 0.005, "{through:?}");
}
