//! The fuzz targets: each turns one input blob into a call of the code under test and says
//! whether the outcome is acceptable. Inputs are plain bytes, so a saved failure replays
//! exactly; the structure-aware mutators (in `generate`) produce them from valid seeds.

use std::sync::OnceLock;

use std::time::Duration;

use firmware_proto::frame::{
    chunk, chunks, Deframer, Frame, Hello, Kind, MAX_PAYLOAD, MAX_WIRE, VERSION,
};
use firmware_proto::link::{ReplyBuf, Server};
use firmware_proto::wire::{decode_host, Observation, Reply, MAX_HOST_MSG, MAX_REPLY};
use firmware_sim::firmware::link::{
    encode_frame, Client, FirmwareMsg, HostMsg, LinkError, Loopback, Transport, WireObject,
    MAX_RESETS, MAX_RETRIES,
};
use structformer_runtime::format::NetworkKind;
use structformer_runtime::limits::{MAX_ABS_COLOUR, MAX_ABS_COORD, MAX_ARENA_BYTES};
use structformer_runtime::{
    into_slice, History, Model, ObjectCloud, PoseOutput, PoseRequest, RunError, Sampling,
};
use weights_tool::checkpoint::read_checkpoint_bytes;
use weights_tool::quant::Quant;
use weights_tool::sfw_edit::{reseal, SfwParts};
use weights_tool::sfw_writer::AlignedBytes;

use crate::mutate::{self, Rng};
use crate::seeds;

/// The targets, by command-line name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Target {
    /// `Model::load` on mutated model files (header fields, tensor table, data; CRC recomputed).
    Loader,
    /// A mutated model that still loads, run on valid inputs (selection, poses, rearrange).
    ModelRun,
    /// The seed model on mutated inputs: clouds, colours, tokens, object counts, sampling.
    Inputs,
    /// `read_checkpoint_bytes` on mutated pickles inside valid zip archives.
    Checkpoint,
    /// The firmware's end of the link (deframer, check, chunk reassembly, request decoding)
    /// on mutated streams of frames.
    Link,
}

impl Target {
    pub const ALL: [Target; 5] = [
        Target::Loader,
        Target::ModelRun,
        Target::Inputs,
        Target::Checkpoint,
        Target::Link,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Target::Loader => "loader",
            Target::ModelRun => "model-run",
            Target::Inputs => "inputs",
            Target::Checkpoint => "checkpoint",
            Target::Link => "link",
        }
    }

    /// Heap bytes one input may use at its peak. The runtime's own calls are held to zero
    /// allocations inside [`run`] (its arena comes from the harness); this bounds the
    /// harness's buffers around them and the host-side readers' stated budgets.
    pub fn heap_budget(self, input_len: usize) -> usize {
        match self {
            Target::Loader | Target::ModelRun | Target::Inputs => {
                MAX_ARENA_BYTES + 8 * input_len + (16 << 20)
            }
            // pickle budget (64 MiB, up to 2x for vector growth), tensor data and the
            // archive index, both bounded by the input
            Target::Checkpoint => (160 << 20) + 16 * input_len,
            // the firmware's request, reply and observation buffers, and the answers
            Target::Link => {
                MAX_HOST_MSG + MAX_REPLY + size_of::<Observation>() + (1 << 20) + 64 * input_len
            }
        }
    }

    /// Longest acceptable wall time of one call, in milliseconds (generous: the machine is
    /// shared; a hang or a quadratic blow-up is far beyond it).
    pub fn time_limit_ms(self) -> u128 {
        match self {
            Target::Loader => 2_000,
            Target::ModelRun | Target::Inputs => 5_000,
            Target::Checkpoint => 5_000,
            Target::Link => 2_000,
        }
    }
}

struct Seeds {
    models: Vec<Vec<u8>>,
    parts: Vec<SfwParts>,
    checkpoint_pkl: Vec<u8>,
    storages: Vec<(String, Vec<u8>)>,
}

fn seeds() -> &'static Seeds {
    static S: OnceLock<Seeds> = OnceLock::new();
    S.get_or_init(|| {
        let models: Vec<Vec<u8>> = [Quant::F32, Quant::F16, Quant::Int8]
            .into_iter()
            .map(seeds::small_model)
            .collect();
        let mut parts: Vec<SfwParts> = models
            .iter()
            .map(|m| SfwParts::parse(m).expect("seed parses"))
            .collect();
        parts.push(seeds::single_network(&parts[0], NetworkKind::Selection));
        parts.push(seeds::single_network(&parts[2], NetworkKind::Pose));
        let (checkpoint_pkl, storages) = seeds::small_checkpoint();
        Seeds {
            models,
            parts,
            checkpoint_pkl,
            storages,
        }
    })
}

