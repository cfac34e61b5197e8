//! The firmware boundary, host side: requests and replies as postcard messages split into
//! checked frames ([`firmware_proto::frame`]: header, at most 255 payload bytes, CRC-32,
//! COBS), over a byte [`Transport`], exactly as over a serial line. The simulator is the host;
//! the runtime runs behind a [`Firmware`] (observation in; selection, poses and arm commands
//! out), in process ([`Loopback`]) or on the emulated board ([`crate::firmware::qemu`]).
//!
//! [`Client`] is the host's end of the protocol (docs/firmware.md): stop-and-wait per chunk,
//! every frame answered by one frame, a frame that fails its check dropped and counted, an
//! answer to another frame (stale, duplicated, reordered) rejected by its `seq` and index, a
//! frame unanswered within its timeout sent again up to [`MAX_RETRIES`] times, and a
//! firmware reset (its `Hello`, or a `Nak` saying it holds nothing) answered by sending the
//! request again from its first chunk, up to [`MAX_RESETS`] times. Past those bounds the
//! request fails with a named [`LinkError`].
//!
//! [`Faulty`] injects link faults (bit flips, dropped bytes, lost, duplicated, truncated and
//! delayed frames, firmware resets) from a seed, for tests and `--link-faults`.

use crate::firmware::planner::{Move, Plan, PlanError, Planner, Target};
use crate::firmware::FirmwareError;
use crate::rng::Rng;
use crate::task::observation::Observation;
use firmware_proto::frame::{
    chunk, chunks, Deframer, Frame, Hello, Kind, NakCode, MAX_PAYLOAD, MAX_WIRE, VERSION,
};
use firmware_proto::link::{ReplyBuf, Server};
use firmware_proto::wire::{MAX_HOST_MSG, MAX_REPLY};
use rapier3d::math::Pose;
use serde::Serialize;
use std::collections::VecDeque;
use std::time::Duration;

pub use firmware_proto::wire::{ArmCommand, FirmwareMsg, HostMsg, WireObject};

/// Times one frame is sent again when its answer does not come in time.
pub const MAX_RETRIES: u32 = 16;
/// Firmware resets survived by one request before it fails.
pub const MAX_RESETS: u32 = 8;

/// One frame on the wire (COBS and its delimiter).
pub fn encode_frame(f: &Frame) -> Vec<u8> {
    let mut w = [0u8; MAX_WIRE];
    let n = f.encode(&mut w);
    w[..n].to_vec()
}

/// The firmware side: handles one decoded request, returns its replies.
pub trait Firmware {
    fn handle(&mut self, msg: HostMsg) -> Vec<FirmwareMsg>;
    /// What the firmware announces after boot (model CRC, arena).
    fn hello(&self) -> Hello {
        Hello {
            version: VERSION,
            model_crc: 0,
            arena_bytes: 0,
            max_request: MAX_HOST_MSG as u32,
        }
    }
}

/// Runs one reassembled request on `fw` and writes its replies (the firmware's application
/// layer over [`Server`]): a request that does not decode, or replies that do not fit, give
/// one `Error` reply.
pub fn run_request<F: Firmware + ?Sized>(
    fw: &mut F,
    seq: u32,
    request: &[u8],
    out: &mut ReplyBuf<'_>,
) {
    let replies = match postcard::from_bytes::<HostMsg>(request) {
        Ok(msg) => fw.handle(msg),
        Err(e) => vec![FirmwareMsg::Error {
            seq,
            message: format!("bad request: {e}"),
        }],
    };
    for r in &replies {
        if !out.push(r) {
            out.clear();
            out.push(&FirmwareMsg::Error {
                seq,
                message: format!("replies longer than the firmware's {MAX_REPLY}-byte buffer"),
            });
            return;
        }
    }
}

/// A byte channel with the firmware at its far end.
pub trait Transport {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError>;
    /// Bytes from the firmware, `None` when none came within `timeout`. An error
    /// (`LinkError::Transport`): the far end is gone (the emulator exited).
    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, LinkError>;
    /// Resets the firmware (fault injection); `false` where this transport cannot.
    fn reset_firmware(&mut self) -> bool {
        false
    }
    /// Faults injected since the last [`Transport::reseed`] (`None`: no injection).
    fn injected(&self) -> Option<Injected> {
        None
    }
    /// A new episode starts: fault injection restarts from `seed` (one stream per episode)
    /// with its counts zeroed, and bytes still in flight from the last episode are dropped
    /// where this transport can drop them, so that an episode's link record depends on its
    /// own seed alone, not on what ran before it on the same link (`eval --jobs`).
    fn reseed(&mut self, _seed: u64) {}
}

impl Transport for Box<dyn Transport> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        (**self).send(bytes)
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, LinkError> {
        (**self).recv(timeout)
    }
    fn reset_firmware(&mut self) -> bool {
        (**self).reset_firmware()
    }
    fn injected(&self) -> Option<Injected> {
        (**self).injected()
    }
    fn reseed(&mut self, seed: u64) {
        (**self).reseed(seed)
    }
}

/// The firmware in this process, behind the same frames and [`Server`] as the board's: bytes
/// in, bytes out. Every frame is answered at once, so a `recv` that finds nothing means the
/// answer will never come: the host's timeout.
pub struct Loopback<F: Firmware> {
    pub firmware: F,
    server: Server<Vec<u8>>,
    rx: Deframer,
    to_host: VecDeque<u8>,
    /// Frames the firmware dropped (failed check).
    pub frames_rejected: u64,
    pub bytes_sent: usize,
    pub bytes_received: usize,
}

impl<F: Firmware> Loopback<F> {
    /// A firmware just booted: its `Hello` is waiting for the host.
    pub fn new(firmware: F) -> Self {
        let mut l = Loopback {
            server: Server::new(
                vec![0; firmware.hello().max_request as usize],
                vec![0; MAX_REPLY],
            ),
            firmware,
            rx: Deframer::new(),
            to_host: VecDeque::new(),
            frames_rejected: 0,
            bytes_sent: 0,
            bytes_received: 0,
        };
        l.announce();
        l
    }

    fn announce(&mut self) {
        self.to_host.extend(encode_frame(&Server::<Vec<u8>>::hello(
            &self.firmware.hello(),
        )));
    }
}

