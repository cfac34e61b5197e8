//! Procedural object library: every class of the vocabulary built from primitives (boxes,
//! upright or lying cylinders, balls) with random dimensions, a color and a material.
//! Object frame: origin at the centre of the footprint on the support surface, z up.
//! Dimensions are chosen so that every object has a top-down grasp that fits the Panda hand
//! (opening 8 cm): a horizontal extent of at most 6.5 cm across some direction.

use crate::rng::Rng;
use crate::sim::body::{ObjectSpec, Part, Shape};
use serde::{Deserialize, Serialize};

pub const CLASSES: [&str; 35] = [
    "Bag",
    "Basket",
    "BeerBottle",
    "Book",
    "Bottle",
    "Bowl",
    "Box",
    "Calculator",
    "Can",
    "Candle",
    "Cap",
    "CellPhone",
    "Controller",
    "Cup",
    "Donut",
    "Flashlight",
    "Fork",
    "Glasses",
    "Hammer",
    "Jar",
    "Keyboard",
    "Knife",
    "Lamp",
    "Laptop",
    "Marker",
    "Mouse",
    "Mug",
    "Pan",
    "Pen",
    "Plate",
    "Pot",
    "Remote",
    "Scissors",
    "Spoon",
    "Teapot",
];
pub const MATERIALS: [&str; 3] = ["glass", "metal", "plastic"];
pub const COLORS: [&str; 6] = ["blue", "cyan", "green", "magenta", "red", "yellow"];

fn cyl(r: f32, h: f32, z0: f32) -> Part {
    Part::at(Shape::Cylinder { r, hh: h / 2.0 }, 0.0, 0.0, z0 + h / 2.0)
}
fn cuboid(lx: f32, ly: f32, lz: f32, x: f32, y: f32, z0: f32) -> Part {
    Part::at(
        Shape::Cuboid {
            hx: lx / 2.0,
            hy: ly / 2.0,
            hz: lz / 2.0,
        },
        x,
        y,
        z0 + lz / 2.0,
    )
}
fn lying(r: f32, len: f32, x: f32, z0: f32) -> Part {
    Part::at(Shape::LyingCylinder { r, hh: len / 2.0 }, x, 0.0, z0 + r)
}

/// Which part of each dimension's range an object draws from. Every uniform dimension draw
/// `u(lo, hi)` of [`make_in`] maps into the lower [`TRAIN_FRACTION`] of `[lo, hi]` for
/// [`DimBand::Train`] and the upper rest for [`DimBand::Test`], so test-split objects
/// ("novel objects") have dimensions never drawn in training; [`DimBand::Any`] is the full
/// range (what demo and eval use). One random number per draw in every band.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DimBand {
    Train,
    Test,
    Any,
}

/// Share of each dimension range (from its low end) that [`DimBand::Train`] draws from.
pub const TRAIN_FRACTION: f64 = 0.8;

impl DimBand {
    /// The sub-range of `[lo, hi]` this band draws from.
    pub fn range(self, lo: f32, hi: f32) -> (f64, f64) {
        let (l, h) = (lo as f64, hi as f64);
        let cut = l + (h - l) * TRAIN_FRACTION;
        match self {
            DimBand::Train => (l, cut),
            DimBand::Test => (cut, h),
            DimBand::Any => (l, h),
        }
    }

    /// One uniform draw in this band's part of `[lo, hi]`.
    pub fn draw(self, r: &mut Rng, lo: f32, hi: f32) -> f32 {
        match self {
            // exactly the historical draw, so full-range scenes stay what they were
            DimBand::Any => r.uniform_f32(lo, hi),
            _ => {
                let (l, h) = self.range(lo, hi);
                (r.uniform(l, h) as f32).clamp(lo.min(hi), hi.max(lo))
            }
        }
    }
}

/// Builds one object of `class` with random dimensions over their full ranges.
pub fn make(class: &str, color: &str, material: &str, r: &mut Rng) -> ObjectSpec {
    make_in(class, color, material, r, DimBand::Any)
}

