//! Property tests of the runtime on synthetic model files (random weights): file validation
//! and its typed errors, input errors, arena accounting, determinism, sampling masks,
//! tokenizer. Numerical conformance against the PyTorch reference is checked by the golden
//! cases (weights-tool `convert::tests::golden_cases_conform`).
mod common;

use common::*;
use structformer_runtime::format::{NetworkConfig, NetworkKind};
use structformer_runtime::language::Shape;
use structformer_runtime::sampler::{keep, uniform};
use structformer_runtime::{
    critic, LoadError, Model, ObjectCloud, Planning, PoseOutput, RunError, Sampling, Score,
    StructureInstruction, Table, TokenizerError, Word,
};
use structformer_runtime::{into_slice, History, PoseRequest};

const NPTS: u32 = 160;

fn small_configs() -> [NetworkConfig; 2] {
    [
        config(NetworkKind::Selection, 2, 32, NPTS),
        config(NetworkKind::Pose, 2, 64, NPTS),
    ]
}

type Obj = (Vec<[f32; 3]>, Vec<[f32; 3]>);

struct Scene {
    objs: Vec<Obj>,
}

impl Scene {
    fn new(n: usize, seed: u64) -> Self {
        let mut rng = Rng(seed);
        Scene {
            objs: (0..n)
                .map(|i| {
                    object(
                        &mut rng,
                        NPTS as usize,
                        [0.2 + 0.07 * i as f32, -0.1 * i as f32, 0.03],
                        0.05,
                    )
                })
                .collect(),
        }
    }
    fn clouds(&self) -> Vec<ObjectCloud<'_>> {
        self.objs
            .iter()
            .map(|(x, c)| ObjectCloud {
                xyz: x,
                rgb: Some(c),
            })
            .collect()
    }
}

fn load(bytes: &[u8]) -> (AlignedBytes, usize) {
    let a = AlignedBytes::from_slice(bytes);
    let n = Model::load(a.as_bytes()).expect("loads").arena_bytes();
    (a, n)
}

const S9: [u32; 9] = [3, 8, 0, 0, 9, 11, 0, 0, 0];
const S5: [u32; 5] = [3, 8, 0, 0, 9];

#[test]
fn file_errors_are_typed() {
    let good = build(&small_configs(), 5);
    assert!(Model::load(AlignedBytes::from_slice(&good).as_bytes()).is_ok());

    let mut b = good.clone();
    b[0] = b'X';
    assert_eq!(
        Model::load(AlignedBytes::from_slice(&b).as_bytes()).unwrap_err(),
        LoadError::BadMagic
    );

    let mut b = good.clone();
    b[8] = 9;
    assert!(matches!(
        Model::load(AlignedBytes::from_slice(&b).as_bytes()),
        Err(LoadError::UnsupportedVersion { found: 9, .. })
    ));

    let b = &good[..good.len() - 10];
    assert!(matches!(
        Model::load(AlignedBytes::from_slice(b).as_bytes()),
        Err(LoadError::Truncated { .. })
    ));

    let mut b = good.clone();
    let last = b.len() - 1;
    b[last] ^= 0x55;
    assert!(matches!(
        Model::load(AlignedBytes::from_slice(&b).as_bytes()),
        Err(LoadError::CrcMismatch { .. })
    ));

    // a header that does not decode (resealed so the CRC passes)
    let mut b = good.clone();
    for v in &mut b[32..40] {
        *v = 0xFF;
    }
    reseal(&mut b);
    assert_eq!(
        Model::load(AlignedBytes::from_slice(&b).as_bytes()).unwrap_err(),
        LoadError::HeaderDecode
    );

    // not 4-byte aligned: never copied, refused
    assert!(matches!(
        Model::load(AlignedBytes::with_shift(&good, 1).as_bytes()),
        Err(LoadError::Misaligned { .. })
    ));

    // a missing tensor and a misshapen tensor
    let cfgs = small_configs();
    let mut tensors = Vec::new();
    let mut rng = Rng(1);
    for c in &cfgs {
        structformer_runtime::nets::for_each_tensor(c, &mut |name, shape| {
            let n: usize = shape.iter().map(|&v| v as usize).product();
            tensors.push((
                name.to_string(),
                shape.to_vec(),
                (0..n).map(|_| rng.uni()).collect::<Vec<f32>>(),
            ));
            Ok(())
        })
        .unwrap();
    }
    let mut missing = tensors.clone();
    missing.retain(|t| t.0 != "pose/encoder.decoder.layers.1.norm3.bias");
    match Model::load(AlignedBytes::from_slice(&write(&cfgs, &missing, true)).as_bytes()) {
        Err(LoadError::TensorMissing {
            network: NetworkKind::Pose,
            name,
        }) => {
            assert_eq!(name.as_str(), "pose/encoder.decoder.layers.1.norm3.bias")
        }
        other => panic!("{other:?}"),
    }
    let mut bad = tensors.clone();
    let t = bad
        .iter_mut()
        .find(|t| t.0 == "selection/rearrange_object_fier.3.weight")
        .unwrap();
    t.1 = vec![256, 128];
    assert!(matches!(
        Model::load(AlignedBytes::from_slice(&write(&cfgs, &bad, true)).as_bytes()),
        Err(LoadError::TensorShape {
            network: NetworkKind::Selection,
            expected: [128, 256, 0, 0],
            found: [256, 128, 0, 0],
            ..
        })
    ));
    // shuffled tensor order still loads (slow path of the lookup)
    let mut shuffled = tensors.clone();
    shuffled.reverse();
    assert!(
        Model::load(AlignedBytes::from_slice(&write(&cfgs, &shuffled, true)).as_bytes()).is_ok()
    );

    // unsupported configuration
    let mut c = small_configs();
    c[1].num_heads = 7;
    assert!(matches!(
        Model::load(AlignedBytes::from_slice(&write(&c, &tensors, true)).as_bytes()),
        Err(LoadError::UnsupportedConfig { .. })
    ));
}

