//! Post-norm transformer layers (PyTorch `TransformerEncoderLayer` / `TransformerDecoderLayer`,
//! ReLU, dropout off) with multi-head attention (`in_proj` rows `[Wq; Wk; Wv]`,
//! scores scaled by `1/sqrt(head_dim)`). Masked (padding) keys are simply not part of the
//! key set: their softmax weight is exactly zero in PyTorch as well.

use crate::arena::{mul, Arena, Floats};
use crate::error::Error;
use crate::kernels::CopyChecked;
use crate::kernels::{
    add_assign, axpy, dot, layer_norm, layer_norm_rows, linear_ex_w, linear_w, relu, softmax, Layout,
};
use crate::weights::{AttnW, DecLayerW, EncLayerW, Lin, Norm};

/// Longest key sequence supported (scores live on the stack).
pub const MAX_SEQ: usize = 64;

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

fn lin_rows(y: &mut [f32], x: &[f32], l: &Lin<'_>, rows: usize) -> Result<(), Error> {
    linear_w(y, x, l.w, l.b, rows, l.inp(), l.out())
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
) -> Result<(), Error> {
    if nk == 0 || nk > MAX_SEQ {
        return Err(Error::Internal);
    }
    let hd = dims.head_dim();
    let scale = 1.0 / libm::sqrtf(hd as f32);
    let mut scores = [0.0f32; MAX_SEQ];
    let scores = scores.get_mut(..nk).ok_or(Error::Internal)?;
    for h in 0..dims.heads {
        let off = h * hd;
        let qh = q.get(off..off + hd).ok_or(Error::Internal)?;
        for (j, s) in scores.iter_mut().enumerate() {
            let kj = k
                .get(j * k_stride + off..j * k_stride + off + hd)
                .ok_or(Error::Internal)?;
            *s = dot(qh, kj) * scale;
        }
        softmax(scores);
        let oh = out.get_mut(off..off + hd).ok_or(Error::Internal)?;
        oh.fill(0.0);
        for (j, s) in scores.iter().enumerate() {
            let vj = v
                .get(j * v_stride + off..j * v_stride + off + hd)
                .ok_or(Error::Internal)?;
            axpy(oh, *s, vj);
        }
    }
    Ok(())
}

/// Scratch of one encoder layer over `l` tokens.
pub fn encoder_scratch(l: usize, dims: &Dims) -> Result<usize, Error> {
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
) -> Result<(), Error> {
    let d = dims.d;
    let mut a = arena.scope();
    let qkv = a.take(mul(l, 3 * d)?)?;
    let att = a.take(mul(l, d)?)?;
    let proj = a.take(mul(l, d)?)?;
    let ff = a.take(mul(l, dims.ff)?)?;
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
) -> Result<(), Error> {
    let d = dims.d;
    lin_rows(qkv, x, &w.in_proj, l)?;
    let ks = qkv.get(d..).ok_or(Error::Internal)?;
    let vs = qkv.get(2 * d..).ok_or(Error::Internal)?;
    for i in 0..l {
        let qi = qkv.get(i * 3 * d..i * 3 * d + d).ok_or(Error::Internal)?;
        let oi = att.get_mut(i * d..i * d + d).ok_or(Error::Internal)?;
        attend(qi, ks, 3 * d, vs, 3 * d, l, dims, oi)?;
    }
    lin_rows(proj, att, &w.out, l)
}

/// Applies a final LayerNorm to each row.
pub fn final_norm(x: &mut [f32], d: usize, n: &Norm<'_>) {
    layer_norm_rows(x, d, n.g, n.b);
}

/// Cached keys/values of an incremental decoder.
pub struct DecoderCache<'a> {
    /// `[layers][s][d]` cross-attention keys of the memory.
    pub cross_k: &'a mut [f32],
    pub cross_v: &'a mut [f32],
    /// `[layers][t][d]` self-attention keys/values of the target slots decoded so far.
    pub self_k: &'a mut [f32],
    pub self_v: &'a mut [f32],
    pub s: usize,
    pub t: usize,
}

fn mul3c(a: usize, b: usize, c: usize) -> Result<usize, Error> {
    crate::arena::mul3(a, b, c)
}

