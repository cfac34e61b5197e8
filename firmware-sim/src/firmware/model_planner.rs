//! The `model` planner's firmware: `structformer-runtime` behind the message link.
//!
//! [`RuntimeFirmware`] owns the model file in a 4-byte-aligned buffer and one arena of
//! [`Model::arena_bytes`] allocated at construction (firmware has fixed memory: a call
//! allocates nothing beyond the reply messages the link layer needs). On
//! [`HostMsg::Observe`] it runs [`Model::plan`] on the clouds and the 9-token selection
//! sentence and answers, in order: [`FirmwareMsg::Selection`] (one logit per object sent),
//! [`FirmwareMsg::Poses`] (structure pose, then each query object's contract §5 pose in decoding
//! order), with best-of-B planning [`FirmwareMsg::Scores`], one
//! [`ArmCommand::MoveBy`](crate::firmware::link::ArmCommand::MoveBy) per selected object in
//! decoding order, then
//! [`FirmwareMsg::Done`]. A runtime error becomes one [`FirmwareMsg::Error`] (the host's
//! [`crate::firmware::planner::PlanError::Firmware`]); nothing panics on input. The handler is
//! `firmware_proto::observe`, the code the Cortex-M firmware (`firmware-sim/mcu`) runs.
//!
//! **Arm commands are relative motions.** The firmware only sees clouds, and an object's yaw
//! is not observable from an unlabelled partial cloud, so it cannot name a target pose for
//! the object's frame. It sends [`ArmCommand::MoveBy`](crate::firmware::link::ArmCommand::MoveBy):
//! turn by the yaw part of `R_s R_k`
//! about the observed centroid `c_k` and carry `c_k` to `T_s t_k`; the host applies that
//! motion to the grasp it makes ([`crate::firmware::planner::Target::Motion`]).

use crate::firmware::link::{Firmware, FirmwareMsg, HostMsg, WireObject};
use crate::firmware::FirmwareError;
use firmware_proto::observe::{observe, replan, ObserveError, Replan};
use firmware_proto::wire::Reply;
use std::sync::Arc;
use structformer_runtime::{Model, ObjectCloud, Planning, PoseOutput, Sampling, MAX_OBJECTS};

/// Most working memory the simulated firmware gives the runtime (a microcontroller-class
/// budget with room to spare: the original configuration needs about 430 KiB).
pub const MAX_ARENA_BYTES: usize = 16 << 20;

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
        ModelBytes {
            words: words.into(),
            len: bytes.len(),
        }
    }

    /// The file bytes (4-byte aligned).
    pub fn as_bytes(&self) -> &[u8] {
        &bytemuck::cast_slice::<u32, u8>(&self.words)[..self.len]
    }

    /// Reads a model file from disk.
    pub fn read(path: &std::path::Path) -> Result<Self, FirmwareError> {
        std::fs::read(path)
            .map(|b| ModelBytes::new(&b))
            .map_err(|e| FirmwareError::io(format!("cannot read {}", path.display()), e))
    }
}

/// `structformer-runtime` as the firmware at the far end of the link.
pub struct RuntimeFirmware {
    model: ModelBytes,
    arena: Vec<u8>,
    pose: PoseOutput,
    planning: Planning,
    num_pts: usize,
    /// The firmware's working memory (bytes): the arena never grows past it.
    limit: usize,
    /// CRC-32 of the model file, announced after boot.
    model_crc: u32,
}

impl RuntimeFirmware {
    /// Validates the model file (both networks needed) and allocates the arena. Deterministic
    /// decoding (dropout off); see [`RuntimeFirmware::with_sampling_seed`].
    pub fn new(model: ModelBytes) -> Result<Self, FirmwareError> {
        Self::with_arena_limit(model, MAX_ARENA_BYTES)
    }

