//! Contacts involving cylinders, recomputed every step and put on the cylinder's support
//! line ([`FreshCylinderContacts`], the world's narrow-phase dispatcher).

use crate::sim::tag::ColliderTag;
use rapier3d::geometry::ColliderSet;
use rapier3d::math::{Pose, Real, Vector};
use rapier3d::parry::query::details::NormalConstraints;
use rapier3d::parry::query::{
    ClosestPoints, Contact, ContactManifold, ContactManifoldsWorkspace, DefaultQueryDispatcher,
    NonlinearRigidMotion, PersistentQueryDispatcher, QueryDispatcher, ShapeCastHit,
    ShapeCastOptions, ShapeDistance, ShapeIntersection, Unsupported,
};
use rapier3d::parry::shape::{Shape, ShapeType};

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
/// Not for the finger pads: a held object must keep its contact points, or static friction
/// creeps: pens and markers held fresh drooped 8 to 19 degrees in the hand within 2 s, held
/// with kept points 0.1. parry's dispatcher is handed shapes, not colliders, so the pads are
/// known by their shared shapes, taken from the colliders tagged as pads
/// ([`ColliderTag::is_pad`]) when the world is built ([`FreshCylinderContacts::new`]).
/// A pad's pressing contact whose recomputation flips its normal is computed again, cold
/// (`flipped`): warm-started GJK can lose a held object's side to its rim.
pub struct FreshCylinderContacts {
    /// The pads' shapes (their `SharedShape`s' addresses, fixed while the world lives).
    pads: Vec<usize>,
}

impl FreshCylinderContacts {
    /// The dispatcher for a world whose colliders are `colliders`: the pads are those tagged
    /// as pads.
    pub fn new(colliders: &ColliderSet) -> FreshCylinderContacts {
        let pads = colliders
            .iter()
            .filter(|(_, c)| ColliderTag::of(c).is_some_and(ColliderTag::is_pad))
            .map(|(_, c)| shape_id(c.shape()))
            .collect();
        FreshCylinderContacts { pads }
    }

    fn is_pad(&self, g: &dyn Shape) -> bool {
        self.pads.contains(&shape_id(g))
    }
}

/// The identity of a collider's shape as the dispatcher sees it.
fn shape_id(g: &dyn Shape) -> usize {
    g as *const dyn Shape as *const () as usize
}

fn involves_cylinder(g1: &dyn Shape, g2: &dyn Shape) -> bool {
    g1.shape_type() == ShapeType::Cylinder || g2.shape_type() == ShapeType::Cylinder
}

