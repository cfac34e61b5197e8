//! The instruction: how the query names its objects (a feature, or a relation to an anchor),
//! and its structured tokens (contract §6).

#[allow(unused_imports)]
use super::*;

/// The runtime's vocabulary enums (`name`, `token_type` and the serde names are theirs).
pub use structformer_runtime::language::{Attr, Prop};

/// What the simulator adds to the runtime's `Attr`: the feature's value on an object.
pub trait AttrExt {
    fn of(self, o: &ObjectSpec) -> &str;
}

impl AttrExt for Attr {
    fn of(self, o: &ObjectSpec) -> &str {
        match self {
            Attr::Class => &o.class,
            Attr::Color => &o.color,
            Attr::Material => &o.material,
        }
    }
}

/// What the simulator adds to the runtime's `Prop`: its value on an object and the margin
/// the scene generator keeps.
pub trait PropExt {
    fn of(self, o: &ObjectSpec) -> f32;
    fn margin(self) -> f32;
}

impl PropExt for Prop {
    fn of(self, o: &ObjectSpec) -> f32 {
        match self {
            Prop::Height => o.height,
            Prop::Volume => o.volume,
        }
    }
    /// Margin that makes a relation unambiguous (and "equal" tolerance).
    fn margin(self) -> f32 {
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

/// Token fields of the structured instruction (contract §6).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StructuredInstruction {
    /// 5 structure tokens: shape, rotation, position_x, position_y, radius.
    pub structure: [String; 5],
    /// 9 selection tokens: 5 structure tokens, the query feature, up to 3 anchor features.
    pub selection: [String; 9],
}

impl StructuredInstruction {
    pub fn structure_ids(&self, v: &Vocab) -> [u32; 5] {
        self.structure.clone().map(|t| {
            v.id(&t)
                .unwrap_or_else(|| panic!("token {t} not in vocabulary"))
        })
    }
    pub fn selection_ids(&self, v: &Vocab) -> [u32; 9] {
        self.selection.clone().map(|t| {
            v.id(&t)
                .unwrap_or_else(|| panic!("token {t} not in vocabulary"))
        })
    }
}

pub(super) fn bin_token(v: &Vocab, ty: &str, x: f32) -> String {
    let c = v.continuous(ty).expect("continuous type");
    let b = c
        .bin(x as f64)
        .unwrap_or_else(|| panic!("{ty} value {x} outside [{}, {}]", c.min, c.max));
    format!("{ty}:{b}")
}

/// The structured instruction. `original_comparators`: map a comparator to `type:MASK` as
/// the original tokenizer does (original checkpoints need it).
pub fn structured(
    ins: &Instruction,
    anchor: Option<&ObjectSpec>,
    v: &Vocab,
    original_comparators: bool,
) -> StructuredInstruction {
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
        anchor_toks = [
            format!("class:{}", a.class),
            format!("color:{}", a.color),
            format!("material:{}", a.material),
        ];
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
    StructuredInstruction {
        structure,
        selection,
    }
}
