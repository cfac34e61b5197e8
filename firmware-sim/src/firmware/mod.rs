//! The firmware boundary: planners, the postcard + COBS link, and the firmware behind it.
//!
//! - [`planner`]: the `Planner` trait and the oracle.
//! - [`link`]: the postcard + COBS firmware link. **The model planner plugs in as a
//!   [`link::Firmware`] implementation over `structformer-runtime`, wrapped in
//!   [`link::LinkPlanner`]**, and is selected in `main.rs` (`make_planner`,
//!   `PlannerArg::Model`).
//! - [`model_planner`]: that firmware, [`model_planner::RuntimeFirmware`].
//! - [`qemu`]: the same firmware on an emulated Cortex-M7 (`firmware-sim/mcu` under QEMU),
//!   hardware in the loop.

pub mod link;
pub mod model_planner;
pub mod planner;
pub mod qemu;
