//! Planners: what the robot is told to do from an observation. The `oracle` reads the
//! generator's ground truth; a runtime-backed `model` planner talks to the firmware through
//! [`crate::firmware::link::LinkPlanner`] (its firmware side implements
//! [`crate::firmware::link::Firmware`]).

use crate::task::observation::Observation;
use crate::task::scene::Scenario;
use rapier3d::math::{Pose, Rotation, Vector};
use serde::{Deserialize, Serialize};

/// Where a top-down placement puts an object: only a translation and a turn about the
/// world z axis are possible.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Target {
    /// Place the object frame at (x, y, z) with `yaw` (world frame).
    Pose { x: f32, y: f32, z: f32, yaw: f32 },
    /// Move the object rigidly: turn it by `yaw` about the vertical through `from` (the
    /// centroid of its observed cloud) and carry `from` to `to`. Resolved against the
    /// object's pose at observation time, which is what a real host does when it applies
    /// a relative motion to the grasp it makes (the held object moves with the hand), so
    /// the firmware never needs the object's yaw, which a partial cloud does not reveal.
    Motion {
        from: [f32; 3],
        to: [f32; 3],
        yaw: f32,
    },
}

/// One pick-and-place of the plan.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Move {
    pub object: usize,
    pub target: Target,
}

impl Move {
    /// Target pose of the object frame, given its pose `observed` when the plan was made.
    pub fn target(&self, observed: &Pose) -> Pose {
        match self.target {
            Target::Pose { x, y, z, yaw } => crate::sim::world::pose_xyz_yaw(x, y, z, yaw),
            Target::Motion { from, to, yaw } => {
                let turn = Rotation::from_rotation_z(yaw);
                let p = turn * (observed.translation - Vector::new(from[0], from[1], from[2]))
                    + Vector::new(to[0], to[1], to[2]);
                crate::sim::world::pose_xyz_yaw(
                    p.x,
                    p.y,
                    p.z.max(0.0),
                    crate::sim::world::yaw_of(observed) + yaw,
                )
            }
        }
    }

    /// Whether every number of the move is finite.
    pub fn is_finite(&self) -> bool {
        match self.target {
            Target::Pose { x, y, z, yaw } => [x, y, z, yaw].iter().all(|v| v.is_finite()),
            Target::Motion { from, to, yaw } => {
                from.iter().chain(&to).chain(&[yaw]).all(|v| v.is_finite())
            }
        }
    }
}

/// The plan: selected objects and their placements, in execution order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub selection: Vec<usize>,
    pub moves: Vec<Move>,
}

#[derive(Debug)]
pub enum PlanError {
    Link(String),
    Firmware(String),
    Unsupported(String),
}

impl std::fmt::Display for PlanError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            PlanError::Link(s) => write!(f, "link: {s}"),
            PlanError::Firmware(s) => write!(f, "firmware: {s}"),
            PlanError::Unsupported(s) => write!(f, "{s}"),
        }
    }
}

pub trait Planner {
    fn name(&self) -> &str;
    fn plan(&mut self, obs: &Observation) -> Result<Plan, PlanError>;
    /// After a best-of-B [`Planner::plan`]: the chosen candidate and every candidate's critic
    /// score `[table, collision, support, structure, total]`; `None` for other planners.
    fn last_scores(&self) -> Option<(u32, Vec<[f32; 5]>)> {
        None
    }
    /// After a [`Planner::plan`] over a firmware link: what the link injected, rejected,
    /// retried; `None` for planners without a link.
    fn link_record(&self) -> Option<crate::firmware::link::LinkRecord> {
        None
    }
    /// Closed loop, after some moves of the last [`Planner::plan`] were carried out: the
    /// moves of the objects not yet placed, decoded again with the placed ones where they
    /// are now. `obs` is a new observation of the table; `placed` lists, in the order they
    /// were placed, each placed object and the rigid motion it underwent since the plan's
    /// observation (world frame). `None`: this planner plans once.
    fn replan(
        &mut self,
        _obs: &Observation,
        _placed: &[(usize, Pose)],
    ) -> Option<Result<Plan, PlanError>> {
        None
    }
}

