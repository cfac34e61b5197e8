//! Original StructFormer checkpoints (contract appendix names) -> `.sfw` runtime tensors.
//!
//! * Every BatchNorm is folded into its preceding conv/linear (`bn1` -> `conv1`,
//!   `gather_local_*.bn1` -> `.conv1`, `pt_last.bn1/bn2` -> `conv1/conv2`,
//!   `saK.after_norm` -> `saK.trans_conv`, `conv_fuse.1` -> `conv_fuse.0`, `bn6` -> `linear1`),
//!   creating biases where the conv/linear had none.
//! * 1x1 conv weights `[out][in][1]` become `[out][in]`.
//! * `saK.q_conv` / `saK.k_conv` (one shared matrix) are stored once as `saK.qk_conv`.
//! * Dropped: `num_batches_tracked`, the samplers' unused `linear2`, and the selection
//!   network's unused `mlp.encode_position`.
//!
//! Every key of the original layout must be present with its exact shape, and no other key
//! may appear; all problems are reported together.

use std::collections::{BTreeMap, BTreeSet};

use structformer_runtime::format::{NetworkConfig, NetworkKind, TypeKind};

use crate::checkpoint::{StateDict, Tensor, TensorData};
use crate::config::ModelDirConfig;
use crate::fold::{fold_bn, BatchNorm};
use crate::quant::Quant;
use crate::sfw_writer::{write_sfw_quant, NetworkSection, VocabSection, WriteError};
use crate::vocab::{VocabKind, Vocabulary};

/// One original model directory, already read.
#[derive(Debug, Clone)]
pub struct ModelDirInput {
    pub state_dict: StateDict,
    pub config: ModelDirConfig,
    /// The vocabulary (`type_vocabs*.json`); `None` stores no vocabulary (no tokenizer).
    pub vocab: Option<Vocabulary>,
}

/// Conversion options.
#[derive(Debug, Clone, Copy)]
pub struct ConvertOptions {
    /// Tokenizer compatibility flag stored in the file (`true`: original comparator->MASK quirk).
    pub comparator_as_mask: bool,
    /// Storage of the linear-layer matrices (embeddings, norms, biases stay f32).
    pub quant: Quant,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        ConvertOptions {
            comparator_as_mask: true,
            quant: Quant::F32,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    #[error("no model directory given")]
    NoInput,
    #[error("model.name {0:?} is neither `structformer` nor `object_selection_network`")]
    UnknownModel(String),
    #[error("two model directories of the same network ({0:?})")]
    Duplicate(NetworkKind),
    #[error("config: {0}")]
    Config(String),
    #[error(
        "{network:?} checkpoint does not match the original layout:{}{}{}",
        fmt_list("\n  missing", missing),
        fmt_list("\n  unexpected", unexpected),
        fmt_list("\n  misshapen", misshapen)
    )]
    Layout {
        network: NetworkKind,
        missing: Vec<String>,
        unexpected: Vec<String>,
        misshapen: Vec<String>,
    },
    #[error("{network:?}: {msg}")]
    Tensor { network: NetworkKind, msg: String },
    #[error("the two networks' vocabularies differ; a file holds one vocabulary")]
    VocabMismatch,
    #[error("{network:?}: word_embeddings has {rows} rows but the vocabulary has {tokens} tokens")]
    VocabSize {
        network: NetworkKind,
        rows: usize,
        tokens: usize,
    },
    #[error(transparent)]
    Write(#[from] WriteError),
}

fn fmt_list(title: &str, v: &[String]) -> String {
    if v.is_empty() {
        String::new()
    } else {
        format!("{title} ({}): {}", v.len(), v.join(", "))
    }
}

/// Converts one or two model directories (selection and/or pose) into one `.sfw` file.
pub fn convert(dirs: &[ModelDirInput]) -> Result<Vec<u8>, ConvertError> {
    convert_with(dirs, ConvertOptions::default())
}

/// [`convert`] with options.
pub fn convert_with(dirs: &[ModelDirInput], opts: ConvertOptions) -> Result<Vec<u8>, ConvertError> {
    let (sections, vs) = convert_sections(dirs, opts)?;
    write_file(&sections, &vs, opts.quant)
}

/// Writes converted sections (from [`convert_sections`]) as a `.sfw` file.
pub fn write_file(
    sections: &[NetworkSection],
    vocab: &VocabSection,
    quant: Quant,
) -> Result<Vec<u8>, ConvertError> {
    let producer = concat!("weights-tool ", env!("CARGO_PKG_VERSION"));
    Ok(write_sfw_quant(producer, sections, vocab, quant)?)
}

