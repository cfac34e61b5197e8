//! The firmware's side of the simulator link, written once for the host and the Cortex-M
//! firmware (`firmware-sim/mcu`): `no_std`, no allocator.
//!
//! - [`cobs`]: COBS framing on slices over the `cobs` crate.
//! - [`frame`]: the link's frames (header, at most 255 payload bytes, CRC-32), their check
//!   and the deframer.
//! - [`link`]: the firmware's end of the protocol: chunked requests reassembled into a fixed
//!   buffer, run once per `seq`, replies kept for the host to fetch.
//! - [`wire`]: decoding `HostMsg` into caller-owned buffers and the borrowed reply messages
//!   (postcard bytes identical to `firmware_sim::link::FirmwareMsg`).
//! - [`motion`]: predicted poses to the relative arm motion the firmware sends.
//! - [`observe`]: the whole `Observe` handler (runtime call, replies) both sides run.
//! - [`cases`]: golden cases packed for the firmware and the output digest.
#![no_std]

#[cfg(feature = "alloc")]
extern crate alloc;

pub mod cases;
pub mod cobs;
pub mod frame;
pub mod link;
pub mod motion;
pub mod observe;
pub mod wire;
