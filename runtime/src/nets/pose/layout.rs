//! The arena of one pose call: what is held for the whole call, and the region the object
//! encoder, the encoder layers and then the decoder take in turn.

use crate::arena::{mul, mul3, Arena};
use crate::error::RunError;
use crate::format::NetworkConfig;
use crate::layers::pct::PctDims;
use crate::layers::transformer::{encoder_scratch, step_scratch, DecoderCache, Dims};
use crate::layers::{mlp, pct};
use crate::rotation::POSE_LEN;
use crate::sampler::HEAD_SCRATCH;

use super::DOWNSCALED;

/// The arena of one pose call with `nq` query objects, `ls` source tokens and `bc` samples
/// decoded together: the source sequence and the query objects' downscaled contents for the
/// whole call, then one region used first by the object encoder and the encoder layers, then
/// by the decoder ([`Decoder`]). The sizes come from running the same `lay_out`s on a
/// counting arena.
pub(super) struct State<'a> {
    pub src: &'a mut [f32],
    pub down: &'a mut [f32],
    pub region: &'a mut [f32],
}

impl<'a> State<'a> {
    pub fn lay_out(
        a: &mut Arena<'a>,
        cfg: &NetworkConfig,
        nq: usize,
        ls: usize,
        bc: usize,
    ) -> Result<Self, RunError> {
        let obj = pct::scratch_floats(&PctDims::of(cfg))?.max(mlp::scratch_floats(true));
        let enc = encoder_scratch(ls, &Dims::of(cfg))?;
        let dec = Arena::count(|a| Decoder::lay_out(a, cfg, nq, ls, bc).map(|_| ()))?;
        Ok(State {
            src: a.take(mul(ls, cfg.d_model as usize)?)?,
            down: a.take(mul(nq, DOWNSCALED)?)?,
            region: a.take(obj.max(enc).max(dec))?,
        })
    }

    pub fn floats(cfg: &NetworkConfig, nq: usize, ls: usize, bc: usize) -> Result<usize, RunError> {
        Arena::count(|a| State::lay_out(a, cfg, nq, ls, bc).map(|_| ()))
    }
}

/// The decoder's part of the region, for a batch of `bc` samples: the shared cross-attention
/// keys/values and `bc` self-attention caches of `nq + 1` slots, the input rows, slot 0's
/// output (shared by every sample), each sample's previous pose and poses so far, and the
/// scratch of one step and one head over the batch.
pub(super) struct Decoder<'a> {
    pub cache: DecoderCache<'a>,
    /// `[bc][d]`: the rows decoded together.
    pub x: &'a mut [f32],
    /// `[d]`: slot 0's output.
    pub dec0: &'a mut [f32],
    /// `[bc][12]`: the pose each sample decoded last (the next slot's input).
    pub prev: &'a mut [f32],
    /// `[bc][nq][12]`: each sample's object poses.
    pub poses: &'a mut [f32],
    pub scratch: &'a mut [f32],
}

impl<'a> Decoder<'a> {
    pub fn lay_out(
        a: &mut Arena<'a>,
        cfg: &NetworkConfig,
        nq: usize,
        ls: usize,
        bc: usize,
    ) -> Result<Self, RunError> {
        let d = cfg.d_model as usize;
        Ok(Decoder {
            cache: DecoderCache::new(a, cfg.num_layers as usize, ls, nq + 1, d, bc)?,
            x: a.take(mul(bc, d)?)?,
            dec0: a.take(d)?,
            prev: a.take(mul(bc, POSE_LEN)?)?,
            poses: a.take(mul3(bc, nq, POSE_LEN)?)?,
            scratch: a.take(step_scratch(&Dims::of(cfg), bc)?.max(mul(HEAD_SCRATCH, bc)?))?,
        })
    }
}
