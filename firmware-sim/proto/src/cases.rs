//! Golden cases packed for the firmware, and the digest of their outputs.
//!
//! The host packs each case (tests/golden/) into a little-endian blob the firmware reads in
//! place (QEMU's loader puts it in memory); both run [`run_case`], the host on x86-64 and the
//! firmware on the Cortex-M, and compare [`run_case`]'s CRC-32 over the little-endian bytes of
//! every output: the selection logits, or per sample the structure pose then every object pose.
//!
//! Blob: `"SFGC"`, version 1, case count, then per case (all u32 unless noted, so every f32
//! stays 4-byte aligned): kind (0 selection, 1 pose), query objects, other objects, points
//! per object, flags (bit 0: query colours, bit 1: other colours), 9 sentence tokens (a pose
//! case uses the first 5), sampling (0 deterministic, 1 sampled), seed low, seed high,
//! samples, then the f32 clouds: query xyz, query rgb, other xyz, other rgb (those present).

use structformer_runtime::crc32::Crc32;
use structformer_runtime::{
    into_slice, Model, ObjectCloud, PoseOutput, PoseRequest, RunError, Sampling, MAX_OBJECTS,
};

pub const MAGIC: [u8; 4] = *b"SFGC";
pub const VERSION: u32 = 1;
const HEADER_WORDS: usize = 18;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CaseError {
    /// The blob is truncated, has a bad magic or version, or a field out of range.
    Blob(&'static str),
    Runtime(RunError),
    /// More samples asked than the caller's pose buffer holds.
    TooManySamples(usize),
}

impl core::fmt::Display for CaseError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CaseError::Blob(m) => write!(f, "case blob: {m}"),
            CaseError::Runtime(e) => write!(f, "runtime: {e}"),
            CaseError::TooManySamples(n) => write!(f, "{n} samples, the pose buffer holds fewer"),
        }
    }
}

/// One case, borrowing its clouds from the blob.
#[derive(Clone, Copy, Debug)]
pub struct Case<'a> {
    pub pose: bool,
    pub query: [ObjectCloud<'a>; MAX_OBJECTS],
    pub nq: usize,
    pub others: [ObjectCloud<'a>; MAX_OBJECTS],
    pub no: usize,
    pub sentence: [u32; 9],
    pub sampling: Sampling,
    pub samples: usize,
}

/// Iterates over the cases of a blob (`words`: the blob as little-endian u32 words).
pub struct Cases<'a> {
    words: &'a [u32],
    left: usize,
}

impl<'a> Cases<'a> {
    pub fn new(words: &'a [u32]) -> Result<Self, CaseError> {
        if words.len() < 3 || words[0] != u32::from_le_bytes(MAGIC) {
            return Err(CaseError::Blob("no SFGC magic"));
        }
        if words[1] != VERSION {
            return Err(CaseError::Blob("unknown version"));
        }
        Ok(Cases {
            words: &words[3..],
            left: words[2] as usize,
        })
    }

    pub fn len(&self) -> usize {
        self.left
    }

    pub fn is_empty(&self) -> bool {
        self.left == 0
    }
}

fn floats(words: &[u32]) -> &[[f32; 3]] {
    // SAFETY: u32 and f32 have the same size and alignment and every bit pattern is an f32;
    // `words.len()` is a multiple of 3 (checked by the caller), so the [f32; 3] slice covers
    // exactly the same bytes.
    unsafe { core::slice::from_raw_parts(words.as_ptr().cast::<[f32; 3]>(), words.len() / 3) }
}

impl<'a> Iterator for Cases<'a> {
    type Item = Result<Case<'a>, CaseError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        Some(self.parse())
    }
}