impl core::fmt::Debug for DecoderCache<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("DecoderCache")
            .field("s", &self.s)
            .field("t", &self.t)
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
    ) -> Result<Self, Error> {
        let c = mul3c(layers, s, d)?;
        let sf = mul3c(layers, t, d)?;
        Ok(DecoderCache {
            cross_k: arena.take(c)?,
            cross_v: arena.take(c)?,
            self_k: arena.take(sf)?,
            self_v: arena.take(sf)?,
            s,
            t,
        })
    }

    /// Projects the memory `[s][d]` to every layer's cross-attention keys and values.
    pub fn fill_cross(
        &mut self,
        layers: &[DecLayerW<'_>],
        memory: &[f32],
        d: usize,
    ) -> Result<(), Error> {
        let s = self.s;
        for (li, lw) in layers.iter().enumerate() {
            let w = lw.cross.in_proj.w;
            let b = lw.cross.in_proj.b.ok_or(Error::Internal)?;
            let kw = w.rows(d, d, d)?;
            let vw = w.rows(2 * d, d, d)?;
            let kb = b.get(d..2 * d).ok_or(Error::Internal)?;
            let vb = b.get(2 * d..3 * d).ok_or(Error::Internal)?;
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
                .ok_or(Error::Internal)?;
            linear_ex_w(ck, memory, kw, Some(kb), lay)?;
            let cv = self
                .cross_v
                .get_mut(li * s * d..(li + 1) * s * d)
                .ok_or(Error::Internal)?;
            linear_ex_w(cv, memory, vw, Some(vb), lay)?;
        }
        Ok(())
    }
}

/// Scratch of one [`decoder_step`].
pub fn step_scratch(dims: &Dims) -> usize {
    3 * dims.d + dims.d + dims.d + dims.d + dims.ff
}

/// Runs target slot `pos` through every decoder layer (causal: attends to slots `0..=pos`,
/// whose keys/values are in the cache), in place on `x [d]`, then the final norm.
pub fn decoder_step(
    layers: &[DecLayerW<'_>],
    final_n: &Norm<'_>,
    dims: &Dims,
    cache: &mut DecoderCache<'_>,
    pos: usize,
    x: &mut [f32],
    arena: &mut Arena<'_>,
) -> Result<(), Error> {
    let d = dims.d;
    if pos >= cache.t {
        return Err(Error::Internal);
    }
    let mut a = arena.scope();
    let qkv = a.take(3 * d)?;
    let att = a.take(d)?;
    let o = a.take(d)?;
    let q = a.take(d)?;
    let ff = a.take(dims.ff)?;
    let (s, t) = (cache.s, cache.t);
    for (li, lw) in layers.iter().enumerate() {
        // self attention (causal)
        lin_rows(qkv, x, &lw.self_attn.in_proj, 1)?;
        let base = li * t * d;
        {
            let kd = cache
                .self_k
                .get_mut(base + pos * d..base + pos * d + d)
                .ok_or(Error::Internal)?;
            kd.copy_checked(qkv.get(d..2 * d).ok_or(Error::Internal)?)?;
            let vd = cache
                .self_v
                .get_mut(base + pos * d..base + pos * d + d)
                .ok_or(Error::Internal)?;
            vd.copy_checked(qkv.get(2 * d..3 * d).ok_or(Error::Internal)?)?;
        }
        let ks = cache
            .self_k
            .get(base..base + t * d)
            .ok_or(Error::Internal)?;
        let vs = cache
            .self_v
            .get(base..base + t * d)
            .ok_or(Error::Internal)?;
        attend(
            qkv.get(..d).ok_or(Error::Internal)?,
            ks,
            d,
            vs,
            d,
            pos + 1,
            dims,
            att,
        )?;
        lin_rows(o, att, &lw.self_attn.out, 1)?;
        add_assign(x, o);
        layer_norm(x, lw.norm1.g, lw.norm1.b);
        // cross attention over the memory
        let qw = lw.cross.in_proj.w.rows(0, d, d)?;
        let qb = lw.cross.in_proj.b.and_then(|b| b.get(..d));
        linear_w(q, x, qw, qb, 1, d, d)?;
        let cb = li * s * d;
        let ck = cache.cross_k.get(cb..cb + s * d).ok_or(Error::Internal)?;
        let cv = cache.cross_v.get(cb..cb + s * d).ok_or(Error::Internal)?;
        attend(q, ck, d, cv, d, s, dims, att)?;
        lin_rows(o, att, &lw.cross.out, 1)?;
        add_assign(x, o);
        layer_norm(x, lw.norm2.g, lw.norm2.b);
        // feed-forward
        lin_rows(ff, x, &lw.ff1, 1)?;
        relu(ff);
        lin_rows(o, ff, &lw.ff2, 1)?;
        add_assign(x, o);
        layer_norm(x, lw.norm3.g, lw.norm3.b);
    }
    layer_norm(x, final_n.g, final_n.b);
    Ok(())
}