impl<F: Firmware> Transport for Loopback<F> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.bytes_sent += bytes.len();
        for &b in bytes {
            match self.rx.push(b) {
                None => {}
                Some(Err(_)) => self.frames_rejected += 1,
                Some(Ok(f)) => {
                    let fw = &mut self.firmware;
                    if let Some(answer) = self
                        .server
                        .handle(&f, &mut |seq, req, out| run_request(fw, seq, req, out))
                    {
                        self.to_host.extend(encode_frame(&answer));
                    }
                }
            }
        }
        Ok(())
    }

    fn recv(&mut self, _timeout: Duration) -> Result<Option<Vec<u8>>, LinkError> {
        if self.to_host.is_empty() {
            return Ok(None);
        }
        self.bytes_received += self.to_host.len();
        Ok(Some(self.to_host.drain(..).collect()))
    }

    /// The firmware resets while it handles the last frame sent: the answer is lost with
    /// its state, and it announces itself again.
    fn reset_firmware(&mut self) -> bool {
        self.server.reset();
        self.rx = Deframer::new();
        self.to_host.clear();
        self.announce();
        true
    }

    /// Between episodes the wire goes quiet: answers the host has not read (duplicates, an
    /// announcement after a late reset) and a half-received frame are gone. The firmware
    /// keeps its state.
    fn reseed(&mut self, _seed: u64) {
        self.rx = Deframer::new();
        self.to_host.clear();
    }
}

/// Why a request failed. Each names the link fault that ended it.
#[derive(Clone, Debug, PartialEq)]
pub enum LinkError {
    /// A frame was sent `1 + MAX_RETRIES` times without a valid answer.
    Timeout { seq: u32, frame: String },
    /// The firmware reset more than [`MAX_RESETS`] times during one request.
    Resets { seq: u32, resets: u32 },
    /// The firmware refused the request (too large, inconsistent chunks).
    Refused { seq: u32, why: String },
    /// The firmware speaks another protocol version or runs another model.
    Firmware(String),
    /// Replies that passed their checks but do not decode (a firmware bug, not noise).
    Replies { seq: u32, why: String },
    /// The channel itself failed (the emulator exited).
    Transport(String),
}

impl std::fmt::Display for LinkError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            LinkError::Timeout { seq, frame } => write!(
                f,
                "timeout: no valid answer to {frame} of request {seq} after {MAX_RETRIES} retries"
            ),
            LinkError::Resets { seq, resets } => write!(
                f,
                "firmware reset {resets} times during request {seq} (at most {MAX_RESETS})"
            ),
            LinkError::Refused { seq, why } => {
                write!(f, "request {seq} refused by the firmware: {why}")
            }
            LinkError::Firmware(s) => write!(f, "firmware: {s}"),
            LinkError::Replies { seq, why } => write!(f, "replies to request {seq}: {why}"),
            LinkError::Transport(s) => write!(f, "transport: {s}"),
        }
    }
}

/// What the host's end counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LinkStats {
    pub frames_sent: u64,
    /// Frames dropped: failed check, or an answer to another frame (stale, duplicated,
    /// reordered).
    pub frames_rejected: u64,
    /// Frames sent again after a timeout.
    pub retries: u64,
    /// Firmware resets noticed (each restarts the request).
    pub resets: u64,
}

/// The answer to one frame.
enum Answer {
    Ack(Frame),
    Data(Frame),
    Nak(NakCode, u16),
    /// The firmware announced itself again: it reset.
    Reset,
}

/// The host's end of the protocol over a [`Transport`].
pub struct Client<T: Transport> {
    pub transport: T,
    rx: Deframer,
    pending: VecDeque<u8>,
    seq: u32,
    /// The firmware's announcement, once one arrived.
    pub hello: Option<Hello>,
    /// Whether an answer came since the last `Hello`: until one does, another `Hello` is a
    /// duplicate, not a new reset (the request restarts from its first chunk either way).
    answered: bool,
    /// The model CRC the firmware must announce (`None`: any).
    pub expect_model_crc: Option<u32>,
    /// How long a frame's answer may take, and the answer to a request's last chunk (which
    /// runs the request).
    pub frame_timeout: Duration,
    pub run_timeout: Duration,
    pub stats: LinkStats,
}

impl<T: Transport> Client<T> {
    pub fn new(transport: T) -> Self {
        Client {
            transport,
            rx: Deframer::new(),
            pending: VecDeque::new(),
            seq: 0,
            hello: None,
            answered: false,
            expect_model_crc: None,
            frame_timeout: Duration::from_secs(5),
            run_timeout: Duration::from_secs(600),
            stats: LinkStats::default(),
        }
    }

    /// A client over a firmware whose announcement `hello` was already read ([`await_hello`]).
    pub fn connected(transport: T, hello: Hello) -> Self {
        let mut c = Client::new(transport);
        c.hello = Some(hello);
        c
    }

    /// The seq the next request gets.
    pub fn next_seq(&self) -> u32 {
        self.seq.wrapping_add(1)
    }

    /// Starts episode `seed` on this link: the transport's faults restart from `seed` and
    /// bytes in flight are dropped ([`Transport::reseed`]), and requests are numbered from
    /// `seed << 8`. The episode's frames, faults and link record then depend on `seed`
    /// alone, not on the episodes this link carried before (the same bits at `eval --jobs
    /// 1` and `--jobs N`). Consecutive seeds give disjoint seq ranges of 256 requests, so
    /// the firmware never takes a new request for a finished one.
    pub fn begin_episode(&mut self, seed: u64) {
        self.transport.reseed(seed);
        self.pending.clear();
        self.rx = Deframer::new();
        // the boot announcement was read: a `Hello` from here on is a reset
        self.answered = self.hello.is_some();
        self.seq = (seed as u32) << 8;
    }

    fn check_hello(&mut self, f: &Frame) -> Result<bool, LinkError> {
        let Some(h) = Hello::from_bytes(f.payload()) else {
            self.stats.frames_rejected += 1;
            return Ok(false);
        };
        if h.version != VERSION {
            return Err(LinkError::Firmware(format!(
                "protocol version {}, the host speaks {VERSION}",
                h.version
            )));
        }
        if let Some(crc) = self.expect_model_crc.filter(|&c| c != h.model_crc) {
            return Err(LinkError::Firmware(format!(
                "runs a model with CRC-32 {:08x}, the host gave {crc:08x}",
                h.model_crc
            )));
        }
        let first = self.hello.is_none();
        self.hello = Some(h);
        if first || !self.answered {
            if !first {
                self.stats.frames_rejected += 1;
            }
            return Ok(false);
        }
        self.answered = false;
        Ok(true)
    }

