//! Contract §2: point cloud transformer object encoder, BatchNorms folded at conversion.
//!
//! Memory plan per object (N points, S1/K1, S2/K2 grouping sizes):
//! the grouped features `[S1][K1][128]` are never materialised. The gather conv of
//! `[h_n - h_c, h_c]` is `W1 h_n + (W2 - W1) h_c + b`, so `P = W1 h` is computed once per
//! point and per centre only `Q_c = (W2 h_c + b) - P_c`; and because ReLU (and LeakyReLU) is
//! monotone, `max_n relu(P_n + Q_c) = relu(max_n P_n + Q_c)` exactly.

use crate::arena::{mul, row, row_mut, Arena, Floats};
use crate::error::LoadError;
use crate::error::RunError;
use crate::kernels::CopyChecked;
use crate::kernels::{self, dot, leaky, linear_ex_w, linear_w, relu, Layout};
use crate::limits::{within, MAX_ABS_COLOUR, MAX_ABS_COORD};
use crate::weights::{dec, name, Lin, Loader, TensorSource, Wt};

pub use super::point_geometry::{center, MAX_NEIGHBOURS};
use super::point_geometry::{fps, fps_scratch_floats, knn, order_floats, order_points};
use super::point_geometry::{Ordered, Soa};

/// One offset-attention layer of `pt_last` (after_norm folded into `trans`).
#[derive(Clone, Copy, Debug)]
pub struct SaW<'a> {
    /// Shared q/k projection `[16][64]`, no bias.
    pub qk: Lin<'a>,
    pub v: Lin<'a>,
    pub trans: Lin<'a>,
}

/// Point cloud transformer object encoder, BatchNorms folded.
#[derive(Clone, Copy, Debug)]
pub struct PctW<'a> {
    pub conv1: Lin<'a>,
    pub gl0: Lin<'a>,
    pub gl1: Lin<'a>,
    pub pt_conv1: Lin<'a>,
    pub pt_conv2: Lin<'a>,
    pub sa: [SaW<'a>; 2],
    pub fuse: Lin<'a>,
    pub linear1: Lin<'a>,
    pub linear2: Lin<'a>,
}

impl<'a> SaW<'a> {
    /// One of the PCT's two offset-attention layers (`k` = 1 or 2).
    pub(crate) fn load<S: TensorSource<'a>>(
        l: &mut Loader<'_, 'a, S>,
        oe: &str,
        k: usize,
    ) -> Result<Self, LoadError> {
        Ok(SaW {
            qk: l.lin(
                &name(&[oe, ".pt_last.sa", &dec(k), ".qk_conv"])?,
                16,
                64,
                false,
            )?,
            v: l.lin(
                &name(&[oe, ".pt_last.sa", &dec(k), ".v_conv"])?,
                64,
                64,
                true,
            )?,
            trans: l.lin(
                &name(&[oe, ".pt_last.sa", &dec(k), ".trans_conv"])?,
                64,
                64,
                true,
            )?,
        })
    }
}

impl<'a> PctW<'a> {
    /// The encoder for `c` input channels (3, or 6 with colours).
    pub(crate) fn load<S: TensorSource<'a>>(
        l: &mut Loader<'_, 'a, S>,
        c: usize,
    ) -> Result<Self, LoadError> {
        let oe = "object_encoder";
        let conv1 = l.lin(&name(&[oe, ".conv1"])?, 64, c, true)?;
        let gl0 = l.lin(&name(&[oe, ".gather_local_0.conv1"])?, 64, 128, true)?;
        let gl1 = l.lin(&name(&[oe, ".gather_local_1.conv1"])?, 64, 128, true)?;
        let pt_conv1 = l.lin(&name(&[oe, ".pt_last.conv1"])?, 64, 64, true)?;
        let pt_conv2 = l.lin(&name(&[oe, ".pt_last.conv2"])?, 64, 64, true)?;
        let sa1 = SaW::load(l, oe, 1)?;
        let sa2 = SaW::load(l, oe, 2)?;
        let fuse = l.lin(&name(&[oe, ".conv_fuse"])?, 256, 192, true)?;
        let linear1 = l.lin(&name(&[oe, ".linear1"])?, 256, 256, true)?;
        let linear2 = l.lin(&name(&[oe, ".linear2"])?, 256, 256, true)?;
        Ok(PctW {
            conv1,
            gl0,
            gl1,
            pt_conv1,
            pt_conv2,
            sa: [sa1, sa2],
            fuse,
            linear1,
            linear2,
        })
    }
}

