//! Contact handling beyond rapier's defaults, each traced to a failure of the oracle, each in
//! its own module with tests that target it:
//!
//! - [`cylinders`]: contacts involving cylinders are recomputed every step and put on the
//!   cylinder's support line (frozen points made rolling cylinders and bottles wobbling on
//!   their rims gain energy and fall), except those of the finger pads (kept points hold
//!   objects without creep).
//! - [`rolling`]: rolling resistance ([`rolling::ROLLING_RESISTANCE`]).
//! - [`pads`]: finger-pad contacts that appear centimetres deep out of nothing, EPA
//!   artefacts, are dropped ([`pads::PAD_DEPTH_JUMP`]).

pub mod cylinders;
pub mod pads;
pub mod rolling;
