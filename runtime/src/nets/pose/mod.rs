//! Contract §5: pose generator (`PriorContinuousOutEncoderDecoderStructPCT6DDropoutAllObjects`),
//! encoder once, decoder incrementally with cached cross- and self-attention keys/values.
//!
//! PAD words and absent objects are masked keys (encoder self-attention and decoder
//! cross-attention) in the original; they are left out of the source sequence. Absent query
//! slots come after every real one and the decoder is causal, so they are never computed.

use crate::error::{LoadError, RunError};
use crate::format::{NetworkConfig, NetworkKind};
use crate::layers::embeddings::TOKEN_CONTENT;
use crate::layers::mlp::MlpW;
use crate::layers::pct::PctW;
use crate::layers::transformer::{DecLayerW, EncLayerW};
use crate::nets::{MAX_OBJECTS, STRUCTURE_SENTENCE};
use crate::rotation::{Pose12, Transform, POSE_LEN};
use crate::sampler::HeadW;
use crate::weights::{dec, name, Lin, Loader, Norm, TensorSource, MAX_LAYERS};

mod decode;
mod layout;
mod request;

pub(crate) use decode::run;
use layout::State;
pub use request::{History, PoseRequest};

/// Pose generator weights.
#[derive(Clone, Debug)]
pub struct PoseW<'a> {
    pub pct: PctW<'a>,
    pub mlp: MlpW<'a>,
    pub position_encoder: Lin<'a>,
    pub start_token: &'a [f32],
    pub downscale: Lin<'a>,
    pub word: &'a [f32],
    pub token_type: &'a [f32],
    pub position: &'a [f32],
    pub enc_layers: heapless::Vec<EncLayerW<'a>, MAX_LAYERS>,
    pub enc_norm: Norm<'a>,
    pub dec_layers: heapless::Vec<DecLayerW<'a>, MAX_LAYERS>,
    pub dec_norm: Norm<'a>,
    pub struct_head: HeadW<'a>,
    pub obj_head: HeadW<'a>,
}

impl<'a> PoseW<'a> {
    /// Loads the pose network's tensors from `src` (canonical order).
    pub(crate) fn load<S: TensorSource<'a>>(
        src: &mut S,
        cfg: &NetworkConfig,
    ) -> Result<Self, LoadError> {
        let mut b = Loader::new(src, NetworkKind::Pose);
        let d = cfg.d_model as usize;
        let ff = cfg.ff_dim as usize;
        let pct = PctW::load(&mut b, cfg.in_channels())?;
        let mlp = MlpW::load(&mut b, true)?;
        let position_encoder = b.lin("position_encoder.0", POSE_CODE, POSE_LEN, true)?;
        let start_token = b.t("start_token_embeddings.weight", &[1, TOKEN_CONTENT as u32])?;
        let downscale = b.lin("point_cloud_downscale", DOWNSCALED, TOKEN_CONTENT, true)?;
        let word = b.t(
            "word_embeddings.weight",
            &[cfg.vocab_size, TOKEN_CONTENT as u32],
        )?;
        let token_type = b.t("token_type_embeddings.weight", &[4, 8])?;
        let position = b.t("position_embeddings.weight", &[cfg.position_rows, 8])?;
        let too_many = LoadError::UnsupportedConfig {
            what: "num_layers",
            value: cfg.num_layers as u64,
        };
        let mut enc_layers = heapless::Vec::new();
        for i in 0..cfg.num_layers as usize {
            let l = EncLayerW::load(&mut b, &name(&["encoder.encoder.layers.", &dec(i)])?, d, ff)?;
            enc_layers.push(l).map_err(|_| too_many)?;
        }
        let enc_norm = b.norm("encoder.encoder.norm", d)?;
        let mut dec_layers = heapless::Vec::new();
        for i in 0..cfg.num_layers as usize {
            let l = DecLayerW::load(&mut b, &name(&["encoder.decoder.layers.", &dec(i)])?, d, ff)?;
            dec_layers.push(l).map_err(|_| too_many)?;
        }
        let dec_norm = b.norm("encoder.decoder.norm", d)?;
        let struct_head = HeadW::load(&mut b, "struct_dist", d)?;
        let obj_head = HeadW::load(&mut b, "obj_dist", d)?;
        Ok(PoseW {
            pct,
            mlp,
            position_encoder,
            start_token,
            downscale,
            word,
            token_type,
            position,
            enc_layers,
            enc_norm,
            dec_layers,
            dec_norm,
            struct_head,
            obj_head,
        })
    }
}

