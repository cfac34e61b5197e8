//! The firmware boundary: planners, the checked and chunked link, and the firmware behind it.
//!
//! - [`planner`]: the `Planner` trait and the oracle.
//! - [`link`]: the firmware link (CRC-32 frames of at most 255 payload bytes, retries,
//!   resets, fault injection). **The model planner plugs in as a [`link::Firmware`]
//!   implementation over `structformer-runtime`, wrapped in
//!   [`link::LinkPlanner`]**, and is selected in `main.rs` (`make_planner`,
//!   `PlannerArg::Model`).
//! - [`model_planner`]: that firmware, [`model_planner::RuntimeFirmware`].
//! - [`qemu`]: the same firmware on an emulated Cortex-M7 (`firmware-sim/mcu` under QEMU),
//!   hardware in the loop.

pub mod link;
pub mod model_planner;
pub mod planner;
pub mod qemu;
