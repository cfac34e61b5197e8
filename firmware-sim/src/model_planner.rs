//! The `model` planner's firmware: `structformer-runtime` behind the message link.
//!
//! [`RuntimeFirmware`] owns the model file in a 4-byte-aligned buffer and one arena of
//! [`Model::arena_bytes`] allocated at construction (firmware has fixed memory: a call
//! allocates nothing beyond the reply messages the link layer needs). On
//! [`HostMsg::Observe`] it runs [`Model::rearrange`] on the clouds and the 9-token selection
//! sentence and answers, in order: [`FirmwareMsg::Selection`] (one logit per object sent),
//! [`FirmwareMsg::Poses`] (structure pose, then each query object's SPEC 5 pose in decoding
//! order), one [`ArmCommand::PickPlace`] per selected object in decoding order, then
//! [`FirmwareMsg::Done`]. A runtime error becomes one [`FirmwareMsg::Error`] (the host's
//! [`crate::planner::PlanError::Firmware`]); nothing panics on input.
//!
//! **Object frame estimate.** [`crate::planner::move_from_structformer`] needs the object's
//! current frame; the firmware only sees the object's cloud, so it estimates that frame
//! ([`estimated_frame`]): origin at the cloud centroid's `(x, y)` at the lowest observed
//! point's height (the object frame is the centre of the footprint on its support,
//! `objects.rs`), yaw 0. An object's yaw is not observable from an unlabelled partial cloud,
//! so a placement's yaw is `yaw(R_s R_k)`: right only if the model's rotations are trained
//! against a current yaw of 0. An arm command carrying the relative motion (applied by the
//! host to the object's actual pose) would remove that assumption.

use crate::link::{ArmCommand, Firmware, FirmwareMsg, HostMsg, WireObject};
use crate::planner::move_from_structformer;
use std::sync::Arc;
use structformer_runtime::{Model, ObjectCloud, PoseOutput, Sampling, MAX_OBJECTS};

/// A model file copied into a 4-byte-aligned, immutable buffer (shared between the
/// firmwares of successive episodes without copying again).
#[derive(Clone)]
pub struct ModelBytes {
    words: Arc<[u32]>,
    len: usize,
}

impl ModelBytes {
    pub fn new(bytes: &[u8]) -> Self {
        let mut words = vec![0u32; bytes.len().div_ceil(4)];
        bytemuck::cast_slice_mut::<u32, u8>(&mut words)[..bytes.len()].copy_from_slice(bytes);
        ModelBytes { words: words.into(), len: bytes.len() }
    }

    /// The file bytes (4-byte aligned).
    pub fn as_bytes(&self) -> &[u8] {
        &bytemuck::cast_slice::<u32, u8>(&self.words)[..self.len]
    }

    /// Reads a model file from disk.
    pub fn read(path: &std::path::Path) -> Result<Self, String> {
        std::fs::read(path).map(|b| ModelBytes::new(&b)).map_err(|e| format!("cannot read {}: {e}", path.display()))
    }
}

/// `structformer-runtime` as the firmware at the far end of the link.
pub struct RuntimeFirmware {
    model: ModelBytes,
    arena: Vec<u8>,
    poses: [PoseOutput; 1],
    sampling: Sampling,
}

impl RuntimeFirmware {
    /// Validates the model file (both networks needed) and allocates the arena. Deterministic
    /// decoding (dropout off); see [`RuntimeFirmware::with_sampling_seed`].
    pub fn new(model: ModelBytes) -> Result<Self, String> {
        let m = Model::load(model.as_bytes()).map_err(|e| format!("model file: {e}"))?;
        if m.selection_config().is_none() || m.pose_config().is_none() {
            return Err("model file: the model planner needs both networks (selection and pose) in one .sfw".into());
        }
        let arena = vec![0u8; m.arena_bytes()];
        drop(m);
        Ok(RuntimeFirmware { model, arena, poses: [PoseOutput::default()], sampling: Sampling::Deterministic })
    }

