//! Typed, in-place views of a network's tensors, and the canonical tensor list.
//!
//! The loader asks a [`TensorSource`] for every tensor in a fixed order with the shape the
//! configuration implies; the order and names here ARE the file's canonical tensor list
//! (`weights-tool` enumerates them through [`for_each_tensor`]).

use crate::digits::fmt_u32;
use crate::error::{LoadError, TensorName};
use crate::format::{NetworkConfig, NetworkKind};
pub use crate::kernels::Wt;

/// Hard cap on transformer layers (keeps `Model` a fixed, modest size).
pub const MAX_LAYERS: usize = 12;

/// Something that hands out a named tensor of an expected shape.
pub trait TensorSource<'a> {
    /// An f32 tensor (embeddings, norms, biases).
    fn take(&mut self, kind: NetworkKind, name: &str, shape: &[u32]) -> Result<&'a [f32], LoadError>;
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

/// `EncoderMLP(256, 240)`.
#[derive(Clone, Copy, Debug)]
pub struct MlpW<'a> {
    /// `encode_position` (pose network only): Linear, LN, Linear, LN.
    pub pos: Option<(Lin<'a>, Norm<'a>, Lin<'a>, Norm<'a>)>,
    pub fc0: Lin<'a>,
    pub ln1: Norm<'a>,
    pub fc3: Lin<'a>,
    pub ln4: Norm<'a>,
    pub fc6: Lin<'a>,
}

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

/// `DropoutSampler` as the original runs it: `linear` twice, `predict`.
#[derive(Clone, Copy, Debug)]
pub struct HeadW<'a> {
    pub linear: Lin<'a>,
    pub predict: Lin<'a>,
}

/// Object selection network weights.
#[derive(Clone, Debug)]
pub struct SelectionW<'a> {
    pub pct: PctW<'a>,
    pub mlp: MlpW<'a>,
    pub word: &'a [f32],
    pub token_type: &'a [f32],
    pub position: &'a [f32],
    pub layers: heapless::Vec<EncLayerW<'a>, MAX_LAYERS>,
    pub fier0: Lin<'a>,
    pub fier1: Norm<'a>,
    pub fier3: Lin<'a>,
    pub fier4: Norm<'a>,
    pub fier6: Lin<'a>,
}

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

type Name = heapless::String<128>;

/// `parts` concatenated. Plain concatenation, not `format_args!`: the formatting machinery
/// would otherwise be linked into every firmware image just for tensor names.
fn name(parts: &[&str]) -> Result<Name, LoadError> {
    let mut s = Name::new();
    for p in parts {
        // longer than every name the layout builds
        s.push_str(p).map_err(|_| LoadError::SizeOverflow)?;
    }
    Ok(s)
}

/// Decimal digits of a layer index (below `MAX_LAYERS`, so always within `u32`).
fn dec(v: usize) -> heapless::String<10> {
    let mut buf = [0u8; 10];
    let mut s = heapless::String::new();
    // at most 10 ASCII digits: always fits
    let _ = s.push_str(fmt_u32(u32::try_from(v).unwrap_or(u32::MAX), &mut buf));
    s
}

struct B<'s, 'a, S: TensorSource<'a>> {
    src: &'s mut S,
    kind: NetworkKind,
    _p: core::marker::PhantomData<&'a ()>,
}