    /// [`RuntimeFirmware::new`] on a firmware with `limit` bytes of working memory: a model
    /// whose [`Model::arena_bytes`] exceeds it is refused here, before anything is allocated.
    pub fn with_arena_limit(model: ModelBytes, limit: usize) -> Result<Self, FirmwareError> {
        let m = Model::load(model.as_bytes())
            .map_err(|e| FirmwareError::Model(format!("model file: {e}")))?;
        if m.selection_config().is_none() || m.pose_config().is_none() {
            return Err(FirmwareError::Model(
                "model file: the model planner needs both networks \
                (selection and pose) in one .sfw"
                    .into(),
            ));
        }
        let (Some(sc), Some(pc)) = (m.selection_config(), m.pose_config()) else {
            unreachable!("checked above")
        };
        if sc.num_pts != pc.num_pts {
            return Err(FirmwareError::Model(format!(
                "model file: the networks take different \
                clouds ({} and {} points); the firmware sends one cloud per object to both",
                sc.num_pts, pc.num_pts
            )));
        }
        let num_pts = sc.num_pts as usize;
        let need = m.arena_bytes();
        if need > limit {
            return Err(FirmwareError::Model(format!(
                "model file: needs a {need}-byte arena, the firmware has {limit} bytes"
            )));
        }
        let arena = vec![0u8; need];
        drop(m);
        let model_crc = structformer_runtime::crc32::crc32(model.as_bytes());
        Ok(RuntimeFirmware {
            model,
            arena,
            limit,
            model_crc,
            pose: PoseOutput::default(),
            planning: Planning::One(Sampling::Deterministic),
            num_pts,
        })
    }

    /// One sample with the contract §5 dropout masks of `seed` instead of deterministic decoding
    /// (`None`: deterministic).
    pub fn with_sampling_seed(self, seed: Option<u64>) -> Self {
        self.with_planning(Planning::One(match seed {
            Some(seed) => Sampling::Sampled { seed },
            None => Sampling::Deterministic,
        }))
    }

    /// How the plan is chosen: one prediction, or the best of B samples by the runtime's
    /// critic (`Planning::Best`; the replies then carry every sample's score).
    ///
    /// Best-of-B gets an arena with room to decode up to `pose::MAX_BATCH` samples together
    /// where the firmware's memory allows (each decoder weight is then read once per step
    /// for the batch); the bits are those of one-at-a-time decoding either way.
    pub fn with_planning(mut self, planning: Planning) -> Self {
        self.planning = planning;
        if let Planning::Best { samples, .. } = planning {
            if let Ok(m) = Model::load(self.model.as_bytes()) {
                let want = m.arena_bytes_batched(samples as usize);
                if want > self.arena.len() && want <= self.limit {
                    self.arena = vec![0u8; want];
                }
            }
        }
        self
    }

    pub fn arena_bytes(&self) -> usize {
        self.arena.len()
    }

    /// Points per object cloud the model takes (both networks must agree, checked in `new`).
    pub fn num_pts(&self) -> usize {
        self.num_pts
    }

    fn observe(
        &mut self,
        seq: u32,
        selection: &[u32; 9],
        objects: &[WireObject],
    ) -> Result<Vec<FirmwareMsg>, ObserveError> {
        // zero-copy parse of the owned buffer (header + CRC check; no allocation)
        let model = Model::load(self.model.as_bytes()).map_err(ObserveError::Model)?;
        let (ids, clouds) = inputs(objects)?;
        let n = objects.len();
        // the handler the Cortex-M firmware runs too (same replies, same bits)
        let r = observe(
            &model,
            &mut self.arena,
            &ids[..n],
            &clouds[..n],
            selection,
            self.planning,
            &mut self.pose,
        )?;
        Ok(owned_replies(seq, &r))
    }

    fn replan(
        &mut self,
        seq: u32,
        req: &Replan<'_>,
        objects: &[WireObject],
    ) -> Result<Vec<FirmwareMsg>, ObserveError> {
        let model = Model::load(self.model.as_bytes()).map_err(ObserveError::Model)?;
        let (ids, clouds) = inputs(objects)?;
        let n = objects.len();
        let r = replan(
            &model,
            &mut self.arena,
            &ids[..n],
            &clouds[..n],
            req,
            self.planning,
            &mut self.pose,
        )?;
        Ok(owned_replies(seq, &r))
    }
}