    /// Sends `f` and waits for its answer; again after each timeout, up to [`MAX_RETRIES`]
    /// times, waiting `timeout`, then twice, four and eight times as long (the run timeout of
    /// a last chunk is not multiplied).
    fn exchange(
        &mut self,
        f: &Frame,
        timeout: Duration,
        what: impl Fn() -> String,
    ) -> Result<Answer, LinkError> {
        let wire = encode_frame(f);
        for attempt in 0..=MAX_RETRIES {
            if attempt > 0 {
                self.stats.retries += 1;
            }
            self.stats.frames_sent += 1;
            self.transport.send(&wire)?;
            // a frame's wait doubles with each of the first retries (up to 8 x): a firmware
            // that is rebooting, or a loaded host, gets seconds rather than a burst of
            // resends; the run of a request has its own long timeout, not multiplied
            let wait = if timeout < self.run_timeout {
                timeout.saturating_mul(1 << attempt.min(3))
            } else {
                timeout
            };
            let deadline = std::time::Instant::now() + wait;
            loop {
                while let Some(b) = self.pending.pop_front() {
                    let Some(r) = self.rx.push(b) else { continue };
                    let Ok(g) = r else {
                        self.stats.frames_rejected += 1;
                        continue;
                    };
                    if g.kind == Kind::Hello {
                        if self.check_hello(&g)? {
                            return Ok(Answer::Reset);
                        }
                        continue;
                    }
                    if g.seq != f.seq || g.index != f.index {
                        self.stats.frames_rejected += 1;
                        continue;
                    }
                    self.answered = true;
                    match (f.kind, g.kind) {
                        (Kind::Put, Kind::Ack) => return Ok(Answer::Ack(g)),
                        (Kind::Get, Kind::Data) => return Ok(Answer::Data(g)),
                        (_, Kind::Nak) if g.payload().len() == 3 => {
                            let p = g.payload();
                            if let Some(code) = NakCode::from_u8(p[0]) {
                                return Ok(Answer::Nak(code, u16::from_le_bytes([p[1], p[2]])));
                            }
                            self.stats.frames_rejected += 1;
                        }
                        _ => self.stats.frames_rejected += 1,
                    }
                }
                let left = deadline.saturating_duration_since(std::time::Instant::now());
                if left.is_zero() {
                    break;
                }
                match self.transport.recv(left)? {
                    Some(bytes) => self.pending.extend(bytes),
                    None => break,
                }
            }
        }
        Err(LinkError::Timeout {
            seq: f.seq,
            frame: what(),
        })
    }

    /// Sends one request and returns its replies (all carrying its `seq`).
    pub fn request(&mut self, msg: &HostMsg) -> Result<Vec<FirmwareMsg>, LinkError> {
        let seq = msg.seq();
        self.seq = seq;
        let bytes = postcard::to_allocvec(msg).map_err(|e| LinkError::Refused {
            seq,
            why: format!("cannot serialise: {e}"),
        })?;
        let n = chunks(bytes.len()).ok_or_else(|| LinkError::Refused {
            seq,
            why: format!("{} bytes is more than 65535 chunks", bytes.len()),
        })?;
        let mut resets = 0u32;
        let mut reset = |stats: &mut LinkStats| {
            resets += 1;
            stats.resets += 1;
            if resets > MAX_RESETS {
                Err(LinkError::Resets { seq, resets })
            } else {
                Ok(())
            }
        };
        'request: loop {
            // the request, chunk by chunk
            let mut i = 0u16;
            let mut reply_len = 0usize;
            while i < n {
                let f = Frame::new(Kind::Put, seq, i, n, chunk(&bytes, i)).ok_or_else(|| {
                    LinkError::Refused {
                        seq,
                        why: "chunk too long".into(),
                    }
                })?;
                let timeout = if i + 1 == n {
                    self.run_timeout
                } else {
                    self.frame_timeout
                };
                match self.exchange(&f, timeout, || format!("chunk {i} of {n}"))? {
                    Answer::Ack(_) if i + 1 < n => i += 1,
                    Answer::Ack(a) => match <[u8; 4]>::try_from(a.payload()) {
                        // the firmware's replies fit its MAX_REPLY-byte buffer: a longer
                        // length is a firmware bug, not a size to allocate
                        Ok(b) if u32::from_le_bytes(b) as usize > MAX_REPLY => {
                            return Err(LinkError::Replies {
                                seq,
                                why: format!(
                                    "the last chunk's Ack announces {} bytes of replies, more \
                                     than the firmware's {MAX_REPLY}-byte buffer",
                                    u32::from_le_bytes(b)
                                ),
                            })
                        }
                        Ok(b) => {
                            reply_len = u32::from_le_bytes(b) as usize;
                            i += 1;
                        }
                        // it passed its check, so the firmware sent it so: a bug, not noise
                        Err(_) => {
                            return Err(LinkError::Replies {
                                seq,
                                why: "the last chunk's Ack carries no reply length".into(),
                            })
                        }
                    },
                    Answer::Nak(NakCode::OutOfOrder, e) if e < i => {
                        // the firmware lost chunks: it reset
                        reset(&mut self.stats)?;
                        i = e;
                    }
                    Answer::Nak(code, e) => {
                        return Err(LinkError::Refused {
                            seq,
                            why: format!("{code:?} at chunk {i} of {n} (expected {e})"),
                        })
                    }
                    Answer::Reset => {
                        reset(&mut self.stats)?;
                        continue 'request;
                    }
                    Answer::Data(_) => {
                        return Err(LinkError::Replies {
                            seq,
                            why: "Data answering a Put".into(),
                        })
                    }
                }
            }
            // the replies, chunk by chunk
            let m = chunks(reply_len).unwrap_or(u16::MAX);
            let mut replies = vec![0u8; reply_len];
            let mut j = 0u16;
            while j < m {
                let f =
                    Frame::new(Kind::Get, seq, j, 0, &[]).ok_or_else(|| LinkError::Refused {
                        seq,
                        why: "empty frame".into(),
                    })?;
                match self.exchange(&f, self.frame_timeout, || format!("reply chunk {j} of {m}"))? {
                    Answer::Data(d) => {
                        let want = chunk(&replies, j).len();
                        if d.count != m || d.payload().len() != want {
                            // the check passed, so this is a firmware that holds other
                            // replies under this seq: stale state, start again
                            self.stats.frames_rejected += 1;
                            reset(&mut self.stats)?;
                            continue 'request;
                        }
                        let at = j as usize * MAX_PAYLOAD;
                        replies[at..at + want].copy_from_slice(d.payload());
                        j += 1;
                    }
                    Answer::Nak(NakCode::NoReply, _) | Answer::Reset => {
                        reset(&mut self.stats)?;
                        continue 'request;
                    }
                    Answer::Nak(code, e) => {
                        return Err(LinkError::Refused {
                            seq,
                            why: format!("{code:?} at reply chunk {j} of {m} (expected {e})"),
                        })
                    }
                    Answer::Ack(_) => {
                        return Err(LinkError::Replies {
                            seq,
                            why: "Ack answering a Get".into(),
                        })
                    }
                }
            }
            return decode_replies(seq, &replies);
        }
    }
}

