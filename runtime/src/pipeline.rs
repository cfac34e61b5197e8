//! Instruction + all objects -> selection -> pose generation on the selected objects
//! (in the given order, the rest as context) -> world motion of each selected object.

use crate::error::Error;
use crate::model::{Model, ObjectCloud, MAX_OBJECTS, SELECTION_SENTENCE, STRUCTURE_SENTENCE};
use crate::pose::{PoseOutput, PoseSink};
use crate::sampler::Sampling;
use crate::selection::SelectionOutput;

/// Result of [`Model::rearrange`].
#[derive(Clone, Debug, PartialEq, Default)]
pub struct RearrangeOutput {
    pub selection: SelectionOutput,
    /// Indices (into the input objects) of the query objects, in decoding order;
    /// `PoseOutput::objects[k]` / `world[k]` belong to `objects[query[k]]`.
    pub query: heapless::Vec<u8, MAX_OBJECTS>,
    /// Number of `PoseOutput`s written.
    pub samples: usize,
}

impl<'a> Model<'a> {
    /// Runs the whole pipeline. The structure sentence is the first 5 tokens of the 9-token
    /// selection sentence. Selected objects (logit > 0) become the query objects in input
    /// order, the others the context objects. With no object selected, only the structure
    /// pose is predicted. Needs a file with both networks.
    pub fn rearrange(
        &self,
        arena: &mut [u8],
        objects: &[ObjectCloud<'_>],
        sentence: &[u32; SELECTION_SENTENCE],
        mode: Sampling,
        out: &mut [PoseOutput],
    ) -> Result<RearrangeOutput, Error> {
        let n = out.len();
        self.rearrange_with(arena, objects, sentence, mode, n, &mut |b, p| {
            out.get_mut(b).ok_or(Error::Internal)?.clone_from(p);
            Ok(())
        })
    }

    /// [`Model::rearrange`] handing each of `samples` pose predictions to `sink` (see
    /// [`Model::generate_poses_with`]) instead of writing an array.
    pub fn rearrange_with(
        &self,
        arena: &mut [u8],
        objects: &[ObjectCloud<'_>],
        sentence: &[u32; SELECTION_SENTENCE],
        mode: Sampling,
        samples: usize,
        sink: &mut PoseSink<'_>,
    ) -> Result<RearrangeOutput, Error> {
        let pose_cfg = self.pose_config().ok_or(Error::WrongNetwork {
            wanted: crate::format::NetworkKind::Pose,
        })?;
        let selection = self.select(arena, objects, sentence)?;
        // Checked before any pose work, naming the counts that broke the pose network's
        // limits (not the total object count).
        let selected = selection.selected.iter().filter(|s| **s).count();
        let unselected = selection.selected.len() - selected;
        if selected > pose_cfg.max_objects as usize {
            return Err(Error::TooManySelected {
                selected: selected as u32,
                max: pose_cfg.max_objects,
            });
        }
        if unselected > pose_cfg.max_other_objects as usize {
            return Err(Error::TooManyUnselected {
                unselected: unselected as u32,
                max: pose_cfg.max_other_objects,
            });
        }
        let mut q: heapless::Vec<ObjectCloud<'_>, MAX_OBJECTS> = heapless::Vec::new();
        let mut o: heapless::Vec<ObjectCloud<'_>, MAX_OBJECTS> = heapless::Vec::new();
        let mut query = heapless::Vec::new();
        for (i, (obj, sel)) in objects.iter().zip(selection.selected.iter()).enumerate() {
            if *sel {
                q.push(*obj).map_err(|_| Error::Internal)?;
                query.push(i as u8).map_err(|_| Error::Internal)?;
            } else {
                o.push(*obj).map_err(|_| Error::Internal)?;
            }
        }
        let mut st = [0u32; STRUCTURE_SENTENCE];
        for (d, s) in st.iter_mut().zip(sentence.iter()) {
            *d = *s;
        }
        let samples = self.generate_poses_with(arena, &q, &o, &st, mode, samples, sink)?;
        Ok(RearrangeOutput {
            selection,
            query,
            samples,
        })
    }
}
