//! Reader for the OmegaConf `config.yaml` of an original model directory (contract §1).
//!
//! Only the `model.*` and `dataset.*` keys the converter needs are typed; the
//! whole document is kept in `raw` for anything else. OmegaConf writes `???`
//! for a mandatory value that was never set: it counts as missing.

use std::path::Path;

pub use saphyr::YamlOwned;
use saphyr::{LoadableYamlNode, ScalarOwned};

#[derive(Debug, Clone, PartialEq)]
pub struct ModelSection {
    /// `structformer` (pose generator) or `object_selection_network`.
    pub name: String,
    pub num_attention_heads: usize,
    /// Feed-forward width of the transformer layers.
    pub encoder_hidden_dim: usize,
    pub encoder_num_layers: usize,
    pub encoder_dropout: f64,
    pub encoder_activation: Option<String>,
    pub structure_dropout: Option<f64>,
    pub object_dropout: Option<f64>,
    pub ignore_rgb: Option<bool>,
    pub theta_loss_divide: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct DatasetSection {
    pub num_pts: Option<usize>,
    pub max_num_objects: Option<usize>,
    pub max_num_other_objects: Option<usize>,
    pub max_num_shape_parameters: Option<usize>,
    pub max_num_rearrange_features: Option<usize>,
    pub max_num_anchor_features: Option<usize>,
    pub max_num_all_objects: Option<usize>,
    /// An absolute path on the training machine; usually useless here.
    pub vocab_dir: Option<String>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ModelDirConfig {
    pub model: ModelSection,
    pub dataset: DatasetSection,
    /// The whole parsed document, when read from YAML.
    pub raw: Option<YamlOwned>,
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("invalid YAML: {0}")]
    Yaml(String),
    #[error("config must be a single YAML mapping")]
    NotAMapping,
    #[error("missing required key {0}")]
    Missing(String),
    #[error("key {key}: expected {expected}, found {found}")]
    Type {
        key: String,
        expected: &'static str,
        found: String,
    },
}

pub fn read_config(path: &Path) -> Result<ModelDirConfig, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse_config(&text)
}

pub fn parse_config(text: &str) -> Result<ModelDirConfig, ConfigError> {
    let mut docs = YamlOwned::load_from_str(text).map_err(|e| ConfigError::Yaml(e.to_string()))?;
    if docs.len() != 1 {
        return Err(ConfigError::NotAMapping);
    }
    let doc = docs.remove(0);
    if !doc.is_mapping() {
        return Err(ConfigError::NotAMapping);
    }
    let m = Section::new(&doc, "model")?;
    let d = Section::new(&doc, "dataset")?;
    let model = ModelSection {
        name: m.required(m.string("name")?, "name")?,
        num_attention_heads: m.required(m.usize("num_attention_heads")?, "num_attention_heads")?,
        encoder_hidden_dim: m.required(m.usize("encoder_hidden_dim")?, "encoder_hidden_dim")?,
        encoder_num_layers: m.required(m.usize("encoder_num_layers")?, "encoder_num_layers")?,
        encoder_dropout: m.required(m.f64("encoder_dropout")?, "encoder_dropout")?,
        encoder_activation: m.string("encoder_activation")?,
        structure_dropout: m.f64("structure_dropout")?,
        object_dropout: m.f64("object_dropout")?,
        ignore_rgb: m.bool("ignore_rgb")?,
        theta_loss_divide: m.f64("theta_loss_divide")?,
    };
    let dataset = DatasetSection {
        num_pts: d.usize("num_pts")?,
        max_num_objects: d.usize("max_num_objects")?,
        max_num_other_objects: d.usize("max_num_other_objects")?,
        max_num_shape_parameters: d.usize("max_num_shape_parameters")?,
        max_num_rearrange_features: d.usize("max_num_rearrange_features")?,
        max_num_anchor_features: d.usize("max_num_anchor_features")?,
        max_num_all_objects: d.usize("max_num_all_objects")?,
        vocab_dir: d.string("vocab_dir")?,
    };
    Ok(ModelDirConfig {
        model,
        dataset,
        raw: Some(doc),
    })
}

/// Typed access to one top-level mapping; absent, `null` and `???` read as `None`.
struct Section<'a> {
    name: &'static str,
    map: Option<&'a YamlOwned>,
}

