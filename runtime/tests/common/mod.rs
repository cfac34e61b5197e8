//! Test helper: builds synthetic `.sfw` files (random weights, any configuration) with the
//! runtime's own canonical tensor list, through weights-tool's writer
//! (`write_sfw_unchecked`, so that tests can also write files the loader must refuse).
#![allow(dead_code)]

use structformer_runtime::format::{NetworkConfig, NetworkKind};
use structformer_runtime::nets::for_each_tensor;
/// The runtime tests' generator (synthetic weights and clouds).
pub use test_support::Lcg as Rng;
pub use weights_tool::sfw_edit::reseal;
pub use weights_tool::sfw_writer::AlignedBytes;
use weights_tool::sfw_writer::{write_sfw_unchecked, VocabSection};

pub fn config(kind: NetworkKind, layers: u32, ff: u32, num_pts: u32) -> NetworkConfig {
    NetworkConfig {
        kind,
        num_layers: layers,
        num_heads: 8,
        d_model: 256,
        ff_dim: ff,
        encoder_dropout: 0.0,
        structure_dropout: if kind == NetworkKind::Pose { 0.5 } else { 0.0 },
        object_dropout: if kind == NetworkKind::Pose { 0.1 } else { 0.0 },
        num_pts,
        use_rgb: kind == NetworkKind::Selection,
        pct_samples: [128, 32],
        pct_neighbours: [32, 16],
        max_objects: if kind == NetworkKind::Selection {
            11
        } else {
            7
        },
        max_other_objects: if kind == NetworkKind::Selection { 0 } else { 5 },
        sentence_len: if kind == NetworkKind::Selection { 9 } else { 5 },
        vocab_size: 12,
        position_rows: if kind == NetworkKind::Selection {
            11
        } else {
            7
        },
    }
}

/// The original configuration: 8 layers, ff 32 (selection) / 512 (pose), 1024 points.
pub fn original_configs() -> [NetworkConfig; 2] {
    [
        config(NetworkKind::Selection, 8, 32, 1024),
        config(NetworkKind::Pose, 8, 512, 1024),
    ]
}

/// Writes a file with the given networks and random weights (scaled by 1/sqrt(fan_in);
/// LayerNorm gammas around 1). `seed` varies the weights.
pub fn build(nets: &[NetworkConfig], seed: u64) -> Vec<u8> {
    let mut rng = Rng(seed);
    let mut tensors: Vec<(String, Vec<u32>, Vec<f32>)> = Vec::new();
    for cfg in nets {
        for_each_tensor(cfg, &mut |name, shape| {
            let n: usize = shape.iter().map(|&v| v as usize).product();
            let fan_in = if shape.len() == 2 {
                shape[1] as f32
            } else {
                1.0
            };
            let norm_like = shape.len() == 1
                && (name.contains("norm")
                    || name.contains("fier.1")
                    || name.contains("fier.4")
                    || name.contains("fc_block.1")
                    || name.contains("fc_block.4")
                    || name.contains("encode_position.1")
                    || name.contains("encode_position.4"));
            let data: Vec<f32> = (0..n)
                .map(|_| {
                    let u = rng.uni();
                    if norm_like && name.ends_with("weight") {
                        1.0 + 0.1 * u
                    } else if shape.len() == 1 {
                        0.05 * u
                    } else {
                        u * 1.7 / fan_in.sqrt()
                    }
                })
                .collect();
            tensors.push((name.to_string(), shape.to_vec(), data));
            Ok(())
        })
        .unwrap();
    }
    write(nets, &tensors, true)
}

pub fn write(
    nets: &[NetworkConfig],
    tensors: &[(String, Vec<u32>, Vec<f32>)],
    with_vocab: bool,
) -> Vec<u8> {
    let vocab = if with_vocab {
        VocabSection {
            comparator_as_mask: true,
            comparators: test_support::vocab::comparators(),
            types: test_support::vocab::types(),
            tokens: test_support::vocab::tokens(),
        }
    } else {
        VocabSection {
            comparator_as_mask: true,
            ..VocabSection::default()
        }
    };
    write_sfw_unchecked("runtime tests", nets, &vocab, tensors).expect("encode")
}

/// A synthetic object: `n` points on a noisy ellipsoid around `c`, colours in [0, 1].
pub fn object(rng: &mut Rng, n: usize, c: [f32; 3], r: f32) -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
    let mut xyz = Vec::with_capacity(n);
    let mut rgb = Vec::with_capacity(n);
    for _ in 0..n {
        xyz.push([
            c[0] + r * rng.uni(),
            c[1] + r * rng.uni(),
            c[2] + 0.5 * r * rng.uni(),
        ]);
        rgb.push([
            0.5 + 0.5 * rng.uni(),
            0.5 + 0.5 * rng.uni(),
            0.5 + 0.5 * rng.uni(),
        ]);
    }
    (xyz, rgb)
}
