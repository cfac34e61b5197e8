//! Scenes and instructions as in the paper, one job per module: `instruction` (query objects
//! named by a direct feature or by a relation to an anchor object, the structured instruction:
//! token fields of contract §6), `wording` (its natural-language rendering), `cast`
//! (query objects, distractors and the anchor), `layout` (goal arrangements for circle,
//! line, tower and table setting (`dinner`), validated in the physics engine) and
//! `placement` (the initial scene obtained by moving the query objects out to random
//! collision-free poses: the paper's time reversal). This module holds the structure
//! parameters, the [`Scenario`] and its generation from a seed.

use crate::kin;
use crate::rng::Rng;
use crate::sim::body::ObjectSpec;
use crate::sim::world::{pose_xyz_yaw, tilt_of, World};
use crate::task::objects::{self, DimBand, CLASSES, COLORS, MATERIALS};
use crate::task::vocab::Vocab;
use rapier3d::math::Pose;
use serde::{Deserialize, Serialize};
use std::f32::consts::{PI, TAU};

mod cast;
mod instruction;
mod layout;
mod placement;
mod wording;

pub use cast::*;
pub use instruction::*;
pub use layout::*;
pub use placement::*;
pub use wording::*;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum StructureKind {
    Circle,
    Line,
    Tower,
    Dinner,
}

impl StructureKind {
    pub const ALL: [StructureKind; 4] = [
        StructureKind::Circle,
        StructureKind::Line,
        StructureKind::Tower,
        StructureKind::Dinner,
    ];
    pub fn name(self) -> &'static str {
        match self {
            StructureKind::Circle => "circle",
            StructureKind::Line => "line",
            StructureKind::Tower => "tower",
            StructureKind::Dinner => "dinner",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == s)
    }
}

/// Structure parameters (contract §6 structure sentence).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StructureParams {
    pub kind: StructureKind,
    /// Yaw of the structure frame (rad, in [-pi, pi]).
    pub rotation: f32,
    pub x: f32,
    pub y: f32,
    /// Circle radius, or half the length of a line; `None` for tower and dinner.
    pub radius: Option<f32>,
}

/// One generated episode: objects, initial and goal poses, the instruction.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub seed: u64,
    pub objects: Vec<ObjectSpec>,
    /// Initial (settled) poses of all objects.
    pub initial: Vec<Pose>,
    /// Query objects, in placement order: increasing scene index (the runtime decodes the
    /// selected objects in input order; slot k of the structure is `query[k]`'s).
    pub query: Vec<usize>,
    /// Goal poses of the query objects (settled in simulation), parallel to `query`.
    pub goals: Vec<Pose>,
    pub anchor: Option<usize>,
    pub instruction: Instruction,
    pub structured: StructuredInstruction,
    pub text: String,
}

impl Scenario {
    pub fn distractors(&self) -> Vec<usize> {
        (0..self.objects.len())
            .filter(|i| !self.query.contains(i) && Some(*i) != self.anchor)
            .collect()
    }
}

