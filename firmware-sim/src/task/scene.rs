//! Scenes and instructions as in the paper: query objects named by a direct feature or by a
//! relation to an anchor object, distractors, structure parameters, the structured
//! instruction (token fields of SPEC section 6) and its natural-language rendering; goal
//! arrangements for circle, line, tower and table setting (`dinner`), validated in the
//! physics engine, and the initial scene obtained by moving the query objects out to random
//! collision-free poses (the paper's time reversal).

use crate::robot::kin;
use crate::task::objects::{self, DimBand, ObjectSpec, CLASSES, COLORS, MATERIALS};
use crate::rng::Rng;
use crate::task::vocab::Vocab;
use crate::sim::world::{pose_xyz_yaw, tilt_of, World};
use rapier3d::math::Pose;
use serde::{Deserialize, Serialize};
use std::f32::consts::{PI, TAU};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "lowercase")]
pub enum StructureKind {
    Circle,
    Line,
    Tower,
    Dinner,
}

impl StructureKind {
    pub const ALL: [StructureKind; 4] = [StructureKind::Circle, StructureKind::Line, StructureKind::Tower, StructureKind::Dinner];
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

/// Structure parameters (SPEC section 6 structure sentence).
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

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Attr {
    Class,
    Color,
    Material,
}

impl Attr {
    pub fn name(self) -> &'static str {
        match self {
            Attr::Class => "class",
            Attr::Color => "color",
            Attr::Material => "material",
        }
    }
    pub fn of(self, o: &ObjectSpec) -> &str {
        match self {
            Attr::Class => &o.class,
            Attr::Color => &o.color,
            Attr::Material => &o.material,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Prop {
    Height,
    Volume,
}

impl Prop {
    /// The vocabulary's name (the original spells it `volumn`).
    pub fn token_type(self) -> &'static str {
        match self {
            Prop::Height => "height",
            Prop::Volume => "volumn",
        }
    }
    pub fn of(self, o: &ObjectSpec) -> f32 {
        match self {
            Prop::Height => o.height,
            Prop::Volume => o.volume,
        }
    }
    /// Margin that makes a relation unambiguous (and "equal" tolerance).
    pub fn margin(self) -> f32 {
        match self {
            Prop::Height => 0.01,
            Prop::Volume => 2e-5,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Cmp {
    Less,
    Greater,
    Equal,
}

impl Cmp {
    pub fn name(self) -> &'static str {
        match self {
            Cmp::Less => "less",
            Cmp::Greater => "greater",
            Cmp::Equal => "equal",
        }
    }
    /// Whether `v` relates to the anchor's `a` this way, clearly (beyond the margin).
    pub fn holds(self, v: f32, a: f32, margin: f32) -> bool {
        match self {
            Cmp::Less => v < a - margin,
            Cmp::Greater => v > a + margin,
            Cmp::Equal => (v - a).abs() < margin * 0.5,
        }
    }
    /// Whether `v` clearly does not relate this way.
    pub fn clearly_not(self, v: f32, a: f32, margin: f32) -> bool {
        match self {
            Cmp::Less => v > a + margin,
            Cmp::Greater => v < a - margin,
            Cmp::Equal => (v - a).abs() > margin * 1.5,
        }
    }
}

/// How the query objects are referred to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Query {
    /// "the red objects", "the mugs", "the metal objects".
    Direct { attr: Attr, value: String },
    /// "objects of the same color as the anchor".
    SameAs { attr: Attr },
    /// "objects taller / smaller in volume / as tall as the anchor".
    Compare { prop: Prop, cmp: Cmp },
}

/// A full instruction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Instruction {
    pub structure: StructureParams,
    pub query: Query,
}

/// Token fields of the structured instruction (SPEC section 6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StructuredInstruction {
    /// 5 structure tokens: shape, rotation, position_x, position_y, radius.
    pub structure: [String; 5],
    /// 9 selection tokens: 5 structure tokens, the query feature, up to 3 anchor features.
    pub selection: [String; 9],
}

impl StructuredInstruction {
    pub fn structure_ids(&self, v: &Vocab) -> [u32; 5] {
        self.structure.clone().map(|t| v.id(&t).unwrap_or_else(|| panic!("token {t} not in vocabulary")))
    }
    pub fn selection_ids(&self, v: &Vocab) -> [u32; 9] {
        self.selection.clone().map(|t| v.id(&t).unwrap_or_else(|| panic!("token {t} not in vocabulary")))
    }
}

fn bin_token(v: &Vocab, ty: &str, x: f32) -> String {
    let c = v.continuous(ty).expect("continuous type");
    let b = c.bin(x as f64).unwrap_or_else(|| panic!("{ty} value {x} outside [{}, {}]", c.min, c.max));
    format!("{ty}:{b}")
}

/// The structured instruction. `original_comparators`: map a comparator to `type:MASK` as
/// the original tokenizer does (original checkpoints need it).
pub fn structured(ins: &Instruction, anchor: Option<&ObjectSpec>, v: &Vocab, original_comparators: bool) -> StructuredInstruction {
    let s = &ins.structure;
    let structure = [
        format!("shape:{}", s.kind.name()),
        bin_token(v, "rotation", s.rotation),
        bin_token(v, "position_x", s.x),
        bin_token(v, "position_y", s.y),
        match s.radius {
            Some(r) => bin_token(v, "radius", r),
            None => "PAD".into(),
        },
    ];
    let query_tok = match &ins.query {
        Query::Direct { attr, value } => format!("{}:{}", attr.name(), value),
        Query::SameAs { attr } => format!("{}:MASK", attr.name()),
        Query::Compare { prop, cmp } => {
            if original_comparators {
                format!("{}:MASK", prop.token_type())
            } else {
                format!("{}:{}", prop.token_type(), cmp.name())
            }
        }
    };
    let mut anchor_toks = ["PAD".to_string(), "PAD".to_string(), "PAD".to_string()];
    if let (Some(a), false) = (anchor, matches!(ins.query, Query::Direct { .. })) {
        anchor_toks = [format!("class:{}", a.class), format!("color:{}", a.color), format!("material:{}", a.material)];
    }
    let selection = [
        structure[0].clone(),
        structure[1].clone(),
        structure[2].clone(),
        structure[3].clone(),
        structure[4].clone(),
        query_tok,
        anchor_toks[0].clone(),
        anchor_toks[1].clone(),
        anchor_toks[2].clone(),
    ];
    StructuredInstruction { structure, selection }
}

/// Size words for the radius bins, position words for the x / y bins, directions for the
/// rotation bins (bin centres -3pi/4, -pi/4, pi/4, 3pi/4 measured from +x, counter-clockwise).
pub const SIZE_WORDS: [&str; 3] = ["small", "medium", "large"];
pub const X_WORDS: [&str; 3] = ["bottom", "middle", "top"];
/// y < 0 is the robot's right.
pub const Y_WORDS: [&str; 3] = ["right", "center", "left"];
pub const ROT_WORDS: [&str; 4] = ["south", "east", "north", "west"];

fn plural(class: &str) -> String {
    let mut s = String::new();
    for (i, ch) in class.chars().enumerate() {
        if ch.is_uppercase() && i > 0 {
            s.push(' ');
        }
        s.push(ch.to_ascii_lowercase());
    }
    if s.ends_with('s') || s.ends_with("sh") || s.ends_with("ch") || s.ends_with('x') {
        s.push_str("es");
    } else if s == "glasses" || s == "scissors" {
    } else {
        s.push('s');
    }
    s.replace("glasseses", "glasses").replace("scissorses", "scissors")
}

fn lower_class(class: &str) -> String {
    let mut s = String::new();
    for (i, ch) in class.chars().enumerate() {
        if ch.is_uppercase() && i > 0 {
            s.push(' ');
        }
        s.push(ch.to_ascii_lowercase());
    }
    s
}

/// Natural-language rendering of an instruction.
pub fn render(ins: &Instruction, anchor: Option<&ObjectSpec>, v: &Vocab) -> String {
    let s = &ins.structure;
    let bin = |ty: &str, x: f32| v.continuous(ty).and_then(|c| c.bin(x as f64)).unwrap_or(0);
    let anchor_np = anchor.map(|a| format!("the {} {} {}", a.color, a.material, lower_class(&a.class))).unwrap_or_default();
    let objs = match &ins.query {
        Query::Direct { attr: Attr::Class, value } => format!("the {}", plural(value)),
        Query::Direct { value, .. } => format!("the {value} objects"),
        Query::SameAs { attr } => format!("the objects with the same {} as {anchor_np}", attr.name()),
        Query::Compare { prop, cmp } => {
            let rel = match (prop, cmp) {
                (Prop::Height, Cmp::Less) => "shorter than",
                (Prop::Height, Cmp::Greater) => "taller than",
                (Prop::Height, Cmp::Equal) => "as tall as",
                (Prop::Volume, Cmp::Less) => "smaller than",
                (Prop::Volume, Cmp::Greater) => "bigger than",
                (Prop::Volume, Cmp::Equal) => "the same size as",
            };
            format!("the objects {rel} {anchor_np}")
        }
    };
    let place = format!("in the {} {} of the table", X_WORDS[bin("position_x", s.x)], Y_WORDS[bin("position_y", s.y)]);
    let facing = ROT_WORDS[bin("rotation", s.rotation)];
    match s.kind {
        StructureKind::Circle => {
            format!("Put {objs} in a {} circle {place}, facing {facing}.", SIZE_WORDS[bin("radius", s.radius.unwrap_or(0.0))])
        }
        StructureKind::Line => {
            format!("Put {objs} in a {} line {place}, facing {facing}.", SIZE_WORDS[bin("radius", s.radius.unwrap_or(0.0))])
        }
        StructureKind::Tower => format!("Stack {objs} into a tower {place}, facing {facing}."),
        StructureKind::Dinner => format!("Set the table with {objs} {place}, facing {facing}."),
    }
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
        (0..self.objects.len()).filter(|i| !self.query.contains(i) && Some(*i) != self.anchor).collect()
    }
}

