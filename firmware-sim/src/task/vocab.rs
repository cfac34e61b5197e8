//! The project vocabulary (`models/type_vocabs.json`) and token ids as contract §6 defines
//! them. Key order matters, so the JSON is read with an order-preserving visitor.

use crate::task::TaskError;
use serde::de::{Deserialize, Deserializer, MapAccess, Visitor};
use std::collections::HashMap;

pub const VOCAB_JSON: &str = include_str!("../../../models/type_vocabs.json");

/// A JSON value with object keys in file order (serde_json's `Value` sorts them).
enum Node {
    Obj(Vec<(String, Node)>),
    Arr(Vec<Node>),
    Num(f64),
    Other,
}

impl<'de> Deserialize<'de> for Node {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Node;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("JSON")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<Node, A::Error> {
                let mut v = Vec::new();
                while let Some((k, x)) = m.next_entry::<String, Node>()? {
                    v.push((k, x));
                }
                Ok(Node::Obj(v))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut s: A) -> Result<Node, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = s.next_element::<Node>()? {
                    v.push(x);
                }
                Ok(Node::Arr(v))
            }
            fn visit_f64<E>(self, x: f64) -> Result<Node, E> {
                Ok(Node::Num(x))
            }
            fn visit_i64<E>(self, x: i64) -> Result<Node, E> {
                Ok(Node::Num(x as f64))
            }
            fn visit_u64<E>(self, x: u64) -> Result<Node, E> {
                Ok(Node::Num(x as f64))
            }
            fn visit_str<E>(self, _: &str) -> Result<Node, E> {
                Ok(Node::Other)
            }
            fn visit_bool<E>(self, _: bool) -> Result<Node, E> {
                Ok(Node::Other)
            }
            fn visit_unit<E>(self) -> Result<Node, E> {
                Ok(Node::Other)
            }
        }
        d.deserialize_any(V)
    }
}

/// Continuous type: `[min, max, bins]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Continuous {
    pub min: f64,
    pub max: f64,
    pub bins: usize,
}

impl Continuous {
    /// Bin of `v`, or `None` outside `[min, max]` (an error by the spec).
    pub fn bin(&self, v: f64) -> Option<usize> {
        if !(self.min..=self.max).contains(&v) {
            return None;
        }
        let w = (self.max - self.min) / self.bins as f64;
        Some((((v - self.min) / w).floor() as usize).min(self.bins - 1))
    }
}

#[derive(Clone, Debug)]
pub enum TypeDef {
    Discrete(Vec<String>),
    Continuous(Continuous),
}

#[derive(Clone, Debug)]
pub struct Vocab {
    pub types: Vec<(String, TypeDef)>,
    pub comparators: Vec<String>,
    tokens: Vec<String>,
    ids: HashMap<String, u32>,
}

pub const PAD: u32 = 0;
pub const CLS: u32 = 1;
const POSE_TYPES: [&str; 12] = [
    "obj_x",
    "obj_y",
    "obj_z",
    "obj_rr",
    "obj_rp",
    "obj_ry",
    "struct_x",
    "struct_y",
    "struct_z",
    "struct_rr",
    "struct_rp",
    "struct_ry",
];

