//! Test/bench helper: builds synthetic `.sfw` files (random weights, any configuration)
//! with the runtime's own canonical tensor list. Independent of weights-tool.
#![allow(dead_code)]

use structformer_runtime::format::{
    DType, FileHeader, NetworkConfig, NetworkKind, Shape, TensorEntry, TypeDesc, TypeKind,
    FORMAT_VERSION, MAGIC, PREAMBLE_LEN,
};
use structformer_runtime::weights::for_each_tensor;

pub struct Rng(pub u64);
impl Rng {
    pub fn next_u32(&mut self) -> u32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 33) as u32
    }
    /// Uniform in [-1, 1).
    pub fn uni(&mut self) -> f32 {
        (self.next_u32() as f32 / 1073741824.0) - 1.0
    }
}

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

pub const TOKENS: [&str; 12] = [
    "PAD",
    "CLS",
    "shape:MASK",
    "shape:circle",
    "shape:line",
    "radius:MASK",
    "radius:less",
    "radius:greater",
    "radius:0",
    "radius:1",
    "radius:2",
    "color:red",
];

fn enc<T: serde::Serialize>(v: &T, out: &mut Vec<u8>) {
    let mut buf = vec![0u8; 4096];
    let s = postcard::to_slice(v, &mut buf).expect("encode");
    out.extend_from_slice(s);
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
    let comparators = ["less", "greater"];
    let types = [
        TypeDesc {
            name: "shape",
            kind: TypeKind::Discrete,
        },
        TypeDesc {
            name: "radius",
            kind: TypeKind::Continuous {
                min: 0.0,
                max: 0.3,
                bins: 3,
            },
        },
        TypeDesc {
            name: "color",
            kind: TypeKind::Discrete,
        },
    ];
    let header = |start: u64| -> (Vec<u8>, Vec<u64>) {
        let mut h = Vec::new();
        let fh = FileHeader {
            producer: "runtime tests",
            comparator_as_mask: true,
            n_networks: nets.len() as u32,
            n_comparators: if with_vocab { 2 } else { 0 },
            n_types: if with_vocab { 3 } else { 0 },
            n_tokens: if with_vocab { TOKENS.len() as u32 } else { 0 },
            n_tensors: tensors.len() as u32,
        };
        enc(&fh, &mut h);
        for n in nets {
            enc(n, &mut h);
        }
        if with_vocab {
            for c in comparators {
                enc(&c, &mut h);
            }
            for t in &types {
                enc(t, &mut h);
            }
            for t in TOKENS {
                enc(&t, &mut h);
            }
        }
        let mut offs = Vec::new();
        let mut off = start;
        for (name, shape, data) in tensors {
            off = off.div_ceil(64) * 64;
            let e = TensorEntry {
                name,
                dtype: DType::F32,
                shape: Shape::new(shape).unwrap(),
                offset: off,
                len: data.len() as u64 * 4,
            };
            enc(&e, &mut h);
            offs.push(off);
            off += data.len() as u64 * 4;
        }
        (h, offs)
    };
    let mut start = 64u64;
    let (h, offs) = loop {
        let (h, o) = header(start);
        let need = (PREAMBLE_LEN as u64 + h.len() as u64).div_ceil(64) * 64;
        if need == start {
            break (h, o);
        }
        start = need;
    };
    let end = tensors
        .iter()
        .zip(&offs)
        .map(|((_, _, d), o)| o + d.len() as u64 * 4)
        .max()
        .unwrap_or(start)
        .max(start);
    let mut out = vec![0u8; end as usize];
    out[..8].copy_from_slice(&MAGIC);
    out[8..12].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
    out[12..16].copy_from_slice(&(h.len() as u32).to_le_bytes());
    out[16..24].copy_from_slice(&end.to_le_bytes());
    out[32..32 + h.len()].copy_from_slice(&h);
    for ((_, _, d), &o) in tensors.iter().zip(&offs) {
        for (i, v) in d.iter().enumerate() {
            let p = o as usize + 4 * i;
            out[p..p + 4].copy_from_slice(&v.to_le_bytes());
        }
    }
    reseal(&mut out);
    out
}

/// Recomputes the CRC after an edit.
pub fn reseal(b: &mut [u8]) {
    let crc = structformer_runtime::crc32::crc32(&b[PREAMBLE_LEN..]);
    b[24..28].copy_from_slice(&crc.to_le_bytes());
}

/// 64-byte aligned copy of `b` (the runtime requires 4-byte alignment for in-place use).
pub struct Aligned {
    words: Vec<[u64; 8]>,
    len: usize,
    shift: usize,
}
impl Aligned {
    pub fn new(b: &[u8]) -> Self {
        Self::with_shift(b, 0)
    }
    /// Places the bytes `shift` bytes after a 64-byte boundary (to test misalignment).
    pub fn with_shift(b: &[u8], shift: usize) -> Self {
        let mut a = Aligned {
            words: vec![[0u64; 8]; (b.len() + shift).div_ceil(64) + 1],
            len: b.len(),
            shift,
        };
        a.bytes_mut()[..b.len()].copy_from_slice(b);
        a
    }
    fn bytes_mut(&mut self) -> &mut [u8] {
        let p = self.words.as_mut_ptr() as *mut u8;
        unsafe { std::slice::from_raw_parts_mut(p.add(self.shift), self.len) }
    }
    pub fn bytes(&self) -> &[u8] {
        let p = self.words.as_ptr() as *const u8;
        unsafe { std::slice::from_raw_parts(p.add(self.shift), self.len) }
    }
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