/// Reachable, visible work area for object placements (robot base at the origin).
pub fn in_work_area(x: f32, y: f32, margin: f32) -> bool {
    let r = x.hypot(y);
    r > 0.33 + margin && r < 0.7 - margin && y.abs() < 0.38 - margin && x > 0.25 + margin && x < 0.75 - margin
}

/// Oriented planar box of an object at a pose (centre, half extents, yaw).
#[derive(Clone, Copy, Debug)]
struct Obb {
    c: [f32; 2],
    h: [f32; 2],
    yaw: f32,
}

fn obb(o: &ObjectSpec, x: f32, y: f32, yaw: f32) -> Obb {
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
    Obb { c: [x + c * m[0] - s * m[1], y + s * m[0] + c * m[1]], h: [(hi[0] - lo[0]) / 2.0, (hi[1] - lo[1]) / 2.0], yaw }
}

fn obb_overlap(a: &Obb, b: &Obb, margin: f32) -> bool {
    let axes = |o: &Obb| {
        let (s, c) = o.yaw.sin_cos();
        [[c, s], [-s, c]]
    };
    let d = [b.c[0] - a.c[0], b.c[1] - a.c[1]];
    let (aa, ba) = (axes(a), axes(b));
    for ax in aa.iter().chain(ba.iter()) {
        let ra: f32 = (0..2).map(|k| a.h[k] * (aa[k][0] * ax[0] + aa[k][1] * ax[1]).abs()).sum();
        let rb: f32 = (0..2).map(|k| b.h[k] * (ba[k][0] * ax[0] + ba[k][1] * ax[1]).abs()).sum();
        if (d[0] * ax[0] + d[1] * ax[1]).abs() > ra + rb + margin {
            return false;
        }
    }
    true
}

