//! The Panda arm: its kinematics, its motions and grasps, and how a plan's moves are executed.
//!
//! - [`kin`]: modified-DH kinematics, damped-least-squares IK with joint limits, and the URDF
//!   generated from the same numbers (`assets/panda.urdf`).
//! - [`arm`]: motions, grasp selection from a point cloud, pick-and-place.
//! - [`execution`]: how the host executes a plan: the order of its moves, and a clear place
//!   for each.

pub mod arm;
pub mod execution;
pub mod kin;
