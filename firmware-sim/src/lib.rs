//! Host-side simulator for the StructFormer firmware.
//!
//! The source is grouped in rooms, in layers: each room imports only from its own layer and
//! those below it (`tests/layering.rs` checks every `crate::` path outside test modules).
//! Bottom first:
//!
//! 1. Foundations: [`rng`] (the deterministic random numbers), [`frames`] (the table-top
//!    frame), [`kin`] (the Panda's kinematics and URDF), [`shard`] (slices of a run); above
//!    them [`sim`], the physics world with the objects it is given ([`sim::body`]), the RGB-D
//!    camera and the demo pictures.
//! 2. [`robot`]: the Panda's motions and grasps, and plan execution.
//! 3. [`task`]: objects, scenes, instructions, what a planner observes of a scene, success
//!    criteria and training data.
//! 4. [`firmware`]: the planners, the checked, chunked firmware link and the firmware behind it
//!    (in-process or on an emulated Cortex-M7).
//! 5. [`eval`] (episodes and their results) and [`campaign`] (evaluations on many threads
//!    and machines); on top of everything the command line (`main.rs`) and the other
//!    binaries (`bin/`).
//!
//! A type both sides of a boundary need lives in the lower room: the planner's
//! [`task::observation::Observation`] is the task's, the demo's
//! [`sim::pictures::Pictures`] the pictures', not the evaluation's.
//!
//! A room reports its failures with its own error type, whose message is what the command
//! line prints: [`shard::ShardError`], [`sim::SimError`], [`task::TaskError`],
//! [`firmware::FirmwareError`] (a plan's own failures: [`firmware::planner::PlanError`]) and
//! [`campaign::CampaignError`].

pub mod campaign;
pub mod eval;
pub mod firmware;
pub mod kin;
pub mod rng;
pub mod robot;
pub mod shard;
pub mod sim;
pub mod task;

/// The table-top frame of contract §6: robot base at the origin, table surface at z = 0,
/// x forward from the robot, y lateral, z up. Metres.
pub mod frames {
    /// Forward extent of the usable table, metres from the robot base.
    pub const TABLE_X: (f32, f32) = (0.0, 1.0);
    /// Lateral extent of the usable table.
    pub const TABLE_Y: (f32, f32) = (-0.5, 0.5);

    /// Whether a point lies over the usable table surface.
    pub fn over_table(x: f32, y: f32) -> bool {
        (TABLE_X.0..=TABLE_X.1).contains(&x) && (TABLE_Y.0..=TABLE_Y.1).contains(&y)
    }
}

#[cfg(test)]
mod tests {
    use super::frames::*;

    #[test]
    fn table_bounds_are_inclusive_and_exclusive_outside() {
        assert!(over_table(0.0, -0.5) && over_table(1.0, 0.5) && over_table(0.5, 0.0));
        assert!(!over_table(-0.01, 0.0) && !over_table(0.5, 0.51) && !over_table(f32::NAN, 0.0));
    }
}
