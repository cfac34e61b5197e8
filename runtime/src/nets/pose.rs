//! Contract §5: pose generator (`PriorContinuousOutEncoderDecoderStructPCT6DDropoutAllObjects`),
//! encoder once, decoder incrementally with cached cross- and self-attention keys/values.
//!
//! PAD words and absent objects are masked keys (encoder self-attention and decoder
//! cross-attention) in the original; they are left out of the source sequence. Absent query
//! slots come after every real one and the decoder is causal, so they are never computed.

use core::cell::Cell;

use crate::arena::{as_f32_storage, mul, row_mut, Arena};
use crate::error::LoadError;
use crate::error::RunError;
use crate::format::NetworkConfig;
use crate::format::NetworkKind;
use crate::kernels::CopyChecked;
use crate::kernels::{linear_ex_w, linear_w, Layout};
use crate::layers::embeddings::{check_tokens, token_tail, PAD, TOKEN_CONTENT};
use crate::layers::mlp::MlpW;
use crate::layers::pct::PctDims;
use crate::layers::pct::PctW;
use crate::layers::transformer::{
    decoder_step, encoder_layer, encoder_scratch, final_norm, step_scratch, DecoderCache, Dims,
};
use crate::layers::transformer::{DecLayerW, EncLayerW};
use crate::layers::{mlp, pct};
use crate::nets::{check_count, ObjectCloud, MAX_OBJECTS, STRUCTURE_SENTENCE};
use crate::rotation::{pose_from_output, Pose12, Transform, POSE_LEN};
use crate::sampler::HeadW;
use crate::sampler::{head_rows, Mask, Sampling, HEAD_SCRATCH};
use crate::weights::{dec, name, Lin, Loader, Norm, TensorSource, MAX_LAYERS};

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

/// The arena of one pose call with `nq` query objects, `ls` source tokens and `bc` samples
/// decoded together: the source sequence and the query objects' downscaled contents for the
/// whole call, then one region used first by the object encoder and the encoder layers, then
/// by the decoder ([`Decoder`]). The sizes come from running the same `lay_out`s on a
/// counting arena.
struct State<'a> {
    src: &'a mut [f32],
    down: &'a mut [f32],
    region: &'a mut [f32],
}

impl<'a> State<'a> {
    fn lay_out(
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

    fn floats(cfg: &NetworkConfig, nq: usize, ls: usize, bc: usize) -> Result<usize, RunError> {
        Arena::count(|a| State::lay_out(a, cfg, nq, ls, bc).map(|_| ()))
    }
}

/// The decoder's part of the region, for a batch of `bc` samples: the shared cross-attention
/// keys/values and `bc` self-attention caches of `nq + 1` slots, the input rows, slot 0's
/// output (shared by every sample), each sample's previous pose and poses so far, the head
/// outputs, and the scratch of one step and one head over the batch.
struct Decoder<'a> {
    cache: DecoderCache<'a>,
    x: &'a mut [f32],
    dec0: &'a mut [f32],
    /// `[bc][12]`: the pose each sample decoded last (the next slot's input).
    prev: &'a mut [f32],
    /// `[bc][nq][12]`: each sample's object poses.
    poses: &'a mut [f32],
    scratch: &'a mut [f32],
}

