//! A user's segmented scene for `plan`: one PLY file per object (format: `docs/plan.md`).
//!
//! Each file holds one object's points in the table frame (metres; x forward from the robot
//! base, y to its left, z up from the table surface), as the `x`, `y`, `z` properties of its
//! `vertex` element, with optional colours (`red`, `green`, `blue`: 0-255 integers, or 0-1
//! floats). ASCII and both binary encodings are read; faces and other elements are ignored.
//! A directory is read in file-name order, which is the object order of the output.

use crate::rng::Rng;
use crate::sim::camera::ObjectCloud;
use ply_rs_bw::ply::{DefaultElement, Property};
use std::fmt;
use std::path::{Path, PathBuf};

/// One object as read.
#[derive(Clone, Debug, PartialEq)]
pub struct UserObject {
    pub file: PathBuf,
    pub xyz: Vec<[f32; 3]>,
    /// Colours in [0, 1], one per point, when the file has them.
    pub rgb: Option<Vec<[f32; 3]>>,
}

/// Why a scene could not be read. Every message names the file.
#[derive(Debug, PartialEq)]
pub enum SceneError {
    /// The path does not exist or cannot be read.
    Io { file: PathBuf, message: String },
    /// A directory without `.ply` files, or no files given.
    NoObjects { path: PathBuf },
    /// Not a PLY file, or a malformed header or payload.
    NotPly { file: PathBuf, message: String },
    /// No `vertex` element, or one without `x`, `y` and `z`.
    MissingProperty { file: PathBuf, property: String },
    /// A vertex element with no vertices.
    EmptyObject { file: PathBuf },
    /// A coordinate or colour that is NaN or infinite, or a list where a number belongs.
    BadValue {
        file: PathBuf,
        vertex: usize,
        property: String,
    },
    /// A float colour outside [0, 1].
    ColourRange { file: PathBuf, vertex: usize },
    /// Only some of `red`, `green`, `blue` present.
    PartialColour { file: PathBuf },
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            SceneError::Io { file, message } => write!(f, "{}: {message}", file.display()),
            SceneError::NoObjects { path } => write!(
                f,
                "{}: no .ply files (one file per \
                segmented object is expected; see docs/plan.md)",
                path.display()
            ),
            SceneError::NotPly { file, message } => write!(
                f,
                "{}: not a readable PLY file: \
                {message}",
                file.display()
            ),
            SceneError::MissingProperty { file, property } => write!(
                f,
                "{}: no `{property}` \
                (each file needs a `vertex` element with x, y and z)",
                file.display()
            ),
            SceneError::EmptyObject { file } => {
                write!(f, "{}: the object has no points", file.display())
            }
            SceneError::BadValue {
                file,
                vertex,
                property,
            } => write!(
                f,
                "{}: vertex {vertex}: \
                `{property}` is not a finite number",
                file.display()
            ),
            SceneError::ColourRange { file, vertex } => write!(
                f,
                "{}: vertex {vertex}: a float \
                colour outside [0, 1] (use 0-1 floats or 0-255 integers)",
                file.display()
            ),
            SceneError::PartialColour { file } => write!(
                f,
                "{}: colours need all of red, green \
                and blue",
                file.display()
            ),
        }
    }
}

impl std::error::Error for SceneError {}

/// A scalar property as f64 and whether it was an integer type; `None` for a list.
fn scalar(p: &Property) -> Option<(f64, bool)> {
    Some(match *p {
        Property::Char(v) => (v as f64, true),
        Property::UChar(v) => (v as f64, true),
        Property::Short(v) => (v as f64, true),
        Property::UShort(v) => (v as f64, true),
        Property::Int(v) => (v as f64, true),
        Property::UInt(v) => (v as f64, true),
        Property::Float(v) => (v as f64, false),
        Property::Double(v) => (v, false),
        _ => return None,
    })
}