pub use crate::limits::MAX_CENTRES;
/// Largest supported `num_pts` (`limits::MAX_NUM_PTS`).
pub const MAX_POINTS: usize = crate::limits::MAX_NUM_PTS as usize;
/// Points processed per block when computing per-point features.
const BLOCK: usize = 32;

/// Sizes of one object encoder.
#[derive(Clone, Copy, Debug)]
pub struct PctDims {
    pub n: usize,
    pub c: usize,
    pub s1: usize,
    pub k1: usize,
    pub s2: usize,
    pub k2: usize,
}

impl PctDims {
    /// The dimensions a network configuration gives.
    pub fn of(c: &crate::format::NetworkConfig) -> Self {
        PctDims {
            n: c.num_pts as usize,
            c: c.in_channels(),
            s1: c.pct_samples[0] as usize,
            k1: c.pct_neighbours[0] as usize,
            s2: c.pct_samples[1] as usize,
            k2: c.pct_neighbours[1] as usize,
        }
    }
}

/// Output of the object encoder.
#[derive(Clone, Copy, Debug)]
pub struct Encoded {
    pub center: [f32; 3],
    pub feature: [f32; 256],
}

/// f32 elements of arena scratch [`encode`] needs.
pub fn scratch_floats(d: &PctDims) -> Result<usize, RunError> {
    let blk = BLOCK.min(d.n);
    let outer = Floats(0)
        .plus(mul(d.n, 3)?)?
        .plus(mul(d.s1, 3)?)?
        .plus(mul(d.s1, 64)?)?
        .plus(mul(d.s2, 64)?)?
        .plus(d.s1)?; // stage-1 centre indices
    let g1 = Floats(0)
        .plus(d.n)?
        .plus(mul(d.n, 64)?)?
        .plus(mul(blk, 64)?)?
        .plus(mul(blk, d.c)?)?
        .plus(QBLOCK * 64)?
        .plus(QBLOCK * 64)?
        .plus(mul(d.c, 64)?)?
        .plus(4096)?
        .plus(order_floats(d.n)?)?
        .plus(fps_scratch_floats(d.n)?)?;
    let g2 = Floats(0)
        .plus(d.s1)?
        .plus(QBLOCK * 64)?
        .plus(mul(d.s1, 64)?)?
        .plus(QBLOCK * 64)?
        .plus(4096)?
        .plus(d.s2)? // stage-2 centre indices
        .plus(order_floats(d.s1)?)?
        .plus(fps_scratch_floats(d.s1)?)?;
    let m = d.s2;
    let sa = Floats(0)
        .plus(mul(m, 16)?)?
        .plus(mul(m, m)?)?
        .plus(mul(m, 64)?)?
        .plus(mul(m, 64)?)?
        .plus(m)?
        .plus(4096)?;
    let fuse = Floats(0)
        .plus(mul(m, 192)?)?
        .plus(mul(m, 256)?)?
        .plus(256)?
        .plus(256)?;
    let pt = Floats(0).plus(mul(m, 256)?)?;
    let pt = pt.plus(sa.max(fuse).max(Floats(4096)).0)?;
    outer.plus(g1.max(g2).max(pt).0).map(|f| f.0)
}