/// The f32 seed model, loaded once (the `inputs` target varies only the inputs).
fn seed_model() -> &'static Model<'static> {
    static B: OnceLock<AlignedBytes> = OnceLock::new();
    static M: OnceLock<Model<'static>> = OnceLock::new();
    M.get_or_init(|| {
        let b = B.get_or_init(|| AlignedBytes::from_slice(&seeds().models[0]));
        Model::load(b.as_bytes()).expect("seed model loads")
    })
}

/// A new input for `target`, mutated from a seed.
pub fn generate(target: Target, r: &mut Rng) -> Vec<u8> {
    match target {
        Target::Loader | Target::ModelRun => model_file(r, target == Target::ModelRun),
        Target::Inputs => {
            let mut b: Vec<u8> = (0..64 + r.below(2048)).map(|_| r.next() as u8).collect();
            if r.chance(2) {
                mutate::bytes(r, &mut b, 1 << 16);
            }
            b
        }
        Target::Checkpoint => {
            let s = seeds();
            let mut p = s.checkpoint_pkl.clone();
            mutate::bytes(r, &mut p, 4 << 20);
            if r.chance(4) {
                // splice in a run of one opcode: container and nesting bombs
                let op = *r.pick(&[
                    b']', b'}', b'(', b')', 0x85, 0x86, b'N', b'2', 0x94, b't', b'l', b'a', b'e',
                ]);
                let at = r.below(p.len() + 1);
                let times = 1 + r.below(1 << 20);
                p.splice(at..at, std::iter::repeat_n(op, times));
            }
            let storages = if r.chance(8) {
                &[][..]
            } else {
                &s.storages[..]
            };
            seeds::checkpoint_archive(&p, storages)
        }
        Target::Link => {
            if r.chance(2) {
                host_stream(r)
            } else {
                firmware_stream(r)
            }
        }
    }
}

/// Frame-level mutations of a list of frames, each kept well-formed (valid check) so that
/// they reach the protocol logic behind the check: a frame dropped, duplicated, moved,
/// truncated to its prefix, or re-made with another kind, seq, index, count or payload.
fn mutate_frames(r: &mut Rng, frames: &mut Vec<Frame>, kinds: &[Kind]) {
    for _ in 0..r.below(6) {
        if frames.is_empty() {
            break;
        }
        let i = r.below(frames.len());
        let f = frames[i];
        let remade = |kind: Kind, seq: u32, index: u16, count: u16, p: &[u8]| {
            Frame::new(kind, seq, index, count, p).unwrap_or(f)
        };
        match r.below(9) {
            0 => {
                frames.remove(i);
            }
            1 => frames.insert(r.below(frames.len() + 1), f),
            2 => {
                let j = r.below(frames.len());
                frames.swap(i, j);
            }
            3 => frames[i] = remade(*r.pick(kinds), f.seq, f.index, f.count, f.payload()),
            4 => {
                let seq = match r.below(3) {
                    0 => f.seq.wrapping_add(1),
                    1 => f.seq.wrapping_sub(1),
                    _ => r.interesting_u32(),
                };
                frames[i] = remade(f.kind, seq, f.index, f.count, f.payload());
            }
            5 => {
                let index = match r.below(3) {
                    0 => f.index.wrapping_add(1),
                    1 => f.index.wrapping_sub(1),
                    _ => r.interesting_u32() as u16,
                };
                frames[i] = remade(f.kind, f.seq, index, f.count, f.payload());
            }
            6 => {
                let count = match r.below(3) {
                    0 => f.count.wrapping_add(1),
                    1 => f.count.wrapping_sub(1),
                    _ => r.interesting_u32() as u16,
                };
                frames[i] = remade(f.kind, f.seq, f.index, count, f.payload());
            }
            7 => {
                let mut p = f.payload().to_vec();
                mutate::bytes(r, &mut p, MAX_PAYLOAD);
                p.truncate(MAX_PAYLOAD);
                frames[i] = remade(f.kind, f.seq, f.index, f.count, &p);
            }
            _ => {
                let n = r.below(f.payload().len() + 1);
                frames[i] = remade(f.kind, f.seq, f.index, f.count, &f.payload()[..n]);
            }
        }
    }
}

/// Encoded frames, back to back, then byte edits and sometimes a long run without a
/// delimiter.
fn wire_of(r: &mut Rng, frames: &[Frame]) -> Vec<u8> {
    let mut stream: Vec<u8> = frames.iter().flat_map(encode_frame).collect();
    if r.chance(2) {
        mutate::bytes(r, &mut stream, 1 << 20);
    }
    if r.chance(16) {
        let n = MAX_WIRE + r.below(1 << 16);
        let at = r.below(stream.len() + 1);
        stream.splice(at..at, std::iter::repeat_n(1 + r.below(255) as u8, n));
    }
    stream
}