/// The objects sent as the runtime takes them: their ids and clouds.
#[allow(clippy::type_complexity)]
fn inputs(
    objects: &[WireObject],
) -> Result<([u16; MAX_OBJECTS], [ObjectCloud<'_>; MAX_OBJECTS]), ObserveError> {
    if objects.len() > MAX_OBJECTS {
        return Err(ObserveError::TooManyObjects(objects.len()));
    }
    let mut clouds = [ObjectCloud {
        xyz: &[],
        rgb: None,
    }; MAX_OBJECTS];
    let mut ids = [0u16; MAX_OBJECTS];
    for ((c, id), o) in clouds.iter_mut().zip(&mut ids).zip(objects) {
        *c = ObjectCloud {
            xyz: &o.xyz,
            rgb: if o.rgb.is_empty() { None } else { Some(&o.rgb) },
        };
        *id = o.id;
    }
    Ok((ids, clouds))
}

/// The shared handler's replies as the host's messages, in wire order.
fn owned_replies(seq: u32, r: &firmware_proto::observe::Replies) -> Vec<FirmwareMsg> {
    let mut replies = Vec::with_capacity(3 + r.moves.len());
    r.emit(seq, &mut |m| replies.push(owned(m)));
    replies
}

/// The host's message for a reply of the shared handler (the same postcard bytes).
fn owned(r: &Reply<'_>) -> FirmwareMsg {
    match *r {
        Reply::Pong { seq } => FirmwareMsg::Pong { seq },
        Reply::Selection { seq, ids, logits } => FirmwareMsg::Selection {
            seq,
            ids: ids.to_vec(),
            logits: logits.to_vec(),
        },
        Reply::Poses {
            seq,
            structure,
            objects,
        } => FirmwareMsg::Poses {
            seq,
            structure,
            objects: objects.to_vec(),
        },
        Reply::Arm { seq, command } => FirmwareMsg::Arm { seq, command },
        Reply::Done { seq } => FirmwareMsg::Done { seq },
        Reply::Error { seq, message } => FirmwareMsg::Error {
            seq,
            message: message.into(),
        },
        Reply::Scores { seq, best, scores } => FirmwareMsg::Scores {
            seq,
            best,
            scores: scores.to_vec(),
        },
    }
}

impl Firmware for RuntimeFirmware {
    fn hello(&self) -> firmware_proto::frame::Hello {
        let arena_bytes = u32::try_from(self.arena.len()).unwrap_or(u32::MAX);
        // room for 16 clouds of the model's points (the Cortex-M build has a fixed buffer)
        let longest = firmware_proto::wire::max_host_msg(self.num_pts);
        let max_request =
            u32::try_from(longest.max(firmware_proto::wire::MAX_HOST_MSG)).unwrap_or(u32::MAX);
        firmware_proto::frame::Hello {
            version: firmware_proto::frame::VERSION,
            model_crc: self.model_crc,
            arena_bytes,
            max_request,
        }
    }

    fn handle(&mut self, msg: HostMsg) -> Vec<FirmwareMsg> {
        match msg {
            HostMsg::Ping { seq } => vec![FirmwareMsg::Pong { seq }],
            HostMsg::Observe {
                seq,
                selection,
                objects,
                ..
            } => match self.observe(seq, &selection, &objects) {
                Ok(r) => r,
                Err(e) => vec![FirmwareMsg::Error {
                    seq,
                    message: e.to_string(),
                }],
            },
            HostMsg::Replan {
                seq,
                structure,
                frame,
                query,
                placed,
                objects,
            } => {
                let req = Replan {
                    query: &query,
                    structure: &structure,
                    frame,
                    placed: &placed,
                };
                match self.replan(seq, &req, &objects) {
                    Ok(r) => r,
                    Err(e) => vec![FirmwareMsg::Error {
                        seq,
                        message: e.to_string(),
                    }],
                }
            }
        }
    }
}
