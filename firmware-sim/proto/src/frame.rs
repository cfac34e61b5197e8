//! The link's frames: a fixed header, at most [`MAX_PAYLOAD`] payload bytes and a CRC-32,
//! COBS-encoded and closed by a `0x00` delimiter. Written once for the host and the firmware.
//!
//! Frame before COBS (all integers little-endian):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 1 | kind ([`Kind`]) |
//! | 1 | 4 | seq: the request this frame belongs to |
//! | 5 | 2 | index: the chunk's position in its message |
//! | 7 | 2 | count: chunks of the whole message |
//! | 9 | 1 | len: payload bytes (0..=255) |
//! | 10 | len | payload |
//! | 10 + len | 4 | CRC-32 (zlib's, `crc32fast`) of bytes `0 .. 10 + len` |
//!
//! The check covers the header as well as the payload, so a corrupted seq or index is caught
//! like a corrupted float. [`Deframer`] checks a frame before anything reads its fields: a
//! frame that fails is reported as a [`FrameError`] and never decoded.

use crate::cobs;

/// Most payload bytes in one frame (MAVLink's limit).
pub const MAX_PAYLOAD: usize = 255;
/// Header bytes before the payload.
pub const HEADER: usize = 10;
/// Bytes of the check after the payload.
pub const CHECK: usize = 4;
/// Longest frame before COBS.
pub const MAX_RAW: usize = HEADER + MAX_PAYLOAD + CHECK;
/// Longest frame on the wire, delimiter included.
pub const MAX_WIRE: usize = cobs::max_encoded_len(MAX_RAW);

/// What a frame is. Host to firmware: `Put`, `Get`. Firmware to host: `Ack`, `Nak`, `Data`,
/// `Hello`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// One chunk of a request message.
    Put = 1,
    /// Asks for one chunk of the stored replies to request `seq`.
    Get = 2,
    /// A `Put` received; on the last chunk its payload is the replies' length (u32).
    Ack = 3,
    /// A frame refused: payload [`NakCode`] and the chunk the firmware expects (u16).
    Nak = 4,
    /// One chunk of the replies to request `seq`, answering a `Get`.
    Data = 5,
    /// Sent by the firmware after boot: [`Hello`].
    Hello = 6,
}

impl Kind {
    pub fn from_u8(b: u8) -> Option<Kind> {
        Some(match b {
            1 => Kind::Put,
            2 => Kind::Get,
            3 => Kind::Ack,
            4 => Kind::Nak,
            5 => Kind::Data,
            6 => Kind::Hello,
            _ => return None,
        })
    }
}

/// Why the firmware refused a frame (first payload byte of a `Nak`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum NakCode {
    /// A `Put` chunk out of order: the firmware expects chunk `expected` (0 after a reset).
    OutOfOrder = 1,
    /// A `Get` for a request whose replies the firmware does not hold (after a reset).
    NoReply = 2,
    /// A request longer than the firmware's buffer.
    TooLarge = 3,
    /// A `Put` whose `count` differs from the earlier chunks' of the same request.
    Inconsistent = 4,
}

impl NakCode {
    pub fn from_u8(b: u8) -> Option<NakCode> {
        Some(match b {
            1 => NakCode::OutOfOrder,
            2 => NakCode::NoReply,
            3 => NakCode::TooLarge,
            4 => NakCode::Inconsistent,
            _ => return None,
        })
    }
}

/// The protocol version a firmware announces in its [`Hello`].
pub const VERSION: u16 = 2;

/// What a firmware announces after boot (payload of a `Hello` frame, 14 bytes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Hello {
    pub version: u16,
    /// CRC-32 of the model file the firmware runs.
    pub model_crc: u32,
    /// Working memory the runtime has (bytes).
    pub arena_bytes: u32,
    /// Longest request the firmware reassembles (bytes).
    pub max_request: u32,
}

impl Hello {
    pub const LEN: usize = 14;

    pub fn to_bytes(&self) -> [u8; Self::LEN] {
        let mut b = [0u8; Self::LEN];
        b[0..2].copy_from_slice(&self.version.to_le_bytes());
        b[2..6].copy_from_slice(&self.model_crc.to_le_bytes());
        b[6..10].copy_from_slice(&self.arena_bytes.to_le_bytes());
        b[10..14].copy_from_slice(&self.max_request.to_le_bytes());
        b
    }

    pub fn from_bytes(b: &[u8]) -> Option<Hello> {
        if b.len() != Self::LEN {
            return None;
        }
        let u32_at = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        Some(Hello {
            version: u16::from_le_bytes([b[0], b[1]]),
            model_crc: u32_at(2),
            arena_bytes: u32_at(6),
            max_request: u32_at(10),
        })
    }
}

