//! Rolling resistance of objects on the table and on each other ([`resist_rolling`], applied
//! by the world before each step).

use crate::sim::tag::ColliderTag;
use rapier3d::math::Vector;
use rapier3d::prelude::*;

/// Rolling resistance of objects on the table and on each other, as a lever arm (m): the
/// torque against rolling is this times the normal force. Besides being physical (a
/// rigid cylinder rolled on a table stops), it holds off a discretisation artefact: the
/// solver's 8 substeps keep a contact's anchor on the body while it turns, so the normal
/// force on a rolling cylinder acts a fraction of a millimetre behind the support line and
/// speeds the roll up (a can rolled at 2 rad/s reached 2.4 rad/s in 3 s; a bottle wobbling
/// round its rim at 8 degrees kept wobbling for seconds, then fell).
pub const ROLLING_RESISTANCE: f32 = 0.0005;

/// Rolling resistance (see [`ROLLING_RESISTANCE`]): before each step, every object body of
/// `bodies` touching the table or another object gets an angular impulse against its rolling
/// (the angular velocity relative to the other body, across the contact normal) of
/// `ROLLING_RESISTANCE` times the normal impulse of the last step, never reversing it.
pub fn resist_rolling(pw: &mut PhysicsWorld, bodies: impl Iterator<Item = RigidBodyHandle>) {
    let mut kicks: Vec<(RigidBodyHandle, Vector, Vector)> = Vec::new();
    for body in bodies {
        let rb = &pw.bodies[body];
        if rb.is_sleeping() {
            continue;
        }
        for &c in rb.colliders() {
            for pair in pw.narrow_phase.contact_pairs_with(c) {
                let other = if pair.collider1 == c {
                    pair.collider2
                } else {
                    pair.collider1
                };
                let ocol = &pw.colliders[other];
                let tag = ColliderTag::of(ocol);
                // object pairs once, from their first collider
                if matches!(tag, Some(ColliderTag::Arm(_)))
                    || (matches!(tag, Some(ColliderTag::Object(_))) && pair.collider1 != c)
                {
                    continue;
                }
                let ob = ocol.parent().filter(|h| pw.bodies[*h].is_dynamic());
                let w_rel = rb.angvel() - ob.map(|h| pw.bodies[h].angvel()).unwrap_or(Vector::ZERO);
                for m in pair.solver_manifolds() {
                    let j: f32 = m.points.iter().map(|p| p.data.impulse).sum();
                    if let Some((imp, wp)) = rolling_kick(w_rel, m.data.normal, j) {
                        kicks.push((body, imp, wp));
                        if let Some(h) = ob {
                            kicks.push((h, -imp, -wp));
                        }
                    }
                }
            }
        }
    }
    for (h, imp, wp) in kicks {
        let rb = &mut pw.bodies[h];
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

/// The angular impulse against rolling on one contact, and the rolling velocity it opposes:
/// `w_rel` is the body's angular velocity relative to the other's, `n` the contact normal
/// and `j` the normal impulse of the last step. `None` where nothing rolls (a spin about the
/// normal is not rolling) or nothing pushed.
fn rolling_kick(w_rel: Vector, n: Vector, j: f32) -> Option<(Vector, Vector)> {
    let wp = w_rel - n * w_rel.dot(n);
    let len = wp.length();
    (j > 0.0 && len > 1e-6).then(|| (-wp / len * (ROLLING_RESISTANCE * j), wp))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kin;
    use crate::rng::Rng;
    use crate::sim::world::{World, DT};
    use rapier3d::math::{Pose, Rotation};
    use std::f32::consts::FRAC_PI_2;

    #[test]
    fn the_kick_opposes_the_roll_in_proportion_to_the_push() {
        let up = Vector::Z;
        let (imp, wp) = rolling_kick(Vector::new(2.0, 0.0, 0.5), up, 4.0).unwrap();
        assert_eq!(
            wp,
            Vector::new(2.0, 0.0, 0.0),
            "the spin about the normal is not rolling"
        );
        assert!(
            (imp - Vector::new(-ROLLING_RESISTANCE * 4.0, 0.0, 0.0)).length() < 1e-9,
            "{imp:?}"
        );
        assert_eq!(
            rolling_kick(Vector::new(0.0, 0.0, 3.0), up, 4.0),
            None,
            "a pure spin"
        );
        assert_eq!(
            rolling_kick(Vector::new(2.0, 0.0, 0.0), up, 0.0),
            None,
            "no push"
        );
    }

    #[test]
    fn a_rolling_can_slows_down_and_stops() {
        // frozen contact points sped a can rolled at 2 rad/s up to 4.2 rad/s in 1.5 s; with
        // fresh ones the substeps still sped it up to 2.4 rad/s in 3 s; rolling resistance
        // stops it
        let mut w = World::new(&kin::Q_HOME);
        let o = crate::task::objects::make("Can", "red", "metal", &mut Rng::new(0));
        let r = o.planar_half_extents()[0];
        let i = w.add_object(
            &o,
            Pose::from_parts(
                Vector::new(0.5, 0.0, r + 0.0005),
                Rotation::from_rotation_y(FRAC_PI_2),
            ),
        );
        w.set_object_angvel(i, Vector::new(2.0, 0.0, 0.0));
        w.set_object_linvel(i, Vector::new(0.0, -2.0 * r, 0.0));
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