fn obb_in_area(b: &Obb) -> bool {
    let (s, c) = b.yaw.sin_cos();
    [[-1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, 1.0]].iter().all(|k: &[f32; 2]| {
        let (lx, ly) = (k[0] * b.h[0], k[1] * b.h[1]);
        in_work_area(b.c[0] + c * lx - s * ly, b.c[1] + s * lx + c * ly, 0.0)
    })
}

fn wrap_pi(a: f32) -> f32 {
    let mut a = a.rem_euclid(TAU);
    if a > PI {
        a -= TAU;
    }
    a
}

/// Generation failure (the caller retries with another stream).
#[derive(Debug)]
pub struct Reject(pub &'static str);

/// Objects for the query, distractors and the anchor.
struct Cast {
    objects: Vec<ObjectSpec>,
    query: Vec<usize>,
    anchor: Option<usize>,
    query_spec: Query,
}

pub(crate) fn random_with(r: &mut Rng, band: DimBand, class: Option<&str>, color: Option<&str>, material: Option<&str>) -> ObjectSpec {
    let class = class.map(String::from).unwrap_or_else(|| r.pick(&CLASSES).to_string());
    let color = color.map(String::from).unwrap_or_else(|| r.pick(&COLORS).to_string());
    let material = material.map(String::from).unwrap_or_else(|| r.pick(&MATERIALS).to_string());
    objects::make_in(&class, &color, &material, r, band)
}

pub(crate) fn member_classes(kind: StructureKind, n: usize, r: &mut Rng) -> Vec<Option<String>> {
    match kind {
        StructureKind::Tower => (0..n)
            .map(|_| loop {
                let c = r.pick(&CLASSES);
                if objects::stackable(c) {
                    break Some(c.to_string());
                }
            })
            .collect(),
        StructureKind::Dinner => {
            let mut v = vec![Some("Plate".to_string())];
            let mut rest = vec!["Fork", "Knife", "Spoon", "Cup"];
            r.shuffle(&mut rest);
            v.extend(rest.into_iter().take(n - 1).map(|s| Some(s.to_string())));
            v
        }
        _ => vec![None; n],
    }
}

/// Whether a `kind` scene may refer to its objects by class (direct or "the same class as"):
/// towers and table settings have fixed member classes, so they refer by colour, material or a
/// comparison only.
pub fn refers_by_class(kind: StructureKind) -> bool {
    matches!(kind, StructureKind::Circle | StructureKind::Line)
}

fn cast(kind: StructureKind, r: &mut Rng, band: DimBand) -> Result<Cast, Reject> {
    let n = match kind {
        StructureKind::Circle | StructureKind::Line => 3 + r.below(3),
        StructureKind::Tower => 2 + r.below(2),
        StructureKind::Dinner => 3 + r.below(3),
    };
    let n_distract = 1 + r.below(3);
    let classes = member_classes(kind, n, r);
    let fixed_class = !refers_by_class(kind);
    let mode = r.below(10);
    let mut objs = Vec::new();
    let query_spec;
    let mut anchor = None;
    if mode < 5 {
        // direct reference
        let attr = if fixed_class { *r.pick(&[Attr::Color, Attr::Material]) } else { *r.pick(&[Attr::Class, Attr::Color, Attr::Material]) };
        let value = match attr {
            Attr::Class => r.pick(&CLASSES).to_string(),
            Attr::Color => r.pick(&COLORS).to_string(),
            Attr::Material => r.pick(&MATERIALS).to_string(),
        };
        for c in &classes {
            let o = match attr {
                Attr::Class => random_with(r, band, Some(&value), None, None),
                Attr::Color => random_with(r, band, c.as_deref(), Some(&value), None),
                Attr::Material => random_with(r, band, c.as_deref(), None, Some(&value)),
            };
            objs.push(o);
        }
        for _ in 0..n_distract {
            let o = loop {
                let o = objects::random_object_in(r, band);
                if attr.of(&o) != value {
                    break o;
                }
            };
            objs.push(o);
        }
        query_spec = Query::Direct { attr, value };
    } else if mode < 8 {
        let attr = if fixed_class { *r.pick(&[Attr::Color, Attr::Material]) } else { *r.pick(&[Attr::Class, Attr::Color, Attr::Material]) };
        let a = objects::random_object_in(r, band);
        let value = attr.of(&a).to_string();
        for c in &classes {
            objs.push(match attr {
                Attr::Class => random_with(r, band, Some(&value), None, None),
                Attr::Color => random_with(r, band, c.as_deref(), Some(&value), None),
                Attr::Material => random_with(r, band, c.as_deref(), None, Some(&value)),
            });
        }
        for _ in 0..n_distract {
            objs.push(loop {
                let o = objects::random_object_in(r, band);
                if attr.of(&o) != value {
                    break o;
                }
            });
        }
        anchor = Some(objs.len());
        objs.push(a);
        query_spec = Query::SameAs { attr };
    } else {
        let prop = *r.pick(&[Prop::Height, Prop::Volume]);
        let cmp = *r.pick(&[Cmp::Less, Cmp::Greater, Cmp::Equal]);
        let a = objects::random_object_in(r, band);
        let av = prop.of(&a);
        let m = prop.margin();
        for c in &classes {
            let mut found = None;
            for _ in 0..400 {
                let o = if cmp == Cmp::Equal && c.is_none() && r.chance(0.5) { random_with(r, band, Some(&a.class), None, None) } else { random_with(r, band, c.as_deref(), None, None) };
                if cmp.holds(prop.of(&o), av, m) {
                    found = Some(o);
                    break;
                }
            }
            objs.push(found.ok_or(Reject("no query object satisfies the relation"))?);
        }
        for _ in 0..n_distract {
            let mut found = None;
            for _ in 0..400 {
                let o = objects::random_object_in(r, band);
                if cmp.clearly_not(prop.of(&o), av, m) {
                    found = Some(o);
                    break;
                }
            }
            objs.push(found.ok_or(Reject("no distractor violates the relation"))?);
        }
        anchor = Some(objs.len());
        objs.push(a);
        query_spec = Query::Compare { prop, cmp };
    }
    // the anchor must be identifiable by (class, color, material)
    if let Some(ai) = anchor {
        let a = &objs[ai];
        if objs.iter().enumerate().any(|(i, o)| i != ai && o.class == a.class && o.color == a.color && o.material == a.material) {
            return Err(Reject("anchor not unique"));
        }
    }
    Ok(Cast { objects: objs, query: (0..n).collect(), anchor, query_spec })
}

/// Whether object `o` is referred to by the query (ground truth of the selection).
pub fn matches_query(q: &Query, o: &ObjectSpec, anchor: Option<&ObjectSpec>) -> bool {
    match q {
        Query::Direct { attr, value } => attr.of(o) == value,
        Query::SameAs { attr } => anchor.is_some_and(|a| attr.of(a) == attr.of(o)),
        Query::Compare { prop, cmp } => anchor.is_some_and(|a| cmp.holds(prop.of(o), prop.of(a), prop.margin())),
    }
}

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
fn draw_in(r: &mut Rng, bound: Option<(f32, f32)>, lo: f32, hi: f32) -> f32 {
    let (lo, hi) = bound.unwrap_or((lo, hi));
    r.uniform_f32(lo, hi)
}

/// Goal poses (object frames) for the structure, before physical validation.
pub(crate) fn goal_layout(kind: StructureKind, objs: &[&ObjectSpec], r: &mut Rng, b: &LayoutBounds) -> Result<(StructureParams, Vec<Pose>), Reject> {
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
            let spacing = (0..n - 1).map(|k| objs[k].planar_half_extents()[1] + objs[k + 1].planar_half_extents()[1]).fold(0.0, f32::max) + 0.035;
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
            let rp = objs.iter().find(|o| o.class == "Plate").ok_or(Reject("table setting without a plate"))?.footprint_radius();
            for o in objs {
                let (lx, ly) = match o.class.as_str() {
                    "Plate" => (0.0, 0.0),
                    "Fork" => (0.0, rp + 0.04),
                    "Knife" => (0.0, -(rp + 0.04)),
                    "Spoon" => (0.0, -(rp + 0.085)),
                    _ => (rp + 0.09, -(rp + 0.02)),
                };
                let (x, y) = frame(cx, cy, lx, ly);
                poses.push(pose_xyz_yaw(x, y, 0.0, rot));
            }
            None
        }
    };
    // footprints inside the work area and (except the tower) apart from each other
    let boxes: Vec<Obb> = objs.iter().zip(&poses).map(|(o, p)| obb(o, p.translation.x, p.translation.y, crate::sim::world::yaw_of(p))).collect();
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
    Ok((StructureParams { kind, rotation: rot, x: cx, y: cy, radius }, poses))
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