#[test]
fn wrong_network() {
    let only_sel = build(&[config(NetworkKind::Selection, 1, 32, NPTS)], 2);
    let (a, n) = load(&only_sel);
    let m = Model::load(a.as_bytes()).unwrap();
    let mut arena = vec![0u8; n];
    let scene = Scene::new(2, 1);
    assert_eq!(
        test_support::poses_once(&m, &mut arena, &scene.clouds(), &[], &S5).unwrap_err(),
        RunError::WrongNetwork {
            wanted: NetworkKind::Pose
        }
    );
    assert!(m.select(&mut arena, &scene.clouds(), &S9).is_ok());
}

#[test]
fn input_errors_are_typed() {
    let (a, n) = load(&build(&small_configs(), 3));
    let m = Model::load(a.as_bytes()).unwrap();
    let mut arena = vec![0u8; n];
    let scene = Scene::new(3, 4);
    let clouds = scene.clouds();

    let mut xyz = scene.objs[1].0.clone();
    xyz[17][2] = f32::NAN;
    let mut bad = clouds.clone();
    bad[1].xyz = &xyz;
    assert_eq!(
        m.select(&mut arena, &bad, &S9).unwrap_err(),
        RunError::NonFinitePoint {
            object: 1,
            point: 17
        }
    );

    let mut bad = clouds.clone();
    bad[2].xyz = &[];
    assert_eq!(
        m.select(&mut arena, &bad, &S9).unwrap_err(),
        RunError::EmptyObject { object: 2 }
    );

    let mut bad = clouds.clone();
    bad[0].xyz = &scene.objs[0].0[..NPTS as usize - 1];
    assert!(matches!(
        m.select(&mut arena, &bad, &S9),
        Err(RunError::PointCount {
            object: 0,
            given: 159,
            expected: 160
        })
    ));

    let mut bad = clouds.clone();
    bad[0].rgb = None;
    assert_eq!(
        m.select(&mut arena, &bad, &S9).unwrap_err(),
        RunError::MissingRgb { object: 0 }
    );

    let many = Scene::new(12, 5);
    assert_eq!(
        m.select(&mut arena, &many.clouds(), &S9).unwrap_err(),
        RunError::TooManyObjects { given: 12, max: 11 }
    );
    assert_eq!(
        test_support::poses_once(&m, &mut arena, &many.clouds()[..8], &[], &S5).unwrap_err(),
        RunError::TooManyObjects { given: 8, max: 7 }
    );
    assert_eq!(
        test_support::poses_once(
            &m,
            &mut arena,
            &many.clouds()[..2],
            &many.clouds()[2..8],
            &S5
        )
        .unwrap_err(),
        RunError::TooManyObjects { given: 6, max: 5 }
    );

    let mut s = S9;
    s[3] = 12;
    assert_eq!(
        m.select(&mut arena, &clouds, &s).unwrap_err(),
        RunError::TokenOutOfRange { id: 12, vocab: 12 }
    );

    assert_eq!(
        test_support::poses_once(&m, &mut arena, &[], &[], &[0; 5]).unwrap_err(),
        RunError::EmptySequence
    );
    assert!(matches!(
        m.poses(
            &mut arena,
            &PoseRequest::new(&clouds, &[], &S5).sampling(Sampling::Sampled { seed: 1 }, 0),
            &mut into_slice::<PoseOutput>(&mut [])
        ),
        Err(RunError::OutputTooSmall { .. })
    ));

    let mut small = vec![0u8; 1000];
    assert!(matches!(
        m.select(&mut small, &clouds, &S9),
        Err(RunError::ArenaTooSmall { given: 1000, .. })
    ));
}

