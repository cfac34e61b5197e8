//! The model planner's plumbing: the golden checkpoints (randomised 2-layer networks,
//! converted in-process) run as firmware behind the framed link on generated
//! scenes. Planning step only (no pick-and-place physics); success is not asserted.

use firmware_proto::link::ReplyBuf;
use firmware_sim::eval::Config;
use firmware_sim::firmware::link::{
    decode_replies, run_request, Firmware, FirmwareMsg, HostMsg, LinkPlanner, WireObject,
};
use firmware_sim::firmware::model_planner::{ModelBytes, RuntimeFirmware};
use firmware_sim::firmware::planner::{PlanError, Planner, Target};
use firmware_sim::rng::Rng;
use firmware_sim::sim::camera::{capture, object_clouds, Camera};
use firmware_sim::task::observation::world_of;
use firmware_sim::task::observation::Observation;
use firmware_sim::task::scene::{generate, StructureKind};
use firmware_sim::task::vocab::Vocab;
use std::path::Path;
use structformer_runtime::{critic, Planning, Score};
use weights_tool::checkpoint::read_checkpoint;
use weights_tool::config::read_config;
use weights_tool::convert::{convert_with, ConvertOptions, ModelDirInput};
use weights_tool::vocab::read_vocab;

fn golden_model() -> ModelBytes {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden");
    let input = |net: &str| {
        let dir = golden.join(net);
        ModelDirInput {
            state_dict: read_checkpoint(&dir.join("model.tar"))
                .expect("model.tar")
                .state_dict,
            config: read_config(&dir.join("config.yaml")).expect("config.yaml"),
            vocab: Some(read_vocab(&dir.join("type_vocabs.json")).expect("vocabulary")),
        }
    };
    let bytes = convert_with(
        &[input("selection"), input("pose")],
        ConvertOptions::default(),
    )
    .expect("convert golden checkpoints");
    ModelBytes::new(&bytes)
}

/// The observation an episode starts from (as `eval::run_episode` takes it).
fn observation(kind: StructureKind, seed: u64) -> Observation {
    let v = Vocab::project();
    let cfg = Config {
        cam_width: 160,
        cam_height: 120,
        ..Default::default()
    };
    let s = generate(kind, seed, &v, cfg.original_comparators);
    let w = world_of(&s);
    let mut rng = Rng::derive(seed, 0xca3e_0000 + kind as u64);
    let fr = capture(
        &w,
        &Camera::scene(cfg.cam_width, cfg.cam_height),
        Some(&mut rng),
    );
    let clouds = object_clouds(&fr, w.objects.len(), cfg.num_pts, &mut rng);
    Observation {
        clouds,
        structure_tokens: s.structured.structure_ids(&v),
        selection_tokens: s.structured.selection_ids(&v),
        text: s.text.clone(),
    }
}