/// Random collision-free initial poses for all objects, clear of the goal footprints.
pub(crate) fn initial_layout(objs: &[ObjectSpec], query: &[usize], goals: &[Pose], r: &mut Rng) -> Result<Vec<Pose>, Reject> {
    let goal_boxes: Vec<Obb> = query.iter().zip(goals).map(|(&i, p)| obb(&objs[i], p.translation.x, p.translation.y, crate::sim::world::yaw_of(p))).collect();
    let mut placed: Vec<Obb> = Vec::new();
    let mut poses = Vec::new();
    for o in objs {
        let mut ok = None;
        for _ in 0..300 {
            let (x, y, yaw) = (r.uniform_f32(0.25, 0.75), r.uniform_f32(-0.38, 0.38), r.uniform_f32(-PI, PI));
            let b = obb(o, x, y, yaw);
            // room for the fingers around every object, and the goals left free
            if obb_in_area(&b) && !placed.iter().any(|p| obb_overlap(p, &b, 0.045)) && !goal_boxes.iter().any(|g| obb_overlap(g, &b, 0.03)) {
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

/// Generates an episode for `kind` from `seed` (deterministic; retries internally), object
/// dimensions over their full ranges.
pub fn generate(kind: StructureKind, seed: u64, vocab: &Vocab, original_comparators: bool) -> Scenario {
    generate_with(kind, seed, vocab, original_comparators, DimBand::Any)
}

/// [`generate`] with every object's dimensions drawn in `band` (training data: `Train` for
/// train / val scenes, `Test` for the novel-object test split).
pub fn generate_with(kind: StructureKind, seed: u64, vocab: &Vocab, original_comparators: bool, band: DimBand) -> Scenario {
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
    let mut query: Vec<usize> = (0..perm.len()).filter(|&j| c.query.contains(&perm[j])).collect();
    query.sort_unstable();
    c.anchor = c.anchor.map(|a| perm.iter().position(|&o| o == a).expect("anchor in the permutation"));
    c.objects = objects;
    c.query = query;
}

fn try_generate(kind: StructureKind, seed: u64, r: &mut Rng, vocab: &Vocab, oc: bool, band: DimBand) -> Result<Scenario, Reject> {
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
    let instruction = Instruction { structure: params, query: c.query_spec.clone() };
    let structured = structured(&instruction, anchor, vocab, oc);
    let text = render(&instruction, anchor, vocab);
    Ok(Scenario { seed, objects: c.objects.clone(), initial, query: c.query, goals, anchor: c.anchor, instruction, structured, text })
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
                assert_eq!(v.token(ids[0]), Some(format!("shape:{}", kind.name()).as_str()));
                assert_eq!(s.structured.structure_ids(&v)[4] == crate::task::vocab::PAD, matches!(kind, StructureKind::Tower | StructureKind::Dinner));
                // the query selects exactly the query objects
                let anchor = s.anchor.map(|a| &s.objects[a]);
                for (i, o) in s.objects.iter().enumerate() {
                    if Some(i) != s.anchor {
                        assert_eq!(matches_query(&s.instruction.query, o, anchor), s.query.contains(&i), "{}", s.text);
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
                let k = s.query.iter().position(|&i| s.objects[i].class == "Plate").expect("plate");
                let (p, st) = (&s.goals[k], &s.instruction.structure);
                assert!((p.translation.x - st.x).abs() < 0.01 && (p.translation.y - st.y).abs() < 0.01, "{p:?} {st:?}");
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
            structure: StructureParams { kind: StructureKind::Circle, rotation: 0.3, x: 0.5, y: 0.3, radius: Some(0.12) },
            query: Query::Compare { prop: Prop::Height, cmp: Cmp::Greater },
        };
        let s = structured(&ins, Some(&a), &v, false);
        assert_eq!(s.selection, ["shape:circle", "rotation:2", "position_x:1", "position_y:2", "radius:1", "height:greater", "class:Mug", "color:red", "material:glass"]);
        let so = structured(&ins, Some(&a), &v, true);
        assert_eq!(so.selection[5], "height:MASK");
        let t = render(&ins, Some(&a), &v);
        assert_eq!(t, "Put the objects taller than the red glass mug in a medium circle in the middle left of the table, facing north.");
        let d = Instruction { structure: StructureParams { kind: StructureKind::Tower, rotation: -3.0, x: 0.2, y: -0.4, radius: None }, query: Query::Direct { attr: Attr::Class, value: "Box".into() } };
        assert_eq!(render(&d, None, &v), "Stack the boxes into a tower in the bottom right of the table, facing south.");
        assert_eq!(structured(&d, None, &v, false).selection[5..], ["class:Box", "PAD", "PAD", "PAD"]);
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