#[test]
fn arena_bytes_suffice_exactly_for_maxima() {
    let (a, n) = load(&build(&small_configs(), 6));
    let m = Model::load(a.as_bytes()).unwrap();
    let sel_floats = m.selection_arena_floats(11).unwrap();
    let pose_floats = m.pose_arena_floats(7, 5).unwrap();
    assert_eq!(n, sel_floats.max(pose_floats) * 4 + 3);
    let scene = Scene::new(12, 7);
    let c = scene.clouds();
    // a 4-byte aligned buffer of exactly the computed size works for the largest calls
    let mut words = vec![0u32; sel_floats.max(pose_floats)];
    let bytes: &mut [u8] =
        unsafe { std::slice::from_raw_parts_mut(words.as_mut_ptr() as *mut u8, words.len() * 4) };
    m.select(
        &mut bytes[..sel_floats * 4],
        &c[..11],
        &[3, 8, 4, 5, 9, 11, 2, 6, 7],
    )
    .unwrap();
    test_support::poses_once(
        &m,
        &mut bytes[..pose_floats * 4],
        &c[..7],
        &c[7..12],
        &[3, 8, 4, 5, 9],
    )
    .unwrap();
    // one f32 less is refused up front
    assert!(matches!(
        m.select(
            &mut bytes[..sel_floats * 4 - 4],
            &c[..11],
            &[3, 8, 4, 5, 9, 11, 2, 6, 7]
        ),
        Err(RunError::ArenaTooSmall { .. })
    ));
    assert!(matches!(
        test_support::poses_once(
            &m,
            &mut bytes[..pose_floats * 4 - 4],
            &c[..7],
            &c[7..12],
            &[3, 8, 4, 5, 9]
        ),
        Err(RunError::ArenaTooSmall { .. })
    ));
}

#[test]
fn original_configuration_arena_under_512k() {
    // Model::arena_bytes() = max over networks of these, times 4, plus 3 alignment bytes
    // (checked against a loaded model in `arena_bytes_suffice_exactly_for_maxima`).
    let [sel, pose] = original_configs();
    let s = structformer_runtime::nets::selection::arena_floats(&sel, 11).unwrap();
    let p = structformer_runtime::nets::pose::arena_floats(&pose, 7, 5).unwrap();
    let n = s.max(p) * 4 + 3;
    eprintln!(
        "original configuration: selection {} B, pose {} B, arena_bytes = {n} ({:.1} KiB)",
        s * 4,
        p * 4,
        n as f64 / 1024.0
    );
    assert!(n <= 512 * 1024, "{n}");
}

#[test]
fn deterministic_and_arena_independent() {
    let (a, n) = load(&build(&small_configs(), 8));
    let m = Model::load(a.as_bytes()).unwrap();
    let scene = Scene::new(5, 9);
    let c = scene.clouds();
    let mut arena = vec![0u8; n];
    let s1 = m.select(&mut arena, &c, &S9).unwrap();
    let p1 = test_support::poses_once(&m, &mut arena, &c[..3], &c[3..], &S5).unwrap();
    let mut dirty = vec![0xA5u8; n + 17];
    let s2 = m.select(&mut dirty[5..], &c, &S9).unwrap();
    let p2 = test_support::poses_once(&m, &mut dirty[3..], &c[..3], &c[3..], &S5).unwrap();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&s1.logits), bits(&s2.logits));
    assert_eq!(bits(&p1.structure), bits(&p2.structure));
    for (a, b) in p1.objects.iter().zip(p2.objects.iter()) {
        assert_eq!(bits(a), bits(b));
    }
    assert_eq!(s1.selected.len(), 5);
    assert_eq!(p1.objects.len(), 3);
    assert!(p1
        .structure
        .iter()
        .chain(p1.objects.iter().flatten())
        .all(|v| v.is_finite()));
}