#[test]
fn golden_model_plans_through_the_link_deterministically() {
    let model = golden_model();
    let mut planned = 0;
    for (kind, seed) in [
        (StructureKind::Circle, 1u64),
        (StructureKind::Line, 2),
        (StructureKind::Tower, 3),
        (StructureKind::Dinner, 4),
    ] {
        let obs = observation(kind, seed);
        let sent = obs.clouds.iter().filter(|c| !c.xyz.is_empty()).count();
        let mut p = LinkPlanner::new(RuntimeFirmware::new(model.clone()).unwrap());
        match p.plan(&obs) {
            Ok(plan) => {
                eprintln!("{kind:?}: {} of {sent} selected", plan.selection.len());
                planned += 1;
                // one logit per object sent, in its order; the selection is the positive ones
                assert_eq!(p.last_selection.len(), sent, "{kind:?}");
                let positive: Vec<usize> = p
                    .last_selection
                    .iter()
                    .filter(|(_, l)| *l > 0.0)
                    .map(|(i, _)| *i as usize)
                    .collect();
                assert_eq!(plan.selection, positive);
                // one PickPlace per selected object, in decoding order (input order), all finite
                assert_eq!(plan.moves.len(), plan.selection.len(), "{kind:?}");
                assert_eq!(
                    plan.moves.iter().map(|m| m.object).collect::<Vec<_>>(),
                    plan.selection
                );
                assert!(plan
                    .moves
                    .iter()
                    .all(|m| m.is_finite() && matches!(m.target, Target::Motion { .. })));
                let (structure, poses) = p.last_poses.clone().expect("poses reported");
                assert!(structure.iter().all(|v| v.is_finite()));
                assert_eq!(
                    poses.iter().map(|(i, _)| *i as usize).collect::<Vec<_>>(),
                    plan.selection
                );
                // deterministic: a fresh firmware and the same firmware again give the same bytes
                let bytes = postcard::to_allocvec(&plan).unwrap();
                let mut q = LinkPlanner::new(RuntimeFirmware::new(model.clone()).unwrap());
                assert_eq!(
                    postcard::to_allocvec(&q.plan(&obs).unwrap()).unwrap(),
                    bytes,
                    "{kind:?}"
                );
                assert_eq!(
                    postcard::to_allocvec(&p.plan(&obs).unwrap()).unwrap(),
                    bytes,
                    "{kind:?}"
                );
                // sampled decoding: same seed, same bits
                let mut a = LinkPlanner::new(
                    RuntimeFirmware::new(model.clone())
                        .unwrap()
                        .with_sampling_seed(Some(7)),
                );
                let mut b = LinkPlanner::new(
                    RuntimeFirmware::new(model.clone())
                        .unwrap()
                        .with_sampling_seed(Some(7)),
                );
                let pa = a.plan(&obs).unwrap();
                assert_eq!(
                    postcard::to_allocvec(&pa).unwrap(),
                    postcard::to_allocvec(&b.plan(&obs).unwrap()).unwrap()
                );
                assert_eq!(
                    pa.selection, plan.selection,
                    "sampling affects only the poses"
                );
                assert!(a.last_scores.is_none(), "one sample reports no scores");
                // best of 4 by the critic: every score reported, the critic's choice with the
                // deterministic plan as candidate 0, same bits again
                let best = Planning::Best {
                    seed: 7,
                    samples: 4,
                };
                let mut c = LinkPlanner::new(
                    RuntimeFirmware::new(model.clone())
                        .unwrap()
                        .with_planning(best),
                );
                let pc = c.plan(&obs).unwrap();
                let (chosen, scores) = c.last_scores.clone().expect("scores reported");
                assert_eq!(scores.len(), 4);
                assert!(
                    scores.iter().all(|s| s.iter().all(|v| v.is_finite())),
                    "{scores:?}"
                );
                let as_score = |s: &[f32; 5]| Score {
                    table: s[0],
                    collision: s[1],
                    support: s[2],
                    structure: s[3],
                    total: s[4],
                };
                let scored: Vec<Score> = scores.iter().map(as_score).collect();
                assert_eq!(critic::best(&scored), Some(chosen as usize), "{scores:?}");
                assert_eq!(pc.selection, plan.selection);
                if chosen == 0 {
                    assert_eq!(
                        postcard::to_allocvec(&pc).unwrap(),
                        bytes,
                        "candidate 0 is the deterministic plan"
                    );
                }
                let mut d = LinkPlanner::new(
                    RuntimeFirmware::new(model.clone())
                        .unwrap()
                        .with_planning(best),
                );
                assert_eq!(
                    postcard::to_allocvec(&d.plan(&obs).unwrap()).unwrap(),
                    postcard::to_allocvec(&pc).unwrap()
                );
                assert_eq!(d.last_scores, c.last_scores);
            }
            // the random networks may select more objects than the pose network takes (7 query,
            // 5 others): that must come back as a firmware error, not a panic
            Err(PlanError::Firmware(m)) => {
                eprintln!("{kind:?}: {m}");
                assert!(m.contains("runtime:"), "{kind:?}: {m}")
            }
            Err(e) => panic!("{kind:?}: {e}"),
        }
    }
    assert!(planned >= 2, "only {planned} of 4 scenes planned");
}

