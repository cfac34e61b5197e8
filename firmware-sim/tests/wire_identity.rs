//! The Cortex-M firmware's side of the link (`firmware-proto`'s borrowed decoding and
//! replies) against the host's owned messages: the same postcard bytes both ways, and typed
//! errors for bad messages.

use firmware_proto::cobs;
use firmware_proto::wire::{
    decode_host, ArmCommand as PArm, Host, Observation, Reply, WireError, MAX_POINTS,
};
use firmware_sim::firmware::link::{ArmCommand, FirmwareMsg, HostMsg, WireObject};
use structformer_runtime::MAX_OBJECTS;

fn host_message(msg: &HostMsg) -> Vec<u8> {
    postcard::to_allocvec(msg).unwrap()
}

/// Deterministic pseudo-random floats covering zeros, negatives and odd bit patterns.
fn floats(n: usize, seed: u32) -> Vec<[f32; 3]> {
    let mut x = seed.wrapping_mul(2654435761) | 1;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        if x.is_multiple_of(7) {
            0.0
        } else {
            f32::from_bits(x & 0xBFFF_FFFF)
        }
    };
    (0..n).map(|_| [next(), next(), next()]).collect()
}

fn decode(msg: &[u8], obs: &mut Observation) -> Result<Host, WireError> {
    decode_host(msg, obs)
}

#[test]
fn the_firmware_decodes_every_field_the_host_sends() {
    let objects: Vec<WireObject> = (0..MAX_OBJECTS as u16)
        .map(|i| WireObject {
            id: i * 300 + 1,
            xyz: floats(MAX_POINTS - i as usize * 37, i as u32),
            rgb: if i % 3 == 0 {
                vec![]
            } else {
                floats(MAX_POINTS - i as usize * 37, 99 + i as u32)
            },
        })
        .collect();
    let msg = HostMsg::Observe {
        seq: 0x1234_5678,
        structure: [1, 200, 70000, 0, u32::MAX],
        selection: [9, 8, 7, 6, 5, 4, 3, 2, 1 << 30],
        objects: objects.clone(),
    };
    let mut obs = Box::new(Observation::new());
    let got = decode(&host_message(&msg), &mut obs).unwrap();
    assert_eq!(
        got,
        Host::Observe {
            seq: 0x1234_5678,
            structure: [1, 200, 70000, 0, u32::MAX],
            selection: [9, 8, 7, 6, 5, 4, 3, 2, 1 << 30]
        }
    );
    assert_eq!(obs.count, objects.len());
    for (i, o) in objects.iter().enumerate() {
        assert_eq!(obs.ids[i], o.id);
        let bits = |v: &[[f32; 3]]| v.iter().flatten().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(obs.xyz(i)), bits(&o.xyz), "object {i} xyz");
        assert_eq!(
            obs.rgb(i).map(bits),
            if o.rgb.is_empty() {
                None
            } else {
                Some(bits(&o.rgb))
            },
            "object {i} rgb"
        );
    }
    assert_eq!(
        decode(&host_message(&HostMsg::Ping { seq: 7 }), &mut obs),
        Ok(Host::Ping { seq: 7 })
    );
}