#[test]
fn sampled_masks_are_counter_based() {
    let (a, n) = load(&build(&small_configs(), 10));
    let m = Model::load(a.as_bytes()).unwrap();
    let scene = Scene::new(4, 11);
    let c = scene.clouds();
    let mut arena = vec![0u8; n];
    let mut five = vec![PoseOutput::default(); 5];
    let mut two = vec![PoseOutput::default(); 2];
    assert_eq!(
        m.poses(
            &mut arena,
            &PoseRequest::new(&c[..3], &c[3..], &S5)
                .sampling(Sampling::Sampled { seed: 77 }, five.len()),
            &mut into_slice(&mut five)
        )
        .unwrap(),
        5
    );
    m.poses(
        &mut arena,
        &PoseRequest::new(&c[..3], &c[3..], &S5)
            .sampling(Sampling::Sampled { seed: 77 }, two.len()),
        &mut into_slice(&mut two),
    )
    .unwrap();
    assert_eq!(two[..], five[..2]);
    assert_ne!(five[0].structure, five[1].structure);
    let det = test_support::poses_once(&m, &mut arena, &c[..3], &c[3..], &S5).unwrap();
    assert_ne!(det.structure, five[0].structure);
    // world transform is T_s (R_k (p - c_k) + t_k)
    let o = &five[3];
    let p = scene.objs[1].0[5];
    let (ts, tk, ck) = (o.structure, o.objects[1], o.centroids[1]);
    let rk = |v: [f32; 3]| {
        [
            tk[3] * v[0] + tk[4] * v[1] + tk[5] * v[2],
            tk[6] * v[0] + tk[7] * v[1] + tk[8] * v[2],
            tk[9] * v[0] + tk[10] * v[1] + tk[11] * v[2],
        ]
    };
    let rs = |v: [f32; 3]| {
        [
            ts[3] * v[0] + ts[4] * v[1] + ts[5] * v[2],
            ts[6] * v[0] + ts[7] * v[1] + ts[8] * v[2],
            ts[9] * v[0] + ts[10] * v[1] + ts[11] * v[2],
        ]
    };
    let l = rk([p[0] - ck[0], p[1] - ck[1], p[2] - ck[2]]);
    let w = rs([l[0] + tk[0], l[1] + tk[1], l[2] + tk[2]]);
    let want = [w[0] + ts[0], w[1] + ts[1], w[2] + ts[2]];
    let got = o.world[1].apply(&p);
    for k in 0..3 {
        assert!((got[k] - want[k]).abs() < 1e-4, "{got:?} {want:?}");
    }
}

#[test]
fn mask_formula_by_hand() {
    // docs/contract.md: u = (mix(seed ^ mix((b << 40) | (s << 20) | j)) >> 40) / 2^24.
    // The 24-bit integers below were computed outside the runtime (Python, from the formula
    // and the SplitMix64 finaliser; its mix(1) = 0x5692161d100b05e5 matches the reference).
    let u = uniform(1234, 3, 2, 17);
    assert_eq!(u, 4_785_436.0 / 16_777_216.0);
    for (j, want) in [8_547_434u32, 16_249_902, 3_857_006, 13_088_996]
        .into_iter()
        .enumerate()
    {
        assert_eq!(
            uniform(9, 0, 0, j as u64),
            want as f32 / 16_777_216.0,
            "j {j}"
        );
    }
    // keep is u >= p
    assert!(keep(1234, 3, 2, 17, u));
    assert!(!keep(1234, 3, 2, 17, u + 1e-6));
    // of features 0..256 with seed 9, exactly 124 have u >= 0.5 (same Python computation)
    let kept = (0..256u64).filter(|&j| keep(9, 0, 0, j, 0.5)).count();
    assert_eq!(kept, 124);
}

#[test]
fn pipeline_selects_then_places() {
    // A case that must succeed: 6 objects, the pose network takes up to 7 query and 5 other
    // objects, so any selection of 1 to 6 objects fits. The random weights decide how many
    // are selected; take the first weight seed that selects at least one.
    let scene = Scene::new(6, 13);
    let c = scene.clouds();
    let (a, n) = (12..40)
        .map(|seed| load(&build(&small_configs(), seed)))
        .find(|(a, n)| {
            let m = Model::load(a.as_bytes()).unwrap();
            let sel = m.select(&mut vec![0u8; *n], &c, &S9).unwrap();
            sel.selected.iter().any(|s| *s)
        })
        .expect("a weight seed in 12..40 that selects at least one of the 6 objects");
    let m = Model::load(a.as_bytes()).unwrap();
    let mut arena = vec![0u8; n];
    let mut out = vec![PoseOutput::default(); 1];
    let r = m
        .rearrange(
            &mut arena,
            &c,
            &S9,
            Sampling::Deterministic,
            out.len(),
            &mut into_slice(&mut out),
        )
        .expect("1 to 6 selected of 6 fits the pose network");
    let sel: Vec<usize> = r
        .selection
        .selected
        .iter()
        .enumerate()
        .filter(|x| *x.1)
        .map(|x| x.0)
        .collect();
    assert!(!sel.is_empty() && sel.len() <= 6);
    assert_eq!(r.samples, 1);
    assert_eq!(r.query.iter().map(|&q| q as usize).collect::<Vec<_>>(), sel);
    assert_eq!(out[0].objects.len(), sel.len());
    let q: Vec<_> = sel.iter().map(|&i| c[i]).collect();
    let o: Vec<_> = (0..6).filter(|i| !sel.contains(i)).map(|i| c[i]).collect();
    let direct = test_support::poses_once(&m, &mut arena, &q, &o, &[3, 8, 0, 0, 9]).unwrap();
    assert_eq!(direct, out[0]);
}