/// Checks one object's inputs (count, finiteness, colours).
pub fn validate(
    object: usize,
    xyz: &[[f32; 3]],
    rgb: Option<&[[f32; 3]]>,
    d: &PctDims,
    use_rgb: bool,
) -> Result<(), RunError> {
    let object = u16::try_from(object).unwrap_or(u16::MAX);
    if xyz.is_empty() {
        return Err(RunError::EmptyObject { object });
    }
    if xyz.len() != d.n {
        return Err(RunError::PointCount {
            object,
            given: u32::try_from(xyz.len()).unwrap_or(u32::MAX),
            expected: u32::try_from(d.n).unwrap_or(u32::MAX),
        });
    }
    for (i, p) in xyz.iter().enumerate() {
        check_point(object, i, p, MAX_ABS_COORD)?;
    }
    if use_rgb {
        let rgb = rgb.ok_or(RunError::MissingRgb { object })?;
        if rgb.len() != xyz.len() {
            return Err(RunError::MissingRgb { object });
        }
        for (i, p) in rgb.iter().enumerate() {
            check_point(object, i, p, MAX_ABS_COLOUR)?;
        }
    }
    Ok(())
}

/// Non-finite values and finite ones beyond `max` are different errors.
fn check_point(object: u16, i: usize, p: &[f32; 3], max: f32) -> Result<(), RunError> {
    if within(p, max) {
        return Ok(());
    }
    let point = u32::try_from(i).unwrap_or(u32::MAX);
    if p.iter().all(|v| v.is_finite()) {
        Err(RunError::PointOutOfRange { object, point })
    } else {
        Err(RunError::NonFinitePoint { object, point })
    }
}

/// Whether a matrix computes in int8 (then it runs through the row kernel, which quantises
/// each input row once; float weights use the transposed outer-product kernel).
fn int8(w: &Wt<'_>) -> bool {
    matches!(w, Wt::I8 { .. })
}

/// `y = x W^T + b`: int8 matrices through the int8 row kernel, float ones through the
/// transposed (outer-product) kernel, whose transposed weight lives in `arena` for the
/// duration of the call (`out * inp` floats).
fn lin_t(
    y: &mut [f32],
    x: &[f32],
    l: &Lin<'_>,
    rows: usize,
    arena: &mut Arena<'_>,
) -> Result<(), RunError> {
    if int8(&l.w) {
        return lin_rows(y, x, l, rows);
    }
    let mut a = arena.scope();
    // the transpose writes every element
    let wt = a.take_overwritten(mul(l.out(), l.inp())?)?;
    kernels::transpose_w(wt, l.w, l.out(), l.inp(), l.inp())?;
    Ok(kernels::linear_t(y, x, wt, l.b, rows, l.inp(), l.out())?)
}

fn lin_rows(y: &mut [f32], x: &[f32], l: &Lin<'_>, rows: usize) -> Result<(), RunError> {
    Ok(linear_w(y, x, l.w, l.b, rows, l.inp(), l.out())?)
}

/// `y[r][o] = W[o][off..off+64] . x[r] (+ bias)` for a `[64][128]` gather conv half.
fn half_conv(
    y: &mut [f32],
    x: &[f32],
    l: &Lin<'_>,
    rows: usize,
    second_half: bool,
    bias: bool,
) -> Result<(), RunError> {
    let w = if second_half { l.w.skip_cols(64)? } else { l.w };
    let b = if bias { l.b } else { None };
    let l = Layout {
        rows,
        k: 64,
        out: 64,
        x_stride: 64,
        w_stride: 128,
        y_stride: 64,
    };
    Ok(linear_ex_w(y, x, w, b, l)?)
}

/// The centre half `y = W2 x + b` of a `[64][128]` gather conv for `rows` centres: int8
/// weights through the row kernel, float ones through the transposed kernel on `w2t`, the
/// half already transposed by the caller (`[64][64]`), as for the per-point half.
fn centre_half(
    y: &mut [f32],
    x: &[f32],
    l: &Lin<'_>,
    w2t: &[f32],
    rows: usize,
) -> Result<(), RunError> {
    if int8(&l.w) {
        return half_conv(y, x, l, rows, true, true);
    }
    Ok(kernels::linear_t(y, x, w2t, l.b, rows, 64, 64)?)
}

