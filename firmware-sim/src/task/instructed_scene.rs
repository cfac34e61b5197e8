//! A scene built for a typed instruction (`demo --instruction`): the sentence is parsed
//! (`structformer_runtime::language`), the fields it leaves open get defaults that are
//! reported, and a scene is generated in which exactly that instruction can be carried out:
//! objects that match the reference, distractors that do not, the anchor when there is one
//! (identified by the features the sentence gives it), and a goal structure inside the bins
//! the sentence names, validated in the physics engine like the generator's.

use crate::rng::Rng;
use crate::sim::body::ObjectSpec;
use crate::task::objects::{self, DimBand, CLASSES, COLORS};
use crate::task::scene::{
    self, Attr, AttrExt, Cmp, Instruction, LayoutBounds, PropExt, Query, Reject, Scenario,
    StructureKind,
};
use crate::task::vocab::Vocab;
use crate::task::TaskError;
use structformer_runtime::language::{self as lang, Field, ParsedInstruction};

/// Attempts before giving up on an instruction.
const ATTEMPTS: u64 = 600;

/// A default applied to a field the sentence leaves open.
#[derive(Clone, Debug, PartialEq)]
pub struct AppliedDefault {
    pub field: &'static str,
    /// The token it took.
    pub token: String,
    pub why: &'static str,
}

/// The scene built for an instruction, and the defaults it applied.
#[derive(Debug)]
pub struct Instructed {
    pub scenario: Scenario,
    pub defaults: Vec<AppliedDefault>,
}

fn kind_of(s: lang::Shape) -> StructureKind {
    match s {
        lang::Shape::Circle => StructureKind::Circle,
        lang::Shape::Line => StructureKind::Line,
        lang::Shape::Tower => StructureKind::Tower,
        lang::Shape::Dinner => StructureKind::Dinner,
    }
}

fn query_of(q: lang::Query) -> Query {
    match q {
        lang::Query::Class(c) => Query::Direct {
            attr: Attr::Class,
            value: c.name().into(),
        },
        lang::Query::Color(c) => Query::Direct {
            attr: Attr::Color,
            value: c.name().into(),
        },
        lang::Query::Material(m) => Query::Direct {
            attr: Attr::Material,
            value: m.name().into(),
        },
        lang::Query::SameAs(attr) => Query::SameAs { attr },
        lang::Query::Compare(prop, c) => Query::Compare {
            prop,
            cmp: match c {
                lang::Comparator::Less => Cmp::Less,
                lang::Comparator::Greater => Cmp::Greater,
                lang::Comparator::Equal => Cmp::Equal,
            },
        },
    }
}

/// The features the sentence gives the anchor.
#[derive(Clone, Copy, Debug, PartialEq)]
struct AnchorWant {
    class: Option<&'static str>,
    color: Option<&'static str>,
    material: Option<&'static str>,
}

impl AnchorWant {
    fn matches(&self, o: &ObjectSpec) -> bool {
        self.class.is_none_or(|c| o.class == c)
            && self.color.is_none_or(|c| o.color == c)
            && self.material.is_none_or(|m| o.material == m)
    }
}

/// `[lo, hi)` of a bin, kept a little inside so that an f32 draw bins back to it.
fn bin_bound(f: Field, b: Option<u8>) -> Option<(f32, f32)> {
    b.map(|b| {
        let (lo, hi) = f.bin_range(b);
        let pad = (hi - lo) * 1e-3;
        ((lo + pad) as f32, (hi - pad) as f32)
    })
}

fn intersect(a: Option<(f32, f32)>, lo: f32, hi: f32) -> Option<(f32, f32)> {
    a.map(|(a, b)| (a.max(lo), b.min(hi)))
}

