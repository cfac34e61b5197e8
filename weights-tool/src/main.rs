//! `weights-tool`: convert original StructFormer checkpoints to `.sfw`, inspect model files,
//! and check conformance against golden cases.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use structformer_runtime::format::{DType, NetworkConfig};
use structformer_runtime::Model;
use weights_tool::checkpoint::read_checkpoint;
use weights_tool::config::read_config;
use weights_tool::conform::run_case;
use weights_tool::convert::{convert_with, ConvertOptions, ModelDirInput};
use weights_tool::golden::read_case;
use weights_tool::sfw_writer::AlignedBytes;
use weights_tool::vocab::read_vocab;

#[derive(Parser)]
#[command(
    name = "weights-tool",
    version,
    about = "Convert, inspect and check StructFormer model files (.sfw)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum Quant {
    /// f32 everywhere.
    F32,
    /// Linear-layer matrices as IEEE f16 (about half the f32 file).
    F16,
    /// Linear-layer matrices as int8 with one f32 scale per output row (about a quarter).
    Int8,
}

impl From<Quant> for weights_tool::quant::Quant {
    fn from(q: Quant) -> Self {
        match q {
            Quant::F32 => weights_tool::quant::Quant::F32,
            Quant::F16 => weights_tool::quant::Quant::F16,
            Quant::Int8 => weights_tool::quant::Quant::Int8,
        }
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Convert original-layout model directories (model.tar + config.yaml + type_vocabs*.json)
    /// into one .sfw file. Give the selection network, the pose generator, or both.
    Convert {
        /// Model directories written by the original StructFormer training code.
        #[arg(required = true)]
        model_dirs: Vec<PathBuf>,
        /// Vocabulary file; default: the type_vocabs*.json beside config.yaml, else dataset.vocab_dir.
        #[arg(long)]
        vocab: Option<PathBuf>,
        /// Weight type of the output file.
        #[arg(long, value_enum, default_value = "f32")]
        quant: Quant,
        /// Tokenize comparators as explicit `type:less` tokens (models trained here);
        /// the default keeps the original quirk (comparator -> `type:MASK`) original checkpoints need.
        #[arg(long)]
        explicit_comparators: bool,
        /// Output file.
        #[arg(short, long)]
        out: PathBuf,
    },
    /// Print a model file's configuration, vocabulary size, tensor table and arena size.
    Inspect {
        file: PathBuf,
        /// List every tensor.
        #[arg(long)]
        tensors: bool,
    },
    /// Write a C header (or Rust constants) with a model file's sizes and limits: file bytes
    /// and CRC, the arena every call fits in (the worst case over all calls), the batched
    /// arena, and per network the most objects, points per object and whether colours are
    /// used. Firmware sizes its static buffers by them.
    Header {
        file: PathBuf,
        /// Prefix of the C macro names (and of the include guard `PREFIX_H`).
        #[arg(long, default_value = "SF_MODEL")]
        prefix: String,
        /// Write Rust `pub const`s instead of a C header.
        #[arg(long)]
        rust: bool,
        /// Output file; default: standard output.
        #[arg(short, long)]
        out: Option<PathBuf>,
    },
    /// Run golden cases (inputs and the PyTorch reference's outputs, in safetensors files) and
    /// print the largest absolute error per output;
    /// exits 1 when any exceeds the tolerance.
    Conform {
        file: PathBuf,
        #[arg(required = true)]
        cases: Vec<PathBuf>,
        /// Largest absolute error allowed (default by the file's weight types: 1e-3 f32,
        /// 0.05 f16, 0.25 int8).
        #[arg(long)]
        tol: Option<f32>,
    },
}

/// What a command fails on, with the file or argument it concerns (exit status 2).
#[derive(Debug, thiserror::Error)]
enum CliError {
    /// Reading, parsing or writing a file failed.
    #[error("{}: {source}", path.display())]
    File {
        path: PathBuf,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A checkpoint directory without a vocabulary, whose config names one this machine lacks.
    #[error(
        "{}: no type_vocabs*.json here and dataset.vocab_dir ({vocab_dir}) does not exist on this machine; pass --vocab FILE",
        dir.display()
    )]
    VocabDirMissing { dir: PathBuf, vocab_dir: String },
    /// A checkpoint directory without a vocabulary, and none named in its config.
    #[error(
        "{}: no type_vocabs*.json and no dataset.vocab_dir; pass --vocab FILE",
        dir.display()
    )]
    NoVocab { dir: PathBuf },
    /// `header --prefix` that C cannot use as an identifier.
    #[error("--prefix {0:?}: not a C identifier")]
    BadPrefix(String),
    /// The converter refused the checkpoints.
    #[error(transparent)]
    Convert(#[from] weights_tool::convert::ConvertError),
}