/// The runtime tensors (f32, BatchNorms folded) and vocabulary of the converted file, before
/// writing (measurements transform these, e.g. `quant::fake_quantize`).
pub fn convert_sections(
    dirs: &[ModelDirInput],
    opts: ConvertOptions,
) -> Result<(Vec<NetworkSection>, VocabSection), ConvertError> {
    if dirs.is_empty() {
        return Err(ConvertError::NoInput);
    }
    let mut sections = Vec::new();
    let mut vocab: Option<&Vocabulary> = None;
    let mut kinds = BTreeSet::new();
    for d in dirs {
        let sec = convert_network(d)?;
        let k = sec.config.kind;
        if !kinds.insert(format!("{k:?}")) {
            return Err(ConvertError::Duplicate(k));
        }
        if let Some(v) = &d.vocab {
            if v.tokens.len() != sec.config.vocab_size as usize {
                return Err(ConvertError::VocabSize {
                    network: k,
                    rows: sec.config.vocab_size as usize,
                    tokens: v.tokens.len(),
                });
            }
            match vocab {
                Some(prev) if prev != v => return Err(ConvertError::VocabMismatch),
                _ => vocab = Some(v),
            }
        }
        sections.push(sec);
    }
    let vs = match vocab {
        None => VocabSection {
            comparator_as_mask: opts.comparator_as_mask,
            ..Default::default()
        },
        Some(v) => VocabSection {
            comparator_as_mask: opts.comparator_as_mask,
            comparators: v.comparators.clone(),
            types: v
                .types
                .iter()
                .map(|t| {
                    let k = match &t.kind {
                        VocabKind::Discrete(_) => TypeKind::Discrete,
                        VocabKind::Continuous { min, max, bins } => TypeKind::Continuous {
                            min: *min,
                            max: *max,
                            bins: *bins,
                        },
                    };
                    (t.name.clone(), k)
                })
                .collect(),
            tokens: v.tokens.clone(),
        },
    };
    Ok((sections, vs))
}