/// `Best` scores the deterministic plan as candidate 0 and every other candidate exactly as
/// the critic scores the `Sampled` sample of the same index, and keeps `critic::best`'s
/// choice among them; `One` is `rearrange` with its score.
#[test]
fn best_of_samples_is_the_critics_choice_with_the_deterministic_plan_first() {
    let scene = Scene::new(6, 13);
    let c = scene.clouds();
    let (a, n) = (12..40)
        .map(|seed| load(&build(&small_configs(), seed)))
        .find(|(a, n)| {
            let m = Model::load(a.as_bytes()).unwrap();
            let sel = m.select(&mut vec![0u8; *n], &c, &S9).unwrap();
            sel.selected.iter().filter(|s| **s).count() >= 2
        })
        .expect("a weight seed in 12..40 that selects at least two of the 6 objects");
    let m = Model::load(a.as_bytes()).unwrap();
    assert_eq!(m.shape_of(&S5), Some(Shape::Circle));
    assert_eq!(m.shape_of(&[0, 8, 9, 0, 0]), None);
    assert_eq!(
        m.shape_of(&[2, 0, 0, 0, 0]),
        None,
        "shape:MASK names no shape"
    );
    let mut arena = vec![0u8; n];
    let t = Table::default();
    const B: usize = 6;
    let mut samples = vec![PoseOutput::default(); B];
    let r = m
        .rearrange(
            &mut arena,
            &c,
            &S9,
            Sampling::Sampled { seed: 5 },
            samples.len(),
            &mut into_slice(&mut samples),
        )
        .unwrap();
    let mut det = vec![PoseOutput::default(); 1];
    m.rearrange(
        &mut arena,
        &c,
        &S9,
        Sampling::Deterministic,
        det.len(),
        &mut into_slice(&mut det),
    )
    .unwrap();
    let mut candidates = samples.clone();
    candidates[0] = det[0].clone();
    let q: Vec<_> = r.query.iter().map(|&i| c[i as usize]).collect();
    let o: Vec<_> = (0..6)
        .filter(|i| !r.query.contains(&(*i as u8)))
        .map(|i| c[i])
        .collect();
    let expect: Vec<Score> = candidates
        .iter()
        .map(|p| critic::score(&t, &q, &o, p, Some(Shape::Circle)).unwrap())
        .collect();

    let mut scores = vec![Score::default(); B + 2];
    let mut best = PoseOutput::default();
    let p = m
        .plan(
            &mut arena,
            &c,
            &S9,
            Planning::Best {
                seed: 5,
                samples: B as u32,
            },
            &t,
            &mut into_slice(&mut scores),
            &mut best,
        )
        .unwrap();
    assert_eq!(p.rearrange.samples, B);
    assert_eq!(p.rearrange.query, r.query);
    assert_eq!(scores[..B], expect[..]);
    assert_eq!(
        scores[B],
        Score::default(),
        "only the samples drawn are written"
    );
    assert_eq!(Some(p.best), critic::best(&expect));
    assert_eq!(best, candidates[p.best]);
    // nothing beats the choice physically by more than the margin (the deterministic plan
    // kept) or at all (a sample chosen)
    let slack = if p.best == 0 { critic::MARGIN } else { 0.0 };
    assert!(expect
        .iter()
        .all(|s| s.total.is_finite() && s.physical() >= scores[p.best].physical() - slack));
    // the random weights give samples that differ from the deterministic plan and in score
    assert!(samples[1..].iter().all(|s| *s != det[0]));
    assert!(expect.iter().any(|s| s.total != expect[0].total));
    // same call, same bits
    let mut again = vec![Score::default(); B];
    let mut best2 = PoseOutput::default();
    let p2 = m
        .plan(
            &mut arena,
            &c,
            &S9,
            Planning::Best {
                seed: 5,
                samples: B as u32,
            },
            &t,
            &mut into_slice(&mut again),
            &mut best2,
        )
        .unwrap();
    assert_eq!((p2.best, &best2), (p.best, &best));
    assert!(again
        .iter()
        .zip(&scores)
        .all(|(x, y)| x.total.to_bits() == y.total.to_bits()));

    let mut one = PoseOutput::default();
    let p1 = m
        .plan(
            &mut arena,
            &c,
            &S9,
            Planning::One(Sampling::Deterministic),
            &t,
            &mut into_slice(&mut scores),
            &mut one,
        )
        .unwrap();
    assert_eq!((p1.best, p1.rearrange.samples, &one), (0, 1, &det[0]));
    assert_eq!(
        scores[0],
        critic::score(&t, &q, &o, &det[0], Some(Shape::Circle)).unwrap()
    );

    let best_of = |samples: u32, scores: &mut [Score], table: &Table| {
        m.plan(
            &mut vec![0u8; n],
            &c,
            &S9,
            Planning::Best { seed: 5, samples },
            table,
            &mut into_slice(scores),
            &mut PoseOutput::default(),
        )
    };
    assert_eq!(
        best_of(0, &mut scores, &t).unwrap_err(),
        RunError::OutputTooSmall {
            needed: 1,
            given: 0
        }
    );
    assert_eq!(
        best_of(4, &mut scores[..3], &t).unwrap_err(),
        RunError::OutputTooSmall {
            needed: 4,
            given: 3
        }
    );
    let bad = Table { x: [0.5, 0.5], ..t };
    assert_eq!(
        best_of(2, &mut scores, &bad).unwrap_err(),
        RunError::BadTable
    );
}

