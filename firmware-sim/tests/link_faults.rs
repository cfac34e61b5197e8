//! Episodes over a faulty link (`eval --link-faults`): every episode either equals its
//! fault-free run (all fields but the times and the `link` record: the same plan, so no
//! corrupted command was carried out) or ends with a named link error before the arm moves;
//! the faults are the same bits for the same fault seed.

use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_firmware-sim");

fn eval(name: &str, extra: &[&str]) -> Value {
    let json = std::env::temp_dir().join(format!("link_faults_{name}_{}.json", std::process::id()));
    let _ = std::fs::remove_file(&json);
    let model = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/default.sfw");
    let out = Command::new(BIN)
        .args([
            "eval",
            "--planner",
            "model",
            "--structure",
            "tower",
            "--episodes",
            "4",
            "--seed",
            "11",
        ])
        .arg("--model")
        .arg(&model)
        .arg("--json")
        .arg(&json)
        .args(extra)
        .output()
        .expect("run firmware-sim");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = serde_json::from_slice(&std::fs::read(&json).expect("eval JSON")).expect("JSON");
    let _ = std::fs::remove_file(&json);
    v
}

/// An episode without its wall-clock times and its link record.
fn untimed(e: &Value) -> Value {
    let mut e = e.clone();
    for k in ["wall_time_s", "plan_time_s", "link"] {
        e.as_object_mut().unwrap().remove(k);
    }
    e
}

#[test]
fn faulty_episodes_equal_the_fault_free_ones_or_end_with_a_named_link_error() {
    let clean = eval("clean", &[]);
    let faults = [
        "--link-faults",
        "flip=1e-3,drop=1e-3,lose=0.01,dup=0.01,trunc=0.01,delay=0.01,reset=0.5",
        "--fault-seed",
        "3",
    ];
    // on three threads, so that episodes follow other episodes on the same link
    let faulty = eval("faulty", &[&faults[..], &["--jobs", "3"]].concat());
    let (clean, faulty) = (
        clean["episodes"].as_array().unwrap(),
        faulty["episodes"].as_array().unwrap(),
    );
    assert_eq!(clean.len(), faulty.len());
    let (mut completed, mut injected) = (0, 0);
    for (c, f) in clean.iter().zip(faulty) {
        let link = &f["link"];
        injected += link["injected"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum::<u64>();
        assert_eq!(
            c["link"]["injected"]["flip"], 0,
            "no faults without --link-faults"
        );
        if untimed(c) == untimed(f) {
            completed += 1;
            assert_eq!(
                link["commands_executed"].as_u64().unwrap() as usize,
                c["execution_order"].as_array().unwrap().len()
            );
        } else {
            // aborted by the link: named, and nothing moved
            let failures: Vec<&str> = f["failures"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_str().unwrap())
                .collect();
            assert!(
                failures.iter().any(|m| m.starts_with("planner: link: ")),
                "{failures:?}"
            );
            assert!(f["plan"].is_null() && link["commands_executed"] == 0, "{f}");
        }
    }
    assert!(completed >= 3, "{completed} of 4 completed");
    assert!(injected > 500, "{injected} faults injected");
    // the same fault seed, the same faults and the same link record, on one thread
    let again = eval("again", &[&faults[..], &["--jobs", "1"]].concat());
    let links = |v: &[Value]| v.iter().map(|e| e["link"].clone()).collect::<Vec<_>>();
    assert_eq!(links(again["episodes"].as_array().unwrap()), links(faulty));
    // and another seed, other faults
    let other = eval("other", &["--link-faults", faults[1], "--fault-seed", "4"]);
    assert_ne!(links(other["episodes"].as_array().unwrap()), links(faulty));
}

#[test]
fn a_link_that_loses_everything_is_a_named_timeout() {
    let v = eval("dead", &["--link-faults", "lose=1"]);
    for e in v["episodes"].as_array().unwrap() {
        let f = e["failures"][0].as_str().unwrap();
        assert!(
            f.starts_with("planner: link: timeout: no valid answer to chunk 0 of"),
            "{f}"
        );
        assert_eq!(e["link"]["commands_executed"], 0);
        assert_eq!(e["link"]["retries"], 16);
    }
}