/// Expected original keys with shapes; `int` marks int64 `num_batches_tracked`.
fn original_layout(
    kind: NetworkKind,
    c_in: usize,
    layers: usize,
    ff: usize,
    vocab: usize,
    pos_rows: usize,
) -> Vec<(String, Vec<usize>, bool)> {
    let mut v: Vec<(String, Vec<usize>, bool)> = Vec::new();
    let mut f = |n: String, s: &[usize]| v.push((n, s.to_vec(), false));
    let oe = "object_encoder";
    let bn = |f: &mut dyn FnMut(String, &[usize]), p: &str, c: usize| {
        for s in ["weight", "bias", "running_mean", "running_var"] {
            f(format!("{p}.{s}"), &[c]);
        }
    };
    f(format!("{oe}.conv1.weight"), &[64, c_in, 1]);
    bn(&mut f, &format!("{oe}.bn1"), 64);
    for g in ["gather_local_0", "gather_local_1"] {
        f(format!("{oe}.{g}.conv1.weight"), &[64, 128, 1]);
        bn(&mut f, &format!("{oe}.{g}.bn1"), 64);
    }
    f(format!("{oe}.pt_last.conv1.weight"), &[64, 64, 1]);
    f(format!("{oe}.pt_last.conv2.weight"), &[64, 64, 1]);
    bn(&mut f, &format!("{oe}.pt_last.bn1"), 64);
    bn(&mut f, &format!("{oe}.pt_last.bn2"), 64);
    for sa in ["sa1", "sa2"] {
        let p = format!("{oe}.pt_last.{sa}");
        f(format!("{p}.q_conv.weight"), &[16, 64, 1]);
        f(format!("{p}.k_conv.weight"), &[16, 64, 1]);
        f(format!("{p}.v_conv.weight"), &[64, 64, 1]);
        f(format!("{p}.v_conv.bias"), &[64]);
        f(format!("{p}.trans_conv.weight"), &[64, 64, 1]);
        f(format!("{p}.trans_conv.bias"), &[64]);
        bn(&mut f, &format!("{p}.after_norm"), 64);
    }
    f(format!("{oe}.conv_fuse.0.weight"), &[256, 192, 1]);
    bn(&mut f, &format!("{oe}.conv_fuse.1"), 256);
    f(format!("{oe}.linear1.weight"), &[256, 256]);
    bn(&mut f, &format!("{oe}.bn6"), 256);
    f(format!("{oe}.linear2.weight"), &[256, 256]);
    f(format!("{oe}.linear2.bias"), &[256]);
    let lin = |f: &mut dyn FnMut(String, &[usize]), p: &str, o: usize, i: usize| {
        f(format!("{p}.weight"), &[o, i]);
        f(format!("{p}.bias"), &[o]);
    };
    let ln = |f: &mut dyn FnMut(String, &[usize]), p: &str, c: usize| {
        f(format!("{p}.weight"), &[c]);
        f(format!("{p}.bias"), &[c]);
    };
    lin(&mut f, "mlp.encode_position.0", 256, 3);
    ln(&mut f, "mlp.encode_position.1", 256);
    lin(&mut f, "mlp.encode_position.3", 256, 256);
    ln(&mut f, "mlp.encode_position.4", 256);
    let fc_in = if kind == NetworkKind::Pose { 512 } else { 256 };
    lin(&mut f, "mlp.fc_block.0", 480, fc_in);
    ln(&mut f, "mlp.fc_block.1", 480);
    lin(&mut f, "mlp.fc_block.3", 480, 480);
    ln(&mut f, "mlp.fc_block.4", 480);
    lin(&mut f, "mlp.fc_block.6", 240, 480);
    let attn = |f: &mut dyn FnMut(String, &[usize]), p: &str| {
        f(format!("{p}.in_proj_weight"), &[768, 256]);
        f(format!("{p}.in_proj_bias"), &[768]);
        f(format!("{p}.out_proj.weight"), &[256, 256]);
        f(format!("{p}.out_proj.bias"), &[256]);
    };
    let enc_layer = |f: &mut dyn FnMut(String, &[usize]), p: &str| {
        attn(f, &format!("{p}.self_attn"));
        lin(f, &format!("{p}.linear1"), ff, 256);
        lin(f, &format!("{p}.linear2"), 256, ff);
        ln(f, &format!("{p}.norm1"), 256);
        ln(f, &format!("{p}.norm2"), 256);
    };
    match kind {
        NetworkKind::Pose => {
            lin(&mut f, "position_encoder.0", 120, 12);
            f("start_token_embeddings.weight".into(), &[1, 240]);
            lin(&mut f, "point_cloud_downscale", 120, 240);
            f("word_embeddings.weight".into(), &[vocab, 240]);
            f("token_type_embeddings.weight".into(), &[4, 8]);
            f("position_embeddings.weight".into(), &[pos_rows, 8]);
            for i in 0..layers {
                enc_layer(&mut f, &format!("encoder.encoder.layers.{i}"));
            }
            ln(&mut f, "encoder.encoder.norm", 256);
            for i in 0..layers {
                let p = format!("encoder.decoder.layers.{i}");
                attn(&mut f, &format!("{p}.self_attn"));
                attn(&mut f, &format!("{p}.multihead_attn"));
                lin(&mut f, &format!("{p}.linear1"), ff, 256);
                lin(&mut f, &format!("{p}.linear2"), 256, ff);
                ln(&mut f, &format!("{p}.norm1"), 256);
                ln(&mut f, &format!("{p}.norm2"), 256);
                ln(&mut f, &format!("{p}.norm3"), 256);
            }
            ln(&mut f, "encoder.decoder.norm", 256);
            for h in ["struct_dist", "obj_dist"] {
                lin(&mut f, &format!("{h}.linear"), 256, 256);
                lin(&mut f, &format!("{h}.linear2"), 256, 256);
                lin(&mut f, &format!("{h}.predict"), 9, 256);
            }
        }
        NetworkKind::Selection => {
            f("word_embeddings.weight".into(), &[vocab, 240]);
            f("token_type_embeddings.weight".into(), &[2, 8]);
            f("position_embeddings.weight".into(), &[pos_rows, 8]);
            for i in 0..layers {
                enc_layer(&mut f, &format!("encoder.layers.{i}"));
            }
            lin(&mut f, "rearrange_object_fier.0", 256, 256);
            ln(&mut f, "rearrange_object_fier.1", 256);
            lin(&mut f, "rearrange_object_fier.3", 128, 256);
            ln(&mut f, "rearrange_object_fier.4", 128);
            lin(&mut f, "rearrange_object_fier.6", 1, 128);
        }
    }
    // num_batches_tracked of every BatchNorm (int64 scalars)
    let bns: Vec<String> = v
        .iter()
        .filter(|(n, _, _)| n.ends_with(".running_var"))
        .map(|(n, _, _)| n.trim_end_matches(".running_var").to_string())
        .collect();
    for b in bns {
        v.push((format!("{b}.num_batches_tracked"), vec![], true));
    }
    v
}

