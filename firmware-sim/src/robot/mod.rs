//! The Panda arm: its motions and grasps, and how a plan's moves are executed. Its
//! kinematics (modified-DH, damped-least-squares IK, the URDF) are [`crate::kin`], below the
//! world that loads the URDF.
//!
//! - [`arm`]: motions, grasp selection from a point cloud, pick-and-place.
//! - [`execution`]: how the host executes a plan: the order of its moves, and a clear place
//!   for each.

pub mod arm;
pub mod execution;
