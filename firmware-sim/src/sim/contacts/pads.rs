//! Finger-pad contacts that appear centimetres deep out of nothing, EPA artefacts, are
//! dropped ([`PadContactFilter`], the world's physics hooks).

use rapier3d::prelude::{ContactModificationContext, PhysicsHooks};

/// Finger-pad contacts that appear deeper than this (m) within one step are dropped with
/// their manifold. A pad closing by force presses in under 2 mm and a contact deepens by a
/// fraction of a millimetre per step; parry's EPA, though, answers a pad edge passing an
/// object's rim with a contact 15 to 28 mm deep along a diagonal normal, out of nothing
/// (traced at release: 0.25 to 0.4 N s into a 0.1 kg cup or mug, which spun off at
/// 12 rad/s and fell over). Dropping every deep pad contact instead lets a pad that really
/// presses into an object sink through it (seen on caps), hence the jump test.
pub const PAD_DEPTH_JUMP: f32 = 0.005;

/// Per pad/object collider pair: the step and depth last given to the solver.
type LastContacts = std::collections::HashMap<(u32, u32), (u64, f32)>;

/// Physics hooks of the world (called for finger-pad pairs only): see [`PAD_DEPTH_JUMP`].
#[derive(Default)]
pub struct PadContactFilter {
    /// Step counter and, per pad/object collider pair, the step and depth last given to the
    /// solver.
    state: std::sync::Mutex<(u64, LastContacts)>,
}

impl PhysicsHooks for PadContactFilter {
    fn modify_solver_contacts(&self, ctx: &mut ContactModificationContext) {
        let key = (
            ctx.collider1.into_raw_parts().0,
            ctx.collider2.into_raw_parts().0,
        );
        let Some(m) = ctx.rigid_mut() else { return };
        let depth = -m
            .solver_contacts
            .iter()
            .map(|c| c.dist)
            .fold(0.0f32, f32::min);
        if !self.admit(key, depth) {
            m.solver_contacts.clear();
        }
    }
}

impl PadContactFilter {
    /// Called once before each step.
    pub fn next_step(&self) {
        let mut st = self.state.lock().unwrap();
        st.0 += 1;
        let step = st.0;
        st.1.retain(|_, v| v.0 + 1 >= step);
    }

    /// Whether the contacts of pad/object pair `key`, `depth` deep (m), go to the solver
    /// this step; remembers what was given.
    fn admit(&self, key: (u32, u32), depth: f32) -> bool {
        let mut st = self.state.lock().unwrap();
        let step = st.0;
        let prev = match st.1.get(&key) {
            Some(&(s, d)) if s + 1 == step => d,
            _ => 0.0,
        };
        if depth > PAD_DEPTH_JUMP && depth - prev > PAD_DEPTH_JUMP {
            // keep the last plausible depth, so that an artefact lasting several steps stays out
            st.1.insert(key, (step, prev));
            false
        } else {
            st.1.insert(key, (step, depth));
            true
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One step of a pair at each depth (mm): which were admitted.
    fn run(f: &PadContactFilter, depths_mm: &[f32]) -> Vec<bool> {
        depths_mm
            .iter()
            .map(|d| {
                f.next_step();
                f.admit((1, 2), d / 1000.0)
            })
            .collect()
    }

    #[test]
    fn a_pad_pressing_in_step_by_step_is_kept() {
        let f = PadContactFilter::default();
        assert_eq!(
            run(&f, &[0.5, 1.0, 1.8, 3.0, 6.0, 9.0, 12.0]),
            [true; 7],
            "a pad that really sinks in keeps its contacts"
        );
    }

    #[test]
    fn a_deep_contact_out_of_nothing_is_dropped_until_it_goes() {
        let f = PadContactFilter::default();
        // the EPA artefact: 20 mm deep at once, for three steps; then a real 1 mm contact
        assert_eq!(
            run(&f, &[1.0, 20.0, 21.0, 19.0, 1.0]),
            [true, false, false, false, true]
        );
        // other pairs are judged on their own
        f.next_step();
        assert!(f.admit((1, 3), 0.004) && !f.admit((1, 4), 0.006));
    }

    #[test]
    fn a_pair_not_seen_for_a_step_starts_again_from_nothing() {
        let f = PadContactFilter::default();
        assert_eq!(run(&f, &[4.0, 8.0]), [true, true]);
        f.next_step(); // the pair is not in contact this step
        assert_eq!(run(&f, &[8.0]), [false], "8 mm out of nothing");
    }
}
