//! `weights-tool conform`: run contract §7 golden cases through the runtime and report the
//! largest absolute error per output.

use structformer_runtime::{into_slice, Model, ObjectCloud, PoseOutput, PoseRequest, Sampling};

use crate::golden::{Array, CaseFile, Dropout, GoldenCase};

/// Largest absolute errors of one case, per output name.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseReport {
    pub name: String,
    /// (output, largest |runtime - reference|, elements compared)
    pub errors: Vec<(&'static str, f32, usize)>,
    /// Selection only: objects whose decision (logit > 0) differs from the reference.
    pub flipped: usize,
    /// Mean absolute error per output, in the order of `errors`.
    pub mean: Vec<f32>,
    /// Selection only: differing decisions where the reference is confident (|logit| >= 1).
    pub flipped_confident: usize,
}

impl CaseReport {
    pub fn worst(&self) -> f32 {
        self.errors.iter().map(|e| e.1).fold(0.0, f32::max)
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConformError {
    #[error("{case}: runtime error: {err}")]
    Runtime {
        case: String,
        err: structformer_runtime::RunError,
    },
    #[error("{case}: {msg}")]
    Case { case: String, msg: String },
}

fn clouds(a: &Array<f32>) -> Vec<Vec<[f32; 3]>> {
    let (n, p) = (
        a.shape.first().copied().unwrap_or(0),
        a.shape.get(1).copied().unwrap_or(0),
    );
    (0..n)
        .map(|i| {
            (0..p)
                .map(|j| {
                    let k = (i * p + j) * 3;
                    [a.data[k], a.data[k + 1], a.data[k + 2]]
                })
                .collect()
        })
        .collect()
}

fn objects<'a>(xyz: &'a [Vec<[f32; 3]>], rgb: Option<&'a [Vec<[f32; 3]>]>) -> Vec<ObjectCloud<'a>> {
    xyz.iter()
        .enumerate()
        .map(|(i, x)| ObjectCloud {
            xyz: x,
            rgb: rgb.and_then(|r| r.get(i)).map(|r| r.as_slice()),
        })
        .collect()
}

/// Non-finite differences count as infinitely wrong (NaN must never pass a tolerance).
/// `(largest, count, mean)` absolute error.
fn max_abs(got: impl IntoIterator<Item = f32>, want: &[f32]) -> (f32, usize, f32) {
    let mut worst = 0.0f32;
    let mut sum = 0.0f64;
    let mut n = 0;
    for (g, w) in got.into_iter().zip(want) {
        let d = (g - w).abs();
        worst = if d.is_finite() {
            worst.max(d)
        } else {
            f32::INFINITY
        };
        sum += d as f64;
        n += 1;
    }
    if n != want.len() {
        worst = f32::INFINITY;
    }
    (worst, n, (sum / n.max(1) as f64) as f32)
}

fn sentence<const N: usize>(case: &str, ids: &[i64]) -> Result<[u32; N], ConformError> {
    let bad = || ConformError::Case {
        case: case.into(),
        msg: format!("sentence has {} ids, want {N} non-negative", ids.len()),
    };
    if ids.len() != N {
        return Err(bad());
    }
    let mut out = [0u32; N];
    for (o, &v) in out.iter_mut().zip(ids) {
        *o = u32::try_from(v).map_err(|_| bad())?;
    }
    Ok(out)
}

/// Runs one case. `arena` must be at least `model.arena_bytes()` long.
pub fn run_case(
    model: &Model<'_>,
    arena: &mut [u8],
    case: &CaseFile,
) -> Result<CaseReport, ConformError> {
    let name = case.name.clone();
    let rt = |err| ConformError::Runtime {
        case: name.clone(),
        err,
    };
    match &case.case {
        GoldenCase::Selection {
            xyzs,
            rgbs,
            sentence: ids,
            logits,
        } => {
            let x = clouds(xyzs);
            let c = clouds(rgbs);
            let objs = objects(&x, Some(&c));
            let s = sentence::<9>(&name, ids)?;
            let out = model.select(arena, &objs, &s).map_err(rt)?;
            let (err, n, mean) = max_abs(out.logits.iter().copied(), &logits.data);
            let differ = |(g, w): &(&f32, &f32)| (**g > 0.0) != (**w > 0.0);
            let flipped = out.logits.iter().zip(&logits.data).filter(differ).count();
            let flipped_confident = out
                .logits
                .iter()
                .zip(&logits.data)
                .filter(|p| differ(p) && p.1.abs() >= 1.0)
                .count();
            Ok(CaseReport {
                name,
                errors: vec![("logits", err, n)],
                flipped,
                mean: vec![mean],
                flipped_confident,
            })
        }
        GoldenCase::Pose {
            xyzs,
            rgbs,
            other_xyzs,
            other_rgbs,
            sentence: ids,
            dropout,
            struct_pose,
            obj_poses,
        } => {
            let (qx, ox) = (clouds(xyzs), clouds(other_xyzs));
            let qc = rgbs.as_ref().map(clouds);
            let oc = other_rgbs.as_ref().map(clouds);
            let q = objects(&qx, qc.as_deref());
            let o = objects(&ox, oc.as_deref());
            let s = sentence::<5>(&name, ids)?;
            let (mode, b) = match dropout {
                Dropout::Off => (Sampling::Deterministic, 1),
                Dropout::Sampled { seed, samples } => (Sampling::Sampled { seed: *seed }, *samples),
            };
            let mut outs = vec![PoseOutput::default(); b];
            let req = PoseRequest::new(&q, &o, &s).sampling(mode, b);
            let written = model
                .poses(arena, &req, &mut into_slice(&mut outs))
                .map_err(rt)?;
            if written != b {
                return Err(ConformError::Case {
                    case: name,
                    msg: format!("runtime wrote {written} samples, want {b}"),
                });
            }
            let st = outs.iter().flat_map(|p| p.structure.iter().copied());
            let ob = outs
                .iter()
                .flat_map(|p| p.objects.iter().flat_map(|o| o.iter().copied()));
            let (es, ns, ms) = max_abs(st, &struct_pose.data);
            let (eo, no, mo) = max_abs(ob, &obj_poses.data);
            Ok(CaseReport {
                name,
                errors: vec![("struct_pose", es, ns), ("obj_poses", eo, no)],
                flipped: 0,
                mean: vec![ms, mo],
                flipped_confident: 0,
            })
        }
    }
}