/// Computes `W2 f_c + b` for a block of centres into `[block][64]`.
type CentreFn<'f> = dyn FnMut(&[u32], &mut [f32]) -> Result<(), RunError> + 'f;

/// Centres whose `Q` rows are computed together.
const QBLOCK: usize = 32;

/// One grouping stage on precomputed `P = W1 f` (`pm [n][64]`): for each sampled centre,
/// `out[i] = relu(max_{nbr} P_nbr + (W2 f_c + b) - P_c)`.
#[allow(clippy::too_many_arguments)]
fn group(
    coords: &Soa<'_>,
    centres: &[u32],
    k: usize,
    pm: &[f32],
    fc: &mut CentreFn<'_>,
    q: &mut [f32],
    out: &mut [f32],
    scratch: &mut [f32],
    ord: &Ordered<'_>,
) -> Result<(), RunError> {
    let mut nb = [0u32; MAX_NEIGHBOURS];
    for (bi, block) in centres.chunks(QBLOCK).enumerate() {
        let qb = q.get_mut(..block.len() * 64).ok_or(RunError::Internal)?;
        fc(block, qb)?; // q = W2 f_c + b
        for (ii, &ci) in block.iter().enumerate() {
            let i = bi * QBLOCK + ii;
            let ci = ci as usize;
            let q = row_mut(qb, ii, 64)?;
            let pc = row(pm, ci, 64)?;
            for (qv, pv) in q.iter_mut().zip(pc.iter()) {
                *qv -= *pv;
            }
            let q: &[f32] = q;
            let c = coords.get(ci)?;
            let start = ord
                .pos_of
                .get(ci)
                .map(|v| v.to_bits() as usize)
                .ok_or(RunError::Internal)?;
            let cnt = knn(ord, start, &c, k, &mut nb, scratch)?;
            let o = row_mut(out, i, 64)?;
            o.fill(f32::NEG_INFINITY);
            kernels::max_rows(o, pm, nb.get(..cnt).ok_or(RunError::Internal)?, 64)?;
            for (ov, qv) in o.iter_mut().zip(q.iter()) {
                *ov += *qv;
            }
            relu(o);
        }
    }
    Ok(())
}

fn sa_layer(
    w: &SaW<'_>,
    x: &[f32],
    m: usize,
    out: &mut [f32],
    arena: &mut Arena<'_>,
) -> Result<(), RunError> {
    let mut a = arena.scope();
    // `qk`, `e` and `v` are written in full before any read; `r` and `colsum` accumulate
    let qk = a.take_overwritten(mul(m, 16)?)?;
    let e = a.take_overwritten(mul(m, m)?)?;
    let v = a.take_overwritten(mul(m, 64)?)?;
    let r = a.take(mul(m, 64)?)?;
    let colsum = a.take(m)?;
    lin_t(qk, x, &w.qk, m, &mut a)?;
    for i in 0..m {
        let qi = row(qk, i, 16)?;
        let ei = row_mut(e, i, m)?;
        for (j, ev) in ei.iter_mut().enumerate() {
            *ev = dot(qi, row(qk, j, 16)?);
        }
        kernels::softmax(ei);
    }
    for i in 0..m {
        for (s, ev) in colsum.iter_mut().zip(row(e, i, m)?.iter()) {
            *s += *ev;
        }
    }
    for i in 0..m {
        for (ev, s) in row_mut(e, i, m)?.iter_mut().zip(colsum.iter()) {
            *ev /= 1e-9 + *s;
        }
    }
    lin_t(v, x, &w.v, m, &mut a)?;
    // r[j] = sum_i A[i][j] v[i]  (sequential in i)
    for j in 0..m {
        let rj = row_mut(r, j, 64)?;
        for i in 0..m {
            let aij = *e.get(i * m + j).ok_or(RunError::Internal)?;
            kernels::axpy(rj, aij, row(v, i, 64)?);
        }
        // d = x - r
        for (rv, xv) in rj.iter_mut().zip(row(x, j, 64)?.iter()) {
            *rv = *xv - *rv;
        }
    }
    lin_t(out, r, &w.trans, m, &mut a)?;
    relu(out);
    kernels::add_assign(out, x);
    Ok(())
}

