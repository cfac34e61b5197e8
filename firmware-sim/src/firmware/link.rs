//! The firmware boundary: postcard-serialized, COBS-framed messages over a byte channel,
//! exactly as over a serial line. The simulator is the host; the runtime runs behind a
//! [`Firmware`] (observation in; selection, poses and arm commands out).
//!
//! The `model` planner plugs in here: implement [`Firmware`] on top of
//! `structformer-runtime` (selection network on the selection sentence and the clouds,
//! then the pose generator on the selected clouds, then [`crate::firmware::planner::move_from_structformer`]
//! to turn predicted poses into [`ArmCommand::PickPlace`]), and hand it to [`LinkPlanner`].

use crate::firmware::planner::{Move, Observation, Plan, PlanError, Planner, Target};
use firmware_proto::cobs;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// COBS encoding (no zero bytes in the output) followed by the 0x00 frame delimiter: the
/// firmware's framing ([`firmware_proto::cobs`], over the `cobs` crate) on a `Vec`.
pub fn cobs_encode(data: &[u8], out: &mut Vec<u8>) {
    let start = out.len();
    out.resize(start + cobs::max_encoded_len(data.len()), 0);
    let n = cobs::encode(data, &mut out[start..]).expect("sized for the worst case");
    out.truncate(start + n);
}

/// Decodes one COBS frame (without its delimiter).
pub fn cobs_decode(frame: &[u8]) -> Result<Vec<u8>, String> {
    let mut out = frame.to_vec();
    match cobs::decode_in_place(&mut out) {
        Ok(n) => {
            out.truncate(n);
            Ok(out)
        }
        Err(cobs::CobsError::ZeroInFrame) => Err("zero byte inside a COBS frame".into()),
        Err(cobs::CobsError::Truncated) => Err("truncated COBS frame".into()),
    }
}

/// One object as sent to the firmware.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WireObject {
    pub id: u16,
    pub xyz: Vec<[f32; 3]>,
    pub rgb: Vec<[f32; 3]>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum HostMsg {
    Ping { seq: u32 },
    Observe { seq: u32, structure: [u32; 5], selection: [u32; 9], objects: Vec<WireObject> },
}

/// An arm command, the same type the firmware sends.
pub use firmware_proto::wire::ArmCommand;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum FirmwareMsg {
    Pong { seq: u32 },
    /// Selection logits, one per object of the observation, in its order.
    Selection { seq: u32, ids: Vec<u16>, logits: Vec<f32> },
    /// Predicted structure pose and per-object poses (12 numbers each, SPEC section 5).
    Poses { seq: u32, structure: [f32; 12], objects: Vec<(u16, [f32; 12])> },
    Arm { seq: u32, command: ArmCommand },
    Done { seq: u32 },
    Error { seq: u32, message: String },
    /// Best-of-B planning: the chosen sample and each sample's critic score
    /// `[table, collision, support, structure, total]` (metres).
    Scores { seq: u32, best: u32, scores: Vec<[f32; 5]> },
}

pub fn encode<T: Serialize>(msg: &T, out: &mut Vec<u8>) {
    let bytes = postcard::to_allocvec(msg).expect("postcard serialises");
    cobs_encode(&bytes, out);
}

/// Most bytes of one encoded frame (without its delimiter). The largest legitimate
/// message, an `Observe` of 16 objects at the runtime's 8192-point limit with colours, is
/// about 3.2 MB; anything longer is refused instead of buffered without bound.
pub const MAX_FRAME: usize = 4 << 20;

/// Splits a byte stream into frames at the delimiter, decoding complete ones. A frame
/// longer than [`MAX_FRAME`] yields one error and is skipped up to the next delimiter.
#[derive(Default)]
pub struct Deframer {
    buf: Vec<u8>,
    /// The current frame overran [`MAX_FRAME`] (already reported); drop bytes until 0.
    overrun: bool,
}

