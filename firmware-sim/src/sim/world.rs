//! The rapier world: table, gravity, materials, the Panda loaded from the committed URDF as a
//! multibody driven by joint motors under position control, and dynamic objects.
//!
//! Contact handling beyond rapier's defaults is in [`crate::sim::contacts`], one module per
//! workaround; colliders carry a [`ColliderTag`]. rapier stays inside: the rest of the
//! simulator reaches the world through its methods.

use super::contacts::{cylinders::FreshCylinderContacts, pads::PadContactFilter, rolling};
use super::tag::ColliderTag;
use crate::kin;
use crate::sim::body::{material_props, ObjectSpec, Shape};
use rapier3d::math::{Pose, Rotation, Vector};
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot};
use std::f32::consts::FRAC_PI_2;

/// Simulation step (s).
pub const DT: f32 = 1.0 / 240.0;

const G_TABLE: Group = Group::GROUP_1;
const G_ARM: Group = Group::GROUP_2;
const G_HAND: Group = Group::GROUP_3;
const G_OBJ: Group = Group::GROUP_4;

/// Arm handles.
struct Arm {
    multibody_joint: MultibodyJointHandle,
    /// Multibody link ids of joints 1..7.
    joint_links: [usize; 7],
    /// Multibody link ids of the two fingers.
    finger_links: [usize; 2],
    finger_colliders: Vec<ColliderHandle>,
    link_bodies: Vec<RigidBodyHandle>,
}

pub struct SimObject {
    pub spec: ObjectSpec,
    body: RigidBodyHandle,
}

pub struct World {
    pw: PhysicsWorld,
    arm: Arm,
    pub objects: Vec<SimObject>,
    pub time: f64,
    pub steps: u64,
    hooks: PadContactFilter,
    /// Renders animation frames while the world steps (demo pictures only; it only reads).
    pub recorder: Option<crate::sim::pictures::Recorder>,
}

pub fn pose_xyz_yaw(x: f32, y: f32, z: f32, yaw: f32) -> Pose {
    Pose::from_parts(Vector::new(x, y, z), Rotation::from_rotation_z(yaw))
}

/// Yaw of a pose (rotation of its x axis in the table plane).
pub fn yaw_of(p: &Pose) -> f32 {
    let x = p.rotation * Vector::X;
    x.y.atan2(x.x)
}

/// Yaw difference of `a` and `b` (rad) for an object of rotational `symmetry` order about z
/// (0: continuous, no yaw error).
pub fn yaw_error(a: f32, b: f32, symmetry: u32) -> f32 {
    if symmetry == 0 {
        return 0.0;
    }
    let period = 2.0 * std::f32::consts::PI / symmetry as f32;
    let d = (a - b).rem_euclid(period);
    d.min(period - d)
}

/// Tilt of a pose: angle between its z axis and the world z.
pub fn tilt_of(p: &Pose) -> f32 {
    (p.rotation * Vector::Z).z.clamp(-1.0, 1.0).acos()
}

/// Tilt of object `spec` at pose `p` as far as its shape shows it: [`tilt_of`], except for
/// an object that rolls about its x axis ([`ObjectSpec::rolls_about_x`]), whose roll is a
/// symmetry of its shape; its tilt is how far that axis leaves the table plane. (A pen put
/// down rolled 11-16 degrees, at its goal, had counted as tipped over: 5 of the 19 oracle
/// failures of seeds 7001 and 7002.)
pub fn object_tilt(p: &Pose, spec: &ObjectSpec) -> f32 {
    if spec.rolls_about_x() {
        (p.rotation * Vector::X).z.abs().clamp(0.0, 1.0).asin()
    } else {
        tilt_of(p)
    }
}

/// The deepest contact distance of a pair (0 or less; negative: penetration).
fn deepest(pair: &ContactPair) -> f32 {
    pair.manifolds()
        .iter()
        .flat_map(|m| m.points.iter())
        .map(|p| p.dist)
        .fold(0.0f32, f32::min)
}