fn req(c: Option<usize>, what: &str) -> Result<usize, ConvertError> {
    c.ok_or_else(|| ConvertError::Config(format!("dataset.{what} missing")))
}

fn dim0(sd: &StateDict, name: &str, network: NetworkKind) -> Result<usize, ConvertError> {
    sd.get(name)
        .and_then(|t| t.shape.first().copied())
        .ok_or_else(|| ConvertError::Layout {
            network,
            missing: vec![name.to_string()],
            unexpected: vec![],
            misshapen: vec![],
        })
}

fn dim(sd: &StateDict, name: &str, i: usize) -> Option<usize> {
    sd.get(name).and_then(|t| t.shape.get(i).copied())
}

fn u32c(v: usize, what: &str) -> Result<u32, ConvertError> {
    u32::try_from(v).map_err(|_| ConvertError::Config(format!("{what} = {v} too large")))
}

fn convert_network(d: &ModelDirInput) -> Result<NetworkSection, ConvertError> {
    let m = &d.config.model;
    let kind = match m.name.as_str() {
        "structformer" => NetworkKind::Pose,
        "object_selection_network" => NetworkKind::Selection,
        other => return Err(ConvertError::UnknownModel(other.to_string())),
    };
    let sd = &d.state_dict;
    let vocab = dim0(sd, "word_embeddings.weight", kind)?;
    let pos_rows = dim0(sd, "position_embeddings.weight", kind)?;
    let use_rgb = match kind {
        NetworkKind::Selection => true,
        NetworkKind::Pose => !m.ignore_rgb.unwrap_or(false),
    };
    let c_in = if use_rgb { 6 } else { 3 };
    let layout = original_layout(
        kind,
        c_in,
        m.encoder_num_layers,
        m.encoder_hidden_dim,
        vocab,
        pos_rows,
    );
    check_layout(kind, sd, &layout)?;
    let config = network_config(d, kind, use_rgb, vocab, pos_rows)?;
    let _ = dim(sd, "object_encoder.conv1.weight", 1);
    let mut t = Tensors {
        kind,
        sd,
        out: BTreeMap::new(),
    };
    t.fold_object_encoder(c_in)?;
    // Everything else passes through unchanged, minus what the runtime does not use.
    let folded_or_dropped = |n: &str| -> bool {
        n.starts_with("object_encoder.")
            && n != "object_encoder.linear2.weight"
            && n != "object_encoder.linear2.bias"
            || n.ends_with(".num_batches_tracked")
            || n.starts_with("struct_dist.linear2.")
            || n.starts_with("obj_dist.linear2.")
            || (kind == NetworkKind::Selection && n.starts_with("mlp.encode_position."))
    };
    for (name, shape, int) in &layout {
        if *int || folded_or_dropped(name) {
            continue;
        }
        let v = t.f32s(name)?.to_vec();
        t.put(name, shape, v);
    }
    Ok(NetworkSection {
        config,
        tensors: t.out,
    })
}

/// Every tensor of the original layout present with its shape and dtype, and nothing else;
/// all problems reported at once.
fn check_layout(
    kind: NetworkKind,
    sd: &BTreeMap<String, Tensor>,
    layout: &[(String, Vec<usize>, bool)],
) -> Result<(), ConvertError> {
    let expected: BTreeMap<&str, (&Vec<usize>, bool)> = layout
        .iter()
        .map(|(n, s, i)| (n.as_str(), (s, *i)))
        .collect();
    let mut missing = Vec::new();
    let mut misshapen = Vec::new();
    for (name, (shape, int)) in &expected {
        match sd.get(*name) {
            None => missing.push(name.to_string()),
            Some(t) => {
                let dtype_ok = matches!(
                    (&t.data, int),
                    (TensorData::I64(_), true) | (TensorData::F32(_), false)
                );
                if &t.shape != *shape || !dtype_ok || t.numel() != shape.iter().product::<usize>() {
                    let dt = if matches!(t.data, TensorData::I64(_)) {
                        "int64"
                    } else {
                        "float32"
                    };
                    misshapen.push(format!(
                        "{name} {:?} {dt} (expected {:?}{})",
                        t.shape,
                        shape,
                        if *int { " int64" } else { "" }
                    ));
                }
            }
        }
    }
    let unexpected: Vec<String> = sd
        .keys()
        .filter(|k| !expected.contains_key(k.as_str()))
        .cloned()
        .collect();
    if !missing.is_empty() || !unexpected.is_empty() || !misshapen.is_empty() {
        return Err(ConvertError::Layout {
            network: kind,
            missing,
            unexpected,
            misshapen,
        });
    }
    Ok(())
}

