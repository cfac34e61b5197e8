//! Replays the committed failure corpus (`tests/fuzz_corpus/<target>/`, written by
//! `scripts/fuzz.sh`): every input that once failed must pass now. Also checks that the
//! seeds themselves are valid (a fuzzer mutating broken seeds tests little) and that a
//! short seeded pass of every target finds nothing.

use std::path::Path;

use structformer_fuzz::{
    alloc_count, campaign, check, check_with, corpus_path, findings, replay, seeds, targets,
    Budget, Failure, Target,
};

fn corpus() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fuzz_corpus")
}

#[test]
fn committed_corpus_replays_clean() {
    for t in Target::ALL {
        // a missing or empty folder is an error: every target has inputs to replay
        let bad = replay(t, &corpus().join(t.name())).unwrap_or_else(|e| panic!("{e}"));
        assert!(bad.is_empty(), "{}: {bad:?}", t.name());
    }
}

#[test]
fn replay_of_nothing_fails() {
    let dir = std::env::temp_dir().join(format!("sf-fuzz-empty-{}", std::process::id()));
    assert!(replay(Target::Link, &dir).is_err(), "missing folder");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("README.md"), "not an input").unwrap();
    assert!(replay(Target::Link, &dir).is_err(), "folder without inputs");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The rebuilt findings are committed (`fuzz --write-findings --corpus tests/fuzz_corpus`)
/// and still reach the checks that fixed them.
#[test]
fn findings_are_committed_and_refused() {
    use structformer_runtime::{LoadError, Model, RunError};
    for f in findings::all() {
        let path = corpus_path(&corpus(), f.target, &f.input);
        assert!(
            path.is_file(),
            "{}: {} is not committed (run fuzz --write-findings --corpus tests/fuzz_corpus)",
            f.what,
            path.display()
        );
        let b = weights_tool::sfw_writer::AlignedBytes::from_slice(&f.input);
        match f.target {
            Target::Loader => {
                let e = Model::load(b.as_bytes()).map(|_| ()).unwrap_err();
                assert!(
                    matches!(
                        e,
                        LoadError::UnsupportedConfig { .. } | LoadError::NonFiniteWeight { .. }
                    ),
                    "{}: {e:?}",
                    f.what
                );
            }
            Target::ModelRun => {
                let m = Model::load(b.as_bytes()).unwrap();
                let mut arena = vec![0u8; m.arena_bytes()];
                let x = vec![[0.1f32, 0.2, 0.3]; m.selection_config().unwrap().num_pts as usize];
                let objs = [structformer_runtime::ObjectCloud {
                    xyz: &x,
                    rgb: Some(&x),
                }];
                assert_eq!(
                    m.select(&mut arena, &objs, &[1; 9]).map(|_| ()),
                    Err(RunError::NonFiniteOutput),
                    "{}",
                    f.what
                );
            }
            Target::Checkpoint => {
                assert!(
                    weights_tool::checkpoint::read_checkpoint_bytes(&f.input).is_err(),
                    "{}",
                    f.what
                );
            }
            Target::Inputs | Target::Link => {}
        }
    }
}