/// A random request: a `Ping`, or an `Observe` of up to 3 objects of up to 80 points.
fn request(r: &mut Rng, seq: u32) -> HostMsg {
    if r.chance(3) {
        HostMsg::Ping { seq }
    } else {
        let n = r.below(4);
        let pts = r.below(80);
        HostMsg::Observe {
            seq,
            structure: std::array::from_fn(|_| r.interesting_u32()),
            selection: std::array::from_fn(|_| r.interesting_u32()),
            objects: (0..n)
                .map(|i| WireObject {
                    id: i as u16,
                    xyz: vec![[r.interesting_f32(), 0.1, 0.2]; pts],
                    rgb: vec![[0.5; 3]; pts],
                })
                .collect(),
        }
    }
}

/// The frames a host sends for `msg`: its `Put` chunks, then `gets` `Get`s.
fn put_frames(msg: &HostMsg, gets: usize) -> Vec<Frame> {
    let seq = msg.seq();
    let bytes = postcard::to_allocvec(msg).unwrap_or_default();
    let n = chunks(bytes.len()).unwrap_or(1);
    let mut frames: Vec<Frame> = (0..n)
        .filter_map(|i| Frame::new(Kind::Put, seq, i, n, chunk(&bytes, i)))
        .collect();
    frames.extend((0..gets).filter_map(|j| Frame::new(Kind::Get, seq, j as u16, 0, &[])));
    frames
}

/// The wire bytes of a `Ping` with sequence number `seq` and one `Get` of its reply.
pub fn ping_stream(seq: u32) -> Vec<u8> {
    put_frames(&HostMsg::Ping { seq }, 1)
        .iter()
        .flat_map(encode_frame)
        .collect()
}

/// First byte even: the firmware's end, on what a host sends (requests as `Put` chunks and
/// `Get`s, mutated at the frame and the byte level).
fn firmware_stream(r: &mut Rng) -> Vec<u8> {
    let mut frames = Vec::new();
    for _ in 0..1 + r.below(4) {
        let seq = r.next() as u32;
        frames.extend(put_frames(&request(r, seq), r.below(3)));
    }
    mutate_frames(
        r,
        &mut frames,
        &[Kind::Put, Kind::Get, Kind::Ack, Kind::Hello],
    );
    let mut b = vec![(r.next() as u8) & !1];
    b.extend(wire_of(r, &frames));
    b
}

/// The request the host end sends in the `link` target (its seq is [`HOST_SEQ`]).
const HOST_SEQ: u32 = 0x0501;

fn host_request(input: &[u8]) -> HostMsg {
    // the second byte picks the request: a Ping, or Observes of one to three chunks and more
    let pick = input.get(1).copied().unwrap_or(0);
    if pick % 4 == 0 {
        return HostMsg::Ping { seq: HOST_SEQ };
    }
    let pts = [4usize, 12, 40][pick as usize % 4 - 1];
    HostMsg::Observe {
        seq: HOST_SEQ,
        structure: [1, 2, 3, 4, 5],
        selection: [1, 2, 3, 4, 5, 6, 7, 8, 9],
        objects: (0..3)
            .map(|i| WireObject {
                id: i,
                xyz: vec![[0.25, -0.5, 0.125]; pts],
                rgb: vec![[0.5; 3]; pts],
            })
            .collect(),
    }
}

/// A firmware for the host end's recordings: a `Pong`, or a selection and poses for every
/// object (replies of several chunks).
struct Echo;

impl firmware_sim::firmware::link::Firmware for Echo {
    fn handle(&mut self, msg: HostMsg) -> Vec<FirmwareMsg> {
        match msg {
            HostMsg::Ping { seq } => vec![FirmwareMsg::Pong { seq }],
            HostMsg::Observe { seq, objects, .. } | HostMsg::Replan { seq, objects, .. } => {
                let ids: Vec<u16> = objects.iter().map(|o| o.id).collect();
                vec![
                    FirmwareMsg::Selection {
                        seq,
                        ids: ids.clone(),
                        logits: ids.iter().map(|&i| i as f32 - 1.5).collect(),
                    },
                    FirmwareMsg::Poses {
                        seq,
                        structure: [0.5; 12],
                        objects: ids
                            .iter()
                            .cycle()
                            .take(16 * ids.len())
                            .map(|&i| (i, [i as f32; 12]))
                            .collect(),
                    },
                ]
            }
        }
    }
}

