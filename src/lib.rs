//! Shared support for the workspace's integration tests (`tests/`) and benchmarks (`benches/`):
//! the golden checkpoints converted in-process, and golden cases as runtime inputs.

pub mod alloc_count;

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
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("golden")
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
    golden_case_paths()
        .iter()
        .map(|p| read_case(p).expect("golden case"))
        .collect()
}

pub fn golden_case(name: &str) -> CaseFile {
    read_case(
        &golden_dir()
            .join("cases")
            .join(format!("{name}.safetensors")),
    )
    .expect("golden case")
}

/// An original-layout model directory read for conversion (vocabulary beside config.yaml).
pub fn model_dir_input(dir: &Path) -> ModelDirInput {
    ModelDirInput {
        state_dict: read_checkpoint(&dir.join("model.tar"))
            .expect("model.tar")
            .state_dict,
        config: read_config(&dir.join("config.yaml")).expect("config.yaml"),
        vocab: Some(read_vocab(&dir.join("type_vocabs.json")).expect("vocabulary")),
    }
}

/// Both golden checkpoints converted into one `.sfw` (f32, original comparator quirk), once per process.
pub fn golden_model_bytes() -> &'static [u8] {
    static BYTES: OnceLock<AlignedBytes> = OnceLock::new();
    BYTES
        .get_or_init(|| {
            let dirs = [
                model_dir_input(&golden_dir().join("selection")),
                model_dir_input(&golden_dir().join("pose")),
            ];
            AlignedBytes::from_slice(
                &convert_with(&dirs, ConvertOptions::default())
                    .expect("convert golden checkpoints"),
            )
        })
        .as_bytes()
}

/// `[n][P][3]` array -> one point list per object.
pub fn clouds(a: &Array<f32>) -> Vec<Vec<[f32; 3]>> {
    let p = a.shape.get(1).copied().unwrap_or(0);
    a.data
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect::<Vec<_>>()
        .chunks(p.max(1))
        .map(|c| c.to_vec())
        .collect()
}

/// Borrowed runtime views of point lists (and optional colours).
pub fn objects<'a>(
    xyz: &'a [Vec<[f32; 3]>],
    rgb: Option<&'a [Vec<[f32; 3]>]>,
) -> Vec<ObjectCloud<'a>> {
    xyz.iter()
        .enumerate()
        .map(|(i, x)| ObjectCloud {
            xyz: x,
            rgb: rgb.and_then(|r| r.get(i)).map(|r| r.as_slice()),
        })
        .collect()
}

/// The original configuration (8 layers, contract appendix key lists in `reference/keys/`) with
/// deterministic synthetic weights and the project vocabulary: what benchmarks and size
/// measurements run on (timing and memory do not depend on weight values).
pub fn original_config_model_bytes() -> AlignedBytes {
    original_config_model_bytes_quant(weights_tool::quant::Quant::F32)
}

/// [`original_config_model_bytes`] with the linear-layer matrices stored as `quant`.
pub fn original_config_model_bytes_quant(quant: weights_tool::quant::Quant) -> AlignedBytes {
    let opts = ConvertOptions {
        quant,
        ..ConvertOptions::default()
    };
    AlignedBytes::from_slice(
        &convert_with(&original_config_inputs(), opts).expect("convert original configuration"),
    )
}

/// The two synthetic original-configuration model directories (see [`original_config_model_bytes`]).
pub fn original_config_inputs() -> Vec<ModelDirInput> {
    use weights_tool::checkpoint::{StateDict, Tensor, TensorData};
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let vocab = read_vocab(&root.join("models").join("type_vocabs.json")).expect("vocabulary");
    let mut inputs = Vec::new();
    for (keys, golden) in [
        ("selection_network.txt", "selection"),
        ("pose_generator.txt", "pose"),
    ] {
        let text = std::fs::read_to_string(root.join("reference").join("keys").join(keys))
            .expect("key list");
        let mut sd = StateDict::new();
        let mut lcg = test_support::Lcg(0x9E37_79B9_7F4A_7C15);
        for line in text.lines() {
            // `name [d0, d1] dtype`
            let (name, rest) = line.split_once(' ').expect("key line");
            let (dims, dtype) = rest.rsplit_once(' ').expect("key line");
            let mut shape: Vec<usize> = dims
                .trim_matches(|c| c == '[' || c == ']')
                .split(',')
                .filter_map(|d| d.trim().parse().ok())
                .collect();
            if name == "word_embeddings.weight" {
                shape[0] = vocab.tokens.len();
            }
            let n: usize = shape.iter().product();
            let data = if dtype == "int64" {
                TensorData::I64(vec![0; n.max(1)])
            } else {
                let positive = name.ends_with("running_var")
                    || name.contains("norm") && name.ends_with("weight");
                TensorData::F32(
                    (0..n)
                        .map(|_| {
                            let u = lcg.centred();
                            if positive {
                                1.0 + 0.2 * u
                            } else {
                                0.1 * u
                            }
                        })
                        .collect(),
                )
            };
            sd.insert(name.to_string(), Tensor { shape, data });
        }
        // the architecture shares one matrix between q_conv and k_conv
        for sa in ["sa1", "sa2"] {
            let k = sd[&format!("object_encoder.pt_last.{sa}.k_conv.weight")].clone();
            sd.insert(format!("object_encoder.pt_last.{sa}.q_conv.weight"), k);
        }
        let yaml =
            std::fs::read_to_string(golden_dir().join(golden).join("config.yaml")).expect("config");
        let yaml = yaml.replace("encoder_num_layers: 2", "encoder_num_layers: 8");
        let config = weights_tool::config::parse_config(&yaml).expect("config");
        assert_eq!(config.model.encoder_num_layers, 8);
        inputs.push(ModelDirInput {
            state_dict: sd,
            config,
            vocab: Some(vocab.clone()),
        });
    }
    inputs
}

