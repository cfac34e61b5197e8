//! Golden cases packed for the Cortex-M firmware (`firmware_proto::cases`): the packed case
//! runs to the same outputs as the case itself, the digest covers every output bit, and bad
//! blobs are typed errors.

use firmware_proto::cases::{blob_header, push_case, run_case, CaseError, Cases};
use structformer::{clouds, golden_case, golden_model_bytes};
use structformer_runtime::crc32::Crc32;
use structformer_runtime::{into_slice, PoseRequest};
use structformer_runtime::{Model, ObjectCloud, PoseOutput, Sampling};
use weights_tool::golden::{Dropout, GoldenCase};

fn words(blob: &[u8]) -> Vec<u32> {
    blob.chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn objs<'a>(x: &'a [Vec<[f32; 3]>], c: Option<&'a [Vec<[f32; 3]>]>) -> Vec<ObjectCloud<'a>> {
    x.iter()
        .enumerate()
        .map(|(i, x)| ObjectCloud {
            xyz: x,
            rgb: c.map(|c| &c[i][..]),
        })
        .collect()
}

fn crc(values: impl Iterator<Item = f32>) -> u32 {
    let mut c = Crc32::new();
    values.for_each(|v| c.update(&v.to_le_bytes()));
    c.finish()
}

#[test]
fn a_packed_case_gives_the_digest_of_the_direct_call() {
    let model = Model::load(golden_model_bytes()).unwrap();
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut poses = vec![PoseOutput::default(); 8];
    let mut blob = blob_header(2);
    // selection, with colours
    let GoldenCase::Selection {
        xyzs,
        rgbs,
        sentence,
        ..
    } = golden_case("sel_tiny_and_large").case
    else {
        panic!("selection case")
    };
    let (x, c) = (clouds(&xyzs), clouds(&rgbs));
    let s: Vec<u32> = sentence.iter().map(|&t| t as u32).collect();
    push_case(
        &mut blob,
        false,
        &objs(&x, Some(&c)),
        &[],
        &s,
        Sampling::Deterministic,
        1,
    );
    let s9: [u32; 9] = s.clone().try_into().unwrap();
    let want_sel = crc(model
        .select(&mut arena, &objs(&x, Some(&c)), &s9)
        .unwrap()
        .logits
        .into_iter());
    // pose, sampled, with other objects
    let GoldenCase::Pose {
        xyzs,
        other_xyzs,
        sentence,
        dropout: Dropout::Sampled { seed, samples },
        ..
    } = golden_case("pose_sampled_circle").case
    else {
        panic!("sampled pose case")
    };
    let (q, o) = (clouds(&xyzs), clouds(&other_xyzs));
    let s5: Vec<u32> = sentence.iter().map(|&t| t as u32).collect();
    push_case(
        &mut blob,
        true,
        &objs(&q, None),
        &objs(&o, None),
        &s5,
        Sampling::Sampled { seed },
        samples,
    );
    let mut outs = vec![PoseOutput::default(); samples];
    let n = model
        .poses(
            &mut arena,
            &PoseRequest::new(
                &objs(&q, None),
                &objs(&o, None),
                &s5.clone().try_into().unwrap(),
            )
            .sampling(Sampling::Sampled { seed }, outs.len()),
            &mut into_slice(&mut outs),
        )
        .unwrap();
    assert_eq!(n, samples);
    let want_pose = crc(outs.iter().flat_map(|p| {
        p.structure
            .into_iter()
            .chain(p.objects.iter().flatten().copied())
    }));

    let w = words(&blob);
    let got: Vec<u32> = Cases::new(&w)
        .unwrap()
        .map(|c| run_case(&model, &mut arena, &c.unwrap(), &mut poses).unwrap())
        .collect();
    assert_eq!(got, vec![want_sel, want_pose]);
    // one output bit flipped changes the digest
    let mut logits = model
        .select(&mut arena, &objs(&x, Some(&c)), &s9)
        .unwrap()
        .logits;
    logits[0] = f32::from_bits(logits[0].to_bits() ^ 1);
    assert_ne!(crc(logits.into_iter()), want_sel);
    // fewer pose buffers than samples: a typed error
    let case = Cases::new(&w).unwrap().nth(1).unwrap().unwrap();
    assert_eq!(
        run_case(&model, &mut arena, &case, &mut poses[..samples - 1]),
        Err(CaseError::TooManySamples(samples))
    );
}

#[test]
fn bad_blobs_are_typed_errors() {
    let pts = vec![[0.1f32, 0.2, 0.3]; 4];
    let one = [ObjectCloud {
        xyz: &pts,
        rgb: None,
    }];
    let mut blob = blob_header(1);
    push_case(
        &mut blob,
        false,
        &one,
        &[],
        &[0; 9],
        Sampling::Deterministic,
        1,
    );
    let w = words(&blob);
    assert!(Cases::new(&w).unwrap().next().unwrap().is_ok());
    let blob_err = |w: &[u32]| match Cases::new(w) {
        Err(e) => e,
        Ok(mut c) => c.next().unwrap().unwrap_err(),
    };
    assert_eq!(
        blob_err(&w[..w.len() - 1]),
        CaseError::Blob("truncated clouds")
    );
    assert_eq!(blob_err(&w[..10]), CaseError::Blob("truncated case header"));
    assert_eq!(blob_err(&[]), CaseError::Blob("no SFGC magic"));
    let mut v = w.clone();
    v[1] = 2;
    assert_eq!(blob_err(&v), CaseError::Blob("unknown version"));
    let mut v = w.clone();
    v[3] = 2; // kind
    assert_eq!(blob_err(&v), CaseError::Blob("case header out of range"));
    let mut v = w.clone();
    v[3 + 14] = 5; // sampling
    assert_eq!(blob_err(&v), CaseError::Blob("unknown sampling"));
    // a case count larger than the cases present ends in an error, not a panic
    let mut v = w.clone();
    v[2] = 2;
    let mut c = Cases::new(&v).unwrap();
    assert!(c.next().unwrap().is_ok());
    assert_eq!(
        c.next().unwrap().unwrap_err(),
        CaseError::Blob("truncated case header")
    );
}