/// The frames a real firmware ([`Loopback`] around [`Echo`]) answers the host end's request
/// with: `Ack`s, the last carrying the replies' length, then `Data`.
fn recorded_answers(msg: &HostMsg) -> Vec<Frame> {
    let mut lb = Loopback::new(Echo);
    let _ = lb.recv(Duration::ZERO); // its Hello
    let mut host = Deframer::new();
    let mut answers = Vec::new();
    for f in put_frames(msg, 0) {
        let _ = lb.send(&encode_frame(&f));
        if let Ok(Some(b)) = lb.recv(Duration::ZERO) {
            answers.extend(
                b.iter()
                    .filter_map(|&c| host.push(c))
                    .filter_map(Result::ok),
            );
        }
    }
    let len = answers
        .last()
        .and_then(|a| <[u8; 4]>::try_from(a.payload()).ok())
        .map_or(0, |b| u32::from_le_bytes(b) as usize);
    for j in 0..chunks(len).unwrap_or(1) {
        if let Some(g) = Frame::new(Kind::Get, msg.seq(), j, 0, &[]) {
            let _ = lb.send(&encode_frame(&g));
        }
        if let Ok(Some(b)) = lb.recv(Duration::ZERO) {
            answers.extend(
                b.iter()
                    .filter_map(|&c| host.push(c))
                    .filter_map(Result::ok),
            );
        }
    }
    answers
}

/// First byte odd: the host's end ([`Client::request`]) on what a firmware answers: a real
/// firmware's answers, mutated at the frame level (with `Hello`s and `Nak`s of every code
/// mixed in) and the byte level.
fn host_stream(r: &mut Rng) -> Vec<u8> {
    let pick = r.next() as u8;
    let msg = host_request(&[1, pick]);
    let mut frames = recorded_answers(&msg);
    for _ in 0..r.below(3) {
        let at = r.below(frames.len() + 1);
        let f = if r.chance(2) {
            let h = Hello {
                version: if r.chance(8) { 1 } else { VERSION },
                model_crc: 0,
                arena_bytes: 0,
                max_request: MAX_HOST_MSG as u32,
            };
            Frame::new(Kind::Hello, 0, 0, 0, &h.to_bytes())
        } else {
            let e = (r.below(4) as u16).to_le_bytes();
            let code = 1 + r.below(5) as u8;
            Frame::new(
                Kind::Nak,
                HOST_SEQ,
                r.below(4) as u16,
                0,
                &[code, e[0], e[1]],
            )
        };
        if let Some(f) = f {
            frames.insert(at, f);
        }
    }
    mutate_frames(
        r,
        &mut frames,
        &[Kind::Ack, Kind::Nak, Kind::Data, Kind::Hello, Kind::Put],
    );
    // first byte: odd, and how many bytes each `recv` delivers (1 to 128)
    let mut b = vec![(r.next() as u8) | 1, pick];
    b.extend(wire_of(r, &frames));
    b
}

/// A firmware that is only a recording: each `recv` hands out the next `piece` bytes,
/// whatever the host sent; `None` (a timeout) once it is used up.
struct Script<'a> {
    bytes: &'a [u8],
    piece: usize,
    sent: usize,
}

impl Transport for Script<'_> {
    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.sent += bytes.len();
        Ok(())
    }
    fn recv(&mut self, _timeout: Duration) -> Result<Option<Vec<u8>>, LinkError> {
        if self.bytes.is_empty() {
            return Ok(None);
        }
        let (now, rest) = self.bytes.split_at(self.piece.min(self.bytes.len()));
        self.bytes = rest;
        Ok(Some(now.to_vec()))
    }
}

trait CloneHeader {
    fn clone_header(&self) -> SfwParts;
}

impl CloneHeader for SfwParts {
    /// Every record, without the (large) tensor data.
    fn clone_header(&self) -> SfwParts {
        SfwParts {
            producer: self.producer.clone(),
            comparator_as_mask: self.comparator_as_mask,
            networks: self.networks.clone(),
            comparators: self.comparators.clone(),
            types: self.types.clone(),
            tokens: self.tokens.clone(),
            tensors: self.tensors.clone(),
            data: Vec::new(),
            data_start: self.data_start,
        }
    }
}