#[test]
fn tokenizer_uses_file_vocabulary() {
    let (a, _) = load(&build(&small_configs(), 14));
    let m = Model::load(a.as_bytes()).unwrap();
    let t = m.tokenizer().unwrap();
    assert_eq!(
        t.token_id(&Word::Discrete {
            ty: "shape",
            value: "line"
        })
        .unwrap(),
        4
    );
    assert_eq!(
        t.token_id(&Word::Continuous {
            ty: "radius",
            value: 0.15
        })
        .unwrap(),
        9
    );
    assert_eq!(
        t.token_id(&Word::Continuous {
            ty: "radius",
            value: 0.3
        })
        .unwrap(),
        10
    ); // max -> last bin
    assert_eq!(
        t.token_id(&Word::Continuous {
            ty: "radius_c",
            value: 0.0
        })
        .unwrap(),
        8
    );
    assert_eq!(
        t.token_id(&Word::Continuous {
            ty: "radius",
            value: 0.31
        })
        .unwrap_err(),
        TokenizerError::ValueOutOfRange
    );
    assert_eq!(
        t.token_id(&Word::Continuous {
            ty: "radius",
            value: f64::NAN
        })
        .unwrap_err(),
        TokenizerError::ValueOutOfRange
    );
    // original quirk: comparator -> MASK; explicit tokens when switched off
    assert_eq!(
        t.token_id(&Word::Compare {
            ty: "radius",
            comparator: "less"
        })
        .unwrap(),
        5
    );
    assert_eq!(
        t.comparator_as_mask(false)
            .token_id(&Word::Compare {
                ty: "radius",
                comparator: "less"
            })
            .unwrap(),
        6
    );
    assert_eq!(
        t.token_id(&Word::Compare {
            ty: "radius",
            comparator: "equal"
        })
        .unwrap_err(),
        TokenizerError::UnknownToken
    );
    assert_eq!(
        t.token_id(&Word::Discrete {
            ty: "color",
            value: "blue"
        })
        .unwrap_err(),
        TokenizerError::UnknownToken
    );
    assert_eq!(
        t.token_id(&Word::Discrete {
            ty: "weight",
            value: "red"
        })
        .unwrap_err(),
        TokenizerError::UnknownToken
    );
    let s = StructureInstruction {
        shape: "circle",
        rotation: 0.0,
        position_x: 0.0,
        position_y: 0.0,
        radius: Some(0.05),
    };
    assert_eq!(t.token_id(&Word::Pad).unwrap(), 0);
    // the test vocabulary has no rotation/position types
    assert_eq!(
        t.structure_sentence(&s).unwrap_err(),
        TokenizerError::UnknownToken
    );
}

#[test]
fn corrupted_headers_never_panic() {
    let cfg = [config(NetworkKind::Selection, 1, 32, 128)];
    let good = build(&cfg, 21);
    let hlen = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let mut rng = Rng(99);
    let mut errors = 0;
    for _ in 0..40 {
        let mut b = good.clone();
        for _ in 0..1 + rng.next_u32() % 4 {
            let at = 32 + (rng.next_u32() as usize) % hlen;
            b[at] = rng.next_u32() as u8;
        }
        reseal(&mut b);
        if Model::load(AlignedBytes::from_slice(&b).as_bytes()).is_err() {
            errors += 1;
        }
    }
    // preamble fields too
    for at in 8..32 {
        let mut b = good.clone();
        b[at] ^= 0xFF;
        assert!(
            Model::load(AlignedBytes::from_slice(&b).as_bytes()).is_err(),
            "byte {at}"
        );
    }
    for cut in [0, 7, 31, 33, good.len() / 2] {
        assert!(Model::load(AlignedBytes::from_slice(&good[..cut]).as_bytes()).is_err());
    }
    assert!(errors > 0);
}

#[test]
fn model_struct_is_small() {
    let size = size_of::<Model<'static>>();
    eprintln!("size_of::<Model>() = {size} bytes");
    // 17,376 B: about 215 weight views of 40 B (int8 views carry which activations they use)
    assert!(size < 18 * 1024, "{size}");
}

