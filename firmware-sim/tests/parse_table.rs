//! `firmware-sim parse` on the phrasing table `tests/data/parse_cases.tsv`: the binary's JSON
//! (or its exit status 2 and message) for every line.

use serde_json::{json, Map, Value};
use std::process::Command;

const CASES: &str = include_str!("data/parse_cases.tsv");

/// The JSON object a line's expected tokens describe.
fn expected(tokens: &str) -> Value {
    let mut top = Map::new();
    for k in [
        "shape",
        "radius",
        "position_x",
        "position_y",
        "rotation",
        "query",
    ] {
        top.insert(k.into(), Value::Null);
    }
    let mut anchor = json!({"class": null, "color": null, "material": null});
    for t in tokens.split_whitespace().filter(|t| *t != "-") {
        if let Some(a) = t.strip_prefix('@') {
            let ty = a.split(':').next().unwrap();
            assert!(anchor[ty].is_null(), "anchor {ty} listed twice in {tokens}");
            anchor[ty] = a.into();
            continue;
        }
        let ty = t.split(':').next().unwrap();
        let key = match ty {
            "shape" | "radius" | "position_x" | "position_y" | "rotation" => ty,
            "class" | "color" | "material" | "height" | "volumn" => "query",
            _ => panic!("bad expected token {t}"),
        };
        assert!(top[key].is_null(), "{key} listed twice in {tokens}");
        top.insert(key.into(), t.into());
    }
    top.insert("anchor".into(), anchor);
    Value::Object(top)
}

#[test]
fn parse_command_passes_the_phrasing_table() {
    let exe = env!("CARGO_BIN_EXE_firmware-sim");
    let (mut n, mut failures) = (0, Vec::new());
    for line in CASES
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
    {
        let (text, want) = line
            .split_once('\t')
            .unwrap_or_else(|| panic!("no tab in {line:?}"));
        n += 1;
        let out = Command::new(exe)
            .args(["parse", text])
            .output()
            .expect("run firmware-sim");
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        if let Some(msg) = want.strip_prefix("error: ") {
            if out.status.code() != Some(2) || !stderr.contains(msg) || !stdout.is_empty() {
                failures.push(format!(
                    "{text:?}: want status 2 and {msg:?}, got {:?} {stdout} {stderr}",
                    out.status.code()
                ));
            }
            continue;
        }
        if !out.status.success() {
            failures.push(format!("{text:?}: failed: {stderr}"));
            continue;
        }
        // exactly one JSON object on one line, in the documented key order
        let got: Value = match serde_json::from_str(stdout.trim_end()) {
            Ok(v) => v,
            Err(e) => {
                failures.push(format!("{text:?}: not JSON ({e}): {stdout}"));
                continue;
            }
        };
        if stdout.lines().count() != 1 || !stdout.starts_with("{\"shape\":") {
            failures.push(format!(
                "{text:?}: not one line starting with shape: {stdout}"
            ));
        }
        let want = expected(want);
        if got != want {
            failures.push(format!("{text:?}:\n   got  {got}\n   want {want}"));
        }
    }
    assert!(n >= 150, "only {n} phrasings");
    assert!(
        failures.is_empty(),
        "{} of {n} phrasings wrong:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