impl<'s, 'a, S: TensorSource<'a>> B<'s, 'a, S> {
    fn t(&mut self, n: &str, shape: &[u32]) -> Result<&'a [f32], LoadError> {
        let full = name(&[self.kind.prefix(), n])?;
        self.src.take(self.kind, &full, shape)
    }
    fn wt(&mut self, n: &str, shape: &[u32]) -> Result<Wt<'a>, LoadError> {
        let full = name(&[self.kind.prefix(), n])?;
        let w = self.src.take_weight(self.kind, &full, shape)?;
        Ok(if int8_activations(self.kind, n) { w } else { w.f32_activations() })
    }
    fn lin(&mut self, n: &str, out: usize, inp: usize, bias: bool) -> Result<Lin<'a>, LoadError> {
        let w = self.wt(
            &name(&[n, ".weight"])?,
            &[u32c(out)?, u32c(inp)?],
        )?;
        let b = if bias {
            Some(self.t(&name(&[n, ".bias"])?, &[u32c(out)?])?)
        } else {
            None
        };
        Ok(Lin { w, b, out_features: u32c(out)?, in_features: u32c(inp)? })
    }
    fn norm(&mut self, n: &str, dim: usize) -> Result<Norm<'a>, LoadError> {
        let g = self.t(&name(&[n, ".weight"])?, &[u32c(dim)?])?;
        let b = self.t(&name(&[n, ".bias"])?, &[u32c(dim)?])?;
        Ok(Norm { g, b })
    }
    fn attn(&mut self, n: &str, d: usize) -> Result<AttnW<'a>, LoadError> {
        let w = self.wt(
            &name(&[n, ".in_proj_weight"])?,
            &[u32c(3 * d)?, u32c(d)?],
        )?;
        let b = self.t(&name(&[n, ".in_proj_bias"])?, &[u32c(3 * d)?])?;
        let out = self.lin(&name(&[n, ".out_proj"])?, d, d, true)?;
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
    fn enc_layer(&mut self, p: &str, d: usize, ff: usize) -> Result<EncLayerW<'a>, LoadError> {
        Ok(EncLayerW {
            attn: self.attn(&name(&[p, ".self_attn"])?, d)?,
            ff1: self.lin(&name(&[p, ".linear1"])?, ff, d, true)?,
            ff2: self.lin(&name(&[p, ".linear2"])?, d, ff, true)?,
            norm1: self.norm(&name(&[p, ".norm1"])?, d)?,
            norm2: self.norm(&name(&[p, ".norm2"])?, d)?,
        })
    }
    fn dec_layer(&mut self, p: &str, d: usize, ff: usize) -> Result<DecLayerW<'a>, LoadError> {
        Ok(DecLayerW {
            self_attn: self.attn(&name(&[p, ".self_attn"])?, d)?,
            cross: self.attn(&name(&[p, ".multihead_attn"])?, d)?,
            ff1: self.lin(&name(&[p, ".linear1"])?, ff, d, true)?,
            ff2: self.lin(&name(&[p, ".linear2"])?, d, ff, true)?,
            norm1: self.norm(&name(&[p, ".norm1"])?, d)?,
            norm2: self.norm(&name(&[p, ".norm2"])?, d)?,
            norm3: self.norm(&name(&[p, ".norm3"])?, d)?,
        })
    }
    /// One of the PCT's two offset-attention layers (`k` = 1 or 2).
    fn sa(&mut self, oe: &str, k: usize) -> Result<SaW<'a>, LoadError> {
        Ok(SaW {
            qk: self.lin(
                &name(&[oe, ".pt_last.sa", &dec(k), ".qk_conv"])?,
                16,
                64,
                false,
            )?,
            v: self.lin(
                &name(&[oe, ".pt_last.sa", &dec(k), ".v_conv"])?,
                64,
                64,
                true,
            )?,
            trans: self.lin(
                &name(&[oe, ".pt_last.sa", &dec(k), ".trans_conv"])?,
                64,
                64,
                true,
            )?,
        })
    }
    fn pct(&mut self, c: usize) -> Result<PctW<'a>, LoadError> {
        let oe = "object_encoder";
        let conv1 = self.lin(&name(&[oe, ".conv1"])?, 64, c, true)?;
        let gl0 = self.lin(
            &name(&[oe, ".gather_local_0.conv1"])?,
            64,
            128,
            true,
        )?;
        let gl1 = self.lin(
            &name(&[oe, ".gather_local_1.conv1"])?,
            64,
            128,
            true,
        )?;
        let pt_conv1 = self.lin(&name(&[oe, ".pt_last.conv1"])?, 64, 64, true)?;
        let pt_conv2 = self.lin(&name(&[oe, ".pt_last.conv2"])?, 64, 64, true)?;
        let sa1 = self.sa(oe, 1)?;
        let sa2 = self.sa(oe, 2)?;
        let fuse = self.lin(&name(&[oe, ".conv_fuse"])?, 256, 192, true)?;
        let linear1 = self.lin(&name(&[oe, ".linear1"])?, 256, 256, true)?;
        let linear2 = self.lin(&name(&[oe, ".linear2"])?, 256, 256, true)?;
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
    fn mlp(&mut self, uses_pt: bool) -> Result<MlpW<'a>, LoadError> {
        let pos = if uses_pt {
            Some((
                self.lin("mlp.encode_position.0", 256, 3, true)?,
                self.norm("mlp.encode_position.1", 256)?,
                self.lin("mlp.encode_position.3", 256, 256, true)?,
                self.norm("mlp.encode_position.4", 256)?,
            ))
        } else {
            None
        };
        let inp = if uses_pt { 512 } else { 256 };
        Ok(MlpW {
            pos,
            fc0: self.lin("mlp.fc_block.0", 480, inp, true)?,
            ln1: self.norm("mlp.fc_block.1", 480)?,
            fc3: self.lin("mlp.fc_block.3", 480, 480, true)?,
            ln4: self.norm("mlp.fc_block.4", 480)?,
            fc6: self.lin("mlp.fc_block.6", 240, 480, true)?,
        })
    }
}