/// The postcard messages of one reply stream, each carrying `seq`.
pub fn decode_replies(seq: u32, mut bytes: &[u8]) -> Result<Vec<FirmwareMsg>, LinkError> {
    let mut out = Vec::new();
    while !bytes.is_empty() {
        let (m, rest) =
            postcard::take_from_bytes::<FirmwareMsg>(bytes).map_err(|e| LinkError::Replies {
                seq,
                why: e.to_string(),
            })?;
        if m.seq() != seq {
            return Err(LinkError::Replies {
                seq,
                why: format!("a reply to request {}", m.seq()),
            });
        }
        out.push(m);
        bytes = rest;
    }
    Ok(out)
}

/// Waits up to `timeout` for the firmware's boot announcement on `t`, with no faults in
/// between (a host connects before it plans), and checks its protocol version and, where
/// given, its model CRC.
pub fn await_hello<T: Transport>(
    t: &mut T,
    timeout: Duration,
    expect_model_crc: Option<u32>,
) -> Result<Hello, LinkError> {
    let deadline = std::time::Instant::now() + timeout;
    let mut rx = Deframer::new();
    loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        let bytes = match t.recv(left)? {
            Some(b) => b,
            None => {
                return Err(LinkError::Firmware(format!(
                    "no announcement (Hello) within {timeout:?}"
                )))
            }
        };
        for b in bytes {
            let Some(Ok(f)) = rx.push(b) else { continue };
            let Some(h) = (f.kind == Kind::Hello)
                .then(|| Hello::from_bytes(f.payload()))
                .flatten()
            else {
                continue;
            };
            if h.version != VERSION {
                return Err(LinkError::Firmware(format!(
                    "protocol version {}, the host speaks {VERSION}",
                    h.version
                )));
            }
            if let Some(crc) = expect_model_crc.filter(|&c| c != h.model_crc) {
                return Err(LinkError::Firmware(format!(
                    "runs a model with CRC-32 {:08x}, the host gave {crc:08x}",
                    h.model_crc
                )));
            }
            return Ok(h);
        }
    }
}

/// Fault rates: per byte (`flip`, `drop`), per frame (`lose`, `dup`, `trunc`, `delay`), per
/// request (`reset`). `delay`: the frame arrives after the next frame in its direction.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FaultSpec {
    pub flip: f64,
    pub drop: f64,
    pub lose: f64,
    pub dup: f64,
    pub trunc: f64,
    pub delay: f64,
    pub reset: f64,
}

impl FaultSpec {
    /// Parses `flip=1e-4,drop=1e-4,lose=1e-3,...` (any subset; rates in 0..=1).
    pub fn parse(s: &str) -> Result<FaultSpec, FirmwareError> {
        let mut f = FaultSpec::default();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (k, v) = part.split_once('=').ok_or_else(|| {
                FirmwareError::Faults(format!("link fault `{part}`: expected NAME=RATE"))
            })?;
            let v: f64 = v
                .trim()
                .parse()
                .map_err(|e| FirmwareError::Faults(format!("link fault `{part}`: {e}")))?;
            if !(0.0..=1.0).contains(&v) {
                return Err(FirmwareError::Faults(format!(
                    "link fault `{part}`: a rate is between 0 and 1"
                )));
            }
            let slot = match k.trim() {
                "flip" => &mut f.flip,
                "drop" => &mut f.drop,
                "lose" => &mut f.lose,
                "dup" => &mut f.dup,
                "trunc" => &mut f.trunc,
                "delay" => &mut f.delay,
                "reset" => &mut f.reset,
                other => {
                    return Err(FirmwareError::Faults(format!(
                        "link fault `{other}`: one of flip, drop, lose, dup, trunc, delay, reset"
                    )))
                }
            };
            *slot = v;
        }
        Ok(f)
    }
}

/// Faults injected, by kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Injected {
    pub flip: u64,
    pub drop: u64,
    pub lose: u64,
    pub dup: u64,
    pub trunc: u64,
    pub delay: u64,
    pub reset: u64,
}

impl Injected {
    pub fn total(&self) -> u64 {
        self.flip + self.drop + self.lose + self.dup + self.trunc + self.delay + self.reset
    }
}

/// One direction of a faulty wire.
#[derive(Default)]
struct Direction {
    /// Bytes of a frame not yet closed by its delimiter.
    partial: Vec<u8>,
    held: Option<Vec<u8>>,
}

/// A [`Transport`] with faults injected in both directions, deterministic given the seed.
pub struct Faulty<T: Transport> {
    pub inner: T,
    spec: FaultSpec,
    seed: u64,
    rng: Rng,
    injected: Injected,
    out: Direction,
    inn: Direction,
    /// Requests already seen (their first chunk), and the host frames left before a reset.
    last_request: Option<u32>,
    reset_in: Option<usize>,
}

impl<T: Transport> Faulty<T> {
    pub fn new(inner: T, spec: FaultSpec, seed: u64) -> Self {
        Faulty {
            inner,
            spec,
            seed,
            rng: Rng::derive(seed, 0x11f7),
            injected: Injected::default(),
            out: Direction::default(),
            inn: Direction::default(),
            last_request: None,
            reset_in: None,
        }
    }

    /// Passes the complete frames of `bytes` through the faults; keeps an unfinished tail.
    fn pass(
        spec: &FaultSpec,
        rng: &mut Rng,
        injected: &mut Injected,
        dir: &mut Direction,
        bytes: &[u8],
    ) -> (Vec<u8>, Vec<Vec<u8>>) {
        let mut out = Vec::new();
        let mut frames = Vec::new();
        for &b in bytes {
            dir.partial.push(b);
            if b != 0 {
                continue;
            }
            let mut f = std::mem::take(&mut dir.partial);
            frames.push(f.clone());
            if rng.chance(spec.lose) {
                injected.lose += 1;
                continue;
            }
            if f.len() > 1 && rng.chance(spec.trunc) {
                injected.trunc += 1;
                let keep = rng.below(f.len() - 1);
                f.truncate(keep);
                f.push(0);
            }
            let body = f.len() - 1;
            let mut g = Vec::with_capacity(f.len());
            for &c in &f[..body] {
                if rng.chance(spec.drop) {
                    injected.drop += 1;
                } else if rng.chance(spec.flip) {
                    injected.flip += 1;
                    g.push(c ^ (1 << rng.below(8)));
                } else {
                    g.push(c);
                }
            }
            g.push(0);
            let copies = if rng.chance(spec.dup) {
                injected.dup += 1;
                2
            } else {
                1
            };
            if dir.held.is_none() && rng.chance(spec.delay) {
                injected.delay += 1;
                dir.held = Some(g.repeat(copies));
                continue;
            }
            for _ in 0..copies {
                out.extend_from_slice(&g);
            }
            if let Some(h) = dir.held.take() {
                out.extend(h);
            }
        }
        (out, frames)
    }
}