/// A frame that passed its check, fields decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame {
    pub kind: Kind,
    pub seq: u32,
    pub index: u16,
    pub count: u16,
    len: u8,
    data: [u8; MAX_PAYLOAD],
}

impl Frame {
    /// `None` if `payload` is longer than [`MAX_PAYLOAD`].
    pub fn new(kind: Kind, seq: u32, index: u16, count: u16, payload: &[u8]) -> Option<Frame> {
        if payload.len() > MAX_PAYLOAD {
            return None;
        }
        let mut data = [0u8; MAX_PAYLOAD];
        data[..payload.len()].copy_from_slice(payload);
        Some(Frame {
            kind,
            seq,
            index,
            count,
            len: payload.len() as u8,
            data,
        })
    }

    /// A frame of a payload known to fit (at most [`MAX_PAYLOAD`] bytes are taken).
    pub(crate) fn short(kind: Kind, seq: u32, index: u16, count: u16, payload: &[u8]) -> Frame {
        let n = payload.len().min(MAX_PAYLOAD);
        let mut data = [0u8; MAX_PAYLOAD];
        data[..n].copy_from_slice(&payload[..n]);
        Frame {
            kind,
            seq,
            index,
            count,
            len: n as u8,
            data,
        }
    }

    pub fn payload(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }

    /// The frame before COBS: header, payload, check. Returns the bytes written.
    pub fn to_raw(&self, out: &mut [u8; MAX_RAW]) -> usize {
        let n = HEADER + self.len as usize;
        out[0] = self.kind as u8;
        out[1..5].copy_from_slice(&self.seq.to_le_bytes());
        out[5..7].copy_from_slice(&self.index.to_le_bytes());
        out[7..9].copy_from_slice(&self.count.to_le_bytes());
        out[9] = self.len;
        out[HEADER..n].copy_from_slice(self.payload());
        let crc = crc32fast::hash(&out[..n]);
        out[n..n + CHECK].copy_from_slice(&crc.to_le_bytes());
        n + CHECK
    }

    /// The frame on the wire (COBS, then the `0x00` delimiter) in `out`; returns its length.
    pub fn encode(&self, out: &mut [u8; MAX_WIRE]) -> usize {
        let mut raw = [0u8; MAX_RAW];
        let n = self.to_raw(&mut raw);
        // MAX_WIRE is the worst case of MAX_RAW bytes
        cobs::encode(&raw[..n], out).unwrap_or(0)
    }

    /// Checks and decodes one frame before COBS (`raw`: header, payload, check).
    pub fn from_raw(raw: &[u8]) -> Result<Frame, FrameError> {
        if raw.len() < HEADER + CHECK {
            return Err(FrameError::Short);
        }
        let n = raw.len() - CHECK;
        let want = u32::from_le_bytes([raw[n], raw[n + 1], raw[n + 2], raw[n + 3]]);
        if crc32fast::hash(&raw[..n]) != want {
            return Err(FrameError::Check);
        }
        // checked: the fields below are what the sender wrote
        let len = raw[9] as usize;
        if n != HEADER + len {
            return Err(FrameError::Length);
        }
        let kind = Kind::from_u8(raw[0]).ok_or(FrameError::Kind(raw[0]))?;
        let seq = u32::from_le_bytes([raw[1], raw[2], raw[3], raw[4]]);
        let index = u16::from_le_bytes([raw[5], raw[6]]);
        let count = u16::from_le_bytes([raw[7], raw[8]]);
        // len <= 255 = MAX_PAYLOAD
        Ok(Frame::short(kind, seq, index, count, &raw[HEADER..n]))
    }
}

/// Why bytes between two delimiters were not a frame. Every one is dropped and counted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameError {
    /// More bytes than [`MAX_WIRE`] before a delimiter (the rest up to it is skipped).
    Overrun,
    /// Not valid COBS.
    Cobs,
    /// Fewer bytes than a header and a check.
    Short,
    /// The CRC-32 does not match.
    Check,
    /// The check matches but `len` disagrees with the frame's length.
    Length,
    /// The check matches but the kind is unknown.
    Kind(u8),
}

impl core::fmt::Display for FrameError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            FrameError::Overrun => write!(f, "frame longer than {MAX_WIRE} bytes"),
            FrameError::Cobs => f.write_str("invalid COBS"),
            FrameError::Short => f.write_str("frame shorter than its header and check"),
            FrameError::Check => f.write_str("CRC-32 mismatch"),
            FrameError::Length => f.write_str("payload length disagrees with the frame"),
            FrameError::Kind(k) => write!(f, "unknown frame kind {k}"),
        }
    }
}

