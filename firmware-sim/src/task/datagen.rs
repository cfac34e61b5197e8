//! `gen-data`: training data for StructFormer from the simulator, in safetensors shards
//! (format: `firmware-sim/DATA.md`).
//!
//! Each scene is a [`crate::task::scene::generate_with`] scenario (object dimensions from the
//! split's [`DimBand`]: train / val draw the lower 80% of every dimension range, test the
//! upper 20%, so test objects are novel), its world built as the evaluation builds it
//! ([`crate::task::observation::world_of`]) and observed as the evaluation observes it
//! ([`crate::task::observation::observe`], same camera, noise stream and resampling). Labels are
//! the
//! Contract §5 targets that move each query object's observed cloud onto its settled goal.
//!
//! Determinism: a scene is a pure function of (seed, split, index); workers take scene
//! indices from a shared counter and the writer puts the scenes in index order, so the
//! shards are byte-identical for any `jobs`.
//!
//! Across machines: `--shard I/N` writes the I-th of N contiguous slices of the data set's
//! files (each file a pure function of its scenes) with a manifest of that slice, and
//! [`merge`] joins the N directories into exactly the directory one run writes.

use crate::rng::Rng;
use crate::sim::camera::Camera;
use crate::task::objects::{DimBand, CLASSES};
use crate::task::observation::{observation_rng, observe, world_of, SCENE_CAMERA};
use crate::task::scene::{generate_with, Attr, Cmp, Prop, Query, Scenario, StructureKind};
use crate::task::vocab::{Vocab, VOCAB_JSON};
use crate::task::TaskError;
use rapier3d::glamx::{DMat3, DQuat, DVec3, DVec4};
use rapier3d::math::Pose;
use safetensors::tensor::TensorView;
use safetensors::Dtype;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

/// Objects per scene in a shard (padded): the selection network's maximum.
pub const MAX_OBJECTS: usize = 11;
/// Query objects per scene at most (the pose generator's `max_num_objects`).
pub const MAX_QUERY: usize = 7;
/// Other objects per scene at most (the pose generator's `max_num_other_objects`).
pub const MAX_OTHER: usize = 5;
/// A scene is rejected (and the next seed tried) if an object shows fewer pixels.
pub const MIN_OBSERVED: usize = 30;
/// Attempts per scene slot before giving up.
const MAX_ATTEMPTS: u64 = 4096;

/// `reference_type` values, by index.
pub const REFERENCE_TYPES: [&str; 12] = [
    "direct_class",
    "direct_color",
    "direct_material",
    "same_class",
    "same_color",
    "same_material",
    "height_less",
    "height_greater",
    "height_equal",
    "volume_less",
    "volume_greater",
    "volume_equal",
];

/// `structure_kind` values, by index.
pub const STRUCTURE_KINDS: [&str; 4] = ["circle", "line", "tower", "dinner"];

#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
    /// Dimension band of the split's objects (test: novel objects).
    pub fn band(self) -> DimBand {
        match self {
            Split::Train | Split::Val => DimBand::Train,
            Split::Test => DimBand::Test,
        }
    }
    pub fn parse(s: &str) -> Option<Split> {
        Split::ALL.into_iter().find(|x| x.name() == s)
    }
}

/// What `gen-data` generates.
#[derive(Clone, Debug)]
pub struct GenConfig {
    /// Structures, taken round-robin over the scene index of each split.
    pub structures: Vec<StructureKind>,
    /// Total scenes over all splits.
    pub scenes: usize,
    pub seed: u64,
    pub out: PathBuf,
    pub num_pts: usize,
    pub val_frac: f64,
    pub test_frac: f64,
    pub shard_size: usize,
    pub jobs: usize,
    /// Overwrite the dataset files of an existing non-empty `out`.
    pub force: bool,
    /// Show a progress bar (stderr).
    pub progress: bool,
    /// Keep only scenes whose reference type is one of these (indices into
    /// [`REFERENCE_TYPES`]); empty keeps every type. Targeted data for a weak reference type:
    /// the others are rejected like occluded scenes, so seeds stay a function of the index.
    pub references: Vec<usize>,
    /// Write only this slice of the data set's files (`None`: all of them).
    pub shard: Option<crate::shard::Shard>,
}

/// Scenes per split, `[train, val, test]`: val and test are rounded shares of `scenes`,
/// train the rest.
pub fn split_sizes(scenes: usize, val_frac: f64, test_frac: f64) -> Result<[usize; 3], TaskError> {
    for (name, f) in [("--val-frac", val_frac), ("--test-frac", test_frac)] {
        if !(0.0..=1.0).contains(&f) {
            return Err(TaskError::Data(format!(
                "{name} must be in [0, 1], got {f}"
            )));
        }
    }
    if val_frac + test_frac > 1.0 {
        return Err(TaskError::Data(format!(
            "--val-frac + --test-frac must be at most 1, got {}",
            val_frac + test_frac
        )));
    }
    let test = ((scenes as f64 * test_frac).round() as usize).min(scenes);
    let val = ((scenes as f64 * val_frac).round() as usize).min(scenes - test);
    Ok([scenes - val - test, val, test])
}

