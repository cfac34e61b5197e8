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

/// What fails in this room outside a plan's exchange (a plan's own failures are
/// [`planner::PlanError`]; a transport reports its failures to the link as text), with the
/// message the command line prints.
#[derive(Debug)]
pub enum FirmwareError {
    /// The model file cannot run as the firmware (networks missing or unequal, arena too
    /// large, not a model file).
    Model(String),
    /// QEMU or the firmware image is missing, or the emulated board cannot take what it is
    /// given or stopped answering.
    Qemu(String),
    /// A `--link-faults` specification cannot be read.
    Faults(String),
    /// A file, directory, process or socket failed: `context: source`.
    Io {
        context: String,
        source: std::io::Error,
    },
}

impl FirmwareError {
    /// An I/O failure on what `context` names (`cannot read PATH`, `QEMU monitor`).
    pub fn io(context: String, source: std::io::Error) -> Self {
        FirmwareError::Io { context, source }
    }
}

impl std::fmt::Display for FirmwareError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FirmwareError::Model(m) | FirmwareError::Qemu(m) | FirmwareError::Faults(m) => {
                f.write_str(m)
            }
            FirmwareError::Io { context, source } => write!(f, "{context}: {source}"),
        }
    }
}

impl std::error::Error for FirmwareError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            FirmwareError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}
