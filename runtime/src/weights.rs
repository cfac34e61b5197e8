//! In-place tensor views (`Lin`, `Norm`) and the `Loader` that names and fetches them.
//!
//! Each block's weight struct and its `load` live beside its forward pass (`layers/pct.rs`,
//! `layers/mlp.rs`, `layers/transformer.rs`, `sampler.rs`, `nets/`). A network's `load` asks a
//! [`TensorSource`] for every tensor in a fixed order with the shape the configuration
//! implies; that order and those names ARE the file's canonical tensor list (`weights-tool`
//! enumerates them through `nets::for_each_tensor`).

use crate::digits::fmt_u32;
use crate::error::{LoadError, TensorName};
use crate::format::NetworkKind;
pub use crate::kernels::Wt;

pub use crate::limits::MAX_LAYERS;

/// Something that hands out a named tensor of an expected shape.
pub trait TensorSource<'a> {
    /// An f32 tensor (embeddings, norms, biases).
    fn take(
        &mut self,
        kind: NetworkKind,
        name: &str,
        shape: &[u32],
    ) -> Result<&'a [f32], LoadError>;
    /// A linear layer's `[out][in]` weight matrix, in any stored weight type.
    fn take_weight(
        &mut self,
        kind: NetworkKind,
        name: &str,
        shape: &[u32],
    ) -> Result<Wt<'a>, LoadError> {
        self.take(kind, name, shape).map(Wt::f32)
    }
}

/// What a tensor is to the runtime: which may be stored quantised.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TensorRole {
    /// A linear layer's `[out][in]` matrix: f32, f16 or int8 with row scales.
    Weight,
    /// Embedding table, norm parameter or bias: always f32.
    F32Only,
}

/// A linear layer (`[out][inp]` weight, PyTorch layout) or a folded 1x1 conv.
#[derive(Clone, Copy, Debug)]
pub struct Lin<'a> {
    pub w: Wt<'a>,
    pub b: Option<&'a [f32]>,
    /// `u32` keeps `Lin` (and so `Model`) small; use [`Lin::out`] / [`Lin::inp`].
    pub out_features: u32,
    pub in_features: u32,
}

impl Lin<'_> {
    /// Output features.
    pub fn out(&self) -> usize {
        self.out_features as usize
    }
    /// Input features.
    pub fn inp(&self) -> usize {
        self.in_features as usize
    }
}

/// LayerNorm affine parameters.
#[derive(Clone, Copy, Debug)]
pub struct Norm<'a> {
    pub g: &'a [f32],
    pub b: &'a [f32],
}

type Name = heapless::String<128>;

/// `parts` concatenated. Plain concatenation, not `format_args!`: the formatting machinery
/// would otherwise be linked into every firmware image just for tensor names.
pub(crate) fn name(parts: &[&str]) -> Result<Name, LoadError> {
    let mut s = Name::new();
    for p in parts {
        // longer than every name the layout builds
        s.push_str(p).map_err(|_| LoadError::SizeOverflow)?;
    }
    Ok(s)
}

/// Decimal digits of a layer index (below `MAX_LAYERS`, so always within `u32`).
pub(crate) fn dec(v: usize) -> heapless::String<10> {
    let mut buf = [0u8; 10];
    let mut s = heapless::String::new();
    // at most 10 ASCII digits: always fits
    let _ = s.push_str(fmt_u32(u32::try_from(v).unwrap_or(u32::MAX), &mut buf));
    s
}

/// Hands a network's blocks their tensors by name from a [`TensorSource`]: each block's
/// `load` (beside its forward pass in `layers/`, `nets/` and `sampler.rs`) asks for its
/// tensors in canonical order through these primitives.
pub(crate) struct Loader<'s, 'a, S: TensorSource<'a>> {
    src: &'s mut S,
    kind: NetworkKind,
    _p: core::marker::PhantomData<&'a ()>,
}

impl<'s, 'a, S: TensorSource<'a>> Loader<'s, 'a, S> {
    pub(crate) fn new(src: &'s mut S, kind: NetworkKind) -> Self {
        Loader {
            src,
            kind,
            _p: core::marker::PhantomData,
        }
    }
    /// An f32 tensor `n` (the network's prefix is added).
    pub(crate) fn t(&mut self, n: &str, shape: &[u32]) -> Result<&'a [f32], LoadError> {
        let full = name(&[self.kind.prefix(), n])?;
        self.src.take(self.kind, &full, shape)
    }
    /// A weight matrix `n` as stored. An int8 matrix computes in int8 (activations quantised
    /// at run time: docs/contract.md, "Int8 arithmetic"); a file keeps a layer wider by
    /// storing it in f16 (the point cloud encoder's first conv).
    pub(crate) fn wt(&mut self, n: &str, shape: &[u32]) -> Result<Wt<'a>, LoadError> {
        let full = name(&[self.kind.prefix(), n])?;
        self.src.take_weight(self.kind, &full, shape)
    }
    /// A linear layer `n` (`n.weight` `[out][inp]`, `n.bias` if `bias`).
    pub(crate) fn lin(
        &mut self,
        n: &str,
        out: usize,
        inp: usize,
        bias: bool,
    ) -> Result<Lin<'a>, LoadError> {
        let w = self.wt(&name(&[n, ".weight"])?, &[u32c(out)?, u32c(inp)?])?;
        let b = if bias {
            Some(self.t(&name(&[n, ".bias"])?, &[u32c(out)?])?)
        } else {
            None
        };
        Ok(Lin {
            w,
            b,
            out_features: u32c(out)?,
            in_features: u32c(inp)?,
        })
    }
    /// LayerNorm parameters `n.weight`, `n.bias`.
    pub(crate) fn norm(&mut self, n: &str, dim: usize) -> Result<Norm<'a>, LoadError> {
        let g = self.t(&name(&[n, ".weight"])?, &[u32c(dim)?])?;
        let b = self.t(&name(&[n, ".bias"])?, &[u32c(dim)?])?;
        Ok(Norm { g, b })
    }
}

pub(crate) fn u32c(v: usize) -> Result<u32, LoadError> {
    u32::try_from(v).map_err(|_| LoadError::SizeOverflow)
}

/// Helper for error construction.
pub(crate) fn tname(s: &str) -> TensorName {
    TensorName::new(s)
}