impl<'a> Decoder<'a> {
    fn lay_out(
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
            poses: a.take(crate::arena::mul3(bc, nq, POSE_LEN)?)?,
            scratch: a.take(step_scratch(&Dims::of(cfg), bc)?.max(mul(HEAD_SCRATCH, bc)?))?,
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
) -> Result<usize, RunError> {
    run_batched(
        net, arena, query, others, sentence, mode, requested, sink, None, false,
    )
}

/// [`run`] in `Sampled { seed }` with sample 0 decoded with dropout off: best-of-B planning's
/// candidates are the deterministic plan and samples `1..requested` (each the bits
/// `Sampled { seed }` gives for that index).
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_anchored(
    net: &PoseNet<'_>,
    arena: &mut [u8],
    query: &[ObjectCloud<'_>],
    others: &[ObjectCloud<'_>],
    sentence: &[u32; STRUCTURE_SENTENCE],
    seed: u64,
    requested: usize,
    sink: &mut PoseSink<'_>,
) -> Result<usize, RunError> {
    run_batched(
        net,
        arena,
        query,
        others,
        sentence,
        Sampling::Sampled { seed },
        requested,
        sink,
        None,
        true,
    )
}

/// [`run`] decoding at most `batch` samples together (`None`: [`MAX_BATCH`]); fewer where
/// the arena holds fewer. The results are the same bits whatever the batch, which is what
/// choosing it exists to test. `anchor`: sample 0 without dropout (see [`run_anchored`]).
#[doc(hidden)]
#[allow(clippy::too_many_arguments)]
pub fn run_batched(
    net: &PoseNet<'_>,
    arena: &mut [u8],
    query: &[ObjectCloud<'_>],
    others: &[ObjectCloud<'_>],
    sentence: &[u32; STRUCTURE_SENTENCE],
    mode: Sampling,
    requested: usize,
    sink: &mut PoseSink<'_>,
    batch: Option<usize>,
    anchor: bool,
) -> Result<usize, RunError> {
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
        return Err(RunError::OutputTooSmall {
            needed: 1,
            given: 0,
        });
    }
    let nw = sentence.iter().filter(|&&t| t != PAD).count();
    let ls = nw + no + nq;
    if ls == 0 {
        return Err(RunError::EmptySequence);
    }
    // the largest batch the arena holds, at most `batch` (one sample at a time needs least)
    let cap = crate::arena::f32_capacity(arena).0;
    let mut bc = batch
        .unwrap_or(MAX_BATCH)
        .clamp(1, MAX_BATCH.min(samples.max(1)));
    while bc > 1 && State::floats(cfg, nq, ls, bc)? > cap {
        bc -= 1;
    }
    let storage = as_f32_storage(arena, State::floats(cfg, nq, ls, bc)?)?;
    let peak = Cell::new(0);
    let State { src, down, region } =
        State::lay_out(&mut Arena::new(storage, &peak), cfg, nq, ls, bc)?;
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
            .get(id as usize * TOKEN_CONTENT..id as usize * TOKEN_CONTENT + TOKEN_CONTENT)
            .ok_or(RunError::Internal)?;
        dst.get_mut(..TOKEN_CONTENT)
            .ok_or(RunError::Internal)?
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
            *centroids.get_mut(pos).ok_or(RunError::Internal)? = enc.center;
            let ds = w.downscale;
            let content = dst.get(..TOKEN_CONTENT).ok_or(RunError::Internal)?;
            linear_w(
                row_mut(down, pos, DOWNSCALED)?,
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
    let Decoder {
        mut cache,
        x,
        dec0,
        prev,
        poses,
        scratch,
    } = Decoder::lay_out(&mut region, cfg, nq, ls, bc)?;
    let mut a = Arena::region(scratch, &peak);
    cache.fill_cross(&w.dec_layers, src, d)?;
    // slot 0 does not depend on any sample: decoded once (row 0), its keys/values shared
    {
        let x0 = x.get_mut(..d).ok_or(RunError::Internal)?;
        x0.get_mut(..TOKEN_CONTENT)
            .ok_or(RunError::Internal)?
            .copy_checked(
                w.start_token
                    .get(..TOKEN_CONTENT)
                    .ok_or(RunError::Internal)?,
            )?;
        token_tail(x0, w.position, 0, w.token_type, TYPE_STRUCT)?;
    }
    decoder_step(
        &w.dec_layers,
        &w.dec_norm,
        &dims,
        &mut cache,
        0,
        x,
        1,
        &mut a,
    )?;
    cache.share_slot(0, d)?;
    dec0.copy_checked(x.get(..d).ok_or(RunError::Internal)?)?;

    let (seed, sampled) = match mode {
        Sampling::Deterministic => (0, false),
        Sampling::Sampled { seed } => (seed, true),
    };
    let mask = |b: usize, step: usize, p: f32| -> Option<Mask> {
        if sampled && !(anchor && b == 0) {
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
    let pe = w.position_encoder;
    let mut heads = [[0.0f32; 9]; MAX_BATCH];
    // the samples `b0..b0 + rows` decoded together, step by step; then handed out in order,
    // one output at a time
    let mut o = PoseOutput::default();
    let mut b0 = 0;
    while b0 < samples {
        let rows = bc.min(samples - b0);
        let heads = heads.get_mut(..rows).ok_or(RunError::Internal)?;
        let xs = x.get_mut(..rows * d).ok_or(RunError::Internal)?;
        // rows by index (row_mut), not chunks_exact_mut(d): no zero-size panic path
        for r in 0..rows {
            row_mut(xs, r, d)?.copy_checked(dec0)?;
        }
        head_rows(
            &w.struct_head,
            xs,
            heads,
            |r| mask(b0 + r, 0, cfg.structure_dropout),
            &mut a,
        )?;
        let structures: [Pose12; MAX_BATCH] =
            core::array::from_fn(|r| heads.get(r).map(pose_from_output).unwrap_or_default());
        for (s, p) in structures
            .iter()
            .zip(prev.chunks_exact_mut(POSE_LEN))
            .take(rows)
        {
            p.copy_checked(s)?;
        }
        for k in 0..nq {
            // position encoder of every sample's previous pose, then the shared content
            linear_ex_w(
                xs,
                prev,
                pe.w,
                pe.b,
                Layout {
                    rows,
                    k: pe.inp(),
                    out: pe.out(),
                    x_stride: POSE_LEN,
                    w_stride: pe.inp(),
                    y_stride: d,
                },
            )?;
            let content = row_mut(down, k, DOWNSCALED)?;
            for r in 0..rows {
                let xr = row_mut(xs, r, d)?;
                xr.get_mut(POSE_CODE..TOKEN_CONTENT)
                    .ok_or(RunError::Internal)?
                    .copy_checked(content)?;
                token_tail(xr, w.position, k, w.token_type, TYPE_QUERY)?;
            }
            decoder_step(
                &w.dec_layers,
                &w.dec_norm,
                &dims,
                &mut cache,
                k + 1,
                xs,
                rows,
                &mut a,
            )?;
            head_rows(
                &w.obj_head,
                xs,
                heads,
                |r| mask(b0 + r, k + 1, cfg.object_dropout),
                &mut a,
            )?;
            for (r, h) in heads.iter().enumerate() {
                let pose = pose_from_output(h);
                row_mut(prev, r, POSE_LEN)?.copy_checked(&pose)?;
                row_mut(poses, r * nq + k, POSE_LEN)?.copy_checked(&pose)?;
            }
        }
        for r in 0..rows {
            let structure = *structures.get(r).ok_or(RunError::Internal)?;
            o.structure = structure;
            o.objects.clear();
            o.world.clear();
            o.centroids.clear();
            for k in 0..nq {
                let mut pose: Pose12 = [0.0; POSE_LEN];
                pose.copy_checked(row_mut(poses, r * nq + k, POSE_LEN)?)?;
                let c = *centroids.get(k).ok_or(RunError::Internal)?;
                o.objects.push(pose).map_err(|_| RunError::Internal)?;
                o.world
                    .push(Transform::world_motion(&structure, &pose, &c))
                    .map_err(|_| RunError::Internal)?;
                o.centroids.push(c).map_err(|_| RunError::Internal)?;
            }
            // checked before the sink sees it: no caller ever holds a non-finite pose
            if !all_finite(&o) {
                return Err(RunError::NonFiniteOutput);
            }
            sink(b0 + r, &o)?;
        }
        b0 += rows;
    }
    Ok(samples)
}