/// Encodes one object. Inputs must have passed [`validate`].
pub fn encode(
    w: &PctW<'_>,
    d: &PctDims,
    xyz: &[[f32; 3]],
    rgb: Option<&[[f32; 3]]>,
    arena: &mut Arena<'_>,
) -> Result<Encoded, RunError> {
    if d.s1 > MAX_CENTRES
        || d.k1 > MAX_NEIGHBOURS
        || d.k2 > MAX_NEIGHBOURS
        || d.s2 > d.s1
        || xyz.len() != d.n
    {
        return Err(RunError::BadLayout);
    }
    let ctr = center(xyz);
    let mut a = arena.scope();
    let pbuf = a.take(mul(d.n, 3)?)?;
    centred(xyz, &ctr, pbuf)?;
    let p = Soa::from_flat(pbuf, d.n)?;
    let cbuf = a.take(mul(d.s1, 3)?)?;
    let f0 = a.take(mul(d.s1, 64)?)?;
    let f1 = a.take(mul(d.s2, 64)?)?;
    let idx1 = a.take_u32(d.s1)?;
    stage1(w, d, &p, rgb, cbuf, idx1, f0, &mut a.scope())?;
    let cx = Soa::from_flat(cbuf, d.s1)?;
    stage2(w, d, &cx, f0, f1, &mut a.scope())?;
    let feature = pool(w, d.s2, f1, &mut a.scope())?;
    Ok(Encoded {
        center: ctr,
        feature,
    })
}

/// The points less their centre, as three coordinate arrays in `pbuf` (`[x..., y..., z...]`).
fn centred(xyz: &[[f32; 3]], ctr: &[f32; 3], pbuf: &mut [f32]) -> Result<(), RunError> {
    let n = xyz.len();
    let (px, rest) = pbuf.split_at_mut_checked(n).ok_or(RunError::Internal)?;
    let (py, pz) = rest.split_at_mut_checked(n).ok_or(RunError::Internal)?;
    for (((x, y), z), q) in px
        .iter_mut()
        .zip(py.iter_mut())
        .zip(pz.iter_mut())
        .zip(xyz.iter())
    {
        *x = q[0] - ctr[0];
        *y = q[1] - ctr[1];
        *z = q[2] - ctr[2];
    }
    Ok(())
}

/// Point `i`'s input row: its centred coordinates, then its colour when the network takes
/// 6 channels.
fn input_row(
    p: &Soa<'_>,
    rgb: Option<&[[f32; 3]]>,
    c: usize,
    i: usize,
    dst: &mut [f32],
) -> Result<(), RunError> {
    let q = p.get(i)?;
    let (a3, b3) = dst
        .split_at_mut_checked(3.min(dst.len()))
        .ok_or(RunError::Internal)?;
    a3.copy_checked(q.get(..a3.len()).ok_or(RunError::Internal)?)?;
    if c == 6 {
        let col = rgb.and_then(|r| r.get(i)).ok_or(RunError::Internal)?;
        b3.copy_checked(col.get(..b3.len()).ok_or(RunError::Internal)?)?;
    }
    Ok(())
}