/// Builds one object of `class` with random dimensions drawn in `band`.
pub fn make_in(class: &str, color: &str, material: &str, r: &mut Rng, band: DimBand) -> ObjectSpec {
    let mut u = |lo: f32, hi: f32| band.draw(r, lo, hi);
    let (parts, flat, sym): (Vec<Part>, bool, u32) = match class {
        "Bag" => {
            let (w, d, h) = (u(0.08, 0.11), u(0.045, 0.06), u(0.05, 0.08));
            (
                vec![
                    cuboid(w, d, h, 0.0, 0.0, 0.0),
                    cuboid(w * 0.6, 0.012, 0.02, 0.0, 0.0, h),
                ],
                false,
                2,
            )
        }
        "Basket" => {
            let (w, d, h) = (u(0.08, 0.1), u(0.05, 0.062), u(0.04, 0.06));
            (vec![cuboid(w, d, h, 0.0, 0.0, 0.0)], true, 2)
        }
        "BeerBottle" | "Bottle" => {
            let (rr, h) = if class == "Bottle" {
                (u(0.025, 0.031), u(0.08, 0.12))
            } else {
                (u(0.024, 0.028), u(0.09, 0.12))
            };
            (
                vec![cyl(rr, h, 0.0), cyl(rr * 0.45, u(0.03, 0.05), h)],
                false,
                0,
            )
        }
        "Book" => (
            vec![cuboid(
                u(0.09, 0.13),
                u(0.05, 0.062),
                u(0.025, 0.04),
                0.0,
                0.0,
                0.0,
            )],
            true,
            2,
        ),
        "Bowl" => (vec![cyl(u(0.028, 0.032), u(0.035, 0.05), 0.0)], true, 0),
        "Box" => {
            let s = u(0.045, 0.06);
            (
                vec![cuboid(s * u(1.0, 1.4), s, u(0.035, 0.07), 0.0, 0.0, 0.0)],
                true,
                2,
            )
        }
        "Calculator" => (
            vec![cuboid(
                u(0.08, 0.1),
                u(0.05, 0.06),
                u(0.02, 0.028),
                0.0,
                0.0,
                0.0,
            )],
            true,
            2,
        ),
        "Can" => (vec![cyl(u(0.026, 0.031), u(0.06, 0.11), 0.0)], true, 0),
        "Candle" => (vec![cyl(u(0.02, 0.03), u(0.05, 0.1), 0.0)], true, 0),
        "Cap" => {
            let rr = u(0.028, 0.031);
            (
                vec![
                    cyl(rr, u(0.035, 0.045), 0.0),
                    cuboid(0.03, rr * 1.6, 0.008, rr + 0.012, 0.0, 0.0),
                ],
                false,
                1,
            )
        }
        "CellPhone" => (
            vec![cuboid(u(0.09, 0.12), u(0.045, 0.055), 0.02, 0.0, 0.0, 0.0)],
            true,
            2,
        ),
        "Controller" => {
            let w = u(0.1, 0.12);
            (
                vec![
                    cuboid(w * 0.5, 0.05, 0.03, 0.0, 0.0, 0.0),
                    cyl_at(0.025, 0.03, -w * 0.3),
                    cyl_at(0.025, 0.03, w * 0.3),
                ],
                false,
                2,
            )
        }
        "Cup" => (vec![cyl(u(0.026, 0.031), u(0.06, 0.09), 0.0)], true, 0),
        "Donut" => (vec![cyl(u(0.028, 0.032), u(0.025, 0.035), 0.0)], true, 0),
        "Flashlight" => {
            let (rr, l) = (u(0.016, 0.02), u(0.11, 0.15));
            (
                vec![lying(rr, l, 0.0, 0.0), lying(rr * 1.3, 0.03, l / 2.0, 0.0)],
                false,
                1,
            )
        }
        "Fork" => (fork(&mut u), false, 1),
        "Knife" => (knife(&mut u), false, 1),
        "Spoon" => (spoon(&mut u), false, 1),
        "Glasses" => (
            vec![cuboid(u(0.11, 0.13), 0.04, u(0.025, 0.03), 0.0, 0.0, 0.0)],
            false,
            2,
        ),
        "Hammer" => {
            let l = u(0.13, 0.16);
            (
                vec![
                    cuboid(l, 0.025, 0.025, 0.0, 0.0, 0.0),
                    cuboid(0.03, 0.05, 0.03, l / 2.0 - 0.015, 0.0, 0.0),
                ],
                false,
                1,
            )
        }
        "Jar" => {
            let (rr, h) = (u(0.028, 0.032), u(0.06, 0.09));
            (vec![cyl(rr, h, 0.0), cyl(rr * 0.85, 0.015, h)], true, 0)
        }
        "Keyboard" => (
            vec![cuboid(u(0.16, 0.2), u(0.055, 0.062), 0.025, 0.0, 0.0, 0.0)],
            true,
            2,
        ),
        "Lamp" => {
            let h = u(0.1, 0.14);
            (
                vec![
                    cyl(0.032, 0.02, 0.0),
                    cyl(0.008, h - 0.05, 0.02),
                    cyl(0.03, 0.03, h - 0.03),
                ],
                false,
                0,
            )
        }
        "Laptop" => (
            vec![cuboid(
                u(0.12, 0.15),
                u(0.055, 0.062),
                u(0.025, 0.03),
                0.0,
                0.0,
                0.0,
            )],
            true,
            2,
        ),
        "Marker" | "Pen" => {
            let (rr, l) = if class == "Pen" {
                (0.011, u(0.11, 0.14))
            } else {
                (u(0.013, 0.016), u(0.1, 0.13))
            };
            (vec![lying(rr, l, 0.0, 0.0)], false, 2)
        }
        "Mouse" => (
            vec![cuboid(
                u(0.08, 0.1),
                u(0.05, 0.06),
                u(0.03, 0.04),
                0.0,
                0.0,
                0.0,
            )],
            true,
            2,
        ),
        "Mug" => {
            let (rr, h) = (u(0.027, 0.031), u(0.07, 0.09));
            (
                vec![
                    cyl(rr, h, 0.0),
                    cuboid(0.02, 0.012, h * 0.6, rr + 0.008, 0.0, h * 0.2),
                ],
                true,
                1,
            )
        }
        "Pan" => {
            let rr = u(0.029, 0.032);
            (
                vec![
                    cyl(rr, 0.03, 0.0),
                    cuboid(0.07, 0.018, 0.015, rr + 0.033, 0.0, 0.012),
                ],
                false,
                1,
            )
        }
        "Plate" => (vec![cyl(u(0.03, 0.032), u(0.018, 0.022), 0.0)], true, 0),
        "Pot" => {
            let (rr, h) = (u(0.029, 0.032), u(0.05, 0.07));
            (
                vec![
                    cyl(rr, h, 0.0),
                    cuboid(0.015, 0.02, 0.012, rr + 0.006, 0.0, h - 0.02),
                    cuboid(0.015, 0.02, 0.012, -rr - 0.006, 0.0, h - 0.02),
                ],
                true,
                2,
            )
        }
        "Remote" => (
            vec![cuboid(u(0.12, 0.16), u(0.04, 0.05), 0.022, 0.0, 0.0, 0.0)],
            true,
            2,
        ),
        "Scissors" => (
            vec![
                cuboid(u(0.1, 0.13), 0.03, 0.02, 0.0, 0.0, 0.0),
                cuboid(0.035, 0.055, 0.02, -0.05, 0.0, 0.0),
            ],
            false,
            1,
        ),
        "Teapot" => {
            let (rr, h) = (u(0.028, 0.031), u(0.06, 0.08));
            (
                vec![
                    cyl(rr, h, 0.0),
                    cuboid(0.03, 0.012, 0.012, rr + 0.012, 0.0, h * 0.5),
                    cuboid(0.012, 0.012, h * 0.5, -rr - 0.006, 0.0, h * 0.3),
                ],
                false,
                1,
            )
        }
        _ => panic!("unknown class {class}"),
    };
    ObjectSpec::from_parts(class, color, material, parts, flat, sym)
}