fn pose_bits(p: &PoseOutput) -> Vec<u32> {
    p.structure
        .iter()
        .chain(p.objects.iter().flatten())
        .chain(
            p.world
                .iter()
                .flat_map(|t| t.rotation.iter().flatten().chain(t.translation.iter())),
        )
        .chain(p.centroids.iter().flatten())
        .map(|v| v.to_bits())
        .collect()
}

#[test]
fn linear_rows_equal_one_row_for_every_weight_type() {
    // The batched decoder relies on this: a row's output does not depend on how many rows
    // one call takes (the 4-row pass, its 2- and 3-row tail, the 1-row pass).
    use structformer_runtime::kernels::{linear_w, Wt};
    let mut rng = Rng(41);
    for &(k, out) in &[(12usize, 120usize), (256, 256), (37, 9), (256, 1027)] {
        let wf: Vec<f32> = (0..k * out).map(|_| rng.uni() * 0.3).collect();
        let wh: Vec<u16> = (0..k * out)
            .map(|_| {
                let h = rng.next_u32() as u16;
                // exponent all ones is infinity or NaN: flip it to a finite value
                if h & 0x7c00 == 0x7c00 {
                    h ^ 0x4000
                } else {
                    h
                }
            })
            .collect();
        let wq: Vec<i8> = (0..k * out).map(|_| rng.next_u32() as i8).collect();
        let sc: Vec<f32> = (0..out).map(|_| 0.001 + 0.01 * rng.uni().abs()).collect();
        let bias: Vec<f32> = (0..out).map(|_| rng.uni()).collect();
        for wt in [
            Wt::f32(&wf),
            Wt::f16(&wh),
            Wt::I8 {
                q: &wq,
                scales: &sc,
            },
        ] {
            for rows in 1..=9 {
                let x: Vec<f32> = (0..rows * k).map(|_| rng.uni()).collect();
                let mut y = vec![0.0f32; rows * out];
                linear_w(&mut y, &x, wt, Some(&bias), rows, k, out).unwrap();
                for r in 0..rows {
                    let mut y1 = vec![0.0f32; out];
                    linear_w(&mut y1, &x[r * k..(r + 1) * k], wt, Some(&bias), 1, k, out).unwrap();
                    let b = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                    assert_eq!(
                        b(&y[r * out..(r + 1) * out]),
                        b(&y1),
                        "k {k} out {out} rows {rows} row {r}"
                    );
                }
            }
        }
    }
}

#[test]
fn batched_decoding_equals_one_sample_at_a_time() {
    let (a, n) = load(&build(&small_configs(), 12));
    let m = Model::load(a.as_bytes()).unwrap();
    let scene = Scene::new(8, 13);
    let c = scene.clouds();
    // each further sample of a batch costs arena (its own self-attention cache)
    let sizes: Vec<usize> = (1..=9).map(|b| m.arena_bytes_batched(b)).collect();
    assert_eq!(sizes[0], n);
    assert!(sizes.windows(2).take(7).all(|w| w[0] < w[1]), "{sizes:?}");
    assert_eq!(sizes[8], sizes[7], "at most 8 together");
    let mut arena = vec![0u8; sizes[7]];
    let run = |arena: &mut [u8], samples: usize, seed: u64, batch: usize| -> Vec<Vec<u32>> {
        let mut v = Vec::new();
        let got = m
            .poses(
                arena,
                &PoseRequest::new(&c[..5], &c[5..8], &S5)
                    .sampling(Sampling::Sampled { seed }, samples)
                    .max_batch(batch),
                &mut |b, p| {
                    assert_eq!(b, v.len(), "samples in order");
                    v.push(pose_bits(p));
                    Ok(())
                },
            )
            .unwrap();
        assert_eq!(got, samples);
        v
    };
    for seed in [1, 77] {
        let one = run(&mut arena, 17, seed, 1);
        assert_ne!(one[0], one[1]);
        for batch in [2, 3, 8] {
            for samples in [1, 2, 3, 7, 8, 9, 17] {
                assert!(
                    run(&mut arena, samples, seed, batch) == one[..samples],
                    "seed {seed} batch {batch} samples {samples}"
                );
            }
        }
        // the minimum arena decodes one sample at a time, a middle one 3 together: same bits
        assert!(run(&mut arena[..n], 9, seed, 8) == one[..9]);
        assert!(run(&mut arena[..sizes[2]], 9, seed, 8) == one[..9]);
    }
    // deterministic: one prediction, whatever the arena
    let det = |arena: &mut [u8]| {
        pose_bits(&test_support::poses_once(&m, arena, &c[..5], &c[5..8], &S5).unwrap())
    };
    let full = det(&mut arena);
    assert_eq!(det(&mut arena[..n]), full);
}

