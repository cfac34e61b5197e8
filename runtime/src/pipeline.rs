//! Instruction + all objects -> selection -> pose generation on the selected objects
//! (in the given order, the rest as context) -> world motion of each selected object.

use crate::nets::selection::SelectionOutput;
use crate::nets::{ObjectCloud, MAX_OBJECTS, STRUCTURE_SENTENCE};
use crate::sampler::Sampling;

/// Result of [`Model::rearrange`](crate::Model::rearrange).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct RearrangeOutput {
    pub selection: SelectionOutput,
    /// Indices (into the input objects) of the query objects, in decoding order;
    /// `PoseOutput::objects[k]` / `world[k]` belong to `objects[query[k]]`.
    pub query: heapless::Vec<u8, MAX_OBJECTS>,
    /// Indices (into the input objects, ascending) of the unselected objects the pose
    /// network saw as context: all of them, or the ones [`context_objects`] keeps when more
    /// stay unselected than the network's `max_other_objects`.
    pub context: heapless::Vec<u8, MAX_OBJECTS>,
    /// Number of `PoseOutput`s written.
    pub samples: usize,
}

/// How [`Model::plan`](crate::Model::plan) chooses its plan. (A separate type rather than a
/// third `Sampling` variant: the pose network decodes in a `Sampling` mode and knows nothing
/// of the critic.)
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Planning {
    /// One prediction in this mode, scored.
    One(Sampling),
    /// `samples` candidates, each scored by the critic: the deterministic plan, then dropout
    /// samples `1..samples` from `seed`; [`critic::Choice`](crate::critic::Choice) keeps one.
    Best { seed: u64, samples: u32 },
}

impl Planning {
    /// Predictions this mode makes (and scores).
    pub fn samples(&self) -> usize {
        match *self {
            Planning::One(_) => 1,
            Planning::Best { samples, .. } => samples as usize,
        }
    }
}

impl From<Sampling> for Planning {
    fn from(s: Sampling) -> Self {
        Planning::One(s)
    }
}

/// Result of [`Model::plan`](crate::Model::plan).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct PlanOutput {
    /// Selection, query indices and the number of predictions scored.
    pub rearrange: RearrangeOutput,
    /// Index of the chosen prediction (its score is `scores[best]`).
    pub best: usize,
}

/// The selection's split of the objects into the pose network's inputs.
pub(crate) struct Split<'o> {
    pub selection: SelectionOutput,
    pub query: heapless::Vec<ObjectCloud<'o>, MAX_OBJECTS>,
    pub others: heapless::Vec<ObjectCloud<'o>, MAX_OBJECTS>,
    pub indices: heapless::Vec<u8, MAX_OBJECTS>,
    pub context: heapless::Vec<u8, MAX_OBJECTS>,
    /// Every unselected object (the critic's obstacles); `others` is the part the pose
    /// network sees.
    pub unselected: heapless::Vec<ObjectCloud<'o>, MAX_OBJECTS>,
    pub sentence: [u32; STRUCTURE_SENTENCE],
}

/// Mean of an object's points, summed in point order in f32 (the same bits on every target).
fn centre(o: &ObjectCloud<'_>) -> [f32; 3] {
    let mut c = [0.0f32; 3];
    for p in o.xyz {
        for (s, v) in c.iter_mut().zip(p) {
            *s += *v;
        }
    }
    let n = o.xyz.len().max(1) as f32;
    c.map(|s| s / n)
}

