//! Valid starting points the mutators work from: a small two-network model (f32, f16 and
//! int8), input descriptions, checkpoints and link messages.

use std::collections::BTreeMap;

use structformer_runtime::format::{NetworkConfig, NetworkKind};
use structformer_runtime::nets::for_each_tensor_role;
use structformer_runtime::weights::TensorRole;
use weights_tool::quant::Quant;
use weights_tool::sfw_writer::{write_sfw_quant, NetworkSection, VocabSection};

use crate::mutate::Rng;

/// Tokens of the seed model's vocabulary (id = index).
pub use test_support::vocab::TOKENS;

/// A small configuration (1 layer, 64 points) so one run takes milliseconds.
pub fn small_config(kind: NetworkKind) -> NetworkConfig {
    let sel = kind == NetworkKind::Selection;
    NetworkConfig {
        kind,
        num_layers: 1,
        num_heads: 8,
        d_model: 256,
        ff_dim: 16,
        encoder_dropout: 0.0,
        structure_dropout: if sel { 0.0 } else { 0.5 },
        object_dropout: if sel { 0.0 } else { 0.1 },
        num_pts: 64,
        use_rgb: sel,
        pct_samples: [32, 8],
        pct_neighbours: [8, 4],
        max_objects: if sel { 11 } else { 7 },
        max_other_objects: if sel { 0 } else { 5 },
        sentence_len: if sel { 9 } else { 5 },
        vocab_size: TOKENS.len() as u32,
        position_rows: if sel { 11 } else { 7 },
    }
}