#[test]
fn the_firmware_decodes_a_replan_and_bounds_it() {
    let objects: Vec<WireObject> = (0..MAX_OBJECTS as u16)
        .map(|i| WireObject {
            id: 40 + i,
            xyz: floats(MAX_POINTS - i as usize * 50, 7 + i as u32),
            rgb: vec![],
        })
        .collect();
    let frame: [f32; 12] = core::array::from_fn(|i| f32::from_bits(0x3f80_0000 + i as u32 * 977));
    let placed: Vec<[f32; 12]> = (0..MAX_OBJECTS)
        .map(|k| core::array::from_fn(|i| (k * 12 + i) as f32 * -0.125))
        .collect();
    let msg = HostMsg::Replan {
        seq: u32::MAX,
        structure: [3, 0, u32::MAX, 70000, 1],
        frame,
        query: (0..MAX_OBJECTS as u16).rev().map(|i| 40 + i).collect(),
        placed: placed.clone(),
        objects: objects.clone(),
    };
    let bytes = host_message(&msg);
    // the longest Replan fits the firmware's request buffer
    assert!(
        bytes.len() <= firmware_proto::wire::MAX_HOST_MSG,
        "{}",
        bytes.len()
    );
    let mut obs = Box::new(Observation::new());
    assert_eq!(
        decode(&bytes, &mut obs),
        Ok(Host::Replan {
            seq: u32::MAX,
            structure: [3, 0, u32::MAX, 70000, 1],
            frame
        })
    );
    assert_eq!(obs.query_len, MAX_OBJECTS);
    assert_eq!(obs.query[0], 40 + MAX_OBJECTS as u16 - 1);
    assert_eq!(&obs.placed[..obs.placed_len], &placed[..]);
    assert_eq!(obs.count, MAX_OBJECTS);
    assert_eq!(obs.xyz(3).len(), MAX_POINTS - 150);
    // more placed poses than query objects, more query objects than the firmware takes
    let few = HostMsg::Replan {
        seq: 1,
        structure: [0; 5],
        frame,
        query: vec![40],
        placed: placed[..2].to_vec(),
        objects: vec![],
    };
    assert_eq!(
        decode(&host_message(&few), &mut obs),
        Err(WireError::TooManyPlaced {
            placed: 2,
            query: 1
        })
    );
    let many = HostMsg::Replan {
        seq: 1,
        structure: [0; 5],
        frame,
        query: vec![40; MAX_OBJECTS + 1],
        placed: vec![],
        objects: vec![],
    };
    assert_eq!(
        decode(&host_message(&many), &mut obs),
        Err(WireError::TooManyObjects(MAX_OBJECTS + 1))
    );
    // an Observe after a Replan carries no query
    let observe = HostMsg::Observe {
        seq: 2,
        structure: [0; 5],
        selection: [0; 9],
        objects: objects[..1].to_vec(),
    };
    decode(&host_message(&observe), &mut obs).unwrap();
    assert_eq!((obs.query_len, obs.placed_len), (0, 0));
}

#[test]
fn bad_host_messages_are_typed_errors() {
    let mut obs = Box::new(Observation::new());
    let cloud = |n| WireObject {
        id: 0,
        xyz: vec![[0.5; 3]; n],
        rgb: vec![],
    };
    let obs_msg = |objects| HostMsg::Observe {
        seq: 1,
        structure: [0; 5],
        selection: [0; 9],
        objects,
    };
    assert_eq!(
        decode(
            &host_message(&obs_msg(vec![cloud(1); MAX_OBJECTS + 1])),
            &mut obs
        ),
        Err(WireError::TooManyObjects(MAX_OBJECTS + 1))
    );
    assert_eq!(
        decode(
            &host_message(&obs_msg(vec![cloud(MAX_POINTS + 1)])),
            &mut obs
        ),
        Err(WireError::TooManyPoints(MAX_POINTS + 1))
    );
    let mut bytes = postcard::to_allocvec(&obs_msg(vec![cloud(3)])).unwrap();
    let full = bytes.clone();
    for cut in [0, 1, 5, full.len() - 1] {
        assert_eq!(
            decode_host(&full[..cut], &mut obs),
            Err(WireError::Malformed),
            "cut at {cut}"
        );
    }
    bytes.push(0);
    assert_eq!(decode_host(&bytes, &mut obs), Err(WireError::Trailing));
    assert_eq!(
        decode_host(&[7, 1], &mut obs),
        Err(WireError::UnknownMessage(7))
    );
    assert_eq!(
        decode_host(&[0, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0x01], &mut obs),
        Err(WireError::Malformed),
        "varint past u32"
    );
}

