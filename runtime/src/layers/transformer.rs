//! Post-norm transformer layers (PyTorch `TransformerEncoderLayer` / `TransformerDecoderLayer`,
//! ReLU, dropout off) with multi-head attention (`in_proj` rows `[Wq; Wk; Wv]`,
//! scores scaled by `1/sqrt(head_dim)`). Masked (padding) keys are simply not part of the
//! key set: their softmax weight is exactly zero in PyTorch as well.

use crate::arena::{mul, Arena, Floats};
use crate::error::LoadError;
use crate::error::RunError;
use crate::kernels::CopyChecked;
use crate::kernels::{
    add_assign, axpy, dot, layer_norm, layer_norm_rows, linear_ex_w, linear_w, relu, softmax,
    Layout,
};
use crate::weights::{name, u32c, Lin, Loader, Norm, TensorSource};

/// Multi-head attention: `in_proj` rows `[Wq; Wk; Wv]`, then `out_proj`.
#[derive(Clone, Copy, Debug)]
pub struct AttnW<'a> {
    pub in_proj: Lin<'a>,
    pub out: Lin<'a>,
}

/// Post-norm `TransformerEncoderLayer`.
#[derive(Clone, Copy, Debug)]
pub struct EncLayerW<'a> {
    pub attn: AttnW<'a>,
    pub ff1: Lin<'a>,
    pub ff2: Lin<'a>,
    pub norm1: Norm<'a>,
    pub norm2: Norm<'a>,
}

/// Post-norm `TransformerDecoderLayer`.
#[derive(Clone, Copy, Debug)]
pub struct DecLayerW<'a> {
    pub self_attn: AttnW<'a>,
    pub cross: AttnW<'a>,
    pub ff1: Lin<'a>,
    pub ff2: Lin<'a>,
    pub norm1: Norm<'a>,
    pub norm2: Norm<'a>,
    pub norm3: Norm<'a>,
}

impl<'a> AttnW<'a> {
    /// The attention block `n` of width `d`.
    pub(crate) fn load<S: TensorSource<'a>>(
        l: &mut Loader<'_, 'a, S>,
        n: &str,
        d: usize,
    ) -> Result<Self, LoadError> {
        let w = l.wt(&name(&[n, ".in_proj_weight"])?, &[u32c(3 * d)?, u32c(d)?])?;
        let b = l.t(&name(&[n, ".in_proj_bias"])?, &[u32c(3 * d)?])?;
        let out = l.lin(&name(&[n, ".out_proj"])?, d, d, true)?;
        Ok(AttnW {
            in_proj: Lin {
                w,
                b: Some(b),
                out_features: u32c(3 * d)?,
                in_features: u32c(d)?,
            },
            out,
        })
    }
}

impl<'a> EncLayerW<'a> {
    /// Encoder layer `p`.
    pub(crate) fn load<S: TensorSource<'a>>(
        l: &mut Loader<'_, 'a, S>,
        p: &str,
        d: usize,
        ff: usize,
    ) -> Result<Self, LoadError> {
        Ok(EncLayerW {
            attn: AttnW::load(l, &name(&[p, ".self_attn"])?, d)?,
            ff1: l.lin(&name(&[p, ".linear1"])?, ff, d, true)?,
            ff2: l.lin(&name(&[p, ".linear2"])?, d, ff, true)?,
            norm1: l.norm(&name(&[p, ".norm1"])?, d)?,
            norm2: l.norm(&name(&[p, ".norm2"])?, d)?,
        })
    }
}

impl<'a> DecLayerW<'a> {
    /// Decoder layer `p`.
    pub(crate) fn load<S: TensorSource<'a>>(
        l: &mut Loader<'_, 'a, S>,
        p: &str,
        d: usize,
        ff: usize,
    ) -> Result<Self, LoadError> {
        Ok(DecLayerW {
            self_attn: AttnW::load(l, &name(&[p, ".self_attn"])?, d)?,
            cross: AttnW::load(l, &name(&[p, ".multihead_attn"])?, d)?,
            ff1: l.lin(&name(&[p, ".linear1"])?, ff, d, true)?,
            ff2: l.lin(&name(&[p, ".linear2"])?, d, ff, true)?,
            norm1: l.norm(&name(&[p, ".norm1"])?, d)?,
            norm2: l.norm(&name(&[p, ".norm2"])?, d)?,
            norm3: l.norm(&name(&[p, ".norm3"])?, d)?,
        })
    }
}

pub use crate::limits::MAX_SEQ;

/// Transformer sizes.
#[derive(Clone, Copy, Debug)]
pub struct Dims {
    pub d: usize,
    pub heads: usize,
    pub ff: usize,
}