/// Whether an int8 matrix computes in int8 (activations quantised at run time) or with f32
/// activations (weights dequantised into the f32 kernel). Measured per layer group in
/// docs/quantization.md ("Int8 activations"): int8 activations in the selection network's
/// object MLP and transformer layers keep every selection decision and the trained model's
/// logits within 0.036 of the reference; in the pose network every large group alone pushes
/// the golden pose outputs past their bounds, so the pose network, the point cloud encoder
/// (f16 in shipped int8 files anyway) and the small selection heads keep f32 activations.
fn int8_activations(kind: NetworkKind, n: &str) -> bool {
    kind == NetworkKind::Selection && (n.starts_with("mlp.") || n.starts_with("encoder.layers."))
}

fn u32c(v: usize) -> Result<u32, LoadError> {
    u32::try_from(v).map_err(|_| LoadError::SizeOverflow)
}

/// Loads the selection network's tensors from `src` (canonical order).
pub fn load_selection<'a, S: TensorSource<'a>>(
    src: &mut S,
    cfg: &NetworkConfig,
) -> Result<SelectionW<'a>, LoadError> {
    let mut b = B {
        src,
        kind: NetworkKind::Selection,
        _p: core::marker::PhantomData,
    };
    let d = cfg.d_model as usize;
    let ff = cfg.ff_dim as usize;
    let pct = b.pct(cfg.in_channels())?;
    let mlp = b.mlp(false)?;
    let word = b.t("word_embeddings.weight", &[cfg.vocab_size, 240])?;
    let token_type = b.t("token_type_embeddings.weight", &[2, 8])?;
    let position = b.t("position_embeddings.weight", &[cfg.position_rows, 8])?;
    let mut layers = heapless::Vec::new();
    for i in 0..cfg.num_layers as usize {
        let l = b.enc_layer(&name(&["encoder.layers.", &dec(i)])?, d, ff)?;
        layers.push(l).map_err(|_| LoadError::UnsupportedConfig {
            what: "num_layers",
            value: cfg.num_layers as u64,
        })?;
    }
    Ok(SelectionW {
        pct,
        mlp,
        word,
        token_type,
        position,
        layers,
        fier0: b.lin("rearrange_object_fier.0", 256, d, true)?,
        fier1: b.norm("rearrange_object_fier.1", 256)?,
        fier3: b.lin("rearrange_object_fier.3", 128, 256, true)?,
        fier4: b.norm("rearrange_object_fier.4", 128)?,
        fier6: b.lin("rearrange_object_fier.6", 1, 128, true)?,
    })
}