/// Why an instruction cannot be staged, before any attempt.
fn check_feasible(kind: StructureKind, q: &Query, anchor: &AnchorWant) -> Result<(), TaskError> {
    match (kind, q) {
        (
            StructureKind::Dinner,
            Query::Direct {
                attr: Attr::Class, ..
            }
            | Query::SameAs { attr: Attr::Class },
        ) => Err(TaskError::Scene(
            "a table setting is a plate with a fork, knife, spoon or cup: \
                name its objects by colour, material or a comparison, not by class"
                .into(),
        )),
        (
            StructureKind::Tower,
            Query::Direct {
                attr: Attr::Class,
                value,
            },
        ) if !objects::stackable(value) => Err(TaskError::Scene(format!(
            "{value} objects cannot be stacked (stackable: {})",
            stackable_list()
        ))),
        (StructureKind::Tower, Query::SameAs { attr: Attr::Class })
            if anchor.class.is_some_and(|c| !objects::stackable(c)) =>
        {
            Err(TaskError::Scene(format!(
                "{} objects cannot be stacked (stackable: {})",
                anchor.class.unwrap_or(""),
                stackable_list()
            )))
        }
        _ => Ok(()),
    }
}

fn stackable_list() -> String {
    CLASSES
        .iter()
        .filter(|c| objects::stackable(c))
        .copied()
        .collect::<Vec<_>>()
        .join(", ")
}

/// An object drawn with the anchor's given features (a stackable class when the members
/// must share it in a tower).
fn draw_anchor(r: &mut Rng, band: DimBand, want: &AnchorWant, stackable_class: bool) -> ObjectSpec {
    let class = want.class.map(String::from).unwrap_or_else(|| loop {
        let c = *r.pick(&CLASSES);
        if !stackable_class || objects::stackable(c) {
            break c.to_string();
        }
    });
    scene::random_with(r, band, Some(&class), want.color, want.material)
}

/// One attempt at the cast: the members (first), distractors and the anchor (last); and
/// how many members.
fn cast(
    kind: StructureKind,
    q: &Query,
    want: &AnchorWant,
    r: &mut Rng,
    band: DimBand,
) -> Result<(Vec<ObjectSpec>, usize, Option<usize>), Reject> {
    let n = match kind {
        StructureKind::Circle | StructureKind::Line => 3 + r.below(3),
        StructureKind::Tower => 2 + r.below(2),
        StructureKind::Dinner => 3 + r.below(3),
    };
    let n_distract = 1 + r.below(3);
    let mut classes = scene::member_classes(kind, n, r);
    let mut objs = Vec::new();
    let mut anchor = None;
    match q {
        Query::Direct { attr, value } => {
            if *attr == Attr::Class {
                classes = vec![Some(value.clone()); n];
            }
            for c in &classes {
                objs.push(match attr {
                    Attr::Class => scene::random_with(r, band, Some(value), None, None),
                    Attr::Color => scene::random_with(r, band, c.as_deref(), Some(value), None),
                    Attr::Material => scene::random_with(r, band, c.as_deref(), None, Some(value)),
                });
            }
            for _ in 0..n_distract {
                objs.push(distractor(r, band, |o| attr.of(o) != value)?);
            }
        }
        Query::SameAs { attr } => {
            let a = draw_anchor(
                r,
                band,
                want,
                kind == StructureKind::Tower && *attr == Attr::Class,
            );
            let value = attr.of(&a).to_string();
            if *attr == Attr::Class {
                classes = vec![Some(value.clone()); n];
            }
            for c in &classes {
                objs.push(match attr {
                    Attr::Class => scene::random_with(r, band, Some(&value), None, None),
                    Attr::Color => scene::random_with(r, band, c.as_deref(), Some(&value), None),
                    Attr::Material => scene::random_with(r, band, c.as_deref(), None, Some(&value)),
                });
            }
            for _ in 0..n_distract {
                objs.push(distractor(r, band, |o| attr.of(o) != value)?);
            }
            anchor = Some(objs.len());
            objs.push(a);
        }
        Query::Compare { prop, cmp } => {
            let a = draw_anchor(r, band, want, false);
            let (av, m) = (prop.of(&a), prop.margin());
            for c in &classes {
                let mut found = None;
                for _ in 0..400 {
                    let o = scene::random_with(r, band, c.as_deref(), None, None);
                    if cmp.holds(prop.of(&o), av, m) {
                        found = Some(o);
                        break;
                    }
                }
                objs.push(found.ok_or(Reject(
                    "no object satisfies the comparison with this anchor",
                ))?);
            }
            for _ in 0..n_distract {
                objs.push(distractor(r, band, |o| cmp.clearly_not(prop.of(o), av, m))?);
            }
            anchor = Some(objs.len());
            objs.push(a);
        }
    }
    Ok((objs, n, anchor))
}