/// Ground-truth planner: the generator's query objects and settled goal poses.
pub struct Oracle {
    plan: Plan,
}

impl Oracle {
    pub fn new(s: &Scenario) -> Self {
        let moves = s
            .query
            .iter()
            .zip(&s.goals)
            .map(|(&i, g)| Move {
                object: i,
                target: Target::Pose {
                    x: g.translation.x,
                    y: g.translation.y,
                    z: g.translation.z,
                    yaw: crate::sim::world::yaw_of(g),
                },
            })
            .collect();
        Oracle {
            plan: Plan {
                selection: s.query.clone(),
                moves,
            },
        }
    }
}

impl Planner for Oracle {
    fn name(&self) -> &str {
        "oracle"
    }
    fn plan(&mut self, _obs: &Observation) -> Result<Plan, PlanError> {
        Ok(self.plan.clone())
    }
}

/// Converts a StructFormer prediction for one object (contract §5: the object's points move
/// as `p' = T_s (R_k (p - c_k) + t_k)`) into a top-down motion: the centroid `c_k` goes to
/// `T_s t_k`, and the object turns by the yaw part of `R_s R_k` (tilts cannot be placed).
/// The arithmetic is `firmware_proto::motion::move_by`, the firmware's (host and Cortex-M).
pub fn move_from_structformer(
    object: usize,
    struct_pose: &[f32; 12],
    obj_pose: &[f32; 12],
    centroid: [f32; 3],
) -> Move {
    let (from, to, yaw) = firmware_proto::motion::move_by(struct_pose, obj_pose, centroid);
    Move {
        object,
        target: Target::Motion { from, to, yaw },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::world::{pose_xyz_yaw, yaw_of};

    #[test]
    fn structformer_pose_conversion_moves_the_centroid_to_the_predicted_place() {
        // structure frame at (0.5, 0.1, 0) turned 90 degrees; object to (0.1, 0, 0.02) in it,
        // turned 30 degrees
        let rs = Rotation::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let m = rapier3d::glamx::Mat3::from_quat(rs);
        let row = |m: &rapier3d::glamx::Mat3, t: [f32; 3]| {
            [
                t[0], t[1], t[2], m.x_axis.x, m.y_axis.x, m.z_axis.x, m.x_axis.y, m.y_axis.y,
                m.z_axis.y, m.x_axis.z, m.y_axis.z, m.z_axis.z,
            ]
        };
        let sp = row(&m, [0.5, 0.1, 0.0]);
        let mk = rapier3d::glamx::Mat3::from_quat(Rotation::from_rotation_z(
            std::f32::consts::FRAC_PI_6,
        ));
        let op = row(&mk, [0.1, 0.0, 0.02]);
        let current = pose_xyz_yaw(0.3, -0.2, 0.0, 0.2);
        let centroid = [0.3, -0.2, 0.01];
        let mv = move_from_structformer(3, &sp, &op, centroid);
        let t = mv.target(&current);
        // centroid goes to T_s * t_k = (0.5, 0.2, 0.02); frame origin is 1 cm below the centroid
        assert!(
            (t.translation.x - 0.5).abs() < 1e-5
                && (t.translation.y - 0.2).abs() < 1e-5
                && (t.translation.z - 0.01).abs() < 1e-5,
            "{t:?}"
        );
        let want_yaw = 0.2 + std::f32::consts::FRAC_PI_2 + std::f32::consts::FRAC_PI_6;
        assert!(
            (yaw_of(&t) - want_yaw).abs() < 1e-4,
            "{} vs {want_yaw}",
            yaw_of(&t)
        );
        // the same motion applied to an object whose frame is off its centroid turns that
        // offset too: a rigid motion, not a placement of the frame
        let off = pose_xyz_yaw(0.32, -0.2, 0.0, 0.2);
        let t2 = mv.target(&off);
        let r =
            Rotation::from_rotation_z(std::f32::consts::FRAC_PI_2 + std::f32::consts::FRAC_PI_6)
                * Vector::new(0.02, 0.0, 0.0);
        assert!(
            (t2.translation.x - (0.5 + r.x)).abs() < 1e-5
                && (t2.translation.y - (0.2 + r.y)).abs() < 1e-5,
            "{t2:?}"
        );
    }
}