/// Seed of attempt `attempt` for scene `index` of `split`.
pub fn scene_seed(seed: u64, split: Split, index: usize, attempt: u64) -> u64 {
    let stream = ((split as u64 + 1) << 60) ^ ((index as u64) << 12) ^ attempt;
    Rng::derive(seed ^ 0xda7a_0000_0000_0000, stream).next_u64()
}

/// Structure of scene `index` (round-robin).
pub fn scene_kind(structures: &[StructureKind], index: usize) -> StructureKind {
    structures[index % structures.len()]
}

/// `reference_type` of a query (index into [`REFERENCE_TYPES`]).
pub fn reference_type(q: &Query) -> usize {
    let attr = |a: &Attr| match a {
        Attr::Class => 0,
        Attr::Color => 1,
        Attr::Material => 2,
    };
    match q {
        Query::Direct { attr: a, .. } => attr(a),
        Query::SameAs { attr: a } => 3 + attr(a),
        Query::Compare { prop, cmp } => {
            6 + 3 * matches!(prop, Prop::Volume) as usize
                + match cmp {
                    Cmp::Less => 0,
                    Cmp::Greater => 1,
                    Cmp::Equal => 2,
                }
        }
    }
}

/// One scene's tensors, unpadded where the shard pads.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneRecord {
    pub seed: u64,
    pub kind: StructureKind,
    /// Per object: `num_pts` points and colours.
    pub xyz: Vec<Vec<[f32; 3]>>,
    pub rgb: Vec<Vec<[f32; 3]>>,
    pub is_query: Vec<bool>,
    pub centroids: Vec<[f32; 3]>,
    pub selection: [u32; 9],
    pub structure: [u32; 5],
    pub struct_pose: [f32; 12],
    /// Per object (zeros for non-query objects).
    pub obj_poses: Vec<[f32; 12]>,
    pub reference_type: usize,
    pub num_query: usize,
    /// Per object: rotational symmetry order about its z axis (0 round, 1 none, n n-fold).
    pub symmetry: Vec<u32>,
    /// Per object: its class, an index into [`CLASSES`] (the manifest's `classes`).
    pub class: Vec<usize>,
}

/// The rotation of `p` in f64 (its quaternion normalised in f64 first).
fn mat_of(p: &Pose) -> DMat3 {
    let q = DVec4::from_array(p.rotation.to_array().map(f64::from));
    DMat3::from_quat(DQuat::from_vec4(q / q.length()))
}

fn t64(p: &Pose) -> DVec3 {
    p.translation.as_dvec3()
}

/// Contract §5's 12 numbers: the translation, then the rotation row by row.
fn to12(t: DVec3, r: &DMat3) -> [f32; 12] {
    let mut o = [0f32; 12];
    for (o, v) in o.iter_mut().zip(
        t.to_array()
            .into_iter()
            .chain(r.transpose().to_cols_array()),
    ) {
        *o = v as f32;
    }
    o
}

/// Contract §5 labels of a scene: the structure frame `T_s = (Rz(rotation), (x, y, 0))`, and per
/// query object `k` (parallel to `s.query`), with `T_i` its pose when observed (`observed`),
/// `T_g` its settled goal and `c` its cloud centroid: `R_delta = R_g R_i^T`,
/// `c' = R_delta (c - o_i) + o_g`, `R_k = R_s^T R_delta`, `t_k = R_s^T (c' - t_s)`.
/// `R_g` is first made canonical modulo the object's symmetry ([`canonical_goal`]).
/// Computed in f64, stored as f32.
pub fn labels(
    s: &Scenario,
    observed: &[Pose],
    centroids: &[[f32; 3]],
) -> ([f32; 12], Vec<[f32; 12]>) {
    let st = &s.instruction.structure;
    let rs = DMat3::from_rotation_z(st.rotation as f64);
    let ts = DVec3::new(st.x as f64, st.y as f64, 0.0);
    let rst = rs.transpose();
    let poses = s
        .query
        .iter()
        .zip(&s.goals)
        .map(|(&i, g)| {
            let (ri, oi) = (mat_of(&observed[i]), t64(&observed[i]));
            let og = t64(g);
            let rg = canonical_goal(&rst, &mat_of(g), &ri, s.objects[i].symmetry);
            let c = DVec3::from_array(centroids[i].map(f64::from));
            let rd = rg * ri.transpose();
            let cg = rd * (c - oi) + og;
            let tk = rst * (cg - ts);
            to12(tk, &(rst * rd))
        })
        .collect();
    (to12(ts, &rs), poses)
}

