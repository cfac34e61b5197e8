//! The rapier world: table, gravity, materials, the Panda loaded from the committed URDF as a
//! multibody driven by joint motors under position control, and dynamic objects.
//!
//! Contact handling beyond rapier's defaults, each traced to a failure of the oracle:
//! contacts involving cylinders are recomputed every step and put on the cylinder's
//! support line ([`FreshCylinderContacts`]: frozen points made rolling cylinders and
//! bottles wobbling on their rims gain energy and fall), except those of the finger pads
//! (kept points hold objects without creep); rolling resistance ([`ROLLING_RESISTANCE`]);
//! finger-pad contacts that appear centimetres deep out of nothing, EPA artefacts, are
//! dropped ([`PAD_DEPTH_JUMP`]).

use crate::robot::kin;
use crate::task::objects::{material_props, ObjectSpec, Shape};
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

/// User-data tags on colliders (used by the camera's instance segmentation).
pub const TAG_TABLE: u128 = 1 << 64;
pub const TAG_ARM: u128 = 2 << 64;
pub const TAG_OBJECT: u128 = 3 << 64;

/// Arm handles.
pub struct Arm {
    pub multibody_joint: MultibodyJointHandle,
    /// Multibody link ids of joints 1..7.
    pub joint_links: [usize; 7],
    /// Multibody link ids of the two fingers.
    pub finger_links: [usize; 2],
    pub hand_body: RigidBodyHandle,
    pub finger_colliders: Vec<ColliderHandle>,
    pub link_bodies: Vec<RigidBodyHandle>,
}

pub struct SimObject {
    pub spec: ObjectSpec,
    pub body: RigidBodyHandle,
}

pub struct World {
    pub pw: PhysicsWorld,
    pub arm: Arm,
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

/// Tilt of a pose: angle between its z axis and the world z.
pub fn tilt_of(p: &Pose) -> f32 {
    (p.rotation * Vector::Z).z.clamp(-1.0, 1.0).acos()
}

/// Narrow-phase dispatcher that recomputes every contact manifold involving a cylinder at
/// every step (parry's default, otherwise delegated to). parry keeps a manifold's contact
/// points frozen on the bodies while the normal turns less than 1 degree per update, which
/// at 240 Hz covers any cylinder rolling slower than 4.2 rad/s: the frozen point trails the
/// true support point, the normal force acts behind it and speeds the roll up. Measured: a
/// can lying on the table, rolled at 2 rad/s, sped up to 4.2 rad/s in 1.5 s; a bottle put
/// down 3 degrees off upright and turning at 2 rad/s rolled round its rim with the wobble
/// growing until it fell (5 of 6). Recomputing the points (impulses are still carried over
/// for warm starting) removes both.
///
/// Not for the finger pads (`pads`: the addresses of their shapes): a held object must
/// keep its contact points, or static friction creeps: pens and markers held fresh drooped
/// 8 to 19 degrees in the hand within 2 s, held with kept points 0.1.
struct FreshCylinderContacts {
    pads: Vec<usize>,
}

fn shape_addr(g: &dyn rapier3d::parry::shape::Shape) -> usize {
    g as *const dyn rapier3d::parry::shape::Shape as *const () as usize
}

fn involves_cylinder(g1: &dyn rapier3d::parry::shape::Shape, g2: &dyn rapier3d::parry::shape::Shape) -> bool {
    use rapier3d::parry::shape::ShapeType;
    g1.shape_type() == ShapeType::Cylinder || g2.shape_type() == ShapeType::Cylinder
}

mod dispatch {
    use rapier3d::math::{Pose, Real, Vector};
    use rapier3d::parry::query::{
        ClosestPoints, Contact, ContactManifold, ContactManifoldsWorkspace, DefaultQueryDispatcher, NonlinearRigidMotion, PersistentQueryDispatcher,
        QueryDispatcher, ShapeCastHit, ShapeCastOptions, ShapeDistance, ShapeIntersection, Unsupported,
    };
    use rapier3d::parry::query::details::NormalConstraints;
    use rapier3d::parry::shape::Shape;

