//! One pose call, step by step: check the request, build the source sequence (words, then
//! each object through the PCT and the embedding MLP), run the encoder, decode slot 0 once,
//! then decode the samples in batches and hand each prediction to the sink.

use core::cell::Cell;

use crate::arena::{as_f32_storage, row_mut, Arena};
use crate::error::RunError;
use crate::kernels::CopyChecked;
use crate::kernels::{linear_ex_w, linear_w, Layout};
use crate::layers::embeddings::{check_tokens, token_tail, PAD, TOKEN_CONTENT};
use crate::layers::pct::PctDims;
use crate::layers::transformer::{decoder_step, encoder_layer, final_norm, Dims};
use crate::layers::{mlp, pct};
use crate::nets::{check_count, MAX_OBJECTS};
use crate::rotation::{pose_from_output, Pose12, Transform, POSE_LEN};
use crate::sampler::{head_rows, Mask, Sampling};

use super::layout::{Decoder, State};
use super::request::PoseRequest;
use super::{
    all_finite, PoseNet, PoseOutput, PoseSink, DOWNSCALED, MAX_BATCH, POSE_CODE, TYPE_OTHER,
    TYPE_QUERY, TYPE_STRUCT, TYPE_WORD,
};

/// The sizes of one checked call.
struct Counts {
    /// Query objects.
    nq: usize,
    /// Words that are not PAD.
    nw: usize,
    /// Source tokens: `nw + no + nq`.
    ls: usize,
    /// Predictions to make.
    samples: usize,
}

/// Runs `req` on `net` in `arena`, handing prediction `b` to `sink(b, ..)` in order; returns
/// the number of predictions.
pub(crate) fn run(
    net: &PoseNet<'_>,
    arena: &mut [u8],
    req: &PoseRequest<'_, '_>,
    sink: &mut PoseSink<'_>,
) -> Result<usize, RunError> {
    let cfg = &net.cfg;
    let n = check(net, req)?;
    let bc = batch_rows(net, arena, &n, req.max_batch)?;
    let storage = as_f32_storage(arena, State::floats(cfg, n.nq, n.ls, bc)?)?;
    let peak = Cell::new(0);
    let State { src, down, region } =
        State::lay_out(&mut Arena::new(storage, &peak), cfg, n.nq, n.ls, bc)?;
    let mut region = Arena::region(region, &peak);
    let mut centroids = [[0.0f32; 3]; MAX_OBJECTS];
    embed_words(net, req.sentence, src)?;
    embed_objects(net, req, n.nw, src, down, &mut centroids, &mut region)?;
    let dims = Dims::of(cfg);
    for lw in net.w.enc_layers.iter() {
        encoder_layer(lw, &dims, src, n.ls, &mut region.scope())?;
    }
    final_norm(src, dims.d, &net.w.enc_norm);
    // the decoder takes the region over from the encoder
    let mut dec = Decoder::lay_out(&mut region, cfg, n.nq, n.ls, bc)?;
    let mut a = Arena::region(core::mem::take(&mut dec.scratch), &peak);
    dec.cache.fill_cross(&net.w.dec_layers, src, dims.d)?;
    decode_slot0(net, &dims, &mut dec, &mut a)?;
    let mut b0 = 0;
    while b0 < n.samples {
        let rows = bc.min(n.samples - b0);
        let structures = decode_rows(net, req, &dims, &mut dec, down, b0, rows, &mut a)?;
        for (r, structure) in structures.iter().enumerate().take(rows) {
            emit(structure, dec.poses, r, n.nq, &centroids, b0 + r, sink)?;
        }
        b0 += rows;
    }
    Ok(n.samples)
}