impl<T: Transport> Transport for Faulty<T> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        let (out, frames) = Self::pass(
            &self.spec,
            &mut self.rng,
            &mut self.injected,
            &mut self.out,
            bytes,
        );
        // a reset is drawn once per request, at its first chunk, and strikes while the
        // firmware handles one of the request's chunks or its first reply chunks
        for f in &frames {
            let mut d = Deframer::new();
            let Some(Ok(h)) = f.iter().find_map(|&b| d.push(b)) else {
                continue;
            };
            if h.kind == Kind::Put && h.index == 0 && self.last_request != Some(h.seq) {
                self.last_request = Some(h.seq);
                self.reset_in = None;
                if self.spec.reset > 0.0 && self.rng.chance(self.spec.reset) {
                    self.reset_in = Some(self.rng.below(h.count as usize + 2));
                }
            }
        }
        self.inner.send(&out)?;
        match self.reset_in {
            Some(0) => {
                self.reset_in = None;
                if self.inner.reset_firmware() {
                    self.injected.reset += 1;
                }
            }
            Some(k) => self.reset_in = Some(k - 1),
            None => {}
        }
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, LinkError> {
        match self.inner.recv(timeout)? {
            None => Ok(None),
            Some(bytes) => {
                let (out, _) = Self::pass(
                    &self.spec,
                    &mut self.rng,
                    &mut self.injected,
                    &mut self.inn,
                    &bytes,
                );
                Ok(Some(out))
            }
        }
    }

    fn reset_firmware(&mut self) -> bool {
        self.inner.reset_firmware()
    }

    fn injected(&self) -> Option<Injected> {
        Some(self.injected)
    }

    fn reseed(&mut self, seed: u64) {
        self.inner.reseed(seed);
        self.rng = Rng::derive(self.seed, seed);
        self.injected = Injected::default();
        self.out = Direction::default();
        self.inn = Direction::default();
        self.last_request = None;
        self.reset_in = None;
    }
}

/// Structure pose and per-object poses as the firmware reported them.
pub type PosesReport = ([f32; 12], Vec<(u16, [f32; 12])>);

/// The link's record of one planner call.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LinkRecord {
    pub injected: Injected,
    pub frames_rejected: u64,
    pub retries: u64,
    pub resets: u64,
}

/// A planner that sends the observation to a firmware and turns its replies into a plan.
pub struct LinkPlanner<T: Transport> {
    pub client: Client<T>,
    /// The last selection and poses reported (for logging).
    pub last_selection: Vec<(u16, f32)>,
    pub last_poses: Option<PosesReport>,
    /// The last critic scores reported (best-of-B planning): chosen sample, every score.
    pub last_scores: Option<(u32, Vec<[f32; 5]>)>,
    /// The link's counts over the last call.
    pub last_link: LinkRecord,
    /// The last plan's state for a closed-loop replan.
    closed_loop: Option<ClosedLoop>,
}

impl<F: Firmware> LinkPlanner<Loopback<F>> {
    /// The firmware in this process.
    pub fn new(firmware: F) -> Self {
        LinkPlanner::over(Loopback::new(firmware))
    }
}

impl<T: Transport> LinkPlanner<T> {
    pub fn over(transport: T) -> Self {
        Self::with_client(Client::new(transport))
    }

    pub fn with_client(client: Client<T>) -> Self {
        LinkPlanner {
            client,
            last_selection: Vec::new(),
            last_poses: None,
            last_scores: None,
            last_link: LinkRecord::default(),
            closed_loop: None,
        }
    }
}

impl<T: Transport> Planner for LinkPlanner<T> {
    fn name(&self) -> &str {
        "model"
    }

    fn last_scores(&self) -> Option<(u32, Vec<[f32; 5]>)> {
        self.last_scores.clone()
    }

    fn link_record(&self) -> Option<LinkRecord> {
        Some(self.last_link)
    }

    fn plan(&mut self, obs: &Observation) -> Result<Plan, PlanError> {
        self.last_scores = None;
        self.closed_loop = None;
        let seq = self.client.next_seq();
        let objects = wire_objects(obs.clouds.iter().enumerate());
        let plan = self.exchange(
            seq,
            &HostMsg::Observe {
                seq,
                structure: obs.structure_tokens,
                selection: obs.selection_tokens,
                objects,
            },
        )?;
        // what a closed-loop replan needs: the frame, the decoding order, each query object's
        // cloud and centroid at this observation
        if let Some((frame, poses)) = &self.last_poses {
            let centroids = plan
                .moves
                .iter()
                .filter_map(|m| match m.target {
                    Target::Motion { from, .. } => Some((m.object, from)),
                    Target::Pose { .. } => None,
                })
                .collect();
            self.closed_loop = Some(ClosedLoop {
                frame: *frame,
                query: poses.iter().map(|(id, _)| *id as usize).collect(),
                centroids,
                clouds: obs.clouds.clone(),
                // the pose network's sentence as the firmware's pipeline takes it: the
                // selection sentence's first 5 tokens
                structure: core::array::from_fn(|i| obs.selection_tokens[i]),
            });
        }
        Ok(plan)
    }

    fn replan(
        &mut self,
        obs: &Observation,
        placed: &[(usize, Pose)],
    ) -> Option<Result<Plan, PlanError>> {
        // taken for the call and put back: the plan's state serves every replan of it
        let cl = self.closed_loop.take()?;
        let r = self.replan_with(&cl, obs, placed);
        self.closed_loop = Some(cl);
        Some(r)
    }
}