fn distractor(
    r: &mut Rng,
    band: DimBand,
    ok: impl Fn(&ObjectSpec) -> bool,
) -> Result<ObjectSpec, Reject> {
    for _ in 0..400 {
        let o = objects::random_object_in(r, band);
        if ok(&o) {
            return Ok(o);
        }
    }
    Err(Reject("no distractor that the reference leaves out"))
}

/// The layout bounds of the sentence's bins, within the reachable work area.
fn bounds(p: &ParsedInstruction) -> LayoutBounds {
    LayoutBounds {
        rotation: bin_bound(Field::Rotation, p.rotation),
        // the centre of a structure stays where the arm reaches around it
        x: intersect(bin_bound(Field::PositionX, p.position_x), 0.3, 0.7),
        y: intersect(bin_bound(Field::PositionY, p.position_y), -0.3, 0.3),
        radius: bin_bound(Field::Radius, p.radius),
    }
}

/// Builds the scene for `p` (`text`: the sentence, kept as the episode's instruction).
/// Deterministic in `seed`. Errors say why the instruction cannot be staged.
pub fn build(
    p: &ParsedInstruction,
    text: &str,
    seed: u64,
    vocab: &Vocab,
    original_comparators: bool,
    band: DimBand,
) -> Result<Instructed, TaskError> {
    let mut defaults = Vec::new();
    let mut pick = Rng::derive(seed, 0x1a57_0000);
    let shape = p.shape.unwrap_or_else(|| {
        defaults.push(AppliedDefault {
            field: "shape",
            token: "shape:circle".into(),
            why: "no structure given",
        });
        lang::Shape::Circle
    });
    let kind = kind_of(shape);
    if p.radius.is_some() && !shape.has_radius() {
        return Err(TaskError::Scene(format!(
            "a {} has no size",
            shape.describe()
        )));
    }
    let query = match p.query {
        Some(q) => query_of(q),
        None => {
            let c = *pick.pick(&COLORS);
            defaults.push(AppliedDefault {
                field: "query",
                token: format!("color:{c}"),
                why: "no objects named: a colour drawn from the seed",
            });
            Query::Direct {
                attr: Attr::Color,
                value: c.into(),
            }
        }
    };
    let want = AnchorWant {
        class: p.anchor.class.map(|c| c.name()),
        color: p.anchor.color.map(|c| c.name()),
        material: p.anchor.material.map(|m| m.name()),
    };
    check_feasible(kind, &query, &want)?;
    let b = bounds(p);
    if let Some((lo, hi)) = b.x.filter(|(lo, hi)| lo >= hi) {
        return Err(TaskError::Scene(format!(
            "position_x:{} is out of the arm's reach ({lo:.2}..{hi:.2} m)",
            p.position_x.unwrap_or(0)
        )));
    }
    let mut last = "";
    for attempt in 0..ATTEMPTS {
        let mut r = Rng::derive(seed, 0x1a57_1000 + attempt);
        match try_build(
            kind,
            &query,
            &want,
            &b,
            seed,
            text,
            &mut r,
            vocab,
            original_comparators,
            band,
        ) {
            Ok(s) => {
                // fields the sentence left open took the scene's values: report them
                for (field, given, i) in [
                    ("rotation", p.rotation.is_some(), 1),
                    ("position_x", p.position_x.is_some(), 2),
                    ("position_y", p.position_y.is_some(), 3),
                    ("radius", p.radius.is_some(), 4),
                ] {
                    if !given && (field != "radius" || shape.has_radius()) {
                        defaults.push(AppliedDefault {
                            field,
                            token: s.structured.structure[i].clone(),
                            why: "not given: the scene's layout",
                        });
                    }
                }
                if query.clone() != s.instruction.query {
                    return Err(TaskError::Scene(
                        "internal: the scene's query differs from the instruction's".into(),
                    ));
                }
                if let Some(ai) = s.anchor {
                    let a = &s.objects[ai];
                    for (field, given, v) in [
                        ("anchor class", want.class.is_some(), &a.class),
                        ("anchor color", want.color.is_some(), &a.color),
                        ("anchor material", want.material.is_some(), &a.material),
                    ] {
                        if !given {
                            let ty = field.trim_start_matches("anchor ");
                            defaults.push(AppliedDefault {
                                field,
                                token: format!("{ty}:{v}"),
                                why: "not given: the anchor in the scene (the model reads all \
                                      three)",
                            });
                        }
                    }
                }
                check_tokens(p, &s)?;
                return Ok(Instructed {
                    scenario: s,
                    defaults,
                });
            }
            Err(Reject(why)) => last = why,
        }
    }
    Err(TaskError::Scene(format!(
        "could not stage this instruction in {ATTEMPTS} attempts (last reason: {last}). The arm \
            reaches objects 0.33-0.70 m from its base, so structures near the top or bottom edge \
            (position_x 2 or 0) and large circles rarely fit"
    )))
}