/// `map_err` for an operation on `path`.
fn file_err<E: Into<Box<dyn std::error::Error + Send + Sync>>>(
    path: &Path,
) -> impl FnOnce(E) -> CliError + '_ {
    move |e| CliError::File {
        path: path.to_path_buf(),
        source: e.into(),
    }
}

fn find_vocab(
    dir: &Path,
    explicit: Option<&Path>,
    vocab_dir: Option<&str>,
) -> Result<PathBuf, CliError> {
    if let Some(v) = explicit {
        return Ok(v.to_path_buf());
    }
    let mut local: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(file_err(dir))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            n.starts_with("type_vocabs") && n.ends_with(".json")
        })
        .collect();
    local.sort();
    if let Some(p) = local.into_iter().next() {
        return Ok(p);
    }
    match vocab_dir {
        Some(v) if Path::new(v).is_file() => Ok(PathBuf::from(v)),
        Some(v) => Err(CliError::VocabDirMissing {
            dir: dir.to_path_buf(),
            vocab_dir: v.to_string(),
        }),
        None => Err(CliError::NoVocab {
            dir: dir.to_path_buf(),
        }),
    }
}

fn read_dir_input(dir: &Path, vocab: Option<&Path>) -> Result<ModelDirInput, CliError> {
    let config =
        read_config(&dir.join("config.yaml")).map_err(file_err(&dir.join("config.yaml")))?;
    let vpath = find_vocab(dir, vocab, config.dataset.vocab_dir.as_deref())?;
    let vocab = read_vocab(&vpath).map_err(file_err(&vpath))?;
    let ckpt = read_checkpoint(&dir.join("model.tar")).map_err(file_err(&dir.join("model.tar")))?;
    Ok(ModelDirInput {
        state_dict: ckpt.state_dict,
        config,
        vocab: Some(vocab),
    })
}

fn load_file(path: &Path) -> Result<AlignedBytes, CliError> {
    let bytes = std::fs::read(path).map_err(file_err(path))?;
    Ok(AlignedBytes::from_slice(&bytes))
}

fn describe(c: &NetworkConfig) -> String {
    format!(
        "{:?}: {} layers, {} heads, d {}, ff {}, num_pts {}, rgb {}, dropout struct {} / object {}",
        c.kind,
        c.num_layers,
        c.num_heads,
        c.d_model,
        c.ff_dim,
        c.num_pts,
        c.use_rgb,
        c.structure_dropout,
        c.object_dropout
    )
}

fn dtype_name(d: &DType) -> &'static str {
    match d {
        DType::F32 => "f32",
        DType::F16 => "f16",
        DType::I8RowScaled { .. } => "i8",
    }
}

fn inspect(path: &Path, list: bool) -> Result<(), CliError> {
    let bytes = load_file(path)?;
    let model = Model::load(bytes.as_bytes()).map_err(file_err(path))?;
    let h = model.header();
    println!(
        "{}: {} bytes, producer {:?}",
        path.display(),
        bytes.as_bytes().len(),
        h.file.producer
    );
    for c in [model.selection_config(), model.pose_config()]
        .into_iter()
        .flatten()
    {
        println!("  {}", describe(c));
    }
    println!(
        "  vocabulary: {} tokens, {} types, comparators as {}",
        h.tokens().count(),
        h.types().count(),
        if h.file.comparator_as_mask {
            "MASK (original quirk)"
        } else {
            "explicit tokens"
        }
    );
    let (mut n, mut bytes_total) = (0usize, 0u64);
    let mut by_type = std::collections::BTreeMap::<&str, (usize, u64)>::new();
    for t in h.tensors() {
        n += 1;
        // int8 tensors also own their f32 row scales
        let len = t.len
            + if let DType::I8RowScaled { .. } = t.dtype {
                t.shape.dims[0] as u64 * 4
            } else {
                0
            };
        bytes_total += len;
        let e = by_type.entry(dtype_name(&t.dtype)).or_default();
        e.0 += 1;
        e.1 += len;
        if list {
            let dims = &t.shape.dims[..(t.shape.rank as usize).min(4)];
            println!(
                "    {:<70} {:>4} {:?} @{}",
                t.name,
                dtype_name(&t.dtype),
                dims,
                t.offset
            );
        }
    }
    println!("  tensors: {n}, {bytes_total} bytes of weights");
    for (k, (c, b)) in by_type {
        println!(
            "    {k}: {c} tensors, {b} bytes{}",
            if k == "i8" { " (with row scales)" } else { "" }
        );
    }
    println!(
        "  arena: {} bytes ({:.1} KiB)",
        model.arena_bytes(),
        model.arena_bytes() as f64 / 1024.0
    );
    Ok(())
}

