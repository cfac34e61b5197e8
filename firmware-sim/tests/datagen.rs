//! `gen-data`: reproducibility across worker counts, label consistency (the contract §5 labels move
//! each query object onto its goal), the novel-object dimension bands, selection labels.
//! One small dataset (10 scenes over all structures and splits, 2-scene shards) is generated
//! twice, with 1 and with 2 workers, and shared by the tests.

use firmware_sim::firmware::planner::move_from_structformer;
use firmware_sim::sim::body::{ObjectSpec, Shape};
use firmware_sim::sim::camera::Camera;
use firmware_sim::sim::world::{pose_from12, yaw_of};
use firmware_sim::task::datagen::{
    run, scene_kind, GenConfig, Split, MAX_OBJECTS, REFERENCE_TYPES,
};
use firmware_sim::task::objects::{DimBand, CLASSES};
use firmware_sim::task::observation::{observation_rng, observe, world_of, SCENE_CAMERA};
use firmware_sim::task::scene::{generate_with, matches_query, Scenario, StructureKind};
use firmware_sim::task::vocab::Vocab;
use rapier3d::math::{Pose, Vector};
use safetensors::SafeTensors;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const NUM_PTS: usize = 64;

fn config(out: PathBuf, jobs: usize) -> GenConfig {
    GenConfig {
        structures: StructureKind::ALL.to_vec(),
        scenes: 10,
        seed: 11,
        out,
        num_pts: NUM_PTS,
        val_frac: 0.2,
        test_frac: 0.3,
        shard_size: 2,
        jobs,
        force: true,
        progress: false,
        references: Vec::new(),
        shard: None,
    }
}

/// The dataset written with 1 worker and with 2.
fn datasets() -> &'static (PathBuf, PathBuf) {
    static D: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    D.get_or_init(|| {
        let v = Vocab::project();
        let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
        let (a, b) = (tmp.join("datagen_jobs1"), tmp.join("datagen_jobs2"));
        let sa = run(&config(a.clone(), 1), &v).expect("gen-data, 1 job");
        let sb = run(&config(b.clone(), 2), &v).expect("gen-data, 2 jobs");
        eprintln!(
            "gen-data: 10 scenes in {:.2} s (1 job), {:.2} s (2 jobs), {} bytes",
            sa.seconds, sb.seconds, sb.bytes
        );
        (a, b)
    })
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v = Vec::new();
    for sp in ["train", "val", "test"] {
        let mut f: Vec<PathBuf> = std::fs::read_dir(dir.join(sp))
            .expect("split dir")
            .map(|e| e.expect("entry").path())
            .collect();
        f.sort();
        v.extend(f);
    }
    v
}

#[test]
fn three_slices_merged_are_the_whole_data_set() {
    let (a, _) = datasets();
    let v = Vocab::project();
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
    let dirs: Vec<PathBuf> = (0..3)
        .map(|i| tmp.join(format!("datagen_slice{i}")))
        .collect();
    for (i, d) in dirs.iter().enumerate() {
        run(
            &GenConfig {
                shard: Some(firmware_sim::shard::Shard { index: i, count: 3 }),
                ..config(d.clone(), 2)
            },
            &v,
        )
        .expect("gen-data --shard");
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("manifest.json")).unwrap())
                .unwrap();
        assert_eq!(m["shard"]["index"], i);
    }
    let merged = tmp.join("datagen_merged");
    let mut reversed = dirs.clone();
    reversed.reverse();
    firmware_sim::task::datagen::merge(&reversed, &merged, true).expect("merge");
    let (fa, fm) = (files(a), files(&merged));
    assert_eq!(
        fa.iter()
            .map(|p| p.strip_prefix(a).unwrap())
            .collect::<Vec<_>>(),
        fm.iter()
            .map(|p| p.strip_prefix(&merged).unwrap())
            .collect::<Vec<_>>()
    );
    for (x, y) in fa.iter().zip(&fm) {
        assert_eq!(
            std::fs::read(x).unwrap(),
            std::fs::read(y).unwrap(),
            "{} differs",
            y.display()
        );
    }
    for f in ["manifest.json", "type_vocabs.json"] {
        assert_eq!(
            std::fs::read_to_string(a.join(f)).unwrap(),
            std::fs::read_to_string(merged.join(f)).unwrap(),
            "{f} differs"
        );
    }
    let e = firmware_sim::task::datagen::merge(&dirs[..2], &tmp.join("datagen_merged_bad"), true)
        .unwrap_err()
        .to_string();
    assert!(e.contains("needs each of 0..3"), "{e}");
}

