//! StructFormer firmware for QEMU `mps2-an500` (Cortex-M7, single-precision FPU).
//!
//! The model lives in the PSRAM used as external flash (`board::PSRAM`, filled by the host's
//! QEMU loader). Two modes, chosen by what the host loaded:
//! - **link** (default): the simulator's protocol over UART0 (checked, chunked frames,
//!   `firmware_proto::link`; docs/firmware.md), its requests answered by
//!   `firmware_proto::observe` exactly as the host's in-process firmware answers them;
//! - **golden** (a case blob at `board::CASES`): runs every case and prints, per case, the
//!   CRC-32 of its outputs and its instruction count, then the stack high-water mark, and
//!   exits through semihosting.
#![no_std]
#![no_main]

mod board;

use board::{Clock, Stack, Uart};
use core::fmt::Write;
use cortex_m_rt::entry;
use firmware_proto::cases::{run_case, Cases, MAGIC};
use firmware_proto::frame::{Deframer, Frame, Hello, MAX_WIRE, VERSION};
use firmware_proto::link::{ReplyBuf, Server};
use firmware_proto::observe::{observe, replan, ObserveError, Replan};
use firmware_proto::wire::{decode_host, Host, Observation, Reply, MAX_HOST_MSG, MAX_REPLY};
use structformer_runtime::{Model, ObjectCloud, Planning, PoseOutput, Sampling, MAX_OBJECTS};

/// Working memory of the runtime (the golden models need 404 KiB, models/default.sfw 254 KiB).
const ARENA_BYTES: usize = 640 << 10;

#[repr(C, align(16))]
struct Arena([u8; ARENA_BYTES]);

static mut ARENA: Arena = Arena([0; ARENA_BYTES]);
static mut OBSERVATION: Observation = Observation::new();
/// The request being reassembled from its chunks, and the replies of the last one run.
static mut REQUEST: [u8; MAX_HOST_MSG] = [0; MAX_HOST_MSG];
static mut REPLY: [u8; MAX_REPLY] = [0; MAX_REPLY];

#[entry]
fn main() -> ! {
    let stack = Stack::paint();
    let cp = cortex_m::Peripherals::take().unwrap_or_else(|| fail("peripherals taken twice"));
    let clock = Clock::start(cp.SYST);
    let mut uart = Uart::init();
    // SAFETY: `main` runs once and is the only user of these statics.
    let (arena, obs, request, reply) = unsafe {
        (
            &mut (*core::ptr::addr_of_mut!(ARENA)).0,
            &mut *core::ptr::addr_of_mut!(OBSERVATION),
            &mut (&mut *core::ptr::addr_of_mut!(REQUEST))[..],
            &mut (&mut *core::ptr::addr_of_mut!(REPLY))[..],
        )
    };
    let seed = board::word(board::PSRAM + 8) as u64 | (board::word(board::PSRAM + 12) as u64) << 32;
    // the flag word: 0 deterministic, 1 one sample, 2 | B << 16 the best of B by the critic
    let flag = board::word(board::PSRAM + 4);
    let planning = match flag & 0xffff {
        0 => Planning::One(Sampling::Deterministic),
        2 => Planning::Best {
            seed,
            samples: flag >> 16,
        },
        _ => Planning::One(Sampling::Sampled { seed }),
    };
    // no model (or a length past the PSRAM): load an empty file, the runtime's typed error
    let model = Model::load(board::memory(
        board::PSRAM + board::MODEL_HEADER,
        model_len(),
    ));
    if board::word(board::CASES) == u32::from_le_bytes(MAGIC) {
        golden(&model, arena, &clock, &stack, &mut uart)
    } else {
        serve(&model, arena, obs, request, reply, planning, &mut uart)
    }
}

/// Link mode: announces itself, then answers every checked frame, forever. A frame that
/// fails its check is dropped (the host's timeout resends it).
fn serve(
    model: &Result<Model<'_>, structformer_runtime::LoadError>,
    arena: &mut [u8],
    obs: &mut Observation,
    request: &mut [u8],
    reply: &mut [u8],
    planning: Planning,
    uart: &mut Uart,
) -> ! {
    let model_bytes = board::memory(board::PSRAM + board::MODEL_HEADER, model_len());
    let hello = Hello {
        version: VERSION,
        model_crc: structformer_runtime::crc32::crc32(model_bytes),
        arena_bytes: arena.len() as u32,
        max_request: request.len() as u32,
    };
    let mut wire = [0u8; MAX_WIRE];
    let mut send = |uart: &mut Uart, f: &Frame| {
        let n = f.encode(&mut wire);
        uart.write(&wire[..n]);
    };
    send(uart, &Server::<&mut [u8]>::hello(&hello));
    let mut server = Server::new(request, reply);
    let mut deframer = Deframer::new();
    loop {
        let Some(Ok(frame)) = deframer.push(uart.read()) else {
            continue;
        };
        let mut run = |seq: u32, req: &[u8], out: &mut ReplyBuf<'_>| {
            run_request(model, arena, obs, planning, seq, req, out)
        };
        if let Some(answer) = server.handle(&frame, &mut run) {
            send(uart, &answer);
        }
    }
}