fn conform(path: &Path, cases: &[PathBuf], tol: Option<f32>) -> Result<bool, CliError> {
    let bytes = load_file(path)?;
    let model = Model::load(bytes.as_bytes()).map_err(file_err(path))?;
    // default by the file's weight types: f32 1e-3, f16 0.05, int8 0.25 (docs/quantization.md)
    let kinds: Vec<&str> = model
        .header()
        .tensors()
        .map(|t| dtype_name(&t.dtype))
        .collect();
    let tol = tol.unwrap_or(if kinds.contains(&"i8") {
        0.25
    } else if kinds.contains(&"f16") {
        0.05
    } else {
        1e-3
    });
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut ok = true;
    println!(
        "{:<40} {:<12} {:>12} {:>12} {:>6}",
        "case", "output", "max |err|", "mean |err|", ""
    );
    for c in cases {
        let case = read_case(c).map_err(file_err(c))?;
        match run_case(&model, &mut arena, &case) {
            Ok(r) => {
                for ((out, err, _), mean) in r.errors.iter().zip(&r.mean) {
                    let pass = *err <= tol;
                    ok &= pass;
                    println!(
                        "{:<40} {:<12} {:>12.3e} {:>12.3e} {:>6}",
                        r.name,
                        out,
                        err,
                        mean,
                        if pass { "ok" } else { "FAIL" }
                    );
                }
                if r.flipped > 0 {
                    println!(
                        "{:<40} {:<12} {:>12} decisions differ",
                        r.name, "selected", r.flipped
                    );
                }
            }
            Err(e) => {
                ok = false;
                println!("{e}");
            }
        }
    }
    println!(
        "{} (tolerance {tol:e})",
        if ok {
            "all cases within tolerance"
        } else {
            "FAILED"
        }
    );
    Ok(ok)
}

fn run(cli: Cli) -> Result<bool, CliError> {
    match cli.cmd {
        Cmd::Convert {
            model_dirs,
            vocab,
            quant,
            explicit_comparators,
            out,
        } => {
            let inputs = model_dirs
                .iter()
                .map(|d| read_dir_input(d, vocab.as_deref()))
                .collect::<Result<Vec<_>, _>>()?;
            let opts = ConvertOptions {
                comparator_as_mask: !explicit_comparators,
                quant: quant.into(),
            };
            let bytes = convert_with(&inputs, opts)?;
            std::fs::write(&out, &bytes).map_err(file_err(&out))?;
            eprintln!("wrote {} ({} bytes)", out.display(), bytes.len());
            Ok(true)
        }
        Cmd::Inspect { file, tensors } => inspect(&file, tensors).map(|_| true),
        Cmd::Header {
            file,
            prefix,
            rust,
            out,
        } => {
            let c_identifier = prefix
                .chars()
                .next()
                .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
                && prefix
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_');
            if !rust && !c_identifier {
                return Err(CliError::BadPrefix(prefix));
            }
            let bytes = load_file(&file)?;
            let model = Model::load(bytes.as_bytes()).map_err(file_err(&file))?;
            let source = file.display().to_string();
            let text = if rust {
                weights_tool::model_header::rust_consts(&model, bytes.as_bytes(), &source)
            } else {
                weights_tool::model_header::c_header(&model, bytes.as_bytes(), &prefix, &source)
            };
            match out {
                Some(o) => std::fs::write(&o, text).map_err(file_err(&o))?,
                None => print!("{text}"),
            }
            Ok(true)
        }
        Cmd::Conform { file, cases, tol } => conform(&file, &cases, tol),
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
