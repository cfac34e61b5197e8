//! `#[repr(C)]` types of the C ABI and their conversions from the runtime's types.

use core::ffi::c_char;

use structformer_runtime::{
    NetworkConfig, NetworkKind, PoseOutput, RearrangeOutput, RunError, SelectionOutput, Transform,
};

/// Most objects of any kind a call may pass (the runtime's `MAX_OBJECTS`).
pub const SF_MAX_OBJECTS: usize = 16;
/// Tokens in a selection sentence.
pub const SF_SELECTION_SENTENCE: usize = 9;
/// Tokens in a structure (pose) sentence.
pub const SF_STRUCTURE_SENTENCE: usize = 5;
/// Width of an object feature (`sf_encode_object`).
pub const SF_FEATURE_DIM: usize = 256;

/// `kind` of the selection network (`sf_model_config`, `sf_encode_object`).
pub const SF_NETWORK_SELECTION: u32 = 0;
/// `kind` of the pose generator.
pub const SF_NETWORK_POSE: u32 = 1;

/// `mode`: dropout off, one deterministic prediction.
pub const SF_SAMPLING_DETERMINISTIC: u32 = 0;
/// `mode`: dropout on with counter-based masks from `seed`; sample `b` uses counter `b`.
pub const SF_SAMPLING_SAMPLED: u32 = 1;

/// `comparators`: use the model file's setting.
pub const SF_COMPARATORS_FILE: u32 = 0;
/// `comparators`: the original quirk, every comparator becomes `type:MASK`.
pub const SF_COMPARATORS_AS_MASK: u32 = 1;
/// `comparators`: explicit `type:<comparator>` tokens (models trained here).
pub const SF_COMPARATORS_EXPLICIT: u32 = 2;

/// `SfWord.kind`: padding (id 0).
pub const SF_WORD_PAD: u32 = 0;
/// `SfWord.kind`: discrete `ty:value`.
pub const SF_WORD_DISCRETE: u32 = 1;
/// `SfWord.kind`: continuous `ty`, `number` binned.
pub const SF_WORD_CONTINUOUS: u32 = 2;
/// `SfWord.kind`: `ty:MASK` (same `ty` as the anchor).
pub const SF_WORD_MASK: u32 = 3;
/// `SfWord.kind`: relation on a continuous `ty`; `value` is the comparator (`less`, ...).
pub const SF_WORD_COMPARE: u32 = 4;

/// A string as pointer + length in bytes (UTF-8, no NUL needed). `ptr` may be null when
/// `len` is 0.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct SfStr {
    pub ptr: *const c_char,
    pub len: usize,
}

/// One object's point cloud: `xyz` holds `num_points` x 3 floats (x, y, z per point),
/// `rgb` the same count of colours or null when the object has none. Pointers must be
/// 4-byte aligned.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct SfObject {
    pub xyz: *const f32,
    pub rgb: *const f32,
    pub num_points: usize,
}

/// A network's configuration as stored in the model file.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct SfNetworkConfig {
    /// `SF_NETWORK_SELECTION` or `SF_NETWORK_POSE`.
    pub kind: u32,
    pub num_layers: u32,
    pub num_heads: u32,
    pub d_model: u32,
    pub ff_dim: u32,
    pub encoder_dropout: f32,
    pub structure_dropout: f32,
    pub object_dropout: f32,
    /// Points every object must have.
    pub num_pts: u32,
    /// 1 if the object encoder reads colours (then every object needs `rgb`).
    pub use_rgb: u32,
    pub pct_samples: [u32; 2],
    pub pct_neighbours: [u32; 2],
    /// Selection: all objects. Pose: query objects.
    pub max_objects: u32,
    /// Pose: context objects. Selection: 0.
    pub max_other_objects: u32,
    pub sentence_len: u32,
    pub vocab_size: u32,
    pub position_rows: u32,
}

/// Result of `sf_select`: one logit per input object, in input order.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct SfSelectionOutput {
    pub num_objects: u32,
    pub logits: [f32; SF_MAX_OBJECTS],
    /// 1 where `logit > 0`.
    pub selected: [u8; SF_MAX_OBJECTS],
}

/// A rigid transform `p' = rotation * p + translation` (rotation row-major).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct SfTransform {
    pub rotation: [[f32; 3]; 3],
    pub translation: [f32; 3],
}

/// One prediction of the pose generator. Poses are `x, y, z, R00 .. R22` (row-major).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct SfPoseOutput {
    /// Structure frame in the world frame.
    pub structure: [f32; 12],
    /// Query objects predicted (entries `0..num_objects` below are valid).
    pub num_objects: u32,
    /// Per query object (decoding order): centroid position in the structure frame and
    /// rotation about the centroid.
    pub objects: [[f32; 12]; SF_MAX_OBJECTS],
    /// Per query object: world motion of its points.
    pub world: [SfTransform; SF_MAX_OBJECTS],
    /// Per query object: the centroid used.
    pub centroids: [[f32; 3]; SF_MAX_OBJECTS],
}

/// Closed loop (`sf_generate_poses_placed`): the structure frame of the plan being built and
/// the poses, in that frame, of the first `num_placed` query objects as they now are on the
/// table. Fill it from an earlier `SfPoseOutput` (its `structure` and `objects`), with the
/// placed objects' poses as measured.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct SfHistory {
    /// Structure frame in the world frame, as `SfPoseOutput::structure`.
    pub structure: [f32; 12],
    /// Query objects placed (entries `0..num_placed` below are read; at most the number of
    /// query objects).
    pub num_placed: u32,
    /// Per placed query object (decoding order), as `SfPoseOutput::objects`.
    pub objects: [[f32; 12]; SF_MAX_OBJECTS],
}

