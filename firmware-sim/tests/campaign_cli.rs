//! `eval --jobs N` and `eval --shard I/N` + `merge` give the JSON of one single-threaded run:
//! every field but the wall-clock times, bit for bit (episodes are independent given their
//! seeds and are collected in order).

use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_firmware-sim");

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("campaign_cli_{name}_{}.json", std::process::id()))
}

/// Runs `eval` (three oracle tower episodes: small, and a slice of sizes 1 and 2) with
/// `extra`; the JSON it wrote.
fn eval(name: &str, extra: &[&str]) -> Value {
    let json = tmp(name);
    let out = Command::new(BIN)
        .args([
            "eval",
            "--planner",
            "oracle",
            "--structure",
            "tower",
            "--episodes",
            "3",
            "--seed",
            "11",
        ])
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

/// The document without its wall-clock measurements (at any depth).
fn untimed(v: &Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(
            m.iter()
                .filter(|(k, _)| {
                    !matches!(
                        k.as_str(),
                        "wall_time_s" | "plan_time_s" | "mean_wall_time_s" | "mean_plan_time_s"
                    )
                })
                .map(|(k, v)| (k.clone(), untimed(v)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(untimed).collect()),
        v => v.clone(),
    }
}

#[test]
fn threads_and_shards_reproduce_the_single_run() {
    let one = eval("one", &["--jobs", "1"]);
    assert_eq!(one["episodes"].as_array().unwrap().len(), 3);
    assert!(one.get("shard").is_none());
    let two = eval("two", &["--jobs", "2"]);
    assert_eq!(
        untimed(&two),
        untimed(&one),
        "--jobs 2 differs from --jobs 1"
    );

    // two shards of sizes 1 and 2, given to merge in reverse order
    let files: Vec<PathBuf> = (0..2).map(|i| tmp(&format!("shard{i}"))).collect();
    for (i, f) in files.iter().enumerate() {
        let s = eval(
            &format!("s{i}"),
            &["--jobs", "1", "--shard", &format!("{i}/2")],
        );
        assert_eq!(s["shard"]["index"], i);
        std::fs::write(f, serde_json::to_string_pretty(&s).unwrap()).unwrap();
    }
    let merged = tmp("merged");
    let out = Command::new(BIN)
        .arg("merge")
        .arg(&files[1])
        .arg(&files[0])
        .arg("--json")
        .arg(&merged)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: Value = serde_json::from_slice(&std::fs::read(&merged).unwrap()).unwrap();
    assert_eq!(
        untimed(&m),
        untimed(&one),
        "merged shards differ from the single run"
    );

    // a missing shard is refused, naming what is missing
    let out = Command::new(BIN)
        .arg("merge")
        .arg(&files[0])
        .arg("--json")
        .arg(&merged)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("needs each of 0..2"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in files.iter().chain([&merged]) {
        let _ = std::fs::remove_file(f);
    }
}

#[test]
fn a_bad_shard_is_refused() {
    let out = Command::new(BIN)
        .args([
            "eval",
            "--planner",
            "oracle",
            "--episodes",
            "1",
            "--shard",
            "2/2",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("0 <= I < N"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