/// Moves the points of a contact on a cylinder's side onto the cylinder's support line
/// for the manifold's normal, so that every normal force passes through the axis. GJK
/// converges on a curved surface only to a fraction of a degree, and a contact a quarter
/// of a millimetre off the support line rolls a pen dropped 1 mm onto the table by a few
/// tenths of a degree (about 0.1 mm at a goal's frame origin).
fn snap_to_cylinder_side<M, C: Copy>(
    pos12: &Pose,
    g1: &dyn Shape,
    g2: &dyn Shape,
    m: &mut ContactManifold<M, C>,
) {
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

/// Least cosine between a pressing pad contact's normal and the normal of its next
/// computation that is taken without a check (30 degrees).
pub const PAD_FLIP_COS: f32 = 0.866;

/// The manifolds of `after` whose contact pressed in `before` and whose normal turned more
/// than 30 degrees ([`PAD_FLIP_COS`]) in one computation: those are computed again, cold.
/// parry recomputes a kept manifold as soon as one point changes the sign of its separation,
/// starting GJK from the old normal; so started, it answers a pad pressing 0.3 mm into a
/// plate's side a few millimetres above its bottom rim with one point 0.7 mm *apart*, along a
/// normal 60 degrees from the side, where a cold start (parry's `contact`) finds the side,
/// 0.3 mm deep (traced at a release: the pad lost the plate for two steps, the coupled
/// fingers closed 2.5 mm and the other pad threw the plate 7.4 cm).
fn flipped<M, C>(before: &[ContactManifold<M, C>], after: &[ContactManifold<M, C>]) -> Vec<usize> {
    if before.len() != after.len() {
        return Vec::new();
    }
    (0..after.len())
        .filter(|&i| {
            before[i].points.iter().any(|p| p.dist < 0.0)
                && after[i].local_n1.dot(before[i].local_n1) < PAD_FLIP_COS
        })
        .collect()
}

impl QueryDispatcher for FreshCylinderContacts {
    fn intersection_test(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
    ) -> Result<ShapeIntersection, Unsupported> {
        DefaultQueryDispatcher.intersection_test(pos12, g1, g2)
    }
    fn distance(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
    ) -> Result<ShapeDistance, Unsupported> {
        DefaultQueryDispatcher.distance(pos12, g1, g2)
    }
    fn contact(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
        prediction: Real,
    ) -> Result<Option<Contact>, Unsupported> {
        DefaultQueryDispatcher.contact(pos12, g1, g2, prediction)
    }
    fn closest_points(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
        max_dist: Real,
    ) -> Result<ClosestPoints, Unsupported> {
        DefaultQueryDispatcher.closest_points(pos12, g1, g2, max_dist)
    }
    fn cast_shapes(
        &self,
        pos12: &Pose,
        vel12: Vector,
        g1: &dyn Shape,
        g2: &dyn Shape,
        options: ShapeCastOptions,
    ) -> Result<Option<ShapeCastHit>, Unsupported> {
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

impl<M: Default + Clone + Send + Sync, C: Default + Copy + Send + Sync>
    PersistentQueryDispatcher<M, C> for FreshCylinderContacts
{
    fn contact_manifolds(
        &self,
        pos12: &Pose,
        g1: &dyn Shape,
        g2: &dyn Shape,
        prediction: Real,
        manifolds: &mut Vec<ContactManifold<M, C>>,
        workspace: &mut Option<ContactManifoldsWorkspace>,
    ) -> Result<(), Unsupported> {
        let pad = self.is_pad(g1) || self.is_pad(g2);
        let fresh = involves_cylinder(g1, g2) && !pad;
        if fresh {
            for m in manifolds.iter_mut() {
                m.mark_shapes_deformed();
            }
        }
        let before = pad.then(|| manifolds.clone());
        DefaultQueryDispatcher
            .contact_manifolds(pos12, g1, g2, prediction, manifolds, workspace)?;
        if fresh {
            for m in manifolds.iter_mut() {
                snap_to_cylinder_side(pos12, g1, g2, m);
            }
        }
        if let Some(before) = before {
            let redo = flipped(&before, manifolds);
            if !redo.is_empty() {
                // the old points (for warm starting, matched by feature), with no normal: no
                // reuse, and GJK starts from the shapes' centres
                for &i in &redo {
                    let warm = &mut manifolds[i];
                    warm.clone_from(&before[i]);
                    warm.local_n1 = Vector::ZERO;
                    warm.local_n2 = Vector::ZERO;
                }
                let n_before: Vec<Vector> = redo.iter().map(|&i| before[i].local_n1).collect();
                DefaultQueryDispatcher
                    .contact_manifolds(pos12, g1, g2, prediction, manifolds, workspace)?;
                if log::log_enabled!(log::Level::Debug) {
                    for (k, &i) in redo.iter().enumerate() {
                        let m = &manifolds[i];
                        log::debug!(
                            "pad contact flip recomputed cold: {:?} -> {:?}, {} points, \
                            deepest {:.4}",
                            n_before[k],
                            m.local_n1,
                            m.points.len(),
                            m.points.iter().map(|p| p.dist).fold(f32::MAX, f32::min)
                        );
                    }
                }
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
        DefaultQueryDispatcher
            .contact_manifold_convex_convex(pos12, g1, g2, n1, n2, prediction, manifold)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rapier3d::math::Rotation;
    use rapier3d::parry::shape::{Cuboid, Cylinder};

    /// A cylinder lying on its side (parry's axis is y) on a slab turned 0.2 rad about that
    /// axis, so the contact normal is off the vertical; returns the manifolds.
    fn lying_on_a_tilted_slab(
        d: &FreshCylinderContacts,
        cyl: &Cylinder,
    ) -> Vec<ContactManifold<(), ()>> {
        let slab = Cuboid::new(Vector::new(0.3, 0.3, 0.05));
        let down =
            Rotation::from_rotation_y(0.2) * Vector::new(0.0, 0.0, -(cyl.radius + 0.05 - 0.001));
        let pos12 = Pose::from_parts(down, Rotation::from_rotation_y(0.2));
        let (mut manifolds, mut ws) = (Vec::new(), None);
        d.contact_manifolds(&pos12, cyl, &slab, 0.002, &mut manifolds, &mut ws)
            .unwrap();
        assert!(
            manifolds.iter().any(|m| !m.points.is_empty()),
            "the two touch"
        );
        manifolds
    }

    #[test]
    fn side_contacts_lie_on_the_support_line_of_the_normal() {
        let cyl = Cylinder::new(0.08, 0.03);
        for m in lying_on_a_tilted_slab(&FreshCylinderContacts { pads: Vec::new() }, &cyl) {
            let n = m.local_n1;
            let l = (n.x * n.x + n.z * n.z).sqrt();
            for p in &m.points {
                assert_eq!(
                    (p.local_p1.x, p.local_p1.z),
                    (cyl.radius * n.x / l, cyl.radius * n.z / l),
                    "on the support line"
                );
            }
        }
    }

    /// A finger pad pressing 0.3 mm into the side of a plate (a cylinder, 3.13 cm by 1.95 cm)
    /// 5 mm above its bottom rim, as traced at the failed release (seed 2, circle, episode 11):
    /// the pad's and the plate's poses, the manifold computed cold, then with one point's
    /// separation (the one on the rim, touching) given the other sign, as the ramping grip
    /// force left it, so that parry
    /// recomputes it warm-started from the side normal.
    fn pad_on_a_plate_rim(
        d: &dyn PersistentQueryDispatcher<(), ()>,
        pad: &Cuboid,
        plate: &Cylinder,
    ) -> (Vector, Vec<ContactManifold<(), ()>>) {
        use rapier3d::math::Rotation as Q;
        let pad_pose = Pose::from_parts(
            Vector::new(0.384609, 0.22515577, 0.046249267),
            Q::from_xyzw(0.99996156, 0.008679061, -0.00025530203, 0.00012989364),
        );
        let plate_pose = Pose::from_parts(
            Vector::new(0.38767222, 0.18811223, 0.039615937),
            Q::from_xyzw(0.64223117, 0.30743822, 0.31305447, 0.62850434),
        );
        let pos12 = pad_pose.inverse() * plate_pose;
        let (mut ms, mut ws) = (Vec::<ContactManifold<(), ()>>::new(), None);
        DefaultQueryDispatcher
            .contact_manifolds(&pos12, pad, plate, 0.002, &mut ms, &mut ws)
            .unwrap();
        let side = ms[0].local_n1;
        assert!(
            ms[0].points.len() >= 2
                && ms[0].points.iter().any(|p| p.dist < 0.0)
                && ms[0].points.iter().all(|p| p.dist > -0.001),
            "cold: pressing the side {:?}",
            ms[0].points
        );
        // the point on the rim, touching: its last separation had the other sign
        let p0 = &mut ms[0].points[0];
        p0.dist = if p0.dist > 0.0 { -1e-6 } else { 1e-6 };
        // and the normal the manifold had kept since an earlier computation (world, traced)
        ms[0].local_n1 =
            pad_pose.rotation.inverse() * Vector::new(0.017582614, -0.99964017, -0.020185094);
        ms[0].local_n2 = pos12.rotation.inverse() * -ms[0].local_n1;
        d.contact_manifolds(&pos12, pad, plate, 0.002, &mut ms, &mut ws)
            .unwrap();
        (side, ms)
    }

    #[test]
    fn a_pressing_pad_contact_keeps_the_side_where_warm_started_gjk_flips_to_the_rim() {
        let (pad, plate) = (
            Cuboid::new(Vector::new(0.01, 0.006, 0.011)),
            Cylinder::new(0.009736696, 0.031301513),
        );
        let (side, warm) = pad_on_a_plate_rim(&DefaultQueryDispatcher, &pad, &plate);
        // parry alone: one point 0.7 mm apart along a normal 60 degrees off the side
        assert!(
            warm[0].local_n1.dot(side) < PAD_FLIP_COS,
            "parry's recomputation no longer flips: {:?}",
            warm[0].local_n1
        );
        assert!(
            warm[0].points.iter().all(|p| p.dist > 0.0),
            "{:?}",
            warm[0].points
        );
        let (side, ms) = pad_on_a_plate_rim(
            &FreshCylinderContacts {
                pads: vec![shape_id(&pad)],
            },
            &pad,
            &plate,
        );
        let m = &ms[0];
        assert!(
            m.local_n1.dot(side) > 0.999,
            "normal {:?}, side {side:?}",
            m.local_n1
        );
        assert!(
            m.points.len() >= 2 && m.points.iter().any(|p| p.dist < 0.0),
            "still pressing: {:?}",
            m.points.iter().map(|p| p.dist).collect::<Vec<_>>()
        );
    }

    #[test]
    fn pad_contacts_are_left_as_parry_computes_them() {
        let cyl = Cylinder::new(0.08, 0.03);
        let as_pad = FreshCylinderContacts {
            pads: vec![shape_id(&cyl)],
        };
        let (mut want, mut ws) = (Vec::<ContactManifold<(), ()>>::new(), None);
        let slab = Cuboid::new(Vector::new(0.3, 0.3, 0.05));
        let down =
            Rotation::from_rotation_y(0.2) * Vector::new(0.0, 0.0, -(cyl.radius + 0.05 - 0.001));
        DefaultQueryDispatcher
            .contact_manifolds(
                &Pose::from_parts(down, Rotation::from_rotation_y(0.2)),
                &cyl,
                &slab,
                0.002,
                &mut want,
                &mut ws,
            )
            .unwrap();
        let got = lying_on_a_tilted_slab(&as_pad, &cyl);
        let pts = |ms: &[ContactManifold<(), ()>]| {
            ms.iter()
                .flat_map(|m| m.points.iter().map(|p| (p.local_p1, p.local_p2, p.dist)))
                .collect::<Vec<_>>()
        };
        assert_eq!(pts(&got), pts(&want));
    }
}
