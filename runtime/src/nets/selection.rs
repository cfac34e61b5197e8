//! Contract §4: object selection network (`RearrangeObjectsPredictorPCT`).
//!
//! PAD words and absent objects are masked as keys in the original; masked keys get exactly
//! zero attention weight and only object outputs are read, so they are left out of the
//! sequence entirely (same result, less work).

use core::cell::Cell;

use crate::arena::{as_f32_storage, mul, Arena};
use crate::error::LoadError;
use crate::error::RunError;
use crate::format::NetworkConfig;
use crate::format::NetworkKind;
use crate::kernels::CopyChecked;
use crate::kernels::{layer_norm, linear_w, relu};
use crate::layers::embeddings::{check_tokens, embedding_row, token_tail, PAD, TOKEN_CONTENT};
use crate::layers::mlp::MlpW;
use crate::layers::pct::PctDims;
use crate::layers::pct::PctW;
use crate::layers::transformer::EncLayerW;
use crate::layers::transformer::{encoder_layer, encoder_scratch, Dims};
use crate::layers::{mlp, pct};
use crate::nets::{check_count, ObjectCloud, MAX_OBJECTS, SELECTION_SENTENCE};
use crate::weights::{dec, name, Lin, Loader, Norm, TensorSource, MAX_LAYERS};

/// Object selection network weights.
#[derive(Clone, Debug)]
pub struct SelectionW<'a> {
    pub pct: PctW<'a>,
    pub mlp: MlpW<'a>,
    pub word: &'a [f32],
    pub token_type: &'a [f32],
    pub position: &'a [f32],
    pub layers: heapless::Vec<EncLayerW<'a>, MAX_LAYERS>,
    pub head: SelectionHeadW<'a>,
}

/// `rearrange_object_fier`: Linear, LayerNorm, ReLU, Linear, LayerNorm, ReLU, Linear, one
/// logit per object (field names are the PyTorch `Sequential` indices).
#[derive(Clone, Copy, Debug)]
pub struct SelectionHeadW<'a> {
    pub fc0: Lin<'a>,
    pub ln1: Norm<'a>,
    pub fc3: Lin<'a>,
    pub ln4: Norm<'a>,
    pub fc6: Lin<'a>,
}

impl<'a> SelectionW<'a> {
    /// Loads the selection network's tensors from `src` (canonical order).
    pub(crate) fn load<S: TensorSource<'a>>(
        src: &mut S,
        cfg: &NetworkConfig,
    ) -> Result<Self, LoadError> {
        let mut b = Loader::new(src, NetworkKind::Selection);
        let d = cfg.d_model as usize;
        let ff = cfg.ff_dim as usize;
        let pct = PctW::load(&mut b, cfg.in_channels())?;
        let mlp = MlpW::load(&mut b, false)?;
        let word = b.t(
            "word_embeddings.weight",
            &[cfg.vocab_size, TOKEN_CONTENT as u32],
        )?;
        let token_type = b.t("token_type_embeddings.weight", &[2, 8])?;
        let position = b.t("position_embeddings.weight", &[cfg.position_rows, 8])?;
        let mut layers = heapless::Vec::new();
        for i in 0..cfg.num_layers as usize {
            let l = EncLayerW::load(&mut b, &name(&["encoder.layers.", &dec(i)])?, d, ff)?;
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
            head: SelectionHeadW::load(&mut b, d)?,
        })
    }
}

impl<'a> SelectionHeadW<'a> {
    pub(crate) fn load<S: TensorSource<'a>>(
        l: &mut Loader<'_, 'a, S>,
        d: usize,
    ) -> Result<Self, LoadError> {
        Ok(SelectionHeadW {
            fc0: l.lin("rearrange_object_fier.0", 256, d, true)?,
            ln1: l.norm("rearrange_object_fier.1", 256)?,
            fc3: l.lin("rearrange_object_fier.3", 128, 256, true)?,
            ln4: l.norm("rearrange_object_fier.4", 128)?,
            fc6: l.lin("rearrange_object_fier.6", 1, 128, true)?,
        })
    }

    /// The logit of one object's encoder output `x` (256). `scratch`: [`HEAD_SCRATCH`] floats.
    fn logit(&self, x: &[f32], scratch: &mut [f32]) -> Result<f32, RunError> {
        let (h0, rest) = scratch
            .split_at_mut_checked(256)
            .ok_or(RunError::Internal)?;
        let (h1, h2) = rest.split_at_mut_checked(256).ok_or(RunError::Internal)?;
        let h2 = h2.get_mut(..128).ok_or(RunError::Internal)?;
        h0.copy_checked(x)?;
        linear_w(
            h1,
            h0,
            self.fc0.w,
            self.fc0.b,
            1,
            self.fc0.inp(),
            self.fc0.out(),
        )?;
        layer_norm(h1, self.ln1.g, self.ln1.b);
        relu(h1);
        linear_w(
            h2,
            h1,
            self.fc3.w,
            self.fc3.b,
            1,
            self.fc3.inp(),
            self.fc3.out(),
        )?;
        layer_norm(h2, self.ln4.g, self.ln4.b);
        relu(h2);
        let mut logit = [0.0f32; 1];
        linear_w(&mut logit, h2, self.fc6.w, self.fc6.b, 1, self.fc6.inp(), 1)?;
        Ok(logit[0])
    }
}

