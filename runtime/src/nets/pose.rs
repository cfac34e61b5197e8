//! SPEC §5: pose generator (`PriorContinuousOutEncoderDecoderStructPCT6DDropoutAllObjects`),
//! encoder once, decoder incrementally with cached cross- and self-attention keys/values.
//!
//! PAD words and absent objects are masked keys (encoder self-attention and decoder
//! cross-attention) in the original; they are left out of the source sequence. Absent query
//! slots come after every real one and the decoder is causal, so they are never computed.

use core::cell::Cell;

use crate::arena::{as_f32_storage, mul, Arena};
use crate::error::Error;
use crate::kernels::CopyChecked;
use crate::format::NetworkConfig;
use crate::kernels::linear_w;
use crate::rotation::{pose_from_output, Pose12, Transform};
use crate::sampler::{head, Mask, Sampling, HEAD_SCRATCH};
use crate::layers::embeddings::{check_tokens, token_tail, PAD};
use crate::layers::pct::PctDims;
use crate::layers::transformer::{
    decoder_step, encoder_layer, encoder_scratch, final_norm, step_scratch,
    DecoderCache, Dims,
};
use crate::layers::{mlp, pct};
use crate::nets::{check_count, ObjectCloud, MAX_OBJECTS, STRUCTURE_SENTENCE};
use crate::weights::PoseW;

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
pub type PoseSink<'f> = dyn FnMut(usize, &PoseOutput) -> Result<(), Error> + 'f;

/// f32 elements of arena a pose call with `nq` query and `no` other objects needs
/// (all five words present).
pub fn arena_floats(cfg: &NetworkConfig, nq: usize, no: usize) -> Result<usize, Error> {
    let ls = STRUCTURE_SENTENCE
        .checked_add(nq)
        .and_then(|v| v.checked_add(no))
        .ok_or(Error::SizeOverflow)?;
    State::floats(cfg, nq, ls)
}

/// The arena of one pose call with `nq` query objects and `ls` source tokens: the source
/// sequence and the query objects' downscaled contents for the whole call, then one region
/// used first by the object encoder and the encoder layers, then by the decoder
/// ([`Decoder`]). The sizes come from running the same `lay_out`s on a counting arena.
struct State<'a> {
    src: &'a mut [f32],
    down: &'a mut [f32],
    region: &'a mut [f32],
}

impl<'a> State<'a> {
    fn lay_out(a: &mut Arena<'a>, cfg: &NetworkConfig, nq: usize, ls: usize) -> Result<Self, Error> {
        let obj = pct::scratch_floats(&PctDims::of(cfg))?.max(mlp::scratch_floats(true));
        let enc = encoder_scratch(ls, &Dims::of(cfg))?;
        let dec = Arena::count(|a| Decoder::lay_out(a, cfg, nq, ls).map(|_| ()))?;
        Ok(State {
            src: a.take(mul(ls, cfg.d_model as usize)?)?,
            down: a.take(mul(nq, 120)?)?,
            region: a.take(obj.max(enc).max(dec))?,
        })
    }

    fn floats(cfg: &NetworkConfig, nq: usize, ls: usize) -> Result<usize, Error> {
        Arena::count(|a| State::lay_out(a, cfg, nq, ls).map(|_| ()))
    }
}

/// The decoder's part of the region: key/value caches for `nq + 1` slots, the input row,
/// slot 0's output (shared by every sample) and the scratch of one step and one head.
struct Decoder<'a> {
    cache: DecoderCache<'a>,
    x: &'a mut [f32],
    dec0: &'a mut [f32],
    scratch: &'a mut [f32],
}