#[test]
fn shards_do_not_depend_on_the_number_of_workers() {
    let (a, b) = datasets();
    let (fa, fb) = (files(a), files(b));
    // 5 train scenes in 3 shards (the last one short), 2 val, 3 test in 2
    let names: Vec<String> = fa
        .iter()
        .map(|p| p.strip_prefix(a).unwrap().display().to_string())
        .collect();
    assert_eq!(
        names,
        [
            "train/shard_00000.safetensors",
            "train/shard_00001.safetensors",
            "train/shard_00002.safetensors",
            "val/shard_00000.safetensors",
            "test/shard_00000.safetensors",
            "test/shard_00001.safetensors"
        ]
    );
    assert_eq!(fa.len(), fb.len());
    for (x, y) in fa.iter().zip(&fb) {
        assert_eq!(
            std::fs::read(x).unwrap(),
            std::fs::read(y).unwrap(),
            "{} differs",
            x.display()
        );
    }
    assert_eq!(
        std::fs::read(a.join("manifest.json")).unwrap(),
        std::fs::read(b.join("manifest.json")).unwrap()
    );
    assert_eq!(
        std::fs::read_to_string(a.join("type_vocabs.json")).unwrap(),
        firmware_sim::task::vocab::VOCAB_JSON
    );
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["splits"]["train"]["scenes"], 5);
    assert_eq!(m["splits"]["test"]["shards"], 2);
    assert_eq!(m["num_pts"], NUM_PTS);
    assert_eq!(m["max_objects"], 11);
    assert_eq!(m["reference_types"][7], "height_greater");
    // the shards' `class` values index this list (checked per object in `pose_labels_...`)
    assert_eq!(
        m["classes"].as_array().map(|c| c.len()),
        Some(CLASSES.len())
    );
    assert!(CLASSES
        .iter()
        .enumerate()
        .all(|(i, c)| m["classes"][i] == *c));
    // a non-empty directory is refused without --force
    let e = run(
        &GenConfig {
            force: false,
            ..config(a.clone(), 1)
        },
        &Vocab::project(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--force"), "{e}");
}

/// One scene of a shard, decoded.
struct Scene {
    split: Split,
    index: usize,
    seed: u64,
    kind: i64,
    n: usize,
    xyz: Vec<[f32; 3]>,
    is_query: Vec<i64>,
    centroids: Vec<[f32; 3]>,
    selection: Vec<i64>,
    structure: Vec<i64>,
    struct_pose: [f32; 12],
    obj_poses: Vec<[f32; 12]>,
    reference_type: i64,
    num_query: i64,
    symmetry: Vec<i64>,
    class: Vec<i64>,
}

impl Scene {
    fn cloud(&self, k: usize) -> &[[f32; 3]] {
        &self.xyz[k * NUM_PTS..(k + 1) * NUM_PTS]
    }
}

fn f32s(t: &SafeTensors, name: &str) -> Vec<f32> {
    let v = t.tensor(name).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(v.dtype(), safetensors::Dtype::F32, "{name}");
    v.data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

fn i64s(t: &SafeTensors, name: &str) -> Vec<i64> {
    let v = t.tensor(name).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(v.dtype(), safetensors::Dtype::I64, "{name}");
    v.data()
        .chunks_exact(8)
        .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

fn scenes() -> Vec<Scene> {
    let (a, _) = datasets();
    let mut out = Vec::new();
    for split in [Split::Train, Split::Val, Split::Test] {
        let mut index = 0;
        for f in files(a)
            .iter()
            .filter(|p| p.parent().unwrap().ends_with(split.name()))
        {
            let bytes = std::fs::read(f).unwrap();
            let t = SafeTensors::deserialize(&bytes).unwrap();
            let s = t.tensor("seed").unwrap().shape()[0];
            assert_eq!(
                t.tensor("xyzs").unwrap().shape(),
                [s, MAX_OBJECTS, NUM_PTS, 3]
            );
            assert_eq!(t.tensor("obj_poses").unwrap().shape(), [s, MAX_OBJECTS, 12]);
            assert_eq!(t.tensor("selection_sentence").unwrap().shape(), [s, 9]);
            let (xyz, cen, sp, op) = (
                f32s(&t, "xyzs"),
                f32s(&t, "centroids"),
                f32s(&t, "struct_pose"),
                f32s(&t, "obj_poses"),
            );
            let (nobj, isq, sel, st) = (
                i64s(&t, "num_objects"),
                i64s(&t, "is_query"),
                i64s(&t, "selection_sentence"),
                i64s(&t, "structure_sentence"),
            );
            let (kind, rt, seed, nq) = (
                i64s(&t, "structure_kind"),
                i64s(&t, "reference_type"),
                i64s(&t, "seed"),
                i64s(&t, "num_query"),
            );
            let rgb = f32s(&t, "rgbs");
            let sym = i64s(&t, "symmetry");
            let class = i64s(&t, "class");
            assert!(rgb.iter().all(|c| (0.0..=1.0).contains(c)));
            let m = MAX_OBJECTS;
            for j in 0..s {
                let n = nobj[j] as usize;
                let x3 = |v: &[f32]| {
                    v.chunks_exact(3)
                        .map(|c| [c[0], c[1], c[2]])
                        .collect::<Vec<_>>()
                };
                let x12 = |v: &[f32]| {
                    v.chunks_exact(12)
                        .map(|c| <[f32; 12]>::try_from(c).unwrap())
                        .collect::<Vec<_>>()
                };
                let pts = x3(&xyz[j * m * NUM_PTS * 3..(j + 1) * m * NUM_PTS * 3]);
                // padding is zeros (points and colours) and -1 in is_query
                assert!(pts[n * NUM_PTS..].iter().all(|p| *p == [0.0; 3]));
                assert!(rgb[(j * m + n) * NUM_PTS * 3..(j + 1) * m * NUM_PTS * 3]
                    .iter()
                    .all(|&c| c == 0.0));
                assert!(isq[j * m + n..(j + 1) * m].iter().all(|&q| q == -1));
                assert!(sym[j * m + n..(j + 1) * m].iter().all(|&q| q == -1));
                assert!(class[j * m + n..(j + 1) * m].iter().all(|&q| q == -1));
                out.push(Scene {
                    split,
                    index,
                    seed: seed[j] as u64,
                    kind: kind[j],
                    n,
                    xyz: pts,
                    is_query: isq[j * m..j * m + n].to_vec(),
                    centroids: x3(&cen[j * m * 3..(j + 1) * m * 3]),
                    selection: sel[j * 9..(j + 1) * 9].to_vec(),
                    structure: st[j * 5..(j + 1) * 5].to_vec(),
                    struct_pose: sp[j * 12..(j + 1) * 12].try_into().unwrap(),
                    obj_poses: x12(&op[j * m * 12..(j + 1) * m * 12]),
                    reference_type: rt[j],
                    num_query: nq[j],
                    symmetry: sym[j * m..j * m + n].to_vec(),
                    class: class[j * m..j * m + n].to_vec(),
                });
                index += 1;
            }
        }
    }
    assert_eq!(out.len(), 10);
    out
}

/// The scenario a shard scene was generated from, its world poses when observed, and a
/// check that the shard holds exactly that scene's observation.
fn regenerate(sc: &Scene, v: &Vocab) -> (Scenario, Vec<Pose>) {
    let kind = StructureKind::ALL[sc.kind as usize];
    assert_eq!(kind, scene_kind(&StructureKind::ALL, sc.index));
    let s = generate_with(kind, sc.seed, v, false, sc.split.band());
    let w = world_of(&s);
    let obs = observe(
        &w,
        &s,
        &Camera::scene(SCENE_CAMERA.0, SCENE_CAMERA.1),
        NUM_PTS,
        v,
        &mut observation_rng(kind, sc.seed),
    );
    assert_eq!(s.objects.len(), sc.n);
    for (k, c) in obs.clouds.iter().enumerate() {
        assert_eq!(
            c.xyz,
            sc.cloud(k),
            "scene {} object {k}: cloud differs",
            sc.seed
        );
        assert_eq!(
            structformer_runtime::layers::pct::center(&c.xyz),
            sc.centroids[k]
        );
        assert!(c.observed >= 30);
    }
    let poses = (0..sc.n).map(|i| w.object_pose(i)).collect();
    (s, poses)
}

fn v3(a: [f32; 3]) -> Vector {
    Vector::new(a[0], a[1], a[2])
}

/// Smallest yaw difference modulo a symmetry order (0: round, every yaw is the same).
fn yaw_diff(a: f32, b: f32, symmetry: i64) -> f32 {
    if symmetry == 0 {
        return 0.0;
    }
    let period = std::f32::consts::TAU / symmetry as f32;
    let d = (a - b).rem_euclid(period);
    d.min(period - d)
}

#[test]
fn pose_labels_move_every_query_object_onto_its_goal() {
    let v = Vocab::project();
    let (mut checked, mut worst_pos, mut worst_yaw) = (0, 0f32, 0f32);
    let mut symmetric = 0;
    for sc in scenes() {
        let (s, initial) = regenerate(&sc, &v);
        let st = &s.instruction.structure;
        // structure frame: (Rz(rotation), (x, y, 0))
        let ts = pose_from12(&sc.struct_pose);
        assert!((ts.translation - Vector::new(st.x, st.y, 0.0)).length() < 1e-6);
        assert!(
            (yaw_of(&ts) - st.rotation).abs() < 1e-5
                && (ts.rotation * Vector::Z - Vector::Z).length() < 1e-6
        );
        for (i, o) in s.objects.iter().enumerate() {
            assert_eq!(
                sc.symmetry[i], o.symmetry as i64,
                "scene {} object {i}",
                sc.seed
            );
            // the class index names the regenerated object's class in the manifest's list
            assert_eq!(
                CLASSES.get(sc.class[i] as usize),
                Some(&o.class.as_str()),
                "scene {} object {i}",
                sc.seed
            );
        }
        for (k, (&i, goal)) in s.query.iter().zip(&s.goals).enumerate() {
            let (c, op, sym) = (sc.centroids[i], &sc.obj_poses[i], sc.symmetry[i]);
            // the firmware's conversion, applied to the object's true pose when observed
            // (a placement never goes below the table, z >= 0; settled goals rest up to a few
            // tenths of a millimetre into it, the contact solver's penetration)
            let t = move_from_structformer(i, &sc.struct_pose, op, c).target(&initial[i]);
            let mut gz = goal.translation;
            gz.z = gz.z.max(0.0);
            let pos = (t.translation - gz).length();
            // the goal is reached modulo the object's symmetry about its own z axis (the
            // firmware's motion is a turn about z only, so its tilt is the initial one)
            let yaw = yaw_diff(yaw_of(&t), yaw_of(goal), sym);
            (worst_pos, worst_yaw) = (worst_pos.max(pos), worst_yaw.max(yaw));
            assert!(
                pos < 1e-4,
                "scene {} query {k}: goal missed by {pos} m",
                sc.seed
            );
            assert!(
                yaw < 1e-3,
                "scene {} query {k}: yaw off by {yaw} rad (symmetry {sym})",
                sc.seed
            );
            // the full contract §5 motion p' = T_s (R_k (p - c) + t_k) takes the object frame to the
            // goal modulo symmetry
            let motion = ts * pose_from12(op) * Pose::from_translation(-v3(c));
            let g = motion * initial[i];
            assert!((g.translation - goal.translation).length() < 1e-4);
            assert!(yaw_diff(yaw_of(&g), yaw_of(goal), sym) < 1e-3);
            assert!((g.rotation * Vector::Z).angle_between(goal.rotation * Vector::Z) < 1e-3);
            // the label's yaw is canonical: 0 for round objects, within half a period for
            // n-fold ones, and the goal itself for objects without symmetry
            let lyaw = op[6].atan2(op[3]);
            match sym {
                0 => assert!(
                    lyaw.abs() < 1e-3,
                    "scene {} query {k}: round object's label yaw {lyaw}",
                    sc.seed
                ),
                1 => assert!(g.rotation.angle_between(goal.rotation) < 1e-3),
                n => assert!(
                    lyaw.abs() <= std::f32::consts::PI / n as f32 + 1e-3,
                    "scene {} query {k}: label yaw {lyaw}",
                    sc.seed
                ),
            }
            symmetric += (sym != 1) as usize;
            // and the moved cloud's centroid is c' = R_delta (c - o_i) + o_g
            let rd = g.rotation * initial[i].rotation.inverse();
            let want = rd * (v3(c) - initial[i].translation) + goal.translation;
            let moved: Vec<[f32; 3]> = sc
                .cloud(i)
                .iter()
                .map(|p| {
                    let q = motion * v3(*p);
                    [q.x, q.y, q.z]
                })
                .collect();
            let got = v3(structformer_runtime::layers::pct::center(&moved));
            assert!(
                (got - want).length() < 1e-5,
                "scene {} query {k}: moved centroid {got:?} vs {want:?}",
                sc.seed
            );
            checked += 1;
        }
        // non-query objects carry zero poses
        for i in (0..sc.n).filter(|i| !s.query.contains(i)) {
            assert_eq!(sc.obj_poses[i], [0.0; 12]);
        }
    }
    assert!(
        symmetric >= 5,
        "only {symmetric} symmetric query objects checked"
    );
    eprintln!(
        "{checked} query objects; worst position error {worst_pos:.2e} m, yaw {worst_yaw:.2e} rad"
    );
    assert!(checked >= 25);
}

#[test]
fn selection_labels_tokens_and_reference_types_match_the_query() {
    let v = Vocab::project();
    for sc in scenes() {
        let (s, _) = regenerate(&sc, &v);
        let anchor = s.anchor.map(|a| &s.objects[a]);
        for (i, o) in s.objects.iter().enumerate() {
            let q = sc.is_query[i] == 1;
            assert_eq!(q, s.query.contains(&i));
            if Some(i) == s.anchor {
                assert!(!q);
            } else {
                assert_eq!(
                    q,
                    matches_query(&s.instruction.query, o, anchor),
                    "scene {} object {i}: {}",
                    sc.seed,
                    s.text
                );
            }
        }
        assert_eq!(sc.num_query as usize, s.query.len());
        assert_eq!(
            sc.is_query.iter().filter(|&&q| q == 1).count(),
            s.query.len()
        );
        assert_eq!(
            sc.selection,
            s.structured.selection_ids(&v).map(|t| t as i64)
        );
        assert_eq!(
            sc.structure,
            s.structured.structure_ids(&v).map(|t| t as i64)
        );
        // explicit comparators in relational queries
        let rt = REFERENCE_TYPES[sc.reference_type as usize];
        if let Some(cmp) = rt.strip_prefix("height_").or(rt.strip_prefix("volume_")) {
            let ty = if rt.starts_with("height") {
                "height"
            } else {
                "volumn"
            };
            assert_eq!(
                v.token(sc.selection[5] as u32),
                Some(format!("{ty}:{cmp}").as_str())
            );
        } else {
            let kind = if rt.starts_with("same") { "MASK" } else { "" };
            let tok = v.token(sc.selection[5] as u32).unwrap();
            assert!(
                tok.starts_with(rt.rsplit('_').next().unwrap()) && tok.ends_with(kind),
                "{rt} vs {tok}"
            );
        }
    }
}

/// A dimension drawn directly from `u(lo, hi)`, read back from an object: the height of a
/// single upright cylinder or box, with the range `make` draws it from.
fn drawn_height(o: &ObjectSpec) -> Option<(f32, f32, f32)> {
    let (lo, hi) = match o.class.as_str() {
        "Can" => (0.06, 0.11),
        "Candle" => (0.05, 0.1),
        "Cup" => (0.06, 0.09),
        "Bowl" => (0.035, 0.05),
        "Donut" => (0.025, 0.035),
        "Plate" => (0.018, 0.022),
        "Book" => (0.025, 0.04),
        "Calculator" => (0.02, 0.028),
        "Mouse" => (0.03, 0.04),
        "Basket" => (0.04, 0.06),
        "Box" => (0.035, 0.07),
        _ => return None,
    };
    assert_eq!(o.parts.len(), 1);
    let h = match o.parts[0].shape {
        Shape::Cylinder { hh, .. } => 2.0 * hh,
        Shape::Cuboid { hz, .. } => 2.0 * hz,
        _ => unreachable!(),
    };
    Some((h, lo, hi))
}

#[test]
fn test_split_objects_have_novel_dimensions() {
    let v = Vocab::project();
    let (mut train, mut test) = (0, 0);
    for sc in scenes() {
        let (s, _) = regenerate(&sc, &v);
        for o in &s.objects {
            let Some((h, lo, hi)) = drawn_height(o) else {
                continue;
            };
            let cut = lo + 0.8 * (hi - lo);
            match sc.split.band() {
                DimBand::Test => {
                    assert!(
                        h >= cut - 1e-6 && h <= hi + 1e-6,
                        "{} height {h} outside the test band [{cut}, {hi}]",
                        o.class
                    );
                    test += 1;
                }
                _ => {
                    assert!(
                        h >= lo - 1e-6 && h <= cut + 1e-6,
                        "{} height {h} outside the train band [{lo}, {cut}]",
                        o.class
                    );
                    train += 1;
                }
            }
        }
    }
    eprintln!("{train} train-band and {test} test-band objects checked");
    assert!(train >= 5 && test >= 3, "{train} {test}");
}

#[test]
fn a_reference_filter_keeps_only_its_types_and_refuses_impossible_ones() {
    let v = Vocab::project();
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("datagen_class_only");
    let keep = ["direct_class", "same_class"]
        .map(|n| REFERENCE_TYPES.iter().position(|t| *t == n).unwrap());
    let cfg = GenConfig {
        structures: vec![StructureKind::Circle, StructureKind::Line],
        scenes: 6,
        val_frac: 0.0,
        test_frac: 0.0,
        references: keep.to_vec(),
        ..config(out.clone(), 2)
    };
    let sum = run(&cfg, &v).expect("class-only gen-data");
    // most circle and line scenes refer by colour, material or a comparison: they were rejected
    assert!(
        sum.manifest.splits["train"].rejects >= 3,
        "{:?}",
        sum.manifest.splits["train"]
    );
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(
        m["references"],
        serde_json::json!(["direct_class", "same_class"])
    );
    let mut seen = 0;
    for f in files(&out) {
        let bytes = std::fs::read(&f).unwrap();
        let t = SafeTensors::deserialize(&bytes).unwrap();
        for rt in i64s(&t, "reference_type") {
            assert!(
                keep.contains(&(rt as usize)),
                "{}: reference type {}",
                f.display(),
                REFERENCE_TYPES[rt as usize]
            );
            seen += 1;
        }
    }
    assert_eq!(seen, 6);
    // towers never refer by class: an error, not 4096 rejected seeds per scene
    let e = run(
        &GenConfig {
            structures: vec![StructureKind::Tower],
            ..cfg
        },
        &v,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("tower") && e.contains("direct_class"), "{e}");
}