impl Deframer {
    pub fn push<T: for<'de> Deserialize<'de>>(&mut self, bytes: &[u8]) -> Vec<Result<T, String>> {
        let mut out = Vec::new();
        for &b in bytes {
            if b == 0 {
                if !self.buf.is_empty() && !self.overrun {
                    out.push(cobs_decode(&self.buf).and_then(|d| postcard::from_bytes(&d).map_err(|e| e.to_string())));
                }
                self.buf.clear();
                self.overrun = false;
            } else if self.overrun {
                // skipping the rest of an oversized frame
            } else if self.buf.len() == MAX_FRAME {
                out.push(Err(format!("frame longer than {MAX_FRAME} bytes")));
                self.buf = Vec::new(); // give the memory back, not just the length
                self.overrun = true;
            } else {
                self.buf.push(b);
            }
        }
        out
    }

    /// Bytes buffered for the frame in progress (at most [`MAX_FRAME`]).
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }
}

/// The firmware side: handles one decoded message, returns its replies.
pub trait Firmware {
    fn handle(&mut self, msg: HostMsg) -> Vec<FirmwareMsg>;
}

/// A byte channel with the firmware at its far end (in-process stand-in for a serial line:
/// bytes in, bytes out, delivered in chunks of `mtu`).
pub struct ByteLink<F: Firmware> {
    pub firmware: F,
    fw_rx: Deframer,
    to_host: VecDeque<u8>,
    pub mtu: usize,
    pub bytes_sent: usize,
    pub bytes_received: usize,
}

impl<F: Firmware> ByteLink<F> {
    pub fn new(firmware: F) -> Self {
        ByteLink { firmware, fw_rx: Deframer::default(), to_host: VecDeque::new(), mtu: 64, bytes_sent: 0, bytes_received: 0 }
    }

    /// Host writes bytes; the firmware consumes them chunk by chunk.
    pub fn write(&mut self, bytes: &[u8]) {
        self.bytes_sent += bytes.len();
        for chunk in bytes.chunks(self.mtu.max(1)) {
            for m in self.fw_rx.push::<HostMsg>(chunk) {
                let replies = match m {
                    Ok(msg) => self.firmware.handle(msg),
                    Err(e) => vec![FirmwareMsg::Error { seq: 0, message: format!("bad frame: {e}") }],
                };
                let mut out = Vec::new();
                for r in &replies {
                    encode(r, &mut out);
                }
                self.to_host.extend(out);
            }
        }
    }

    /// Host reads up to `max` bytes.
    pub fn read(&mut self, max: usize) -> Vec<u8> {
        let n = max.min(self.to_host.len());
        self.bytes_received += n;
        self.to_host.drain(..n).collect()
    }
}

/// Structure pose and per-object poses as the firmware reported them.
pub type PosesReport = ([f32; 12], Vec<(u16, [f32; 12])>);

/// A planner that sends the observation to a firmware and turns its replies into a plan.
pub struct LinkPlanner<F: Firmware> {
    pub link: ByteLink<F>,
    rx: Deframer,
    seq: u32,
    /// The last selection and poses reported (for logging).
    pub last_selection: Vec<(u16, f32)>,
    pub last_poses: Option<PosesReport>,
    /// The last critic scores reported (best-of-B planning): chosen sample, every score.
    pub last_scores: Option<(u32, Vec<[f32; 5]>)>,
}

impl<F: Firmware> LinkPlanner<F> {
    pub fn new(firmware: F) -> Self {
        LinkPlanner { link: ByteLink::new(firmware), rx: Deframer::default(), seq: 0, last_selection: Vec::new(), last_poses: None, last_scores: None }
    }
}

impl<F: Firmware> Planner for LinkPlanner<F> {
    fn name(&self) -> &str {
        "model"
    }

    fn last_scores(&self) -> Option<(u32, Vec<[f32; 5]>)> {
        self.last_scores.clone()
    }