/// The runtime's configuration of one network from its `config.yaml` and state dict sizes.
fn network_config(
    d: &ModelDirInput,
    kind: NetworkKind,
    use_rgb: bool,
    vocab: usize,
    pos_rows: usize,
) -> Result<NetworkConfig, ConvertError> {
    let m = &d.config.model;
    let ds = &d.config.dataset;
    let (max_objects, max_other) = match kind {
        NetworkKind::Selection => (req(ds.max_num_all_objects, "max_num_all_objects")?, 0),
        NetworkKind::Pose => (
            req(ds.max_num_objects, "max_num_objects")?,
            req(ds.max_num_other_objects, "max_num_other_objects")?,
        ),
    };
    let (sd_p, od_p) = match kind {
        NetworkKind::Selection => (0.0, 0.0),
        NetworkKind::Pose => (
            m.structure_dropout.unwrap_or(0.0),
            m.object_dropout.unwrap_or(0.0),
        ),
    };
    Ok(NetworkConfig {
        kind,
        num_layers: u32c(m.encoder_num_layers, "encoder_num_layers")?,
        num_heads: u32c(m.num_attention_heads, "num_attention_heads")?,
        d_model: 256,
        ff_dim: u32c(m.encoder_hidden_dim, "encoder_hidden_dim")?,
        encoder_dropout: m.encoder_dropout as f32,
        structure_dropout: sd_p as f32,
        object_dropout: od_p as f32,
        num_pts: u32c(req(ds.num_pts, "num_pts")?, "num_pts")?,
        use_rgb,
        pct_samples: [128, 32],
        pct_neighbours: [32, 16],
        max_objects: u32c(max_objects, "max objects")?,
        max_other_objects: u32c(max_other, "max_num_other_objects")?,
        sentence_len: if kind == NetworkKind::Selection { 9 } else { 5 },
        vocab_size: u32c(vocab, "vocabulary size")?,
        position_rows: u32c(pos_rows, "position_embeddings rows")?,
    })
}

/// The converted tensors of one network, read from its state dict.
struct Tensors<'s> {
    kind: NetworkKind,
    sd: &'s BTreeMap<String, Tensor>,
    out: BTreeMap<String, (Vec<u32>, Vec<f32>)>,
}