/// Generation failure (the caller retries with another stream).
#[derive(Debug)]
pub struct Reject(pub &'static str);

/// Generates an episode for `kind` from `seed` (deterministic; retries internally), object
/// dimensions over their full ranges.
pub fn generate(
    kind: StructureKind,
    seed: u64,
    vocab: &Vocab,
    original_comparators: bool,
) -> Scenario {
    generate_with(kind, seed, vocab, original_comparators, DimBand::Any)
}

/// [`generate`] with every object's dimensions drawn in `band` (training data: `Train` for
/// train / val scenes, `Test` for the novel-object test split).
pub fn generate_with(
    kind: StructureKind,
    seed: u64,
    vocab: &Vocab,
    original_comparators: bool,
    band: DimBand,
) -> Scenario {
    for attempt in 0..1000u64 {
        let mut r = Rng::derive(seed, attempt * 4 + kind as u64);
        if let Ok(s) = try_generate(kind, seed, &mut r, vocab, original_comparators, band) {
            return s;
        }
    }
    panic!("could not generate a {kind:?} scene for seed {seed} ({band:?} dimensions)");
}

/// Puts the objects of a cast in a random order: query objects interleave with the others,
/// so an object's index says nothing about its role. `query` stays in increasing index order.
fn shuffle_cast(c: &mut Cast, r: &mut Rng) {
    let mut perm: Vec<usize> = (0..c.objects.len()).collect(); // new index -> old index
    r.shuffle(&mut perm);
    let objects = perm.iter().map(|&o| c.objects[o].clone()).collect();
    let mut query: Vec<usize> = (0..perm.len())
        .filter(|&j| c.query.contains(&perm[j]))
        .collect();
    query.sort_unstable();
    c.anchor = c.anchor.map(|a| {
        perm.iter()
            .position(|&o| o == a)
            .expect("anchor in the permutation")
    });
    c.objects = objects;
    c.query = query;
}

fn try_generate(
    kind: StructureKind,
    seed: u64,
    r: &mut Rng,
    vocab: &Vocab,
    oc: bool,
    band: DimBand,
) -> Result<Scenario, Reject> {
    let mut c = cast(kind, r, band)?;
    shuffle_cast(&mut c, r);
    let anchor = c.anchor.map(|a| &c.objects[a]);
    // the query must select exactly the query objects
    for (i, o) in c.objects.iter().enumerate() {
        if Some(i) == c.anchor {
            continue;
        }
        if matches_query(&c.query_spec, o, anchor) != c.query.contains(&i) {
            return Err(Reject("ambiguous selection"));
        }
    }
    let qobjs: Vec<&ObjectSpec> = c.query.iter().map(|&i| &c.objects[i]).collect();
    let (params, layout) = goal_layout(kind, &qobjs, r, &LayoutBounds::default())?;
    let goals = settle(&qobjs, &layout, 0.8)?;
    let init = initial_layout(&c.objects, &c.query, &goals, r)?;
    let all: Vec<&ObjectSpec> = c.objects.iter().collect();
    let initial = settle(&all, &init, 0.5)?;
    let instruction = Instruction {
        structure: params,
        query: c.query_spec.clone(),
    };
    let structured = structured(&instruction, anchor, vocab, oc);
    let text = render(&instruction, anchor, vocab);
    Ok(Scenario {
        seed,
        objects: c.objects.clone(),
        initial,
        query: c.query,
        goals,
        anchor: c.anchor,
        instruction,
        structured,
        text,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_are_deterministic_and_consistent_for_every_structure() {
        let v = Vocab::project();
        for kind in StructureKind::ALL {
            for seed in 0..3 {
                let s = generate(kind, seed, &v, false);
                let s2 = generate(kind, seed, &v, false);
                assert_eq!(s.objects, s2.objects);
                assert_eq!(s.text, s2.text);
                assert_eq!(s.initial.len(), s.objects.len());
                assert_eq!(s.goals.len(), s.query.len());
                // the tokens exist in the vocabulary, the shape token is right
                let ids = s.structured.selection_ids(&v);
                assert_eq!(
                    v.token(ids[0]),
                    Some(format!("shape:{}", kind.name()).as_str())
                );
                assert_eq!(
                    s.structured.structure_ids(&v)[4] == crate::task::vocab::PAD,
                    matches!(kind, StructureKind::Tower | StructureKind::Dinner)
                );
                // the query selects exactly the query objects
                let anchor = s.anchor.map(|a| &s.objects[a]);
                for (i, o) in s.objects.iter().enumerate() {
                    if Some(i) != s.anchor {
                        assert_eq!(
                            matches_query(&s.instruction.query, o, anchor),
                            s.query.contains(&i),
                            "{}",
                            s.text
                        );
                    }
                }
                // initial poses reachable and apart
                for p in &s.initial {
                    assert!(in_work_area(p.translation.x, p.translation.y, 0.0));
                }
                if kind == StructureKind::Tower {
                    for k in 1..s.goals.len() {
                        assert!(s.goals[k].translation.z > s.goals[k - 1].translation.z + 0.01);
                    }
                }
                // query objects listed in increasing scene index
                assert!(s.query.windows(2).all(|w| w[0] < w[1]), "{:?}", s.query);
            }
        }
    }

    #[test]
    fn query_objects_are_interleaved_with_the_others() {
        // the object order is shuffled: the query is not always the first objects, and the
        // anchor (built last) is not always the last object
        let v = Vocab::project();
        let (mut not_prefix, mut anchor_not_last) = (0, 0);
        for seed in 0..12 {
            let s = generate(StructureKind::ALL[seed as usize % 4], 100 + seed, &v, false);
            let n = s.query.len();
            not_prefix += (s.query != (0..n).collect::<Vec<_>>()) as usize;
            anchor_not_last += s.anchor.is_some_and(|a| a + 1 != s.objects.len()) as usize;
            // a table setting has its plate among the query objects and the layout centred on it
            if s.instruction.structure.kind == StructureKind::Dinner {
                let k = s
                    .query
                    .iter()
                    .position(|&i| s.objects[i].class == "Plate")
                    .expect("plate");
                let (p, st) = (&s.goals[k], &s.instruction.structure);
                assert!(
                    (p.translation.x - st.x).abs() < 0.01 && (p.translation.y - st.y).abs() < 0.01,
                    "{p:?} {st:?}"
                );
            }
        }
        assert!(not_prefix >= 6, "{not_prefix}");
        assert!(anchor_not_last >= 1, "{anchor_not_last}");
    }

    #[test]
    fn rendering_and_tokens_of_a_relational_instruction() {
        let v = Vocab::project();
        let a = objects::make("Mug", "red", "glass", &mut Rng::new(1));
        let ins = Instruction {
            structure: StructureParams {
                kind: StructureKind::Circle,
                rotation: 0.3,
                x: 0.5,
                y: 0.3,
                radius: Some(0.12),
            },
            query: Query::Compare {
                prop: Prop::Height,
                cmp: Cmp::Greater,
            },
        };
        let s = structured(&ins, Some(&a), &v, false);
        assert_eq!(
            s.selection,
            [
                "shape:circle",
                "rotation:2",
                "position_x:1",
                "position_y:2",
                "radius:1",
                "height:greater",
                "class:Mug",
                "color:red",
                "material:glass"
            ]
        );
        let so = structured(&ins, Some(&a), &v, true);
        assert_eq!(so.selection[5], "height:MASK");
        let t = render(&ins, Some(&a), &v);
        assert_eq!(
            t,
            "Put the objects taller than the red glass mug in a medium circle in the \
            middle left of the table, facing north."
        );
        let d = Instruction {
            structure: StructureParams {
                kind: StructureKind::Tower,
                rotation: -3.0,
                x: 0.2,
                y: -0.4,
                radius: None,
            },
            query: Query::Direct {
                attr: Attr::Class,
                value: "Box".into(),
            },
        };
        assert_eq!(
            render(&d, None, &v),
            "Stack the boxes into a tower in the bottom right of the table, facing south."
        );
        assert_eq!(
            structured(&d, None, &v, false).selection[5..],
            ["class:Box", "PAD", "PAD", "PAD"]
        );
    }

    #[test]
    fn unstable_arrangements_are_rejected() {
        // a lying pen stacked on a can falls off: settle must reject it
        let mut r = Rng::new(3);
        let can = objects::make("Can", "red", "metal", &mut r);
        let lamp = objects::make("Lamp", "blue", "metal", &mut r);
        let p0 = pose_xyz_yaw(0.5, 0.0, 0.0, 0.0);
        let mut p1 = pose_xyz_yaw(0.53, 0.0, can.height, 0.0);
        p1.translation.x += 0.0;
        assert!(settle(&[&can, &lamp], &[p0, p1], 0.8).is_err());
        assert!(settle(&[&can], &[p0], 0.5).is_ok());
    }
}