impl<T: Transport> LinkPlanner<T> {
    /// Sends `msg` (request `seq`), records the link's counts, and turns the replies into a
    /// plan (the selection, poses and scores reported are kept in `last_*`).
    fn exchange(&mut self, seq: u32, msg: &HostMsg) -> Result<Plan, PlanError> {
        let before = self.client.stats;
        let replies = self.client.request(msg);
        let s = self.client.stats;
        self.last_link = LinkRecord {
            injected: self.client.transport.injected().unwrap_or_default(),
            frames_rejected: s.frames_rejected - before.frames_rejected,
            retries: s.retries - before.retries,
            resets: s.resets - before.resets,
        };
        let replies = replies.map_err(|e| PlanError::Link(e.to_string()))?;
        let mut plan = Plan {
            selection: Vec::new(),
            moves: Vec::new(),
        };
        for m in replies {
            match m {
                FirmwareMsg::Selection { ids, logits, .. } => {
                    self.last_selection = ids.iter().copied().zip(logits.iter().copied()).collect();
                    plan.selection = ids
                        .iter()
                        .zip(&logits)
                        .filter(|(_, &l)| l > 0.0)
                        .map(|(&i, _)| i as usize)
                        .collect();
                }
                FirmwareMsg::Poses {
                    structure, objects, ..
                } => self.last_poses = Some((structure, objects)),
                FirmwareMsg::Scores { best, scores, .. } => self.last_scores = Some((best, scores)),
                FirmwareMsg::Arm {
                    command:
                        ArmCommand::PickPlace {
                            object,
                            x,
                            y,
                            z,
                            yaw,
                        },
                    ..
                } => plan.moves.push(Move {
                    object: object as usize,
                    target: Target::Pose { x, y, z, yaw },
                }),
                FirmwareMsg::Arm {
                    command:
                        ArmCommand::MoveBy {
                            object,
                            from,
                            to,
                            yaw,
                        },
                    ..
                } => plan.moves.push(Move {
                    object: object as usize,
                    target: Target::Motion { from, to, yaw },
                }),
                FirmwareMsg::Arm {
                    command: ArmCommand::Home,
                    ..
                }
                | FirmwareMsg::Pong { .. } => {}
                FirmwareMsg::Done { .. } => return Ok(plan),
                FirmwareMsg::Error { message, .. } => return Err(PlanError::Firmware(message)),
            }
        }
        Err(PlanError::Link(format!(
            "replies to request {seq} end without Done"
        )))
    }

    /// The closed-loop request: the query objects in the plan's decoding order, their clouds
    /// from the plan's observation (the motions stay relative to it); every other object as
    /// observed now. The history is the longest prefix of the decoding order whose objects
    /// are all placed (the decoder was trained on its own order, so an object placed ahead of
    /// its turn joins the history when the objects before it are placed). Each placed object's
    /// pose in the structure frame comes from its motion `M`: `R_k = R_s^T R_M`,
    /// `t_k = R_s^T (M c_k - t_s)`, so that `T_s (R_k (p - c_k) + t_k) = M p`.
    fn replan_with(
        &mut self,
        cl: &ClosedLoop,
        obs: &Observation,
        placed: &[(usize, Pose)],
    ) -> Result<Plan, PlanError> {
        if placed.iter().any(|(i, _)| !cl.query.contains(i)) {
            return Err(PlanError::Unsupported(
                "a placed object is not a query object of the plan".into(),
            ));
        }
        let motion = |i: usize| placed.iter().find(|(j, _)| *j == i).map(|(_, m)| *m);
        let query = cl.query.clone();
        let poses = query
            .iter()
            .map_while(|&i| motion(i).map(|m| (i, m)))
            .map(|(i, m)| {
                let c = cl
                    .centroids
                    .iter()
                    .find(|(j, _)| *j == i)
                    .map(|(_, c)| *c)
                    .ok_or_else(|| PlanError::Unsupported(format!("no centroid of object {i}")))?;
                Ok(pose_in_frame(&cl.frame, &m, c))
            })
            .collect::<Result<Vec<_>, PlanError>>()?;
        let clouds = obs.clouds.iter().enumerate().map(|(i, c)| {
            if query.contains(&i) {
                (i, cl.clouds.get(i).unwrap_or(c))
            } else {
                (i, c)
            }
        });
        let seq = self.client.next_seq();
        let msg = HostMsg::Replan {
            seq,
            structure: cl.structure,
            frame: cl.frame,
            query: query.iter().map(|&i| i as u16).collect(),
            placed: poses,
            objects: wire_objects(clouds),
        };
        let mut plan = self.exchange(seq, &msg)?;
        plan.selection = query;
        Ok(plan)
    }
}

/// The clouds sent to the firmware, each named by its index (empty ones left out).
fn wire_objects<'c>(
    clouds: impl Iterator<Item = (usize, &'c crate::sim::camera::ObjectCloud)>,
) -> Vec<WireObject> {
    clouds
        .filter(|(_, c)| !c.xyz.is_empty())
        .map(|(i, c)| WireObject {
            id: i as u16,
            xyz: c.xyz.clone(),
            rgb: c.rgb.clone(),
        })
        .collect()
}

/// An object's contract §5 pose in the structure frame `frame` after the rigid motion `m` of
/// its points, its centroid `c` at the plan's observation.
pub fn pose_in_frame(frame: &[f32; 12], m: &Pose, c: [f32; 3]) -> [f32; 12] {
    let rs = [
        [frame[3], frame[4], frame[5]],
        [frame[6], frame[7], frame[8]],
        [frame[9], frame[10], frame[11]],
    ];
    let rm = rapier3d::glamx::Mat3::from_quat(m.rotation);
    // row-major R_M
    let rm = [
        [rm.x_axis.x, rm.y_axis.x, rm.z_axis.x],
        [rm.x_axis.y, rm.y_axis.y, rm.z_axis.y],
        [rm.x_axis.z, rm.y_axis.z, rm.z_axis.z],
    ];
    let mc = *m * rapier3d::math::Vector::new(c[0], c[1], c[2]);
    let d = [mc.x - frame[0], mc.y - frame[1], mc.z - frame[2]];
    let mut out = [0.0f32; 12];
    for r in 0..3 {
        // (R_s^T d)_r = sum_j R_s[j][r] d_j
        out[r] = (0..3).map(|j| rs[j][r] * d[j]).sum();
        for col in 0..3 {
            out[3 + 3 * r + col] = (0..3).map(|j| rs[j][r] * rm[j][col]).sum();
        }
    }
    out
}

/// What a closed-loop replan needs from the plan it continues.
#[derive(Clone, Debug)]
struct ClosedLoop {
    frame: [f32; 12],
    /// Query objects in decoding order.
    query: Vec<usize>,
    /// Each query object's observed centroid (its move's `from`).
    centroids: Vec<(usize, [f32; 3])>,
    /// The plan's observation.
    clouds: Vec<crate::sim::camera::ObjectCloud>,
    structure: [u32; 5],
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::camera::ObjectCloud;

