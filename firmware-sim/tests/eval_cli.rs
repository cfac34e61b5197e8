//! `firmware-sim eval` with best-of-B planning: each episode's JSON carries the critic's
//! report (the candidate carried out and every candidate's score), and `--only` re-runs
//! chosen episodes of a run exactly as the whole run ran them; `--choices` names, without
//! carrying anything out, the episodes where a sample would be.

use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_firmware-sim");

fn eval(name: &str, extra: &[&str]) -> (i32, String, Option<Value>) {
    let (rc, err, _, v) = eval_n(name, "2", extra);
    (rc, err, v)
}

/// [`eval`] over `episodes` episodes, with its standard output as well.
fn eval_n(name: &str, episodes: &str, extra: &[&str]) -> (i32, String, String, Option<Value>) {
    let json = std::env::temp_dir().join(format!("eval_cli_{name}_{}.json", std::process::id()));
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
            episodes,
            "--seed",
            "6",
            "--objects",
            "test",
            "--criteria",
            "instruction",
        ])
        .arg("--model")
        .arg(&model)
        .arg("--json")
        .arg(&json)
        .args(extra)
        .output()
        .expect("run firmware-sim");
    let v = std::fs::read(&json)
        .ok()
        .map(|b| serde_json::from_slice(&b).expect("eval JSON"));
    let _ = std::fs::remove_file(&json);
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        v,
    )
}

/// An episode without its wall-clock times.
fn timeless(e: &Value) -> Value {
    let mut e = e.clone();
    for k in ["wall_time_s", "plan_time_s"] {
        e.as_object_mut().unwrap().remove(k);
    }
    e
}

#[test]
fn best_of_reports_the_critic_and_only_reruns_an_episode_exactly() {
    let (rc, err, all) = eval("all", &["--best-of", "3"]);
    assert_eq!(rc, 0, "{err}");
    let all = all.unwrap();
    assert_eq!(all["planning"], "best of 3, seed 0");
    let eps = all["episodes"].as_array().unwrap();
    assert_eq!(eps.len(), 2);
    for e in eps {
        let c = &e["critic"];
        let scores = c["scores"]
            .as_array()
            .expect("critic scores in a best-of episode");
        assert_eq!(scores.len(), 3);
        assert!(c["chosen"].as_u64().unwrap() < 3);
        for s in scores {
            let s: Vec<f64> = s
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            assert_eq!(s.len(), 5);
            assert!(s.iter().all(|v| v.is_finite() && *v >= 0.0), "{s:?}");
        }
    }

    let (rc, err, one) = eval("one", &["--best-of", "3", "--only", "1"]);
    assert_eq!(rc, 0, "{err}");
    let one = one.unwrap();
    let only = one["episodes"].as_array().unwrap();
    assert_eq!(only.len(), 1);
    assert_eq!(
        timeless(&only[0]),
        timeless(&eps[1]),
        "--only 1 is the whole run's episode 1"
    );

    let (rc, err, det) = eval("det", &["--only", "0"]);
    assert_eq!(rc, 0, "{err}");
    let det = det.unwrap();
    assert_eq!(det["planning"], "deterministic");
    assert!(
        det["episodes"][0].get("critic").is_none(),
        "one-sample planning reports no critic"
    );

    let (rc, err, none) = eval("bad", &["--only", "2"]);
    assert_eq!(rc, 2);
    assert!(err.contains("--only 2") && err.contains("0..2"), "{err}");
    assert!(none.is_none());
}

#[test]
fn choices_names_the_episodes_where_a_sample_is_carried_out() {
    let (rc, err, out, json) = eval_n("choices", "20", &["--best-of", "8", "--choices"]);
    assert_eq!(rc, 0, "{err}");
    assert!(json.is_none(), "--choices carries nothing out");
    let line = out.lines().last().unwrap_or_default();
    let list = line.rsplit("--only ").next().unwrap_or_default().trim();
    assert!(
        line.starts_with("tower: ") && !list.is_empty(),
        "seed 6's first 20 towers have episodes where a sample wins: {out}"
    );
    let listed: Vec<u64> = list
        .split(',')
        .map(|k| k.parse().expect("an episode index"))
        .collect();
    // carried out, a listed episode and an unlisted one: a sample exactly in the listed one
    let unlisted = (0..20)
        .find(|k| !listed.contains(k))
        .expect("an episode without a sample");
    let pair = [listed[0].min(unlisted), listed[0].max(unlisted)];
    let only = format!("{},{}", pair[0], pair[1]);
    let (rc, err, _, run) = eval_n("choices_run", "20", &["--best-of", "8", "--only", &only]);
    assert_eq!(rc, 0, "{err}");
    let run = run.unwrap();
    let eps = run["episodes"].as_array().unwrap();
    assert_eq!(eps.len(), 2);
    for (e, k) in eps.iter().zip(pair) {
        let sample = e["critic"]["chosen"].as_u64().expect("a critic report") != 0;
        assert_eq!(sample, listed.contains(&k), "episode {k}");
    }
}