#[test]
fn bad_inputs_become_error_messages() {
    let mut fw = RuntimeFirmware::new(golden_model()).unwrap();
    assert_eq!(
        fw.handle(HostMsg::Ping { seq: 3 }),
        vec![FirmwareMsg::Pong { seq: 3 }]
    );
    let obj = |n: usize, v: f32| WireObject {
        id: 0,
        xyz: vec![[0.5, 0.0, v]; n],
        rgb: vec![[0.5; 3]; n],
    };
    for objects in [
        vec![obj(10, 0.0)],
        vec![obj(1024, f32::NAN)],
        (0..20).map(|_| obj(1024, 0.0)).collect(),
    ] {
        let r = fw.handle(HostMsg::Observe {
            seq: 9,
            structure: [0; 5],
            selection: [0; 9],
            objects,
        });
        assert!(
            matches!(&r[..], [FirmwareMsg::Error { seq: 9, .. }]),
            "{r:?}"
        );
    }
    // more samples than the firmware keeps scores for
    let mut many = RuntimeFirmware::new(golden_model())
        .unwrap()
        .with_planning(Planning::Best {
            seed: 1,
            samples: 65,
        });
    let r = many.handle(HostMsg::Observe {
        seq: 4,
        structure: [0; 5],
        selection: [0; 9],
        objects: vec![obj(1024, 0.0)],
    });
    assert!(
        matches!(&r[..], [FirmwareMsg::Error { seq: 4, message }] if message.contains("65 samples")),
        "{r:?}"
    );
    // the replies of an error survive the reply buffer
    let r = fw.handle(HostMsg::Observe {
        seq: 1,
        structure: [0; 5],
        selection: [0; 9],
        objects: vec![obj(3, 0.0)],
    });
    let request = postcard::to_allocvec(&HostMsg::Observe {
        seq: 1,
        structure: [0; 5],
        selection: [0; 9],
        objects: vec![obj(3, 0.0)],
    })
    .unwrap();
    let mut buf = vec![0u8; firmware_proto::wire::MAX_REPLY];
    let mut out = ReplyBuf::new(&mut buf);
    run_request(&mut fw, 1, &request, &mut out);
    let n = out.len();
    assert_eq!(decode_replies(1, &buf[..n]), Ok(r));
    // a request that does not decode is one error reply
    let mut out = ReplyBuf::new(&mut buf);
    run_request(&mut fw, 2, &[9, 9, 9], &mut out);
    let n = out.len();
    assert!(
        matches!(&decode_replies(2, &buf[..n]).unwrap()[..], [FirmwareMsg::Error { seq: 2, message }] if message.starts_with("bad request"))
    );
    // a file that is not a model is refused at construction
    assert!(RuntimeFirmware::new(ModelBytes::new(b"not a model file")).is_err());
}

/// The arena is checked against the firmware's memory before it is
/// allocated (and the runtime's limits keep any accepted file's arena small).
#[test]
fn arena_beyond_the_firmware_memory_is_refused() {
    let model = golden_model();
    let need = RuntimeFirmware::new(model.clone()).unwrap().arena_bytes();
    assert!(need <= firmware_sim::firmware::model_planner::MAX_ARENA_BYTES);
    let err = RuntimeFirmware::with_arena_limit(model.clone(), need - 1)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains(&need.to_string()) && err.contains(&(need - 1).to_string()),
        "{err}"
    );
    assert_eq!(
        RuntimeFirmware::with_arena_limit(model, need)
            .unwrap()
            .arena_bytes(),
        need
    );
}