impl Dims {
    /// The dimensions a network configuration gives.
    pub fn of(c: &crate::format::NetworkConfig) -> Self {
        Dims {
            d: c.d_model as usize,
            heads: c.num_heads as usize,
            ff: c.ff_dim as usize,
        }
    }
    fn head_dim(&self) -> usize {
        self.d / self.heads.max(1)
    }
}

fn lin_rows(y: &mut [f32], x: &[f32], l: &Lin<'_>, rows: usize) -> Result<(), RunError> {
    Ok(linear_w(y, x, l.w, l.b, rows, l.inp(), l.out())?)
}

/// Attention of one query row over `nk` keys/values stored as rows with the given strides.
/// `q`, `out`: `d` values. Heads are contiguous `head_dim` slices.
#[allow(clippy::too_many_arguments)]
fn attend(
    q: &[f32],
    k: &[f32],
    k_stride: usize,
    v: &[f32],
    v_stride: usize,
    nk: usize,
    dims: &Dims,
    out: &mut [f32],
) -> Result<(), RunError> {
    if nk == 0 || nk > MAX_SEQ {
        return Err(RunError::BadLayout);
    }
    let hd = dims.head_dim();
    let scale = 1.0 / libm::sqrtf(hd as f32);
    let mut scores = [0.0f32; MAX_SEQ];
    let scores = scores.get_mut(..nk).ok_or(RunError::Internal)?;
    for h in 0..dims.heads {
        let off = h * hd;
        let qh = q.get(off..off + hd).ok_or(RunError::Internal)?;
        for (j, s) in scores.iter_mut().enumerate() {
            let kj = k
                .get(j * k_stride + off..j * k_stride + off + hd)
                .ok_or(RunError::Internal)?;
            *s = dot(qh, kj) * scale;
        }
        softmax(scores);
        let oh = out.get_mut(off..off + hd).ok_or(RunError::Internal)?;
        oh.fill(0.0);
        for (j, s) in scores.iter().enumerate() {
            let vj = v
                .get(j * v_stride + off..j * v_stride + off + hd)
                .ok_or(RunError::Internal)?;
            axpy(oh, *s, vj);
        }
    }
    Ok(())
}

/// Scratch of one encoder layer over `l` tokens.
pub fn encoder_scratch(l: usize, dims: &Dims) -> Result<usize, RunError> {
    Floats(0)
        .plus(mul(l, 3 * dims.d)?)?
        .plus(mul(l, dims.d)?)?
        .plus(mul(l, dims.d)?)?
        .plus(mul(l, dims.ff)?)
        .map(|f| f.0)
}

/// One post-norm encoder layer, in place on `x [l][d]` (all `l` tokens are valid keys).
pub fn encoder_layer(
    w: &EncLayerW<'_>,
    dims: &Dims,
    x: &mut [f32],
    l: usize,
    arena: &mut Arena<'_>,
) -> Result<(), RunError> {
    let d = dims.d;
    let mut a = arena.scope();
    // written in full by the linear kernels before any read (the attention output `att`,
    // written head by head, stays zeroed)
    let qkv = a.take_overwritten(mul(l, 3 * d)?)?;
    let att = a.take(mul(l, d)?)?;
    let proj = a.take_overwritten(mul(l, d)?)?;
    let ff = a.take_overwritten(mul(l, dims.ff)?)?;
    self_attention(&w.attn, dims, x, l, qkv, att, proj)?;
    add_assign(x, proj);
    layer_norm_rows(x, d, w.norm1.g, w.norm1.b);
    lin_rows(ff, x, &w.ff1, l)?;
    relu(ff);
    lin_rows(proj, ff, &w.ff2, l)?;
    add_assign(x, proj);
    layer_norm_rows(x, d, w.norm2.g, w.norm2.b);
    Ok(())
}

fn self_attention(
    w: &AttnW<'_>,
    dims: &Dims,
    x: &[f32],
    l: usize,
    qkv: &mut [f32],
    att: &mut [f32],
    proj: &mut [f32],
) -> Result<(), RunError> {
    let d = dims.d;
    lin_rows(qkv, x, &w.in_proj, l)?;
    let ks = qkv.get(d..).ok_or(RunError::Internal)?;
    let vs = qkv.get(2 * d..).ok_or(RunError::Internal)?;
    for i in 0..l {
        let qi = qkv
            .get(i * 3 * d..i * 3 * d + d)
            .ok_or(RunError::Internal)?;
        let oi = att.get_mut(i * d..i * d + d).ok_or(RunError::Internal)?;
        attend(qi, ks, 3 * d, vs, 3 * d, l, dims, oi)?;
    }
    lin_rows(proj, att, &w.out, l)
}

/// Applies a final LayerNorm to each row.
pub fn final_norm(x: &mut [f32], d: usize, n: &Norm<'_>) {
    layer_norm_rows(x, d, n.g, n.b);
}