/// Which unselected objects the pose network gets as context, as a bit mask over the input
/// indices (bit `i` for `objects[i]`; `selected[i]` true marks a query object). When at most
/// `max_others` stay unselected, all of them. Otherwise the `max_others` whose centres (mean
/// of their points) are nearest, by squared Euclidean distance, to the reference point: the
/// mean of the selected objects' centres, or of every object's centre when none is
/// selected; equal distances go to the lower index. The context objects the network sees
/// are nearby clutter, where placements could collide, and the rule is the same bits on
/// every target. Objects beyond `selected.len()` or index 31 are never kept.
pub fn context_objects(objects: &[ObjectCloud<'_>], selected: &[bool], max_others: usize) -> u32 {
    let n = objects.len().min(selected.len()).min(32);
    let is_context = |i: usize| selected.get(i).is_some_and(|s| !*s);
    let all = (0..n)
        .filter(|&i| is_context(i))
        .fold(0u32, |m, i| m | 1 << i);
    if all.count_ones() as usize <= max_others {
        return all;
    }
    let mut centres = [[0.0f32; 3]; 32];
    for (c, o) in centres.iter_mut().zip(objects.iter().take(n)) {
        *c = centre(o);
    }
    let centres = centres.get(..n).unwrap_or(&[]);
    let any_selected = (0..n).any(|i| !is_context(i));
    let mut reference = [0.0f32; 3];
    let mut count = 0u32;
    for (i, c) in centres.iter().enumerate() {
        if !any_selected || !is_context(i) {
            for (r, v) in reference.iter_mut().zip(c) {
                *r += *v;
            }
            count += 1;
        }
    }
    let reference = reference.map(|r| r / count.max(1) as f32);
    let d2 = |i: usize| -> f32 {
        centres.get(i).map_or(f32::INFINITY, |c| {
            let d = [
                c[0] - reference[0],
                c[1] - reference[1],
                c[2] - reference[2],
            ];
            d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        })
    };
    // object i is kept when fewer than `max_others` candidates come before it in the order
    // (distance, index)
    let mut keep = 0u32;
    for i in (0..n).filter(|&i| is_context(i)) {
        let before = (0..n)
            .filter(|&j| j != i && is_context(j))
            .filter(|&j| d2(j).total_cmp(&d2(i)).then(j.cmp(&i)).is_lt())
            .count();
        if before < max_others {
            keep |= 1 << i;
        }
    }
    keep
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(p: &[[f32; 3]]) -> ObjectCloud<'_> {
        ObjectCloud { xyz: p, rgb: None }
    }

    #[test]
    fn context_objects_keeps_the_nearest_unselected_ties_to_the_lower_index() {
        // object 0 selected at the origin; unselected at distances 3, 1, 2, 1, 5, 2 (x axis)
        let pts: [[[f32; 3]; 2]; 7] = [
            [[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0]],
            [[3.0, 0.0, 0.0]; 2],
            [[1.0, 0.0, 0.0]; 2],
            [[0.0, 2.0, 0.0]; 2],
            [[0.0, -1.0, 0.0]; 2],
            [[5.0, 0.0, 0.0]; 2],
            [[-2.0, 0.0, 0.0]; 2],
        ];
        let objs: heapless::Vec<ObjectCloud<'_>, 7> = pts.iter().map(|p| at(p)).collect();
        let mut sel = [false; 7];
        sel[0] = true;
        // 1 and 2 away: objects 2, 4 (distance 1), then 3 and 6 (distance 2): 3 wins the tie
        assert_eq!(context_objects(&objs, &sel, 3), 1 << 2 | 1 << 3 | 1 << 4);
        assert_eq!(
            context_objects(&objs, &sel, 4),
            1 << 2 | 1 << 3 | 1 << 4 | 1 << 6
        );
        // at or under the limit: every unselected object
        assert_eq!(context_objects(&objs, &sel, 6), 0b111_1110);
        assert_eq!(context_objects(&objs, &sel, 0), 0);
        // nothing selected: the nearest to the mean of all centres, (7/7, 1/7, 0)
        let none = [false; 7];
        assert_eq!(context_objects(&objs, &none, 2), 1 << 0 | 1 << 2);
        // two selected objects: their mean centre (4, 0, 0) is the reference
        sel[5] = true;
        sel[0] = false;
        sel[1] = true;
        assert_eq!(context_objects(&objs, &sel, 2), 1 << 0 | 1 << 2);
    }
}