fn shape_pose(shape: &Shape, offset: [f32; 3], yaw: f32) -> (Pose, SharedShape) {
    let t = Vector::new(offset[0], offset[1], offset[2]);
    let ry = Rotation::from_rotation_z(yaw);
    match *shape {
        Shape::Cuboid { hx, hy, hz } => (Pose::from_parts(t, ry), SharedShape::cuboid(hx, hy, hz)),
        Shape::Cylinder { r, hh } => (
            Pose::from_parts(t, ry * Rotation::from_rotation_x(FRAC_PI_2)),
            SharedShape::cylinder(hh, r),
        ),
        Shape::LyingCylinder { r, hh } => (
            Pose::from_parts(t, ry * Rotation::from_rotation_z(FRAC_PI_2)),
            SharedShape::cylinder(hh, r),
        ),
        Shape::Ball { r } => (Pose::from_parts(t, ry), SharedShape::ball(r)),
    }
}

impl World {
    /// A world with the table and the arm at `q` (fingers open).
    pub fn new(q: &[f64; 7]) -> World {
        let mut pw = PhysicsWorld::new();
        pw.gravity = Vector::new(0.0, 0.0, -9.81);
        pw.integration_parameters.dt = DT;
        pw.integration_parameters.num_solver_iterations = 8;
        // stiffer contacts than the default 30 Hz: light objects squeezed by the gripper
        // would otherwise sink centimetres into the finger pads
        pw.integration_parameters.contact_softness.natural_frequency = 100.0;
        // rapier recycles a pair's contact points until it has moved 5 % of its size: a
        // descending hand then keeps pushing on stale points near a cup's rim (10 N through an
        // 8 mm gap, traced), tipping tall round objects. Refresh after 2 mm; stacks at rest
        // still recycle (turning recycling off made towers jitter).
        pw.integration_parameters
            .normalized_contact_recycle_distance = 0.002;
        // table: 1.6 x 1.4 m slab whose top is z = 0
        let table =
            pw.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.4, 0.0, -0.05)));
        pw.insert_collider(
            ColliderBuilder::cuboid(0.8, 0.7, 0.05)
                .friction(0.6)
                .collision_groups(InteractionGroups::new(
                    G_TABLE,
                    G_HAND | G_OBJ,
                    InteractionTestMode::And,
                ))
                .user_data(ColliderTag::Table.encode()),
            Some(table),
        );
        let opts = UrdfLoaderOptions {
            make_roots_fixed: true,
            rigid_body_blueprint: RigidBodyBuilder::dynamic()
                .gravity_scale(0.0)
                .can_sleep(false),
            collider_blueprint: ColliderBuilder::default()
                .density(0.0)
                .friction(1.5)
                .friction_combine_rule(CoefficientCombineRule::Max),
            ..Default::default()
        };
        let (robot, _) = UrdfRobot::from_str(kin::PANDA_URDF, opts, std::path::Path::new("."))
            .expect("panda.urdf loads");
        let handles = robot.insert_using_multibody_joints(
            &mut pw.bodies,
            &mut pw.colliders,
            &mut pw.multibody_joints,
            UrdfMultibodyOptions::DISABLE_SELF_CONTACTS,
        );
        // links: 0..7 = panda_link0..7, 8 = hand, 9/10 = fingers (URDF order)
        let link_bodies: Vec<RigidBodyHandle> = handles.links.iter().map(|l| l.body).collect();
        for (i, l) in handles.links.iter().enumerate() {
            let g = if i >= 8 { G_HAND } else { G_ARM };
            for c in &l.colliders {
                let co = &mut pw.colliders[c.handle];
                co.set_collision_groups(InteractionGroups::new(
                    g,
                    G_OBJ | if g == G_HAND { G_TABLE } else { Group::NONE },
                    InteractionTestMode::And,
                ));
                co.user_data = ColliderTag::Arm(i).encode();
            }
        }
        let finger_colliders: Vec<ColliderHandle> = handles.links[9]
            .colliders
            .iter()
            .chain(&handles.links[10].colliders)
            .map(|c| c.handle)
            .collect();
        for h in &finger_colliders {
            pw.colliders[*h].set_active_hooks(ActiveHooks::MODIFY_SOLVER_CONTACTS);
        }
        pw.narrow_phase
            .set_query_dispatcher(FreshCylinderContacts::new(&pw.colliders));
        let jh: Vec<MultibodyJointHandle> = handles
            .joints
            .iter()
            .map(|j| j.joint.expect("multibody joint"))
            .collect();
        // joints in URDF order: 7 revolute, hand (fixed), 2 fingers
        let link_of = |h: MultibodyJointHandle, pw: &PhysicsWorld| {
            pw.multibody_joints.get(h).map(|(_, l)| l).unwrap()
        };
        let joint_links: [usize; 7] = std::array::from_fn(|i| link_of(jh[i], &pw));
        let finger_links = [link_of(jh[8], &pw), link_of(jh[9], &pw)];
        let arm = Arm {
            multibody_joint: jh[0],
            joint_links,
            finger_links,
            finger_colliders,
            link_bodies,
        };
        // the two fingers are mechanically coupled, as in the Franka hand (a mimic joint)
        {
            let (mb, _) = pw.multibody_joints.get_mut(arm.multibody_joint).unwrap();
            mb.add_dof_coupling(MultibodyDofCoupling {
                link1: arm.finger_links[0],
                dof1: 0,
                axis1: 0,
                link2: arm.finger_links[1],
                dof2: 0,
                axis2: 0,
                coeff: 1.0,
                offset: 0.0,
            });
        }
        let mut w = World {
            pw,
            arm,
            objects: Vec::new(),
            time: 0.0,
            steps: 0,
            hooks: PadContactFilter::default(),
            recorder: None,
        };
        w.set_arm_configuration(q, kin::FINGER_MAX as f32);
        w.command_arm(q, &[0.0; 7]);
        w.command_gripper(kin::FINGER_MAX as f32, 20.0);
        w
    }

    /// Places the arm at `q` directly (initialisation only: not used during an episode).
    pub fn set_arm_configuration(&mut self, q: &[f64; 7], finger: f32) {
        let (mb, _) = self
            .pw
            .multibody_joints
            .get_mut(self.arm.multibody_joint)
            .unwrap();
        let cur = Self::read_q(mb, &self.arm);
        let curf = mb.link(self.arm.finger_links[0]).unwrap().joint.coords()[0];
        let mut disp = vec![0.0f32; mb.ndofs()];
        for i in 0..7 {
            let a = mb.link(self.arm.joint_links[i]).unwrap().assembly_id();
            disp[a] = (q[i] - cur[i]) as f32;
        }
        for fl in self.arm.finger_links {
            let a = mb.link(fl).unwrap().assembly_id();
            disp[a] = finger - curf;
        }
        mb.apply_displacements(&disp);
        mb.generalized_velocity_mut().fill(0.0);
        mb.forward_kinematics(&self.pw.bodies, false);
        mb.update_rigid_bodies(&mut self.pw.bodies, true);
    }

    fn read_q(mb: &Multibody, arm: &Arm) -> [f64; 7] {
        std::array::from_fn(|i| mb.link(arm.joint_links[i]).unwrap().joint.coords()[3] as f64)
    }

    /// Measured joint positions.
    pub fn arm_q(&self) -> [f64; 7] {
        let (mb, _) = self
            .pw
            .multibody_joints
            .get(self.arm.multibody_joint)
            .unwrap();
        Self::read_q(mb, &self.arm)
    }

    /// Measured finger positions (m, each).
    pub fn fingers(&self) -> [f32; 2] {
        let (mb, _) = self
            .pw
            .multibody_joints
            .get(self.arm.multibody_joint)
            .unwrap();
        self.arm
            .finger_links
            .map(|l| mb.link(l).unwrap().joint.coords()[0])
    }

    /// Pose of a link body.
    pub fn link_pose(&self, i: usize) -> Pose {
        *self.pw.bodies[self.arm.link_bodies[i]].position()
    }

    /// Tool-centre-point pose from the simulated hand.
    pub fn tcp_pose(&self) -> Pose {
        self.link_pose(8) * Pose::from_translation(Vector::new(0.0, 0.0, kin::TCP_D as f32))
    }

    /// Position-control set points for the seven joints (with feed-forward velocity).
    pub fn command_arm(&mut self, q: &[f64; 7], qd: &[f64; 7]) {
        let (mb, _) = self
            .pw
            .multibody_joints
            .get_mut(self.arm.multibody_joint)
            .unwrap();
        for i in 0..7 {
            let l = mb.link_mut(self.arm.joint_links[i]).unwrap();
            l.joint
                .data
                .set_motor(JointAxis::AngX, q[i] as f32, qd[i] as f32, 4000.0, 130.0);
            l.joint.data.set_motor_max_force(JointAxis::AngX, 1e4);
        }
    }

    /// Gripper: each finger driven towards `width_each` with at most `max_force` newtons.
    pub fn command_gripper(&mut self, width_each: f32, max_force: f32) {
        let (mb, _) = self
            .pw
            .multibody_joints
            .get_mut(self.arm.multibody_joint)
            .unwrap();
        for fl in self.arm.finger_links {
            let l = mb.link_mut(fl).unwrap();
            l.joint
                .data
                .set_motor_model(JointAxis::LinX, MotorModel::ForceBased);
            l.joint
                .data
                .set_motor(JointAxis::LinX, width_each, 0.0, 2000.0, 40.0);
            l.joint.data.set_motor_max_force(JointAxis::LinX, max_force);
        }
    }

    /// Adds an object at `pose` (object frame: footprint centre on its support).
    pub fn add_object(&mut self, spec: &ObjectSpec, pose: Pose) -> usize {
        let (density, friction, restitution) = material_props(&spec.material);
        let idx = self.objects.len();
        let body = self.pw.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(pose)
                .angular_damping(0.2)
                .linear_damping(0.05)
                .user_data(idx as u128),
        );
        for p in &spec.parts {
            let (lp, shape) = shape_pose(&p.shape, p.offset, p.yaw);
            self.pw.insert_collider(
                ColliderBuilder::new(shape)
                    .position(lp)
                    .density(density)
                    .friction(friction)
                    .restitution(restitution)
                    .collision_groups(InteractionGroups::new(
                        G_OBJ,
                        G_OBJ | G_TABLE | G_HAND | G_ARM,
                        InteractionTestMode::And,
                    ))
                    .user_data(ColliderTag::Object(idx).encode()),
                Some(body),
            );
        }
        self.objects.push(SimObject {
            spec: spec.clone(),
            body,
        });
        idx
    }

    pub fn object_pose(&self, i: usize) -> Pose {
        *self.pw.bodies[self.objects[i].body].position()
    }

    pub fn object_speed(&self, i: usize) -> (f32, f32) {
        let b = &self.pw.bodies[self.objects[i].body];
        (b.linvel().length(), b.angvel().length())
    }

    /// Sets object `i`'s angular velocity (rad/s), waking it.
    pub fn set_object_angvel(&mut self, i: usize, w: Vector) {
        self.pw.bodies[self.objects[i].body].set_angvel(w, true);
    }

    /// Sets object `i`'s linear velocity (m/s), waking it.
    pub fn set_object_linvel(&mut self, i: usize, v: Vector) {
        self.pw.bodies[self.objects[i].body].set_linvel(v, true);
    }

    pub fn step(&mut self) {
        rolling::resist_rolling(&mut self.pw, self.objects.iter().map(|o| o.body));
        self.hooks.next_step();
        self.pw.step_with_events(&self.hooks, &());
        self.time += DT as f64;
        self.steps += 1;
        if let Some(mut r) = self.recorder.take() {
            r.on_step(self);
            self.recorder = Some(r);
        }
    }

    /// Active contacts that involve an arm collider: (tag, tag, deepest distance), for tracing
    /// a hand that stopped short of its set point.
    pub fn arm_contacts(&self) -> Vec<(Option<ColliderTag>, Option<ColliderTag>, f32)> {
        let mut out = Vec::new();
        for pair in self.pw.narrow_phase.contact_pairs() {
            if !pair.has_any_active_contact() {
                continue;
            }
            let a = ColliderTag::of(&self.pw.colliders[pair.collider1]);
            let b = ColliderTag::of(&self.pw.colliders[pair.collider2]);
            if matches!(a, Some(ColliderTag::Arm(_))) || matches!(b, Some(ColliderTag::Arm(_))) {
                let depth = deepest(pair);
                out.push((a, b, depth));
            }
        }
        out
    }

    /// Steps `n` times.
    pub fn run(&mut self, n: usize) {
        for _ in 0..n {
            self.step();
        }
    }

    /// A straight-down ray from `(x, y, z0)` that ignores the arm: the object index and the
    /// height of the first object hit, or `None` (table or nothing). The depth camera at
    /// the wrist of [`crate::robot::arm`] is made of these.
    pub fn cast_down(&self, x: f32, y: f32, z0: f32) -> Option<(usize, f32)> {
        let not_arm = |_: ColliderHandle, co: &Collider| {
            !matches!(ColliderTag::of(co), Some(ColliderTag::Arm(_)))
        };
        let qp = self
            .pw
            .query_pipeline_with_filter(QueryFilter::default().predicate(&not_arm));
        let ray = Ray::new(Vector::new(x, y, z0), Vector::new(0.0, 0.0, -1.0));
        let (h, t) = qp.cast_ray(&ray, z0 + 0.05, true)?;
        match ColliderTag::of(&self.pw.colliders[h]) {
            Some(ColliderTag::Object(i)) => Some((i, z0 - t)),
            _ => None,
        }
    }

    /// Ray casts against every collider of the world, each hit with its collider's tag.
    pub fn rays(&self) -> Rays<'_> {
        Rays {
            qp: self.pw.query_pipeline(),
            colliders: &self.pw.colliders,
        }
    }

    /// Object `i`'s contact pairs that touch now, each with the other collider.
    fn active_pairs(&self, i: usize) -> impl Iterator<Item = (&Collider, &ContactPair)> + '_ {
        self.pw.bodies[self.objects[i].body]
            .colliders()
            .iter()
            .flat_map(move |c| {
                self.pw
                    .narrow_phase
                    .contact_pairs_with(*c)
                    .filter(|pair| pair.has_any_active_contact())
                    .map(move |pair| {
                        let other = if pair.collider1 == *c {
                            pair.collider2
                        } else {
                            pair.collider1
                        };
                        (&self.pw.colliders[other], pair)
                    })
            })
    }

    /// Object `i`'s active contacts: the other collider's tag, the deepest point's signed
    /// distance (m, negative when penetrating) and the other collider's position.
    pub fn contacts_of(&self, i: usize) -> Vec<(Option<ColliderTag>, f32, Vector)> {
        self.active_pairs(i)
            .map(|(other, pair)| {
                (
                    ColliderTag::of(other),
                    deepest(pair),
                    other.position().translation,
                )
            })
            .collect()
    }

    /// The objects that object `i` touches with a contact whose normal is within 45 degrees
    /// of vertical: those it rests on, or that rest on it (not those it only presses
    /// sideways, as a neighbour in a circle).
    pub fn stacked_contacts(&self, i: usize) -> Vec<usize> {
        let mut out = Vec::new();
        for (other, pair) in self.active_pairs(i) {
            let Some(ColliderTag::Object(k)) = ColliderTag::of(other) else {
                continue;
            };
            let vertical = pair.manifolds().iter().any(|m| {
                !m.points.is_empty() && m.data.normal.z.abs() > std::f32::consts::FRAC_1_SQRT_2
            });
            if vertical && !out.contains(&k) {
                out.push(k);
            }
        }
        out
    }

    /// Whether both fingers touch object `i`.
    pub fn fingers_touch(&self, i: usize) -> bool {
        let body = self.objects[i].body;
        let cols: Vec<ColliderHandle> = self.pw.bodies[body].colliders().to_vec();
        let mut touched = [false; 2];
        for (k, fc) in self.arm.finger_colliders.iter().enumerate() {
            for c in &cols {
                if let Some(p) = self.pw.contact_pair(*fc, *c) {
                    if p.has_any_active_contact() {
                        touched[k.min(1)] = true;
                    }
                }
            }
        }
        touched[0] && touched[1]
    }

    /// Deepest penetration between object `i` and any other object or the table (m, >= 0),
    /// from exact shape queries at the current poses (not the solver's contact cache).
    pub fn max_penetration(&self, i: usize) -> f32 {
        let body = self.objects[i].body;
        let mut worst = 0.0f32;
        for c in self.pw.bodies[body].colliders() {
            let a = &self.pw.colliders[*c];
            for (h, b) in self.pw.colliders.iter() {
                if b.parent() == Some(body) || h == *c {
                    continue;
                }
                if !matches!(
                    ColliderTag::of(b),
                    Some(ColliderTag::Object(_) | ColliderTag::Table)
                ) {
                    continue;
                }
                if let Ok(Some(ct)) = rapier3d::parry::query::contact(
                    a.position(),
                    a.shape(),
                    b.position(),
                    b.shape(),
                    0.0,
                ) {
                    worst = worst.max(-ct.dist);
                }
            }
        }
        worst
    }
}