/// Stage 1 on the `n` points: per-point features (`conv1`, then `gather_local_0`'s first
/// half), FPS of `s1` centres (`idx1`, their coordinates into `cbuf`), kNN and grouping into
/// the centres' features `f0`.
#[allow(clippy::too_many_arguments)]
fn stage1(
    w: &PctW<'_>,
    d: &PctDims,
    p: &Soa<'_>,
    rgb: Option<&[[f32; 3]]>,
    cbuf: &mut [f32],
    idx1: &mut [u32],
    f0: &mut [f32],
    g: &mut Arena<'_>,
) -> Result<(), RunError> {
    let (n, c) = (d.n, d.c);
    let dist = g.take(n)?;
    // every row is written by the per-point loop below before the grouping reads any
    let pm = g.take_overwritten(mul(n, 64)?)?;
    let blk = BLOCK.min(n);
    let hb = g.take(mul(blk, 64)?)?;
    let xb = g.take(mul(blk, c)?)?;
    let hc = g.take(QBLOCK * 64)?;
    let q = g.take(QBLOCK * 64)?;
    // the transposes write every element
    let conv1_t = g.take_overwritten(mul(c, 64)?)?;
    kernels::transpose_w(conv1_t, w.conv1.w, 64, c, c)?;
    let gl0_int8 = int8(&w.gl0.w);
    let gl0_t = g.take_overwritten(if gl0_int8 { 0 } else { 64 * 64 })?;
    if !gl0_int8 {
        kernels::transpose_w(gl0_t, w.gl0.w, 64, 64, 128)?;
    }
    let mut start = 0usize;
    while start < n {
        let rows = blk.min(n - start);
        for r in 0..rows {
            input_row(p, rgb, c, start + r, row_mut(xb, r, c)?)?;
        }
        kernels::linear_t(hb, xb, conv1_t, w.conv1.b, rows, c, 64)?;
        relu(hb);
        let dst = pm
            .get_mut(start * 64..(start + rows) * 64)
            .ok_or(RunError::Internal)?;
        if gl0_int8 {
            half_conv(dst, hb, &w.gl0, rows, false, false)?;
        } else {
            kernels::linear_t(dst, hb, gl0_t, None, rows, 64, 64)?;
        }
        start += rows;
    }
    if !gl0_int8 {
        // the per-point half is done: the buffer takes the centre half's transpose
        kernels::transpose_w(gl0_t, w.gl0.w.skip_cols(64)?, 64, 64, 128)?;
    }
    let gl0_t: &[f32] = gl0_t;
    let ord = order_points(p, g)?;
    let fs = g.take(fps_scratch_floats(n)?)?;
    fps(&ord, dist, fs, idx1)?;
    let s1 = d.s1;
    let (cxs, rest) = cbuf.split_at_mut_checked(s1).ok_or(RunError::Internal)?;
    let (cys, czs) = rest.split_at_mut_checked(s1).ok_or(RunError::Internal)?;
    for (((x, y), z), &ci) in cxs
        .iter_mut()
        .zip(cys.iter_mut())
        .zip(czs.iter_mut())
        .zip(idx1.iter())
    {
        let q3 = p.get(ci as usize)?;
        *x = q3[0];
        *y = q3[1];
        *z = q3[2];
    }
    // a centre's own row of the grouped difference: its features recomputed from its input
    let mut xc = [0.0f32; QBLOCK * 6];
    let mut fc = |blk: &[u32], qout: &mut [f32]| -> Result<(), RunError> {
        let rows = blk.len();
        for (r, &ci) in blk.iter().enumerate() {
            input_row(
                p,
                rgb,
                c,
                ci as usize,
                xc.get_mut(r * c..r * c + c).ok_or(RunError::Internal)?,
            )?;
        }
        let hcb = hc.get_mut(..rows * 64).ok_or(RunError::Internal)?;
        kernels::linear_t(hcb, &xc, conv1_t, w.conv1.b, rows, c, 64)?;
        relu(hcb);
        centre_half(qout, hcb, &w.gl0, gl0_t, rows)
    };
    group(p, idx1, d.k1, pm, &mut fc, q, f0, dist, &ord)
}