/// A structure-aware model mutation: one or more edits of header fields, the tensor table
/// or tensor data, written back with the CRC recomputed.
fn model_file(r: &mut Rng, keep_loadable: bool) -> Vec<u8> {
    let s = seeds();
    let i = r.below(s.parts.len());
    if r.chance(6) && !keep_loadable {
        // raw byte mutation, then the CRC fixed so it reaches the header decoder
        let mut b = s.models[i % s.models.len()].clone();
        let hl = u32::from_le_bytes(b[12..16].try_into().unwrap_or([0; 4])) as usize;
        for _ in 0..1 + r.below(4) {
            let at = if r.chance(2) {
                8 + r.below(24 + hl)
            } else {
                r.below(b.len())
            };
            if at < b.len() {
                b[at] = if r.chance(2) {
                    b[at] ^ (1 << r.below(8))
                } else {
                    r.next() as u8
                };
            }
        }
        if !r.chance(8) {
            reseal(&mut b); // else: the CRC check itself is exercised
        }
        return b;
    }
    // header edits leave the data alone: clone the records only
    let full = &s.parts[i];
    let mut p = SfwParts {
        data: Vec::new(),
        ..full.clone_header()
    };
    let mut data_edited = false;
    for _ in 0..1 + r.below(3) {
        if keep_loadable || r.chance(8) {
            if !data_edited {
                p.data = full.data.clone();
                data_edited = true;
            }
            edit(r, &mut p, true);
        } else {
            edit(r, &mut p, false);
        }
    }
    if data_edited {
        p.build()
    } else {
        p.build_with(&full.data)
    }
}

fn edit(r: &mut Rng, p: &mut SfwParts, weights_only: bool) {
    let choice = if weights_only {
        6 + r.below(2)
    } else {
        r.below(8)
    };
    match choice {
        0 | 1 => {
            // a configuration field set to an interesting value
            let n = r.below(p.networks.len());
            let c = &mut p.networks[n];
            let v = r.interesting_u32();
            match r.below(14) {
                0 => c.num_layers = v,
                1 => c.num_heads = v,
                2 => c.d_model = v,
                3 => c.ff_dim = v,
                4 => c.num_pts = v,
                5 => c.pct_samples[r.below(2)] = v,
                6 => c.pct_neighbours[r.below(2)] = v,
                7 => c.max_objects = v,
                8 => c.max_other_objects = v,
                9 => c.sentence_len = v,
                10 => c.vocab_size = v,
                11 => c.position_rows = v,
                12 => c.use_rgb = !c.use_rgb,
                _ => c.object_dropout = r.interesting_f32(),
            }
        }
        2 => {
            // a tensor entry's fields
            let t = r.below(p.tensors.len());
            let e = &mut p.tensors[t];
            match r.below(6) {
                0 => e.offset = e.offset.wrapping_add((r.interesting_u32() as u64) & !63),
                1 => e.len = r.interesting_u32() as u64,
                2 => e.shape.dims[r.below(4)] = r.interesting_u32(),
                3 => e.shape.rank = r.below(6) as u8,
                4 => e.name.push('x'),
                _ => {
                    e.dtype = *r.pick(&[
                        structformer_runtime::format::DType::F32,
                        structformer_runtime::format::DType::F16,
                        structformer_runtime::format::DType::I8RowScaled {
                            scales_offset: e.offset + e.len.div_ceil(64) * 64,
                        },
                    ])
                }
            }
        }
        3 => {
            // table structure: duplicate, drop, swap, or add junk entries
            let n = p.tensors.len();
            match r.below(4) {
                0 => {
                    let e = p.tensors[r.below(n)].clone();
                    p.tensors.insert(r.below(n + 1), e);
                }
                1 => {
                    p.tensors.remove(r.below(n));
                }
                2 => p.tensors.swap(r.below(n), r.below(n)),
                _ => {
                    let e = p.tensors[r.below(n)].clone();
                    let most = if r.chance(4) { 5000 } else { 20 };
                    let k = 1 + r.below(most);
                    for j in 0..k {
                        let mut f = e.clone();
                        f.name = format!("junk/{j}");
                        f.len = 0;
                        f.shape = structformer_runtime::format::Shape::new(&[0]).unwrap_or(f.shape);
                        p.tensors.push(f);
                    }
                }
            }
        }
        4 => {
            // vocabulary records
            match r.below(4) {
                0 => p.tokens.truncate(r.below(p.tokens.len() + 1)),
                1 => p.comparators.push("less".into()),
                2 => {
                    if let Some(t) = p.types.get_mut(0) {
                        t.1 = structformer_runtime::format::TypeKind::Continuous {
                            min: r.interesting_f32() as f64,
                            max: r.interesting_f32() as f64,
                            bins: r.interesting_u32(),
                        };
                    }
                }
                _ => p.networks.truncate(1),
            }
        }
        5 => {
            p.comparator_as_mask = !p.comparator_as_mask;
            p.producer = "x".repeat(r.below(300));
        }
        _ => {
            // tensor data: a few values of one tensor, biased to extremes or plain noise
            let t = r.below(p.tensors.len());
            let e = p.tensors[t].clone();
            if let Some(at) = p.data_index(e.offset) {
                let len = (e.len as usize).min(p.data.len() - at);
                for _ in 0..1 + r.below(8) {
                    if len >= 4 {
                        let k = at + 4 * r.below(len / 4);
                        let v = if r.chance(3) {
                            r.interesting_f32()
                        } else {
                            f32::from_le_bytes(p.data[k..k + 4].try_into().unwrap_or([0; 4])) * 8.0
                        };
                        p.data[k..k + 4].copy_from_slice(&v.to_le_bytes());
                    }
                }
            }
        }
    }
}

