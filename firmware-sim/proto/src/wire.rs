//! The link's messages (postcard wire format), as the firmware sees them and, with the
//! `alloc` feature, as the host owns them (`HostMsg`, `FirmwareMsg`; a test in
//! `firmware-sim/tests/wire_identity.rs` checks the bytes agree). A request or the replies to
//! it travel as one message split into checked chunks ([`crate::frame`], [`crate::link`]).
//!
//! Host messages are decoded field by field with postcard's own primitive decoding into a
//! caller-owned [`Observation`] (the clouds are too large to move by value on an MCU stack).
//! Replies are borrowed mirrors of `FirmwareMsg` serialised with postcard: a slice encodes
//! like a `Vec`, a `&str` like a `String`.

use serde::{Deserialize, Serialize};
use structformer_runtime::MAX_OBJECTS;

/// Points per object cloud the firmware buffers take (the golden and default models use
/// 1024 and 512).
pub const MAX_POINTS: usize = 1024;

/// Largest host message for clouds of at most `points` points: a `Replan` (tag, seq, 5
/// tokens, the structure frame, the query ids and placed poses with their lengths, the
/// objects) is longer than an `Observe` (tag, seq, 14 tokens, the objects) by at most
/// `12 * 4 + 5 + 16 * 3 + 5 + 16 * 48 - 9 * 5` bytes (varints at their widest).
pub const fn max_host_msg(points: usize) -> usize {
    let objects = 5 + MAX_OBJECTS * (3 + 2 * 5 + 2 * points * 12);
    let observe = 1 + 5 + 14 * 5 + objects;
    let replan = 1 + 5 + 5 * 5 + 12 * 4 + 5 + MAX_OBJECTS * 3 + 5 + MAX_OBJECTS * 48 + objects;
    if observe > replan {
        observe
    } else {
        replan
    }
}

/// Largest host message the firmware buffers take ([`max_host_msg`] of [`MAX_POINTS`]).
pub const MAX_HOST_MSG: usize = max_host_msg(MAX_POINTS);

/// Room for the replies to one request: `Selection`, `Poses`, `Scores` of 64 samples and 16
/// `Arm` commands at their widest take about 3.2 KB; an `Error` about 300 bytes.
pub const MAX_REPLY: usize = 4096;

/// An arm command (the host's `firmware_sim::link::ArmCommand` is this type).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum ArmCommand {
    /// Pick `object` and place its frame at (x, y, z) with yaw (world frame).
    PickPlace {
        object: u16,
        x: f32,
        y: f32,
        z: f32,
        yaw: f32,
    },
    /// Pick `object` and move it rigidly: turn by `yaw` about the vertical through `from`
    /// (its observed centroid), carrying `from` to `to` (world frame). The host applies the
    /// motion to the grasp, so the firmware needs no object frame.
    MoveBy {
        object: u16,
        from: [f32; 3],
        to: [f32; 3],
        yaw: f32,
    },
    Home,
}

/// Borrowed mirror of `firmware_sim::link::FirmwareMsg` (same variants, fields and order).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Reply<'a> {
    Pong {
        seq: u32,
    },
    Selection {
        seq: u32,
        ids: &'a [u16],
        logits: &'a [f32],
    },
    Poses {
        seq: u32,
        structure: [f32; 12],
        objects: &'a [(u16, [f32; 12])],
    },
    Arm {
        seq: u32,
        command: ArmCommand,
    },
    Done {
        seq: u32,
    },
    Error {
        seq: u32,
        message: &'a str,
    },
    /// With best-of-B planning: the chosen sample and every sample's critic score
    /// `[table, collision, support, structure, total]` (after `Poses`, before the moves).
    Scores {
        seq: u32,
        best: u32,
        scores: &'a [[f32; 5]],
    },
}

/// The objects of one `Observe` or `Replan`, in message order, and a `Replan`'s query and
/// placed poses.
pub struct Observation {
    pub count: usize,
    pub ids: [u16; MAX_OBJECTS],
    pub xyz: [[[f32; 3]; MAX_POINTS]; MAX_OBJECTS],
    pub rgb: [[[f32; 3]; MAX_POINTS]; MAX_OBJECTS],
    pub xyz_len: [usize; MAX_OBJECTS],
    pub rgb_len: [usize; MAX_OBJECTS],
    /// `Replan`: the query objects' ids in decoding order (`query_len` of them).
    pub query: [u16; MAX_OBJECTS],
    pub query_len: usize,
    /// `Replan`: the poses of the first `placed_len` query objects.
    pub placed: [[f32; 12]; MAX_OBJECTS],
    pub placed_len: usize,
}