impl Vocab {
    pub fn parse(json: &str) -> Result<Self, TaskError> {
        let Node::Obj(top) =
            serde_json::from_str::<Node>(json).map_err(|e| TaskError::Vocab(e.to_string()))?
        else {
            return Err(TaskError::Vocab("vocabulary must be a JSON object".into()));
        };
        let mut comparators = Vec::new();
        let mut types = Vec::new();
        for (k, v) in top {
            if k == "comparator" {
                if let Node::Obj(m) = v {
                    comparators = m.into_iter().map(|(c, _)| c).collect();
                }
                continue;
            }
            if POSE_TYPES.contains(&k.as_str()) {
                continue;
            }
            let def = match v {
                Node::Obj(m) => TypeDef::Discrete(m.into_iter().map(|(c, _)| c).collect()),
                Node::Arr(a) => match a.as_slice() {
                    [Node::Num(lo), Node::Num(hi), Node::Num(b)] if *b >= 1.0 && hi > lo => {
                        TypeDef::Continuous(Continuous {
                            min: *lo,
                            max: *hi,
                            bins: *b as usize,
                        })
                    }
                    _ => return Err(TaskError::Vocab(format!("{k}: expected [min, max, bins]"))),
                },
                _ => {
                    return Err(TaskError::Vocab(format!(
                        "{k}: expected an object or [min, max, bins]"
                    )))
                }
            };
            types.push((k, def));
        }
        let mut tokens = vec!["PAD".to_string(), "CLS".to_string()];
        for (t, def) in &types {
            tokens.push(format!("{t}:MASK"));
            match def {
                TypeDef::Discrete(vals) => tokens.extend(vals.iter().map(|v| format!("{t}:{v}"))),
                TypeDef::Continuous(c) => {
                    tokens.extend(comparators.iter().map(|v| format!("{t}:{v}")));
                    tokens.extend((0..c.bins).map(|b| format!("{t}:{b}")));
                }
            }
        }
        let ids = tokens
            .iter()
            .enumerate()
            .map(|(i, t)| (t.clone(), i as u32))
            .collect();
        Ok(Vocab {
            types,
            comparators,
            tokens,
            ids,
        })
    }

    /// The project vocabulary.
    pub fn project() -> Self {
        Self::parse(VOCAB_JSON).expect("models/type_vocabs.json parses")
    }

    pub fn len(&self) -> usize {
        self.tokens.len()
    }
    pub fn is_empty(&self) -> bool {
        self.tokens.is_empty()
    }
    pub fn id(&self, token: &str) -> Option<u32> {
        self.ids.get(token).copied()
    }
    pub fn token(&self, id: u32) -> Option<&str> {
        self.tokens.get(id as usize).map(|s| s.as_str())
    }
    pub fn discrete(&self, t: &str) -> &[String] {
        match self.types.iter().find(|(k, _)| k == t) {
            Some((_, TypeDef::Discrete(v))) => v,
            _ => &[],
        }
    }
    pub fn continuous(&self, t: &str) -> Option<Continuous> {
        match self.types.iter().find(|(k, _)| k == t) {
            Some((_, TypeDef::Continuous(c))) => Some(*c),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_vocab_has_the_spec_layout() {
        let v = Vocab::project();
        assert_eq!(v.discrete("class").len(), 35);
        assert_eq!(v.discrete("material"), ["glass", "metal", "plastic"]);
        assert_eq!(v.discrete("color").len(), 6);
        assert_eq!(v.comparators, ["less", "greater", "equal"]);
        // PAD, CLS, class:MASK, 35 classes
        assert_eq!(v.id("class:MASK"), Some(2));
        assert_eq!(v.id("class:Bag"), Some(3));
        assert_eq!(v.id("class:Teapot"), Some(37));
        assert_eq!(v.id("material:MASK"), Some(38));
        // height: MASK, 3 comparators, 10 bins
        let h = v.id("height:MASK").unwrap();
        assert_eq!(v.id("height:less"), Some(h + 1));
        assert_eq!(v.id("height:0"), Some(h + 4));
        assert_eq!(v.id("height:9"), Some(h + 13));
        assert_eq!(v.token(v.len() as u32 - 1), Some("radius:2"));
        let total = 2 + 36 + 4 + 7 + 14 + 14 + 5 + 8 + 7 + 7 + 7;
        assert_eq!(v.len(), total);
    }

    #[test]
    #[allow(clippy::approx_constant)] // the vocabulary's own limits, as written in the file
    fn continuous_binning_follows_the_spec() {
        let v = Vocab::project();
        let r = v.continuous("rotation").unwrap();
        assert_eq!(r.bin(-3.141593), Some(0));
        assert_eq!(r.bin(3.141593), Some(3));
        assert_eq!(r.bin(0.01), Some(2));
        assert_eq!(r.bin(3.2), None);
        let px = v.continuous("position_x").unwrap();
        assert_eq!(px.bin(0.5), Some(1));
        assert_eq!(px.bin(0.34), Some(1));
        assert_eq!(px.bin(0.33), Some(0));
    }
}