impl<'a> Cases<'a> {
    fn parse(&mut self) -> Result<Case<'a>, CaseError> {
        let w = self.words;
        let h = w
            .get(..HEADER_WORDS)
            .ok_or(CaseError::Blob("truncated case header"))?;
        let (kind, nq, no, pts, flags) = (h[0], h[1] as usize, h[2] as usize, h[3] as usize, h[4]);
        if kind > 1 || nq > MAX_OBJECTS || no > MAX_OBJECTS || pts > 1 << 20 {
            return Err(CaseError::Blob("case header out of range"));
        }
        let mut sentence = [0u32; 9];
        sentence.copy_from_slice(&h[5..14]);
        let seed = h[15] as u64 | (h[16] as u64) << 32;
        let sampling = match h[14] {
            0 => Sampling::Deterministic,
            1 => Sampling::Sampled { seed },
            _ => return Err(CaseError::Blob("unknown sampling")),
        };
        let mut rest = &w[HEADER_WORDS..];
        let mut take = |n: usize| -> Result<&'a [[f32; 3]], CaseError> {
            let words = rest
                .get(..n * pts * 3)
                .ok_or(CaseError::Blob("truncated clouds"))?;
            rest = &rest[n * pts * 3..];
            Ok(floats(words))
        };
        let qx = take(nq)?;
        let qc = if flags & 1 != 0 {
            Some(take(nq)?)
        } else {
            None
        };
        let ox = take(no)?;
        let oc = if flags & 2 != 0 {
            Some(take(no)?)
        } else {
            None
        };
        let split = |x: &'a [[f32; 3]], c: Option<&'a [[f32; 3]]>, n: usize| {
            let mut out = [ObjectCloud {
                xyz: &[],
                rgb: None,
            }; MAX_OBJECTS];
            for (i, o) in out.iter_mut().take(n).enumerate() {
                *o = ObjectCloud {
                    xyz: &x[i * pts..(i + 1) * pts],
                    rgb: c.map(|c| &c[i * pts..(i + 1) * pts]),
                };
            }
            out
        };
        self.words = rest;
        Ok(Case {
            pose: kind == 1,
            query: split(qx, qc, nq),
            nq,
            others: split(ox, oc, no),
            no,
            sentence,
            sampling,
            samples: h[17] as usize,
        })
    }
}

/// Runs one case and returns the CRC-32 of its outputs.
pub fn run_case(
    model: &Model<'_>,
    arena: &mut [u8],
    case: &Case<'_>,
    poses: &mut [PoseOutput],
) -> Result<u32, CaseError> {
    let mut crc = Crc32::new();
    let mut put = |v: f32| crc.update(&v.to_le_bytes());
    if !case.pose {
        let out = model
            .select(arena, &case.query[..case.nq], &case.sentence)
            .map_err(CaseError::Runtime)?;
        out.logits.iter().for_each(|&v| put(v));
    } else {
        let b = case.samples.max(1);
        let poses = poses.get_mut(..b).ok_or(CaseError::TooManySamples(b))?;
        let mut s5 = [0u32; 5];
        s5.copy_from_slice(&case.sentence[..5]);
        let req = PoseRequest::new(&case.query[..case.nq], &case.others[..case.no], &s5)
            .sampling(case.sampling, b);
        let n = model
            .poses(arena, &req, &mut into_slice(poses))
            .map_err(CaseError::Runtime)?;
        for p in &poses[..n] {
            p.structure.iter().for_each(|&v| put(v));
            p.objects.iter().flatten().for_each(|&v| put(v));
        }
    }
    Ok(crc.finish())
}

/// Host side: appends one case to a blob being built (start one with [`blob_header`]).
#[cfg(feature = "alloc")]
pub fn push_case(
    blob: &mut alloc::vec::Vec<u8>,
    pose: bool,
    query: &[ObjectCloud<'_>],
    others: &[ObjectCloud<'_>],
    sentence: &[u32],
    sampling: Sampling,
    samples: usize,
) {
    let pts = query.first().or(others.first()).map_or(0, |c| c.xyz.len());
    let has_rgb = |c: &[ObjectCloud<'_>]| !c.is_empty() && c.iter().all(|o| o.rgb.is_some());
    let flags = has_rgb(query) as u32 | (has_rgb(others) as u32) << 1;
    let mut s9 = [0u32; 9];
    s9[..sentence.len().min(9)].copy_from_slice(&sentence[..sentence.len().min(9)]);
    let (mode, seed) = match sampling {
        Sampling::Deterministic => (0, 0),
        Sampling::Sampled { seed } => (1, seed),
    };
    let mut words = alloc::vec![
        pose as u32,
        query.len() as u32,
        others.len() as u32,
        pts as u32,
        flags
    ];
    words.extend_from_slice(&s9);
    words.extend_from_slice(&[mode, seed as u32, (seed >> 32) as u32, samples as u32]);
    for w in words {
        blob.extend_from_slice(&w.to_le_bytes());
    }
    let mut cloud = |c: &[[f32; 3]]| {
        c.iter()
            .flatten()
            .for_each(|v| blob.extend_from_slice(&v.to_le_bytes()))
    };
    query.iter().for_each(|o| cloud(o.xyz));
    if flags & 1 != 0 {
        query.iter().for_each(|o| cloud(o.rgb.unwrap_or(&[])));
    }
    others.iter().for_each(|o| cloud(o.xyz));
    if flags & 2 != 0 {
        others.iter().for_each(|o| cloud(o.rgb.unwrap_or(&[])));
    }
}

/// Host side: a blob header for `count` cases.
#[cfg(feature = "alloc")]
pub fn blob_header(count: usize) -> alloc::vec::Vec<u8> {
    let mut b = alloc::vec::Vec::new();
    b.extend_from_slice(&MAGIC);
    b.extend_from_slice(&VERSION.to_le_bytes());
    b.extend_from_slice(&(count as u32).to_le_bytes());
    b
}