impl Observation {
    pub const fn new() -> Self {
        Observation {
            count: 0,
            ids: [0; MAX_OBJECTS],
            xyz: [[[0.0; 3]; MAX_POINTS]; MAX_OBJECTS],
            rgb: [[[0.0; 3]; MAX_POINTS]; MAX_OBJECTS],
            xyz_len: [0; MAX_OBJECTS],
            rgb_len: [0; MAX_OBJECTS],
            query: [0; MAX_OBJECTS],
            query_len: 0,
            placed: [[0.0; 12]; MAX_OBJECTS],
            placed_len: 0,
        }
    }

    pub fn xyz(&self, i: usize) -> &[[f32; 3]] {
        &self.xyz[i][..self.xyz_len[i]]
    }

    /// `None` when the host sent no colours for object `i`.
    pub fn rgb(&self, i: usize) -> Option<&[[f32; 3]]> {
        let n = self.rgb_len[i];
        if n == 0 {
            None
        } else {
            Some(&self.rgb[i][..n])
        }
    }
}

impl Default for Observation {
    fn default() -> Self {
        Self::new()
    }
}

/// A decoded host message; `Observe`'s objects are in the [`Observation`] passed to [`decode_host`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Host {
    Ping {
        seq: u32,
    },
    Observe {
        seq: u32,
        structure: [u32; 5],
        selection: [u32; 9],
    },
    /// Closed loop: the query objects' poses again, the structure frame `frame` and the
    /// first placed query objects' poses given (in the [`Observation`]), no selection.
    Replan {
        seq: u32,
        structure: [u32; 5],
        frame: [f32; 12],
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WireError {
    /// Truncated message or a malformed varint.
    Malformed,
    /// A message tag this firmware does not know.
    UnknownMessage(u32),
    TooManyObjects(usize),
    TooManyPoints(usize),
    /// A `Replan` with more placed poses than query objects.
    TooManyPlaced {
        placed: usize,
        query: usize,
    },
    /// Bytes left after a complete message.
    Trailing,
}

impl core::fmt::Display for WireError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            WireError::Malformed => f.write_str("truncated or malformed message"),
            WireError::UnknownMessage(t) => write!(f, "unknown message tag {t}"),
            WireError::TooManyObjects(n) => write!(
                f,
                "{n} objects observed, the firmware takes at most {MAX_OBJECTS}"
            ),
            WireError::TooManyPoints(n) => write!(
                f,
                "a cloud of {n} points, the firmware buffers take at most {MAX_POINTS}"
            ),
            WireError::TooManyPlaced { placed, query } => {
                write!(f, "{placed} placed poses for {query} query objects")
            }
            WireError::Trailing => f.write_str("bytes after the end of the message"),
        }
    }
}

fn take<'a, T: Deserialize<'a>>(buf: &mut &'a [u8]) -> Result<T, WireError> {
    let (v, rest) = postcard::take_from_bytes(buf).map_err(|_| WireError::Malformed)?;
    *buf = rest;
    Ok(v)
}

fn take_points(buf: &mut &[u8], out: &mut [[f32; 3]; MAX_POINTS]) -> Result<usize, WireError> {
    let n: usize = take(buf)?;
    if n > MAX_POINTS {
        return Err(WireError::TooManyPoints(n));
    }
    if buf.len() < n * 12 {
        return Err(WireError::Malformed);
    }
    let (pts, rest) = buf.split_at(n * 12);
    for (p, b) in out.iter_mut().zip(pts.chunks_exact(12)) {
        for (v, w) in p.iter_mut().zip(b.chunks_exact(4)) {
            *v = f32::from_le_bytes([w[0], w[1], w[2], w[3]]);
        }
    }
    *buf = rest;
    Ok(n)
}

/// The objects of a message: their count, then each one's id, points and colours.
fn take_objects(buf: &mut &[u8], obs: &mut Observation) -> Result<(), WireError> {
    let count: usize = take(buf)?;
    if count > MAX_OBJECTS {
        return Err(WireError::TooManyObjects(count));
    }
    obs.count = 0;
    for i in 0..count {
        obs.ids[i] = take(buf)?;
        obs.xyz_len[i] = take_points(buf, &mut obs.xyz[i])?;
        obs.rgb_len[i] = take_points(buf, &mut obs.rgb[i])?;
    }
    obs.count = count;
    Ok(())
}