/// Splits a byte stream into frames at the delimiter and checks each, in a fixed buffer.
pub struct Deframer {
    buf: [u8; MAX_WIRE],
    n: usize,
    /// The frame in progress overran the buffer (already reported): skip to the next `0x00`.
    overrun: bool,
}

impl Deframer {
    pub const fn new() -> Self {
        Deframer {
            buf: [0; MAX_WIRE],
            n: 0,
            overrun: false,
        }
    }

    /// Takes one byte; at a delimiter closing a non-empty frame, the checked frame or why it
    /// was refused.
    pub fn push(&mut self, b: u8) -> Option<Result<Frame, FrameError>> {
        if b == 0 {
            let n = core::mem::replace(&mut self.n, 0);
            if core::mem::replace(&mut self.overrun, false) || n == 0 {
                return None;
            }
            return Some(match cobs::decode_in_place(&mut self.buf[..n]) {
                Ok(m) => Frame::from_raw(&self.buf[..m]),
                Err(_) => Err(FrameError::Cobs),
            });
        }
        if self.overrun {
            return None;
        }
        // a full frame on the wire is at most MAX_WIRE - 1 bytes before its delimiter
        if self.n == MAX_WIRE - 1 {
            self.overrun = true;
            self.n = 0;
            return Some(Err(FrameError::Overrun));
        }
        self.buf[self.n] = b;
        self.n += 1;
        None
    }

    /// Bytes buffered for the frame in progress.
    pub fn buffered(&self) -> usize {
        self.n
    }
}

impl Default for Deframer {
    fn default() -> Self {
        Self::new()
    }
}

/// Chunks a message of `len` bytes takes (at least one, so an empty message is sent too);
/// `None` past `u16::MAX` chunks.
pub fn chunks(len: usize) -> Option<u16> {
    u16::try_from(len.div_ceil(MAX_PAYLOAD).max(1)).ok()
}