/// Closed loop: a history made of the decoder's own predictions changes nothing (the
/// decoder takes its earlier outputs as inputs either way), for every history length, with
/// dropout off and for each sample with dropout on.
#[test]
fn a_history_of_the_decoders_own_poses_gives_the_same_bits() {
    let (a, n) = load(&build(&small_configs(), 21));
    let m = Model::load(a.as_bytes()).unwrap();
    let scene = Scene::new(7, 22);
    let c = scene.clouds();
    let mut arena = vec![0u8; n];
    let (q, o) = (&c[..4], &c[4..]);
    let open = test_support::poses_once(&m, &mut arena, q, o, &S5).unwrap();
    for k in 0..=q.len() {
        let h = History {
            structure: open.structure,
            objects: &open.objects[..k],
        };
        let mut got = [PoseOutput::default()];
        let req = PoseRequest::new(q, o, &S5).placed(h);
        m.poses(&mut arena, &req, &mut into_slice(&mut got))
            .unwrap();
        assert_eq!(pose_bits(&got[0]), pose_bits(&open), "{k} placed");
    }
    let mode = Sampling::Sampled { seed: 3 };
    let mut samples = vec![PoseOutput::default(); 3];
    let req = PoseRequest::new(q, o, &S5).sampling(mode, 3);
    m.poses(&mut arena, &req, &mut into_slice(&mut samples))
        .unwrap();
    for (b, s) in samples.iter().enumerate() {
        let h = History {
            structure: s.structure,
            objects: &s.objects[..2],
        };
        let mut got = vec![PoseOutput::default(); b + 1];
        let req = PoseRequest::new(q, o, &S5).sampling(mode, b + 1).placed(h);
        m.poses(&mut arena, &req, &mut into_slice(&mut got))
            .unwrap();
        assert_eq!(pose_bits(&got[b]), pose_bits(s), "sample {b}");
    }
}

/// Closed loop: the placed poses are repeated as given, the structure frame is the given
/// one, and the objects decoded after them follow where they are.
#[test]
fn placed_poses_condition_the_objects_after_them() {
    let (a, n) = load(&build(&small_configs(), 23));
    let m = Model::load(a.as_bytes()).unwrap();
    let scene = Scene::new(7, 24);
    let c = scene.clouds();
    let mut arena = vec![0u8; n];
    let (q, o) = (&c[..4], &c[4..]);
    let open = test_support::poses_once(&m, &mut arena, q, o, &S5).unwrap();
    let mut moved = open.objects[0];
    moved[0] += 0.05;
    moved[1] -= 0.03;
    let placed = [moved, open.objects[1]];
    let mut got = [PoseOutput::default()];
    let req = PoseRequest::new(q, o, &S5).placed(History {
        structure: open.structure,
        objects: &placed,
    });
    m.poses(&mut arena, &req, &mut into_slice(&mut got))
        .unwrap();
    let got = &got[0];
    assert_eq!(got.structure, open.structure);
    assert_eq!(&got.objects[..2], &placed[..]);
    // object 1 is given unchanged, but decoded after a moved object 0, objects 2 and 3 move
    for k in 2..4 {
        assert_ne!(got.objects[k], open.objects[k], "object {k}");
    }
    assert_eq!(got.world.len(), 4);
}

#[test]
fn a_bad_history_is_bad_plan() {
    let (a, n) = load(&build(&small_configs(), 25));
    let m = Model::load(a.as_bytes()).unwrap();
    let scene = Scene::new(5, 26);
    let c = scene.clouds();
    let mut arena = vec![0u8; n];
    let (q, o) = (&c[..2], &c[2..]);
    let ok = [[0.0f32; 12]; 3];
    let mut nan = ok;
    nan[1][4] = f32::NAN;
    let mut huge = ok;
    huge[0][0] = 2.0 * structformer_runtime::limits::MAX_ABS_COORD;
    type Case<'c> = (&'c str, [f32; 12], &'c [[f32; 12]]);
    let cases: [Case<'_>; 4] = [
        ("more placed than query objects", ok[0], &ok[..3]),
        ("NaN in a placed pose", ok[0], &nan[..2]),
        ("out of range", ok[0], &huge[..1]),
        ("infinite structure", [f32::INFINITY; 12], &ok[..1]),
    ];
    for (what, structure, objects) in cases {
        let req = PoseRequest::new(q, o, &S5).placed(History { structure, objects });
        let r = m.poses(&mut arena, &req, &mut |_, _| Ok(()));
        assert_eq!(r, Err(RunError::BadPlan), "{what}");
    }
    let req = PoseRequest::new(q, o, &S5).placed(History {
        structure: ok[0],
        objects: &ok[..2],
    });
    assert_eq!(m.poses(&mut arena, &req, &mut |_, _| Ok(())), Ok(1));
}