/// Reads one object's PLY file.
pub fn read_object(file: &Path) -> Result<UserObject, SceneError> {
    let f = file.to_path_buf();
    let bytes = std::fs::read(file).map_err(|e| SceneError::Io {
        file: f.clone(),
        message: e.to_string(),
    })?;
    if !bytes.starts_with(b"ply") {
        return Err(SceneError::NotPly {
            file: f,
            message: "it does not start with `ply`".into(),
        });
    }
    let parser = ply_rs_bw::parser::Parser::<DefaultElement>::new();
    let ply = parser
        .read_ply(&mut bytes.as_slice())
        .map_err(|e| SceneError::NotPly {
            file: f.clone(),
            message: e.to_string(),
        })?;
    let Some(def) = ply.header.elements.get("vertex") else {
        return Err(SceneError::MissingProperty {
            file: f,
            property: "vertex".into(),
        });
    };
    for axis in ["x", "y", "z"] {
        if !def.properties.contains_key(axis) {
            return Err(SceneError::MissingProperty {
                file: f,
                property: axis.into(),
            });
        }
    }
    let colours = ["red", "green", "blue"]
        .iter()
        .filter(|c| def.properties.contains_key(**c))
        .count();
    if colours != 0 && colours != 3 {
        return Err(SceneError::PartialColour { file: f });
    }
    let vertices = ply
        .payload
        .get("vertex")
        .map(|v| v.as_slice())
        .unwrap_or(&[]);
    if vertices.is_empty() {
        return Err(SceneError::EmptyObject { file: f });
    }
    let value =
        |vertex: usize, e: &DefaultElement, name: &str| -> Result<(f64, bool), SceneError> {
            e.get(name)
                .and_then(scalar)
                .filter(|(v, _)| v.is_finite())
                .ok_or_else(|| SceneError::BadValue {
                    file: f.clone(),
                    vertex,
                    property: name.into(),
                })
        };
    let mut xyz = Vec::with_capacity(vertices.len());
    let mut rgb = Vec::new();
    for (i, e) in vertices.iter().enumerate() {
        let p = [
            value(i, e, "x")?.0,
            value(i, e, "y")?.0,
            value(i, e, "z")?.0,
        ]
        .map(|v| v as f32);
        if p.iter().any(|v| !v.is_finite()) {
            return Err(SceneError::BadValue {
                file: f.clone(),
                vertex: i,
                property: "x, y or z (beyond f32)".into(),
            });
        }
        xyz.push(p);
        if colours == 3 {
            let mut c = [0f32; 3];
            for (k, name) in ["red", "green", "blue"].iter().enumerate() {
                let (v, integer) = value(i, e, name)?;
                c[k] = if integer {
                    (v / 255.0).clamp(0.0, 1.0) as f32
                } else if (0.0..=1.0).contains(&v) {
                    v as f32
                } else {
                    return Err(SceneError::ColourRange {
                        file: f.clone(),
                        vertex: i,
                    });
                };
            }
            rgb.push(c);
        }
    }
    Ok(UserObject {
        file: f,
        xyz,
        rgb: (colours == 3).then_some(rgb),
    })
}

/// Reads a scene: every `.ply` file of a directory (in file-name order), or the files given.
pub fn read_scene(paths: &[PathBuf]) -> Result<Vec<UserObject>, SceneError> {
    let mut files = Vec::new();
    for p in paths {
        if p.is_dir() {
            let rd = std::fs::read_dir(p).map_err(|e| SceneError::Io {
                file: p.clone(),
                message: e.to_string(),
            })?;
            let mut found: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| {
                    f.is_file() && f.extension().is_some_and(|x| x.eq_ignore_ascii_case("ply"))
                })
                .collect();
            if found.is_empty() {
                return Err(SceneError::NoObjects { path: p.clone() });
            }
            found.sort();
            files.extend(found);
        } else {
            files.push(p.clone());
        }
    }
    if files.is_empty() {
        return Err(SceneError::NoObjects {
            path: PathBuf::from("."),
        });
    }
    files.iter().map(|f| read_object(f)).collect()
}

/// Writes one object as a binary little-endian PLY file (float x, y, z and float colours in
/// [0, 1] when `rgb` has one per point).
pub fn write_object(path: &Path, xyz: &[[f32; 3]], rgb: &[[f32; 3]]) -> std::io::Result<()> {
    let colour = !rgb.is_empty() && rgb.len() == xyz.len();
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\ncomment one segmented object, table frame \
         (x forward, y left, z up; metres)\nelement vertex {}\nproperty float x\n\
         property float y\nproperty float z\n",
        xyz.len()
    )
    .into_bytes();
    if colour {
        b.extend_from_slice(b"property float red\nproperty float green\nproperty float blue\n");
    }
    b.extend_from_slice(b"end_header\n");
    for (i, p) in xyz.iter().enumerate() {
        p.iter().for_each(|v| b.extend(v.to_le_bytes()));
        if colour {
            rgb[i].iter().for_each(|v| b.extend(v.to_le_bytes()));
        }
    }
    std::fs::write(path, b)
}