impl<'a> Decoder<'a> {
    fn lay_out(a: &mut Arena<'a>, cfg: &NetworkConfig, nq: usize, ls: usize) -> Result<Self, Error> {
        let d = cfg.d_model as usize;
        Ok(Decoder {
            cache: DecoderCache::new(a, cfg.num_layers as usize, ls, nq + 1, d)?,
            x: a.take(d)?,
            dec0: a.take(d)?,
            scratch: a.take(step_scratch(&Dims::of(cfg)).max(HEAD_SCRATCH))?,
        })
    }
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

fn row_mut(buf: &mut [f32], i: usize, w: usize) -> Result<&mut [f32], Error> {
    buf.get_mut(i * w..i * w + w).ok_or(Error::Internal)
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn run(
    net: &PoseNet<'_>,
    arena: &mut [u8],
    query: &[ObjectCloud<'_>],
    others: &[ObjectCloud<'_>],
    sentence: &[u32; STRUCTURE_SENTENCE],
    mode: Sampling,
    requested: usize,
    sink: &mut PoseSink<'_>,
) -> Result<usize, Error> {
    let cfg = &net.cfg;
    let w = &net.w;
    let (nq, no) = (query.len(), others.len());
    check_count(nq, cfg.max_objects)?;
    check_count(no, cfg.max_other_objects)?;
    check_tokens(sentence, cfg.vocab_size)?;
    let pd = PctDims::of(cfg);
    for (i, o) in others.iter().chain(query.iter()).enumerate() {
        pct::validate(i, o.xyz, o.rgb, &pd, cfg.use_rgb)?;
    }
    let samples = match mode {
        Sampling::Deterministic => 1,
        Sampling::Sampled { .. } => requested,
    };
    if requested == 0 {
        return Err(Error::OutputTooSmall {
            needed: 1,
            given: 0,
        });
    }
    let nw = sentence.iter().filter(|&&t| t != PAD).count();
    let ls = nw + no + nq;
    if ls == 0 {
        return Err(Error::EmptySequence);
    }
    let storage = as_f32_storage(arena, State::floats(cfg, nq, ls)?)?;
    let peak = Cell::new(0);
    let State { src, down, region } = State::lay_out(&mut Arena::new(storage, &peak), cfg, nq, ls)?;
    let mut region = Arena::region(region, &peak);
    let d = cfg.d_model as usize;
    let dims = Dims::of(cfg);
    let mut centroids = [[0.0f32; 3]; MAX_OBJECTS];
    // ---- source tokens ----
    let mut r = 0usize;
    for (pos, &id) in sentence.iter().enumerate() {
        if id == PAD {
            continue;
        }
        let dst = row_mut(src, r, d)?;
        let e = w
            .word
            .get(id as usize * 240..id as usize * 240 + 240)
            .ok_or(Error::Internal)?;
        dst.get_mut(..240)
            .ok_or(Error::Internal)?
            .copy_checked(e)?;
        token_tail(dst, w.position, pos, w.token_type, TYPE_WORD)?;
        r += 1;
    }
    for (i, o) in others.iter().chain(query.iter()).enumerate() {
        let (pos, ty) = if i < no {
            (i, TYPE_OTHER)
        } else {
            (i - no, TYPE_QUERY)
        };
        let mut s = region.scope();
        let enc = pct::encode(&w.pct, &pd, o.xyz, o.rgb, &mut s)?;
        let dst = row_mut(src, nw + i, d)?;
        mlp::embed(&w.mlp, &enc.feature, &enc.center, dst, &mut s)?;
        token_tail(dst, w.position, pos, w.token_type, ty)?;
        if ty == TYPE_QUERY {
            *centroids.get_mut(pos).ok_or(Error::Internal)? = enc.center;
            let ds = w.downscale;
            let content = dst.get(..240).ok_or(Error::Internal)?;
            linear_w(
                row_mut(down, pos, 120)?,
                content,
                ds.w,
                ds.b,
                1,
                ds.inp(),
                ds.out(),
            )?;
        }
    }
    // ---- encoder ----
    for lw in w.enc_layers.iter() {
        encoder_layer(lw, &dims, src, ls, &mut region.scope())?;
    }
    final_norm(src, d, &w.enc_norm);
    // ---- decoder ----
    // the decoder takes the region over from the encoder
    let Decoder { mut cache, x, dec0, scratch } = Decoder::lay_out(&mut region, cfg, nq, ls)?;
    let mut a = Arena::region(scratch, &peak);
    cache.fill_cross(&w.dec_layers, src, d)?;
    // slot 0 does not depend on any sample
    x.get_mut(..240)
        .ok_or(Error::Internal)?
        .copy_checked(w.start_token.get(..240).ok_or(Error::Internal)?)?;
    token_tail(x, w.position, 0, w.token_type, TYPE_STRUCT)?;
    decoder_step(&w.dec_layers, &w.dec_norm, &dims, &mut cache, 0, x, &mut a)?;
    dec0.copy_checked(x)?;

    let (seed, sampled) = match mode {
        Sampling::Deterministic => (0, false),
        Sampling::Sampled { seed } => (seed, true),
    };
    let mask = |b: usize, step: usize, p: f32| -> Option<Mask> {
        if sampled {
            Some(Mask {
                seed,
                sample: b as u64,
                step: step as u64,
                p,
            })
        } else {
            None
        }
    };
    // one output at a time: memory does not depend on the number of samples
    let mut o = PoseOutput::default();
    for b in 0..samples {
        o.objects.clear();
        o.world.clear();
        o.centroids.clear();
        let s_out = head(
            &w.struct_head,
            dec0,
            mask(b, 0, cfg.structure_dropout),
            &mut a,
        )?;
        let structure = pose_from_output(&s_out);
        o.structure = structure;
        let mut prev = structure;
        for k in 0..nq {
            let pe = w.position_encoder;
            linear_w(
                x.get_mut(..120).ok_or(Error::Internal)?,
                &prev,
                pe.w,
                pe.b,
                1,
                pe.inp(),
                pe.out(),
            )?;
            x.get_mut(120..240)
                .ok_or(Error::Internal)?
                .copy_checked(row_mut(down, k, 120)?)?;
            token_tail(x, w.position, k, w.token_type, TYPE_QUERY)?;
            decoder_step(
                &w.dec_layers,
                &w.dec_norm,
                &dims,
                &mut cache,
                k + 1,
                x,
                &mut a,
            )?;
            let o_out = head(&w.obj_head, x, mask(b, k + 1, cfg.object_dropout), &mut a)?;
            let pose = pose_from_output(&o_out);
            let c = *centroids.get(k).ok_or(Error::Internal)?;
            o.objects.push(pose).map_err(|_| Error::Internal)?;
            o.world
                .push(Transform::world_motion(&structure, &pose, &c))
                .map_err(|_| Error::Internal)?;
            o.centroids.push(c).map_err(|_| Error::Internal)?;
            prev = pose;
        }
        // checked before the sink sees it: no caller ever holds a non-finite pose
        if !all_finite(&o) {
            return Err(Error::NonFiniteOutput);
        }
        sink(b, &o)?;
    }
    Ok(samples)
}