    /// Moves the points of a contact on a cylinder's side onto the cylinder's support line
    /// for the manifold's normal, so that every normal force passes through the axis. GJK
    /// converges on a curved surface only to a fraction of a degree, and a contact a quarter
    /// of a millimetre off the support line rolls a pen dropped 1 mm onto the table by a few
    /// tenths of a degree (about 0.1 mm at a goal's frame origin).
    fn snap_to_cylinder_side<M, C: Copy>(pos12: &Pose, g1: &dyn Shape, g2: &dyn Shape, m: &mut ContactManifold<M, C>) {
        let side = |c: &rapier3d::parry::shape::Cylinder, n: Vector| -> Option<(f32, f32)> {
            let l = (n.x * n.x + n.z * n.z).sqrt();
            // parry's side feature is used below 60 degrees from the side
            (n.y.abs() < 0.5 && l > 1e-6).then(|| (c.radius * n.x / l, c.radius * n.z / l))
        };
        if let Some(c) = g1.as_cylinder() {
            if let Some((x, z)) = side(c, m.local_n1) {
                for p in m.points.iter_mut() {
                    p.local_p1.x = x;
                    p.local_p1.z = z;
                }
            }
        } else if let Some(c) = g2.as_cylinder() {
            if let Some((x, z)) = side(c, m.local_n2) {
                for p in m.points.iter_mut() {
                    p.local_p2.x = x;
                    p.local_p2.z = z;
                }
            }
        } else {
            return;
        }
        let n1 = m.local_n1;
        for p in m.points.iter_mut() {
            p.dist = (*pos12 * p.local_p2 - p.local_p1).dot(n1);
        }
    }

    impl QueryDispatcher for super::FreshCylinderContacts {
        fn intersection_test(&self, pos12: &Pose, g1: &dyn Shape, g2: &dyn Shape) -> Result<ShapeIntersection, Unsupported> {
            DefaultQueryDispatcher.intersection_test(pos12, g1, g2)
        }
        fn distance(&self, pos12: &Pose, g1: &dyn Shape, g2: &dyn Shape) -> Result<ShapeDistance, Unsupported> {
            DefaultQueryDispatcher.distance(pos12, g1, g2)
        }
        fn contact(&self, pos12: &Pose, g1: &dyn Shape, g2: &dyn Shape, prediction: Real) -> Result<Option<Contact>, Unsupported> {
            DefaultQueryDispatcher.contact(pos12, g1, g2, prediction)
        }
        fn closest_points(&self, pos12: &Pose, g1: &dyn Shape, g2: &dyn Shape, max_dist: Real) -> Result<ClosestPoints, Unsupported> {
            DefaultQueryDispatcher.closest_points(pos12, g1, g2, max_dist)
        }
        fn cast_shapes(&self, pos12: &Pose, vel12: Vector, g1: &dyn Shape, g2: &dyn Shape, options: ShapeCastOptions) -> Result<Option<ShapeCastHit>, Unsupported> {
            DefaultQueryDispatcher.cast_shapes(pos12, vel12, g1, g2, options)
        }
        fn cast_shapes_nonlinear(
            &self,
            m1: &NonlinearRigidMotion,
            g1: &dyn Shape,
            m2: &NonlinearRigidMotion,
            g2: &dyn Shape,
            t0: Real,
            t1: Real,
            stop_at_penetration: bool,
        ) -> Result<Option<ShapeCastHit>, Unsupported> {
            DefaultQueryDispatcher.cast_shapes_nonlinear(m1, g1, m2, g2, t0, t1, stop_at_penetration)
        }
    }