// Cutlery: dinner pieces lying flat, long axis along x, the head (tines, blade, bowl) at +x,
// the origin in the middle of the length. Every piece is held by its handle, so the handles
// are 0.9-1.7 cm thick and cover the middle of the length, where the hand closes by default:
// the fingertips stop 0.5 cm above the table (`robot::arm`), so a 3-5 mm blade, neck or row
// of tines cannot be held, which also keeps the three ends apart on camera. Each end differs
// from the other by centimetres of width or millimetres of height, so none of them has a
// half-turn symmetry (symmetry 1).

/// A dinner fork, 17.3-19.7 cm: a handle, a narrow neck, and a head of four tines beyond a
/// bridge, neck and head 4-5 mm thick.
fn fork(u: &mut impl FnMut(f32, f32) -> f32) -> Vec<Part> {
    let (lh, hw, hh) = (u(0.105, 0.115), u(0.016, 0.020), u(0.010, 0.013));
    let (ln, nw) = (u(0.022, 0.028), u(0.008, 0.010));
    let (lb, lt, fw, th) = (
        u(0.008, 0.010),
        u(0.038, 0.044),
        u(0.024, 0.028),
        u(0.004, 0.005),
    );
    let x0 = -(lh + ln + lb + lt) / 2.0;
    let mut p = vec![
        cuboid(lh, hw, hh, x0 + lh / 2.0, 0.0, 0.0),
        cuboid(ln, nw, th, x0 + lh + ln / 2.0, 0.0, 0.0),
        cuboid(lb, fw, th, x0 + lh + ln + lb / 2.0, 0.0, 0.0),
    ];
    // four tines, each 16% of the head's width, three gaps of 12% (3-3.4 mm) between them
    let tw = 0.16 * fw;
    let pitch = (fw - tw) / 3.0;
    for k in 0..4 {
        let y = -fw / 2.0 + tw / 2.0 + k as f32 * pitch;
        p.push(cuboid(lt, tw, th, x0 + lh + ln + lb + lt / 2.0, y, 0.0));
    }
    p
}