/// The request's objects, sentence, history and sample count checked against the network.
fn check(net: &PoseNet<'_>, req: &PoseRequest<'_, '_>) -> Result<Counts, RunError> {
    let cfg = &net.cfg;
    let (nq, no) = (req.query.len(), req.others.len());
    check_count(nq, cfg.max_objects)?;
    check_count(no, cfg.max_other_objects)?;
    check_tokens(req.sentence, cfg.vocab_size)?;
    let pd = PctDims::of(cfg);
    for (i, o) in req.others.iter().chain(req.query.iter()).enumerate() {
        pct::validate(i, o.xyz, o.rgb, &pd, cfg.use_rgb)?;
    }
    req.check_history()?;
    if req.samples == 0 {
        return Err(RunError::OutputTooSmall {
            needed: 1,
            given: 0,
        });
    }
    let nw = req.sentence.iter().filter(|&&t| t != PAD).count();
    let ls = nw + no + nq;
    if ls == 0 {
        return Err(RunError::EmptySequence);
    }
    Ok(Counts {
        nq,
        nw,
        ls,
        samples: req.predictions(),
    })
}

/// The largest batch the arena holds, at most `max_batch` (one sample at a time needs least).
fn batch_rows(
    net: &PoseNet<'_>,
    arena: &[u8],
    n: &Counts,
    max_batch: usize,
) -> Result<usize, RunError> {
    let cap = crate::arena::f32_capacity(arena).0;
    let mut bc = max_batch.clamp(1, MAX_BATCH.min(n.samples.max(1)));
    while bc > 1 && State::floats(&net.cfg, n.nq, n.ls, bc)? > cap {
        bc -= 1;
    }
    Ok(bc)
}

/// Source rows `0..nw`: the words that are not PAD, at their sentence positions.
fn embed_words(net: &PoseNet<'_>, sentence: &[u32], src: &mut [f32]) -> Result<(), RunError> {
    let w = &net.w;
    let d = net.cfg.d_model as usize;
    let mut r = 0usize;
    for (pos, &id) in sentence.iter().enumerate() {
        if id == PAD {
            continue;
        }
        let dst = row_mut(src, r, d)?;
        let start = id as usize * TOKEN_CONTENT;
        let e = w
            .word
            .get(start..start + TOKEN_CONTENT)
            .ok_or(RunError::Internal)?;
        dst.get_mut(..TOKEN_CONTENT)
            .ok_or(RunError::Internal)?
            .copy_checked(e)?;
        token_tail(dst, w.position, pos, w.token_type, TYPE_WORD)?;
        r += 1;
    }
    Ok(())
}

