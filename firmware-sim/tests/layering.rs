//! The crate's rooms import downwards only (the order is in `src/lib.rs`'s module doc): this
//! reads the source tree and fails on a `crate::<room>` path in a room below `<room>`.
//!
//! Comments are not read (a doc link may point anywhere), nor `#[cfg(test)]` modules: a
//! test may build its fixtures with a higher room (a world test places the object library's
//! objects), as a dev-dependency may depend on what depends on the crate.

use std::path::{Path, PathBuf};

/// Each top-level module of the library and its layer, bottom first. Modules of one layer may
/// import each other.
const LAYERS: &[(&str, u32)] = &[
    ("rng", 0),
    ("frames", 0),
    ("shard", 0),
    ("kin", 0),
    ("sim", 1),
    ("robot", 2),
    ("task", 3),
    ("firmware", 4),
    ("eval", 5),
    ("campaign", 5),
];

fn layer_of_module(name: &str) -> Option<u32> {
    LAYERS.iter().find(|(m, _)| *m == name).map(|&(_, l)| l)
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The layer of a source file: that of the top-level module it belongs to; `None` for the
/// crate root, the CLI and the other binaries (on top of everything).
fn layer_of_file(rel: &Path) -> Option<u32> {
    let first = rel.components().next()?.as_os_str().to_str()?;
    let module = first.strip_suffix(".rs").unwrap_or(first);
    match module {
        "lib" | "main" | "bin" => None,
        m => Some(layer_of_module(m).unwrap_or_else(|| {
            panic!(
                "src/{} is in no layer: add its module to LAYERS",
                rel.display()
            )
        })),
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The lines of `text` that are code outside `#[cfg(test)]` modules, with their numbers.
fn code_lines(text: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut lines = text.lines().enumerate().peekable();
    while let Some((n, line)) = lines.next() {
        let t = line.trim_start();
        if t.starts_with("//") {
            continue;
        }
        if t.starts_with("#[cfg(test)]")
            && lines
                .peek()
                .is_some_and(|(_, l)| l.trim_start().starts_with("mod "))
        {
            // skip the module: to the brace that closes it
            let mut depth = 0i64;
            let mut opened = false;
            for (_, l) in lines.by_ref() {
                for c in l.chars() {
                    match c {
                        '{' => {
                            depth += 1;
                            opened = true;
                        }
                        '}' => depth -= 1,
                        _ => {}
                    }
                }
                if opened && depth <= 0 {
                    break;
                }
            }
            continue;
        }
        // drop a trailing comment
        let code = line.split("//").next().unwrap_or(line);
        out.push((n + 1, code));
    }
    out
}

/// The top-level modules a line names through `crate::` (`crate::a::b`, `crate::{a, b::c}`).
fn crate_modules(code: &str) -> Vec<String> {
    let ident = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect()
    };
    let mut out = Vec::new();
    for (i, _) in code.match_indices("crate::") {
        // not the tail of another path (`firmware_crate::`)
        if code[..i]
            .chars()
            .next_back()
            .is_some_and(|c| c.is_alphanumeric() || c == '_')
        {
            continue;
        }
        let rest = &code[i + "crate::".len()..];
        if let Some(group) = rest.strip_prefix('{') {
            let mut depth = 0;
            let mut start = true;
            for (j, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' if depth == 0 => break,
                    '}' => depth -= 1,
                    ',' if depth == 0 => start = true,
                    c if c.is_whitespace() => {}
                    _ if start => {
                        out.push(ident(&group[j..]));
                        start = false;
                    }
                    _ => {}
                }
            }
        } else {
            out.push(ident(rest));
        }
    }
    out
}

#[test]
fn every_library_module_has_a_layer() {
    let lib = std::fs::read_to_string(src().join("lib.rs")).unwrap();
    for line in lib.lines() {
        if let Some(rest) = line.trim().strip_prefix("pub mod ") {
            let name = ident_before(rest);
            assert!(
                layer_of_module(&name).is_some(),
                "module `{name}` of src/lib.rs is in no layer: add it to LAYERS and to the layer list of src/lib.rs"
            );
        }
    }
}

fn ident_before(s: &str) -> String {
    s.chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .collect()
}

#[test]
fn rooms_import_only_from_their_layer_or_below() {
    let root = src();
    let mut files = Vec::new();
    rust_files(&root, &mut files);
    files.sort();
    assert!(files.len() > 20, "found only {} source files", files.len());
    let mut upward = Vec::new();
    for f in &files {
        let rel = f.strip_prefix(&root).unwrap();
        let Some(layer) = layer_of_file(rel) else {
            continue;
        };
        let text = std::fs::read_to_string(f).unwrap();
        for (n, code) in code_lines(&text) {
            for m in crate_modules(code) {
                let Some(to) = layer_of_module(&m) else {
                    continue;
                };
                if to > layer {
                    upward.push(format!(
                        "src/{}:{n}: crate::{m} ({})",
                        rel.display(),
                        code.trim()
                    ));
                }
            }
        }
    }
    assert!(
        upward.is_empty(),
        "imports from a higher layer:\n{}",
        upward.join("\n")
    );
}

#[test]
fn the_checker_sees_paths_groups_and_skips_tests_and_comments() {
    assert_eq!(
        crate_modules("use crate::eval::{observe, Config};"),
        ["eval"]
    );
    assert_eq!(
        crate_modules("use crate::{rng::Rng, task::scene::{A, B}};"),
        ["rng", "task"]
    );
    assert_eq!(
        crate_modules("let x = my_crate::eval::f();"),
        Vec::<String>::new()
    );
    assert_eq!(
        crate_modules("f(crate::sim::world::yaw_of(p), crate::firmware::x)"),
        ["sim", "firmware"]
    );
    let text = "use a;\n// crate::eval\nfn f() {} // crate::eval\n#[cfg(test)]\nmod tests {\n    fn g() { crate::eval::x(); }\n}\nfn h() {}\n";
    let lines: Vec<usize> = code_lines(text).iter().map(|&(n, _)| n).collect();
    assert_eq!(lines, [1, 3, 8]);
    assert!(code_lines(text).iter().all(|(_, c)| !c.contains("eval")));
}
