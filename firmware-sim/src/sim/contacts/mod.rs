//! Contact handling beyond rapier's defaults, each traced to a failure of the oracle, each in
//! its own module with tests that target it:
//!
//! - [`cylinders`]: contacts involving cylinders are recomputed every step and put on the
//!   cylinder's support line (frozen points made rolling cylinders and bottles wobbling on
//!   their rims gain energy and fall), except those of the finger pads (kept points hold
//!   objects without creep); a pressing pad contact whose recomputation turns its normal by
//!   more than 30 degrees is recomputed cold (parry's GJK, warm-started from the old normal,
//!   answered a pad pressing a plate's side with the rim, 0.7 mm apart, and the plate was
//!   thrown at a release).
//! - [`rolling`]: rolling resistance ([`rolling::ROLLING_RESISTANCE`]).
//! - [`pads`]: finger-pad contacts that appear centimetres deep out of nothing, EPA
//!   artefacts, are dropped ([`pads::PAD_DEPTH_JUMP`]).

pub mod cylinders;
pub mod pads;
pub mod rolling;