/// Stage 2 on the `s1` centres `cx` with features `f0`: `gather_local_1`'s first half, FPS of
/// `s2` centres, kNN and grouping into `f1`.
fn stage2(
    w: &PctW<'_>,
    d: &PctDims,
    cx: &Soa<'_>,
    f0: &[f32],
    f1: &mut [f32],
    g: &mut Arena<'_>,
) -> Result<(), RunError> {
    let dist = g.take(d.s1)?;
    let gath = g.take(QBLOCK * 64)?;
    // written in full (all `s1` rows) before the grouping reads it
    let pm = g.take_overwritten(mul(d.s1, 64)?)?;
    let q = g.take(QBLOCK * 64)?;
    let gl1_int8 = int8(&w.gl1.w);
    // the transposes write every element
    let gl1_t = g.take_overwritten(if gl1_int8 { 0 } else { 64 * 64 })?;
    if gl1_int8 {
        half_conv(pm, f0, &w.gl1, d.s1, false, false)?;
    } else {
        kernels::transpose_w(gl1_t, w.gl1.w, 64, 64, 128)?;
        kernels::linear_t(pm, f0, gl1_t, None, d.s1, 64, 64)?;
        // then the centre half's transpose in the same buffer
        kernels::transpose_w(gl1_t, w.gl1.w.skip_cols(64)?, 64, 64, 128)?;
    }
    let gl1_t: &[f32] = gl1_t;
    let idx2 = g.take_u32(d.s2)?;
    let ord = order_points(cx, g)?;
    let fs = g.take(fps_scratch_floats(d.s1)?)?;
    fps(&ord, dist, fs, idx2)?;
    let mut fc = |blk: &[u32], qout: &mut [f32]| -> Result<(), RunError> {
        for (r, &ci) in blk.iter().enumerate() {
            row_mut(gath, r, 64)?.copy_checked(row(f0, ci as usize, 64)?)?;
        }
        centre_half(qout, gath, &w.gl1, gl1_t, blk.len())
    };
    group(cx, idx2, d.k2, pm, &mut fc, q, f1, dist, &ord)
}

/// The `m` stage-2 features `f1` to the object feature: `pt_last` (two convolutions and two
/// offset-attention layers), `conv_fuse` on their concatenation, max pool, `linear1`, `linear2`.
fn pool(w: &PctW<'_>, m: usize, f1: &[f32], g: &mut Arena<'_>) -> Result<[f32; 256], RunError> {
    // every buffer below is written in full (by a linear kernel or a copy) before any read
    let tmp = g.take_overwritten(mul(m, 64)?)?;
    let y = g.take_overwritten(mul(m, 64)?)?;
    let y1 = g.take_overwritten(mul(m, 64)?)?;
    let y2 = g.take_overwritten(mul(m, 64)?)?;
    lin_t(tmp, f1, &w.pt_conv1, m, g)?;
    relu(tmp);
    lin_t(y, tmp, &w.pt_conv2, m, g)?;
    relu(y);
    sa_layer(&w.sa[0], y, m, y1, g)?;
    sa_layer(&w.sa[1], y1, m, y2, g)?;
    let mut h = g.scope();
    let z = h.take_overwritten(mul(m, 192)?)?;
    let u = h.take_overwritten(mul(m, 256)?)?;
    let gmax = h.take(256)?;
    let hid = h.take(256)?;
    for i in 0..m {
        let zr = row_mut(z, i, 192)?;
        let (za, rest) = zr.split_at_mut_checked(64).ok_or(RunError::Internal)?;
        let (zb, zc) = rest.split_at_mut_checked(64).ok_or(RunError::Internal)?;
        za.copy_checked(row(y1, i, 64)?)?;
        zb.copy_checked(row(y2, i, 64)?)?;
        zc.copy_checked(row(f1, i, 64)?)?;
    }
    lin_rows(u, z, &w.fuse, m)?;
    gmax.fill(f32::NEG_INFINITY);
    for ur in u.chunks_exact(256) {
        for (gv, uv) in gmax.iter_mut().zip(ur.iter()) {
            *gv = if *uv > *gv { *uv } else { *gv };
        }
    }
    for v in gmax.iter_mut() {
        *v = leaky(*v, 0.2);
    }
    lin_rows(hid, gmax, &w.linear1, 1)?;
    relu(hid);
    let mut feature = [0.0f32; 256];
    lin_rows(&mut feature, hid, &w.linear2, 1)?;
    Ok(feature)
}