/// Result of `sf_rearrange` besides the pose predictions.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct SfRearrangeOutput {
    pub selection: SfSelectionOutput,
    /// Indices of the query (selected) objects in decoding order: pose object `k` belongs
    /// to input object `query[k]`.
    pub num_query: u32,
    pub query: [u8; SF_MAX_OBJECTS],
    /// Pose predictions written.
    pub samples: u32,
    /// Indices (ascending) of the unselected objects the pose network saw as context: all
    /// of them when at most the pose network's `max_other_objects` (5) stay unselected,
    /// otherwise the 5 whose centres (mean of their points) are nearest to the mean of the
    /// selected objects' centres (of all objects' centres when none is selected), ties to
    /// the lower index. The others are ignored by the pose network.
    pub num_context: u32,
    pub context: [u8; SF_MAX_OBJECTS],
}

/// Result of `sf_encode_object`: the object's centre and 256-d feature.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct SfEncoded {
    pub center: [f32; 3],
    pub feature: [f32; SF_FEATURE_DIM],
}

/// One word of a structured instruction (see `SF_WORD_*`): `ty` is the type name,
/// `value` the discrete value or comparator, `number` the continuous value.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct SfWord {
    pub kind: u32,
    pub ty: SfStr,
    pub value: SfStr,
    pub number: f64,
}

/// The parameters of a structure (the 5-token structure sentence).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct SfStructureInstruction {
    /// `circle`, `line`, `tower`, `dinner`, ...
    pub shape: SfStr,
    /// Yaw, radians.
    pub rotation: f64,
    pub position_x: f64,
    pub position_y: f64,
    /// 0: no radius (PAD; tower, dinner); otherwise `radius` is used.
    pub has_radius: u32,
    pub radius: f64,
}

pub(crate) fn config_out(c: &NetworkConfig) -> SfNetworkConfig {
    SfNetworkConfig {
        kind: match c.kind {
            NetworkKind::Selection => SF_NETWORK_SELECTION,
            NetworkKind::Pose => SF_NETWORK_POSE,
        },
        num_layers: c.num_layers,
        num_heads: c.num_heads,
        d_model: c.d_model,
        ff_dim: c.ff_dim,
        encoder_dropout: c.encoder_dropout,
        structure_dropout: c.structure_dropout,
        object_dropout: c.object_dropout,
        num_pts: c.num_pts,
        use_rgb: u32::from(c.use_rgb),
        pct_samples: c.pct_samples,
        pct_neighbours: c.pct_neighbours,
        max_objects: c.max_objects,
        max_other_objects: c.max_other_objects,
        sentence_len: c.sentence_len,
        vocab_size: c.vocab_size,
        position_rows: c.position_rows,
    }
}

pub(crate) fn selection_out(s: &SelectionOutput) -> SfSelectionOutput {
    let mut o = SfSelectionOutput {
        num_objects: s.logits.len() as u32,
        logits: [0.0; SF_MAX_OBJECTS],
        selected: [0; SF_MAX_OBJECTS],
    };
    for (d, v) in o.logits.iter_mut().zip(s.logits.iter()) {
        *d = *v;
    }
    for (d, v) in o.selected.iter_mut().zip(s.selected.iter()) {
        *d = u8::from(*v);
    }
    o
}

/// `sf_rearrange`'s and `sf_rearrange_best`'s `out`: the selection, the query indices and
/// the prediction count.
pub(crate) fn rearrange_out(r: &RearrangeOutput) -> Result<SfRearrangeOutput, RunError> {
    let mut query = [0u8; SF_MAX_OBJECTS];
    for (d, v) in query.iter_mut().zip(r.query.iter()) {
        *d = *v;
    }
    let mut context = [0u8; SF_MAX_OBJECTS];
    for (d, v) in context.iter_mut().zip(r.context.iter()) {
        *d = *v;
    }
    Ok(SfRearrangeOutput {
        selection: selection_out(&r.selection),
        num_query: r.query.len() as u32,
        query,
        samples: u32::try_from(r.samples).map_err(|_| RunError::SizeOverflow)?,
        num_context: r.context.len() as u32,
        context,
    })
}

fn transform_out(t: &Transform) -> SfTransform {
    SfTransform {
        rotation: t.rotation,
        translation: t.translation,
    }
}

pub(crate) fn pose_out(p: &PoseOutput) -> SfPoseOutput {
    let zero = SfTransform {
        rotation: [[0.0; 3]; 3],
        translation: [0.0; 3],
    };
    let mut o = SfPoseOutput {
        structure: p.structure,
        num_objects: p.objects.len() as u32,
        objects: [[0.0; 12]; SF_MAX_OBJECTS],
        world: [zero; SF_MAX_OBJECTS],
        centroids: [[0.0; 3]; SF_MAX_OBJECTS],
    };
    for (d, v) in o.objects.iter_mut().zip(p.objects.iter()) {
        *d = *v;
    }
    for (d, v) in o.world.iter_mut().zip(p.world.iter()) {
        *d = transform_out(v);
    }
    for (d, v) in o.centroids.iter_mut().zip(p.centroids.iter()) {
        *d = *v;
    }
    o
}