/// A selection golden case as runtime inputs.
pub struct SelectionInputs {
    pub xyz: Vec<Vec<[f32; 3]>>,
    pub rgb: Vec<Vec<[f32; 3]>>,
    pub sentence: [u32; 9],
}

impl SelectionInputs {
    pub fn objects(&self) -> Vec<ObjectCloud<'_>> {
        objects(&self.xyz, Some(&self.rgb))
    }
}

pub fn selection_inputs(case: &str) -> SelectionInputs {
    let c = golden_case(case);
    let weights_tool::golden::GoldenCase::Selection {
        xyzs,
        rgbs,
        sentence,
        ..
    } = &c.case
    else {
        panic!("{case} is not a selection case")
    };
    SelectionInputs {
        xyz: clouds(xyzs),
        rgb: clouds(rgbs),
        sentence: core::array::from_fn(|i| sentence[i] as u32),
    }
}

/// A pose golden case as runtime inputs (colours left out: the pose generator ignores them).
pub struct PoseInputs {
    pub query: Vec<Vec<[f32; 3]>>,
    pub others: Vec<Vec<[f32; 3]>>,
    pub sentence: [u32; 5],
}

impl PoseInputs {
    pub fn query_objects(&self) -> Vec<ObjectCloud<'_>> {
        objects(&self.query, None)
    }
    pub fn other_objects(&self) -> Vec<ObjectCloud<'_>> {
        objects(&self.others, None)
    }
}

pub fn pose_inputs(case: &str) -> PoseInputs {
    let c = golden_case(case);
    let weights_tool::golden::GoldenCase::Pose {
        xyzs,
        other_xyzs,
        sentence,
        ..
    } = &c.case
    else {
        panic!("{case} is not a pose case")
    };
    PoseInputs {
        query: clouds(xyzs),
        others: clouds(other_xyzs),
        sentence: core::array::from_fn(|i| sentence[i] as u32),
    }
}

/// SplitMix64 (`test_support::Rng`): the property tests' and the fuzzer's seeded source of
/// positions and bytes (`structformer-fuzz` re-exports it).
pub use test_support::Rng;

/// Recomputes a model file's CRC after an edit (over bytes 32..file_len, as the loader
/// checks it), so a corruption reaches the header decoder instead of stopping at the checksum.
pub use weights_tool::sfw_edit::reseal;

/// The phase and variant of `e`, e.g. `Load(TensorShape`: tests count the kinds of error
/// their corruptions reach.
pub fn error_kind(e: &structformer_runtime::Error) -> String {
    format!("{e:?}")
        .split([' ', '{', ')'])
        .next()
        .unwrap_or("")
        .to_string()
}

/// Loads a (possibly corrupted) model file and, if that succeeds, runs a selection case:
/// either may fail, neither may panic.
pub fn load_and_run_selection(b: &[u8]) -> Result<(), structformer_runtime::Error> {
    load_and_run_selection_in_place(AlignedBytes::from_slice(b).as_bytes())
}

/// [`load_and_run_selection`] on bytes already aligned for the loader (an [`AlignedBytes`]
/// or a prefix of one), without copying them.
pub fn load_and_run_selection_in_place(b: &[u8]) -> Result<(), structformer_runtime::Error> {
    static INPUTS: OnceLock<SelectionInputs> = OnceLock::new();
    let m = structformer_runtime::Model::load(b)?;
    let inp = INPUTS.get_or_init(|| selection_inputs("sel_single_object"));
    let mut arena = vec![0u8; m.arena_bytes().min(64 << 20)];
    m.select(&mut arena, &inp.objects(), &inp.sentence)?;
    Ok(())
}
