//! The simulated world: physics, the camera that observes it, and the pictures drawn from it.
//!
//! - [`world`]: the rapier world (table, materials, the URDF arm as a multibody under
//!   joint-motor position control, coupled fingers closing by force, objects).
//! - [`camera`]: RGB-D ray-cast camera, segmentation, per-object point clouds.
//! - [`pictures`]: the annotated demo pictures and animation.

pub mod camera;
pub mod pictures;
pub mod world;