/// The object's cloud with exactly `num_pts` points, as the camera makes them: a random
/// subset without replacement when there are enough points, with replacement otherwise.
/// Deterministic in (`seed`, `index`). Objects without colours get none.
pub fn resample(o: &UserObject, num_pts: usize, seed: u64, index: usize) -> ObjectCloud {
    let n = o.xyz.len();
    let mut rng = Rng::derive(seed, 0x91e0_0000 + index as u64);
    let chosen: Vec<usize> = if n == num_pts {
        (0..n).collect()
    } else if n > num_pts {
        let mut ids: Vec<usize> = (0..n).collect();
        rng.shuffle(&mut ids);
        ids.truncate(num_pts);
        ids
    } else {
        (0..num_pts).map(|_| rng.below(n)).collect()
    };
    ObjectCloud {
        xyz: chosen.iter().map(|&i| o.xyz[i]).collect(),
        rgb: o
            .rgb
            .as_ref()
            .map(|c| chosen.iter().map(|&i| c[i]).collect())
            .unwrap_or_default(),
        observed: n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("ply_scene_{name}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    const ASCII: &str = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty \
        float y\nproperty float z\nproperty uchar red\nproperty uchar green\n\
        property uchar blue\nend_header\n0.5 0.1 0.02 255 0 0\n0.51 0.1 0.03 255 0 51\n\
        0.5 0.11 0.0 0 0 0\n";

    #[test]
    fn ascii_and_binary_files_read_the_same_points() {
        let d = tmp("enc");
        let a = read_object(&write(&d, "a.ply", ASCII.as_bytes())).unwrap();
        assert_eq!(
            a.xyz,
            vec![[0.5, 0.1, 0.02], [0.51, 0.1, 0.03], [0.5, 0.11, 0.0]]
        );
        assert_eq!(a.rgb.as_ref().unwrap()[1], [1.0, 0.0, 0.2]);
        // binary little endian, double coordinates and float colours, no faces
        let mut b = b"ply\nformat binary_little_endian 1.0\ncomment from a test\nelement vertex \
            2\nproperty double x\nproperty double y\nproperty double z\nproperty float red\n\
            property float green\nproperty float blue\nelement face 0\n\
            property list uchar int vertex_indices\nend_header\n"
            .to_vec();
        for (p, c) in [
            ([0.5f64, 0.1, 0.02], [1.0f32, 0.0, 0.0]),
            ([0.6, -0.2, 0.05], [0.0, 0.5, 1.0]),
        ] {
            p.iter().for_each(|v| b.extend(v.to_le_bytes()));
            c.iter().for_each(|v| b.extend(v.to_le_bytes()));
        }
        let o = read_object(&write(&d, "b.ply", &b)).unwrap();
        assert_eq!(o.xyz, vec![[0.5, 0.1, 0.02], [0.6, -0.2, 0.05]]);
        assert_eq!(o.rgb.as_ref().unwrap()[1], [0.0, 0.5, 1.0]);
        // what write_object writes reads back exactly, with and without colours
        write_object(&d.join("c.ply"), &o.xyz, o.rgb.as_ref().unwrap()).unwrap();
        assert_eq!(read_object(&d.join("c.ply")).unwrap().rgb, o.rgb);
        write_object(&d.join("d.ply"), &o.xyz, &[]).unwrap();
        let back = read_object(&d.join("d.ply")).unwrap();
        assert_eq!((back.xyz, back.rgb), (o.xyz.clone(), None));
        std::fs::remove_file(d.join("c.ply")).unwrap();
        std::fs::remove_file(d.join("d.ply")).unwrap();
        // a directory reads in file-name order, other files skipped
        write(&d, "notes.txt", b"not an object");
        let scene = read_scene(std::slice::from_ref(&d)).unwrap();
        assert_eq!(
            scene
                .iter()
                .map(|o| o.file.file_name().unwrap().to_str().unwrap())
                .collect::<Vec<_>>(),
            ["a.ply", "b.ply"]
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn each_bad_file_gets_its_own_error_naming_the_file() {
        let d = tmp("bad");
        let header = |props: &str, n: usize| {
            format!("ply\nformat ascii 1.0\nelement vertex {n}\n{props}end_header\n")
        };
        let xyz = "property float x\nproperty float y\nproperty float z\n";
        type Case = (&'static str, String, fn(&SceneError) -> bool);
        let cases: Vec<Case> = vec![
            ("text.ply", "hello".into(), |e| {
                matches!(e, SceneError::NotPly { .. })
            }),
            ("trunc.ply", format!("{}0.1 0.2\n", header(xyz, 2)), |e| {
                matches!(e, SceneError::NotPly { .. })
            }),
            (
                "noz.ply",
                format!(
                    "{}0.1 0.2\n",
                    header("property float x\nproperty float y\n", 1)
                ),
                |e| matches!(e, SceneError::MissingProperty { property, .. } if property == "z"),
            ),
            ("empty.ply", header(xyz, 0), |e| {
                matches!(e, SceneError::EmptyObject { .. })
            }),
            ("nan.ply", format!("{}0.1 nan 0.2\n", header(xyz, 1)), |e| {
                matches!(e, SceneError::BadValue { .. } | SceneError::NotPly { .. })
            }),
            (
                "inf.ply",
                format!(
                    "{}0.1 0.2 1e300\n",
                    header(
                        "property double x\nproperty double y\nproperty double z\n",
                        1
                    )
                ),
                |e| matches!(e, SceneError::BadValue { vertex: 0, .. }),
            ),
            (
                "colour.ply",
                format!(
                    "{}0.1 0.2 0.3 2.0 0 0\n",
                    header(
                        &format!(
                            "{xyz}property float red\nproperty float green\nproperty float blue\n"
                        ),
                        1
                    )
                ),
                |e| matches!(e, SceneError::ColourRange { vertex: 0, .. }),
            ),
            (
                "partial.ply",
                format!(
                    "{}0.1 0.2 0.3 9\n",
                    header(&format!("{xyz}property uchar red\n"), 1)
                ),
                |e| matches!(e, SceneError::PartialColour { .. }),
            ),
        ];
        for (name, body, ok) in cases {
            let p = write(&d, name, body.as_bytes());
            let e = read_object(&p).expect_err(name);
            assert!(ok(&e), "{name}: {e:?}");
            assert!(e.to_string().contains(name), "{name}: {e}");
        }
        let missing = read_object(&d.join("absent.ply")).unwrap_err();
        assert!(
            matches!(missing, SceneError::Io { .. }) && missing.to_string().contains("absent.ply")
        );
        let empty_dir = tmp("emptydir");
        assert!(matches!(
            read_scene(std::slice::from_ref(&empty_dir)),
            Err(SceneError::NoObjects { .. })
        ));
        let _ = std::fs::remove_dir_all(&d);
        let _ = std::fs::remove_dir_all(&empty_dir);
    }

    #[test]
    fn resampling_gives_the_model_count_deterministically() {
        let o = UserObject {
            file: "o.ply".into(),
            xyz: (0..10).map(|i| [i as f32, 0.0, 0.0]).collect(),
            rgb: None,
        };
        for n in [4, 10, 25] {
            let a = resample(&o, n, 7, 2);
            assert_eq!(a.xyz.len(), n);
            assert_eq!(a, resample(&o, n, 7, 2));
            assert!(a.rgb.is_empty() && a.observed == 10);
            assert!(a.xyz.iter().all(|p| o.xyz.contains(p)));
        }
        // fewer points than asked: every point drawn from the object; more: no repeats
        let mut sub: Vec<f32> = resample(&o, 4, 7, 2).xyz.iter().map(|p| p[0]).collect();
        sub.sort_by(f32::total_cmp);
        sub.dedup();
        assert_eq!(sub.len(), 4);
        assert_ne!(resample(&o, 4, 7, 2), resample(&o, 4, 8, 2));
    }
}
