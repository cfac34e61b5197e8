//! Reader for golden conformance cases (contract §7): one safetensors file each.
//!
//! Shapes are validated here so that the runner can index without checks.

use std::collections::BTreeMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

#[derive(Debug, Clone, PartialEq)]
pub struct Array<T> {
    pub shape: Vec<usize>,
    pub data: Vec<T>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum GoldenCase {
    /// `xyzs`, `rgbs`: `[n][P][3]`; `sentence`: 9 ids; `logits`: `[n]`.
    Selection {
        xyzs: Array<f32>,
        rgbs: Array<f32>,
        sentence: Vec<i64>,
        logits: Array<f32>,
    },
    /// `xyzs`: `[nq][P][3]`; `other_xyzs`: `[no][P][3]` (`no` may be 0); `sentence`: 5 ids.
    /// Expected outputs are `struct_pose [12]`, `obj_poses [nq][12]` with dropout off,
    /// and `[B][12]`, `[B][nq][12]` when sampled.
    Pose {
        xyzs: Array<f32>,
        rgbs: Option<Array<f32>>,
        other_xyzs: Array<f32>,
        other_rgbs: Option<Array<f32>>,
        sentence: Vec<i64>,
        dropout: Dropout,
        struct_pose: Array<f32>,
        obj_poses: Array<f32>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dropout {
    Off,
    Sampled { seed: u64, samples: usize },
}

#[derive(Debug, Clone, PartialEq)]
pub struct CaseFile {
    /// The file stem.
    pub name: String,
    pub metadata: BTreeMap<String, String>,
    pub case: GoldenCase,
}

#[derive(Debug, thiserror::Error)]
pub enum GoldenError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("invalid safetensors file: {0}")]
    Safetensors(#[from] safetensors::SafeTensorError),
    #[error("metadata: {0}")]
    Metadata(String),
    #[error("missing tensor {0:?}")]
    Missing(&'static str),
    #[error("tensor {name:?} is {found}, expected {expected}")]
    Dtype {
        name: &'static str,
        found: String,
        expected: &'static str,
    },
    #[error("tensor {name:?} has shape {shape:?}, expected {expected}")]
    Shape {
        name: &'static str,
        shape: Vec<usize>,
        expected: String,
    },
}

pub fn read_case(path: &Path) -> Result<CaseFile, GoldenError> {
    let bytes = std::fs::read(path).map_err(|source| GoldenError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    read_case_bytes(name, &bytes)
}

pub fn read_case_bytes(name: String, bytes: &[u8]) -> Result<CaseFile, GoldenError> {
    let (_, header) = SafeTensors::read_metadata(bytes)?;
    let metadata: BTreeMap<String, String> = header
        .metadata()
        .iter()
        .flatten()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let st = SafeTensors::deserialize(bytes)?;
    let t = Tensors { st: &st };
    let meta = |k: &str| metadata.get(k).map(String::as_str);
    if let Some(f) = meta("fps_start") {
        if f != "0" {
            return Err(GoldenError::Metadata(format!(
                "fps_start {f:?} is not supported (only \"0\")"
            )));
        }
    }
    let case = match meta("kind") {
        Some("selection") => read_selection(&t)?,
        Some("pose") => read_pose(&t, dropout(&metadata)?)?,
        Some(other) => return Err(GoldenError::Metadata(format!("unknown kind {other:?}"))),
        None => return Err(GoldenError::Metadata("no `kind`".into())),
    };
    Ok(CaseFile {
        name,
        metadata,
        case,
    })
}

fn dropout(meta: &BTreeMap<String, String>) -> Result<Dropout, GoldenError> {
    let num = |k: &str| -> Result<&str, GoldenError> {
        let v = meta
            .get(k)
            .ok_or_else(|| GoldenError::Metadata(format!("sampled dropout needs `{k}`")))?;
        // Plain decimal digits only: `str::parse` would also take a leading '+'.
        if v.is_empty() || !v.bytes().all(|b| b.is_ascii_digit()) {
            return Err(GoldenError::Metadata(format!(
                "`{k}` = {v:?} is not a decimal number"
            )));
        }
        Ok(v)
    };
    match meta.get("dropout").map(String::as_str) {
        Some("off") => Ok(Dropout::Off),
        Some("sampled") => {
            let seed = num("seed")?
                .parse()
                .map_err(|_| GoldenError::Metadata("`seed` exceeds u64".into()))?;
            let samples: usize = num("samples")?
                .parse()
                .map_err(|_| GoldenError::Metadata("`samples` is too large".into()))?;
            if samples == 0 {
                return Err(GoldenError::Metadata("`samples` must be at least 1".into()));
            }
            Ok(Dropout::Sampled { seed, samples })
        }
        Some(other) => Err(GoldenError::Metadata(format!("unknown dropout {other:?}"))),
        None => Err(GoldenError::Metadata("pose case without `dropout`".into())),
    }
}

struct Tensors<'a, 'd> {
    st: &'a SafeTensors<'d>,
}

impl Tensors<'_, '_> {
    fn has(&self, name: &str) -> bool {
        self.st.tensor(name).is_ok()
    }

    fn f32(&self, name: &'static str) -> Result<Array<f32>, GoldenError> {
        let v = self
            .st
            .tensor(name)
            .map_err(|_| GoldenError::Missing(name))?;
        if v.dtype() != Dtype::F32 {
            return Err(GoldenError::Dtype {
                name,
                found: format!("{:?}", v.dtype()),
                expected: "F32",
            });
        }
        let data = v
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        Ok(Array {
            shape: v.shape().to_vec(),
            data,
        })
    }

    fn opt_f32(&self, name: &'static str) -> Result<Option<Array<f32>>, GoldenError> {
        if self.has(name) {
            self.f32(name).map(Some)
        } else {
            Ok(None)
        }
    }

    fn sentence(&self, len: usize) -> Result<Vec<i64>, GoldenError> {
        let name = "sentence";
        let v = self
            .st
            .tensor(name)
            .map_err(|_| GoldenError::Missing(name))?;
        if v.dtype() != Dtype::I64 {
            return Err(GoldenError::Dtype {
                name,
                found: format!("{:?}", v.dtype()),
                expected: "I64",
            });
        }
        if v.shape() != [len] {
            return Err(GoldenError::Shape {
                name,
                shape: v.shape().to_vec(),
                expected: format!("[{len}]"),
            });
        }
        Ok(v.data()
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().expect("chunk of 8")))
            .collect())
    }
}

fn expect_shape(
    name: &'static str,
    a: &Array<f32>,
    want: &[usize],
    pattern: &str,
) -> Result<(), GoldenError> {
    if a.shape == want {
        Ok(())
    } else {
        Err(GoldenError::Shape {
            name,
            shape: a.shape.clone(),
            expected: format!("{pattern} = {want:?}"),
        })
    }
}

/// `[n][P][3]` point clouds; returns `(n, P)`.
fn clouds(name: &'static str, a: &Array<f32>) -> Result<(usize, usize), GoldenError> {
    match a.shape[..] {
        [n, p, 3] => Ok((n, p)),
        _ => Err(GoldenError::Shape {
            name,
            shape: a.shape.clone(),
            expected: "[n][P][3]".into(),
        }),
    }
}

fn read_selection(t: &Tensors<'_, '_>) -> Result<GoldenCase, GoldenError> {
    let xyzs = t.f32("xyzs")?;
    let (n, p) = clouds("xyzs", &xyzs)?;
    let rgbs = t.f32("rgbs")?;
    expect_shape("rgbs", &rgbs, &[n, p, 3], "[n][P][3]")?;
    let sentence = t.sentence(9)?;
    let logits = t.f32("logits")?;
    expect_shape("logits", &logits, &[n], "[n]")?;
    Ok(GoldenCase::Selection {
        xyzs,
        rgbs,
        sentence,
        logits,
    })
}

fn read_pose(t: &Tensors<'_, '_>, dropout: Dropout) -> Result<GoldenCase, GoldenError> {
    let xyzs = t.f32("xyzs")?;
    let (nq, p) = clouds("xyzs", &xyzs)?;
    let rgbs = t.opt_f32("rgbs")?;
    if let Some(r) = &rgbs {
        expect_shape("rgbs", r, &[nq, p, 3], "[nq][P][3]")?;
    }
    // Absent `other_xyzs` means no other objects.
    let other_xyzs = t.opt_f32("other_xyzs")?.unwrap_or(Array {
        shape: vec![0, p, 3],
        data: Vec::new(),
    });
    let (no, p_other) = clouds("other_xyzs", &other_xyzs)?;
    if p_other != p {
        return Err(GoldenError::Shape {
            name: "other_xyzs",
            shape: other_xyzs.shape.clone(),
            expected: format!("[no][{p}][3] (same P as xyzs)"),
        });
    }
    let other_rgbs = t.opt_f32("other_rgbs")?;
    if let Some(r) = &other_rgbs {
        expect_shape("other_rgbs", r, &[no, p, 3], "[no][P][3]")?;
    }
    let sentence = t.sentence(5)?;
    let struct_pose = t.f32("struct_pose")?;
    let obj_poses = t.f32("obj_poses")?;
    match dropout {
        Dropout::Off => {
            expect_shape("struct_pose", &struct_pose, &[12], "[12]")?;
            expect_shape("obj_poses", &obj_poses, &[nq, 12], "[nq][12]")?;
        }
        Dropout::Sampled { samples: b, .. } => {
            expect_shape("struct_pose", &struct_pose, &[b, 12], "[B][12]")?;
            expect_shape("obj_poses", &obj_poses, &[b, nq, 12], "[B][nq][12]")?;
        }
    }
    Ok(GoldenCase::Pose {
        xyzs,
        rgbs,
        other_xyzs,
        other_rgbs,
        sentence,
        dropout,
        struct_pose,
        obj_poses,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value as Json;

    use crate::test_fixtures::{expected, fixture};

    fn check(a: &Array<f32>, e: &Json) {
        let shape: Vec<usize> = e["shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(a.shape, shape);
        let data: Vec<f32> = e["data"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(a.data, data);
    }

    fn ids(e: &Json) -> Vec<i64> {
        e["data"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_i64().unwrap())
            .collect()
    }

    fn read(name: &str) -> (CaseFile, Json) {
        (read_case(&fixture(name)).unwrap(), expected(name))
    }

    fn check_meta(c: &CaseFile, e: &Json) {
        let want: BTreeMap<String, String> = e["metadata"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_owned()))
            .collect();
        assert_eq!(c.metadata, want);
    }

    #[test]
    fn selection_case() {
        let (c, e) = read("selection_case.safetensors");
        assert_eq!(c.name, "selection_case");
        check_meta(&c, &e);
        let t = &e["tensors"];
        let GoldenCase::Selection {
            xyzs,
            rgbs,
            sentence,
            logits,
        } = &c.case
        else {
            panic!("{:?}", c.case)
        };
        check(xyzs, &t["xyzs"]);
        check(rgbs, &t["rgbs"]);
        check(logits, &t["logits"]);
        assert_eq!(sentence, &ids(&t["sentence"]));
    }

    #[test]
    fn pose_cases() {
        for (name, others, colours, drop) in [
            ("pose_off_case.safetensors", 1, false, Dropout::Off),
            (
                "pose_sampled_case.safetensors",
                0,
                true,
                Dropout::Sampled {
                    seed: 18446744073709551557,
                    samples: 4,
                },
            ),
            ("pose_no_others_case.safetensors", 0, false, Dropout::Off),
        ] {
            let (c, e) = read(name);
            check_meta(&c, &e);
            let t = &e["tensors"];
            let GoldenCase::Pose {
                xyzs,
                rgbs,
                other_xyzs,
                other_rgbs,
                sentence,
                dropout,
                struct_pose,
                obj_poses,
            } = &c.case
            else {
                panic!("{:?}", c.case)
            };
            check(xyzs, &t["xyzs"]);
            check(struct_pose, &t["struct_pose"]);
            check(obj_poses, &t["obj_poses"]);
            assert_eq!(sentence, &ids(&t["sentence"]));
            assert_eq!(*dropout, drop);
            assert_eq!(other_xyzs.shape, [others, xyzs.shape[1], 3]);
            if t.get("other_xyzs").is_some() {
                check(other_xyzs, &t["other_xyzs"]);
            }
            assert_eq!(rgbs.is_some(), colours);
            assert_eq!(other_rgbs.is_some(), colours);
            if let Some(r) = rgbs {
                check(r, &t["rgbs"]);
            }
        }
    }

    /// Builds a safetensors file from `(name, dtype, shape, element count)`.
    fn build(meta: &[(&str, &str)], tensors: &[(&str, &str, &[usize])]) -> Vec<u8> {
        let mut header = serde_json::Map::new();
        let m: serde_json::Map<String, Json> = meta
            .iter()
            .map(|(k, v)| (k.to_string(), Json::from(*v)))
            .collect();
        header.insert("__metadata__".into(), Json::Object(m));
        let mut offset = 0usize;
        for (name, dtype, shape) in tensors {
            let size = if matches!(*dtype, "I64" | "F64") {
                8
            } else {
                4
            } * shape.iter().product::<usize>();
            header.insert(
                name.to_string(),
                serde_json::json!({"dtype": dtype, "shape": shape, "data_offsets": [offset, offset + size]}),
            );
            offset += size;
        }
        let h = serde_json::to_vec(&Json::Object(header)).unwrap();
        let mut out = (h.len() as u64).to_le_bytes().to_vec();
        out.extend(h);
        out.resize(out.len() + offset, 0);
        out
    }

    fn err(meta: &[(&str, &str)], tensors: &[(&str, &str, &[usize])]) -> GoldenError {
        read_case_bytes("t".into(), &build(meta, tensors)).unwrap_err()
    }

    #[test]
    fn invalid_cases() {
        let off = [("kind", "pose"), ("dropout", "off")];
        let good: [(&str, &str, &[usize]); 4] = [
            ("xyzs", "F32", &[2, 4, 3]),
            ("sentence", "I64", &[5]),
            ("struct_pose", "F32", &[12]),
            ("obj_poses", "F32", &[2, 12]),
        ];
        assert!(read_case_bytes("t".into(), &build(&off, &good)).is_ok());
        let with = |i: usize, t: (&'static str, &'static str, &'static [usize])| {
            let mut v = good.to_vec();
            v[i] = t;
            v
        };
        assert!(matches!(
            err(&off, &with(0, ("xyzs", "F32", &[2, 4, 6]))),
            GoldenError::Shape { name: "xyzs", .. }
        ));
        assert!(matches!(
            err(&off, &with(0, ("xyzs", "F64", &[2, 4, 3]))),
            GoldenError::Dtype { name: "xyzs", .. }
        ));
        assert!(matches!(
            err(&off, &with(1, ("sentence", "I64", &[9]))),
            GoldenError::Shape {
                name: "sentence",
                ..
            }
        ));
        assert!(matches!(
            err(&off, &with(1, ("sentence", "F32", &[5]))),
            GoldenError::Dtype {
                name: "sentence",
                ..
            }
        ));
        assert!(matches!(
            err(&off, &with(3, ("obj_poses", "F32", &[3, 12]))),
            GoldenError::Shape {
                name: "obj_poses",
                ..
            }
        ));
        assert!(matches!(
            err(&off, &good[..3]),
            GoldenError::Missing("obj_poses")
        ));
        let mut others = good.to_vec();
        others.push(("other_xyzs", "F32", &[1, 5, 3]));
        assert!(matches!(
            err(&off, &others),
            GoldenError::Shape {
                name: "other_xyzs",
                ..
            }
        ));
        let mut rgbs = good.to_vec();
        rgbs.push(("other_rgbs", "F32", &[1, 4, 3]));
        assert!(matches!(
            err(&off, &rgbs),
            GoldenError::Shape {
                name: "other_rgbs",
                ..
            }
        ));
        // Sampled outputs need the B dimension.
        let sampled = [
            ("kind", "pose"),
            ("dropout", "sampled"),
            ("seed", "7"),
            ("samples", "3"),
        ];
        assert!(matches!(
            err(&sampled, &good),
            GoldenError::Shape {
                name: "struct_pose",
                ..
            }
        ));
        for meta in [
            &[("kind", "pose")][..],
            &[("kind", "pose"), ("dropout", "maybe")],
            &[("kind", "pose"), ("dropout", "sampled"), ("seed", "7")],
            &[
                ("kind", "pose"),
                ("dropout", "sampled"),
                ("seed", "+7"),
                ("samples", "3"),
            ],
            &[
                ("kind", "pose"),
                ("dropout", "sampled"),
                ("seed", "18446744073709551616"),
                ("samples", "3"),
            ],
            &[
                ("kind", "pose"),
                ("dropout", "sampled"),
                ("seed", "1"),
                ("samples", "0"),
            ],
            &[("kind", "pose"), ("dropout", "off"), ("fps_start", "5")],
            &[("kind", "other")],
            &[],
        ] {
            assert!(
                matches!(err(meta, &good), GoldenError::Metadata(_)),
                "{meta:?}"
            );
        }
        let sel = [("kind", "selection")];
        let s: [(&str, &str, &[usize]); 4] = [
            ("xyzs", "F32", &[3, 4, 3]),
            ("rgbs", "F32", &[3, 4, 3]),
            ("sentence", "I64", &[9]),
            ("logits", "F32", &[2]),
        ];
        assert!(matches!(
            err(&sel, &s),
            GoldenError::Shape { name: "logits", .. }
        ));
        assert!(matches!(
            read_case_bytes("t".into(), b"\x05\0\0\0\0\0\0\0{}"),
            Err(GoldenError::Safetensors(_))
        ));
    }

    #[test]
    fn truncated_files_fail() {
        let bytes = std::fs::read(fixture("pose_sampled_case.safetensors")).unwrap();
        for n in 0..bytes.len() {
            assert!(read_case_bytes("t".into(), &bytes[..n]).is_err(), "{n}");
        }
    }
}
