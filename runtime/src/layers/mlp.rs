//! Contract §3: the object embedding MLP (`EncoderMLP(256, 240)`).

use crate::arena::Arena;
use crate::error::LoadError;
use crate::error::RunError;
use crate::kernels::CopyChecked;
use crate::kernels::{layer_norm, linear_w, relu};
use crate::layers::embeddings::TOKEN_CONTENT;
use crate::weights::{Lin, Loader, Norm, TensorSource};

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

impl<'a> MlpW<'a> {
    /// The MLP; `uses_pt` adds the pose network's `encode_position`.
    pub(crate) fn load<S: TensorSource<'a>>(
        l: &mut Loader<'_, 'a, S>,
        uses_pt: bool,
    ) -> Result<Self, LoadError> {
        let pos = if uses_pt {
            Some((
                l.lin("mlp.encode_position.0", 256, 3, true)?,
                l.norm("mlp.encode_position.1", 256)?,
                l.lin("mlp.encode_position.3", 256, 256, true)?,
                l.norm("mlp.encode_position.4", 256)?,
            ))
        } else {
            None
        };
        let inp = if uses_pt { 512 } else { 256 };
        Ok(MlpW {
            pos,
            fc0: l.lin("mlp.fc_block.0", 480, inp, true)?,
            ln1: l.norm("mlp.fc_block.1", 480)?,
            fc3: l.lin("mlp.fc_block.3", 480, 480, true)?,
            ln4: l.norm("mlp.fc_block.4", 480)?,
            fc6: l.lin("mlp.fc_block.6", TOKEN_CONTENT, 480, true)?,
        })
    }
}

/// f32 elements of arena scratch [`embed`] needs.
pub fn scratch_floats(uses_pt: bool) -> usize {
    if uses_pt {
        256 + 256 + 512 + 480 + 480
    } else {
        480 + 480
    }
}

fn lin1(y: &mut [f32], x: &[f32], l: &Lin<'_>) -> Result<(), RunError> {
    Ok(linear_w(y, x, l.w, l.b, 1, l.inp(), l.out())?)
}

/// `out[..240] = fc_block([feature, encode_position(center)])` (pose) or `fc_block(feature)`.
pub fn embed(
    w: &MlpW<'_>,
    feature: &[f32; 256],
    center: &[f32; 3],
    out: &mut [f32],
    arena: &mut Arena<'_>,
) -> Result<(), RunError> {
    let mut a = arena.scope();
    let input: &[f32] = match &w.pos {
        Some((l0, n1, l3, n4)) => {
            let e1 = a.take(256)?;
            let e2 = a.take(256)?;
            let inp = a.take(512)?;
            lin1(e1, center, l0)?;
            layer_norm(e1, n1.g, n1.b);
            relu(e1);
            lin1(e2, e1, l3)?;
            layer_norm(e2, n4.g, n4.b);
            relu(e2);
            let (fa, fb) = inp.split_at_mut_checked(256).ok_or(RunError::Internal)?;
            fa.copy_checked(feature)?;
            fb.copy_checked(e2)?;
            inp
        }
        None => feature,
    };
    let h1 = a.take(480)?;
    let h2 = a.take(480)?;
    lin1(h1, input, &w.fc0)?;
    layer_norm(h1, w.ln1.g, w.ln1.b);
    relu(h1);
    lin1(h2, h1, &w.fc3)?;
    layer_norm(h2, w.ln4.g, w.ln4.b);
    relu(h2);
    let out = out.get_mut(..TOKEN_CONTENT).ok_or(RunError::Internal)?;
    lin1(out, h2, &w.fc6)
}