/// The firmware's `Replan` with a history of its own `Observe` poses answers those poses
/// again, bit for bit, and a move for each object not placed.
#[test]
fn a_replan_with_the_firmwares_own_poses_repeats_them() {
    let model = golden_model();
    let mut checked = 0;
    for (kind, seed) in [(StructureKind::Tower, 3u64), (StructureKind::Circle, 1)] {
        let obs = observation(kind, seed);
        let mut p = LinkPlanner::new(RuntimeFirmware::new(model.clone()).unwrap());
        let Ok(plan) = p.plan(&obs) else { continue };
        let (frame, poses) = p.last_poses.clone().expect("poses reported");
        if poses.len() < 2 {
            continue;
        }
        let objects: Vec<WireObject> = obs
            .clouds
            .iter()
            .enumerate()
            .filter(|(_, c)| !c.xyz.is_empty())
            .map(|(i, c)| WireObject {
                id: i as u16,
                xyz: c.xyz.clone(),
                rgb: c.rgb.clone(),
            })
            .collect();
        let mut fw = RuntimeFirmware::new(model.clone()).unwrap();
        for k in 0..=poses.len() {
            let msg = HostMsg::Replan {
                seq: 5,
                structure: core::array::from_fn(|i| obs.selection_tokens[i]),
                frame,
                query: poses.iter().map(|(i, _)| *i).collect(),
                placed: poses[..k].iter().map(|(_, q)| *q).collect(),
                objects: objects.clone(),
            };
            let replies = fw.handle(msg);
            assert!(
                !replies
                    .iter()
                    .any(|m| matches!(m, FirmwareMsg::Selection { .. })),
                "a replan selects nothing"
            );
            let got = replies.iter().find_map(|m| match m {
                FirmwareMsg::Poses {
                    structure, objects, ..
                } => Some((*structure, objects.clone())),
                _ => None,
            });
            assert_eq!(got, Some((frame, poses.clone())), "{kind:?}, {k} placed");
            let moved: Vec<usize> = replies
                .iter()
                .filter_map(|m| match m {
                    FirmwareMsg::Arm {
                        command: firmware_sim::firmware::link::ArmCommand::MoveBy { object, .. },
                        ..
                    } => Some(*object as usize),
                    _ => None,
                })
                .collect();
            assert_eq!(moved, plan.selection[k..], "{kind:?}, {k} placed");
            assert!(matches!(replies.last(), Some(FirmwareMsg::Done { .. })));
        }
        // a query object that was not sent, or more placed poses than query objects
        for (query, placed) in [(vec![999u16], vec![]), (vec![poses[0].0], vec![frame; 2])] {
            let replies = fw.handle(HostMsg::Replan {
                seq: 6,
                structure: [0; 5],
                frame,
                query,
                placed,
                objects: objects.clone(),
            });
            assert!(
                matches!(&replies[..], [FirmwareMsg::Error { .. }]),
                "{replies:?}"
            );
        }
        checked += 1;
    }
    assert!(checked > 0, "no scene with two query objects");
}

/// The host's closed loop: after a placement, the planner sends the placed objects' poses
/// and gets back the moves of the others only; a placed object it did not plan is refused.
#[test]
fn the_link_planner_replans_the_objects_not_placed() {
    let model = golden_model();
    let obs = observation(StructureKind::Tower, 3);
    let mut p = LinkPlanner::new(RuntimeFirmware::new(model).unwrap());
    let plan = p.plan(&obs).expect("plan");
    assert!(plan.moves.len() >= 2, "{plan:?}");
    let first = plan.moves[0].object;
    // the first object carried 2 cm further than planned
    let shifted =
        rapier3d::math::Pose::from_translation(rapier3d::math::Vector::new(0.02, 0.0, 0.0));
    let again = p
        .replan(&obs, &[(first, shifted)])
        .expect("the link planner closes the loop")
        .expect("replan");
    assert_eq!(
        again.moves.iter().map(|m| m.object).collect::<Vec<_>>(),
        plan.moves[1..].iter().map(|m| m.object).collect::<Vec<_>>()
    );
    assert!(again.moves.iter().all(|m| m.is_finite()));
    let twice = p.replan(&obs, &[(first, shifted)]).unwrap().unwrap();
    assert_eq!(twice, again, "deterministic");
    // the second object placed ahead of the first: no prefix of the decoding order is
    // placed yet, so no history, and every query object gets its move again
    let second = plan.moves[1].object;
    let ahead = p.replan(&obs, &[(second, shifted)]).unwrap().unwrap();
    assert_eq!(
        ahead.moves.iter().map(|m| m.object).collect::<Vec<_>>(),
        plan.selection
    );
    let stranger = (0..obs.clouds.len())
        .find(|i| !plan.selection.contains(i))
        .expect("an unselected object");
    assert!(matches!(
        p.replan(&obs, &[(stranger, shifted)]),
        Some(Err(PlanError::Unsupported(_)))
    ));
}
