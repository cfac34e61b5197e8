//! Shared support for the workspace's integration tests (`tests/`) and benchmarks (`benches/`):
//! the golden checkpoints converted in-process, and golden cases as runtime inputs.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use structformer_runtime::ObjectCloud;
use weights_tool::checkpoint::read_checkpoint;
use weights_tool::config::read_config;
use weights_tool::convert::{convert_with, ConvertOptions, ModelDirInput};
use weights_tool::golden::{read_case, Array, CaseFile};
use weights_tool::sfw_writer::AlignedBytes;
use weights_tool::vocab::read_vocab;

/// `tests/golden/` of this checkout.
pub fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests").join("golden")
}

/// The golden cases (`tests/golden/cases/*.safetensors`), sorted by name.
pub fn golden_case_paths() -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(golden_dir().join("cases"))
        .map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    out.retain(|p| p.extension().is_some_and(|e| e == "safetensors"));
    out.sort();
    out
}

pub fn golden_cases() -> Vec<CaseFile> {
    golden_case_paths().iter().map(|p| read_case(p).expect("golden case")).collect()
}

pub fn golden_case(name: &str) -> CaseFile {
    read_case(&golden_dir().join("cases").join(format!("{name}.safetensors"))).expect("golden case")
}

/// An original-layout model directory read for conversion (vocabulary beside config.yaml).
pub fn model_dir_input(dir: &Path) -> ModelDirInput {
    ModelDirInput {
        state_dict: read_checkpoint(&dir.join("model.tar")).expect("model.tar").state_dict,
        config: read_config(&dir.join("config.yaml")).expect("config.yaml"),
        vocab: Some(read_vocab(&dir.join("type_vocabs.json")).expect("vocabulary")),
    }
}

/// Both golden checkpoints converted into one `.sfw` (f32, original comparator quirk), once per process.
pub fn golden_model_bytes() -> &'static [u8] {
    static BYTES: OnceLock<AlignedBytes> = OnceLock::new();
    BYTES
        .get_or_init(|| {
            let dirs = [model_dir_input(&golden_dir().join("selection")), model_dir_input(&golden_dir().join("pose"))];
            AlignedBytes::from_slice(&convert_with(&dirs, ConvertOptions::default()).expect("convert golden checkpoints"))
        })
        .as_bytes()
}

/// `[n][P][3]` array -> one point list per object.
pub fn clouds(a: &Array<f32>) -> Vec<Vec<[f32; 3]>> {
    let p = a.shape.get(1).copied().unwrap_or(0);
    a.data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<_>>().chunks(p.max(1)).map(|c| c.to_vec()).collect()
}

/// Borrowed runtime views of point lists (and optional colours).
pub fn objects<'a>(xyz: &'a [Vec<[f32; 3]>], rgb: Option<&'a [Vec<[f32; 3]>]>) -> Vec<ObjectCloud<'a>> {
    xyz.iter()
        .enumerate()
        .map(|(i, x)| ObjectCloud { xyz: x, rgb: rgb.and_then(|r| r.get(i)).map(|r| r.as_slice()) })
        .collect()
}
