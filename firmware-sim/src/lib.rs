//! Host-side simulator for the StructFormer firmware (issue 5).
//!
//! - [`kin`]: Panda modified-DH kinematics, damped-least-squares IK with joint limits, and
//!   the URDF generated from the same numbers (`assets/panda.urdf`).
//! - [`world`]: the rapier world (table, materials, the URDF arm as a multibody under
//!   joint-motor position control, coupled fingers closing by force, objects).
//! - [`objects`], [`scene`]: the procedural library of the 35 classes; scenes,
//!   instructions (structured tokens + natural language) and physically validated goal
//!   structures with time-reversed initial scenes.
//! - [`camera`]: RGB-D ray-cast camera, segmentation, per-object point clouds.
//! - [`arm`]: motions, grasp selection from a point cloud, pick-and-place.
//! - [`planner`], [`link`]: the `Planner` trait, the oracle, and the postcard + COBS
//!   firmware link. **The model planner plugs in as a [`link::Firmware`] implementation
//!   over `structformer-runtime`, wrapped in [`link::LinkPlanner`]**, and is selected in
//!   `main.rs` (`make_planner`, `PlannerArg::Model`).
//! - [`model_planner`]: that firmware, [`model_planner::RuntimeFirmware`].
//! - [`qemu`]: the same firmware on an emulated Cortex-M7 (`firmware-sim/mcu` under QEMU), hardware in the loop.
//! - [`execution`]: how the host executes a plan: the order of its moves, and a clear place for each.
//! - [`eval`]: episodes, the success criteria; [`pictures`]: the annotated demo pictures and animation.
//! - [`ply_scene`], [`user_plan`]: `plan` on a user's own segmented scene (one PLY file per
//!   object) and a structured instruction, answered in JSON (`docs/plan.md`).
//! - [`instruction_json`]: the JSON form of an English instruction parsed by
//!   `structformer_runtime::language` (`firmware-sim parse`).
//! - [`instructed_scene`]: the scene built for a typed instruction (`demo --instruction`),
//!   with the defaults it applied.
//! - [`datagen`]: `gen-data`, training data in safetensors shards (`DATA.md`).

pub mod arm;
pub mod camera;
pub mod datagen;
pub mod criteria;
pub mod eval;
pub mod execution;
pub mod instructed_scene;
pub mod instruction_json;
pub mod kin;
pub mod link;
pub mod model_planner;
pub mod objects;
pub mod pictures;
pub mod planner;
pub mod ply_scene;
pub mod qemu;
pub mod rng;
pub mod scene;
pub mod user_plan;
pub mod vocab;
pub mod world;

/// The table-top frame of SPEC section 6: robot base at the origin, table surface at z = 0,
/// x forward from the robot, y lateral, z up. Metres.
pub mod frames {
    /// Forward extent of the usable table, metres from the robot base.
    pub const TABLE_X: (f32, f32) = (0.0, 1.0);
    /// Lateral extent of the usable table.
    pub const TABLE_Y: (f32, f32) = (-0.5, 0.5);
    /// Height of the table surface.
    pub const TABLE_Z: f32 = 0.0;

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
