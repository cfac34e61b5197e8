//! The `weights-tool` command line on the golden checkpoints: convert, inspect, conform.

use std::path::PathBuf;
use std::process::Command;

fn golden() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("tests")
        .join("golden")
}

fn tool(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_weights-tool"))
        .args(args)
        .output()
        .expect("run weights-tool")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("weights-tool-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("tmp");
    d.join(name)
}

#[test]
fn convert_inspect_conform() {
    let g = golden();
    let out = tmp("golden.sfw");
    let (sel, pose) = (g.join("selection"), g.join("pose"));
    let r = tool(&[
        "convert",
        sel.to_str().unwrap(),
        pose.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));

    let r = tool(&["inspect", out.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&r.stdout);
    assert!(r.status.success());
    assert!(
        text.contains("Selection: 2 layers")
            && text.contains("Pose: 2 layers")
            && text.contains("111 tokens"),
        "{text}"
    );
    assert!(text.contains("arena:"), "{text}");

    let mut cases: Vec<String> = std::fs::read_dir(g.join("cases"))
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path().to_string_lossy().into_owned())
        .filter(|p| p.ends_with(".safetensors"))
        .collect();
    cases.sort();
    let mut args = vec!["conform", out.to_str().unwrap()];
    args.extend(cases.iter().map(|s| s.as_str()));
    let r = tool(&args);
    let text = String::from_utf8_lossy(&r.stdout);
    assert!(r.status.success(), "{text}");
    assert_eq!(text.matches(" ok").count(), 6 + 2 * 8, "{text}");

    // an impossible tolerance fails with exit status 1
    args.extend(["--tol", "1e-12"]);
    let r = tool(&args);
    assert_eq!(r.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&r.stdout).contains("FAIL"));
}

#[test]
fn clear_errors() {
    let r = tool(&[
        "convert",
        "/nonexistent/model",
        "-o",
        tmp("x.sfw").to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("/nonexistent/model"));

    // a directory whose config points at a vocabulary of another machine and has none beside it
    let d = tmp("novocab");
    std::fs::create_dir_all(&d).unwrap();
    for f in ["model.tar", "config.yaml"] {
        std::fs::copy(golden().join("selection").join(f), d.join(f)).unwrap();
    }
    let cfg = std::fs::read_to_string(d.join("config.yaml")).unwrap();
    let cfg: String = cfg
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("vocab_dir:") {
                "  vocab_dir: /home/someone/data/type_vocabs_coarse.json".into()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(d.join("config.yaml"), cfg).unwrap();
    let r = tool(&[
        "convert",
        d.to_str().unwrap(),
        "-o",
        tmp("y.sfw").to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("--vocab"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    // ... and converts once the vocabulary is given explicitly
    let v = golden().join("selection").join("type_vocabs.json");
    let r = tool(&[
        "convert",
        d.to_str().unwrap(),
        "--vocab",
        v.to_str().unwrap(),
        "-o",
        tmp("y.sfw").to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));

    let r = tool(&[
        "inspect",
        golden().join("pose").join("config.yaml").to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
}