/// Why an input failed (panics are caught by the harness).
pub type Finding = String;

/// Runs one input; `Err` describes an unacceptable outcome (a non-finite number in an `Ok`,
/// an arena beyond the stated maximum, ...). Panics propagate to the harness.
pub fn run(target: Target, input: &[u8]) -> Result<(), Finding> {
    match target {
        Target::Loader => {
            let a = AlignedBytes::from_slice(input);
            let m = match no_alloc("Model::load", || Model::load(a.as_bytes()))? {
                Ok(m) => m,
                Err(_) => return Ok(()),
            };
            if no_alloc("arena_bytes", || m.arena_bytes())? > MAX_ARENA_BYTES {
                return Err(format!(
                    "loaded model asks for a {}-byte arena",
                    m.arena_bytes()
                ));
            }
            Ok(())
        }
        Target::ModelRun => {
            let a = AlignedBytes::from_slice(input);
            let Ok(m) = no_alloc("Model::load", || Model::load(a.as_bytes()))? else {
                return Ok(());
            };
            let need = m.arena_bytes();
            if need > MAX_ARENA_BYTES {
                return Err(format!("loaded model asks for a {need}-byte arena"));
            }
            let mut arena = vec![0u8; need];
            let mut r = Rng(0x1234);
            run_all(&m, &mut arena, &mut r, input)
        }
        Target::Inputs => {
            let m = seed_model();
            let mut r = Rng(u64::from_le_bytes(std::array::from_fn(|i| {
                input.get(i).copied().unwrap_or(0)
            })));
            let mut arena = vec![0u8; m.arena_bytes()];
            run_all(m, &mut arena, &mut r, input)
        }
        Target::Checkpoint => {
            match read_checkpoint_bytes(input) {
                Ok(ck) => {
                    // what comes back is plain data; converting it must not panic either
                    let _ = ck.state_dict.len();
                }
                Err(e) => {
                    let _ = e.to_string();
                }
            }
            Ok(())
        }
        Target::Link if input.first().is_some_and(|b| b & 1 == 1) => host_end(input),
        Target::Link => firmware_end(input),
    }
}

/// The firmware's end of the link (`Deframer`, `Server`, requests decoded into an
/// `Observation`) on `input[1..]`: every answer must be a frame that reads back as itself.
fn firmware_end(input: &[u8]) -> Result<(), Finding> {
    let mut server = Server::new(vec![0u8; MAX_HOST_MSG], vec![0u8; MAX_REPLY]);
    let mut obs = Box::new(Observation::new());
    let (mut fw, mut host) = (Deframer::new(), Deframer::new());
    let mut run = |seq: u32, req: &[u8], out: &mut ReplyBuf<'_>| {
        let ok = decode_host(req, &mut obs).is_ok();
        out.push(&Reply::Error {
            seq,
            message: if ok { "decoded" } else { "bad request" },
        });
    };
    for &b in input.get(1..).unwrap_or(&[]) {
        if fw.buffered() >= MAX_WIRE {
            return Err(format!("deframer holds {} bytes", fw.buffered()));
        }
        let Some(Ok(f)) = fw.push(b) else { continue };
        let Some(answer) = server.handle(&f, &mut run) else {
            continue;
        };
        // every answer is a well-formed frame the host reads back unchanged
        let wire = encode_frame(&answer);
        let back: Vec<_> = wire.iter().filter_map(|&c| host.push(c)).collect();
        if back != [Ok(answer)] {
            return Err(format!("the answer {answer:?} reads back as {back:?}"));
        }
    }
    Ok(())
}