/// Decodes one postcard `HostMsg` (a whole decoded frame).
pub fn decode_host(mut buf: &[u8], obs: &mut Observation) -> Result<Host, WireError> {
    let tag: u32 = take(&mut buf)?;
    let msg = match tag {
        0 => Host::Ping {
            seq: take(&mut buf)?,
        },
        1 => {
            let seq = take(&mut buf)?;
            let structure = take(&mut buf)?;
            let selection = take(&mut buf)?;
            obs.query_len = 0;
            obs.placed_len = 0;
            take_objects(&mut buf, obs)?;
            Host::Observe {
                seq,
                structure,
                selection,
            }
        }
        2 => {
            let seq = take(&mut buf)?;
            let structure = take(&mut buf)?;
            let frame = take(&mut buf)?;
            obs.query_len = 0;
            obs.placed_len = 0;
            let nq: usize = take(&mut buf)?;
            if nq > MAX_OBJECTS {
                return Err(WireError::TooManyObjects(nq));
            }
            for q in obs.query.iter_mut().take(nq) {
                *q = take(&mut buf)?;
            }
            let np: usize = take(&mut buf)?;
            if np > nq {
                return Err(WireError::TooManyPlaced {
                    placed: np,
                    query: nq,
                });
            }
            for p in obs.placed.iter_mut().take(np) {
                *p = take(&mut buf)?;
            }
            obs.query_len = nq;
            obs.placed_len = np;
            take_objects(&mut buf, obs)?;
            Host::Replan {
                seq,
                structure,
                frame,
            }
        }
        t => return Err(WireError::UnknownMessage(t)),
    };
    if !buf.is_empty() {
        return Err(WireError::Trailing);
    }
    Ok(msg)
}

/// The host's owned messages (the same postcard bytes as [`decode_host`] reads and [`Reply`]
/// writes; `firmware-sim/tests/wire_identity.rs` checks it).
#[cfg(feature = "alloc")]
mod owned {
    use super::ArmCommand;
    use alloc::string::String;
    use alloc::vec::Vec;
    use serde::{Deserialize, Serialize};

    /// One object as sent to the firmware.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    pub struct WireObject {
        pub id: u16,
        pub xyz: Vec<[f32; 3]>,
        pub rgb: Vec<[f32; 3]>,
    }

    /// A request from the host.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    pub enum HostMsg {
        Ping {
            seq: u32,
        },
        Observe {
            seq: u32,
            structure: [u32; 5],
            selection: [u32; 9],
            objects: Vec<WireObject>,
        },
        /// Closed loop: poses of `query` (ids, decoding order) with the structure frame
        /// `frame` and the first `placed.len()` query objects' poses given (where they are
        /// now); every other object sent is context. Answered by `Poses` (all query
        /// objects), one `MoveBy` per query object not placed, and `Done`.
        Replan {
            seq: u32,
            structure: [u32; 5],
            frame: [f32; 12],
            query: Vec<u16>,
            placed: Vec<[f32; 12]>,
            objects: Vec<WireObject>,
        },
    }

    impl HostMsg {
        pub fn seq(&self) -> u32 {
            match self {
                HostMsg::Ping { seq }
                | HostMsg::Observe { seq, .. }
                | HostMsg::Replan { seq, .. } => *seq,
            }
        }
    }

    /// A reply of the firmware, owned ([`super::Reply`] borrowed).
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    pub enum FirmwareMsg {
        Pong {
            seq: u32,
        },
        /// Selection logits, one per object of the observation, in its order.
        Selection {
            seq: u32,
            ids: Vec<u16>,
            logits: Vec<f32>,
        },
        /// Predicted structure pose and per-object poses (12 numbers each, contract §5).
        Poses {
            seq: u32,
            structure: [f32; 12],
            objects: Vec<(u16, [f32; 12])>,
        },
        Arm {
            seq: u32,
            command: ArmCommand,
        },
        Done {
            seq: u32,
        },
        Error {
            seq: u32,
            message: String,
        },
        /// Best-of-B planning: the chosen sample and each sample's critic score
        /// `[table, collision, support, structure, total]` (metres).
        Scores {
            seq: u32,
            best: u32,
            scores: Vec<[f32; 5]>,
        },
    }

    impl FirmwareMsg {
        pub fn seq(&self) -> u32 {
            match self {
                FirmwareMsg::Pong { seq }
                | FirmwareMsg::Selection { seq, .. }
                | FirmwareMsg::Poses { seq, .. }
                | FirmwareMsg::Arm { seq, .. }
                | FirmwareMsg::Done { seq }
                | FirmwareMsg::Error { seq, .. }
                | FirmwareMsg::Scores { seq, .. } => *seq,
            }
        }
    }
}

#[cfg(feature = "alloc")]
pub use owned::{FirmwareMsg, HostMsg, WireObject};