    impl<M: Default + Clone + Send + Sync, C: Default + Copy + Send + Sync> PersistentQueryDispatcher<M, C> for super::FreshCylinderContacts {
        fn contact_manifolds(
            &self,
            pos12: &Pose,
            g1: &dyn Shape,
            g2: &dyn Shape,
            prediction: Real,
            manifolds: &mut Vec<ContactManifold<M, C>>,
            workspace: &mut Option<ContactManifoldsWorkspace>,
        ) -> Result<(), Unsupported> {
            let pad = |g: &dyn Shape| self.pads.contains(&super::shape_addr(g));
            let fresh = super::involves_cylinder(g1, g2) && !pad(g1) && !pad(g2);
            if fresh {
                for m in manifolds.iter_mut() {
                    m.mark_shapes_deformed();
                }
            }
            DefaultQueryDispatcher.contact_manifolds(pos12, g1, g2, prediction, manifolds, workspace)?;
            if fresh {
                for m in manifolds.iter_mut() {
                    snap_to_cylinder_side(pos12, g1, g2, m);
                }
            }
            Ok(())
        }
        fn contact_manifold_convex_convex(
            &self,
            pos12: &Pose,
            g1: &dyn Shape,
            g2: &dyn Shape,
            n1: Option<&dyn NormalConstraints>,
            n2: Option<&dyn NormalConstraints>,
            prediction: Real,
            manifold: &mut ContactManifold<M, C>,
        ) -> Result<(), Unsupported> {
            DefaultQueryDispatcher.contact_manifold_convex_convex(pos12, g1, g2, n1, n2, prediction, manifold)
        }
    }
}

/// Rolling resistance of objects on the table and on each other, as a lever arm (m): the
/// torque against rolling is this times the normal force. Besides being physical (a
/// rigid cylinder rolled on a table stops), it holds off a discretisation artefact: the
/// solver's 8 substeps keep a contact's anchor on the body while it turns, so the normal
/// force on a rolling cylinder acts a fraction of a millimetre behind the support line and
/// speeds the roll up (a can rolled at 2 rad/s reached 2.4 rad/s in 3 s; a bottle wobbling
/// round its rim at 8 degrees kept wobbling for seconds, then fell).
pub const ROLLING_RESISTANCE: f32 = 0.0005;

/// Finger-pad contacts that appear deeper than this (m) within one step are dropped with
/// their manifold. A pad closing by force presses in under 2 mm and a contact deepens by a
/// fraction of a millimetre per step; parry's EPA, though, answers a pad edge passing an
/// object's rim with a contact 15 to 28 mm deep along a diagonal normal, out of nothing
/// (traced at release: 0.25 to 0.4 N s into a 0.1 kg cup or mug, which spun off at
/// 12 rad/s and fell over). Dropping every deep pad contact instead lets a pad that really
/// presses into an object sink through it (seen on caps), hence the jump test.
pub const PAD_DEPTH_JUMP: f32 = 0.005;

/// Physics hooks of the world (called for finger-pad pairs only): see [`PAD_DEPTH_JUMP`].
#[derive(Default)]
struct PadContactFilter {
    /// Step counter and, per pad/object collider pair, the step and depth last given to the
    /// solver.
    state: std::sync::Mutex<(u64, std::collections::HashMap<(u32, u32), (u64, f32)>)>,
}

impl PhysicsHooks for PadContactFilter {
    fn modify_solver_contacts(&self, ctx: &mut ContactModificationContext) {
        let key = (ctx.collider1.into_raw_parts().0, ctx.collider2.into_raw_parts().0);
        let Some(m) = ctx.rigid_mut() else { return };
        let depth = -m.solver_contacts.iter().map(|c| c.dist).fold(0.0f32, f32::min);
        let mut st = self.state.lock().unwrap();
        let step = st.0;
        let prev = match st.1.get(&key) {
            Some(&(s, d)) if s + 1 == step => d,
            _ => 0.0,
        };
        if depth > PAD_DEPTH_JUMP && depth - prev > PAD_DEPTH_JUMP {
            m.solver_contacts.clear();
            // keep the last plausible depth, so that an artefact lasting several steps stays out
            st.1.insert(key, (step, prev));
        } else {
            st.1.insert(key, (step, depth));
        }
    }
}

impl PadContactFilter {
    fn next_step(&self) {
        let mut st = self.state.lock().unwrap();
        st.0 += 1;
        let step = st.0;
        st.1.retain(|_, v| v.0 + 1 >= step);
    }
}

fn shape_pose(shape: &Shape, offset: [f32; 3], yaw: f32) -> (Pose, SharedShape) {
    let t = Vector::new(offset[0], offset[1], offset[2]);
    let ry = Rotation::from_rotation_z(yaw);
    match *shape {
        Shape::Cuboid { hx, hy, hz } => (Pose::from_parts(t, ry), SharedShape::cuboid(hx, hy, hz)),
        Shape::Cylinder { r, hh } => (Pose::from_parts(t, ry * Rotation::from_rotation_x(FRAC_PI_2)), SharedShape::cylinder(hh, r)),
        Shape::LyingCylinder { r, hh } => (Pose::from_parts(t, ry * Rotation::from_rotation_z(FRAC_PI_2)), SharedShape::cylinder(hh, r)),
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
        pw.integration_parameters.normalized_contact_recycle_distance = 0.002;
        // table: 1.6 x 1.4 m slab whose top is z = 0
        let table = pw.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.4, 0.0, -0.05)));
        pw.insert_collider(
            ColliderBuilder::cuboid(0.8, 0.7, 0.05)
                .friction(0.6)
                .collision_groups(InteractionGroups::new(G_TABLE, G_HAND | G_OBJ, InteractionTestMode::And))
                .user_data(TAG_TABLE),
            Some(table),
        );
        let opts = UrdfLoaderOptions {
            make_roots_fixed: true,
            rigid_body_blueprint: RigidBodyBuilder::dynamic().gravity_scale(0.0).can_sleep(false),
            collider_blueprint: ColliderBuilder::default().density(0.0).friction(1.5).friction_combine_rule(CoefficientCombineRule::Max),
            ..Default::default()
        };
        let (robot, _) = UrdfRobot::from_str(kin::PANDA_URDF, opts, std::path::Path::new(".")).expect("panda.urdf loads");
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
                co.set_collision_groups(InteractionGroups::new(g, G_OBJ | if g == G_HAND { G_TABLE } else { Group::NONE }, InteractionTestMode::And));
                co.user_data = TAG_ARM | i as u128;
            }
        }
        let finger_colliders: Vec<ColliderHandle> = handles.links[9].colliders.iter().chain(&handles.links[10].colliders).map(|c| c.handle).collect();
        for h in &finger_colliders {
            pw.colliders[*h].set_active_hooks(ActiveHooks::MODIFY_SOLVER_CONTACTS);
        }
        let pads = finger_colliders.iter().map(|h| shape_addr(pw.colliders[*h].shape())).collect();
        pw.narrow_phase.set_query_dispatcher(FreshCylinderContacts { pads });
        let jh: Vec<MultibodyJointHandle> = handles.joints.iter().map(|j| j.joint.expect("multibody joint")).collect();
        // joints in URDF order: 7 revolute, hand (fixed), 2 fingers
        let link_of = |h: MultibodyJointHandle, pw: &PhysicsWorld| pw.multibody_joints.get(h).map(|(_, l)| l).unwrap();
        let joint_links: [usize; 7] = std::array::from_fn(|i| link_of(jh[i], &pw));
        let finger_links = [link_of(jh[8], &pw), link_of(jh[9], &pw)];
        let arm = Arm { multibody_joint: jh[0], joint_links, finger_links, hand_body: link_bodies[8], finger_colliders, link_bodies };
        // the two fingers are mechanically coupled, as in the Franka hand (a mimic joint)
        {
            let (mb, _) = pw.multibody_joints.get_mut(arm.multibody_joint).unwrap();
            mb.add_dof_coupling(MultibodyDofCoupling { link1: arm.finger_links[0], dof1: 0, axis1: 0, link2: arm.finger_links[1], dof2: 0, axis2: 0, coeff: 1.0, offset: 0.0 });
        }
        let mut w = World { pw, arm, objects: Vec::new(), time: 0.0, steps: 0, hooks: PadContactFilter::default(), recorder: None };
        w.set_arm_configuration(q, kin::FINGER_MAX as f32);
        w.command_arm(q, &[0.0; 7]);
        w.command_gripper(kin::FINGER_MAX as f32, 20.0);
        w
    }

    /// Places the arm at `q` directly (initialisation only: not used during an episode).
    pub fn set_arm_configuration(&mut self, q: &[f64; 7], finger: f32) {
        let (mb, _) = self.pw.multibody_joints.get_mut(self.arm.multibody_joint).unwrap();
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
        let (mb, _) = self.pw.multibody_joints.get(self.arm.multibody_joint).unwrap();
        Self::read_q(mb, &self.arm)
    }

    /// Measured finger positions (m, each).
    pub fn fingers(&self) -> [f32; 2] {
        let (mb, _) = self.pw.multibody_joints.get(self.arm.multibody_joint).unwrap();
        self.arm.finger_links.map(|l| mb.link(l).unwrap().joint.coords()[0])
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
        let (mb, _) = self.pw.multibody_joints.get_mut(self.arm.multibody_joint).unwrap();
        for i in 0..7 {
            let l = mb.link_mut(self.arm.joint_links[i]).unwrap();
            l.joint.data.set_motor(JointAxis::AngX, q[i] as f32, qd[i] as f32, 4000.0, 130.0);
            l.joint.data.set_motor_max_force(JointAxis::AngX, 1e4);
        }
    }

    /// Gripper: each finger driven towards `width_each` with at most `max_force` newtons.
    pub fn command_gripper(&mut self, width_each: f32, max_force: f32) {
        let (mb, _) = self.pw.multibody_joints.get_mut(self.arm.multibody_joint).unwrap();
        for fl in self.arm.finger_links {
            let l = mb.link_mut(fl).unwrap();
            l.joint.data.set_motor_model(JointAxis::LinX, MotorModel::ForceBased);
            l.joint.data.set_motor(JointAxis::LinX, width_each, 0.0, 2000.0, 40.0);
            l.joint.data.set_motor_max_force(JointAxis::LinX, max_force);
        }
    }

    /// Adds an object at `pose` (object frame: footprint centre on its support).
    pub fn add_object(&mut self, spec: &ObjectSpec, pose: Pose) -> usize {
        let (density, friction, restitution) = material_props(&spec.material);
        let idx = self.objects.len();
        let body = self.pw.insert_body(
            RigidBodyBuilder::dynamic().pose(pose).angular_damping(0.2).linear_damping(0.05).user_data(idx as u128),
        );
        for p in &spec.parts {
            let (lp, shape) = shape_pose(&p.shape, p.offset, p.yaw);
            self.pw.insert_collider(
                ColliderBuilder::new(shape)
                    .position(lp)
                    .density(density)
                    .friction(friction)
                    .restitution(restitution)
                    .collision_groups(InteractionGroups::new(G_OBJ, G_OBJ | G_TABLE | G_HAND | G_ARM, InteractionTestMode::And))
                    .user_data(TAG_OBJECT | idx as u128),
                Some(body),
            );
        }
        self.objects.push(SimObject { spec: spec.clone(), body });
        idx
    }

    pub fn object_pose(&self, i: usize) -> Pose {
        *self.pw.bodies[self.objects[i].body].position()
    }

    pub fn object_speed(&self, i: usize) -> (f32, f32) {
        let b = &self.pw.bodies[self.objects[i].body];
        (b.linvel().length(), b.angvel().length())
    }

    /// Rolling resistance (see [`ROLLING_RESISTANCE`]): before each step, every object
    /// touching the table or another object gets an angular impulse against its rolling
    /// (the angular velocity relative to the other body, across the contact normal) of
    /// `ROLLING_RESISTANCE` times the normal impulse of the last step, never reversing it.
    fn resist_rolling(&mut self) {
        let mut kicks: Vec<(RigidBodyHandle, Vector, Vector)> = Vec::new();
        for o in &self.objects {
            let rb = &self.pw.bodies[o.body];
            if rb.is_sleeping() {
                continue;
            }
            for &c in rb.colliders() {
                for pair in self.pw.narrow_phase.contact_pairs_with(c) {
                    let other = if pair.collider1 == c { pair.collider2 } else { pair.collider1 };
                    let ocol = &self.pw.colliders[other];
                    let tag = ocol.user_data & !((1u128 << 64) - 1);
                    // object pairs once, from their first collider
                    if tag == TAG_ARM || (tag == TAG_OBJECT && pair.collider1 != c) {
                        continue;
                    }
                    let ob = ocol.parent().filter(|h| self.pw.bodies[*h].is_dynamic());
                    let w_rel = rb.angvel() - ob.map(|h| self.pw.bodies[h].angvel()).unwrap_or(Vector::ZERO);
                    for m in pair.solver_manifolds() {
                        let j: f32 = m.points.iter().map(|p| p.data.impulse).sum();
                        let n = m.data.normal;
                        let wp = w_rel - n * w_rel.dot(n);
                        let len = wp.length();
                        if j > 0.0 && len > 1e-6 {
                            let imp = -wp / len * (ROLLING_RESISTANCE * j);
                            kicks.push((o.body, imp, wp));
                            if let Some(h) = ob {
                                kicks.push((h, -imp, -wp));
                            }
                        }
                    }
                }
            }
        }
        for (h, imp, wp) in kicks {
            let rb = &mut self.pw.bodies[h];
            rb.apply_torque_impulse(imp, false);
            // resistance stops a roll, it does not reverse it
            let u = wp.normalize();
            let after = rb.angvel();
            let along = after.dot(u);
            if along < 0.0 {
                rb.set_angvel(after - u * along, false);
            }
        }
    }

    pub fn step(&mut self) {
        self.resist_rolling();
        self.hooks.next_step();
        self.pw.step_with_events(&self.hooks, &());
        self.time += DT as f64;
        self.steps += 1;
        if let Some(mut r) = self.recorder.take() {
            r.on_step(self);
            self.recorder = Some(r);
        }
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
        let not_arm = |_: ColliderHandle, co: &Collider| co.user_data & !((1u128 << 64) - 1) != TAG_ARM;
        let qp = self.pw.query_pipeline_with_filter(QueryFilter::default().predicate(&not_arm));
        let ray = Ray::new(Vector::new(x, y, z0), Vector::new(0.0, 0.0, -1.0));
        let (h, t) = qp.cast_ray(&ray, z0 + 0.05, true)?;
        let ud = self.pw.colliders[h].user_data;
        (ud & !((1u128 << 64) - 1) == TAG_OBJECT).then(|| ((ud & 0xffff_ffff) as usize, z0 - t))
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
                let tag = b.user_data & !((1u128 << 64) - 1);
                if tag != TAG_OBJECT && tag != TAG_TABLE {
                    continue;
                }
                if let Ok(Some(ct)) = rapier3d::parry::query::contact(a.position(), a.shape(), b.position(), b.shape(), 0.0) {
                    worst = worst.max(-ct.dist);
                }
            }
        }
        worst
    }
}