/// A loaded selection network.
#[derive(Clone, Debug)]
pub struct SelectionNet<'a> {
    pub cfg: NetworkConfig,
    pub w: SelectionW<'a>,
}

/// Result of the selection network.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct SelectionOutput {
    /// One logit per object, in input order.
    pub logits: heapless::Vec<f32, MAX_OBJECTS>,
    /// `logit > 0`.
    pub selected: heapless::Vec<bool, MAX_OBJECTS>,
}

fn words(sentence: &[u32; SELECTION_SENTENCE]) -> usize {
    sentence.iter().filter(|&&t| t != PAD).count()
}

/// f32 elements of arena a selection call with `n` objects and all 9 words needs.
pub fn arena_floats(cfg: &NetworkConfig, n: usize) -> Result<usize, RunError> {
    State::floats(cfg, SELECTION_SENTENCE + n)
}

/// Scratch of the selection head (`fier`: 256 -> 256 -> 128 -> 1).
const HEAD_SCRATCH: usize = 256 + 256 + 128;

/// The arena of one selection call with `l` tokens: the token sequence, then one region that
/// the object encoder, the encoder layers and the head use in turn. [`State::floats`] runs
/// the same [`State::lay_out`] on a counting arena, so size and layout cannot disagree.
struct State<'a> {
    seq: &'a mut [f32],
    region: &'a mut [f32],
}

impl<'a> State<'a> {
    fn lay_out(a: &mut Arena<'a>, cfg: &NetworkConfig, l: usize) -> Result<Self, RunError> {
        let obj = pct::scratch_floats(&PctDims::of(cfg))?.max(mlp::scratch_floats(false));
        let enc = encoder_scratch(l, &Dims::of(cfg))?;
        Ok(State {
            seq: a.take(mul(l, cfg.d_model as usize)?)?,
            region: a.take(obj.max(enc).max(HEAD_SCRATCH))?,
        })
    }

    fn floats(cfg: &NetworkConfig, l: usize) -> Result<usize, RunError> {
        Arena::count(|a| State::lay_out(a, cfg, l).map(|_| ()))
    }
}

pub(crate) fn run(
    net: &SelectionNet<'_>,
    arena: &mut [u8],
    objects: &[ObjectCloud<'_>],
    sentence: &[u32; SELECTION_SENTENCE],
) -> Result<SelectionOutput, RunError> {
    let cfg = &net.cfg;
    let w = &net.w;
    let n = objects.len();
    check_count(n, cfg.max_objects)?;
    check_tokens(sentence, cfg.vocab_size)?;
    let pd = PctDims::of(cfg);
    for (i, o) in objects.iter().enumerate() {
        pct::validate(i, o.xyz, o.rgb, &pd, cfg.use_rgb)?;
    }
    let mut out = SelectionOutput::default();
    if n == 0 {
        return Ok(out);
    }
    let nw = words(sentence);
    let l = nw + n;
    let storage = as_f32_storage(arena, State::floats(cfg, l)?)?;
    let peak = Cell::new(0);
    let State { seq, region } = State::lay_out(&mut Arena::new(storage, &peak), cfg, l)?;
    let mut a = Arena::region(region, &peak);
    let d = cfg.d_model as usize;
    // words
    let mut r = 0usize;
    for (pos, &id) in sentence.iter().enumerate() {
        if id == PAD {
            continue;
        }
        let dst = seq.get_mut(r * d..r * d + d).ok_or(RunError::Internal)?;
        dst.get_mut(..TOKEN_CONTENT)
            .ok_or(RunError::Internal)?
            .copy_checked(embedding_row(w.word, id as usize, TOKEN_CONTENT)?)?;
        token_tail(dst, w.position, pos, w.token_type, 0)?;
        r += 1;
    }
    // objects
    for (i, o) in objects.iter().enumerate() {
        let mut s = a.scope();
        let enc = pct::encode(&w.pct, &pd, o.xyz, o.rgb, &mut s)?;
        let dst = seq
            .get_mut((nw + i) * d..(nw + i) * d + d)
            .ok_or(RunError::Internal)?;
        mlp::embed(&w.mlp, &enc.feature, &enc.center, dst, &mut s)?;
        token_tail(dst, w.position, i, w.token_type, 1)?;
    }
    let dims = Dims::of(cfg);
    for lw in w.layers.iter() {
        encoder_layer(lw, &dims, seq, l, &mut a)?;
    }
    let mut s = a.scope();
    let scratch = s.take(HEAD_SCRATCH)?;
    for i in 0..n {
        let x = seq
            .get((nw + i) * d..(nw + i) * d + d)
            .ok_or(RunError::Internal)?;
        let logit = w.head.logit(x, scratch)?;
        if !logit.is_finite() {
            return Err(RunError::NonFiniteOutput); // a NaN logit would read as "not selected"
        }
        out.logits.push(logit).map_err(|_| RunError::Internal)?;
        out.selected
            .push(logit > 0.0)
            .map_err(|_| RunError::Internal)?;
    }
    Ok(out)
}