/// The goal rotation `R_g Rz(theta)`, turned about the object's own z axis by the angle of its
/// symmetry group (any angle for a round object, a multiple of 2 pi / n for n-fold, none for
/// n = 1) that brings the label's yaw, `yaw(R_s^T R_g Rz(theta) R_i^T)`, nearest to 0. The
/// object occupies the same space either way, but without this the label of a round object
/// carries its unobservable initial yaw, and a box's is ambiguous by a half turn: noise the
/// network can only average. The canonical label is a function of what the network sees.
pub fn canonical_goal(rst: &DMat3, rg: &DMat3, ri: &DMat3, symmetry: u32) -> DMat3 {
    let label_yaw = |r: &DMat3| {
        let rk = *rst * (*r * ri.transpose());
        rk.x_axis.y.atan2(rk.x_axis.x)
    };
    match symmetry {
        1 => *rg,
        // with tilted poses one turn can leave a small yaw: a second one removes it
        0 => (0..2).fold(*rg, |r, _| r * DMat3::from_rotation_z(-label_yaw(&r))),
        n => {
            let step = std::f64::consts::TAU / n as f64;
            *rg * DMat3::from_rotation_z(-(label_yaw(rg) / step).round() * step)
        }
    }
}

/// Why a scene attempt was not kept.
#[derive(Debug)]
pub enum SceneReject {
    /// An object showed fewer than [`MIN_OBSERVED`] pixels.
    Occluded,
    /// More objects than a shard holds.
    TooMany,
    /// A reference type the run does not keep.
    Reference,
    /// An object whose class is not in [`CLASSES`] (a generator bug, not a draw to retry).
    UnknownClass(String),
}

/// Whether the scene generator can refer to a `kind` structure's objects by reference type `t`.
pub fn reference_possible(kind: StructureKind, t: usize) -> bool {
    let by_class = matches!(
        REFERENCE_TYPES.get(t),
        Some(&"direct_class") | Some(&"same_class")
    );
    !by_class || crate::task::scene::refers_by_class(kind)
}

/// Generates, observes and labels one scene from `seed` (no retry).
pub fn try_scene(
    kind: StructureKind,
    seed: u64,
    band: DimBand,
    num_pts: usize,
    vocab: &Vocab,
    references: &[usize],
) -> Result<SceneRecord, SceneReject> {
    let s = generate_with(kind, seed, vocab, false, band);
    if !references.is_empty() && !references.contains(&reference_type(&s.instruction.query)) {
        return Err(SceneReject::Reference);
    }
    let n = s.objects.len();
    if n > MAX_OBJECTS || s.query.len() > MAX_QUERY || n - s.query.len() > MAX_OTHER {
        return Err(SceneReject::TooMany);
    }
    let w = world_of(&s);
    let cam = Camera::scene(SCENE_CAMERA.0, SCENE_CAMERA.1);
    let obs = observe(
        &w,
        &s,
        &cam,
        num_pts,
        vocab,
        &mut observation_rng(kind, seed),
    );
    if obs.clouds.iter().any(|c| c.observed < MIN_OBSERVED) {
        return Err(SceneReject::Occluded);
    }
    let observed: Vec<Pose> = (0..n).map(|i| w.object_pose(i)).collect();
    let centroids: Vec<[f32; 3]> = obs
        .clouds
        .iter()
        .map(|c| structformer_runtime::layers::pct::center(&c.xyz))
        .collect();
    let (struct_pose, qposes) = labels(&s, &observed, &centroids);
    let mut obj_poses = vec![[0f32; 12]; n];
    for (&i, p) in s.query.iter().zip(qposes) {
        obj_poses[i] = p;
    }
    Ok(SceneRecord {
        seed,
        kind,
        is_query: (0..n).map(|i| s.query.contains(&i)).collect(),
        xyz: obs.clouds.iter().map(|c| c.xyz.clone()).collect(),
        rgb: obs.clouds.iter().map(|c| c.rgb.clone()).collect(),
        centroids,
        selection: obs.selection_tokens,
        structure: obs.structure_tokens,
        struct_pose,
        obj_poses,
        reference_type: reference_type(&s.instruction.query),
        num_query: s.query.len(),
        symmetry: s.objects.iter().map(|o| o.symmetry).collect(),
        class: s
            .objects
            .iter()
            .map(|o| {
                CLASSES
                    .iter()
                    .position(|c| *c == o.class)
                    .ok_or_else(|| SceneReject::UnknownClass(o.class.clone()))
            })
            .collect::<Result<_, _>>()?,
    })
}