    fn plan(&mut self, obs: &Observation) -> Result<Plan, PlanError> {
        self.seq += 1;
        self.last_scores = None;
        let seq = self.seq;
        let objects = obs
            .clouds
            .iter()
            .enumerate()
            .filter(|(_, c)| !c.xyz.is_empty())
            .map(|(i, c)| WireObject { id: i as u16, xyz: c.xyz.clone(), rgb: c.rgb.clone() })
            .collect();
        let mut bytes = Vec::new();
        encode(&HostMsg::Observe { seq, structure: obs.structure_tokens, selection: obs.selection_tokens, objects }, &mut bytes);
        self.link.write(&bytes);
        let mut plan = Plan { selection: Vec::new(), moves: Vec::new() };
        loop {
            let chunk = self.link.read(64);
            if chunk.is_empty() {
                return Err(PlanError::Link("firmware went quiet before Done".into()));
            }
            for m in self.rx.push::<FirmwareMsg>(&chunk) {
                match m.map_err(PlanError::Link)? {
                    FirmwareMsg::Selection { ids, logits, .. } => {
                        self.last_selection = ids.iter().copied().zip(logits.iter().copied()).collect();
                        plan.selection = ids.iter().zip(&logits).filter(|(_, &l)| l > 0.0).map(|(&i, _)| i as usize).collect();
                    }
                    FirmwareMsg::Poses { structure, objects, .. } => self.last_poses = Some((structure, objects)),
                    FirmwareMsg::Scores { best, scores, .. } => self.last_scores = Some((best, scores)),
                    FirmwareMsg::Arm { command: ArmCommand::PickPlace { object, x, y, z, yaw }, .. } => {
                        plan.moves.push(Move { object: object as usize, target: Target::Pose { x, y, z, yaw } })
                    }
                    FirmwareMsg::Arm { command: ArmCommand::MoveBy { object, from, to, yaw }, .. } => {
                        plan.moves.push(Move { object: object as usize, target: Target::Motion { from, to, yaw } })
                    }
                    FirmwareMsg::Arm { command: ArmCommand::Home, .. } | FirmwareMsg::Pong { .. } => {}
                    FirmwareMsg::Done { .. } => return Ok(plan),
                    FirmwareMsg::Error { message, .. } => return Err(PlanError::Firmware(message)),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::camera::ObjectCloud;

    #[test]
    fn cobs_round_trips_edge_cases_without_zero_bytes() {
        let cases: Vec<Vec<u8>> = vec![vec![], vec![0], vec![0, 0], vec![1, 2, 0, 3], (1..=254).collect(), (1..=255).collect(), (0..=255).cycle().take(1000).collect()];
        for c in cases {
            let mut enc = Vec::new();
            cobs_encode(&c, &mut enc);
            assert_eq!(*enc.last().unwrap(), 0);
            assert!(!enc[..enc.len() - 1].contains(&0));
            assert_eq!(cobs_decode(&enc[..enc.len() - 1]).unwrap(), c);
        }
        // known vector from the COBS paper / Wikipedia
        let mut enc = Vec::new();
        cobs_encode(&[0x11, 0x22, 0x00, 0x33], &mut enc);
        assert_eq!(enc, [0x03, 0x11, 0x22, 0x02, 0x33, 0x00]);
        assert!(cobs_decode(&[0x05, 0x11]).is_err());
    }

    /// Issue 18, finding 7: 64 MiB without a delimiter used to be buffered whole.
    #[test]
    fn oversized_frames_are_refused_and_skipped() {
        let mut d = Deframer::default();
        let mut errors = 0;
        for _ in 0..64 {
            let got: Vec<Result<HostMsg, String>> = d.push(&vec![0x55u8; 1 << 20]);
            for g in got {
                assert_eq!(g, Err(format!("frame longer than {MAX_FRAME} bytes")));
                errors += 1;
            }
            assert!(d.buffered() <= MAX_FRAME);
        }
        assert_eq!(errors, 1, "one error per oversized frame");
        // the stream resynchronises at the next delimiter: the tail is dropped, the next frame decodes
        let mut wire = vec![0x55, 0x55, 0];
        encode(&HostMsg::Ping { seq: 5 }, &mut wire);
        let got: Vec<Result<HostMsg, String>> = d.push(&wire);
        assert_eq!(got, vec![Ok(HostMsg::Ping { seq: 5 })]);
        // a frame of exactly MAX_FRAME bytes is still accepted (and fails only in decoding)
        let mut big = vec![0x55u8; MAX_FRAME];
        big.push(0);
        let got: Vec<Result<HostMsg, String>> = d.push(&big);
        assert_eq!(got.len(), 1);
        assert_ne!(got[0], Err(format!("frame longer than {MAX_FRAME} bytes")));
    }

    /// A stand-in firmware: selects objects whose mean color is red-dominant and asks to put
    /// them in a row, through poses and arm commands.
    struct RedRow;
    impl Firmware for RedRow {
        fn handle(&mut self, msg: HostMsg) -> Vec<FirmwareMsg> {
            match msg {
                HostMsg::Ping { seq } => vec![FirmwareMsg::Pong { seq }],
                HostMsg::Observe { seq, objects, structure, .. } => {
                    assert_eq!(structure[0], 7);
                    let logits: Vec<f32> = objects.iter().map(|o| o.rgb.iter().map(|c| c[0] - c[1]).sum::<f32>() / o.rgb.len() as f32).collect();
                    let ids: Vec<u16> = objects.iter().map(|o| o.id).collect();
                    let mut out = vec![FirmwareMsg::Selection { seq, ids: ids.clone(), logits: logits.clone() }];
                    let mut ident = [0f32; 12];
                    ident[3] = 1.0;
                    ident[7] = 1.0;
                    ident[11] = 1.0;
                    out.push(FirmwareMsg::Poses { seq, structure: ident, objects: ids.iter().map(|&i| (i, ident)).collect() });
                    for (k, (&i, &l)) in ids.iter().zip(&logits).enumerate() {
                        if l > 0.0 {
                            out.push(FirmwareMsg::Arm { seq, command: ArmCommand::PickPlace { object: i, x: 0.5, y: 0.1 * k as f32, z: 0.0, yaw: 0.0 } });
                        }
                    }
                    out.push(FirmwareMsg::Done { seq });
                    out
                }
            }
        }
    }

    #[test]
    fn a_plan_comes_back_through_the_framed_link() {
        let cloud = |r: f32, g: f32| ObjectCloud { xyz: vec![[0.5, 0.0, 0.01]; 1024], rgb: vec![[r, g, 0.1]; 1024], observed: 100 };
        let obs = Observation { clouds: vec![cloud(0.9, 0.1), cloud(0.1, 0.9), ObjectCloud::default(), cloud(0.8, 0.2)], structure_tokens: [7, 0, 0, 0, 0], selection_tokens: [0; 9], text: String::new() };
        let mut p = LinkPlanner::new(RedRow);
        let plan = p.plan(&obs).unwrap();
        assert_eq!(plan.selection, vec![0, 3]);
        assert_eq!(plan.moves.len(), 2);
        assert_eq!(plan.moves[1].object, 3);
        assert_eq!(plan.moves[1].target, Target::Pose { x: 0.5, y: 0.2, z: 0.0, yaw: 0.0 });
        assert_eq!(p.last_selection.len(), 3, "the unseen object is not sent");
        // 3 clouds x 1024 x 6 floats went over the wire
        assert!(p.link.bytes_sent > 3 * 1024 * 6 * 4);
        // a second exchange works on the same link
        assert_eq!(p.plan(&obs).unwrap(), plan);
    }
}
