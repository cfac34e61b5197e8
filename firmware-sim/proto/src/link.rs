//! The firmware's end of the link: requests reassembled from `Put` chunks into a fixed
//! buffer, executed once per `seq`, and their replies kept for `Get`. Every host frame is
//! answered by exactly one frame, so the firmware never waits on the host: timeouts and
//! retries are the host's ([`crate::frame`] has the frame layout; docs/firmware.md the
//! protocol).
//!
//! - `Put(seq, i, n)`: chunk `i` of `n` of request `seq`. Chunk 0 starts the request; chunk
//!   `i` is stored only when `i` is the next expected, an earlier one is acknowledged again
//!   (a retry whose `Ack` was lost), a later one is refused (`Nak OutOfOrder` with the chunk
//!   expected, 0 when the firmware holds nothing of `seq`). After the last chunk the request
//!   runs and its replies are stored; the `Ack` of the last chunk carries their length.
//! - A `Put` of the request whose replies are stored is acknowledged and runs nothing: a
//!   repeated `seq` never runs twice.
//! - `Get(seq, j)`: chunk `j` of the stored replies to `seq` as `Data`, or `Nak NoReply`.

use crate::frame::{chunk, chunks, Frame, Hello, Kind, NakCode, MAX_PAYLOAD};

/// Replies written into a fixed buffer (postcard messages back to back).
pub struct ReplyBuf<'a> {
    buf: &'a mut [u8],
    len: usize,
    overflow: bool,
}

impl<'a> ReplyBuf<'a> {
    pub fn new(buf: &'a mut [u8]) -> Self {
        ReplyBuf {
            buf,
            len: 0,
            overflow: false,
        }
    }

    /// Appends one message; `false` (and nothing written) if it does not fit.
    pub fn push<T: serde::Serialize>(&mut self, msg: &T) -> bool {
        match postcard::to_slice(msg, &mut self.buf[self.len..]) {
            Ok(b) => {
                self.len += b.len();
                true
            }
            Err(_) => {
                self.overflow = true;
                false
            }
        }
    }

    /// Whether a push failed since the last [`ReplyBuf::clear`].
    pub fn overflowed(&self) -> bool {
        self.overflow
    }

    pub fn clear(&mut self) {
        self.len = 0;
        self.overflow = false;
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// What the server counted since boot.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ServerStats {
    /// Requests run.
    pub executed: u32,
    /// `Put` chunks and requests seen again (acknowledged, nothing run).
    pub duplicates: u32,
    /// Frames refused with a `Nak`, or of a kind the host does not send.
    pub refused: u32,
}

struct Rx {
    seq: u32,
    count: u16,
    next: u16,
    len: usize,
}

/// The firmware's protocol state over caller-owned buffers (`&mut [u8]` on the board, `Vec`
/// on the host): `request` holds the request being reassembled, `reply` the replies of the
/// last request run.
pub struct Server<B> {
    request: B,
    reply: B,
    rx: Option<Rx>,
    /// The request whose replies are stored, and their length.
    done: Option<(u32, usize)>,
    pub stats: ServerStats,
}

impl<B: AsRef<[u8]> + AsMut<[u8]>> Server<B> {
    pub fn new(request: B, reply: B) -> Self {
        Server {
            request,
            reply,
            rx: None,
            done: None,
            stats: ServerStats::default(),
        }
    }

    /// Longest request this server reassembles.
    pub fn max_request(&self) -> usize {
        self.request.as_ref().len()
    }

    /// Forgets everything, as a reset of the board does.
    pub fn reset(&mut self) {
        self.rx = None;
        self.done = None;
        self.stats = ServerStats::default();
    }

    /// The frame a firmware sends after boot.
    pub fn hello(hello: &Hello) -> Frame {
        Frame::short(Kind::Hello, 0, 0, 0, &hello.to_bytes())
    }