/// Loads the pose network's tensors from `src` (canonical order).
pub fn load_pose<'a, S: TensorSource<'a>>(
    src: &mut S,
    cfg: &NetworkConfig,
) -> Result<PoseW<'a>, LoadError> {
    let mut b = B {
        src,
        kind: NetworkKind::Pose,
        _p: core::marker::PhantomData,
    };
    let d = cfg.d_model as usize;
    let ff = cfg.ff_dim as usize;
    let pct = b.pct(cfg.in_channels())?;
    let mlp = b.mlp(true)?;
    let position_encoder = b.lin("position_encoder.0", 120, 12, true)?;
    let start_token = b.t("start_token_embeddings.weight", &[1, 240])?;
    let downscale = b.lin("point_cloud_downscale", 120, 240, true)?;
    let word = b.t("word_embeddings.weight", &[cfg.vocab_size, 240])?;
    let token_type = b.t("token_type_embeddings.weight", &[4, 8])?;
    let position = b.t("position_embeddings.weight", &[cfg.position_rows, 8])?;
    let too_many = LoadError::UnsupportedConfig {
        what: "num_layers",
        value: cfg.num_layers as u64,
    };
    let mut enc_layers = heapless::Vec::new();
    for i in 0..cfg.num_layers as usize {
        let l = b.enc_layer(&name(&["encoder.encoder.layers.", &dec(i)])?, d, ff)?;
        enc_layers.push(l).map_err(|_| too_many)?;
    }
    let enc_norm = b.norm("encoder.encoder.norm", d)?;
    let mut dec_layers = heapless::Vec::new();
    for i in 0..cfg.num_layers as usize {
        let l = b.dec_layer(&name(&["encoder.decoder.layers.", &dec(i)])?, d, ff)?;
        dec_layers.push(l).map_err(|_| too_many)?;
    }
    let dec_norm = b.norm("encoder.decoder.norm", d)?;
    let struct_head = HeadW {
        linear: b.lin("struct_dist.linear", 256, d, true)?,
        predict: b.lin("struct_dist.predict", 9, 256, true)?,
    };
    let obj_head = HeadW {
        linear: b.lin("obj_dist.linear", 256, d, true)?,
        predict: b.lin("obj_dist.predict", 9, 256, true)?,
    };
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

/// Visitor of [`for_each_tensor`]: `(full name, shape)`.
pub type TensorVisitor<'f> = dyn FnMut(&str, &[u32]) -> Result<(), LoadError> + 'f;
/// Visitor of [`for_each_tensor_role`]: `(full name, shape, role)`.
pub type RoleVisitor<'f> = dyn FnMut(&str, &[u32], TensorRole) -> Result<(), LoadError> + 'f;

/// Calls `f(full_name, shape)` for every tensor of the network, in canonical file order.
/// Used by writers to lay out a file the loader accepts. `cfg` must already be valid.
pub fn for_each_tensor(cfg: &NetworkConfig, f: &mut TensorVisitor<'_>) -> Result<(), LoadError> {
    for_each_tensor_role(cfg, &mut |n, s, _| f(n, s))
}

/// [`for_each_tensor`] with each tensor's [`TensorRole`] (what a writer may quantise).
pub fn for_each_tensor_role(cfg: &NetworkConfig, f: &mut RoleVisitor<'_>) -> Result<(), LoadError> {
    struct Rec<'f, 'g> {
        f: &'f mut RoleVisitor<'g>,
    }
    impl<'a> TensorSource<'a> for Rec<'_, '_> {
        fn take(
            &mut self,
            _kind: NetworkKind,
            name: &str,
            shape: &[u32],
        ) -> Result<&'a [f32], LoadError> {
            (self.f)(name, shape, TensorRole::F32Only)?;
            Ok(&[])
        }
        fn take_weight(
            &mut self,
            _kind: NetworkKind,
            name: &str,
            shape: &[u32],
        ) -> Result<Wt<'a>, LoadError> {
            (self.f)(name, shape, TensorRole::Weight)?;
            Ok(Wt::f32(&[]))
        }
    }
    let mut r = Rec { f };
    match cfg.kind {
        NetworkKind::Selection => load_selection(&mut r, cfg).map(|_| ()),
        NetworkKind::Pose => load_pose(&mut r, cfg).map(|_| ()),
    }
}

/// Helper for error construction.
pub(crate) fn tname(s: &str) -> TensorName {
    TensorName::new(s)
}