/// Cached keys/values of an incremental decoder decoding `rows` sequences together (the
/// samples of one batch): the memory is shared, the target slots are per row.
pub struct DecoderCache<'a> {
    /// `[layers][s][d]` cross-attention keys of the memory.
    pub cross_k: &'a mut [f32],
    pub cross_v: &'a mut [f32],
    /// `[rows][layers][t][d]` self-attention keys/values of the target slots decoded so far.
    pub self_k: &'a mut [f32],
    pub self_v: &'a mut [f32],
    pub s: usize,
    pub t: usize,
    pub rows: usize,
    layers: usize,
}

fn mul3c(a: usize, b: usize, c: usize) -> Result<usize, RunError> {
    crate::arena::mul3(a, b, c)
}

impl core::fmt::Debug for DecoderCache<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("DecoderCache")
            .field("s", &self.s)
            .field("t", &self.t)
            .field("rows", &self.rows)
            .finish()
    }
}

impl<'a> DecoderCache<'a> {
    pub fn new(
        arena: &mut Arena<'a>,
        layers: usize,
        s: usize,
        t: usize,
        d: usize,
        rows: usize,
    ) -> Result<Self, RunError> {
        let c = mul3c(layers, s, d)?;
        let sf = mul(mul3c(layers, t, d)?, rows)?;
        Ok(DecoderCache {
            cross_k: arena.take(c)?,
            cross_v: arena.take(c)?,
            self_k: arena.take(sf)?,
            self_v: arena.take(sf)?,
            s,
            t,
            rows,
            layers,
        })
    }

    /// Copies row 0's self-attention keys/values of slot `pos` (every layer) to rows
    /// `1..rows`: a slot decoded once for all rows (the start token) is then every row's.
    pub fn share_slot(&mut self, pos: usize, d: usize) -> Result<(), RunError> {
        if pos >= self.t {
            return Err(RunError::BadLayout);
        }
        let per_row = self.layers * self.t * d;
        for buf in [&mut *self.self_k, &mut *self.self_v] {
            let (first, rest) = buf
                .split_at_mut_checked(per_row)
                .ok_or(RunError::Internal)?;
            for li in 0..self.layers {
                let at = (li * self.t + pos) * d;
                let src = first.get(at..at + d).ok_or(RunError::Internal)?;
                // by index, not chunks_exact_mut: a zero chunk size would link core's panic
                for r in 0..self.rows.saturating_sub(1) {
                    let dst = mul(r, per_row)? + at;
                    rest.get_mut(dst..dst + d)
                        .ok_or(RunError::Internal)?
                        .copy_checked(src)?;
                }
            }
        }
        Ok(())
    }

    /// Row `r`'s keys or values of layer `li`, `[t][d]`.
    fn self_rows(
        buf: &[f32],
        r: usize,
        li: usize,
        layers: usize,
        t: usize,
        d: usize,
    ) -> Result<&[f32], RunError> {
        let at = (r * layers + li) * t * d;
        buf.get(at..at + t * d).ok_or(RunError::Internal)
    }