/// Both networks of [`small_config`] with deterministic weights scaled like an initialised
/// network (so activations stay in a realistic range), stored as `quant`.
pub fn small_model(quant: Quant) -> Vec<u8> {
    let mut r = Rng(0x5eed);
    let mut sections = Vec::new();
    for kind in [NetworkKind::Selection, NetworkKind::Pose] {
        let config = small_config(kind);
        let mut tensors = BTreeMap::new();
        for_each_tensor_role(&config, &mut |name, shape, role| {
            let n: usize = shape.iter().map(|&d| d as usize).product();
            let fan_in = shape.last().copied().unwrap_or(1).max(1) as f32;
            let norm_gain =
                role == TensorRole::F32Only && name.contains("norm") && name.ends_with(".weight");
            let data = (0..n)
                .map(|_| {
                    let u = (r.next() >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
                    if norm_gain {
                        1.0 + 0.1 * u
                    } else {
                        2.0 * u / fan_in.sqrt()
                    }
                })
                .collect();
            tensors.insert(name.to_string(), (shape.to_vec(), data));
            Ok(())
        })
        .expect("canonical tensor list");
        sections.push(NetworkSection { config, tensors });
    }
    let vocab = VocabSection {
        comparator_as_mask: true,
        comparators: test_support::vocab::comparators(),
        types: test_support::vocab::types(),
        tokens: test_support::vocab::tokens(),
    };
    write_sfw_quant("structformer-fuzz seed", &sections, &vocab, quant).expect("seed model writes")
}

/// A stored (uncompressed) zip archive, as `torch.save` writes them.
pub fn zip(entries: &[(&str, &[u8])]) -> Vec<u8> {
    test_support::stored_zip(entries, 0)
}

/// A protocol-2 pickle of `{"model_state_dict": {name: tensor}, "epoch": 3}` with one
/// float storage per tensor, in the shape `torch.save` writes (globals, persistent ids,
/// `_rebuild_tensor_v2`, memo puts and gets).
pub fn state_dict_pickle(tensors: &[(&str, &[u32], &str, u32)]) -> Vec<u8> {
    let s = |p: &mut Vec<u8>, t: &str| {
        p.push(b'X');
        p.extend((t.len() as u32).to_le_bytes());
        p.extend(t.as_bytes());
    };
    let int = |p: &mut Vec<u8>, v: u32| {
        p.push(b'J');
        p.extend((v as i32).to_le_bytes());
    };
    let mut p = vec![0x80, 2, b'}', b'q', 0, b'('];
    s(&mut p, "epoch");
    int(&mut p, 3);
    s(&mut p, "model_state_dict");
    p.extend(b"ccollections\nOrderedDict\nq\x01)R");
    p.push(b'(');
    for (name, shape, key, numel) in tensors {
        s(&mut p, name);
        p.extend(b"ctorch._utils\n_rebuild_tensor_v2\n(");
        p.push(b'(');
        s(&mut p, "storage");
        p.extend(b"ctorch\nFloatStorage\n");
        s(&mut p, key);
        s(&mut p, "cpu");
        int(&mut p, *numel);
        p.extend(b"tQ");
        int(&mut p, 0);
        p.push(b'(');
        for d in *shape {
            int(&mut p, *d);
        }
        p.push(b't');
        p.push(b'(');
        let mut stride: Vec<u32> = Vec::new();
        let mut acc = 1;
        for d in shape.iter().rev() {
            stride.push(acc);
            acc *= d;
        }
        for st in stride.iter().rev() {
            int(&mut p, *st);
        }
        p.push(b't');
        p.push(0x89); // requires_grad False
        p.extend(b"ccollections\nOrderedDict\n)R");
        p.extend(b"tR");
    }
    p.extend(b"u"); // SETITEMS into the OrderedDict
    p.extend(b"u."); // SETITEMS into the top dict, STOP
    p
}

/// A small checkpoint archive with three tensors.
pub fn small_checkpoint() -> (Vec<u8>, Vec<(String, Vec<u8>)>) {
    let tensors: [(&str, &[u32], &str, u32); 3] = [
        ("linear.weight", &[4, 3], "0", 12),
        ("linear.bias", &[4], "1", 4),
        ("norm.weight", &[2, 2], "2", 4),
    ];
    let pkl = state_dict_pickle(&tensors);
    let storages: Vec<(String, Vec<u8>)> = tensors
        .iter()
        .map(|(_, _, key, n)| {
            (
                format!("archive/data/{key}"),
                (0..*n)
                    .flat_map(|i| (i as f32 * 0.25).to_le_bytes())
                    .collect(),
            )
        })
        .collect();
    (pkl, storages)
}

/// The archive around a (mutated) pickle.
pub fn checkpoint_archive(pkl: &[u8], storages: &[(String, Vec<u8>)]) -> Vec<u8> {
    let mut entries: Vec<(&str, &[u8])> =
        vec![("archive/data.pkl", pkl), ("archive/byteorder", b"little")];
    entries.extend(storages.iter().map(|(n, d)| (n.as_str(), d.as_slice())));
    zip(&entries)
}

/// `parts` with only the `kind` network, its tensors and their bytes (a smaller, faster
/// seed; offsets moved down with the data).
pub fn single_network(
    parts: &weights_tool::sfw_edit::SfwParts,
    kind: NetworkKind,
) -> weights_tool::sfw_edit::SfwParts {
    use structformer_runtime::format::DType;
    let mut p = parts.clone();
    p.networks.retain(|n| n.kind == kind);
    p.tensors.retain(|t| t.name.starts_with(kind.prefix()));
    let end = |t: &weights_tool::sfw_edit::Entry| match t.dtype {
        DType::I8RowScaled { scales_offset } => scales_offset + t.shape.dims[0] as u64 * 4,
        _ => t.offset + t.len,
    };
    let lo = p
        .tensors
        .iter()
        .map(|t| t.offset)
        .min()
        .unwrap_or(p.data_start);
    let hi = p.tensors.iter().map(end).max().unwrap_or(p.data_start);
    let shift = lo - p.data_start; // both multiples of 64
    p.data = p.data[(lo - p.data_start) as usize..(hi - p.data_start) as usize].to_vec();
    for t in &mut p.tensors {
        t.offset -= shift;
        if let DType::I8RowScaled { scales_offset } = &mut t.dtype {
            *scales_offset -= shift;
        }
    }
    p
}