#[test]
fn seeds_are_valid() {
    for q in [
        weights_tool::quant::Quant::F32,
        weights_tool::quant::Quant::F16,
        weights_tool::quant::Quant::Int8,
    ] {
        let m = seeds::small_model(q);
        let a = weights_tool::sfw_writer::AlignedBytes::from_slice(&m);
        structformer_runtime::Model::load(a.as_bytes()).unwrap();
        assert_eq!(check(Target::Loader, &m), Ok(()));
        assert_eq!(check(Target::ModelRun, &m), Ok(()));
    }
    let full = weights_tool::sfw_edit::SfwParts::parse(&seeds::small_model(
        weights_tool::quant::Quant::Int8,
    ))
    .unwrap();
    for kind in [
        structformer_runtime::NetworkKind::Selection,
        structformer_runtime::NetworkKind::Pose,
    ] {
        let one = seeds::single_network(&full, kind).build();
        assert!(one.len() < full.data.len(), "{kind:?}");
        let a = weights_tool::sfw_edit::SfwParts::parse(&one).unwrap();
        assert_eq!(a.networks.len(), 1);
        assert_eq!(check(Target::Loader, &one), Ok(()));
        let b = weights_tool::sfw_writer::AlignedBytes::from_slice(&one);
        structformer_runtime::Model::load(b.as_bytes()).unwrap();
    }
    let (pkl, st) = seeds::small_checkpoint();
    let ck = weights_tool::checkpoint::read_checkpoint_bytes(&seeds::checkpoint_archive(&pkl, &st))
        .unwrap();
    assert_eq!(ck.epoch, Some(3));
    assert_eq!(ck.state_dict.len(), 3);
    assert_eq!(ck.state_dict["linear.weight"].shape, vec![4, 3]);
}

/// The harness itself detects what it claims to.
#[test]
fn harness_detects_failures() {
    let quiet = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    assert_eq!(
        check_with(1 << 20, 1000, || panic!("boom")),
        Err(Failure::Panic("boom".into()))
    );
    std::panic::set_hook(quiet);
    assert_eq!(
        check_with(1 << 20, 1000, || Err("NaN in Ok".into())),
        Err(Failure::Bad("NaN in Ok".into()))
    );
    let over = check_with(1000, 1000, || {
        let v = vec![1u8; 4096];
        std::hint::black_box(&v);
        Ok(())
    });
    assert!(
        matches!(over, Err(Failure::OverBudget { budget: 1000, peak }) if peak >= 4096),
        "{over:?}"
    );
    let slow = check_with(1 << 20, 5, || {
        // busy for 30 ms of CPU time (sleeping would not count)
        let t = structformer_fuzz::thread_cpu();
        let mut x = 0u64;
        while structformer_fuzz::thread_cpu() - t < std::time::Duration::from_millis(30) {
            x = std::hint::black_box(x.wrapping_add(1));
        }
        Ok(())
    });
    assert!(
        matches!(slow, Err(Failure::Slow { limit: 5, .. })),
        "{slow:?}"
    );
    // allocations are counted per call, and nested measurements see only their own
    let ((), outer) = alloc_count::measure(|| {
        let ((), inner) = alloc_count::measure(|| {
            let v = vec![0u64; 100];
            std::hint::black_box(&v);
        });
        assert_eq!(inner.calls, 1);
        assert!(inner.peak >= 800);
    });
    assert!(outer.calls >= 1 && outer.peak >= 800);
}

/// Two of the external campaign's findings as harness inputs: both pass now.
#[test]
fn earlier_findings_pass_the_harness() {
    // a million nested tuples: used to abort; now refused within the pickle budget
    let mut p = vec![0x80, 2, b'N'];
    p.extend(std::iter::repeat_n(0x85u8, 1_000_000));
    p.push(b'.');
    let st = seeds::small_checkpoint().1;
    assert_eq!(
        check(Target::Checkpoint, &seeds::checkpoint_archive(&p, &st)),
        Ok(())
    );
    // an oversized link stream stays within the frame buffer
    let mut s = vec![255u8];
    s.extend(std::iter::repeat_n(7u8, 64 << 20));
    assert_eq!(check(Target::Link, &s), Ok(()));
}

#[test]
fn short_seeded_pass_finds_nothing() {
    let dir = std::env::temp_dir().join(format!("sf-fuzz-{}", std::process::id()));
    for t in Target::ALL {
        let r = campaign(t, Budget::wall(30.0, 25), 7, &dir, |_| {}).unwrap();
        assert_eq!(r.failures, 0, "{}: {:?}", t.name(), r.unique);
        assert_eq!(r.iterations, 25);
    }
    let _ = targets::generate; // the generator is public for the binary
}
