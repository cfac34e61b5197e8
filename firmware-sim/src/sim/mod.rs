//! The simulated world: physics, the camera that observes it, and the pictures drawn from it.
//!
//! - [`world`]: the rapier world (table, materials, the URDF arm as a multibody under
//!   joint-motor position control, coupled fingers closing by force, objects).
//! - [`body`]: [`body::ObjectSpec`], an object as the world builds it (primitives, color,
//!   material) and what its material and color are in the world.
//! - [`contacts`]: the contact workarounds the world installs, one module each.
//! - [`tag`]: [`tag::ColliderTag`], what each collider belongs to.
//! - [`camera`]: RGB-D ray-cast camera, segmentation, per-object point clouds.
//! - [`pictures`]: the annotated demo pictures and animation.

pub mod body;
pub mod camera;
pub mod contacts;
pub mod pictures;
pub mod tag;
pub mod world;