/// Chunk `index` of `msg`.
pub fn chunk(msg: &[u8], index: u16) -> &[u8] {
    let start = (index as usize * MAX_PAYLOAD).min(msg.len());
    &msg[start..(start + MAX_PAYLOAD).min(msg.len())]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wire(f: &Frame) -> ([u8; MAX_WIRE], usize) {
        let mut w = [0u8; MAX_WIRE];
        let n = f.encode(&mut w);
        (w, n)
    }

    fn deframe(bytes: &[u8]) -> ([Option<Result<Frame, FrameError>>; 4], usize) {
        let mut d = Deframer::new();
        let mut out = [None; 4];
        let mut k = 0;
        for &b in bytes {
            if let Some(r) = d.push(b) {
                if k < 4 {
                    out[k] = Some(r);
                }
                k += 1;
            }
        }
        (out, k)
    }

    fn sample() -> Frame {
        let payload: [u8; 200] = core::array::from_fn(|i| (i * 7) as u8);
        Frame::new(Kind::Put, 0x0102_0304, 17, 300, &payload).unwrap()
    }

    #[test]
    fn frames_round_trip_at_every_payload_length() {
        let payload: [u8; MAX_PAYLOAD] = core::array::from_fn(|i| i as u8);
        for len in [0, 1, 100, 254, 255] {
            let f = Frame::new(Kind::Data, u32::MAX, 65535, 1, &payload[..len]).unwrap();
            let (w, n) = wire(&f);
            assert!(n <= MAX_WIRE && w[n - 1] == 0 && !w[..n - 1].contains(&0));
            let (got, k) = deframe(&w[..n]);
            assert_eq!((k, got[0]), (1, Some(Ok(f))));
        }
        assert_eq!(Frame::new(Kind::Put, 0, 0, 0, &[0; 256]), None);
    }

    #[test]
    fn every_single_bit_flip_of_a_frame_is_rejected() {
        let f = sample();
        let mut raw = [0u8; MAX_RAW];
        let n = f.to_raw(&mut raw);
        for bit in 0..n * 8 {
            let mut r = raw;
            r[bit / 8] ^= 1 << (bit % 8);
            assert!(
                Frame::from_raw(&r[..n]).is_err(),
                "bit {bit} of the raw frame"
            );
        }
        // and on the wire, COBS included: a flip either breaks the COBS, splits the frame at
        // a new zero, or reaches the check; nothing decodes
        let (w, m) = wire(&f);
        for bit in 0..(m - 1) * 8 {
            let mut x = w;
            x[bit / 8] ^= 1 << (bit % 8);
            let mut d = Deframer::new();
            for &b in &x[..m] {
                if let Some(r) = d.push(b) {
                    assert!(r.is_err(), "bit {bit} on the wire decoded: {r:?}");
                }
            }
        }
    }

    #[test]
    fn truncated_frames_and_dropped_bytes_are_rejected() {
        let (w, m) = wire(&sample());
        for cut in 1..m - 1 {
            let mut x = [0u8; MAX_WIRE];
            x[..cut].copy_from_slice(&w[..cut]);
            let (got, k) = deframe(&x[..cut + 1]);
            assert_eq!(k, 1);
            assert!(matches!(got[0], Some(Err(_))), "cut at {cut}");
        }
        for drop in 0..m - 1 {
            let mut x = [0u8; MAX_WIRE];
            x[..drop].copy_from_slice(&w[..drop]);
            x[drop..m - 1].copy_from_slice(&w[drop + 1..m]);
            let (got, k) = deframe(&x[..m - 1]);
            assert!(
                k == 1 && matches!(got[0], Some(Err(_))),
                "byte {drop} dropped"
            );
        }
        assert_eq!(Frame::from_raw(&[1, 2, 3]), Err(FrameError::Short));
    }

    #[test]
    fn a_check_that_matches_still_needs_a_consistent_length_and_kind() {
        let mut raw = [0u8; MAX_RAW];
        let n = sample().to_raw(&mut raw);
        let recheck = |r: &mut [u8], n: usize| {
            let c = crc32fast::hash(&r[..n - CHECK]);
            r[n - CHECK..n].copy_from_slice(&c.to_le_bytes());
        };
        let mut r = raw;
        r[9] = 10;
        recheck(&mut r, n);
        assert_eq!(Frame::from_raw(&r[..n]), Err(FrameError::Length));
        let mut r = raw;
        r[0] = 9;
        recheck(&mut r, n);
        assert_eq!(Frame::from_raw(&r[..n]), Err(FrameError::Kind(9)));
    }

    #[test]
    fn duplicates_and_reordering_pass_the_deframer_unchanged() {
        // the deframer checks integrity only; which frame is stale is the endpoints' call
        // (seq and index), tested with the link
        let a = Frame::new(Kind::Ack, 5, 0, 3, &[]).unwrap();
        let b = Frame::new(Kind::Ack, 5, 1, 3, &[]).unwrap();
        let (wa, na) = wire(&a);
        let (wb, nb) = wire(&b);
        let mut s = [0u8; 4 * MAX_WIRE];
        let mut k = 0;
        for (w, n) in [(&wb, nb), (&wa, na), (&wa, na)] {
            s[k..k + n].copy_from_slice(&w[..n]);
            k += n;
        }
        let (got, m) = deframe(&s[..k]);
        assert_eq!(m, 3);
        assert_eq!(got[..3], [Some(Ok(b)), Some(Ok(a)), Some(Ok(a))]);
    }

    #[test]
    fn an_overlong_run_is_one_error_and_the_stream_resynchronises() {
        let mut d = Deframer::new();
        let mut errors = 0;
        for _ in 0..10 * MAX_WIRE {
            if let Some(r) = d.push(0x55) {
                assert_eq!(r, Err(FrameError::Overrun));
                errors += 1;
            }
            assert!(d.buffered() < MAX_WIRE);
        }
        assert_eq!(errors, 1);
        assert_eq!(d.push(0), None, "the rest of the overrun frame is skipped");
        let (w, n) = wire(&sample());
        let got: [_; 1] = core::array::from_fn(|_| w[..n].iter().filter_map(|&b| d.push(b)).next());
        assert_eq!(got[0], Some(Ok(sample())));
    }

    #[test]
    fn messages_split_into_bounded_chunks() {
        assert_eq!(
            (
                chunks(0),
                chunks(1),
                chunks(255),
                chunks(256),
                chunks(70_000)
            ),
            (Some(1), Some(1), Some(1), Some(2), Some(275))
        );
        assert_eq!(chunks(255 * 65535), Some(65535));
        assert_eq!(chunks(255 * 65535 + 1), None);
        let msg: [u8; 600] = core::array::from_fn(|i| i as u8);
        assert_eq!(
            (
                chunk(&msg, 0).len(),
                chunk(&msg, 1).len(),
                chunk(&msg, 2).len(),
                chunk(&msg, 3).len()
            ),
            (255, 255, 90, 0)
        );
        assert_eq!(chunk(&msg, 2)[0], msg[510]);
    }

    #[test]
    fn hello_round_trips() {
        let h = Hello {
            version: VERSION,
            model_crc: 0xdead_beef,
            arena_bytes: 655_360,
            max_request: 393_505,
        };
        assert_eq!(Hello::from_bytes(&h.to_bytes()), Some(h));
        assert_eq!(Hello::from_bytes(&[0; 13]), None);
    }
}