/// Ray casts against the world ([`World::rays`]).
pub struct Rays<'a> {
    qp: QueryPipeline<'a>,
    colliders: &'a ColliderSet,
}

impl Rays<'_> {
    /// The first hit along `ray` within `max_toi` (solid shapes): its collider's tag and the
    /// distance along the ray (in units of the ray's direction).
    pub fn cast(&self, ray: &Ray, max_toi: f32) -> Option<(Option<ColliderTag>, f32)> {
        let (h, t) = self.qp.cast_ray(ray, max_toi, true)?;
        Some((ColliderTag::of(&self.colliders[h]), t))
    }

    /// As [`Rays::cast`], with the surface normal at the hit.
    pub fn cast_with_normal(
        &self,
        ray: &Ray,
        max_toi: f32,
    ) -> Option<(Option<ColliderTag>, RayIntersection)> {
        let (h, hit) = self.qp.cast_ray_and_get_normal(ray, max_toi, true)?;
        Some((ColliderTag::of(&self.colliders[h]), hit))
    }
}

/// Converts a kinematics transform to a rapier pose.
pub fn m4_to_pose(m: &kin::M4) -> Pose {
    let mat = Mat3::from_cols(
        Vector::new(m[0][0] as f32, m[1][0] as f32, m[2][0] as f32),
        Vector::new(m[0][1] as f32, m[1][1] as f32, m[2][1] as f32),
        Vector::new(m[0][2] as f32, m[1][2] as f32, m[2][2] as f32),
    );
    Pose::from_parts(
        Vector::new(m[0][3] as f32, m[1][3] as f32, m[2][3] as f32),
        Rotation::from_mat3(&mat).normalize(),
    )
}