/// A dinner knife, 20.5-22.7 cm: a handle 1.5-1.8 cm wide and 1.4-1.7 cm thick, and a
/// blade 2.1-2.5 cm wide and 3-4 mm thick with a round tip. The handle is the thickest of the
/// three: squeezed by pads that reach only its upper part, a thinner one on a blade barely
/// wider rolled onto its edge (the fork's tines and the spoon's bowl keep those flat).
fn knife(u: &mut impl FnMut(f32, f32) -> f32) -> Vec<Part> {
    let (lh, hw, hh) = (u(0.115, 0.125), u(0.015, 0.018), u(0.014, 0.017));
    let (lb, bw, bt) = (u(0.090, 0.102), u(0.021, 0.025), u(0.003, 0.004));
    let x0 = -(lh + lb) / 2.0;
    let body = lb - bw / 2.0;
    vec![
        cuboid(lh, hw, hh, x0 + lh / 2.0, 0.0, 0.0),
        cuboid(body, bw, bt, x0 + lh + body / 2.0, 0.0, 0.0),
        cyl_at(bw / 2.0, bt, x0 + lh + body),
    ]
}

/// A dinner spoon, 17.5-19.5 cm: a handle 0.9-1.1 cm thick and an oval bowl 6-6.8 cm long,
/// 4-4.5 cm wide, rising 1.6-2 cm in its middle: one upright cylinder as wide as the bowl and
/// one lower and narrower at either end. (The volume counts the cylinders' overlaps twice:
/// the bowl counts about a third more than it holds, still in the lowest volume bin.)
fn spoon(u: &mut impl FnMut(f32, f32) -> f32) -> Vec<Part> {
    let (lh, hw, hh) = (u(0.115, 0.127), u(0.014, 0.018), u(0.009, 0.011));
    let (lb, bw, bh) = (u(0.060, 0.068), u(0.040, 0.045), u(0.016, 0.020));
    let x0 = -(lh + lb) / 2.0;
    let xb = x0 + lh + lb / 2.0;
    let (r0, r1) = (bw / 2.0, 0.7 * bw / 2.0);
    vec![
        cuboid(lh, hw, hh, x0 + lh / 2.0, 0.0, 0.0),
        cyl_at(r0, bh, xb),
        cyl_at(r1, 0.75 * bh, xb - (lb / 2.0 - r1)),
        cyl_at(r1, 0.75 * bh, xb + (lb / 2.0 - r1)),
    ]
}

fn cyl_at(r: f32, h: f32, x: f32) -> Part {
    Part::at(Shape::Cylinder { r, hh: h / 2.0 }, x, 0.0, h / 2.0)
}

/// A random object of a random class, color and material, dimensions drawn in `band`.
pub fn random_object_in(r: &mut Rng, band: DimBand) -> ObjectSpec {
    let class = *r.pick(&CLASSES);
    let color = *r.pick(&COLORS);
    let material = *r.pick(&MATERIALS);
    make_in(class, color, material, r, band)
}

