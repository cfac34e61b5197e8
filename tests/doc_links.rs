//! The documentation holds together: every relative link in the repository's Markdown files
//! points at a file that exists (and, with `#anchor`, at a heading of it), every "contract §n"
//! citation in code and docs names a section of `docs/contract.md`, nothing cites the
//! `notes/` directory that does not exist, and the README stays under 8 KB.
//! Rerun alone with `cargo test --release --test doc_links`.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Text files of the repository (not target/, not hidden, not data).
fn files(ext: &[&str]) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') || name == "target" || name == "__pycache__" {
                continue;
            }
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| ext.iter().any(|e| x == *e)) {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// GitHub's anchor of a heading: lower case, spaces to '-', punctuation other than '-' and
/// '_' dropped.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| {
            if c == ' ' {
                Some('-')
            } else if c.is_alphanumeric() || c == '-' || c == '_' {
                Some(c)
            } else {
                None
            }
        })
        .collect()
}

fn anchors(md: &str) -> BTreeSet<String> {
    let mut in_code = false;
    let mut out = BTreeSet::new();
    for line in md.lines() {
        if line.trim_start().starts_with("```") {
            in_code = !in_code;
        } else if !in_code && line.starts_with('#') {
            out.insert(slug(line.trim_start_matches('#')));
        }
    }
    out
}

/// `(line, target)` of every inline link `[text](target)` outside code blocks.
fn links(md: &str) -> Vec<(usize, String)> {
    let mut in_code = false;
    let mut out = Vec::new();
    for (n, line) in md.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            in_code = !in_code;
            continue;
        }
        if in_code {
            continue;
        }
        let mut rest = line;
        while let Some(i) = rest.find("](") {
            let after = &rest[i + 2..];
            let Some(j) = after.find(')') else { break };
            out.push((n + 1, after[..j].to_string()));
            rest = &after[j..];
        }
    }
    out
}

#[test]
fn every_relative_link_resolves() {
    let mut dead = Vec::new();
    let mds = files(&["md"]);
    assert!(mds.len() >= 8, "{mds:?}");
    for md in &mds {
        let text = std::fs::read_to_string(md).unwrap();
        for (line, target) in links(&text) {
            if target.contains("://") || target.starts_with("mailto:") {
                continue;
            }
            let (path, anchor) = target
                .split_once('#')
                .map_or((target.as_str(), None), |(p, a)| (p, Some(a)));
            let file = if path.is_empty() {
                md.clone()
            } else {
                md.parent().unwrap().join(path)
            };
            let shown = format!(
                "{}:{line}: {target}",
                md.strip_prefix(root()).unwrap().display()
            );
            if !file.exists() {
                dead.push(format!("{shown} (no such file)"));
                continue;
            }
            if let Some(a) = anchor {
                if file.extension().is_some_and(|x| x == "md")
                    && !anchors(&std::fs::read_to_string(&file).unwrap()).contains(a)
                {
                    dead.push(format!("{shown} (no such heading)"));
                }
            }
        }
    }
    assert!(dead.is_empty(), "dead links:\n{}", dead.join("\n"));
}

/// Section numbers `docs/contract.md` has (`## n. Title`).
fn contract_sections() -> BTreeSet<u32> {
    let text = std::fs::read_to_string(root().join("docs/contract.md")).unwrap();
    text.lines()
        .filter_map(|l| l.strip_prefix("## "))
        .filter_map(|l| l.split('.').next()?.parse().ok())
        .collect()
}

#[test]
fn every_contract_citation_names_a_section_of_the_contract() {
    let sections = contract_sections();
    assert_eq!(sections, (1..=8).collect::<BTreeSet<_>>());
    let mut bad = Vec::new();
    let mut cited = 0;
    for f in files(&["rs", "md", "py", "sh", "toml"]) {
        let text = std::fs::read_to_string(&f).unwrap();
        for (n, line) in text.lines().enumerate() {
            // "Contract §n" at the start of a sentence too
            let line = line.to_lowercase();
            let mut rest = line.as_str();
            while let Some(i) = rest.find("contract §") {
                rest = &rest[i + "contract §".len()..];
                let t = rest;
                let digits: String = t.chars().take_while(|c| c.is_ascii_digit()).collect();
                if let Ok(s) = digits.parse::<u32>() {
                    cited += 1;
                    if !sections.contains(&s) {
                        bad.push(format!(
                            "{}:{}: contract §{s}",
                            f.strip_prefix(root()).unwrap().display(),
                            n + 1
                        ));
                    }
                }
            }
        }
    }
    assert!(
        cited > 20,
        "only {cited} citations found: the scan is broken"
    );
    assert!(
        bad.is_empty(),
        "citations of sections the contract lacks:\n{}",
        bad.join("\n")
    );
    // the appendix the code cites exists too
    assert!(std::fs::read_to_string(root().join("docs/contract.md"))
        .unwrap()
        .contains("## Appendix"));
}

#[test]
fn no_file_cites_the_missing_notes_directory() {
    assert!(
        !root().join("notes").exists(),
        "notes/ exists now: drop this test"
    );
    let mut bad = Vec::new();
    for f in files(&["rs", "md", "py", "sh"]) {
        let text = std::fs::read_to_string(&f).unwrap();
        if f.ends_with("tests/doc_links.rs") {
            continue;
        }
        for (n, line) in text.lines().enumerate() {
            if line.contains("notes/") {
                bad.push(format!(
                    "{}:{}",
                    f.strip_prefix(root()).unwrap().display(),
                    n + 1
                ));
            }
        }
    }
    assert!(bad.is_empty(), "{bad:?}");
}

#[test]
fn the_readme_stays_under_8_kb() {
    let n = std::fs::metadata(Path::new(&root()).join("README.md"))
        .unwrap()
        .len();
    assert!(n < 8 * 1024, "README.md is {n} bytes");
}

#[test]
fn the_link_scanner_sees_links_and_anchors() {
    let md = "# A title\n## 5. Pose generator (`Prior`)\n[x](a.md#b) and [y](c.md)\n```\n[not](a link)\n```\n";
    assert_eq!(
        links(md),
        vec![(3, "a.md#b".to_string()), (3, "c.md".to_string())]
    );
    assert!(anchors(md).contains("a-title") && anchors(md).contains("5-pose-generator-prior"));
}