    /// Answers one checked frame from the host. `run(seq, request, replies)` executes a
    /// complete request; its replies must fit `replies` (on overflow the handler should clear
    /// it and write a shorter error reply). `None` for frames the host never sends.
    pub fn handle(
        &mut self,
        f: &Frame,
        run: &mut dyn FnMut(u32, &[u8], &mut ReplyBuf<'_>),
    ) -> Option<Frame> {
        match f.kind {
            Kind::Put => Some(self.put(f, run)),
            Kind::Get => Some(self.get(f)),
            _ => {
                self.stats.refused += 1;
                None
            }
        }
    }

    fn put(&mut self, f: &Frame, run: &mut dyn FnMut(u32, &[u8], &mut ReplyBuf<'_>)) -> Frame {
        let (seq, i, n) = (f.seq, f.index, f.count);
        if let Some((s, len)) = self.done {
            if s == seq {
                self.stats.duplicates += 1;
                return ack(seq, i, n, (i + 1 == n).then_some(len));
            }
        }
        if n == 0 || i >= n {
            self.stats.refused += 1;
            return nak(seq, i, NakCode::Inconsistent, 0);
        }
        // the shortest request of n chunks is (n - 1) full chunks and one byte
        if (n as usize - 1) * MAX_PAYLOAD >= self.max_request() {
            self.stats.refused += 1;
            return nak(seq, i, NakCode::TooLarge, 0);
        }
        if i == 0 {
            self.rx = Some(Rx {
                seq,
                count: n,
                next: 0,
                len: 0,
            });
        }
        let Some(rx) = self.rx.as_mut().filter(|rx| rx.seq == seq) else {
            self.stats.refused += 1;
            return nak(seq, i, NakCode::OutOfOrder, 0);
        };
        if rx.count != n {
            self.stats.refused += 1;
            return nak(seq, i, NakCode::Inconsistent, rx.next);
        }
        if i < rx.next {
            self.stats.duplicates += 1;
            return ack(seq, i, n, None);
        }
        if i > rx.next {
            self.stats.refused += 1;
            return nak(seq, i, NakCode::OutOfOrder, rx.next);
        }
        let p = f.payload();
        // every chunk but the last is full, so the request is a prefix of the buffer
        let request = self.request.as_mut();
        if (i + 1 < n && p.len() != MAX_PAYLOAD) || rx.len + p.len() > request.len() {
            self.stats.refused += 1;
            return nak(seq, i, NakCode::Inconsistent, rx.next);
        }
        request[rx.len..rx.len + p.len()].copy_from_slice(p);
        rx.len += p.len();
        rx.next += 1;
        if rx.next < n {
            return ack(seq, i, n, None);
        }
        let len = rx.len;
        self.rx = None;
        let mut replies = ReplyBuf::new(self.reply.as_mut());
        run(seq, &self.request.as_ref()[..len], &mut replies);
        let out = replies.len();
        self.done = Some((seq, out));
        self.stats.executed += 1;
        ack(seq, i, n, Some(out))
    }

    fn get(&mut self, f: &Frame) -> Frame {
        match self.done {
            Some((s, len)) if s == f.seq => {
                let msg = &self.reply.as_ref()[..len];
                let n = chunks(len).unwrap_or(u16::MAX);
                if f.index >= n {
                    self.stats.refused += 1;
                    return nak(f.seq, f.index, NakCode::Inconsistent, 0);
                }
                // a chunk is at most MAX_PAYLOAD bytes
                Frame::short(Kind::Data, f.seq, f.index, n, chunk(msg, f.index))
            }
            _ => {
                self.stats.refused += 1;
                nak(f.seq, f.index, NakCode::NoReply, 0)
            }
        }
    }
}

fn ack(seq: u32, index: u16, count: u16, reply_len: Option<usize>) -> Frame {
    match reply_len {
        Some(l) => Frame::short(Kind::Ack, seq, index, count, &(l as u32).to_le_bytes()),
        None => Frame::short(Kind::Ack, seq, index, count, &[]),
    }
}

fn nak(seq: u32, index: u16, code: NakCode, expected: u16) -> Frame {
    let e = expected.to_le_bytes();
    Frame::short(Kind::Nak, seq, index, 0, &[code as u8, e[0], e[1]])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn echo_twice(_: u32, req: &[u8], out: &mut ReplyBuf<'_>) {
        let _ = out.push(&req.len());
        for _ in 0..2 {
            for c in req.chunks(100) {
                let _ = out.push(&c);
            }
        }
    }

    fn put(seq: u32, i: u16, n: u16, p: &[u8]) -> Frame {
        Frame::new(Kind::Put, seq, i, n, p).unwrap()
    }

    #[test]
    fn a_request_in_chunks_runs_once_and_its_replies_come_back_in_chunks() {
        let (mut req, mut rep) = ([0u8; 2048], [0u8; 4096]);
        let mut s = Server::new(&mut req[..], &mut rep[..]);
        let msg: [u8; 600] = core::array::from_fn(|i| (i % 251) as u8);
        let n = chunks(msg.len()).unwrap();
        let mut runs = 0;
        let mut run = |seq: u32, r: &[u8], out: &mut ReplyBuf<'_>| {
            runs += 1;
            assert_eq!((seq, r), (7, &msg[..]));
            echo_twice(seq, r, out);
        };
        for i in 0..n {
            let a = s.handle(&put(7, i, n, chunk(&msg, i)), &mut run).unwrap();
            assert_eq!((a.kind, a.seq, a.index), (Kind::Ack, 7, i));
            // a retry of the same chunk (its Ack lost) is acknowledged again, stored once
            let again = s.handle(&put(7, i, n, chunk(&msg, i)), &mut run).unwrap();
            assert_eq!((again.kind, again.index), (Kind::Ack, i));
            if i + 1 == n {
                assert_eq!(a.payload().len(), 4);
            }
        }
        let len = u32::from_le_bytes(
            s.handle(&put(7, n - 1, n, chunk(&msg, n - 1)), &mut run)
                .unwrap()
                .payload()
                .try_into()
                .unwrap(),
        ) as usize;
        let mut got = [0u8; 4096];
        let m = chunks(len).unwrap();
        for j in 0..m {
            let d = s
                .handle(&Frame::new(Kind::Get, 7, j, 0, &[]).unwrap(), &mut run)
                .unwrap();
            assert_eq!((d.kind, d.index, d.count), (Kind::Data, j, m));
            got[j as usize * MAX_PAYLOAD..][..d.payload().len()].copy_from_slice(d.payload());
        }
        assert_eq!(s.stats.executed, 1);
        let mut want = [0u8; 4096];
        let mut w = ReplyBuf::new(&mut want);
        echo_twice(7, &msg, &mut w);
        let wl = w.len();
        assert_eq!(&got[..len], &want[..wl]);
    }

    #[test]
    fn chunks_out_of_order_unknown_requests_and_resets_are_refused_with_what_is_expected() {
        let (mut req, mut rep) = ([0u8; 1024], [0u8; 1024]);
        let mut s = Server::new(&mut req[..], &mut rep[..]);
        let mut run = |seq: u32, r: &[u8], out: &mut ReplyBuf<'_>| echo_twice(seq, r, out);
        let full = [1u8; 255];
        let nak_of = |f: Frame| {
            (
                f.kind,
                f.payload()[0],
                u16::from_le_bytes([f.payload()[1], f.payload()[2]]),
            )
        };
        // chunk 1 of a request never started
        assert_eq!(
            nak_of(s.handle(&put(3, 1, 3, &full), &mut run).unwrap()),
            (Kind::Nak, NakCode::OutOfOrder as u8, 0)
        );
        s.handle(&put(3, 0, 3, &full), &mut run).unwrap();
        // chunk 2 before chunk 1
        assert_eq!(
            nak_of(s.handle(&put(3, 2, 3, &[1]), &mut run).unwrap()),
            (Kind::Nak, NakCode::OutOfOrder as u8, 1)
        );
        // a short chunk that is not the last, and a changed count
        assert_eq!(
            nak_of(s.handle(&put(3, 1, 3, &[1]), &mut run).unwrap()).1,
            NakCode::Inconsistent as u8
        );
        assert_eq!(
            nak_of(s.handle(&put(3, 1, 4, &full), &mut run).unwrap()).1,
            NakCode::Inconsistent as u8
        );
        // too large for the buffer (5 chunks > 1024 bytes)
        assert_eq!(
            nak_of(s.handle(&put(4, 0, 6, &full), &mut run).unwrap()).1,
            NakCode::TooLarge as u8
        );
        // replies of a request not run
        assert_eq!(
            nak_of(
                s.handle(&Frame::new(Kind::Get, 3, 0, 0, &[]).unwrap(), &mut run)
                    .unwrap()
            )
            .1,
            NakCode::NoReply as u8
        );
        s.handle(&put(3, 1, 3, &full), &mut run).unwrap();
        assert_eq!(
            s.handle(&put(3, 2, 3, &[9]), &mut run)
                .unwrap()
                .payload()
                .len(),
            4
        );
        assert_eq!(
            s.handle(&Frame::new(Kind::Get, 3, 0, 0, &[]).unwrap(), &mut run)
                .unwrap()
                .kind,
            Kind::Data
        );
        // after a reset nothing is held: the host learns to start again
        s.reset();
        assert_eq!(
            nak_of(
                s.handle(&Frame::new(Kind::Get, 3, 0, 0, &[]).unwrap(), &mut run)
                    .unwrap()
            )
            .1,
            NakCode::NoReply as u8
        );
        assert_eq!(
            nak_of(s.handle(&put(3, 2, 3, &[9]), &mut run).unwrap()),
            (Kind::Nak, NakCode::OutOfOrder as u8, 0)
        );
        // frames only a firmware sends are not answered
        assert_eq!(
            s.handle(&Frame::new(Kind::Ack, 3, 0, 0, &[]).unwrap(), &mut run),
            None
        );
    }
}