/// Scene `index` of `split`: the first attempt seed that gives a kept scene, and the number
/// of rejected attempts before it.
pub fn make_scene(
    cfg: &GenConfig,
    split: Split,
    index: usize,
    vocab: &Vocab,
) -> Result<(SceneRecord, usize), TaskError> {
    let kind = scene_kind(&cfg.structures, index);
    for attempt in 0..MAX_ATTEMPTS {
        let seed = scene_seed(cfg.seed, split, index, attempt);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            try_scene(
                kind,
                seed,
                split.band(),
                cfg.num_pts,
                vocab,
                &cfg.references,
            )
        }));
        match r {
            Ok(Ok(rec)) => return Ok((rec, attempt as usize)),
            Ok(Err(SceneReject::UnknownClass(c))) => {
                return Err(TaskError::Scene(format!(
                "{} scene {index} ({}, seed {seed}): object class {c:?} is not in the class list",
                split.name(),
                kind.name()
            )))
            }
            Ok(Err(_)) => continue,
            Err(e) => {
                let msg = e
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                return Err(TaskError::Scene(format!(
                    "{} scene {index} ({}, seed {seed}): generation failed: {msg}",
                    split.name(),
                    kind.name()
                )));
            }
        }
    }
    Err(TaskError::Scene(format!(
        "{} scene {index} ({}): no kept scene (objects visible, a kept \
        reference type) in {MAX_ATTEMPTS} seeds",
        split.name(),
        kind.name()
    )))
}

fn bytes_f32<'a>(it: impl Iterator<Item = &'a f32>) -> Vec<u8> {
    it.flat_map(|v| v.to_le_bytes()).collect()
}

fn bytes_i64(it: impl Iterator<Item = i64>) -> Vec<u8> {
    it.flat_map(|v| v.to_le_bytes()).collect()
}

