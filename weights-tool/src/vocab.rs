//! Reader for `type_vocabs*.json` and the token-id rule of contract §6.
//!
//! Ids depend on the file's key order, so the JSON is parsed with serde_json's
//! `preserve_order` (an insertion-ordered map; a repeated key keeps its first
//! position and its last value, as in Python's `json.load`).

use std::path::Path;

use serde_json::{Map, Value};

/// Types that original vocab files may carry for pose discretisation; they get no tokens.
pub const POSE_TYPES: [&str; 12] = [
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

#[derive(Debug, Clone, PartialEq)]
pub enum VocabKind {
    /// The dict's keys, in file order.
    Discrete(Vec<String>),
    Continuous {
        min: f64,
        max: f64,
        bins: u32,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub struct TypeVocab {
    pub name: String,
    pub kind: VocabKind,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Vocabulary {
    /// Token-bearing types in file order (no `comparator`, no pose types).
    pub types: Vec<TypeVocab>,
    pub comparators: Vec<String>,
    /// `tokens[id]`; `tokens[0] == "PAD"`, `tokens[1] == "CLS"`.
    pub tokens: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum VocabError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("invalid JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("vocabulary must be a JSON object")]
    NotAnObject,
    #[error("type {typ:?}: {msg}")]
    BadType { typ: String, msg: String },
    #[error("token {0:?} would be defined twice")]
    DuplicateToken(String),
    #[error("unknown type {0:?}")]
    UnknownType(String),
    #[error("type {0:?} is not continuous")]
    NotContinuous(String),
    #[error("value {value} is outside [{min}, {max}] for type {typ:?}")]
    OutOfRange {
        typ: String,
        value: f64,
        min: f64,
        max: f64,
    },
}

pub fn read_vocab(path: &Path) -> Result<Vocabulary, VocabError> {
    let text = std::fs::read_to_string(path).map_err(|source| VocabError::Io {
        path: path.display().to_string(),
        source,
    })?;
    from_json_str(&text)
}

pub fn from_json_str(text: &str) -> Result<Vocabulary, VocabError> {
    let Value::Object(top) = serde_json::from_str::<Value>(text)? else {
        return Err(VocabError::NotAnObject);
    };
    let comparators = match top.get("comparator") {
        None => Vec::new(),
        Some(c) => comparator_names(c)?,
    };
    let mut types = Vec::new();
    for (name, v) in &top {
        if name == "comparator" || POSE_TYPES.contains(&name.as_str()) {
            continue;
        }
        types.push(TypeVocab {
            name: name.clone(),
            kind: parse_kind(name, v)?,
        });
    }
    let tokens = build_tokens(&types, &comparators)?;
    Ok(Vocabulary {
        types,
        comparators,
        tokens,
    })
}

fn bad(typ: &str, msg: impl Into<String>) -> VocabError {
    VocabError::BadType {
        typ: typ.to_owned(),
        msg: msg.into(),
    }
}

/// Original files store `{"less": 1, ...}`; a list of names is accepted too.
fn comparator_names(v: &Value) -> Result<Vec<String>, VocabError> {
    match v {
        Value::Object(m) => Ok(m.keys().cloned().collect()),
        Value::Array(a) => a
            .iter()
            .map(|c| {
                c.as_str()
                    .map(str::to_owned)
                    .ok_or_else(|| bad("comparator", "list entries must be strings"))
            })
            .collect(),
        _ => Err(bad("comparator", "must be an object or a list")),
    }
}

fn parse_kind(name: &str, v: &Value) -> Result<VocabKind, VocabError> {
    match v {
        Value::Object(m) => Ok(VocabKind::Discrete(discrete_keys(name, m)?)),
        Value::Array(a) => match a.as_slice() {
            [min, max, bins] => {
                let (Some(min), Some(max)) = (min.as_f64(), max.as_f64()) else {
                    return Err(bad(name, "min and max must be numbers"));
                };
                let bins = bins
                    .as_u64()
                    .and_then(|b| u32::try_from(b).ok())
                    .filter(|&b| b > 0)
                    .ok_or_else(|| bad(name, "bins must be a positive integer"))?;
                if !(min.is_finite() && max.is_finite() && min < max) {
                    return Err(bad(name, "needs finite min < max"));
                }
                Ok(VocabKind::Continuous { min, max, bins })
            }
            _ => Err(bad(name, "a continuous type is [min, max, bins]")),
        },
        _ => Err(bad(
            name,
            "must be an object (discrete) or [min, max, bins] (continuous)",
        )),
    }
}

fn discrete_keys(name: &str, m: &Map<String, Value>) -> Result<Vec<String>, VocabError> {
    // The original tokenizer asserts this: "type:value" must split unambiguously.
    if let Some(k) = m.keys().find(|k| k.contains(':')) {
        return Err(bad(name, format!("value {k:?} contains ':'")));
    }
    Ok(m.keys().cloned().collect())
}

/// PAD, CLS, then per type `type:MASK` followed by its values, or by its
/// comparators and bin numbers.
fn build_tokens(types: &[TypeVocab], comparators: &[String]) -> Result<Vec<String>, VocabError> {
    let mut tokens = vec!["PAD".to_owned(), "CLS".to_owned()];
    for t in types {
        tokens.push(format!("{}:MASK", t.name));
        match &t.kind {
            VocabKind::Discrete(values) => {
                tokens.extend(values.iter().map(|v| format!("{}:{v}", t.name)))
            }
            VocabKind::Continuous { bins, .. } => {
                tokens.extend(comparators.iter().map(|c| format!("{}:{c}", t.name)));
                tokens.extend((0..*bins).map(|i| format!("{}:{i}", t.name)));
            }
        }
    }
    // The original silently renumbers on a repeated token (a Python dict
    // re-assignment), which leaves two tokens on one id: refuse such files.
    let mut seen = std::collections::HashSet::new();
    if let Some(dup) = tokens.iter().find(|t| !seen.insert(t.as_str())) {
        return Err(VocabError::DuplicateToken(dup.clone()));
    }
    Ok(tokens)
}

impl Vocabulary {
    pub fn from_json_str(text: &str) -> Result<Self, VocabError> {
        from_json_str(text)
    }

    pub fn len(&self) -> usize {
        self.tokens.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tokens.is_empty()
    }

    /// The id of a full token such as `"color:red"`, `"PAD"` or `"height:3"`.
    pub fn id(&self, token: &str) -> Option<u32> {
        self.tokens
            .iter()
            .position(|t| t == token)
            .map(|i| i as u32)
    }

    pub fn get_type(&self, typ: &str) -> Option<&TypeVocab> {
        self.types.iter().find(|t| t.name == typ)
    }

    /// Bin index (not token id) of a continuous value:
    /// `min(floor((v - min) / ((max - min) / bins)), bins - 1)` in f64, as the original.
    pub fn bin(&self, typ: &str, v: f64) -> Result<u32, VocabError> {
        let t = self
            .get_type(typ)
            .ok_or_else(|| VocabError::UnknownType(typ.to_owned()))?;
        let VocabKind::Continuous { min, max, bins } = t.kind else {
            return Err(VocabError::NotContinuous(typ.to_owned()));
        };
        // `!(..)` so that NaN is out of range too.
        if !(v >= min && v <= max) {
            return Err(VocabError::OutOfRange {
                typ: typ.to_owned(),
                value: v,
                min,
                max,
            });
        }
        let b = ((v - min) / ((max - min) / bins as f64)).floor();
        Ok((b as u32).min(bins - 1))
    }

    /// Token id of the bin that `v` falls in (`"typ:<bin>"`).
    pub fn bin_token(&self, typ: &str, v: f64) -> Result<u32, VocabError> {
        let b = self.bin(typ, v)?;
        self.id(&format!("{typ}:{b}"))
            .ok_or_else(|| VocabError::UnknownType(typ.to_owned()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value as Json;

    use crate::test_fixtures::{expected, fixture};

    fn strings(j: &Json) -> Vec<String> {
        j.as_array()
            .unwrap()
            .iter()
            .map(|s| s.as_str().unwrap().to_owned())
            .collect()
    }

    #[test]
    fn token_ids_match_python_rule() {
        let v = read_vocab(&fixture("type_vocabs_small.json")).unwrap();
        let e = expected("type_vocabs_small.json");
        assert_eq!(v.tokens, strings(&e["tokens"]));
        assert_eq!(
            v.types.iter().map(|t| t.name.clone()).collect::<Vec<_>>(),
            strings(&e["types"])
        );
        assert_eq!(v.comparators, strings(&e["comparators"]));
        for (i, t) in v.tokens.iter().enumerate() {
            assert_eq!(v.id(t), Some(i as u32));
        }
        assert_eq!(v.id("obj_x:MASK"), None);
        assert_eq!(v.id("comparator:MASK"), None);
    }

    /// Hand-checked against contract §6 for a tiny vocabulary.
    #[test]
    fn token_ids_by_hand() {
        let v = Vocabulary::from_json_str(
            r#"{"shape": {"circle": 0, "line": 1}, "comparator": {"less": 1, "greater": 2},
                "struct_x": [0, 1, 5], "height": [0.0, 0.5, 3], "color": {"red": 0}}"#,
        )
        .unwrap();
        let want = [
            "PAD",
            "CLS",
            "shape:MASK",
            "shape:circle",
            "shape:line",
            "height:MASK",
            "height:less",
            "height:greater",
            "height:0",
            "height:1",
            "height:2",
            "color:MASK",
            "color:red",
        ];
        assert_eq!(v.tokens, want);
        assert_eq!(v.id("height:1"), Some(9));
        assert_eq!(v.bin_token("height", 0.49).unwrap(), 10);
    }

    #[test]
    fn list_comparator() {
        let v = read_vocab(&fixture("type_vocabs_list_comparator.json")).unwrap();
        assert_eq!(
            v.tokens,
            strings(&expected("type_vocabs_list_comparator.json")["tokens"])
        );
    }

    #[test]
    fn bins_match_python_rule() {
        let v = read_vocab(&fixture("type_vocabs_small.json")).unwrap();
        let e = expected("type_vocabs_small.json");
        for case in e["bins"].as_array().unwrap() {
            let (typ, x, want) = (
                case[0].as_str().unwrap(),
                case[1].as_f64().unwrap(),
                case[2].as_u64().unwrap(),
            );
            assert_eq!(v.bin(typ, x).unwrap() as u64, want, "{typ} {x}");
        }
        for case in e["out_of_range"].as_array().unwrap() {
            let (typ, x) = (case[0].as_str().unwrap(), case[1].as_f64().unwrap());
            assert!(
                matches!(v.bin(typ, x), Err(VocabError::OutOfRange { .. })),
                "{typ} {x}"
            );
        }
        assert!(matches!(
            v.bin("radius", f64::NAN),
            Err(VocabError::OutOfRange { .. })
        ));
        assert!(matches!(
            v.bin("radius", f64::INFINITY),
            Err(VocabError::OutOfRange { .. })
        ));
        assert!(matches!(
            v.bin("color", 0.1),
            Err(VocabError::NotContinuous(_))
        ));
        assert!(matches!(
            v.bin("obj_x", 0.1),
            Err(VocabError::UnknownType(_))
        ));
    }

    #[test]
    fn malformed_vocabularies() {
        for bad in [
            "[1, 2]",
            "{",
            r#"{"a": 3}"#,
            r#"{"a": [0, 1]}"#,
            r#"{"a": [0, 1, 0]}"#,
            r#"{"a": [1, 0, 4]}"#,
            r#"{"a": [0, 1, 2.5]}"#,
            r#"{"a": ["x", 1, 2]}"#,
            r#"{"a": {"x:y": 0}}"#,
            r#"{"a": {"MASK": 0}}"#,
            r#"{"comparator": ["0"], "a": [0, 1, 2]}"#,
            r#"{"comparator": 3}"#,
            r#"{"comparator": [1]}"#,
        ] {
            assert!(Vocabulary::from_json_str(bad).is_err(), "{bad}");
        }
        // Repeated keys: first position, last value (Python's json.load).
        let v =
            Vocabulary::from_json_str(r#"{"a": {"x": 0}, "b": {"y": 0}, "a": {"z": 0}}"#).unwrap();
        assert_eq!(v.tokens, ["PAD", "CLS", "a:MASK", "a:z", "b:MASK", "b:y"]);
    }
}