/// A decoder input's content is `[pose code, downscaled object]`: the position encoder of the
/// previous pose (`POSE_CODE` wide), then the query object's token through
/// `point_cloud_downscale` (`DOWNSCALED` wide).
const POSE_CODE: usize = TOKEN_CONTENT / 2;
const DOWNSCALED: usize = TOKEN_CONTENT - POSE_CODE;

/// Token types of the pose generator.
const TYPE_WORD: usize = 0;
const TYPE_OTHER: usize = 1;
const TYPE_QUERY: usize = 2;
const TYPE_STRUCT: usize = 3;

/// A loaded pose generator.
#[derive(Clone, Debug)]
pub struct PoseNet<'a> {
    pub cfg: NetworkConfig,
    pub w: PoseW<'a>,
}

/// One prediction of the pose generator.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct PoseOutput {
    /// Structure frame `T_s` in the world frame: `[x, y, z, R row-major]`.
    pub structure: Pose12,
    /// Per query object (decoding order): target centroid position in the structure frame
    /// and rotation about the centroid, `[x, y, z, R row-major]`.
    pub objects: heapless::Vec<Pose12, MAX_OBJECTS>,
    /// Per query object: world motion of its points `p' = T_s (R_k (p - c_k) + t_k)`.
    pub world: heapless::Vec<Transform, MAX_OBJECTS>,
    /// Per query object: the centroid `c_k` used (f64 mean of its points, cast to f32).
    pub centroids: heapless::Vec<[f32; 3], MAX_OBJECTS>,
}

/// Receiver of each pose prediction: `(sample index, prediction)`.
pub type PoseSink<'f> = dyn FnMut(usize, &PoseOutput) -> Result<(), RunError> + 'f;

/// Most samples decoded together. Each decoder and head weight is read once per step for
/// the whole batch, but each sample in it needs its own self-attention cache
/// (`layers * (nq + 1) * d * 2` floats: 128 KiB on the original configuration), so the batch
/// is what the caller's arena allows: [`arena_floats`] (one sample at a time) is the
/// minimum, [`arena_floats_batch`] what decodes `b` samples together. The batch never changes
/// a result (the kernels' per-row arithmetic does not depend on the row grouping).
pub const MAX_BATCH: usize = 8;

/// f32 elements of arena a pose call with `nq` query and `no` other objects needs
/// (all five words present): samples decoded one at a time.
pub fn arena_floats(cfg: &NetworkConfig, nq: usize, no: usize) -> Result<usize, RunError> {
    arena_floats_batch(cfg, nq, no, 1)
}

/// [`arena_floats`] for decoding `batch` samples together (clamped to `1..=MAX_BATCH`).
pub fn arena_floats_batch(
    cfg: &NetworkConfig,
    nq: usize,
    no: usize,
    batch: usize,
) -> Result<usize, RunError> {
    let ls = STRUCTURE_SENTENCE
        .checked_add(nq)
        .and_then(|v| v.checked_add(no))
        .ok_or(RunError::SizeOverflow)?;
    State::floats(cfg, nq, ls, batch.clamp(1, MAX_BATCH))
}

/// Every number of one output is finite.
fn all_finite(o: &PoseOutput) -> bool {
    let fin = |v: &[f32]| v.iter().all(|x| x.is_finite());
    fin(&o.structure)
        && o.objects.iter().all(|p| fin(p))
        && o.centroids.iter().all(|c| fin(c))
        && o.world
            .iter()
            .all(|t| t.rotation.iter().all(|r| fin(r)) && fin(&t.translation))
}