/// The safetensors bytes of a shard (padded to [`MAX_OBJECTS`], `num_pts` points).
pub fn shard_bytes(recs: &[SceneRecord], num_pts: usize) -> Result<Vec<u8>, TaskError> {
    let s = recs.len();
    let (m, p) = (MAX_OBJECTS, num_pts);
    static ZERO3: [f32; 3] = [0.0; 3];
    static ZERO12: [f32; 12] = [0.0; 12];
    let pad_pts = |v: &Vec<Vec<[f32; 3]>>, k: usize| -> Vec<[f32; 3]> {
        v.get(k).cloned().unwrap_or_else(|| vec![ZERO3; p])
    };
    let mut xyz = Vec::with_capacity(s * m * p * 12);
    let mut rgb = Vec::with_capacity(s * m * p * 12);
    for r in recs {
        for k in 0..m {
            let (a, b) = (pad_pts(&r.xyz, k), pad_pts(&r.rgb, k));
            if a.len() != p || b.len() != p {
                return Err(TaskError::Data(format!(
                    "scene {}: object {k} has {} points, expected {p}",
                    r.seed,
                    a.len()
                )));
            }
            xyz.extend(bytes_f32(a.iter().flatten()));
            rgb.extend(bytes_f32(b.iter().flatten()));
        }
    }
    let num_objects = bytes_i64(recs.iter().map(|r| r.xyz.len() as i64));
    let is_query = bytes_i64(
        recs.iter()
            .flat_map(|r| (0..m).map(|k| r.is_query.get(k).map_or(-1, |&q| q as i64))),
    );
    let centroids = bytes_f32(
        recs.iter()
            .flat_map(|r| (0..m).flat_map(move |k| r.centroids.get(k).unwrap_or(&ZERO3).iter())),
    );
    let sel = bytes_i64(
        recs.iter()
            .flat_map(|r| r.selection.iter().map(|&t| t as i64)),
    );
    let stru = bytes_i64(
        recs.iter()
            .flat_map(|r| r.structure.iter().map(|&t| t as i64)),
    );
    let struct_pose = bytes_f32(recs.iter().flat_map(|r| r.struct_pose.iter()));
    let obj_poses = bytes_f32(
        recs.iter()
            .flat_map(|r| (0..m).flat_map(move |k| r.obj_poses.get(k).unwrap_or(&ZERO12).iter())),
    );
    let kind = bytes_i64(recs.iter().map(|r| r.kind as i64));
    let reft = bytes_i64(recs.iter().map(|r| r.reference_type as i64));
    let seed = bytes_i64(recs.iter().map(|r| r.seed as i64));
    let nq = bytes_i64(recs.iter().map(|r| r.num_query as i64));
    let sym = bytes_i64(
        recs.iter()
            .flat_map(|r| (0..m).map(|k| r.symmetry.get(k).map_or(-1, |&n| n as i64))),
    );
    let class = bytes_i64(
        recs.iter()
            .flat_map(|r| (0..m).map(|k| r.class.get(k).map_or(-1, |&c| c as i64))),
    );
    let tensors: Vec<(&str, Dtype, Vec<usize>, &[u8])> = vec![
        ("xyzs", Dtype::F32, vec![s, m, p, 3], &xyz),
        ("rgbs", Dtype::F32, vec![s, m, p, 3], &rgb),
        ("num_objects", Dtype::I64, vec![s], &num_objects),
        ("is_query", Dtype::I64, vec![s, m], &is_query),
        ("centroids", Dtype::F32, vec![s, m, 3], &centroids),
        ("selection_sentence", Dtype::I64, vec![s, 9], &sel),
        ("structure_sentence", Dtype::I64, vec![s, 5], &stru),
        ("struct_pose", Dtype::F32, vec![s, 12], &struct_pose),
        ("obj_poses", Dtype::F32, vec![s, m, 12], &obj_poses),
        ("structure_kind", Dtype::I64, vec![s], &kind),
        ("reference_type", Dtype::I64, vec![s], &reft),
        ("seed", Dtype::I64, vec![s], &seed),
        ("num_query", Dtype::I64, vec![s], &nq),
        ("symmetry", Dtype::I64, vec![s, m], &sym),
        ("class", Dtype::I64, vec![s, m], &class),
    ];
    let views = tensors
        .into_iter()
        .map(|(n, d, sh, b)| {
            TensorView::new(d, sh, b)
                .map(|v| (n, v))
                .map_err(|e| TaskError::Data(format!("tensor {n}: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    // no metadata map: safetensors would write it in hash order (not reproducible)
    safetensors::serialize(views, None).map_err(|e| TaskError::Data(format!("safetensors: {e}")))
}

/// Format tag (manifest `format`).
pub const FORMAT: &str = "firmware-sim gen-data v4";

#[derive(Serialize, Clone, Debug, Default, PartialEq)]
pub struct SplitSummary {
    pub scenes: usize,
    pub shards: usize,
    /// Shard files, relative to the dataset directory.
    pub files: Vec<String>,
    /// Scene attempts rejected because an object showed fewer than `min_observed_pixels`.
    pub rejects: usize,
    /// Dimension band of the objects: `train` (lower 80% of each range) or `test` (upper 20%).
    pub dim_band: &'static str,
    /// Scenes per structure.
    pub per_structure: BTreeMap<&'static str, usize>,
}

#[derive(Serialize, Clone, Debug)]
pub struct Manifest {
    pub format: &'static str,
    pub num_pts: usize,
    pub max_objects: usize,
    pub max_query: usize,
    pub max_other: usize,
    pub vocab: &'static str,
    pub explicit_comparators: bool,
    pub splits: BTreeMap<&'static str, SplitSummary>,
    pub structures: Vec<&'static str>,
    pub structure_kinds: [&'static str; 4],
    pub seed: u64,
    pub reference_types: [&'static str; 12],
    /// The shards' `class` values index this list.
    pub classes: &'static [&'static str],
    /// The reference types kept (`--reference`); absent when all are.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub references: Vec<&'static str>,
    pub shard_size: usize,
    pub camera: [usize; 2],
    pub min_observed_pixels: usize,
    pub train_fraction_of_dimension_ranges: f64,
    /// A `--shard` run's slice of the data set (absent from a whole one; [`merge`] drops it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shard: Option<ShardRecord>,
}

/// Which slice of a data set a `--shard` run wrote.
#[derive(Serialize, Clone, Debug, PartialEq)]
pub struct ShardRecord {
    pub index: usize,
    pub count: usize,
    /// Scenes per split of the whole data set, `[train, val, test]`.
    pub scenes_in_data_set: [usize; 3],
}

/// What a run did.
#[derive(Clone, Debug)]
pub struct GenSummary {
    pub manifest: Manifest,
    pub seconds: f64,
    pub bytes: u64,
}

fn prepare_out(out: &Path, force: bool) -> Result<(), TaskError> {
    if out.exists() {
        if !out.is_dir() {
            return Err(TaskError::Data(format!(
                "{} exists and is not a directory",
                out.display()
            )));
        }
        let non_empty = std::fs::read_dir(out)
            .map_err(|e| TaskError::io(format!("cannot read {}", out.display()), e))?
            .next()
            .is_some();
        if non_empty {
            if !force {
                return Err(TaskError::Data(format!(
                    "{} exists and is not empty (pass --force to overwrite its dataset)",
                    out.display()
                )));
            }
            for sp in Split::ALL {
                let d = out.join(sp.name());
                if d.exists() {
                    std::fs::remove_dir_all(&d)
                        .map_err(|e| TaskError::io(format!("cannot remove {}", d.display()), e))?;
                }
            }
            for f in ["manifest.json", "type_vocabs.json"] {
                let p = out.join(f);
                if p.exists() {
                    std::fs::remove_file(&p)
                        .map_err(|e| TaskError::io(format!("cannot remove {}", p.display()), e))?;
                }
            }
        }
    }
    for sp in Split::ALL {
        let d = out.join(sp.name());
        std::fs::create_dir_all(&d)
            .map_err(|e| TaskError::io(format!("cannot create {}", d.display()), e))?;
    }
    Ok(())
}

/// Runs `gen-data`.
pub fn run(cfg: &GenConfig, vocab: &Vocab) -> Result<GenSummary, TaskError> {
    if cfg.structures.is_empty() {
        return Err(TaskError::Data("no structure given".into()));
    }
    if cfg.num_pts == 0 || cfg.shard_size == 0 || cfg.jobs == 0 {
        return Err(TaskError::Data(
            "--num-pts, --shard-size and --jobs must be positive".into(),
        ));
    }
    if let Some(&bad) = cfg.references.iter().find(|&&t| t >= REFERENCE_TYPES.len()) {
        return Err(TaskError::Data(format!(
            "reference type index {bad} out of range"
        )));
    }
    if !cfg.references.is_empty() {
        for &k in &cfg.structures {
            if !cfg.references.iter().any(|&t| reference_possible(k, t)) {
                let kept: Vec<&str> = cfg.references.iter().map(|&t| REFERENCE_TYPES[t]).collect();
                return Err(TaskError::Data(format!(
                    "no {} scene refers to its objects by {} \
                    (towers and table settings never refer by class)",
                    k.name(),
                    kept.join(" or ")
                )));
            }
        }
    }
    let sizes = split_sizes(cfg.scenes, cfg.val_frac, cfg.test_frac)?;
    prepare_out(&cfg.out, cfg.force)?;
    let t0 = std::time::Instant::now();
    // the data set's files in order, as (split, first scene, end); a shard writes a slice
    let size = cfg.shard_size;
    let files: Vec<(Split, usize, usize)> = Split::ALL
        .iter()
        .zip(sizes)
        .flat_map(|(&sp, n)| {
            (0..n.div_ceil(size)).map(move |j| (sp, j * size, ((j + 1) * size).min(n)))
        })
        .collect();
    let chosen = cfg.shard.map_or(0..files.len(), |s| s.range(files.len()));
    let items: Vec<(Split, usize)> = files[chosen]
        .iter()
        .flat_map(|&(sp, a, b)| (a..b).map(move |i| (sp, i)))
        .collect();
    let bar = if cfg.progress {
        indicatif::ProgressBar::new(items.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} scenes, {per_sec}, {msg} [{elapsed_precise} < {eta_precise}]",
        )
        .expect("progress template"),
    );
    let mut splits: BTreeMap<&'static str, SplitSummary> = Split::ALL
        .iter()
        .zip(sizes)
        .map(|(sp, _)| {
            let scenes = items.iter().filter(|(s, _)| s == sp).count();
            (
                sp.name(),
                SplitSummary {
                    scenes,
                    dim_band: if sp.band() == DimBand::Test {
                        "test"
                    } else {
                        "train"
                    },
                    ..Default::default()
                },
            )
        })
        .collect();
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let mut bytes = 0u64;
    let mut result: Result<(), TaskError> = Ok(());
    std::thread::scope(|scope| {
        let (tx, rx) = mpsc::channel::<(usize, Result<(SceneRecord, usize), TaskError>)>();
        for _ in 0..cfg.jobs.min(items.len().max(1)) {
            let tx = tx.clone();
            let (items, next, stop) = (&items, &next, &stop);
            scope.spawn(move || loop {
                if stop.load(Ordering::Relaxed) {
                    break;
                }
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(sp, i)) = items.get(k) else { break };
                let r = make_scene(cfg, sp, i, vocab);
                if tx.send((k, r)).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        // write in index order: results wait in `pending` until their turn
        let mut pending: BTreeMap<usize, (SceneRecord, usize)> = BTreeMap::new();
        let mut shard: Vec<SceneRecord> = Vec::new();
        let mut written = 0usize;
        let mut rejects = 0usize;
        for (k, r) in rx {
            match r {
                Ok(x) => {
                    pending.insert(k, x);
                }
                Err(e) => {
                    stop.store(true, Ordering::Relaxed);
                    result = Err(e);
                    break;
                }
            }
            while let Some((rec, rej)) = pending.remove(&written) {
                let (sp, i) = items[written];
                let summ = splits.get_mut(sp.name()).expect("split");
                summ.rejects += rej;
                *summ.per_structure.entry(rec.kind.name()).or_default() += 1;
                rejects += rej;
                shard.push(rec);
                written += 1;
                // a file ends every `shard_size` scenes of its split, and with the split
                let end_of_file = (i + 1) % cfg.shard_size == 0 || i + 1 == sizes[sp as usize];
                if end_of_file {
                    let name = format!("{}/shard_{:05}.safetensors", sp.name(), i / cfg.shard_size);
                    let data = match shard_bytes(&shard, cfg.num_pts) {
                        Ok(d) => d,
                        Err(e) => {
                            result = Err(e);
                            break;
                        }
                    };
                    let path = cfg.out.join(&name);
                    if let Err(e) = std::fs::write(&path, &data) {
                        result = Err(TaskError::io(format!("cannot write {}", path.display()), e));
                        break;
                    }
                    bytes += data.len() as u64;
                    summ.files.push(name);
                    summ.shards += 1;
                    shard.clear();
                }
                bar.inc(1);
                bar.set_message(format!("{rejects} rejects"));
            }
            if result.is_err() {
                stop.store(true, Ordering::Relaxed);
                break;
            }
        }
    });
    bar.finish();
    result?;
    let manifest = Manifest {
        format: FORMAT,
        num_pts: cfg.num_pts,
        max_objects: MAX_OBJECTS,
        max_query: MAX_QUERY,
        max_other: MAX_OTHER,
        vocab: "type_vocabs.json",
        explicit_comparators: true,
        splits,
        structures: cfg.structures.iter().map(|k| k.name()).collect(),
        structure_kinds: STRUCTURE_KINDS,
        seed: cfg.seed,
        reference_types: REFERENCE_TYPES,
        classes: &CLASSES,
        references: cfg.references.iter().map(|&i| REFERENCE_TYPES[i]).collect(),
        shard_size: cfg.shard_size,
        camera: [SCENE_CAMERA.0, SCENE_CAMERA.1],
        min_observed_pixels: MIN_OBSERVED,
        train_fraction_of_dimension_ranges: crate::task::objects::TRAIN_FRACTION,
        shard: cfg.shard.map(|s| ShardRecord {
            index: s.index,
            count: s.count,
            scenes_in_data_set: sizes,
        }),
    };
    let mpath = cfg.out.join("manifest.json");
    let mut mjson = serde_json::to_string_pretty(&manifest)
        .map_err(|e| TaskError::Data(format!("manifest: {e}")))?;
    mjson.push('\n');
    std::fs::write(&mpath, mjson)
        .map_err(|e| TaskError::io(format!("cannot write {}", mpath.display()), e))?;
    let vpath = cfg.out.join("type_vocabs.json");
    std::fs::write(&vpath, VOCAB_JSON)
        .map_err(|e| TaskError::io(format!("cannot write {}", vpath.display()), e))?;
    Ok(GenSummary {
        manifest,
        seconds: t0.elapsed().as_secs_f64(),
        bytes,
    })
}

/// Joins the directories of a data set's `--shard` runs (every shard `0/N .. N-1/N`, any
/// order) into `out`: their files copied, the manifest's per-split figures summed and its file
/// lists concatenated in shard order, which gives exactly the directory one run writes.
/// Returns the merged manifest.
pub fn merge(inputs: &[PathBuf], out: &Path, force: bool) -> Result<serde_json::Value, TaskError> {
    use serde_json::Value;
    let mut parts: Vec<(u64, PathBuf, Value)> = Vec::new();
    for dir in inputs {
        let path = dir.join("manifest.json");
        let text = std::fs::read_to_string(&path)
            .map_err(|e| TaskError::io(path.display().to_string(), e))?;
        let m: Value = serde_json::from_str(&text)
            .map_err(|e| TaskError::Data(format!("{}: not JSON: {e}", path.display())))?;
        let i = m["shard"]["index"].as_u64().ok_or_else(|| {
            TaskError::Data(format!(
                "{}: not a shard's manifest (written without --shard?)",
                path.display()
            ))
        })?;
        parts.push((i, dir.clone(), m));
    }
    parts.sort_by_key(|p| p.0);
    let first = parts
        .first()
        .map(|p| p.2.clone())
        .ok_or_else(|| TaskError::Data("nothing to merge".into()))?;
    let n = first["shard"]["count"].as_u64().unwrap_or(0);
    let have: Vec<u64> = parts.iter().map(|p| p.0).collect();
    if have != (0..n).collect::<Vec<_>>() {
        return Err(TaskError::Data(format!(
            "shards {have:?} given; a data set split {n} ways needs each of 0..{n} once"
        )));
    }
    // everything but the slice's own figures must agree: the same data set
    let settings = |m: &Value| {
        let mut m = m.clone();
        if let Some(o) = m.as_object_mut() {
            o.remove("splits");
            if let Some(s) = o.get_mut("shard").and_then(Value::as_object_mut) {
                s.remove("index");
            }
        }
        m
    };
    if let Some((i, dir, _)) = parts.iter().find(|p| settings(&p.2) != settings(&first)) {
        return Err(TaskError::Data(format!(
            "{}: shard {i} is of another data set (seed, sizes or settings differ)",
            dir.display()
        )));
    }
    if parts
        .iter()
        .any(|(_, d, _)| d.canonicalize().ok() == out.canonicalize().ok())
    {
        return Err(TaskError::Data(format!(
            "{}: the output cannot be one of the shards",
            out.display()
        )));
    }
    prepare_out(out, force)?;
    let mut merged = first.clone();
    for (k, sp) in Split::ALL.iter().enumerate() {
        let name = sp.name();
        let (mut scenes, mut shards, mut rejects) = (0u64, 0u64, 0u64);
        let mut files: Vec<Value> = Vec::new();
        let mut per: BTreeMap<String, u64> = BTreeMap::new();
        for (_, dir, m) in &parts {
            let s = &m["splits"][name];
            scenes += s["scenes"].as_u64().unwrap_or(0);
            shards += s["shards"].as_u64().unwrap_or(0);
            rejects += s["rejects"].as_u64().unwrap_or(0);
            for (kind, c) in s["per_structure"].as_object().into_iter().flatten() {
                *per.entry(kind.clone()).or_default() += c.as_u64().unwrap_or(0);
            }
            for f in s["files"].as_array().into_iter().flatten() {
                let rel = f
                    .as_str()
                    .ok_or_else(|| TaskError::Data("a file name that is not a string".into()))?;
                std::fs::copy(dir.join(rel), out.join(rel))
                    .map_err(|e| TaskError::io(dir.join(rel).display().to_string(), e))?;
                files.push(f.clone());
            }
        }
        let want = first["shard"]["scenes_in_data_set"][k]
            .as_u64()
            .unwrap_or(0);
        if scenes != want {
            return Err(TaskError::Data(format!(
                "{name}: {scenes} scenes in the shards; the data set has {want}"
            )));
        }
        let s = &mut merged["splits"][name];
        s["scenes"] = scenes.into();
        s["shards"] = shards.into();
        s["files"] = Value::Array(files);
        s["rejects"] = rejects.into();
        s["per_structure"] = Value::Object(per.into_iter().map(|(k, v)| (k, v.into())).collect());
    }
    if let Some(o) = merged.as_object_mut() {
        o.remove("shard");
    }
    let mut text = serde_json::to_string_pretty(&merged)
        .map_err(|e| TaskError::Data(format!("manifest: {e}")))?;
    text.push('\n');
    let mpath = out.join("manifest.json");
    std::fs::write(&mpath, text)
        .map_err(|e| TaskError::io(format!("cannot write {}", mpath.display()), e))?;
    let vpath = out.join("type_vocabs.json");
    std::fs::write(&vpath, VOCAB_JSON)
        .map_err(|e| TaskError::io(format!("cannot write {}", vpath.display()), e))?;
    Ok(merged)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_sizes_and_bad_fractions() {
        assert_eq!(split_sizes(400, 0.1, 0.1).unwrap(), [320, 40, 40]);
        assert_eq!(split_sizes(5, 0.1, 0.1).unwrap(), [3, 1, 1]);
        assert_eq!(split_sizes(1, 0.5, 0.5).unwrap(), [0, 0, 1]);
        assert_eq!(split_sizes(10, 0.0, 0.0).unwrap(), [10, 0, 0]);
        assert!(split_sizes(10, -0.1, 0.1).is_err());
        assert!(split_sizes(10, 0.6, 0.6).is_err());
        assert!(split_sizes(10, f64::NAN, 0.1).is_err());
    }

    #[test]
    fn reference_types_cover_the_table() {
        use Query::*;
        assert_eq!(
            reference_type(&Direct {
                attr: Attr::Material,
                value: "glass".into()
            }),
            2
        );
        assert_eq!(reference_type(&SameAs { attr: Attr::Class }), 3);
        assert_eq!(
            reference_type(&Compare {
                prop: Prop::Height,
                cmp: Cmp::Equal
            }),
            8
        );
        assert_eq!(
            reference_type(&Compare {
                prop: Prop::Volume,
                cmp: Cmp::Less
            }),
            9
        );
        assert_eq!(
            reference_type(&Compare {
                prop: Prop::Volume,
                cmp: Cmp::Equal
            }),
            11
        );
    }

    #[test]
    fn pose_to12_inverts_pose_from12() {
        use crate::sim::world::{pose_from12, pose_to12};
        let p = Pose::from_parts(
            rapier3d::math::Vector::new(0.3, -0.1, 0.05),
            rapier3d::math::Rotation::from_euler(rapier3d::glamx::EulerRot::XYZ, 0.1, -0.2, 1.3),
        );
        let q = pose_from12(&pose_to12(&p));
        assert!(
            (q.translation - p.translation).length() < 1e-7
                && q.rotation.angle_between(p.rotation) < 1e-4
        );
        // row-major: R01 is the x component of the y axis
        let m = rapier3d::glamx::Mat3::from_quat(p.rotation);
        assert_eq!(pose_to12(&p)[4], m.y_axis.x);
        // and the f64 label matrix agrees with glam's
        let r = mat_of(&p);
        let v = pose_to12(&p);
        for i in 0..3 {
            for j in 0..3 {
                assert!((r.row(i)[j] as f32 - v[3 + 3 * i + j]).abs() < 1e-6);
            }
        }
    }
}