/// The scene's tokens carry every field the sentence gave, unchanged.
fn check_tokens(p: &ParsedInstruction, s: &Scenario) -> Result<(), TaskError> {
    let st = &s.structured.selection;
    let given = [
        (p.shape_token(), 0),
        (p.rotation_token(), 1),
        (p.position_x_token(), 2),
        (p.position_y_token(), 3),
        (p.radius_token(), 4),
        (p.query_token(), 5),
    ];
    let anchor = [
        (p.anchor.class.map(|c| c.token()), 6),
        (p.anchor.color.map(|c| c.token()), 7),
        (p.anchor.material.map(|m| m.token()), 8),
    ];
    for (tok, i) in given.into_iter().chain(anchor) {
        if let Some(t) = tok {
            if st[i] != t {
                return Err(TaskError::Scene(format!(
                    "internal: the scene's token {} differs from the instruction's {t}",
                    st[i]
                )));
            }
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn try_build(
    kind: StructureKind,
    q: &Query,
    want: &AnchorWant,
    b: &LayoutBounds,
    seed: u64,
    text: &str,
    r: &mut Rng,
    vocab: &Vocab,
    oc: bool,
    band: DimBand,
) -> Result<Scenario, Reject> {
    let (objs, n, anchor) = cast(kind, q, want, r, band)?;
    // shuffle so that an object's index says nothing about its role
    let mut perm: Vec<usize> = (0..objs.len()).collect(); // new index -> cast index
    r.shuffle(&mut perm);
    let objects: Vec<ObjectSpec> = perm.iter().map(|&o| objs[o].clone()).collect();
    let anchor = anchor.and_then(|a| perm.iter().position(|&o| o == a));
    let a_obj = anchor.map(|a| &objects[a]);
    // the reference selects exactly the members, and the anchor is the one object its
    // description fits, as the sentence gives it and in full
    let query: Vec<usize> = (0..objects.len()).filter(|&j| perm[j] < n).collect();
    for (i, o) in objects.iter().enumerate() {
        if Some(i) == anchor {
            continue;
        }
        if scene::matches_query(q, o, a_obj) != query.contains(&i) {
            return Err(Reject("ambiguous selection"));
        }
        if a_obj.is_some_and(|a| {
            want.matches(o)
                || (a.class == o.class && a.color == o.color && a.material == o.material)
        }) {
            return Err(Reject("anchor not unique"));
        }
    }
    let qobjs: Vec<&ObjectSpec> = query.iter().map(|&i| &objects[i]).collect();
    let (params, layout) = scene::goal_layout(kind, &qobjs, r, b)?;
    let goals = scene::settle(&qobjs, &layout, 0.8)?;
    let init = scene::initial_layout(&objects, &query, &goals, r)?;
    let all: Vec<&ObjectSpec> = objects.iter().collect();
    let initial = scene::settle(&all, &init, 0.5)?;
    let instruction = Instruction {
        structure: params,
        query: q.clone(),
    };
    let structured = scene::structured(&instruction, a_obj, vocab, oc);
    Ok(Scenario {
        seed,
        objects,
        initial,
        query,
        goals,
        anchor,
        instruction,
        structured,
        text: text.to_string(),
    })
}