#[test]
fn the_firmware_replies_are_the_host_messages_bytes() {
    let ids = [3u16, 700, 65535];
    let logits = [1.5f32, -0.0, f32::MIN_POSITIVE];
    let mut pose = [0f32; 12];
    pose.iter_mut()
        .enumerate()
        .for_each(|(i, v)| *v = i as f32 * -0.37);
    let objs = [(3u16, pose), (65535, [1.0; 12])];
    let long = "x".repeat(300);
    // the most scores an Observe may carry, with values of every size
    let scores: Vec<[f32; 5]> = (0..firmware_proto::observe::MAX_SAMPLES)
        .map(|i| [i as f32 * 1e-3, 0.0, f32::MAX, -0.0, 1.0])
        .collect();
    let pairs: Vec<(Reply, FirmwareMsg)> = vec![
        (Reply::Pong { seq: 1 }, FirmwareMsg::Pong { seq: 1 }),
        (
            Reply::Selection {
                seq: 2,
                ids: &ids,
                logits: &logits,
            },
            FirmwareMsg::Selection {
                seq: 2,
                ids: ids.to_vec(),
                logits: logits.to_vec(),
            },
        ),
        (
            Reply::Selection {
                seq: 2,
                ids: &[],
                logits: &[],
            },
            FirmwareMsg::Selection {
                seq: 2,
                ids: vec![],
                logits: vec![],
            },
        ),
        (
            Reply::Poses {
                seq: 300,
                structure: pose,
                objects: &objs,
            },
            FirmwareMsg::Poses {
                seq: 300,
                structure: pose,
                objects: objs.to_vec(),
            },
        ),
        (
            Reply::Arm {
                seq: 4,
                command: PArm::MoveBy {
                    object: 9,
                    from: [0.1, 0.0, -0.2],
                    to: [1.0, 2.0, 3.0],
                    yaw: -3.1,
                },
            },
            FirmwareMsg::Arm {
                seq: 4,
                command: ArmCommand::MoveBy {
                    object: 9,
                    from: [0.1, 0.0, -0.2],
                    to: [1.0, 2.0, 3.0],
                    yaw: -3.1,
                },
            },
        ),
        (
            Reply::Arm {
                seq: 4,
                command: PArm::PickPlace {
                    object: 1,
                    x: 0.5,
                    y: 0.0,
                    z: 0.1,
                    yaw: 0.2,
                },
            },
            FirmwareMsg::Arm {
                seq: 4,
                command: ArmCommand::PickPlace {
                    object: 1,
                    x: 0.5,
                    y: 0.0,
                    z: 0.1,
                    yaw: 0.2,
                },
            },
        ),
        (
            Reply::Arm {
                seq: 4,
                command: PArm::Home,
            },
            FirmwareMsg::Arm {
                seq: 4,
                command: ArmCommand::Home,
            },
        ),
        (
            Reply::Done { seq: u32::MAX },
            FirmwareMsg::Done { seq: u32::MAX },
        ),
        (
            Reply::Error {
                seq: 5,
                message: &long,
            },
            FirmwareMsg::Error {
                seq: 5,
                message: long.clone(),
            },
        ),
        (
            Reply::Scores {
                seq: 6,
                best: 63,
                scores: &scores,
            },
            FirmwareMsg::Scores {
                seq: 6,
                best: 63,
                scores: scores.clone(),
            },
        ),
    ];
    let mut all = vec![0u8; firmware_proto::wire::MAX_REPLY];
    let mut stream = firmware_proto::link::ReplyBuf::new(&mut all);
    for (reply, msg) in &pairs {
        let want = postcard::to_allocvec(msg).unwrap();
        let mut out = [0u8; 2048];
        let got = postcard::to_slice(reply, &mut out).expect("fits");
        assert_eq!(&got[..], &want[..], "{msg:?}");
        assert!(stream.push(reply));
    }
    // the replies back to back, as the firmware stores them, decode in order (seq aside)
    let n = stream.len();
    let mut rest = &all[..n];
    for (_, msg) in &pairs {
        let (m, r) = postcard::take_from_bytes::<FirmwareMsg>(rest).unwrap();
        assert_eq!(&m, msg);
        rest = r;
    }
    assert!(rest.is_empty());
    // too small a buffer is refused, not a panic
    let mut small = [0u8; 64];
    let mut b = firmware_proto::link::ReplyBuf::new(&mut small);
    assert!(
        !b.push(&Reply::Error {
            seq: 5,
            message: &long
        }) && b.overflowed()
            && b.is_empty()
    );
}

/// The link's original hand-written COBS encoder, kept as the reference for the `cobs`
/// crate's encoding both sides frame with.
fn reference_cobs(data: &[u8]) -> Vec<u8> {
    let mut out = vec![0];
    let (mut code_idx, mut code) = (0, 1u8);
    for &b in data {
        if b != 0 {
            out.push(b);
            code += 1;
        }
        if b == 0 || code == 0xFF {
            out[code_idx] = code;
            code_idx = out.len();
            out.push(0);
            code = 1;
        }
    }
    out[code_idx] = code;
    out.push(0);
    out
}

#[test]
fn cobs_framing_is_the_reference_encoding() {
    for len in [0usize, 1, 2, 253, 254, 255, 256, 508, 509, 1000] {
        for zeros in [0usize, 1, 3, 254] {
            let data: Vec<u8> = (0..len)
                .map(|i| {
                    if zeros > 0 && i % zeros == 0 {
                        0
                    } else {
                        (i * 7 % 255 + 1) as u8
                    }
                })
                .collect();
            let want = reference_cobs(&data);
            let mut out = vec![0u8; cobs::max_encoded_len(len)];
            let n = cobs::encode(&data, &mut out).unwrap();
            assert_eq!(
                &out[..n],
                &want[..],
                "len {len} zeros every {zeros}: the original bytes"
            );
            let mut f = want[..want.len() - 1].to_vec();
            let m = cobs::decode_in_place(&mut f).unwrap();
            assert_eq!(&f[..m], &data[..]);
        }
    }
}