    /// One sample with the SPEC 5 dropout masks of `seed` instead of deterministic decoding
    /// (`None`: deterministic).
    pub fn with_sampling_seed(mut self, seed: Option<u64>) -> Self {
        self.sampling = match seed {
            Some(seed) => Sampling::Sampled { seed },
            None => Sampling::Deterministic,
        };
        self
    }

    pub fn arena_bytes(&self) -> usize {
        self.arena.len()
    }

    fn observe(&mut self, seq: u32, selection: &[u32; 9], objects: &[WireObject]) -> Result<Vec<FirmwareMsg>, String> {
        // zero-copy parse of the owned buffer (header + CRC check; no allocation)
        let model = Model::load(self.model.as_bytes()).map_err(|e| format!("model file: {e}"))?;
        if objects.len() > MAX_OBJECTS {
            return Err(format!("{} objects observed, the firmware takes at most {MAX_OBJECTS}", objects.len()));
        }
        let mut clouds = [ObjectCloud { xyz: &[], rgb: None }; MAX_OBJECTS];
        for (c, o) in clouds.iter_mut().zip(objects) {
            *c = ObjectCloud { xyz: &o.xyz, rgb: if o.rgb.is_empty() { None } else { Some(&o.rgb) } };
        }
        let clouds = &clouds[..objects.len()];
        let out = model.rearrange(&mut self.arena, clouds, selection, self.sampling, &mut self.poses).map_err(|e| format!("runtime: {e}"))?;
        if out.samples == 0 {
            return Err("runtime: no pose sample written".into());
        }
        let pose = &self.poses[0];
        let ids: Vec<u16> = objects.iter().map(|o| o.id).collect();
        let mut replies = Vec::with_capacity(3 + out.query.len());
        replies.push(FirmwareMsg::Selection { seq, ids: ids.clone(), logits: out.selection.logits.to_vec() });
        let query: Vec<usize> = out.query.iter().map(|&q| q as usize).collect();
        if query.len() != pose.objects.len() || query.len() != pose.centroids.len() || query.iter().any(|&q| q >= objects.len()) {
            return Err(format!("runtime: {} query objects but {} poses", query.len(), pose.objects.len()));
        }
        replies.push(FirmwareMsg::Poses { seq, structure: pose.structure, objects: query.iter().zip(&pose.objects).map(|(&q, p)| (ids[q], *p)).collect() });
        for (k, &q) in query.iter().enumerate() {
            let current = estimated_frame(&objects[q].xyz, pose.centroids[k]);
            let mv = move_from_structformer(ids[q] as usize, &pose.structure, &pose.objects[k], pose.centroids[k], &current);
            if ![mv.x, mv.y, mv.z, mv.yaw].iter().all(|v| v.is_finite()) {
                return Err(format!("runtime: non-finite placement for object {}", ids[q]));
            }
            replies.push(FirmwareMsg::Arm { seq, command: ArmCommand::PickPlace { object: ids[q], x: mv.x, y: mv.y, z: mv.z, yaw: mv.yaw } });
        }
        replies.push(FirmwareMsg::Done { seq });
        Ok(replies)
    }
}

/// The object frame as the firmware can estimate it from the cloud: centroid `(x, y)`, the
/// lowest point's height, yaw 0 (see the module documentation).
pub fn estimated_frame(xyz: &[[f32; 3]], centroid: [f32; 3]) -> rapier3d::math::Pose {
    let zmin = xyz.iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
    let z = if zmin.is_finite() { zmin.max(0.0) } else { 0.0 };
    crate::world::pose_xyz_yaw(centroid[0], centroid[1], z, 0.0)
}

impl Firmware for RuntimeFirmware {
    fn handle(&mut self, msg: HostMsg) -> Vec<FirmwareMsg> {
        match msg {
            HostMsg::Ping { seq } => vec![FirmwareMsg::Pong { seq }],
            HostMsg::Observe { seq, selection, objects, .. } => match self.observe(seq, &selection, &objects) {
                Ok(r) => r,
                Err(message) => vec![FirmwareMsg::Error { seq, message }],
            },
        }
    }
}
