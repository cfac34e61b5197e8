//! Host-side simulator for the StructFormer firmware: a rapier table-top world with a Panda
//! arm, procedural objects, scenes and instructions, structures, an RGB-D camera, planners
//! (the oracle; the runtime-backed model planner plugs in through [`planner::Planner`] and
//! the firmware message link of [`link`]), and the evaluation.

pub mod arm;
pub mod eval;
pub mod camera;
pub mod kin;
pub mod link;
pub mod objects;
pub mod planner;
pub mod vocab;
pub mod world;
pub mod rng;
pub mod scene;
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
