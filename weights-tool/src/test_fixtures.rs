//! Shared by the unit tests: the committed fixtures and the values PyTorch reported for them
//! (`tests/fixtures/make_fixtures.py` writes both).

use std::path::{Path, PathBuf};

use serde_json::Value as Json;

pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// `expected.json[section]`.
pub fn expected(section: &str) -> Json {
    let text = std::fs::read_to_string(fixture("expected.json")).expect("expected.json");
    let all: Json = serde_json::from_str(&text).expect("expected.json parses");
    all[section].clone()
}