    /// Projects the memory `[s][d]` to every layer's cross-attention keys and values.
    pub fn fill_cross(
        &mut self,
        layers: &[DecLayerW<'_>],
        memory: &[f32],
        d: usize,
    ) -> Result<(), RunError> {
        let s = self.s;
        for (li, lw) in layers.iter().enumerate() {
            let w = lw.cross.in_proj.w;
            let b = lw.cross.in_proj.b.ok_or(RunError::Internal)?;
            let kw = w.rows(d, d, d)?;
            let vw = w.rows(2 * d, d, d)?;
            let kb = b.get(d..2 * d).ok_or(RunError::Internal)?;
            let vb = b.get(2 * d..3 * d).ok_or(RunError::Internal)?;
            let lay = Layout {
                rows: s,
                k: d,
                out: d,
                x_stride: d,
                w_stride: d,
                y_stride: d,
            };
            let ck = self
                .cross_k
                .get_mut(li * s * d..(li + 1) * s * d)
                .ok_or(RunError::Internal)?;
            linear_ex_w(ck, memory, kw, Some(kb), lay)?;
            let cv = self
                .cross_v
                .get_mut(li * s * d..(li + 1) * s * d)
                .ok_or(RunError::Internal)?;
            linear_ex_w(cv, memory, vw, Some(vb), lay)?;
        }
        Ok(())
    }
}

/// Scratch of one [`decoder_step`] over `rows` rows.
pub fn step_scratch(dims: &Dims, rows: usize) -> Result<usize, RunError> {
    mul(3 * dims.d + dims.d + dims.d + dims.d + dims.ff, rows)
}

/// Runs target slot `pos` of the first `rows` cached sequences through every decoder layer
/// (causal: row `r` attends to its own slots `0..=pos`, whose keys/values are in the cache),
/// in place on `x [rows][d]`, then the final norm. Every linear layer takes all rows at
/// once, so each weight is read once per step; the per-row arithmetic is that of one row
/// (the kernels' row grouping never changes a result), so a row's bits do not depend on
/// `rows`.
#[allow(clippy::too_many_arguments)]
pub fn decoder_step(
    layers: &[DecLayerW<'_>],
    final_n: &Norm<'_>,
    dims: &Dims,
    cache: &mut DecoderCache<'_>,
    pos: usize,
    x: &mut [f32],
    rows: usize,
    arena: &mut Arena<'_>,
) -> Result<(), RunError> {
    let d = dims.d;
    if pos >= cache.t || rows == 0 || rows > cache.rows {
        return Err(RunError::BadLayout);
    }
    let x = x.get_mut(..mul(rows, d)?).ok_or(RunError::BadLayout)?;
    let mut a = arena.scope();
    // written in full by the linear kernels before any read (`att` stays zeroed, as above)
    let qkv = a.take_overwritten(mul(rows, 3 * d)?)?;
    let att = a.take(mul(rows, d)?)?;
    let o = a.take_overwritten(mul(rows, d)?)?;
    let q = a.take_overwritten(mul(rows, d)?)?;
    let ff = a.take_overwritten(mul(rows, dims.ff)?)?;
    let (s, t, nl) = (cache.s, cache.t, cache.layers);
    for (li, lw) in layers.iter().enumerate() {
        // self attention (causal), each row over its own slots
        lin_rows(qkv, x, &lw.self_attn.in_proj, rows)?;
        for r in 0..rows {
            let qkv_r = qkv
                .get(r * 3 * d..(r + 1) * 3 * d)
                .ok_or(RunError::Internal)?;
            let at = ((r * nl + li) * t + pos) * d;
            cache
                .self_k
                .get_mut(at..at + d)
                .ok_or(RunError::Internal)?
                .copy_checked(qkv_r.get(d..2 * d).ok_or(RunError::Internal)?)?;
            cache
                .self_v
                .get_mut(at..at + d)
                .ok_or(RunError::Internal)?
                .copy_checked(qkv_r.get(2 * d..3 * d).ok_or(RunError::Internal)?)?;
            let ks = DecoderCache::self_rows(cache.self_k, r, li, nl, t, d)?;
            let vs = DecoderCache::self_rows(cache.self_v, r, li, nl, t, d)?;
            let att_r = att.get_mut(r * d..(r + 1) * d).ok_or(RunError::Internal)?;
            attend(
                qkv_r.get(..d).ok_or(RunError::Internal)?,
                ks,
                d,
                vs,
                d,
                pos + 1,
                dims,
                att_r,
            )?;
        }
        lin_rows(o, att, &lw.self_attn.out, rows)?;
        add_assign(x, o);
        norm_rows(x, rows, d, &lw.norm1)?;
        // cross attention over the shared memory
        let qw = lw.cross.in_proj.w.rows(0, d, d)?;
        let qb = lw.cross.in_proj.b.and_then(|b| b.get(..d));
        linear_w(q, x, qw, qb, rows, d, d)?;
        let cb = li * s * d;
        let ck = cache
            .cross_k
            .get(cb..cb + s * d)
            .ok_or(RunError::Internal)?;
        let cv = cache
            .cross_v
            .get(cb..cb + s * d)
            .ok_or(RunError::Internal)?;
        for r in 0..rows {
            let qr = q.get(r * d..(r + 1) * d).ok_or(RunError::Internal)?;
            let ar = att.get_mut(r * d..(r + 1) * d).ok_or(RunError::Internal)?;
            attend(qr, ck, d, cv, d, s, dims, ar)?;
        }
        lin_rows(o, att, &lw.cross.out, rows)?;
        add_assign(x, o);
        norm_rows(x, rows, d, &lw.norm2)?;
        // feed-forward
        lin_rows(ff, x, &lw.ff1, rows)?;
        relu(ff);
        lin_rows(o, ff, &lw.ff2, rows)?;
        add_assign(x, o);
        norm_rows(x, rows, d, &lw.norm3)?;
    }
    norm_rows(x, rows, d, final_n)?;
    Ok(())
}

/// [`layer_norm`] of each `d`-wide row (the one-row kernel, so the bits are those of a
/// single-row step).
/// Rows by index, not `chunks_exact_mut(d)`, whose zero-size check would link core's panic
/// machinery into the C library (`.ci/capi.sh` forbids it).
fn norm_rows(x: &mut [f32], rows: usize, d: usize, n: &Norm<'_>) -> Result<(), RunError> {
    for r in 0..rows {
        layer_norm(
            x.get_mut(r * d..(r + 1) * d).ok_or(RunError::Internal)?,
            n.g,
            n.b,
        );
    }
    Ok(())
}