    /// `pose_in_frame` inverts the contract's motion: with the pose it gives, every point
    /// moves as the rigid motion does.
    #[test]
    fn a_placed_pose_in_the_frame_reproduces_the_motion() {
        use rapier3d::math::{Rotation, Vector};
        let rs = rapier3d::glamx::Mat3::from_quat(Rotation::from_rotation_z(0.7));
        let frame = [
            0.4,
            -0.1,
            0.02,
            rs.x_axis.x,
            rs.y_axis.x,
            rs.z_axis.x,
            rs.x_axis.y,
            rs.y_axis.y,
            rs.z_axis.y,
            rs.x_axis.z,
            rs.y_axis.z,
            rs.z_axis.z,
        ];
        let m = Pose::from_parts(
            Vector::new(0.1, 0.25, 0.03),
            Rotation::from_rotation_z(-1.1) * Rotation::from_rotation_x(0.2),
        );
        let c = [0.3, 0.05, 0.04];
        let k = pose_in_frame(&frame, &m, c);
        let r = |a: &[f32], v: [f32; 3]| -> [f32; 3] {
            core::array::from_fn(|i| (0..3).map(|j| a[3 + 3 * i + j] * v[j]).sum())
        };
        for p in [[0.3f32, 0.05, 0.04], [0.35, 0.0, 0.02], [-0.2, 0.4, 0.1]] {
            // T_s (R_k (p - c) + t_k)
            let local = r(&k, [p[0] - c[0], p[1] - c[1], p[2] - c[2]]);
            let inner = [local[0] + k[0], local[1] + k[1], local[2] + k[2]];
            let world = r(&frame, inner);
            let want = m * Vector::new(p[0], p[1], p[2]);
            let got = [
                world[0] + frame[0],
                world[1] + frame[1],
                world[2] + frame[2],
            ];
            for (g, w) in got.iter().zip([want.x, want.y, want.z]) {
                assert!((g - w).abs() < 1e-5, "{got:?} vs {want:?}");
            }
        }
    }

    /// A stand-in firmware: selects objects whose mean color is red-dominant and asks to put
    /// them in a row, through poses and arm commands; counts the requests it runs.
    #[derive(Default)]
    struct RedRow {
        runs: usize,
    }
    impl Firmware for RedRow {
        fn handle(&mut self, msg: HostMsg) -> Vec<FirmwareMsg> {
            self.runs += 1;
            match msg {
                HostMsg::Ping { seq } => vec![FirmwareMsg::Pong { seq }],
                HostMsg::Replan { seq, .. } => vec![FirmwareMsg::Error {
                    seq,
                    message: "no closed loop".into(),
                }],
                HostMsg::Observe {
                    seq,
                    objects,
                    structure,
                    ..
                } => {
                    assert_eq!(structure[0], 7);
                    let logits: Vec<f32> = objects
                        .iter()
                        .map(|o| {
                            o.rgb.iter().map(|c| c[0] - c[1]).sum::<f32>() / o.rgb.len() as f32
                        })
                        .collect();
                    let ids: Vec<u16> = objects.iter().map(|o| o.id).collect();
                    let mut out = vec![FirmwareMsg::Selection {
                        seq,
                        ids: ids.clone(),
                        logits: logits.clone(),
                    }];
                    let mut ident = [0f32; 12];
                    ident[3] = 1.0;
                    ident[7] = 1.0;
                    ident[11] = 1.0;
                    out.push(FirmwareMsg::Poses {
                        seq,
                        structure: ident,
                        objects: ids.iter().map(|&i| (i, ident)).collect(),
                    });
                    for (k, (&i, &l)) in ids.iter().zip(&logits).enumerate() {
                        if l > 0.0 {
                            out.push(FirmwareMsg::Arm {
                                seq,
                                command: ArmCommand::PickPlace {
                                    object: i,
                                    x: 0.5,
                                    y: 0.1 * k as f32,
                                    z: 0.0,
                                    yaw: 0.0,
                                },
                            });
                        }
                    }
                    out.push(FirmwareMsg::Done { seq });
                    out
                }
            }
        }
    }

    fn obs() -> Observation {
        let cloud = |r: f32, g: f32| ObjectCloud {
            xyz: (0..1024).map(|i| [0.5, i as f32 * 1e-4, 0.01]).collect(),
            rgb: vec![[r, g, 0.1]; 1024],
            observed: 100,
        };
        Observation {
            clouds: vec![
                cloud(0.9, 0.1),
                cloud(0.1, 0.9),
                ObjectCloud::default(),
                cloud(0.8, 0.2),
            ],
            structure_tokens: [7, 0, 0, 0, 0],
            selection_tokens: [0; 9],
            text: String::new(),
        }
    }

    #[test]
    fn a_plan_comes_back_through_the_chunked_link() {
        let mut p = LinkPlanner::new(RedRow::default());
        let plan = p.plan(&obs()).unwrap();
        assert_eq!(plan.selection, vec![0, 3]);
        assert_eq!(plan.moves.len(), 2);
        assert_eq!(plan.moves[1].object, 3);
        assert_eq!(
            plan.moves[1].target,
            Target::Pose {
                x: 0.5,
                y: 0.2,
                z: 0.0,
                yaw: 0.0
            }
        );
        assert_eq!(p.last_selection.len(), 3, "the unseen object is not sent");
        // 3 clouds x 1024 x 6 floats went over the wire, in frames of at most 255 payload bytes
        let t = &p.client.transport;
        assert!(t.bytes_sent > 3 * 1024 * 6 * 4);
        assert!(p.client.stats.frames_sent as usize >= 3 * 1024 * 6 * 4 / MAX_PAYLOAD);
        assert_eq!(
            p.client.hello.map(|h| h.version),
            Some(VERSION),
            "the boot announcement was read"
        );
        assert_eq!(p.last_link, LinkRecord::default());
        // a second exchange works on the same link
        assert_eq!(p.plan(&obs()).unwrap(), plan);
        assert_eq!(p.client.transport.firmware.runs, 2);
    }