/// The host's end ([`Client::request`]) of one request against the firmware's answers in
/// `input[2..]`, delivered `input[0] / 2 + 1` bytes per `recv`: it must end (replies or a
/// named error, within its retry and reset bounds), and replies it accepts carry its seq.
fn host_end(input: &[u8]) -> Result<(), Finding> {
    let msg = host_request(input);
    let script = Script {
        bytes: input.get(2..).unwrap_or(&[]),
        piece: input[0] as usize / 2 + 1,
        sent: 0,
    };
    let hello = Hello {
        version: VERSION,
        model_crc: 0,
        arena_bytes: 0,
        max_request: MAX_HOST_MSG as u32,
    };
    let mut c = Client::connected(script, hello);
    // the script answers at once or never, so no wait runs out on the clock: the outcome
    // depends on the input alone
    c.frame_timeout = Duration::from_secs(60);
    c.run_timeout = Duration::from_secs(120);
    match c.request(&msg) {
        Ok(replies) => {
            if let Some(m) = replies.iter().find(|m| m.seq() != HOST_SEQ) {
                return Err(format!("accepted a reply to another request: {m:?}"));
            }
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
    // stop-and-wait: at most one frame per answer and retries, never a flood
    let frames = c.stats.frames_sent;
    let bound = (chunks(MAX_HOST_MSG).unwrap_or(u16::MAX) as u64 + 1)
        * (MAX_RETRIES as u64 + 1)
        * (MAX_RESETS as u64 + 2);
    if frames > bound {
        return Err(format!("the host sent {frames} frames"));
    }
    Ok(())
}

/// Runs a runtime call, which must not touch the heap (`no_std`, no alloc by design).
fn no_alloc<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, Finding> {
    let (v, u) = crate::alloc_count::measure(f);
    if u.calls > 0 {
        return Err(format!(
            "{what} allocated {} bytes in {} calls",
            u.peak, u.calls
        ));
    }
    Ok(v)
}

/// [`no_alloc`] for a runtime call, which must also not fail with `Internal` or
/// `BadLayout`: the runtime hands its kernels shapes from a validated configuration, so
/// either means a bug, not a bad input.
fn run_call<T>(
    what: &str,
    f: impl FnOnce() -> Result<T, RunError>,
) -> Result<Result<T, RunError>, Finding> {
    let r = no_alloc(what, f)?;
    if let Err(e @ (RunError::Internal | RunError::BadLayout)) = r {
        return Err(format!("{what}: {e:?}"));
    }
    Ok(r)
}

/// Object clouds described by the input bytes: counts, shapes, scales and extremes.
struct Clouds {
    xyz: Vec<Vec<[f32; 3]>>,
    rgb: Vec<Vec<[f32; 3]>>,
}

fn clouds(r: &mut Rng, input: &[u8], num_pts: usize, n: usize) -> Clouds {
    let mut xyz = Vec::new();
    let mut rgb = Vec::new();
    let byte = |i: usize| input.get(i % input.len().max(1)).copied().unwrap_or(0);
    for o in 0..n {
        let mode = byte(8 + o);
        let scale = match mode % 8 {
            0 => 0.0,                 // every point the same
            1 => 1e-30,               // nearly coincident
            2 => MAX_ABS_COORD / 2.0, // huge, in range
            _ => 0.1,
        };
        let centre = [
            (byte(20 + o) as f32 - 128.0) / 64.0,
            (byte(40 + o) as f32 - 128.0) / 64.0,
            0.0,
        ];
        let count = if mode % 23 == 0 {
            num_pts + byte(60 + o) as usize % 3
        } else {
            num_pts
        };
        let mut pts: Vec<[f32; 3]> = (0..count)
            .map(|_| {
                let u = |r: &mut Rng| (r.next() >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
                [
                    centre[0] + scale * u(r),
                    centre[1] + scale * u(r),
                    centre[2] + scale * u(r),
                ]
            })
            .collect();
        let mut col: Vec<[f32; 3]> = (0..count).map(|_| [0.5; 3]).collect();
        // a few values set from the input: extremes, bounds, NaN
        for k in 0..(byte(80 + o) % 4) as usize {
            let v = match byte(100 + o + k) % 6 {
                0 => MAX_ABS_COORD,
                1 => -MAX_ABS_COORD,
                2 => r.interesting_f32(),
                3 => MAX_ABS_COLOUR,
                _ => f32::from_bits(u32::from_le_bytes([
                    byte(120 + k),
                    byte(121 + k),
                    byte(122 + k),
                    byte(123 + k),
                ])),
            };
            let i = r.below(count.max(1));
            if let Some(p) = pts.get_mut(i) {
                p[r.below(3)] = v;
            }
            if r.chance(3) {
                if let Some(c) = col.get_mut(i) {
                    c[r.below(3)] = v;
                }
            }
        }
        xyz.push(pts);
        rgb.push(col);
    }
    Clouds { xyz, rgb }
}

fn finite_pose(o: &PoseOutput) -> bool {
    o.structure.iter().all(|v| v.is_finite())
        && o.objects.iter().flatten().all(|v| v.is_finite())
        && o.centroids.iter().flatten().all(|v| v.is_finite())
        && o.world.iter().all(|t| {
            t.rotation
                .iter()
                .flatten()
                .chain(t.translation.iter())
                .all(|v| v.is_finite())
        })
}

/// Selection, pose generation and the whole pipeline on inputs derived from `input`. Every
/// `Ok` must be free of non-finite numbers; errors are fine.
fn run_all(m: &Model<'_>, arena: &mut [u8], r: &mut Rng, input: &[u8]) -> Result<(), Finding> {
    let byte = |i: usize| input.get(i % input.len().max(1)).copied().unwrap_or(0);
    let vocab = m
        .selection_config()
        .or(m.pose_config())
        .map(|c| c.vocab_size)
        .unwrap_or(1);
    let token = |i: usize| -> u32 {
        match byte(200 + i) % 16 {
            0 => 0,
            1 => vocab,
            2 => u32::MAX,
            b => b as u32 % vocab.max(1),
        }
    };
    let sel: [u32; 9] = std::array::from_fn(token);
    let st: [u32; 5] = std::array::from_fn(|i| token(i + 9));
    let num_pts = m
        .selection_config()
        .or(m.pose_config())
        .map(|c| c.num_pts as usize)
        .unwrap_or(1);
    let n = byte(0) as usize % 14;
    let c = clouds(r, input, num_pts.min(8192), n);
    let with_rgb = byte(1) % 5 != 0;
    let objs: Vec<ObjectCloud<'_>> = c
        .xyz
        .iter()
        .zip(&c.rgb)
        .map(|(x, rgb)| ObjectCloud {
            xyz: x,
            rgb: if with_rgb { Some(rgb) } else { None },
        })
        .collect();
    let mode = if byte(2) % 2 == 0 {
        Sampling::Deterministic
    } else {
        Sampling::Sampled {
            seed: byte(3) as u64,
        }
    };
    let mut out = vec![PoseOutput::default(); 1 + byte(4) as usize % 3];
    let arena_len = if byte(5) % 11 == 0 {
        arena.len() / 2
    } else {
        arena.len()
    };
    let arena = &mut arena[..arena_len];
    if let Ok(s) = run_call("select", || m.select(arena, &objs, &sel))? {
        if !s.logits.iter().all(|l| l.is_finite()) {
            return Err(format!("select: Ok with logits {:?}", s.logits));
        }
    }
    let nq = (byte(6) as usize % 9).min(objs.len());
    let (q, o) = objs.split_at(nq);
    // a closed-loop history on some inputs: up to nq + 1 placed poses (one too many is
    // `BadPlan`), their values from the input, non-finite and huge ones included
    let pose_value = |i: usize| -> f32 {
        match byte(300 + i) % 8 {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => 2.0 * MAX_ABS_COORD,
            b => (b as f32 - 5.0) * 0.25,
        }
    };
    let placed: Vec<[f32; 12]> = (0..byte(7) as usize % (nq + 2))
        .map(|k| std::array::from_fn(|j| pose_value(12 * (k + 1) + j)))
        .collect();
    let mut req = PoseRequest::new(q, o, &st).sampling(mode, out.len());
    if byte(8) % 3 == 0 {
        req = req.placed(History {
            structure: std::array::from_fn(pose_value),
            objects: &placed,
        });
    }
    match run_call("poses", || m.poses(arena, &req, &mut into_slice(&mut out)))? {
        Ok(k) if !out[..k.min(out.len())].iter().all(finite_pose) => {
            return Err("poses: Ok with a non-finite pose".into())
        }
        _ => {}
    }
    if let Ok(res) = run_call("rearrange", || {
        let n = out.len();
        m.rearrange(arena, &objs, &sel, mode, n, &mut into_slice(&mut out))
    })? {
        if !res.selection.logits.iter().all(|l| l.is_finite())
            || !out[..res.samples.min(out.len())].iter().all(finite_pose)
        {
            return Err("rearrange: Ok with a non-finite number".into());
        }
    }
    if let Some(obj) = objs.first() {
        for kind in [NetworkKind::Selection, NetworkKind::Pose] {
            if let Ok(e) = run_call("encode_object", || m.encode_object(arena, kind, obj))? {
                if !e
                    .feature
                    .iter()
                    .chain(e.center.iter())
                    .all(|v| v.is_finite())
                {
                    return Err("encode_object: Ok with a non-finite feature".into());
                }
            }
        }
    }
    if let Ok(tok) = m.tokenizer() {
        let v = f64::from(r.interesting_f32());
        let _ = tok.bin("radius", v);
        let _ = tok.lookup(if byte(7) % 2 == 0 { "shape" } else { "radius" }, "circle");
    }
    Ok(())
}