/// Source rows `nw..`: the context objects, then the query objects, each through the PCT
/// and the embedding MLP; for each query object also its centroid and its content through
/// `point_cloud_downscale` (row `k` of `down`), the decoder's input at slot `k + 1`.
fn embed_objects(
    net: &PoseNet<'_>,
    req: &PoseRequest<'_, '_>,
    nw: usize,
    src: &mut [f32],
    down: &mut [f32],
    centroids: &mut [[f32; 3]; MAX_OBJECTS],
    region: &mut Arena<'_>,
) -> Result<(), RunError> {
    let w = &net.w;
    let d = net.cfg.d_model as usize;
    let pd = PctDims::of(&net.cfg);
    let no = req.others.len();
    for (i, o) in req.others.iter().chain(req.query.iter()).enumerate() {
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
    Ok(())
}

/// Slot 0 (the start token) does not depend on any sample: decoded once, in row 0, its
/// keys/values shared by every sample's cache and its output kept in `dec0`.
fn decode_slot0(
    net: &PoseNet<'_>,
    dims: &Dims,
    dec: &mut Decoder<'_>,
    a: &mut Arena<'_>,
) -> Result<(), RunError> {
    let w = &net.w;
    let d = dims.d;
    {
        let x0 = dec.x.get_mut(..d).ok_or(RunError::Internal)?;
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
        dims,
        &mut dec.cache,
        0,
        dec.x,
        1,
        a,
    )?;
    dec.cache.share_slot(0, d)?;
    dec.dec0
        .copy_checked(dec.x.get(..d).ok_or(RunError::Internal)?)?;
    Ok(())
}

/// Decodes samples `b0..b0 + rows` together: the structure head on slot 0's output, then
/// per query object `k` one decoder step (input: the position code of the row's previous
/// pose and object `k`'s downscaled content) and the object head. Placed objects of a
/// closed-loop history take their given pose instead of the head's. Returns the rows'
/// structure poses; their object poses are in `dec.poses`.
#[allow(clippy::too_many_arguments)]
fn decode_rows(
    net: &PoseNet<'_>,
    req: &PoseRequest<'_, '_>,
    dims: &Dims,
    dec: &mut Decoder<'_>,
    down: &mut [f32],
    b0: usize,
    rows: usize,
    a: &mut Arena<'_>,
) -> Result<[Pose12; MAX_BATCH], RunError> {
    let w = &net.w;
    let cfg = &net.cfg;
    let d = dims.d;
    let nq = req.query.len();
    let (seed, sampled) = match req.mode {
        Sampling::Deterministic => (0, false),
        Sampling::Sampled { seed } => (seed, true),
    };
    let mask = |b: usize, step: usize, p: f32| -> Option<Mask> {
        (sampled && !(req.anchor && b == 0)).then_some(Mask {
            seed,
            sample: b as u64,
            step: step as u64,
            p,
        })
    };
    let mut heads = [[0.0f32; 9]; MAX_BATCH];
    let heads = heads.get_mut(..rows).ok_or(RunError::Internal)?;
    let xs = dec.x.get_mut(..rows * d).ok_or(RunError::Internal)?;
    // rows by index (row_mut), not chunks_exact_mut(d): no zero-size panic path
    for r in 0..rows {
        row_mut(xs, r, d)?.copy_checked(dec.dec0)?;
    }
    let mut structures = [[0.0f32; POSE_LEN]; MAX_BATCH];
    match req.history {
        Some(h) => structures.iter_mut().for_each(|s| *s = h.structure),
        None => {
            head_rows(
                &w.struct_head,
                xs,
                heads,
                |r| mask(b0 + r, 0, cfg.structure_dropout),
                a,
            )?;
            for (s, h) in structures.iter_mut().zip(heads.iter()) {
                *s = pose_from_output(h);
            }
        }
    }
    for (s, p) in structures
        .iter()
        .zip(dec.prev.chunks_exact_mut(POSE_LEN))
        .take(rows)
    {
        p.copy_checked(s)?;
    }
    let placed = req.history.map_or(&[][..], |h| h.objects);
    let pe = w.position_encoder;
    for k in 0..nq {
        // position encoder of every sample's previous pose, then the shared content
        linear_ex_w(
            xs,
            dec.prev,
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
            dims,
            &mut dec.cache,
            k + 1,
            xs,
            rows,
            a,
        )?;
        let given = placed.get(k);
        if given.is_none() {
            head_rows(
                &w.obj_head,
                xs,
                heads,
                |r| mask(b0 + r, k + 1, cfg.object_dropout),
                a,
            )?;
        }
        for (r, h) in heads.iter().enumerate() {
            let pose = given.copied().unwrap_or_else(|| pose_from_output(h));
            row_mut(dec.prev, r, POSE_LEN)?.copy_checked(&pose)?;
            row_mut(dec.poses, r * nq + k, POSE_LEN)?.copy_checked(&pose)?;
        }
    }
    Ok(structures)
}

/// Row `r`'s prediction assembled (poses, world motions, centroids), checked finite and
/// handed to the sink as sample `b`.
fn emit(
    structure: &Pose12,
    poses: &[f32],
    r: usize,
    nq: usize,
    centroids: &[[f32; 3]; MAX_OBJECTS],
    b: usize,
    sink: &mut PoseSink<'_>,
) -> Result<(), RunError> {
    let mut o = PoseOutput {
        structure: *structure,
        ..PoseOutput::default()
    };
    for k in 0..nq {
        let mut pose: Pose12 = [0.0; POSE_LEN];
        pose.copy_checked(
            poses
                .get((r * nq + k) * POSE_LEN..(r * nq + k + 1) * POSE_LEN)
                .ok_or(RunError::Internal)?,
        )?;
        let c = *centroids.get(k).ok_or(RunError::Internal)?;
        o.objects.push(pose).map_err(|_| RunError::Internal)?;
        o.world
            .push(Transform::world_motion(structure, &pose, &c))
            .map_err(|_| RunError::Internal)?;
        o.centroids.push(c).map_err(|_| RunError::Internal)?;
    }
    // checked before the sink sees it: no caller ever holds a non-finite pose
    if !all_finite(&o) {
        return Err(RunError::NonFiniteOutput);
    }
    sink(b, &o)
}