/// A pose in StructFormer's 12 numbers, `x, y, z, R00..R22` (row-major): the inverse of
/// [`pose_from12`].
pub fn pose_to12(p: &Pose) -> [f32; 12] {
    let m = Mat3::from_quat(p.rotation);
    let t = p.translation;
    [
        t.x, t.y, t.z, m.x_axis.x, m.y_axis.x, m.z_axis.x, m.x_axis.y, m.y_axis.y, m.z_axis.y,
        m.x_axis.z, m.y_axis.z, m.z_axis.z,
    ]
}

/// A pose as StructFormer writes it: `x, y, z, R00..R22` (row-major).
pub fn pose_from12(p: &[f32; 12]) -> Pose {
    let m = Mat3::from_cols(
        Vector::new(p[3], p[6], p[9]),
        Vector::new(p[4], p[7], p[10]),
        Vector::new(p[5], p[8], p[11]),
    );
    Pose::from_parts(
        Vector::new(p[0], p[1], p[2]),
        Rotation::from_mat3(&m).normalize(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn a_pen_rolled_about_its_axis_is_not_tilted_but_a_box_is() {
        let mut r = Rng::new(5);
        let pen = crate::task::objects::make("Pen", "red", "plastic", &mut r);
        let bx = crate::task::objects::make("Box", "red", "plastic", &mut r);
        let flashlight = crate::task::objects::make("Flashlight", "red", "plastic", &mut r);
        assert!(pen.rolls_about_x() && !bx.rolls_about_x());
        // its head is wider than its body: the axes differ, so a roll shows
        assert!(!flashlight.rolls_about_x());
        let deg = |a: f32| a.to_degrees();
        let at = |rot: Rotation| {
            Pose::from_parts(
                Vector::new(0.5, 0.0, 0.01),
                Rotation::from_rotation_z(0.7) * rot,
            )
        };
        let rolled = at(Rotation::from_rotation_x(0.5));
        let pitched = at(Rotation::from_rotation_y(0.5));
        assert!(deg(object_tilt(&rolled, &pen)) < 1e-3);
        assert!((deg(object_tilt(&pitched, &pen)) - deg(0.5)).abs() < 1e-3);
        assert!((deg(object_tilt(&rolled, &bx)) - deg(0.5)).abs() < 1e-3);
        assert!((deg(object_tilt(&rolled, &flashlight)) - deg(0.5)).abs() < 1e-3);
    }

    #[test]
    fn urdf_fk_in_rapier_equals_modified_dh_fk() {
        let mut r = Rng::new(21);
        let mut w = World::new(&kin::Q_HOME);
        for _ in 0..20 {
            let q: [f64; 7] = std::array::from_fn(|k| r.uniform(kin::Q_MIN[k], kin::Q_MAX[k]));
            w.set_arm_configuration(&q, 0.02);
            let got = w.arm_q();
            for k in 0..7 {
                assert!((got[k] - q[k]).abs() < 1e-5, "joint {k}");
            }
            let frames = kin::fk_frames(&q);
            for (link, fr) in [(1usize, 0usize), (2, 1), (3, 2), (4, 3), (7, 6), (8, 8)] {
                let a = w.link_pose(link);
                let b = m4_to_pose(&frames[fr]);
                assert!(
                    (a.translation - b.translation).length() < 1e-4,
                    "link {link}: {:?} vs {:?}",
                    a.translation,
                    b.translation
                );
                let d = a.rotation.inverse() * b.rotation;
                let ang = 2.0 * d.xyz().length().min(1.0).asin();
                assert!(ang < 1e-3, "link {link} rotation off by {ang}");
            }
            let tcp = w.tcp_pose();
            let b = m4_to_pose(&frames[9]);
            assert!((tcp.translation - b.translation).length() < 1e-4);
        }
    }

    #[test]
    fn joint_motors_hold_and_track_position_targets() {
        let mut w = World::new(&kin::Q_HOME);
        let mut goal = kin::Q_HOME;
        goal[0] += 0.3;
        goal[3] += 0.2;
        goal[5] -= 0.2;
        w.command_arm(&goal, &[0.0; 7]);
        w.run(480);
        let q = w.arm_q();
        for k in 0..7 {
            assert!(
                (q[k] - goal[k]).abs() < 2e-3,
                "joint {k}: {} vs {}",
                q[k],
                goal[k]
            );
        }
        // fingers open under their motor
        let f = w.fingers();
        assert!(
            (f[0] - 0.04).abs() < 2e-3 && (f[1] - 0.04).abs() < 2e-3,
            "{f:?}"
        );
    }

    #[test]
    fn an_object_settles_on_the_table() {
        let mut w = World::new(&kin::Q_HOME);
        let o = crate::task::objects::make("Can", "red", "metal", &mut Rng::new(1));
        let i = w.add_object(&o, pose_xyz_yaw(0.5, 0.1, 0.01, 0.3));
        w.run(240);
        let p = w.object_pose(i);
        assert!(p.translation.z.abs() < 2e-3, "{:?}", p.translation);
        assert!(tilt_of(&p) < 0.01);
    }

    #[test]
    fn a_box_on_another_is_a_stacked_contact_and_a_box_beside_it_is_not() {
        let mut w = World::new(&kin::Q_HOME);
        let bx =
            |c: &str, seed| crate::task::objects::make("Box", c, "plastic", &mut Rng::new(seed));
        let (a, b, c) = (bx("red", 1), bx("blue", 2), bx("green", 3));
        let ia = w.add_object(&a, pose_xyz_yaw(0.5, 0.0, 0.0, 0.0));
        let ib = w.add_object(&b, pose_xyz_yaw(0.5, 0.0, a.height + 0.002, 0.0));
        // pressed against a's +x side: a's far face and c's near face overlap by 1 mm
        let reach = |o: &ObjectSpec, sign: f32| {
            o.parts
                .iter()
                .map(|p| sign * p.offset[0] + p.half_extents()[0])
                .fold(0.0, f32::max)
        };
        let ic = w.add_object(
            &c,
            pose_xyz_yaw(
                0.5 + reach(&a, 1.0) + reach(&c, -1.0) - 0.001,
                0.0,
                0.0,
                0.0,
            ),
        );
        w.run(120);
        let touches = |i, k| {
            w.contacts_of(i)
                .iter()
                .any(|(t, _, _)| *t == Some(ColliderTag::Object(k)))
        };
        assert!(
            touches(ia, ib) && touches(ia, ic),
            "the boxes must touch for the test to mean anything"
        );
        assert_eq!(w.stacked_contacts(ib), vec![ia]);
        assert_eq!(w.stacked_contacts(ic), Vec::<usize>::new());
        assert_eq!(w.stacked_contacts(ia), vec![ib]);
    }

    /// Drops a tall round object 3 cm onto the table (or a box), tilted and turning, as a
    /// release from the gripper can leave it; returns the largest tilt after the first second.
    fn drop_tilted(class: &str, seed: u64, on_box: bool, tilt_deg: f32, angvel: [f32; 3]) -> f32 {
        let mut w = World::new(&kin::Q_HOME);
        let o = crate::task::objects::make(
            class,
            "red",
            Rng::new(seed).pick::<&str>(&crate::task::objects::MATERIALS),
            &mut Rng::new(seed),
        );
        let mut z0 = 0.0;
        if on_box {
            let base =
                crate::task::objects::make("Box", "blue", "plastic", &mut Rng::new(seed + 100));
            z0 = base.height;
            w.add_object(&base, pose_xyz_yaw(0.5, 0.1, 0.0, 0.2));
        }
        let p = Pose::from_parts(
            Vector::new(0.5, 0.1, z0 + 0.03),
            Rotation::from_rotation_x(tilt_deg.to_radians())
                * Rotation::from_rotation_z(0.3 * seed as f32),
        );
        let i = w.add_object(&o, p);
        w.set_object_angvel(i, Vector::new(angvel[0], angvel[1], angvel[2]));
        let mut worst = 0.0f32;
        for k in 0..(4.0 / DT) as usize {
            w.step();
            if k > 240 {
                worst = worst.max(tilt_of(&w.object_pose(i)).to_degrees());
            }
        }
        worst
    }

    #[test]
    fn a_bottle_put_down_tilted_and_turning_settles_upright() {
        // before contacts involving cylinders were recomputed every step, 5 of these 6
        // rolled round their rims with a growing wobble and fell within 3 s
        for seed in 0..6 {
            let t = drop_tilted("Bottle", seed, false, 3.0, [0.0, 2.0, 0.0]);
            assert!(t < 5.0, "seed {seed}: tilted {t:.1} degrees");
        }
    }
}