/// Classes with a flat top and bottom that stack (tower members).
pub fn stackable(class: &str) -> bool {
    matches!(
        class,
        "Basket"
            | "Book"
            | "Bowl"
            | "Box"
            | "Calculator"
            | "Can"
            | "Candle"
            | "CellPhone"
            | "Cup"
            | "Donut"
            | "Laptop"
            | "Mouse"
            | "Plate"
            | "Remote"
            | "Keyboard"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dimension_bands_split_every_range_80_20() {
        assert_eq!(DimBand::Train.range(1.0, 2.0), (1.0, 1.8));
        assert_eq!(DimBand::Test.range(1.0, 2.0), (1.8, 2.0));
        assert_eq!(DimBand::Any.range(1.0, 2.0), (1.0, 2.0));
        // Any is the historical draw, bit for bit
        let (mut a, mut b) = (Rng::new(4), Rng::new(4));
        assert_eq!(
            DimBand::Any.draw(&mut a, 0.026, 0.031),
            b.uniform_f32(0.026, 0.031)
        );
        let mut r = Rng::new(6);
        for _ in 0..200 {
            let (tr, te) = (
                make_in("Can", "red", "metal", &mut r, DimBand::Train),
                make_in("Can", "red", "metal", &mut r, DimBand::Test),
            );
            let Shape::Cylinder { r: r0, hh: h0 } = tr.parts[0].shape else {
                panic!()
            };
            let Shape::Cylinder { r: r1, hh: h1 } = te.parts[0].shape else {
                panic!()
            };
            assert!(
                (0.026..=0.030 + 1e-6).contains(&r0) && (0.030 - 1e-6..=0.031).contains(&r1),
                "{r0} {r1}"
            );
            assert!(
                (0.03..=0.05 + 1e-6).contains(&h0) && (0.05 - 1e-6..=0.055).contains(&h1),
                "{h0} {h1}"
            );
        }
    }

    #[test]
    fn every_class_builds_within_the_vocab_ranges_and_is_graspable() {
        let v = crate::task::vocab::Vocab::project();
        assert_eq!(v.discrete("class"), CLASSES.map(String::from));
        assert_eq!(v.discrete("color"), COLORS.map(String::from));
        assert_eq!(v.discrete("material"), MATERIALS.map(String::from));
        let hv = v.continuous("height").unwrap();
        let vv = v.continuous("volumn").unwrap();
        let mut r = Rng::new(5);
        for c in CLASSES {
            for k in 0..30 {
                let band = [DimBand::Any, DimBand::Train, DimBand::Test][k % 3];
                let o = make_in(c, "red", "metal", &mut r, band);
                assert!(
                    o.height > 0.009 && hv.bin(o.height as f64).is_some(),
                    "{c} height {}",
                    o.height
                );
                assert!(
                    o.volume > 0.0 && vv.bin(o.volume as f64).is_some(),
                    "{c} volume {}",
                    o.volume
                );
                let e = o.planar_half_extents();
                assert!(2.0 * e[0].min(e[1]) <= 0.066, "{c} not graspable: {e:?}");
                assert!(
                    o.parts
                        .iter()
                        .all(|p| p.offset[2] - p.half_extents()[2] >= -1e-6),
                    "{c} below its support"
                );
            }
        }
    }

    /// Top height and width across (y) of the parts of `o` over the planar point (x, ·).
    fn profile(o: &ObjectSpec, x: f32) -> (f32, f32, usize) {
        let over: Vec<&Part> = o
            .parts
            .iter()
            .filter(|p| (x - p.offset[0]).abs() <= p.half_extents()[0])
            .collect();
        let top = over.iter().map(|p| p.top()).fold(0.0, f32::max);
        let (lo, hi) = over.iter().fold((f32::MAX, f32::MIN), |a, p| {
            let e = p.half_extents()[1];
            (a.0.min(p.offset[1] - e), a.1.max(p.offset[1] + e))
        });
        (top, if over.is_empty() { 0.0 } else { hi - lo }, over.len())
    }

    #[test]
    fn cutlery_is_dinner_sized_and_each_end_shows_its_direction() {
        let mut r = Rng::new(40);
        for (class, len) in [
            ("Fork", (0.173, 0.197)),
            ("Knife", (0.205, 0.227)),
            ("Spoon", (0.175, 0.195)),
        ] {
            let (mut train_max, mut test_min) = (0.0f32, f32::MAX);
            for k in 0..60 {
                let band = [DimBand::Any, DimBand::Train, DimBand::Test][k % 3];
                let o = make_in(class, "red", "metal", &mut r, band);
                let [ex, ey] = o.planar_half_extents();
                let l = 2.0 * ex;
                assert!(
                    (len.0 - 1e-5..=len.1 + 1e-5).contains(&l),
                    "{class} {l} m long"
                );
                match band {
                    DimBand::Train => train_max = train_max.max(l),
                    DimBand::Test => test_min = test_min.min(l),
                    DimBand::Any => {}
                }
                // the hand closes across the middle of the length: a handle the pads hold
                let (mid_top, _, _) = profile(&o, 0.0);
                assert!(mid_top >= 0.009, "{class}: {mid_top} m thick in the middle");
                let (tail, tail_w, _) = profile(&o, -0.4 * l);
                let (head, head_w, head_n) = profile(&o, 0.4 * l);
                let (head_top, head_wide) = (0..=50).fold((0.0f32, 0.0f32), |a, j| {
                    let (t, w, _) = profile(&o, (0.3 + 0.2 * j as f32 / 50.0) * l);
                    (a.0.max(t), a.1.max(w))
                });
                match class {
                    "Fork" => {
                        // four separate tines, 3-5 mm thick, beyond a handle twice as thick
                        assert_eq!(head_n, 4, "{class}: {:?}", o.parts);
                        assert!(head <= 0.005 && tail >= 0.010, "{head} {tail}");
                        let mut ys: Vec<f32> = o.parts[3..].iter().map(|p| p.offset[1]).collect();
                        ys.sort_by(f32::total_cmp);
                        let gap = ys[1] - ys[0] - 2.0 * o.parts[3].half_extents()[1];
                        assert!(gap > 0.0028, "tines {gap} m apart");
                        assert!(head_w > tail_w + 0.003, "{head_w} {tail_w}");
                    }
                    "Knife" => {
                        // a thin, wide blade and a thick, narrow handle
                        assert!(tail - head >= 0.0065, "{head} {tail}");
                        assert!(head_w > tail_w + 0.0009, "{head_w} {tail_w}");
                    }
                    _ => {
                        // the bowl rises above the handle and is more than twice as wide
                        assert!(head_top >= tail + 0.0045, "{head_top} {tail}");
                        assert!(head_wide > 2.0 * tail_w, "{head_wide} {tail_w}");
                    }
                }
                // turned by half a turn it would look different: no two-fold symmetry
                assert!(
                    (head - tail).abs() >= 0.004 || (head_w - tail_w).abs() >= 0.004,
                    "{class} ends alike"
                );
                assert_eq!(o.symmetry, 1);
                assert!(!o.flat_top && !stackable(class));
                assert!(2.0 * ey <= 0.046, "{class} {ey}");
            }
            // novel cutlery is longer than any drawn for training
            assert!(
                train_max <= test_min + 1e-6,
                "{class}: {train_max} {test_min}"
            );
        }
    }

    #[test]
    fn cutlery_dropped_turning_and_tilted_lies_still_and_flat() {
        use crate::kin;
        use crate::sim::world::{tilt_of, World, DT};
        use rapier3d::math::{Pose, Rotation, Vector};
        let mut r = Rng::new(41);
        for class in ["Fork", "Knife", "Spoon"] {
            for (k, band) in [DimBand::Train, DimBand::Test].into_iter().enumerate() {
                let o = make_in(class, "red", ["metal", "plastic"][k], &mut r, band);
                let mut w = World::new(&kin::Q_HOME);
                // released 3 cm up as from the gripper, a few degrees off and turning
                let p = Pose::from_parts(
                    Vector::new(0.5, 0.1, 0.03),
                    Rotation::from_rotation_x(0.05) * Rotation::from_rotation_y(-0.04),
                );
                let i = w.add_object(&o, p);
                w.set_object_angvel(i, Vector::new(0.5, 0.5, 1.5));
                w.run((2.0 / DT) as usize);
                let q = w.object_pose(i);
                let (v, av) = w.object_speed(i);
                assert!(
                    tilt_of(&q) < 0.02 && v < 0.005 && av < 0.05,
                    "{class} {band:?}: tilt {} speed {v} {av}",
                    tilt_of(&q)
                );
                assert!(q.translation.z.abs() < 0.002, "{class} {:?}", q.translation);
                // and put down at rest where it is, it stays there
                let at = crate::sim::world::pose_xyz_yaw(0.5, -0.1, 0.0, 0.7);
                crate::task::scene::settle(&[&o], &[at], 0.8).unwrap();
            }
        }
    }
}