/// Converts a kinematics transform to a rapier pose.
pub fn m4_to_pose(m: &kin::M4) -> Pose {
    let mat = rapier3d::glamx::Mat3::from_cols(
        Vector::new(m[0][0] as f32, m[1][0] as f32, m[2][0] as f32),
        Vector::new(m[0][1] as f32, m[1][1] as f32, m[2][1] as f32),
        Vector::new(m[0][2] as f32, m[1][2] as f32, m[2][2] as f32),
    );
    Pose::from_parts(Vector::new(m[0][3] as f32, m[1][3] as f32, m[2][3] as f32), Rotation::from_mat3(&mat).normalize())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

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
                assert!((a.translation - b.translation).length() < 1e-4, "link {link}: {:?} vs {:?}", a.translation, b.translation);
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
            assert!((q[k] - goal[k]).abs() < 2e-3, "joint {k}: {} vs {}", q[k], goal[k]);
        }
        // fingers open under their motor
        let f = w.fingers();
        assert!((f[0] - 0.04).abs() < 2e-3 && (f[1] - 0.04).abs() < 2e-3, "{f:?}");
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

    /// Drops a tall round object 3 cm onto the table (or a box), tilted and turning, as a
    /// release from the gripper can leave it; returns the largest tilt after the first second.
    fn drop_tilted(class: &str, seed: u64, on_box: bool, tilt_deg: f32, angvel: [f32; 3]) -> f32 {
        let mut w = World::new(&kin::Q_HOME);
        let o = crate::task::objects::make(class, "red", *Rng::new(seed).pick(&crate::task::objects::MATERIALS), &mut Rng::new(seed));
        let mut z0 = 0.0;
        if on_box {
            let base = crate::task::objects::make("Box", "blue", "plastic", &mut Rng::new(seed + 100));
            z0 = base.height;
            w.add_object(&base, pose_xyz_yaw(0.5, 0.1, 0.0, 0.2));
        }
        let p = Pose::from_parts(Vector::new(0.5, 0.1, z0 + 0.03), Rotation::from_rotation_x(tilt_deg.to_radians()) * Rotation::from_rotation_z(0.3 * seed as f32));
        let i = w.add_object(&o, p);
        let b = w.objects[i].body;
        w.pw.bodies[b].set_angvel(Vector::new(angvel[0], angvel[1], angvel[2]), true);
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

    #[test]
    fn a_rolling_can_slows_down_and_stops() {
        // frozen contact points sped a can rolled at 2 rad/s up to 4.2 rad/s in 1.5 s; with
        // fresh ones the substeps still sped it up to 2.4 rad/s in 3 s; rolling resistance
        // stops it
        let mut w = World::new(&kin::Q_HOME);
        let o = crate::task::objects::make("Can", "red", "metal", &mut Rng::new(0));
        let r = o.planar_half_extents()[0];
        let i = w.add_object(&o, Pose::from_parts(Vector::new(0.5, 0.0, r + 0.0005), Rotation::from_rotation_y(FRAC_PI_2)));
        let b = w.objects[i].body;
        w.pw.bodies[b].set_angvel(Vector::new(2.0, 0.0, 0.0), true);
        w.pw.bodies[b].set_linvel(Vector::new(0.0, -2.0 * r, 0.0), true);
        let mut out = String::new();
        for _ in 0..6 {
            w.run((0.5 / DT) as usize);
            out += &format!(" {:.3}", w.object_speed(i).1);
        }
        eprintln!("angular speed every 0.5 s:{out}");
        let av = w.object_speed(i).1;
        assert!(av < 0.05, "{av} rad/s");
    }
}