/// Runs one reassembled request and writes its replies; any error is one `Error` reply.
fn run_request(
    model: &Result<Model<'_>, structformer_runtime::LoadError>,
    arena: &mut [u8],
    obs: &mut Observation,
    planning: Planning,
    seq: u32,
    req: &[u8],
    out: &mut ReplyBuf<'_>,
) {
    let mut msg: heapless::String<256> = heapless::String::new();
    match decode_host(req, obs) {
        Err(e) => {
            let _ = write!(msg, "bad request: {e}");
        }
        Ok(Host::Ping { seq }) => {
            out.push(&Reply::Pong { seq });
            return;
        }
        Ok(Host::Observe { seq, selection, .. }) => {
            let result = model
                .as_ref()
                .map_err(|e| ObserveError::Model(*e))
                .and_then(|model| {
                    let (clouds, n) = clouds_of(obs);
                    let mut pose = PoseOutput::default();
                    observe(
                        model,
                        arena,
                        &obs.ids[..n],
                        &clouds[..n],
                        &selection,
                        planning,
                        &mut pose,
                    )
                });
            emit_or_error(result, seq, out, &mut msg);
        }
        Ok(Host::Replan {
            seq,
            structure,
            frame,
        }) => {
            let result = model
                .as_ref()
                .map_err(|e| ObserveError::Model(*e))
                .and_then(|model| {
                    let (clouds, n) = clouds_of(obs);
                    let req = Replan {
                        query: &obs.query[..obs.query_len],
                        structure: &structure,
                        frame,
                        placed: &obs.placed[..obs.placed_len],
                    };
                    let mut pose = PoseOutput::default();
                    replan(
                        model,
                        arena,
                        &obs.ids[..n],
                        &clouds[..n],
                        &req,
                        planning,
                        &mut pose,
                    )
                });
            emit_or_error(result, seq, out, &mut msg);
        }
    }
    if !msg.is_empty() {
        out.push(&Reply::Error { seq, message: &msg });
    }
}

/// The observation's clouds as the runtime takes them, and their count.
fn clouds_of(obs: &Observation) -> ([ObjectCloud<'_>; MAX_OBJECTS], usize) {
    let mut clouds = [ObjectCloud {
        xyz: &[],
        rgb: None,
    }; MAX_OBJECTS];
    for (i, c) in clouds.iter_mut().enumerate().take(obs.count) {
        *c = ObjectCloud {
            xyz: obs.xyz(i),
            rgb: obs.rgb(i),
        };
    }
    (clouds, obs.count)
}

/// Writes the replies, or an error message into `msg` (sent by the caller): the handler's
/// own error, or replies longer than the reply buffer.
fn emit_or_error(
    result: Result<firmware_proto::observe::Replies, ObserveError>,
    seq: u32,
    out: &mut ReplyBuf<'_>,
    msg: &mut heapless::String<256>,
) {
    match result {
        Ok(replies) => {
            replies.emit(seq, &mut |r| {
                out.push(r);
            });
            if out.overflowed() {
                out.clear();
                let _ = write!(
                    msg,
                    "replies longer than the firmware's {} byte buffer",
                    MAX_REPLY
                );
            }
        }
        Err(e) => {
            let _ = write!(msg, "{e}");
        }
    }
}

/// The model file's length from the PSRAM header (0 when it does not fit the PSRAM).
fn model_len() -> usize {
    let len = board::word(board::PSRAM) as usize;
    if len > board::PSRAM_LEN - board::MODEL_HEADER {
        0
    } else {
        len
    }
}

/// Golden mode: one line per case, then the stack high-water mark; exits QEMU.
fn golden(
    model: &Result<Model<'_>, structformer_runtime::LoadError>,
    arena: &mut [u8],
    clock: &Clock,
    stack: &Stack,
    uart: &mut Uart,
) -> ! {
    let model = match model {
        Ok(m) => m,
        Err(e) => {
            let _ = writeln!(uart, "error model file: {e}");
            exit(false)
        }
    };
    let words =
        unsafe { core::slice::from_raw_parts(board::CASES as *const u32, board::CASES_LEN / 4) };
    let cases = match Cases::new(words) {
        Ok(c) => c,
        Err(e) => {
            let _ = writeln!(uart, "error {e}");
            exit(false)
        }
    };
    let _ = writeln!(
        uart,
        "model {} bytes arena {} of {} bytes cases {}",
        board::word(board::PSRAM),
        model.arena_bytes(),
        arena.len(),
        cases.len()
    );
    let n = 10_000_000;
    let _ = writeln!(
        uart,
        "calibration {} instructions in {} ticks",
        2 * n as u64,
        board::calibration_ticks(clock, n)
    );
    // the kernels' f16 conversion (the FPU's `vcvtb` here) against the portable reference,
    // on every bit pattern
    let kernels = structformer_runtime::kernels::f16_to_f32;
    let reference = structformer_runtime::kernels::f16_to_f32_reference;
    let differ = (0..=u16::MAX)
        .filter(|&h| kernels(h).to_bits() != reference(h).to_bits())
        .count();
    let _ = writeln!(
        uart,
        "f16 {differ} of 65536 patterns convert differently from the reference"
    );
    let mut poses: [PoseOutput; 8] = Default::default();
    let mut ok = differ == 0;
    for (i, case) in cases.enumerate() {
        let t0 = clock.ticks();
        let r = case.and_then(|c| run_case(model, arena, &c, &mut poses));
        let insns = (clock.ticks() - t0) * board::INSNS_PER_TICK;
        match r {
            Ok(crc) => {
                let _ = writeln!(uart, "case {i} crc {crc:08x} insns {insns}");
            }
            Err(e) => {
                ok = false;
                let _ = writeln!(uart, "case {i} error {e}");
            }
        }
    }
    let _ = writeln!(
        uart,
        "stack {} of {} bytes",
        stack.high_water(),
        stack.size()
    );
    exit(ok)
}

fn exit(ok: bool) -> ! {
    use cortex_m_semihosting::debug;
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    // not reached: the semihosting exit stops the emulator
    #[allow(clippy::empty_loop)]
    loop {}
}

fn fail(why: &str) -> ! {
    let mut u = Uart;
    let _ = writeln!(u, "error {why}");
    exit(false)
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    fail("panic")
}