    #[test]
    fn under_faults_every_plan_is_the_fault_free_one_or_a_named_link_error() {
        let want = LinkPlanner::new(RedRow::default()).plan(&obs()).unwrap();
        let spec = FaultSpec {
            flip: 1e-3,
            drop: 1e-3,
            lose: 0.01,
            dup: 0.01,
            trunc: 0.01,
            delay: 0.01,
            reset: 0.3,
        };
        let mut p = LinkPlanner::over(Faulty::new(Loopback::new(RedRow::default()), spec, 7));
        let (mut ok, mut injected) = (0, Injected::default());
        for episode in 0..12 {
            p.client.begin_episode(episode);
            match p.plan(&obs()) {
                Ok(plan) => {
                    assert_eq!(plan, want, "episode {episode}");
                    ok += 1;
                }
                Err(e) => assert!(matches!(e, PlanError::Link(_)), "{e}"),
            }
            let i = p.last_link.injected;
            for (a, b) in [
                (&mut injected.flip, i.flip),
                (&mut injected.reset, i.reset),
                (&mut injected.delay, i.delay),
                (&mut injected.trunc, i.trunc),
            ] {
                *a += b;
            }
        }
        eprintln!(
            "{ok} of 12 completed; injected {injected:?}; host {:?}",
            p.client.stats
        );
        assert!(ok >= 10, "{ok} of 12 completed");
        assert!(
            injected.flip > 50 && injected.reset > 0 && injected.delay > 0 && injected.trunc > 0,
            "{injected:?}"
        );
        assert!(
            p.client.stats.resets > 0
                && p.client.stats.retries > 0
                && p.client.stats.frames_rejected > 0,
            "{:?}",
            p.client.stats
        );
    }

    #[test]
    fn each_fault_alone_is_survived() {
        let want = LinkPlanner::new(RedRow::default()).plan(&obs()).unwrap();
        let one = |f: fn(&mut FaultSpec)| {
            let mut spec = FaultSpec::default();
            f(&mut spec);
            spec
        };
        let specs = [
            one(|s| s.flip = 2e-3),
            one(|s| s.drop = 2e-3),
            one(|s| s.lose = 0.05),
            one(|s| s.dup = 0.2),
            one(|s| s.trunc = 0.05),
            one(|s| s.delay = 0.2),
            one(|s| s.reset = 1.0),
        ];
        for spec in specs {
            let mut p = LinkPlanner::over(Faulty::new(Loopback::new(RedRow::default()), spec, 5));
            for episode in 0..3 {
                p.client.begin_episode(episode);
                assert_eq!(p.plan(&obs()).unwrap(), want, "{spec:?}");
                assert!(p.last_link.injected.total() > 0, "{spec:?}");
            }
            if spec.reset > 0.0 {
                assert!(p.client.stats.resets >= 3, "{:?}", p.client.stats);
                // a request that reset after it ran is run again (the firmware forgot it),
                // but never twice within one boot
                assert!(
                    p.client.transport.inner.firmware.runs
                        <= 3 + p.last_link.injected.reset as usize * 3
                );
            } else {
                assert_eq!(
                    p.client.transport.inner.firmware.runs, 3,
                    "{spec:?}: each request ran once"
                );
            }
        }
    }

    #[test]
    fn a_dead_link_is_a_named_timeout_and_no_plan() {
        struct Silent;
        impl Transport for Silent {
            fn send(&mut self, _: &[u8]) -> Result<(), LinkError> {
                Ok(())
            }
            fn recv(&mut self, _: Duration) -> Result<Option<Vec<u8>>, LinkError> {
                Ok(None)
            }
        }
        let mut p = LinkPlanner::over(Silent);
        let e = p.plan(&obs()).unwrap_err().to_string();
        assert!(e.contains("timeout") && e.contains("chunk 0 of"), "{e}");
        assert_eq!(p.client.stats.retries, MAX_RETRIES as u64);
    }

    /// Found by the fuzzer's `link` target (host end): an `Ack` that passes its check but
    /// announces up to 4 GiB of replies made the host allocate that much; now a named error.
    #[test]
    fn an_announced_reply_longer_than_the_firmware_buffer_is_refused() {
        struct Liar(Vec<u8>);
        impl Transport for Liar {
            fn send(&mut self, _: &[u8]) -> Result<(), LinkError> {
                Ok(())
            }
            fn recv(&mut self, _: Duration) -> Result<Option<Vec<u8>>, LinkError> {
                Ok(Some(std::mem::take(&mut self.0)).filter(|b| !b.is_empty()))
            }
        }
        let hello = Hello {
            version: VERSION,
            model_crc: 0,
            arena_bytes: 0,
            max_request: MAX_HOST_MSG as u32,
        };
        for len in [MAX_REPLY as u32 + 1, u32::MAX] {
            let ack = Frame::new(Kind::Ack, 9, 0, 1, &len.to_le_bytes()).unwrap();
            let mut c = Client::connected(Liar(encode_frame(&ack)), hello);
            // before, the host allocated `len` bytes and then timed out asking for them
            let e = c.request(&HostMsg::Ping { seq: 9 }).unwrap_err();
            assert!(
                matches!(&e, LinkError::Replies { seq: 9, why } if why.contains("buffer")),
                "{len}: {e}"
            );
        }
    }

    #[test]
    fn stale_duplicated_and_reordered_answers_are_rejected() {
        // every firmware frame twice, and each held back behind the next
        let spec = FaultSpec {
            dup: 1.0,
            delay: 0.5,
            ..FaultSpec::default()
        };
        let want = LinkPlanner::new(RedRow::default()).plan(&obs()).unwrap();
        let mut p = LinkPlanner::over(Faulty::new(Loopback::new(RedRow::default()), spec, 3));
        assert_eq!(p.plan(&obs()).unwrap(), want);
        assert!(p.last_link.frames_rejected > 100, "{:?}", p.last_link);
        assert_eq!(
            p.client.transport.inner.firmware.runs, 1,
            "duplicated last chunks ran nothing twice"
        );
    }

    #[test]
    fn fault_specs_parse_and_name_their_errors() {
        let f = FaultSpec::parse(
            "flip=1e-4,drop=1e-4,lose=1e-3,dup=1e-3,trunc=1e-3,delay=0.01,reset=0.05",
        )
        .unwrap();
        assert_eq!(
            f,
            FaultSpec {
                flip: 1e-4,
                drop: 1e-4,
                lose: 1e-3,
                dup: 1e-3,
                trunc: 1e-3,
                delay: 0.01,
                reset: 0.05
            }
        );
        assert!(FaultSpec::parse("flop=1")
            .unwrap_err()
            .to_string()
            .contains("one of flip"));
        assert!(FaultSpec::parse("flip=2")
            .unwrap_err()
            .to_string()
            .contains("between 0 and 1"));
        assert!(FaultSpec::parse("flip").is_err());
    }
}