impl<'s> Tensors<'s> {
    fn f32s(&self, name: &str) -> Result<&'s [f32], ConvertError> {
        match self.sd.get(name).map(|t: &Tensor| &t.data) {
            Some(TensorData::F32(v)) => Ok(v.as_slice()),
            _ => Err(ConvertError::Tensor {
                network: self.kind,
                msg: format!("{name} missing or not float"),
            }),
        }
    }

    fn put(&mut self, name: &str, shape: &[usize], data: Vec<f32>) {
        self.out.insert(
            format!("{}{name}", self.kind.prefix()),
            (shape.iter().map(|&v| v as u32).collect(), data),
        );
    }

    /// `w` (`o x i`, optional bias `b`) with the BatchNorm `bnp` that follows it folded in.
    fn fold(
        &self,
        w: &str,
        o: usize,
        i: usize,
        b: Option<&str>,
        bnp: &str,
    ) -> Result<(Vec<f32>, Vec<f32>), ConvertError> {
        let bias = match b {
            Some(b) => Some(self.f32s(b)?),
            None => None,
        };
        let bn = BatchNorm {
            weight: self.f32s(&format!("{bnp}.weight"))?,
            bias: self.f32s(&format!("{bnp}.bias"))?,
            running_mean: self.f32s(&format!("{bnp}.running_mean"))?,
            running_var: self.f32s(&format!("{bnp}.running_var"))?,
        };
        fold_bn(self.f32s(w)?, o, i, bias, &bn).map_err(|e| ConvertError::Tensor {
            network: self.kind,
            msg: format!("{w}: {e}"),
        })
    }

    /// [`Tensors::fold`] of `{src}.weight` and `bnp` stored as `{dst}.weight` and `.bias`.
    fn put_folded(
        &mut self,
        dst: &str,
        src: &str,
        o: usize,
        i: usize,
        b: Option<&str>,
        bnp: &str,
    ) -> Result<(), ConvertError> {
        let (wf, bf) = self.fold(&format!("{src}.weight"), o, i, b, bnp)?;
        self.put(&format!("{dst}.weight"), &[o, i], wf);
        self.put(&format!("{dst}.bias"), &[o], bf);
        Ok(())
    }

    /// The point cloud encoder with every BatchNorm folded into the layer before it and the
    /// offset attention's shared q/k matrix stored once.
    fn fold_object_encoder(&mut self, c_in: usize) -> Result<(), ConvertError> {
        let oe = "object_encoder";
        let conv1 = format!("{oe}.conv1");
        self.put_folded(&conv1, &conv1, 64, c_in, None, &format!("{oe}.bn1"))?;
        for g in ["gather_local_0", "gather_local_1"] {
            let c = format!("{oe}.{g}.conv1");
            self.put_folded(&c, &c, 64, 128, None, &format!("{oe}.{g}.bn1"))?;
        }
        for (conv, bn) in [("conv1", "bn1"), ("conv2", "bn2")] {
            let c = format!("{oe}.pt_last.{conv}");
            self.put_folded(&c, &c, 64, 64, None, &format!("{oe}.pt_last.{bn}"))?;
        }
        for sa in ["sa1", "sa2"] {
            let p = format!("{oe}.pt_last.{sa}");
            let q = self.f32s(&format!("{p}.q_conv.weight"))?;
            let k = self.f32s(&format!("{p}.k_conv.weight"))?;
            if q != k {
                return Err(ConvertError::Tensor {
                    network: self.kind,
                    msg: format!(
                        "{p}: q_conv and k_conv differ; the architecture shares one matrix"
                    ),
                });
            }
            self.put(&format!("{p}.qk_conv.weight"), &[16, 64], q.to_vec());
            let v = self.f32s(&format!("{p}.v_conv.weight"))?.to_vec();
            self.put(&format!("{p}.v_conv.weight"), &[64, 64], v);
            let vb = self.f32s(&format!("{p}.v_conv.bias"))?.to_vec();
            self.put(&format!("{p}.v_conv.bias"), &[64], vb);
            let t = format!("{p}.trans_conv");
            let tb = format!("{t}.bias");
            self.put_folded(&t, &t, 64, 64, Some(&tb), &format!("{p}.after_norm"))?;
        }
        let (wf, bf) = self.fold(
            &format!("{oe}.conv_fuse.0.weight"),
            256,
            192,
            None,
            &format!("{oe}.conv_fuse.1"),
        )?;
        self.put(&format!("{oe}.conv_fuse.weight"), &[256, 192], wf);
        self.put(&format!("{oe}.conv_fuse.bias"), &[256], bf);
        let l1 = format!("{oe}.linear1");
        self.put_folded(&l1, &l1, 256, 256, None, &format!("{oe}.bn6"))
    }
}

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    use super::*;
    use crate::checkpoint::read_checkpoint;
    use crate::config::read_config;
    use crate::vocab::read_vocab;

    fn golden_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden")
    }

    fn load_dir(name: &str) -> ModelDirInput {
        let d = golden_dir().join(name);
        ModelDirInput {
            state_dict: read_checkpoint(&d.join("model.tar")).unwrap().state_dict,
            config: read_config(&d.join("config.yaml")).unwrap(),
            vocab: Some(read_vocab(&d.join("type_vocabs.json")).unwrap()),
        }
    }

    #[test]
    fn layout_errors_list_everything() {
        let mut d = load_dir("selection");
        d.state_dict.remove("encoder.layers.0.norm1.weight");
        d.state_dict.remove("rearrange_object_fier.6.bias");
        d.state_dict.insert(
            "bogus".into(),
            Tensor {
                shape: vec![1],
                data: TensorData::F32(vec![0.0]),
            },
        );
        d.state_dict.get_mut("mlp.fc_block.0.bias").unwrap().shape = vec![1, 480];
        match convert(&[d]) {
            Err(ConvertError::Layout {
                missing,
                unexpected,
                misshapen,
                ..
            }) => {
                assert_eq!(missing.len(), 2, "{missing:?}");
                assert_eq!(unexpected, vec!["bogus".to_string()]);
                assert_eq!(misshapen.len(), 1);
            }
            other => panic!("{other:?}"),
        }
    }
}
