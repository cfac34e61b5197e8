//! How an episode starts: the world of a scenario and what a planner is given of it, a noisy
//! capture of the scene camera cut into per-object clouds, with the instruction's token ids.
//! The evaluation plans from exactly this, and `gen-data` ([`crate::task::datagen`]) records
//! exactly this.

use crate::kin;
use crate::rng::Rng;
use crate::sim::camera::{capture, object_clouds, Camera, ObjectCloud};
use crate::sim::world::{World, DT};
use crate::task::scene::{Scenario, StructureKind};
use crate::task::vocab::Vocab;

/// The scene camera's default resolution (width, height), pixels.
pub const SCENE_CAMERA: (usize, usize) = (320, 240);

/// What the planner sees: one segmented, resampled cloud per object id, and the instruction
/// as token ids (structure sentence and selection sentence).
#[derive(Clone, Debug)]
pub struct Observation {
    pub clouds: Vec<ObjectCloud>,
    pub structure_tokens: [u32; 5],
    pub selection_tokens: [u32; 9],
    pub text: String,
}

/// What the planner is given: a noisy capture of `cam` (depth noise drawn from `rng`),
/// per-object clouds of `num_pts` points and the instruction's token ids.
pub fn observe(
    w: &World,
    s: &Scenario,
    cam: &Camera,
    num_pts: usize,
    vocab: &Vocab,
    rng: &mut Rng,
) -> Observation {
    let fr = capture(w, cam, Some(rng));
    let clouds = object_clouds(&fr, w.objects.len(), num_pts, rng);
    Observation {
        clouds,
        structure_tokens: s.structured.structure_ids(vocab),
        selection_tokens: s.structured.selection_ids(vocab),
        text: s.text.clone(),
    }
}

/// The random stream of an episode's observations (depth noise, cloud resampling).
pub fn observation_rng(kind: StructureKind, seed: u64) -> Rng {
    Rng::derive(seed, 0xca3e_0000 + kind as u64)
}

/// Builds the world of a scenario (objects at their initial poses, arm at home).
pub fn world_of(s: &Scenario) -> World {
    let mut w = World::new(&kin::Q_HOME);
    for (o, p) in s.objects.iter().zip(&s.initial) {
        w.add_object(o, *p);
    }
    w.run((0.3 / DT) as usize);
    w
}