fn describe(v: &YamlOwned) -> String {
    match v {
        YamlOwned::Value(ScalarOwned::String(s)) => format!("string {s:?}"),
        YamlOwned::Value(s) => format!("{s:?}"),
        YamlOwned::Sequence(_) => "a list".into(),
        YamlOwned::Mapping(_) => "a mapping".into(),
        other => format!("{other:?}"),
    }
}

impl<'a> Section<'a> {
    fn new(doc: &'a YamlOwned, name: &'static str) -> Result<Self, ConfigError> {
        match doc.as_mapping_get(name) {
            None | Some(YamlOwned::Value(ScalarOwned::Null)) => Ok(Section { name, map: None }),
            Some(v) if v.is_mapping() => Ok(Section { name, map: Some(v) }),
            Some(v) => Err(ConfigError::Type {
                key: name.into(),
                expected: "a mapping",
                found: describe(v),
            }),
        }
    }

    fn key(&self, k: &str) -> String {
        format!("{}.{}", self.name, k)
    }

    fn get(&self, k: &str) -> Option<&'a YamlOwned> {
        match self.map?.as_mapping_get(k)? {
            YamlOwned::Value(ScalarOwned::Null) => None,
            YamlOwned::Value(ScalarOwned::String(s)) if s == "???" => None,
            v => Some(v),
        }
    }

    fn required<T>(&self, v: Option<T>, k: &str) -> Result<T, ConfigError> {
        v.ok_or_else(|| ConfigError::Missing(self.key(k)))
    }

    fn mismatch(&self, k: &str, expected: &'static str, v: &YamlOwned) -> ConfigError {
        ConfigError::Type {
            key: self.key(k),
            expected,
            found: describe(v),
        }
    }

    fn usize(&self, k: &str) -> Result<Option<usize>, ConfigError> {
        let Some(v) = self.get(k) else {
            return Ok(None);
        };
        match v {
            YamlOwned::Value(ScalarOwned::Integer(i)) => usize::try_from(*i)
                .map(Some)
                .map_err(|_| self.mismatch(k, "a non-negative integer", v)),
            _ => Err(self.mismatch(k, "a non-negative integer", v)),
        }
    }

    fn f64(&self, k: &str) -> Result<Option<f64>, ConfigError> {
        let Some(v) = self.get(k) else {
            return Ok(None);
        };
        match v {
            YamlOwned::Value(ScalarOwned::FloatingPoint(f)) => Ok(Some(f.into_inner())),
            // `theta_loss_divide: 3`: YAML integers are fine where a float is wanted.
            YamlOwned::Value(ScalarOwned::Integer(i)) => Ok(Some(*i as f64)),
            _ => Err(self.mismatch(k, "a number", v)),
        }
    }

    fn bool(&self, k: &str) -> Result<Option<bool>, ConfigError> {
        let Some(v) = self.get(k) else {
            return Ok(None);
        };
        match v {
            YamlOwned::Value(ScalarOwned::Boolean(b)) => Ok(Some(*b)),
            _ => Err(self.mismatch(k, "a boolean", v)),
        }
    }

    fn string(&self, k: &str) -> Result<Option<String>, ConfigError> {
        let Some(v) = self.get(k) else {
            return Ok(None);
        };
        match v {
            YamlOwned::Value(ScalarOwned::String(s)) if s.contains("${") => Err(self.mismatch(
                k,
                "a resolved string (OmegaConf interpolations are not evaluated)",
                v,
            )),
            YamlOwned::Value(ScalarOwned::String(s)) => Ok(Some(s.clone())),
            _ => Err(self.mismatch(k, "a string", v)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value as Json;

    use crate::test_fixtures::{expected, fixture};

    fn opt_usize(j: &Json) -> Option<usize> {
        j.as_u64().map(|v| v as usize)
    }

    /// Checks every typed field against the dict the fixture script dumped.
    fn check(name: &str) -> ModelDirConfig {
        let c = read_config(&fixture(name)).unwrap();
        let e = expected(name);
        let (m, d) = (&e["model"], &e["dataset"]);
        assert_eq!(c.model.name, m["name"].as_str().unwrap());
        assert_eq!(
            c.model.num_attention_heads as u64,
            m["num_attention_heads"].as_u64().unwrap()
        );
        assert_eq!(
            c.model.encoder_hidden_dim as u64,
            m["encoder_hidden_dim"].as_u64().unwrap()
        );
        assert_eq!(
            c.model.encoder_num_layers as u64,
            m["encoder_num_layers"].as_u64().unwrap()
        );
        assert_eq!(
            c.model.encoder_dropout,
            m["encoder_dropout"].as_f64().unwrap()
        );
        assert_eq!(
            c.model.encoder_activation.as_deref(),
            m["encoder_activation"].as_str()
        );
        assert_eq!(c.model.structure_dropout, m["structure_dropout"].as_f64());
        assert_eq!(c.model.object_dropout, m["object_dropout"].as_f64());
        assert_eq!(c.model.ignore_rgb, m["ignore_rgb"].as_bool());
        assert_eq!(c.model.theta_loss_divide, m["theta_loss_divide"].as_f64());
        assert_eq!(c.dataset.num_pts, opt_usize(&d["num_pts"]));
        assert_eq!(c.dataset.max_num_objects, opt_usize(&d["max_num_objects"]));
        assert_eq!(
            c.dataset.max_num_other_objects,
            opt_usize(&d["max_num_other_objects"])
        );
        assert_eq!(
            c.dataset.max_num_shape_parameters,
            opt_usize(&d["max_num_shape_parameters"])
        );
        assert_eq!(
            c.dataset.max_num_rearrange_features,
            opt_usize(&d["max_num_rearrange_features"])
        );
        assert_eq!(
            c.dataset.max_num_anchor_features,
            opt_usize(&d["max_num_anchor_features"])
        );
        assert_eq!(
            c.dataset.max_num_all_objects,
            opt_usize(&d["max_num_all_objects"])
        );
        let vocab = d["vocab_dir"].as_str().filter(|s| *s != "???");
        assert_eq!(c.dataset.vocab_dir.as_deref(), vocab);
        c
    }

    #[test]
    fn pose_generator_config() {
        let c = check("config_structformer.yaml");
        assert_eq!(c.model.theta_loss_divide, Some(3.0));
        let raw = c.raw.unwrap();
        let l2 = raw
            .as_mapping_get("training")
            .and_then(|t| t.as_mapping_get("l2"))
            .unwrap();
        assert_eq!(l2.as_floating_point(), Some(1.0e-5));
    }

    #[test]
    fn selection_config() {
        let c = check("config_selection.yaml");
        assert_eq!(c.model.structure_dropout, None);
        assert_eq!(c.dataset.vocab_dir, None); // `???`
        assert_eq!(c.dataset.max_num_objects, None);
    }

    #[test]
    fn errors_are_specific() {
        let base = "model:\n  name: structformer\n  num_attention_heads: 8\n  encoder_hidden_dim: 512\n  encoder_num_layers: 8\n  encoder_dropout: 0.0\n";
        assert!(parse_config(base).is_ok());
        let missing = base.replace("  encoder_num_layers: 8\n", "");
        assert!(
            matches!(parse_config(&missing), Err(ConfigError::Missing(k)) if k == "model.encoder_num_layers")
        );
        let unset = base.replace("name: structformer", "name: ???");
        assert!(matches!(parse_config(&unset), Err(ConfigError::Missing(k)) if k == "model.name"));
        let negative = base.replace("heads: 8", "heads: -8");
        assert!(matches!(
            parse_config(&negative),
            Err(ConfigError::Type { .. })
        ));
        let float = base.replace("heads: 8", "heads: 8.5");
        assert!(matches!(
            parse_config(&float),
            Err(ConfigError::Type { .. })
        ));
        let quoted = format!("{base}  ignore_rgb: 'true'\n");
        assert!(matches!(
            parse_config(&quoted),
            Err(ConfigError::Type { .. })
        ));
        let interp = format!("{base}dataset:\n  vocab_dir: ${{data_dir}}/v.json\n");
        assert!(matches!(
            parse_config(&interp),
            Err(ConfigError::Type { .. })
        ));
        assert!(matches!(
            parse_config("- a\n- b\n"),
            Err(ConfigError::NotAMapping)
        ));
        assert!(matches!(
            parse_config("model: [1\n"),
            Err(ConfigError::Yaml(_))
        ));
        assert!(matches!(
            parse_config("dataset: {}\n"),
            Err(ConfigError::Missing(_))
        ));
        let exp = format!(
            "{base}  object_dropout: 1.0e-05\n  structure_dropout: .5\n  ignore_rgb: True\n"
        );
        let c = parse_config(&exp).unwrap();
        assert_eq!(
            (
                c.model.object_dropout,
                c.model.structure_dropout,
                c.model.ignore_rgb
            ),
            (Some(1.0e-5), Some(0.5), Some(true))
        );
    }
}
